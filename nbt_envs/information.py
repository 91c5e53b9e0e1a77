"""Expected information gain of candidate touches (paper Eqs. 4-6, 13-15, 19).

For a candidate action, the outcome of the binary contact detector along the guarded
move is where it stops: step ``o`` in 0..T-1 (the detector fired there), or ``T`` (it
ran to the end). The expected information gain of the action is the expected KL
divergence of the posterior from the prior over those outcomes, i.e. the mutual
information between the joint state (cell x, model m) and the outcome:

    IG(a) = H(O) - sum_c bel(c) H(O | c),    p(o) = sum_c bel(c) P(o | c).

Under the measurement model of :mod:`nbt_envs.sensing` the outcome's distribution
given a cell depends on the cell only through its quantized first-contact travel q
(the contact step is spread over the cell, :func:`nbt_envs.sensing.step_weights`):

    P(o | q) = sum_k W[q, k] M[k, o],    M[k, o] = p(outcome o | first contact at k) (Eq. 9)

so the exact IG needs, per action, one belief-weighted histogram of q over the cells
(one pass) and a small table shared by every belief: O(cells) per candidate. The
tactile reading at the stop (Eqs. 10-11) is not part of this expectation: the IG is
that of the contact outcome (it is what the paper's Eq. 6 uses to weigh the stops).

Everything is computed on the belief's own model (:class:`nbt_envs.inference.
InferenceModel`), never on the simulation. :func:`reference_information_gain` is the
slow, obviously-correct path (plain loops over cells and outcomes, not compiled) that
the tests hold the compiled :func:`_scores` to.
"""

from __future__ import annotations

import math

import numpy as np

from nbt_envs._jit import njit
from nbt_envs._kernels import _WAYS, SKIPPED_MASS, shifted_histogram
from nbt_envs.belief import Belief
from nbt_envs.inference import InferenceModel
from nbt_envs.sensing import contact_log_likelihood, silent_log_likelihood, travel_range

_LN2 = math.log(2.0)


def outcome_matrix(T: int, alpha: float, beta: float) -> np.ndarray:
    """M[k, o] = P(outcome o | first contact at step k), k, o in 0..T (o = T: no stop)."""
    k = np.arange(T + 1)
    M = np.empty((T + 1, T + 1))
    for o in range(T):
        M[:, o] = np.exp(contact_log_likelihood(k, o, True, T, alpha, beta))
    M[:, T] = np.exp(contact_log_likelihood(k, T - 1, False, T, alpha, beta))
    return M


def null_matrix(T: int, alpha: float, beta: float) -> np.ndarray:
    """N[k, j] = P(the detector stays silent at steps 0..j | first contact at k)."""
    k = np.arange(T + 1)[:, None]
    n = np.arange(1, T + 1)[None, :]                      # steps read: j + 1
    return np.exp(silent_log_likelihood(n, k, alpha, beta))


def _entropy_rows(P: np.ndarray) -> np.ndarray:
    with np.errstate(divide="ignore", invalid="ignore"):
        return -np.where(P > 0, P * np.log(P), 0.0).sum(axis=-1)


@njit(nogil=True)
def _scores(flat, starts, dims, lo, q_lo, p, k_lo, kw, M, H_rows, hist, out):
    """IG (nats) of every candidate: its q-histogram (read from its extended table at its
    current aim, :func:`nbt_envs._kernels.shifted_histogram`), the step histogram through
    the sparse step weights (k_lo[a, q] and kw[a, q, :]), p(o) through M, minus the
    belief-weighted outcome entropy H_rows[a, q]. The z-rows of the belief holding less than
    SKIPPED_MASS together are left out (the IG moves by about that much)."""
    K = starts.shape[0] - 1
    n_bins = hist.shape[1]
    T1 = M.shape[0]
    hk = np.empty(T1)
    Mm, nx, ny, nz = p.shape
    live = np.zeros((Mm, nx, ny), dtype=np.uint8)
    floor = SKIPPED_MASS / (Mm * nx * ny)
    for m in range(Mm):
        for i in range(nx):
            for j in range(ny):
                acc = 0.0
                for k in range(nz):
                    acc += p[m, i, j, k]
                live[m, i, j] = acc > floor
    tmp = np.empty((_WAYS, n_bins))
    for a in range(K):
        row = hist[a]
        shifted_histogram(flat, starts[a], dims[a, 0], dims[a, 1], dims[a, 2], lo[a, 0],
                          lo[a, 1], lo[a, 2], q_lo, p, live, tmp, row)
        hk[:] = 0.0
        cond = 0.0
        for q in range(n_bins):
            h = row[q]
            if h == 0.0:
                continue
            cond += h * H_rows[a, q]
            base = k_lo[a, q]
            for j in range(kw.shape[2]):
                w = kw[a, q, j]
                if w != 0.0:
                    hk[base + j] += h * w
        H = 0.0
        for o in range(T1):
            po = 0.0
            for k in range(T1):
                po += hk[k] * M[k, o]
            if po > 0.0:
                H -= po * math.log(po)
        out[a] = max(H - cond, 0.0)


def _probabilities(belief) -> np.ndarray:
    """The flat probabilities of a :class:`~nbt_envs.belief.Belief` or of an array."""
    if isinstance(belief, Belief):
        return belief.probs.reshape(-1)
    return np.ascontiguousarray(belief, dtype=float).reshape(-1)


