"""Agents: the NBT choice is Eq. 12 over the exact IG; every agent runs every task."""

import gymnasium as gym
import numpy as np
import pytest

import nbt_envs
from baselines.agents.nbt import NBTAgent
from baselines.agents.simple import RandomAgent, ScriptedAgent
from nbt_envs.envs.metrics import run_episode
from nbt_envs.model.information import reference_information_gain


@pytest.mark.parametrize("env_id", nbt_envs.ENV_IDS)
@pytest.mark.parametrize("Agent", [NBTAgent, RandomAgent, ScriptedAgent])
def test_each_agent_runs_an_episode_on_each_task(env_id, Agent):
    env = gym.make(env_id, action_set="paper", max_touches=4)
    m = run_episode(env, Agent(env, seed=0), seed=5)
    assert 1 <= m.steps <= 4 and len(m.entropy_bits) == m.steps + 1
    assert np.all(np.isfinite(m.ig_bits)) and m.error_mm >= 0


def test_nbt_picks_the_best_unmasked_value_and_reports_the_scores():
    env = gym.make("nbt_envs/DoorHandle-v0", grid_spacing=0.01, gamma=2.0).unwrapped
    env.reset(seed=1)
    agent = NBTAgent(env, reading="whole")
    a = agent.act()
    s = agent.scores()
    assert s.shape == (len(env.candidates),) and np.all(s >= 0)
    value = np.where(env.action_masks(), s - 2.0 * env.costs, -np.inf)
    assert a == int(np.argmax(value))
    assert agent.tactile
    for k in (a, int(np.argmin(np.where(env.action_masks(), s, np.inf)))):
        assert s[k] == pytest.approx(reference_information_gain(env.inference, env.belief, k,
                                                                tactile=True),
                                     rel=1e-9, abs=1e-12)


def test_nbt_scores_the_tasks_reading_unless_told():
    import dataclasses

    from baselines.agents import make_agent
    from nbt_envs.envs import task

    for env_id, whole in (("nbt_envs/MugCup-v0", True), ("nbt_envs/Screwdriver-v0", False)):
        env = gym.make(env_id, action_set="paper")
        assert env.unwrapped.spec_task.nbt_reading == "update"
        assert (env.unwrapped.spec_task.exact_reading == "whole") is whole
        assert NBTAgent(env).reading == "update"
        assert NBTAgent(env, tactile=not whole).tactile is not whole
        assert make_agent("nbt", env, reading="contact").tactile is False
        assert make_agent("nbt", env, reading="whole").reading == "whole"
        assert make_agent("nbt", env).reading == "update"
    with pytest.raises(ValueError, match="tactile must be True, False or None"):
        NBTAgent(env, tactile="yes")
    with pytest.raises(ValueError, match="reading must be one of"):
        make_agent("nbt", env, reading="both")
    spec = task.get("MugCup-v0")
    with pytest.raises(ValueError, match="nbt_reading must be one of"):
        dataclasses.replace(spec, nbt_reading="tactile")
    with pytest.raises(ValueError, match="exact_reading must be one of"):
        dataclasses.replace(spec, exact_reading="update")


def test_nbt_localizes_the_door_handle_within_the_budget():
    env = gym.make("nbt_envs/DoorHandle-v0")
    agent = NBTAgent(env)
    results = [run_episode(env, agent, seed) for seed in range(5)]
    assert all(r.terminated for r in results)
    assert np.median([r.touches for r in results]) <= 4
    # NBT ends within the door's 5 mm in 49 of 50 seeds (README): one of five beyond it
    # is within that rate (seed 0 ends at 5.2 mm).
    assert sum(r.error_mm <= 5.0 for r in results) >= 4
    assert np.median([r.error_mm for r in results]) <= 2.5


def test_bad_agent_arguments():
    env = gym.make("nbt_envs/DoorHandle-v0", action_set="paper")
    with pytest.raises(ValueError, match="gamma"):
        NBTAgent(env, gamma=-1.0)
    with pytest.raises(ValueError, match="nbt_envs task"):
        NBTAgent(gym.make("CartPole-v1"))


