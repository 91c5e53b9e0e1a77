"""Candidates re-aimed at the current belief (paper Section III-C, at every step).

Two oracles: the belief's geometry computed afresh for the translated template (a
re-aimed table must equal it exactly), and MuJoCo's simulated stop (the translated
template's predicted first contact must agree within one step).
"""

import gymnasium as gym
import mujoco
import numpy as np
import pytest
from conftest import simulated_stops

import nbt_envs  # noqa: F401
from nbt_envs.envs import task
from nbt_envs.model.candidates import reaim_extent, reaim_projection, reaim_shift
from nbt_envs.model.geometry import (
    first_contact_reading,
    first_contact_steps,
    first_contact_travel,
    steps_from_travel,
)
from nbt_envs.model.precompute import tables_for
from nbt_envs.model.readings import NORMAL_DIRECTIONS, READING_BIN, decode_reading
from nbt_envs.model.sensing import quantize_travel
from nbt_envs.sim.touch import Toucher
from nbt_envs.world.hand import HandModel
from nbt_envs.world.scenes import Scene

TASKS = ["door_handle", "screwdriver", "mug_cup"]


@pytest.mark.parametrize("name", TASKS)
def test_a_reaimed_table_is_the_geometry_of_the_translated_template(name):
    spec = task.get(name)
    t = tables_for(spec, 0.01, "generated")
    hand = HandModel.from_model(Scene.build(*spec.scenes[0]).model)
    rng = np.random.default_rng(3)
    n = [len(a) for a in t.axes]
    checked = 0
    for a in rng.choice(len(t.candidates), 6, replace=False):
        e = t.extent[a]
        np.testing.assert_array_equal(e, reaim_extent(t.candidates[a], n))
        g = rng.integers(-e, e + 1)
        moved = t.candidates[a].translated(g * t.spacing)
        for m in rng.choice(spec.n_models, min(2, spec.n_models), replace=False):
            want = quantize_travel(first_contact_travel(t.prims[m], hand, moved, t.points),
                                   moved.T)
            # Both sample the plane on the same global lattice: equal, not merely close.
            np.testing.assert_array_equal(t.table(a, g)[m].ravel(), want)
            checked += int(np.any(g))
    assert checked > 0                      # some shift was not the nominal aim
    with pytest.raises(ValueError, match="exceeds its extent"):
        t.table(0, t.extent[0] + 1)


def _simulated(name):
    """For a model ``name`` (a task, or the mug / the cup): its index, the generated tables
    at 1 cm, the belief's hand, a simulation of the model with its toucher, and the
    prior's half-widths."""
    spec = task.get("mug_cup" if name in ("mug", "cup") else name)
    m = spec.labels.index(name) if name in spec.labels else spec.reference_model
    t = tables_for(spec, 0.01, "generated")
    sim, own = Scene.build(*spec.scenes[m]), Scene.build(*spec.scenes[m])
    return (m, t, HandModel.from_model(own.model), sim, Toucher(sim),
            np.array(spec.half_width))


@pytest.mark.parametrize("name", ["door_handle", "screwdriver", "mug", "cup"])
def test_reaimed_candidates_stop_where_the_model_predicts_within_one_step(name):
    """Templates translated by random whole-cell shifts, at random hypotheses: the
    belief's predicted first-contact step against MuJoCo's simulated stop."""
    m, t, hand, sim, toucher, half = _simulated(name)
    rng = np.random.default_rng(11)
    agree = total = contacts = 0
    for a in rng.choice(len(t.candidates), 8, replace=False):
        g = rng.integers(-t.extent[a], t.extent[a] + 1)
        moved = t.candidates[a].translated(g * t.spacing)
        # Hypotheses near the aim: the belief a re-aimed candidate serves is there.
        offsets = np.clip(g * t.spacing + rng.uniform(-0.01, 0.01, (12, 3)), -half, half)
        k = first_contact_steps(t.prims[m], hand, moved, offsets).astype(int)
        agree += int((np.abs(simulated_stops(sim, toucher, moved, offsets) - k) <= 1).sum())
        total += len(k)
        contacts += int(((0 < k) & (k < moved.T)).sum())
    assert agree >= 0.98 * total, f"{agree} of {total}"
    assert contacts > 0.2 * total           # most touch something: the test means something


