"""Path pruning (paper Section III-C, :mod:`nbt_envs.model.paths`).

Two oracles: the belief's geometry per primitive (the first contact of every primitive
alone, the earliest one's part against the template's aim), and MuJoCo (which geoms the
hand touches when the touch stops, at hypotheses the flags call off target and on it).
"""

import gymnasium as gym
import mujoco
import numpy as np
import pytest

import nbt_envs  # noqa: F401
from nbt_envs.envs import task
from nbt_envs.model.geometry import first_contact_travel
from nbt_envs.model.paths import TABLE_PART, aimed_parts, aimed_primitives, part_of, path_flags
from nbt_envs.model.sensing import quantize_travel
from nbt_envs.sim.touch import Toucher
from nbt_envs.world.hand import HandModel
from nbt_envs.world.scenes import Scene

SPACING = 0.01            # a coarse grid: the same code paths, quick tables


def _env(name, **kw):
    return gym.make(task.get(name).id, grid_spacing=SPACING, **kw).unwrapped


def _off_by_primitives(prims, hand, cand, offsets):
    """Off target by brute force: each primitive's first contact alone; the earliest
    (in whole travel quanta) against the earliest of the aimed ones."""
    u = np.stack([first_contact_travel([p], hand, cand, offsets) for p in prims])
    aimed = np.array([p in aimed_primitives(cand, prims) for p in prims])
    q_all = quantize_travel(u.min(axis=0), cand.T)
    q_aim = (quantize_travel(u[aimed].min(axis=0), cand.T) if aimed.any()
             else np.full(len(offsets), np.iinfo(np.int16).max))
    return (q_all > 0) & (q_aim > q_all)


def test_a_template_aims_at_the_part_its_name_names():
    prims = _env("mug_cup").inference.tables.prims[0]
    names = [p.name for p in prims]
    assert part_of("handle_lever") == "handle" and part_of("wall_03") == "wall"
    assert part_of("table_top") == TABLE_PART and part_of("tip") == "tip"

    def aim(name, kind="poke"):
        from nbt_envs.world.actions import poke
        a = poke(name, "tips", [0.5, 0.0, 0.8], [0.0, 1.0, 0.0], [0.02, 0.02, 0.02], 0.0)
        if kind != "poke":
            return aimed_parts(type(a)(name, kind, a.surface, a.positions, a.openings,
                                       a.quat), prims)
        return aimed_parts(a, prims)

    assert aim("poke_wall_03+x_tilt_palm_r0") == {"wall"}
    assert aim("poke_handle_grip_side2_tips_r90") == {"handle"}
    assert aim("poke_table_top_palm_r0") == {TABLE_PART}
    assert aim("poke_base_cap+_tips_r0") == {"base"}
    assert aim("side") is None and aim("ring_060") is None and aim("poke_nothing_tips") is None
    assert aim("pinch_x", "pinch") is None
    # A prefix must end at the primitive's name: "wall_0" names nothing.
    assert aim("poke_wall_0x_tips_r0") is None
    whole = aimed_primitives(_env("mug_cup").inference.templates[0], prims)
    assert "table_top" in names and all(p.name in names for p in whole)


@pytest.mark.parametrize("name", ["door_handle", "screwdriver", "mug_cup"])
def test_the_mass_off_target_is_the_brute_force_one(name):
    """A belief on random cells (random weights), the templates re-aimed at it: the
    compiled mass of the flags equals the weights of the cells whose earliest primitive
    is not an aimed one, per candidate at its current aim."""
    env = _env(name)
    env.reset(seed=1)
    inf, t = env.inference, env.inference.tables
    hand = HandModel.shipped()
    rng = np.random.default_rng(5)
    # Cells about a point off the nominal pose, so that the templates re-aim.
    centre = rng.uniform(-0.5, 0.5, 3) * np.array(env.spec_task.half_width)
    near = np.flatnonzero(np.all(np.abs(t.points - centre) <= 2.5 * SPACING, axis=1))
    n = min(60, len(near))
    m_of = rng.integers(0, len(t.prims), n)
    c_of = rng.choice(near, n, replace=False)
    w = rng.uniform(0.1, 1.0, n)
    w /= w.sum()
    log = np.full(inf.shape, -np.inf)
    log.reshape(len(t.prims), -1)[m_of, c_of] = np.log(w)
    belief = inf.new_belief(log)
    inf.reaim(belief)
    assert np.any(inf.shifts != 0)          # re-aimed off the nominal aim
    got = path_flags(t).mass(belief.probs, inf.offsets)
    some = 0
    for a in rng.choice(len(t.candidates), 10, replace=False):
        cand = inf.candidates[a]
        want = 0.0
        for m in np.unique(m_of):
            sel = m_of == m
            off = _off_by_primitives(t.prims[m], hand, cand, t.points[c_of[sel]])
            want += w[sel][off].sum()
        some += want > 0
        assert abs(got[a] - want) < 1e-12, (cand.name, got[a], want)
    assert some >= 2                       # the test meets flagged cells


