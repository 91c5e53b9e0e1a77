"""dm_control's interface: dm_env's own conformance tests for every task, and physics."""

import unittest

import numpy as np
import pytest

dm_env = pytest.importorskip("dm_env")
pytest.importorskip("dm_control")
from dm_env import test_utils  # noqa: E402

from nbt_envs.envs import suite  # noqa: E402


class _Conformance(test_utils.EnvironmentTestMixin):
    TASK = ""

    def make_object_under_test(self):
        return suite.load(self.TASK, seed=0, action_set="paper", max_touches=3)

    def make_action_sequence(self):
        # Every candidate in turn, long enough to end several episodes (3 touches each)
        # and to step past their last steps.
        for i in range(14):
            yield np.int64(i % 3)


class TestDoorHandle(_Conformance, unittest.TestCase):
    TASK = "door_handle"


class TestScrewdriver(_Conformance, unittest.TestCase):
    TASK = "screwdriver"


class TestMugCup(_Conformance, unittest.TestCase):
    TASK = "mug_cup"


class _ContinuousConformance(test_utils.EnvironmentTestMixin):
    TASK = ""

    def make_object_under_test(self):
        return suite.load(self.TASK, seed=0, continuous=True, max_touches=3)

    def make_action_sequence(self):
        # Random pokes in the Box, long enough to end several episodes of 3 touches.
        rng = np.random.default_rng(0)
        for _ in range(10):
            yield rng.uniform(-1, 1, 5).astype(np.float32)


class TestDoorHandleContinuous(_ContinuousConformance, unittest.TestCase):
    TASK = "door_handle"


class TestMugCupContinuous(_ContinuousConformance, unittest.TestCase):
    TASK = "mug_cup"


@pytest.mark.slow
class TestScrewdriverContinuous(_ContinuousConformance, unittest.TestCase):
    TASK = "screwdriver"


@pytest.mark.slow
class TestMugCupYawContinuous(_ContinuousConformance, unittest.TestCase):
    TASK = "mug_cup_yaw"


def test_physics_is_dm_controls_live_view_of_the_scene():
    env = suite.load("mug_cup", seed=1, action_set="paper")
    ts = env.reset()
    assert ts.first() and set(ts.observation) == set(env.observation_spec())
    physics = env.physics
    base = env.gym_env.unwrapped
    scene = base._scenes[base.true_model]
    np.testing.assert_array_equal(physics.named.data.xpos["object"], scene.object_position())
    ts = env.step(2)                                  # the top: the hand moved down to it
    assert ts.mid() or ts.last()
    np.testing.assert_array_equal(physics.named.data.qpos["hand_z"],
                                  scene.data.qpos[physics.model.name2id("hand_z", "joint")])
    img = physics.render(96, 128, camera_id="viewer")
    assert img.shape == (96, 128, 3) and img.std() > 0


def test_load_is_deterministic_and_checks_its_arguments():
    def rollout():
        env = suite.load("door_handle", seed=3, action_set="paper", max_touches=3)
        ts, out = env.reset(), []
        for a in (0, 1, 2, 0, 1, 2):
            ts = env.step(a)
            out.append((ts.step_type, ts.reward, ts.observation["travel"].tolist()))
        return out

    assert rollout() == rollout()
    assert suite.task_names()[:3] == ("door_handle", "screwdriver", "mug_cup")
    with pytest.raises(ValueError, match="unknown task 'kettle'"):
        suite.load("kettle")
    with pytest.raises(ValueError, match="seed"):
        suite.load("door_handle", seed=-1)
    with pytest.raises(ValueError, match="grid_spacing"):
        suite.load("door_handle", grid_spacing=1.0)



def test_shimmy_takes_the_suite_env_as_a_dm_control_one():
    # issue 28, item 4: Shimmy's conversion back to Gymnasium, as its users write it; its
    # seeded resets give the Gymnasium env's episodes, its steps the same readings.
    shimmy = pytest.importorskip("shimmy")
    import gymnasium as gym
    from gymnasium.utils.env_checker import check_env

    env = shimmy.DmControlCompatibilityV0(suite.load("door_handle", action_set="paper"))
    assert env.control_timestep() > 0
    direct = gym.make("nbt_envs/DoorHandle-v0", action_set="paper")
    for seed in (3, 4):
        obs, _ = env.reset(seed=seed)
        ref = np.random.RandomState(seed).randint(0, 2 ** 31 - 1)
        want, _ = direct.reset(seed=int(ref))
        for key in want:
            np.testing.assert_array_equal(obs[key], want[key])
        for a in (0, 1, 2):
            got = env.step(np.int64(a))
            exp = direct.step(a)
            assert (got[1], got[2], got[3]) == (exp[1], exp[2], exp[3])
            for key in exp[0]:
                np.testing.assert_array_equal(got[0][key], exp[0][key])
            if got[2] or got[3]:
                break
    check_env(env, skip_render_check=True)
    env.close()