@pytest.mark.parametrize("name", ["door_handle", "screwdriver", "mug", "cup"])
def test_the_predicted_reading_class_is_what_mujoco_reads(name):
    """The whole-reading IG's classes against the simulator: at random hypotheses near
    re-aimed templates, the normal bin the belief's geometry predicts for the first
    contact lies within 40 degrees of a flagged surface's measured normal (noise-free)
    for >= 75% of real contacts (measured: door 77/77, screwdriver 83/86, mug 75/88, cup
    70/88; the misses are rims, where MuJoCo's normal blends the faces'), and where the
    class tells a position on the hand's face it is within 1.5 bins of the measured
    contact's for >= 80% (door 19/19, screwdriver 52/59, mug 4/4)."""
    m, t, hand, sim, toucher, half = _simulated(name)
    rng = np.random.default_rng(11)
    near = total = placed = told = 0
    for a in rng.choice(len(t.candidates), 14, replace=False):
        g = rng.integers(-t.extent[a], t.extent[a] + 1)
        moved = t.candidates[a].translated(g * t.spacing)
        offsets = np.clip(g * t.spacing + rng.uniform(-0.01, 0.01, (8, 3)), -half, half)
        u, code = first_contact_reading(t.prims[m], hand, moved, offsets)
        assert np.array_equal(u, first_contact_travel(t.prims[m], hand, moved, offsets))
        k = steps_from_travel(u, moved.T)
        for off, kk, c in zip(offsets, k, code, strict=True):
            if not 0 < kk < moved.T:
                continue
            sim.set_object_offset(off)
            r = toucher.execute(moved)
            flagged = np.flatnonzero(r.contact)
            if not r.stopped or not len(flagged):
                continue
            part, nb, du, dv = decode_reading(c)
            normals = np.array([r.direction_to_world(r.normal[s]) for s in flagged])
            total += 1
            near += bool(np.any(normals @ NORMAL_DIRECTIONS[nb] >= np.cos(np.radians(40))))
            if du is not None or dv is not None:
                told += 1
                # The measured contact on the face against the predicted bin.
                mo_R = np.empty(9)
                mujoco.mju_quat2Mat(mo_R, moved.quat)
                centre = hand.centres(float(moved.openings[0]))[part]
                axes = [ax for ax in range(3) if abs(moved.direction @ mo_R.reshape(3, 3)[:, ax])
                        < 0.5]
                rel = np.array([r.position[s] for s in flagged])[:, axes] - centre[axes]
                ok = any(all(w is None or abs(p / READING_BIN - w) <= 1.5
                             for p, w in zip(row, (du, dv), strict=True)) for row in rel)
                placed += ok
    assert total >= 40
    assert near >= 0.75 * total, f"{near} of {total}"
    assert placed >= 0.8 * told, f"{placed} of {told}"


def test_the_shift_is_the_projected_mean_in_whole_cells_within_the_extent():
    a = task.get("door_handle").paper_actions(np.zeros(3), np.full(3, 0.04))[0]
    P = reaim_projection(a)
    d = a.direction
    np.testing.assert_allclose(P @ d, 0.0, atol=1e-12)           # never along the motion
    ext = np.array([[3, 3, 3]])
    g = reaim_shift(P[None], ext, [0.011, -0.004, 0.5], 0.0025)
    want = np.clip(np.rint(P @ [0.011, -0.004, 0.5] / 0.0025), -3, 3)
    np.testing.assert_array_equal(g[0], want)


