"""Expected information gain of candidate touches (paper Eqs. 4-6, 13-15, 19).

For a candidate action, the outcome of the binary contact detector along the guarded
move is where it stops: step ``o`` in 0..T-1 (the detector fired there), or ``T`` (it
ran to the end). The expected information gain of the action is the expected KL
divergence of the posterior from the prior over those outcomes, i.e. the mutual
information between the joint state (cell x, model m) and the outcome:

    IG(a) = H(O) - sum_c bel(c) H(O | c),    p(o) = sum_c bel(c) P(o | c).

Under the measurement model of :mod:`nbt_envs.model.sensing` the outcome's distribution
given a cell depends on the cell only through its quantized first-contact travel q
(the contact step is spread over the cell, :func:`nbt_envs.model.sensing.step_weights`):

    P(o | q) = sum_k W[q, k] M[k, o],    M[k, o] = p(outcome o | first contact at k) (Eq. 9)

so the exact IG needs, per action, one belief-weighted histogram of q over the cells
(one pass) and a small table shared by every belief: O(cells) per candidate.

**The whole reading** (``InformationGain(model, tactile=True)``): the outcome is the stop
together with the class ``f`` of the tactile reading there (Eqs. 8, 10-11), which the
belief's geometry predicts for every cell (:func:`nbt_envs.model.geometry.first_contact_reading`:
the normal's direction bin, and on a curved surface where on the hand's face it lies). A
real contact (first contact k <= o) reads the cell's own class, a false positive (k > o)
any of the template's F classes alike:

    P(o, f | q, f_c) = A[q, o] [f = f_c] + B[q, o] / F,   A = W M_in,  B = W M_out

so the IG needs the belief's joint histogram over (q, f) instead: the same one pass. The
classes are as sharp as the geometry, which can be sharper than the belief's tactile
update resolves (a feature thinner than about 2 sigma_p): on the screwdriver the
whole-reading IG promises radius information from the blade tip's edges that the update
never realizes (``nbt-bench diagnose calibration``: 0.73 of the promised bits arrive, 0.35
of the radius's), which is why NBT's default rescores its shortlist by what the update
delivers (:class:`nbt_envs.model.sampled.SampledInformationGain`); on the door, the mug and
the yaw the whole reading's IG delivers within 7%.

Everything is computed on the belief's own model (:class:`nbt_envs.model.inference.
InferenceModel`), never on the simulation. :func:`reference_information_gain` is the
slow, obviously-correct path (plain loops over cells and outcomes, not compiled) that
the tests hold the compiled :func:`nbt_envs.model._kernels.scores_contact` and
:func:`~nbt_envs.model._kernels.scores_reading` to.
"""

from __future__ import annotations

import functools
import math

import numpy as np

from nbt_envs.model._kernels import scores_contact, scores_reading
from nbt_envs.model.belief import Belief
from nbt_envs.model.inference import InferenceModel

# null_matrix and outcome_matrix are re-exported: their home was here.
from nbt_envs.model.sensing import MeasurementModel, travel_range
from nbt_envs.model.sensing import null_matrix as null_matrix
from nbt_envs.model.sensing import outcome_matrix as outcome_matrix

_LN2 = math.log(2.0)


def _entropy_rows(P: np.ndarray) -> np.ndarray:
    with np.errstate(divide="ignore", invalid="ignore"):
        return -np.where(P > 0, P * np.log(P), 0.0).sum(axis=-1)


