"""Observation wrappers for learned agents.

* :class:`BeliefFeatures`: the env's belief summarised (posterior mean and
  covariance, entropy, model marginal, touches used), so a learned agent acts on
  the same belief as NBT.
* :class:`ReadingAndAction`: the latest raw reading and the action that took it, for
  agents that act on readings only (:func:`reading_history`: the last ``k`` of them,
  through Gymnasium's frame stack).
* :class:`EntropyReward`: the training reward of the learned comparators.
* :class:`MaskedObservation`: the observation flattened beside the action mask, under
  the keys the RL library with action masking reads (:data:`MASK_KEYS`: Tianshou,
  RLlib, TorchRL).

The first two give a flat ``Box`` of float32, as Stable-Baselines3 policies expect.
"""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from nbt_envs.envs.base import as_touch_env


class BeliefFeatures(gym.ObservationWrapper, gym.utils.RecordConstructorArgs):
    """Observation = [mean / half-width (3), covariance / half-width^2 (6, upper
    triangle), entropy / log2(cells) (1), model probabilities (M), touches / max (1)]."""

    def __init__(self, env: gym.Env):
        gym.utils.RecordConstructorArgs.__init__(self)
        gym.ObservationWrapper.__init__(self, env)
        base = as_touch_env(env)
        self._half = np.array(base.spec_task.half_width)
        self._iu = np.triu_indices(3)
        self._hmax = math.log2(base.inference.n_cells)
        n = 3 + 6 + 1 + base.n_models + 1
        lo = np.full(n, -1.0, dtype=np.float32)
        lo[3:] = 0.0
        lo[3:9][np.array([1, 2, 4])] = -1.0       # off-diagonal covariances
        hi = np.ones(n, dtype=np.float32)
        self.observation_space = spaces.Box(lo, hi, (n,), np.float32)

    def observation(self, observation):
        base = self.env.unwrapped
        b = base.belief
        mean = b.mean() / self._half
        cov = (b.covariance() / np.outer(self._half, self._half))[self._iu]
        h = b.entropy_bits() / self._hmax
        out = np.concatenate([mean, cov, [h], b.model_probabilities(),
                              [base.steps / base.max_touches]])
        return np.clip(out, self.observation_space.low, self.observation_space.high) \
            .astype(np.float32)


class ReadingAndAction(gym.ObservationWrapper, gym.utils.RecordConstructorArgs):
    """Observation = the latest reading (the env's Dict observation flattened,
    ``gymnasium.spaces.flatten``) followed by a one-hot of the action that took it (all
    zeros after ``reset``). For agents that act on readings only; a history of ``k`` of
    them is Gymnasium's own frame stack, :func:`reading_history`.

    Kept hand-written because no Gymnasium wrapper adds the action to the observation;
    :meth:`features` computes the same vector without stepping, for an agent that drives
    the env itself.
    """

    def __init__(self, env: gym.Env):
        gym.utils.RecordConstructorArgs.__init__(self)
        gym.ObservationWrapper.__init__(self, env)
        as_touch_env(env)
        self._inner = env.observation_space
        self._n_actions = int(env.action_space.n)
        self._reading = int(spaces.flatdim(self._inner))
        n = self._reading + self._n_actions
        self.observation_space = spaces.Box(-np.inf, np.inf, (n,), np.float32)
        self._last_action = None

    def reset(self, **kwargs):
        self._last_action = None
        return super().reset(**kwargs)

    def step(self, action):
        self._last_action = int(action)
        return super().step(action)

    def features(self, observation, action: int | None) -> np.ndarray:
        """The vector for ``observation``, the reading of ``action`` (None: the reset's)."""
        out = np.zeros(self._reading + self._n_actions, dtype=np.float32)
        out[:self._reading] = spaces.flatten(self._inner, observation)
        if action is not None:
            if not 0 <= int(action) < self._n_actions:
                raise ValueError(f"action must be in [0, {self._n_actions}), got {action!r}")
            out[self._reading + int(action)] = 1.0
        return out

    def observation(self, observation):
        return self.features(observation, self._last_action)


