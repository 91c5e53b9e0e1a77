"""The Next Best Touch agent (paper Eq. 12): a* = argmax_a IG(a) - gamma C(a)."""

from __future__ import annotations

import numpy as np

from nbt_envs.envs.base import as_touch_env
from nbt_envs.information import InformationGain


class NBTAgent:
    """Greedy information-gain agent over the env's candidates and belief.

    ``gamma`` (>= 0; default: the env's ``gamma``) weighs the action cost (hand path
    length, m) against the information gain (bits). ``tactile``: True scores the
    information of the whole reading (the stop and the tactile reading's class, paper Eq.
    8), False the stop alone (the contact-only IG;
    :class:`nbt_envs.information.InformationGain`); None (the default) the task's choice,
    :attr:`nbt_envs.task.TaskSpec.nbt_reading`: the whole reading on the door (the paper's
    measurement) and on the mug (where it tells the class better than the thesis's stop
    alone), whose IG the update delivers there (``nbt-bench diagnose calibration``); the
    stop alone on the screwdriver, where the whole reading's classes tell sub-millimetre
    features that the belief's tactile update (sigma_p about 1.2 mm) cannot resolve and NBT
    chases radius information it never gets, and on ``MugCupYaw-v0``, where it succeeds
    less often (README, "The information of the whole reading"). Masked candidates are never chosen;
    ties go to the lowest index. The stopping rule (uncertainty below the threshold) is
    the env's termination. ``seed`` is accepted for the common agent interface; the
    choice is deterministic.
    """

    def __init__(self, env, seed: int | None = None, gamma: float | None = None,
                 tactile: bool | None = None):
        base = as_touch_env(env)
        if gamma is not None and not (isinstance(gamma, (int, float))
                                      and not isinstance(gamma, bool) and gamma >= 0
                                      and np.isfinite(gamma)):
            raise ValueError(f"gamma must be a finite number >= 0, got {gamma!r}")
        if tactile is None:
            tactile = base.spec_task.nbt_reading == "whole"
        elif not isinstance(tactile, (bool, np.bool_)):
            raise ValueError(f"tactile must be True, False or None, got {tactile!r}")
        self.tactile = bool(tactile)
        self.env = base
        self.gamma = base.gamma if gamma is None else float(gamma)
        self.seed = seed
        self._ig = InformationGain(base.inference, tactile=self.tactile)   # once per env
        self._scores = np.zeros(len(base.candidates))

    def reset(self) -> None:
        """Start of an episode (the agent keeps no state of its own between touches)."""

    def scores(self) -> np.ndarray:
        """Expected information gain (bits) of every candidate at the last decision."""
        return self._scores.copy()

    def act(self, obs=None, info=None) -> int:
        self._scores = self._ig.scores(self.env.belief)
        mask = self.env.action_masks()
        value = np.where(mask, self._scores - self.gamma * self.env.costs, -np.inf)
        if not mask.any():
            return 0          # nothing is feasible: any step is a flagged no-op
        return int(np.argmax(value))
