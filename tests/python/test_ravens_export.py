"""`coordinator export --format ravens` read back the way Ravens / CLIPort read
their own datasets, by a small reader written from that layout's description
(`cliport/dataset.py`): field folders color, depth, action, reward, info; one
pickle per episode, `{episode:06d}-{seed}.pkl`, each a list over steps; a step
is (obs, act, reward, info), obs = {'color': (3, H, W, 3) uint8, 'depth':
(3, H, W) float32 metres}. CLIPort's image input is fused from the three views
with the RealSense D415 camera poses; the test fuses them the same way and
checks the result against leap's own heightmap."""

import io
import json
import os
import pickle
import subprocess
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
from PIL import Image

REPO = Path(__file__).resolve().parents[2]
BIN = Path(os.environ.get("LEAP_BIN_DIR", REPO / "target" / "debug"))
FIELDS = ["color", "depth", "action", "reward", "info"]
EPISODES = 3

# Ravens' workspace and cameras (cliport/tasks/cameras.py, cliport/dataset.py).
BOUNDS = np.array([[0.25, 0.75], [-0.5, 0.5], [0.0, 0.28]])
PIXEL = 0.003125
INTRINSICS = np.array([[450.0, 0, 320.0], [0, 450.0, 240.0], [0, 0, 1]])
CAMERAS = [((1.0, 0, 0.75), (np.pi / 4, np.pi, -np.pi / 2)),
           ((0, 0.5, 0.75), (np.pi / 4.5, np.pi, np.pi / 4)),
           ((0, -0.5, 0.75), (np.pi / 4.5, np.pi, 3 * np.pi / 4))]


def run(*args):
    result = subprocess.run([str(BIN / "coordinator"), *args], cwd=REPO, capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    return result


@pytest.fixture(scope="module")
def export(tmp_path_factory):
    root = tmp_path_factory.mktemp("ravens")
    data = root / "data"
    run("submit", "jobs/hanoi.toml", "--out", str(data), "--json",
        "--set", "dataset.cameras=true", "--set", "dataset.demos_per_transition=1")
    summary = json.loads(run("export", str(data), "--format", "ravens", "--out", str(root / "out"),
                             "--limit", str(EPISODES), "--json").stdout)
    return data, root / "out", summary


def read_episodes(folder):
    """The reader: every episode of a Ravens dataset folder, with its seed."""
    names = sorted(n for n in os.listdir(folder / "action") if n.endswith(".pkl"))
    for name in names:
        seed = int(name[name.find("-") + 1:-4])
        fields = {f: pickle.load(open(folder / f / name, "rb")) for f in FIELDS}
        steps = [({"color": fields["color"][i], "depth": fields["depth"][i]},
                  fields["action"][i], fields["reward"][i], fields["info"][i])
                 for i in range(len(fields["action"]))]
        yield name, seed, steps


def euler_matrix(roll, pitch, yaw):
    """pybullet's getQuaternionFromEuler then getMatrixFromQuaternion."""
    cx, sx, cy, sy, cz, sz = np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch), np.cos(yaw), np.sin(yaw)
    rx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    return rz @ ry @ rx


def fused_heightmap(obs):
    """CLIPort's get_fused_heightmap: back-project each view, keep the highest point."""
    width = int(round((BOUNDS[0, 1] - BOUNDS[0, 0]) / PIXEL))
    height = int(round((BOUNDS[1, 1] - BOUNDS[1, 0]) / PIXEL))
    maps = []
    for depth, (position, euler) in zip(obs["depth"], CAMERAS):
        h, w = depth.shape
        px, py = np.meshgrid(np.arange(w), np.arange(h))
        cam = np.stack([(px - INTRINSICS[0, 2]) * depth / INTRINSICS[0, 0],
                        (py - INTRINSICS[1, 2]) * depth / INTRINSICS[1, 1], depth], axis=-1)
        points = cam @ euler_matrix(*euler).T + np.array(position)
        inside = ((points[..., 0] >= BOUNDS[0, 0]) & (points[..., 0] < BOUNDS[0, 1])
                  & (points[..., 1] >= BOUNDS[1, 0]) & (points[..., 1] < BOUNDS[1, 1])
                  & (points[..., 2] >= BOUNDS[2, 0]) & (points[..., 2] < BOUNDS[2, 1]))
        points = points[inside]
        points = points[np.argsort(points[:, 2])]
        ix = np.clip(np.floor((points[:, 0] - BOUNDS[0, 0]) / PIXEL).astype(int), 0, width - 1)
        iy = np.clip(np.floor((points[:, 1] - BOUNDS[1, 0]) / PIXEL).astype(int), 0, height - 1)
        hmap = np.zeros((height, width), np.float32)
        hmap[iy, ix] = points[:, 2] - BOUNDS[2, 0]
        maps.append(hmap)
    return np.max(maps, axis=0)


def leap_rows(data):
    m = json.loads((data / "manifest.json").read_text())
    rows = []
    for shard in m["shards"]:
        rows.extend(pq.read_table(data / shard["path"]).to_pylist())
    return [r for r in rows if r["success"]]


