"""The Gymnasium tasks: checkers, determinism, copies, vector envs, errors, random agents."""

import copy
import math
import pickle

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import nbt_envs
from nbt_envs.envs.wrappers import BeliefFeatures, ReadingAndAction, reading_history

IDS = nbt_envs.ENV_IDS
DOOR = "nbt_envs/DoorHandle-v0"


def _same(a, b):
    if isinstance(a, dict):
        assert a.keys() == b.keys()
        for k in a:
            _same(a[k], b[k])
    elif isinstance(a, np.ndarray):
        assert a.dtype == b.dtype and np.array_equal(a, b, equal_nan=False)
    else:
        assert a == b


def _random_episode(env, rng, seed, options=None):
    obs, info = env.reset(seed=seed, options=options)
    out = [(obs, 0.0, info)]
    done = False
    while not done:
        allowed = np.flatnonzero(info["action_mask"])
        a = int(rng.choice(allowed)) if len(allowed) else 0
        obs, r, term, trunc, info = env.step(a)
        out.append((obs, r, info))
        done = term or trunc
    return out


@pytest.mark.parametrize("env_id", IDS)
@pytest.mark.parametrize("action_set", ["paper", "generated"])
@pytest.mark.parametrize("wrapper", [None, BeliefFeatures, ReadingAndAction])
def test_gymnasium_and_sb3_checkers_pass(env_id, action_set, wrapper):
    sb3_check = pytest.importorskip("stable_baselines3.common.env_checker").check_env
    env = gym.make(env_id, action_set=action_set, max_touches=3)
    if wrapper is not None:
        env = wrapper(env)
    check_env(env, skip_render_check=True)
    sb3_check(env, warn=False)


@pytest.mark.parametrize("env_id", IDS)
def test_paper_action_sets_have_three_named_actions(env_id):
    env = gym.make(env_id, action_set="paper").unwrapped
    assert env.action_space.n == 3
    for c in env.candidates:
        assert c.kind in ("poke", "pinch", "cage") and c.surface in nbt_envs.SURFACES
        d = c.direction
        assert d.shape == (3,) and (np.linalg.norm(d) == pytest.approx(1) or c.kind == "pinch")


def test_same_seed_is_bit_identical_over_50_episodes():
    a, b = (gym.make(DOOR, action_set="paper", max_touches=3) for _ in range(2))
    ra, rb = np.random.default_rng(0), np.random.default_rng(0)
    for ep in range(50):
        for (oa, wa, ia), (ob, wb, ib) in zip(_random_episode(a, ra, ep),
                                              _random_episode(b, rb, ep), strict=True):
            _same(oa, ob)
            assert wa == wb
            _same(ia, ib)


@pytest.mark.parametrize("how", ["pickle", "deepcopy"])
def test_env_copies_continue_identically(how):
    env = gym.make("nbt_envs/MugCup-v0", action_set="paper").unwrapped
    env.reset(seed=3)
    env.step(2)
    twin = pickle.loads(pickle.dumps(env)) if how == "pickle" else copy.deepcopy(env)
    for a in (1, 0, 2):
        o1, r1, t1, u1, i1 = env.step(a)
        o2, r2, t2, u2, i2 = twin.step(a)
        _same(o1, o2)
        assert (r1, t1, u1) == (r2, t2, u2)
        _same(i1, i2)
        if t1 or u1:
            break


def test_a_move_seen_not_to_start_stays_masked_at_its_aim():
    # Seed 0's truth lies 1.1 mm past its cell's centre, where the near top's start pose
    # overlaps the door slab by 0.15 mm (MuJoCo's contact): the move cannot start, the
    # reading carries no information, and an agent offered it again would repeat it.
    env = gym.make(DOOR, action_set="paper").unwrapped
    env.reset(seed=0)
    near = [c.name for c in env.candidates].index("top_near")
    assert env.action_masks()[near]
    aim = env.inference.shifts[near].copy()
    *_, info = env.step(near)
    assert np.array_equal(env.inference.shifts[near], aim)      # nothing moved it
    assert env.last_reading.start_blocked and info["ig_bits"] < 1e-9
    assert not env.action_masks()[near] and not info["action_mask"][near]
    assert env.action_masks().sum() == len(env.candidates) - 1
    twin = pickle.loads(pickle.dumps(env))          # the memory is part of the state
    assert np.array_equal(twin.action_masks(), env.action_masks())
    env.step([c.name for c in env.candidates].index("side"))
    moved = not np.array_equal(env.inference.shifts[near], aim)
    assert env.action_masks()[near] == (moved and env.inference.masks(env.belief)[near])
    env.reset(seed=0)
    assert env.action_masks()[near]                  # a new episode forgets it


