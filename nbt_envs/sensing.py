"""Measurement models of the touch sensors (paper Eqs. 8-11) and their noise.

The simulator gives the true contact state of every sensing surface at every
step of an action; :class:`SensorNoise` turns it into what the robot reads:

* Eq. 9, binary contact: at each step the hand's contact detector reads 1 with
  probability ``1 - beta`` when a surface truly touches (false negative rate
  ``beta``) and with probability ``alpha`` when none does (false positive
  rate ``alpha``). The guarded move stops at the first step that reads 1.
* Eq. 10, contact position: the measured point is the true one plus isotropic
  Gaussian noise of standard deviation ``sigma_p`` (m) per axis.
* Eq. 11, contact normal: the measured normal is the true unit normal plus
  isotropic Gaussian noise of standard deviation ``sigma_n`` per axis,
  renormalised to unit length.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from nbt_envs._kernels import window_log_likelihood


def _check_rate(name: str, value) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a probability in [0, 1), got {value!r}") from None
    if not (0.0 <= v < 1.0):
        raise ValueError(f"{name} must be in [0, 1), got {value!r}")
    return v


def _check_sigma(name: str, value) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a finite number >= 0, got {value!r}") from None
    if not (math.isfinite(v) and v >= 0.0):
        raise ValueError(f"{name} must be finite and >= 0, got {value!r}")
    return v


@dataclass(frozen=True)
class SensorNoise:
    """Noise of the touch sensors: ``alpha``, ``beta`` in [0, 1); ``sigma_p`` (m),
    ``sigma_n`` (unitless) >= 0. ``SensorNoise()`` is noise-free."""

    alpha: float = 0.0
    beta: float = 0.0
    sigma_p: float = 0.0
    sigma_n: float = 0.0

    def __post_init__(self):
        object.__setattr__(self, "alpha", _check_rate("alpha", self.alpha))
        object.__setattr__(self, "beta", _check_rate("beta", self.beta))
        object.__setattr__(self, "sigma_p", _check_sigma("sigma_p", self.sigma_p))
        object.__setattr__(self, "sigma_n", _check_sigma("sigma_n", self.sigma_n))

    @property
    def is_noise_free(self) -> bool:
        return not self.has_detector_noise and self.sigma_p == 0.0 and self.sigma_n == 0.0

    @property
    def has_detector_noise(self) -> bool:
        return self.alpha > 0.0 or self.beta > 0.0

    def detect(self, contact: bool, u: float) -> bool:
        """Eq. 9: the detector's reading at one step, given the true contact and a
        uniform draw ``u`` in [0, 1) for that step."""
        return u >= self.beta if contact else u < self.alpha

    def position(self, point: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Eq. 10: a measured contact position (m) from the true one."""
        if self.sigma_p == 0.0:
            return np.array(point, dtype=float)
        return point + rng.normal(0.0, self.sigma_p, size=3)

    def normal(self, normal: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Eq. 11: a measured unit contact normal from the true one."""
        if self.sigma_n == 0.0:
            return np.array(normal, dtype=float)
        n = normal + rng.normal(0.0, self.sigma_n, size=3)
        length = float(np.linalg.norm(n))
        # A draw that cancels the normal exactly has probability zero; keep the
        # true direction rather than divide by zero.
        return n / length if length > 0.0 else np.array(normal, dtype=float)

    def likelihood_contact(self, reading: bool, contact: bool) -> float:
        """Eq. 9 as a probability p(reading | contact)."""
        if contact:
            return 1.0 - self.beta if reading else self.beta
        return self.alpha if reading else 1.0 - self.alpha


def _log(p: float) -> float:
    return math.log(p) if p > 0.0 else -math.inf


def contact_log_likelihood(first_contact: np.ndarray, stop_index: int, stopped: bool, T: int,
                           alpha: float, beta: float) -> np.ndarray:
    """Log-likelihood of a guarded move's detector readings, per hypothesis (Eqs. 2, 9).

    ``first_contact[c]`` is the first step at which hypothesis ``c`` puts the hand in
    contact (``T`` or more: never). The detector read 0 at every step before
    ``stop_index`` and 1 at ``stop_index`` (``stopped``), or 0 at all ``T`` steps
    (not ``stopped``). Contact persists from the first contact on (the hand is
    blocked there). Vectorised over any array shape; -inf where impossible.
    """
    k = np.asarray(first_contact)
    if isinstance(T, bool) or not isinstance(T, (int, np.integer)) or T < 2:
        raise ValueError(f"T (number of steps) must be an integer >= 2, got {T!r}")
    if isinstance(stop_index, bool) or not isinstance(stop_index, (int, np.integer)) \
            or not 0 <= stop_index < T:
        raise ValueError(f"stop_index must be an integer in [0, {T - 1}], got {stop_index!r}")
    alpha, beta = _check_rate("alpha", alpha), _check_rate("beta", beta)
    silent = int(stop_index) if stopped else T       # steps that read 0: 0 .. silent - 1
    free = np.minimum(silent, k)                      # ... of which before first contact
    missed = silent - free                            # ... and in contact (false negatives)
    with np.errstate(invalid="ignore"):
        out = free * _log(1.0 - alpha) + np.where(missed > 0, missed * _log(beta), 0.0)
    if stopped:
        out = out + np.where(stop_index < k, _log(alpha), _log(1.0 - beta))
    return out


def cell_contact_log_likelihood(travel: np.ndarray, spread: float, stop_index: int,
                                stopped: bool, T: int, alpha: float, beta: float,
                                tactile=None) -> np.ndarray:
    """Eq. 9 integrated over a grid cell: log sum_k P(k | cell) p(readings | k).

    ``travel[c]`` is the continuous first-contact position (in steps) at cell ``c``'s
    centre; within the cell it is taken uniform over ``travel +/- spread`` steps (a
    point at ``v`` has first-contact step 0 if ``v <= 0``, ``T`` (never) if
    ``v > T - 1``, else ``ceil(v)``). ``spread = 0`` gives :func:`contact_log_likelihood`
    at the centre.

    ``tactile`` (optional) is ``(real, phantom)``: the log density of the tactile
    reading per cell if its contact is real (first contact at or before the stop),
    and the log density if the stop was a false positive (scalar); they multiply the
    terms of the steps ``k <= stop_index`` and ``k > stop_index`` respectively.

    The readings' likelihood depends on the cell only through k, so it is a table
    over k = 0..T looked up per cell: a few passes over the cells.
    """
    u = np.asarray(travel, dtype=float)
    if not (np.isfinite(spread) and spread >= 0):
        raise ValueError(f"spread must be a finite number >= 0, got {spread!r}")
    table = contact_log_likelihood(np.arange(T + 1), stop_index, stopped, T, alpha, beta)
    scale = float(np.max(table))
    if not np.isfinite(scale):
        return np.full(u.shape, -np.inf)
    e = np.exp(table - scale)                      # p(readings | k) / exp(scale)
    if tactile is None:
        e_in, e_out = e, e
    else:
        real, phantom = tactile
        ks = np.arange(T + 1)
        e_in, e_out = np.where(ks <= stop_index, e, 0.0), np.where(ks > stop_index, e, 0.0)

    if spread == 0:
        with np.errstate(invalid="ignore"):
            k = np.where(u <= 0, 0, np.where(u > T - 1, T, np.ceil(np.minimum(u, T) - 1e-9)))
        k = k.astype(np.int64)
        a, b = e_in[k], (e_out[k] if tactile is not None else 0.0)
        with np.errstate(divide="ignore"):
            if tactile is None:
                return scale + np.log(a)
            return scale + np.log(a * np.exp(real) + b * np.exp(phantom))
    # The window mean of the step function f(v) = e[k(v)] is a difference of its
    # antiderivative, piecewise linear with knots at the integer steps: one compiled
    # pass over the cells.
    flat = np.ascontiguousarray(u, dtype=float).ravel()
    out = np.empty(flat.shape)
    if tactile is None:
        window_log_likelihood(flat, float(spread), e_in, e_out, scale, flat, 0.0, False, out)
    else:
        r = np.ascontiguousarray(np.broadcast_to(real, u.shape), dtype=float).ravel()
        window_log_likelihood(flat, float(spread), e_in, e_out, scale, r, float(phantom),
                              True, out)
    return out.reshape(u.shape)


TRAVEL_QUANTUM = 16
"""First-contact travel is stored in 1/16 of a step (0.1-0.4 mm of hand motion)."""
MAX_SPREAD = 8.0
"""Largest within-cell spread (steps) the quantized tables represent exactly."""


def travel_range(T: int) -> tuple[int, int]:
    """Quantized travel range: below it a cell's window lies in step 0, above it in T."""
    lo = -int((MAX_SPREAD + 1) * TRAVEL_QUANTUM)
    hi = int((T + MAX_SPREAD) * TRAVEL_QUANTUM)
    return lo, hi


def quantize_travel(travel, T: int) -> np.ndarray:
    """Continuous first-contact travel (steps; -inf/inf allowed) as int16 quanta, clipped
    to :func:`travel_range` (exact for every window of spread <= MAX_SPREAD)."""
    lo, hi = travel_range(T)
    u = np.asarray(travel, dtype=float)
    with np.errstate(invalid="ignore"):
        q = np.rint(np.clip(u, lo / TRAVEL_QUANTUM, hi / TRAVEL_QUANTUM) * TRAVEL_QUANTUM)
    return q.astype(np.int16)


def step_weights(spread: float, T: int) -> np.ndarray:
    """W[i, k] = P(first-contact step k | cell whose quantized travel is lo + i): the
    overlap of the window [u - spread, u + spread] with step k's bin ((-inf, 0] for 0,
    (k - 1, k] for 1..T-1, (T - 1, inf) for T), over the window's width. Rows sum to 1."""
    if not (np.isfinite(spread) and 0 <= spread <= MAX_SPREAD):
        raise ValueError(f"spread must be in [0, {MAX_SPREAD}] steps, got {spread!r}")
    lo, hi = travel_range(T)
    u = np.arange(lo, hi + 1) / TRAVEL_QUANTUM
    k = np.arange(T + 1)
    b_lo = np.where(k == 0, -np.inf, k - 1.0)
    b_hi = np.where(k == 0, 0.0, np.where(k == T, np.inf, k.astype(float)))
    if spread == 0:
        with np.errstate(invalid="ignore"):
            kk = np.where(u <= 0, 0, np.where(u > T - 1, T, np.ceil(u - 1e-9))).astype(int)
        W = np.zeros((len(u), T + 1))
        W[np.arange(len(u)), kk] = 1.0
        return W
    w_lo, w_hi = u[:, None] - spread, u[:, None] + spread
    W = np.clip(np.minimum(w_hi, b_hi) - np.maximum(w_lo, b_lo), 0.0, None) / (2 * spread)
    return W
