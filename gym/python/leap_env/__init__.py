"""leap's SMSL puzzles as Gymnasium environments (docs/env.md).

Importing this package registers:

- `leap/Transition-v0`: one transition per episode, from a scene of its
  source state to its next state;
- `leap/Puzzle-v0`: the whole puzzle, from the initial state to `[goal]`;

for any job file: `gymnasium.make("leap/Transition-v0", job="jobs/river.toml")`.
`LeapVectorEnv` steps several episodes on threads of their own;
`leap_env.lerobot` makes the environment known to `lerobot-eval`.
"""

from gymnasium.envs.registration import register, registry

from .envs import ACTION_LEN, STATE_LEN, LeapEnv, PuzzleEnv, TransitionEnv
from .vector import LeapVectorEnv

__all__ = ["ACTION_LEN", "STATE_LEN", "LeapEnv", "LeapVectorEnv", "PuzzleEnv", "TransitionEnv"]

for _id, _entry in (("leap/Transition-v0", "leap_env.envs:TransitionEnv"),
                    ("leap/Puzzle-v0", "leap_env.envs:PuzzleEnv")):
    if _id not in registry:
        # The environments truncate at their own step budget
        # (`max_episode_steps`), which they expose as gymnasium's TimeLimit does.
        register(id=_id, entry_point=_entry)
