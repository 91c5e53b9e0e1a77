"""The belief's model of any touch, on demand (nbt_envs.model.ondemand). Oracles: a template's
precomputed table and update (its own pose must give them exactly), and MuJoCo's simulated
stop for touches no template has (within one step for >= 98%)."""

import numpy as np
import pytest
from conftest import simulated_stops

import nbt_envs  # noqa: F401
from nbt_envs.envs import task
from nbt_envs.model.belief import Belief
from nbt_envs.model.geometry import first_contact_steps, steps_from_travel
from nbt_envs.model.inference import InferenceModel
from nbt_envs.model.ondemand import TouchModels, pose_key, touch_tables
from nbt_envs.model.precompute import tables_for
from nbt_envs.model.sensing import TRAVEL_QUANTUM, MeasurementModel, travel_range
from nbt_envs.sim.touch import Toucher
from nbt_envs.world.actions import POKE_SURFACES, poke
from nbt_envs.world.hand import HandModel
from nbt_envs.world.scenes import Scene
from nbt_envs.world.sensors import SensorNoise

NOISE = SensorNoise(alpha=0.005, beta=0.02, sigma_p=0.001, sigma_n=0.05)   # the envs' own


def _setup(name, spacing=0.01):
    spec = task.get(name)
    t = tables_for(spec, spacing, "generated")
    hand = HandModel.from_model(Scene.build(*spec.scenes[0]).model)
    mm = MeasurementModel.for_grid(NOISE, spacing)
    return spec, t, hand, mm


@pytest.mark.parametrize("name", ["door_handle", "screwdriver"])
def test_a_templates_own_pose_gives_its_precomputed_table_and_update(name):
    spec, t, hand, mm = _setup(name)
    models = TouchModels(t, mm, spec.n_models, hand)
    full = InferenceModel(t, mm, spec.n_models, reaim=False)
    rng = np.random.default_rng(5)
    for a in rng.choice(len(t.candidates), 3, replace=False):
        one = models.model(t.candidates[a])
        np.testing.assert_array_equal(one.tables.table(0), t.table(a))
        # The same reading classes up to their labels: one partition of the cells.
        mine, theirs = one.tables.table(0, reading=True), t.table(a, reading=True)
        pairs = set(zip(mine.ravel().tolist(), theirs.ravel().tolist(), strict=True))
        assert len(pairs) == len({p[0] for p in pairs}) == len({p[1] for p in pairs})
        # Eq. 2 with a reading from MuJoCo's touch: the same posterior, bit for bit.
        sim = Scene.build(*spec.scenes[spec.reference_model])
        sim.set_object_offset(rng.uniform(-1, 1, 3) * 0.5 * np.array(spec.half_width))
        z = Toucher(sim).execute(t.candidates[a], NOISE,
                                 np.random.default_rng(int(a))).measurement()
        b1, b2 = Belief(t.axes, spec.n_models), Belief(t.axes, spec.n_models)
        full.update(b1, int(a), z)
        one.update(b2, 0, z)
        np.testing.assert_array_equal(b1.log, b2.log)
        assert b1.entropy_bits() < Belief(t.axes, spec.n_models).entropy_bits()  # it told


