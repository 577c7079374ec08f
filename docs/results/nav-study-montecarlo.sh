#!/usr/bin/env bash
# The rendered Monte Carlo through the navigator (issue 25): RUNS runs (default 200) of
# each rendered scenario, every frame rendered in memory and flown through
# vtrn::nav::Navigator (the real-frame path of `vtrn nav`), next to the point model's
# same runs (the same fix, INS, altimeter and AHRS draws). Writes OUT/<scenario>/ and
# copies the summaries to docs/results/nav-study-montecarlo/; prints each summary's
# RMS, CEP, R95, NEES and VO failures and the mean time per run.
#
#   bash docs/results/nav-study-montecarlo.sh [RUNS] [JOBS]
# Run from the repository root; santis-rough needs N47E009.hgt ($VTRN_DATA_DIR). A
# rendered run is ~25 s of one core (121 frames: rendering ~150 ms, the navigator
# ~50 ms each); 200 runs of both scenarios take ~3 h on one core, ~1.5 h on two.
set -euo pipefail
cd "$(dirname "$0")/../.."
RUNS=${1:-200}
JOBS=${2:-0}
OUT=${OUT:-out/nav-study-montecarlo}
VTRN=${VTRN:-target/release/vtrn}
DOCS=${DOCS:-docs/results/nav-study-montecarlo}
mkdir -p "$OUT" "$DOCS"
for s in paper-rough santis-rough; do
  for model in render points; do
    scn="scenarios/$s.toml"; [ "$model" = render ] && scn="scenarios/$s-render.toml"
    d="$OUT/$s-$model"
    start=$(date +%s.%N)
    "$VTRN" montecarlo "$scn" --runs "$RUNS" --seed 1 --jobs "$JOBS" --backend cpu --out "$d" > "$d.txt"
    end=$(date +%s.%N)
    cp "$d/summary.json" "$DOCS/$s-$model-summary.json"
    python3 - "$d/summary.json" "$s-$model" "$start" "$end" <<'PY'
import json, sys
s = json.load(open(sys.argv[1]))
t, v = s["methods"]["trn"], s["methods"]["vision_only"]
wall = float(sys.argv[4]) - float(sys.argv[3])
print(f"{sys.argv[2]}: {s['runs']} runs, TRN RMS {t['rms_m']:.2f} m, CEP {t['cep_m']:.2f} m, "
      f"R95 {t['r95_m']:.2f} m, terminal mean {t['terminal_mean_m'][0]:.1f}, {t['terminal_mean_m'][1]:.1f} m, "
      f"NEES {s['trn_mean_nees']:.2f}, vision only RMS / CEP {v['rms_m']:.1f} / {v['cep_m']:.1f} m, "
      f"VO failure rate {100 * s['vo_failure_rate']:.2f} %, wall {wall:.0f} s ({wall / s['runs']:.1f} s a run)")
PY
  done
done
