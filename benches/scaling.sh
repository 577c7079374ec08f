#!/usr/bin/env bash
# Grid-size scaling of one filter step: vtrn's CPU backend, its GPU backend (when an
# adapter exists; on a software adapter only up to 1024²), and the numpy/scipy step
# (benches/numpy_step.py), side by side on this machine. Writes
# benches/results/scaling.csv and, via `cargo run --release --example scaling_plot`,
# benches/results/scaling.svg.
#
#   bash benches/scaling.sh            # needs: python3 with numpy and scipy
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release -q --bin vtrn --example scaling_plot
out=benches/results
mkdir -p "$out"
csv="$out/scaling.csv"
echo "backend,adapter,grid,cells,ms_per_step,update_ms,predict_ms,estimate_ms" > "$csv"
row() { python3 -c 'import json,sys; j=json.loads(sys.stdin.read()); s=j["stages"]; print(",".join(str(x) for x in [j["backend"], j.get("adapter","").replace(",",";"), j["grid"], j["grid"]**2, j["ms_per_step"], s["update"], s["predict"], s["estimate"]]))'; }
steps() { if [ "$1" -le 256 ]; then echo 40; elif [ "$1" -le 1024 ]; then echo 15; else echo 5; fi; }
# The CPU rows and numpy first, then the GPU rows: a software adapter's worker
# threads linger for a moment after a run and would slow the next CPU row.
for n in 64 128 256 512 1024 2048 4096; do
  # Each measurement runs alone: its JSON is parsed after it ends (a pipe would start
  # the parser's interpreter during the timed steps).
  j=$(./target/release/vtrn bench --grid "$n" --steps "$(steps "$n")" --backend cpu --json)
  echo "$j" | row >> "$csv"
  # numpy/scipy is single-threaded for these operations; unset the OpenBLAS
  # overrides of this environment for it (they only slow numpy down).
  j=$(env -u OPENBLAS_CORETYPE -u OPENBLAS_L2_SIZE python3 benches/numpy_step.py "$n" "$(steps "$n")")
  echo "$j" | row >> "$csv"
  echo "grid $n done (cpu, numpy)" >&2
done
if ./target/release/vtrn devices --json 2>/dev/null | grep -q '"name"'; then
  soft=$(./target/release/vtrn devices --json | grep -c '"device_type": "cpu"' || true)
  for n in 64 128 256 512 1024 2048 4096; do
    if [ "$n" -le 1024 ] || [ "$soft" = 0 ]; then
      if j=$(./target/release/vtrn bench --grid "$n" --steps "$(steps "$n")" --backend gpu --json 2>/dev/null); then
        echo "$j" | row >> "$csv"
      fi
      echo "grid $n done (gpu)" >&2
    fi
  done
fi
cargo run --release -q --example scaling_plot -- "$csv" "$out/scaling.svg"
column -s, -t "$csv"
