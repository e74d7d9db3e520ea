"""lerobot's DataLoader over a leap trajectory dataset: samples/s and camera
frames/s, side by side in one run, over the videos (decoded by pyav and by
torchcodec) and over the same demos' PNG images in Parquet.
Usage: python bench_dataloader.py VIDEO_DATASET IMAGES_DATASET
(scripts/bench-lerobot.sh builds both and runs it; docs/BENCHMARKS.md keeps
the figures)."""

import os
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
    video, images = sys.argv[1:3]
    torch.set_num_threads(1)
    print(f"{'frames':<8} {'decoder':<11} {'workers':>7} {'samples/s':>10} {'frames/s':>9}")
    for workers in [0, 2]:
        for name, root, backend in [("video", video, "pyav"), ("video", video, "torchcodec"),
                                    ("images", images, None)]:
            samples, frames = rate(root, backend, workers)
            print(f"{name:<8} {backend or 'PNG':<11} {workers:>7} {samples:>10.1f} {frames:>9.1f}")


if __name__ == "__main__":
    main()
