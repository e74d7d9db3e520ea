#!/usr/bin/env bash
# Checks that `scripts/python-env.sh --find-3.12` finds an installed Python 3.12
# the way a fresh machine has it: pyenv with 3.11 selected globally, 3.12.1 and
# 3.12.9 installed but not selected, and pyenv's `python3.12` shim first on PATH
# (it fails while 3.11 is selected, as the real one does). Needs no real pyenv
# or Python 3.12: pyenv, its shim and the interpreters are small fakes.
# Usage: tests/scripts/python312_finder.sh   (scripts/test.sh runs it)
set -euo pipefail
repo="$(cd "$(dirname "$0")/../.." && pwd)"
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT
root="$work/pyenv"
mkdir -p "$root/bin" "$root/shims"

# A fake interpreter: prints its version, and runs `-c` checks as 3.X.Y would
# answer them (the finder asks whether sys.version_info is 3.12).
fake_python() { # VERSION PATH
    mkdir -p "$(dirname "$2")"
    cat >"$2" <<SCRIPT
#!/usr/bin/env bash
case "\${1:-}" in
    --version) echo "Python $1" ;;
    -c) [ "${1%.*}" = 3.12 ] ;;
    *) echo "fake python $1: \$*" >&2; exit 2 ;;
esac
SCRIPT
    chmod +x "$2"
}
fake_python 3.11.9 "$root/versions/3.11.9/bin/python3.11"
fake_python 3.12.1 "$root/versions/3.12.1/bin/python3.12"
fake_python 3.12.9 "$root/versions/3.12.9/bin/python3.12"
echo 3.11.9 >"$root/version" # the global selection

# pyenv itself: `pyenv root` and `pyenv version-name`, as the real one answers.
cat >"$root/bin/pyenv" <<'SCRIPT'
#!/usr/bin/env bash
case "${1:-}" in
    root) echo "$PYENV_ROOT" ;;
    version-name) cat "$PYENV_ROOT/version" ;;
    *) echo "fake pyenv: $*" >&2; exit 1 ;;
esac
SCRIPT
# The shim, as pyenv's fails while the selected version has no python3.12.
cat >"$root/shims/python3.12" <<'SCRIPT'
#!/usr/bin/env bash
echo "pyenv: python3.12: command not found" >&2
exit 127
SCRIPT
chmod +x "$root/bin/pyenv" "$root/shims/python3.12"

find312() {
    env -u LEAP_PYTHON312 PYENV_ROOT="$root" PATH="$root/shims:$root/bin:$PATH" \
        "$repo/scripts/python-env.sh" --find-3.12
}
fail() {
    echo "python312_finder: $*" >&2
    exit 1
}

# The newest installed 3.12, not the failing shim.
want="$root/versions/3.12.9/bin/python3.12"
got="$(find312)" || fail "found no Python 3.12 (wanted $want)"
[ "$got" = "$want" ] || fail "found $got, wanted $want"
[ "$("$got" --version)" = "Python 3.12.9" ] || fail "$got is not 3.12.9"

# LEAP_PYTHON312 wins over pyenv.
got="$(env LEAP_PYTHON312=/opt/my/python3.12 PYENV_ROOT="$root" PATH="$root/shims:$root/bin:$PATH" \
    "$repo/scripts/python-env.sh" --find-3.12)" || fail "LEAP_PYTHON312 was not used"
[ "$got" = /opt/my/python3.12 ] || fail "found $got, wanted LEAP_PYTHON312's /opt/my/python3.12"

# With no 3.12 installed, the failing shim is not taken for one (unless this
# machine has a system 3.12 the finder may rightly return).
rm -rf "$root/versions/3.12.1" "$root/versions/3.12.9"
if [ ! -x /usr/bin/python3.12 ] && [ ! -x /usr/local/bin/python3.12 ]; then
    if got="$(find312 2>/dev/null)"; then
        fail "found $got with no Python 3.12 installed"
    fi
fi
echo "python312_finder: ok (pyenv's 3.12.9 behind a failing shim, 3.11 selected)"
