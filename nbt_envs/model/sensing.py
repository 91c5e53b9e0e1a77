"""The belief's model of the touch sensors (paper Eqs. 8-11).

The sensors themselves, and what a touch gives the belief, are the world's
(:mod:`nbt_envs.world.sensors`: :class:`SensorNoise`, :class:`Measurement`). Here:
:class:`MeasurementModel` (the rates and spreads the belief assumes), the likelihoods of
Eq. 9 (per first-contact step, and integrated over a grid cell) and of Eqs. 10-11, the one
rule that maps a continuous first-contact position to a step (:func:`step_index`), and the
quantized travel tables the compiled update reads. Everything here is numpy: the compiled
kernels of :mod:`nbt_envs.model._kernels` are tested against these functions.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from nbt_envs.world.sensors import SensorNoise, check_rate


def _log(p: float) -> float:
    return math.log(p) if p > 0.0 else -math.inf


def step_index(u, T: int) -> np.ndarray:
    """The step at which a hand whose first contact lies at continuous position ``u``
    (in steps; -inf/inf allowed) is first in contact: 0 if ``u <= 0`` (it starts in
    contact), ``T`` (never) if ``u > T - 1``, else ``ceil(u)`` (step k is reached at k).
    int64, the shape of ``u``."""
    u = np.asarray(u, dtype=float)
    with np.errstate(invalid="ignore"):
        k = np.where(u <= 0, 0, np.where(u > T - 1, T, np.ceil(np.minimum(u, T) - 1e-9)))
    return k.astype(np.int64)


def silent_log_likelihood(n_silent, first_contact, alpha: float, beta: float) -> np.ndarray:
    """Eq. 9 for a silent prefix: log P(the detector reads 0 at the first ``n_silent``
    steps | first contact at step ``first_contact``). A step before the contact reads 0
    with probability 1 - alpha, a step in contact with probability beta (a miss).
    Broadcasts over both arguments."""
    n = np.asarray(n_silent)
    free = np.minimum(n, np.asarray(first_contact))   # silent steps before first contact
    missed = n - free                                 # ... and in contact (false negatives)
    with np.errstate(invalid="ignore"):
        return free * _log(1.0 - alpha) + np.where(missed > 0, missed * _log(beta), 0.0)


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
    alpha, beta = check_rate("alpha", alpha), check_rate("beta", beta)
    silent = int(stop_index) if stopped else T       # steps that read 0: 0 .. silent - 1
    out = silent_log_likelihood(silent, k, alpha, beta)
    if stopped:
        out = out + np.where(stop_index < k, _log(alpha), _log(1.0 - beta))
    return out


def outcome_matrix(T: int, alpha: float, beta: float) -> np.ndarray:
    """M[k, o] = P(outcome o | first contact at step k), k, o in 0..T (o = T: no stop)."""
    return _outcomes(lambda k, o, stopped: contact_log_likelihood(k, o, stopped, T, alpha, beta),
                     T)


def null_matrix(T: int, alpha: float, beta: float) -> np.ndarray:
    """N[k, j] = P(the detector stays silent at steps 0..j | first contact at k)."""
    return _silences(lambda n, k: silent_log_likelihood(n, k, alpha, beta), T)


def _outcomes(stop_ll, T: int) -> np.ndarray:
    k = np.arange(T + 1)
    M = np.empty((T + 1, T + 1))
    for o in range(T):
        M[:, o] = np.exp(stop_ll(k, o, True))
    M[:, T] = np.exp(stop_ll(k, T - 1, False))
    return M


def _silences(silent_ll, T: int) -> np.ndarray:
    k = np.arange(T + 1)[:, None]
    n = np.arange(1, T + 1)[None, :]                      # steps read: j + 1
    return np.exp(silent_ll(n, k))


def _window_mean(e: np.ndarray, u: np.ndarray, spread: float) -> np.ndarray:
    """Mean of the step function f(v) = e[step_index(v)] over [u - spread, u + spread]
    per entry of ``u``: a difference of f's antiderivative, piecewise linear with knots
    at the integer steps (``u = +/-inf``: e[T] / e[0])."""
    T = len(e) - 1
    knots = np.concatenate([[0.0], np.cumsum(e[1:T])])     # integral of f over (0, j]
    slope = e[1:T]

    def antiderivative(v):
        c = np.clip(v, 0.0, T - 1.0)
        j = np.minimum(c.astype(np.int64), T - 2)
        return (knots[j] + (c - j) * slope[j] + np.minimum(v, 0.0) * e[0]
                + np.maximum(v - (T - 1.0), 0.0) * e[T])

    finite = np.isfinite(u)
    uf = np.where(finite, u, 0.0)
    mean = (antiderivative(uf + spread) - antiderivative(uf - spread)) / (2.0 * spread)
    mean = np.maximum(mean, 0.0)
    return np.where(finite, mean, np.where(u > 0, e[T], e[0]))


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
    over k = 0..T averaged over each cell's window (numpy; the env's update reads the
    same numbers from quantized tables, :func:`step_weights`).
    """
    table = contact_log_likelihood(np.arange(T + 1), stop_index, stopped, T, alpha, beta)
    return _cell_log_likelihood(table, travel, spread, stop_index, T, tactile)


