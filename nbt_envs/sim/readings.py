"""What the hand reads at the end of a guarded move (:class:`TouchReading`), from MuJoCo's
contacts and the hand's sensors.

:func:`surface_contacts` sorts MuJoCo's hand-object contacts by sensing surface (the
touch sensor's rule); :func:`read_touch` turns them, at the move's stop, into the
readings: per surface the contact nearest its centre of pressure in the hand frame,
through the noise model of :class:`nbt_envs.world.sensors.SensorNoise` (a detector
that fired without contact reports a phantom contact on the action's pad).
:mod:`nbt_envs.sim.touch` runs the move.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from nbt_envs.sim.drive import Hand
from nbt_envs.world.actions import TouchAction
from nbt_envs.world.hand import SURFACE_NORMALS, SURFACES, TAXEL_PADS, TAXEL_SHAPE
from nbt_envs.world.scenes import Scene
from nbt_envs.world.sensors import Measurement, SensorNoise

__all__ = ["TouchReading", "penetrating", "read_touch", "surface_contacts"]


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


def penetrating(scene: Scene, hand: Hand) -> bool:
    """Whether a hand geom penetrates another geom in MuJoCo's current contacts."""
    d = scene.data
    if d.ncon == 0:
        return False
    pair = d.contact.geom
    on_hand = hand.is_hand_geom[pair]
    return bool(np.any((on_hand[:, 0] != on_hand[:, 1]) & (d.contact.dist < 0)))


def surface_contacts(scene: Scene, hand: Hand):
    """MuJoCo's current hand-object contacts, sorted by sensing surface.

    Returns ``(surface, force, point, normal, geom)`` arrays over those
    contacts: surface index (-1 outside every surface), normal force (N),
    contact point (world), the touched object's outward unit normal (world)
    and the touched geom's id. A contact belongs to a surface by the rule of
    MuJoCo's touch sensor: a contact of the site's body inside the site's box.
    """
    m, d = scene.model, scene.data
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
    force6 = np.zeros(6)
    for j, i in enumerate(rows.tolist()):
        mujoco.mj_contactForce(m, d, i, force6)
        force[j] = max(float(force6[0]), 0.0)
    # Point-in-site-box test for every (contact, surface) pair.
    sites = hand.surface_sites
    rel = point[:, None, :] - d.site_xpos[sites][None, :, :]          # (c, s, 3)
    mats = d.site_xmat[sites].reshape(-1, 3, 3)                          # (s, 3, 3)
    local = np.einsum("sji,csj->csi", mats, rel)                         # R^T rel
    inside = np.all(np.abs(local) <= m.site_size[sites][None], axis=2)
    inside &= (m.geom_bodyid[hand_geom][:, None] == hand.surface_bodies[None, :])
    surface = np.where(inside.any(axis=1), np.argmax(inside, axis=1), -1)
    return surface, force, point, normal, geom


def read_touch(scene: Scene, hand: Hand, action: TouchAction, noise: SensorNoise,
               rng: np.random.Generator | None, force_threshold: float, *, stop_index: int,
               stopped: bool, physics_steps: int, start_blocked: bool,
               glided_steps: int = 0) -> TouchReading:
    """The readings of ``action``'s guarded move stopped at ``stop_index`` (``stopped``:
    whether the detector fired), from the scene's current state: a surface is in true
    contact when its touch sensor reads more than ``force_threshold`` (or, with
    ``start_blocked``, when any of MuJoCo's contacts lies on it); ``noise`` (with ``rng``)
    is applied to what the detector flagged."""
    d = scene.data
    n = len(SURFACES)
    touch = d.sensordata[hand.touch].copy()
    contacts = surface_contacts(scene, hand)
    true_contact = touch > force_threshold
    if start_blocked:
        true_contact |= np.isin(np.arange(n), contacts[0])
    palm_pos, palm_quat = hand.palm_pose(d)
    R = np.empty(9)
    mujoco.mju_quat2Mat(R, palm_quat)
    R = R.reshape(3, 3)
    position, normal, touched = _reported_contacts(contacts, true_contact, R, palm_pos)
    if stopped and not true_contact.any():
        s = SURFACES.index(action.surface)
        flags = np.zeros(n, dtype=bool)
        flags[s] = True
        position[s], normal[s] = _phantom_contact(scene, hand, s, R, palm_pos, rng)
        touch = np.where(flags, force_threshold, 0.0)
    else:
        flags = true_contact & stopped
    out_pos, out_nrm = _measured(flags, position, normal, noise, rng)
    return TouchReading(
        contact=flags.astype(float),
        force=np.where(flags, touch, 0.0),
        position=out_pos,
        normal=out_nrm,
        taxels=_taxels(d, hand, flags & true_contact),
        stop_index=int(stop_index),
        tau=stop_index / (action.T - 1),
        stopped=bool(stopped),
        palm_pos=palm_pos,
        palm_quat=palm_quat,
        wrist_force=d.sensordata[hand.wrist_force].copy(),
        wrist_torque=d.sensordata[hand.wrist_torque].copy(),
        touched_geoms=np.where(flags & true_contact, touched, -1),
        physics_steps=int(physics_steps),
        start_blocked=bool(start_blocked),
        glided_steps=int(glided_steps),
    )


