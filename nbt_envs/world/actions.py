"""Touching actions as plain data, and their constructors (paper Section III-C).

A :class:`TouchAction` is a trajectory sampled at ``T`` steps of the travel parameter
tau in [0, 1]: the palm position and the finger opening at each step, and one hand
orientation (every touching action of the papers keeps its hand posture while it
moves; reorienting happens in free space, before the action). The simulator
(:mod:`nbt_envs.sim.touch`) executes one; the belief's geometry (:mod:`nbt_envs.model.geometry`)
predicts where it first touches; both import it from here.

:func:`poke`, :func:`pinch` and :func:`cage` build the three kinds; the hand's surface
points come from :class:`nbt_envs.world.hand.HandModel` (read from the MJCF).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import mujoco
import numpy as np

from nbt_envs.world.hand import OPENING_RANGE, SURFACES, HandModel, orientation_for

KINDS: tuple[str, ...] = ("poke", "pinch", "cage")
"""Kinds of touching action (paper Section III-C)."""

T_MIN = 2


def _as_array(name: str, value, shape: tuple) -> np.ndarray:
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(
            f"{name} must be a numeric array of shape {shape}, got {value!r}") from None
    if arr.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite (no NaN or inf), got {arr!r}")
    return arr


def _check_T(T) -> int:
    if isinstance(T, bool) or not isinstance(T, (int, np.integer)) or T < T_MIN:
        raise ValueError(f"T (number of steps) must be an integer >= {T_MIN}, got {T!r}")
    return int(T)


@dataclass(frozen=True, eq=False)
class TouchAction:
    """A touching action: palm positions (T, 3) in the world (m), finger openings
    (T,) (m), hand orientation ``quat`` (w, x, y, z), sampled at tau = linspace(0, 1, T).

    ``kind`` is ``poke``, ``pinch`` or ``cage``; ``surface`` the hand surface meant
    to make the contact (one of :data:`nbt_envs.world.hand.SURFACES`).
    """

    name: str
    kind: str
    surface: str
    positions: np.ndarray
    openings: np.ndarray
    quat: np.ndarray = field(default_factory=lambda: np.array([1.0, 0.0, 0.0, 0.0]))

    def __post_init__(self):
        if self.kind not in KINDS:
            raise ValueError(f"kind must be one of {', '.join(KINDS)}, got {self.kind!r}")
        if self.surface not in SURFACES:
            raise ValueError(f"surface must be one of {', '.join(SURFACES)}, got {self.surface!r}")
        pos = np.array(self.positions, dtype=float) if _is_numeric(self.positions) else None
        if pos is None or pos.ndim != 2 or pos.shape[1] != 3:
            raise ValueError(f"positions must be a (T, 3) array, got {np.shape(self.positions)}")
        T = _check_T(pos.shape[0])
        pos = _as_array("positions", pos, (T, 3))
        op = _as_array("openings", self.openings, (T,))
        lo, hi = OPENING_RANGE
        if np.any(op < lo) or np.any(op > hi):
            raise ValueError(
                f"openings must lie in [{lo}, {hi}] m, got min {op.min()} max {op.max()}")
        q = _as_array("quat", self.quat, (4,))
        norm = float(np.linalg.norm(q))
        if abs(norm - 1.0) > 1e-6:
            raise ValueError(f"quat must be a unit quaternion (w, x, y, z), got norm {norm}")
        for attr, arr in (("positions", pos), ("openings", op), ("quat", q)):
            arr.setflags(write=False)
            object.__setattr__(self, attr, arr)

    @property
    def T(self) -> int:
        """Number of steps."""
        return self.positions.shape[0]

    @property
    def tau(self) -> np.ndarray:
        """Travel parameter at each step."""
        return np.linspace(0.0, 1.0, self.T)

    @property
    def direction(self) -> np.ndarray:
        """Unit world direction of the palm's motion (zero for a motion-less pinch)."""
        d = self.positions[-1] - self.positions[0]
        n = float(np.linalg.norm(d))
        return d / n if n > 0 else np.zeros(3)

    @property
    def path_length(self) -> float:
        """Length (m) of the palm's path."""
        return float(np.linalg.norm(np.diff(self.positions, axis=0), axis=1).sum())

    def translated(self, offset) -> "TouchAction":
        """The same action moved by ``offset`` (world, m): a template re-aimed."""
        d = _as_array("offset", offset, (3,))
        if not np.any(d):
            return self
        # Everything but the positions is this (validated) action's: no re-validation.
        moved = object.__new__(TouchAction)
        for f in ("name", "kind", "surface", "openings", "quat"):
            object.__setattr__(moved, f, getattr(self, f))
        pos = self.positions + d
        pos.setflags(write=False)
        object.__setattr__(moved, "positions", pos)
        return moved

    @classmethod
    def line(cls, name: str, kind: str, surface: str, start, end, quat, opening, T: int = 40,
             opening_end=None) -> "TouchAction":
        """A straight-line action from ``start`` to ``end`` (world, m) in ``T`` steps,
        the opening going linearly from ``opening`` to ``opening_end`` (default: constant)."""
        T = _check_T(T)
        start = _as_array("start", start, (3,))
        end = _as_array("end", end, (3,))
        tau = np.linspace(0.0, 1.0, T)[:, None]
        o_end = opening if opening_end is None else opening_end
        openings = np.linspace(float(opening), float(o_end), T)
        return cls(name=name, kind=kind, surface=surface, positions=start + tau * (end - start),
                   openings=openings, quat=quat)


