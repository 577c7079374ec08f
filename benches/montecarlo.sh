#!/usr/bin/env bash
# Wall time and profile of the Monte Carlo: `vtrn montecarlo SCENARIO --runs RUNS
# --seed 1 --profile` on the CPU backend (all cores) and, when a GPU adapter exists,
# on the GPU backend (its default batch), timed by this script. Appends nothing: writes
#   benches/results/montecarlo.csv           one row per scenario and backend: wall
#                                            seconds, the profile's thread ms per run
#                                            (simulation, predict, update, estimate,
#                                            re-grid, PCRB, all) and the TRN summary
#   benches/results/montecarlo.machine.txt   the machine (benches/machine.sh)
#
#   bash benches/montecarlo.sh [RUNS]        # default 1000; ~25-50 s per CPU scenario
#   SCENARIOS="paper-rough" BACKENDS="cpu" bash benches/montecarlo.sh 4   # a quick check
set -euo pipefail
cd "$(dirname "$0")/.."
RUNS=${1:-1000}
SCENARIOS=${SCENARIOS:-"paper-rough"}
OUT=${OUT:-benches/results}
VTRN=${VTRN:-target/release/vtrn}
cargo build --release -q --bin vtrn
mkdir -p "$OUT"
bash benches/machine.sh > "$OUT/montecarlo.machine.txt"
if [ -z "${BACKENDS:-}" ]; then
  BACKENDS=cpu
  if "$VTRN" devices --json 2>/dev/null | grep -q '"name"'; then BACKENDS="cpu gpu"; fi
fi
csv="$OUT/montecarlo.csv"
echo "scenario,backend,runs,seed,wall_s,simulation_ms,predict_ms,update_ms,estimate_ms,regrid_ms,pcrb_ms,all_ms,trn_rms_m,trn_cep_m,trn_r95_m,trn_mean_nees,vo_failure_rate" > "$csv"
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
for scn in $SCENARIOS; do
  for be in $BACKENDS; do
    t0=$(date +%s.%N)
    "$VTRN" montecarlo "$scn" --runs "$RUNS" --seed 1 --backend "$be" --profile --out "$tmp/$scn-$be" \
      > "$tmp/$scn-$be.txt" 2> /dev/null
    t1=$(date +%s.%N)
    python3 - "$scn" "$be" "$RUNS" "$t0" "$t1" "$tmp/$scn-$be.txt" "$tmp/$scn-$be/summary.json" >> "$csv" <<'PY'
import json, re, sys
scn, be, runs, t0, t1, txt, summ = sys.argv[1:]
text = open(txt).read()
def ms(label):
    m = re.search(re.escape(label) + r"[^\n]*?\s([0-9.]+) ms", text)
    return m.group(1) if m else ""
allm = re.search(r"thread time\): ([0-9.]+) ms", text)
j = json.load(open(summ)); t = j["methods"]["trn"]
row = [scn, be, runs, 1, "%.2f" % (float(t1) - float(t0)),
       ms("simulation (truth"), ms("filter: predict"), ms("filter: update"), ms("filter: estimate"),
       ms("filter: re-grid"), ms("PCRB (both bounds)"), allm.group(1) if allm else "",
       t["rms_m"], t["cep_m"], t["r95_m"], j["trn_mean_nees"], j["vo_failure_rate"]]
print(",".join(str(v) for v in row))
PY
    echo "$scn $be done" >&2
  done
done
column -s, -t "$csv"
