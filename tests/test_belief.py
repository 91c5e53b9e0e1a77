"""Histogram filter and the binary-contact likelihood against brute-force loops."""

import math

import numpy as np
import pytest

from nbt_envs.model.belief import Belief
from nbt_envs.model.sensing import contact_log_likelihood
from nbt_envs.world.sensors import SensorNoise


def brute_likelihood(k, stop, stopped, T, alpha, beta):
    """Eq. 9 step by step: product over the detector's readings along the action."""
    noise = SensorNoise(alpha=alpha, beta=beta)
    p = 1.0
    last = stop if stopped else T - 1
    for j in range(last + 1):
        reading = stopped and j == stop
        p *= noise.likelihood_contact(reading, contact=j >= k)
    return p


@pytest.mark.parametrize("alpha, beta", [(0.0, 0.0), (0.05, 0.0), (0.0, 0.2), (0.03, 0.1)])
def test_contact_likelihood_matches_the_stepwise_product(alpha, beta):
    T = 12
    for k in range(T + 3):
        for stop in range(T):
            for stopped in (True, False):
                got = contact_log_likelihood(np.array([k]), stop, stopped, T, alpha, beta)[0]
                want = brute_likelihood(k, stop, stopped, T, alpha, beta)
                assert math.exp(got) == pytest.approx(want, rel=1e-12, abs=0.0)


def _random_belief(rng, n_models=2):
    axes = [np.linspace(-0.01, 0.01, n) for n in (4, 3, 5)]
    return Belief(axes, n_models, log_prior=rng.normal(0, 1, (n_models, 4, 3, 5)))


def test_update_matches_a_brute_force_loop_over_cells():
    rng = np.random.default_rng(0)
    b = _random_belief(rng)
    prior = b.probabilities()
    T, alpha, beta = 10, 0.04, 0.15
    k = rng.integers(0, T + 2, b.shape)
    b.update(contact_log_likelihood(k, 6, True, T, alpha, beta))
    post = np.zeros(b.shape)
    for idx in np.ndindex(*b.shape):
        post[idx] = prior[idx] * brute_likelihood(k[idx], 6, True, T, alpha, beta)
    post /= post.sum()
    np.testing.assert_allclose(b.probabilities(), post, rtol=1e-12, atol=1e-15)


def test_model_probability_equals_the_recursive_bayes_form():
    # Eq. 17: p(M | z) = p(z | M) p(M) / sum_M ..., with p(z | M) from Eq. 18.
    rng = np.random.default_rng(1)
    b = _random_belief(rng, n_models=3)
    T = 8
    for _ in range(4):
        prior = b.probabilities()
        pm = prior.reshape(3, -1).sum(axis=1)
        k = rng.integers(0, T + 1, b.shape)
        stop, stopped = int(rng.integers(T)), bool(rng.random() < 0.7)
        like = np.exp(contact_log_likelihood(k, stop, stopped, T, 0.05, 0.1))
        data_like = np.array([(like[m] * prior[m]).sum() / pm[m] for m in range(3)])
        recursive = data_like * pm / (data_like * pm).sum()
        b.update(np.log(like))
        np.testing.assert_allclose(b.model_probabilities(), recursive, rtol=1e-12)


def test_long_contradictory_sequences_never_underflow():
    rng = np.random.default_rng(2)
    b = _random_belief(rng)
    T = 20
    k = rng.integers(0, T + 1, b.shape)
    for i in range(3000):
        # Alternate readings that each cell finds very unlikely.
        b.update(contact_log_likelihood(k, 0 if i % 2 else T - 1, bool(i % 2), T, 1e-6, 1e-6))
        p = b.probabilities()
        assert np.all(np.isfinite(p)) and p.sum() == pytest.approx(1.0) and p.max() > 0


def test_impossible_readings_raise_instead_of_emptying_the_belief():
    b = Belief([np.arange(3.0)] * 3)
    k = np.full(b.shape, 5)                       # no hypothesis touches before step 5
    with pytest.raises(ValueError, match="no mass left"):
        b.update(contact_log_likelihood(k, 2, True, 10, 0.0, 0.0))
    assert b.probabilities().sum() == pytest.approx(1.0)   # unchanged


