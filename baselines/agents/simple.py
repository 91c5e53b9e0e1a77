"""Simple comparators."""

from __future__ import annotations

import numpy as np
from gymnasium import spaces

from nbt_envs.envs.base import as_touch_env


class RandomAgent:
    """Uniform over the unmasked candidates: Gymnasium's ``Discrete.sample(mask=...)`` on
    a copy of the action space seeded with ``seed`` (its own generator, so the env's
    action space and the episodes' seeds are left alone). With every candidate masked it
    returns 0, as ``Discrete.sample`` does."""

    def __init__(self, env, seed: int | None = None):
        self.env = as_touch_env(env)
        self.space = spaces.Discrete(int(self.env.action_space.n), seed=seed)

    def reset(self) -> None:
        """Start of an episode."""

    def act(self, obs=None, info=None) -> int:
        return int(self.space.sample(mask=self.env.action_masks().astype(np.int8)))


class ScriptedAgent:
    """A fixed, hand-designed probe sequence (as the ARM-S teams used: predefined probes
    rather than chosen ones): touch i moves along the task's ``probes[i % n]`` (its
    :class:`~nbt_envs.envs.task.TaskSpec`), using the unmasked candidate whose direction is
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


class ContinuousRandomAgent:
    """Uniform over the ``Box`` action of an env made with ``continuous=True``: a copy of
    the action space seeded with ``seed`` (its own generator)."""

    def __init__(self, env, seed: int | None = None):
        base = as_touch_env(env)
        if not getattr(base, "continuous", False):
            raise ValueError("ContinuousRandomAgent needs an env made with continuous=True")
        self.space = spaces.Box(base.action_space.low, base.action_space.high,
                                dtype=base.action_space.dtype, seed=seed)

    def reset(self) -> None:
        """Start of an episode."""

    def act(self, obs=None, info=None) -> np.ndarray:
        return self.space.sample()