class InformationGain:
    """Exact expected information gain of every candidate of an inference model.

    ``model``: an :class:`~nbt_envs.inference.InferenceModel` (an env's is
    ``env.unwrapped.inference``). Holds, per candidate, the step weights in sparse form
    and the entropy of the outcome given each quantized travel, for the model's
    measurement model. :meth:`scores` gives the IG (bits) of all candidates for a belief
    in one compiled pass over cells x candidates. Every method takes the belief (a
    :class:`~nbt_envs.belief.Belief`, or its probabilities as an array of its shape).
    """

    def __init__(self, model):
        if not isinstance(model, InferenceModel):
            raise ValueError("model must be an nbt_envs.inference.InferenceModel (an env's "
                             f"is env.unwrapped.inference), got {type(model).__name__}")
        self.model = model
        Ts = {c.T for c in model.candidates}
        if len(Ts) != 1:
            raise ValueError("all candidates must have the same number of steps T")
        T = Ts.pop()
        self.T = T
        self.q_lo, q_hi = travel_range(T)
        self.n_bins = q_hi - self.q_lo + 1
        alpha, beta = model.measurement.alpha, model.measurement.beta
        self.M = outcome_matrix(T, alpha, beta)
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
        self.H_rows = np.stack([_entropy_rows(W @ self.M) for W in weights])    # (K, Q)
        self._null = null_matrix(T, alpha, beta)
        self._hist = np.zeros((K, self.n_bins))

    def scores(self, belief) -> np.ndarray:
        """Expected information gain (bits) of every candidate for ``belief``, (K,)."""
        model = self.model
        K = len(model.candidates)
        out = np.empty(K)
        t = model.tables
        _scores(t.travel, t.starts, t.dims, model.offsets, self.q_lo,
                _probabilities(belief).reshape(model.shape), self.k_lo, self.kw, self.M,
                self.H_rows, self._hist, out)
        return out / _LN2

    def histogram(self, a: int, belief) -> np.ndarray:
        """Belief mass per quantized travel of candidate ``a``, shape (Q,)."""
        t = self.model.travel[a].reshape(-1).astype(np.int64) - self.q_lo
        return np.bincount(t, weights=_probabilities(belief), minlength=self.n_bins)

    def per_outcome(self, a: int, belief) -> np.ndarray:
        """IG of candidate ``a`` broken down by outcome (stop step 0..T-1, T = no stop):
        sum_q h_q P(o|q) log(P(o|q) / p(o)), bits; sums to the candidate's IG."""
        h = self.histogram(a, belief)
        P = self.model.step_weights(a) @ self.M
        p_o = h @ P
        with np.errstate(divide="ignore", invalid="ignore"):
            terms = np.where(P > 0, h[:, None] * P * np.log(P / p_o[None, :]), 0.0)
        return terms.sum(axis=0) / _LN2

    def _by_model(self, a: int, belief) -> tuple[np.ndarray, np.ndarray]:
        # Per model m: the belief mass (p(m)) and the q-histogram of its cells.
        model = self.model
        p = _probabilities(belief).reshape(model.n_models, -1)
        travel = model.travel[a]
        hist = np.stack([np.bincount(travel[m].astype(np.int64) - self.q_lo, weights=p[m],
                                     minlength=self.n_bins) for m in range(model.n_models)])
        return p.sum(axis=1), hist

    def model_information_gain(self, a: int, belief) -> float:
        """Expected information (bits) the outcome of candidate ``a`` carries about the
        model alone (class or radius): I(M; O) = H(O) - sum_m P(m) H(O | m), with
        P(o | m) = sum_x bel(x | m) P(o | x, m)."""
        pm, hist = self._by_model(a, belief)
        p_o_m = hist @ (self.model.step_weights(a) @ self.M)
        p_o = p_o_m.sum(axis=0)
        cond = sum(float(pm[m]) * float(_entropy_rows(p_o_m[m] / pm[m]))
                   for m in range(len(pm)) if pm[m] > 0)
        return max(float(_entropy_rows(p_o)) - cond, 0.0) / _LN2

    def null_model_probabilities(self, a: int, belief) -> np.ndarray:
        """P(model | the detector stayed silent at steps 0..j) along candidate ``a``, for
        j = 0..T-1: shape (T, models) (thesis Fig. 4.20, paper Fig. 11)."""
        _, hist = self._by_model(a, belief)
        out = (hist @ (self.model.step_weights(a) @ self._null)).T
        return out / out.sum(axis=1, keepdims=True)


def reference_information_gain(model, belief, a: int) -> float:
    """IG (bits) of candidate ``a`` of ``model`` for ``belief``, by the definition: loops
    over cells and outcomes, the posterior of each outcome by Bayes' rule, the expected
    KL from the prior."""
    T = model.candidates[a].T
    q_lo = travel_range(T)[0]
    W = model.step_weights(a)
    b = np.array(_probabilities(belief))
    q = model.travel[a].reshape(-1)
    k = np.arange(T + 1)
    alpha, beta = model.measurement.alpha, model.measurement.beta
    expected = 0.0
    for o in range(T + 1):
        stop, stopped = (o, True) if o < T else (T - 1, False)
        lik_k = np.exp(contact_log_likelihood(k, stop, stopped, T, alpha, beta))
        lik = np.array([W[qc - q_lo] @ lik_k for qc in q])       # P(o | cell), cell by cell
        p_o = float(b @ lik)
        if p_o <= 0:
            continue
        post = b * lik / p_o
        kl = 0.0
        for pc, bc in zip(post, b, strict=True):
            if pc > 0:
                kl += pc * math.log(pc / bc)
        expected += p_o * kl
    return expected / _LN2
