"""Learned comparators (Stable-Baselines3 / sb3-contrib) on the touch tasks.

* ``ppo``, ``dqn``: on :class:`~nbt_envs.envs.wrappers.BeliefFeatures` (the same belief NBT
  uses, summarised);
* ``maskable_ppo``: the same, with ``action_masks()`` (sb3-contrib's MaskablePPO);
* ``qrdqn``: the same, sb3-contrib's QR-DQN (the return's quantiles; DQN's settings);
* ``recurrent_ppo``: on the raw readings (the latest reading and the action that took
  it, :class:`~nbt_envs.envs.wrappers.ReadingAndAction`), an LSTM policy keeping the history;
* ``sac``, ``tqc``, ``crossq`` (:data:`CONTINUOUS_ALGOS`): the off-policy continuous-control
  learners (SAC from Stable-Baselines3, TQC and CrossQ from sb3-contrib) on the envs'
  continuous touches (``continuous=True``: a ``Box(5)`` poke relative to the belief), on
  :class:`~nbt_envs.envs.wrappers.BeliefFeatures`.

They train on :class:`~nbt_envs.envs.wrappers.EntropyReward` (entropy reduction minus 0.5 bit
per touch, which telescopes). Their hyperparameters, wrappers and budgets are RL Zoo
files (:mod:`baselines.zoo`); :func:`baselines.jobs.train.train` trains them. This module
is the agent's side: which algorithms there are, the features each acts on, and a trained
model loaded as an agent.

A model zip holds pickles, so SB3's loader runs whatever a crafted file carries;
:class:`RLAgent` loads weights and plain data instead (:func:`load_policy`), and SB3's
loader only when asked (``trusted=True``, ``nbt-bench run --trust-model``).
"""

from __future__ import annotations

import itertools
import json
from pathlib import Path

import gymnasium as gym
import numpy as np

from nbt_envs.envs.base import as_touch_env
from nbt_envs.envs.wrappers import BeliefFeatures, ReadingAndAction

ALGOS: tuple[str, ...] = ("ppo", "dqn", "maskable_ppo", "recurrent_ppo", "qrdqn")
"""The learned comparators on the discrete touches, by algorithm (the one list: the
command line and ``nbt-bench compare`` read it)."""
CONTINUOUS_ALGOS: tuple[str, ...] = ("sac", "tqc", "crossq")
"""The learners of the continuous touches: they train and act on an env made with
``continuous=True`` (:func:`baselines.jobs.train.make_env` makes it so)."""
TRAINABLE: tuple[str, ...] = (*ALGOS, *CONTINUOUS_ALGOS)
"""Every algorithm :func:`train` trains from a file of :mod:`baselines.zoo`."""


def require_rl():
    try:
        import sb3_contrib  # noqa: F401
        import stable_baselines3  # noqa: F401
    except ImportError:
        raise ValueError('learned agents need the rl extra: pip install torch==2.13.0 && '
                         'pip install ".[rl]"') from None


LOADABLE: tuple[str, ...] = (*ALGOS, "a2c", "trpo", *CONTINUOUS_ALGOS)
"""The algorithms whose model zips :class:`RLAgent` loads (weights only): the comparators'
and the other discrete-action ones of Stable-Baselines3 and sb3-contrib, and the
continuous learners, each trained on :class:`~nbt_envs.envs.wrappers.BeliefFeatures`
(RecurrentPPO on :class:`~nbt_envs.envs.wrappers.ReadingAndAction`), as :func:`features`
says."""


def is_continuous(algo: str) -> bool:
    """Whether ``algo`` acts on the continuous touches (:data:`CONTINUOUS_ALGOS`)."""
    return algo in CONTINUOUS_ALGOS


def algo_class(algo: str, allowed: tuple[str, ...] = TRAINABLE):
    require_rl()
    import sb3_contrib
    import stable_baselines3 as sb3
    classes = {"ppo": sb3.PPO, "dqn": sb3.DQN, "maskable_ppo": sb3_contrib.MaskablePPO,
               "recurrent_ppo": sb3_contrib.RecurrentPPO, "a2c": sb3.A2C,
               "trpo": sb3_contrib.TRPO, "qrdqn": sb3_contrib.QRDQN, "sac": sb3.SAC,
               "tqc": sb3_contrib.TQC, "crossq": sb3_contrib.CrossQ}
    if algo not in allowed:
        raise ValueError(f"unknown algo {algo!r}: choose from {', '.join(allowed)}")
    return classes[algo]


def features(algo: str, env: gym.Env) -> gym.Env:
    """The observation wrapper the algorithm learns on (the last ``env_wrapper`` of its
    hyperparameter file; tested to agree)."""
    if algo == "recurrent_ppo":
        return ReadingAndAction(env)
    return BeliefFeatures(env)