def split_outcomes(M: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(M_in, M_out) of an :func:`outcome_matrix` over the stops o < T: the part where the
    contact is real (first contact k <= o: the reading is the contact's) and where the
    stop is a false positive (k > o: the reading is noise)."""
    T = M.shape[0] - 1
    k = np.arange(T + 1)[:, None]
    o = np.arange(T)[None, :]
    return np.where(k <= o, M[:, :T], 0.0), np.where(k > o, M[:, :T], 0.0)


@functools.lru_cache(maxsize=16)
def _outcome_matrices(measurement: MeasurementModel, T: int) -> tuple:
    """The outcome and null matrices of one measurement model
    (:meth:`~nbt_envs.model.sensing.MeasurementModel.outcome_matrix`, ``null_matrix``) and
    :func:`split_outcomes`, read-only, computed once per process (an
    :class:`InformationGain` is made per scored touch by continuous NBT)."""
    M = measurement.outcome_matrix(T)
    out = (M, measurement.null_matrix(T), *split_outcomes(M))
    for x in out:
        x.setflags(write=False)
    return out


def reading_entropy_rows(P_in: np.ndarray, P_out: np.ndarray, P_end: np.ndarray,
                         F: int) -> np.ndarray:
    """Entropy (nats) of the whole outcome (stop, reading class) given each quantized travel:
    at a stop o < T the cell's own class has P_in + P_out / F, each of the other F - 1
    classes P_out / F (a false positive's reading is any class); the end P_end."""
    x = P_in + P_out / F
    y = P_out / F
    with np.errstate(divide="ignore", invalid="ignore"):
        h = -np.where(x > 0, x * np.log(x), 0.0).sum(axis=1)
        h -= (F - 1) * np.where(y > 0, y * np.log(y), 0.0).sum(axis=1)
        h -= np.where(P_end > 0, P_end * np.log(P_end), 0.0)
    return h


def _probabilities(belief) -> np.ndarray:
    """The flat probabilities of a :class:`~nbt_envs.model.belief.Belief` or of an array."""
    if isinstance(belief, Belief):
        return belief.probs.reshape(-1)
    return np.ascontiguousarray(belief, dtype=float).reshape(-1)


class InformationGain:
    """Exact expected information gain of every candidate of an inference model.

    ``model``: an :class:`~nbt_envs.model.inference.InferenceModel` (an env's is
    ``env.unwrapped.inference``). Holds, per candidate, the step weights in sparse form
    and the entropy of the outcome given each quantized travel, for the model's
    measurement model. :meth:`scores` gives the IG (bits) of all candidates for a belief
    in one compiled pass over cells x candidates. Every method takes the belief (a
    :class:`~nbt_envs.model.belief.Belief`, or its probabilities as an array of its shape).

    ``tactile=True``: the outcome is the whole reading of Eq. 8, the stop step
    and the class of the tactile reading there (the normal's direction bin and, where the
    surface is curved, the contact's position bin on the hand's face, predicted by the
    belief's geometry for every cell: :func:`nbt_envs.model.geometry.first_contact_reading`). A
    false positive's reading is any of the template's classes alike. ``tactile=False``
    (the default): the stop step alone (the contact-only IG, as the thesis used for the
    class case).
    """

    def __init__(self, model, tactile: bool = False):
        if not isinstance(model, InferenceModel):
            raise ValueError("model must be an nbt_envs.model.inference.InferenceModel (an env's "
                             f"is env.unwrapped.inference), got {type(model).__name__}")
        if not isinstance(tactile, (bool, np.bool_)):
            raise ValueError(f"tactile must be True or False, got {tactile!r}")
        self.model = model
        self.tactile = bool(tactile)
        Ts = {c.T for c in model.candidates}
        if len(Ts) != 1:
            raise ValueError("all candidates must have the same number of steps T")
        T = Ts.pop()
        self.T = T
        self.q_lo, q_hi = travel_range(T)
        self.n_bins = q_hi - self.q_lo + 1
        # Copies of the process's matrices: writable, as the compiled scores were built for.
        self.M, self._null, self.M_in, self.M_out = (
            x.copy() for x in _outcome_matrices(model.measurement, T))
        K = len(model.candidates)
        weights = [model.step_weights(a) for a in range(K)]
        nz = [W != 0 for W in weights]
        first = [np.argmax(z, axis=1) for z in nz]
        last = [T - np.argmax(z[:, ::-1], axis=1) for z in nz]
        width = 1 + max(int((lst - fst).max()) for fst, lst in zip(first, last, strict=True))
        self.k_lo = np.stack(first).astype(np.int64)
        self.kw = np.zeros((K, self.n_bins, width))
        rows = np.arange(self.n_bins)
        for a, (W, fst) in enumerate(zip(weights, first, strict=True)):
            for j in range(width):
                cols = np.minimum(fst + j, T)
                self.kw[a, :, j] = np.where(fst + j <= T, W[rows, cols], 0.0)
        self._hist = np.zeros((K, self.n_bins))
        self.n_readings = model.tables.n_readings.copy() if self.tactile \
            else np.ones(K, dtype=np.int64)
        if self.tactile:
            self.H_rows = np.stack([
                reading_entropy_rows(W @ self.M_in, W @ self.M_out, W @ self.M[:, T], int(F))
                for W, F in zip(weights, self.n_readings, strict=True)])
            self._band = model.measurement.miss_band(T)
            F = int(self.n_readings.max())
            self._joint = np.zeros((self.n_bins, F))
            self._pairs = np.empty(self.n_bins * F, dtype=np.int64)
            self._hkf = np.zeros((F, T + 1))
        else:
            self.H_rows = np.stack([_entropy_rows(W @ self.M) for W in weights])    # (K, Q)

    def scores(self, belief) -> np.ndarray:
        """Expected information gain (bits) of every candidate for ``belief``, (K,)."""
        model = self.model
        K = len(model.candidates)
        out = np.empty(K)
        t = model.tables
        p = _probabilities(belief).reshape(model.shape)
        if self.tactile:
            scores_reading(t.travel, t.reading, t.starts, t.dims, model.offsets, self.q_lo, p,
                           self.k_lo, self.kw, self.M_in, self.M_out,
                           np.ascontiguousarray(self.M[:, self.T]), self.n_readings,
                           self._band, self.H_rows, self._joint, self._pairs, self._hkf, out)
        else:
            scores_contact(t.travel, t.starts, t.dims, model.offsets, self.q_lo, p, self.k_lo,
                           self.kw, self.M, self.H_rows, self._hist, out)
        return out / _LN2

    def histogram(self, a: int, belief) -> np.ndarray:
        """Belief mass per quantized travel of candidate ``a``, shape (Q,)."""
        t = self.model.travel[a].reshape(-1).astype(np.int64) - self.q_lo
        return np.bincount(t, weights=_probabilities(belief), minlength=self.n_bins)

    def joint_histogram(self, a: int, belief) -> np.ndarray:
        """Belief mass per (quantized travel, reading class) of candidate ``a``, (Q, F)
        (F = 1 for the contact-only IG)."""
        F = int(self.n_readings[a])
        t = self.model.travel[a].reshape(-1).astype(np.int64) - self.q_lo
        f = self.model.readings[a].reshape(-1).astype(np.int64) if self.tactile \
            else np.zeros_like(t)
        h = np.bincount(t * F + f, weights=_probabilities(belief), minlength=self.n_bins * F)
        return h.reshape(self.n_bins, F)

    def _conditionals(self, a: int):
        # Per quantized travel: P(stop o, own class) A, P(stop o, each class | phantom) B,
        # P(no stop) E.
        W = self.model.step_weights(a)
        F = int(self.n_readings[a])
        if not self.tactile:
            return W @ self.M[:, :self.T], np.zeros((len(W), self.T)), W @ self.M[:, self.T], 1
        return W @ self.M_in, (W @ self.M_out) / F, W @ self.M[:, self.T], F

    def outcome_probabilities(self, a: int, belief) -> tuple[np.ndarray, float]:
        """The predictive distribution of candidate ``a``'s outcome under ``belief``:
        (P (T, F): stop at step o with reading class f, P(no stop)); F = 1 for the
        contact-only IG."""
        h = self.joint_histogram(a, belief)
        A, B, E, _ = self._conditionals(a)
        hq = h.sum(axis=1)
        P = h.T @ A + (hq @ B)[None, :]                       # (F, T)
        return P.T, float(hq @ E)

    def per_outcome(self, a: int, belief) -> np.ndarray:
        """IG of candidate ``a`` broken down by stop step (0..T-1, T = no stop; the reading
        classes of a stop summed): sum over cells of bel P(o, f | cell) log(P(o, f | cell)
        / p(o, f)), bits; sums to the candidate's IG."""
        h = self.joint_histogram(a, belief)
        A, B, E, F = self._conditionals(a)
        P, p_end = self.outcome_probabilities(a, belief)       # (T, F)
        qs, fs = np.nonzero(h)
        w = h[qs, fs]
        with np.errstate(divide="ignore", invalid="ignore"):
            logp = np.log(P)                                   # (T, F)
            own = A[qs] + B[qs]                                # (n, T)
            t_own = np.where(own > 0, own * (np.log(own) - logp.T[fs]), 0.0)
            other = np.where(B[qs] > 0, B[qs] * ((F - 1) * np.log(B[qs])
                                                 - (logp.sum(axis=1)[None, :] - logp.T[fs])),
                             0.0)
            e = E[qs]
            t_end = np.where(e > 0, e * np.log(e / p_end), 0.0)
        out = np.append(w @ (t_own + other), w @ t_end)
        return out / _LN2

    def model_information_gain(self, a: int, belief) -> float:
        """Expected information (bits) the outcome of candidate ``a`` (the whole reading, or
        the stop alone with ``tactile=False``) carries about the model alone (class or
        radius): I(M; O) = H(O) - sum_m P(m) H(O | m), with P(o | m) = sum_x bel(x | m)
        P(o | x, m)."""
        model = self.model
        p = _probabilities(belief).reshape(model.n_models, -1)
        pm = p.sum(axis=1)

        def entropy(b):
            P, end = self.outcome_probabilities(a, b)
            v = np.append(P.ravel(), end)
            v = v[v > 0]
            return float(-(v * np.log(v)).sum())

        cond = 0.0
        for m in range(model.n_models):
            if pm[m] > 0:
                b = np.zeros_like(p)
                b[m] = p[m] / pm[m]
                cond += float(pm[m]) * entropy(b)
        return max(entropy(p) - cond, 0.0) / _LN2

    def _by_model(self, a: int, belief) -> tuple[np.ndarray, np.ndarray]:
        # Per model m: the belief mass (p(m)) and the q-histogram of its cells.
        model = self.model
        p = _probabilities(belief).reshape(model.n_models, -1)
        travel = model.travel[a]
        hist = np.stack([np.bincount(travel[m].astype(np.int64) - self.q_lo, weights=p[m],
                                     minlength=self.n_bins) for m in range(model.n_models)])
        return p.sum(axis=1), hist

    def null_model_probabilities(self, a: int, belief) -> np.ndarray:
        """P(model | the detector stayed silent at steps 0..j) along candidate ``a``, for
        j = 0..T-1: shape (T, models) (thesis Fig. 4.20, paper Fig. 11)."""
        _, hist = self._by_model(a, belief)
        out = (hist @ (self.model.step_weights(a) @ self._null)).T
        return out / out.sum(axis=1, keepdims=True)


def reading_likelihood(model, a: int, o: int, f: int | None) -> np.ndarray:
    """P(outcome | cell) for every joint cell of candidate ``a`` at its current aim: the
    stop ``o`` (0..T-1; T: no stop) with reading class ``f`` (None: the contact outcome
    alone), plain numpy from Eq. 9 over the dense step weights: a real contact (first
    contact k <= o) reads the cell's own class, a false positive (k > o) any of the F
    classes alike."""
    T = model.candidates[a].T
    q_lo = travel_range(T)[0]
    W = model.step_weights(a)
    q = model.travel[a].reshape(-1)
    k = np.arange(T + 1)
    stop, stopped = (o, True) if o < T else (T - 1, False)
    lik_k = np.exp(model.measurement.stop_log_likelihood(k, stop, stopped, T))
    rows = q.astype(np.int64) - q_lo
    if f is None or o == T:
        return (W @ lik_k)[rows]
    F = int(model.tables.n_readings[a])
    cls = model.readings[a].reshape(-1)
    real = W @ np.where(k <= o, lik_k, 0.0)         # per quantized travel
    fake = W @ np.where(k > o, lik_k, 0.0) / F
    return np.where(cls == f, real[rows], 0.0) + fake[rows]


def reference_information_gain(model, belief, a: int, tactile: bool = False) -> float:
    """IG (bits) of candidate ``a`` of ``model`` for ``belief``, by the definition: loops
    over outcomes (stop steps; with ``tactile``, stop steps x reading classes), the
    posterior of each by Bayes' rule (:func:`reading_likelihood`), the expected KL from the
    prior (a plain sum over the cells)."""
    T = model.candidates[a].T
    b = np.array(_probabilities(belief))
    classes = [None] if not tactile else list(range(int(model.tables.n_readings[a])))
    expected = 0.0
    for o in range(T + 1):
        for f in (classes if o < T else [None]):
            lik = reading_likelihood(model, a, o, f)
            p_o = float(b @ lik)
            if p_o <= 0:
                continue
            post = b * lik / p_o
            on = post > 0                           # 0 log 0 = 0
            kl = float(np.sum(post[on] * np.log(post[on] / b[on])))
            expected += p_o * kl
    return expected / _LN2
