#!/usr/bin/env bash
# Runs the main job on the embedded defaults: builds the River dataset
# (jobs/river.toml) on local workers into datasets/river/, then summarises it.
# Extra arguments go to `coordinator submit` (e.g. --set dataset.demos_per_transition=2).
# Usage: scripts/run.sh [JOB.toml] [submit flags...]
set -euo pipefail
cd "$(dirname "$0")/.."
. scripts/target-env.sh
job="${1:-jobs/river.toml}"
shift || true
# Cargo's own progress shows: the first build on a fresh machine takes minutes.
build_release
bin="$CARGO_TARGET_DIR/release"
"$bin/coordinator" submit "$job" "$@"
name="$(basename "$job" .toml)"
out="datasets/$name"
for ((i = 1; i <= $#; i++)); do
  if [ "${!i}" = "--out" ]; then j=$((i + 1)); out="${!j}"; fi
done
"$bin/coordinator" inspect "$out" --contact-sheet "$out/contact-sheet.png"
