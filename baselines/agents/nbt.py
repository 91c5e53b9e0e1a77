"""The Next Best Touch agent (paper Eq. 12): a* = argmax_a IG(a) - gamma C(a)."""

from __future__ import annotations

import numpy as np

from baselines.agents.context import DecisionContext, context_of
from nbt_envs.envs.base import as_touch_env
from nbt_envs.model.inference import InferenceModel
from nbt_envs.model.information import InformationGain


def _gamma_and_reading(base, gamma, tactile) -> tuple[float, bool]:
    """The cost weight (default: the env's ``gamma``) and whether the whole reading is
    scored (default: the task's :attr:`~nbt_envs.envs.task.TaskSpec.exact_reading`), checked."""
    gamma = _gamma(base.gamma, gamma)
    if tactile is None:
        tactile = base.spec_task.exact_reading == "whole"
    elif not isinstance(tactile, (bool, np.bool_)):
        raise ValueError(f"tactile must be True, False or None, got {tactile!r}")
    return gamma, bool(tactile)


def _gamma(default: float, gamma) -> float:
    if gamma is not None and not (isinstance(gamma, (int, float))
                                  and not isinstance(gamma, bool) and gamma >= 0
                                  and np.isfinite(gamma)):
        raise ValueError(f"gamma must be a finite number >= 0, got {gamma!r}")
    return float(default) if gamma is None else float(gamma)


SCORED = ("contact", "whole", "update")
"""What :class:`NBTAgent` scores: the stop alone, the stop and the reading's class, or
what the update delivers (sampled)."""


def _scored(spec, tactile, reading) -> str:
    if reading is not None and reading not in SCORED:
        raise ValueError(f"reading must be one of {SCORED} or None, got {reading!r}")
    if tactile is not None and not isinstance(tactile, (bool, np.bool_)):
        raise ValueError(f"tactile must be True, False or None, got {tactile!r}")
    if tactile is not None and reading is not None:
        raise ValueError(f"give tactile or reading, not both (got tactile={tactile!r}, "
                         f"reading={reading!r})")
    if reading is not None:
        return reading
    if tactile is not None:
        return "whole" if tactile else "contact"
    return spec.nbt_reading


