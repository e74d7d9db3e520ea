"""leap's simulator as Gymnasium environments.

`LeapEnv` is one episode at a time: of a transition (from a scene of its
source state to its next state) or of the whole puzzle (from the initial
state to the job file's `[goal]`). Observations and actions are the
features of leap's trajectory datasets (`dataset.record = "trajectory"`):

- `agent_pos` (`observation.state`): six joint positions (radians), suction
  (0 or 1), the suction tip's position (metres) and quaternion `[x, y, z, w]`;
- `pixels/CAMERA` (`observation.images.CAMERA`): colour, uint8 (H, W, 3);
- `depth/CAMERA` (`observation.depth.CAMERA`, if asked): uint16 (H, W), mm;
- the action: six joint targets reached at the end of the frame (radians,
  kept within +-2 pi; no joint moves faster than the expert's 0.04 rad a
  physics step), then suction (on above 0.5).

One step is one frame of the job's `dataset.fps`. Reward is 1 on the step
that reaches the goal (the classifier sees the next state, the entity within
the task's tolerance; or the goal state), else 0; an entity at no position
or a transition's scene in a third state terminates as a failure. The
simulation is leap's own (Rust, `leap_env._native`); the same seed and
actions give the same observations bit for bit.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from . import _native

ACTION_LEN = _native.ACTION_LEN
STATE_LEN = _native.STATE_LEN
DEFAULT_MAX_STEPS = 300


_SIMULATIONS: dict = {}


def simulation(job: str | Path, overrides: tuple[str, ...] = ()) -> _native.Simulation:
    """The planned machine and scene of `job` with `overrides`, loaded once
    per process and shared by every environment of it (it is read only)."""
    key = (str(Path(job).resolve()), tuple(str(o) for o in overrides))
    if key not in _SIMULATIONS:
        _SIMULATIONS[key] = _native.Simulation(str(job), list(key[1]))
    return _SIMULATIONS[key]


def _joint_box() -> spaces.Box:
    low = np.array([-2 * math.pi] * 6 + [0.0], dtype=np.float32)
    high = np.array([2 * math.pi] * 6 + [1.0], dtype=np.float32)
    return spaces.Box(low=low, high=high, dtype=np.float32)


class LeapEnv(gym.Env):
    """One job file's task as a Gymnasium environment.

    Args:
        job: the job file's path (`jobs/river.toml`).
        puzzle: whole puzzles instead of single transitions.
        overrides: `KEY=VALUE` settings, as `--set` takes them.
        transition: the transition every episode plays (default: drawn by
            `reset(seed=...)` from those allowed); `reset(options=
            {"transition": id})` picks one for an episode.
        operation: only transitions of this operation (a name), e.g. for
            success per operation.
        cameras: camera names (default: all, `front`, `left`, `right`).
        resolution: `(width, height)` of every camera (default: the job's
            `dataset.resolution`).
        depth: also observe depth.
        max_episode_steps: steps after which an episode is truncated.
        render_mode: `None` or `"rgb_array"` (the first camera's view).
        dataset: a leap dataset built from this job file: transition
            episodes start from its stored scenes of their source state
            (`states/seed-N.json`, the scenes its demos started from; the seed
            drawn by `reset`, or `options={"scene_seed": N}`) instead of scenes
            drawn afresh.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(
        self,
        job: str | Path,
        *,
        puzzle: bool = False,
        overrides: tuple[str, ...] | list[str] = (),
        transition: int | None = None,
        operation: str | None = None,
        cameras: list[str] | None = None,
        resolution: tuple[int, int] | None = None,
        depth: bool = False,
        max_episode_steps: int = DEFAULT_MAX_STEPS,
        render_mode: str | None = None,
        dataset: str | Path | None = None,
    ):
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode {render_mode!r}: leap renders 'rgb_array' only")
        if not (isinstance(max_episode_steps, int) and max_episode_steps > 0):
            raise ValueError(f"max_episode_steps must be a whole number above 0, not {max_episode_steps!r}")
        self.job = str(job)
        self.sim = simulation(self.job, tuple(overrides))
        self.puzzle = puzzle
        self.render_mode = render_mode
        self.metadata = dict(self.metadata, render_fps=self.sim.fps)
        self.cameras = list(self.sim.cameras if cameras is None else cameras)
        unknown = [c for c in self.cameras if c not in self.sim.cameras]
        if unknown:
            raise ValueError(f"no camera {unknown[0]!r}; the cameras: {', '.join(self.sim.cameras)}")
        if render_mode == "rgb_array" and not self.cameras:
            raise ValueError("render_mode='rgb_array' draws the first camera; name at least one")
        self.width, self.height = (int(v) for v in (resolution or self.sim.resolution))
        self.depth = bool(depth)
        self._max_episode_steps = max_episode_steps
        self.operations = self.sim.operations
        transitions = self.sim.transitions
        self.goals = [goal for _, goal, _, _ in transitions]
        self._operation_of = [op for op, _, _, _ in transitions]
        self._source_of = [source for _, _, source, _ in transitions]
        self._scenes = self._stored_scenes(dataset)
        self._pool = self._transitions(transitions, transition, operation)

        observation = {"agent_pos": spaces.Box(-np.inf, np.inf, (STATE_LEN,), np.float32)}
        if self.cameras:
            observation["pixels"] = spaces.Dict(
                {c: spaces.Box(0, 255, (self.height, self.width, 3), np.uint8) for c in self.cameras})
            if self.depth:
                observation["depth"] = spaces.Dict(
                    {c: spaces.Box(0, 65535, (self.height, self.width), np.uint16) for c in self.cameras})
        self.observation_space = spaces.Dict(observation)
        self.action_space = _joint_box()
        self.state_names = self.sim.state_names
        self.action_names = self.sim.action_names

        self.task_description = ""
        self.task = ""
        self._episode = None
        self._last = None

    def _transitions(self, transitions, transition, operation) -> list[int]:
        if self.puzzle:
            if transition is not None or operation is not None:
                raise ValueError("a whole puzzle has no transition or operation to choose")
            return []
        if transition is not None:
            self._check_transition(transition, len(transitions))
            return [transition]
        if operation is not None:
            if operation not in self.operations:
                raise ValueError(f"no operation {operation!r} in {self.sim.task}; "
                                 f"its operations: {', '.join(self.operations[:8])}"
                                 + (", ..." if len(self.operations) > 8 else ""))
            op = self.operations.index(operation)
            pool = [t for t, (o, _, _, _) in enumerate(transitions) if o == op]
            if not pool:
                raise ValueError(f"operation {operation!r} is in no transition of {self.sim.task}")
            return pool
        return list(range(len(transitions)))

    def _stored_scenes(self, dataset) -> dict[int, list]:
        if dataset is None:
            return {}
        folder = Path(dataset) / "states"
        files = sorted(folder.glob("seed-*.json"))
        if not files:
            raise ValueError(f"{folder}: no stored scenes (states/seed-N.json); is {dataset} a leap "
                             "dataset built from the job file's state machine?")
        scenes = {}
        for f in files:
            stored = json.loads(f.read_text())
            states = {entry["state"]: entry["poses"] for entry in stored["states"]}
            scenes[int(stored["seed"])] = states
        return scenes

    def _check_transition(self, transition: Any, count: int) -> None:
        if not isinstance(transition, (int, np.integer)) or isinstance(transition, bool) \
                or not 0 <= int(transition) < count:
            raise ValueError(f"transition {transition!r} does not exist in {self.sim.task} "
                             f"(it has {count}: 0 to {count - 1})")

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        options = dict(options or {})
        transition = options.pop("transition", None)
        options.pop("lerobot_new_rollout", None)  # lerobot-eval's mark of a fresh rollout
        if self.puzzle:
            if transition is not None:
                raise ValueError("a whole puzzle has no transition to choose")
        elif transition is None:
            transition = self._pool[int(self.np_random.integers(len(self._pool)))]
        else:
            self._check_transition(transition, len(self.goals))
            transition = int(transition)
        scene_seed = int(self.np_random.integers(2**63 - 1))
        stored = options.pop("scene_seed", None)
        if options:
            raise ValueError(f"unknown reset options {sorted(options)}; leap takes 'transition' "
                             "and 'scene_seed'")
        scene = None
        if self._scenes and transition is not None:
            seeds = sorted(self._scenes)
            if stored is None:
                stored = seeds[int(self.np_random.integers(len(seeds)))]
            if stored not in self._scenes:
                raise ValueError(f"the dataset stores scenes of seeds {seeds}, not {stored!r}")
            poses = self._scenes[stored].get(self._source_of[transition])
            if poses is None:
                raise ValueError(f"the dataset stores no scene of transition {transition}'s source state")
            scene = json.dumps(poses)
        elif stored is not None:
            raise ValueError("scene_seed picks a dataset's stored scene: give the environment "
                             "dataset=... (and a transition episode)")
        self._episode = self.sim.episode(transition, scene_seed, self.cameras, self.width,
                                         self.height, self._max_episode_steps, scene)
        self.task_description = self._episode.text
        self.task = self.task_description
        self._last = self._observe()
        return self._last, self._info(False, None)

    def step(self, action):
        if self._episode is None:
            raise RuntimeError("call reset() before step()")
        a = np.asarray(action, dtype=np.float32)
        if a.shape != (ACTION_LEN,):
            raise ValueError(f"an action has shape ({ACTION_LEN},): six joint targets in radians, "
                             f"then suction; not {a.shape}")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"the action holds a number that is not finite: {a.tolist()}")
        terminated, truncated, success, failure = self._episode.step(a.tobytes())
        self._last = self._observe()
        return self._last, float(success), terminated, truncated, self._info(success, failure)

    def _observe(self) -> dict:
        views = self._episode.views(self.depth) if self.cameras else []
        return self._observation(self._episode.state(), views)

    def _observation(self, state: bytes, views) -> dict:
        observation = {"agent_pos": np.frombuffer(state, dtype=np.float32).copy()}
        if self.cameras:
            observation["pixels"] = {
                name: np.frombuffer(rgb, np.uint8).reshape(self.height, self.width, 3)
                for name, rgb, _ in views}
            if self.depth:
                observation["depth"] = {
                    name: np.frombuffer(d, "<u2").reshape(self.height, self.width).astype(np.uint16)
                    for name, _, d in views}
        return observation

    def _info(self, success: bool, failure: str | None) -> dict:
        transition = self._episode.transition
        return {
            "is_success": bool(success),
            "failure": failure or "",
            "transition": -1 if transition is None else transition,
            "operation": "" if transition is None else self.operations[self._operation_of[transition]],
            "goal": self.task_description,
            "steps": self._episode.steps,
        }

    def seen_state(self) -> str | None:
        """The state the classifier sees now, by name (None: none of the machine's)."""
        seen = self._episode.seen_state() if self._episode else None
        return None if seen is None else self.sim.state_name(seen)

    def target_state(self) -> str:
        """The state the episode must reach, by name."""
        return self.sim.state_name(self._episode.target_state)

    def render(self):
        if self.render_mode != "rgb_array" or self._last is None:
            return None
        return self._last["pixels"][self.cameras[0]].copy()


class TransitionEnv(LeapEnv):
    """`leap/Transition-v0`: one transition per episode."""

    def __init__(self, job: str | Path = "jobs/river.toml", **kwargs):
        super().__init__(job, puzzle=False, **kwargs)


class PuzzleEnv(LeapEnv):
    """`leap/Puzzle-v0`: the initial state to the job file's `[goal]`."""

    def __init__(self, job: str | Path = "jobs/river.toml", **kwargs):
        kwargs.setdefault("max_episode_steps", 2000)
        super().__init__(job, puzzle=True, **kwargs)
