"""Scenes: compile, step warning-free, parametric radius, mug vs cup, packaging."""

import os
from pathlib import Path

import mujoco
import numpy as np
import pytest

import nbt_envs
from nbt_envs.envs.screwdriver import RADIUS_RANGE
from nbt_envs.sim.drive import Hand
from nbt_envs.world.scenes import (
    SCENES,
    Scene,
    build_model,
    load_model,
    scene_path,
    xml_dir,
)


def test_xml_ships_inside_the_package():
    root = Path(nbt_envs.__file__).parent
    assert xml_dir() == root / "xml"
    assert not (xml_dir() / "__init__.py").exists()
    for name in SCENES:
        assert scene_path(name).is_file()
    assert (xml_dir() / "hand.xml").is_file()
    assert (xml_dir() / "common" / "materials.xml").is_file()


def test_every_scene_loads_from_another_directory(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    for name in SCENES:
        model = build_model(name)
        assert model.nbody > 3


@pytest.mark.parametrize("name", SCENES)
def test_scene_steps_one_second_warning_free_under_random_hand_motion(name):
    scene = Scene.build(name, value=0.011 if name == "screwdriver" else None)
    m, d = scene.model, scene.data
    hand = Hand(m)
    rng = np.random.default_rng(7)
    # Start just in front of / above the object so that the random motion touches it.
    start = scene.nominal_position + {"door_handle": [-0.06, -0.2, 0.05]}.get(name, [0.0, 0.0, 0.2])
    hand.place(d, start, [1, 0, 0, 0], 0.05)
    mujoco.mj_forward(m, d)
    toward = scene.nominal_position - start
    steps = round(1.0 / m.opt.timestep)
    for _ in range(0, steps, 25):
        v = rng.normal(0.0, 0.1, 3) + 0.5 * toward
        hand.command(d, v, rng.normal(0.0, 0.05))
        mujoco.mj_step(m, d, 25)
    assert d.time == pytest.approx(1.0, abs=m.opt.timestep)
    assert d.warning.number.sum() == 0, d.warning.number
    assert np.all(np.isfinite(d.qpos)) and np.all(np.isfinite(d.sensordata))


def _array_fields(model):
    out = {}
    for name in dir(model):
        if name.startswith("_"):
            continue
        try:
            value = getattr(model, name)
        except Exception:
            continue
        if isinstance(value, np.ndarray):
            out[name] = value
    return out


def test_radius_variants_change_the_geometry_and_nothing_else():
    a, b = build_model("screwdriver", 0.009), build_model("screwdriver", 0.019)
    handle = a.geom("handle").id
    obj = a.body("object").id
    fa, fb = _array_fields(a), _array_fields(b)
    assert fa.keys() == fb.keys()
    changed = {k for k in fa if fa[k].shape != fb[k].shape or not np.array_equal(fa[k], fb[k])}
    # Geometry of the handle, its consequences for mass and inertia (constant
    # density), the body's resting height, and quantities MuJoCo derives from them.
    allowed = {"geom_size", "geom_rbound", "geom_aabb", "body_pos", "body_mass", "body_inertia",
               "body_ipos", "body_iquat", "body_subtreemass", "body_invweight0",
               "dof_invweight0", "qpos0", "qpos_spring", "stat", "geom_pos", "geom_quat",
               "dof_M0", "geom_margin", "bvh_aabb", "dof_length", "cam_poscom0",
               "light_poscom0"}
    assert changed <= allowed, changed - allowed
    assert a.geom_size[handle, 0] == pytest.approx(0.009)
    assert b.geom_size[handle, 0] == pytest.approx(0.019)
    rows = np.flatnonzero(np.any(a.geom_size != b.geom_size, axis=1))
    assert rows.tolist() == [handle]
    for f in ("body_pos", "body_mass"):
        assert np.flatnonzero(np.any(np.atleast_2d(fa[f].T).T != np.atleast_2d(fb[f].T).T,
                                     axis=1)).tolist() == [obj]
    # The handle rests on the table: its axis is at table height + r.
    for r, model in ((0.009, a), (0.019, b)):
        scene = Scene(name="screwdriver", model=model, data=mujoco.MjData(model), value=r)
        table_top = scene.data.mocap_pos[model.body_mocapid[model.body("table").id], 2]
        assert scene.object_position()[2] - table_top == pytest.approx(r, abs=3e-4)


def test_radius_range_is_enforced():
    lo, hi = RADIUS_RANGE
    build_model("screwdriver", lo)
    build_model("screwdriver", hi)
    for bad in (lo - 1e-4, hi + 1e-4, float("nan"), "wide", None if False else -0.01):
        with pytest.raises(ValueError, match="radius"):
            build_model("screwdriver", bad)
    with pytest.raises(ValueError, match="'cup' has no build-time parameter"):
        build_model("cup", 0.01)


def test_mug_and_cup_differ_only_by_the_handle():
    mug, cup = build_model("mug"), build_model("cup")
    names = lambda m: [m.geom(i).name for i in range(m.ngeom)]
    extra = sorted(set(names(mug)) - set(names(cup)))
    assert extra == ["handle_grip", "handle_lower", "handle_upper"]
    assert set(names(cup)) <= set(names(mug))
    for g in names(cup):
        gm, gc = mug.geom(g), cup.geom(g)
        for field in ("type", "size", "pos", "quat", "friction", "contype", "conaffinity",
                      "matid", "bodyid", "solref", "solimp"):
            assert np.array_equal(getattr(gm, field), getattr(gc, field)), (g, field)
    # The handle sits on the side away from the viewer (+y, the camera looks along +y).
    cam = mug.camera("viewer").id
    d = mujoco.MjData(mug)
    mujoco.mj_forward(mug, d)
    view = -d.cam_xmat[cam].reshape(3, 3)[:, 2]
    view[2] = 0.0
    view /= np.linalg.norm(view)
    obj = d.xpos[mug.body("object").id]
    handle = d.geom_xpos[mug.geom("handle_grip").id]
    assert np.dot(handle - obj, view) > 0.06   # behind the vessel's axis, past its wall
    assert mug.nbody == cup.nbody and mug.njnt == cup.njnt


def test_free_objects_rest_on_the_table():
    for name in ("mug", "cup", "screwdriver"):
        scene = Scene.build(name)
        p0 = scene.object_position()
        mujoco.mj_step(scene.model, scene.data, 500)
        assert np.linalg.norm(scene.object_position() - p0) < 1e-4
        assert scene.data.warning.number.sum() == 0


def test_object_offset_moves_object_and_table():
    scene = Scene.build("mug")
    off = np.array([0.02, -0.01, 0.03])
    scene.set_object_offset(off)
    assert np.allclose(scene.object_position(), scene.nominal_position + off)
    table = scene.model.body("table").id
    assert np.allclose(scene.data.xpos[table], scene.model.body_pos[table] + off)
    for bad in ([0, 0], [0, 0, np.nan], "x"):
        with pytest.raises(ValueError, match="offset"):
            scene.set_object_offset(bad)


def test_bad_scene_inputs_raise_clear_errors(tmp_path):
    with pytest.raises(ValueError, match="scene name 'kettle' is unknown; allowed: door_handle"):
        build_model("kettle")
    missing = tmp_path / "nope.xml"
    with pytest.raises(ValueError, match="nope.xml' does not exist"):
        load_model(missing)
    broken = tmp_path / "broken.xml"
    broken.write_text("<mujoco><worldbody><geom type='box' size='1'></worldbody>")
    with pytest.raises(ValueError, match="broken.xml"):
        load_model(broken)
    invalid = tmp_path / "invalid.xml"
    invalid.write_text("<mujoco><worldbody><geom type='sphere' size='-1'/></worldbody></mujoco>")
    with pytest.raises(ValueError, match="invalid.xml"):
        load_model(invalid)
    assert os.path.exists(invalid)


CONTACTS_4_0 = Path(__file__).resolve().parent / "fixtures" / "contacts_4_0.json"


@pytest.mark.parametrize("name", SCENES)
def test_hand_contacts_are_the_ones_mujoco_4_0_mixed(name):
    # The oracle: every hand contact MuJoCo 4.0 simulated when the hand collided
    # dynamically (solmix 100, tests/fixtures/make_contacts_4_0.py). The explicit pairs
    # must carry exactly those parameters on whichever 4.x runs the tests.
    import json

    recorded = json.loads(CONTACTS_4_0.read_text())["scenes"][name]
    m = build_model(name)
    gname = lambda g: mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, int(g))
    pairs = {"|".join(sorted((gname(a), gname(b)))): p
             for p, (a, b) in enumerate(zip(m.pair_geom1, m.pair_geom2, strict=True))}
    hand = {"palm", "finger_left", "finger_right"}
    checked = 0
    for key, want in recorded.items():
        if not hand & set(key.split("|")):
            continue                     # the object on the table: not the hand's
        p = pairs[key]
        assert m.pair_dim[p] == want["condim"], key
        np.testing.assert_allclose(m.pair_friction[p], want["friction"], rtol=0, atol=1e-15)
        np.testing.assert_allclose(m.pair_solref[p], want["solref"], rtol=1e-12, atol=0)
        np.testing.assert_allclose(m.pair_solimp[p], want["solimp"], rtol=1e-12, atol=0)
        checked += 1
    assert checked >= 5
    # Nothing of the hand collides outside its pairs.
    h = Hand(m)
    assert np.all(m.geom_contype[h.geoms] == 0) and np.all(m.geom_conaffinity[h.geoms] == 0)


def test_every_hand_geom_pairs_with_every_geom_it_can_touch():
    # Brute force over the compiled geoms: a pair exists exactly for each (hand collision
    # geom, other geom) that the 4.0 hand's contype 2 / conaffinity 1 admitted.
    m = build_model("mug")
    h = Hand(m)
    hand_col = [g for g in h.geoms if mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, int(g))
                in ("palm", "finger_left", "finger_right")]
    want = {frozenset((int(a), b)) for a in hand_col for b in range(m.ngeom) if not h.is_hand_geom[b]
            and ((2 & m.geom_conaffinity[b]) or (m.geom_contype[b] & 1))}
    got = {frozenset(p) for p in zip(m.pair_geom1.tolist(), m.pair_geom2.tolist(), strict=True)}
    assert got == want and m.npair == len(want)
    # Idempotent: a spec made explicit twice has the same pairs.
    from nbt_envs.world.scenes import build_spec, explicit_hand_contacts

    spec = build_spec("mug")
    assert explicit_hand_contacts(spec) == 0
    assert spec.compile().npair == m.npair