@pytest.mark.parametrize("env_id", ["nbt_envs/DoorHandle-v0", "nbt_envs/Screwdriver-v0"])
def test_the_env_reaims_its_candidates_at_the_belief_after_every_touch(env_id):
    env = gym.make(env_id, grid_spacing=0.01)
    base = env.unwrapped
    inf = base.inference
    pinch = np.array([c.kind == "pinch" for c in inf.templates])

    def expected():
        pz = base.belief.position_marginal().sum(axis=(0, 1))
        top = inf.axes[2][np.flatnonzero(np.cumsum(pz) >= 0.995 * pz.sum())[0]]
        return reaim_shift(np.stack([reaim_projection(c) for c in inf.templates]),
                           inf.tables.extent, base.belief.mean(), 0.01, pinch, top)

    env.reset(seed=2)
    np.testing.assert_array_equal(inf.shifts[~pinch], 0)        # the prior's mean: nominal
    np.testing.assert_array_equal(inf.shifts, expected())       # pinches above its top
    rng = np.random.default_rng(0)
    for _ in range(3):
        allowed = np.flatnonzero(base.action_masks())
        _, _, term, trunc, _ = env.step(int(rng.choice(allowed)))
        want = expected()
        np.testing.assert_array_equal(inf.shifts, want)
        for k in range(len(base.candidates)):
            np.testing.assert_allclose(base.candidates[k].positions,
                                       inf.templates[k].positions + want[k] * 0.01)
            np.testing.assert_array_equal(inf.travel[k],
                                          inf.tables.table(k, want[k]).reshape(
                                              inf.n_models, -1))
        if term or trunc:
            break
    assert np.any(inf.shifts)                                   # it did move
    fixed = gym.make(env_id, grid_spacing=0.01, reaim=False)
    fixed.reset(seed=2)
    fixed.step(int(np.flatnonzero(fixed.unwrapped.action_masks())[0]))
    np.testing.assert_array_equal(fixed.unwrapped.inference.shifts, 0)
    with pytest.raises(ValueError, match="reaim must be True or False"):
        gym.make(env_id, grid_spacing=0.01, reaim="yes")


@pytest.mark.parametrize("name", [s.name for s in task.benchmark_tasks()])
def test_every_paper_action_is_feasible_at_reset_under_the_default_prior(name):
    env = gym.make(f"nbt_envs/{task.get(name).env_id}", action_set="paper").unwrapped
    env.reset(seed=0)
    mass = env.inference.blocked_mass(env.belief)
    assert env.action_masks().all(), dict(zip([c.name for c in env.candidates], mass, strict=True))
    assert mass.max() == 0.0                # clear for the whole prior, not just 99% of it


def test_a_pinch_closes_above_the_highest_table_the_belief_holds():
    env = gym.make("nbt_envs/Screwdriver-v0", action_set="paper", grid_spacing=0.005)
    base = env.unwrapped
    inf = base.inference
    k = [c.name for c in base.candidates].index("pinch")
    env.reset(seed=0)
    assert inf.shifts[k, 2] * 0.005 == pytest.approx(0.03)     # the prior's top: +30 mm
    # A belief sure of z = -10 mm: the pinch comes down with it.
    z = inf.axes[2]
    log = np.full(inf.shape, -np.inf)
    log[..., np.argmin(np.abs(z + 0.01))] = 0.0
    inf.reaim(inf.new_belief(log))
    assert inf.shifts[k, 2] * 0.005 == pytest.approx(-0.01)
    assert base.candidates[k].positions[0, 2] == pytest.approx(
        inf.templates[k].positions[0, 2] - 0.01)


@pytest.mark.parametrize("action_set", ["generated", "paper"])
@pytest.mark.parametrize("name", TASKS)
def test_the_memory_estimate_bounds_the_extended_tables(name, action_set):
    from nbt_envs.model.tables import BYTES_PER_CELL, memory_estimate
    spec = task.get(name)
    t = tables_for(spec, 0.01, action_set)
    cells, estimate = memory_estimate(spec, 0.01, action_set)
    assert cells == spec.n_models * len(t.points)
    K = len(t.candidates)
    biggest = max(int(np.prod(d)) for d in t.dims) * spec.n_models
    need = (t.travel.nbytes + t.reading.nbytes + 3 * K * cells + 8 * biggest
            + BYTES_PER_CELL * cells)
    assert need <= estimate, (need, estimate)
