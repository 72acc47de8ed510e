#!/usr/bin/env bash
# cornerfarm workers as a Slurm job array: one `cornerfarm worker` per array task, each
# with the task's CPUs as game slots, until the coordinator's campaign is finished.
#
#   export CORNERFARM_CONNECT=tcp/lab-server:7447      # the coordinator (required)
#   sbatch --array=0-15 --cpus-per-task=2 deploy/slurm/cornerfarm-workers.sbatch
#
# Settings come from the environment sbatch passes on (--export=ALL, its default) or
# from an env file named by CORNERFARM_ENV_FILE (KEY=VALUE lines, as
# deploy/ansible/templates/worker.env.j2 writes them):
#   CORNERFARM_CONNECT      the coordinator's endpoint (required)
#   CORNERFARM_BIN          the cornerfarm command (default: cornerfarm on PATH), e.g. a
#                           shared venv's /shared/cornerfarm/venv/bin/cornerfarm
#   CORNERFARM_BACKEND      rcss (default) or synthetic
#   CORNERFARM_CAMPAIGN     the campaign file on a shared path: every job is checked
#                           against it (optional)
#   CORNERFARM_SLOTS        game slots (default: the task's CPUs, SLURM_CPUS_PER_TASK)
#   CORNERFARM_SPOOL_DIR    where results wait until acknowledged (default: the task's
#                           TMPDIR; a shared directory lets a re-run task deliver them)
#   CORNERFARM_WORKER_ARGS  more worker options (e.g. --cfg for user/password)
#   CORNERFARM_RCSSSERVER, CORNERFARM_HELIOS_DIR: rcssserver and helios-base, from a
#                           shared path or each node's own install
#
# To let a task finish its games: `scancel --batch --signal=TERM JOB_TASK` (SIGTERM to
# the worker alone: it drains, no new game, the running ones finish and are delivered,
# then it exits). The same happens 60 s before the time limit (--signal below). A plain
# `scancel` signals every process of the task: its games are cut short, reported failed
# and handed to other workers at once (a game whose report never comes goes when its
# lease runs out). Nothing is lost either way.
#SBATCH --job-name=cornerfarm-workers
#SBATCH --cpus-per-task=2
#SBATCH --output=cornerfarm-worker-%A_%a.log
#SBATCH --signal=B:TERM@60
set -euo pipefail

if [ -n "${CORNERFARM_ENV_FILE:-}" ]; then
    set -a
    # shellcheck disable=SC1090
    . "$CORNERFARM_ENV_FILE"
    set +a
fi
: "${CORNERFARM_CONNECT:?set CORNERFARM_CONNECT to the endpoint of the coordinator, e.g. tcp/lab-server:7447}"

task="${SLURM_ARRAY_JOB_ID:-${SLURM_JOB_ID:-local}}-${SLURM_ARRAY_TASK_ID:-0}"
slots="${CORNERFARM_SLOTS:-${SLURM_CPUS_PER_TASK:-1}}"
spool_dir="${CORNERFARM_SPOOL_DIR:-${TMPDIR:-/tmp}}"
mkdir -p "$spool_dir"
args=(worker --connect "$CORNERFARM_CONNECT" --backend "${CORNERFARM_BACKEND:-rcss}"
      --slots "$slots" --id "slurm-$task" --spool "$spool_dir/cornerfarm-slurm-$task.spool"
      --exit-when-done)
if [ -n "${CORNERFARM_CAMPAIGN:-}" ]; then
    args+=(--campaign "$CORNERFARM_CAMPAIGN")
fi
# shellcheck disable=SC2206
extra=(${CORNERFARM_WORKER_ARGS:-})
echo "cornerfarm worker slurm-$task on $(hostname): $slots slots, coordinator $CORNERFARM_CONNECT"
exec "${CORNERFARM_BIN:-cornerfarm}" "${args[@]}" "${extra[@]}"
