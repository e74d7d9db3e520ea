#!/usr/bin/env bash
# Builds the leap_env wheel (gym/: PyO3 + maturin) into
# $HOME/.cache/leap/wheels, installs it into the LeRobot venv (which has
# gymnasium and lerobot), and prints the wheel's path.
#   scripts/wheel.sh            build and install
#   scripts/wheel.sh --no-install
set -euo pipefail
cd "$(dirname "$0")/.."
install=1
[ "${1:-}" = "--no-install" ] && install=0
python="$(scripts/python-env.sh lerobot)"
bin="$(dirname "$python")"
# maturin is a build tool, not a test requirement: added to the venv once,
# so that the venv is not rebuilt for it.
if [ ! -x "$bin/maturin" ]; then
    "$bin/pip" install --quiet --disable-pip-version-check maturin==1.15.0 >&2
fi
# The test command's target folder and lint wrapper: the wheel reuses the
# simulator that build compiled (the dev profile optimises it).
. scripts/cargo-env.sh
lint_while_compiling
out="${LEAP_WHEELS:-$HOME/.cache/leap/wheels}"
mkdir -p "$out"
rm -f "$out"/leap_env-*.whl
"$bin/maturin" build --quiet -m gym/Cargo.toml --profile dev --strip --out "$out" \
    --interpreter "$python" >&2
wheel="$(ls "$out"/leap_env-*.whl)"
if [ "$install" = 1 ]; then
    "$bin/pip" install --quiet --disable-pip-version-check --force-reinstall --no-deps "$wheel" >&2
fi
echo "$wheel"
