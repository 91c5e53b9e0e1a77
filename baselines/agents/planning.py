"""A planning agent: two touches ahead, over the belief's own model.

Greedy NBT (:class:`baselines.agents.nbt.NBTAgent`) takes the touch of the highest expected
information gain. What the benchmark scores is different: the touches until the belief
meets the stopping rule (the position std within ``threshold``, the model confident), and
whether it does within ``max_touches``. :class:`PlannerAgent` minimises the expected
number of touches to the stopping rule by an expectimax over two touches:

    Q(a) = 1 + sum_o P(o | b, a) V(b_ao)
    V(b') = 0 if b' meets the stopping rule, else min_c [1 + sum_o' P(o' | b', c) h(b'_co')]
    h(b'') = 0 if b'' meets it, else max(1, bits(b'') / rate(b'))

where o is the outcome of the contact detector (where the move stops, Eq. 9: the
outcome classes of the contact IG, :class:`nbt_envs.model.information.InformationGain`), b_ao
Bayes' rule on it, ``bits`` the information the stopping rule still wants (1.5 log2 of
the covariance's trace over threshold^2, the entropy a 3-D Gaussian must lose to shrink
to the threshold, plus -log2 of the model's confidence while it is short of
``model_threshold``) and ``rate`` the best IG of one touch at b' (so h is about the
touches still needed at that rate, and at least one). After every hypothetical touch the
candidates are re-aimed at the hypothetical posterior as the env re-aims them
(:meth:`nbt_envs.model.inference.InferenceModel.aim`) and masked as the env masks them.

Everything is the belief's own model, never the simulator: the likelihood is the
contact model (the tactile reading is not predicted, so the planner's posteriors are
wider than the env's, which also scores the reading's position and normal). The search is
cheap because a posterior that reweights cells by a function of their first-contact
travel has its mean, covariance and model masses as weighted sums of per-travel
statistics (:func:`nbt_envs.model._kernels.shifted_moments`, one pass over the belief per
candidate and node): the second touch's outcomes, all of them, cost one small matrix
product each. Pruning: the ``width`` most informative candidates at the root (greedy
order), the ``outcomes`` most probable root outcomes (at most ``outcome_mass`` of
their probability, renormalised), and the ``second_width`` most informative root
candidates as the second touch.

On the last touch of the budget the planner maximises the probability that the touch
meets the stopping rule. ``depth=1`` has no future to plan over and is NBT's greedy
choice (the pruning order), as the tests check. Why depth 2 and not a deeper or sampled
search (POMCP/DESPOT): the stopping rule is met within two or three touches on the door
and the mug, so two touches ahead see most episodes to their end, and the exact
expectation over every second-touch outcome costs less than sampling would to the same
accuracy (README, "Planning beyond one touch": the measured gap, and the decision time).
"""

from __future__ import annotations

import math

import numpy as np

from baselines.agents.context import DecisionContext, context_of
from nbt_envs._checks import check_int
from nbt_envs.envs.base import as_touch_env
from nbt_envs.model._kernels import live_rows, shifted_moments, shifted_moments_many
from nbt_envs.model.inference import MAX_BLOCKED, InferenceModel
from nbt_envs.model.information import InformationGain

_LN2 = math.log(2.0)
N_STATS = 10
"""Columns of :func:`nbt_envs.model._kernels.shifted_moments` before the model masses."""


