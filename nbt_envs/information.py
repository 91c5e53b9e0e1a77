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

:func:`reference_information_gain` is the slow, obviously-correct path (loops over cells
and outcomes) that the tests compare against.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from nbt_envs.sensing import contact_log_likelihood, travel_range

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
    free = np.minimum(n, k)
    missed = n - free
    with np.errstate(divide="ignore"):
        lb = math.log(beta) if beta > 0 else -np.inf
    out = free * math.log1p(-alpha) + np.where(missed > 0, missed * lb, 0.0)
    return np.exp(out)


def _entropy_rows(P: np.ndarray) -> np.ndarray:
    with np.errstate(divide="ignore", invalid="ignore"):
        return -np.where(P > 0, P * np.log(P), 0.0).sum(axis=-1)


_WAYS = 8   # interleaved sub-histograms: consecutive cells often share a bin


@numba.njit(cache=True, nogil=True)
def _histogram(t, q_lo, p, tmp, row):
    """row[q - q_lo] = sum of p[c] over the cells c with t[c] = q."""
    n = p.shape[0]
    tmp[:] = 0.0
    c = 0
    while c + _WAYS <= n:
        for i in range(_WAYS):
            tmp[i, t[c + i] - q_lo] += p[c + i]
        c += _WAYS
    while c < n:
        tmp[0, t[c] - q_lo] += p[c]
        c += 1
    for b in range(row.shape[0]):
        s = 0.0
        for i in range(_WAYS):
            s += tmp[i, b]
        row[b] = s


@numba.njit(cache=True, nogil=True)
def _scores(travel, q_lo, p, k_lo, kw, M, H_rows, hist, out):
    """IG (nats) of every candidate: its q-histogram, the step histogram through the
    sparse step weights (k_lo[a, q] and kw[a, q, :]), p(o) through M, minus the
    belief-weighted outcome entropy H_rows[a, q]."""
    K = travel.shape[0]
    n_bins = hist.shape[1]
    T1 = M.shape[0]
    tmp = np.empty((_WAYS, n_bins))
    hk = np.empty(T1)
    for a in range(K):
        row = hist[a]
        _histogram(travel[a], q_lo, p, tmp, row)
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


class InformationGain:
    """Exact expected information gain of every candidate of an env, per belief.

    Holds, per candidate, the step weights in sparse form and the entropy of the
    outcome given each quantized travel, for the env's measurement model (built on first
    use). :meth:`scores` gives the IG (bits) of all candidates for the env's current
    belief in one compiled pass over cells x candidates.
    """

    def __init__(self, env):
        base = env.unwrapped
        self.env = base
        Ts = {c.T for c in base.candidates}
        if len(Ts) != 1:
            raise ValueError("all candidates must have the same number of steps T")
        T = Ts.pop()
        self.T = T
        self.q_lo, q_hi = travel_range(T)
        self.n_bins = q_hi - self.q_lo + 1
        self.M = outcome_matrix(T, base.model_alpha, base.model_beta)
        K = len(base.candidates)
        weights = [base.step_weights(a) for a in range(K)]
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
        self._null = null_matrix(T, base.model_alpha, base.model_beta)
        self.histograms_ = np.zeros((K, self.n_bins))

    def _p(self, probabilities):
        if probabilities is None:
            return self.env.belief._probs().reshape(-1)
        return np.ascontiguousarray(probabilities, dtype=float).reshape(-1)

    def scores(self, probabilities: np.ndarray | None = None) -> np.ndarray:
        """Expected information gain (bits) of every candidate, shape (K,). Also fills
        :attr:`histograms_` (K, Q): belief mass per quantized travel of each candidate."""
        base = self.env
        out = np.empty(len(base.candidates))
        _scores(base.inference.travel.reshape(len(base.candidates), -1), self.q_lo,
                self._p(probabilities), self.k_lo, self.kw, self.M, self.H_rows,
                self.histograms_, out)
        return out / _LN2

    def histogram(self, a: int, probabilities: np.ndarray | None = None) -> np.ndarray:
        """Belief mass per quantized travel of candidate ``a``, shape (Q,)."""
        t = self.env.inference.travel[a].reshape(-1).astype(np.int64) - self.q_lo
        return np.bincount(t, weights=self._p(probabilities), minlength=self.n_bins)

    def per_outcome(self, a: int, probabilities: np.ndarray | None = None) -> np.ndarray:
        """IG of candidate ``a`` broken down by outcome (stop step 0..T-1, T = no stop):
        sum_q h_q P(o|q) log(P(o|q) / p(o)), bits; sums to the candidate's IG."""
        h = self.histogram(a, probabilities)
        P = self.env.step_weights(a) @ self.M
        p_o = h @ P
        with np.errstate(divide="ignore", invalid="ignore"):
            terms = np.where(P > 0, h[:, None] * P * np.log(P / p_o[None, :]), 0.0)
        return terms.sum(axis=0) / _LN2

    def model_information_gain(self, a: int) -> float:
        """Expected information (bits) the outcome of candidate ``a`` carries about the
        model alone (class or radius): I(M; O) = H(O) - sum_m P(m) H(O | m), with
        P(o | m) = sum_x bel(x | m) P(o | x, m)."""
        base = self.env
        p = base.belief._probs().reshape(base.n_models, -1)
        travel = base.inference.travel[a]
        P = base.step_weights(a) @ self.M
        pm = p.sum(axis=1)
        p_o_m = np.stack([np.bincount(travel[m].astype(np.int64) - self.q_lo, weights=p[m],
                                      minlength=self.n_bins) @ P for m in range(base.n_models)])
        p_o = p_o_m.sum(axis=0)
        cond = sum(float(pm[m]) * float(_entropy_rows(p_o_m[m] / pm[m]))
                   for m in range(base.n_models) if pm[m] > 0)
        return max(float(_entropy_rows(p_o)) - cond, 0.0) / _LN2

    def null_model_probabilities(self, a: int) -> np.ndarray:
        """P(model | the detector stayed silent at steps 0..j) along candidate ``a``, for
        j = 0..T-1: shape (T, models) (thesis Fig. 4.20, paper Fig. 11)."""
        base = self.env
        p = base.belief._probs().reshape(base.n_models, -1)
        travel = base.inference.travel[a]                             # (models, cells)
        W = base.step_weights(a)
        out = np.empty((self.T, base.n_models))
        for m in range(base.n_models):
            h = np.bincount(travel[m].astype(np.int64) - self.q_lo, weights=p[m],
                            minlength=self.n_bins)
            out[:, m] = h @ (W @ self._null)
        return out / out.sum(axis=1, keepdims=True)


def reference_information_gain(env, a: int) -> float:
    """IG (bits) of candidate ``a`` by the definition: loops over cells and outcomes,
    the posterior of each outcome by Bayes' rule, the expected KL from the prior."""
    base = env.unwrapped
    T = base.candidates[a].T
    q_lo = travel_range(T)[0]
    W = base.step_weights(a)
    b = base.belief.probabilities().reshape(-1)
    q = base.inference.travel[a].reshape(-1)
    k = np.arange(T + 1)
    expected = 0.0
    for o in range(T + 1):
        stop, stopped = (o, True) if o < T else (T - 1, False)
        lik_k = np.exp(contact_log_likelihood(k, stop, stopped, T, base.model_alpha,
                                              base.model_beta))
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
