#!/usr/bin/env bash
# A table's runs as a Slurm job array: one array task per line of a sweep plan.
#
#   commnet sweep plan table2 --out plan.jsonl
#   sbatch --array=0-$(( $(grep -c . plan.jsonl) - 1 )) scripts/slurm-sweep.sh plan.jsonl
#
# Each task trains and evaluates its line into RECORDS (default: docs/results/runs under the
# submission folder, which must be on a file system every node sees; otherwise give each node
# a folder of its own and copy the run folders together afterwards). A task that is requeued
# or run again resumes its run from the last checkpoint, and one whose run is finished only
# checks its evaluation. When the array is done:
#
#   commnet reproduce table2 --from docs/results/runs
#
# Options below are defaults; override them on the sbatch command line.
#SBATCH --job-name=commnet-sweep
#SBATCH --cpus-per-task=2
#SBATCH --mem=2G
#SBATCH --time=12:00:00
#SBATCH --requeue
#SBATCH --output=slurm-%A_%a.out

set -euo pipefail

PLAN="${1:?usage: sbatch --array=0-N scripts/slurm-sweep.sh PLAN [RECORDS]}"
RECORDS="${2:-docs/results/runs}"
COMMNET="${COMMNET:-commnet}"
: "${SLURM_ARRAY_TASK_ID:?run this script as a Slurm array job (sbatch --array=...)}"

exec "$COMMNET" --dir "$RECORDS" sweep run "$PLAN" \
    --index "$SLURM_ARRAY_TASK_ID" --threads "${SLURM_CPUS_PER_TASK:-2}"
