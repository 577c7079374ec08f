#!/usr/bin/env bash
# Regenerates every figure that README.md and BENCHMARKS.md quote, each into a stored
# file with the machine beside it (NAME.machine.txt, benches/machine.sh):
#
#   benches/scaling.sh          benches/results/scaling.csv, scaling.svg, mc-step.csv
#                               (grid step per stage beside the memory bound; the
#                               Monte Carlo's own step)                     ~3 min
#   benches/montecarlo.sh 1000  benches/results/montecarlo.csv (1000-run paper-rough
#                               wall time and profile; GPU too when present) ~1 min
#   benches/criterion.sh        benches/results/criterion.csv (front end, rendering,
#                               homography; one core)                       ~10 min
#   python3 benches/stonesoup/compare.py
#                               benches/results/stonesoup-santis.csv (needs Stone
#                               Soup and $VTRN_DATA_DIR; skipped without)   ~2 min
#   docs/results/regenerate.sh  docs/results/*-summary.json and plots (the README's
#                               1000-run Monte Carlo of every scenario)     ~10 min
#   benches/gpu_device.sh       benches/results/gpu/ (only where a GPU adapter is
#                               listed by `vtrn devices`)
# With FULL=1 also the slow studies: docs/results/render/regenerate.sh (rendered
# frames, ~2 h), the threshold and smooth studies (~20 min each), the nav study.
#
#   bash benches/regenerate-all.sh      # ~30 min on a quiet 2-core machine (FULL=1: ~3 h)
set -euo pipefail
cd "$(dirname "$0")/.."
log=benches/results/regenerate-all.log
mkdir -p benches/results
: > "$log"
step() {
  local name=$1; shift
  local t0; t0=$(date +%s)
  echo "== $name" >&2
  "$@"
  echo "$name $(( $(date +%s) - t0 )) s" >> "$log"
}
cargo build --release -q --bins --examples
step scaling bash benches/scaling.sh
step montecarlo bash benches/montecarlo.sh 1000
step criterion bash benches/criterion.sh
if python3 -c 'import stonesoup' 2> /dev/null && [ -n "${VTRN_DATA_DIR:-}" ]; then
  step stonesoup python3 benches/stonesoup/compare.py --out benches/results/stonesoup-santis.csv
  bash benches/machine.sh > benches/results/stonesoup-santis.machine.txt
else
  echo "stonesoup skipped (needs python3 stonesoup and VTRN_DATA_DIR)" | tee -a "$log" >&2
fi
step readme-results bash docs/results/regenerate.sh 1000
bash benches/machine.sh > docs/results/regenerate.machine.txt
if target/release/vtrn devices --json 2> /dev/null | grep -q '"name"'; then
  step gpu bash benches/gpu_device.sh benches/results/gpu 1000
fi
if [ "${FULL:-0}" = 1 ]; then
  step render bash docs/results/render/regenerate.sh 200
  step threshold bash -c 'bash docs/results/threshold-study.sh > docs/results/threshold-study.csv'
  step smooth bash -c 'bash docs/results/smooth-study.sh > docs/results/smooth-study.csv'
  step nav bash docs/results/nav-study.sh
  bash benches/machine.sh > docs/results/studies.machine.txt
fi
cat "$log"
