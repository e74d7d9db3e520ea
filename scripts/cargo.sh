#!/usr/bin/env bash
# Cargo in the test command's environment (target folder, PyTorch venv, lints
# while compiling), so that one test run again reuses what scripts/test.sh
# built instead of rebuilding the workspace, e.g.
#   scripts/cargo.sh test --test tests -- multi_host
set -euo pipefail
cd "$(dirname "$0")/.."
. scripts/cargo-env.sh
. scripts/torch-env.sh
lint_while_compiling
exec cargo "$@"