class PlannerAgent:
    """Expected touches to the stopping rule, two touches ahead (module docstring).

    ``depth`` 1 (NBT's greedy choice) or 2 (the lookahead, the default); ``width``: root
    candidates searched (the most informative; default 6, or K if fewer); ``outcomes``:
    root outcomes expanded (the most probable, default 10) up to ``outcome_mass``
    (default 0.99) of their probability; ``second_width``: second-touch candidates (the
    most informative at the root; default 8, or K if fewer). ``seed`` is accepted for the
    common agent interface; the choice is deterministic. Masked candidates are never
    chosen; ties go to the higher IG, then the lower index.
    """

    def __init__(self, env, seed: int | None = None, depth: int = 2, width: int | None = None,
                 outcomes: int = 10, outcome_mass: float = 0.99,
                 second_width: int | None = None):
        base = as_touch_env(env)
        self._setup(base.inference, seed, depth, width, outcomes, outcome_mass, second_width)
        self.env, self.gamma = base, base.gamma

    @classmethod
    def on_model(cls, model: InferenceModel, seed: int | None = None, depth: int = 2,
                 width: int | None = None, outcomes: int = 10, outcome_mass: float = 0.99,
                 second_width: int | None = None) -> PlannerAgent:
        """The planner on a task's model alone, without an env (the model from
        :func:`nbt_envs.model.precompute.inference_model`, whose stopping rule it plans to): it
        decides with :meth:`decide`, given the belief and the step's
        :class:`~baselines.agents.context.DecisionContext` (the mask, the weighted costs, the
        touches left)."""
        if not isinstance(model, InferenceModel) or model.spec is None:
            raise ValueError("model must be a task's InferenceModel "
                             "(nbt_envs.model.precompute.inference_model)")
        agent = cls.__new__(cls)
        agent._setup(model, seed, depth, width, outcomes, outcome_mass, second_width)
        agent.env, agent.gamma = None, None
        return agent

    def _setup(self, model, seed, depth, width, outcomes, outcome_mass, second_width) -> None:
        self.seed = seed
        K = len(model.candidates)
        self.depth = check_int("depth", depth, 1, 2)
        self.width = min(6, K) if width is None else check_int("width", width, 1, K)
        self.outcomes = check_int("outcomes", outcomes, 1, 10_000)
        self.second_width = (min(8, K) if second_width is None
                             else check_int("second_width", second_width, 1, K))
        if isinstance(outcome_mass, bool) or not isinstance(outcome_mass, (int, float)) \
                or not 0 < outcome_mass <= 1:
            raise ValueError(f"outcome_mass must be a number in (0, 1], got {outcome_mass!r}")
        self.outcome_mass = float(outcome_mass)
        self.model = model
        self._ig = InformationGain(model)
        ig = self._ig
        # P(outcome o | quantized travel q) per candidate: the step weights through Eq. 9.
        self._L = np.stack([model.step_weights(a) @ ig.M for a in range(K)])   # (K, Q, T+1)
        t = model.tables
        self._axes = [np.ascontiguousarray(a, dtype=float) for a in model.axes]
        self._stats = np.zeros((ig.n_bins, N_STATS + model.n_models))
        self._flat, self._starts, self._dims = t.travel, t.starts, t.dims
        self._extent = t.extent
        self.last_values: dict[int, float] = {}
        self._scores = np.zeros(K)

    def reset(self) -> None:
        """Start of an episode (the agent keeps no state of its own between touches)."""

    def scores(self) -> np.ndarray:
        """The contact IG (bits) of every candidate at the last decision (the pruning
        order)."""
        return self._scores.copy()

    # --- the statistics of a node -------------------------------------------------------
    def _moments(self, p: np.ndarray, live: np.ndarray, a: int, shift) -> np.ndarray:
        lo = self._extent[a] - shift
        d = self._dims[a]
        out = np.zeros_like(self._stats)
        shifted_moments(self._flat, self._starts[a], d[0], d[1], d[2], lo[0], lo[1], lo[2],
                        self._ig.q_lo, p, live, *self._axes, out)
        return out

    def _outcome_stats(self, a: int, S: np.ndarray) -> np.ndarray:
        """(T+1, columns): the unnormalised statistics of the posterior after each outcome
        of candidate ``a`` (row o: P(o) and the sums of the reweighted cells)."""
        return self._L[a].T @ S

    def _resolved_and_bits(self, Ost: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Per outcome row of ``Ost``: whether its posterior meets the stopping rule, and the
        bits it still wants (module docstring)."""
        model = self.model
        P = Ost[:, 0]
        ok = P > 0
        Ps = np.where(ok, P, 1.0)
        mean = Ost[:, 1:4] / Ps[:, None]
        trace = (Ost[:, 4] + Ost[:, 7] + Ost[:, 9]) / Ps - (mean * mean).sum(axis=1)
        trace = np.maximum(trace, 0.0)
        conf = model.model_confidences(Ost[:, N_STATS:] / Ps[:, None])   # the task's rule
        thr2 = model.threshold ** 2
        resolved = model.meets_rule(np.sqrt(trace), conf) & ok
        with np.errstate(divide="ignore"):
            pos = np.where(trace > thr2, 1.5 * np.log2(np.maximum(trace, 1e-300) / thr2), 0.0)
            cls = np.where(conf < model.model_threshold, -np.log2(np.maximum(conf, 1e-300)),
                           0.0)
        return resolved, pos + cls

    def _contact_ig(self, a: int, hist: np.ndarray) -> float:
        """The contact IG (bits) of candidate ``a`` for a belief with travel histogram
        ``hist``: H(O) - sum_q hist[q] H(O | q)."""
        po = hist @ self._L[a]
        po = po[po > 0]
        H = float(-(po * np.log(po)).sum())
        return max(H - float(hist @ self._ig.H_rows[a]), 0.0) / _LN2

    # --- the search -------------------------------------------------------------------------
    def _second(self, p: np.ndarray, mean: np.ndarray, bits_here: float,
                rate_root: float) -> float:
        """V(b') of a hypothetical posterior ``p`` (normalised, shape of the model)."""
        model = self.model
        shifts = model.aim(p, mean)
        feasible = model.blocked_mass_at(p, shifts, self._second_set) <= MAX_BLOCKED
        which = self._second_set[feasible]
        if len(which) == 0:
            return 1.0 + max(1.0, bits_here / max(rate_root, 1e-12))
        S = np.empty((len(which), *self._stats.shape))
        shifted_moments_many(self._flat, self._starts, self._dims, self._extent - shifts, which,
                             self._ig.q_lo, p, live_rows(p), *self._axes, S)
        L = self._L[which]                                       # (n, Q, T+1)
        Ost = np.matmul(L.transpose(0, 2, 1), S)                   # (n, T+1, columns)
        res, bits = self._resolved_and_bits(Ost.reshape(-1, Ost.shape[2]))
        res, bits = res.reshape(Ost.shape[:2]), bits.reshape(Ost.shape[:2])
        hist = S[:, :, 0]                                        # (n, Q)
        po = np.einsum("nq,nqo->no", hist, L)
        with np.errstate(divide="ignore", invalid="ignore"):
            H = -np.where(po > 0, po * np.log(po), 0.0).sum(axis=1)
        ig = np.maximum(H - (hist * self._ig.H_rows[which]).sum(axis=1), 0.0) / _LN2
        rate = max(float(ig.max()), 1e-12)
        h = np.where(res, 0.0, np.maximum(1.0, bits / rate))
        return float((1.0 + (Ost[:, :, 0] * h).sum(axis=1)).min())

    def _root_value(self, a: int, p: np.ndarray, live: np.ndarray, last_touch: bool,
                    rate_root: float) -> float:
        model = self.model
        S = self._moments(p, live, a, model.shifts[a])
        Ost = self._outcome_stats(a, S)
        P = Ost[:, 0]
        res, bits = self._resolved_and_bits(Ost)
        if last_touch:
            return -float(P[res].sum())          # the budget's last touch: P(resolved)
        order = np.argsort(-P, kind="stable")
        keep, acc = [], 0.0
        total = float(P.sum())
        for o in order:
            if P[o] <= 0 or len(keep) >= self.outcomes or acc >= self.outcome_mass * total:
                break
            keep.append(int(o))
            acc += float(P[o])
        if not keep:
            return 1.0
        q = model.table_row(a).astype(np.int64) - self._ig.q_lo
        flat = p.reshape(-1)
        value = 0.0
        for o in keep:
            if res[o]:
                continue
            post = (flat * self._L[a][q, o] / P[o]).reshape(p.shape)
            mean = Ost[o, 1:4] / P[o]
            value += P[o] * self._second(post, mean, float(bits[o]), rate_root)
        return 1.0 + value / acc

    def lookahead_values(self, belief=None, context: DecisionContext | None = None
                         ) -> dict[int, float]:
        """Q(a) (expected touches to the stopping rule; on the budget's last touch, minus
        the probability of meeting it) of the root candidates searched, by candidate
        index: at ``belief`` in ``context`` (default: the env's current belief and step)."""
        if belief is None or context is None:
            if self.env is None:
                raise ValueError("an agent built on_model needs belief and context")
            belief, context = self.env.belief, context_of(self.env, self.gamma)
        p = np.ascontiguousarray(belief.probs)
        self._scores = self._ig.scores(belief)
        mask = context.mask
        ranked = np.argsort(-np.where(mask, self._scores, -np.inf), kind="stable")
        self._root_set = [int(a) for a in ranked[:self.width] if mask[a]]
        self._second_set = np.argsort(-self._scores, kind="stable")[:self.second_width]
        last_touch = context.touches_left <= 1
        live = live_rows(p)
        rate = float(self._scores[mask].max()) if mask.any() else 0.0
        return {a: self._root_value(a, p, live, last_touch, rate) for a in self._root_set}

    def act(self, obs=None, info=None) -> int:
        """The env's next touch: :meth:`decide` on its belief and step."""
        if self.env is None:
            raise RuntimeError("an agent built on_model decides with decide(belief, context)")
        return self.decide(self.env.belief, context_of(self.env, self.gamma))

    def decide(self, belief, context: DecisionContext) -> int:
        """The root candidate of the least expected touches to the stopping rule among those
        the context allows (0 when it allows none: any step is then a flagged no-op)."""
        mask = context.mask
        if not mask.any():
            return 0          # nothing is feasible: any step is a flagged no-op
        if self.depth == 1:            # NBT's rule, Eq. 12
            self._scores = self._ig.scores(belief)
            self.last_values = {}
            value = self._scores - context.costs
            return int(np.argmax(np.where(mask, value, -np.inf)))
        self.last_values = self.lookahead_values(belief, context)
        # The least expected touches; ties to the higher IG (the root order), then index.
        return min(self._root_set, key=lambda a: (self.last_values[a], -self._scores[a], a))