def _cell_log_likelihood(table: np.ndarray, travel, spread: float, stop_index: int, T: int,
                         tactile) -> np.ndarray:
    # cell_contact_log_likelihood from the readings' log-likelihood per step k = 0..T.
    u = np.asarray(travel, dtype=float)
    if not (np.isfinite(spread) and spread >= 0):
        raise ValueError(f"spread must be a finite number >= 0, got {spread!r}")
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
        k = step_index(u, T)
        a, b = e_in[k], (e_out[k] if tactile is not None else 0.0)
    else:
        a = _window_mean(e_in, u, float(spread))
        b = _window_mean(e_out, u, float(spread)) if tactile is not None else 0.0
    with np.errstate(divide="ignore"):
        if tactile is None:
            return scale + np.log(a)
        return scale + np.log(a * np.exp(real) + b * np.exp(phantom))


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
        W = np.zeros((len(u), T + 1))
        W[np.arange(len(u)), step_index(u, T)] = 1.0
        return W
    w_lo, w_hi = u[:, None] - spread, u[:, None] + spread
    W = np.clip(np.minimum(w_hi, b_hi) - np.maximum(w_lo, b_lo), 0.0, None) / (2 * spread)
    return W


RATE_FLOOR = 1e-3
"""The belief never models a perfect detector: its alpha and beta are at least this."""
NORMAL_SLACK = 0.05
"""Spread added (in quadrature) to sigma_n: the model's normals are those of its faces."""
CONTACT_SLACK = 5e-4
"""Model slack (m) added to the half-cell spread of a cell's first contact."""
SURFACE_REACH_SIGMAS = 2.0
"""The surfaces (faces, edges) within this many sigma_p of the nearest one count as near
the contact: a measured normal is scored against the best-aligned of them."""
FLOOR_SIGMAS = 3.0
"""The tactile density is floored at that of a reading this many sigma off in both
position and normal: a reading the model cannot explain never zeroes a cell."""


