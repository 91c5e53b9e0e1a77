"""The task registry: a new task is its spec (plus its MJCF), and everything reads it."""

import csv
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import nbt_envs
from nbt_envs.envs import task
from nbt_envs.world.actions import level_roll, poke

BOX_XML = Path(__file__).resolve().parent / "fixtures" / "box.xml"


def box_paper_actions(origin, half):
    """Touch the box's top, its front and its left side."""
    o = np.asarray(origin)
    return [
        poke("top", "tips", o + [0.0, 0.0, 0.08], [0, 0, -1], half, roll=np.pi / 2),
        poke("front", "tips", o + [0.0, -0.02, 0.06], [0, 1, 0], half,
             roll=level_roll("tips", [0, 1, 0])),
        poke("left", "tips", o + [-0.03, 0.0, 0.06], [1, 0, 0], half,
             roll=level_roll("tips", [1, 0, 0])),
    ]


BOX = task.TaskSpec(name="toy_box", env_id="ToyBox-v0", scenes=((BOX_XML, None),),
                    labels=("box",), half_width=(0.02, 0.02, 0.02), table=True, approach=None,
                    paper_actions=box_paper_actions)


@pytest.fixture(scope="module")
def box():
    return task.register(BOX)


def test_the_registry_lists_the_shipped_tasks_in_order():
    assert nbt_envs.ENV_IDS == ("nbt_envs/DoorHandle-v0", "nbt_envs/Screwdriver-v0",
                                "nbt_envs/MugCup-v0", "nbt_envs/MugCupYaw-v0")
    assert [t.name for t in task.benchmark_tasks()] == ["door_handle", "screwdriver", "mug_cup",
                                                         "mug_cup_yaw"]
    assert task.get("MugCup-v0") is task.get("nbt_envs/MugCup-v0") is task.get("mug_cup")
    with pytest.raises(ValueError, match="unknown task 'Kettle-v0'"):
        task.get("Kettle-v0")


def test_a_spec_alone_makes_a_task_that_passes_the_checkers(box):
    sb3_check = pytest.importorskip("stable_baselines3.common.env_checker").check_env
    assert box.id in task.env_ids() and box not in task.benchmark_tasks()
    for action_set in ("paper", "generated"):
        env = gym.make(box.id, action_set=action_set, max_touches=3)
        check_env(env, skip_render_check=True)
        sb3_check(env, warn=False)
    env = gym.make(box.id, action_set="paper").unwrapped
    assert [c.name for c in env.candidates] == ["top", "front", "left"]
    _obs, info = env.reset(seed=1, options={"true_state": {"position": [0.004, -0.003, 0.002]}})
    assert info["action_mask"].all()
    for a in range(3):                                   # top, front, left: z, y, x
        _obs, _r, *_, info = env.step(a)
        assert env.last_reading.touched_geoms.max() >= 0      # a real contact
    assert info["error_mm"] < 3.0 and info["position_std_mm"] < 3.0
    assert env.spec_task is box


def test_a_registered_task_runs_through_the_command_line(box, tmp_path, capsys):
    from baselines.cli import main
    out = tmp_path / "run"
    assert main(["run", "--env", box.env_id, "--agent", "nbt", "--episodes", "2",
                 "--action-set", "paper", "--max-touches", "3", "--out", str(out)]) == 0
    rows = list(csv.DictReader(open(out / "episodes.csv")))
    assert [r["env"] for r in rows] == [box.id, box.id]
    assert "touches" in capsys.readouterr().out


def test_the_registry_refuses_a_clash(box):
    assert task.register(BOX) is BOX                      # the same spec again: fine
    with pytest.raises(ValueError, match="already registered"):
        task.register(task.TaskSpec(**{**BOX.__dict__, "half_width": (0.01, 0.01, 0.01)}))
    with pytest.raises(ValueError, match="is taken"):
        task.register(task.TaskSpec(**{**BOX.__dict__, "name": "other_box"}))
    with pytest.raises(ValueError, match="half_width"):
        task.TaskSpec(**{**BOX.__dict__, "half_width": (0.01, 0.0, 0.01)})