def reading_history(env: gym.Env, k: int = 4) -> gym.Env:
    """The last ``k`` :class:`ReadingAndAction` vectors, oldest first and zeros before the
    episode's start, flattened into one ``Box``: Gymnasium's
    ``FrameStackObservation(padding_type="zero")`` and ``FlattenObservation`` over
    :class:`ReadingAndAction` (``k=1`` is that wrapper alone)."""
    if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or not 1 <= k <= 100:
        raise ValueError(f"k must be an integer in [1, 100], got {k!r}")
    env = ReadingAndAction(env)
    if k == 1:
        return env
    from gymnasium.wrappers import FlattenObservation, FrameStackObservation
    return FlattenObservation(FrameStackObservation(env, int(k), padding_type="zero"))


class EntropyReward(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Reward = entropy reduction of the belief (bits) - ``touch_cost`` per step.

    The env's default reward is the entropy reduction too, less ``gamma`` times the hand's
    path length; this wrapper charges a fixed cost per touch instead, which is what the
    benchmark scores (touches). Both telescope: an episode's return is H(prior) - H(final)
    less the costs, so only ending sure (and early) pays. (The KL form, ``reward="kl"``,
    does not: a belief that swings back and forth earns it again and again.) Used to train
    the learned comparators; the evaluation metrics are the same for all.
    """

    def __init__(self, env: gym.Env, touch_cost: float = 0.5):
        gym.utils.RecordConstructorArgs.__init__(self, touch_cost=touch_cost)
        gym.Wrapper.__init__(self, env)
        as_touch_env(env)
        ok = isinstance(touch_cost, (int, float)) and not isinstance(touch_cost, bool)
        if not (ok and math.isfinite(touch_cost) and touch_cost >= 0):
            raise ValueError(f"touch_cost must be a finite number >= 0, got {touch_cost!r}")
        self.touch_cost = float(touch_cost)
        self._entropy = None

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self._entropy = info["entropy_bits"]
        return obs, info

    def step(self, action):
        obs, _, terminated, truncated, info = self.env.step(action)
        reward = self._entropy - info["entropy_bits"] - self.touch_cost
        self._entropy = info["entropy_bits"]
        return obs, float(reward), terminated, truncated, info


MASK_KEYS = {"tianshou": ("obs", "mask"), "rllib": ("observations", "action_mask"),
             "torchrl": ("observation", "action_mask")}
"""The keys of the observation and of the action mask, per library: Tianshou's
``Batch(obs=..., mask=...)``, RLlib's action-masking models, TorchRL's ``ActionMask``
transform (its default key)."""


class MaskedObservation(gym.ObservationWrapper, gym.utils.RecordConstructorArgs):
    """Observation = ``{obs_key: the env's observation flattened to a float32 Box,
    mask_key: the action mask (MultiBinary(K), 1 where the candidate may start)}``, the
    mask as ``info["action_mask"]`` and ``env.unwrapped.action_masks()`` give it, for the
    RL libraries that read it from the observation. ``library`` picks the keys
    (:data:`MASK_KEYS`); the env under it may be a feature wrapper
    (:class:`BeliefFeatures`) or the env itself (its Dict observation is flattened with
    ``gymnasium.spaces.flatten``)."""

    def __init__(self, env: gym.Env, library: str = "torchrl"):
        if library not in MASK_KEYS:
            raise ValueError(f"library must be one of {', '.join(MASK_KEYS)}, got {library!r}")
        gym.utils.RecordConstructorArgs.__init__(self, library=library)
        gym.ObservationWrapper.__init__(self, env)
        if not isinstance(env.action_space, spaces.Discrete):
            raise ValueError(f"MaskedObservation needs a Discrete action space, got "
                             f"{env.action_space!r}")
        self.library = library
        self.obs_key, self.mask_key = MASK_KEYS[library]
        self._inner = env.observation_space
        flat = spaces.flatten_space(self._inner)
        self.observation_space = spaces.Dict({
            self.obs_key: spaces.Box(flat.low.astype(np.float32), flat.high.astype(np.float32),
                                     flat.shape, np.float32),
            self.mask_key: spaces.MultiBinary(int(env.action_space.n))})

    def observation(self, observation):
        flat = spaces.flatten(self._inner, observation).astype(np.float32)
        mask = as_touch_env(self.env).action_masks().astype(np.int8)
        return {self.obs_key: flat, self.mask_key: mask}
