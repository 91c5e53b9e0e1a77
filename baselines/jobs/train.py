"""Training the learned comparators: a thin layer over Stable-Baselines3 that keeps the
checkpoint best on held-out validation seeds (SB3's ``EvalCallback``), its hyperparameters,
wrappers and budgets from the RL Zoo files (:mod:`baselines.zoo`); the plateau rule that
says whether a curve has flattened; the same training as a Ray task.

The algorithms and the features they act on are :mod:`baselines.agents.learned`'s.
"""

from __future__ import annotations

import copy
import json
from pathlib import Path

import gymnasium as gym
import numpy as np

import nbt_envs  # registers the ids
from baselines.agents.learned import algo_class, is_continuous, require_rl
from baselines.io import moving_mean, save_figure, write_csv
from baselines.zoo import config_path
from nbt_envs.envs.task import ENV_REVISION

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
"""The fewest validation evaluations of a training run (:func:`evaluation_count`)."""
VALIDATION_EVERY = 5_000
"""The most steps between two validation evaluations by default (:func:`evaluation_count`):
a run of 200,000 steps is validated 40 times."""
PLATEAU_MIN_STEPS = 50_000
"""A run that stops once its curve is flat (:func:`train`'s ``until_flat``) trains at
least this many steps first (or its whole budget, if smaller; and DQN's and QR-DQN's
exploration schedule, :func:`~baselines.jobs.resume.first_check`), so that the rule
judges windows of at least 10,000 steps each."""


def config(algo: str, env_id: str) -> dict:
    """``algo``'s RL Zoo entry for ``env_id`` (:func:`baselines.zoo.hyperparameters`)."""
    from baselines.zoo import hyperparameters

    algo_class(algo)
    return hyperparameters(algo, task_id(env_id))


def task_id(env_id: str) -> str:
    """The registered id of a task given by id or short name."""
    from nbt_envs.envs import task
    return task.get(env_id).id


def make_env(algo: str, env_id: str, **env_kwargs) -> gym.Env:
    """The training env of ``algo``: the task, the wrappers of its hyperparameter file
    (the training reward, :class:`~nbt_envs.envs.wrappers.EntropyReward`, and the features),
    then SB3's Monitor. MaskablePPO reads the masks through the wrappers
    (``env.get_wrapper_attr("action_masks")``), as RL Zoo's env would give them. The
    continuous learners get the continuous touches (``continuous=True``), the others the
    discrete ones."""
    require_rl()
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


