"""The information a touch's update delivers in expectation, by sampling its readings.

:class:`nbt_envs.model.information.InformationGain` scores a touch's outcome on a model of
the reading: the stop step exactly, and (``tactile=True``) the class of the tactile
reading as the belief's geometry predicts it for every cell, noise-free. The update the
env applies (:meth:`nbt_envs.model.inference.InferenceModel.update`) scores the reading
itself: the measured point's distance to each hypothesis' surface and its normal against
the best-aligned one near there, with the widened sigma_p and sigma_n and the floor of
Eqs. 10-11. This module computes what that update delivers in expectation: the expected
KL divergence of its posterior from the belief over readings distributed as the update's
own likelihood says,

    I(a) = sum_o P(o, phantom) KL(post_o || bel) + P(no stop) KL(post_T || bel)
           + P(real contact) E[KL(post_{o, z} || bel) | real contact],

the first two exact, the last by Monte Carlo. A false positive's reading is taken to be
at the floor for every cell, so that its posterior is the stop's alone (the simulator
draws it anywhere on the pad with a normal anywhere in its hemisphere, and the update's
density of a false positive is that floor). The sampled part: a cell ``c`` and a stop
``o`` drawn as bel(c) P(first contact at k <= o, stop at o | c) says, the reading ``z``
drawn at that cell's first contact (:func:`nbt_envs.model.geometry.first_contact_points`, the
belief's own geometry) with the update's sigma_p and sigma_n, and the posterior by the
update's own tactile factor (:meth:`~nbt_envs.model.inference.InferenceModel.tactile_factor`).
The estimate comes with its standard error (the sampled part's, over the draws).

It reads the belief's model only, never the simulation. Its other approximations: one
flagged surface per reading (the simulator can flag two, both fingertips on a face: the
update then scores both), the contact point where the geometry puts it (the first point
of the footprint's minimum; MuJoCo reports the one nearest the centre of pressure, on the
same surface: ``tests/test_sampled.py`` holds them to MuJoCo's). Over NBT's touches the
delivered KL's mean is this estimate's within a few percent on every task (``nbt-bench
diagnose calibration``).
"""

from __future__ import annotations

import math

import numpy as np

from nbt_envs._checks import check_int
from nbt_envs.model._kernels import posterior_kl
from nbt_envs.model.belief import Belief
from nbt_envs.model.geometry import first_contact_points
from nbt_envs.model.inference import InferenceModel
from nbt_envs.model.information import split_outcomes
from nbt_envs.model.sensing import travel_range
from nbt_envs.world.hand import HandModel
from nbt_envs.world.sensors import Measurement

_LN2 = math.log(2.0)

SUPPORT = 1e-12
"""The sampled part scores the cells whose belief is above this share of the largest cell's
(the others hold at most cells x 1e-12 of it; the exact parts score every cell)."""


def _kl_by_bins(h: np.ndarray, L: np.ndarray) -> np.ndarray:
    """KL (nats) of the posteriors bel * L[:, o] / Z from bel, per column o, where the
    likelihood depends on a cell only through its bin (``h``: the belief's mass per bin,
    ``L``: (bins, outcomes))."""
    Z = h @ L
    with np.errstate(divide="ignore", invalid="ignore"):
        r = L / Z[None, :]
        t = np.where((h[:, None] > 0) & (r > 0), h[:, None] * r * np.log(r), 0.0)
    return np.where(Z > 0, t.sum(axis=0), 0.0)


def _model_kl(Zm: np.ndarray, pm: np.ndarray) -> np.ndarray:
    """KL (nats) of the model marginals Zm[:, o] / sum from ``pm`` (the belief's), per
    column o of the per-model evidence ``Zm`` (models, outcomes)."""
    Z = Zm.sum(axis=0)
    with np.errstate(divide="ignore", invalid="ignore"):
        post = Zm / Z[None, :]
        t = np.where((post > 0) & (pm[:, None] > 0), post * np.log(post / pm[:, None]), 0.0)
    return np.where(Z > 0, np.maximum(t.sum(axis=0), 0.0), 0.0)


