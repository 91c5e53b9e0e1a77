"""The hand's free space in a scene, and the conservative advancement through it.

:class:`FreeSpace` holds every (hand geom, other geom) pair that can make a contact and
bounds how far the hand can move before one of them comes within
:attr:`nbt_envs.sim.touch.TouchConfig.clearance` (``mj_geomDistance``, bounding spheres
first). :class:`Glide` uses it to advance the hand kinematically through free space in
one guarded move of ``physics="fast"`` (:mod:`nbt_envs.sim.touch`).
"""

from __future__ import annotations

import heapq
import math

import mujoco
import numpy as np

from nbt_envs.sim.drive import Hand
from nbt_envs.world.scenes import Scene
from nbt_envs.world.sensors import SensorNoise

__all__ = ["FreeSpace", "Glide"]


class FreeSpace:
    """The pairs of geoms through which the hand can touch the rest of ``scene``, and the
    hand's clearance from them: what a move keeps ``clearance`` (m) from."""

    def __init__(self, scene: Scene, hand: Hand, clearance: float):
        self.scene = scene
        self.hand = hand
        self.clearance = clearance
        # Every (hand geom, other geom) that can make a contact: the explicit pairs, and
        # for a hand geom that still collides dynamically, what its filter admits.
        m = scene.model
        mine = hand.is_hand_geom
        pairs: dict[tuple[int, int], float] = {}
        for p, (a, b) in enumerate(zip(m.pair_geom1.tolist(), m.pair_geom2.tolist(),
                                             strict=True)):
            if mine[a] != mine[b]:
                pairs[(a, b) if mine[a] else (b, a)] = float(m.pair_margin[p])
        for h in hand.geoms.tolist():
            ct, ca = int(m.geom_contype[h]), int(m.geom_conaffinity[h])
            if not (ct or ca):
                continue
            for o in range(m.ngeom):
                if not mine[o] and ((ct & m.geom_conaffinity[o]) or (m.geom_contype[o] & ca)):
                    pairs.setdefault((h, o), float(max(m.geom_margin[h], m.geom_margin[o])))
        keys = sorted(pairs)
        self._gap_geoms = np.array(keys, dtype=int).reshape(-1, 2)
        self._gap_margin = np.array([pairs[k] for k in keys])
        rb = m.geom_rbound[self._gap_geoms]
        # Planes and height fields have no bounding sphere: always measured.
        unbounded = np.isin(m.geom_type[self._gap_geoms],
                            [mujoco.mjtGeom.mjGEOM_PLANE, mujoco.mjtGeom.mjGEOM_HFIELD]).any(axis=1)
        self._gap_radius = np.where(unbounded, np.inf, rb.sum(axis=1) + self._gap_margin)
        self._gap_list = [(int(a), int(b), float(mg)) for (a, b), mg
                          in zip(self._gap_geoms, self._gap_margin, strict=True)]
        self._gap_convex = (~np.isin(m.geom_type[self._gap_geoms],
                                     [mujoco.mjtGeom.mjGEOM_HFIELD, mujoco.mjtGeom.mjGEOM_SDF])
                            .any(axis=1)).tolist()
        self._fromto = np.zeros(6)
        self._jacobians: dict[bytes, np.ndarray] = {}
        # The degrees of freedom of everything but the hand.
        others = np.ones(m.nv, dtype=bool)
        others[hand.dof_adr] = False
        self.other_dofs = np.flatnonzero(others)

    def geom_moves(self, dq: np.ndarray) -> np.ndarray:
        """Per clearance pair, the hand geom's world displacement for the hand joints'
        displacement ``dq`` (5: carriage x, y, z, fingers), from the geoms' Jacobians
        (slide joints: constant along the move, a function of the palm's orientation
        alone, so kept per orientation)."""
        m, d, hand = self.scene.model, self.scene.data, self.hand
        key = m.body_quat[hand.palm].tobytes()
        J = self._jacobians.get(key)
        if J is None:
            jac = np.zeros((3, m.nv))
            rows = {}
            for h in set(self._gap_geoms[:, 0].tolist()):
                mujoco.mj_jacGeom(m, d, jac, None, h)
                rows[h] = jac[:, hand.dof_adr].copy()
            J = np.stack([rows[h] for h in self._gap_geoms[:, 0].tolist()]).reshape(-1, 3, 5)
            if len(self._jacobians) >= 4096:
                self._jacobians.clear()
            self._jacobians[key] = J
        return J @ dq

    def _sphere_gaps(self) -> np.ndarray:
        # Per clearance pair, a lower bound on its distance: the bounding spheres' gap
        # (-inf for a plane or height field), at the current geom poses.
        g = self._gap_geoms
        xpos = self.scene.data.geom_xpos
        return np.sqrt(((xpos[g[:, 0]] - xpos[g[:, 1]]) ** 2).sum(axis=1)) - self._gap_radius

    def sphere_bounds(self, moves: np.ndarray, now: int = 0) -> np.ndarray:
        """Per clearance pair, the step (from step ``now``) before which the bounding spheres
        of its geoms stay ``clearance`` apart, each hand geom moving by ``moves``
        (pairs x 3, m per step); ``-inf`` for a plane or height field (no sphere)."""
        lower = self._sphere_gaps()
        speed = np.sqrt((moves ** 2).sum(axis=1))
        with np.errstate(divide="ignore", invalid="ignore"):
            t = np.where(speed > 0, (lower - self.clearance) / speed, np.inf)
        return now + np.where(np.isfinite(self._gap_radius), t, -np.inf)

    def free_steps(self, moves: np.ndarray, horizon: int, known: np.ndarray | None = None,
                   now: int = 0) -> int:
        """How many steps (at most ``horizon``) the hand can move, each hand geom of the
        clearance pairs by ``moves`` (pairs x 3, m per step), from the current geom poses
        while staying ``clearance`` clear of everything it can touch.

        The distance between two convex geoms under a translation ``t * w`` is convex in
        ``t``, so it stays above its tangent at ``t = 0`` (slope ``n . w``, ``n`` the unit
        vector between the closest points): a pair whose tangent reaches the clearance
        after ``t*`` steps cannot touch before (with an allowance of 1e-3 ``|w|`` per step
        for the closest points' accuracy). A non-convex geom (height field, SDF) is
        bounded by its distance over ``|w|``, a pair not measured by its bounding spheres.
        Pairs are measured (``mj_geomDistance``) in the order of their bounds until the
        tightest bound is a measured one. ``known`` (pairs,), if given, holds each pair's
        bound as a step index from an earlier call along the same motion (``now`` is the
        current step); it is tightened in place (a tangent stays a bound further on).
        """
        if not self._gap_list:
            return horizon
        clr = self.clearance
        if known is None:
            known = self.sphere_bounds(moves, now)
        speed = np.sqrt((moves ** 2).sum(axis=1)).tolist()
        bounds = known.tolist()
        try:
            return self._free_steps(moves.tolist(), horizon, bounds, speed, now, clr)
        finally:
            known[:] = bounds

    def _free_steps(self, moves, horizon, known, speed, now, clr) -> int:
        m, d = self.scene.model, self.scene.data
        fromto = self._fromto
        measured = [False] * len(known)
        # The pairs by bound, least first (ties: the lower index), as a heap: each round
        # changes the bound at the top only, so the top is replaced in place.
        heap = [(b, i) for i, b in enumerate(known)]
        heapq.heapify(heap)
        while True:
            best, i = heap[0]
            best -= now
            if best >= horizon:
                return horizon
            if measured[i]:
                return int(max(0, math.floor(best)))
            measured[i] = True
            a, b, margin = self._gap_list[i]
            w = speed[i]
            dist = mujoco.mj_geomDistance(m, d, a, b, clr + margin + horizon * w, fromto) - margin
            if dist <= clr:
                known[i] = now
                return 0
            if dist >= clr + horizon * w:
                known[i] = math.inf
                heapq.heapreplace(heap, (known[i], i))
                continue
            if self._gap_convex[i]:
                f = fromto.tolist()
                n = (f[0] - f[3], f[1] - f[4], f[2] - f[5])
                mv = moves[i]
                slope = (n[0] * mv[0] + n[1] * mv[1] + n[2] * mv[2]) / max(
                    math.sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2]), 1e-300)
                closing = -slope + 1e-3 * w
            else:
                closing = w
            known[i] = now + (dist - clr) / closing if closing > 0 else math.inf
            heapq.heapreplace(heap, (known[i], i))

    def distance(self, distmax: float = 1.0) -> float:
        """The smallest signed distance (m) between the hand's geoms and the geoms they can
        touch, less the contact margin, at the scene's current geom poses; ``distmax`` if
        nothing is closer (``mj_geomDistance``, bounding spheres first)."""
        m, d = self.scene.model, self.scene.data
        if not self._gap_list:
            return float(distmax)
        lower = self._sphere_gaps()
        best = float(distmax)
        order = np.argsort(lower).tolist()
        low = lower.tolist()
        pairs = self._gap_list
        for i in order:
            if low[i] >= best:
                break
            a, b, margin = pairs[i]
            dist = mujoco.mj_geomDistance(m, d, a, b, best + margin, None) - margin
            if dist < best:
                best = dist
        return best


