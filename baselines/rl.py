"""Learned comparators (Stable-Baselines3 / sb3-contrib) on the touch tasks.

* ``ppo``, ``dqn``: on :class:`~nbt_envs.wrappers.BeliefFeatures` (the same belief NBT
  uses, summarised);
* ``maskable_ppo``: the same, with ``action_masks()`` (sb3-contrib's MaskablePPO);
* ``recurrent_ppo``: on the raw readings (the latest reading and the action that took
  it, :class:`~nbt_envs.wrappers.ReadingAndAction`), an LSTM policy keeping the history;
* ``sac``, ``tqc``, ``crossq`` (:data:`CONTINUOUS_ALGOS`): the off-policy continuous-control
  learners (SAC from Stable-Baselines3, TQC and CrossQ from sb3-contrib) on the envs'
  continuous touches (``continuous=True``: a ``Box(5)`` poke relative to the belief), on
  :class:`~nbt_envs.wrappers.BeliefFeatures`.

They train on :class:`~nbt_envs.wrappers.EntropyReward` (entropy reduction minus 0.5 bit
per touch, which telescopes). Their hyperparameters, wrappers and budgets are RL Zoo
files (:mod:`baselines.zoo`); :func:`train` is a thin layer over Stable-Baselines3 that
keeps the checkpoint best on held-out validation seeds (SB3's ``EvalCallback``).

A model zip holds pickles, so SB3's loader runs whatever a crafted file carries;
:class:`RLAgent` loads weights and plain data instead (:func:`load_policy`), and SB3's
loader only when asked (``trusted=True``, ``nbt-bench run --trust-model``).
"""

from __future__ import annotations

import itertools
import json
import time
from pathlib import Path

import gymnasium as gym
import numpy as np

import nbt_envs  # registers the ids
from baselines.io import moving_mean, save_figure, write_csv
from nbt_envs.envs.base import as_touch_env
from nbt_envs.task import ENV_REVISION
from nbt_envs.wrappers import BeliefFeatures, ReadingAndAction

ALGOS: tuple[str, ...] = ("ppo", "dqn", "maskable_ppo", "recurrent_ppo")
"""The learned comparators on the discrete touches, by algorithm (the one list: the
command line and ``nbt-bench compare`` read it)."""
CONTINUOUS_ALGOS: tuple[str, ...] = ("sac", "tqc", "crossq")
"""The learners of the continuous touches: they train and act on an env made with
``continuous=True`` (:func:`make_env` makes it so)."""
TRAINABLE: tuple[str, ...] = (*ALGOS, *CONTINUOUS_ALGOS)
"""Every algorithm :func:`train` trains from a file of :mod:`baselines.zoo`."""


def _require():
    try:
        import sb3_contrib  # noqa: F401
        import stable_baselines3  # noqa: F401
    except ImportError:
        raise ValueError('learned agents need the rl extra: pip install torch==2.13.0 && '
                         'pip install ".[rl]"') from None


LOADABLE: tuple[str, ...] = (*ALGOS, "a2c", "trpo", "qrdqn", *CONTINUOUS_ALGOS)
"""The algorithms whose model zips :class:`RLAgent` loads (weights only): the comparators'
and the other discrete-action ones of Stable-Baselines3 and sb3-contrib, and the
continuous learners, each trained on :class:`~nbt_envs.wrappers.BeliefFeatures`
(RecurrentPPO on :class:`~nbt_envs.wrappers.ReadingAndAction`), as :func:`features`
says."""


def is_continuous(algo: str) -> bool:
    """Whether ``algo`` acts on the continuous touches (:data:`CONTINUOUS_ALGOS`)."""
    return algo in CONTINUOUS_ALGOS


def _algo_class(algo: str, allowed: tuple[str, ...] = TRAINABLE):
    _require()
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


