"""The trainer's checkpoint from the Python side: `model.safetensors` loads with
the `safetensors` package, and its tensor names and shapes are exactly what
`config.json` describes. Built with the real coordinator and trainer binaries
(scripts/test.sh sets LEAP_BIN_DIR)."""

import json
import os
import subprocess
from pathlib import Path

from safetensors.numpy import load_file

REPO = Path(__file__).resolve().parents[2]
BIN = Path(os.environ.get("LEAP_BIN_DIR", REPO / "target" / "debug"))


def run(*args):
    result = subprocess.run([str(a) for a in args], cwd=REPO, capture_output=True, text=True, check=False)
    assert result.returncode == 0, result.stderr
    return result


def expected_shapes(config):
    m = config["model"]
    w, depth, lang = m["width"], m["depth"], m["lang_dim"]
    vocab = len(config["vocabulary"]) + 2
    shapes = {
        "words.weight": [vocab, m["word_dim"]],
        "lang.weight": [lang, m["max_words"] * m["word_dim"]],
        "lang.bias": [lang],
    }
    for net, out in [("attention", 1), ("key", m["features"]), ("query", m["features"])]:
        shapes[f"{net}.stem.weight"] = [w, 6, 3, 3]
        shapes[f"{net}.stem.bias"] = [w]
        for s in range(depth):
            shapes[f"{net}.down{s}.weight"] = [w << (s + 1), w << s, 3, 3]
            shapes[f"{net}.down{s}.bias"] = [w << (s + 1)]
            shapes[f"{net}.up{s}.weight"] = [w << s, w << (s + 1), 3, 3]
            shapes[f"{net}.up{s}.bias"] = [w << s]
        for s in range(depth + 1):
            shapes[f"{net}.film{s}.weight"] = [w << s, lang]
            shapes[f"{net}.film{s}.bias"] = [w << s]
        shapes[f"{net}.head.weight"] = [out, w, 1, 1]
        shapes[f"{net}.head.bias"] = [out]
    return shapes


def test_a_checkpoint_loads_with_safetensors_and_matches_its_config(tmp_path):
    data = tmp_path / "hanoi"
    run(BIN / "coordinator", "submit", "jobs/hanoi.toml", "--out", data, "--set", "dataset.demos_per_transition=2")
    model = tmp_path / "model"
    run(BIN / "trainer", "train", "--dataset", data, "--out", model, "--steps", "3",
        "--set", "train.every=3", "--set", "model.width=8", "--set", "model.depth=2")
    config = json.loads((model / "config.json").read_text())
    assert config["task"] == "hanoi" and len(config["operations"]) == 9
    tensors = load_file(str(model / "model.safetensors"))
    shapes = {name: list(t.shape) for name, t in tensors.items()}
    assert shapes == expected_shapes(config)
    assert all(str(t.dtype) == "float32" for t in tensors.values())
