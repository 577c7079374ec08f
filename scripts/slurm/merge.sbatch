#!/usr/bin/env bash
# The merge job of scripts/slurm/submit.sh: every cell's shards into OUT/merged
# (sweep.csv, the plots, cells/cell-I/). One core; memory grows with the runs held per
# cell (about 8 kB per 121-step run: 1000 runs ≈ 8 MB), so 1 GB is plenty.
#SBATCH --job-name=vtrn-merge
#SBATCH --cpus-per-task=1
#SBATCH --mem=1G
#SBATCH --time=00:10:00
set -euo pipefail
exec "$VTRN" sweep merge "$OUT/shards" --out "$OUT/merged"
