"""The planner: NBT's choice at depth 1, and its lookahead values equal to a brute-force
expectation over every outcome of two touches (plain numpy Bayes' rule on the reference
likelihood, the env's own stopping rule, the candidates re-aimed as the env re-aims them)."""

import math

import gymnasium as gym
import numpy as np
import pytest

import nbt_envs
from baselines.agents import make_agent
from baselines.agents.nbt import NBTAgent
from baselines.agents.planning import PlannerAgent
from nbt_envs.envs.metrics import run_episode
from nbt_envs.model.belief import Belief
from nbt_envs.model.information import reading_likelihood, reference_information_gain


@pytest.mark.parametrize("env_id", ["nbt_envs/DoorHandle-v0", "nbt_envs/MugCup-v0"])
def test_depth_one_is_nbts_choice(env_id):
    env = gym.make(env_id, gamma=0.5)
    base = env.unwrapped
    # The planner plans on the contact alone: at depth 1 it is NBT on the stop alone.
    planner, nbt = PlannerAgent(env, depth=1), NBTAgent(env, tactile=False)
    rng = np.random.default_rng(0)
    checked = 0
    for seed in range(3):
        env.reset(seed=seed)
        for _ in range(3):
            a = planner.act()
            assert a == nbt.act()
            checked += 1
            # Walk on by a random feasible touch, so the beliefs differ from NBT's path.
            _, _, term, trunc, _ = env.step(int(rng.choice(np.flatnonzero(base.action_masks()))))
            if term or trunc:
                break
    assert checked >= 6


def _bits(env, b: Belief) -> float:
    # What the stopping rule still wants, from the belief's own moments (planner docstring).
    tr = float(np.trace(b.covariance()))
    thr2 = env.threshold ** 2
    pos = 1.5 * math.log2(tr / thr2) if tr > thr2 else 0.0
    conf = env.model_confidence(b)
    return pos + (-math.log2(conf) if conf < env.model_threshold else 0.0)


def _posteriors(env, b: Belief, a: int):
    """(P(o), posterior Belief) for every outcome o of candidate a with P(o) > 0."""
    model = env.inference
    T = model.candidates[a].T
    out = []
    for o in range(T + 1):
        like = reading_likelihood(model, a, o, None).reshape(b.shape)
        w = b.probs * like
        po = float(w.sum())
        if po > 0:
            with np.errstate(divide="ignore"):
                out.append((po, Belief(model.axes, model.n_models, np.log(w / po))))
    return out


def _brute_force(env, planner, root: Belief) -> dict:
    model = env.inference
    K = len(model.candidates)
    values = {}
    for a in planner._root_set:
        q = 1.0
        for po, b1 in _posteriors(env, root, a):
            if env.resolves(b1):
                continue
            model.reaim(b1)                        # the env re-aims at the posterior
            mask = model.masks(b1)
            second = [c for c in planner._second_set if mask[c]]
            if not second:
                v = 1.0 + max(1.0, _bits(env, b1) / planner_root_rate(env, root))
            else:
                rate = max(reference_information_gain(model, b1, c) for c in second)
                v = math.inf
                for c in second:
                    qc = 1.0
                    for po2, b2 in _posteriors(env, b1, c):
                        if not env.resolves(b2):
                            qc += po2 * max(1.0, _bits(env, b2) / rate)
                    v = min(v, qc)
            q += po * v
            model.reaim(root)
        values[a] = q
    assert K >= len(values)
    return values


def planner_root_rate(env, root):
    m = env.action_masks()
    return max(reference_information_gain(env.inference, root, c)
               for c in range(len(env.candidates)) if m[c])


@pytest.mark.parametrize("env_id", ["nbt_envs/DoorHandle-v0", pytest.param(
    "nbt_envs/MugCup-v0", marks=pytest.mark.slow)])       # the mug: 27 s more, slow
def test_lookahead_values_equal_a_brute_force_expectation(env_id):
    # A small belief: 24 cells (of both models on the mug) around the nominal pose, the
    # paper's three candidates, every outcome expanded.
    env = gym.make(env_id, action_set="paper", grid_spacing=0.005).unwrapped
    env.reset(seed=0)
    model = env.inference
    rng = np.random.default_rng(3)
    n = [len(a) for a in model.axes]
    probs = np.zeros(model.shape)
    c = [k // 2 for k in n]
    for _ in range(24):
        m = int(rng.integers(model.n_models))
        i, j, k = (int(ci + rng.integers(-3, 4)) for ci in c)
        probs[m, i, j, k] += rng.random()
    env.reset(seed=0, options={"prior": {"kind": "array", "probabilities": probs}})
    assert not env.resolves(env.belief)
    planner = PlannerAgent(env, width=3, second_width=3, outcomes=10_000, outcome_mass=1.0)
    got = planner.lookahead_values()
    want = _brute_force(env, planner, env.belief)
    assert set(got) == set(want) and len(got) >= 2
    for a in got:
        assert got[a] == pytest.approx(want[a], rel=1e-7), (a, got, want)
    # And the choice is their argmin.
    assert planner.act() == min(got, key=lambda a: (got[a], -planner.scores()[a], a))


def test_on_the_last_touch_it_maximises_the_chance_of_resolving():
    env = gym.make("nbt_envs/DoorHandle-v0", action_set="paper", max_touches=1).unwrapped
    env.reset(seed=0)
    planner = PlannerAgent(env, width=3)
    got = planner.lookahead_values()
    for a, v in got.items():
        p_res = sum(po for po, b1 in _posteriors(env, env.belief, a) if env.resolves(b1))
        assert -v == pytest.approx(p_res, abs=1e-9)


def test_the_planner_runs_every_task_and_is_deterministic():
    for env_id in nbt_envs.ENV_IDS:
        env = gym.make(env_id, action_set="paper", max_touches=3)
        a = run_episode(env, make_agent("planner", env, seed=0), seed=2)
        b = run_episode(env, make_agent("planner", env, seed=0), seed=2)
        assert (a.entropy_bits, a.ig_bits, a.error_mm) == (b.entropy_bits, b.ig_bits, b.error_mm)
        assert 1 <= a.steps <= 3


def test_bad_planner_arguments():
    env = gym.make("nbt_envs/DoorHandle-v0", action_set="paper")
    for kw, match in (({"depth": 3}, "depth"), ({"depth": True}, "depth"),
                      ({"width": 0}, "width"), ({"width": 4}, "width"),
                      ({"outcomes": 0}, "outcomes"), ({"outcome_mass": 0.0}, "outcome_mass"),
                      ({"outcome_mass": "1"}, "outcome_mass"),
                      ({"second_width": 9}, "second_width")):
        with pytest.raises(ValueError, match=match):
            PlannerAgent(env, **kw)
    with pytest.raises(ValueError, match="nbt_envs task"):
        PlannerAgent(gym.make("CartPole-v1"))
