"""Touching actions (:class:`nbt_envs.world.actions.TouchAction`) executed in MuJoCo as
guarded moves.

:func:`execute_touch` drives the compliant hand along an action and stops at the first
step whose contact detector fires (a touch sensor above the force threshold, through
the noise model of :mod:`nbt_envs.model.sensing`), or at the end.

Between two samples of tau the hand's servo targets move at constant velocity inside
MuJoCo; the force is checked after every physics step (so a brief impact between two
samples is not missed) and the noisy detector is read once per sample. The hand thus
reaches the commanded pose of step k when step k is checked, which is what the
belief's contact prediction assumes.

Through free space the hand need not be stepped (``TouchConfig(physics="fast")``, the
default): while the hand tracks its command exactly (no force on it) and everything
else in the scene is at rest, a translation of the hand by less than the smallest
signed distance between its geoms and the scene's (``mj_geomDistance``) cannot make
a contact, so the hand is advanced there kinematically, to the state MuJoCo's own
integration reaches in free space (conservative advancement). The last
:attr:`TouchConfig.clearance` before anything, and the contact itself, are simulated
step by step as in ``physics="dynamic"``, the full simulation kept for reference. The
detector's noise is drawn for every sample passed (a phantom contact, alpha, stops the
move there), so the readings' distribution is the dynamic touch's.
"""

from __future__ import annotations

import heapq
import math
import weakref
from dataclasses import dataclass

import mujoco
import numpy as np

from nbt_envs.sim.drive import Hand
from nbt_envs.world.actions import KINDS, TouchAction
from nbt_envs.world.hand import SURFACE_NORMALS, SURFACES, TAXEL_PADS, TAXEL_SHAPE
from nbt_envs.world.scenes import Scene
from nbt_envs.world.sensors import Measurement, SensorNoise

__all__ = ["KINDS", "PHYSICS", "TouchAction", "TouchConfig", "TouchReading", "Toucher",
           "execute_touch"]

PHYSICS: tuple[str, ...] = ("fast", "dynamic")
"""How a guarded move is simulated: ``fast`` advances the hand kinematically through free
space (conservative advancement) and steps the rest; ``dynamic`` steps all of it."""


@dataclass(frozen=True)
class TouchConfig:
    """How a guarded move is executed.

    ``force_threshold`` (N): a surface is in contact when its touch sensor reads
    more. ``speed`` (m/s): palm speed; ``finger_speed`` (m/s): rate of change of
    the opening. The physics timestep is the model's. The approach speed bounds what a
    touch does to a free object (the impulse of the hand's moving mass): at 0.05 m/s the
    screwdriver moves less than 1 mm in more than 99% of random touches (``nbt-bench
    diagnose motion``).

    ``physics``: ``"fast"`` or ``"dynamic"`` (:data:`PHYSICS`). ``clearance`` (m): with
    ``fast``, the distance from anything at which the kinematic advance hands over to
    the simulation; ``rest_speed`` (m/s or rad/s): the scene counts as at rest (nothing
    but the hand moves) while every other joint velocity is below it.
    """

    force_threshold: float = 0.05
    speed: float = 0.05
    finger_speed: float = 0.1
    physics: str = "fast"
    clearance: float = 0.0002
    rest_speed: float = 1e-6

    def __post_init__(self):
        for name in ("force_threshold", "speed", "finger_speed", "clearance", "rest_speed"):
            v = getattr(self, name)
            number = isinstance(v, (int, float)) and not isinstance(v, bool)
            if not number or not math.isfinite(v) or v <= 0:
                raise ValueError(f"{name} must be a finite number > 0, got {v!r}")
        if not isinstance(self.physics, str) or self.physics not in PHYSICS:
            raise ValueError(f"physics must be one of {', '.join(map(repr, PHYSICS))}, "
                             f"got {self.physics!r}")


