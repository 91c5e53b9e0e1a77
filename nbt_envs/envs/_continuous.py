"""Touch anywhere: the continuous action of the touch tasks (``continuous=True``).

The action is a ``Box(-1, 1, (5,))`` that parameterises one poke relative to the belief:

* ``a[0]``, ``a[1]``: the approach direction. ``h`` is the side the hand works from (up,
  above a table; the robot's side of the door, the task's ``approach``), ``e1``, ``e2``
  complete it to an orthonormal frame; the azimuth is ``phi = pi a[0]``, the elevation
  ``theta = (a[1] + 1) pi / 4`` (0: along the table or the door, pi / 2: straight at it),
  and the hand moves along ``-(cos theta (cos phi e1 + sin phi e2) + sin theta h)``.
* ``a[2]``, ``a[3]``: where the touch passes, across its direction: the belief's mean (the
  object's reference point) plus ``a[2] s_u u + a[3] s_v v`` (``u``, ``v`` orthonormal,
  across the motion), ``s`` the object's half-extent along each (the widest model's, about
  its reference point) plus twice the belief's position std along it: the whole object,
  wherever the belief holds it, is in reach, and the same action means the same place
  relative to the object the belief holds.
* ``a[4]``: the hand's roll about the motion, ``pi a[4]``.

The touching surface is the env's ``surface`` ("tips" or "palm"). The move sweeps the
prior box (:func:`nbt_envs.world.actions.poke`) and its start is backed off along the motion
until it is clear of every model for the belief's support (the corners and centre of the
box that holds its mass), so nothing is masked; a touch that meets nothing reads so. The
belief's model of the touch is computed on demand (:class:`nbt_envs.model.ondemand.TouchModels`).
"""

from __future__ import annotations

import numpy as np
from gymnasium import spaces

from nbt_envs.model.candidates import backed_off
from nbt_envs.model.ondemand import TouchModels
from nbt_envs.model.primitives import projected_extent
from nbt_envs.world.actions import POKE_SURFACES, TouchAction, poke

ACTION_DIM = 5
PART_LIMIT = 0.25
"""A primitive bounded by a sphere at least this wide (m) is the scene the object stands in
(the table, the door's slab), not a part of the object the aim spans."""
SUPPORT_MASS = 1e-9
"""Cells below this probability are outside the belief's support (the back-off's box)."""


def action_space() -> spaces.Box:
    return spaces.Box(-1.0, 1.0, (ACTION_DIM,), np.float32)


def check_continuous_action(action) -> np.ndarray:
    """``action`` as 5 finite floats in [-1, 1]; else a ``ValueError`` naming it (nothing
    is clipped)."""
    try:
        a = np.asarray(action, dtype=float)
    except (TypeError, ValueError):
        a = None
    if a is None or a.shape != (ACTION_DIM,) or not np.all(np.isfinite(a)) \
            or np.any(np.abs(a) > 1.0):
        raise ValueError(f"action must be {ACTION_DIM} finite numbers in [-1, 1] "
                         f"(direction, aim, roll), got {action!r}")
    return a


def _frame(h: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    # Two unit vectors completing h to a right-handed orthonormal frame.
    seed = np.array([1.0, 0.0, 0.0]) if abs(h[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = np.cross(h, seed)
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(h, e1)


class ContinuousTouches:
    """The continuous touches of one env: :meth:`touch` maps an action to the executed
    :class:`~nbt_envs.world.actions.TouchAction` and the belief's model of it."""

    def __init__(self, spec, inference, hand, surface: str):
        if surface not in POKE_SURFACES:
            raise ValueError(f"touch_surface must be one of {', '.join(POKE_SURFACES)}, got "
                             f"{surface!r}")
        self.spec, self.inference, self.hand, self.surface = spec, inference, hand, surface
        h = np.array([0.0, 0.0, 1.0]) if spec.approach is None else \
            np.asarray(spec.approach, dtype=float)
        self.h = h / np.linalg.norm(h)
        self.e1, self.e2 = _frame(self.h)
        t = inference.tables
        self.clear = [p for model in t.prims for p in model]
        self.body = [p for p in self.clear if p.bound < PART_LIMIT]     # no table, no door
        self.models = TouchModels(t, inference.measurement, inference.n_models, hand)
        self._box = None

    def direction(self, a: np.ndarray) -> np.ndarray:
        phi, theta = np.pi * a[0], (a[1] + 1.0) * np.pi / 4.0
        d = -(np.cos(theta) * (np.cos(phi) * self.e1 + np.sin(phi) * self.e2)
              + np.sin(theta) * self.h)
        return d / np.linalg.norm(d)

    def touch(self, action, belief, cells=None) -> tuple[TouchAction, object]:
        """The poke of ``action`` at ``belief`` (module docstring), backed off clear of the
        belief's support, and its on-demand model (candidate 0 of it; with ``cells``, its
        tables at those cells only, :func:`nbt_envs.model.ondemand.touch_tables`)."""
        a = check_continuous_action(action)
        d = self.direction(a)
        u, v = _frame(d)
        mean, cov = belief.mean(), belief.covariance()
        s = [self.extent(w) + 2.0 * float(np.sqrt(max(w @ cov @ w, 0.0))) for w in (u, v)]
        target = self.inference.origin + mean + a[2] * s[0] * u + a[3] * s[1] * v
        cand = poke("continuous", self.surface, target, d, self.spec.half_width,
                    float(np.pi * a[4]), hand=self.hand)
        cand = backed_off(cand, self.clear, self.hand, self._support_box(belief))
        return cand, self.models.model(cand, cells)

    def extent(self, w: np.ndarray) -> float:
        """The object's half-extent (m) along unit ``w`` about its reference point (every
        model's primitives below :data:`PART_LIMIT`), at least one grid cell."""
        o = self.inference.origin
        far = max(abs(float((p.pos - o) @ w)) + float(projected_extent(p, w[None])[0])
                  for p in self.body)
        return max(far, self.inference.tables.spacing)

    def _support_box(self, belief) -> np.ndarray:
        # Kept for the belief's current probabilities (a decision scores many touches).
        probs = belief.probs
        if self._box is not None and self._box[0] is probs:
            return self._box[1]
        pts = self.inference.points[belief.position_marginal().ravel() > SUPPORT_MASS]
        lo, hi = pts.min(axis=0), pts.max(axis=0)
        g = [np.array([lo[i], (lo[i] + hi[i]) / 2, hi[i]]) for i in range(3)]
        box = np.stack(np.meshgrid(*g, indexing="ij"), -1).reshape(-1, 3)
        self._box = (probs, box)
        return box
