"""Shared helpers: an analytic surface-distance oracle and typical touching actions."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco
import numpy as np

from nbt_envs.actions import TouchAction, level_roll
from nbt_envs.hand import HandModel, orientation_for


def surface_distance(model, data, geom, point):
    """Unsigned distance (m) from a world point to the surface of a primitive geom.

    Closed forms per geom type, independent of MuJoCo's collision code.
    """
    local = data.geom_xmat[geom].reshape(3, 3).T @ (np.asarray(point) - data.geom_xpos[geom])
    size = model.geom_size[geom]
    t = model.geom_type[geom]
    G = mujoco.mjtGeom
    if t == G.mjGEOM_PLANE:
        return abs(local[2])
    if t == G.mjGEOM_SPHERE:
        return abs(np.linalg.norm(local) - size[0])
    if t == G.mjGEOM_BOX:
        q = np.abs(local) - size[:3]
        outside = np.linalg.norm(np.maximum(q, 0.0))
        inside = min(max(q[0], q[1], q[2]), 0.0)
        return abs(outside + inside)
    if t == G.mjGEOM_CYLINDER:
        q = np.array([np.hypot(local[0], local[1]) - size[0], abs(local[2]) - size[1]])
        return abs(np.linalg.norm(np.maximum(q, 0.0)) + min(max(q[0], q[1]), 0.0))
    if t == G.mjGEOM_CAPSULE:
        z = np.clip(local[2], -size[1], size[1])
        return abs(np.linalg.norm(local - np.array([0.0, 0.0, z])) - size[0])
    raise AssertionError(f"no oracle for geom type {t}")


def poke(name, surface, target, direction, back=0.1, past=0.03, roll=0.0, opening=0.0, T=40):
    """A straight poke whose ``surface`` travels along ``direction`` through ``target``.

    The surface's reference point (palm face centre, inner face of the left
    finger, left fingertip) passes ``target`` at the fraction back / (back + past).
    ``roll="level"`` keeps the palm's long side horizontal.
    """
    d = np.asarray(direction, float) / np.linalg.norm(direction)
    if roll == "level":
        roll = level_roll(surface, d)
    q = orientation_for(surface, d, roll)
    R = np.zeros(9)
    mujoco.mju_quat2Mat(R, q)
    R = R.reshape(3, 3)
    offset = HandModel.shipped().surface_point(surface, opening)
    palm_at_target = np.asarray(target, float) - R @ offset
    return TouchAction.line(name, "poke", surface, palm_at_target - back * d,
                            palm_at_target + past * d, q, opening, T)


def simulated_stops(sim, toucher, action, offsets) -> np.ndarray:
    """MuJoCo's stop step of ``action`` with the object of ``sim`` at each offset (``T``
    where the move ran to its end): the oracle of the belief's first-contact prediction."""
    out = []
    for off in offsets:
        sim.set_object_offset(off)
        r = toucher.execute(action)
        out.append(r.stop_index if r.stopped else action.T)
    return np.array(out)