def test_async_vector_env_with_two_workers():
    vec = gym.make_vec(DOOR, num_envs=2, vectorization_mode="async",
                       action_set="paper", max_touches=2)
    try:
        obs, _info = vec.reset(seed=0)
        assert obs["contact"].shape == (2, 5)
        for _ in range(3):
            obs, r, *_ = vec.step(np.array([0, 1]))
            assert r.shape == (2,) and np.all(np.isfinite(r))
    finally:
        vec.close()


def _true_cell_mass(env):
    inf = env.inference
    idx = [int(np.argmin(np.abs(a - v))) for a, v in zip(inf.axes, env.true_position,
                                                          strict=True)]
    return env.belief.probabilities()[(env.true_model, *idx)]


def _nan_free(x):
    if isinstance(x, dict):
        return all(_nan_free(v) for v in x.values())
    if isinstance(x, (np.ndarray, float)):
        return bool(np.all(np.isfinite(x)))
    return True


def _random_agent(env_id, episodes, action_set):
    env = gym.make(env_id, action_set=action_set).unwrapped
    rng = np.random.default_rng(1)
    for ep in range(episodes):
        for obs, r, info in _random_episode(env, rng, 1000 + ep):
            assert _nan_free(obs) and _nan_free(info) and np.isfinite(r)
            assert env.observation_space.contains(obs)
            assert _true_cell_mass(env) > 0
        scene = env._scenes[env.true_model]
        assert sum(w.number for w in scene.data.warning) == 0


@pytest.mark.parametrize("env_id", IDS)
def test_random_agent_short(env_id):
    _random_agent(env_id, 8, "generated")


@pytest.mark.slow
@pytest.mark.parametrize("env_id", IDS)
def test_random_agent_200_episodes(env_id):
    _random_agent(env_id, 200, "generated")


def test_render_rgb_array_headless():
    env = gym.make(DOOR, action_set="paper", render_mode="rgb_array")
    env.reset(seed=0)
    env.step(0)
    img = env.render()
    assert img.dtype == np.uint8 and img.shape == (360, 480, 3) and img.std() > 0
    env.close()


def test_render_size_camera_and_the_frames_of_the_touch_motion():
    """width / height / camera_name; rgb_array_list returns the motion's frames (the hand
    at different places) and the posterior's, and rendering leaves the episode as it is."""
    env = gym.make(DOOR, render_mode="rgb_array_list", width=160, height=120, touch_frames=4)
    plain = gym.make(DOOR)
    obs, info = env.reset(seed=4)
    pobs, pinfo = plain.reset(seed=4)
    first = env.render()
    assert len(first) == 1 and first[0].shape == (120, 160, 3)
    assert env.render() == []                    # the frames since the last call
    for _ in range(2):
        a = int(np.flatnonzero(info["action_mask"])[0])
        obs, r, *_, info = env.step(a)
        pobs, pr, *_, pinfo = plain.step(a)
        _same(obs, pobs)
        assert r == pr and info["error_mm"] == pinfo["error_mm"]
        frames = env.render()
        assert 2 <= len(frames) <= 4 + 2
        moved = [np.abs(frames[i].astype(int) - frames[i + 1]).sum()
                 for i in range(len(frames) - 1)]
        assert max(moved) > 0
    for bad, match in (({"width": 8}, "width"), ({"height": 10 ** 5}, "height"),
                       ({"camera_name": ""}, "camera_name"), ({"touch_frames": 0},
                                                              "touch_frames")):
        with pytest.raises(ValueError, match=match):
            gym.make(DOOR, render_mode="rgb_array", **bad)
    with pytest.raises(ValueError, match="nowhere"):
        bad = gym.make(DOOR, render_mode="rgb_array", camera_name="nowhere")
        bad.reset(seed=0)
        bad.render()