@dataclass(frozen=True, eq=False)
class TouchReading:
    """What the hand read at the end of a guarded move.

    Per sensing surface (order :data:`nbt_envs.world.hand.SURFACES`): ``contact`` (0/1
    after the detector's noise), ``force`` (touch sensor, N), ``position`` and
    ``normal`` of the contact in the hand frame (of MuJoCo's contact nearest the
    surface's centre of pressure, with position/normal noise; the normal is the
    touched object's outward surface normal); zeros where ``contact`` is 0.
    ``taxels`` (pads x 4 x 4, N) likewise. ``stop_index`` is the step where the
    move stopped (``T - 1`` if it ran to the end), ``tau`` its travel parameter,
    ``stopped`` whether the detector fired. ``palm_pos``/``palm_quat``: palm pose
    (world) at the stop. ``wrist_force``/``wrist_torque``: the wrist sensor (palm
    frame). ``touched_geoms``: per surface, the id of the object geom of the
    reported contact (-1 if none), for diagnostics and tests. ``physics_steps``:
    MuJoCo steps simulated; ``glided_steps``: physics steps the hand was advanced
    kinematically instead (``physics="fast"``). ``start_blocked``: the start pose
    already penetrated something, so the move did not start (stop at step 0, contact
    certain).
    """

    contact: np.ndarray
    force: np.ndarray
    position: np.ndarray
    normal: np.ndarray
    taxels: np.ndarray
    stop_index: int
    tau: float
    stopped: bool
    palm_pos: np.ndarray
    palm_quat: np.ndarray
    wrist_force: np.ndarray
    wrist_torque: np.ndarray
    touched_geoms: np.ndarray
    physics_steps: int
    start_blocked: bool = False
    glided_steps: int = 0

    def to_world(self, point_hand) -> np.ndarray:
        """Transform a point from the hand frame at the stop into the world frame."""
        R = np.empty(9)
        mujoco.mju_quat2Mat(R, self.palm_quat)
        return self.palm_pos + R.reshape(3, 3) @ np.asarray(point_hand, dtype=float)

    def direction_to_world(self, vec_hand) -> np.ndarray:
        """Rotate a direction from the hand frame at the stop into the world frame."""
        R = np.empty(9)
        mujoco.mju_quat2Mat(R, self.palm_quat)
        return R.reshape(3, 3) @ np.asarray(vec_hand, dtype=float)

    def measurement(self) -> Measurement:
        """What the belief sees of this reading (Eq. 8): the stop, and for every flagged
        surface the contact point and normal in the world frame."""
        flagged = np.flatnonzero(self.contact)
        points = np.array([self.to_world(self.position[s]) for s in flagged]).reshape(-1, 3)
        normals = np.array([self.direction_to_world(self.normal[s])
                            for s in flagged]).reshape(-1, 3)
        return Measurement(int(self.stop_index), bool(self.stopped), points, normals)


