#!/usr/bin/env bash
# Does a change move the Monte Carlo's results? Runs `vtrn montecarlo
# scenarios/paper-rough.toml --runs RUNS --seed 1 --backend cpu` with two binaries and
# compares every number of the two summary.json files, and the sha256 of every output:
#   benches/results/summary-diff-RUNS.csv   field, before, after, relative change
#                                           ("sha256 FILE" rows: same / differs)
#
#   bash benches/summary-diff.sh BEFORE_BIN AFTER_BIN [RUNS]    # default 50 runs
#   bash benches/summary-diff.sh --dirs BEFORE_DIR AFTER_DIR RUNS   # compare two runs' outputs
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${OUT:-benches/results}
mkdir -p "$OUT"
if [ "${1:-}" = "--dirs" ]; then
  a=$2; b=$3; runs=$4
else
  runs=${3:-50}
  tmp=$(mktemp -d)
  trap 'rm -rf "$tmp"' EXIT
  a=$tmp/before; b=$tmp/after
  "$1" montecarlo scenarios/paper-rough.toml --runs "$runs" --seed 1 --backend cpu --out "$a" > /dev/null 2>&1
  "$2" montecarlo scenarios/paper-rough.toml --runs "$runs" --seed 1 --backend cpu --out "$b" > /dev/null 2>&1
fi
python3 - "$a" "$b" > "$OUT/summary-diff-$runs.csv" <<'PY'
import hashlib, json, pathlib, sys
a, b = map(pathlib.Path, sys.argv[1:3])
print("field,before,after,relative")
def walk(x, y, p):
    if isinstance(x, dict):
        for k in x:
            walk(x[k], y.get(k) if isinstance(y, dict) else None, f"{p}.{k}" if p else k)
    elif isinstance(x, list):
        for i, (u, v) in enumerate(zip(x, y or [])):
            walk(u, v, f"{p}[{i}]")
    elif isinstance(x, (int, float)) and not isinstance(x, bool) and isinstance(y, (int, float)):
        rel = (y - x) / abs(x) if x else (0.0 if y == x else float("inf"))
        print(f"{p},{x!r},{y!r},{rel:.3e}")
walk(json.loads((a / "summary.json").read_text()), json.loads((b / "summary.json").read_text()), "")
for f in sorted(a.iterdir()):
    h = lambda q: hashlib.sha256(q.read_bytes()).hexdigest()
    g = b / f.name
    print(f"sha256 {f.name},,,{'same' if g.exists() and h(f) == h(g) else 'differs'}")
PY
cat "$OUT/summary-diff-$runs.csv" | grep -v ",0.000e+00$" || true
