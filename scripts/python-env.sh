#!/usr/bin/env bash
# Creates (once) a Python venv the tests use, outside the clone so CI and fresh
# clones reuse it, and prints its python.
#   scripts/python-env.sh          pyarrow, pandas, HF datasets, pytest (Python 3)
#   scripts/python-env.sh lerobot  the LeRobot v3.0 reader with torch (Python 3.12)
set -euo pipefail
cd "$(dirname "$0")/.."
kind="${1:-tests}"
case "$kind" in
  tests) venv="${LEAP_VENV:-$HOME/.cache/leap/venv}"; req=tests/python/requirements.txt; base=python3 ;;
  lerobot) venv="${LEAP_LEROBOT_VENV:-$HOME/.cache/leap/lerobot-venv}"; req=tests/lerobot/requirements.txt; base=python3.12 ;;
  *) echo "usage: $0 [tests|lerobot]" >&2; exit 2 ;;
esac
stamp="$venv/.leap-requirements"
if [ ! -x "$venv/bin/python" ] || ! cmp -s "$req" "$stamp"; then
  if ! command -v "$base" >/dev/null; then
    echo "$base is not installed; it is needed for $req" >&2
    exit 3
  fi
  echo "setting up $venv from $req (first run only)" >&2
  "$base" -m venv "$venv" >&2
  "$venv/bin/pip" install --quiet --disable-pip-version-check -r "$req" >&2
  cp "$req" "$stamp"
fi
echo "$venv/bin/python"
