"""leap_env, the wheel scripts/wheel.sh builds (PyO3 + maturin), as
Gymnasium and lerobot-eval use it: the environment checker passes, a
recorded trajectory episode's actions replayed from its stored scene reach
its end state, seeds and actions give the same observations bit for bit,
the vector form matches single environments, bad input is a Python
exception, and lerobot-eval scores a LeRobot policy in it. scripts/test.sh
runs it from the LeRobot venv after installing the wheel."""

import json
import math
import os
import subprocess
from pathlib import Path

import gymnasium as gym
import numpy as np
import pyarrow.parquet as pq
import pytest
from gymnasium.utils.env_checker import check_env

import leap_env
from leap_env import LeapEnv, LeapVectorEnv

REPO = Path(__file__).resolve().parents[2]
BIN = Path(os.environ.get("LEAP_BIN_DIR", REPO / "target" / "debug"))
RIVER = str(REPO / "jobs" / "river.toml")
SMALL = dict(cameras=["front"], resolution=(64, 48))


@pytest.fixture(scope="module")
def river_trajectories(tmp_path_factory):
    """A small River trajectory dataset: one demo per transition, colour only."""
    out = tmp_path_factory.mktemp("river-trajectories")
    args = [str(BIN / "coordinator"), "submit", RIVER, "--out", str(out), "--json",
            "--set", "dataset.record=trajectory", "--set", "dataset.demos_per_transition=1",
            "--set", "dataset.depth=false", "--set", "dataset.resolution=[96, 72]"]
    result = subprocess.run(args, cwd=REPO, capture_output=True, text=True, check=False)
    assert result.returncode == 0, result.stderr
    return out


def episodes_of(root):
    files = sorted((root / "meta" / "episodes").glob("chunk-*/file-*.parquet"))
    columns = ["episode_index", "transition", "seed", "to_name", "success", "length"]
    return pq.ParquetDataset(files).read(columns=columns).to_pylist()


def actions_of(root, episode):
    files = sorted((root / "data").glob("chunk-*/file-*.parquet"))
    frames = pq.ParquetDataset(files, filters=[("episode_index", "=", episode)]) \
        .read(columns=["action", "frame_index"]).to_pydict()
    order = np.argsort(frames["frame_index"])
    return np.array(frames["action"], dtype=np.float32)[order]


def test_gymnasium_env_checker_passes_for_both_environments():
    for env_id, extra in [("leap/Transition-v0", {}), ("leap/Puzzle-v0", {}),
                          ("leap/Transition-v0", {"depth": True, "cameras": ["front", "left"]})]:
        env = gym.make(env_id, job=RIVER, render_mode="rgb_array", **{**SMALL, **extra})
        check_env(env.unwrapped)
        obs, info = env.reset(seed=3)
        assert obs["agent_pos"].shape == (leap_env.STATE_LEN,) and obs["agent_pos"].dtype == np.float32
        assert obs["pixels"]["front"].shape == (48, 64, 3)
        if extra.get("depth"):
            assert obs["depth"]["left"].dtype == np.uint16
            # The table is about a metre from the front camera: millimetres.
            assert 300 < np.median(obs["depth"]["front"]) < 3000
        assert env.render().shape == (48, 64, 3)
        assert env.unwrapped.task_description == info["goal"] != ""
        env.close()


def test_a_recorded_episode_replayed_reaches_its_end_state(river_trajectories):
    episodes = [e for e in episodes_of(river_trajectories) if e["success"]]
    assert len(episodes) >= 80
    env = LeapEnv(RIVER, dataset=river_trajectories, cameras=[], max_episode_steps=1000)
    for e in episodes[::9]:
        env.reset(seed=0, options={"transition": e["transition"], "scene_seed": e["seed"]})
        actions = actions_of(river_trajectories, e["episode_index"])
        assert len(actions) == e["length"]
        ended = None
        for k, a in enumerate(actions):
            _, reward, terminated, truncated, info = env.step(a)
            if terminated or truncated:
                ended = (k, reward, terminated, info)
                break
        assert ended is not None, f"episode {e['episode_index']} never ended"
        k, reward, terminated, info = ended
        assert terminated and reward == 1.0 and info["is_success"], info
        assert env.seen_state() == e["to_name"] == env.target_state()


