#!/usr/bin/env python3
"""The odometry floor of scenarios/paper-rough-chained.toml, from the VO's own errors.

Simulates 20 flights (`vtrn simulate`, seeds 1-20), takes each step's VO error (the
logged displacement `dx, dy` minus the true one) and prints, for windows of n steps,
the per-step standard deviation that a *white* error would need to accumulate as much
over n steps as the measured one does: sqrt(E[(sum of n errors)^2] / n), east and north
(raw second moments, so a shared mean error counts too). The chained VO's error is a
slowly varying bias, so this grows with n until the error decorrelates; the scenario's
`odometry_sigma` is the RMS of the two axes at that peak.

Usage (from the repository root, after `cargo build --release`):
    python3 docs/results/chained-floor.py [path/to/vtrn]
"""
import csv
import math
import os
import subprocess
import sys
import tempfile

vtrn = sys.argv[1] if len(sys.argv) > 1 else "target/release/vtrn"
scenario = "scenarios/paper-rough-chained.toml"
errors = []
reported = []
with tempfile.TemporaryDirectory() as tmp:
    for seed in range(1, 21):
        log = os.path.join(tmp, f"log{seed}.csv")
        subprocess.run([vtrn, "simulate", scenario, "--seed", str(seed), "--out", log],
                       check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        rows = list(csv.DictReader(open(log)))
        e = []
        for a, b in zip(rows, rows[1:]):
            tx = float(b["true_x"]) - float(a["true_x"])
            ty = float(b["true_y"]) - float(a["true_y"])
            e.append((float(b["dx"]) - tx, float(b["dy"]) - ty))
            reported.append((float(b["q_xx"]), float(b["q_yy"])))
        errors.append(e)

n_steps = sum(len(e) for e in errors)
for axis, name in [(0, "east"), (1, "north")]:
    sd = math.sqrt(sum(x[axis] ** 2 for e in errors for x in e) / n_steps)
    rep = math.sqrt(sum(q[axis] for q in reported) / len(reported))
    print(f"per-step error {name}: RMS {sd:.1f} m, the VO's reported sigma {rep:.1f} m")
print("n steps | white-equivalent sigma per step, east / north / RMS of both (m)")
best = 0.0
for n in [1, 2, 5, 10, 15, 20, 25, 30, 40, 60]:
    acc = [0.0, 0.0]
    count = 0
    for e in errors:
        for k in range(len(e) - n + 1):
            for axis in (0, 1):
                acc[axis] += sum(x[axis] for x in e[k:k + n]) ** 2
            count += 1
    sx, sy = (math.sqrt(a / count / n) for a in acc)
    both = math.sqrt(0.5 * (sx * sx + sy * sy))
    best = max(best, both)
    print(f"{n:7d} | {sx:5.1f} / {sy:5.1f} / {both:5.1f}")
print(f"peak (the floor): {best:.1f} m per step")