def _is_numeric(value) -> bool:
    try:
        np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        return False
    return True


T_STEPS = 40
"""Samples of tau per action."""
MARGIN = 0.02
"""Travel (m) before and after the prior's extent along the direction."""
POKE_SURFACES = ("palm", "tips")
"""Surfaces a poke can use: the palm face (fingers open) or the fingertips (closed)."""


def sweep_extent(direction: np.ndarray, half_width: np.ndarray) -> float:
    """Half-extent (m) of the prior box (per-axis half widths) along ``direction``."""
    return float(np.abs(direction) @ half_width)


def poke(name: str, surface: str, target, direction, half_width, roll: float = 0.0,
         T: int = T_STEPS, hand: HandModel | None = None) -> TouchAction:
    """A straight poke whose ``surface`` ("palm" or "tips") passes ``target`` moving along
    ``direction``, sweeping the prior's extent (``half_width`` per axis) plus a margin.
    ``hand`` (default: the shipped hand) places the surface's reference point."""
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
    ref = (hand or HandModel.shipped()).surface_point(surface, opening)
    palm_at_target = np.asarray(target, dtype=float) - R @ ref
    reach = sweep_extent(d, np.asarray(half_width, dtype=float)) + MARGIN
    return TouchAction.line(name, "poke", label, palm_at_target - reach * d,
                            palm_at_target + reach * d, q, opening, T)


def _palm_down(axis, tips_at) -> tuple[np.ndarray, np.ndarray]:
    """Palm facing down, fingers sliding along horizontal ``axis`` (world): the hand
    orientation and the palm position that puts the fingertips' midpoint (fingers
    closed) at ``tips_at``."""
    a = np.asarray(axis, dtype=float)
    a = a / np.linalg.norm(a)
    r = np.zeros(4)
    mujoco.mju_axisAngle2Quat(r, np.array([0.0, 0.0, 1.0]), float(np.arctan2(a[1], a[0])))
    q = np.zeros(4)
    mujoco.mju_mulQuat(q, r, orientation_for("palm", [0.0, 0.0, -1.0], 0.0))
    R = np.zeros(9)
    mujoco.mju_quat2Mat(R, q)
    tips = HandModel.shipped().surface_point("tips", OPENING_RANGE[0])
    return q, np.asarray(tips_at, dtype=float) - R.reshape(3, 3) @ tips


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
