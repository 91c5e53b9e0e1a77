"""Generated candidate actions (paper Section III-C).

The touching directions are the negated outward normals of the object model's faces at
the prior mean (box faces, cylinder and capsule caps, and 8 radial normals of each
round side), one candidate per distinct (direction, aim point). Each is paired with a
touching surface of the hand whose normal is aligned with the direction by the minimum
rotation (:func:`nbt_envs.world.hand.orientation_for`), at a few rolls about it: the palm
(fingers open wide, so the object can pass between them) or the fingertips (fingers
closed). Near a table, horizontal faces are also approached 45 degrees from above (a
horizontal approach to a low face puts the palm into the table). The motion starts and
ends a margin beyond the prior's extent along the direction, so every hypothesis of
the prior box is swept. Pinch and cage actions come from the object's principal
horizontal axes. :func:`backed_off` moves a start back until it is clear of the object
for the prior; the inference model masks a candidate whose start pose is in contact
for more than a small part of the belief.

The generated (or paper) actions are *templates*: at every step the inference model
re-aims each at the current belief (:func:`reaim_shift`), translating it by the whole
grid vector nearest the posterior mean's offset across its direction (a poke or cage
keeps its travel along the direction; a pinch re-centres in all three axes), within
:func:`reaim_extent` cells of the nominal aim.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from nbt_envs.model.geometry import leading_clearance
from nbt_envs.model.primitives import Primitive, projected_extent, ray_interval
from nbt_envs.world.actions import POKE_SURFACES, TouchAction, cage, pinch, poke
from nbt_envs.world.hand import HandModel

G = mujoco.mjtGeom
ROLLS = (0.0, np.pi / 2)
"""Roll samples (rad) about the touching direction (the hand is symmetric under pi)."""
LARGE_FACE = 0.15
"""A face wider than this (m, half-size) is aimed at a point near the object, not its centre."""
NEAR_FACE = 0.2
"""A large face whose nearest point is farther than this (m) from the object is skipped."""
AIM_SHIFT = 0.12
"""On a large face the aim point is moved this far (m) down, or towards the robot."""
TABLE_AIM = np.array([0.0, -0.12, 0.0])
"""The table is touched this far (m) in front of the object (towards the robot at -y)."""
VISIBLE_REACH = 0.3
"""A face is approachable when the line back along its normal is free for this long (m)."""
SAME_ANGLE = np.radians(25)
"""Faces whose normals are closer than this (rad) and ..."""
SAME_DISTANCE = 0.03
"""... whose aim points are closer than this (m), give one candidate."""
SIDE_LIMIT = -0.3
"""cos of the largest angle (about 107 degrees) between a face normal and the approach
side (or, with a table, the vertical) for the face to be touched."""
HORIZONTAL = 0.3
"""|normal_z| below this: a horizontal face, also approached 45 degrees from above."""
REAIM_REACH = 1.0
"""A template that re-aims along two grid axes (an axis-aligned poke) reaches this share of
the prior's half-width from its nominal aim: the posterior mean anywhere in the box."""
OBLIQUE_REACH = 0.5
"""A template that re-aims along all three axes (an oblique poke, a pinch) reaches this
share: its extended table grows with the cube of the reach, not the square."""
FREE_AXIS = 1e-6
"""A grid axis is free for a template (it re-aims along it) when its component across the
template's direction is longer than this."""
CLEARANCE = 0.005
"""A backed-off start keeps the hand this far (m) from the object for every hypothesis."""
BACK_OFF_LIMIT = 0.15
"""The longest back-off (m)."""
PINCH_HEIGHT = 0.005
"""A pinch closes this far (m) above the table (re-aimed: above the highest table the
belief holds, :func:`reaim_shift`)."""


@dataclass(frozen=True)
class Face:
    """A face of the object model: outward ``normal`` and ``point`` (its aim point), world."""

    name: str
    normal: np.ndarray
    point: np.ndarray


