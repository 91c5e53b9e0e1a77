"""Episode metrics and their summary against hand-computed values; the belief features
against the belief's own statistics, computed directly."""

import math

import gymnasium as gym
import numpy as np
import pytest

from nbt_envs.envs.metrics import EpisodeMetrics, bootstrap_ci, summarize
from nbt_envs.envs.wrappers import BeliefFeatures


def _episode(seed, touches, success, error, radius=None):
    return EpisodeMetrics(env="e", agent="a", seed=seed, touches=touches, steps=touches,
                          terminated=success, success=success, error_mm=error,
                          position_std_mm=1.0, model_correct=True, radius_error_mm=radius,
                          path_length_m=0.1 * touches, entropy_bits=[10.0, 5.0],
                          ig_bits=[5.0] * touches, decision_ms=[2.0, 4.0])


def test_summarize_gives_the_hand_computed_means_and_medians():
    eps = [_episode(0, 1, True, 2.0), _episode(1, 2, False, 4.0), _episode(2, 6, True, 9.0)]
    rows = {r["metric"]: r for r in summarize(eps)}
    assert rows["touches"]["mean"] == pytest.approx(3.0) and rows["touches"]["median"] == 2.0
    assert rows["success"]["mean"] == pytest.approx(2 / 3)
    assert rows["error_mm"]["mean"] == pytest.approx(5.0) and rows["error_mm"]["median"] == 4.0
    assert rows["path_length_m"]["mean"] == pytest.approx(0.3)
    assert rows["decision_ms_mean"]["mean"] == pytest.approx(3.0)
    assert "radius_error_mm" not in rows             # no episode has a radius
    assert all(r["n"] == 3 for r in rows.values())
    row = eps[1].row()
    assert row["entropy_bits_final"] == 5.0 and row["ig_bits_mean"] == 5.0
    assert row["decision_ms_mean"] == 3.0


def test_bootstrap_interval_of_small_samples_by_hand():
    assert bootstrap_ci([3.0, 3.0, 3.0]) == (3.0, 3.0)          # constant: a point
    assert all(math.isnan(v) for v in bootstrap_ci([1.0]))       # one value: undefined
    # Two values: the resampled means are 0, 0.5, 1 with probabilities 1/4, 1/2, 1/4,
    # so the 2.5% and 97.5% quantiles are the extremes.
    assert bootstrap_ci([0.0, 1.0]) == (0.0, 1.0)


def test_bootstrap_interval_of_a_proportion_matches_the_normal_approximation():
    # n = 400 Bernoulli(0.3): the 95% interval is mean +/- 1.96 sqrt(p (1 - p) / n) up to
    # the bootstrap's own Monte-Carlo error (2000 resamples: a few % of the half-width).
    rng = np.random.default_rng(4)
    x = (rng.random(400) < 0.3).astype(float)
    lo, hi = bootstrap_ci(x, seed=1)
    p = x.mean()
    half = 1.96 * math.sqrt(p * (1 - p) / len(x))
    assert lo == pytest.approx(p - half, abs=0.15 * half)
    assert hi == pytest.approx(p + half, abs=0.15 * half)


@pytest.mark.parametrize("env_id", ["nbt_envs/DoorHandle-v0", "nbt_envs/MugCup-v0"])
def test_belief_features_are_the_belief_statistics(env_id):
    env = BeliefFeatures(gym.make(env_id, action_set="paper"))
    obs, _ = env.reset(seed=2)
    base = env.unwrapped
    for a in (0, 2):
        obs, *_ = env.step(a)
    p = base.belief.probabilities()
    pos = p.sum(axis=0)
    axes = base.inference.axes
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), -1)
    mean = np.einsum("xyzi,xyz->i", grid, pos)
    dev = grid - mean
    cov = np.einsum("xyzi,xyzj,xyz->ij", dev, dev, pos)
    live = p > 0
    entropy = -(p[live] * np.log2(p[live])).sum()
    half = np.array(base.spec_task.half_width)
    want = np.concatenate([mean / half, (cov / np.outer(half, half))[np.triu_indices(3)],
                           [entropy / math.log2(p.size)], p.reshape(len(p), -1).sum(axis=1),
                           [base.steps / base.max_touches]])
    np.testing.assert_allclose(obs, np.clip(want, env.observation_space.low,
                                            env.observation_space.high), atol=1e-6)
    assert env.observation_space.contains(obs)
