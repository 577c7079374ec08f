#!/usr/bin/env bash
# The criterion benches that BENCHMARKS.md quotes (image front end, camera rendering,
# homography VO), on one core (RAYON_NUM_THREADS=1), their medians collected into
#   benches/results/criterion.csv           bench, id, median_ms, lower_ms, upper_ms
#                                           (criterion's 95 % interval of the median)
#   benches/results/criterion.machine.txt   the machine (benches/machine.sh)
#
#   bash benches/criterion.sh                      # frontend render homography; ~10 min
#   BENCHES="homography" bash benches/criterion.sh # a subset
# The Brighton case of the front end needs $VTRN_DATA_DIR (it is skipped without it).
set -euo pipefail
cd "$(dirname "$0")/.."
BENCHES=${BENCHES:-"frontend render homography"}
OUT=${OUT:-benches/results}
mkdir -p "$OUT"
bash benches/machine.sh > "$OUT/criterion.machine.txt"
csv="$OUT/criterion.csv"
echo "bench,id,median_ms,lower_ms,upper_ms" > "$csv"
for b in $BENCHES; do
  rm -rf target/criterion
  RAYON_NUM_THREADS=1 cargo bench -q --bench "$b" > /dev/null
  # Each benchmark's folder holds new/benchmark.json (its full id) and
  # new/estimates.json (nanoseconds).
  python3 - "$b" >> "$csv" <<'PY'
import json, pathlib, sys
for est in sorted(pathlib.Path("target/criterion").glob("**/new/estimates.json")):
    meta = json.loads((est.parent / "benchmark.json").read_text())
    m = json.loads(est.read_text())["median"]
    ci = m["confidence_interval"]
    print(",".join([sys.argv[1], meta["full_id"].replace(",", ";"),
                    "%.4f" % (m["point_estimate"] / 1e6), "%.4f" % (ci["lower_bound"] / 1e6),
                    "%.4f" % (ci["upper_bound"] / 1e6)]))
PY
  echo "$b done" >&2
done
column -s, -t "$csv"