def model_faces(prims: list[Primitive], origin: np.ndarray) -> list[Face]:
    """The faces of the object model at the prior mean (``origin``: the object origin)."""
    faces = []
    for p in prims:
        s, R = p.size, p.rot
        if p.kind == G.mjGEOM_BOX:
            for i in range(3):
                for sign in (-1.0, 1.0):
                    n = sign * R[:, i]
                    others = [j for j in range(3) if j != i]
                    point = p.pos + n * s[i]
                    if max(s[others]) > LARGE_FACE:
                        point = _near_point(p, i, sign, origin)
                        if point is None:
                            continue
                    faces.append(Face(f"{p.name}{'+-'[sign < 0]}{'xyz'[i]}", n, point))
        elif p.kind in (G.mjGEOM_CYLINDER, G.mjGEOM_CAPSULE):
            axis = R[:, 2]
            cap = s[1] + (s[0] if p.kind == G.mjGEOM_CAPSULE else 0.0)
            for sign in (-1.0, 1.0):
                faces.append(Face(f"{p.name}_cap{'+-'[sign < 0]}", sign * axis,
                                  p.pos + sign * cap * axis))
            for k in range(8):
                ang = k * np.pi / 4
                n = np.cos(ang) * R[:, 0] + np.sin(ang) * R[:, 1]
                faces.append(Face(f"{p.name}_side{k}", n, p.pos + s[0] * n))
        elif p.kind == G.mjGEOM_PLANE:
            # The table: aim in front of the object (towards the robot at -y).
            n = R[:, 2]
            point = origin - n * (n @ (origin - p.pos)) + TABLE_AIM
            faces.append(Face(f"{p.name}", n, point))
        elif p.kind == G.mjGEOM_SPHERE:
            for i in range(3):
                for sign in (-1.0, 1.0):
                    n = sign * R[:, i]
                    faces.append(Face(f"{p.name}{'+-'[sign < 0]}{'xyz'[i]}", n, p.pos + s[0] * n))
    return faces


def _near_point(p: Primitive, i: int, sign: float, origin: np.ndarray):
    """On a large box face: the point nearest the object origin, moved :data:`AIM_SHIFT`
    down (or towards the robot on a horizontal face); ``None`` if the face is far or too
    small."""
    s, R = p.size, p.rot
    local = R.T @ (origin - p.pos)
    local[i] = sign * s[i]
    local = np.clip(local, -s[:3], s[:3])
    world = p.pos + R @ local
    if np.linalg.norm(world - origin) > NEAR_FACE:
        return None
    n = sign * R[:, i]
    want = np.array([0.0, -0.5, -1.0])
    want -= n * (n @ want)
    if np.linalg.norm(want) < 1e-9:
        return None
    world = world + AIM_SHIFT * want / np.linalg.norm(want)
    local = R.T @ (world - p.pos)
    if np.any(np.abs(np.delete(local, i)) > np.delete(s[:3], i)):
        return None
    return world


def _visible(face: Face, prims: list[Primitive], reach: float = VISIBLE_REACH) -> bool:
    """The face can be approached: the line back along its normal is free for ``reach`` m."""
    o = (face.point + 1e-3 * face.normal)[None]
    for p in prims:
        t_in, t_out = ray_interval(p, o, face.normal)
        if t_in[0] <= t_out[0] and t_out[0] >= 0 and t_in[0] <= reach:
            return False
    return True


def backed_off(action: TouchAction, prims, hand: HandModel, offsets,
               limit: float = BACK_OFF_LIMIT) -> TouchAction:
    """``action`` with its start moved back along the motion until no hypothesis in
    ``offsets`` has a moving hand part closer than :data:`CLEARANCE` to the object at the
    start, by at most ``limit`` m; unchanged if it is clear, or cannot be cleared (it is
    then masked)."""
    if action.kind == "pinch":
        return action
    clear = leading_clearance(prims, hand, action, offsets)
    need = CLEARANCE - clear
    if not (0 < need <= limit):
        return action
    d = action.direction
    start = action.positions[0] - need * d
    return TouchAction.line(action.name, action.kind, action.surface, start,
                            action.positions[-1], action.quat, float(action.openings[0]),
                            action.T, opening_end=float(action.openings[-1]))


