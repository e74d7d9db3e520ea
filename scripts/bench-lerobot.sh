#!/usr/bin/env bash
# LeRobot on leap trajectory data, on CPU: lerobot's DataLoader over our videos
# (pyav, torchcodec) against our Parquet images, then ACT trained for
# LEAP_BENCH_STEPS steps (default 300) on the videos, its loss every 25 steps.
# Both datasets hold the same River demos (LEAP_BENCH_SEEDS per transition,
# default 2) at the default 256x192 and 10 fps, colour only (ACT's backbone
# reads three channels).
# Usage: scripts/bench-lerobot.sh   (LEAP_BIN_DIR: the binaries, default the
# test command's; docs/BENCHMARKS.md keeps the figures)
set -euo pipefail
cd "$(dirname "$0")/.."
. scripts/target-env.sh
bin="${LEAP_BIN_DIR:-$CARGO_TARGET_DIR/debug}"
seeds="${LEAP_BENCH_SEEDS:-2}"
steps="${LEAP_BENCH_STEPS:-300}"
python="$(scripts/python-env.sh lerobot)"
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT
export HF_HUB_OFFLINE=1 HF_DATASETS_OFFLINE=1

for frames in video images; do
    "$bin/coordinator" submit jobs/river.toml --out "$work/$frames" --json \
        --set 'dataset.record="trajectory"' --set dataset.depth=false \
        --set "dataset.frames=\"$frames\"" --set "dataset.demos_per_transition=$seeds" \
        > "$work/$frames.json" 2> "$work/$frames.log" || { cat "$work/$frames.log" >&2; exit 1; }
done
echo "$(date -u +%F) $(nproc) cores; River, $seeds demos per transition, 256x192 at 10 fps, colour only"
echo "== lerobot DataLoader, batches of 8, one torch thread"
"$python" tests/lerobot/bench_dataloader.py "$work/video" "$work/images"

echo "== lerobot-train ACT, $steps steps, batch 8, CPU, on the videos"
start=$SECONDS
"$(dirname "$python")/lerobot-train" --dataset.repo_id=leap/river --dataset.root="$work/video" \
    --policy.type=act --policy.device=cpu --policy.push_to_hub=false \
    --policy.pretrained_backbone_weights=null --steps="$steps" --batch_size=8 --num_workers=2 \
    --save_freq="$steps" --log_freq=25 --wandb.enable=false --output_dir="$work/act" \
    > "$work/act.log" 2>&1 || { tail -40 "$work/act.log" >&2; exit 1; }
# lerobot logs "step:25 ... loss:1.234 grdn:... l1_loss:... kld_loss:..." every
# log_freq steps: the total loss (after a space), then ACT's two terms.
grep -E '^.*step:[0-9KM.]+ ' "$work/act.log" |
    sed -E 's/.*(step:[0-9KM.]+) .* (loss:[0-9.]+) .*(l1_loss:[0-9.]+) (kld_loss:[0-9.]+).*/\1 \2 \3 \4/'
echo "$((SECONDS - start)) s for $steps steps"
ls "$work"/act/checkpoints/*/pretrained_model/model.safetensors > /dev/null
