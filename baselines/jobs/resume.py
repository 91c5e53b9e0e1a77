"""Checkpoints of a training run, so that a run killed part-way goes on where it stopped
and ends exactly where it would have ended uninterrupted; and the budget set by the curve
(a run stops once its learning curve is flat by :func:`baselines.jobs.train.plateau`).

A checkpoint is taken at the top of the algorithm's training loop (SB3's
``on_rollout_start``: the previous rollout and its gradient steps done, the next rollout
not begun), the only place where a fresh ``learn(remaining, reset_num_timesteps=False)``
carries on as the loop would have. It holds the whole algorithm (its policy, optimiser,
replay or rollout buffer, the training env mid-episode, its counters and schedules), the
global random states torch, numpy and Python draw from, the validation callback's record,
the learning curve so far and the best checkpoint's file. :func:`resume_state` reads it
back only for the same run (the same arguments, versions and env revision), and the test
suite checks that a run killed after a checkpoint and resumed trains the very model an
uninterrupted run trains.

The checkpoints fall on the first loop boundary at or after every ``every`` steps (the
validation interval): every rollout of the on-policy learners (``n_steps`` x envs), every
``train_freq`` steps of the off-policy ones. Exploration noise that is redrawn or reset at
those boundaries (gSDE, an action-noise process) is refused, since a resumed run would
draw it again.

A checkpoint is a pickle: resume only your own. Its run's description is written beside
it as JSON (:data:`KEY`) and compared before the pickle is read, so a checkpoint of other
arguments or other library versions is refused by name without being loaded.
"""

from __future__ import annotations

import json
import math
import os
import pickle
import random
from pathlib import Path

import numpy as np

CHECKPOINT = "checkpoint.pkl"
"""The file a run's checkpoint is written to, in its checkpoint folder."""
KEY = "checkpoint.json"
"""The description of the run a checkpoint belongs to, beside it."""
EVALUATOR_FIELDS = ("n_calls", "num_timesteps", "best_mean_reward", "last_mean_reward",
                    "evaluations_results", "evaluations_timesteps", "evaluations_length",
                    "evaluations_successes", "_is_success_buffer")
"""What a checkpoint keeps of SB3's ``EvalCallback`` (the rest is rebuilt)."""


def loop_steps(model) -> int:
    """The env steps of one pass of ``model``'s training loop: a rollout (``n_steps`` x
    envs) for the on-policy algorithms, ``train_freq`` steps (x envs) for the off-policy
    ones; a ``ValueError`` for a ``train_freq`` counted in episodes, whose loop has no
    fixed length, and for exploration noise a resumed run would draw again."""
    from stable_baselines3.common.on_policy_algorithm import OnPolicyAlgorithm

    if getattr(model, "use_sde", False) or getattr(model, "action_noise", None) is not None:
        raise ValueError("a run with gSDE or action noise cannot be checkpointed: its noise "
                         "is redrawn when a run resumes")
    if model.n_envs != 1:
        raise ValueError(f"checkpoints count steps of one env, got n_envs={model.n_envs}")
    if isinstance(model, OnPolicyAlgorithm):
        return int(model.n_steps)
    freq = model.train_freq
    if getattr(freq.unit, "value", freq.unit) != "step":
        raise ValueError(f"train_freq must count steps to checkpoint a run, got {freq!r}")
    return int(freq.frequency)


def _plain(key: dict) -> dict:
    return json.loads(json.dumps(key, sort_keys=True))


def random_states() -> dict:
    """The global random states the algorithms draw from (torch's, numpy's, Python's)."""
    import torch
    return {"torch": torch.get_rng_state(), "numpy": np.random.get_state(),
            "python": random.getstate()}


def set_random_states(states: dict) -> None:
    import torch
    torch.set_rng_state(states["torch"])
    np.random.set_state(states["numpy"])
    random.setstate(states["python"])


