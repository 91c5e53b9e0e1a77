"""What a model-based agent needs of a step besides the belief and its model: the small
decision context an agent on a real robot would have too.

:class:`DecisionContext` holds the candidates the step allows (the mask), what each
costs (``gamma`` x its path length, in the reward's units) and the touches left in the
budget. :func:`context_of` reads it off an env; an agent built on a model alone
(:meth:`baselines.agents.nbt.NBTAgent.on_model`,
:meth:`baselines.agents.planning.PlannerAgent.on_model`) is given one by its caller with
the belief (``agent.decide(belief, context)``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class DecisionContext:
    """One step's context: ``mask`` (bool (K,): the candidates that may run), ``costs``
    ((K,): gamma x path length of each, subtracted from its information) and
    ``touches_left`` (the budget's touches still to come, this one included)."""

    mask: np.ndarray
    costs: np.ndarray
    touches_left: int

    def __post_init__(self):
        mask = np.asarray(self.mask)
        if mask.dtype != bool or mask.ndim != 1:
            raise ValueError(f"mask must be a 1-D bool array, got {mask.dtype} {mask.shape}")
        costs = np.asarray(self.costs, dtype=float)
        if costs.shape != mask.shape or not np.all(np.isfinite(costs)):
            raise ValueError(f"costs must be finite numbers of the mask's shape {mask.shape}, "
                             f"got {costs.shape}")
        t = self.touches_left
        if isinstance(t, bool) or not isinstance(t, (int, np.integer)) or t < 1:
            raise ValueError(f"touches_left must be an integer >= 1, got {t!r}")
        object.__setattr__(self, "mask", mask)
        object.__setattr__(self, "costs", costs)
        object.__setattr__(self, "touches_left", int(t))

    @classmethod
    def free(cls, n: int, touches_left: int = 10) -> DecisionContext:
        """Every one of ``n`` candidates allowed, none costing anything."""
        return cls(np.ones(n, dtype=bool), np.zeros(n), touches_left)


def context_of(env, gamma: float) -> DecisionContext:
    """The context of ``env``'s current step (a :class:`~nbt_envs.envs.base.TouchEnv`): its
    action mask, ``gamma`` x its candidates' path lengths, its touches left."""
    return DecisionContext(env.action_masks(), gamma * env.costs,
                           max(1, env.max_touches - env.steps))
