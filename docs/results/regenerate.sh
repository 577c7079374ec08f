#!/usr/bin/env bash
# Regenerates the README's results: 1000-run Monte Carlo summaries and plots of every
# scenario in scenarios/, and the plots of one default flight.
#
#   bash docs/results/regenerate.sh [RUNS]      # default 1000; ~1.5 min per scenario on 2 cores
#
# Needs $VTRN_DATA_DIR (default ../shared/data) for the real-terrain scenarios.
set -euo pipefail
cd "$(dirname "$0")/../.."
runs=${1:-1000}
cargo build --release --quiet
vtrn=target/release/vtrn
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
for f in scenarios/*.toml; do
  name=$(basename "$f" .toml)
  # Rendered-frame scenarios take ~30 s of one core per run: docs/results/render/regenerate.sh
  # runs them (200 runs each).
  case $name in *-render) continue ;; esac
  "$vtrn" montecarlo "$f" --runs "$runs" --seed 1 --backend cpu --out "$tmp/$name" | tail -n +1
  cp "$tmp/$name/summary.json" "docs/results/$name-summary.json"
  case $name in
    paper-rough) cp "$tmp/$name/terminal_scatter.svg" "docs/results/$name-terminal.svg" ;;
  esac
  case $name in
    paper-rough|paper-smooth) cp "$tmp/$name/rms_vs_time.svg" "docs/results/$name-rms.svg" ;;
  esac
done
"$vtrn" run --backend cpu --out "$tmp/run"
cp "$tmp/run/map.svg" docs/results/run-map.svg
cp "$tmp/run/horizontal_error.svg" docs/results/run-horizontal-error.svg