class NBTAgent:
    """Greedy information-gain agent over the env's candidates and belief.

    ``gamma`` (>= 0; default: the env's ``gamma``) weighs the action cost (hand path
    length, m) against the information gain (bits). ``reading``, what the information
    is of:

    * ``"contact"``: the stop alone (the contact-only IG,
      :class:`nbt_envs.model.information.InformationGain`; the thesis's choice for the class
      case, Eq. 4.12);
    * ``"whole"``: the stop and the tactile reading's class, as the belief's geometry
      predicts it noise-free (paper Eq. 8). The classes can be sharper than the update
      resolves, so this IG can promise what the update does not deliver (on the
      screwdriver 0.73 of it; ``nbt-bench diagnose calibration``);
    * ``"update"``: what the env's update delivers in expectation, the stop and the
      reading as the update scores it (:class:`nbt_envs.model.sampled.SampledInformationGain`,
      ``samples`` readings per candidate). Sampling every candidate would cost seconds,
      so the ``shortlist`` best by each of the two exact IGs are sampled (at most twice
      that many) and the best of them taken; the others keep their contact IG in
      :meth:`scores`, a lower bound of what the update delivers. The samples of a
      decision come from a generator seeded by ``seed`` and a checksum of the belief
      (the same readings for every shortlisted candidate: their differences are
      sharper), so the choice is a function of the belief, whatever the order of the
      episodes;
    * None (the default): the task's :attr:`nbt_envs.envs.task.TaskSpec.nbt_reading`.

    ``tactile`` (True: ``"whole"``, False: ``"contact"``) is the older spelling of
    ``reading``; give one of them. Masked candidates are never chosen; ties go to the
    lowest index. The stopping rule (uncertainty below the threshold) is the env's
    termination.
    """

    def __init__(self, env, seed: int | None = None, gamma: float | None = None,
                 tactile: bool | None = None, reading: str | None = None,
                 samples: int = 32, shortlist: int = 4):
        base = as_touch_env(env)
        self._setup(base.inference, _gamma(base.gamma, gamma), seed, tactile, reading,
                    samples, shortlist)
        self.env = base

    @classmethod
    def on_model(cls, model: InferenceModel, seed: int | None = None,
                 tactile: bool | None = None, reading: str | None = None,
                 samples: int = 32, shortlist: int = 4) -> NBTAgent:
        """NBT on a task's model alone, without an env (a robot's agent: the model from
        :func:`nbt_envs.model.precompute.inference_model`): it decides with :meth:`decide`,
        given the belief and the step's :class:`~baselines.agents.context.DecisionContext`, whose
        costs carry the cost weight (``gamma`` is None here)."""
        if not isinstance(model, InferenceModel) or model.spec is None:
            raise ValueError("model must be a task's InferenceModel "
                             "(nbt_envs.model.precompute.inference_model)")
        agent = cls.__new__(cls)
        agent._setup(model, None, seed, tactile, reading, samples, shortlist)
        agent.env = None
        return agent

    def _setup(self, model, gamma, seed, tactile, reading, samples, shortlist) -> None:
        from nbt_envs._checks import check_int

        self.model = model
        self.gamma = gamma
        self.reading = _scored(model.spec, tactile, reading)
        self.tactile = self.reading != "contact"
        self.samples = check_int("samples", samples, 2, 100_000)
        self.shortlist = check_int("shortlist", shortlist, 1, 10_000)
        if seed is not None and (isinstance(seed, bool) or not isinstance(seed, (int, np.integer))
                                 or seed < 0):
            raise ValueError(f"seed must be an int >= 0 or None, got {seed!r}")
        self.seed = seed
        self._ig = InformationGain(model, tactile=self.reading == "whole")   # once per model
        if self.reading == "update":
            from nbt_envs.model.sampled import SampledInformationGain
            self._whole = InformationGain(model, tactile=True)
            self._sampled = SampledInformationGain(model)
        self._scores = np.zeros(len(model.candidates))
        self.standard_errors = np.zeros(len(model.candidates))

    def reset(self) -> None:
        """Start of an episode (the agent keeps no state of its own between touches)."""

    def scores(self) -> np.ndarray:
        """Expected information gain (bits) of every candidate at the last decision."""
        return self._scores.copy()

    def act(self, obs=None, info=None) -> int:
        """The env's next touch: :meth:`decide` on its belief and step."""
        if self.env is None:
            raise RuntimeError("an agent built on_model decides with decide(belief, context)")
        return self.decide(self.env.belief, context_of(self.env, self.gamma))

    def decide(self, belief, context: DecisionContext) -> int:
        """The candidate of the highest expected information less its cost among those the
        context allows (0 when it allows none: any step is then a flagged no-op)."""
        mask, costs = context.mask, context.costs
        if not mask.any():
            self._scores = self._ig.scores(belief)
            return 0          # nothing is feasible: any step is a flagged no-op
        self._scores = self._ig.scores(belief)
        self.standard_errors = np.zeros(len(mask))
        if self.reading == "update":
            self._rescore(belief, mask, costs)
        value = np.where(mask, self._scores - costs, -np.inf)
        if self.reading == "update":
            value = np.where(self.standard_errors > 0, value, -np.inf)
        return int(np.argmax(value))

    def _rescore(self, belief, mask, costs) -> None:
        short = set()
        for ig in (self._scores, self._whole.scores(belief)):
            v = np.where(mask, ig - costs, -np.inf)
            order = np.argsort(-v, kind="stable")
            short.update(int(a) for a in order[:self.shortlist] if mask[a])
        key = [0 if self.seed is None else int(self.seed), belief_checksum(belief.probs)]
        for a in sorted(short):
            got, se = self._sampled.estimate(belief, a, self.samples,
                                             np.random.default_rng(key))
            self._scores[a] = got
            self.standard_errors[a] = max(se, 1e-300)


CHECKSUM_BITS = 30
"""A belief's checksum reads its probabilities in units of 2 ** -30 (about 1e-9)."""


def belief_checksum(probs: np.ndarray) -> int:
    """A CRC32 of the probabilities ``probs`` rounded to :data:`CHECKSUM_BITS` bits: the
    same for beliefs that differ only in the last bits of their floats, as the same
    computation gives on CPUs whose BLAS and SIMD kernels round differently. (Relative
    differences of 1e-15 move one probability of a belief across a rounding boundary
    with a chance of about 2e-15 x 2 ** 30, 2e-6, per checksum.)"""
    import zlib

    q = np.rint(np.ldexp(np.asarray(probs, dtype=float), CHECKSUM_BITS)).astype(np.int64)
    return zlib.crc32(np.ascontiguousarray(q).view(np.uint8))


