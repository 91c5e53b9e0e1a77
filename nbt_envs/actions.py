"""Candidate touching actions (paper Section III-C, DESIGN.md section 3).

Generated candidates: the touching directions are the negated outward normals
of the object model's faces at the prior mean (box faces, cylinder and capsule
caps, and 8 radial normals of each round side), one candidate per distinct
(direction, aim point). Each is paired with a touching surface of the hand whose
normal is aligned with the direction by the minimum rotation
(:func:`nbt_envs.hand.orientation_for`), at a few rolls about it: the palm (fingers
open wide, so the object can pass between them) or the fingertips (fingers
closed). Near a table, horizontal faces are also approached 45 degrees from above
(a horizontal approach to a low face puts the palm into the table). The motion starts
and ends a margin beyond the prior's extent along the direction, so every hypothesis of
the prior box is swept. Pinch and cage
actions come from the object's principal horizontal axes. Collision pruning
happens against the belief (:mod:`nbt_envs.envs`): a candidate whose start pose
penetrates the object for more than a small part of the prior is masked.

Each task also has the paper's three actions (``action_set="paper"``), in the
paper's order.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from nbt_envs.geometry import HandModel, Primitive, leading_clearance, projected_extent
from nbt_envs.hand import FINGER_LENGTH, OPENING_RANGE, orientation_for
from nbt_envs.touch import TouchAction

G = mujoco.mjtGeom
T_STEPS = 40
"""Samples of tau per action."""
MARGIN = 0.02
"""Travel (m) before and after the prior's extent along the direction."""
ROLLS = (0.0, np.pi / 2)
"""Roll samples (rad) about the touching direction (the hand is symmetric under pi)."""
LARGE_FACE = 0.15
"""A face wider than this (m, half-size) is aimed at a point near the object, not its centre."""
POKE_SURFACES = ("palm", "tips")
"""Surfaces a generated poke can use: the palm face (fingers open) or the fingertips."""

# Offset of each touching surface's reference point from the palm origin (hand frame)
# at a finger opening: palm face centre; the midpoint of the two fingertips.
_PALM_FACE = np.array([0.0, 0.0, -0.01])
_TIPS = np.array([0.0, 0.0, -0.01 - FINGER_LENGTH])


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
            point = origin - n * (n @ (origin - p.pos)) + np.array([0.0, -0.12, 0.0])
            faces.append(Face(f"{p.name}", n, point))
        elif p.kind == G.mjGEOM_SPHERE:
            for i in range(3):
                for sign in (-1.0, 1.0):
                    n = sign * R[:, i]
                    faces.append(Face(f"{p.name}{'+-'[sign < 0]}{'xyz'[i]}", n, p.pos + s[0] * n))
    return faces


def _near_point(p: Primitive, i: int, sign: float, origin: np.ndarray):
    """On a large box face: the point nearest the object origin, moved 0.12 m down (or
    towards the robot on a horizontal face); ``None`` if the face is far or too small."""
    s, R = p.size, p.rot
    local = R.T @ (origin - p.pos)
    local[i] = sign * s[i]
    local = np.clip(local, -s[:3], s[:3])
    world = p.pos + R @ local
    if np.linalg.norm(world - origin) > 0.2:
        return None
    n = sign * R[:, i]
    want = np.array([0.0, -0.5, -1.0])
    want -= n * (n @ want)
    if np.linalg.norm(want) < 1e-9:
        return None
    world = world + 0.12 * want / np.linalg.norm(want)
    local = R.T @ (world - p.pos)
    if np.any(np.abs(np.delete(local, i)) > np.delete(s[:3], i)):
        return None
    return world


def _visible(face: Face, prims: list[Primitive], reach: float = 0.3) -> bool:
    """The face can be approached: the line back along its normal is free for ``reach`` m."""
    from nbt_envs.geometry import ray_interval
    o = (face.point + 1e-3 * face.normal)[None]
    for p in prims:
        t_in, t_out = ray_interval(p, o, face.normal)
        if t_in[0] <= t_out[0] and t_out[0] >= 0 and t_in[0] <= reach:
            return False
    return True


def sweep_extent(direction: np.ndarray, half_width: np.ndarray) -> float:
    """Half-extent (m) of the prior box (per-axis half widths) along ``direction``."""
    return float(np.abs(direction) @ half_width)


def poke(name: str, surface: str, target, direction, half_width, roll: float = 0.0,
         T: int = T_STEPS) -> TouchAction:
    """A straight poke whose ``surface`` ("palm" or "tips") passes ``target`` moving along
    ``direction``, sweeping the prior's extent (``half_width`` per axis) plus a margin."""
    d = np.asarray(direction, dtype=float)
    d = d / np.linalg.norm(d)
    if surface not in POKE_SURFACES:
        raise ValueError(f"surface must be one of {', '.join(POKE_SURFACES)}, got {surface!r}")
    label = "palm" if surface == "palm" else "tip_left"
    q = orientation_for(label, d, roll)
    R = np.zeros(9)
    mujoco.mju_quat2Mat(R, q)
    R = R.reshape(3, 3)
    opening = OPENING_RANGE[1] if surface == "palm" else OPENING_RANGE[0]
    ref = _PALM_FACE if surface == "palm" else _TIPS
    palm_at_target = np.asarray(target, dtype=float) - R @ ref
    reach = sweep_extent(d, np.asarray(half_width, dtype=float)) + MARGIN
    return TouchAction.line(name, "poke", label, palm_at_target - reach * d,
                            palm_at_target + reach * d, q, opening, T)


