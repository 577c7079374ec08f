#!/usr/bin/env bash
# A study in one process against the same study as shards through the Dask driver:
# wall-clock time of each and a check that both give the same sweep.csv.
#
#   bash scripts/sweep-scaling.sh [RUNS] [SHARDS] [WORKERS] [STUDY]
#
# Defaults: studies/scale-16.toml's 1000 runs per cell (16 cells), 8 shards per cell,
# 2 Dask workers of one thread each (the shard processes run --jobs 1, so the workers
# use the cores as the single process's threads do). Needs a release build and
# `pip install dask distributed`. Run it on a quiet machine: a loaded one times the
# neighbours, not vtrn.
set -euo pipefail
cd "$(dirname "$0")/.."
runs=${1:-} shards=${2:-8} workers=${3:-2} study=${4:-studies/scale-16.toml}
vtrn=target/release/vtrn
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
r=(); [ -n "$runs" ] && r=(--runs "$runs")
t0=$(date +%s.%N)
"$vtrn" sweep "$study" "${r[@]}" --backend cpu --jobs "$workers" --out "$tmp/single" >/dev/null
t1=$(date +%s.%N)
python3 scripts/sweep_dask.py "$study" "${r[@]}" --shards "$shards" --workers "$workers" \
  --out "$tmp/dask" -- --backend cpu --jobs 1 >/dev/null 2>"$tmp/dask.err"
t2=$(date +%s.%N)
cmp "$tmp/single/sweep.csv" "$tmp/dask/merged/sweep.csv"
python3 - "$t0" "$t1" "$t2" "$study" "${runs:-study}" "$shards" "$workers" <<'PY'
import sys
t0, t1, t2 = map(float, sys.argv[1:4])
study, runs, shards, workers = sys.argv[4:8]
print(f"{study} (runs per cell: {runs}): single process {t1 - t0:.1f} s; "
      f"{shards} shards per cell on {workers} Dask workers {t2 - t1:.1f} s "
      f"(cluster start and merge included); sweep.csv identical")
PY
