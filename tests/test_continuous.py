"""Touch anywhere (continuous=True): a Box action that parameterises one poke relative to
the belief, its model computed on demand. The env's own suites: checkers, determinism,
pickling, bad input; the update is the on-demand model's of the executed touch."""

import pickle

import gymnasium as gym
import numpy as np
import pytest

import nbt_envs  # noqa: F401
from nbt_envs.model.belief import Belief

DOOR, SCREWDRIVER, MUG, YAW = ("nbt_envs/DoorHandle-v0", "nbt_envs/Screwdriver-v0",
                               "nbt_envs/MugCup-v0", "nbt_envs/MugCupYaw-v0")


def _actions(seed, n):
    rng = np.random.default_rng(seed)
    a = rng.uniform(-1, 1, (n, 5)).astype(np.float32)
    a[:, 2:4] *= 0.5
    return a


@pytest.mark.parametrize("env_id", [DOOR, MUG, pytest.param(SCREWDRIVER, marks=pytest.mark.slow),
                                    pytest.param(YAW, marks=pytest.mark.slow)])
def test_the_continuous_env_passes_gymnasiums_and_sb3s_checkers(env_id):
    from gymnasium.utils.env_checker import check_env
    env = gym.make(env_id, continuous=True)
    assert env.action_space == gym.spaces.Box(-1, 1, (5,), np.float32)
    check_env(env.unwrapped, skip_render_check=True)
    sb3 = pytest.importorskip("stable_baselines3.common.env_checker")
    sb3.check_env(gym.make(env_id, continuous=True), warn=False)


def test_a_continuous_render_shows_the_poke_that_was_chosen():
    # The frames of a step follow the executed poke: two actions, two different motions.
    env = gym.make(DOOR, continuous=True, render_mode="rgb_array_list", width=160,
                   height=120, touch_frames=4)
    motions = []
    for a in _actions(12, 2):
        env.reset(seed=0)
        env.render()
        env.step(a)
        frames = env.render()
        assert 2 <= len(frames) <= 4 + 2 and frames[0].shape == (120, 160, 3)
        moved = [np.abs(frames[i].astype(int) - frames[i + 1]).sum()
                 for i in range(len(frames) - 1)]
        assert max(moved) > 0                     # the hand moves in them
        motions.append(np.stack(frames[:2]))
    assert np.abs(motions[0].astype(int) - motions[1]).sum() > 0


@pytest.mark.parametrize("env_id", [DOOR, SCREWDRIVER, MUG])
def test_the_first_touch_updates_the_belief_with_the_model_of_the_executed_poke(env_id):
    env = gym.make(env_id, continuous=True)
    base = env.unwrapped
    env.reset(seed=3)
    prior = Belief(base.inference.axes, base.n_models)
    prior.assign(base.belief.log.copy(), np.array(base.belief.probs))
    action = _actions(1, 1)[0]
    cand, model = base._continuous.touch(action, prior)
    _, _, _, _, info = env.step(action)
    model.update(prior, 0, base.last_reading.measurement())
    np.testing.assert_array_equal(prior.log, base.belief.log)
    assert info["ig_bits"] > 0 and info["action_valid"]
    # The poke passes the belief's mean along the action's direction, started clear.
    d = cand.direction
    np.testing.assert_allclose(d, base._continuous.direction(action.astype(float)))


def test_random_pokes_aimed_at_the_belief_localise_the_door():
    # Eight episodes of random pokes: each resolved within the budget, the truth in
    # reach of the estimate (the update follows the touches it did not precompute).
    env = gym.make(DOOR, continuous=True)
    resolved = 0
    for ep in range(8):
        env.reset(seed=ep)
        for a in _actions(ep, 10):
            _, _, terminated, truncated, info = env.step(a)
            if terminated or truncated:
                break
        resolved += terminated
        assert info["error_mm"] < 10.0, (ep, info["error_mm"])
    assert resolved >= 6


def test_same_seed_same_episode_and_a_pickle_steps_on_as_the_original():
    acts = _actions(7, 4)
    runs = []
    for _ in range(2):
        env = gym.make(MUG, continuous=True)
        env.reset(seed=11)
        runs.append([env.step(a) for a in acts[:3]])
    for (o1, r1, t1, u1, i1), (o2, r2, t2, u2, i2) in zip(*runs, strict=True):
        assert (r1, t1, u1, i1["entropy_bits"]) == (r2, t2, u2, i2["entropy_bits"])
        for k in o1:
            np.testing.assert_array_equal(o1[k], o2[k])
    env = gym.make(MUG, continuous=True).unwrapped
    env.reset(seed=11)
    env.step(acts[0])
    twin = pickle.loads(pickle.dumps(env))
    assert twin.continuous
    a, b = env.step(acts[1]), twin.step(acts[1])
    assert a[1] == b[1] and a[4]["entropy_bits"] == b[4]["entropy_bits"]


def test_continuous_touch_is_what_a_step_executes_and_changes_nothing():
    env = gym.make(DOOR, continuous=True).unwrapped
    with pytest.raises(RuntimeError, match="before reset"):
        env.continuous_touch(np.zeros(5))
    env.reset(seed=4)
    a = _actions(9, 1)[0]
    log = env.belief.log.copy()
    cand, model = env.continuous_touch(a)
    np.testing.assert_array_equal(env.belief.log, log)
    assert env.touches == 0 and env.steps == 0
    again, same = env.continuous_touch(a)
    assert same is model and again.name == cand.name        # the model is kept, not rebuilt
    np.testing.assert_array_equal(again.positions, cand.positions)
    prior = Belief(env.inference.axes, env.n_models)
    prior.assign(log, np.array(env.belief.probs))
    env.step(a)                                   # the step's update is that model's
    model.update(prior, 0, env.last_reading.measurement())
    np.testing.assert_array_equal(prior.log, env.belief.log)
    with pytest.raises(ValueError, match="continuous_touch is for an env made with "
                                         "continuous=True"):
        gym.make(DOOR).unwrapped.continuous_touch(np.zeros(5))


