#!/bin/bash
# Altimetry faults study (issue 27): for paper-rough and santis-rough, the same seeded
# runs (1) without faults, (2) with a 30 m offset drifting 0.05 m/s and 5 % of the
# readings 10–40 m short (and, for reference, (1) through the robust filter), filtered with [altimeter] offset_sigma = 50, offset_walk = 0.1,
# outlier_probability = 0.05 (scenarios/*-faults.toml), and (3) the faulty runs through
# today's filter (--nominal: [filter.altimeter] at its default). Also swabia-gentle
# (fault-free) for the integrity monitor on the runs that lock onto a wrong track.
# CPU backend; one CSV row per case (columns: examples/faults_study.rs).
#
#   docs/results/faults-study.sh [RUNS] [OUT.csv]      (default 1000 runs,
#                                                        docs/results/faults-study.csv)
# Needs VTRN_DATA_DIR (or ../shared/data) for santis-rough's SRTM tile.
set -euo pipefail
cd "$(dirname "$0")/../.."
RUNS=${1:-1000}
OUT=${2:-docs/results/faults-study.csv}
cargo build --release --example faults_study >/dev/null
BIN=target/release/examples/faults_study
TMP=$(mktemp)
first=--header
for s in paper-rough santis-rough; do
  F=scenarios/$s-faults.toml
  $BIN "$F" --runs "$RUNS" --label fault-free-nominal-filter --no-faults --nominal $first >> "$TMP"; first=
  $BIN "$F" --runs "$RUNS" --label fault-free-estimated --no-faults >> "$TMP"
  $BIN "$F" --runs "$RUNS" --label faults-estimated >> "$TMP"
  $BIN "$F" --runs "$RUNS" --label faults-nominal-filter --nominal >> "$TMP"
done
$BIN scenarios/swabia-gentle.toml --runs "$RUNS" --label fault-free >> "$TMP"
mv "$TMP" "$OUT"
cat "$OUT"