_POLICY_MODULES = {"ppo": "stable_baselines3.common.policies",
                   "dqn": "stable_baselines3.dqn.policies",
                   "maskable_ppo": "sb3_contrib.common.maskable.policies",
                   "recurrent_ppo": "sb3_contrib.common.recurrent.policies",
                   "a2c": "stable_baselines3.common.policies",
                   "trpo": "stable_baselines3.common.policies",
                   "qrdqn": "sb3_contrib.qrdqn.policies",
                   "sac": "stable_baselines3.sac.policies",
                   "tqc": "sb3_contrib.tqc.policies",
                   "crossq": "sb3_contrib.crossq.policies"}
_POLICY_KWARGS = ("lstm_hidden_size", "n_lstm_layers", "net_arch", "shared_lstm",
                  "enable_critic_lstm", "n_quantiles", "n_critics", "use_sde")
"""The policy keywords a model file may set (plain JSON values only)."""
_TRAINING_KWARGS = ("optimizer_class", "optimizer_kwargs")
"""Policy keywords of training alone (A2C's RMSprop), left out unread: acting needs no
optimizer."""


MODEL_LIMITS = {"data": 1 << 20, "policy.pth": 256 << 20, "width": 4096, "layers": 8,
                "parameters": 20_000_000}
"""What a model file may ask for before anything is read or built: the zip's ``data`` entry
and ``policy.pth`` (bytes, from the zip's directory, before decompressing), a layer's
width and the number of layers (``net_arch``, ``lstm_hidden_size``, ``n_lstm_layers``),
and the policy's parameters estimated from them (the shipped ones have under 100,000)."""


def _check_member_sizes(path: Path, z) -> None:
    for name in ("data", "policy.pth"):
        try:
            info = z.getinfo(name)
        except KeyError:
            continue
        if info.file_size > MODEL_LIMITS[name]:
            raise ValueError(f"model {str(path)!r}: its {name} entry is {info.file_size:,} "
                             f"bytes unpacked, more than the {MODEL_LIMITS[name]:,} a model "
                             "of this benchmark may have")


def _check_policy_kwargs(path: Path, kwargs: dict, n_in: int, n_out: int,
                         continuous: bool = False) -> None:
    """Each keyword of ``kwargs`` (already limited to :data:`_POLICY_KWARGS`) a plain value
    in range, and the network they describe within :data:`MODEL_LIMITS`."""
    width, layers = MODEL_LIMITS["width"], MODEL_LIMITS["layers"]

    def sizes(key, value) -> list[int]:
        if not isinstance(value, list) or len(value) > layers or not all(
                isinstance(v, int) and not isinstance(v, bool) and 1 <= v <= width
                for v in value):
            raise ValueError(f"model {str(path)!r}: policy keyword {key} must be a list of "
                             f"at most {layers} layer widths in [1, {width}], got {value!r}")
        return value

    branches: list[list[int]] = []
    arch = kwargs.get("net_arch")
    if isinstance(arch, dict):
        if not arch or set(arch) - {"pi", "vf", "qf"}:
            raise ValueError(f"model {str(path)!r}: policy keyword net_arch must be a list or "
                             f"a dict of 'pi', 'vf' (or 'qf') lists, got {arch!r}")
        branches = [sizes(f"net_arch[{k!r}]", v) for k, v in arch.items()]
    elif arch is not None:
        branches = [sizes("net_arch", arch)]
    lstm = kwargs.get("lstm_hidden_size", 0)
    nl = kwargs.get("n_lstm_layers", 1)
    for key, v, lo, hi in (("lstm_hidden_size", lstm, 0, width), ("n_lstm_layers", nl, 1, layers)):
        if key in kwargs and (not isinstance(v, int) or isinstance(v, bool)
                              or not lo + (key == "lstm_hidden_size") <= v <= hi):
            raise ValueError(f"model {str(path)!r}: policy keyword {key} must be an integer "
                             f"in [{lo + (key == 'lstm_hidden_size')}, {hi}], got {v!r}")
    nq = kwargs.get("n_quantiles", 1)
    if "n_quantiles" in kwargs and (not isinstance(nq, int) or isinstance(nq, bool)
                                    or not 1 <= nq <= 1000):
        raise ValueError(f"model {str(path)!r}: policy keyword n_quantiles must be an "
                         f"integer in [1, 1000], got {nq!r}")
    nc = kwargs.get("n_critics", 1)
    if "n_critics" in kwargs and (not isinstance(nc, int) or isinstance(nc, bool)
                                  or not 1 <= nc <= 10):
        raise ValueError(f"model {str(path)!r}: policy keyword n_critics must be an "
                         f"integer in [1, 10], got {nc!r}")
    n_out = n_out * nq
    for key in ("shared_lstm", "enable_critic_lstm", "use_sde"):
        if key in kwargs and not isinstance(kwargs[key], bool):
            raise ValueError(f"model {str(path)!r}: policy keyword {key} must be true or "
                             f"false, got {kwargs[key]!r}")
    # Parameters: each branch's dense layers from the input (or the LSTM's output), the
    # LSTM's four gates per layer (actor and critic), the heads.
    first = lstm or n_in
    total = 2 * 4 * lstm * (n_in + lstm + 2) * nl if lstm else 0
    # An off-policy learner's actor, critics and their targets: each critic also reads the
    # action (counted at every branch: an upper estimate).
    copies, extra = (1 + 2 * (nc if "n_critics" in kwargs else 2), n_out) if continuous \
        else (1, 0)
    for widths in branches or [[64, 64]]:
        dims = [first + extra, *widths]
        total += copies * sum((a + 1) * b for a, b in itertools.pairwise(dims))
        total += copies * (dims[-1] + 1) * (n_out + 1)
    if total > MODEL_LIMITS["parameters"]:
        raise ValueError(f"model {str(path)!r}: its policy keywords describe about {total:,} "
                         f"parameters, more than the {MODEL_LIMITS['parameters']:,} a model of "
                         "this benchmark may have")


