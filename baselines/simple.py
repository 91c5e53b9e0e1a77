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


SCRIPTS = {
    "door_handle": ((0, 1, 0), (0, 0, -1), (-1, 0, 0), (1, 0, 0)),
    "screwdriver": ((0, 0, -1), (0, 1, 0), (0, -1, 0), (1, 0, -1), (-1, 0, -1)),
    "mug_cup": ((0, 0, -1), (1, 0, 0), (-1, 0, 0), (0, -1, 0), (0, 1, 0)),
}
"""Per task, the predefined probe directions (world), cycled in order."""


class ScriptedAgent:
    """A fixed, hand-designed probe sequence (as the ARM-S teams used: predefined probes
    rather than chosen ones): touch i moves along ``SCRIPTS[task][i % n]``, using the
    unmasked candidate whose direction is closest to it (lowest index on ties)."""

    def __init__(self, env, seed: int | None = None):
        base = env.unwrapped
        if not isinstance(base, TouchEnv):
            raise ValueError(f"env must be an nbt_envs task, got {type(base).__name__}")
        self.env = base
        script = np.array(SCRIPTS[base.spec_task.name], dtype=float)
        self.script = script / np.linalg.norm(script, axis=1, keepdims=True)
        self.directions = np.array([c.direction for c in base.candidates])
        self.touch = 0

    def reset(self) -> None:
        self.touch = 0

    def act(self, obs=None, info=None) -> int:
        want = self.script[self.touch % len(self.script)]
        self.touch += 1
        mask = self.env.action_masks()
        if not mask.any():
            return 0
        score = np.where(mask, self.directions @ want, -np.inf)
        return int(np.argmax(score))