def test_scripted_agent_follows_its_probe_sequence():
    env = gym.make("nbt_envs/DoorHandle-v0").unwrapped
    env.reset(seed=0)
    agent = ScriptedAgent(env)
    for want in nbt_envs.envs.task.get("door_handle").probes:
        a = agent.act()
        w = np.asarray(want, float) / np.linalg.norm(want)
        allowed = np.flatnonzero(env.action_masks())
        best = max(env.candidates[i].direction @ w for i in allowed)
        assert env.candidates[a].direction @ w == pytest.approx(best)
    agent.reset()
    assert agent.touch == 0


@pytest.mark.parametrize("algo", ["ppo", "dqn", "maskable_ppo", "recurrent_ppo", "qrdqn"])
def test_a_short_training_saves_a_model_that_loads_and_evaluates(algo, tmp_path):
    pytest.importorskip("sb3_contrib")
    from baselines.agents.learned import RLAgent
    from baselines.jobs.train import train
    res = train(algo, "nbt_envs/DoorHandle-v0", 200, 0, tmp_path, progress=False,
                action_set="paper", max_touches=3, validation_episodes=2, evaluations=2)
    assert (tmp_path / "model.zip").is_file() and (tmp_path / "learning_curve.csv").is_file()
    assert res["curve"] and all(c["touches"] <= 3 for c in res["curve"])
    env = gym.make("nbt_envs/DoorHandle-v0", action_set="paper", max_touches=3)
    agent = RLAgent(env, algo, tmp_path / "model.zip")
    m = run_episode(env, agent, seed=0)
    assert 1 <= m.steps <= 3
    with pytest.raises(ValueError, match="another task"):
        RLAgent(gym.make("nbt_envs/MugCup-v0", action_set="generated"), algo,
                tmp_path / "model.zip")


@pytest.mark.parametrize("algo", ["sac", pytest.param("tqc", marks=pytest.mark.slow),
                                  pytest.param("crossq", marks=pytest.mark.slow)])
def test_a_continuous_learner_trains_on_the_box_and_loads_weights_only(algo, tmp_path):
    # SAC, TQC and CrossQ learn on the continuous touches (make_env makes the env so); the
    # weights-only loader acts as Stable-Baselines3's own loader does.
    pytest.importorskip("sb3_contrib")
    from baselines.agents.learned import RLAgent
    from baselines.jobs.train import make_env, train
    res = train(algo, "nbt_envs/DoorHandle-v0", 120, 0, tmp_path, progress=False,
                max_touches=3, validation_episodes=2, evaluations=2)
    assert res["record"]["env_kwargs"] == {"max_touches": 3, "continuous": True}
    assert res["curve"] and all(c["touches"] <= 3 for c in res["curve"])
    assert make_env(algo, "DoorHandle-v0").action_space.shape == (5,)
    env = gym.make("nbt_envs/DoorHandle-v0", continuous=True, max_touches=3)
    mine, theirs = (RLAgent(env, algo, tmp_path / "model.zip", trusted=t) for t in (0, 1))
    obs, info = env.reset(seed=1)
    for _ in range(3):
        a = mine.act(obs, info)
        assert a.dtype == np.float32 and a.shape == (5,) and env.action_space.contains(a)
        np.testing.assert_array_equal(a, theirs.act(obs, info))
        obs, _, term, trunc, info = env.step(a)
        if term or trunc:
            break
    m = run_episode(env, mine, seed=0)
    assert 1 <= m.steps <= 3
    with pytest.raises(ValueError, match="continuous=True, got one with continuous=False"):
        RLAgent(gym.make("nbt_envs/DoorHandle-v0"), algo, tmp_path / "model.zip")
    with pytest.raises(ValueError, match="acts on the continuous touches, got continuous=False"):
        make_env(algo, "DoorHandle-v0", continuous=False)
    with pytest.raises(ValueError, match="acts on the discrete touches, got continuous=True"):
        make_env("ppo", "DoorHandle-v0", continuous=True)


