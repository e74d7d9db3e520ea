#!/usr/bin/env bash
# The Gymnasium environment's speed against LeRobot's gym-aloha and
# Meta-World (both MuJoCo, rendered through EGL), one 256x256 camera, one
# process and a vector of 8 (tests/gym/bench_env_speed.py). Installs them
# once into a venv of their own ($HOME/.cache/leap/bench-venv) beside the
# leap_env wheel. docs/BENCHMARKS.md keeps the figures.
# Usage: scripts/bench-env.sh [STEPS]
set -euo pipefail
cd "$(dirname "$0")/.."
venv="${LEAP_BENCH_VENV:-$HOME/.cache/leap/bench-venv}"
if [ ! -x "$venv/bin/python" ]; then
    "$(scripts/python-env.sh --find-3.12)" -m venv "$venv"
fi
"$venv/bin/pip" install --quiet --disable-pip-version-check gym-aloha==0.1.5 metaworld==3.1.2 >&2
wheel="$(scripts/wheel.sh --no-install)"
"$venv/bin/pip" install --quiet --disable-pip-version-check --force-reinstall --no-deps "$wheel" >&2
# The expert's River demos to replay: one per transition, their actions only.
. scripts/target-env.sh
bin="${LEAP_BIN_DIR:-$CARGO_TARGET_DIR/debug}"
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT
"$bin/coordinator" submit jobs/river.toml --out "$work/river" --json \
    --set 'dataset.record="trajectory"' --set dataset.depth=false \
    --set 'dataset.resolution=[64, 48]' --set dataset.demos_per_transition=1 \
    > "$work/river.json" 2> "$work/river.log" || { cat "$work/river.log" >&2; exit 1; }
"$venv/bin/pip" install --quiet --disable-pip-version-check pyarrow pandas >&2
echo "$(date -u +%F) $(nproc) cores, $(git rev-parse --short HEAD); MuJoCo renders through EGL (Mesa, no GPU)"
LEAP_BENCH_DATASET="$work/river" MUJOCO_GL=egl "$venv/bin/python" tests/gym/bench_env_speed.py "${1:-200}"
