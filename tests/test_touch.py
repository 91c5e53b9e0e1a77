"""Touch execution: contact where expected, geometric truth, noise rates, safety, errors."""

import math

import numpy as np
import pytest
from conftest import poke, surface_distance

from nbt_envs.sim.touch import TouchAction, TouchConfig, Toucher, execute_touch
from nbt_envs.world.hand import SURFACES, orientation_for
from nbt_envs.world.scenes import Scene
from nbt_envs.world.sensors import SensorNoise

R_SD = 0.012          # screwdriver radius used below
TABLE = 0.75          # nominal table-top height


def expected_stop(action_fraction, T=40):
    return math.ceil(action_fraction * (T - 1) - 1e-9)


def contact_surfaces(reading):
    return {SURFACES[i] for i in np.flatnonzero(reading.contact)}


def touched_names(scene, reading):
    return {scene.model.geom(g).name for g in reading.touched_geoms if g >= 0}


# (scene, action factory, expected surfaces, expected geoms, expected stop index or None)
def _cases():
    door_top = lambda: poke("top", "tip_left", [-0.06, -0.055, 1.01], [0, 0, -1])
    door_front = lambda: poke("front", "tip_left", [-0.07, -0.065, 1.0], [0, 1, 0])
    door_slab = lambda: poke("slab", "tip_left", [-0.4, 0.0, 0.9], [0, 1, 0])
    mug_rim = lambda: poke("rim", "palm", [0.0, 0.0, TABLE + 0.095], [0, 0, -1], opening=0.12)
    mug_side = lambda: poke("side", "tip_left", [-0.04, 0.0, 0.8], [1, 0, 0], roll="level")
    mug_handle = lambda: poke("handle", "tip_left", [0.0, 0.071, 0.8], [0, -1, 0], roll="level")
    sd_top = lambda: poke("top", "tip_left", [0.0, 0.0, TABLE + 2 * R_SD], [0, 0, -1], roll=math.pi / 2)
    q_y = orientation_for("palm", [0, 0, -1], math.pi / 2)  # fingers slide along world y
    sd_pinch = lambda: TouchAction.line(
        "pinch", "pinch", "finger_left", [0, 0, TABLE + 0.085], [0, 0, TABLE + 0.085], q_y, 0.12,
        opening_end=0.0)
    sd_cage = lambda: TouchAction.line(
        "cage", "cage", "tip_left", [0, 0, TABLE + 0.2], [0, 0, TABLE + 0.05], q_y, 0.12)
    frac = 0.1 / 0.13
    return [
        ("door_handle", door_top, {"tip_left", "tip_right"}, {"handle_lever"}, expected_stop(frac)),
        ("door_handle", door_front, {"tip_left", "tip_right"}, {"handle_lever"}, expected_stop(frac)),
        ("door_handle", door_slab, {"tip_left", "tip_right"}, {"door_slab"}, expected_stop(frac)),
        ("mug", mug_rim, {"palm"}, None, expected_stop(frac)),
        ("cup", mug_rim, {"palm"}, None, expected_stop(frac)),
        # The wall curves away from the right tip (12 mm along the tangent): 1.8 mm short.
        ("mug", mug_side, {"tip_left"}, None, expected_stop(frac)),
        # The grip is a 5 mm capsule: the right tip, 12 mm to the side, passes it.
        ("mug", mug_handle, {"tip_left"}, {"handle_grip"}, expected_stop(frac)),
        # Across the handle the right tip's edge is 6 mm off the crest: 1.6 mm lower.
        ("screwdriver", sd_top, {"tip_left"}, {"handle"}, expected_stop(frac)),
        # Opening 0.12 * (1 - k / 39) reaches 2 r at k = 31.2.
        ("screwdriver", sd_pinch, {"finger_left", "finger_right"}, {"handle"},
         math.ceil((1 - 2 * R_SD / 0.12) * 39)),
        # Fingertips reach the table when the palm is 80 mm above it: k = 39 * 0.12 / 0.15.
        ("screwdriver", sd_cage, {"tip_left", "tip_right"}, {"table_top"},
         math.ceil(39 * 0.12 / 0.15)),
    ]


