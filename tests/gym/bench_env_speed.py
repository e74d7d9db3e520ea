"""Environment steps per second with one 256x256 camera, side by side in one
run: leap's River (`leap/Transition-v0`) against LeRobot's gym-aloha
(AlohaInsertion-v0, MuJoCo) and Meta-World (MT1 pick-place-v3, MuJoCo), each
in one process and as a vector of 8 (leap: LeapVectorEnv, native threads;
the others: Gymnasium's AsyncVectorEnv, a process each). Every step's
observation includes the camera frame. scripts/bench-env.sh runs it.

Usage: python bench_env_speed.py [STEPS]
"""

import os
import sys
import time

import gymnasium as gym
import numpy as np

STEPS = int(sys.argv[1]) if len(sys.argv) > 1 else 200
SIZE = 256
REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def leap_single():
    import leap_env  # noqa: F401
    return gym.make("leap/Transition-v0", job=os.path.join(REPO, "jobs/river.toml"),
                    cameras=["front"], resolution=(SIZE, SIZE), disable_env_checker=True)


def leap_vector(n):
    from leap_env import LeapVectorEnv
    return LeapVectorEnv(os.path.join(REPO, "jobs/river.toml"), n, cameras=["front"],
                         resolution=(SIZE, SIZE))


def aloha():
    import gym_aloha  # noqa: F401
    from gym_aloha.tasks import sim

    # gym-aloha's task draws three 640x480 cameras every step; drawn here is
    # the one it observes (top), at the size the others draw.
    def one_camera(self, physics):
        import collections
        obs = collections.OrderedDict()
        obs["qpos"] = self.get_qpos(physics)
        obs["qvel"] = self.get_qvel(physics)
        obs["env_state"] = self.get_env_state(physics)
        obs["images"] = {"top": physics.render(height=SIZE, width=SIZE, camera_id="top")}
        return obs

    sim.BimanualViperXTask.get_observation = one_camera
    return gym.make("gym_aloha/AlohaInsertion-v0", obs_type="pixels_agent_pos",
                    observation_width=SIZE, observation_height=SIZE,
                    visualization_width=SIZE, visualization_height=SIZE,
                    disable_env_checker=True)


class Rendered(gym.Wrapper):
    """Meta-World observes state; its camera frame is what render() draws."""

    def __init__(self, env):
        super().__init__(env)
        self.observation_space = gym.spaces.Dict({
            "state": env.observation_space,
            "pixels": gym.spaces.Box(0, 255, (SIZE, SIZE, 3), np.uint8)})

    def step(self, action):
        obs, r, term, trunc, info = self.env.step(action)
        return {"state": obs, "pixels": self.env.render()}, r, term, trunc, info

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        return {"state": obs, "pixels": self.env.render()}, info


def metaworld():
    import metaworld  # noqa: F401
    env = gym.make("Meta-World/MT1", env_name="pick-place-v3", render_mode="rgb_array",
                   width=SIZE, height=SIZE, disable_env_checker=True)
    return Rendered(env)


def leap_action(obs, rng):
    """Small joint moves about where the arm is: the arm moves every step."""
    joints = obs["agent_pos"][..., :6]
    noise = rng.normal(0, 0.05, joints.shape)
    suction = np.zeros(joints.shape[:-1] + (1,))
    return np.concatenate([joints + noise, suction], axis=-1).astype(np.float32)


def measure(make, steps, leap, vector):
    env = make()
    rng = np.random.default_rng(0)
    obs, _ = env.reset(seed=0)
    done = np.zeros(getattr(env, "num_envs", 1), dtype=bool)
    start = time.perf_counter()
    for _ in range(steps):
        action = leap_action(obs, rng) if leap else env.action_space.sample()
        obs, _, terminated, truncated, _ = env.step(action)
        if not vector and (terminated or truncated):
            obs, _ = env.reset()
    elapsed = time.perf_counter() - start
    env.close()
    return steps * getattr(env, "num_envs", 1) / elapsed


def demos(dataset):
    """The dataset's episodes: (transition, scene seed, actions)."""
    import pyarrow.parquet as pq
    from pathlib import Path
    root = Path(dataset)
    meta = pq.ParquetDataset(sorted((root / "meta/episodes").glob("*/*.parquet"))) \
        .read(columns=["episode_index", "transition", "seed"]).to_pylist()
    frames = pq.ParquetDataset(sorted((root / "data").glob("*/*.parquet"))) \
        .read(columns=["episode_index", "frame_index", "action"]).to_pandas()
    out = []
    for e in meta:
        rows = frames[frames.episode_index == e["episode_index"]].sort_values("frame_index")
        out.append((e["transition"], e["seed"], np.stack(rows.action.to_numpy()).astype(np.float32)))
    return out


def replay_single(dataset, episodes):
    from leap_env import LeapEnv
    env = LeapEnv(os.path.join(REPO, "jobs/river.toml"), cameras=["front"], resolution=(SIZE, SIZE),
                  dataset=dataset, max_episode_steps=1000)
    steps = 0
    start = time.perf_counter()
    for t, seed, actions in episodes:
        env.reset(options={"transition": t, "scene_seed": seed})
        for a in actions:
            steps += 1
            if any(env.step(a)[2:4]):
                break
    return steps / (time.perf_counter() - start)


def replay_vector(dataset, episodes, n):
    from leap_env import LeapVectorEnv
    env = LeapVectorEnv(os.path.join(REPO, "jobs/river.toml"), n, cameras=["front"],
                        resolution=(SIZE, SIZE), dataset=dataset, max_episode_steps=1000)
    steps = 0
    start = time.perf_counter()
    for first in range(0, len(episodes) - n + 1, n):
        batch = episodes[first:first + n]
        obs, _ = env.reset(options=[{"transition": t, "scene_seed": s} for t, s, _ in batch])
        for i in range(max(len(a) for _, _, a in batch)):
            hold = np.concatenate([obs["agent_pos"][:, :6], np.zeros((n, 1))], axis=1)
            actions = np.stack([a[i] if i < len(a) else hold[k] for k, (_, _, a) in enumerate(batch)])
            obs, *_ = env.step(actions.astype(np.float32))
            steps += n
    return steps / (time.perf_counter() - start)


def main():
    n = 8
    rows = [
        ("leap River, small joint moves about the arm's pose", lambda: leap_single(), lambda: leap_vector(n), True),
        ("gym-aloha AlohaInsertion-v0", aloha,
         lambda: gym.vector.AsyncVectorEnv([aloha] * n, context="forkserver"), False),
        ("Meta-World MT1 pick-place-v3", metaworld,
         lambda: gym.vector.AsyncVectorEnv([metaworld] * n, context="forkserver"), False),
    ]
    print(f"| environment ({SIZE}x{SIZE}, one camera) | one process, steps/s | vector of {n}, steps/s |")
    print("|---|---|---|")
    dataset = os.environ.get("LEAP_BENCH_DATASET")
    if dataset:
        episodes = demos(dataset)
        print(f"| leap River, the expert's {len(episodes)} demos replayed (pick, carry, place) "
              f"| {replay_single(dataset, episodes):.1f} | {replay_vector(dataset, episodes, n):.1f} |",
              flush=True)
    for name, single, vector, leap in rows:
        one = measure(single, STEPS, leap, False)
        many = measure(vector, max(STEPS // n * 2, 20), leap, True)
        print(f"| {name} | {one:.1f} | {many:.1f} |", flush=True)


if __name__ == "__main__":
    main()