def test_the_belief_is_drawn_as_the_cells_that_hold_95_percent_of_its_mass():
    from nbt_envs.envs._render import MAX_BLOCKS, density_boxes, viridis
    rng = np.random.default_rng(0)
    axes = [np.arange(n) * 0.002 for n in (20, 15, 10)]
    p = rng.random((20, 15, 10)) ** 8
    centres, halves, w, f = density_boxes(p, axes, mass=0.95, max_blocks=10 ** 6)
    assert f == 1 and w.max() == 1.0 and np.all(w > 0)
    # An independent count: the fewest cells, densest first, whose mass reaches 95%.
    s = np.sort(p.ravel())[::-1]
    assert len(centres) == int(np.searchsorted(np.cumsum(s), 0.95 * s.sum())) + 1
    assert np.allclose(halves, 0.001)
    # A uniform belief is pooled into blocks that tile the whole box.
    c, h, w, f = density_boxes(np.ones((33, 33, 33)), [np.arange(33) * 0.0025] * 3)
    assert f > 1 and len(c) <= MAX_BLOCKS and np.allclose(w.max(), 1.0)
    lo, hi = (c - h).min(axis=0), (c + h).max(axis=0)
    assert np.all(hi - lo >= 0.9 * 33 * 0.0025)          # it fills the box, not a line
    mpl = pytest.importorskip("matplotlib")
    x = np.linspace(0, 1, 101)
    assert np.abs(viridis(x) - mpl.colormaps["viridis"](x)[:, :3]).max() < 0.015


def test_a_masked_candidate_is_a_flagged_no_op():
    env = gym.make("nbt_envs/Screwdriver-v0").unwrapped
    _obs, info = env.reset(seed=0, options={"true_state": {"position": [0, 0, 0.02], "model": 6}})
    masked = np.flatnonzero(~info["action_mask"])
    assert len(masked)                       # some start would collide for the prior
    before = env.belief.log.copy()
    _, r, _, _, info = env.step(int(masked[0]))
    assert info["action_valid"] is False and r == 0.0 and info["touches"] == 0
    np.testing.assert_array_equal(env.belief.log, before)


@pytest.mark.parametrize("env_id", IDS)
def test_masks_equal_the_blocked_mass_summed_cell_by_cell(env_id):
    # Oracle: the belief mass of the joint cells whose start pose is in contact
    # (first-contact travel <= 0), summed directly, against the 1% limit.
    env = gym.make(env_id).unwrapped
    env.reset(seed=3)
    inf = env.inference
    rng = np.random.default_rng(3)
    for _ in range(4):
        blocked = inf.travel.reshape(len(env.candidates), -1) <= 0     # at the current aim
        p = env.belief.probabilities().ravel()
        mass = np.array([math.fsum(p[row]) for row in blocked])
        far = np.abs(mass - 0.01) > 1e-9
        assert far.any()
        np.testing.assert_array_equal(env.action_masks()[far], (mass <= 0.01)[far])
        allowed = np.flatnonzero(env.action_masks())
        _, _, term, trunc, _ = env.step(int(rng.choice(allowed)))
        if term or trunc:
            break


