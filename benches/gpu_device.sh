#!/usr/bin/env bash
# The GPU measurements in one go (tests, single and batched benches, GPU and CPU Monte
# Carlo), for a machine with a hardware GPU (and, at small sizes, for checking the
# script on lavapipe). Writes everything to OUT_DIR:
#   machine.txt                 nvidia-smi (when present) and lscpu
#   devices.json                `vtrn devices --json`
#   gpu-tests.txt               the GPU test suite (when VTRN_TEST_BIN is given)
#   bench-N.json                one filter's step on an N×N grid, for N in $GRIDS
#   bench-201-bB.json           B filters on 201² grids stepped together, for B in $BATCHES
#   mc-gpu/, mc-gpu.txt         a RUNS-run paper-rough Monte Carlo on the GPU (default batch)
#   mc-cpu/, mc-cpu.txt         the same on the CPU backend, for comparison
#   times.txt                   wall seconds of each step
#
# Usage: benches/gpu_device.sh OUT_DIR [RUNS]
#   RUNS     Monte Carlo runs (default 1000)
#   GRIDS    single-filter grid sides (default "1024 2048 4096")
#   BATCHES  batch sizes on 201² grids (default "64 256 1024")
#   VTRN_BIN       the vtrn binary (default target/release/vtrn; build it first)
#   VTRN_TEST_BIN  the integration-test binary (`cargo test --release --no-run` prints
#                  it); its `gpu` tests run with VTRN_REQUIRE_GPU=1 when given, from
#                  this checkout (VTRN_TEST_ROOT, VTRN_TEST_VTRN, VTRN_TEST_TMP), and
#                  skip the real-DEM ones unless VTRN_DATA_DIR is set
# A machine without network access cannot build: build here, strip, and bring both
# binaries (`strip -o vtrn.stripped target/release/vtrn`).
set -euo pipefail
OUT=${1:?usage: benches/gpu_device.sh OUT_DIR [RUNS]}
RUNS=${2:-1000}
GRIDS=${GRIDS:-"1024 2048 4096"}
BATCHES=${BATCHES:-"64 256 1024"}
BIN=${VTRN_BIN:-target/release/vtrn}
mkdir -p "$OUT"
: > "$OUT/times.txt"
timed() {
  local name=$1; shift
  local t0; t0=$(date +%s.%N)
  local rc=0
  "$@" || rc=$?
  echo "$name $(awk -v a="$t0" -v b="$(date +%s.%N)" 'BEGIN { printf "%.2f", b - a }') s rc=$rc" >> "$OUT/times.txt"
  return 0
}
{ nvidia-smi 2>&1 || echo "no nvidia-smi"; lscpu; } > "$OUT/machine.txt"
"$BIN" devices --json > "$OUT/devices.json"
if [ -n "${VTRN_TEST_BIN:-}" ]; then
  # A test binary built elsewhere has that checkout's paths compiled in: point it at
  # this copy (crate root, the vtrn binary its CLI tests run, a scratch folder), and
  # keep its output (--nocapture), which holds the measured per-op and per-stage errors
  # (the PARITY lines) that any tolerance change must be argued from.
  mkdir -p "$OUT/test-tmp"
  timed gpu-tests env VTRN_REQUIRE_GPU=1 VTRN_TEST_ROOT="$PWD" \
    VTRN_TEST_VTRN="$(realpath "$BIN")" VTRN_TEST_TMP="$(realpath "$OUT/test-tmp")" \
    "$VTRN_TEST_BIN" gpu --nocapture > "$OUT/gpu-tests.txt" 2>&1
  rm -rf "$OUT/test-tmp"
fi
for n in $GRIDS; do
  timed "bench-$n" "$BIN" bench --backend gpu --grid "$n" --steps 10 --json > "$OUT/bench-$n.json"
done
for b in $BATCHES; do
  timed "bench-201-b$b" "$BIN" bench --backend gpu --grid 201 --steps 10 --batch "$b" --json \
    > "$OUT/bench-201-b$b.json"
done
timed mc-gpu "$BIN" montecarlo scenarios/paper-rough.toml --backend gpu --runs "$RUNS" --seed 1 \
  --profile --out "$OUT/mc-gpu" > "$OUT/mc-gpu.txt" 2>&1
timed mc-cpu "$BIN" montecarlo scenarios/paper-rough.toml --backend cpu --runs "$RUNS" --seed 1 \
  --profile --out "$OUT/mc-cpu" > "$OUT/mc-cpu.txt" 2>&1
cat "$OUT/times.txt"