@pytest.mark.parametrize("action", [np.zeros(4), np.full(5, 1.5), [0, 0, np.nan, 0, 0],
                                    "poke", 3, None])
def test_a_bad_continuous_action_is_named_and_changes_nothing(action):
    env = gym.make(DOOR, continuous=True).unwrapped
    env.reset(seed=0)
    with pytest.raises(ValueError, match="action must be 5 finite numbers in \\[-1, 1\\]"):
        env.step(action)
    assert env.steps == 0 and env.touches == 0


def test_bad_continuous_keywords_are_named():
    with pytest.raises(ValueError, match="continuous must be True or False"):
        gym.make(DOOR, continuous="yes")
    with pytest.raises(ValueError, match="touch_surface must be one of palm, tips"):
        gym.make(DOOR, continuous=True, touch_surface="knuckles")
    with pytest.raises(ValueError, match="touch_surface is for continuous=True"):
        gym.make(DOOR, touch_surface="palm")


def test_the_palm_touches_too_and_the_dm_interface_takes_the_box():
    pytest.importorskip("dm_control")
    from dm_env import specs

    from nbt_envs.envs import suite
    env = suite.load("door_handle", seed=0, continuous=True, touch_surface="palm")
    spec = env.action_spec()
    assert isinstance(spec, specs.BoundedArray) and spec.shape == (5,)
    env.reset()
    step = env.step(np.zeros(5, dtype=np.float32))
    assert step.reward is not None


@pytest.mark.parametrize("tactile", [False, True])
def test_continuous_nbt_scores_a_touch_by_its_information_gain_by_definition(tactile):
    from baselines.agents.nbt import ContinuousNBTAgent
    from nbt_envs.model.information import reference_information_gain
    env = gym.make(DOOR, continuous=True, grid_spacing=0.01)
    base = env.unwrapped
    env.reset(seed=2)
    env.step(_actions(3, 1)[0])                   # a belief that is not the prior
    agent = ContinuousNBTAgent(env, seed=0, tactile=tactile, gamma=0.0, support_mass=0)
    near = ContinuousNBTAgent(env, seed=0, tactile=tactile, gamma=0.0, support_mass=1e-6)
    cells, probs = near.support()
    assert 0 < cells.sum() < cells.size                  # the touch left cells without mass
    assert 1 - base.belief.probs.ravel()[cells.ravel()].sum() <= 1e-6
    bits = np.log2(base.continuous_touch(_actions(4, 1)[0])[1].candidates[0].T + 1)
    for a in _actions(4, 3):
        _, model = base.continuous_touch(a)
        want = reference_information_gain(model, base.belief, 0, tactile=tactile)
        assert agent.score(a) == pytest.approx(want, rel=1e-9, abs=1e-12)
        # On the support: the IG of the renormalised belief there, by definition ...
        _, part = base.continuous_touch(a, cells)
        there = reference_information_gain(part, probs, 0, tactile=tactile)
        assert near.score(a) == pytest.approx(there, rel=1e-9, abs=1e-12)
        if tactile:
            continue        # a false positive reads any of the kept cells' classes: F moves
        # ... and the stop's within H2(d) + 2 d log2|outcomes| of the whole belief's: with
        # Z = whether the cell is left out (d = its mass), I(X; O) = I(Z; O) + (1 - d)
        # I_kept + d I_out.
        d = 1 - base.belief.probs.ravel()[cells.ravel()].sum()
        h2 = 0.0 if d <= 0 else -(d * np.log2(d) + (1 - d) * np.log2(1 - d))
        assert abs(there - want) <= h2 + 2 * d * bits + 1e-12


def test_continuous_nbt_is_deterministic_and_picks_its_best_scored_touch():
    from baselines.agents.nbt import ContinuousNBTAgent
    picks = []
    for _ in range(2):
        env = gym.make(DOOR, continuous=True)
        agent = ContinuousNBTAgent(env, seed=5, samples=6, iterations=1, elite=2)
        obs, info = env.reset(seed=1)
        a = agent.act(obs, info)
        assert env.action_space.contains(a)
        assert agent.score(a) == pytest.approx(agent.last_score)
        assert agent.last_score >= agent.score(np.array([0, 1, 0, 0, 0], np.float32))
        picks.append(a)
    np.testing.assert_array_equal(*picks)
    with pytest.raises(ValueError, match="continuous=True"):
        ContinuousNBTAgent(gym.make(DOOR))
    with pytest.raises(ValueError, match="elite"):
        ContinuousNBTAgent(gym.make(DOOR, continuous=True), samples=4, elite=5)


def test_run_takes_continuous_nbt_and_random_from_the_command_line(tmp_path):
    import json

    from baselines.cli import main
    for agent in ("nbt", "random"):
        out = tmp_path / agent
        assert main(["run", "--env", "DoorHandle-v0", "--agent", agent, "--continuous",
                     "--episodes", "1", "--max-touches", "2", "--out", str(out)]) == 0
        data = json.loads((out / "summary.json").read_text())
        assert data["continuous"] is True and len(data["per_episode"]) == 1
    assert main(["run", "--env", "DoorHandle-v0", "--agent", "planner", "--continuous",
                 "--out", str(tmp_path / "x")]) == 2