def test_bad_input_gives_clear_errors():
    env = gym.make(DOOR, action_set="paper").unwrapped
    with pytest.raises(RuntimeError, match="before reset"):
        env.step(0)
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"action must be in \[0, 2\]"):
        env.step(3)
    with pytest.raises(ValueError, match="integer candidate index"):
        env.step(0.5)
    with pytest.raises(ValueError, match="kind"):
        env.reset(options={"prior": {"kind": "beta"}})
    with pytest.raises(ValueError, match="unknown options"):
        env.reset(options={"priors": {}})
    with pytest.raises(ValueError, match="excludes the true state"):
        env.reset(options={"prior": {"kind": "uniform", "half_width": [0.01] * 3},
                           "true_state": {"position": [0.03, 0, 0]}})
    with pytest.raises(ValueError, match="outside the grid"):
        env.reset(options={"true_state": {"position": [0.2, 0, 0]}})
    with pytest.raises(ValueError, match="shape"):
        env.reset(options={"prior": {"kind": "array", "probabilities": np.ones((3, 3))}})
    with pytest.raises(ValueError, match="position"):
        env.reset(options={"true_state": {"position": [0, 0]}})
    env.reset(seed=0, options={"true_state": {"position": [0, 0, 0]}})
    done = False
    while not done:
        *_, term, trunc, _ = env.step(0)
        done = term or trunc
    with pytest.raises(RuntimeError, match="episode ended"):
        env.step(0)
    for kwargs, word in (({"alpha": 1.0}, "alpha"), ({"grid_spacing": 0.5}, "grid_spacing"),
                         ({"max_touches": 0}, "max_touches"), ({"action_set": "all"}, "action_set"),
                         ({"gamma": -1}, "gamma"), ({"render_mode": "ansi"}, "render_mode"),
                         ({"threshold": 0}, "threshold")):
        with pytest.raises(ValueError, match=word):
            gym.make(DOOR, **kwargs)


def test_priors_set_the_belief():
    env = gym.make(DOOR, action_set="paper").unwrapped
    _, info = env.reset(seed=0, options={"prior": {"kind": "gaussian", "mean": [0.01, 0, 0],
                                                   "std": [0.005, 0.005, 0.005]}})
    np.testing.assert_allclose(info["estimate"]["mean"], [0.01, 0, 0], atol=1e-3)
    _, info = env.reset(seed=0, options={"prior": {"kind": "uniform", "half_width": [0.01] * 3}})
    assert np.all(np.abs(info["true_state"]["position"]) <= 0.01 + 0.00125)
    # Cells outside the box carry no mass and never make the reward NaN.
    _, reward, *_, info = env.step(0)
    assert np.isfinite(reward) and np.isfinite(info["ig_bits"])
    assert env.belief.probabilities()[:, np.abs(env.inference.axes[0]) > 0.011].sum() == 0


def test_tactile_contact_concentrates_the_belief_on_the_truth():
    # A noise-free front poke: the belief's mass ends up near the true y.
    env = gym.make(DOOR, action_set="paper").unwrapped
    env.reset(seed=2, options={"true_state": {"position": [0.004, -0.011, 0.003]}})
    env.step(0)
    y = env.belief.position_marginal().sum(axis=(0, 2))
    y_mean = y @ env.inference.axes[1]
    assert abs(y_mean - (-0.011)) < 0.002


@pytest.mark.parametrize("env_id", IDS)
def test_the_fused_update_equals_the_reference_likelihood_and_bayes_rule(env_id):
    # The env's compiled one-pass update against the numpy reference: the contact and
    # tactile terms of InferenceModel.log_likelihood, Bayes' rule in log space.
    from nbt_envs.model.belief import Belief, bayes_reference
    env = gym.make(env_id, action_set="paper", diffusion=0.0).unwrapped     # the update alone
    env.reset(seed=4)
    for a in (0, 2, 1, 0):
        if not env.action_masks()[a]:
            continue
        ref = Belief(env.inference.axes, env.n_models, env.belief.log.copy())
        aim = env.inference.shifts[a].copy()          # the step re-aims after the update
        *_, term, trunc, _ = env.step(a)
        ref_log = bayes_reference(ref.log, env.inference.log_likelihood(
            a, env.last_reading.measurement(), shift=aim))
        ref.update(ref_log - ref.log)
        p, q = env.belief.probabilities(), ref.probabilities()
        np.testing.assert_allclose(p, q, rtol=1e-9, atol=1e-12 * p.max())
        live = q > 1e-200
        np.testing.assert_allclose(env.belief.log[live], ref.log[live], atol=1e-9)
        if term or trunc:
            break


