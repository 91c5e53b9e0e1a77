"""Expected information gain: the exact histogram form against the definition."""

import math

import gymnasium as gym
import numpy as np
import pytest

import nbt_envs
from nbt_envs.model.information import (
    InformationGain,
    null_matrix,
    outcome_matrix,
    reference_information_gain,
)
from nbt_envs.model.sensing import contact_log_likelihood, travel_range


@pytest.mark.parametrize("tactile", [True, False])
@pytest.mark.parametrize("env_id", nbt_envs.ENV_IDS)
def test_exact_ig_equals_the_definition_on_random_beliefs(env_id, tactile):
    env = gym.make(env_id, action_set="paper", grid_spacing=0.01, alpha=0.03, beta=0.1).unwrapped
    env.reset(seed=0)
    rng = np.random.default_rng(2)
    ig = InformationGain(env.inference, tactile=tactile)
    for _ in range(3):
        p = rng.gamma(0.3, 1.0, env.belief.shape)
        p[rng.random(p.shape) < 0.2] = 0.0
        p /= p.sum()
        with np.errstate(divide="ignore"):
            env.belief.assign(np.log(p), p.copy())
        got = ig.scores(env.belief)
        want = [reference_information_gain(env.inference, env.belief, a, tactile=tactile)
                for a in range(len(env.candidates))]
        np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-12)
        for a in range(len(env.candidates)):
            assert ig.per_outcome(a, env.belief).sum() == pytest.approx(got[a], rel=1e-9,
                                                                        abs=1e-12)


def test_exact_ig_on_the_generated_door_candidates():
    env = gym.make("nbt_envs/DoorHandle-v0", grid_spacing=0.01).unwrapped
    env.reset(seed=1)
    for tactile in (True, False):
        ig = InformationGain(env.inference, tactile=tactile)
        got = ig.scores(env.belief)
        for a in range(0, len(env.candidates), 7):
            want = reference_information_gain(env.inference, env.belief, a, tactile=tactile)
            assert got[a] == pytest.approx(want, rel=1e-9, abs=1e-12)


def _monte_carlo_ig(model, belief, a, n, rng):
    """The whole reading's IG by sampling: hypotheses from the belief, the first-contact
    step from the cell's window, the stop from Eq. 9 step by step, the reading class of a
    real contact from the belief's geometry (any class for a false positive), then Bayes'
    rule on the sampled outcome (:func:`reading_likelihood`) and its KL from the prior.
    Returns (mean, standard error) in bits."""
    from nbt_envs.model.information import reading_likelihood

    T = model.candidates[a].T
    mm = model.measurement
    F = int(model.tables.n_readings[a])
    p = belief.probabilities().reshape(-1)
    q_lo = travel_range(T)[0]
    W = model.step_weights(a)
    q = model.travel[a].reshape(-1).astype(int)
    cls = model.readings[a].reshape(-1).astype(int)
    cells = rng.choice(len(p), size=n, p=p)
    outcomes = []
    for c in cells:
        k = rng.choice(T + 1, p=W[q[c] - q_lo])
        o = T
        for step in range(T):                   # the detector, step by step (Eq. 9)
            fire = rng.random() < ((1 - mm.beta) if step >= k else mm.alpha)
            if fire:
                o = step
                break
        f = None if o == T else (cls[c] if k <= o else int(rng.integers(F)))
        outcomes.append((o, f))
    kl = {}
    for out in set(outcomes):
        lik = reading_likelihood(model, a, *out)
        post = p * lik / (p @ lik)
        nz = post > 0
        kl[out] = float((post[nz] * np.log2(post[nz] / p[nz])).sum())
    vals = np.array([kl[o] for o in outcomes])
    return vals.mean(), vals.std(ddof=1) / math.sqrt(n)


