#!/usr/bin/env bash
# Grid-size scaling of one filter step, each stage beside this machine's memory bound:
# vtrn's CPU backend (`vtrn bench --json`: times, bytes moved, the STREAM-like
# bandwidth probe, bound and ratio per stage), its GPU backend (when an adapter
# exists; on a software adapter only up to 1024²; no bound), the numpy/scipy step
# (benches/numpy_step.py), and the Monte Carlo's own step (`vtrn bench --scenario`).
# Writes, in benches/results/:
#   scaling.csv            one row per backend and grid
#   scaling.svg            time vs cells (`cargo run --release --example scaling_plot`)
#   mc-step.csv            the paper-rough Monte Carlo's step, per stage
#   scaling.machine.txt    the machine (benches/machine.sh)
#
#   bash benches/scaling.sh          # needs python3 with numpy and scipy; ~3 min quiet
#   GRIDS="64 128" bash benches/scaling.sh   # a subset (a quick check); the default
#                                            # is 64 128 256 512 1024 2048 4096
set -euo pipefail
cd "$(dirname "$0")/.."
GRIDS=${GRIDS:-"64 128 256 512 1024 2048 4096"}
OUT=${OUT:-benches/results}
cargo build --release -q --bin vtrn --example scaling_plot
mkdir -p "$OUT"
bash benches/machine.sh > "$OUT/scaling.machine.txt"
csv="$OUT/scaling.csv"
stages="update predict estimate step fused"
{
  printf 'backend,adapter,grid,cells,ms_per_step,update_ms,predict_ms,estimate_ms,fused_ms,copy_gbs,scale_gbs,read_gbs'
  for s in $stages; do printf ',%s_mbytes,%s_bound_ms,%s_ratio' "$s" "$s" "$s"; done
  echo
} > "$csv"
# One CSV row from `vtrn bench --json` or numpy_step.py (the bound columns empty when
# absent: GPU and numpy rows).
row() { python3 -c '
import json, sys
j = json.loads(sys.stdin.read()); s = j["stages"]; bw = j.get("bandwidth") or {}; b = j.get("bound") or {}
f = lambda v: "" if v is None else str(v)
out = [j["backend"], j.get("adapter", "").replace(",", ";"), j["grid"], j.get("cells_per_side", j["grid"]) ** 2,
       j["ms_per_step"], s["update"], s["predict"], s["estimate"], f(j.get("ms_per_fused_step")),
       f(bw.get("copy_gbs")), f(bw.get("scale_gbs")), f(bw.get("read_gbs"))]
for st in "update predict estimate step fused".split():
    x = b.get(st) or {}
    out += [f(x.get("mbytes")), f(x.get("bound_ms")), f(x.get("ratio"))]
print(",".join(str(v) for v in out))'; }
steps() { if [ "$1" -le 256 ]; then echo 40; elif [ "$1" -le 1024 ]; then echo 15; else echo 5; fi; }
# The CPU rows and numpy first, then the GPU rows: a software adapter's worker
# threads linger for a moment after a run and would slow the next CPU row.
for n in $GRIDS; do
  # Each measurement runs alone: its JSON is parsed after it ends (a pipe would start
  # the parser's interpreter during the timed steps).
  j=$(./target/release/vtrn bench --grid "$n" --steps "$(steps "$n")" --backend cpu --json)
  echo "$j" | row >> "$csv"
  # numpy/scipy is single-threaded for these operations; unset the OpenBLAS
  # overrides of this environment for it (they only slow numpy down).
  if j=$(env -u OPENBLAS_CORETYPE -u OPENBLAS_L2_SIZE python3 benches/numpy_step.py "$n" "$(steps "$n")"); then
    echo "$j" | row >> "$csv"
  fi
  echo "grid $n done (cpu, numpy)" >&2
done
if ./target/release/vtrn devices --json 2>/dev/null | grep -q '"name"'; then
  soft=$(./target/release/vtrn devices --json | grep -c '"device_type": "cpu"' || true)
  for n in $GRIDS; do
    if [ "$n" -le 1024 ] || [ "$soft" = 0 ]; then
      if j=$(./target/release/vtrn bench --grid "$n" --steps "$(steps "$n")" --backend gpu --json 2>/dev/null); then
        echo "$j" | row >> "$csv"
      fi
      echo "grid $n done (gpu)" >&2
    fi
  done
fi
# The Monte Carlo's step: run 0 of seed 1 of paper-rough, per stage per step.
mc="$OUT/mc-step.csv"
echo "scenario,seed,steps,mean_cells,regrids,stage,ms_per_step,mbytes,bound_ms,ratio,copy_gbs,scale_gbs,read_gbs" > "$mc"
./target/release/vtrn bench --scenario paper-rough --seed 1 --json | python3 -c '
import json, sys
j = json.loads(sys.stdin.read()); bw = j["bandwidth"]
f = lambda v: "" if v is None else str(v)
for st in "predict update estimate regrid step".split():
    b = j["bound"][st]
    print(",".join(str(v) for v in [j["scenario"], j["seed"], j["steps"], j["mean_cells"], j["regrids"], st,
          b["ms"], b["mbytes"], b["bound_ms"], f(b["ratio"]), bw["copy_gbs"], bw["scale_gbs"], bw["read_gbs"]]))' >> "$mc"
cargo run --release -q --example scaling_plot -- "$csv" "$OUT/scaling.svg"
column -s, -t "$csv"
column -s, -t "$mc"
