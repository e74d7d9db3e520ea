#!/usr/bin/env bash
# Trajectory builds against today's camera build, side by side in one run:
# CPU time per demo (the whole `coordinator submit`, its local workers
# included), bytes per demo, and the videos' bytes per second of video (three
# cameras). The same River demos each time (LEAP_BENCH_SEEDS per transition,
# default 2), one build after another on the same binaries:
#   camera      dataset.cameras = true: the paper's one frame with the views
#   trajectory  record = "trajectory" at 10 fps, 256x192, colour as H.264 video
#   images      the same with colour as PNG images in the data files
#   no depth    the video build without depth frames (what ACT trains on)
#   images, no depth  colour as PNG images and no depth: the build without
#               the H.264 encoder, what the frames cost to draw and store
# Usage: scripts/bench-trajectory.sh   (LEAP_BIN_DIR: the binaries, default
# the test command's; docs/BENCHMARKS.md keeps the figures)
set -euo pipefail
cd "$(dirname "$0")/.."
. scripts/target-env.sh
bin="${LEAP_BIN_DIR:-$CARGO_TARGET_DIR/debug}"
seeds="${LEAP_BENCH_SEEDS:-2}"
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT

build() {
    local name="$1"
    shift
    local out="$work/$name"
    /usr/bin/time -f "%U %S" -o "$work/$name.time" \
        "$bin/coordinator" submit jobs/river.toml --out "$out" --json \
        --set "dataset.demos_per_transition=$seeds" "$@" > "$work/$name.json" 2> "$work/$name.log" ||
        { cat "$work/$name.log" >&2; exit 1; }
    python3 scripts/trajectory_build_row.py "$name" "$out" "$work/$name.time" "$work/$name.json"
}

echo "$(date -u +%F) $(nproc) cores, binaries in $bin, River, $seeds demos per transition"
echo "build        demos  CPU/demo     bytes/demo  video/demo  video/s  data/      videos/"
build camera --set dataset.cameras=true
build trajectory --set 'dataset.record="trajectory"'
build images --set 'dataset.record="trajectory"' --set 'dataset.frames="images"'
build no-depth --set 'dataset.record="trajectory"' --set dataset.depth=false
build img-no-depth --set 'dataset.record="trajectory"' --set 'dataset.frames="images"' \
    --set dataset.depth=false
