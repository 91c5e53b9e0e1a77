"""The shared base of the touch tasks: the Gymnasium API over a simulation and a belief.

The env simulates the touches in MuJoCo (:mod:`nbt_envs.sim.touch`) and keeps the histogram
belief (:mod:`nbt_envs.model.belief`) as its referee, updated through the task's
:class:`~nbt_envs.model.inference.InferenceModel` (the belief's own model, built from the same
MJCF), never with the simulation's state. What a task is comes from its
:class:`~nbt_envs.envs.task.TaskSpec`; the prior and the true state from
:mod:`nbt_envs.model.priors`.
"""

from __future__ import annotations

import dataclasses
from typing import ClassVar

import gymnasium as gym
import mujoco
import numpy as np
from gymnasium import spaces

from nbt_envs._checks import (
    check_action,
    check_bool,
    check_choice,
    check_int,
    check_number,
)
from nbt_envs.envs import _observation
from nbt_envs.envs._continuous import ContinuousTouches
from nbt_envs.envs._continuous import action_space as continuous_space
from nbt_envs.envs._render import Frames
from nbt_envs.envs._state import Pickling
from nbt_envs.envs.task import TaskSpec, get
from nbt_envs.model import priors
from nbt_envs.model.belief import Belief
from nbt_envs.model.inference import BeliefConfig
from nbt_envs.model.precompute import inference_model
from nbt_envs.model.tables import ACTION_SETS  # noqa: F401  (the candidate sets, importable here)
from nbt_envs.sim.touch import PHYSICS, TouchConfig, Toucher, TouchReading
from nbt_envs.world.hand import HandModel
from nbt_envs.world.scenes import Scene
from nbt_envs.world.sensors import SensorNoise

REWARDS = ("entropy", "kl")


def as_touch_env(env) -> TouchEnv:
    """The :class:`TouchEnv` under ``env``'s wrappers, or a ``ValueError``: the one check
    every agent and wrapper makes."""
    base = getattr(env, "unwrapped", None)
    if not isinstance(base, TouchEnv):
        raise ValueError(f"env must be an nbt_envs task, got {type(base or env).__name__}")
    return base


