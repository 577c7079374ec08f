#!/usr/bin/env bash
# Prints the machine a benchmark ran on, for the file stored beside its results:
# date, git revision, CPU model, cores, caches (lscpu), memory, OS, rustc, load.
#   bash benches/machine.sh > benches/results/NAME.machine.txt
set -uo pipefail
cd "$(dirname "$0")/.."
echo "date: $(date -u +%Y-%m-%dT%H:%M:%SZ)"
echo "git: $(git rev-parse --short HEAD 2>/dev/null || echo unknown)$(git diff --quiet 2>/dev/null || echo ' (with uncommitted changes)')"
if command -v lscpu > /dev/null; then
  lscpu | grep -E '^(Model name|CPU\(s\)|Thread\(s\) per core|Core\(s\) per socket|Socket\(s\)|L1d|L2|L3|Flags)' \
    | sed -E 's/^(Flags:).*/SIMD flags among avx2, avx512f, fma: '"$(lscpu | grep -oE '\b(avx2|avx512f|fma)\b' | sort -u | tr '\n' ' ')"'/'
fi
grep -E '^MemTotal' /proc/meminfo 2>/dev/null
echo "os: $(uname -sr)"
echo "rustc: $(rustc --version 2>/dev/null || echo unknown)"
echo "load average at start: $(cut -d' ' -f1-3 /proc/loadavg 2>/dev/null)"
