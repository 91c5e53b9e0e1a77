"""The Next Best Touch agent (paper Eq. 12): a* = argmax_a IG(a) - gamma C(a)."""

from __future__ import annotations

import numpy as np

from nbt_envs.envs.base import as_touch_env
from nbt_envs.information import InformationGain


def _gamma_and_reading(base, gamma, tactile) -> tuple[float, bool]:
    """The cost weight (default: the env's ``gamma``) and whether the whole reading is
    scored (default: the task's :attr:`~nbt_envs.task.TaskSpec.nbt_reading`), checked."""
    if gamma is not None and not (isinstance(gamma, (int, float))
                                  and not isinstance(gamma, bool) and gamma >= 0
                                  and np.isfinite(gamma)):
        raise ValueError(f"gamma must be a finite number >= 0, got {gamma!r}")
    if tactile is None:
        tactile = base.spec_task.nbt_reading == "whole"
    elif not isinstance(tactile, (bool, np.bool_)):
        raise ValueError(f"tactile must be True, False or None, got {tactile!r}")
    return (base.gamma if gamma is None else float(gamma)), bool(tactile)


class NBTAgent:
    """Greedy information-gain agent over the env's candidates and belief.

    ``gamma`` (>= 0; default: the env's ``gamma``) weighs the action cost (hand path
    length, m) against the information gain (bits). ``tactile``: True scores the
    information of the whole reading (the stop and the tactile reading's class, paper Eq.
    8), False the stop alone (the contact-only IG;
    :class:`nbt_envs.information.InformationGain`); None (the default) the task's choice,
    :attr:`nbt_envs.task.TaskSpec.nbt_reading`: the whole reading on the door (the paper's
    measurement) and on the mug (where it tells the class better than the thesis's stop
    alone), whose IG the update delivers there (``nbt-bench diagnose calibration``); the
    stop alone on the screwdriver, where the whole reading's classes tell sub-millimetre
    features that the belief's tactile update (sigma_p about 1.2 mm) cannot resolve and NBT
    chases radius information it never gets, and on ``MugCupYaw-v0``, where it succeeds
    less often (README, "The information of the whole reading"). Masked candidates are never chosen;
    ties go to the lowest index. The stopping rule (uncertainty below the threshold) is
    the env's termination. ``seed`` is accepted for the common agent interface; the
    choice is deterministic.
    """

    def __init__(self, env, seed: int | None = None, gamma: float | None = None,
                 tactile: bool | None = None):
        base = as_touch_env(env)
        self.env = base
        self.gamma, self.tactile = _gamma_and_reading(base, gamma, tactile)
        self.seed = seed
        self._ig = InformationGain(base.inference, tactile=self.tactile)   # once per env
        self._scores = np.zeros(len(base.candidates))

    def reset(self) -> None:
        """Start of an episode (the agent keeps no state of its own between touches)."""

    def scores(self) -> np.ndarray:
        """Expected information gain (bits) of every candidate at the last decision."""
        return self._scores.copy()

    def act(self, obs=None, info=None) -> int:
        self._scores = self._ig.scores(self.env.belief)
        mask = self.env.action_masks()
        value = np.where(mask, self._scores - self.gamma * self.env.costs, -np.inf)
        if not mask.any():
            return 0          # nothing is feasible: any step is a flagged no-op
        return int(np.argmax(value))


class ContinuousNBTAgent:
    """NBT over the continuous touches of an env made with ``continuous=True``: the touch
    of the highest expected information gain less ``gamma`` x its path length, found by
    the cross-entropy method over the ``Box(-1, 1, (5,))`` action.

    Each iteration draws ``samples`` actions from a Gaussian (its mean at the last best,
    the first at a straight approach aimed at the belief's mean), clipped to the box,
    scores each by the exact IG of its on-demand model (:class:`InformationGain` of
    :mod:`nbt_envs.ondemand`'s model, the stop alone or the whole reading as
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