def test_the_same_seed_and_actions_give_the_same_observations():
    def run(seed):
        env = LeapEnv(RIVER, depth=True, **SMALL)
        obs, _ = env.reset(seed=seed)
        seen = [obs]
        rng = np.random.default_rng(0)
        for _ in range(6):
            a = np.append(obs["agent_pos"][:6] + rng.normal(0, 0.05, 6), 0.0).astype(np.float32)
            obs, *_ = env.step(a)
            seen.append(obs)
        return seen

    def same(a, b):
        return all(np.array_equal(x["agent_pos"], y["agent_pos"])
                   and np.array_equal(x["pixels"]["front"], y["pixels"]["front"])
                   and np.array_equal(x["depth"]["front"], y["depth"]["front"])
                   for x, y in zip(a, b))

    assert same(run(11), run(11))
    assert not same(run(11), run(12))


def test_the_vector_form_steps_as_single_environments_do():
    n = 3
    vector = LeapVectorEnv(RIVER, n, **SMALL)
    singles = [LeapEnv(RIVER, **SMALL) for _ in range(n)]
    obs, info = vector.reset(seed=[5, 6, 7])
    firsts = [env.reset(seed=s)[0] for env, s in zip(singles, [5, 6, 7])]
    assert np.array_equal(obs["pixels"]["front"], np.stack([f["pixels"]["front"] for f in firsts]))
    assert list(info["transition"]) == [env._episode.transition for env in singles]
    rng = np.random.default_rng(1)
    for _ in range(4):
        actions = np.stack([np.append(f["agent_pos"][:6], 0.0) for f in firsts]).astype(np.float32)
        actions[:, :6] += rng.normal(0, 0.05, (n, 6)).astype(np.float32)
        obs, rewards, terminated, truncated, infos = vector.step(actions)
        firsts = []
        for k, env in enumerate(singles):
            o, r, term, trunc, _ = env.step(actions[k])
            firsts.append(o)
            assert np.array_equal(obs["agent_pos"][k], o["agent_pos"])
            assert np.array_equal(obs["pixels"]["front"][k], o["pixels"]["front"])
            assert (rewards[k], terminated[k], truncated[k]) == (r, term, trunc)
    # An episode that ended is reset on the next step (Gymnasium's default).
    short = LeapVectorEnv(RIVER, 2, max_episode_steps=2, **SMALL)
    obs, _ = short.reset(seed=1)
    hold = np.stack([np.append(p[:6], 0.0) for p in obs["agent_pos"]]).astype(np.float32)
    short.step(hold)
    _, _, _, truncated, _ = short.step(hold)
    assert truncated.all()
    _, rewards, terminated, truncated, infos = short.step(hold)
    assert not truncated.any() and list(infos["steps"]) == [0, 0]


def test_bad_input_is_a_clear_python_exception():
    with pytest.raises(ValueError, match="no-such.toml"):
        LeapEnv(str(REPO / "jobs" / "no-such.toml"))
    with pytest.raises(ValueError, match="does not exist in river"):
        LeapEnv(RIVER, transition=10_000)
    with pytest.raises(ValueError, match="no camera 'top'"):
        LeapEnv(RIVER, cameras=["top"])
    with pytest.raises(ValueError, match="no operation 'fly'"):
        LeapEnv(RIVER, operation="fly")
    env = LeapEnv(RIVER, max_episode_steps=2, **SMALL)
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(7, np.float32))
    with pytest.raises(ValueError, match="transition -1 does not exist"):
        env.reset(options={"transition": -1})
    with pytest.raises(ValueError, match="unknown reset options"):
        env.reset(options={"transiton": 1})
    obs, _ = env.reset(seed=0)
    with pytest.raises(ValueError, match=r"shape \(7,\)"):
        env.step(np.zeros(6, np.float32))
    with pytest.raises(ValueError, match="not finite"):
        env.step(np.array([math.nan] + [0.0] * 6, np.float32))
    hold = np.append(obs["agent_pos"][:6], 0.0)
    env.step(hold)
    *_, truncated, _ = env.step(hold)
    assert truncated
    with pytest.raises(RuntimeError, match="call reset"):
        env.step(hold)
    # The native layer checks what it is given too.
    episode = env.sim.episode(0, 0, ["front"], 64, 48, 5)
    with pytest.raises(ValueError, match="not 3"):
        episode.step(np.zeros(3, np.float32).tobytes())
    with pytest.raises(ValueError, match="1 to 4096 pixels"):
        env.sim.episode(0, 0, ["front"], 0, 48, 5)


