#!/usr/bin/env bash
# Creates (once) the Python venv the tests use, outside the clone so CI and fresh
# clones reuse it, and prints its python. Usage: PY=$(scripts/python-env.sh)
set -euo pipefail
cd "$(dirname "$0")/.."
venv="${LEAP_VENV:-$HOME/.cache/leap/venv}"
req=tests/python/requirements.txt
stamp="$venv/.leap-requirements"
if [ ! -x "$venv/bin/python" ] || ! cmp -s "$req" "$stamp"; then
  echo "setting up $venv (pyarrow, pandas, datasets, pytest)" >&2
  python3 -m venv "$venv" >&2
  "$venv/bin/pip" install --quiet --disable-pip-version-check -r "$req" >&2
  cp "$req" "$stamp"
fi
echo "$venv/bin/python"
