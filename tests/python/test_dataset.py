"""Dataset checks from the Python side, as users load it: pyarrow, pandas, HF
`datasets` and every field the LeRobot v3.0 loader requires.

Builds each shipped task (one seed) with the real coordinator binary. Run through
scripts/test.sh, which sets LEAP_BIN_DIR and provides the venv."""

import hashlib
import io
import json
import os
import subprocess
from pathlib import Path

import datasets
import pandas as pd
import pyarrow.parquet as pq
import pytest
from PIL import Image

REPO = Path(__file__).resolve().parents[2]
BIN = Path(os.environ.get("LEAP_BIN_DIR", REPO / "target" / "debug"))


@pytest.fixture(scope="module", params=["hanoi", "river", "chess"])
def dataset(request, tmp_path_factory):
    out = tmp_path_factory.mktemp(request.param)
    result = subprocess.run(
        [str(BIN / "coordinator"), "submit", f"jobs/{request.param}.toml", "--out", str(out), "--json",
         "--set", "dataset.demos_per_transition=1"],
        cwd=REPO, capture_output=True, text=True, check=False)
    assert result.returncode == 0, result.stderr
    return out, json.loads(result.stdout)


def manifest(out):
    return json.loads((out / "manifest.json").read_text())


def test_shards_match_the_manifest(dataset):
    out, summary = dataset
    m = manifest(out)
    assert m["counts"]["demos"] == summary["demos"] == sum(s["rows"] for s in m["shards"])
    for shard in m["shards"]:
        data = (out / shard["path"]).read_bytes()
        assert len(data) == shard["bytes"]
        assert hashlib.sha256(data).hexdigest() == shard["sha256"]
        assert pq.read_metadata(out / shard["path"]).num_rows == shard["rows"]


def test_every_transition_is_present_with_a_goal(dataset):
    out, _ = dataset
    m = manifest(out)
    smsl = json.loads((out / m["smsl"]).read_text())
    table = pd.concat([pq.read_table(out / s["path"], columns=["transition", "goal", "success", "seed"]).to_pandas()
                       for s in m["shards"]])
    assert sorted(table["transition"]) == [t["id"] for t in smsl["transitions"]]
    assert (table["goal"].str.len() > 0).all()
    goals = {t["id"]: t["goal"] for t in smsl["transitions"]}
    assert all(goals[t] == g for t, g in zip(table["transition"], table["goal"]))
    failed = {f["episode_index"] for f in m["failures"]}
    assert (~table["success"]).sum() == len(failed) == m["counts"]["failed"]


def test_no_column_a_loader_sees_is_null(dataset):
    # torch's default_collate refuses None: every column must be filled, failures included.
    out, _ = dataset
    m = manifest(out)
    for shard in m["shards"]:
        table = pq.read_table(out / shard["path"])
        for name in table.column_names:
            assert table.column(name).null_count == 0, (shard["path"], name)
            if name.startswith("observation."):
                assert table.column(name).combine_chunks().field("bytes").null_count == 0, name
        assert not table.schema.field("failure").nullable
        success = table.column("success").to_pylist()
        failure = table.column("failure").to_pylist()
        assert all((reason == "") == ok for ok, reason in zip(success, failure))


def test_images_decode(dataset):
    out, _ = dataset
    m = manifest(out)
    table = pq.read_table(out / m["shards"][0]["path"])
    row = table.slice(0, 1).to_pylist()[0]
    colour = Image.open(io.BytesIO(row["observation.image"]["bytes"]))
    assert colour.size == (160, 320) and colour.mode == "RGB"
    height = Image.open(io.BytesIO(row["observation.heightmap"]["bytes"]))
    assert height.size == (160, 320) and height.mode.startswith("I")
    assert len(row["action"]) == 14


