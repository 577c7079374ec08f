#!/usr/bin/env bash
# The README's "Rendered camera frames beside the point model": 200 runs per scenario
# (RUNS, the first argument) with rendered frames and with the point model (the same
# runs), and the per-pair accuracy table. Takes ~2 h on 2 cores (a rendered run is
# ~25-35 s of one core).
#
#   bash docs/results/render/regenerate.sh [RUNS]
# Run from the repository root; santis-rough needs N47E009.hgt ($VTRN_DATA_DIR).
set -euo pipefail
cargo build --release --bins --example vo_accuracy
runs=${1:-200}
out=${OUT:-out/render-study}
for s in paper-rough santis-rough; do
    target/release/vtrn montecarlo "scenarios/$s-render.toml" --runs "$runs" --seed 1 --backend cpu --out "$out/$s-render"
    target/release/vtrn montecarlo "scenarios/$s.toml" --runs "$runs" --seed 1 --backend cpu --out "$out/$s-points"
    cp "$out/$s-render/summary.json" "docs/results/render/$s-render-summary.json"
    cp "$out/$s-points/summary.json" "docs/results/render/$s-points-summary.json"
done
target/release/examples/vo_accuracy paper-rough scenarios/santis-rough.toml --pairs 30
# One rendered frame (frame 60 of paper-rough, seed 1) for the README.
target/release/vtrn simulate scenarios/paper-rough-render.toml --seed 1 --out "$out/frames/log.csv" --frames "$out/frames/png"
cp "$out/frames/png/frame_0060.png" docs/results/render/paper-rough-frame-60.png
