"""Simple comparators."""

from __future__ import annotations

import numpy as np

from nbt_envs.envs.base import TouchEnv


class RandomAgent:
    """Uniform over the unmasked candidates, from its own seeded generator."""

    def __init__(self, env, seed: int | None = None):
        base = env.unwrapped
        if not isinstance(base, TouchEnv):
            raise ValueError(f"env must be an nbt_envs task, got {type(base).__name__}")
        self.env = base
        self.rng = np.random.default_rng(seed)

    def reset(self) -> None:
        """Start of an episode."""

    def act(self, obs=None, info=None) -> int:
        allowed = np.flatnonzero(self.env.action_masks())
        return int(self.rng.choice(allowed)) if len(allowed) else 0
