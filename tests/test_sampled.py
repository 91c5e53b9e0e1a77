"""The sampled information of a touch's update: its readings against MuJoCo's, its
estimator against a plain Monte Carlo of the same definition."""

import math

import gymnasium as gym
import numpy as np
import pytest

from nbt_envs.model.belief import Belief
from nbt_envs.model.geometry import first_contact_points, first_contact_travel, signed_distance
from nbt_envs.model.information import InformationGain
from nbt_envs.model.sampled import SampledInformationGain
from nbt_envs.model.sensing import travel_range
from nbt_envs.world.hand import HandModel
from nbt_envs.world.sensors import Measurement


@pytest.mark.parametrize("env_id", ["nbt_envs/DoorHandle-v0", "nbt_envs/Screwdriver-v0",
                                    "nbt_envs/MugCup-v0"])
def test_first_contact_points_agree_with_mujoco(env_id):
    """MuJoCo as the oracle: noise-free touches at the true state; the predicted contact
    lies on the displaced object's surface, and MuJoCo's reported point on the plane of
    the predicted contact (within 1.5 mm) with the predicted normal (within 10 degrees)
    in at least 70% of the touches (here 83-100%: the misses are edges, where the two
    normals of a corner meet)."""
    env = gym.make(env_id, sigma_p=0.0, sigma_n=0.0, alpha=0.0, beta=0.0)
    base = env.unwrapped
    inf = base.inference
    hand = HandModel.shipped()
    agree = []
    for seed in range(10):
        _, info = env.reset(seed=seed)
        rng = np.random.default_rng(seed)
        for _ in range(3):
            a = int(rng.choice(np.flatnonzero(info["action_mask"])))
            x, m = base.true_position.copy(), base.true_model
            prims = inf.tables.prims[m]
            u, P, N = first_contact_points(prims, hand, inf.candidates[a], x[None])
            assert u[0] == first_contact_travel(prims, hand, inf.candidates[a], x[None])[0]
            if np.isfinite(u[0]):
                assert abs(signed_distance(prims, P - x)[0][0]) < 1e-9
                assert np.linalg.norm(N[0]) == pytest.approx(1.0)
            _, _, term, trunc, info = env.step(a)
            z = base.last_reading.measurement()
            if z.stopped and len(z.points) and np.isfinite(u[0]):
                angle = math.degrees(math.acos(np.clip(z.normals[0] @ N[0], -1.0, 1.0)))
                agree.append(angle < 10.0 and abs((z.points[0] - P[0]) @ N[0]) < 1.5e-3)
            if term or trunc:
                break
    assert len(agree) >= 20
    assert np.mean(agree) >= 0.7