def _policy_class(algo: str):
    require_rl()
    import sb3_contrib.common.maskable.policies as maskable
    import sb3_contrib.common.recurrent.policies as recurrent
    from sb3_contrib.crossq.policies import CrossQPolicy
    from sb3_contrib.qrdqn.policies import QRDQNPolicy
    from sb3_contrib.tqc.policies import TQCPolicy
    from stable_baselines3.common.policies import ActorCriticPolicy
    from stable_baselines3.dqn.policies import DQNPolicy
    from stable_baselines3.sac.policies import SACPolicy
    if algo not in LOADABLE:
        raise ValueError(f"unknown algo {algo!r}: choose from {', '.join(LOADABLE)}")
    return {"ppo": ActorCriticPolicy, "dqn": DQNPolicy,
            "maskable_ppo": maskable.MaskableActorCriticPolicy,
            "recurrent_ppo": recurrent.RecurrentActorCriticPolicy,
            "a2c": ActorCriticPolicy, "trpo": ActorCriticPolicy, "qrdqn": QRDQNPolicy,
            "sac": SACPolicy, "tqc": TQCPolicy, "crossq": CrossQPolicy}[algo]


def load_policy(algo: str, path: str | Path, observation_space, action_space):
    """The policy of a Stable-Baselines3 model zip, loaded as weights and plain data: the
    network is rebuilt here for ``algo`` and the given spaces, its weights read from the
    zip's ``policy.pth`` with ``torch.load(weights_only=True)`` and its keywords from the
    JSON of the zip's ``data`` entry, whose pickled fields are never decoded. A crafted
    file cannot run code; one that is not such a zip, or is another algorithm's or
    another task's, is a ``ValueError`` naming it."""
    import io
    import zipfile

    import torch

    cls = _policy_class(algo)
    path = Path(path)
    try:
        with zipfile.ZipFile(path) as z:
            names = set(z.namelist())
            if "policy.pth" not in names:
                raise ValueError(f"model {str(path)!r} is not a Stable-Baselines3 model zip "
                                 "(no policy.pth)")
            _check_member_sizes(path, z)
            data = json.loads(z.read("data")) if "data" in names else {}
            if not isinstance(data, dict):
                raise ValueError(f"model {str(path)!r} is not a Stable-Baselines3 model zip")
            kwargs = data.get("policy_kwargs") or {}
            if isinstance(kwargs, dict):
                # SB3 writes a dict with a value JSON cannot hold as a pickle (":type:",
                # ":serialized:", never decoded here) beside its items, each as JSON or
                # as its str: the plain items are read, the training ones left out.
                kwargs = {k: v for k, v in kwargs.items()
                          if k not in (*_TRAINING_KWARGS, ":type:", ":serialized:")}
            if not isinstance(kwargs, dict) \
                    or set(kwargs) - set(_POLICY_KWARGS):
                raise ValueError(f"model {str(path)!r} has policy keywords this loader does not "
                                 f"take ({sorted(kwargs) if isinstance(kwargs, dict) else kwargs!r}"
                                 "); load it with --trust-model only if you trust the file")
            n_in = int(np.prod(observation_space.shape))
            _check_policy_kwargs(path, kwargs, n_in, _action_outputs(action_space),
                                 is_continuous(algo))
            weights = torch.load(io.BytesIO(z.read("policy.pth")), map_location="cpu",
                                 weights_only=True)
    except (zipfile.BadZipFile, OSError, json.JSONDecodeError, UnicodeDecodeError) as err:
        raise ValueError(f"model {str(path)!r} cannot be read: {err}") from None
    except ValueError:
        raise
    except Exception as err:     # torch's refusal of anything but plain tensors, and more
        raise ValueError(f"model {str(path)!r}: its weights are not plain tensors "
                         f"({type(err).__name__}); load it with --trust-model only if you "
                         "trust the file") from None
    if not isinstance(data, dict) or not isinstance(weights, dict):
        raise ValueError(f"model {str(path)!r} is not a Stable-Baselines3 model zip")
    module = data.get("policy_class", {})
    module = module.get("__module__") if isinstance(module, dict) else None
    if module is not None and module != _POLICY_MODULES[algo]:
        other = [a for a, m in _POLICY_MODULES.items() if m == module]
        raise ValueError(f"model {str(path)!r} is a {other[0] if other else module} model, "
                         f"not {algo}")
    policy = cls(observation_space, action_space, lambda _: 0.0, **kwargs)
    want = policy.state_dict()
    if set(weights) != set(want):
        raise ValueError(f"model {str(path)!r} is not a {algo} model (its weights are "
                         f"{sorted(set(weights) ^ set(want))[:3]}...)")
    for key, w in weights.items():
        if not isinstance(w, torch.Tensor) or w.shape != want[key].shape:
            raise ValueError(f"model {str(path)!r} was trained on another task or action set "
                             f"({key}: {tuple(getattr(w, 'shape', ()))} in the file, "
                             f"{tuple(want[key].shape)} here)")
    policy.load_state_dict(weights, strict=True)
    policy.set_training_mode(False)
    return policy


