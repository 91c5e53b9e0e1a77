"""dm_control's interface to the touch tasks: ``nbt_envs.envs.suite.load("door_handle")``.

Mirrors ``dm_control.suite.load``: :func:`load` returns a ``dm_env.Environment`` whose
``observation_spec()`` and ``action_spec()`` are ``dm_env.specs`` (the candidate index as
a ``DiscreteArray``), whose ``reset()`` / ``step()`` return ``TimeStep`` s (discount 0 when
the belief is resolved, 1 when the touch budget ends it), and whose ``physics`` is a
``dm_control.mujoco.Physics`` of the episode's scene (the live model and data: its
``render`` and ``named`` views show the simulation as it is). A step after the last one
starts a new episode, as dm_env asks. Needs ``pip install "nbt-envs[dm]"``.

The environment is a ``dm_control.rl.control.Environment`` (it overrides every method),
so the tools written for dm_control's suite take it as one of theirs: Shimmy's
``DmControlCompatibilityV0(suite.load("door_handle"))`` is a Gymnasium env again, its
``reset(seed=...)`` seeding the episode through ``task.random``.
"""

from __future__ import annotations

import dm_env
import gymnasium as gym
import numpy as np
from dm_control.rl import control
from dm_env import specs
from gymnasium import spaces

from nbt_envs._checks import check_action
from nbt_envs.envs import task
from nbt_envs.envs.base import as_touch_env


def task_names() -> tuple[str, ...]:
    """The names :func:`load` takes: every registered task's ``name``."""
    return tuple(t.name for t in task.tasks())


def load(task_name: str, seed: int | None = None, **env_kwargs) -> TouchEnvironment:
    """The task ``task_name`` (e.g. ``"door_handle"``, ``"screwdriver"``, ``"mug_cup"``) as
    a ``dm_env.Environment``; ``seed`` seeds its first episode (later ones continue the
    same random stream), ``env_kwargs`` are the Gymnasium env's keywords."""
    if task_name not in task_names():
        raise ValueError(f"unknown task {task_name!r}: choose from {', '.join(task_names())}")
    if seed is not None and (isinstance(seed, bool) or not isinstance(seed, (int, np.integer))
                             or seed < 0):
        raise ValueError(f"seed must be a non-negative integer or None, got {seed!r}")
    return TouchEnvironment(gym.make(task.get(task_name).id, **env_kwargs), seed)


def _spec(name: str, space) -> specs.Array:
    if isinstance(space, spaces.MultiBinary):
        return specs.BoundedArray(space.shape, space.dtype, 0, 1, name=name)
    if np.all(np.isfinite(space.low)) and np.all(np.isfinite(space.high)):
        return specs.BoundedArray(space.shape, space.dtype, space.low, space.high, name=name)
    return specs.Array(space.shape, space.dtype, name=name)


class TouchTask:
    """The task's side of dm_control's ``Environment``: its ``random`` state. Setting one
    (as dm_control's tools do to seed an environment) seeds the next episode from it."""

    def __init__(self, environment: TouchEnvironment):
        self._environment = environment
        self._state = np.random.RandomState(environment.seed_of_next_episode)

    @property
    def random(self) -> np.random.RandomState:
        return self._state

    @random.setter
    def random(self, value: np.random.RandomState) -> None:
        if not isinstance(value, np.random.RandomState):
            raise TypeError(f"task.random must be a numpy RandomState, got {value!r}")
        self._state = value
        self._environment.seed_of_next_episode = int(value.randint(0, 2 ** 31 - 1))

    # dm_control's own tasks keep it here, and Shimmy reads and writes it so.
    _random = random


class TouchEnvironment(control.Environment):
    """A touch task (a Gymnasium env of :mod:`nbt_envs`) behind dm_env's interface, as a
    ``dm_control.rl.control.Environment`` (:attr:`physics`, :attr:`task`,
    :meth:`control_timestep`); ``control.Environment.__init__`` is not called, every
    method is this class's own."""

    def __init__(self, env: gym.Env, seed: int | None = None):
        self._env = env
        self._base = as_touch_env(env)
        self.seed_of_next_episode = seed
        self._last = None                 # the step type of the last TimeStep
        self._physics = {}
        self._obs_spec = {k: _spec(k, s) for k, s in env.observation_space.spaces.items()}
        self._task = TouchTask(self)

    @property
    def task(self) -> TouchTask:
        """The task's random state (:class:`TouchTask`)."""
        return self._task

    def control_timestep(self) -> float:
        """Seconds of simulated time between two decisions: the median candidate's whole
        move at the hand's speed (a touch stops earlier, at contact)."""
        speed = self._base.touch_config.speed
        return float(np.median([c.path_length for c in self._base.candidates]) / speed)

    @property
    def gym_env(self) -> gym.Env:
        """The Gymnasium env underneath (its ``unwrapped`` has the belief, the candidates)."""
        return self._env

    @property
    def physics(self):
        """A ``dm_control.mujoco.Physics`` of the episode's scene (the live model and data)."""
        from dm_control import mujoco as dm_mujoco
        from dm_control.mujoco import wrapper

        # Before the first reset: the reference model's scene, at rest where it was built.
        m = self._base.spec_task.reference_model if self._last is None else \
            self._base.true_model
        if m not in self._physics:
            self._physics[m] = dm_mujoco.Physics(wrapper.MjData(self._base._scene(m).data))
        return self._physics[m]

    def reset(self) -> dm_env.TimeStep:
        seed, self.seed_of_next_episode = self.seed_of_next_episode, None
        obs, _ = self._env.reset(seed=seed)
        self._last = dm_env.StepType.FIRST
        return dm_env.restart(obs)

    def step(self, action) -> dm_env.TimeStep:
        if self._last is None or self._last == dm_env.StepType.LAST:
            return self.reset()
        # The Gym env's own rule: an integer index (a 0-d integer array too), never a
        # float, bool, string or a 1-element array; the message names the action.
        if isinstance(self._env.action_space, spaces.Box):    # continuous=True: the env
            a = np.asarray(action)                              # checks the poke itself
        else:
            a = check_action(action, int(self._env.action_space.n))
        obs, reward, terminated, truncated, _ = self._env.step(a)
        if terminated:
            self._last = dm_env.StepType.LAST
            return dm_env.termination(float(reward), obs)
        if truncated:
            self._last = dm_env.StepType.LAST
            return dm_env.truncation(float(reward), obs)
        self._last = dm_env.StepType.MID
        return dm_env.transition(float(reward), obs)

    def step_spec(self) -> None:
        """No additional step specs (dm_control's default for a task)."""
        return None

    def observation_spec(self) -> dict:
        return dict(self._obs_spec)

    def action_spec(self) -> specs.DiscreteArray | specs.BoundedArray:
        space = self._env.action_space
        if isinstance(space, spaces.Box):
            return specs.BoundedArray(space.shape, space.dtype, space.low, space.high,
                                      name="touch")
        return specs.DiscreteArray(int(space.n), dtype=np.int64, name="candidate")

    def reward_spec(self) -> specs.Array:
        return specs.Array((), np.float64, name="reward")

    def discount_spec(self) -> specs.BoundedArray:
        return specs.BoundedArray((), np.float64, 0.0, 1.0, name="discount")

    def close(self) -> None:
        self._env.close()