@pytest.mark.parametrize("case", _cases(), ids=lambda c: f"{c[0]}-{c[1]().name}")
def test_each_action_kind_contacts_where_expected_and_stops_there(case):
    name, make, surfaces, geoms, k = case
    scene = Scene.build(name, value=R_SD if name == "screwdriver" else None)
    reading = execute_touch(scene, make())
    assert reading.stopped
    assert contact_surfaces(reading) == surfaces
    if geoms is not None:
        assert touched_names(scene, reading) == geoms
    else:
        assert all(n == "base" or n.startswith("wall_") for n in touched_names(scene, reading))
    assert abs(reading.stop_index - k) <= 1, (reading.stop_index, k)
    assert reading.tau == pytest.approx(reading.stop_index / 39)
    assert scene.data.warning.number.sum() == 0


def test_cup_has_no_handle_to_touch():
    # The same probe that hits the mug's handle passes through where the handle
    # would be and meets the cup's wall instead.
    make = _cases()[6][1]
    mug = execute_touch(Scene.build("mug"), make())
    cup_scene = Scene.build("cup")
    cup = execute_touch(cup_scene, make())
    assert cup.stop_index > mug.stop_index + 5
    assert all(n.startswith("wall_") for n in touched_names(cup_scene, cup))


def test_stop_at_first_contact_leaves_the_rest_untravelled():
    scene = Scene.build("door_handle")
    reading = execute_touch(scene, poke("top", "tip_left", [-0.06, -0.055, 1.01], [0, 0, -1]))
    toucher = Toucher(scene)
    full = int(toucher.steps_per_segment(poke("x", "tip_left", [0, 0, 1], [0, 0, -1])).sum())
    assert reading.physics_steps < full
    # Where it stopped, the tips rest on the lever top (z = 1.01) with a small force.
    assert reading.palm_pos[2] - 0.08 == pytest.approx(1.01, abs=1e-3)
    assert 0.05 < reading.force.max() < 2.0


def test_a_start_pose_inside_the_object_does_not_move():
    scene = Scene.build("mug")
    p0 = scene.object_position()
    a = poke("inside", "tip_left", [0.0, 0.0, 0.8], [1, 0, 0], back=0.0, past=0.05, roll="level")
    r = Toucher(scene).execute(a, SensorNoise(beta=0.9), np.random.default_rng(0))
    assert r.start_blocked and r.stopped and r.stop_index == 0 and r.physics_steps == 0
    assert r.contact.any()
    assert np.array_equal(scene.object_position(), p0)


def test_free_space_action_runs_to_the_end():
    scene = Scene.build("door_handle")
    a = poke("air", "palm", [-0.06, -0.4, 1.2], [1, 0, 0])
    reading = execute_touch(scene, a)
    assert not reading.stopped
    assert reading.stop_index == a.T - 1 and reading.tau == 1.0
    assert not reading.contact.any() and not reading.position.any() and not reading.taxels.any()


