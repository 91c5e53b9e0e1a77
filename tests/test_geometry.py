"""The belief's geometry against MuJoCo: ray entry, signed distance, first contact."""

import math

import mujoco
import numpy as np
import pytest
from conftest import poke, simulated_stops, surface_distance

from nbt_envs.model.geometry import (
    Primitive,
    first_contact_steps,
    object_primitives,
    ray_interval,
    signed_distance,
)
from nbt_envs.sim.touch import Toucher
from nbt_envs.world.actions import TouchAction
from nbt_envs.world.hand import HandModel, orientation_for
from nbt_envs.world.scenes import Scene

G = mujoco.mjtGeom
TABLE = 0.75


def _random_rotation(rng):
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    R = np.zeros(9)
    mujoco.mju_quat2Mat(R, q)
    return R.reshape(3, 3)


@pytest.mark.parametrize("kind, size", [
    (G.mjGEOM_BOX, [0.02, 0.01, 0.03]), (G.mjGEOM_CYLINDER, [0.015, 0.03, 0]),
    (G.mjGEOM_CAPSULE, [0.01, 0.02, 0]), (G.mjGEOM_SPHERE, [0.02, 0, 0])])
def test_ray_entry_matches_mujoco_ray_geom(kind, size):
    rng = np.random.default_rng(int(kind))
    prim = Primitive("p", kind, rng.normal(0, 0.01, 3), _random_rotation(rng), np.array(size, float))
    hits = 0
    for _ in range(300):
        a = rng.normal(size=3)
        a /= np.linalg.norm(a)
        # Origins well outside the primitive, aimed near it.
        o = prim.pos - 0.1 * a + rng.normal(0, 0.012, 3)
        t_in, t_out = ray_interval(prim, o[None], a)
        want = mujoco.mju_rayGeom(prim.pos, prim.rot.ravel(), prim.size, o, a, kind)
        if want < 0:
            assert t_in[0] > t_out[0] or t_out[0] < 0
        else:
            hits += 1
            assert t_in[0] == pytest.approx(want, abs=1e-9)
            assert t_out[0] >= t_in[0]
    assert hits > 50


def test_signed_distance_matches_the_closed_form_oracle_and_its_normal_is_the_gradient():
    scene = Scene.build("mug")
    m, d = scene.model, scene.data
    prims = object_primitives(m, d)
    rng = np.random.default_rng(3)
    pts = scene.nominal_position + rng.uniform([-0.07, -0.07, -0.01], [0.07, 0.09, 0.11], (400, 3))
    dist, normal = signed_distance(prims, pts)
    names = [p.name for p in prims]
    gids = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, n) for n in names]
    for p, dd in zip(pts, dist, strict=True):
        oracle = min(surface_distance(m, d, g, p) for g in gids)
        if dd > 0:   # outside the union: its distance is the nearest surface's
            assert dd == pytest.approx(oracle, abs=1e-9)
    # The normal is the gradient of the distance where it is smooth.
    h = 1e-6
    outside = np.flatnonzero(dist > 1e-3)[:100]
    for i in outside:
        grad = np.array([(signed_distance(prims, pts[i] + h * e)[0][0]
                          - signed_distance(prims, pts[i] - h * e)[0][0]) / (2 * h)
                         for e in np.eye(3)])
        np.testing.assert_allclose(normal[i], grad, atol=1e-4)
    np.testing.assert_allclose(np.linalg.norm(normal, axis=1), 1.0, atol=1e-9)