class TouchEnv(Pickling, gym.Env):
    """Base class of the touch tasks; see the task classes for the full documentation.
    ``task`` names a registered task (:mod:`nbt_envs.envs.task`) for an env without a class."""

    metadata: ClassVar[dict] = {"render_modes": ["rgb_array", "rgb_array_list"], "render_fps": 4}
    spec_task: TaskSpec | None = None

    def __init__(self, alpha: float = 0.005, beta: float = 0.02, sigma_p: float = 0.001,
                 sigma_n: float = 0.05, grid_spacing: float = 0.0025, max_touches: int = 10,
                 gamma: float = 0.0, action_set: str = "generated", render_mode: str | None = None,
                 threshold: float = 0.003, model_threshold: float = 0.95,
                 max_memory_gb: float = 1.0, diffusion=None, reward: str = "entropy",
                 reaim: bool = True, task: str | None = None, width: int = 480,
                 height: int = 360, camera_name: str = "viewer", touch_frames: int = 12,
                 physics: str = "fast", continuous: bool = False, touch_surface: str = "tips",
                 path_share: float | None = None):
        # Every keyword but task (added below when given): the pickle rebuilds from them.
        self._kwargs = {k: v for k, v in locals().items() if k not in ("self", "task", "__class__")}
        if task is not None:
            self._kwargs["task"] = task
            self.spec_task = get(task)
        elif self.spec_task is None:
            raise ValueError("task must name a registered task (nbt_envs.envs.task.tasks())")
        self.noise = SensorNoise(alpha=alpha, beta=beta, sigma_p=sigma_p, sigma_n=sigma_n)
        self.max_touches = check_int("max_touches", max_touches, 1, 1000)
        self.gamma = check_number("gamma", gamma, 0.0, 1e6)
        self.reward = check_choice("reward", reward, REWARDS)
        self._touch_config = TouchConfig(physics=check_choice("physics", physics, PHYSICS))
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None, 'rgb_array' or 'rgb_array_list', "
                             f"got {render_mode!r}")
        self.render_mode = render_mode
        spec = self.spec_task
        self.n_models = spec.n_models
        # The belief's side, configured in one place (the env holds none of its logic).
        self.inference = inference_model(spec, BeliefConfig(
            grid_spacing, action_set, self.noise, reaim, diffusion, threshold,
            model_threshold, path_share, max_memory_gb))
        self.grid_spacing, self.action_set = self.inference.tables.spacing, action_set
        self.costs = np.array([a.path_length for a in self.candidates])
        self.action_space = spaces.Discrete(len(self.candidates))
        self.observation_space = _observation.observation_space()
        self._scenes: dict[int, Scene] = {}
        self._touchers: dict[int, Toucher] = {}
        self._frames = Frames(self, width, height, camera_name, touch_frames)
        self.belief: Belief | None = None
        self._last_reading: TouchReading | None = None
        self._done, self._reset_called = True, False
        self.continuous = check_bool("continuous", continuous)
        self._continuous = None                 # touch anywhere (envs/_continuous.py)
        if self.continuous:
            hand = HandModel.from_model(self._scene(spec.reference_model).model)
            self._continuous = ContinuousTouches(spec, self.inference, hand, touch_surface)
            self.action_space = continuous_space()
        elif touch_surface != "tips":
            raise ValueError(f"touch_surface is for continuous=True, got {touch_surface!r}")

    def _scene(self, m: int) -> Scene:
        if m not in self._scenes:
            name, value = self.spec_task.scenes[m]
            self._scenes[m] = Scene.build(name, value)
            self._touchers[m] = Toucher(self._scenes[m], self._touch_config)
        return self._scenes[m]

    threshold = property(lambda self: self.inference.threshold,
                         doc="The position std (m) that ends an episode (the model's).")
    model_threshold = property(lambda self: self.inference.model_threshold,
                               doc="The model confidence that ends an episode (the model's).")
    diffusion = property(lambda self: self.inference.diffusion,
                         doc="Eq. 1's per-touch displacement (m, per axis; the model's).")
    path_share = property(lambda self: self.inference.path_share,
                          doc="Path pruning's share (None: off; the model's).")
    candidates = property(lambda self: self.inference.candidates,
                          doc="The candidates (TouchActions) at their current aim: slot k is "
                              "template k re-aimed at the belief after every touch.")
    touch_config = property(lambda self: self._touch_config,
                            doc="How a touch is executed "
                            "(:class:`nbt_envs.sim.touch.TouchConfig`).")
    last_reading = property(lambda self: self._last_reading,
                            doc="The readings of the last executed touch (None before one).")

    @property
    def spec(self):
        """The registered ``EnvSpec``, with ``max_episode_steps`` = ``max_touches``: the
        env truncates there itself, so no ``TimeLimit`` is registered."""
        s = self.__dict__.get("_registered_spec")
        return None if s is None else dataclasses.replace(s, max_episode_steps=self.max_touches)

    @spec.setter
    def spec(self, value) -> None:
        self.__dict__["_registered_spec"] = value

    # --- Gymnasium API --------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        options, saved = priors.check_options(options), (self._np_random, self._np_random_seed)
        try:                        # a refused reset changes nothing, its random stream too
            super().reset(seed=seed)
            inf, spec = self.inference, self.spec_task
            log_prior = priors.log_prior(options.get("prior"), inf.shape, inf.points,
                                         spec.half_width, spec.model_prior)
            self.true_model, self.true_position = priors.true_state(
                options.get("true_state"), log_prior, inf.axes, inf.points, self.grid_spacing,
                spec.labels, self.np_random)
        except BaseException:
            self._np_random, self._np_random_seed = saved
            raise
        self.belief, self._blocked = inf.new_belief(log_prior), {}
        inf.reaim(self.belief)
        self._mask = self._masks()
        self._entropy = self.belief.entropy_bits()
        scene = self._scene(self.true_model)
        mujoco.mj_resetData(scene.model, scene.data)
        scene.set_object_offset(self.true_position)
        self._touchers[self.true_model].hand.park(scene.data)
        mujoco.mj_forward(scene.model, scene.data)
        self._placed = (self.true_position.copy(), scene.object_position())
        self.touches, self.steps, self.path_length = 0, 0, 0.0
        self._done, self._reset_called, self._last_reading = False, True, None
        self._frames.start()
        return self._observation(None), self._info(ig=0.0, valid=True, cost=0.0)

    def step(self, action):
        if not self._reset_called:
            raise RuntimeError("step() called before reset(): call reset() first")
        if self._done:
            raise RuntimeError("step() called after the episode ended: call reset()")
        if self.continuous:                     # any poke: its own model, never masked
            (cand, model), a = self._continuous.touch(action, self.belief), 0
        else:
            a = check_action(action, len(self.candidates))
            cand, model = self.candidates[a], self.inference
        self.steps += 1
        if not self.continuous and not self._mask[a]:
            # Documented no-op: a masked candidate is not executed (its start pose would
            # collide); the step counts towards max_touches, the belief is unchanged.
            truncated = self.steps >= self.max_touches
            self._done = truncated
            self._frames.add()
            return (self._observation(self._last_reading), 0.0, False, truncated,
                    self._info(ig=0.0, valid=False, cost=0.0, ended=truncated))
        if self.touches > 0:
            self.inference.predict(self.belief)   # Eq. 1: the last touch may have moved it
        reading = self._touchers[self.true_model].execute(
            cand, self.noise, self.np_random, observer=self._frames.observer(cand))
        # The object's actual pose now (a touch may nudge a free object).
        offset, at = self._placed
        self.true_position = offset + (self._scenes[self.true_model].object_position() - at)
        before = self.belief.log.copy()
        if reading.start_blocked and not self.continuous:
            self._blocked[a] = self.inference.shifts[a].copy()
        model.update(self.belief, a, reading.measurement())
        self.inference.reaim(self.belief)       # paper III-C: the next candidates aim here
        self._mask = self._masks()
        ig = self.belief.gain_bits(before)     # cells without mass (-inf) left out
        self.touches += 1
        self.path_length += cand.path_length
        self._last_reading = reading
        # "entropy": H(last step's posterior) - H(this one), so an episode's return is the
        # information gained less the cost and cannot be farmed; "kl": the touch's IG.
        gain = self._entropy - self.belief.entropy_bits() if self.reward == "entropy" else ig
        self._entropy = self.belief.entropy_bits()
        reward = gain - self.gamma * cand.path_length
        terminated = self._resolved()
        truncated = (not terminated) and self.steps >= self.max_touches
        self._done = terminated or truncated
        self._frames.add()
        return (self._observation(reading), float(reward), bool(terminated), bool(truncated),
                self._info(ig=ig, valid=True, cost=cand.path_length,
                           ended=terminated or truncated, terminated=terminated))

    def continuous_touch(self, action, cells=None):
        """``(touch, model)`` of a continuous action at the current belief, as :meth:`step`
        would execute it (the :class:`~nbt_envs.world.actions.TouchAction`, and the belief's
        :class:`~nbt_envs.model.inference.InferenceModel` of it, its candidate 0); nothing
        changes. ``cells`` (bool, ``(models, points)``): the model's tables at those cells
        only, the rest read as never touched (for scoring a belief without mass there).
        ``continuous=True`` only."""
        if not self.continuous:
            raise ValueError("continuous_touch is for an env made with continuous=True")
        if self.belief is None:
            raise RuntimeError("continuous_touch() called before reset(): call reset() first")
        return self._continuous.touch(action, self.belief, cells)

    def action_masks(self) -> np.ndarray:
        """Bool (K,): candidates whose start pose is in contact for at most 1% of the belief
        (and, with ``path_share``, whose path meets nothing else for more than that share),
        less any seen not to start at its current aim."""
        if self.belief is None:
            return np.ones(len(self.candidates), dtype=bool)
        return self._mask.copy()

    def _masks(self) -> np.ndarray:
        # A move seen not to start (the start pose hit the object) stays masked at its aim.
        mask = self.inference.masks(self.belief)
        for a, shift in self._blocked.items():
            mask[a] &= not np.array_equal(self.inference.shifts[a], shift)
        return mask

    def model_confidence(self, belief=None) -> float:
        """P(the reported model is right) (:meth:`nbt_envs.envs.task.TaskSpec.model_confidence`)
        of ``belief`` (default: the env's own), so a resolved episode meets the success
        criterion with that chance."""
        return self.inference.model_confidence(self.belief if belief is None else belief)

    def _resolved(self) -> bool:
        return self.inference.resolves(self.belief)

    def resolves(self, belief) -> bool:
        """The stopping rule (:meth:`nbt_envs.model.inference.InferenceModel.resolves`): whether
        ``belief`` has its position std within ``threshold`` and its
        :meth:`model_confidence` at least ``model_threshold``."""
        return self.inference.resolves(belief)

    # --- observation and info -------------------------------------------------------
    def _observation(self, reading) -> dict:
        if reading is not None:
            return _observation.of_reading(reading)
        hand = self._touchers[self.true_model].hand
        return _observation.before_touching(*hand.palm_pose(self._scene(self.true_model).data))

    def _info(self, **step) -> dict:        # ig, valid, cost; ended, terminated
        return _observation.info(self.belief, self.spec_task, self.true_model,
                                 self.true_position, self.touches, self.action_masks(), **step)

    # --- rendering ------------------------------------------------------------------
    def render(self):
        """The frame, or the frames since the last call (:class:`._render.Frames`)."""
        if self.render_mode is not None and not self._reset_called:
            raise RuntimeError("render() called before reset()")
        return None if self.render_mode is None else self._frames.render()

    def close(self):
        self._frames.close()
