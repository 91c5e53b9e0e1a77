"""The hand of ``xml/hand.xml``: its sensing surfaces, its geometry and its compliant drive.

:class:`HandModel` holds the facts the inference and the candidate constructors need
(the rigid parts as boxes, the reference point of every sensing surface), read from a
compiled MJCF that includes the hand, never typed in. Its drive in a simulation is
:class:`nbt_envs.sim.drive.Hand`.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from importlib import resources

import mujoco
import numpy as np

SURFACES: tuple[str, ...] = ("palm", "finger_left", "finger_right", "tip_left", "tip_right")
"""Sensing surfaces, in the order of every per-surface reading."""

SURFACE_NORMALS = np.array([
    [0.0, 0.0, -1.0],   # palm face
    [1.0, 0.0, 0.0],    # left finger, inner face (looks towards the right finger)
    [-1.0, 0.0, 0.0],   # right finger, inner face
    [0.0, 0.0, -1.0],   # left fingertip
    [0.0, 0.0, -1.0],   # right fingertip
])
"""Outward normal of each sensing surface in the hand frame."""

SURFACE_GEOMS: tuple[str, ...] = (
    "palm", "finger_left", "finger_right", "finger_left", "finger_right")
"""The collision geom that carries each sensing surface."""

TAXEL_PADS: tuple[str, ...] = ("palm", "finger_left", "finger_right")
"""Surfaces with a touch_grid pad, in the order of the taxel images."""

TAXEL_SHAPE = (4, 4)
"""Rows x columns of each taxel image (normal force per taxel, N)."""

OPENING_RANGE = (0.0, 0.12)
"""Allowed finger opening (m): the distance between the inner faces."""

PARTS: tuple[str, ...] = ("palm", "finger_left", "finger_right")
"""The hand's rigid parts (collision geoms of the same names in ``xml/hand.xml``)."""

_PART_OF_SURFACE = {"palm": 0, "finger_left": 1, "finger_right": 2, "tip_left": 1,
                    "tip_right": 2}


@dataclass(frozen=True)
class HandModel:
    """The hand's rigid parts as boxes in the palm frame, read from a compiled MJCF.

    ``half`` (3 parts, 3): box half-sizes along the hand axes; ``origin`` (3, 3): the
    origin of each part's body (palm frame, opening 0; the palm's is 0); ``local`` (3, 3):
    the box centre in its body; ``slide`` (3, 3): displacement of a body per metre of
    opening. ``base = origin + local``: the part centres at opening 0.
    """

    half: np.ndarray
    base: np.ndarray
    slide: np.ndarray
    origin: np.ndarray
    local: np.ndarray

    @classmethod
    def from_model(cls, model: mujoco.MjModel) -> "HandModel":
        def ident(kind, name):
            i = mujoco.mj_name2id(model, kind, name)
            if i < 0:
                raise ValueError(f"the model has no {name!r}: is xml/hand.xml included?")
            return i

        palm_body = ident(mujoco.mjtObj.mjOBJ_BODY, "palm")
        half, base, slide, origin, local = [], [], [], [], []
        for part in PARTS:
            g = ident(mujoco.mjtObj.mjOBJ_GEOM, part)
            if model.geom_type[g] != mujoco.mjtGeom.mjGEOM_BOX \
                    or not np.allclose(model.geom_quat[g], [1, 0, 0, 0]):
                raise ValueError(f"hand geom {part!r} must be an axis-aligned box")
            half.append(model.geom_size[g].copy())
            local.append(model.geom_pos[g].copy())
            body = model.geom_bodyid[g]
            if body == palm_body:
                base.append(model.geom_pos[g].copy())
                slide.append(np.zeros(3))
                origin.append(np.zeros(3))
                continue
            if model.body_parentid[body] != palm_body or not np.allclose(model.body_quat[body],
                                                                         [1, 0, 0, 0]):
                raise ValueError(f"finger body of {part!r} must be an unrotated child of the palm")
            j = model.body_jntadr[body]
            base.append(model.body_pos[body] + model.geom_pos[g])
            origin.append(model.body_pos[body].copy())
            slide.append(0.5 * model.jnt_axis[j])      # each finger moves half the opening
        return cls(*(np.array(v) for v in (half, base, slide, origin, local)))

    @classmethod
    def shipped(cls) -> "HandModel":
        """The hand of the package's ``xml/hand.xml`` (compiled once per process)."""
        return _shipped_hand()

    def centres(self, opening: float) -> np.ndarray:
        """Part centres (palm frame, m) at finger ``opening`` (m)."""
        return self.base + opening * self.slide

    def surface_point(self, surface: str, opening: float) -> np.ndarray:
        """The centre (palm frame, m) of sensing ``surface`` at finger ``opening``: the
        palm face, a finger's inner face or a fingertip; ``"tips"``: the midpoint of the
        two fingertips."""
        if surface == "tips":
            return 0.5 * (self.surface_point("tip_left", opening)
                          + self.surface_point("tip_right", opening))
        if surface not in SURFACES:
            raise ValueError(f"surface must be one of {', '.join(SURFACES)} or 'tips', "
                             f"got {surface!r}")
        j = _PART_OF_SURFACE[surface]
        n = SURFACE_NORMALS[SURFACES.index(surface)]
        return self.origin[j] + opening * self.slide[j] + (self.local[j] + n * self.half[j])


@functools.lru_cache(maxsize=1)
def _shipped_hand() -> HandModel:
    path = resources.files("nbt_envs") / "xml" / "hand.xml"
    return HandModel.from_model(mujoco.MjSpec.from_file(str(path)).compile())

def orientation_for(surface: str, direction, roll: float = 0.0) -> np.ndarray:
    """Hand orientation (w, x, y, z) whose ``surface`` faces along ``direction``.

    Paper Section III-C: the surface's outward normal is aligned with the
    touching direction by the minimum rotation from the hand's initial pose
    (identity), then rotated by ``roll`` (rad) about the direction.
    """
    if surface not in SURFACES:
        raise ValueError(f"surface must be one of {', '.join(SURFACES)}, got {surface!r}")
    d = np.array(direction, dtype=float)
    norm = float(np.linalg.norm(d)) if d.shape == (3,) else 0.0
    if not (np.all(np.isfinite(d)) and norm > 0):
        raise ValueError(f"direction must be a finite, non-zero 3-vector, got {direction!r}")
    if not np.isfinite(roll):
        raise ValueError(f"roll must be a finite angle (rad), got {roll!r}")
    d /= norm
    n = SURFACE_NORMALS[SURFACES.index(surface)]
    axis = np.cross(n, d)
    s, c = float(np.linalg.norm(axis)), float(np.dot(n, d))
    q = np.zeros(4)
    if s < 1e-12:
        if c > 0:
            q[0] = 1.0
        else:  # opposite: half a turn about the hand's y axis (perpendicular to every normal)
            mujoco.mju_axisAngle2Quat(q, np.array([0.0, 1.0, 0.0]), np.pi)
    else:
        mujoco.mju_axisAngle2Quat(q, axis / s, np.arctan2(s, c))
    r = np.zeros(4)
    mujoco.mju_axisAngle2Quat(r, d, float(roll))
    out = np.zeros(4)
    mujoco.mju_mulQuat(out, r, q)
    return out / np.linalg.norm(out)
