#!/usr/bin/env bash
# A Slurm job array: 4 tasks each collect a quarter of the episodes, then one job merges them
# and identifies the models (sbatch examples/slurm_array.sh OUT_DIR submits both).
#
# --shard I/N counts I from 0, as SLURM_ARRAY_TASK_ID does with --array=0-3. Episode i is
# seeded from (seed, i) whatever the shard, so the merged folder is byte for byte what one
# `vslearn collect --episodes 200` writes.
set -euo pipefail
out=${1:-array_run}
shards=4

if [ -z "${SLURM_ARRAY_TASK_ID:-}" ] && [ -z "${VSLEARN_MERGE:-}" ]; then
  # on the login node: submit the array, then the merge once every task has succeeded
  array=$(sbatch --parsable --array=0-$((shards - 1)) --cpus-per-task=4 --time=01:00:00 \
    --job-name=vslearn-collect "$0" "$out")
  sbatch --dependency=afterok:"$array" --cpus-per-task=4 --time=01:00:00 \
    --job-name=vslearn-merge --export=ALL,VSLEARN_MERGE=1 "$0" "$out"
  exit 0
fi

if [ -n "${SLURM_ARRAY_TASK_ID:-}" ]; then
  # one array task: its shard in its own folder (a rerun keeps its finished episodes)
  vslearn collect --out "$out/parts/$SLURM_ARRAY_TASK_ID" --episodes 200 --scenario pass_shoot \
    --no-images --seed 0 --shard "$SLURM_ARRAY_TASK_ID/$shards" --workers "${SLURM_CPUS_PER_TASK:-1}"
  exit 0
fi

# the merge job: every shard's folder into one (a missing or incomplete shard is one line,
# exit 2), then the models; extract's table goes to identify through a pipe, no file between
vslearn merge "$out"/parts/* --out "$out/logs"
vslearn extract "$out/logs" --source features --out - --workers "${SLURM_CPUS_PER_TASK:-1}" |
  vslearn identify - --out "$out/models" --lmax 4 --nmax 6
