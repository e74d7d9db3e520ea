#!/usr/bin/env bash
# Runs every check and test: formatting, lints, Rust unit and end-to-end tests, and
# the Python dataset checks (pyarrow, HF datasets, LeRobot fields).
# Usage: scripts/test.sh   (CI runs exactly this through .ci/run)
set -euo pipefail
cd "$(dirname "$0")/.."
# A shared target dir outside the clone, so CI and fresh clones reuse builds.
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$HOME/.cache/leap/target}"
export CARGO_TERM_COLOR=never

echo "== cargo fmt --check"
cargo fmt --all -- --check
echo "== cargo clippy --all-targets -D warnings"
cargo clippy --workspace --all-targets --quiet -- -D warnings
echo "== dependency rules"
scripts/check-deps.sh
echo "== cargo test --workspace"
cargo test --workspace
echo "== python dataset checks"
python="$(scripts/python-env.sh)"
cargo build --quiet --bin coordinator
LEAP_BIN_DIR="$CARGO_TARGET_DIR/debug" "$python" -m pytest -q tests/python