def _plain_monte_carlo(model, belief, a, n, rng, hand):
    """The same expectation, sampled whole and scored by the update's numpy reference:
    a cell from the belief, its first-contact step from the cell's window, the stop from
    Eq. 9 step by step; a real contact reads its geometry's point and normal with the
    update's noise, a false positive flags nothing; the posterior by Bayes' rule with
    :meth:`InferenceModel.log_likelihood`, its KL from the belief. (mean, se) in bits, of
    the whole posterior and of its model marginal."""
    T = model.candidates[a].T
    mm = model.measurement
    p = belief.probs.reshape(-1)
    rows = model.table_row(a).astype(np.int64) - travel_range(T)[0]
    W = model.step_weights(a)
    cum = np.cumsum(p)
    n_pos = len(model.points)
    kls, kls_m = [], []
    pm = p.reshape(model.n_models, -1).sum(axis=1)
    for _ in range(n):
        c = min(int(np.searchsorted(cum, rng.random() * cum[-1], side="right")), len(p) - 1)
        k = int(np.searchsorted(np.cumsum(W[rows[c]]), rng.random(), side="right"))
        fired = [(rng.random() < mm.alpha) if j < k else (rng.random() >= mm.beta)
                 for j in range(T)]
        o = fired.index(True) if any(fired) else T
        if o == T:
            z = Measurement(T - 1, False, np.zeros((0, 3)), np.zeros((0, 3)))
        elif o < k:
            z = Measurement(o, True, np.zeros((0, 3)), np.zeros((0, 3)))
        else:
            _, P, N = first_contact_points(model.tables.prims[c // n_pos], hand,
                                           model.candidates[a], model.points[c % n_pos][None])
            zn = N[0] + rng.normal(0.0, mm.sigma_n, 3)
            z = Measurement(o, True, P + rng.normal(0.0, mm.sigma_p, (1, 3)),
                            (zn / np.linalg.norm(zn))[None])
        ll = model.log_likelihood(a, z).reshape(-1)
        w = np.where(p > 0, p * np.exp(ll - ll[p > 0].max()), 0.0)
        post = w / w.sum()
        on = post > 0
        kls.append(float(np.sum(post[on] * np.log2(post[on] / p[on]))))
        qm = post.reshape(model.n_models, -1).sum(axis=1)
        kls_m.append(float(np.sum(np.where(qm > 0, qm * np.log2(qm / pm), 0.0))))
    return [(x.mean(), x.std(ddof=1) / math.sqrt(n)) for x in (np.array(kls), np.array(kls_m))]


@pytest.mark.parametrize("env_id,touches", [("nbt_envs/DoorHandle-v0", 1),
                                            ("nbt_envs/MugCup-v0", 2)])
def test_estimate_equals_a_plain_monte_carlo_of_the_update(env_id, touches):
    """The stratified estimate (exact false positives and end, sampled real contacts,
    the compiled tactile factor) and a plain Monte Carlo over every outcome scored by the
    numpy reference of the update agree within 4 combined standard errors."""
    env = gym.make(env_id, grid_spacing=0.005).unwrapped
    env.reset(seed=3)
    for a in range(touches):
        env.step(int(np.flatnonzero(env.action_masks())[a]))
    model = env.inference
    belief = Belief(env.belief.axes, env.belief.shape[0], env.belief.log)
    ig = InformationGain(model).scores(belief)
    a = int(np.argmax(np.where(env.action_masks(), ig, -1)))
    S = SampledInformationGain(model)
    got, se, got_m, se_m = S.estimate(belief, a, samples=200, rng=np.random.default_rng(1),
                                      model=True)
    assert S.estimate(belief, a, samples=200, rng=np.random.default_rng(1)) == (got, se)
    (want, se_want), (want_m, se_want_m) = _plain_monte_carlo(
        model, belief, a, 300, np.random.default_rng(2), S.hand)
    assert se > 0 and se_want > 0
    assert abs(got - want) <= 4 * math.hypot(se, se_want), (got, se, want, se_want)
    if model.n_models > 1:
        assert se_m > 0 and 0 < got_m < got
        assert abs(got_m - want_m) <= 4 * math.hypot(se_m, se_want_m), (got_m, want_m)
    else:
        assert abs(got_m) < 1e-12 and abs(want_m) < 1e-12
    # The stop alone carries at most what the update delivers (up to sampling).
    assert got >= ig[a] - 4 * se


def test_estimate_is_deterministic_and_validates():
    env = gym.make("nbt_envs/DoorHandle-v0", grid_spacing=0.005).unwrapped
    env.reset(seed=0)
    S = SampledInformationGain(env.inference)
    one = S.estimate(env.belief, 0, samples=8, rng=np.random.default_rng(5))
    assert one == S.estimate(env.belief, 0, samples=8, rng=np.random.default_rng(5))
    with pytest.raises(ValueError, match="a must be a candidate index"):
        S.estimate(env.belief, len(env.candidates))
    with pytest.raises(ValueError, match="samples"):
        S.estimate(env.belief, 0, samples=1)
    with pytest.raises(ValueError, match="rng must be"):
        S.estimate(env.belief, 0, rng=3)
    with pytest.raises(ValueError, match="belief must have"):
        S.estimate(np.ones(4), 0)
    with pytest.raises(ValueError, match="model must be"):
        SampledInformationGain(env)
    with pytest.raises(ValueError, match="hand must be"):
        SampledInformationGain(env.inference, hand="shipped")


def test_posterior_kl_kernel_equals_its_definition():
    from nbt_envs.model._kernels import posterior_kl
    from nbt_envs.model.sampled import _kl

    rng = np.random.default_rng(4)
    n, Q = 3000, 40
    floor = math.exp(-12.0)
    for _ in range(5):
        p = rng.gamma(0.3, 1.0, n)
        p[rng.random(n) < 0.2] = 0.0
        p /= p.sum()
        q = rng.integers(0, Q, n)
        a_col, b_col = rng.random(Q), rng.random(Q) * 0.01
        a_col[rng.random(Q) < 0.3] = 0.0
        R = np.where(rng.random(n) < 0.7, floor, rng.random(n) * 3)
        zm = np.empty(2)
        got = posterior_kl(p, q, a_col, b_col, R, floor, floor, np.arange(n) % 2, zm)
        assert zm.sum() == pytest.approx(p @ (a_col[q] * R + b_col[q] * floor))
        assert zm[1] == pytest.approx(p[1::2] @ (a_col[q] * R + b_col[q] * floor)[1::2])
        assert got == pytest.approx(_kl(p, a_col[q] * R + b_col[q] * floor), rel=1e-9,
                                    abs=1e-12)
    none = np.zeros(Q)
    assert posterior_kl(p, q, none, none, R, floor, floor, np.zeros(n, dtype=np.int64),
                        zm) == 0.0
