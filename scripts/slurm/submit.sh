#!/usr/bin/env bash
# Submits a vtrn study to Slurm: one job array of cells × shards (shard.sbatch), then a
# merge job (merge.sbatch) that runs once every array task has succeeded.
#
#   scripts/slurm/submit.sh STUDY.toml OUT [SHARDS] [RUNS]
#
# SHARDS: shards per cell (default: the study's `shards`); RUNS: runs per cell
# (default: the study's `runs`). OUT must be on a file system every node sees, and so
# must $VTRN (default: target/release/vtrn of this checkout) and $VTRN_DATA_DIR when
# the study reads DEM files. Shard outputs go to OUT/shards/cell-I/shard-K, the merged
# table and plots to OUT/merged. Extra sbatch options (partition, account) go in
# ${SBATCH_OPTS:-}; $MAX_PARALLEL caps the array tasks running at once (default 64).
#
# A shard writes its directory atomically (a hidden temporary, renamed at the end), so
# a task that fails or is killed leaves nothing the merge accepts; rerun the failed
# indices (sacct -j JOB --format=JobID,State | grep -v COMPLETED) with
#   sbatch --array=I,J,… … scripts/slurm/shard.sbatch   (same exports as below)
# and then the merge job; reruns give the same bytes.
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
study=$1 out=$2 shards=${3:-} runs=${4:-}
VTRN=${VTRN:-$here/../../target/release/vtrn}
list=("$VTRN" sweep "$study" --list --out "$out/shards")
[ -n "$shards" ] && list+=(--shards "$shards")
[ -n "$runs" ] && list+=(--runs "$runs")
listing=$("${list[@]}")
cells=$(grep -c '^cell ' <<<"$listing")
per_cell=$(( $(grep -c '^  vtrn sweep ' <<<"$listing") / cells ))
tasks=$(( cells * per_cell ))
echo "$study: $cells cells × $per_cell shards = $tasks array tasks"
export VTRN STUDY="$study" OUT="$out" SHARDS="$per_cell" RUNS="$runs"
mkdir -p "$out/logs"
# shellcheck disable=SC2086
job=$(sbatch --parsable ${SBATCH_OPTS:-} --export=ALL --output="$out/logs/shard-%A_%a.log" \
  --array="0-$((tasks - 1))%${MAX_PARALLEL:-64}" "$here/shard.sbatch")
# shellcheck disable=SC2086
merge=$(sbatch --parsable ${SBATCH_OPTS:-} --export=ALL --output="$out/logs/merge-%j.log" \
  --dependency="afterok:$job" "$here/merge.sbatch")
echo "array job $job, merge job $merge (after every task succeeds)"