def resume_state(folder: Path, key: dict):
    """The checkpoint in ``folder`` of the run ``key`` describes, or None where there is
    none; a ``ValueError`` naming the differing entries where it is another run's."""
    path = Path(folder) / CHECKPOINT
    if not path.is_file():
        return None
    try:
        theirs = json.loads((Path(folder) / KEY).read_text())
    except (OSError, ValueError):
        theirs = {}
    mine = _plain(key)
    differ = sorted(k for k in {*theirs, *mine} if theirs.get(k) != mine.get(k))
    if differ:
        raise ValueError(f"{path} is the checkpoint of another run (it differs in "
                         f"{', '.join(differ)}): delete it, or train into another folder")
    with open(path, "rb") as f:
        return pickle.load(f)


def restore_evaluator(evaluator, state: dict) -> None:
    for name, value in state["evaluator"].items():
        setattr(evaluator, name, value)


def clear(folder: Path) -> None:
    """Remove a finished run's checkpoint (and its folder, when that is then empty)."""
    folder = Path(folder)
    for path in [folder / CHECKPOINT, folder / KEY, *folder.glob(f"{CHECKPOINT}.*.tmp"),
                 *folder.glob(f"{KEY}.*.tmp")]:
        path.unlink(missing_ok=True)
    try:
        folder.rmdir()
    except OSError:
        pass                        # not empty: the run's own output folder


def first_check(model, min_steps: int, steps: int) -> int:
    """The first step from which the budget rule may stop a run: ``min_steps``, or, for an
    algorithm with an exploration schedule (DQN's and QR-DQN's epsilon, which decays over
    ``exploration_fraction`` of the cap ``steps``), the schedule's end if later: a run
    still exploring by schedule has not finished learning, however flat its curve."""
    fraction = getattr(model, "exploration_fraction", None)
    if fraction is None:
        return int(min_steps)
    return max(int(min_steps), math.ceil(float(fraction) * int(steps)))


def checkpointer(folder: Path, key: dict, every: int, curve: list, evaluator, best: Path,
                 flat=None, min_steps: int = 0, start: int | None = None, wall: float = 0.0):
    """The SB3 callback that writes a checkpoint into ``folder`` at the first loop boundary
    at or after each multiple of ``every`` steps. With ``flat`` (a function of the curve
    so far), at each boundary from ``min_steps`` on it first asks whether the curve is flat,
    and if so stops the run at the next step instead (``stopped`` is then the boundary).
    ``best``: the validation callback's best-model file, kept in the checkpoint.
    ``start``: the steps of the checkpoint resumed from (None: a fresh run); ``wall``: the
    seconds trained before this process (summed on)."""
    import time

    import cloudpickle
    from stable_baselines3.common.callbacks import BaseCallback

    folder = Path(folder)

    class Checkpointer(BaseCallback):
        def __init__(self):
            super().__init__()
            self.stopped = None
            self.first_check = int(min_steps)
            self.saved_at = start
            self.started = time.perf_counter()

        def _on_rollout_start(self) -> None:
            n = self.model.num_timesteps
            if n // every == (self.saved_at or 0) // every:
                return                        # no multiple of every passed since the last
            if flat is not None and n >= min_steps and flat(curve):
                self.stopped = n
                return
            self.save(n)

        def save(self, n: int) -> None:
            state = {"model": self.model, "random": random_states(),
                     "evaluator": {f: getattr(evaluator, f) for f in EVALUATOR_FIELDS},
                     "curve": curve, "best": best.read_bytes() if best.is_file() else None,
                     "wall_s": self.seconds(), "timesteps": n}
            folder.mkdir(parents=True, exist_ok=True)
            with open(folder / f"{KEY}.{os.getpid()}.tmp", "w") as f:
                json.dump(_plain(key), f, sort_keys=True, indent=1)
            (folder / f"{KEY}.{os.getpid()}.tmp").replace(folder / KEY)
            tmp = folder / f"{CHECKPOINT}.{os.getpid()}.tmp"
            with open(tmp, "wb") as f:               # whole, or the previous one
                cloudpickle.dump(state, f)
            tmp.replace(folder / CHECKPOINT)
            self.saved_at = n

        def seconds(self) -> float:
            return wall + time.perf_counter() - self.started

        def _on_step(self) -> bool:
            return self.stopped is None

    return Checkpointer()
