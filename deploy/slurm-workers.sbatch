#!/bin/bash
# leap workers as a Slurm array job: one worker per array task, each with the
# task's cores as slots. The coordinator runs elsewhere and listens over
# mutual TLS (docs/security.md):
#   coordinator submit jobs/river.toml --listen tls/0.0.0.0:7447 --tls ca/coord --workers 0
# Submit with the coordinator's address and the workers' identity folder (from
# `coordinator certs issue ca workers --role worker`, on a path every node reads,
# readable by the submitting user only):
#   LEAP_COORDINATOR=tls/login-node:7447 LEAP_TLS=$HOME/leap/ca/workers \
#     sbatch --array=0-15 deploy/slurm-workers.sbatch
# (On a trusted network without TLS: LEAP_COORDINATOR=tcp/..., no LEAP_TLS, and
# the coordinator with --listen tcp/0.0.0.0:7447 --insecure.)
# Workers need no shared filesystem: the job file and assets come over the network.
# They exit when the build is finished; a worker that dies only re-queues its job.
# For a long-lived `coordinator serve`, add --stay so a worker serves build after
# build (the service moves workers between builds as they need them).
# Each task's slots are the CPUs Slurm grants it: ask for more with
# `sbatch --cpus-per-task=8 ...` where the nodes have them, and for memory
# (about 1 GB a slot) with `--mem-per-cpu=1G` where the cluster wants it said;
# nothing fixed here fails on nodes smaller than it.
# The worker binary: LEAP_WORKER_BIN, else `worker` on PATH (after `cargo
# build --release --bin worker` it is target/release/worker; copy it to a
# folder every node reads).
#SBATCH --job-name=leap-workers
#SBATCH --time=04:00:00
#SBATCH --output=leap-worker-%A_%a.log
#SBATCH --signal=B:TERM@120
set -euo pipefail
: "${LEAP_COORDINATOR:?set LEAP_COORDINATOR=tls/HOST:7447}"
# `worker` reads its identity folder from LEAP_TLS (sbatch exports the environment).
case "$LEAP_COORDINATOR" in
  tls/*) : "${LEAP_TLS:?set LEAP_TLS to the workers identity folder (coordinator certs issue)}" ;;
esac
worker_bin="${LEAP_WORKER_BIN:-$(command -v worker || true)}"
if [[ -z "$worker_bin" || -d "$worker_bin" || ! -x "$worker_bin" ]]; then
  echo "error: no worker program at '${worker_bin:-worker on PATH}': set LEAP_WORKER_BIN to the worker binary (cargo build --release --bin worker writes target/release/worker), or put it on PATH" >&2
  exit 2
fi
# The CPUs this task may use: what Slurm granted (nproc follows its cpuset).
slots="${SLURM_CPUS_PER_TASK:-$(nproc)}"
# At the time limit (120 s before it: --signal above; `B:` sends it to this
# batch shell, which `exec` made the worker) and on `scancel`, the worker gets
# SIGTERM, finishes its jobs and leaves; a second SIGTERM hands them back at
# once. After `scancel` Slurm waits its KillWait (30 s unless the cluster sets
# it) before SIGKILL, not the 120 s: a job cut there is only re-queued.
# For training workers add --train (they hand their job back at the first).
exec "$worker_bin" --connect "$LEAP_COORDINATOR" \
  --slots "$slots" \
  --name "slurm-${SLURM_ARRAY_JOB_ID:-0}-${SLURM_ARRAY_TASK_ID:-0}" \
  --connect-timeout 300