def _reported_contacts(contacts, true_contact: np.ndarray, R: np.ndarray,
                       palm_pos: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per surface in true contact, the reported contact's position and normal in the hand
    frame (palm at ``palm_pos``, rotation ``R``) and its object geom; zeros and -1 for the
    others (and for a surface none of ``contacts``, :func:`surface_contacts`, lies on)."""
    surface, force, point, nrm, geom = contacts
    n = len(SURFACES)
    position = np.zeros((n, 3))
    normal = np.zeros((n, 3))
    touched = np.full(n, -1)
    for s in np.flatnonzero(true_contact):
        on = np.flatnonzero((surface == s) & (force > 0))
        if len(on) == 0:
            on = np.flatnonzero(surface == s)
            if len(on) == 0:
                continue
        j = _nearest_centre_of_pressure(on, force, point)
        position[s] = R.T @ (point[j] - palm_pos)
        normal[s] = R.T @ nrm[j]
        touched[s] = geom[j]
    return position, normal, touched


def _nearest_centre_of_pressure(on: np.ndarray, force: np.ndarray, point: np.ndarray) -> int:
    """Of the contacts ``on`` (indices into ``force`` and ``point``) of one surface, the one
    reported.

    The reported contact is MuJoCo's contact nearest the surface's centre of pressure: a
    point on the touched surface (a pad pressed on a rim or an edge has its centre of
    pressure off the material), with that contact's normal. Contacts as near as each other
    to within 1 um (a face pressed flat: its corners around the centre) are told apart by
    their position on a 1 um lattice, not by the solver's rounding.
    """
    w = force[on] if force[on].sum() > 0 else np.ones(len(on))
    centre = w @ point[on] / w.sum()
    gap = np.linalg.norm(point[on] - centre, axis=1)
    near = on[gap <= gap.min() + 1e-6]
    if len(near) > 1:
        grid = np.round(point[near] / 1e-6)
        near = near[np.lexsort(grid.T[::-1])]
    return near[0]


def _phantom_contact(scene: Scene, hand: Hand, s: int, R: np.ndarray, palm_pos: np.ndarray,
                     rng: np.random.Generator | None) -> tuple[np.ndarray, np.ndarray]:
    """The position and normal (hand frame) of a false positive on surface ``s``.

    A false positive (Eq. 9, alpha): the detector fired without contact. Its tactile
    reading is noise: a point anywhere on the action's surface pad, a normal anywhere in
    the hemisphere facing it (the belief's phantom density is the floor of Eqs. 10-11, an
    uninformative reading).
    """
    d = scene.data
    site = hand.surface_sites[s]
    if rng is None:
        # Noise-free (a blocked start, no sensing surface in contact): the pad's
        # centre and normal, deterministic.
        return R.T @ (d.site_xpos[site] - palm_pos), -SURFACE_NORMALS[s]
    half = scene.model.site_size[site]
    local = rng.uniform(-half, half)
    at = d.site_xpos[site] + d.site_xmat[site].reshape(3, 3) @ local
    v = rng.normal(size=3)
    v /= np.linalg.norm(v)
    return R.T @ (at - palm_pos), (v if v @ SURFACE_NORMALS[s] <= 0 else -v)


def _measured(flags: np.ndarray, position: np.ndarray, normal: np.ndarray,
              noise: SensorNoise, rng: np.random.Generator | None
              ) -> tuple[np.ndarray, np.ndarray]:
    """The flagged surfaces' positions and normals through the sensor's noise (Eqs. 10-11);
    zeros elsewhere."""
    n = len(SURFACES)
    out_pos = np.zeros((n, 3))
    out_nrm = np.zeros((n, 3))
    for s in np.flatnonzero(flags):
        out_pos[s] = noise.position(position[s], rng)
        out_nrm[s] = noise.normal(normal[s], rng)
    return out_pos, out_nrm


def _taxels(data: mujoco.MjData, hand: Hand, touching: np.ndarray) -> np.ndarray:
    """The taxel pads' readings (pads x 4 x 4, N) where their surface is ``touching``
    (flagged and in true contact); zeros elsewhere."""
    taxels = np.zeros((len(TAXEL_PADS), *TAXEL_SHAPE))
    for p, sl in enumerate(hand.taxels):
        s = SURFACES.index(TAXEL_PADS[p])
        if touching[s]:
            taxels[p] = data.sensordata[sl].reshape(TAXEL_SHAPE)
    return taxels