def test_training_record_and_plateau_verdicts(tmp_path):
    pytest.importorskip("sb3_contrib")
    import json

    from baselines.jobs.train import config, plateau, train, verdict
    from baselines.zoo import TRAINER_KEYS
    train("ppo", "nbt_envs/DoorHandle-v0", 200, 0, tmp_path, progress=False,
          action_set="paper", max_touches=3, validation_episodes=2, evaluations=2)
    rec = json.loads((tmp_path / "training.json").read_text())
    want = {k: v for k, v in config("ppo", "DoorHandle-v0").items() if k not in TRAINER_KEYS}
    assert rec["steps"] == 200 and rec["algo"] == "ppo" and rec["hyperparameters"] == want

    rng = np.random.default_rng(0)
    t = np.arange(1, 4001) * 10
    flat = [{"timesteps": int(s), "reward": 12 + rng.normal(0, 1)} for s in t]
    rising = [{"timesteps": int(s), "reward": 8 + s / 10_000 + rng.normal(0, 1)} for s in t]
    noisy = [{"timesteps": int(s), "reward": 12 + rng.normal(0, 20)} for s in t]
    falling = [{"timesteps": int(s), "reward": 12 - s / 10_000 + rng.normal(0, 1)} for s in t]
    p = plateau(flat)
    assert p["flat"] and not p["still_improving"] and p["episodes"] == [800, 800]
    # The difference is the direct difference of the two windows' means.
    r = np.array([c["reward"] for c in flat])
    assert p["difference"] == pytest.approx(r[3200:].mean() - r[2400:3200].mean())
    q = plateau(rising)          # +0.8 bit between the windows
    assert q["still_improving"] and not q["flat"] and q["ci95_low"] < 0.8 < q["ci95_high"]
    n = plateau(noisy)           # too noisy to tell either way
    assert not n["flat"] and not n["still_improving"] and verdict(n) == "undecided"
    d = plateau(falling)         # -0.8 bit: the learner got worse
    assert d["declining"] and verdict(d) == "declining" and verdict(q) == "still improving"
    with pytest.raises(ValueError, match="window"):
        plateau(flat, window=0.7)
    with pytest.raises(ValueError, match="empty"):
        plateau([])


@pytest.mark.slow
def test_training_as_a_ray_task_trains_the_same_policy(tmp_path):
    # issue 14: `train --ray` runs the training as a Ray task; seeded, on one torch thread,
    # it learns exactly the in-process policy (slow: a local Ray; compare's Ray test runs
    # by default).
    pytest.importorskip("ray")
    pytest.importorskip("sb3_contrib")
    import io
    import zipfile

    import torch

    from baselines.jobs.train import train, train_on_ray

    def weights(path):
        blob = zipfile.ZipFile(path).read("policy.pth")
        return torch.load(io.BytesIO(blob), weights_only=True)

    a = train("ppo", "nbt_envs/DoorHandle-v0", 128, 3, tmp_path / "here", progress=False)
    b = train_on_ray("local", "ppo", "nbt_envs/DoorHandle-v0", 128, 3, tmp_path / "ray")
    assert a["curve"] == b["curve"]
    assert sorted(p.split("/")[-1] for p in a["files"]) == \
        sorted(p.split("/")[-1] for p in b["files"])
    pa, pb = weights(tmp_path / "here" / "model.zip"), weights(tmp_path / "ray" / "model.zip")
    assert pa.keys() == pb.keys()
    assert all(torch.equal(pa[k], pb[k]) for k in pa)


