"""The real LeRobot v3.0 reader (lerobot 0.6.1, `LeRobotDataset`) opens a leap
dataset and returns decoded frames. Needs Python >= 3.12; scripts/test.sh runs it
from its own venv (scripts/python-env.sh lerobot)."""

import json
import os
import subprocess
from pathlib import Path

import pytest
import torch
from lerobot.datasets.lerobot_dataset import LeRobotDataset

REPO = Path(__file__).resolve().parents[2]
BIN = Path(os.environ.get("LEAP_BIN_DIR", REPO / "target" / "debug"))


@pytest.fixture(scope="module", params=[False, True], ids=["heightmap", "cameras"])
def built(request, tmp_path_factory):
    out = tmp_path_factory.mktemp("river")
    args = [str(BIN / "coordinator"), "submit", "jobs/river.toml", "--out", str(out), "--json",
            "--set", "dataset.demos_per_transition=1", "--set", "dataset.transitions_per_shard=40"]
    if request.param:
        args += ["--set", "dataset.cameras=true"]
    result = subprocess.run(args, cwd=REPO, capture_output=True, text=True, check=False)
    assert result.returncode == 0, result.stderr
    return out, request.param


def test_lerobot_dataset_loads_every_episode(built):
    out, cameras = built
    manifest = json.loads((out / "manifest.json").read_text())
    ds = LeRobotDataset("leap/river", root=out)
    assert ds.num_episodes == ds.num_frames == manifest["counts"]["demos"] == 92
    item = ds[5]
    assert tuple(item["observation.image"].shape) == (3, 320, 160)
    assert tuple(item["observation.heightmap"].shape) == (1, 320, 160)
    assert tuple(item["action"].shape) == (14,)
    assert item["task"] == item["goal"] and item["task"].startswith("move the ")
    assert int(item["episode_index"]) == 5
    if cameras:
        assert tuple(item["observation.images.front"].shape) == (3, 480, 640)
        assert tuple(item["observation.depth.left"].shape) == (1, 480, 640)
    # Every episode resolves to its data file and comes back with its own goal.
    smsl = json.loads((out / "smsl.json").read_text())
    for i in range(0, ds.num_frames, 13):
        assert ds[i]["task"] == smsl["transitions"][i]["goal"]


def test_a_dataloader_batches_an_epoch(built):
    # What every LeRobot training script does: default_collate in worker processes.
    out, cameras = built
    ds = LeRobotDataset("leap/river", root=out)
    # "spawn": forking a process that already runs threads may deadlock.
    loader = torch.utils.data.DataLoader(ds, batch_size=4, shuffle=True, num_workers=2,
                                         multiprocessing_context="spawn",
                                         generator=torch.Generator().manual_seed(0))
    seen = set()
    for batch in loader:
        n = batch["action"].shape[0]
        assert tuple(batch["observation.image"].shape) == (n, 3, 320, 160)
        assert tuple(batch["observation.heightmap"].shape) == (n, 1, 320, 160)
        assert tuple(batch["action"].shape) == (n, 14)
        assert batch["success"].dtype == torch.bool
        assert len(batch["failure"]) == len(batch["task"]) == n
        if cameras:
            assert tuple(batch["observation.depth.front"].shape) == (n, 1, 480, 640)
        seen.update(int(i) for i in batch["index"])
    assert seen == set(range(ds.num_frames)), "one epoch visits every frame once"