def _actions():
    r = 0.014
    q_y = orientation_for("palm", [0, 0, -1], math.pi / 2)
    return {
        "door_handle": [
            poke("top", "tip_left", [-0.06, -0.055, 1.01], [0, 0, -1], back=0.06, past=0.06),
            poke("front", "tip_left", [-0.07, -0.065, 1.0], [0, 1, 0], back=0.06, past=0.06),
            poke("palm_top", "palm", [-0.06, -0.055, 1.01], [0, 0, -1], back=0.06, past=0.06,
                 opening=0.06, roll="level")],
        "mug": [
            poke("rim", "palm", [0.0, 0.0, TABLE + 0.095], [0, 0, -1], opening=0.12, back=0.05,
                 past=0.05),
            poke("side", "tip_left", [-0.04, 0.0, 0.8], [1, 0, 0], roll="level", back=0.05,
                 past=0.05),
            poke("handle", "tip_left", [0.0, 0.071, 0.8], [0, -1, 0], roll="level", back=0.05,
                 past=0.05)],
        "screwdriver": [
            poke("top", "tip_left", [0.0, 0.0, TABLE + 2 * r], [0, 0, -1], roll=math.pi / 2,
                 back=0.05, past=0.05),
            TouchAction.line("pinch", "pinch", "finger_left", [0, 0, TABLE + 0.085],
                             [0, 0, TABLE + 0.085], q_y, 0.12, opening_end=0.0),
            TouchAction.line("cage", "cage", "tip_left", [0, 0, TABLE + 0.2],
                             [0, 0, TABLE + 0.05], q_y, 0.12)],
    }


@pytest.mark.parametrize("name", ["door_handle", "screwdriver", "mug", "cup"])
def test_predicted_first_contact_is_the_simulated_stop_within_one_step(name):
    actions = _actions()["mug" if name == "cup" else name]
    sim, own = Scene.build(name), Scene.build(name)   # the belief builds its own copy
    prims = object_primitives(own.model, own.data)
    hand = HandModel.from_model(own.model)
    toucher = Toucher(sim)
    rng = np.random.default_rng(7)
    offsets = rng.uniform(-0.03, 0.03, (60, 3))
    agree = total = contacts = 0
    for action in actions:
        k = first_contact_steps(prims, hand, action, offsets).astype(int)
        agree += int((np.abs(simulated_stops(sim, toucher, action, offsets) - k) <= 1).sum())
        total += len(k)
        contacts += int((k < action.T).sum())
    assert agree >= 0.98 * total, f"{agree} of {total}"
    assert 0.3 * total < contacts   # most hypotheses are touched: the test means something


def test_an_action_the_model_cannot_represent_is_refused():
    own = Scene.build("door_handle")
    prims = object_primitives(own.model, own.data)
    hand = HandModel.from_model(own.model)
    q = orientation_for("palm", [0, 0, -1])
    diagonal = TouchAction.line("diag", "poke", "palm", [0, -0.1, 1.1], [0.05, -0.05, 1.0], q, 0.1)
    with pytest.raises(ValueError, match="hand's axes"):
        first_contact_steps(prims, hand, diagonal, np.zeros((1, 3)))
    with pytest.raises(ValueError, match="resolution"):
        first_contact_steps(prims, hand, diagonal, np.zeros((1, 3)), resolution=0.0)


def near_surface_distance_fast(prims, z, axes, cutoff):
    # The compiled distance of the belief update (its scratch array), for one model.
    from nbt_envs.model._kernels import tactile_factor_all
    from nbt_envs.model.geometry import PackedPrimitives
    pk = PackedPrimitives.of([prims])
    shape = (1, *(len(a) for a in axes))
    best, nterm, out = np.empty(shape), np.empty(shape), np.ones(int(np.prod(shape)))
    sensor = np.array([cutoff, 1e-3, 0.05, 0.0, -9.0, 2e-3, 1.8e-3])  # kernel_params' order
    tactile_factor_all(pk.arrays, np.asarray(z, float), np.array([0.0, 0.0, 1.0]),
                       tuple(axes), sensor, best, nterm, out)
    return best[0]