def test_random_agent_is_uniform_over_the_unmasked_and_seeded():
    """Gymnasium's masked sample: only unmasked candidates, each about equally often
    (counts within 5 binomial standard deviations of n/k), the same draws per seed."""
    env = gym.make("nbt_envs/DoorHandle-v0").unwrapped
    mask = np.zeros(env.action_space.n, dtype=bool)
    mask[[1, 5, 6, 40]] = True
    env.action_masks = lambda: mask
    a, b = RandomAgent(env, seed=3), RandomAgent(env, seed=3)
    draws = np.array([a.act() for _ in range(4000)])
    assert np.array_equal(draws, [b.act() for _ in range(4000)])
    assert set(draws) <= {1, 5, 6, 40}
    counts = np.bincount(draws, minlength=env.action_space.n)[[1, 5, 6, 40]]
    n, p = len(draws), 1 / 4
    assert np.all(np.abs(counts - n * p) < 5 * np.sqrt(n * p * (1 - p))), counts
    mask[:] = False
    assert a.act() == 0


def test_nbt_on_the_update_takes_the_best_sampled_of_its_shortlist():
    from nbt_envs.model.information import InformationGain
    from nbt_envs.model.sampled import SampledInformationGain

    env = gym.make("nbt_envs/DoorHandle-v0", grid_spacing=0.005).unwrapped
    env.reset(seed=2)
    env.step(int(np.flatnonzero(env.action_masks())[0]))
    agent = NBTAgent(env, reading="update", samples=8, shortlist=2, seed=7)
    a = agent.act()
    s, se = agent.scores(), agent.standard_errors
    mask = env.action_masks()
    sampled = np.flatnonzero(se > 0)
    # The shortlist: the two best by each exact IG (less the cost), masked ones never.
    want = set()
    for tactile in (False, True):
        v = np.where(mask, InformationGain(env.inference, tactile).scores(env.belief)
                     - env.gamma * env.costs, -np.inf)
        want.update(int(k) for k in np.argsort(-v, kind="stable")[:2])
    assert set(sampled.tolist()) == want and mask[sampled].all()
    assert a == sampled[np.argmax(s[sampled] - env.gamma * env.costs[sampled])]
    contact = InformationGain(env.inference).scores(env.belief)
    others = np.setdiff1d(np.arange(len(s)), sampled)
    np.testing.assert_array_equal(s[others], contact[others])
    # A function of the belief and the seed: again, and from a new agent.
    assert agent.act() == a and np.array_equal(agent.scores(), s)
    again = NBTAgent(env, reading="update", samples=8, shortlist=2, seed=7)
    assert again.act() == a
    from baselines.agents.nbt import belief_checksum
    key = [7, belief_checksum(env.belief.probs)]
    got = SampledInformationGain(env.inference).estimate(env.belief, a, 8,
                                                         np.random.default_rng(key))
    assert s[a] == got[0]


def test_the_belief_checksum_ignores_the_last_bits_of_the_floats():
    # What another CPU's BLAS changes (relative 1e-15) leaves the draws alone; a belief
    # that differs by more does not.
    from baselines.agents.nbt import belief_checksum
    p = np.random.default_rng(0).dirichlet(np.ones(5000))
    assert belief_checksum(p) == belief_checksum(p * (1 + 1e-15))
    q = p.copy()
    q[[10, 20]] += [1e-6, -1e-6]
    assert belief_checksum(q) != belief_checksum(p)


def test_nbt_reading_arguments_are_checked():
    env = gym.make("nbt_envs/DoorHandle-v0", action_set="paper")
    assert NBTAgent(env, reading="contact").tactile is False
    with pytest.raises(ValueError, match="reading must be one of"):
        NBTAgent(env, reading="sampled")
    with pytest.raises(ValueError, match="not both"):
        NBTAgent(env, tactile=True, reading="whole")
    with pytest.raises(ValueError, match="samples"):
        NBTAgent(env, reading="update", samples=1)
    with pytest.raises(ValueError, match="shortlist"):
        NBTAgent(env, shortlist=0)
    with pytest.raises(ValueError, match="seed must be"):
        NBTAgent(env, seed=-1)


