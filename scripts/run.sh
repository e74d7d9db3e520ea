#!/usr/bin/env bash
# Runs the main job on the embedded defaults: plans jobs/river.toml into
# out/river.smsl.json. Extra arguments go to the coordinator (e.g. --set k=v).
# Usage: scripts/run.sh [JOB.toml] [coordinator flags...]
set -euo pipefail
cd "$(dirname "$0")/.."
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$HOME/.cache/leap/target}"
job="${1:-jobs/river.toml}"
shift || true
name="$(basename "$job" .toml)"
cargo build --release --quiet --bin coordinator
"$CARGO_TARGET_DIR/release/coordinator" plan "$job" --out "out/$name.smsl.json" "$@"
