"""Aggregates across tasks, the way rliable reports them (Agarwal et al., NeurIPS 2021):
the mean and the interquartile mean (IQM) of success and of touches, the optimality gap
of success, each with a 95% stratified-bootstrap interval, and performance profiles.

A *run* is one evaluation episode: an agent's scores on a task are the episodes it ran
there (for the learned comparators across their training seeds, ``<agent> (N seeds)``,
where every seed's evaluation on the same episodes is on record), and the stratified
bootstrap resamples the runs within each task. Every estimate is rliable's own function
(``rliable.metrics``; the IQM, :func:`iqm`, is its arithmetic without scipy's per-call
overhead, equal bit for bit), every interval its ``StratifiedBootstrap`` as
``rliable.library.get_interval_estimates`` runs it, with one change: rliable 1.2 draws
the resamples from NumPy's global generator whatever ``random_state`` says, so
:class:`_SeededStratifiedBootstrap` draws them from its own seeded ``Generator``; the
same episodes give the same file bit for bit (tested).

Per episode, ``success`` is 1 or 0 (higher is better; the optimality gap is the mean
shortfall from 1), ``touches`` the touches used, success or not (lower is better). The
performance profile is the fraction of runs that succeed within ``tau`` touches, for tau
= 0, 1, ..., the largest budget: rliable's score distribution of ``-touches`` (``-inf``
for a failure) at ``-tau - 0.5``. The IQM of a 0/1 score is the success rate of the
middle half of the runs sorted by success; the profile says more where most succeed.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from baselines.io import save_figure, write_csv

REPS = 2000
"""Bootstrap resamples per interval."""
SEED = 0
"""The bootstrap's seed (of a ``numpy.random.Generator``)."""
COLUMNS = ("agent", "metric", "estimate", "ci95_low", "ci95_high", "tasks", "runs_per_task")
"""The columns of ``aggregate.csv``."""
ESTIMATES = (("success", "mean"), ("success", "iqm"), ("success", "optimality_gap"),
             ("touches", "mean"), ("touches", "iqm"))
"""The (score, estimate) pairs, in the file's order."""


def _require():
    try:
        import rliable  # noqa: F401
    except ImportError:
        raise ValueError('aggregates need rliable (the rl extra): pip install ".[rl]"') \
            from None


def _bootstrap_class():
    from rliable.library import StratifiedBootstrap

    class _SeededStratifiedBootstrap(StratifiedBootstrap):
        """rliable's stratified bootstrap (runs resampled within each task), drawing from
        the bootstrap's own generator instead of ``np.random``."""

        def update_indices(self):
            runs = self._generator.integers(0, self._num_items, self._args_shape)
            return (runs, *self._strata_indices)

    return _SeededStratifiedBootstrap


def interval_estimates(score_dict: dict, func, reps: int = REPS, seed: int = SEED) -> tuple:
    """``(point, interval)`` per key of ``score_dict``, as rliable's
    ``get_interval_estimates`` (percentile, 95%), from a bootstrap seeded with ``seed``."""
    _require()
    cls = _bootstrap_class()
    point, ci = {}, {}
    for key, scores in score_dict.items():
        bs = cls(scores, seed=np.random.default_rng(seed))
        point[key] = func(scores)
        ci[key] = bs.conf_int(func, reps=reps, size=0.95, method="percentile")
    return point, ci


def score_matrices(episodes: list[dict], tasks: list[str]) -> dict:
    """``{agent: {"success": (runs, tasks), "touches": (runs, tasks)}}`` from episode rows
    (``agent``, ``env``, ``seed``, ``success``, ``touches``), ordered by seed in each task.
    An agent enters only with the same number of runs (>= 1) on every one of ``tasks``."""
    by: dict = {}
    for e in episodes:
        by.setdefault(e["agent"], {}).setdefault(e["env"], []).append(e)
    out = {}
    for agent, per_task in by.items():
        counts = {len(per_task.get(t, [])) for t in tasks}
        if len(counts) != 1 or 0 in counts:
            continue
        cols = [sorted(per_task[t], key=lambda e: int(e["seed"])) for t in tasks]
        out[agent] = {
            "success": np.array([[float(_truth(e["success"])) for e in c] for c in cols]).T,
            "touches": np.array([[float(e["touches"]) for e in c] for c in cols]).T}
    return out


def _truth(v) -> bool:
    if isinstance(v, str):
        if v not in ("True", "False", "1", "0"):
            raise ValueError(f"success must be True/False/1/0, got {v!r}")
        return v in ("True", "1")
    return bool(v)


def iqm(scores: np.ndarray) -> float:
    """The interquartile mean over runs and tasks: rliable's ``aggregate_iqm``
    (``scipy.stats.trim_mean(scores, 0.25, axis=None)``) with scipy's own arithmetic (the
    same partition and mean, so the same bits; tested), without the per-call argument
    handling that made it 80% of a bootstrap's time."""
    a = np.asarray(scores, dtype=float).ravel()
    if a.size == 0:
        return float("nan")
    low = int(0.25 * a.size)
    high = a.size - low
    return np.mean(np.partition(a, (low, high - 1))[low:high])


def score_distribution(scores: np.ndarray, thresholds: np.ndarray) -> np.ndarray:
    """The fraction of runs (over runs and tasks) scoring above each threshold: rliable's
    ``score_distributions`` (``np.mean(scores > tau)`` per ``tau``) in one pass. The counts
    are integers, exact in float64, so the fractions are the same bits (tested); rliable's
    ``np.vectorize`` made it most of a profile bootstrap's time."""
    a = np.asarray(scores, dtype=float).ravel()
    t = np.asarray(thresholds, dtype=float)
    if a.size == 0:
        return np.full(t.shape, np.nan)
    return np.count_nonzero(a[:, None] > t.ravel()[None, :], axis=0).reshape(t.shape) / a.size