@pytest.mark.parametrize("name", ["door_handle", "screwdriver", "mug"])
def test_off_target_is_what_mujoco_touches(name):
    """At random hypotheses near the aim of random templates, noise-free: where the flags
    say the path meets something else first, MuJoCo's hand touches a part the template
    does not aim at when it stops; where they say it meets the aim, it touches the aim.
    Measured: door 50 of 50 (15 flagged), screwdriver 52 of 52 (34), mug 50 of 50 (19)."""
    spec = task.get("mug_cup" if name == "mug" else name)
    m = spec.labels.index(name) if name in spec.labels else spec.reference_model
    env = _env(spec.name)
    t = env.inference.tables
    sim = Scene.build(*spec.scenes[m])
    toucher, hand = Toucher(sim), HandModel.shipped()
    half = np.array(spec.half_width)
    rng = np.random.default_rng(2)
    agree = total = flagged = 0
    for a in rng.permutation(len(t.candidates)):
        cand = t.candidates[a]
        offsets = rng.uniform(-half, half, (6, 3))
        off = _off_by_primitives(t.prims[m], hand, cand, offsets)
        aimed = {p.name for p in aimed_primitives(cand, t.prims[m])}
        for x, o in zip(offsets, off, strict=True):
            sim.set_object_offset(x)
            r = toucher.execute(cand)
            if not r.stopped or r.stop_index == 0:
                continue
            d = sim.data
            pair = d.contact.geom[:d.ncon]
            hand_geom = toucher.hand.is_hand_geom[pair]
            other = pair[hand_geom[:, 0] != hand_geom[:, 1]]
            touched = {mujoco.mj_id2name(sim.model, mujoco.mjtObj.mjOBJ_GEOM, int(g))
                       for g in other[~toucher.hand.is_hand_geom[other]]}
            if not touched:
                continue
            total += 1
            flagged += int(o)
            agree += int(o == bool(touched - aimed) if o else bool(touched & aimed))
        if total >= 50 and flagged >= 8:
            break
    assert flagged >= 8 and total - flagged >= 8, (flagged, total)
    assert agree >= 0.95 * total, f"{agree} of {total}"


def test_path_share_masks_more_as_it_shrinks():
    masks = {}
    for share in (None, 1.0, 0.5, 0.1, 0.0):
        env = _env("screwdriver", path_share=share)
        env.reset(seed=0)
        masks[share] = env.action_masks()
    assert np.array_equal(masks[None], masks[1.0])          # everything: no pruning
    for wide, narrow in ((1.0, 0.5), (0.5, 0.1), (0.1, 0.0)):
        assert np.all(masks[narrow] <= masks[wide])
    assert masks[0.1].sum() < masks[None].sum()            # it prunes something here
    env = _env("screwdriver", path_share=0.5)
    env.reset(seed=0)
    mass = path_flags(env.inference.tables).mass(env.belief.probs, env.inference.offsets)
    start = env.inference.masks(env.belief)
    assert np.array_equal(env.action_masks(), start & (mass <= 0.5))


@pytest.mark.parametrize("bad", [-0.1, 1.5, "0.5", True, float("nan")])
def test_a_bad_path_share_is_refused_by_name(bad):
    with pytest.raises(ValueError, match="path_share"):
        _env("door_handle", path_share=bad)


def test_the_path_masked_env_episode_is_deterministic_and_keeps_its_masks():
    import pickle
    runs = []
    for _ in range(2):
        env = _env("mug_cup", path_share=0.3)
        _, info = env.reset(seed=4)
        masks = [info["action_mask"]]
        for _ in range(3):
            a = int(np.flatnonzero(info["action_mask"])[0])
            *_, info = env.step(a)
            masks.append(info["action_mask"])
        runs.append(np.array(masks))
        clone = pickle.loads(pickle.dumps(env))
        assert clone.path_share == 0.3
        assert np.array_equal(clone.action_masks(), env.action_masks())
    assert np.array_equal(runs[0], runs[1])
