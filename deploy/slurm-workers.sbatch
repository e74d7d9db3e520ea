#!/bin/bash
# leap workers as a Slurm array job: one worker per array task, each with the
# task's cores as slots. The coordinator runs elsewhere and listens:
#   coordinator submit jobs/river.toml --listen tcp/0.0.0.0:7447 --workers 0
# Submit with the coordinator's address:
#   LEAP_COORDINATOR=tcp/login-node:7447 sbatch --array=0-15 deploy/slurm-workers.sbatch
# Workers need no shared filesystem: the job file and assets come over the network.
# They exit when the build is finished; a worker that dies only re-queues its job.
# For a long-lived `coordinator serve`, add --stay so a worker serves build after
# build (the service moves workers between builds as they need them).
#SBATCH --job-name=leap-workers
#SBATCH --cpus-per-task=8
#SBATCH --mem=8G
#SBATCH --time=04:00:00
#SBATCH --output=leap-worker-%A_%a.log
#SBATCH --signal=B:TERM@120
set -euo pipefail
: "${LEAP_COORDINATOR:?set LEAP_COORDINATOR=tcp/HOST:7447}"
# Slurm sends SIGTERM 120 s before the time limit (`B:` sends it to this batch
# shell, which `exec` made the worker; without it only job steps get it): the
# worker finishes its jobs and leaves; a second SIGTERM hands them back at once.
# For training workers add --train (they hand their job back at the first).
exec worker --connect "$LEAP_COORDINATOR" \
  --slots "${SLURM_CPUS_PER_TASK:-1}" \
  --name "slurm-${SLURM_ARRAY_JOB_ID:-0}-${SLURM_ARRAY_TASK_ID:-0}" \
  --connect-timeout 300