TOUCH_COST = 0.5
"""Bits charged per touch in the training reward (:class:`EntropyReward`; the files in
:mod:`baselines.zoo` set it, tested to agree)."""
PLATEAU_BATCH = 100
"""Bootstrap resamples :func:`plateau` draws at a time (bounds its memory)."""
VALIDATION_SEED = 20_000
"""The validation episodes' first seed: every evaluation of a training run resets its
validation env to ``VALIDATION_SEED`` (the same episodes each time), held out from the
training episodes and from the sweep's and compare's evaluation seeds."""
VALIDATION_EPISODES = 20
EVALUATIONS = 8
"""Validation evaluations per training run (every ``steps // EVALUATIONS`` steps)."""


def config(algo: str, env_id: str) -> dict:
    """``algo``'s RL Zoo entry for ``env_id`` (:func:`baselines.zoo.hyperparameters`)."""
    from baselines.zoo import hyperparameters

    _algo_class(algo)
    return hyperparameters(algo, task_id(env_id))


def task_id(env_id: str) -> str:
    """The registered id of a task given by id or short name."""
    from nbt_envs import task
    return task.get(env_id).id


def make_env(algo: str, env_id: str, **env_kwargs) -> gym.Env:
    """The training env of ``algo``: the task, the wrappers of its hyperparameter file
    (the training reward, :class:`~nbt_envs.wrappers.EntropyReward`, and the features),
    then SB3's Monitor. MaskablePPO reads the masks through the wrappers
    (``env.get_wrapper_attr("action_masks")``), as RL Zoo's env would give them. The
    continuous learners get the continuous touches (``continuous=True``), the others the
    discrete ones."""
    _require()
    from stable_baselines3.common.monitor import Monitor

    from baselines.zoo import wrap
    return Monitor(wrap(gym.make(task_id(env_id), **env_keywords(algo, env_kwargs)),
                        config(algo, env_id).get("env_wrapper")))


def env_keywords(algo: str, env_kwargs: dict) -> dict:
    """``env_kwargs`` with the action space ``algo`` acts on (``continuous``), or a
    ``ValueError`` where they ask for the other one."""
    want = is_continuous(algo)
    if "continuous" in env_kwargs and env_kwargs["continuous"] is not want:
        raise ValueError(f"{algo} acts on the {'continuous' if want else 'discrete'} "
                         f"touches, got continuous={env_kwargs['continuous']!r}")
    return {**env_kwargs, "continuous": True} if want else dict(env_kwargs)


def plateau(curve: list[dict], window: float = 0.2, tolerance: float | None = None,
            seed: int = 0) -> dict:
    """Is the learning curve flat at its end? Compares the mean episode reward of the
    last ``window`` of the training steps with the ``window`` before it: the difference
    (last - previous, bits) with a 95% bootstrap interval (``scipy.stats.bootstrap``).

    ``flat``: the whole interval is below ``tolerance`` (default half a touch's cost,
    :data:`TOUCH_COST` / 2 bits per episode), so any further gain is worth less than
    half a touch. ``still_improving``: the whole interval is above 0. ``declining``: the
    whole interval is below 0 (the learner got worse: the final policy is not its best).
    A noisy curve can be none of these (the interval is too wide to tell).

    Hand-written because neither SB3 nor RL Zoo judges a curve's end: SB3's
    ``StopTrainingOnNoModelImprovement`` stops after a count of evaluations without a new
    best, with no interval, and says nothing about a finished run."""
    if not 0 < window <= 0.5:
        raise ValueError(f"window must be in (0, 0.5], got {window!r}")
    tolerance = TOUCH_COST / 2 if tolerance is None else tolerance
    if not tolerance > 0:
        raise ValueError(f"tolerance must be > 0 bits, got {tolerance!r}")
    if not curve:
        raise ValueError("curve is empty: no episode finished during training")
    from scipy import stats

    t = np.array([c["timesteps"] for c in curve], dtype=float)
    r = np.array([c["reward"] for c in curve], dtype=float)
    end = t.max()
    last = r[t > end * (1 - window)]
    prev = r[(t > end * (1 - 2 * window)) & (t <= end * (1 - window))]
    if len(last) < 2 or len(prev) < 2:
        raise ValueError(f"too few episodes to judge the curve ({len(prev)} and {len(last)} "
                         "in the last two windows)")
    # In batches: all 2000 resamples (and BCa's jackknife) of ~8,000 episodes at once took
    # gigabytes.
    res = stats.bootstrap((last, prev), lambda a, b, axis=-1: a.mean(axis) - b.mean(axis),
                          n_resamples=2000, confidence_level=0.95, vectorized=True,
                          batch=PLATEAU_BATCH, rng=np.random.default_rng(seed))
    lo, hi = float(res.confidence_interval.low), float(res.confidence_interval.high)
    return {"window": window, "previous_mean": float(prev.mean()),
            "last_mean": float(last.mean()), "difference": float(last.mean() - prev.mean()),
            "ci95_low": lo, "ci95_high": hi,
            "episodes": [len(prev), len(last)], "tolerance": tolerance,
            "flat": bool(hi < tolerance), "still_improving": bool(lo > 0),
            "declining": bool(hi < 0)}


