#!/usr/bin/env bash
# Creates (once) a Python venv the tests use, outside the clone so CI and fresh
# clones reuse it, and prints its python.
#   scripts/python-env.sh          pyarrow, pandas, HF datasets, pytest (Python 3)
#   scripts/python-env.sh lerobot  the LeRobot v3.0 reader with torch (Python 3.12)
#   scripts/python-env.sh --find-3.12   prints a Python 3.12 interpreter, or fails
set -euo pipefail
cd "$(dirname "$0")/.."

# A Python 3.12, whether or not it is the selected one: pyenv's `python3.12` shim
# fails while another version is selected, so look for an installed 3.12 first.
find_python312() {
  local candidate
  if [ -n "${LEAP_PYTHON312:-}" ]; then
    echo "$LEAP_PYTHON312"
    return 0
  fi
  if command -v pyenv >/dev/null 2>&1; then
    local root
    root="$(pyenv root)"
    for candidate in $(ls -d "$root"/versions/3.12.* 2>/dev/null | sort -V -r); do
      if [ -x "$candidate/bin/python3.12" ]; then
        echo "$candidate/bin/python3.12"
        return 0
      fi
    done
  fi
  for candidate in python3.12 /usr/bin/python3.12 /usr/local/bin/python3.12; do
    if "$candidate" -c 'import sys; sys.exit(sys.version_info[:2] != (3, 12))' >/dev/null 2>&1; then
      command -v "$candidate"
      return 0
    fi
  done
  return 1
}

kind="${1:-tests}"
case "$kind" in
  --find-3.12) find_python312; exit $? ;;
  tests) venv="${LEAP_VENV:-$HOME/.cache/leap/venv}"; req=tests/python/requirements.txt; base=python3 ;;
  lerobot)
    venv="${LEAP_LEROBOT_VENV:-$HOME/.cache/leap/lerobot-venv}"; req=tests/lerobot/requirements.txt
    if ! base="$(find_python312)"; then
      echo "no Python 3.12 found (lerobot 0.6.1 needs it): install one (pyenv install 3.12) or set LEAP_PYTHON312" >&2
      exit 3
    fi ;;
  *) echo "usage: $0 [tests|lerobot|--find-3.12]" >&2; exit 2 ;;
esac
stamp="$venv/.leap-requirements"
if [ ! -x "$venv/bin/python" ] || ! cmp -s "$req" "$stamp"; then
  if ! command -v "$base" >/dev/null; then
    echo "$base is not installed; it is needed for $req" >&2
    exit 3
  fi
  echo "setting up $venv from $req with $("$base" --version 2>&1) (first run only)" >&2
  # Start over from a stale venv, never from a folder that is not one.
  if [ -f "$venv/pyvenv.cfg" ]; then
    rm -rf "$venv"
  elif [ -e "$venv" ] && [ -n "$(ls -A "$venv")" ]; then
    echo "$venv exists and is not a venv; point LEAP_VENV / LEAP_LEROBOT_VENV elsewhere" >&2
    exit 3
  fi
  "$base" -m venv "$venv" >&2
  "$venv/bin/pip" install --quiet --disable-pip-version-check -r "$req" >&2
  cp "$req" "$stamp"
fi
echo "$venv/bin/python"