def test_success_counts_per_operation_when_the_environment_is_restricted():
    env = LeapEnv(RIVER, operation="move_human_from_red_land_to_boat", **SMALL)
    for seed in range(3):
        _, info = env.reset(seed=seed)
        assert info["operation"] == "move_human_from_red_land_to_boat"


def test_lerobot_eval_scores_a_policy_trained_on_leap_trajectories(river_trajectories, tmp_path):
    env = dict(os.environ, HF_HUB_OFFLINE="1", HF_DATASETS_OFFLINE="1")
    bin_dir = Path(os.sys.executable).parent
    train = tmp_path / "act"
    result = subprocess.run(
        [str(bin_dir / "lerobot-train"), "--dataset.repo_id=leap/river",
         f"--dataset.root={river_trajectories}", "--policy.type=act", "--policy.device=cpu",
         "--policy.push_to_hub=false", "--policy.pretrained_backbone_weights=null",
         "--policy.chunk_size=10", "--policy.n_action_steps=10", "--steps=2", "--batch_size=2",
         "--num_workers=0", "--save_freq=2", "--wandb.enable=false", f"--output_dir={train}"],
        capture_output=True, text=True, env=env, check=False, timeout=900)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    checkpoint = next(train.glob("checkpoints/*/pretrained_model"))
    out = tmp_path / "eval"
    result = subprocess.run(
        [str(bin_dir / "lerobot-eval"), f"--policy.path={checkpoint}", "--policy.device=cpu",
         "--env.discover_packages_path=leap_env.lerobot", "--env.type=leap",
         f"--env.job={RIVER}", "--env.episode_length=12", "--env.per_operation=true",
         "--eval.n_episodes=1", "--eval.batch_size=1", f"--output_dir={out}"],
        capture_output=True, text=True, env=env, check=False, timeout=900, cwd=REPO)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    info = json.loads((out / "eval_info.json").read_text())
    # Success per operation, as `trainer eval` reports it: River's 16
    # operations that some transition uses, one episode each.
    groups = info["per_group"]
    assert len(groups) == 16 and "move_human_from_red_land_to_boat" in groups, sorted(groups)
    assert all(g["n_episodes"] == 1 and 0.0 <= g["pc_success"] <= 100.0 for g in groups.values())
    assert info["overall"]["n_episodes"] == 16
    assert "pc_success" in result.stdout + result.stderr
    # Whole puzzles too.
    result = subprocess.run(
        [str(bin_dir / "lerobot-eval"), f"--policy.path={checkpoint}", "--policy.device=cpu",
         "--env.discover_packages_path=leap_env.lerobot", "--env.type=leap",
         "--env.task=Puzzle-v0", f"--env.job={RIVER}", "--env.episode_length=8",
         "--eval.n_episodes=2", "--eval.batch_size=2", f"--output_dir={tmp_path / 'puzzle'}"],
        capture_output=True, text=True, env=env, check=False, timeout=900, cwd=REPO)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    info = json.loads((tmp_path / "puzzle" / "eval_info.json").read_text())
    assert info["overall"]["n_episodes"] == 2