def verdict(p: dict) -> str:
    """One word for a :func:`plateau` result: declining, flat, still improving, undecided."""
    if p["declining"]:
        return "declining"
    if p["flat"]:
        return "flat"
    return "still improving" if p["still_improving"] else "undecided"


def _try_plateau(curve, seed):
    try:
        return plateau(curve, seed=seed)
    except ValueError:
        return None      # too short a training to judge


def _evaluation_callback(algo: str, eval_env, every: int, episodes: int, folder: Path):
    """SB3's ``EvalCallback`` (sb3-contrib's ``MaskableEvalCallback`` for MaskablePPO,
    which evaluates with the masks) saving the best checkpoint to ``folder``, with the
    validation env reset to :data:`VALIDATION_SEED` before each evaluation, so every
    checkpoint is judged on the same episodes."""
    if algo == "maskable_ppo":
        from sb3_contrib.common.maskable.callbacks import MaskableEvalCallback as Base
    else:
        from stable_baselines3.common.callbacks import EvalCallback as Base

    class SameEpisodes(Base):
        def _on_step(self) -> bool:
            if self.eval_freq > 0 and self.n_calls % self.eval_freq == 0:
                self.eval_env.seed(VALIDATION_SEED)
                self.eval_env.action_space.seed(VALIDATION_SEED)
            return super()._on_step()

    return SameEpisodes(eval_env, n_eval_episodes=episodes, eval_freq=every,
                        best_model_save_path=str(folder), log_path=str(folder / "evaluations"),
                        deterministic=True, verbose=0, warn=False)


