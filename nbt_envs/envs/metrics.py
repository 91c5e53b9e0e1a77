"""Per-episode metrics and their summary: touches, success, final position error, class
and radius, path length, entropy and information per touch, decision time."""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field

import numpy as np

SUCCESS_ERROR_MM = 5.0
"""Success needs the final position error of the posterior mean at most this."""


def episode_success(info: dict, terminated: bool) -> bool:
    """The benchmark's success of an episode that ended with ``info``: terminated (the
    stopping rule met within the budget), the posterior mean within
    :data:`SUCCESS_ERROR_MM` of where the object is, and the model identified
    (``info["model_identified"]``, by the task's own rule:
    :meth:`nbt_envs.envs.task.TaskSpec.identified`)."""
    return bool(terminated and info["error_mm"] <= SUCCESS_ERROR_MM
                and info["model_identified"])


@dataclass
class EpisodeMetrics:
    """What one episode measured."""

    env: str
    agent: str
    seed: int
    touches: int
    steps: int
    terminated: bool
    success: bool
    error_mm: float
    position_std_mm: float
    model_correct: bool
    radius_error_mm: float | None
    path_length_m: float
    entropy_bits: list = field(default_factory=list)
    ig_bits: list = field(default_factory=list)
    decision_ms: list = field(default_factory=list)

    def row(self) -> dict:
        """Flat row (lists summarised) for CSV tables."""
        d = asdict(self)
        for key in ("entropy_bits", "ig_bits", "decision_ms"):
            v = d.pop(key)
            d[f"{key}_final" if key == "entropy_bits" else f"{key}_mean"] = (
                (v[-1] if key == "entropy_bits" else float(np.mean(v))) if v else float("nan"))
        return d


def run_episode(env, agent, seed: int, env_name: str = "", agent_name: str = "",
                options: dict | None = None) -> EpisodeMetrics:
    """Run one episode of ``agent`` on ``env`` (reset with ``seed``) and measure it."""
    obs, info = env.reset(seed=seed, options=options)
    agent.reset()
    entropy, gains, decide = [info["entropy_bits"]], [], []
    terminated = truncated = False
    path = 0.0
    while not (terminated or truncated):
        t = time.perf_counter()
        a = agent.act(obs, info)
        decide.append(1e3 * (time.perf_counter() - t))
        obs, _, terminated, truncated, info = env.step(a)
        entropy.append(info["entropy_bits"])
        gains.append(info["ig_bits"])
        path += info["cost"]
    model_ok = info["model_correct"]     # the task's rule (the mug's yaw: within a bin)
    radius_err = info.get("radius_error_mm")
    success = episode_success(info, terminated)
    return EpisodeMetrics(
        env=env_name, agent=agent_name, seed=int(seed), touches=int(info["touches"]),
        steps=len(gains), terminated=bool(terminated), success=success,
        error_mm=float(info["error_mm"]), position_std_mm=float(info["position_std_mm"]),
        model_correct=bool(model_ok), radius_error_mm=radius_err, path_length_m=path,
        entropy_bits=entropy, ig_bits=gains, decision_ms=decide)


def bootstrap_ci(values, seed: int = 0, confidence: float = 0.95):
    """(low, high) bootstrap interval of the mean (scipy.stats.bootstrap, BCa where it
    can, percentile when the sample is constant); (nan, nan) for fewer than 2 values."""
    from scipy import stats

    x = np.asarray(values, dtype=float)
    x = x[np.isfinite(x)]
    if len(x) < 2:
        return float("nan"), float("nan")
    if np.all(x == x[0]):
        return float(x[0]), float(x[0])
    res = stats.bootstrap((x,), np.mean, confidence_level=confidence, n_resamples=2000,
                          method="percentile", rng=np.random.default_rng(seed))
    return float(res.confidence_interval.low), float(res.confidence_interval.high)


SUMMARY_FIELDS = ("touches", "success", "error_mm", "model_correct", "radius_error_mm",
                  "path_length_m", "decision_ms_mean")


def summarize(episodes: list[EpisodeMetrics], seed: int = 0) -> list[dict]:
    """Per metric: mean, median, 95% bootstrap interval of the mean, n."""
    rows = [e.row() for e in episodes]
    out = []
    for key in SUMMARY_FIELDS:
        vals = [r[key] for r in rows if r.get(key) is not None]
        x = np.asarray(vals, dtype=float)
        x = x[np.isfinite(x)]
        if len(x) == 0:
            continue
        lo, hi = bootstrap_ci(x, seed)
        out.append({"metric": key, "mean": float(x.mean()), "median": float(np.median(x)),
                    "ci95_low": lo, "ci95_high": hi, "n": len(x)})
    return out