def _is_flat(curve, seed) -> bool:
    return (_try_plateau(curve, seed) or {}).get("flat", False)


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
          validation_episodes: int = VALIDATION_EPISODES, evaluations: int | None = None,
          until_flat: bool = True, min_steps: int = PLATEAU_MIN_STEPS,
          checkpoints: str | Path | None = None, keep_checkpoint: bool = False,
          **env_kwargs) -> dict:
    """Train ``algo`` on ``env_id`` for up to ``steps`` env steps (None: the cap of its RL
    Zoo file, ``n_timesteps``), seeded, with the file's hyperparameters and wrappers.
    ``evaluations`` times during training (None: :func:`evaluation_count`) the policy is
    evaluated (deterministic) on ``validation_episodes`` held-out episodes (seeds from
    :data:`VALIDATION_SEED`, the same ones each time), and the best checkpoint is kept.

    The budget follows the curve: with ``until_flat``, the run stops at the first
    checkpoint from ``min_steps`` (and the end of an exploration schedule,
    :func:`baselines.jobs.resume.first_check`) on where the learning curve so far is flat by
    :func:`plateau` (the record says where and why it stopped). Resumable: a checkpoint is
    written into ``checkpoints`` (default ``out``) after every validation interval
    (:mod:`baselines.jobs.resume`), a run started where one is goes on from it and trains
    the same model, and a finished run removes it (``keep_checkpoint``: leaves it to the
    caller, :func:`baselines.jobs.resume.clear`, once the run's results are safe). The
    cap is a whole number of the algorithm's loops: PPO finishes its rollout past it.

    Writes into ``out``: ``model.zip`` (the best checkpoint on validation),
    ``evaluations.csv`` (per evaluation: steps, mean and std of the validation return,
    mean episode length, success rate by the env's ``info["is_success"]``),
    ``learning_curve.csv`` (per training episode: steps so far, reward, touches),
    ``learning_curve.png`` (with matplotlib) and ``training.json`` (the arguments,
    hyperparameters, versions, wall time, the validation record, where the budget ended and
    :func:`plateau`'s verdict on the learning curve). Returns the paths, the curve and
    the record."""
    from baselines.jobs import resume

    cls = algo_class(algo)
    env_id = task_id(env_id)
    cfg = config(algo, env_id)
    env_kwargs = env_keywords(algo, env_kwargs)
    steps = _checked_budget(int(cfg["n_timesteps"]) if steps is None else steps,
                            validation_episodes, evaluations, until_flat, min_steps)
    evaluations = evaluation_count(steps) if evaluations is None else evaluations
    import torch
    from stable_baselines3.common.callbacks import CallbackList

    # One thread: the policies are small, and training runs side by side on few cores.
    torch.set_num_threads(1)

    (out := Path(out)).mkdir(parents=True, exist_ok=True)
    checkpoints = out if checkpoints is None else Path(checkpoints)
    hyper = {k: v for k, v in cfg.items() if k not in ("n_timesteps", "policy", "env_wrapper")}
    key = {"algo": algo, "env": env_id, "steps": int(steps), "seed": int(seed),
           "env_kwargs": env_kwargs, "hyperparameters": hyper,
           **_rule_key(validation_episodes, evaluations, until_flat, min_steps)}
    state = resume.resume_state(checkpoints, key)
    every = max(steps // evaluations, 1)
    with _quiet_eval_warnings():
        evaluator = _evaluation_callback(algo, make_env(algo, env_id, **env_kwargs), every,
                                         validation_episodes, out)
        model, curve = _model(cls, cfg, hyper, algo, env_id, env_kwargs, seed, state,
                              evaluator, out)
        saver = resume.checkpointer(
            checkpoints, key, max(every, resume.loop_steps(model)), curve, evaluator,
            out / "best_model.zip", (lambda c: _is_flat(c, seed)) if until_flat else None,
            resume.first_check(model, min_steps, steps),
            *((None, 0.0) if state is None else (state["timesteps"], state["wall_s"])))
        model.learn(total_timesteps=steps - model.num_timesteps,
                    reset_num_timesteps=state is None, callback=CallbackList(
                        [_curve_callback(curve, algo, steps, progress, model.num_timesteps),
                         evaluator, saver]))
        wall = saver.seconds()
    stop = _stop(saver, curve, until_flat, min_steps, state)
    res = _finish(out, curve, evaluator, {
        **key, "trained_timesteps": int(model.num_timesteps), "policy": cfg["policy"],
        "env_wrapper": cfg.get("env_wrapper"),
        "config": f"baselines/zoo/{Path(config_path(algo)).name}", "touch_cost": TOUCH_COST,
        "episodes": len(curve), "wall_s": round(wall, 1),
        "steps_per_s": round((model.num_timesteps) / wall, 1), "budget": stop,
        "validation": {"seed": VALIDATION_SEED, "episodes": int(validation_episodes),
                       "every": every}}, seed, validation_episodes)
    if not keep_checkpoint:
        resume.clear(checkpoints)
    return res


def _rule_key(validation_episodes, evaluations, until_flat, min_steps) -> dict:
    """The run's description beyond the algorithm, task and seed (its checkpoint's key)."""
    return {"validation_episodes": int(validation_episodes), "evaluations": int(evaluations),
            "until_flat": bool(until_flat),
            "min_steps": int(min_steps) if until_flat else None,
            "env_revision": ENV_REVISION, "versions": _versions()}


def _stop(saver, curve: list, until_flat, min_steps, state) -> dict:
    """The record's ``budget``: the rule, where and why the run stopped, where it resumed,
    and from where the rule could stop it (``first_check``). A run stopped on a flat curve
    also trained the step that stopped it; its curve is cut back to the one judged."""
    if (stopped := saver.stopped) is not None:
        curve[:] = [c for c in curve if c["timesteps"] <= stopped]
    return {"rule": "flat" if until_flat else "cap", "stopped_at": stopped,
            "reason": "cap" if stopped is None else "flat", "min_steps": int(min_steps),
            "first_check": saver.first_check if until_flat else None,
            "resumed_from": None if state is None else state["timesteps"]}


def evaluation_count(steps: int) -> int:
    """How many validation evaluations a run of ``steps`` gets by default: at least
    :data:`EVALUATIONS`, and at most :data:`VALIDATION_EVERY` steps apart."""
    return min(steps, max(EVALUATIONS, -(-steps // VALIDATION_EVERY)))


def _model(cls, cfg, hyper, algo, env_id, env_kwargs, seed, state, evaluator, out):
    """The algorithm and the learning curve: fresh, or as the checkpoint ``state`` left
    them (with the validation record, the best checkpoint's file and the random states)."""
    from baselines.jobs import resume

    if state is None:
        env = make_env(algo, env_id, **env_kwargs)
        env.reset(seed=seed)
        env.action_space.seed(seed)
        # A copy: the algorithms fill in their own policy keywords (QR-DQN its optimizer's),
        # and the record keeps the file's.
        return cls(cfg["policy"], env, seed=seed, verbose=0, device="cpu",
                   **copy.deepcopy(hyper)), []
    resume.restore_evaluator(evaluator, state)
    if state["best"] is not None:
        (out / "best_model.zip").write_bytes(state["best"])
    resume.set_random_states(state["random"])
    return state["model"], state["curve"]


def _finish(out: Path, curve, evaluator, record: dict, seed, validation_episodes) -> dict:
    """The run's files from its curve and validation record; the paths, curve and record."""
    model_path = out / "model.zip"
    (out / "best_model.zip").replace(model_path)
    (out / "evaluations.npz").unlink(missing_ok=True)      # its content is evaluations.csv
    evals = _evaluations(evaluator)
    best = max(evals, key=lambda e: e["mean_return"])       # the first of equals, as SB3
    write_csv(out / "learning_curve.csv", curve, ["timesteps", "reward", "touches"])
    write_csv(out / "evaluations.csv", evals, ["timesteps", "mean_return", "std_return",
                                               "mean_length", "success_rate"])
    files = [str(model_path), str(out / "learning_curve.csv"), str(out / "evaluations.csv")]
    record["validation"].update({"best_timesteps": best["timesteps"],
                                 "best_mean_return": best["mean_return"],
                                 "best_success_rate": best["success_rate"],
                                 "final_mean_return": evals[-1]["mean_return"]})
    record["plateau"] = _try_plateau(curve, seed)
    with open(out / "training.json", "w") as f:
        json.dump(record, f, indent=2)
    files.append(str(out / "training.json"))
    files.extend(_curve_plot(out, curve, evals, best, validation_episodes,
                             f"{record['algo']} on {record['env']}, seed {seed}"))
    return {"files": files, "curve": curve, "record": record}


def check_stop(until_flat, min_steps) -> None:
    """A ``ValueError`` where the budget rule's arguments are not a bool and a count."""
    if not isinstance(until_flat, bool):
        raise ValueError(f"until_flat must be True or False, got {until_flat!r}")
    if isinstance(min_steps, bool) or not isinstance(min_steps, (int, np.integer)) \
            or min_steps < 0:
        raise ValueError(f"min_steps must be an integer >= 0, got {min_steps!r}")


def _checked_budget(steps, validation_episodes, evaluations, until_flat, min_steps) -> int:
    """``steps``, or a ``ValueError`` where it, ``validation_episodes`` or ``evaluations``
    is not an integer >= 1 (``evaluations`` may be None), there are more evaluations
    than steps, or the budget rule's arguments are bad (:func:`check_stop`)."""
    check_stop(until_flat, min_steps)
    if isinstance(steps, bool) or not isinstance(steps, (int, np.integer)) or steps < 1:
        raise ValueError(f"steps must be an integer >= 1, got {steps!r}")
    for name, v in (("validation_episodes", validation_episodes),
                    ("evaluations", 1 if evaluations is None else evaluations)):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
            raise ValueError(f"{name} must be an integer >= 1, got {v!r}")
    if evaluations is not None and evaluations > steps:
        raise ValueError(f"evaluations must be <= steps ({steps}), got {evaluations}")
    return steps


def _curve_callback(curve: list[dict], algo: str, steps: int, progress: bool,
                    initial: int = 0):
    """An SB3 callback appending each finished training episode to ``curve`` (steps so
    far, reward, touches), with a progress bar over the ``steps`` (from ``initial``, a
    resumed run's) if ``progress``."""
    from stable_baselines3.common.callbacks import BaseCallback

    class Curve(BaseCallback):
        def __init__(self):
            super().__init__()
            self.bar = None

        def _on_training_start(self):
            if progress:
                from tqdm import tqdm
                self.bar = tqdm(total=steps, initial=initial, desc=f"train {algo}",
                                unit="step", leave=False)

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

    return Curve()


def _evaluations(evaluator) -> list[dict]:
    """The rows of ``evaluations.csv`` from the evaluation callback: per validation
    evaluation, its steps, the mean and std of the return, the mean episode length and the
    success rate."""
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
    return evals


def _versions() -> dict:
    """The versions of the libraries a training run depends on (its record's)."""
    import sb3_contrib
    import stable_baselines3
    import torch
    return {"stable_baselines3": stable_baselines3.__version__,
            "sb3_contrib": sb3_contrib.__version__,
            "torch": torch.__version__, "nbt_envs": nbt_envs.__version__}


def _curve_plot(out: Path, curve: list[dict], evals: list[dict], best: dict,
                validation_episodes: int, title: str) -> list[str]:
    """``learning_curve.png`` into ``out``: the training episodes' return and touches with
    their moving mean, the validation evaluations and the kept checkpoint (none without
    matplotlib or episodes); the file's path."""
    files = []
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
            fig.suptitle(title)
            fig.tight_layout()
            save_figure(fig, out / "learning_curve.png")
            plt.close(fig)
            files.append(str(out / "learning_curve.png"))
    except ImportError:
        pass
    return files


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


def _train_files(algo: str, env_id: str, steps: int, seed: int, env_kwargs: dict,
                 rule: dict) -> tuple:
    # A Ray task: train into a temporary folder on whichever node runs it, and send the
    # files back (the nodes need not share a file system, so nor do the checkpoints).
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        res = train(algo, env_id, steps, seed, tmp, progress=False, **rule, **env_kwargs)
        files = {Path(f).name: Path(f).read_bytes() for f in res["files"]}
    return files, res["curve"], res["record"]


def train_on_ray(address: str, algo: str, env_id: str, steps: int, seed: int,
                 out: str | Path, until_flat: bool = True, min_steps: int = PLATEAU_MIN_STEPS,
                 **env_kwargs) -> dict:
    """:func:`train` as a Ray task on the cluster at ``address`` (``"local"``: a Ray on
    this machine; :func:`baselines.jobs.cluster.ray_session`); the files are written into
    ``out`` here. Seeded and on one torch thread, it trains the same policy as in-process
    (tested)."""
    from baselines.jobs.cluster import ray_session

    algo_class(algo)                       # clear errors before any cluster starts
    check_stop(until_flat, min_steps)
    rule = {"until_flat": until_flat, "min_steps": min_steps}
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    with ray_session(address, 1) as ray:
        task = ray.remote(num_cpus=1)(_train_files)
        files, curve, record = ray.get(task.remote(algo, env_id, steps, seed, env_kwargs,
                                                    rule))
    paths = []
    for name, data in files.items():
        (out / name).write_bytes(data)
        paths.append(str(out / name))
    return {"files": paths, "curve": curve, "record": record}
