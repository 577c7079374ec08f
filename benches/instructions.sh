#!/usr/bin/env bash
# Instruction counts (valgrind's callgrind, repeatable on a loaded machine, unlike wall
# times) of a small Monte Carlo, `vtrn montecarlo scenarios/paper-rough.toml --runs 4 --seed 1
# --backend cpu --jobs 1`, for each binary given, total and inclusive per part:
#   benches/results/instructions.csv           label, total and per-part instructions
#   benches/results/instructions.machine.txt   the machine (benches/machine.sh)
#
#   bash benches/instructions.sh before=/path/to/old/vtrn after=target/release/vtrn
#   bash benches/instructions.sh                 # just target/release/vtrn, as "current"
# Build an older revision for the "before" in a worktree (`git worktree add`). Needs
# valgrind; ~1-2 min per binary.
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${OUT:-benches/results}
mkdir -p "$OUT"
bash benches/machine.sh > "$OUT/instructions.machine.txt"
[ $# -gt 0 ] || set -- "current=target/release/vtrn"
csv="$OUT/instructions.csv"
parts="flight::simulate measure_displacement_with_terrain World::observe_pair Filter<B>::step CpuBackend>::regrid CpuBackend>::predict CpuBackend>::update CpuBackend>::estimate"
{ printf 'label,total'; for p in $parts; do printf ',%s' "$(echo "$p" | tr -c 'a-zA-Z_\n' '_' | sed 's/__*/_/g')"; done; echo; } > "$csv"
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
for arg in "$@"; do
  label=${arg%%=*}; bin=${arg#*=}
  valgrind --tool=callgrind --callgrind-out-file="$tmp/$label.cg" "$bin" montecarlo scenarios/paper-rough.toml \
    --runs 4 --seed 1 --backend cpu --jobs 1 --out "$tmp/$label" > /dev/null 2>&1
  callgrind_annotate --inclusive=yes --threshold=100 "$tmp/$label.cg" > "$tmp/$label.txt" 2> /dev/null
  python3 - "$label" "$tmp/$label.txt" $parts >> "$csv" <<'PY'
import re, sys
label, path, parts = sys.argv[1], sys.argv[2], sys.argv[3:]
lines = open(path).read().splitlines()
total = next(l for l in lines if "PROGRAM TOTALS" in l).split()[0].replace(",", "")
row = [label, total]
for p in parts:
    # The largest inclusive count of a line naming the function: its own line, or
    # where it is inlined into its caller, the caller's lines attributed to it.
    hits = [int(l.split()[0].replace(",", "")) for l in lines
            if re.search(re.escape(p) + r"(?:'\d+)?(?: \[|$)", l.strip())]
    row.append(str(max(hits)) if hits else "")
print(",".join(row))
PY
  echo "$label done" >&2
done
column -s, -t "$csv"