def train(algo: str, env_id: str, steps: int | None = None, seed: int = 0,
          out: str | Path = "results/train", progress: bool = True,
          validation_episodes: int = VALIDATION_EPISODES, evaluations: int = EVALUATIONS,
          **env_kwargs) -> dict:
    """Train ``algo`` on ``env_id`` for ``steps`` env steps (None: the shipped budget,
    ``n_timesteps`` of its RL Zoo file), seeded, with the file's hyperparameters and
    wrappers. ``evaluations`` times during training the policy is evaluated
    (deterministic) on ``validation_episodes`` held-out episodes (seeds from
    :data:`VALIDATION_SEED`, the same ones each time), and the best checkpoint is kept.

    Writes into ``out``: ``model.zip`` (the best checkpoint on validation),
    ``evaluations.csv`` (per evaluation: steps, mean and std of the validation return,
    mean episode length, success rate by the env's ``info["is_success"]``),
    ``learning_curve.csv`` (per training episode: steps so far, reward, touches),
    ``learning_curve.png`` (with matplotlib) and ``training.json`` (the arguments,
    hyperparameters, versions, wall time, the validation record and :func:`plateau`'s
    verdict on the learning curve). Returns the paths, the curve and
    the record."""
    cls = _algo_class(algo)
    env_id = task_id(env_id)
    cfg = config(algo, env_id)
    env_kwargs = env_keywords(algo, env_kwargs)
    steps = int(cfg["n_timesteps"]) if steps is None else steps
    if isinstance(steps, bool) or not isinstance(steps, (int, np.integer)) or steps < 1:
        raise ValueError(f"steps must be an integer >= 1, got {steps!r}")
    for name, v in (("validation_episodes", validation_episodes),
                    ("evaluations", evaluations)):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
            raise ValueError(f"{name} must be an integer >= 1, got {v!r}")
    if evaluations > steps:
        raise ValueError(f"evaluations must be <= steps ({steps}), got {evaluations}")
    import torch
    from stable_baselines3.common.callbacks import BaseCallback, CallbackList

    # One thread: the policies are small, and training runs side by side on few cores.
    torch.set_num_threads(1)

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    env = make_env(algo, env_id, **env_kwargs)
    env.reset(seed=seed)
    env.action_space.seed(seed)
    curve: list[dict] = []

    class Curve(BaseCallback):
        def __init__(self):
            super().__init__()
            self.bar = None

        def _on_training_start(self):
            if progress:
                from tqdm import tqdm
                self.bar = tqdm(total=steps, desc=f"train {algo}", unit="step", leave=False)

        def _on_step(self):
            if self.bar is not None:
                self.bar.update(1)
            for info in self.locals.get("infos", []):
                ep = info.get("episode")
                if ep is not None:
                    curve.append({"timesteps": int(self.num_timesteps), "reward": float(ep["r"]),
                                  "touches": int(info.get("touches", ep["l"]))})
            return True

        def _on_training_end(self):
            if self.bar is not None:
                self.bar.close()

    hyper = {k: v for k, v in cfg.items() if k not in ("n_timesteps", "policy", "env_wrapper")}
    every = max(steps // evaluations, 1)
    with _quiet_eval_warnings():
        evaluator = _evaluation_callback(algo, make_env(algo, env_id, **env_kwargs), every,
                                         validation_episodes, out)
        model = cls(cfg["policy"], env, seed=seed, verbose=0, device="cpu", **hyper)
        start = time.perf_counter()
        model.learn(total_timesteps=steps, callback=CallbackList([Curve(), evaluator]))
        wall = time.perf_counter() - start
    model_path = out / "model.zip"
    (out / "best_model.zip").replace(model_path)
    (out / "evaluations.npz").unlink(missing_ok=True)      # its content is evaluations.csv
    evals = [{"timesteps": int(t), "mean_return": round(float(np.mean(r)), 4),
              "std_return": round(float(np.std(r)), 4),
              "mean_length": round(float(np.mean(n)), 3)}
             for t, r, n in zip(evaluator.evaluations_timesteps, evaluator.evaluations_results,
                                evaluator.evaluations_length, strict=True)]
    # The env's info["is_success"] on each validation episode's last step (SB3 logs it).
    successes = evaluator.evaluations_successes
    if len(successes) != len(evals):
        raise RuntimeError(f"{len(successes)} success records for {len(evals)} evaluations")
    for e, s in zip(evals, successes, strict=True):
        e["success_rate"] = round(float(np.mean(s)), 4)
    best = max(evals, key=lambda e: e["mean_return"])       # the first of equals, as SB3
    write_csv(out / "learning_curve.csv", curve, ["timesteps", "reward", "touches"])
    write_csv(out / "evaluations.csv", evals, ["timesteps", "mean_return", "std_return",
                                               "mean_length", "success_rate"])
    files = [str(model_path), str(out / "learning_curve.csv"), str(out / "evaluations.csv")]
    import sb3_contrib
    import stable_baselines3
    record = {"algo": algo, "env": env_id, "steps": int(steps),
              "trained_timesteps": int(model.num_timesteps), "seed": int(seed),
              "env_kwargs": env_kwargs, "policy": cfg["policy"], "hyperparameters": hyper,
              "env_wrapper": cfg.get("env_wrapper"),
              "config": f"baselines/zoo/{Path(_zoo_file(algo)).name}",
              "env_revision": ENV_REVISION,
              "touch_cost": TOUCH_COST, "episodes": len(curve), "wall_s": round(wall, 1),
              "steps_per_s": round(steps / wall, 1),
              "validation": {"seed": VALIDATION_SEED, "episodes": int(validation_episodes),
                             "every": every, "best_timesteps": best["timesteps"],
                             "best_mean_return": best["mean_return"],
                             "best_success_rate": best["success_rate"],
                             "final_mean_return": evals[-1]["mean_return"]},
              "versions": {"stable_baselines3": stable_baselines3.__version__,
                           "sb3_contrib": sb3_contrib.__version__,
                           "torch": torch.__version__, "nbt_envs": nbt_envs.__version__},
              "plateau": _try_plateau(curve, seed)}
    with open(out / "training.json", "w") as f:
        json.dump(record, f, indent=2)
    files.append(str(out / "training.json"))
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        if curve:
            t = np.array([c["timesteps"] for c in curve])
            fig, ax = plt.subplots(1, 2, figsize=(9, 3.2))
            for a, key, label in zip(ax, ("reward", "touches"),
                                     ("episode return [bits]", "touches per episode"),
                                     strict=True):
                v = np.array([c[key] for c in curve], dtype=float)
                a.plot(t, v, ".", alpha=0.25, color="0.6", label="training episode")
                a.plot(*moving_mean(t, v, 20), "-", color="C0", label="moving mean (20)")
                a.set_xlabel("training steps")
                a.set_ylabel(label)
            et = [e["timesteps"] for e in evals]
            ax[0].plot(et, [e["mean_return"] for e in evals], "s--", color="C1",
                       label=f"validation mean ({validation_episodes} episodes)")
            ax[0].axvline(best["timesteps"], color="C1", ls=":", label="kept checkpoint")
            ax[1].plot(et, [e["mean_length"] for e in evals], "s--", color="C1")
            ax[0].legend(fontsize=7)
            fig.suptitle(f"{algo} on {env_id}, seed {seed}")
            fig.tight_layout()
            save_figure(fig, out / "learning_curve.png")
            plt.close(fig)
            files.append(str(out / "learning_curve.png"))
    except ImportError:
        pass
    return {"files": files, "curve": curve, "record": record}


def _zoo_file(algo: str) -> Path:
    from baselines.zoo import config_path
    return config_path(algo)


class _quiet_eval_warnings:
    # EvalCallback warns when the train and eval envs' wrappers differ by type; they are
    # built by the same function here.
    def __enter__(self):
        import warnings
        self._ctx = warnings.catch_warnings()
        self._ctx.__enter__()
        warnings.filterwarnings("ignore", message=".*Training and eval env are not of the same")

    def __exit__(self, *exc):
        return self._ctx.__exit__(*exc)


def _train_files(algo: str, env_id: str, steps: int, seed: int, env_kwargs: dict) -> tuple:
    # A Ray task: train into a temporary folder on whichever node runs it, and send the
    # files back (the nodes need not share a file system).
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        res = train(algo, env_id, steps, seed, tmp, progress=False, **env_kwargs)
        files = {Path(f).name: Path(f).read_bytes() for f in res["files"]}
    return files, res["curve"], res["record"]


def train_on_ray(address: str, algo: str, env_id: str, steps: int, seed: int,
                 out: str | Path, **env_kwargs) -> dict:
    """:func:`train` as a Ray task on the cluster at ``address`` (``"local"``: a Ray on
    this machine; :func:`baselines.cluster.ray_session`); the files are written into
    ``out`` here. Seeded and on one torch thread, it trains the same policy as in-process
    (tested)."""
    from baselines.cluster import ray_session

    _algo_class(algo)                       # a clear error before any cluster starts
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    with ray_session(address, 1) as ray:
        task = ray.remote(num_cpus=1)(_train_files)
        files, curve, record = ray.get(task.remote(algo, env_id, steps, seed, env_kwargs))
    paths = []
    for name, data in files.items():
        (out / name).write_bytes(data)
        paths.append(str(out / name))
    return {"files": paths, "curve": curve, "record": record}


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
    _require()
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
        cls = _algo_class(algo, LOADABLE)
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
