#!/usr/bin/env bash
# Runs every check and test: formatting, lints, dependency rules, Rust unit and
# end-to-end tests (the trainer's included), the LeRobot v3.0 reader on a built
# dataset, the Gymnasium environment (the leap_env wheel), and the Python checks (pyarrow, pandas, HF datasets, LeRobot fields,
# trainer checkpoints read with safetensors).
# Usage: scripts/test.sh   (CI runs exactly this through .ci/run)
set -euo pipefail
cd "$(dirname "$0")/.."
. scripts/cargo-env.sh

echo "== [${SECONDS}s] cargo fmt --check"
cargo fmt --all -- --check
# Before any build, and before the Debian packages below install beside it.
ensure_nasm
# The LeRobot reader's venv (minutes on a fresh machine: torch, lerobot) needs
# nothing built: it is set up in the background while the Rust builds run.
lerobot_log="$(mktemp)"
scripts/python-env.sh lerobot > "$lerobot_log.python" 2> "$lerobot_log" &
lerobot_setup=$!
# Neither background setup outlives the script, nor do their logs (set from
# here, before the second one starts).
trap 'kill "$lerobot_setup" ${debian_setup:+"$debian_setup"} 2>/dev/null || true; rm -f "$lerobot_log" "$lerobot_log.python" ${debian_log:+"$debian_log"}' EXIT
# The status page's end-to-end test loads it in headless Chromium, and
# lerobot's torchcodec decodes videos with FFmpeg's shared libraries (Debian's
# packages both): installed in the background too, on a machine that lacks them.
debian_log="$(mktemp)"
debian_packages=()
command -v chromium >/dev/null || debian_packages+=(chromium)
command -v ffmpeg >/dev/null || debian_packages+=(ffmpeg)
if [ ${#debian_packages[@]} -eq 0 ]; then
    true &
else
    { apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "${debian_packages[@]}" >/dev/null; } > "$debian_log" 2>&1 &
fi
debian_setup=$!
# The trainer links the tests venv's PyTorch (tch, LIBTORCH_USE_PYTORCH), and
# building without it would resolve other features (the trainer's crates add
# some to half, anyhow, matrixmultiply, which zenoh, arrow and nalgebra use):
# the build waits for that venv (first run only: about 5 GB with torch), which
# torch-env.sh sets up.
echo "== [${SECONDS}s] python venv (pyarrow, pandas, HF datasets, torch 2.13.0 for the trainer)"
. scripts/torch-env.sh
echo "== [${SECONDS}s] dependency rules"
scripts/check-deps.sh
# Clippy's lints run as the workspace's crates compile for the tests: one
# compile of everything instead of clippy's check build and then the test
# build (a fresh machine's check build alone took about 9 minutes).
# `--all-targets` builds the benchmarks too, as clippy checked them: leaving
# them out saved nothing measurable from empty caches (docs/BENCHMARKS.md).
lint_while_compiling
echo "== [${SECONDS}s] cargo test --workspace --all-targets --no-run, linted by clippy (-D warnings)"
cargo test --workspace --all-targets --no-run
echo "== [${SECONDS}s] chromium and ffmpeg (the status page test, torchcodec)"
if ! wait "$debian_setup"; then
    cat "$debian_log" >&2
    echo "cannot install Debian's packages (apt-get install chromium ffmpeg)" >&2
    exit 1
fi
echo "== [${SECONDS}s] cargo test --workspace"
# The harness runs two tests at once, and the trainer's tests each start
# trainers: libtorch's OpenMP threads spin while they wait, so two trainers of
# two threads each on two cores run several times slower than one. One libtorch
# thread per process keeps the cores busy without that.
OMP_NUM_THREADS=1 cargo test --workspace
# The patched TLS link is no workspace member: its full-duplex stress test
# (patches/zenoh-link-tls/PATCHED.md) runs apart.
echo "== [${SECONDS}s] cargo test -p zenoh-link-tls (the patch's stress test)"
cargo test -p zenoh-link-tls
# The binaries `cargo test` just built (for tests/); building them again with
# `cargo build` would resolve other features and recompile arrow and parquet.
export LEAP_BIN_DIR="$CARGO_TARGET_DIR/debug"
# The root package declares both binaries, so cargo hands the coordinator's
# link the worker's crates too: check that none of the simulator is linked in.
echo "== [${SECONDS}s] the coordinator program links no simulator"
if nm -C "$LEAP_BIN_DIR/coordinator" | grep -q -e ' rapier3d::' -e ' leap_sim::'; then
    echo "the coordinator program links rapier3d or leap-sim" >&2
    exit 1
fi
# The LeRobot reader needs Python 3.12 (pyenv provides it on these machines,
# selected or not); without one this step fails rather than passing unseen.
echo "== [${SECONDS}s] scripts/python-env.sh finds Python 3.12 behind a failing pyenv shim"
tests/scripts/python312_finder.sh
echo "== [${SECONDS}s] LeRobot v3.0 reader (lerobot 0.6.1)"
if ! wait "$lerobot_setup"; then
    cat "$lerobot_log" >&2
    echo "cannot set up the LeRobot venv (scripts/python-env.sh lerobot)" >&2
    exit 1
fi
cat "$lerobot_log" >&2
lerobot_python="$(cat "$lerobot_log.python")"
HF_HUB_OFFLINE=1 "$lerobot_python" -m pytest -q -p no:cacheprovider tests/lerobot
# The Gymnasium environment: the wheel built from the workspace's build (PyO3 +
# maturin, into $HOME/.cache/leap/wheels), installed into the LeRobot venv,
# checked by Gymnasium and scored by lerobot-eval.
echo "== [${SECONDS}s] leap_env wheel and the Gymnasium environment (gymnasium, lerobot-eval)"
scripts/wheel.sh >/dev/null
HF_HUB_OFFLINE=1 "$lerobot_python" -m pytest -q -p no:cacheprovider tests/gym
# The Table II pipeline end to end at its smoke-test scale (builds, trainings,
# evaluations, the report), written to a temporary folder, not docs/.
echo "== [${SECONDS}s] scripts/table2.sh hanoi --scale tiny"
table2="$(mktemp -d)"
LEAP_TABLE2_DIR="$table2/work" LEAP_RESULTS="$table2/RESULTS.md" scripts/table2.sh hanoi --scale tiny >/dev/null
grep -q "| hanoi | state-aware (SMSL) |" "$table2/RESULTS.md"
grep -q "| hanoi, whole puzzles solved | random placement |" "$table2/RESULTS.md"
test -s "$table2/results/table2-hanoi-tiny.svg"
rm -rf "$table2"
echo "== [${SECONDS}s] python checks (pyarrow, pandas, HF datasets, LeRobot fields, trainer checkpoints)"
# The tests venv's python: torch-env.sh activated it above.
"$VIRTUAL_ENV/bin/python" -m pytest -q -p no:cacheprovider tests/python
