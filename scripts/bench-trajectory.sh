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
# Usage: scripts/bench-trajectory.sh   (LEAP_BIN_DIR: the binaries, default
# the test command's; docs/BENCHMARKS.md keeps the figures)
set -euo pipefail
cd "$(dirname "$0")/.."
bin="${LEAP_BIN_DIR:-$HOME/.cache/leap/target/debug}"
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
    python3 - "$name" "$out" "$work/$name.time" "$work/$name.json" <<'EOF'
import json, pathlib, sys
name, out, times, summary = sys.argv[1:]
out = pathlib.Path(out)
user, system = map(float, open(times).read().split()[-2:])
demos = json.load(open(summary))["demos"]
info = json.loads((out / "meta/info.json").read_text())
size = lambda d: sum(f.stat().st_size for f in (out / d).rglob("*") if f.is_file()) if (out / d).exists() else 0
data, videos = size("data"), size("videos")
seconds = info["total_frames"] / info["fps"] if info["fps"] > 1 else 0
per_s = f"{videos / seconds / 1e3:9.1f}" if videos else "        -"
print(f"{name:<12} {demos:>5} {(user + system) / demos * 1e3:>9.1f} ms {(data + videos) / demos / 1e3:>9.1f} kB "
      f"{seconds / demos:>6.2f} s {per_s} kB/s {data / 1e6:>8.1f} MB {videos / 1e6:>8.1f} MB")
EOF
}

echo "$(date -u +%F) $(nproc) cores, binaries in $bin, River, $seeds demos per transition"
echo "build        demos  CPU/demo     bytes/demo  video/demo  video/s  data/      videos/"
build camera --set dataset.cameras=true
build trajectory --set 'dataset.record="trajectory"'
build images --set 'dataset.record="trajectory"' --set 'dataset.frames="images"'
build no-depth --set 'dataset.record="trajectory"' --set dataset.depth=false
