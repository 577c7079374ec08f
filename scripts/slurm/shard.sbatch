#!/usr/bin/env bash
# One shard of one cell of a vtrn study (an array task of scripts/slurm/submit.sh):
# task T runs cell T / SHARDS, shard T % SHARDS + 1.
#
# Resources, measured on this project's 2-core development machine (CPU backend):
# a 120 s paper-rough run takes about 0.3 s of one core (simulation, filter and both
# PCRBs; `vtrn montecarlo --profile` prints it for any scenario), and a shard's
# process peaks at about 90 MB resident whatever its run count (a run's stored
# per-step errors are 8 kB at 121 steps). A 1000-run cell cut in 8 shards is
# 125 runs ≈ 40 core-seconds per shard; ask for 2 cores, 1 GB and 15 minutes (ample
# headroom for slower cores, DEM-file terrain and rendered-frame scenarios, which
# run ~15 s per run: size --time as runs/shard × time/run ÷ cores × 2).
#SBATCH --job-name=vtrn-shard
#SBATCH --cpus-per-task=2
#SBATCH --mem=1G
#SBATCH --time=00:15:00
set -euo pipefail
t=${SLURM_ARRAY_TASK_ID:?run as an array task (scripts/slurm/submit.sh)}
cell=$(( t / SHARDS )) k=$(( t % SHARDS + 1 ))
args=(sweep "$STUDY" --cell "$cell" --shard "$k/$SHARDS" --backend cpu
      --jobs "${SLURM_CPUS_PER_TASK:-1}" --out "$OUT/shards/cell-$cell/shard-$k")
[ -n "${RUNS:-}" ] && args+=(--runs "$RUNS")
exec "$VTRN" "${args[@]}"
