"""MugCupYaw-v0: the mug's handle at an unknown yaw. The scene edit against MuJoCo's
compiled model, the success rule, the default prior, and the ring of pokes against
MuJoCo's simulated stop: wherever the handle is, the pokes from its side meet it where the
belief's geometry predicts."""

import math

import gymnasium as gym
import mujoco
import numpy as np
import pytest
from conftest import simulated_stops

import nbt_envs
from nbt_envs.envs import task
from nbt_envs.envs.mug_cup_yaw import RING, YAW_BINS, YAWS
from nbt_envs.model.geometry import first_contact_steps
from nbt_envs.model.precompute import tables_for
from nbt_envs.sim.touch import Toucher
from nbt_envs.world.hand import HandModel
from nbt_envs.world.scenes import Scene, build_model

SPEC = task.get("mug_cup_yaw")


def test_the_yaw_turns_the_handle_about_the_vessels_axis_and_nothing_else():
    a = build_model("mug")
    for yaw in (YAWS[1], YAWS[7], 2 * math.pi):
        b = build_model("mug", yaw)
        c, s = math.cos(yaw), math.sin(yaw)
        R = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
        for g in range(a.ngeom):
            name = mujoco.mj_id2name(a, mujoco.mjtObj.mjOBJ_GEOM, g) or ""
            if name.startswith("handle"):
                np.testing.assert_allclose(b.geom_pos[g], R @ a.geom_pos[g], atol=1e-12)
            else:
                np.testing.assert_array_equal(b.geom_pos[g], a.geom_pos[g])
    with pytest.raises(ValueError, match="yaw"):
        build_model("mug", -0.1)
    assert build_model("mug", 0.0).ngeom == build_model("mug").ngeom


def test_the_task_spec_rules():
    assert SPEC.n_models == YAW_BINS + 1 and SPEC.labels[-1] == "cup"
    k = 3
    assert SPEC.model_correct(k, k) and SPEC.model_correct(k, k + 1)
    assert SPEC.model_correct(0, YAW_BINS - 1)                # circular
    assert not SPEC.model_correct(k, k + 2)
    assert not SPEC.model_correct(k, YAW_BINS) and not SPEC.model_correct(YAW_BINS, k)
    pm = np.zeros(YAW_BINS + 1)
    pm[[4, 5]] = 0.4
    pm[YAW_BINS] = 0.2
    assert SPEC.estimated_model(pm) in (4, 5)
    assert SPEC.model_confidence(pm) == pytest.approx(0.8)
    env = gym.make("nbt_envs/MugCupYaw-v0").unwrapped
    env.reset(seed=0)
    p = env.belief.model_probabilities()
    assert p[-1] == pytest.approx(0.5) and np.allclose(p[:-1], 0.5 / YAW_BINS)
    names = [c.name for c in env.candidates]
    assert sum(n.startswith("ring_") for n in names) == RING


@pytest.mark.parametrize("k", [0, 4, 7, 10])
def test_the_ring_finds_the_handle_where_the_geometry_says(k):
    """The mug at yaw bin k, at random offsets of the prior: the ring pokes' predicted
    first-contact step against MuJoCo's simulated stop (within one step), and the pokes
    from the handle's side meet it before the body (they stop earlier than on the cup)."""
    t = tables_for(SPEC, 0.0025, "generated")           # the env's grid (cached)
    sim, own = Scene.build(*SPEC.scenes[k]), Scene.build(*SPEC.scenes[k])
    cup = Scene.build(*SPEC.scenes[YAW_BINS])
    hand = HandModel.from_model(own.model)
    toucher, cup_toucher = Toucher(sim), Toucher(cup)
    rng = np.random.default_rng(k)
    half = np.array(SPEC.half_width)
    offsets = rng.uniform(-half, half, (6, 3))
    ring = [a for a, c in enumerate(t.candidates) if c.name.startswith("ring_")]
    angle = np.array([float(t.candidates[a].name.split("_")[1]) for a in ring])
    gap = np.abs((angle - math.degrees(YAWS[k]) + 180) % 360 - 180)
    agree = total = 0
    for a, g in zip(ring, gap, strict=True):
        if g > 15 and g < 165:
            continue              # the handle's side and the opposite side
        c = t.candidates[a]
        want = first_contact_steps(t.prims[k], hand, c, offsets).astype(int)
        got = simulated_stops(sim, toucher, c, offsets)
        agree += int((np.abs(got - want) <= 1).sum())
        total += len(want)
        on_cup = simulated_stops(cup, cup_toucher, c, offsets)
        if g <= 7.5:              # aimed at the handle: meets it before the body
            assert np.all(got < on_cup), (c.name, got, on_cup)
        if g >= 165:              # from the far side: the body, as on the cup
            assert np.all(np.abs(got - on_cup) <= 1), (c.name, got, on_cup)
    assert total >= 18
    assert agree >= 0.95 * total, f"{agree} of {total}"


def test_nbt_finds_the_class_and_the_yaw():
    from baselines.agents.nbt import NBTAgent
    from nbt_envs.envs.metrics import run_episode

    env = gym.make("nbt_envs/MugCupYaw-v0")
    agent = NBTAgent(env)
    results = [run_episode(env, agent, seed) for seed in range(4)]
    assert sum(r.success for r in results) >= 3, [(r.touches, r.success) for r in results]
    assert nbt_envs.ENV_IDS[-1] == "nbt_envs/MugCupYaw-v0"
