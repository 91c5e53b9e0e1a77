"""``nbt-bench sweep``: learned comparators over seeds x algorithms x tasks, each trained
and then evaluated on held-out seeds, in this process, on local processes, or as Ray tasks
on a cluster (:mod:`baselines.cluster`).

Every (algorithm, task, seed) is one job: train (:func:`baselines.rl.train`, seeded, one
torch thread) into a temporary folder on whichever machine runs it, evaluate the final
model on ``episodes`` seeds from :data:`EVAL_SEED` (never a training seed), and send back
the files and the episodes. The results do not depend on where a job ran (tested: a
local Ray against this process), the wall-clock columns aside.
"""

from __future__ import annotations

import json
import tempfile
from pathlib import Path

import numpy as np

from baselines.cluster import map_jobs
from baselines.io import write_csv

EVAL_SEED = 10_000
"""The first evaluation seed: episodes ``EVAL_SEED, EVAL_SEED + 1, ...`` (held out)."""
COLUMNS = ("algo", "task", "seed", "steps", "episodes", "success", "touches", "error_mm",
           "model_correct", "curve", "steps_per_s", "wall_s")
"""The columns of ``sweep.csv`` (one row per job; success .. model_correct are means over
the evaluation episodes; curve: the learning curve's plateau verdict)."""


def _job(algo: str, env_id: str, seed: int, steps: int, episodes: int) -> tuple:
    from baselines.compare import run_job
    from baselines.rl import train, verdict

    with tempfile.TemporaryDirectory() as tmp:
        res = train(algo, env_id, steps, seed, tmp, progress=False)
        eps = run_job(env_id, algo, str(Path(tmp) / "model.zip"), episodes, EVAL_SEED, None)
        files = {Path(f).name: Path(f).read_bytes() for f in res["files"]}
    rec = res["record"]
    row = {"algo": algo, "task": env_id.split("/")[1], "seed": seed, "steps": steps,
           "episodes": episodes,
           "success": float(np.mean([e.success for e in eps])),
           "touches": float(np.mean([e.touches for e in eps])),
           "error_mm": float(np.mean([e.error_mm for e in eps])),
           "model_correct": float(np.mean([e.model_correct for e in eps])),
           "curve": "" if rec["plateau"] is None else verdict(rec["plateau"]),
           "steps_per_s": rec["steps_per_s"], "wall_s": rec["wall_s"]}
    return files, row, [e.row() for e in eps]


def _check(name: str, values, allowed=None) -> list:
    values = list(values)
    if not values:
        raise ValueError(f"{name} must not be empty")
    if allowed is not None:
        bad = [v for v in values if v not in allowed]
        if bad:
            raise ValueError(f"{name}: {bad[0]!r} is not one of {', '.join(allowed)}")
    if len(set(values)) != len(values):
        raise ValueError(f"{name} must not repeat a value, got {values}")
    return values


def sweep(algos, env_ids, seeds, steps: int, episodes: int, out: str | Path,
          workers: int = 1, ray: str | None = None, progress=None) -> list[dict]:
    """Train and evaluate every (algo, task, seed); write ``out/<algo>-<task>-seed<k>/``
    (the training's files and ``episodes.csv``), ``out/sweep.csv`` and ``sweep.json``.
    ``workers`` local processes side by side (spawned), or Ray tasks (``ray``: a cluster's
    address, or ``"local"`` for a Ray of ``workers`` CPUs). Returns the rows."""
    from baselines.rl import ALGOS
    from nbt_envs import task

    algos = _check("algos", algos, ALGOS)
    env_ids = [task.get(e).id for e in _check("envs", env_ids)]
    seeds = _check("seeds", seeds)
    for s in seeds:
        if isinstance(s, bool) or not isinstance(s, (int, np.integer)) or s < 0:
            raise ValueError(f"seeds must be integers >= 0, got {s!r}")
    jobs = [(a, e, int(s), int(steps), int(episodes)) for e in env_ids for a in algos
            for s in seeds]
    results = map_jobs(_job, jobs, workers, ray, progress)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    for (algo, env_id, seed, *_), (files, row, eps) in zip(jobs, results, strict=True):
        folder = out / f"{algo}-{env_id.split('/')[1]}-seed{seed}"
        folder.mkdir(parents=True, exist_ok=True)
        for name, data in files.items():
            (folder / name).write_bytes(data)
        write_csv(folder / "episodes.csv", eps, list(eps[0]) if eps else [])
        rows.append(row)
    write_csv(out / "sweep.csv", rows, COLUMNS)
    (out / "sweep.json").write_text(json.dumps({"rows": rows, "eval_seed": EVAL_SEED},
                                               indent=1))
    return rows
