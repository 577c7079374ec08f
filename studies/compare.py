#!/usr/bin/env python3
"""Check that a study's sweep.csv reproduces the table of the shell script it ports.

    python3 studies/compare.py smooth OLD.csv SWEEP.csv
    python3 studies/compare.py threshold OLD.csv SWEEP.csv

OLD.csv is what docs/results/smooth-study.sh or threshold-study.sh print for some run
count, SWEEP.csv what `vtrn sweep studies/<study>.toml --runs <same count>` (or
`vtrn sweep merge` of its shards) writes. Every row of OLD.csv must have its cell in
SWEEP.csv, and every shared column must equal it rounded to OLD.csv's printed
precision (threshold's *_last60_m were computed from rms.csv, itself rounded to 4
decimals, so for those a last-digit difference of one unit is allowed). Prints one line per row; exits 1 on a mismatch.
"""

import csv
import sys

# study: (key of an old row -> key of a sweep row, old column -> sweep column)
STUDIES = {
    "smooth": (
        lambda r: (r["terrain"], r["prior_sigma_m"]),
        lambda r: (r["terrain"], r["prior_sigma_m"]),
        {
            "std_m": "terrain_std_m", "mean_slope_deg": "terrain_mean_slope_deg",
            "runs": "runs", "trn_rms_m": "trn_rms_m", "trn_cep_m": "trn_cep_m",
            "trn_r95_m": "trn_r95_m", "pcrb_rms_m": "pcrb_rms_m",
            "pcrb_terminal_m": "pcrb_terminal_m", "pcrb_sensor_rms_m": "pcrb_sensor_rms_m",
            "pcrb_sensor_terminal_m": "pcrb_sensor_terminal_m",
            "trn_mean_nees": "trn_mean_nees_converged",
            "vision_only_rms_m": "vision_only_rms_m", "ins_rms_m": "ins_rms_m",
        },
    ),
    "threshold": (
        lambda r: (r["scenario"], f'{r["vo"]}-{r["grid"]}-{r["altimeter_sigma_m"]}'),
        lambda r: (r["scenario"], r["vo_grid_sigma"]),
        {
            "runs": "runs", "trn_rms_m": "trn_rms_m", "trn_cep_m": "trn_cep_m",
            "pcrb_sensor_rms_m": "pcrb_sensor_rms_m", "trn_last60_m": "trn_late_m",
            "pcrb_sensor_last60_m": "pcrb_sensor_late_m", "trn_mean_nees": "trn_mean_nees",
            "trn_diverged_pct": "trn_diverged_pct", "runs_over_60m": "runs_over_m",
        },
    ),
}

# Figures the old script did not compute from the runs (smooth: the SRTM3 rows' terrain
# statistics were typed in by hand).
HAND_TYPED = {("smooth", "swabia-gentle-srtm3", "std_m"), ("smooth", "swabia-gentle-srtm3", "mean_slope_deg")}


# Old columns computed from rounded inputs.
FROM_ROUNDED = {("threshold", "trn_last60_m"), ("threshold", "pcrb_sensor_last60_m")}


def decimals(s):
    return len(s.split(".")[1]) if "." in s else 0


def main():
    study, old_path, new_path = sys.argv[1:4]
    old_key, new_key, cols = STUDIES[study]
    new = {new_key(r): r for r in csv.DictReader(open(new_path))}
    bad = 0
    for r in csv.DictReader(open(old_path)):
        k = old_key(r)
        n = new.get(k)
        if n is None:
            print(f"MISSING {k}")
            bad += 1
            continue
        diffs = []
        for oc, nc in cols.items():
            if (study, k[0], oc) in HAND_TYPED:
                continue
            d = decimals(r[oc])
            tol = 10 ** -d * 1.0001 if (study, oc) in FROM_ROUNDED else 1e-9
            if abs(float(r[oc]) - round(float(n[nc]), d)) > tol:
                diffs.append(f"{oc} {r[oc]} vs {float(n[nc]):.{d}f}")
        print(f"{'ok  ' if not diffs else 'DIFF'} {k} {'; '.join(diffs)}")
        bad += bool(diffs)
    print(f"{study}: {bad} rows differ" if bad else f"{study}: every row reproduced")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
