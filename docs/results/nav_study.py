#!/usr/bin/env python3
"""Summary of docs/results/nav-study.sh: per scenario and path, the radial RMS over all
runs and frames from 10 s on, the CEP (median) of the terminal error, the filter's mean
NEES from 10 s on, and for `vtrn nav` the mean NEES of its VO steps (each step's
horizontal error against the true displacement, against the covariance it reported)."""
import csv, math, sys
from collections import defaultdict

SKIP_S = 10.0

def rows(path):
    with open(path) as f:
        return list(csv.DictReader(f))

def nees(ex, ey, a, b, c):
    return (c * ex * ex - 2 * b * ex * ey + a * ey * ey) / (a * c - b * b)

def score(path, kind, truth):
    r = rows(path)
    key = {"nav": ("x", "y", "var_x", "cov_xy", "var_y"),
           "memory": ("trn_x", "trn_y", "trn_var_x", "trn_cov_xy", "trn_var_y"),
           "vo-replay": ("x", "y", "var_x", "cov_xy", "var_y")}[kind]
    sq, n, fn = 0.0, 0, []
    for e, t in zip(r, truth):
        ex = float(e[key[0]]) - float(t["true_x"])
        ey = float(e[key[1]]) - float(t["true_y"])
        if float(t["t"]) >= SKIP_S:
            sq += ex * ex + ey * ey
            n += 1
            fn.append(nees(ex, ey, float(e[key[2]]), float(e[key[3]]), float(e[key[4]])))
    last = r[-1]
    term = math.hypot(float(last[key[0]]) - float(truth[-1]["true_x"]),
                      float(last[key[1]]) - float(truth[-1]["true_y"]))
    vo = []
    if kind == "nav":
        for k in range(1, len(r)):
            if r[k]["vo_method"] == "":
                continue
            dx = float(r[k]["vo_dx"]) - (float(truth[k]["true_x"]) - float(truth[k - 1]["true_x"]))
            dy = float(r[k]["vo_dy"]) - (float(truth[k]["true_y"]) - float(truth[k - 1]["true_y"]))
            vo.append(nees(dx, dy, float(r[k]["vo_var_x"]), float(r[k]["vo_cov_xy"]), float(r[k]["vo_var_y"])))
    return sq, n, term, fn, vo

def main(index):
    acc = defaultdict(lambda: [0.0, 0, [], [], []])
    methods = defaultdict(int)
    entries = rows(index)
    truth_of = {}
    for e in entries:
        if e["path"] == "memory":
            truth_of[(e["scenario"], e["seed"])] = rows(e["file"])
    for e in entries:
        truth = truth_of[(e["scenario"], e["seed"])]
        sq, n, term, fn, vo = score(e["file"], e["path"], truth)
        a = acc[(e["scenario"], e["path"])]
        a[0] += sq; a[1] += n; a[2].append(term); a[3] += fn; a[4] += vo
        if e["path"] == "nav":
            for r in rows(e["file"]):
                methods[(e["scenario"], r["vo_method"] or "-", r["status"])] += 1
    print("scenario,path,runs,rms_m,cep_m,filter_nees,vo_nees")
    for (scn, path), (sq, n, term, fn, vo) in sorted(acc.items()):
        term.sort()
        cep = term[len(term) // 2] if len(term) % 2 else 0.5 * (term[len(term) // 2 - 1] + term[len(term) // 2])
        vo_s = f"{sum(vo) / len(vo):.2f}" if vo else ""
        print(f"{scn},{path},{len(term)},{math.sqrt(sq / n):.2f},{cep:.2f},{sum(fn) / len(fn):.2f},{vo_s}")
    print("scenario,vo_method,status,frames")
    for (scn, m, s), c in sorted(methods.items()):
        print(f"{scn},{m},{s},{c}")

if __name__ == "__main__":
    main(sys.argv[1])