def _palm_down(axis, tips_at) -> tuple[np.ndarray, np.ndarray]:
    """Palm facing down, fingers sliding along horizontal ``axis`` (world): the hand
    orientation and the palm position that puts the fingertips' midpoint at ``tips_at``."""
    a = np.asarray(axis, dtype=float)
    a = a / np.linalg.norm(a)
    r = np.zeros(4)
    mujoco.mju_axisAngle2Quat(r, np.array([0.0, 0.0, 1.0]), float(np.arctan2(a[1], a[0])))
    q = np.zeros(4)
    mujoco.mju_mulQuat(q, r, orientation_for("palm", [0.0, 0.0, -1.0], 0.0))
    R = np.zeros(9)
    mujoco.mju_quat2Mat(R, q)
    return q, np.asarray(tips_at, dtype=float) - R.reshape(3, 3) @ _TIPS


def pinch(name: str, centre, axis, T: int = T_STEPS) -> TouchAction:
    """Fingers close from fully open to shut along horizontal ``axis`` (world), palm down,
    the fingertips' midpoint at ``centre``; the palm stands still."""
    q, palm = _palm_down(axis, centre)
    return TouchAction.line(name, "pinch", "finger_left", palm, palm, q, OPENING_RANGE[1], T,
                            opening_end=OPENING_RANGE[0])


def cage(name: str, centre, axis, half_width, height: float, T: int = T_STEPS) -> TouchAction:
    """Palm down, fingers wide open along horizontal ``axis``, descending over ``centre``
    (the table point below the object) from ``height`` (m) above it, fingertips first,
    until a fingertip meets the table (or the object, if it does not fit between)."""
    q, palm = _palm_down(axis, centre)
    d = np.array([0.0, 0.0, -1.0])
    reach = sweep_extent(d, np.asarray(half_width, dtype=float)) + MARGIN
    return TouchAction.line(name, "cage", "tip_left", palm - (height + reach) * d,
                            palm + reach * d, q, OPENING_RANGE[1], T)


def backed_off(action: TouchAction, prims, hand: HandModel, offsets,
               limit: float = 0.15) -> TouchAction:
    """``action`` with its start moved back along the motion until no hypothesis in
    ``offsets`` has the hand overlapping the object at the start (5 mm clear), by at most
    ``limit`` m; unchanged if it is clear, or cannot be cleared (it is then masked)."""
    if action.kind == "pinch":
        return action
    clear = leading_clearance(prims, hand, action, offsets)
    need = 0.005 - clear
    if not (0 < need <= limit):
        return action
    d = action.direction
    start = action.positions[0] - need * d
    return TouchAction.line(action.name, action.kind, action.surface, start,
                            action.positions[-1], action.quat, float(action.openings[0]),
                            action.T, opening_end=float(action.openings[-1]))


def generated(prims: list[Primitive], origin, half_width, table: bool,
              surfaces=POKE_SURFACES, rolls=ROLLS, approach=None) -> list[TouchAction]:
    """The generated candidate set (see the module docstring), in a fixed order.

    ``approach`` (a unit vector, optional): the side the robot works from; faces
    whose normal points more than 72 degrees away from it are not approached
    (the door is touched from the robot's side, never from behind). With a ``table`` the hand never
    comes from below it.
    """
    origin = np.asarray(origin, dtype=float)
    half = np.asarray(half_width, dtype=float)
    faces = [f for f in model_faces(prims, origin) if _visible(f, prims)]
    if table:
        faces = [f for f in faces if f.normal[2] > -0.3]
    if approach is not None:
        faces = [f for f in faces if f.normal @ np.asarray(approach, dtype=float) > -0.3]
    chosen: list[Face] = []
    for f in faces:
        same = any(f.normal @ c.normal > np.cos(np.radians(25))
                   and np.linalg.norm(f.point - c.point) < 0.03 for c in chosen)
        if not same:
            chosen.append(f)
    out = []
    for f in chosen:
        directions = [("", -f.normal)]
        if table and abs(f.normal[2]) < 0.3:
            # A horizontal approach near the table puts the palm (150 mm long) into it:
            # also approach the face 45 degrees from above.
            tilt = -f.normal - np.array([0.0, 0.0, 1.0])
            directions.append(("_tilt", tilt / np.linalg.norm(tilt)))
        for suffix, d in directions:
            for s in surfaces:
                for r in rolls:
                    out.append(poke(f"poke_{f.name}{suffix}_{s}_r{round(np.degrees(r))}", s,
                                    f.point, d, half, r))
    if table:
        body = [p for p in prims if p.kind != G.mjGEOM_PLANE]
        table_z = min(p.pos[2] for p in prims if p.kind == G.mjGEOM_PLANE)
        centre = np.mean([p.pos for p in body], axis=0)
        up = np.array([[0.0, 0.0, 1.0]])
        top = max(p.pos[2] + projected_extent(p, up)[0] for p in body)
        for axis, label in ((np.array([1.0, 0.0, 0.0]), "x"), (np.array([0.0, 1.0, 0.0]), "y")):
            z = table_z + half[2] + 0.005
            out.append(pinch(f"pinch_{label}", [centre[0], centre[1], z], axis))
            out.append(cage(f"cage_{label}", [centre[0], centre[1], table_z], axis, half,
                            top - table_z + half[2]))
    return out


def level_roll(surface: str, direction) -> float:
    """The roll (rad) about ``direction`` that keeps the palm's long side (hand x)
    horizontal; ``surface`` is a hand surface name or ``"tips"``."""
    label = "tip_left" if surface == "tips" else surface
    best, roll = np.inf, 0.0
    for r in np.linspace(0.0, np.pi, 181):
        R = np.zeros(9)
        mujoco.mju_quat2Mat(R, orientation_for(label, direction, r))
        tilt = abs(R[6])     # world z component of the hand's x axis
        if tilt < best - 1e-12:
            best, roll = tilt, r
    return roll
