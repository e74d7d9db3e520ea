"""A leap trajectory dataset (`dataset.record = "trajectory"`) as LeRobot's
own code uses it (lerobot 0.6.1): `LeRobotDataset` with `delta_timestamps`
returns the recorded action chunks, state and action line up in time, its
videos decode through pyav and torchcodec to the frames an image build
stores, and `lerobot-train` trains ACT and Diffusion Policy on it for a few
steps on CPU and writes a checkpoint. scripts/test.sh runs it from the
LeRobot venv."""

import json
import os
import subprocess
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
import torch
from lerobot.datasets.lerobot_dataset import LeRobotDataset

REPO = Path(__file__).resolve().parents[2]
BIN = Path(os.environ.get("LEAP_BIN_DIR", REPO / "target" / "debug"))
FPS = 10
CHUNK = 10


def build(out, *settings):
    args = [str(BIN / "coordinator"), "submit", "jobs/river.toml", "--out", str(out), "--json",
            "--set", "dataset.record=trajectory", "--set", "dataset.demos_per_transition=1",
            "--set", "dataset.transitions_per_shard=30", "--set", "dataset.resolution=[96, 72]"]
    for s in settings:
        args += ["--set", s]
    result = subprocess.run(args, cwd=REPO, capture_output=True, text=True, check=False)
    assert result.returncode == 0, result.stderr
    return json.loads(result.stdout)


@pytest.fixture(scope="module")
def river(tmp_path_factory):
    out = tmp_path_factory.mktemp("river-trajectory")
    build(out)
    return out


@pytest.fixture(scope="module")
def river_images(tmp_path_factory):
    # The same demos with colour frames as PNG images in the data files.
    out = tmp_path_factory.mktemp("river-trajectory-images")
    build(out, "dataset.frames=images")
    return out


def colour_only(tmp_path_factory, frames):
    # What ACT and Diffusion Policy take: colour views (their image backbones
    # read three channels) and the state.
    out = tmp_path_factory.mktemp(f"river-trajectory-colour-{frames}")
    build(out, "dataset.depth=false", f"dataset.frames={frames}")
    return out


@pytest.fixture(scope="module")
def river_colour(tmp_path_factory):
    return colour_only(tmp_path_factory, "video")


@pytest.fixture(scope="module")
def river_colour_images(tmp_path_factory):
    return colour_only(tmp_path_factory, "images")


def frames_of(out):
    """Every data file's rows, in order, as a pandas frame (no images)."""
    files = sorted((out / "data").glob("chunk-*/file-*.parquet"))
    columns = ["observation.state", "action", "timestamp", "frame_index", "episode_index",
               "index", "task_index"]
    return pq.ParquetDataset(files).read(columns=columns).to_pandas()