def generated(prims: list[Primitive], origin, half_width, table: bool,
              surfaces=POKE_SURFACES, rolls=ROLLS, approach=None,
              hand: HandModel | None = None) -> list[TouchAction]:
    """The generated candidate set (see the module docstring), in a fixed order.

    ``approach`` (a unit vector, optional): the side the robot works from; faces whose
    normal points against it (cosine below :data:`SIDE_LIMIT`) are not approached (the
    door is touched from the robot's side, never from behind). With a ``table`` the hand
    never comes from below it. ``hand``: the hand whose surfaces touch (default: the
    shipped one).
    """
    origin = np.asarray(origin, dtype=float)
    half = np.asarray(half_width, dtype=float)
    faces = [f for f in model_faces(prims, origin) if _visible(f, prims)]
    if table:
        faces = [f for f in faces if f.normal[2] > SIDE_LIMIT]
    if approach is not None:
        faces = [f for f in faces if f.normal @ np.asarray(approach, dtype=float) > SIDE_LIMIT]
    chosen: list[Face] = []
    for f in faces:
        same = any(f.normal @ c.normal > np.cos(SAME_ANGLE)
                   and np.linalg.norm(f.point - c.point) < SAME_DISTANCE for c in chosen)
        if not same:
            chosen.append(f)
    out = []
    for f in chosen:
        directions = [("", -f.normal)]
        if table and abs(f.normal[2]) < HORIZONTAL:
            # A horizontal approach near the table puts the palm (150 mm long) into it:
            # also approach the face 45 degrees from above.
            tilt = -f.normal - np.array([0.0, 0.0, 1.0])
            directions.append(("_tilt", tilt / np.linalg.norm(tilt)))
        for suffix, d in directions:
            for s in surfaces:
                for r in rolls:
                    out.append(poke(f"poke_{f.name}{suffix}_{s}_r{round(np.degrees(r))}", s,
                                    f.point, d, half, r, hand=hand))
    if table:
        body = [p for p in prims if p.kind != G.mjGEOM_PLANE]
        table_z = min(p.pos[2] for p in prims if p.kind == G.mjGEOM_PLANE)
        centre = np.mean([p.pos for p in body], axis=0)
        up = np.array([[0.0, 0.0, 1.0]])
        top = max(p.pos[2] + projected_extent(p, up)[0] for p in body)
        for axis, label in ((np.array([1.0, 0.0, 0.0]), "x"), (np.array([0.0, 1.0, 0.0]), "y")):
            z = table_z + PINCH_HEIGHT            # re-aimed above the belief's highest table
            out.append(pinch(f"pinch_{label}", [centre[0], centre[1], z], axis))
            out.append(cage(f"cage_{label}", [centre[0], centre[1], table_z], axis, half,
                            top - table_z + half[2]))
    return out


def reaim_projection(action: TouchAction) -> np.ndarray:
    """(3, 3): the part of an offset a template re-aims by. A poke or a cage keeps its
    travel along its direction (the offset across it); a pinch re-centres fully."""
    if action.kind == "pinch":
        return np.eye(3)
    d = action.direction
    return np.eye(3) - np.outer(d, d)


def reaim_extent(action: TouchAction, n_cells) -> np.ndarray:
    """Cells (3,) the template may be shifted by along each grid axis: 0 along an axis
    its re-aiming never moves (the direction of an axis-aligned poke), else
    :data:`REAIM_REACH` (two free axes) or :data:`OBLIQUE_REACH` (three) of the grid's
    half-width (``n_cells`` per axis)."""
    free = np.linalg.norm(reaim_projection(action), axis=0) > FREE_AXIS
    half = (np.asarray(n_cells, dtype=np.int64) - 1) // 2
    reach = REAIM_REACH if free.sum() < 3 or action.kind == "pinch" else OBLIQUE_REACH
    return np.where(free, np.floor(reach * half).astype(np.int64), 0)


def reaim_shift(projections: np.ndarray, extents: np.ndarray, mean_offset,
                spacing: float, lifted=None, top: float = 0.0) -> np.ndarray:
    """(K, 3) int: the grid vector each template is translated by for a belief whose mean
    offset from the nominal pose is ``mean_offset`` (m): the projection of the mean
    (:func:`reaim_projection`, stacked (K, 3, 3)) rounded to whole cells and limited to
    each template's :func:`reaim_extent` (beyond it, the nearest aim the tables hold).
    ``lifted`` (K,) bool, optional: templates that close just above the table (pinches)
    take their height from ``top``, the highest offset in z the belief holds (m), so they
    start clear of the table for its whole support and come down as z is learned."""
    g = np.rint(projections @ np.asarray(mean_offset, dtype=float) / spacing)
    if lifted is not None:
        g[np.asarray(lifted, dtype=bool), 2] = np.ceil(top / spacing - 1e-9)
    return np.clip(g, -extents, extents).astype(np.int64)


LIFT_QUANTILE = 0.995
"""A pinch closes above this quantile of the belief's z (its support, less the tail the
masks allow: :data:`nbt_envs.model.inference.MAX_BLOCKED`)."""