# --- model-based agents without an env --------------------------------------------------
def _model_reading(model, a, m, cell):
    """The reading the belief's own geometry predicts, noise-free, for candidate ``a`` at
    its current aim with the object at ``cell`` of model ``m`` (no simulator)."""
    from nbt_envs.model.geometry import first_contact_points, steps_from_travel
    from nbt_envs.world.hand import HandModel
    from nbt_envs.world.sensors import Measurement
    cand = model.candidates[a]
    u, P, N = first_contact_points(model.tables.prims[m], HandModel.shipped(), cand,
                                   model.points[cell][None])
    k = int(steps_from_travel(u, cand.T)[0])
    if np.isfinite(u[0]) and 0 < k < cand.T:
        return Measurement(k, True, P.reshape(1, 3), N.reshape(1, 3))
    return Measurement(k, False, np.zeros((0, 3)), np.zeros((0, 3)))


@pytest.mark.parametrize("which", ["nbt", "planner"])
def test_nbt_and_the_planner_localize_the_door_on_the_model_alone(which):
    """No env and no simulator: the task's model from the factory, readings from its own
    geometry at a hidden cell, the agent deciding from the belief and the step's context;
    the stopping rule is met near the truth within the budget."""
    from baselines.agents.context import DecisionContext
    from baselines.agents.planning import PlannerAgent
    from nbt_envs.envs import task
    from nbt_envs.model.inference import BeliefConfig
    from nbt_envs.model.precompute import inference_model
    model = inference_model(task.get("door_handle"), BeliefConfig(grid_spacing=0.005))
    agent = (NBTAgent.on_model(model, seed=0, reading="contact") if which == "nbt"
             else PlannerAgent.on_model(model))
    with pytest.raises(RuntimeError, match="decide"):
        agent.act()
    rng = np.random.default_rng(3)
    for _ in range(3):
        cell = int(rng.integers(model.n_cells // model.n_models))
        belief = model.new_belief()
        model.reaim(belief)
        for t in range(10):
            context = DecisionContext(model.masks(belief), np.zeros(len(model.candidates)),
                                      10 - t)
            a = agent.decide(belief, context)
            assert context.mask[a]
            if t > 0:
                model.predict(belief)
            model.update(belief, a, _model_reading(model, a, 0, cell))
            model.reaim(belief)
            if model.resolves(belief):
                break
        assert model.resolves(belief), (which, cell)
        assert np.linalg.norm(belief.mean() - model.points[cell]) < 0.005


def test_an_env_agent_decides_as_the_same_agent_on_the_env_s_model():
    from baselines.agents.context import context_of
    from baselines.agents.planning import PlannerAgent
    env = gym.make("nbt_envs/MugCup-v0", grid_spacing=0.01, gamma=0.5).unwrapped
    env.reset(seed=2)
    pairs = [(NBTAgent(env, seed=1), NBTAgent.on_model(env.inference, seed=1)),
             (PlannerAgent(env), PlannerAgent.on_model(env.inference))]
    for _ in range(3):
        ctx = context_of(env, 0.5)
        assert ctx.touches_left == env.max_touches - env.steps
        for on_env, on_model in pairs:
            assert on_env.act() == on_model.decide(env.belief, ctx)
        *_, term, trunc, _ = env.step(pairs[0][0].act())
        if term or trunc:
            break


@pytest.mark.parametrize("bad, word", [
    (dict(mask=np.ones(3), costs=np.zeros(3), touches_left=1), "mask"),
    (dict(mask=np.ones(3, bool), costs=np.zeros(2), touches_left=1), "costs"),
    (dict(mask=np.ones(3, bool), costs=[0, np.nan, 0], touches_left=1), "costs"),
    (dict(mask=np.ones(3, bool), costs=np.zeros(3), touches_left=0), "touches_left"),
    (dict(mask=np.ones(3, bool), costs=np.zeros(3), touches_left=True), "touches_left")])
def test_a_bad_decision_context_is_refused_by_name(bad, word):
    from baselines.agents.context import DecisionContext
    with pytest.raises(ValueError, match=word):
        DecisionContext(**bad)
    with pytest.raises(ValueError, match="InferenceModel"):
        NBTAgent.on_model("a model")