def test_episodes_and_frames_are_contiguous_over_every_data_file(river):
    info = json.loads((river / "meta/info.json").read_text())
    ds = LeRobotDataset("leap/river", root=river)
    assert ds.fps == FPS
    assert ds.num_episodes == info["total_episodes"] == 92
    assert ds.num_frames == info["total_frames"]
    frames = frames_of(river)
    assert list(frames["index"]) == list(range(len(frames)))
    episodes = pq.read_table(river / "meta/episodes/chunk-000/file-000.parquet").to_pandas()
    assert list(episodes["episode_index"]) == list(range(92))
    assert (episodes["dataset_to_index"] - episodes["dataset_from_index"] == episodes["length"]).all()
    assert episodes["dataset_from_index"].iloc[0] == 0
    assert (episodes["dataset_from_index"].iloc[1:].values == episodes["dataset_to_index"].iloc[:-1].values).all()
    # Each data file has one row group per episode (what lerobot's aggregate needs).
    for f in sorted((river / "data").glob("chunk-*/file-*.parquet")):
        meta = pq.ParquetFile(f).metadata
        eps = pq.read_table(f, columns=["episode_index"]).column(0).to_pylist()
        assert meta.num_row_groups == len(set(eps))
    # What leap knows of each demo travels with it.
    smsl = json.loads((river / "smsl.json").read_text())
    for row in episodes.itertuples():
        t = smsl["transitions"][row.transition]
        assert row.tasks[0] == t["goal"]
        assert row.from_state == t["from"] and row.to_state == t["to"]
        assert row.success == (row.failure == "")
    item = ds[int(episodes["dataset_from_index"].iloc[7]) + 3]
    assert int(item["episode_index"]) == 7 and int(item["frame_index"]) == 3
    assert tuple(item["observation.images.front"].shape) == (3, 72, 96)
    assert tuple(item["observation.depth.left"].shape) == (1, 72, 96)
    assert tuple(item["observation.state"].shape) == (14,)
    assert tuple(item["action"].shape) == (7,)
    assert item["task"] == smsl["transitions"][int(episodes["transition"].iloc[7])]["goal"]
    stats = json.loads((river / "meta/stats.json").read_text())
    assert len(stats["observation.state"]["mean"]) == 14
    assert stats["index"]["max"] == [len(frames) - 1]
    # Each episode's statistics beside it, as lerobot writes them.
    states = np.stack(frames["observation.state"].to_numpy())
    for e in [0, 50]:
        row = episodes.iloc[e]
        mine = states[int(row["dataset_from_index"]):int(row["dataset_to_index"])]
        np.testing.assert_allclose(row["stats/observation.state/mean"], mine.astype(np.float64).mean(0),
                                   rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(row["stats/observation.state/max"], mine.max(0))
        assert list(row["stats/observation.state/count"]) == [len(mine)]
        assert list(row["stats/frame_index/max"]) == [len(mine) - 1]
        table = pq.read_table(river / "meta/episodes/chunk-000/file-000.parquet")
        image_mean = table.column("stats/observation.images.front/mean")[e].as_py()
        assert np.array(image_mean).shape == (3, 1, 1)


def test_delta_timestamps_give_the_recorded_action_chunks(river):
    deltas = {"action": [k / FPS for k in range(CHUNK)],
              "observation.state": [-1 / FPS, 0.0]}
    ds = LeRobotDataset("leap/river", root=river, delta_timestamps=deltas)
    frames = frames_of(river)
    actions = np.stack(frames["action"].to_numpy())
    states = np.stack(frames["observation.state"].to_numpy())
    episodes = pq.read_table(river / "meta/episodes/chunk-000/file-000.parquet").to_pandas()
    for e in [0, 31, 91]:
        start, end = int(episodes["dataset_from_index"][e]), int(episodes["dataset_to_index"][e])
        for i in [start, start + 5, end - 3]:
            item = ds[i]
            want = [min(i + k, end - 1) for k in range(CHUNK)]
            assert torch.equal(item["action"], torch.from_numpy(actions[want]))
            assert item["action_is_pad"].tolist() == [i + k >= end for k in range(CHUNK)]
            assert torch.equal(item["observation.state"][1], torch.from_numpy(states[i]))
            assert bool(item["observation.state_is_pad"][0]) == (i == start)


def test_state_and_action_agree_in_time(river):
    # The action of frame k is the joints and suction the robot has at frame
    # k + 1: within the same episode the two vectors are one frame apart.
    frames = frames_of(river)
    actions = np.stack(frames["action"].to_numpy())
    states = np.stack(frames["observation.state"].to_numpy())
    same = frames["episode_index"].values[1:] == frames["episode_index"].values[:-1]
    np.testing.assert_array_equal(actions[:-1][same], states[1:][same][:, :7])
    # Timestamps are frame_index / fps, exactly.
    np.testing.assert_array_equal(frames["timestamp"].values,
                                  (frames["frame_index"].values / FPS).astype(np.float32))
    # Suction turns on and off within each successful episode.
    grips = states[:, 6]
    assert set(np.unique(grips)) == {0.0, 1.0}


def psnr(a, b):
    mse = float(((a.float() - b.float()) ** 2).mean())
    return 10 * np.log10(1.0 / max(mse, 1e-12))


@pytest.mark.parametrize("backend", ["pyav", "torchcodec"])
def test_videos_decode_to_the_frames_an_image_build_stores(river, river_images, backend):
    from lerobot.datasets.video_utils import get_video_info
    info = json.loads((river / "meta/info.json").read_text())
    assert info["video_path"] == "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4"
    for camera in ["front", "left", "right"]:
        key = f"observation.images.{camera}"
        feature = info["features"][key]
        assert feature["dtype"] == "video"
        # What lerobot reads from the stream is what info.json says.
        probed = get_video_info(river / f"videos/{key}/chunk-000/file-000.mp4")
        for k in ["video.height", "video.width", "video.codec", "video.pix_fmt", "video.fps",
                  "video.channels", "has_audio"]:
            assert probed[k] == feature["info"][k], (key, k, probed[k])
    videos = LeRobotDataset("leap/river", root=river, video_backend=backend,
                            delta_timestamps={"observation.images.front": [-1 / FPS, 0.0]})
    images = LeRobotDataset("leap/river", root=river_images)
    assert images.meta.video_keys == [] and len(videos.meta.video_keys) == 3
    episodes = pq.read_table(river / "meta/episodes/chunk-000/file-000.parquet").to_pandas()
    # Episodes in every data file, first and last frames, and a keyframe's
    # neighbour: each decoded frame is its image's (H.264 at 35 dB or more).
    for e in [0, 29, 30, 61, 91]:
        start, end = int(episodes["dataset_from_index"][e]), int(episodes["dataset_to_index"][e])
        for i in [start, start + 1, (start + end) // 2, end - 1]:
            v, im = videos[i], images[i]
            for camera in ["left", "right"]:
                key = f"observation.images.{camera}"
                assert v[key].shape == im[key].shape == (3, 72, 96)
                assert psnr(v[key], im[key]) > 30, (e, i, key, psnr(v[key], im[key]))
            # The frame before, in the same episode, through the video's timestamps.
            prev = images[max(i - 1, start)]["observation.images.front"]
            assert psnr(v["observation.images.front"][0], prev) > 30
            assert psnr(v["observation.images.front"][1], im["observation.images.front"]) > 30
            assert bool(v["observation.images.front_is_pad"][0]) == (i == start)
            assert torch.equal(v["observation.state"], im["observation.state"])
            assert torch.equal(v["action"], im["action"])


@pytest.mark.parametrize("policy,frames", [("act", "video"), ("diffusion", "video"),
                                           ("act", "images")])
def test_lerobot_train_runs_a_policy_and_writes_a_checkpoint(river_colour, river_colour_images,
                                                             tmp_path, policy, frames):
    out = tmp_path / policy
    root = river_colour if frames == "video" else river_colour_images
    args = ["lerobot-train", "--dataset.repo_id=leap/river", f"--dataset.root={root}",
            f"--policy.type={policy}", "--policy.device=cpu", "--policy.push_to_hub=false",
            "--steps=3", "--batch_size=2", "--num_workers=0", "--save_freq=3",
            "--wandb.enable=false", f"--output_dir={out}", "--log_freq=1"]
    if policy == "act":
        args += ["--policy.pretrained_backbone_weights=null", f"--policy.chunk_size={CHUNK}",
                 f"--policy.n_action_steps={CHUNK}"]
    else:
        # The U-Net halves the horizon twice; the crop fits the 96x72 frames.
        args += ["--policy.pretrained_backbone_weights=null", "--policy.horizon=8",
                 "--policy.n_action_steps=4", "--policy.crop_shape=[64, 64]",
                 "--policy.use_group_norm=true"]
    env = dict(os.environ, HF_HUB_OFFLINE="1", HF_DATASETS_OFFLINE="1")
    exe = Path(os.sys.executable).parent / "lerobot-train"
    result = subprocess.run([str(exe)] + args[1:], capture_output=True, text=True, env=env,
                            check=False, timeout=900)
    assert result.returncode == 0, result.stdout[-4000:] + result.stderr[-4000:]
    checkpoints = list(out.glob("checkpoints/*/pretrained_model/model.safetensors"))
    assert checkpoints, sorted(str(p) for p in out.rglob("*"))[:50]


def test_lerobot_dataset_viz_saves_an_episode_rerun_reads(river, tmp_path):
    # lerobot's viewer (rerun) over one of our episodes: every camera, the
    # state and the action, saved as an .rrd that rerun loads back.
    exe = Path(os.sys.executable).parent / "lerobot-dataset-viz"
    env = dict(os.environ, HF_HUB_OFFLINE="1", HF_DATASETS_OFFLINE="1")
    result = subprocess.run([str(exe), "--repo-id", "leap/river", "--root", str(river),
                             "--episode-index", "3", "--mode", "local", "--save", "1",
                             "--output-dir", str(tmp_path), "--num-workers", "0"],
                            capture_output=True, text=True, env=env, check=False, timeout=600)
    assert result.returncode == 0, result.stderr[-4000:]
    from rerun.experimental import RrdReader
    store = RrdReader(str(tmp_path / "leap_river_episode_3.rrd")).store()
    paths = set(store.schema().entity_paths())
    for camera in ["front", "left", "right"]:
        assert f"/observation.images.{camera}" in paths and f"/observation.depth.{camera}" in paths
    assert {"/state", "/action"} <= paths
