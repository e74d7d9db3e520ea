"""leap as an environment `lerobot-eval` knows (lerobot 0.6.1's plugin
mechanism): `--env.discover_packages_path=leap_env.lerobot --env.type=leap`.

    lerobot-eval --policy.path=CHECKPOINT --env.discover_packages_path=leap_env.lerobot \\
        --env.type=leap --env.job=jobs/river.toml --env.per_operation=true \\
        --eval.n_episodes=10 --eval.batch_size=1

`--env.task` is `Transition-v0` (one transition per episode; with
`per_operation`, one group of episodes per operation, so that lerobot-eval
reports success per operation as `trainer eval` does) or `Puzzle-v0` (whole
puzzles, initial state to `[goal]`). The observation's cameras and size
default to the job file's; a policy trained on a leap trajectory dataset of
that job file takes them unchanged.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import gymnasium as gym
from gymnasium.vector import AutoresetMode
from lerobot.configs import FeatureType, PolicyFeature
from lerobot.envs.configs import EnvConfig
from lerobot.utils.constants import ACTION, OBS_IMAGES, OBS_STATE

import leap_env  # noqa: F401  (registers leap/Transition-v0 and leap/Puzzle-v0)

from ..envs import ACTION_LEN, STATE_LEN, simulation


@EnvConfig.register_subclass("leap")
@dataclass
class LeapEnvConfig(EnvConfig):
    """`--env.type=leap`: a leap job file's task."""

    task: str | None = "Transition-v0"
    job: str = "jobs/river.toml"
    # `KEY=VALUE` overrides of the job file, as `--set` takes them.
    overrides: list[str] = field(default_factory=list)
    fps: int = 0  # 0: the job's dataset.fps
    episode_length: int = 300
    cameras: list[str] = field(default_factory=lambda: ["front", "left", "right"])
    observation_width: int = 0  # 0: the job's dataset.resolution
    observation_height: int = 0
    # One group of episodes per operation (Transition-v0 only).
    per_operation: bool = False
    # A leap dataset of the job: episodes start from its stored scenes.
    dataset: str | None = None
    render_mode: str = "rgb_array"
    features: dict[str, PolicyFeature] = field(default_factory=dict)
    features_map: dict[str, str] = field(default_factory=dict)

    def __post_init__(self):
        if self.task not in ("Transition-v0", "Puzzle-v0"):
            raise ValueError(f"--env.task={self.task}: leap's are Transition-v0 and Puzzle-v0")
        sim = simulation(self.job, tuple(self.overrides))
        width, height = sim.resolution
        self.observation_width = self.observation_width or width
        self.observation_height = self.observation_height or height
        self.fps = self.fps or sim.fps
        self.features = {
            ACTION: PolicyFeature(type=FeatureType.ACTION, shape=(ACTION_LEN,)),
            "agent_pos": PolicyFeature(type=FeatureType.STATE, shape=(STATE_LEN,)),
        }
        self.features_map = {ACTION: ACTION, "agent_pos": OBS_STATE}
        for camera in self.cameras:
            self.features[f"pixels/{camera}"] = PolicyFeature(
                type=FeatureType.VISUAL, shape=(self.observation_height, self.observation_width, 3))
            self.features_map[f"pixels/{camera}"] = f"{OBS_IMAGES}.{camera}"

    @property
    def package_name(self) -> str:
        return "leap_env"

    @property
    def gym_id(self) -> str:
        return f"leap/{self.task}"

    @property
    def gym_kwargs(self) -> dict:
        kwargs = {
            "job": self.job,
            "overrides": list(self.overrides),
            "cameras": list(self.cameras),
            "resolution": (self.observation_width, self.observation_height),
            "max_episode_steps": self.episode_length,
            "render_mode": self.render_mode,
        }
        if self.dataset is not None:
            kwargs["dataset"] = self.dataset
        return kwargs

    def create_envs(self, n_envs: int, use_async_envs: bool = False):
        if not self.per_operation:
            return super().create_envs(n_envs, use_async_envs)
        if self.task != "Transition-v0":
            raise ValueError("--env.per_operation=true groups transitions; use --env.task=Transition-v0")
        sim = simulation(self.job, tuple(self.overrides))
        used = sorted({op for op, _, _, _ in sim.transitions})
        kwargs = self.gym_kwargs
        envs = {}
        for op in used:
            name = sim.operations[op]

            def make(name=name):
                return gym.make(self.gym_id, disable_env_checker=True, operation=name, **kwargs)

            # As lerobot's own create_envs makes them.
            envs[name] = {0: gym.vector.SyncVectorEnv([make for _ in range(n_envs)],
                                                       autoreset_mode=AutoresetMode.SAME_STEP)}
        return envs


__all__ = ["LeapEnvConfig"]
