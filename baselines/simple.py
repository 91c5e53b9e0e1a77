"""Simple comparators."""

from __future__ import annotations

import numpy as np

from nbt_envs.envs.base import as_touch_env


class RandomAgent:
    """Uniform over the unmasked candidates, from its own seeded generator."""

    def __init__(self, env, seed: int | None = None):
        self.env = as_touch_env(env)
        self.rng = np.random.default_rng(seed)

    def reset(self) -> None:
        """Start of an episode."""

    def act(self, obs=None, info=None) -> int:
        allowed = np.flatnonzero(self.env.action_masks())
        return int(self.rng.choice(allowed)) if len(allowed) else 0


class ScriptedAgent:
    """A fixed, hand-designed probe sequence (as the ARM-S teams used: predefined probes
    rather than chosen ones): touch i moves along the task's ``probes[i % n]`` (its
    :class:`~nbt_envs.task.TaskSpec`), using the unmasked candidate whose direction is
    closest to it (lowest index on ties)."""

    def __init__(self, env, seed: int | None = None):
        base = as_touch_env(env)
        self.env = base
        script = np.array(base.spec_task.probes, dtype=float)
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