class Toucher:
    """Executes touching actions in one :class:`~nbt_envs.world.scenes.Scene`.

    Holds what does not change between touches (hand addresses, buffers).
    """

    def __init__(self, scene: Scene, config: TouchConfig | None = None):
        if not isinstance(scene, Scene):
            raise ValueError("scene must be an nbt_envs.world.scenes.Scene, "
                             f"got {type(scene).__name__}")
        if config is not None and not isinstance(config, TouchConfig):
            raise ValueError(f"config must be a TouchConfig, got {type(config).__name__}")
        self.scene = scene
        self.config = config or TouchConfig()
        self.hand = Hand(scene.model)
        self._force6 = np.zeros(6)
        self._R = np.empty(9)
        self._plans: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()
        self._clearance_pairs()

    def _clearance_pairs(self) -> None:
        # Every (hand geom, other geom) that can make a contact: the explicit pairs, and
        # for a hand geom that still collides dynamically, what its filter admits.
        m, hand = self.scene.model, self.hand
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
        others = np.ones(m.nv, dtype=bool)
        others[hand.dof_adr] = False
        self._other_dofs = np.flatnonzero(others)

    def _geom_moves(self, dq: np.ndarray) -> np.ndarray:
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
        of its geoms stay ``config.clearance`` apart, each hand geom moving by ``moves``
        (pairs x 3, m per step); ``-inf`` for a plane or height field (no sphere)."""
        lower = self._sphere_gaps()
        speed = np.sqrt((moves ** 2).sum(axis=1))
        with np.errstate(divide="ignore", invalid="ignore"):
            t = np.where(speed > 0, (lower - self.config.clearance) / speed, np.inf)
        return now + np.where(np.isfinite(self._gap_radius), t, -np.inf)

    def free_steps(self, moves: np.ndarray, horizon: int, known: np.ndarray | None = None,
                   now: int = 0) -> int:
        """How many steps (at most ``horizon``) the hand can move, each hand geom of the
        clearance pairs by ``moves`` (pairs x 3, m per step), from the current geom poses
        while staying ``config.clearance`` clear of everything it can touch.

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
        clr = self.config.clearance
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

    def clearance(self, distmax: float = 1.0) -> float:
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

    def steps_per_segment(self, action: TouchAction) -> np.ndarray:
        """MuJoCo steps between consecutive action steps (>= 1 each)."""
        dt = self.scene.model.opt.timestep
        dist = np.linalg.norm(np.diff(action.positions, axis=0), axis=1)
        dopen = np.abs(np.diff(action.openings))
        duration = np.maximum(dist / self.config.speed, dopen / self.config.finger_speed)
        return np.maximum(1, np.ceil(duration / dt - 1e-9)).astype(int)

    def _plan(self, action: TouchAction):
        # What the move needs besides the state, computed once per action.
        plan = self._plans.get(action)
        if plan is None:
            dt = self.scene.model.opt.timestep
            nsub = self.steps_per_segment(action)
            vel = np.diff(action.positions, axis=0) / (nsub * dt)[:, None]
            orate = np.diff(action.openings) / (nsub * dt)
            # Where consecutive segments share a velocity the servo command stays
            # as it is: the targets integrate exactly (act += dt * ctrl), so they
            # arrive on each sample without re-anchoring.
            # (Equal up to rounding: a straight line sampled by linspace.)
            change = np.ones(len(nsub), dtype=bool)
            scale = max(float(np.abs(vel).max()), float(np.abs(orate).max()), 1e-12)
            change[1:] = (np.any(np.abs(vel[1:] - vel[:-1]) > 1e-9 * scale, axis=1)
                          | (np.abs(orate[1:] - orate[:-1]) > 1e-9 * scale))
            # The physics step at which each sample is reached.
            first = np.concatenate([[0], np.cumsum(nsub)])
            plan = (nsub.tolist(), vel, orate, change.tolist(), first)
            self._plans[action] = plan
        return plan

    def execute(self, action: TouchAction, noise: SensorNoise | None = None,
                rng: np.random.Generator | None = None, observer=None) -> TouchReading:
        """Run ``action`` as a guarded move and return the readings.

        ``noise`` defaults to noise-free; a noisy model needs ``rng`` (a
        ``numpy.random.Generator``: all randomness comes from it). ``observer(k)``, if
        given, is called at the start pose (k = 0) and after each sample k of the motion,
        with the scene's data live (for frames of the motion; it must not change it).
        """
        if observer is not None and not callable(observer):
            raise ValueError(f"observer must be callable or None, got {observer!r}")
        if not isinstance(action, TouchAction):
            raise ValueError(f"action must be a TouchAction, got {type(action).__name__}")
        noise = SensorNoise() if noise is None else noise
        if not isinstance(noise, SensorNoise):
            raise ValueError(f"noise must be a SensorNoise, got {type(noise).__name__}")
        if rng is None:
            if not noise.is_noise_free:
                raise ValueError("rng (a numpy.random.Generator) is required with sensor noise")
        elif not isinstance(rng, np.random.Generator):
            raise ValueError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
        m, d, hand = self.scene.model, self.scene.data, self.hand
        nsub, vel, orate, change, first = self._plan(action)
        pos, op = action.positions, action.openings
        # One uniform draw per step for the detector (Eq. 9), drawn up front.
        u = rng.random(action.T).tolist() if noise.has_detector_noise else None
        thr = self.config.force_threshold
        sd = d.sensordata
        t0, t1 = hand.touch.start, hand.touch.stop
        step = mujoco.mj_step
        last = action.T - 1

        hand.place(d, pos[0], action.quat, op[0], vel[0], orate[0])
        mujoco.mj_forward(m, d)
        steps = 0
        k = 0
        # A start pose that already penetrates something is a planning error: the
        # move never starts (stepping would fling what the hand was put into).
        blocked = self._penetrating()
        contact = max(sd[t0:t1].tolist()) > thr
        fired = blocked or (contact if u is None else noise.detect(contact, u[0]))
        if observer is not None:
            observer(0)
        glide = None if self.config.physics == "dynamic" else _Glide(self, first, change)
        while not fired and k < last:
            if change[k]:
                d.act[hand.act_adr[:3]] = pos[k] - hand.home
                d.act[hand.act_adr[3:]] = 0.5 * op[k]
                hand.command(d, vel[k], orate[k])
                if glide is not None:
                    glide.anchor(k)
            if glide is not None and observer is None:
                # Through free space, several samples at once: up to the first sample
                # whose detector fires without contact (alpha), if one comes first.
                to = glide.samples(k, u, noise)
                if to > k:
                    steps += 1
                    k = to
                    contact = max(sd[t0:t1].tolist()) > thr
                    fired = contact if u is None else noise.detect(contact, u[k])
                    continue
            n = nsub[k]
            k += 1
            # The force is monitored at every physics step, so a brief impact (a
            # hand grazing an edge bounces off it) is not missed between samples.
            # The detector's noisy reading is drawn once per sample of tau: a
            # contact seen during segment k is detected with probability 1 - beta
            # and the move stops right there; a miss lets the segment run out.
            contact = False
            done = 0
            if glide is not None:
                jump = glide.within(k - 1, n)
                if jump:
                    done = jump
                    steps += 1
                    contact = max(sd[t0:t1].tolist()) > thr
            while done < n and not contact:
                step(m, d)
                done += 1
                steps += 1
                if max(sd[t0:t1].tolist()) > thr:
                    contact = True
            fired = contact if u is None else noise.detect(contact, u[k])
            if contact and not fired and done < n:
                step(m, d, n - done)
                steps += n - done
            if glide is not None and not fired:
                glide.stepped(k)
            if observer is not None:
                observer(k)
        glided = 0 if glide is None else glide.glided
        return self._read(action, noise, rng, k, fired, steps, blocked, glided)

    def _penetrating(self) -> bool:
        d = self.scene.data
        if d.ncon == 0:
            return False
        pair = d.contact.geom
        on_hand = self.hand.is_hand_geom[pair]
        return bool(np.any((on_hand[:, 0] != on_hand[:, 1]) & (d.contact.dist < 0)))

    def surface_contacts(self):
        """MuJoCo's current hand-object contacts, sorted by sensing surface.

        Returns ``(surface, force, point, normal, geom)`` arrays over those
        contacts: surface index (-1 outside every surface), normal force (N),
        contact point (world), the touched object's outward unit normal (world)
        and the touched geom's id. A contact belongs to a surface by the rule of
        MuJoCo's touch sensor: a contact of the site's body inside the site's box.
        """
        m, d, hand = self.scene.model, self.scene.data, self.hand
        if d.ncon == 0:
            return (np.zeros(0, dtype=int), np.zeros(0), np.zeros((0, 3)), np.zeros((0, 3)),
                    np.zeros(0, dtype=int))
        pair = d.contact.geom
        on_hand = hand.is_hand_geom[pair]
        rows = np.flatnonzero(on_hand[:, 0] != on_hand[:, 1])
        pair, on_hand2 = pair[rows], on_hand[rows, 1]
        hand_geom = np.where(on_hand2, pair[:, 1], pair[:, 0])
        geom = np.where(on_hand2, pair[:, 0], pair[:, 1])
        point = d.contact.pos[rows]
        # The contact frame's x axis points from geom1 to geom2.
        normal = d.contact.frame[rows, :3] * np.where(on_hand2, 1.0, -1.0)[:, None]
        force = np.zeros(len(rows))
        for j, i in enumerate(rows.tolist()):
            mujoco.mj_contactForce(m, d, i, self._force6)
            force[j] = max(float(self._force6[0]), 0.0)
        # Point-in-site-box test for every (contact, surface) pair.
        sites = hand.surface_sites
        rel = point[:, None, :] - d.site_xpos[sites][None, :, :]          # (c, s, 3)
        mats = d.site_xmat[sites].reshape(-1, 3, 3)                          # (s, 3, 3)
        local = np.einsum("sji,csj->csi", mats, rel)                         # R^T rel
        inside = np.all(np.abs(local) <= m.site_size[sites][None], axis=2)
        inside &= (m.geom_bodyid[hand_geom][:, None] == hand.surface_bodies[None, :])
        surface = np.where(inside.any(axis=1), np.argmax(inside, axis=1), -1)
        return surface, force, point, normal, geom

    def _read(self, action, noise, rng, k, fired, steps, blocked, glided=0) -> TouchReading:
        d, hand = self.scene.data, self.hand
        n = len(SURFACES)
        touch = d.sensordata[hand.touch].copy()
        surface, force, point, nrm, geom = self.surface_contacts()
        true_contact = touch > self.config.force_threshold
        if blocked:
            true_contact |= np.isin(np.arange(n), surface)
        palm_pos, palm_quat = hand.palm_pose(d)
        mujoco.mju_quat2Mat(self._R, palm_quat)
        R = self._R.reshape(3, 3)
        position = np.zeros((n, 3))
        normal = np.zeros((n, 3))
        touched = np.full(n, -1)
        for s in np.flatnonzero(true_contact):
            on = np.flatnonzero((surface == s) & (force > 0))
            if len(on) == 0:
                on = np.flatnonzero(surface == s)
                if len(on) == 0:
                    continue
            # The reported contact is MuJoCo's contact nearest the surface's centre
            # of pressure: a point on the touched surface (a pad pressed on a rim
            # or an edge has its centre of pressure off the material), with that
            # contact's normal. Contacts as near as each other to within 1 um (a
            # face pressed flat: its corners around the centre) are told apart by
            # their position on a 1 um lattice, not by the solver's rounding.
            w = force[on] if force[on].sum() > 0 else np.ones(len(on))
            centre = w @ point[on] / w.sum()
            gap = np.linalg.norm(point[on] - centre, axis=1)
            near = on[gap <= gap.min() + 1e-6]
            if len(near) > 1:
                grid = np.round(point[near] / 1e-6)
                near = near[np.lexsort(grid.T[::-1])]
            j = near[0]
            position[s] = R.T @ (point[j] - palm_pos)
            normal[s] = R.T @ nrm[j]
            touched[s] = geom[j]

        if fired and not true_contact.any():
            # A false positive (Eq. 9, alpha): the detector fired without contact. Its
            # tactile reading is noise: a point anywhere on the action's surface pad, a
            # normal anywhere in the hemisphere facing it (the belief's phantom density
            # is the floor of Eqs. 10-11, an uninformative reading).
            s = SURFACES.index(action.surface)
            flags = np.zeros(n, dtype=bool)
            flags[s] = True
            site = hand.surface_sites[s]
            if rng is None:
                # Noise-free (a blocked start, no sensing surface in contact): the pad's
                # centre and normal, deterministic.
                position[s] = R.T @ (d.site_xpos[site] - palm_pos)
                normal[s] = -SURFACE_NORMALS[s]
            else:
                half = self.scene.model.site_size[site]
                local = rng.uniform(-half, half)
                at = d.site_xpos[site] + d.site_xmat[site].reshape(3, 3) @ local
                position[s] = R.T @ (at - palm_pos)
                v = rng.normal(size=3)
                v /= np.linalg.norm(v)
                normal[s] = v if v @ SURFACE_NORMALS[s] <= 0 else -v
            touch = np.where(flags, self.config.force_threshold, 0.0)
        else:
            flags = true_contact & fired
        out_pos = np.zeros((n, 3))
        out_nrm = np.zeros((n, 3))
        for s in np.flatnonzero(flags):
            out_pos[s] = noise.position(position[s], rng)
            out_nrm[s] = noise.normal(normal[s], rng)
        taxels = np.zeros((len(TAXEL_PADS), *TAXEL_SHAPE))
        for p, sl in enumerate(hand.taxels):
            s = SURFACES.index(TAXEL_PADS[p])
            if flags[s] and true_contact[s]:
                taxels[p] = d.sensordata[sl].reshape(TAXEL_SHAPE)
        return TouchReading(
            contact=flags.astype(float),
            force=np.where(flags, touch, 0.0),
            position=out_pos,
            normal=out_nrm,
            taxels=taxels,
            stop_index=int(k),
            tau=k / (action.T - 1),
            stopped=bool(fired),
            palm_pos=palm_pos,
            palm_quat=palm_quat,
            wrist_force=d.sensordata[hand.wrist_force].copy(),
            wrist_torque=d.sensordata[hand.wrist_torque].copy(),
            touched_geoms=np.where(flags & true_contact, touched, -1),
            physics_steps=int(steps),
            start_blocked=bool(blocked),
            glided_steps=int(glided),
        )