def _random_touches(name, n, seed, spread=0.02):
    """Random pokes aimed at the object from random directions, object at random offsets."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        offset = rng.uniform(-spread, spread, 3)
        if name == "door_handle":
            choice = rng.integers(3)
            if choice == 0:
                target = np.array([rng.uniform(-0.11, -0.01), -0.055, 1.01])
                d = np.array([rng.normal(0, 0.05), rng.normal(0, 0.05), -1.0])
            elif choice == 1:
                target = np.array([rng.uniform(-0.11, -0.01), -0.065, 1.0])
                d = np.array([rng.normal(0, 0.05), 1.0, rng.normal(0, 0.05)])
            else:
                target = np.array([rng.uniform(-0.6, -0.2), 0.0, rng.uniform(0.6, 1.3)])
                d = np.array([0.0, 1.0, 0.0])
            roll = 0.0
        elif name in ("mug", "cup"):
            a = rng.uniform(0, 2 * np.pi)
            if rng.random() < 0.3:
                target = np.array([0.038 * np.cos(a), 0.038 * np.sin(a), TABLE + 0.095])
                d, roll = np.array([0.0, 0.0, -1.0]), 0.0
            else:
                # Above 785 mm the level palm (60 mm tall) clears the table.
                target = np.array([0.04 * np.cos(a), 0.04 * np.sin(a), rng.uniform(0.785, 0.835)])
                d, roll = -np.array([np.cos(a), np.sin(a), 0.0]), "level"
        else:
            target = np.array([rng.uniform(-0.04, 0.04), 0.0, TABLE + 2 * R_SD])
            d, roll = np.array([0.0, 0.0, -1.0]), math.pi / 2
        out.append((offset, poke("random", "tip_left", target + offset, d, roll=roll)))
    return out


@pytest.mark.parametrize("name", ["door_handle", "mug", "cup", "screwdriver"])
def test_noise_free_contact_point_lies_on_the_touched_surface(name):
    scene = Scene.build(name, value=R_SD if name == "screwdriver" else None)
    toucher = Toucher(scene)
    checked = 0
    for offset, action in _random_touches(name, 25, seed=3):
        scene.set_object_offset(offset)
        reading = toucher.execute(action)
        if not reading.stopped:   # a random probe may pass by a thin part
            continue
        for s in np.flatnonzero(reading.contact):
            geom = reading.touched_geoms[s]
            assert geom >= 0
            p = reading.to_world(reading.position[s])
            n = reading.direction_to_world(reading.normal[s])
            assert np.linalg.norm(n) == pytest.approx(1.0)
            assert surface_distance(scene.model, scene.data, geom, p) < 1e-3
            # The normal points out of the touched surface: stepping 2 mm along it
            # leaves the surface by about 2 mm.
            out = surface_distance(scene.model, scene.data, geom, p + 0.002 * n)
            assert out == pytest.approx(0.002, abs=5e-4)
            checked += 1
    assert checked >= 25


def test_per_surface_forces_agree_with_mujoco_touch_sensors():
    for name in ("door_handle", "mug", "screwdriver"):
        scene = Scene.build(name, value=R_SD if name == "screwdriver" else None)
        toucher = Toucher(scene)
        for offset, action in _random_touches(name, 8, seed=11):
            scene.set_object_offset(offset)
            toucher.execute(action)
            surface, force, *_ = toucher.surface_contacts()
            ours = np.array([force[surface == s].sum() for s in range(len(SURFACES))])
            mj = scene.data.sensordata[toucher.hand.touch]
            np.testing.assert_allclose(ours, mj, rtol=1e-6, atol=1e-9)


@pytest.mark.parametrize("name", ["mug", "cup", "screwdriver"])
def test_touches_displace_free_objects_by_less_than_a_millimetre(name):
    scene = Scene.build(name, value=R_SD if name == "screwdriver" else None)
    toucher = Toucher(scene)
    rng = np.random.default_rng(5)
    touches = _random_touches(name, 40, seed=21, spread=0.0)
    start = scene.object_position()
    worst, touched = 0.0, 0
    for _, action in touches:   # object left where the touches put it: displacement accumulates
        reading = toucher.execute(action, SensorNoise(0.01, 0.05, 0.001, 0.05), rng)
        worst = max(worst, float(np.linalg.norm(scene.object_position() - start)))
        touched += int(reading.stopped and reading.touched_geoms.max() >= 0)
    assert worst < 1e-3, worst
    assert touched >= 25   # the rest: phantom stops (alpha) or probes that pass by
    assert scene.data.warning.number.sum() == 0


def test_false_positive_rate_alpha_per_step():
    # Free-space moves: every step the detector fires is a false positive.
    alpha = 0.05
    scene = Scene.build("door_handle")
    toucher = Toucher(scene)
    rng = np.random.default_rng(1)
    a = poke("air", "palm", [-0.06, -0.4, 1.2], [1, 0, 0])
    fires = examined = 0
    for _ in range(150):
        r = toucher.execute(a, SensorNoise(alpha=alpha), rng)
        examined += r.stop_index + 1
        fires += int(r.stopped)
        if r.stopped:   # a phantom contact, reported on the action's surface
            assert contact_surfaces(r) == {"palm"}
    p = fires / examined
    se = math.sqrt(alpha * (1 - alpha) / examined)
    assert abs(p - alpha) < 4 * se, (p, alpha, se)


def test_false_negative_rate_beta_per_step():
    # Once the tips rest on the lever, contact stays true; each further step the
    # detector misses it with probability beta.
    beta = 0.4
    scene = Scene.build("door_handle")
    toucher = Toucher(scene)
    a = poke("top", "tip_left", [-0.06, -0.055, 1.01], [0, 0, -1], past=0.06)
    k0 = toucher.execute(a).stop_index
    rng = np.random.default_rng(2)
    misses = trials = 0
    for _ in range(150):
        r = toucher.execute(a, SensorNoise(beta=beta), rng)
        assert r.stop_index >= k0
        misses += r.stop_index - k0
        trials += r.stop_index - k0 + (1 if r.stopped else 0)
    p = misses / trials
    se = math.sqrt(beta * (1 - beta) / trials)
    assert abs(p - beta) < 4 * se, (p, beta, se)


def test_position_and_normal_noise_have_the_configured_spread():
    sigma_p, sigma_n = 0.002, 0.05
    scene = Scene.build("door_handle")
    toucher = Toucher(scene)
    a = poke("top", "tip_left", [-0.06, -0.055, 1.01], [0, 0, -1])
    clean = toucher.execute(a)
    s = SURFACES.index("tip_left")
    rng = np.random.default_rng(4)
    dp, dn = [], []
    n = 400
    for _ in range(n):
        r = toucher.execute(a, SensorNoise(sigma_p=sigma_p, sigma_n=sigma_n), rng)
        assert r.stop_index == clean.stop_index
        dp.append(r.position[s] - clean.position[s])
        dn.append(r.normal[s] - clean.normal[s])
    dp, dn = np.array(dp), np.array(dn)
    # Sample variance of 3n Gaussian values: relative standard error sqrt(2 / (3n)).
    rel = 4 * math.sqrt(2 / (3 * n))
    assert abs(np.mean(dp**2) / sigma_p**2 - 1) < rel
    assert np.all(np.abs(dp.mean(axis=0)) < 4 * sigma_p / math.sqrt(n))
    # Normals are renormalised: the two tangential components keep variance ~ sigma_n^2.
    tangential = dn - np.outer(dn @ clean.normal[s], clean.normal[s])
    assert abs(np.mean(np.sum(tangential**2, axis=1)) / (2 * sigma_n**2) - 1) < 0.1 + 4 * math.sqrt(1 / n)
    assert np.allclose(np.linalg.norm(clean.normal[s] + dn, axis=1), 1.0)


def test_same_seed_gives_identical_readings():
    def run():
        scene = Scene.build("mug")
        toucher = Toucher(scene)
        rng = np.random.default_rng(123)
        noise = SensorNoise(alpha=0.02, beta=0.1, sigma_p=0.001, sigma_n=0.05)
        out = []
        for offset, action in _random_touches("mug", 12, seed=9):
            scene.set_object_offset(offset)
            r = toucher.execute(action, noise, rng)
            out.append(np.concatenate([r.contact, r.force, r.position.ravel(), r.normal.ravel(),
                                       r.taxels.ravel(), [r.stop_index, r.tau], r.palm_pos,
                                       r.palm_quat, r.wrist_force, r.wrist_torque]))
        return np.array(out), scene.data.qpos.copy()

    (a, qa), (b, qb) = run(), run()
    assert a.tobytes() == b.tobytes()
    assert qa.tobytes() == qb.tobytes()


def test_taxel_images_see_palm_contact():
    scene = Scene.build("mug")
    r = execute_touch(scene, _cases()[3][1]())
    assert r.taxels[0].sum() > 0                  # palm pad
    assert r.taxels[0].sum() == pytest.approx(r.force[0], rel=0.05)
    assert not r.taxels[1:].any()


@pytest.mark.parametrize("kwargs, match", [
    ({"alpha": 1.0}, "alpha must be in \\[0, 1\\)"),
    ({"alpha": -0.1}, "alpha must be in \\[0, 1\\)"),
    ({"beta": 1.5}, "beta must be in \\[0, 1\\)"),
    ({"beta": "high"}, "beta must be a probability"),
    ({"sigma_p": -0.001}, "sigma_p must be finite and >= 0"),
    ({"sigma_n": float("nan")}, "sigma_n must be finite and >= 0"),
])
def test_bad_noise_parameters_raise(kwargs, match):
    with pytest.raises(ValueError, match=match):
        SensorNoise(**kwargs)


def test_bad_actions_raise():
    q = [1.0, 0.0, 0.0, 0.0]
    with pytest.raises(ValueError, match="T \\(number of steps\\) must be an integer >= 2"):
        TouchAction.line("a", "poke", "palm", [0, 0, 1], [0, 0, 0.9], q, 0.0, T=1)
    with pytest.raises(ValueError, match="positions must be finite"):
        TouchAction("a", "poke", "palm", [[0, 0, 1], [0, np.nan, 0.9]], [0.0, 0.0], q)
    with pytest.raises(ValueError, match="start must be finite"):
        TouchAction.line("a", "poke", "palm", [0, 0, np.inf], [0, 0, 0.9], q, 0.0)
    with pytest.raises(ValueError, match="positions must be a \\(T, 3\\) array"):
        TouchAction("a", "poke", "palm", [0, 0, 1], [0.0], q)
    with pytest.raises(ValueError, match="openings must have shape \\(2,\\)"):
        TouchAction("a", "poke", "palm", [[0, 0, 1], [0, 0, 0.9]], [0.0], q)
    with pytest.raises(ValueError, match="openings must lie in \\[0.0, 0.12\\]"):
        TouchAction.line("a", "poke", "palm", [0, 0, 1], [0, 0, 0.9], q, 0.2)
    with pytest.raises(ValueError, match="kind must be one of poke, pinch, cage"):
        TouchAction.line("a", "slap", "palm", [0, 0, 1], [0, 0, 0.9], q, 0.0)
    with pytest.raises(ValueError, match="surface must be one of palm"):
        TouchAction.line("a", "poke", "elbow", [0, 0, 1], [0, 0, 0.9], q, 0.0)
    with pytest.raises(ValueError, match="quat must be a unit quaternion"):
        TouchAction.line("a", "poke", "palm", [0, 0, 1], [0, 0, 0.9], [1, 1, 0, 0], 0.0)
    with pytest.raises(ValueError, match="direction must be a finite, non-zero 3-vector"):
        orientation_for("palm", [0, 0, 0])


def test_bad_execution_arguments_raise():
    scene = Scene.build("door_handle")
    a = poke("top", "tip_left", [-0.06, -0.055, 1.01], [0, 0, -1])
    with pytest.raises(ValueError, match="rng \\(a numpy.random.Generator\\) is required"):
        execute_touch(scene, a, SensorNoise(alpha=0.1))
    with pytest.raises(ValueError, match="rng must be a numpy.random.Generator"):
        execute_touch(scene, a, SensorNoise(alpha=0.1), rng=np.random.RandomState(0))
    with pytest.raises(ValueError, match="action must be a TouchAction"):
        execute_touch(scene, "poke")
    with pytest.raises(ValueError, match="scene must be an nbt_envs.world.scenes.Scene"):
        execute_touch("door_handle", a)
    for field in ("force_threshold", "speed", "finger_speed"):
        for bad in (0.0, -1.0, float("nan"), float("inf")):
            with pytest.raises(ValueError, match=f"{field} must be a finite number > 0"):
                TouchConfig(**{field: bad})


# --- the fast touch (conservative advancement) against the dynamic one -------------------

@pytest.mark.parametrize("env_id", ["nbt_envs/DoorHandle-v0", "nbt_envs/Screwdriver-v0",
                                    "nbt_envs/MugCup-v0", "nbt_envs/MugCupYaw-v0"])
def test_fast_touch_agrees_with_the_fully_stepped_one(env_id, tally):
    # MuJoCo stepping every step is the oracle: the env's candidates at random offsets,
    # in runs of 5 (the object left moving, as in an episode), same noise draws.
    from baselines.jobs.diagnose import physics_agreement

    n = 120
    row = physics_agreement(env_id, touches=n, seed=11)
    tally(n)
    assert row["same_stop_fast"] >= 0.99, row
    # Contact points and normals within the sensor noise, but for ties MuJoCo breaks
    # either way (the 1 nm twin shows the same): at most 2% of the contacts.
    assert row["agree_fast"] >= 0.98, row
    assert row["moved_diff_mm_fast"] < 0.01, row     # the object's motion: the same
    assert row["warnings"] == 0
    assert row["steps_fast"] < 0.25 * row["steps_dynamic"], row


@pytest.mark.slow
@pytest.mark.parametrize("env_id", ["nbt_envs/DoorHandle-v0", "nbt_envs/Screwdriver-v0",
                                    "nbt_envs/MugCup-v0", "nbt_envs/MugCupYaw-v0"])
def test_fast_touch_agrees_over_a_thousand_touches(env_id):
    from baselines.jobs.diagnose import physics_agreement

    row = physics_agreement(env_id, touches=1000, seed=0)
    assert row["same_stop_fast"] >= 0.99, row
    assert row["agree_fast"] >= 0.98, row
    assert row["moved_ks_p_fast"] > 0.01, row
    assert row["warnings"] == 0


def test_fast_touch_is_the_dynamic_one_through_free_space():
    # A move that meets nothing: the same end state, sample by sample, with a fraction
    # of the MuJoCo steps; with an observer every sample is seen as in the dynamic touch.
    scene = Scene.build("door_handle")
    action = poke("free", "tip_left", [-0.4, -0.3, 1.3], [0, 0, -1])
    ends, seen = [], []
    for physics in ("fast", "dynamic"):
        toucher = Toucher(scene, TouchConfig(physics=physics))
        frames = []

        def look(k, frames=frames, adr=toucher.hand.qpos_adr):
            frames.append((k, scene.data.qpos[adr].copy()))

        r = toucher.execute(action, observer=look)
        assert not r.stopped and r.stop_index == action.T - 1
        ends.append((r.palm_pos, r.physics_steps, r.glided_steps))
        seen.append(frames)
        plain = toucher.execute(action)
        assert plain.stop_index == r.stop_index
        if physics == "fast":
            assert plain.physics_steps <= 2 and plain.glided_steps > 500
    np.testing.assert_allclose(ends[0][0], ends[1][0], atol=1e-12)
    assert ends[1][2] == 0 and ends[0][1] < ends[1][1]
    assert [k for k, _ in seen[0]] == [k for k, _ in seen[1]]
    for (_, a), (_, b) in zip(*seen, strict=True):
        np.testing.assert_allclose(a, b, atol=1e-12)


def test_fast_touch_draws_phantom_contacts_for_the_samples_it_glides_over():
    # alpha per sample in free space, fast as in dynamic: the same first phantom.
    scene = Scene.build("door_handle")
    action = poke("free", "tip_left", [-0.4, -0.3, 1.3], [0, 0, -1])
    noise = SensorNoise(alpha=0.05, beta=0.0, sigma_p=0.0, sigma_n=0.0)
    fast, dyn = Toucher(scene), Toucher(scene, TouchConfig(physics="dynamic"))
    stops = []
    for seed in range(60):
        a = fast.execute(action, noise, np.random.default_rng(seed))
        b = dyn.execute(action, noise, np.random.default_rng(seed))
        assert a.stop_index == b.stop_index and a.stopped == b.stopped
        np.testing.assert_allclose(a.palm_pos, b.palm_pos, atol=1e-12)
        stops.append(a.stop_index)
    assert len(set(stops)) > 10


def test_clearance_is_mujocos_distance():
    # Toucher.clearance against mj_geomDistance over every pair, brute force.
    import mujoco

    scene = Scene.build("mug")
    toucher = Toucher(scene)
    m, d = scene.model, scene.data
    rng = np.random.default_rng(2)
    for _ in range(20):
        toucher.hand.place(d, scene.nominal_position + rng.uniform([-0.15, -0.15, 0.02],
                                                                  [0.15, 0.15, 0.25]),
                           [1, 0, 0, 0], rng.uniform(0, 0.12))
        mujoco.mj_forward(m, d)
        brute = min(mujoco.mj_geomDistance(m, d, a, b, 1.0, None)
                    for a, b in zip(m.pair_geom1, m.pair_geom2, strict=True))
        assert toucher.clearance(1.0) == pytest.approx(brute, abs=1e-12)


def test_bad_physics_raise():
    with pytest.raises(ValueError, match="physics must be one of 'fast', 'dynamic', got 'euler'"):
        TouchConfig(physics="euler")
    for name in ("clearance", "rest_speed"):
        with pytest.raises(ValueError, match=f"{name} must be a finite number > 0"):
            TouchConfig(**{name: 0.0})