def aggregates(matrices: dict, reps: int = REPS, seed: int = SEED) -> list[dict]:
    """The rows of ``aggregate.csv``: per agent, every :data:`ESTIMATES` pair with its 95%
    stratified-bootstrap interval (rliable's ``get_interval_estimates``, percentile)."""
    _require()
    from rliable import metrics

    funcs = {"mean": metrics.aggregate_mean, "iqm": iqm,
             "optimality_gap": metrics.aggregate_optimality_gap}
    rows = []
    for score in ("success", "touches"):
        names = [e for s, e in ESTIMATES if s == score]
        data = {a: m[score] for a, m in matrices.items()}
        if not data:
            continue
        point, ci = interval_estimates(
            data, lambda x, names=names: np.array([funcs[n](x) for n in names]), reps, seed)
        for agent in data:
            for i, name in enumerate(names):
                rows.append({"agent": agent, "metric": f"{score}_{name}",
                             "estimate": round(float(point[agent][i]), 4),
                             "ci95_low": round(float(ci[agent][0][i]), 4),
                             "ci95_high": round(float(ci[agent][1][i]), 4),
                             "tasks": data[agent].shape[1],
                             "runs_per_task": data[agent].shape[0]})
    order = {f"{s}_{e}": i for i, (s, e) in enumerate(ESTIMATES)}
    agents = list(matrices)
    return sorted(rows, key=lambda r: (agents.index(r["agent"]), order[r["metric"]]))


def profiles(matrices: dict, max_touches: int, reps: int = REPS, seed: int = SEED) -> dict:
    """Per agent, the fraction of runs that succeed within tau touches for tau = 0 ..
    ``max_touches``, with its 95% interval: ``{agent: (taus, profile, low, high)}``."""
    _require()
    taus = np.arange(max_touches + 1)
    thresholds = -taus - 0.5
    data = {a: np.where(m["success"] > 0, -m["touches"], -np.inf) for a, m in matrices.items()}
    if not data:
        return {}
    point, ci = interval_estimates(
        data, lambda x: score_distribution(x, thresholds), reps, seed)
    return {a: (taus, point[a], ci[a][0], ci[a][1]) for a in data}


def write(matrices: dict, max_touches: int, out: str | Path, reps: int = REPS,
          seed: int = SEED) -> list[str]:
    """``aggregate.csv`` and, with matplotlib, ``aggregate_intervals.png`` (each estimate
    with its interval, per agent) and ``performance_profile.png`` into ``out``; returns
    the file names."""
    out = Path(out)
    rows = aggregates(matrices, reps, seed)
    write_csv(out / "aggregate.csv", rows, COLUMNS)
    files = ["aggregate.csv"]
    try:
        import matplotlib
    except ImportError:
        return files
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    agents = list(matrices)
    labels = {"success_mean": "success, mean", "success_iqm": "success, IQM",
              "success_optimality_gap": "success, optimality gap (lower is better)",
              "touches_mean": "touches, mean (lower is better)",
              "touches_iqm": "touches, IQM (lower is better)"}
    fig, axes = plt.subplots(1, len(labels), figsize=(3.3 * len(labels), 0.45 * len(agents)
                                                      + 1.6), sharey=True)
    colors = plt.get_cmap("viridis")(np.linspace(0, 0.9, max(len(agents), 1)))
    for ax, (metric, label) in zip(axes, labels.items(), strict=True):
        for i, agent in enumerate(agents):
            r = next((r for r in rows if r["agent"] == agent and r["metric"] == metric), None)
            if r is None:
                continue
            ax.plot([r["ci95_low"], r["ci95_high"]], [i, i], "-", lw=6, alpha=0.6,
                    color=colors[i], solid_capstyle="butt")
            ax.plot([r["estimate"]], [i], "|", ms=14, mew=2, color="k")
        ax.set_title(label, fontsize=9)
        ax.grid(axis="x", alpha=0.3)
    axes[0].set_yticks(range(len(agents)), agents)
    axes[0].invert_yaxis()
    fig.suptitle(f"Across {next(iter(matrices.values()))['success'].shape[1]} tasks: "
                 "point estimate (black) and 95% stratified-bootstrap interval (bar)",
                 fontsize=10)
    save_figure(fig, out / "aggregate_intervals.png", pdf=True)
    files.append("aggregate_intervals.png")

    prof = profiles(matrices, max_touches, reps, seed)
    fig, ax = plt.subplots(figsize=(6.5, 4.2))
    markers = "osD^vP*Xhp<>"
    styles = ("-", "--", "-.", ":")
    for i, (agent, (taus, p, lo, hi)) in enumerate(prof.items()):
        ax.plot(taus, p, ls=styles[i % len(styles)], marker=markers[i % len(markers)],
                color=colors[i], label=agent, ms=4)
        ax.fill_between(taus, lo, hi, color=colors[i], alpha=0.12)
    from matplotlib.ticker import MaxNLocator
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_xlabel("touch budget tau [touches]")
    ax.set_ylabel("fraction of episodes that succeed\nwithin tau touches")
    ax.set_ylim(0, 1.02)
    ax.set_title("Performance profile across tasks (95% stratified-bootstrap band)",
                 fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, ncol=2, loc="lower right")
    save_figure(fig, out / "performance_profile.png", pdf=True)
    files.append("performance_profile.png")
    return files
