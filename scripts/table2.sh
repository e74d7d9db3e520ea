#!/usr/bin/env bash
# Reproduces the paper's Table II with our own stack: for TASK, a state-aware
# (SMSL) dataset and a random-placement dataset with the same number of demos
# per operation, the same model trained on each for the same steps, both
# evaluated closed-loop on the same held-out seeds in the same reachable
# states. Writes the table and a plot into docs/RESULTS.md / docs/results/.
#
# Usage: scripts/table2.sh TASK [--scale tiny|small|paper] [--seeds "N ..."]
#   (TASK: hanoi, river, chess; --seeds: only these demos-per-transition columns)
#   small: what a 2-core CPU machine finishes (a few seeds, a short training);
#   paper: 200, 500 and 1000 demos per operation and a longer training (a GPU);
#   tiny: a smoke test of the whole pipeline in a few minutes (numbers mean nothing;
#   the test command runs it with LEAP_RESULTS pointing elsewhere).
# Work files go to $LEAP_TABLE2_DIR (default $HOME/.cache/leap/table2); the
# report to $LEAP_RESULTS (default docs/RESULTS.md, its chart beside it in results/).
set -euo pipefail
cd "$(dirname "$0")/.."
. scripts/target-env.sh

task="${1:?usage: scripts/table2.sh TASK [--scale small|paper]}"
shift
scale=small
only_seeds=""
while [ $# -gt 0 ]; do
  case "$1" in
    --scale) scale="${2:?--scale needs small or paper}"; shift 2 ;;
    --seeds) only_seeds="${2:?--seeds needs a list, e.g. \"3 8\"}"; shift 2 ;;
    *) echo "unknown argument $1" >&2; exit 2 ;;
  esac
done
job="jobs/$task.toml"
[ -f "$job" ] || { echo "no job file $job" >&2; exit 2; }
case "$scale" in
  # Seeds (demos per transition) per column; training steps; episodes per
# operation; whole puzzles rolled out (the row the paper does not have).
  tiny) per_op="" seeds="2" steps=10 episodes=1 rollouts=1 model_sets="--set model.width=4 --set model.depth=2" ;;
  small) per_op="" seeds="3 8 20" steps=800 episodes=10 rollouts=10 model_sets="" ;;
  paper) per_op="200 500 1000" seeds="" steps=20000 episodes=50 rollouts=50 model_sets="--set model.scale=1 --set model.width=32 --set model.rotations=36 --set model.crop=64" ;;
  *) echo "--scale is tiny, small or paper, not $scale" >&2; exit 2 ;;
esac
# Hanoi's rings and River's tokens are symmetric: a place needs no turn, and
# the default model has one rotation. Chess's stars must land within 15 degrees
# of their target yaw: at small scale, 12 rotations (30-degree bins).
if [ "$scale" = small ] && [ "$task" = chess ]; then
  model_sets="$model_sets --set model.rotations=12"
fi

. scripts/torch-env.sh
# LEAP_BIN_DIR: binaries already built (the test command passes its debug ones).
if [ -n "${LEAP_BIN_DIR:-}" ]; then
  bin="$LEAP_BIN_DIR"
else
  build_release --quiet
  cargo build --release --quiet -p leap-trainer --bin trainer
  bin="$CARGO_TARGET_DIR/release"
fi
work="${LEAP_TABLE2_DIR:-$HOME/.cache/leap/table2}/$task-$scale"
mkdir -p "$work"

# Paper scale names demos per operation; a seed gives one demo per transition,
# so the seeds per column follow from the machine's transitions per operation.
if [ -n "$per_op" ]; then
  plan="$("$bin/coordinator" plan "$job" --json)"
  seeds="$(python3 scripts/table2_seeds.py "$plan" "$per_op")"
fi

# --seeds: only these columns (e.g. when time allows only some).
if [ -n "$only_seeds" ]; then seeds="$only_seeds"; per_op=""; fi

# The report names the commit it was made at (and says when the tree was not clean).
LEAP_TABLE2_COMMIT="$(git describe --always --dirty 2>/dev/null || echo unknown)"
export LEAP_TABLE2_COMMIT
eval_seed=100000   # far beyond every training seed, the same for both methods
results="$work/results.jsonl"
: > "$results"
# Each cell (method x column) is kept in its own file once done, and a killed
# training resumes from its checkpoint: a run that stopped goes on where it was.
for n in $seeds; do
  for mode in smsl random-placement; do
    data="$work/data-$mode-$n"
    # A cell and its model folder are named by what they were trained with.
    tag="$(printf '%s' "$steps $model_sets" | sha256sum | cut -c1-8)"
    model="$work/model-$mode-$n-$tag"
    cell="$work/cell-$mode-$n-$tag.json"
    if [ -s "$cell" ]; then
      echo "== $task $mode, $n demos per transition: done before ($cell)" >&2
      cat "$cell" >> "$results"
      continue
    fi
    echo "== $task $mode, $n demos per transition" >&2
    build="$("$bin/coordinator" submit "$job" --out "$data" --json \
      --set "dataset.mode=\"$mode\"" --set "dataset.demos_per_transition=$n")"
    resume=""
    [ -f "$model/config.json" ] && resume="--resume"
    # shellcheck disable=SC2086
    train="$("$bin/trainer" train --dataset "$data" --out "$model" --steps "$steps" --json $resume $model_sets)"
    evaluation="$("$bin/trainer" eval --job "$job" --model "$model" --episodes "$episodes" \
      --rollouts "$rollouts" --seed "$eval_seed" --json --plot "$work/eval-$mode-$n-$tag.png")"
    python3 scripts/table2_cell.py "$n" "$mode" "$build" "$train" "$evaluation" > "$cell.tmp"
    mv "$cell.tmp" "$cell"
    cat "$cell" >> "$results"
  done
done
python3 scripts/table2_report.py "$task" "$scale" "$results" "$steps" "$episodes" "$eval_seed" \
  "${LEAP_RESULTS:-docs/RESULTS.md}" "$model_sets"