def _action_outputs(space) -> int:
    # The policy's outputs per action: one per discrete action, a mean and a log std per
    # dimension of a Box.
    return int(space.n) if isinstance(space, gym.spaces.Discrete) \
        else 2 * int(np.prod(space.shape))


def _same_space(a, b) -> bool:
    if isinstance(a, gym.spaces.Discrete) or isinstance(b, gym.spaces.Discrete):
        return isinstance(a, gym.spaces.Discrete) and isinstance(b, gym.spaces.Discrete) \
            and int(a.n) == int(b.n)
    return a.shape == b.shape


class RLAgent:
    """A trained comparator of the shared agent interface: ``act(obs, info) -> int`` (a
    continuous learner's: the ``Box`` action, float32).

    ``model`` is a path to a zip saved by :func:`train`, loaded by :func:`load_policy`
    (weights and plain data: a crafted file cannot run code). ``trusted=True`` loads it
    with Stable-Baselines3's own loader instead, which unpickles the file: only for files
    you trust.
    """

    def __init__(self, env, algo: str, model, seed: int | None = None, trusted: bool = False):
        base = as_touch_env(env)
        cls = algo_class(algo, LOADABLE)
        path = Path(model)
        if path.is_dir():
            raise ValueError(f"model file {str(path)!r} is a folder, not a model zip")
        if not path.is_file():
            raise ValueError(f"model file {str(path)!r} does not exist")
        if is_continuous(algo) != bool(getattr(base, "continuous", False)):
            raise ValueError(f"{algo} acts on an env made with continuous="
                             f"{is_continuous(algo)}, got one with continuous="
                             f"{bool(getattr(base, 'continuous', False))}")
        self.algo = algo
        self.env = base
        self.wrapper = features(algo, base)
        if trusted:
            loaded = cls.load(path, device="cpu")
            if loaded.observation_space.shape != self.wrapper.observation_space.shape \
                    or not _same_space(loaded.action_space, base.action_space):
                raise ValueError(f"model {str(path)!r} was trained on another task or action "
                                 f"set (observation {loaded.observation_space.shape}, "
                                 f"actions {loaded.action_space})")
            self.policy = loaded.policy
        else:
            self.policy = load_policy(algo, path, self.wrapper.observation_space,
                                      base.action_space)
        self.reset()

    def reset(self) -> None:
        self._state = None
        self._start = np.ones((1,), dtype=bool)
        self._last = None

    def act(self, obs, info=None) -> int:
        if isinstance(self.wrapper, ReadingAndAction):
            feats = self.wrapper.features(obs, self._last)
        else:
            feats = self.wrapper.observation(obs)
        kwargs = {"deterministic": True}
        if self.algo == "maskable_ppo":
            kwargs["action_masks"] = self.env.action_masks()
        if self.algo == "recurrent_ppo":
            action, self._state = self.policy.predict(feats, state=self._state,
                                                      episode_start=self._start, **kwargs)
            self._start = np.zeros((1,), dtype=bool)
        else:
            action, _ = self.policy.predict(feats, **kwargs)
        if is_continuous(self.algo):
            return np.asarray(action, dtype=np.float32).reshape(-1)
        self._last = int(action)
        return self._last
