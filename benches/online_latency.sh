#!/usr/bin/env bash
# Latency of `vtrn nav --follow` (issue 26): renders flights with `vtrn simulate
# --frames`, plays each in real time into `vtrn nav --follow` with
# benches/online_player.py (frames written to a directory at their timestamps with
# write-then-rename, telemetry from the flight's TELEMETRY.csv played by vtrn at the same
# clock), and writes latency p50 / p99 / max (frame arrival → estimate written) and the
# dropped frames to benches/results/online-latency.csv:
#
#   paper-rough 640×480 10 Hz, santis 640×480 10 Hz, paper-rough 640×480 30 Hz,
#   paper-rough 4000×2250 1 Hz, and a 2-hour replay (the paper-rough 10 Hz flight
#   repeated, played at 10× with a 200-frame ring buffer) for the memory over time
#   (benches/results/online-rss.csv: VmRSS every second).
#
# Usage: bash benches/online_latency.sh           (the full set; run on a quiet machine)
#        bash benches/online_latency.sh --tiny    (a few seconds of each, to check it runs)
# Env: LOOP_TO / SPEED (the long replay's length in s and speed-up, default 7200 and 10),
# VTRN (the binary, default target/release/vtrn), VTRN_DATA_DIR (for Säntis;
# without it that case is skipped, and said so), BACKEND (default cpu).
set -euo pipefail
cd "$(dirname "$0")/.."
VTRN=${VTRN:-target/release/vtrn}
BACKEND=${BACKEND:-cpu}
TINY=0
[[ "${1:-}" == "--tiny" ]] && TINY=1
[[ -x "$VTRN" ]] || cargo build --release
WORK=${WORK:-target/online-latency}
mkdir -p "$WORK" benches/results
if (( TINY )); then
  RESULTS="$WORK/online-latency-tiny.csv"; RSS="$WORK/online-rss-tiny.csv"
else
  RESULTS=benches/results/online-latency.csv; RSS=benches/results/online-rss.csv
fi
rm -f "$RESULTS"

# case name, scenario, width, height, rate (Hz), duration (s) [full; tiny]
run_case() {
  local name=$1 scn=$2 w=$3 h=$4 hz=$5 dur=$6 tiny_dur=$7
  (( TINY )) && dur=$tiny_dur
  local dir="$WORK/$name"
  rm -rf "$dir"; mkdir -p "$dir"
  python3 benches/online_player.py scenario "$scn" "$dir/scenario.toml" \
    --width "$w" --height "$h" --rate "$hz" --duration "$dur"
  "$VTRN" simulate "$dir/scenario.toml" --seed 1 --out "$dir/log.csv" --frames "$dir/frames" > "$dir/simulate.txt"
  python3 benches/online_player.py play "$dir" --vtrn "$VTRN" --out "$dir/run" \
    --case "$name" --results "$RESULTS" -- --backend "$BACKEND" --ahrs-sigma-deg 0.01
}

run_case paper-rough-640x480-10hz scenarios/paper-rough-render.toml 640 480 10 60 2
if [[ -n "${VTRN_DATA_DIR:-}" && -f "${VTRN_DATA_DIR}/N47E009.hgt" ]]; then
  run_case santis-640x480-10hz scenarios/santis-rough-render.toml 640 480 10 60 2
else
  echo "santis-640x480-10hz: skipped (VTRN_DATA_DIR has no N47E009.hgt)" >&2
fi
run_case paper-rough-640x480-30hz scenarios/paper-rough-render.toml 640 480 30 30 1
run_case paper-rough-4000x2250-1hz scenarios/paper-rough-render.toml 4000 2250 1 30 3

# Memory over a long flight: the 10 Hz flight repeated to 2 hours, at 10× speed.
long=$WORK/paper-rough-640x480-10hz
loop_to=${LOOP_TO:-7200}; speed=${SPEED:-10}
(( TINY )) && { loop_to=20; speed=5; }
python3 benches/online_player.py play "$long" --vtrn "$VTRN" --out "$WORK/long" \
  --speed "$speed" --loop-to "$loop_to" --keep-files 200 \
  --case "replay-${loop_to}s-at-${speed}x" --results "$RESULTS" \
  -- --backend "$BACKEND" --ahrs-sigma-deg 0.01
cp "$WORK/long/rss.csv" "$RSS"
echo "wrote $RESULTS and $RSS"
column -s, -t < "$RESULTS"