def test_the_precompute_is_kept_on_disk_and_read_back_identically(tmp_path, monkeypatch):
    from nbt_envs.model import _cache, precompute
    monkeypatch.setenv("NBT_ENVS_CACHE", str(tmp_path))
    monkeypatch.setattr(precompute, "_TABLES", {})
    first = precompute.tables_for(nbt_envs.DoorHandleEnv.spec_task, 0.0025, "paper")
    assert len(list(tmp_path.glob("door_handle-*.npz"))) == 1
    monkeypatch.setattr(precompute, "_TABLES", {})
    again = precompute.tables_for(nbt_envs.DoorHandleEnv.spec_task, 0.0025, "paper")
    assert again is not first
    np.testing.assert_array_equal(again.travel, first.travel)
    for a, b in zip(first.candidates, again.candidates, strict=True):
        assert (a.name, a.kind, a.surface) == (b.name, b.kind, b.surface)
        np.testing.assert_array_equal(a.positions, b.positions)
        np.testing.assert_array_equal(a.openings, b.openings)
        np.testing.assert_array_equal(a.quat, b.quat)
    monkeypatch.setenv("NBT_ENVS_CACHE", "off")
    assert _cache.cache_dir() is None


def test_entropy_reward_telescopes_to_the_entropy_reduction():
    from nbt_envs.envs.wrappers import EntropyReward
    env = EntropyReward(gym.make(DOOR, action_set="paper", max_touches=4), touch_cost=0.5)
    check_env(env, skip_render_check=True)
    _obs, info = env.reset(seed=3)
    h0, total, steps, done = info["entropy_bits"], 0.0, 0, False
    while not done:
        _obs, r, term, trunc, info = env.step(steps % 3)
        total += r
        steps += 1
        done = term or trunc
    assert total == pytest.approx(h0 - info["entropy_bits"] - 0.5 * steps, abs=1e-9)
    with pytest.raises(ValueError, match="touch_cost"):
        EntropyReward(gym.make(DOOR, action_set="paper"), touch_cost=-1)


def test_the_true_state_follows_the_object_when_a_touch_moves_it():
    # Random touches on the screwdriver (it rolls when pushed sideways): the reported true
    # position is the object's actual offset from its nominal pose after every touch.
    env = gym.make("nbt_envs/Screwdriver-v0", max_touches=30).unwrapped
    rng = np.random.default_rng(0)
    moved = 0.0
    for ep in range(6):
        _, info = env.reset(seed=ep)
        scene = env._scenes[env.true_model]
        start = scene.object_position() - info["true_state"]["position"]
        done = False
        while not done:
            a = int(rng.choice(np.flatnonzero(info["action_mask"])))
            _, _, term, trunc, info = env.step(a)
            done = term or trunc
            np.testing.assert_allclose(info["true_state"]["position"],
                                       scene.object_position() - start, atol=1e-12)
            moved = max(moved, float(np.linalg.norm(info["true_state"]["position"]
                                                    - env._placed[0])))
            assert info["error_mm"] == pytest.approx(
                1000 * np.linalg.norm(info["estimate"]["mean"] - info["true_state"]["position"]))
    assert moved > 1e-4                   # some touch did move it: the test means something


def test_diffusion_is_a_checked_keyword_with_a_calibrated_default():
    assert gym.make("nbt_envs/Screwdriver-v0", action_set="paper").unwrapped.diffusion[1] > 0
    assert gym.make(DOOR, action_set="paper").unwrapped.diffusion == (0.0, 0.0, 0.0)
    env = gym.make(DOOR, action_set="paper", diffusion=0.001).unwrapped
    assert env.diffusion == (0.001, 0.001, 0.001)
    for bad in (0.01, -1e-4, "0.001", (0.001, 0.001)):
        with pytest.raises(ValueError, match="diffusion"):
            gym.make(DOOR, action_set="paper", diffusion=bad)


