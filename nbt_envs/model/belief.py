"""Histogram-filter belief over a position grid times a discrete model (paper Eqs. 1-2, 16-18).

The joint belief bel(x, m) lives on a regular grid of positions (the offsets of
the object from its nominal pose) times ``n_models`` discrete models (radius bins
or classes). It is stored as log-weights, so long sequences of unlikely readings
never underflow to an all-zero or NaN belief.
"""

from __future__ import annotations

import math

import numpy as np

from nbt_envs.model._kernels import bayes_update, entropy_nats, gain_terms, smooth_axis

_LN2 = math.log(2.0)


class Belief:
    """bel(x, m) on ``axes`` (three increasing 1-D coordinate arrays, m) x ``n_models``.

    ``log_prior`` (optional, shape ``(n_models, nx, ny, nz)``) defaults to uniform.
    """

    def __init__(self, axes, n_models: int = 1, log_prior=None):
        if len(axes) != 3:
            raise ValueError(f"axes must be three 1-D coordinate arrays, got {len(axes)}")
        self.axes = []
        for i, a in enumerate(axes):
            a = np.array(a, dtype=float)
            if a.ndim != 1 or a.size < 1 or not np.all(np.isfinite(a)) or np.any(np.diff(a) <= 0):
                raise ValueError(f"axes[{i}] must be a finite, strictly increasing 1-D array")
            a.setflags(write=False)
            self.axes.append(a)
        integer = isinstance(n_models, (int, np.integer)) and not isinstance(n_models, bool)
        if not integer or n_models < 1:
            raise ValueError(f"n_models must be an integer >= 1, got {n_models!r}")
        self.shape = (int(n_models), *(a.size for a in self.axes))
        if log_prior is None:
            self.log = np.zeros(self.shape)
        else:
            lp = np.array(log_prior, dtype=float)
            if lp.shape != self.shape:
                raise ValueError(f"log_prior must have shape {self.shape}, got {lp.shape}")
            if np.any(np.isnan(lp)) or np.any(lp == np.inf):
                raise ValueError("log_prior must not contain NaN or +inf")
            self.log = lp
        self._normalize()

    @property
    def log(self) -> np.ndarray:
        """log bel(x, m), normalised, shape :attr:`shape`. Assign a new array to change
        it (``b.log = ...`` or ``b.log += ...``); do not write into it in place."""
        return self._log

    @log.setter
    def log(self, value) -> None:
        self._log = value
        self._p = None          # the cached probabilities belong to the old array
        self._marg = None
        self._moments = None
        self._entropy = None

    @property
    def n_cells(self) -> int:
        """Number of joint cells (models x positions)."""
        return int(np.prod(self.shape))

    @staticmethod
    def _check_mass(log: np.ndarray) -> float:
        top = float(np.max(log))
        if not np.isfinite(top):
            raise ValueError("the belief has no mass left: the readings are impossible under "
                             "the measurement model (alpha or beta of 0 with contradicting data)")
        return top

    def _normalize(self) -> None:
        top = self._check_mass(self.log)
        log = self.log - top
        p = np.exp(log)
        total = p.sum()
        self.log = log - np.log(total)
        self._p = p / total
        self._p.setflags(write=False)

    def update(self, log_likelihood) -> None:
        """Eq. 2: multiply by a likelihood (given as logs, shape :attr:`shape`), renormalise."""
        ll = np.asarray(log_likelihood, dtype=float)
        if ll.shape != self.shape:
            raise ValueError(f"log_likelihood must have shape {self.shape}, got {ll.shape}")
        new = np.empty(self.n_cells)
        p = np.empty(self.n_cells)
        code = bayes_update(np.ascontiguousarray(self.log).ravel(),
                            np.ascontiguousarray(ll).ravel(), new, p)
        if code == 2:
            raise ValueError("log_likelihood must not contain NaN or +inf")
        if code == 1:
            # An impossible reading leaves bel unchanged.
            self._check_mass(np.full(1, -np.inf))
        self.log = new.reshape(self.shape)
        p.setflags(write=False)
        self._p = p.reshape(self.shape)

    def assign(self, log: np.ndarray, p: np.ndarray) -> None:
        """Take a normalised belief computed elsewhere (the inference model's fused
        update): ``log`` its log-weights and ``p = exp(log)``, either shape :attr:`shape`
        or flat. The arrays are kept, not copied: the caller hands them over."""
        log = np.asarray(log, dtype=float)
        p = np.asarray(p, dtype=float)
        if log.size != self.n_cells or p.size != self.n_cells:
            raise ValueError(f"log and p must have {self.n_cells} cells, got {log.size} and "
                             f"{p.size}")
        self.log = log.reshape(self.shape)
        p = p.reshape(self.shape)
        p.setflags(write=False)
        self._p = p

    def diffuse(self, steps) -> None:
        """Eq. 1's prediction for a small random displacement: per axis, a share
        ``steps[i]`` of each cell's mass moves to each neighbour (the flux of a Gaussian
        displacement through a cell's faces, :func:`diffusion_share`); the grid's edges
        reflect, so no mass is lost. ``steps`` (3,) in [0, 1/3]."""
        w = np.asarray(steps, dtype=float)
        if w.shape != (3,) or np.any(~(w >= 0)) or np.any(w > 1 / 3):
            raise ValueError(f"steps must be 3 shares in [0, 1/3], got {steps!r}")
        if not w.any():
            return
        p = np.array(self.probs)
        spare = np.empty_like(p)
        for i, share in enumerate(w):
            if share > 0 and p.shape[i + 1] > 1:
                # The edges reflect: the share an edge cell sends off the grid comes back.
                smooth_axis(p, i, float(share), spare)
                p, spare = spare, p
        p /= p.sum()
        with np.errstate(divide="ignore"):
            self.assign(np.log(p), p)

    def probabilities(self) -> np.ndarray:
        """bel(x, m) as probabilities, shape :attr:`shape`, summing to 1 (a copy)."""
        return self.probs.copy()

    @property
    def probs(self) -> np.ndarray:
        """bel(x, m) as probabilities without a copy: a read-only array, shape
        :attr:`shape`, cached until the belief changes."""
        if self._p is None:
            self._p = np.exp(self.log)
            self._p.setflags(write=False)
        return self._p

    def entropy_bits(self) -> float:
        """Entropy of the joint belief (bits)."""
        if self._entropy is None:
            log = np.ascontiguousarray(self.log).ravel()
            self._entropy = float(entropy_nats(self.probs.ravel(), log) / np.log(2.0))
        return self._entropy

    def gain_bits(self, before: np.ndarray) -> float:
        """The information a change brought (bits, >= 0): sum over the cells with mass of
        p (log p - before), the KL divergence of this belief from the one whose
        log-weights were ``before`` (same shape)."""
        terms = np.empty(self.n_cells)
        n = gain_terms(self.probs.ravel(), np.ascontiguousarray(self.log).ravel(),
                       np.ascontiguousarray(before, dtype=float).ravel(), terms)
        return max(float(terms[:n].sum() / _LN2), 0.0)

    def model_probabilities(self) -> np.ndarray:
        """Eqs. 16-18: p(m), the marginal over positions."""
        return self.probs.reshape(self.shape[0], -1).sum(axis=1)

    def position_marginal(self) -> np.ndarray:
        """bel(x), summed over models, shape (nx, ny, nz)."""
        return self._marginal().copy()

    def _marginal(self) -> np.ndarray:
        if self._marg is None:
            self._marg = self.probs.sum(axis=0)
            self._marg.setflags(write=False)
        return self._marg

    def mean(self) -> np.ndarray:
        """Posterior mean position (m)."""
        return self._moments_()[0].copy()

    def covariance(self) -> np.ndarray:
        """Posterior position covariance (m^2), 3 x 3."""
        return self._moments_()[1].copy()

    def _moments_(self):
        # The grid is separable: the mean and the central second moments need only the
        # pairwise marginals of bel(x), three sums over the cells, done once per belief.
        # Moments are taken about the mean (two passes over the small marginals), so the
        # variances never cancel and stay >= 0.
        if self._moments is None:
            w = self._marginal()
            pair = {(0, 1): w.sum(axis=2), (0, 2): w.sum(axis=1), (1, 2): w.sum(axis=0)}
            single = [pair[(0, 1)].sum(axis=1), pair[(0, 1)].sum(axis=0),
                      pair[(0, 2)].sum(axis=0)]
            m = np.array([single[i] @ self.axes[i] for i in range(3)])
            d = [self.axes[i] - m[i] for i in range(3)]
            cov = np.empty((3, 3))
            for i in range(3):
                cov[i, i] = single[i] @ (d[i] * d[i])
            for (i, j), wij in pair.items():
                cov[i, j] = cov[j, i] = d[i] @ wij @ d[j]
            self._moments = (m, cov)
        return self._moments

    def map(self) -> tuple[int, np.ndarray]:
        """The most probable joint cell: (model index, position)."""
        idx = np.unravel_index(int(np.argmax(self.log)), self.shape)
        return int(idx[0]), np.array([self.axes[i][idx[i + 1]] for i in range(3)])


def bayes_reference(log: np.ndarray, log_likelihood: np.ndarray) -> np.ndarray:
    """Eq. 2 in numpy: log(bel * likelihood) normalised, from log-weights (any shape).
    The reference of the compiled updates (:meth:`Belief.update`, the inference model's
    fused one)."""
    new = np.asarray(log, dtype=float) + np.asarray(log_likelihood, dtype=float)
    top = np.max(new)
    if not np.isfinite(top):
        raise ValueError("the belief has no mass left")
    return new - top - np.log(np.exp(new - top).sum())


def entropy_reference(p: np.ndarray) -> float:
    """-sum p log p (nats) over the cells with p > 0, directly."""
    p = np.asarray(p, dtype=float).ravel()
    live = p > 0
    return float(-(p[live] * np.log(p[live])).sum())


def diffusion_share(sigma: float, spacing: float) -> float:
    """The share of a cell's mass that a Gaussian displacement of standard deviation
    ``sigma`` carries into one neighbour, the cell's mass uniform within it:
    sigma / (spacing sqrt(2 pi)) (exact to first order for sigma << spacing)."""
    return float(sigma) / (float(spacing) * np.sqrt(2.0 * np.pi))
