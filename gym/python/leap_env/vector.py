"""`LeapVectorEnv`: a batch of leap episodes stepped together, each on a
thread of its own in Rust (the GIL released), behind Gymnasium's vector API.

It autoresets as Gymnasium's default does (`AutoresetMode.NEXT_STEP`): the
step after an episode ends resets that episode, returning its first
observation with reward 0 and neither flag set.
"""

from __future__ import annotations

import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from . import _native
from .envs import ACTION_LEN, LeapEnv


class LeapVectorEnv(VectorEnv):
    """`num_envs` copies of `LeapEnv(job, **kwargs)`, stepped at once."""

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": ["rgb_array"]}

    def __init__(self, job, num_envs: int, **kwargs):
        if not (isinstance(num_envs, int) and num_envs > 0):
            raise ValueError(f"num_envs must be a whole number above 0, not {num_envs!r}")
        self.envs = [LeapEnv(job, **kwargs) for _ in range(num_envs)]
        first = self.envs[0]
        self.num_envs = num_envs
        self.single_observation_space = first.observation_space
        self.single_action_space = first.action_space
        self.observation_space = batch_space(first.observation_space, num_envs)
        self.action_space = batch_space(first.action_space, num_envs)
        self.metadata = dict(self.metadata, render_fps=first.metadata["render_fps"])
        self.render_mode = first.render_mode
        self._ended = np.zeros(num_envs, dtype=bool)
        self._started = False

    def reset(self, *, seed=None, options=None):
        seeds = seed if isinstance(seed, (list, tuple)) else (
            [None] * self.num_envs if seed is None else [seed + k for k in range(self.num_envs)])
        if len(seeds) != self.num_envs:
            raise ValueError(f"{self.num_envs} environments take {self.num_envs} seeds, not {len(seeds)}")
        # One options dict for all, or a list with one per environment.
        per_env = options if isinstance(options, (list, tuple)) else [options] * self.num_envs
        if len(per_env) != self.num_envs:
            raise ValueError(f"{self.num_envs} environments take {self.num_envs} options, not {len(per_env)}")
        results = [env.reset(seed=s, options=o) for env, s, o in zip(self.envs, seeds, per_env)]
        self._started = True
        self._ended[:] = False
        return self._stack([o for o, _ in results]), self._infos([i for _, i in results])

    def step(self, actions):
        if not self._started:
            raise RuntimeError("call reset() before step()")
        a = np.asarray(actions, dtype=np.float32)
        if a.shape != (self.num_envs, ACTION_LEN):
            raise ValueError(f"actions have shape ({self.num_envs}, {ACTION_LEN}), not {a.shape}")
        if not np.all(np.isfinite(a)):
            raise ValueError("the actions hold a number that is not finite")
        rewards = np.zeros(self.num_envs)
        terminated = np.zeros(self.num_envs, dtype=bool)
        truncated = np.zeros(self.num_envs, dtype=bool)
        infos = [None] * self.num_envs
        observations = [None] * self.num_envs
        # Ended episodes reset (their action is not used); the others step
        # together.
        for k in np.flatnonzero(self._ended):
            observations[k], infos[k] = self.envs[k].reset()
        active = np.flatnonzero(~self._ended)
        if len(active):
            batch = _native.Batch([self.envs[k]._episode for k in active])
            first = self.envs[0]
            stepped = batch.step(np.ascontiguousarray(a[active]).tobytes(),
                                 first.depth and bool(first.cameras))
            for k, ((term, trunc, success, failure), state, views) in zip(active, stepped):
                env = self.envs[k]
                env._last = env._observation(state, views if env.cameras else [])
                observations[k] = env._last
                rewards[k] = float(success)
                terminated[k], truncated[k] = term, trunc
                infos[k] = env._info(success, failure)
        self._ended = terminated | truncated
        return self._stack(observations), rewards, terminated, truncated, self._infos(infos)

    def _stack(self, observations):
        def stack(items, space):
            if isinstance(space, spaces.Dict):
                return {k: stack([o[k] for o in items], s) for k, s in space.spaces.items()}
            return np.stack(items)
        return stack(observations, self.single_observation_space)

    def _infos(self, infos):
        keys = infos[0].keys()
        return {k: np.array([i[k] for i in infos]) for k in keys}

    def call(self, name, *args, **kwargs):
        values = []
        for env in self.envs:
            value = getattr(env, name)
            values.append(value(*args, **kwargs) if callable(value) else value)
        return tuple(values)

    def render(self):
        return tuple(env.render() for env in self.envs)