@pytest.mark.parametrize("name", ["door_handle", "mug", "screwdriver"])
def test_near_surface_distance_equals_the_full_evaluation_within_the_cutoff(name):
    from nbt_envs.model.geometry import near_surface_distance
    scene = Scene.build(name)
    prims = object_primitives(scene.model, scene.data)
    axes = [np.linspace(-0.03, 0.03, 13)] * 3
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    rng = np.random.default_rng(11)
    cutoff = 0.005
    hits = 0
    for _ in range(5):
        # A point near the surface of a random primitive.
        p = prims[rng.integers(len(prims))]
        if p.kind == G.mjGEOM_PLANE:
            p = prims[0]
        z = p.pos + rng.normal(0, 0.02, 3)
        d, n = near_surface_distance(prims, z, axes, cutoff)
        fast = near_surface_distance_fast(prims, z, axes, cutoff)
        full, full_n = signed_distance(prims, z - grid)
        near = np.abs(full) <= cutoff
        for dd in (d, fast):
            np.testing.assert_allclose(dd.ravel()[near], full[near], atol=1e-12)
        np.testing.assert_allclose(n.reshape(-1, 3)[near], full_n[near], atol=1e-12)
        assert np.all(np.isinf(d.ravel()[~near]))
        assert np.all(np.abs(fast.ravel()[~near]) > cutoff)
        hits += near.sum()
    assert hits > 20


def test_a_hypothesis_first_contact_does_not_depend_on_the_other_hypotheses():
    """The plane's lattice is global (point k at k x resolution): a hypothesis reads the
    same rays alone, in a pair, or in the default grid's extended table, so a re-aimed
    table is exactly the translated template's geometry at the default 2.5 mm too. The
    door's faces sit at round millimetres on the lattice, where a lattice anchored at a
    batch's own minimum hit or missed a face by ulps (175 cells of this template)."""
    from nbt_envs.envs import task
    from nbt_envs.model.geometry import first_contact_reading, first_contact_travel
    from nbt_envs.model.precompute import tables_for
    from nbt_envs.model.sensing import quantize_travel

    spec = task.get("door_handle")
    t = tables_for(spec, 0.0025, "generated")
    hand = HandModel.from_model(Scene.build(*spec.scenes[0]).model)
    k = next(i for i, c in enumerate(t.candidates) if c.name == "poke_handle_rose_side3_tips_r0")
    a = t.candidates[k]
    x = np.array([[-0.02, 0.03, -0.04]])
    alone = first_contact_reading(t.prims[0], hand, a, x)
    rng = np.random.default_rng(5)
    for other in ([0.05, 0, 0], [-0.05, 0, 0], [0, 0, 0.05], [0, 0, -0.05],
                  *rng.uniform(-0.06, 0.06, (4, 3))):
        pair = first_contact_reading(t.prims[0], hand, a, np.vstack([x, x + other]))
        assert pair[0][0] == alone[0][0] and pair[1][0] == alone[1][0], (other, pair, alone)
    for g in ([0, 0, 0], [3, 0, -2], [-4, 0, 5]):
        moved = a.translated(np.array(g) * t.spacing)
        want = quantize_travel(first_contact_travel(t.prims[0], hand, moved, t.points), a.T)
        np.testing.assert_array_equal(t.table(k, g)[0].ravel(), want)


def test_reading_classes_are_the_ranks_of_the_codes():
    """Local class ids: a touched cell's id is the rank of its code among the template's
    distinct codes (by sorting, the oracle), position bins dropped past 255 classes,
    untouched cells 0."""
    from nbt_envs.model.geometry import strip_position
    from nbt_envs.model.tables import MAX_READINGS, reading_classes

    rng = np.random.default_rng(0)
    for n_codes in (1, 5, 255, 256, 400):
        for miss in (0.0, 0.3, 1.0):
            c = rng.choice(rng.choice(786432, n_codes, replace=False), 5000)
            c[rng.random(5000) < miss] = -1
            touched = c >= 0
            want = np.where(touched, c, -1)
            if len(np.unique(c[touched])) > MAX_READINGS:
                want = np.where(touched, strip_position(c), -1)
            ranks = np.searchsorted(np.unique(want[touched]), want)
            np.testing.assert_array_equal(reading_classes(c), np.where(touched, ranks, 0))