def _kl(p: np.ndarray, lik: np.ndarray) -> float:
    """KL (nats) of the posterior p * lik / Z from p (flat arrays)."""
    w = p * lik
    Z = w.sum()
    if Z <= 0:
        return 0.0
    post = w / Z
    on = post > 0
    return max(float(np.sum(post[on] * np.log(post[on] / p[on]))), 0.0)


class SampledInformationGain:
    """What the env's update delivers in expectation for one touch (module docstring).

    ``model``: an :class:`~nbt_envs.model.inference.InferenceModel` (an env's is
    ``env.unwrapped.inference``); ``hand``: the belief's hand (default: the shipped
    hand's, :meth:`nbt_envs.world.hand.HandModel.shipped`)."""

    def __init__(self, model: InferenceModel, hand: HandModel | None = None):
        if not isinstance(model, InferenceModel):
            raise ValueError("model must be an nbt_envs.model.inference.InferenceModel (an env's "
                             f"is env.unwrapped.inference), got {type(model).__name__}")
        if hand is not None and not isinstance(hand, HandModel):
            raise ValueError(f"hand must be a HandModel or None, got {type(hand).__name__}")
        self.model = model
        self.hand = hand if hand is not None else HandModel.shipped()
        self._mats: dict = {}

    def _matrices(self, T: int):
        got = self._mats.get(T)
        if got is None:
            mm = self.model.measurement
            M = mm.outcome_matrix(T)
            got = self._mats[T] = (M, *split_outcomes(M))
        return got

    def _parts(self, a: int, p: np.ndarray):
        """Per joint cell its quantized travel bin; per bin (A, B, E) of candidate ``a``:
        P(stop o, real contact), P(stop o, false positive), P(no stop)."""
        model = self.model
        T = model.candidates[a].T
        M, M_in, M_out = self._matrices(T)
        W = model.step_weights(a)
        q = model.table_row(a).astype(np.int64) - travel_range(T)[0]
        return q, W @ M_in, W @ M_out, W @ M[:, T]

    def estimate(self, belief, a: int, samples: int = 64,
                 rng: np.random.Generator | None = None, model: bool = False) -> tuple:
        """(expected KL in bits, its standard error in bits) of the update after
        candidate ``a`` (at its current aim) for ``belief`` (a :class:`~nbt_envs.model.belief.
        Belief` or its probabilities), from ``samples`` draws of a real contact's reading
        (``rng``: a ``numpy.random.Generator``; default seed 0). ``model=True`` adds the
        same two for the model alone (the KL of the posterior's model marginal, class or
        radius, from the belief's), from the same draws: a 4-tuple."""
        p, samples, rng = self._checked(belief, a, samples, rng, model)
        inf = self.model
        q, A, B, E = self._parts(a, p)
        n_pos = len(inf.points)
        hm = np.stack([np.bincount(q[m * n_pos:(m + 1) * n_pos],
                                   weights=p[m * n_pos:(m + 1) * n_pos], minlength=len(A))
                       for m in range(inf.n_models)])                      # (models, Q)
        h = hm.sum(axis=0)
        pm = hm.sum(axis=1)
        # Exact: the false positives (their reading at the floor for every cell: the
        # stop's posterior), and the end reached.
        exact = float((h @ B) @ _kl_by_bins(h, A + B)) + float((h @ E)
                                                                * _kl_by_bins(h, E[:, None])[0])
        exact_m = float((h @ B) @ _model_kl(hm @ (A + B), pm)) \
            + float((h @ E) * _model_kl((hm @ E)[:, None], pm)[0])
        real_by_q = A.sum(axis=1)
        real = float(h @ real_by_q)
        if real <= 0:
            out = (exact / _LN2, 0.0)
            return out + (exact_m / _LN2, 0.0) if model else out
        kl, kl_m = self._sampled_kl(a, p, q, A, B, real_by_q, pm, samples, rng)
        out = (exact + real * float(kl.mean()), real * float(kl.std(ddof=1)) / math.sqrt(samples))
        if model:
            out += (exact_m + real * float(kl_m.mean()),
                    real * float(kl_m.std(ddof=1)) / math.sqrt(samples))
        return tuple(x / _LN2 for x in out)

    def _checked(self, belief, a, samples, rng, model) -> tuple:
        """:meth:`estimate`'s arguments checked: the belief's flat probabilities, the
        number of samples and the generator."""
        inf = self.model
        K = len(inf.candidates)
        if isinstance(a, bool) or not isinstance(a, (int, np.integer)) or not 0 <= a < K:
            raise ValueError(f"a must be a candidate index in [0, {K}), got {a!r}")
        samples = check_int("samples", samples, 2, 10 ** 6)
        if rng is None:
            rng = np.random.default_rng(0)
        elif not isinstance(rng, np.random.Generator):
            raise ValueError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
        if not isinstance(model, (bool, np.bool_)):
            raise ValueError(f"model must be True or False, got {model!r}")
        p = (belief.probs if isinstance(belief, Belief)
             else np.asarray(belief, dtype=float)).reshape(-1)
        if p.size != inf.n_cells:
            raise ValueError(f"belief must have {inf.n_cells} cells, got {p.size}")
        return p, samples, rng

    def _sampled_kl(self, a, p, q, A, B, real_by_q, pm, samples, rng) -> tuple:
        """The KL of the posterior (and of its model marginal) after each of ``samples``
        real contacts drawn on the belief's support (the cells above SUPPORT of the
        largest): the cell, then the stop, then the reading at the predicted contact."""
        inf = self.model
        n_pos = len(inf.points)
        keep = np.flatnonzero(p > SUPPORT * p.max())
        whole = len(keep) == len(p)
        pk, qk = np.ascontiguousarray(p[keep]), q[keep]
        model_of = keep // n_pos
        cum = np.cumsum(pk * real_by_q[qk])
        draws = np.searchsorted(cum, rng.random(samples) * cum[-1], side="right")
        cells = keep[np.minimum(draws, len(keep) - 1)]
        stops = np.empty(samples, dtype=np.int64)
        for s, c in enumerate(cells):
            row = np.cumsum(A[q[c]])
            stops[s] = min(int(np.searchsorted(row, rng.random() * row[-1], side="right")),
                           len(row) - 1)
        points, normals = self._contacts(a, cells, samples)
        mm = inf.measurement
        kl = np.empty(samples)
        kl_m = np.empty(samples)
        zm = np.empty(inf.n_models)
        for s in range(samples):
            o = int(stops[s])
            a_col, b_col = np.ascontiguousarray(A[:, o]), np.ascontiguousarray(B[:, o])
            if not np.isfinite(points[s]).all():
                # Nothing to read: the stop's posterior.
                R, floor = np.ones(len(keep)), 1.0
            else:
                zp, zn = mm.draw_contact(points[s], normals[s], rng)
                R, floor = inf.tactile_factor(Measurement(o, True, zp[None], zn[None]))
                if not whole:
                    R = R[keep]
            # One point: a cell beyond the cutoff has the floor's factor.
            kl[s] = posterior_kl(pk, qk, a_col, b_col, R, floor, floor, model_of, zm)
            kl_m[s] = _model_kl(zm[:, None], pm)[0]
        return kl, kl_m

    def _contacts(self, a: int, cells: np.ndarray, samples: int) -> tuple:
        """The point and normal of the first contact of candidate ``a`` at each drawn cell,
        by the belief's geometry (NaN where it predicts none)."""
        inf = self.model
        n_pos = len(inf.points)
        points = np.full((samples, 3), np.nan)
        normals = np.full((samples, 3), np.nan)
        cand = inf.candidates[a]
        for m in np.unique(cells // n_pos):
            sel = np.flatnonzero(cells // n_pos == m)
            _, P, N = first_contact_points(inf.tables.prims[m], self.hand, cand,
                                           inf.points[cells[sel] % n_pos])
            points[sel], normals[sel] = P, N
        return points, normals
