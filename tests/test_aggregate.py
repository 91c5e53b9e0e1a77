"""rliable's aggregates across tasks: point estimates against their closed forms, the
intervals against a stratified bootstrap written here with numpy, the profile against a
count, and the same file for the same episodes."""

import csv

import numpy as np
import pytest

pytest.importorskip("rliable")

from baselines.jobs import aggregate as agg


def _episodes(rng, agents, tasks, runs):
    out = []
    for a, (p, lam) in agents.items():
        for t in tasks:
            for s in range(runs):
                out.append({"agent": a, "env": t, "seed": s,
                            "success": bool(rng.random() < p),
                            "touches": int(1 + rng.poisson(lam))})
    return out


TASKS = ["A", "B", "C"]


def test_point_estimates_are_the_closed_forms_and_intervals_a_stratified_bootstrap():
    rng = np.random.default_rng(0)
    eps = _episodes(rng, {"good": (0.9, 2.0), "bad": (0.5, 5.0)}, TASKS, 40)
    m = agg.score_matrices(eps, TASKS)
    assert m["good"]["success"].shape == (40, 3)
    rows = {(r["agent"], r["metric"]): r for r in agg.aggregates(m, reps=4000)}
    from scipy import stats
    for a in ("good", "bad"):
        s, t = m[a]["success"], m[a]["touches"]
        assert rows[a, "success_mean"]["estimate"] == pytest.approx(s.mean(0).mean(), abs=1e-4)
        assert rows[a, "success_optimality_gap"]["estimate"] == pytest.approx(
            1 - np.minimum(s, 1).mean(), abs=1e-4)
        assert rows[a, "touches_iqm"]["estimate"] == pytest.approx(
            stats.trim_mean(t.ravel(), 0.25), abs=1e-4)
        # The stratified bootstrap by hand: resample the runs within each task.
        brng = np.random.default_rng(1)
        n = t.shape[0]
        means = [np.mean([t[brng.integers(0, n, n), j].mean() for j in range(3)])
                 for _ in range(4000)]
        lo, hi = np.percentile(means, [2.5, 97.5])
        r = rows[a, "touches_mean"]
        width = hi - lo
        # Two bootstraps of 4000 resamples: their percentiles agree to a few % of the width.
        assert abs(r["ci95_low"] - lo) < 0.1 * width and abs(r["ci95_high"] - hi) < 0.1 * width
        assert r["ci95_low"] <= r["estimate"] <= r["ci95_high"]


def test_the_iqm_is_rliables_bit_for_bit():
    from rliable import metrics
    rng = np.random.default_rng(4)
    for shape in [(1, 1), (3, 1), (7, 4), (30, 4), (90, 4), (50, 3)]:
        for x in (rng.normal(size=shape), rng.integers(0, 11, shape).astype(float),
                  (rng.random(shape) < 0.6).astype(float)):
            assert agg.iqm(x) == metrics.aggregate_iqm(x)
    # And the middle half by a sort, the definition.
    x = rng.normal(size=(40, 3))
    assert agg.iqm(x) == pytest.approx(np.sort(x.ravel())[30:90].mean(), rel=1e-14)


def test_the_score_distribution_is_rliables_bit_for_bit():
    from rliable import library as rly
    rng = np.random.default_rng(5)
    thresholds = -np.arange(11) - 0.5
    for shape in [(1, 1), (3, 1), (7, 4), (30, 4), (50, 3)]:
        touches = rng.integers(0, 11, shape).astype(float)
        for x in (-touches, np.where(rng.random(shape) < 0.7, -touches, -np.inf),
                  rng.normal(size=shape) * 4):
            got = agg.score_distribution(x, thresholds)
            assert got.tobytes() == np.asarray(rly.score_distributions(x, thresholds)).tobytes()
    # And by the definition: a count per threshold.
    x = -rng.integers(0, 11, (20, 4)).astype(float)
    assert agg.score_distribution(x, np.array([-2.5]))[0] == (x > -2.5).sum() / 80


def test_profile_counts_successes_within_tau_touches():
    rng = np.random.default_rng(2)
    eps = _episodes(rng, {"x": (0.7, 3.0)}, TASKS, 25)
    m = agg.score_matrices(eps, TASKS)
    taus, p, lo, hi = agg.profiles(m, 12, reps=200)["x"]
    s, t = m["x"]["success"], m["x"]["touches"]
    for tau, v in zip(taus, p, strict=True):
        assert v == pytest.approx(np.mean((s > 0) & (t <= tau)))
    assert np.all(np.diff(p) >= 0) and np.all(lo <= p + 1e-12) and np.all(p <= hi + 1e-12)


def test_agents_missing_a_task_are_left_out_and_the_file_is_deterministic(tmp_path):
    rng = np.random.default_rng(3)
    eps = _episodes(rng, {"full": (0.8, 2.0)}, TASKS, 10)
    eps += _episodes(rng, {"part": (0.8, 2.0)}, TASKS[:2], 10)
    m = agg.score_matrices(eps, TASKS)
    assert list(m) == ["full"]
    pytest.importorskip("matplotlib")
    (tmp_path / "a").mkdir()
    files = agg.write(m, 10, tmp_path / "a")
    agg.write(m, 10, tmp_path)
    assert "aggregate.csv" in files and "performance_profile.png" in files
    assert (tmp_path / "a" / "aggregate.csv").read_text() == \
        (tmp_path / "aggregate.csv").read_text()
    assert tuple(next(csv.reader(open(tmp_path / "aggregate.csv")))) == agg.COLUMNS
    with pytest.raises(ValueError, match="success must be"):
        agg.score_matrices([{**eps[0], "success": "maybe"}], TASKS[:1])