class ContinuousNBTAgent:
    """NBT over the continuous touches of an env made with ``continuous=True``: the touch
    of the highest expected information gain less ``gamma`` x its path length, found by
    the cross-entropy method over the ``Box(-1, 1, (5,))`` action.

    Each iteration draws ``samples`` actions from a Gaussian (its mean at the last best,
    the first at a straight approach aimed at the belief's mean), clipped to the box,
    scores each by the exact IG of its on-demand model (:class:`InformationGain` of
    :mod:`nbt_envs.model.ondemand`'s model, the stop alone or the whole reading as
    :class:`NBTAgent`'s ``tactile``), and refits the Gaussian to the ``elite`` best;
    after ``iterations`` the best action seen is taken. Every score computes a touch's
    table on demand, so a decision costs about ``samples`` x ``iterations`` tables.
    Randomness from ``seed`` (its own generator, continued over episodes).

    ``support_mass``: the IG is scored on the belief without its least likely cells that
    hold this much mass together (renormalised), and each table is computed on the cells
    that remain only (:meth:`nbt_envs.envs.base.TouchEnv.continuous_touch`'s ``cells``):
    the IG of that belief exactly: for the stop alone within H2(d) + 2 d log2(T + 1) bits of
    the whole belief's (d the mass left out; 3e-5 bits at 1e-6; tested); for the whole
    reading a false positive reads one of the kept cells' classes, not of all cells'. At a
    fraction of the cost once a touch or two have narrowed the belief. 0 scores the whole
    belief."""

    def __init__(self, env, seed: int | None = None, samples: int = 12, iterations: int = 2,
                 elite: int = 3, gamma: float | None = None, tactile: bool | None = None,
                 support_mass: float = 1e-6):
        from nbt_envs._checks import check_int

        base = as_touch_env(env)
        if not getattr(base, "continuous", False):
            raise ValueError("ContinuousNBTAgent needs an env made with continuous=True")
        self.samples = check_int("samples", samples, 2, 10_000)
        self.iterations = check_int("iterations", iterations, 1, 100)
        self.elite = check_int("elite", elite, 1, self.samples)
        if isinstance(support_mass, bool) or not isinstance(support_mass, (int, float)) \
                or not 0 <= support_mass < 0.01:
            raise ValueError(f"support_mass must be a number in [0, 0.01), got "
                             f"{support_mass!r}")
        self.env = base
        self.support_mass = float(support_mass)
        self.gamma, self.tactile = _gamma_and_reading(base, gamma, tactile)
        self.rng = np.random.default_rng(seed)
        self.last_score = float("nan")

    def reset(self) -> None:
        """Start of an episode."""

    def support(self) -> tuple[np.ndarray | None, np.ndarray]:
        """``(cells, probs)``: the cells scored (bool, ``(models, points)``; None: all) and
        the belief's probabilities on them, renormalised (``support_mass``)."""
        p = np.asarray(self.env.belief.probs, dtype=float)
        if self.support_mass == 0:
            return None, p
        flat = p.ravel()
        order = np.argsort(flat, kind="stable")
        dropped = int(np.searchsorted(np.cumsum(flat[order]), self.support_mass, "right"))
        keep = np.ones(flat.size, dtype=bool)
        keep[order[:dropped]] = False
        q = np.where(keep, flat, 0.0)
        return keep.reshape(p.shape[0], -1), (q / q.sum()).reshape(p.shape)

    def score(self, action, support=None) -> float:
        """IG (bits) less ``gamma`` x path length of the touch ``action`` at the env's
        belief (on ``support``, default :meth:`support`)."""
        env = self.env
        cells, probs = self.support() if support is None else support
        cand, model = env.continuous_touch(action, cells)
        ig = InformationGain(model, tactile=self.tactile).scores(probs)[0]
        return float(ig) - self.gamma * cand.path_length

    def act(self, obs=None, info=None) -> np.ndarray:
        mu = np.array([0.0, 1.0, 0.0, 0.0, 0.0])          # straight at the belief's mean
        sigma = np.array([1.0, 0.5, 0.5, 0.5, 1.0])
        support = self.support()
        best, best_score = mu.copy(), self.score(mu.astype(np.float32), support)
        for _ in range(self.iterations):
            X = np.clip(mu + sigma * self.rng.standard_normal((self.samples, 5)), -1, 1)
            s = np.array([self.score(x.astype(np.float32), support) for x in X])
            top = X[np.argsort(-s, kind="stable")[:self.elite]]
            if s.max() > best_score:
                best, best_score = X[int(np.argmax(s))], float(s.max())
            mu, sigma = top.mean(axis=0), np.maximum(top.std(axis=0), 0.05)
        self.last_score = best_score
        return best.astype(np.float32)