@pytest.mark.parametrize("env_id", nbt_envs.ENV_IDS)
def test_whole_reading_ig_agrees_with_a_monte_carlo_oracle(env_id):
    """Hypotheses drawn from the belief, readings from the belief's measurement model,
    Bayes' rule applied: the mean KL is the expected information gain, within 4 standard
    errors (n = 400 per candidate; a false failure has probability below 1e-4)."""
    env = gym.make(env_id, action_set="paper", grid_spacing=0.01, alpha=0.05,
                   beta=0.1).unwrapped
    env.reset(seed=3)
    rng = np.random.default_rng(5)
    ig = InformationGain(env.inference, tactile=True)
    got = ig.scores(env.belief)
    contact = InformationGain(env.inference).scores(env.belief)
    for a in range(len(env.candidates)):
        mean, se = _monte_carlo_ig(env.inference, env.belief, a, 400, rng)
        assert abs(mean - got[a]) <= 4 * se + 1e-9, (a, mean, se, got[a])
        # The reading adds to what the stop tells (the data processing inequality).
        assert got[a] >= contact[a] - 1e-9


def test_outcome_and_null_matrices_follow_eq_9():
    T, alpha, beta = 12, 0.05, 0.2
    M = outcome_matrix(T, alpha, beta)
    np.testing.assert_allclose(M.sum(axis=1), 1.0, atol=1e-14)
    N = null_matrix(T, alpha, beta)
    for k in range(T + 1):
        for j in range(T):
            # Silent at steps 0..j: a step before contact reads 0 with 1 - alpha, after with beta.
            want = math.prod((1 - alpha) if s < k else beta for s in range(j + 1))
            assert N[k, j] == pytest.approx(want, rel=1e-12)
            # ... which is the probability that the move does not stop by step j.
            assert N[k, j] == pytest.approx(1.0 - M[k, :j + 1].sum(), rel=1e-9, abs=1e-15)


def test_null_contact_model_probabilities_are_bayes_on_the_silent_prefix():
    env = gym.make("nbt_envs/MugCup-v0", action_set="paper", grid_spacing=0.01).unwrapped
    env.reset(seed=0)
    ig = InformationGain(env.inference)
    a = 0
    got = ig.null_model_probabilities(a, env.belief)
    p = env.belief.probabilities().reshape(env.n_models, -1)
    W = env.inference.step_weights(a)
    mm = env.inference.measurement
    q_lo = travel_range(env.candidates[a].T)[0]
    T = env.candidates[a].T
    for j in (1, 10, 25, T - 1):
        # One cell at a time: P(silent through j | cell) from the stepwise product.
        lik = np.zeros_like(p)
        for m in range(env.n_models):
            for c, q in enumerate(env.inference.travel[a][m]):
                w = W[int(q) - q_lo]
                lik[m, c] = sum(w[k] * math.exp(contact_log_likelihood(
                    np.array([k]), j, False, j + 1, mm.alpha, mm.beta)[0])
                    for k in range(T + 1) if w[k] > 0)
        post = (p * lik).sum(axis=1)
        np.testing.assert_allclose(got[j], post / post.sum(), rtol=1e-9)


def test_the_handle_action_moves_the_class_and_the_others_do_not():
    # Paper Fig. 11: under null contacts, P(cup) rises along the handle action only.
    env = gym.make("nbt_envs/MugCup-v0", action_set="paper").unwrapped
    env.reset(seed=0)
    ig = InformationGain(env.inference)
    handle, side, top = (ig.null_model_probabilities(a, env.belief)[:, 1] for a in range(3))
    assert handle[-1] > 0.55 and handle.max() > 0.6 and handle[0] == pytest.approx(0.5)
    # The side poke can graze the handle's end for extreme offsets at the end of its
    # travel: P(cup) moves by about 1% there.
    np.testing.assert_allclose(side, 0.5, atol=0.02)
    np.testing.assert_allclose(top, 0.5, atol=0.02)
    assert abs(handle[-1] - 0.5) > 5 * max(abs(side - 0.5).max(), abs(top - 0.5).max())
