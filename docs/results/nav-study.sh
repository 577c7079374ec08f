#!/usr/bin/env bash
# Frames from disk through `vtrn nav` against the simulator's in-memory rendered run of
# the same seeds, and against `vtrn vo --rotation-from-attitude` → `vtrn replay`:
#   bash docs/results/nav-study.sh [SEEDS] [OUT]      (default 20 seeds, out/nav-study)
# Writes OUT/runs.csv (one row per scenario, seed and path) and prints the summary
# (python3 docs/results/nav_study.py OUT/runs.csv). CPU backend.
set -euo pipefail
cd "$(dirname "$0")/../.."
SEEDS=${1:-20}
OUT=${2:-out/nav-study}
VTRN=${VTRN:-target/release/vtrn}
mkdir -p "$OUT"
echo "scenario,seed,path,file" > "$OUT/runs.csv"
for scn in paper-rough-render santis-rough-render; do
  sigma=$(sed -n 's/^ahrs_sigma_deg *= *\([0-9.e-]*\).*/\1/p' scenarios/$scn.toml)
  for seed in $(seq 1 "$SEEDS"); do
    d="$OUT/$scn-$seed"
    rm -rf "$d"; mkdir -p "$d"
    "$VTRN" simulate scenarios/$scn.toml --seed "$seed" --out "$d/log.csv" --frames "$d/frames" > /dev/null
    "$VTRN" nav --dem "$d/log.dem.tif" --camera "$d/log.camera.toml" --config "$d/log.filter.toml" \
      --frames "$d/frames" --telemetry "$d/log.telemetry.csv" --ahrs-sigma-deg "$sigma" \
      --backend cpu --out "$d/nav.csv" > /dev/null
    "$VTRN" run scenarios/$scn.toml --seed "$seed" --backend cpu --out "$d/run" > /dev/null
    "$VTRN" vo --frames "$d/frames" --camera "$d/log.camera.toml" --poses "$d/log.poses.csv" \
      --rotation-from-attitude --out "$d/vo.csv" --log "$d/vo-log.csv" > /dev/null
    "$VTRN" replay --dem "$d/log.dem.tif" --log "$d/vo-log.csv" --config "$d/log.filter.toml" \
      --backend cpu --out "$d/vo-est.csv" > /dev/null
    rm -rf "$d/frames"/*.png
    echo "$scn,$seed,nav,$d/nav.csv" >> "$OUT/runs.csv"
    echo "$scn,$seed,memory,$d/run/flight.csv" >> "$OUT/runs.csv"
    echo "$scn,$seed,vo-replay,$d/vo-est.csv" >> "$OUT/runs.csv"
    echo "$scn seed $seed done" >&2
  done
done
python3 docs/results/nav_study.py "$OUT/runs.csv"