@dataclass(frozen=True)
class MeasurementModel:
    """The measurement model the belief assumes (Eqs. 9-11), for a grid of cells.

    ``alpha``, ``beta``: the detector rates, at least :data:`RATE_FLOOR`; ``sigma_p`` (m),
    ``sigma_n``: the tactile spreads, widened by the cell's own extent (a cell stands for
    every state within it, uniform per axis: variance spacing^2 / 12) and the model's
    normal slack; ``contact_spread`` (m): the half-width of the window over which a cell's
    first contact varies along the motion (half a cell plus :data:`CONTACT_SLACK`);
    ``normal_window`` (m): how far a contact may lie from the cell centre's across a
    surface (half the cell's diagonal in a plane), over which a curved side's normals
    count as the model's; ``surface_reach`` (m): :data:`SURFACE_REACH_SIGMAS` sigma_p.
    """

    alpha: float
    beta: float
    sigma_p: float
    sigma_n: float
    contact_spread: float
    normal_window: float = 0.0
    surface_reach: float = 0.0

    @classmethod
    def for_grid(cls, noise: SensorNoise, grid_spacing: float) -> "MeasurementModel":
        """The belief's model of sensors with ``noise`` on a grid of ``grid_spacing`` (m)."""
        sigma_p = math.sqrt(noise.sigma_p ** 2 + grid_spacing ** 2 / 12)
        return cls(alpha=max(noise.alpha, RATE_FLOOR), beta=max(noise.beta, RATE_FLOOR),
                   sigma_p=sigma_p, sigma_n=math.sqrt(noise.sigma_n ** 2 + NORMAL_SLACK ** 2),
                   contact_spread=0.5 * grid_spacing + CONTACT_SLACK,
                   normal_window=0.5 * math.sqrt(2.0) * grid_spacing,
                   surface_reach=SURFACE_REACH_SIGMAS * sigma_p)

    @property
    def log_norm(self) -> float:
        """Log normaliser of the Eqs. 10-11 density (one position and one normal axis)."""
        sp, sn = self.sigma_p, self.sigma_n
        return -math.log(math.sqrt(2 * math.pi) * sp) - math.log(math.sqrt(2 * math.pi) * sn)

    @property
    def tactile_floor(self) -> float:
        """Log density of a reading :data:`FLOOR_SIGMAS` off in position and in normal:
        the floor of a real contact's density, and the density of a false positive."""
        return self.log_norm - 0.5 * FLOOR_SIGMAS ** 2 - 0.5 * FLOOR_SIGMAS ** 2

    @property
    def cutoff(self) -> float:
        """Distance (m) beyond which a surface is at the floor whatever the normal."""
        return math.sqrt(2 * FLOOR_SIGMAS ** 2) * self.sigma_p

    # --- Eq. 9: the detector ----------------------------------------------------------------
    def stop_log_likelihood(self, first_contact, stop_index: int, stopped: bool,
                            T: int) -> np.ndarray:
        """Eq. 9: the log-likelihood of the guarded move's stop (:func:`contact_log_likelihood`
        with this model's rates), per first-contact step ``first_contact``."""
        return contact_log_likelihood(first_contact, stop_index, stopped, T, self.alpha,
                                      self.beta)

    def silent_log_likelihood(self, n_silent, first_contact) -> np.ndarray:
        """Eq. 9 for a silent prefix (:func:`silent_log_likelihood` with this model's rates)."""
        return silent_log_likelihood(n_silent, first_contact, self.alpha, self.beta)

    def cell_log_likelihood(self, travel: np.ndarray, spread: float, stop_index: int,
                            stopped: bool, T: int, tactile=None) -> np.ndarray:
        """Eq. 9 integrated over each cell, with the tactile term where given
        (:func:`cell_contact_log_likelihood`, from :meth:`stop_log_likelihood`)."""
        table = self.stop_log_likelihood(np.arange(T + 1), stop_index, stopped, T)
        return _cell_log_likelihood(table, travel, spread, stop_index, T, tactile)

    def outcome_matrix(self, T: int) -> np.ndarray:
        """:func:`outcome_matrix` from :meth:`stop_log_likelihood`."""
        return _outcomes(lambda k, o, stopped: self.stop_log_likelihood(k, o, stopped, T), T)

    def null_matrix(self, T: int) -> np.ndarray:
        """:func:`null_matrix` from :meth:`silent_log_likelihood`."""
        return _silences(self.silent_log_likelihood, T)

    def miss_band(self, T: int) -> int:
        """How many steps past the first contact a stop can still come with weight (beta to
        that power is below 1e-18 beyond; at most ``T``): the band of the outcome matrix
        below its diagonal that matters."""
        b = max(self.beta, 1e-300)
        return T if b >= 1 else min(T, math.ceil(math.log(1e-18) / math.log(b)))

    # --- Eqs. 10-11: the tactile reading ----------------------------------------------------
    def tactile_log_density(self, distance, normal_term) -> np.ndarray:
        """Eqs. 10-11 (:func:`tactile_log_density` with this model)."""
        return tactile_log_density(distance, normal_term, self)

    def phantom_log_density(self, n_points: int) -> float:
        """The log density of a false positive's ``n_points`` tactile readings: the floor of
        each (a phantom contact is explained by no surface)."""
        return self.tactile_floor * n_points

    def draw_contact(self, point: np.ndarray, normal: np.ndarray,
                     rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        """A tactile reading drawn as this model says it is read (Eqs. 10-11, with its
        spreads) at a true contact ``point`` with unit ``normal``: the position, then the
        normal, renormalised."""
        zp = point + rng.normal(0.0, self.sigma_p, size=3)
        zn = normal + rng.normal(0.0, self.sigma_n, size=3)
        zn /= np.linalg.norm(zn)
        return zp, zn

    @functools.cached_property
    def kernel_params(self) -> np.ndarray:
        """The tactile model as the compiled update reads it
        (:func:`nbt_envs.model._kernels.tactile_factor_all`): ``[cutoff, sigma_p, sigma_n,
        log_norm, tactile_floor, surface_reach, normal_window]``, float64, read-only."""
        out = np.array([self.cutoff, self.sigma_p, self.sigma_n, self.log_norm,
                        self.tactile_floor, self.surface_reach, self.normal_window])
        out.setflags(write=False)
        return out


def tactile_log_density(distance, normal_term, model: MeasurementModel):
    """Eqs. 10-11: the log density of a measured contact for a surface at ``distance`` (m)
    from the measured point whose best-aligned normal differs from the measured one by
    ``normal_term`` (the squared norm of the difference), floored at
    :attr:`MeasurementModel.tactile_floor`; at the floor beyond the cutoff. The compiled
    update (``_kernels._density``) is tested against it."""
    d = np.asarray(distance, dtype=float)
    t = np.asarray(normal_term, dtype=float)
    sp, sn = model.sigma_p, model.sigma_n
    with np.errstate(invalid="ignore", over="ignore"):
        ll = model.log_norm - 0.5 * (d / sp) ** 2 - 0.5 * t / (sn * sn)
    return np.where(np.abs(d) > model.cutoff, model.tactile_floor,
                    np.maximum(np.nan_to_num(ll, nan=-np.inf), model.tactile_floor))
