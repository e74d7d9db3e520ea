"""lerobot's DataLoader over a leap trajectory dataset: samples/s and camera
frames/s, side by side in one run, over the videos (decoded by pyav and by
torchcodec) and over the same demos' PNG images in Parquet.
Usage: python bench_dataloader.py VIDEO_DATASET IMAGES_DATASET
(scripts/bench-lerobot.sh builds both and runs it; docs/BENCHMARKS.md keeps
the figures)."""

import os
import subprocess
import sys
import time

import torch
from lerobot.datasets.lerobot_dataset import LeRobotDataset

BATCH = 8
BATCHES = int(os.environ.get("LEAP_BENCH_BATCHES", "40"))


def rate(root, backend, workers):
    ds = LeRobotDataset("leap/river", root=root, video_backend=backend)
    cameras = len(ds.meta.camera_keys)
    loader = torch.utils.data.DataLoader(
        ds, batch_size=BATCH, shuffle=True, num_workers=workers,
        generator=torch.Generator().manual_seed(0))
    batches = iter(loader)
    next(batches)  # workers started, decoders opened
    start = time.perf_counter()
    for _ in range(BATCHES):
        next(batches)
    seconds = time.perf_counter() - start
    samples = BATCHES * BATCH / seconds
    return samples, samples * cameras


def main():
    torch.set_num_threads(1)
    if sys.argv[1] == "--one":
        # One configuration in a process of its own: lerobot keeps opened
        # torchcodec decoders in a cache, and a DataLoader worker forked from a
        # process that already decoded inherits them broken ("Could not push
        # packet to decoder"), whatever the video. A training run decodes
        # nothing before its workers start.
        name, root, backend, workers = sys.argv[2:6]
        backend = None if backend == "-" else backend
        samples, frames = rate(root, backend, int(workers))
        print(f"{name:<8} {backend or 'PNG':<11} {workers:>7} {samples:>10.1f} {frames:>9.1f}", flush=True)
        return
    video, images = sys.argv[1:3]
    print(f"{'frames':<8} {'decoder':<11} {'workers':>7} {'samples/s':>10} {'frames/s':>9}", flush=True)
    for workers in [0, 2]:
        for name, root, backend in [("video", video, "pyav"), ("video", video, "torchcodec"),
                                    ("images", images, "-")]:
            subprocess.run([sys.executable, __file__, "--one", name, root, backend, str(workers)], check=True)


if __name__ == "__main__":
    main()