def test_statistics_against_direct_sums():
    rng = np.random.default_rng(3)
    b = _random_belief(rng)
    p = b.probabilities()
    pts, w = [], []
    for idx in np.ndindex(*b.shape):
        pts.append([b.axes[i][idx[i + 1]] for i in range(3)])
        w.append(p[idx])
    pts, w = np.array(pts), np.array(w)
    mean = w @ pts
    np.testing.assert_allclose(b.mean(), mean, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(b.covariance(), ((pts - mean).T * w) @ (pts - mean), rtol=1e-10,
                               atol=1e-18)
    assert b.entropy_bits() == pytest.approx(-(w * np.log2(w)).sum(), rel=1e-12)
    assert Belief([np.arange(4.0)] * 3, 2).entropy_bits() == pytest.approx(math.log2(128))
    m, x = b.map()
    assert p[(m, *(np.searchsorted(b.axes[i], x[i]) for i in range(3)))] == p.max()


@pytest.mark.parametrize("kwargs, match", [
    ({"axes": [np.arange(3.0)] * 2}, "three 1-D coordinate arrays"),
    ({"axes": [np.arange(3.0), np.array([0.0, 0.0]), np.arange(2.0)]}, "axes\\[1\\] must be"),
    ({"axes": [np.arange(3.0)] * 3, "n_models": 0}, "n_models must be an integer >= 1"),
    ({"axes": [np.arange(3.0)] * 3, "log_prior": np.zeros((1, 2, 3, 3))}, "log_prior must have shape"),
])
def test_bad_belief_arguments_raise(kwargs, match):
    with pytest.raises(ValueError, match=match):
        Belief(**kwargs)


def test_bad_likelihood_arguments_raise():
    k = np.zeros(3)
    with pytest.raises(ValueError, match="stop_index must be an integer in \\[0, 9\\]"):
        contact_log_likelihood(k, 10, True, 10, 0.1, 0.1)
    with pytest.raises(ValueError, match="T \\(number of steps\\) must be an integer >= 2"):
        contact_log_likelihood(k, 0, True, 1, 0.1, 0.1)
    with pytest.raises(ValueError, match="alpha must be in \\[0, 1\\)"):
        contact_log_likelihood(k, 0, True, 10, 1.0, 0.1)
    b = Belief([np.arange(2.0)] * 3)
    with pytest.raises(ValueError, match="log_likelihood must have shape"):
        b.update(np.zeros(3))
    with pytest.raises(ValueError, match="must not contain NaN"):
        b.update(np.full(b.shape, np.nan))


@pytest.mark.parametrize("spread", [0.0, 0.3, 0.8, 1.7])
def test_cell_likelihood_is_the_average_of_the_point_likelihood_over_the_cell(spread):
    # Oracle: average the point likelihood over many points spread uniformly in the cell.
    from nbt_envs.model.sensing import cell_contact_log_likelihood
    T, alpha, beta = 10, 0.03, 0.1
    rng = np.random.default_rng(5)
    u = np.concatenate([rng.uniform(-2, T + 1, 40), [np.inf]])
    v = np.linspace(-1, 1, 20001)
    for stop in (0, 3, T - 1):
        for stopped in (True, False):
            got = np.exp(cell_contact_log_likelihood(u, spread, stop, stopped, T, alpha, beta))
            for ui, g in zip(u, got, strict=True):
                pts = ui + spread * v
                k = np.where(pts <= 0, 0, np.where(pts > T - 1, T, np.ceil(pts - 1e-9)))
                want = np.mean(np.exp(contact_log_likelihood(k.astype(int), stop, stopped, T,
                                                             alpha, beta)))
                assert g == pytest.approx(want, rel=2e-3, abs=1e-12)


def test_diffusion_spreads_a_point_mass_by_its_closed_form_variance():
    # Eq. 1 on the grid: a share p to each neighbour per axis adds 2 p h^2 of variance
    # per axis and conserves the mass; a mass at the edge is reflected, not lost.
    from nbt_envs.model.belief import diffusion_share
    h = 0.0025
    axes = [np.arange(-5, 6) * h] * 3
    prior = np.full((1, 11, 11, 11), -np.inf)
    prior[0, 5, 5, 5] = 0.0
    b = Belief(axes, 1, prior)
    shares = [0.02, 0.1, 0.0]
    b.diffuse(shares)
    var = np.diag(b.covariance())
    np.testing.assert_allclose(var, [2 * s * h ** 2 for s in shares], rtol=1e-9, atol=1e-18)
    assert b.probabilities().sum() == pytest.approx(1.0, abs=1e-12)
    edge = np.full((1, 11, 11, 11), -np.inf)
    edge[0, 0, 5, 5] = 0.0
    e = Belief(axes, 1, edge)
    e.diffuse([0.1, 0.0, 0.0])
    assert e.probabilities()[0, 0, 5, 5] == pytest.approx(0.9)     # 0.1 came back
    assert e.probabilities()[0, 1, 5, 5] == pytest.approx(0.1)
    # A Gaussian displacement of sigma carries sigma / (h sqrt(2 pi)) into a neighbour.
    rng = np.random.default_rng(0)
    sigma = 0.0004
    x = rng.uniform(0, h, 200_000) + rng.normal(0, sigma, 200_000)
    moved = np.mean(x > h)
    se = math.sqrt(moved * (1 - moved) / len(x))
    assert abs(moved - diffusion_share(sigma, h)) < 4 * se + 2e-3
    with pytest.raises(ValueError, match="steps"):
        b.diffuse([0.5, 0, 0])
