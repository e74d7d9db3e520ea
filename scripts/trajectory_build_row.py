"""One row of scripts/bench-trajectory.sh: a build's CPU time, bytes per demo
and video bytes per second of video.

Usage: python3 trajectory_build_row.py NAME DATASET TIMES SUMMARY
  TIMES: `/usr/bin/time -f "%U %S"` of the build; SUMMARY: its `--json` line.
"""

import json
import pathlib
import sys

name, out, times, summary = sys.argv[1:]
out = pathlib.Path(out)
user, system = map(float, open(times).read().split()[-2:])
demos = json.load(open(summary))["demos"]
info = json.loads((out / "meta/info.json").read_text())


def size(folder):
    path = out / folder
    return sum(f.stat().st_size for f in path.rglob("*") if f.is_file()) if path.exists() else 0


data, videos = size("data"), size("videos")
seconds = info["total_frames"] / info["fps"] if info["fps"] > 1 else 0
per_s = f"{videos / seconds / 1e3:9.1f}" if videos else "        -"
print(f"{name:<12} {demos:>5} {(user + system) / demos * 1e3:>9.1f} ms {(data + videos) / demos / 1e3:>9.1f} kB "
      f"{seconds / demos:>6.2f} s {per_s} kB/s {data / 1e6:>8.1f} MB {videos / 1e6:>8.1f} MB")
