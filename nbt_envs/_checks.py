"""Argument checks shared by the public constructors: errors name the argument, the value
and what is allowed."""

from __future__ import annotations

import math

import numpy as np


def check_number(name: str, value, lo: float, hi: float, lo_open: bool = False,
                 hi_open: bool = False) -> float:
    """``value`` as a float if it is a finite real number in the interval, else a
    ``ValueError`` that names ``name``, the value and the interval."""
    numeric = (int, float, np.integer, np.floating)
    ok_type = isinstance(value, numeric) and not isinstance(value, bool)
    if not ok_type or not math.isfinite(float(value)):
        raise ValueError(f"{name} must be a finite number, got {value!r}")
    v = float(value)
    below = v <= lo if lo_open else v < lo
    above = v >= hi if hi_open else v > hi
    if below or above:
        lb = "(" if lo_open else "["
        rb = ")" if hi_open else "]"
        raise ValueError(f"{name} must be in {lb}{lo}, {hi}{rb}, got {value!r}")
    return v


def check_int(name: str, value, lo: int, hi: int) -> int:
    """``value`` as an int if it is an integer (not a bool) in [lo, hi], else a
    ``ValueError`` naming it."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) \
            or not lo <= value <= hi:
        raise ValueError(f"{name} must be an integer in [{lo}, {hi}], got {value!r}")
    return int(value)


def check_bool(name: str, value) -> bool:
    """``value`` if it is a bool, else a ``ValueError`` naming it."""
    if not isinstance(value, (bool, np.bool_)):
        raise ValueError(f"{name} must be True or False, got {value!r}")
    return bool(value)


def check_choice(name: str, value, choices) -> str:
    """``value`` if it is one of ``choices``, else a ``ValueError`` listing them."""
    if value not in choices:
        raise ValueError(f"{name} must be one of {', '.join(map(str, choices))}, got {value!r}")
    return value


def check_action(action, n: int) -> int:
    """A candidate index in [0, n) as an int: an integer or a 0-d integer array, never a
    bool; else a ``ValueError`` naming the action."""
    if isinstance(action, (bool, np.bool_)) or (not isinstance(action, (int, np.integer))
                                                and not (isinstance(action, np.ndarray)
                                                         and action.shape == ()
                                                         and np.issubdtype(action.dtype,
                                                                           np.integer))):
        raise ValueError(f"action must be an integer candidate index, got {action!r}")
    a = int(action)
    if not 0 <= a < n:
        raise ValueError(f"action must be in [0, {n - 1}], got {a}")
    return a


def check_diffusion(value, spacing: float) -> tuple[float, float, float]:
    """Eq. 1's per-touch displacement (m, standard deviation): one number or one per axis,
    each in [0, spacing / 2] (a small diffusion on the grid), as a 3-tuple."""
    vals = value if isinstance(value, (tuple, list, np.ndarray)) else (value,) * 3
    if len(vals) != 3:
        raise ValueError(f"diffusion must be a number or 3 numbers (m), got {value!r}")
    return tuple(check_number("diffusion", v, 0.0, spacing / 2) for v in vals)