def test_lerobot_v3_fields(dataset):
    out, _ = dataset
    m = manifest(out)
    info = json.loads((out / "meta/info.json").read_text())
    for key in ["codebase_version", "fps", "features", "total_episodes", "total_frames", "total_tasks",
                "chunks_size", "data_path", "video_path", "robot_type", "splits"]:
        assert key in info, key
    assert info["codebase_version"] == "v3.0"
    assert info["video_path"] is None
    assert info["total_episodes"] == info["total_frames"] == m["counts"]["demos"]
    assert info["splits"] == {"train": f"0:{m['counts']['demos']}"}
    for name, feature in info["features"].items():
        assert {"dtype", "shape", "names"} <= feature.keys(), name
        if "depth" in name or "heightmap" in name:
            assert feature["info"]["is_depth_map"] is True
            assert feature["info"]["depth_unit"] == "mm"
    # Data files: at the templated paths, with exactly the declared features as columns.
    for shard in m["shards"]:
        assert shard["path"].startswith("data/chunk-") and shard["path"].endswith(".parquet")
        schema = pq.read_schema(out / shard["path"])
        assert set(schema.names) == set(info["features"]), shard["path"]
        assert str(schema.field("timestamp").type) == "float"
        for col in ["frame_index", "episode_index", "index", "task_index"]:
            assert str(schema.field(col).type) == "int64", col
        assert str(schema.field("observation.image").type) == "struct<bytes: binary, path: string>"
        assert str(schema.field("action").type).startswith("fixed_size_list<item: float>[14]")
        assert b"huggingface" in schema.metadata
    # tasks.parquet: a frame indexed by the task string.
    tasks = pd.read_parquet(out / "meta/tasks.parquet")
    assert tasks.index.name == "task" and list(tasks.columns) == ["task_index"]
    assert len(tasks) == info["total_tasks"]
    assert all(isinstance(t, str) and t for t in tasks.index)
    # Episodes: every required column; ranges agree with the data files.
    episodes = pd.read_parquet(out / "meta/episodes/chunk-000/file-000.parquet")
    for col in ["episode_index", "tasks", "length", "data/chunk_index", "data/file_index", "dataset_from_index",
                "dataset_to_index", "meta/episodes/chunk_index", "meta/episodes/file_index"]:
        assert col in episodes.columns, col
    assert list(episodes["episode_index"]) == list(range(info["total_episodes"]))
    frames = pd.concat([pq.read_table(out / s["path"], columns=["episode_index", "index", "task_index"]).to_pandas()
                        for s in m["shards"]])
    assert sorted(frames["index"]) == list(range(info["total_frames"]))
    first = episodes.iloc[0]
    shard = info["data_path"].format(chunk_index=first["data/chunk_index"], file_index=first["data/file_index"])
    in_file = pq.read_table(out / shard, columns=["episode_index"]).to_pandas()
    assert first["episode_index"] in set(in_file["episode_index"])
    task_of = dict(zip(tasks["task_index"], tasks.index))
    goals = pd.concat([pq.read_table(out / s["path"], columns=["task_index", "goal"]).to_pandas() for s in m["shards"]])
    assert all(task_of[i] == g for i, g in zip(goals["task_index"], goals["goal"]))
    # Stats for every numeric and image feature.
    stats = json.loads((out / "meta/stats.json").read_text())
    for name, feature in info["features"].items():
        if feature["dtype"] in ("image", "float32") or name in ("episode_index", "index", "task_index"):
            assert {"min", "max", "mean", "std", "count"} <= stats[name].keys(), name
    assert len(stats["observation.image"]["mean"]) == 3


def test_hf_datasets_decodes_images(dataset):
    out, _ = dataset
    m = manifest(out)
    ds = datasets.Dataset.from_parquet(str(out / m["shards"][0]["path"]))
    assert ds.features["observation.image"].__class__.__name__ == "Image"
    sample = ds[0]
    assert sample["observation.image"].size == (160, 320)
    assert len(sample["action"]) == 14