class Glide:
    """Conservative advancement of the hand through free space for one guarded move.

    Tracks the physics step ``g`` the scene's state is at, the hand's command since the
    last change (``anchor``) and the step up to which the hand is known to stay
    ``space.clearance`` from everything (``safe``). While the hand tracks its command
    exactly and the rest of the scene is at rest (every other joint velocity below
    ``rest_speed``), MuJoCo's integration moves the hand's joints and servo targets by
    ``dt * v`` per step and nothing else changes; a glide writes that state directly, one
    step short of the target, and simulates the last step (so that ``MjData`` holds what a
    step leaves: positions and sensors computed before the integration). ``first``: the
    physics step at which each sample is reached; ``change``: per segment, whether the
    command changes there.
    """

    def __init__(self, space: FreeSpace, first: np.ndarray, change: list, rest_speed: float):
        self.space = space
        self.change = change
        self.rest_speed = rest_speed
        self.first = first.tolist()
        self.total = int(first[-1])
        self.dt = space.scene.model.opt.timestep
        self.time0 = space.scene.data.time
        self.g = 0
        self.glided = 0
        self.safe = 0
        self.safe_at = -1
        self.q0 = np.zeros(5)
        self.g0 = 0
        self.v = np.zeros(5)
        self.moves = np.zeros((0, 3))
        self.known: np.ndarray | None = None      # per pair, the step its bound allows

    def anchor(self, k: int) -> None:
        """The command changed at sample ``k`` (the servo targets re-anchored there)."""
        d, hand = self.space.scene.data, self.space.hand
        self.q0 = d.act[hand.act_adr].copy()
        self.g0 = self.first[k]
        self.v = d.ctrl[hand.servo].copy()
        # Each hand geom translates (slide joints only): its displacement per step.
        self.moves = self.space.geom_moves(self.v * self.dt)
        self.known = None
        self.safe, self.safe_at = self.g, -1

    def _free(self) -> bool:
        # The hand on its command exactly, nothing else moving.
        d, hand = self.space.scene.data, self.space.hand
        q = self.q0 + ((self.g - self.g0) * self.dt) * self.v
        err = np.concatenate([d.qpos[hand.qpos_adr] - q, d.act[hand.act_adr] - q,
                              d.qvel[hand.dof_adr] - self.v])
        if max(map(abs, err.tolist())) > 1e-9:
            return False
        other = self.space.other_dofs
        return other.size == 0 or max(map(abs, d.qvel[other].tolist())) < self.rest_speed

    def _room(self, need: int) -> int:
        """Steps the hand can move from here keeping ``clearance`` from anything; measured
        again (:meth:`FreeSpace.free_steps`) when what is known falls short of ``need``."""
        if self.safe - self.g < need and self.safe_at != self.g:
            self.safe_at = self.g
            if not self._free():
                self.safe = self.g
                return 0
            # MjData's geom poses lag the state by the last step (one step's motion).
            at = self.g if self.g == 0 else self.g - 1
            if self.known is None:
                self.known = self.space.sphere_bounds(self.moves, at)
            self.safe = at + self.space.free_steps(self.moves, self.total - at, self.known, at)
        return max(0, self.safe - self.g)

    def _to(self, g: int) -> None:
        m, d, hand = self.space.scene.model, self.space.scene.data, self.space.hand
        q = self.q0 + ((g - 1 - self.g0) * self.dt) * self.v
        d.qpos[hand.qpos_adr] = q
        d.act[hand.act_adr] = q
        d.qvel[hand.dof_adr] = self.v
        d.time = self.time0 + (g - 1) * self.dt
        mujoco.mj_step(m, d)
        self.glided += g - 1 - self.g
        self.g = g

    def samples(self, k: int, u, noise: SensorNoise) -> int:
        """At sample ``k``: glide over the whole segments the clearance allows, stopping
        at the first sample whose detector fires without contact. Returns the sample
        reached (``k`` if none)."""
        first, change = self.first, self.change
        room = self._room(first[k + 1] - first[k])
        last = len(first) - 1
        to = k
        while to < last and first[to + 1] - self.g <= room and (to == k or not change[to]):
            to += 1
            if u is not None and noise.detect(False, u[to]):
                break
        if to > k:
            self._to(first[to])
        return to

    def within(self, k: int, n: int) -> int:
        """At sample ``k``, before its segment of ``n`` steps: glide as far into it as the
        clearance allows. Returns the steps advanced (0 if fewer than 2)."""
        jump = min(self._room(2), n)
        if jump < 2:
            return 0
        self._to(self.first[k] + jump)
        return jump

    def stepped(self, k: int) -> None:
        """Segment ``k - 1`` was simulated to its end: the state is at sample ``k``."""
        self.g = self.first[k]

