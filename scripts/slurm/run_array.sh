#!/usr/bin/env bash
# Runs one shard of a protocol as a Slurm job-array task; N tasks run every cell once.
#
#   cargo build --release                       # once, on a login node
#   target/release/bench validate protocols/paper/city.toml --shards 8   # each task's expected
#                                               # core-minutes: set --time (below) above the largest
#   sbatch --array=1-8 scripts/slurm/run_array.sh protocols/paper/city.toml reports/paper-city
#   # when every task is done (or: sbatch --dependency=afterok:<jobid> ... aggregate):
#   target/release/bench aggregate reports/paper-city/shard-* --out reports/paper-city/all
#
# Task i of N runs the i-th of N parts of the cells (`bench run --shard i/N`), dealt out
# by the cost priors so that the parts take about the same time (run.toml's shard_cells
# lists them), in <out>/shard-<i>; a requeued or restarted task resumes where its
# checkpoint left off, with the cells it started with.
# `bench aggregate` merges the shards into the CSVs of the unsharded run and reports on
# them. Any batch scheduler works the same way: set SLURM_ARRAY_TASK_ID (1-based) and
# SHARDS yourself.
#SBATCH --job-name=lifelong-bench
#SBATCH --cpus-per-task=4
#SBATCH --mem=16G
#SBATCH --time=24:00:00
#SBATCH --output=slurm-%x-%A_%a.out
set -euo pipefail

PROTOCOL=${1:?usage: run_array.sh <protocol.toml> [out-dir]}
OUT=${2:-reports/$(basename "$PROTOCOL" .toml)-array}
I=${SLURM_ARRAY_TASK_ID:?not a job-array task: set SLURM_ARRAY_TASK_ID (1-based)}
# Newer Slurm sets SLURM_ARRAY_TASK_COUNT; SHARDS overrides it (and serves other schedulers).
N=${SHARDS:-${SLURM_ARRAY_TASK_COUNT:-${SLURM_ARRAY_TASK_MAX:?set SHARDS to the number of tasks}}}
BENCH=${BENCH:-target/release/bench}
# The learners' kernels use as many threads as the task was given.
export RAYON_NUM_THREADS=${SLURM_CPUS_PER_TASK:-${RAYON_NUM_THREADS:-1}}

DIR="$OUT/shard-$I"
RESUME=()
if [[ -f "$DIR/run.toml" ]]; then
  RESUME=(--resume)
fi
mkdir -p "$OUT"
exec "$BENCH" run "$PROTOCOL" --shard "$I/$N" --out "$DIR" --quiet "${RESUME[@]}"
