#!/usr/bin/env bash
# A batch job: the whole experiment as one Slurm job (sbatch examples/batch_job.sh OUT_DIR).
# Progress goes to stderr; when stderr is a file, vslearn writes a plain line at most every
# 30 s (stage, done/total, rate, time left) instead of a bar, so the log shows a live job.
# Rerunning the job after a failure or a time limit keeps the finished steps.
#SBATCH --job-name=vslearn
#SBATCH --cpus-per-task=8
#SBATCH --mem=8G
#SBATCH --time=04:00:00
#SBATCH --output=vslearn-%j.out
#SBATCH --error=vslearn-%j.err
set -euo pipefail
out=${1:-paper_run}
# the stages that fan out use every core the job was given
vslearn pipeline --out "$out" --budget paper --workers "${SLURM_CPUS_PER_TASK:-2}"
# on a Dask cluster instead (pip install 'vslearn[dask]'; a scheduler already running):
#   vslearn pipeline --out "$out" --budget paper --executor dask --scheduler tcp://HOST:8786