def test_the_export_has_the_ravens_layout(export):
    _, out, summary = export
    folder = out / "hanoi-train"
    assert summary["episodes"] == EPISODES and Path(summary["folder"]) == folder
    assert sorted(os.listdir(folder)) == sorted(FIELDS)
    for field in FIELDS:
        assert len(os.listdir(folder / field)) == EPISODES
    assert not [n for n in os.listdir(out) if n.startswith(".")], "a partial folder was left"


def test_episodes_hold_the_shards_views_actions_and_goals(export):
    data, out, _ = export
    rows = leap_rows(data)
    episodes = list(read_episodes(out / "hanoi-train"))
    assert len(episodes) == EPISODES
    for k, (name, seed, steps) in enumerate(episodes):
        row = rows[k]
        assert name.startswith(f"{k:06d}-") and seed == row["seed"]
        assert len(steps) == 2, "one pick-and-place, then the end"
        (obs, act, reward, info), (_, end_act, end_reward, _) = steps
        assert obs["color"].dtype == np.uint8 and obs["color"].shape == (3, 480, 640, 3)
        assert obs["depth"].dtype == np.float32 and obs["depth"].shape == (3, 480, 640)
        for c, camera in enumerate(["front", "left", "right"]):
            rgb = np.array(Image.open(io.BytesIO(row[f"observation.images.{camera}"]["bytes"])))
            np.testing.assert_array_equal(obs["color"][c], rgb)
            mm = np.array(Image.open(io.BytesIO(row[f"observation.depth.{camera}"]["bytes"])))
            np.testing.assert_allclose(obs["depth"][c], mm.astype(np.float32) / 1000, atol=1e-6)
        (p0_xyz, p0_q), (p1_xyz, p1_q) = act["pose0"], act["pose1"]
        np.testing.assert_allclose([*p0_xyz, *p0_q, *p1_xyz, *p1_q], row["action"], atol=1e-6)
        assert end_act is None and reward == 0.0 and end_reward == 1.0
        assert info["lang_goal"] == row["goal"] and info["transition"] == row["transition"]


def test_cliport_fuses_the_views_into_leaps_heightmap(export):
    data, out, _ = export
    rows = leap_rows(data)
    for k, (_, _, steps) in enumerate(read_episodes(out / "hanoi-train")):
        obs, act, _, _ = steps[0]
        fused = fused_heightmap(obs)
        assert fused.shape == (320, 160)
        ours = np.array(Image.open(io.BytesIO(rows[k]["observation.heightmap"]["bytes"]))).astype(np.float32) / 1000
        # The views miss what they cannot see (sides, under overhangs), the
        # top-down heightmap does not: compare where the views saw something.
        # Points fall into pixels by floor, leap samples pixel centres, so an
        # edge may move by one pixel: within the range of leap's 3x3 block.
        seen = fused > 0.002
        assert seen.sum() > 200, "the views show the objects"
        assert np.median(np.abs(fused[seen] - ours[seen])) < 0.002
        block = np.lib.stride_tricks.sliding_window_view(np.pad(ours, 1, mode="edge"), (3, 3))
        low, high = block.min(axis=(2, 3)) - 0.004, block.max(axis=(2, 3)) + 0.004
        inside = (fused[seen] >= low[seen]) & (fused[seen] <= high[seen])
        assert inside.mean() > 0.99, f"only {inside.mean():.3f} of seen pixels agree within a pixel and 4 mm"
        # The pick lands on something CLIPort sees as raised (xyz_to_pix).
        p0 = act["pose0"][0]
        u = int(round((p0[1] - BOUNDS[1, 0]) / PIXEL))
        v = int(round((p0[0] - BOUNDS[0, 0]) / PIXEL))
        assert fused[u, v] > 0.005, f"pick pixel ({u}, {v}) is at {fused[u, v]:.4f} m"


def test_a_dataset_without_views_is_refused_with_what_to_do(tmp_path):
    data = tmp_path / "data"
    run("submit", "jobs/hanoi.toml", "--out", str(data), "--set", "dataset.demos_per_transition=1")
    result = subprocess.run([str(BIN / "coordinator"), "export", str(data), "--out", str(tmp_path / "out")],
                            cwd=REPO, capture_output=True, text=True)
    assert result.returncode != 0
    assert "dataset.cameras=true" in result.stderr, result.stderr
    assert not (tmp_path / "out" / "hanoi-train").exists()


def test_a_failed_export_leaves_nothing_behind(export, tmp_path):
    """A tester's export that failed midway left OUT/.NAME-SPLIT.partial/."""
    data, _, _ = export
    damaged = tmp_path / "damaged"
    subprocess.run(["cp", "-r", str(data), str(damaged)], check=True)
    m = json.loads((damaged / "manifest.json").read_text())
    # Same size, so the export's size check passes; the Parquet pages do not decode.
    shard = damaged / m["shards"][0]["path"]
    raw = bytearray(shard.read_bytes())
    middle = len(raw) // 2
    raw[middle - 4096:middle + 4096] = bytes(8192)
    shard.write_bytes(bytes(raw))
    out = tmp_path / "out"
    result = subprocess.run([str(BIN / "coordinator"), "export", str(damaged), "--out", str(out)],
                            cwd=REPO, capture_output=True, text=True)
    assert result.returncode != 0, result.stdout
    assert "error:" in result.stderr
    left = sorted(p.name for p in out.iterdir()) if out.exists() else []
    assert left == [], left
