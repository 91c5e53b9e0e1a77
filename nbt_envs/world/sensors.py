"""The touch sensors (paper Eqs. 8-11) and what a touch gives the belief.

The simulator gives the true contact state of every sensing surface at every step of a
touch; :class:`SensorNoise` turns it into what the robot reads:

* Eq. 9, binary contact: at each step the hand's contact detector reads 1 with
  probability ``1 - beta`` when a surface truly touches (false negative rate
  ``beta``) and with probability ``alpha`` when none does (false positive
  rate ``alpha``). The guarded move stops at the first step that reads 1.
* Eq. 10, contact position: the measured point is the true one plus isotropic
  Gaussian noise of standard deviation ``sigma_p`` (m) per axis.
* Eq. 11, contact normal: the measured normal is the true unit normal plus
  isotropic Gaussian noise of standard deviation ``sigma_n`` per axis,
  renormalised to unit length.

:class:`Measurement` is what crosses from the simulator to the belief: where the guarded
move stopped and the measured contacts. The belief's model of these sensors is
:mod:`nbt_envs.model.sensing`'s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

MAX_SIGMA_P = 0.1
"""Largest contact position noise (m) a sensor model may have."""
MAX_SIGMA_N = 10.0
"""Largest contact normal noise (per axis of a unit vector) a sensor model may have."""


def _real(value) -> bool:
    return isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(
        value, (bool, np.bool_))


def check_rate(name: str, value) -> float:
    if not _real(value):
        raise ValueError(f"{name} must be a probability in [0, 1), got {value!r}")
    v = float(value)
    if not (0.0 <= v < 1.0):      # also rejects NaN
        raise ValueError(f"{name} must be in [0, 1), got {value!r}")
    return v


def _check_sigma(name: str, value, hi: float) -> float:
    v = float(value) if _real(value) else math.nan
    if not (0.0 <= v <= hi):      # also rejects NaN and inf
        raise ValueError(f"{name} must be finite and >= 0 (in [0, {hi}]), got {value!r}")
    return v


@dataclass(frozen=True)
class SensorNoise:
    """Noise of the touch sensors: ``alpha``, ``beta`` in [0, 1); ``sigma_p`` in
    [0, :data:`MAX_SIGMA_P`] m, ``sigma_n`` in [0, :data:`MAX_SIGMA_N`] (real numbers
    only). ``SensorNoise()`` is noise-free."""

    alpha: float = 0.0
    beta: float = 0.0
    sigma_p: float = 0.0
    sigma_n: float = 0.0

    def __post_init__(self):
        object.__setattr__(self, "alpha", check_rate("alpha", self.alpha))
        object.__setattr__(self, "beta", check_rate("beta", self.beta))
        object.__setattr__(self, "sigma_p", _check_sigma("sigma_p", self.sigma_p, MAX_SIGMA_P))
        object.__setattr__(self, "sigma_n", _check_sigma("sigma_n", self.sigma_n, MAX_SIGMA_N))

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


@dataclass(frozen=True, eq=False)
class Measurement:
    """What the belief sees of a touch (Eq. 8): ``stop_index`` and ``stopped`` of the
    guarded move, and per flagged surface the contact ``points`` (n, 3) and unit
    ``normals`` (n, 3) in the world frame (n = 0 when it did not stop)."""

    stop_index: int
    stopped: bool
    points: np.ndarray
    normals: np.ndarray