class _Glide:
    """Conservative advancement of the hand through free space for one guarded move.

    Tracks the physics step ``g`` the scene's state is at, the hand's command since the
    last change (``anchor``) and the step up to which the hand is known to stay
    :attr:`TouchConfig.clearance` from everything (``safe``). While the hand tracks its
    command exactly and the rest of the scene is at rest, MuJoCo's integration moves
    the hand's joints and servo targets by ``dt * v`` per step and nothing else changes;
    a glide writes that state directly, one step short of the target, and simulates the
    last step (so that ``MjData`` holds what a step leaves: positions and sensors
    computed before the integration).
    """

    def __init__(self, toucher: Toucher, first: np.ndarray, change: list):
        self.t = toucher
        self.change = change
        self.first = first.tolist()
        self.total = int(first[-1])
        self.dt = toucher.scene.model.opt.timestep
        self.time0 = toucher.scene.data.time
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
        d, hand = self.t.scene.data, self.t.hand
        self.q0 = d.act[hand.act_adr].copy()
        self.g0 = self.first[k]
        self.v = d.ctrl[hand.servo].copy()
        # Each hand geom translates (slide joints only): its displacement per step.
        self.moves = self.t._geom_moves(self.v * self.dt)
        self.known = None
        self.safe, self.safe_at = self.g, -1

    def _free(self) -> bool:
        # The hand on its command exactly, nothing else moving.
        d, hand, cfg = self.t.scene.data, self.t.hand, self.t.config
        q = self.q0 + ((self.g - self.g0) * self.dt) * self.v
        err = np.concatenate([d.qpos[hand.qpos_adr] - q, d.act[hand.act_adr] - q,
                              d.qvel[hand.dof_adr] - self.v])
        if max(map(abs, err.tolist())) > 1e-9:
            return False
        other = self.t._other_dofs
        return other.size == 0 or max(map(abs, d.qvel[other].tolist())) < cfg.rest_speed

    def _room(self, need: int) -> int:
        """Steps the hand can move from here keeping ``clearance`` from anything; measured
        again (:meth:`Toucher.free_steps`) when what is known falls short of ``need``."""
        if self.safe - self.g < need and self.safe_at != self.g:
            self.safe_at = self.g
            if not self._free():
                self.safe = self.g
                return 0
            # MjData's geom poses lag the state by the last step (one step's motion).
            at = self.g if self.g == 0 else self.g - 1
            if self.known is None:
                self.known = self.t.sphere_bounds(self.moves, at)
            self.safe = at + self.t.free_steps(self.moves, self.total - at, self.known, at)
        return max(0, self.safe - self.g)

    def _to(self, g: int) -> None:
        m, d, hand = self.t.scene.model, self.t.scene.data, self.t.hand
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


def execute_touch(scene: Scene, action: TouchAction, noise: SensorNoise | None = None,
                  rng: np.random.Generator | None = None,
                  config: TouchConfig | None = None) -> TouchReading:
    """Execute ``action`` in ``scene`` as a guarded move (see :class:`Toucher`)."""
    return Toucher(scene, config).execute(action, noise, rng)
