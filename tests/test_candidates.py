"""Candidate generation: unit directions, unique names, and backed-off starts that are
clear of the object for every hypothesis they claim (MuJoCo's own contacts as the oracle)."""

import mujoco
import numpy as np
import pytest

import nbt_envs  # noqa: F401  (registers the tasks)
from nbt_envs.envs import task
from nbt_envs.model.candidates import CLEARANCE, backed_off, generated
from nbt_envs.model.geometry import leading_clearance, object_primitives
from nbt_envs.sim.drive import Hand
from nbt_envs.world.hand import HandModel
from nbt_envs.world.scenes import Scene


def _setup(name):
    spec = task.get(name)
    scenes = [Scene.build(n, r) for n, r in spec.scenes]
    prims = [object_primitives(s.model, s.data) for s in scenes]
    origin = scenes[spec.reference_model].nominal_position
    half = np.array(spec.half_width)
    c = [np.linspace(-h, h, 3) for h in half]
    coarse = np.stack(np.meshgrid(*c, indexing="ij"), -1).reshape(-1, 3)
    cands = generated(prims[spec.generator_model], origin, half, spec.table,
                      approach=spec.approach, hand=HandModel.from_model(scenes[0].model))
    return spec, scenes, prims, coarse, cands


@pytest.mark.parametrize("name", ["door_handle", "screwdriver", "mug_cup"])
def test_generated_candidates_have_unit_directions_and_unique_names(name):
    spec, _scenes, _prims, _coarse, cands = _setup(name)
    assert len({c.name for c in cands}) == len(cands) > 10
    for c in cands:
        d = c.direction
        if c.kind == "pinch":
            assert np.all(d == 0) and c.openings[0] > c.openings[-1]
        else:
            assert np.linalg.norm(d) == pytest.approx(1.0, abs=1e-12)
            if spec.table:                    # never from below the table
                assert d[2] <= 0.3 + 1e-9, c.name
    kinds = {c.kind for c in cands}
    assert kinds == ({"poke", "pinch", "cage"} if spec.table else {"poke"})


def _penetrates(scene, hand, action, offset) -> bool:
    # MuJoCo's collision detection at the start pose: a hand-object contact with
    # penetration (dist < 0) means the start is not clear.
    m, d = scene.model, scene.data
    mujoco.mj_resetData(m, d)
    scene.set_object_offset(offset)
    hand.place(d, action.positions[0], action.quat, action.openings[0])
    mujoco.mj_forward(m, d)
    if d.ncon == 0:
        return False
    pair = d.contact.geom
    on_hand = hand.is_hand_geom[pair]
    return bool(np.any((on_hand[:, 0] != on_hand[:, 1]) & (d.contact.dist < 0)))


@pytest.mark.parametrize("name", ["door_handle", "mug_cup"])
def test_backed_off_starts_are_clear_for_every_hypothesis_they_claim(name):
    spec, scenes, prims, coarse, cands = _setup(name)
    model = spec.clearance_model
    scene = scenes[model]
    hand = Hand(scene.model)
    hm = HandModel.from_model(scene.model)
    moved = checked = 0
    for a in cands:
        b = backed_off(a, prims[model], hm, coarse)
        if b is a:
            continue                   # clear already, or cannot be cleared (then masked)
        moved += 1
        assert np.allclose(b.direction, a.direction) and np.allclose(b.positions[-1],
                                                                     a.positions[-1])
        # The geometry's claim: every moving part at least CLEARANCE from the object ...
        assert leading_clearance(prims[model], hm, b, coarse) >= CLEARANCE - 1e-3
        # ... and MuJoCo agrees: no penetrating contact at the start, for every hypothesis.
        for off in coarse:
            assert not _penetrates(scene, hand, b, off), (b.name, off)
            checked += 1
    assert moved > 0 and checked > 100