@pytest.mark.parametrize("env_id", ["nbt_envs/DoorHandle-v0", "nbt_envs/Screwdriver-v0"])
def test_the_default_reward_telescopes_and_kl_is_an_option(env_id):
    # Default: return == H(start) - H(end) - gamma x path, exactly (the screwdriver's
    # diffusion between touches included); masked no-ops earn 0.
    env = gym.make(env_id, gamma=2.0, max_touches=6)
    rng = np.random.default_rng(4)
    for ep in range(3):
        _, info = env.reset(seed=ep)
        h0, total, path, done = info["entropy_bits"], 0.0, 0.0, False
        while not done:
            a = int(rng.integers(env.action_space.n))
            _, r, term, trunc, info = env.step(a)
            total += r
            path += info["cost"]
            done = term or trunc
        assert total == pytest.approx(h0 - info["entropy_bits"] - 2.0 * path, abs=1e-9)
    kl = gym.make(env_id, gamma=2.0, reward="kl")
    _, info = kl.reset(seed=0)
    _, r, *_, info = kl.step(int(np.flatnonzero(info["action_mask"])[0]))
    assert r == pytest.approx(info["ig_bits"] - 2.0 * info["cost"], abs=1e-12)
    with pytest.raises(ValueError, match="reward"):
        gym.make(env_id, reward="bits")


def test_the_spec_says_when_the_env_truncates():
    from gymnasium.wrappers import TimeLimit
    for n in (3, 10, 25):
        env = gym.make(DOOR, action_set="paper", max_touches=n)
        assert env.spec.max_episode_steps == n == env.unwrapped.spec.max_episode_steps
        w = env
        while isinstance(w, gym.Wrapper):
            assert not isinstance(w, TimeLimit)      # the env truncates itself, at n
            w = w.env
        again = gym.make(env.spec)                   # a spec re-made keeps its limit
        assert again.spec.max_episode_steps == n and again.unwrapped.max_touches == n


def test_reading_history_is_gymnasiums_frame_stack_of_readings_and_actions():
    """k=3: the last three (reading, one-hot action) vectors, zeros before the start,
    each equal to ReadingAndAction.features of the raw step (an independent recompute)."""
    raw = gym.make(DOOR, max_touches=4)
    env = reading_history(gym.make(DOOR, max_touches=4), k=3)
    inner = ReadingAndAction(gym.make(DOOR, max_touches=4))
    n = inner.observation_space.shape[0]
    obs, info = env.reset(seed=3)
    robs, _ = raw.reset(seed=3)
    want = [np.zeros(n, np.float32)] * 2 + [inner.features(robs, None)]
    assert np.array_equal(obs, np.concatenate(want))
    rng = np.random.default_rng(0)
    for _ in range(3):
        a = int(rng.choice(np.flatnonzero(info["action_mask"])))
        obs, _, _, _, info = env.step(a)
        robs, *_ = raw.step(a)
        want = want[1:] + [inner.features(robs, a)]
        assert np.array_equal(obs, np.concatenate(want))
        assert obs[len(obs) - n:][-inner._n_actions:].argmax() == a
    with pytest.raises(ValueError, match="k must be"):
        reading_history(raw, k=0)


def test_is_success_comes_on_the_last_step_by_the_benchmarks_rule():
    # Gymnasium's / SB3's key, on an episode's last step only, equal to what
    # nbt_envs.envs.metrics.run_episode scores (terminated, truncated, and a masked no-op end).
    from baselines.agents.nbt import NBTAgent
    from nbt_envs.envs.metrics import run_episode

    for env_id, seeds, kwargs in (("nbt_envs/DoorHandle-v0", (0, 1, 2), {}),
                                  ("nbt_envs/MugCup-v0", (0, 1), {"max_touches": 2})):
        env = gym.make(env_id, **kwargs)
        agent = NBTAgent(env)
        for seed in seeds:
            obs, info = env.reset(seed=seed)
            assert "is_success" not in info
            done = False
            while not done:
                obs, _, term, trunc, info = env.step(agent.act(obs, info))
                done = term or trunc
                assert ("is_success" in info) == done
            assert info["is_success"] == run_episode(env, agent, seed).success
    env = gym.make("nbt_envs/DoorHandle-v0", max_touches=1)
    _, info = env.reset(seed=0)
    masked = np.flatnonzero(~info["action_mask"])
    assert len(masked) > 0                   # a masked no-op that spends the budget
    _, _, term, trunc, info = env.step(int(masked[0]))
    assert trunc and not term and info["action_valid"] is False
    assert info["is_success"] is False