@pytest.mark.parametrize("name", ["door_handle", "screwdriver", "mug_cup"])
def test_touches_no_template_has_stop_where_the_model_predicts_within_one_step(name):
    """Pokes from random directions above the table (or the robot's side of the door),
    random rolls and surfaces, aimed at random points of the prior box: the on-demand
    table's first contact at random hypotheses against MuJoCo's simulated stop."""
    spec, t, hand, mm = _setup(name)
    models = TouchModels(t, mm, spec.n_models, hand)
    m = spec.reference_model
    sim = Scene.build(*spec.scenes[m])
    toucher = Toucher(sim)
    half = np.array(spec.half_width)
    rng = np.random.default_rng(17)
    agree = total = contacts = 0
    for i in range(10):
        while True:
            d = rng.normal(size=3)
            d /= np.linalg.norm(d)
            side = np.asarray(spec.approach if spec.approach is not None else [0, 0, 1.0])
            if d @ -side > 0.3:                        # moving towards the object's front
                break
        target = t.origin + rng.uniform(-0.5, 0.5, 3) * half
        a = poke(f"random{i}", POKE_SURFACES[i % len(POKE_SURFACES)], target, d, half,
                 float(rng.uniform(-np.pi, np.pi)), hand=hand)
        table = models.model(a).tables.table(0)[m]
        cells = rng.choice(table.size, 12, replace=False)
        offsets = t.points[cells]
        k = first_contact_steps(t.prims[m], hand, a, offsets).astype(int)
        # The table is that geometry on the lattice: its step at each cell is within one.
        got = steps_from_travel(table.ravel()[cells] / TRAVEL_QUANTUM, a.T).astype(int)
        assert np.all(np.abs(got - k) <= 1), (got, k)
        agree += int((np.abs(simulated_stops(sim, toucher, a, offsets) - k) <= 1).sum())
        total += len(k)
        contacts += int(((0 < k) & (k < a.T)).sum())
    assert agree >= 0.98 * total, f"{agree} of {total}"
    assert contacts > 0.2 * total, contacts      # most touch something: the test means it


def test_the_cache_keeps_the_recent_touches_and_computes_each_once():
    spec, t, hand, mm = _setup("door_handle")
    models = TouchModels(t, mm, spec.n_models, hand, size=2)
    a, b, c = t.candidates[0], t.candidates[1], t.candidates[2]
    first = models.model(a)
    assert models.model(a) is first and models.built == 1
    near = a.translated(np.full(3, 1e-6))                 # within the pose resolution
    assert pose_key(near) == pose_key(a) and models.model(near) is first
    models.model(b)
    models.model(c)                                      # a goes: the least recent
    assert len(models) == 2 and models.built == 3
    assert models.model(a) is not first and models.built == 4
    with pytest.raises(ValueError, match="size"):
        TouchModels(t, mm, spec.n_models, hand, size=0)
    with pytest.raises(ValueError, match="TouchAction"):
        touch_tables(t, hand, "poke")


def test_the_models_threads_give_the_one_threads_tables(monkeypatch):
    # The models of a touch are computed a thread each: the tables do not depend on it.
    spec, t, hand, _ = _setup("screwdriver")
    touch = poke("any", "tips", np.array(t.origin), np.array([0.3, -0.2, -1.0]),
                 spec.half_width, 0.4, hand=hand)
    got = []
    for threads in ("1", "3"):
        monkeypatch.setenv("NBT_ENVS_THREADS", threads)
        one = touch_tables(t, hand, touch)
        got.append((one.travel.copy(), one.reading.copy()))
    np.testing.assert_array_equal(got[0][0], got[1][0])
    np.testing.assert_array_equal(got[0][1], got[1][1])
    assert len(got[0][0]) == spec.n_models * len(t.points) and spec.n_models > 3


def test_tables_at_some_cells_are_the_full_tables_there_and_untouched_elsewhere():
    spec, t, hand, _ = _setup("mug_cup")
    touch = poke("any", "palm", np.array(t.origin), np.array([-0.5, 0.4, -1.0]),
                 spec.half_width, -0.7, hand=hand)
    full = touch_tables(t, hand, touch)
    cells = np.random.default_rng(3).random((spec.n_models, len(t.points))) < 0.3
    part = touch_tables(t, hand, touch, cells)
    keep = cells.ravel()
    np.testing.assert_array_equal(part.travel[keep], full.travel[keep])
    assert (~keep).any() and (part.travel[~keep] == travel_range(touch.T)[1]).all()
    # The kept cells' reading classes: the same partition as the full table's.
    pairs = set(zip(part.reading[keep].tolist(), full.reading[keep].tolist(), strict=True))
    assert len(pairs) == len({p[0] for p in pairs}) == len({p[1] for p in pairs})
    cells[0] = False                              # a model without a cell: never touched
    none = touch_tables(t, hand, touch, cells)
    n = len(t.points)
    assert (none.travel[:n] == travel_range(touch.T)[1]).all()
    np.testing.assert_array_equal(none.travel[n:], part.travel[n:])
    with pytest.raises(ValueError, match="cells must be a bool array of shape"):
        touch_tables(t, hand, touch, cells[:, :10])
