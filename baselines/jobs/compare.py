"""``nbt-bench compare``: every agent on every task, the benchmark's main job.

Agents: NBT, the planner, random, scripted, and the learned comparators from the models
shipped in ``baselines/models/<algo>-<task>/model.zip`` (the median of three training
seeds by validation return; ``--train`` retrains them first). Writes ``summary.csv``,
``summary.json``, ``episodes.csv`` and three plots into the output folder, and prints the
table with 95% bootstrap intervals of the mean; then, for the learned comparators,
``training.csv`` and ``learning_curves.png`` (their budgets and whether their learning
curves had flattened) and ``seeds.csv`` (every training seed's evaluation, from the
records shipped beside the models); and ``aggregate.csv`` with its plots, rliable's
aggregates across tasks (:mod:`baselines.jobs.aggregate`).
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import gymnasium as gym
import numpy as np

from baselines.agents import LEARNED, run_job
from baselines.io import moving_mean, save_figure, write_csv
from nbt_envs.envs import task
from nbt_envs.envs.metrics import summarize

MODELS = Path(__file__).resolve().parents[1] / "models"


def task_ids() -> tuple[str, ...]:
    """The ids of the tasks ``compare`` runs (the registry's benchmark tasks)."""
    return tuple(t.id for t in task.benchmark_tasks())


def shipped_steps(algo: str, env_id: str) -> int:
    """The training steps of the shipped ``algo`` model on ``env_id``: ``n_timesteps`` of
    its RL Zoo file (``baselines/zoo/<algo>.yml``), trained by ``nbt-bench sweep --seeds
    0 1 2 --ship baselines/models`` (``nbt-bench train --algo A --env E --seed K`` trains
    one seed of it)."""
    from baselines.jobs.train import config
    return int(config(algo, env_id)["n_timesteps"])


TRAINING_SEEDS = (0, 1, 2)
"""The training seeds of every shipped comparator (and of ``compare --train``)."""


SUMMARY_COLUMNS = ("task", "agent", "metric", "mean", "median", "ci95_low", "ci95_high", "n",
                   "stale")


def trained_revision(model: Path) -> int:
    """The env revision a model was trained on (its ``training.json``; 1 if it has none)."""
    record = model.parent / "training.json"
    if record.is_file():
        return int(json.loads(record.read_text()).get("env_revision", 1))
    return 1


def model_path(algo: str, env_id: str, root: Path = MODELS) -> Path:
    """Where the shipped model of ``algo`` on ``env_id`` lives."""
    return root / f"{algo}-{env_id.split('/')[1]}" / "model.zip"


def run_jobs(jobs, episodes: int, seed: int, max_touches, workers: int = 1,
             progress=None, ray: str | None = None, env_kwargs: dict | None = None,
             reading: str = "task") -> list:
    """The episodes of each ``(env_id, agent, model)`` job, in the jobs' order: in this
    process, over ``workers`` spawned processes, or as Ray tasks (``ray``: a cluster's
    address, or ``"local"``), :func:`baselines.jobs.cluster.map_jobs`; the same results, a job
    depending on its seeds only. ``progress(1)`` after each episode (``progress(episodes)``
    per job on Ray)."""
    from baselines.jobs.cluster import map_jobs

    if ray is not None or (workers > 1 and len(jobs) > 1):
        # Warm this machine's disk cache first, so the workers read the tables instead of
        # each computing them (a no-op when they are cached or the cache is off).
        for env_id in dict.fromkeys(job[0] for job in jobs):
            gym.make(env_id).close()
    return map_jobs(run_job, [(*job, episodes, seed, max_touches, env_kwargs, reading)
                              for job in jobs], workers, ray, progress, step=episodes,
                    ticks=True)


def compare(episodes: int, seed: int, out: str | Path, train: bool = False,
            train_steps: int | None = None, max_touches: int | None = None,
            models: Path = MODELS, progress=None, log=print, workers: int = 1,
            ray: str | None = None, agents=None, tasks=None, action_set: str = "generated",
            reading: str = "task", reaim: bool = True, continuous: bool = False,
            path_share: float | None = None) -> dict:
    """Run every agent on every task for ``episodes`` seeds (seed, seed + 1, ...), one
    (task, agent) job at a time on each of ``workers`` processes (the results do not
    depend on it, the decision times aside), or as Ray tasks (``ray``: a cluster's address,
    or ``"local"`` for a Ray of ``workers`` CPUs on this machine; the same results).

    ``train``: first retrain the learned comparators into ``out/models`` (never into the
    package) as they were shipped: :data:`TRAINING_SEEDS` each, evaluated on this
    comparison's episodes, the median seed by validation kept (:func:`baselines.jobs.sweep.ship`),
    for ``train_steps`` steps each (default: :func:`shipped_steps`, the shipped budgets:
    hours of CPU), and compare those.

    ``agents`` / ``tasks``: a subset of :data:`baselines.agents.COMPARED` / of the benchmark's
    tasks (default all); ``action_set``: the candidates (the learned comparators exist for
    the generated ones only); ``reading``: what NBT scores
    (:data:`baselines.agents.READINGS`); ``reaim=False``: the candidates stay aimed at the
    prior's mean (the env's ``reaim``; the learned comparators are trained with
    re-aiming). ``continuous=True``: the agents of the continuous touches instead
    (:data:`baselines.agents.CONTINUOUS`; the envs made with ``continuous=True``, the
    learners' models from ``models`` where there is one). ``path_share``: also mask a
    candidate whose path meets something it does not aim at for more than this share of
    the belief (the env's ``path_share``, :mod:`nbt_envs.model.paths`; not for the learned
    comparators, trained without it)."""
    from baselines.agents import COMPARED, CONTINUOUS, CONTINUOUS_LEARNED
    if not isinstance(continuous, bool):
        raise TypeError(f"continuous must be True or False, got {continuous!r}")
    allowed = CONTINUOUS if continuous else COMPARED
    agents = list(allowed) if agents is None else _subset("agents", agents, allowed)
    if continuous and (train or action_set != "generated" or not reaim):
        raise ValueError("continuous=True compares the continuous touches: no train, "
                         "action_set or reaim")
    tasks = list(task_ids()) if tasks is None else _subset(
        "tasks", [task.get(t).id for t in tasks], task_ids())
    from nbt_envs.model.tables import ACTION_SETS
    if action_set not in ACTION_SETS:
        raise ValueError(f"action_set must be one of {ACTION_SETS}, got {action_set!r}")
    from baselines.agents import READINGS
    if reading not in READINGS:
        raise ValueError(f"reading must be one of {READINGS}, got {reading!r}")
    if action_set != "generated" and any(a in LEARNED for a in agents):
        raise ValueError("the learned comparators are trained on the generated candidates: "
                         f"leave them out of agents with action_set={action_set!r}")
    if not isinstance(reaim, bool):
        raise TypeError(f"reaim must be True or False, got {reaim!r}")
    if not reaim and any(a in LEARNED for a in agents):
        raise ValueError("the learned comparators are trained with re-aimed candidates: "
                         "leave them out of agents with reaim=False")
    if path_share is not None:
        from nbt_envs._checks import check_number
        path_share = check_number("path_share", path_share, 0.0, 1.0)
        if continuous or any(a in LEARNED for a in agents):
            raise ValueError("path_share masks the discrete candidates of the agents that "
                             "read the masks as they are: leave out continuous and the "
                             "learned comparators (trained without it)")
    env_kwargs = {} if action_set == "generated" else {"action_set": action_set}
    if path_share is not None:
        env_kwargs["path_share"] = float(path_share)
    if not reaim:
        env_kwargs["reaim"] = False
    if continuous:
        env_kwargs["continuous"] = True
    learners = CONTINUOUS_LEARNED if continuous else LEARNED
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    if train:
        from baselines.jobs import sweep
        models = out / "models"
        sweep.sweep([a for a in LEARNED if a in agents], tasks, TRAINING_SEEDS, train_steps,
                    episodes, out / "sweep", workers=workers, ray=ray, eval_seed=seed)
        sweep.ship(out / "sweep", models)
    episodes_all, summary, skipped, stale_models = [], [], [], []
    jobs = []                            # (env_id, agent, model), in the table's order
    for env_id in tasks:
        for name in [a for a in allowed if a in agents]:
            model = None
            if name in learners:
                model = model_path(name, env_id, models)
                if not model.is_file():
                    skipped.append(f"{name} on {env_id}: no model at {model}")
                    if progress is not None:
                        progress(episodes)
                    continue
            jobs.append((env_id, name, None if model is None else str(model)))
    stale = {}
    for env_id, name, model in jobs:
        revision = None if model is None else trained_revision(Path(model))
        if revision is not None and revision != task.ENV_REVISION:
            stale[(env_id, name)] = "yes"
            stale_models.append(f"{name} on {env_id}: trained on env revision "
                                f"{revision}, the env is at {task.ENV_REVISION}")
    results = run_jobs(jobs, episodes, seed, max_touches, workers, progress, ray=ray,
                       env_kwargs=env_kwargs, reading=reading)
    for (env_id, name, _), eps in zip(jobs, results, strict=True):
        episodes_all.extend(eps)
        for row in summarize(eps, seed):
            summary.append({"task": env_id.split("/")[1], "agent": name, **row,
                            "stale": stale.get((env_id, name), "")})
    for s in skipped:
        log(f"skipped {s} (train it with nbt-bench train"
            f"{')' if continuous else ' or compare --train)'}")
    for s in stale_models:
        log(f"STALE: {s}; its rows are marked stale (retrain with compare --train)")
    write_csv(out / "summary.csv", summary, SUMMARY_COLUMNS)
    write_csv(out / "episodes.csv", [e.row() for e in episodes_all])
    (out / "summary.json").write_text(json.dumps({
        "episodes": episodes, "seed": seed, "max_touches": max_touches, "skipped": skipped,
        "agents": agents, "tasks": tasks, "action_set": action_set,
        "reading": reading, "reaim": reaim, "continuous": continuous,
        "path_share": path_share,
        "nbt_scores": {t: task.get(t).nbt_reading if reading == "task" else reading
                       for t in tasks},
        "stale": stale_models, "env_revision": task.ENV_REVISION,
        "summary": summary, "entropy_bits": [
            {"task": e.env, "agent": e.agent, "seed": e.seed, "entropy_bits": e.entropy_bits}
            for e in episodes_all]}, indent=1))
    files = ["summary.csv", "summary.json", "episodes.csv",
             *episode_plots(episodes_all, summary, out)]
    learned = [a for a in learners if a in agents]
    training = [r for r in training_summary(models, learners)
                if r["agent"] in learned and f"nbt_envs/{r['task']}" in tasks]
    if training:
        write_csv(out / "training.csv", training, TRAINING_COLUMNS)
        files.append("training.csv")
        files.extend(_curves_plot(models, out, learners))
    seeds, seed_episodes = seed_records(models, seed, episodes, max_touches, learned, tasks)
    if seeds:
        write_csv(out / "seeds.csv", seeds, SEED_COLUMNS)
        files.append("seeds.csv")
    rows = [e.row() for e in episodes_all] + seed_episodes
    aggregate = []
    try:
        from baselines.jobs import aggregate as agg
        matrices = agg.score_matrices(rows, tasks)
        if matrices:
            files.extend(agg.write(matrices, max(int(e["touches"]) for e in rows), out))
            aggregate = agg.aggregates(matrices)
    except ValueError as err:        # rliable missing: the rest stands
        log(f"no aggregates: {err}")
    return {"summary": summary, "files": files, "skipped": skipped, "training": training,
            "stale": stale_models, "seeds": seeds, "aggregate": aggregate,
            "episodes": episodes_all}


def _subset(name: str, values, allowed) -> list:
    values = list(values)
    bad = [v for v in values if v not in allowed]
    if not values or bad:
        raise ValueError(f"{name} must be a non-empty subset of {', '.join(allowed)}, got "
                         f"{values!r}")
    return [v for v in allowed if v in values]          # in the table's order


SEED_COLUMNS = ("task", "agent", "seed", "shipped", "steps", "validation_return",
                "best_timesteps", "curve", "episodes", "success", "touches", "error_mm",
                "model_correct")
"""The columns of ``seeds.csv``: one row per learned comparator, task and training seed."""


def seed_records(models: Path, seed: int, episodes: int, max_touches, algos=LEARNED,
                 tasks=None) -> tuple[list, list]:
    """Every training seed of every learned comparator in ``models``: the rows of its
    ``seeds.csv`` (validation, curve, and the evaluation on held-out episodes), and, where
    that evaluation ran on exactly this comparison's episodes (the same seeds and count,
    the task's own budget), its episodes under the agent ``<algo> (N seeds)`` for the
    aggregates."""
    rows, eps = [], []
    for env_id in task_ids() if tasks is None else tasks:
        name = env_id.split("/")[1]
        for algo in algos:
            folder = model_path(algo, env_id, models).parent
            if not (folder / "seeds.csv").is_file():
                continue
            with open(folder / "seeds.csv", newline="") as f:
                recs = list(csv.DictReader(f))
            for r in recs:
                rows.append({"task": name, "agent": algo, **{k: r[k] for k in SEED_COLUMNS
                                                               if k in r and k != "task"}})
            if max_touches is not None:
                continue
            runs = []
            for r in recs:
                path = folder / "seeds" / f"seed{r['seed']}" / "episodes.csv"
                if not path.is_file():
                    runs = []
                    break
                with open(path, newline="") as f:
                    runs.append(list(csv.DictReader(f)))
            want = list(range(seed, seed + episodes))
            if runs and all(sorted(int(e["seed"]) for e in run) == want for run in runs):
                label = f"{algo} ({len(runs)} seeds)"
                for k, run in enumerate(runs):
                    for e in run:
                        eps.append({"agent": label, "env": env_id,
                                    "seed": k * episodes + int(e["seed"]) - seed,
                                    "success": e["success"], "touches": e["touches"]})
    return rows, eps


TRAINING_COLUMNS = ("task", "agent", "steps", "episodes", "wall_s", "last_reward",
                    "difference", "ci95_low", "ci95_high", "verdict")


def _curve(path: Path) -> list[dict]:
    with open(path, newline="") as f:
        return [{"timesteps": int(r["timesteps"]), "reward": float(r["reward"]),
                 "touches": int(r["touches"])} for r in csv.DictReader(f)]


def training_summary(models: Path = MODELS, algos=LEARNED) -> list[dict]:
    """Per learned comparator (of ``algos``) in ``models``: its training budget and whether
    its learning curve had flattened (:func:`baselines.agents.learned.plateau` on
    ``learning_curve.csv``)."""
    from baselines.jobs.train import plateau, verdict

    rows = []
    for env_id in task_ids():
        for algo in algos:
            folder = model_path(algo, env_id, models).parent
            if not (folder / "learning_curve.csv").is_file():
                continue
            curve = _curve(folder / "learning_curve.csv")
            rec = {}
            if (folder / "training.json").is_file():
                rec = json.loads((folder / "training.json").read_text())
            try:
                p = plateau(curve)
            except ValueError:
                continue
            rows.append({"task": env_id.split("/")[1], "agent": algo,
                         "steps": rec.get("steps", max(c["timesteps"] for c in curve)),
                         "episodes": len(curve), "wall_s": rec.get("wall_s", ""),
                         "last_reward": round(p["last_mean"], 3),
                         "difference": round(p["difference"], 3),
                         "ci95_low": round(p["ci95_low"], 3),
                         "ci95_high": round(p["ci95_high"], 3), "verdict": verdict(p)})
    return rows


def training_table(rows: list[dict]) -> str:
    """The terminal table of :func:`training_summary`."""
    lines = ["| task | agent | steps | episodes | reward, last 20% of steps | change from the "
             "20% before [95% CI] | curve |", "|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['task']} | {r['agent']} | {r['steps']:,} | {r['episodes']:,} | "
                     f"{r['last_reward']:.2f} | {r['difference']:+.2f} [{r['ci95_low']:+.2f}, "
                     f"{r['ci95_high']:+.2f}] | {r['verdict']} |")
    return "\n".join(lines)


def seeds_table(rows: list[dict]) -> str:
    """The terminal table of :func:`seed_records`: per learned comparator and task, every
    training seed's success and mean touches on its evaluation episodes (* the shipped
    seed), their mean across seeds, and the curves' verdicts."""
    groups: dict = {}
    for r in rows:
        groups.setdefault((r["task"], r["agent"]), []).append(r)
    lines = ["| task | agent | success per seed | mean success | touches per seed | "
             "mean touches | curves |", "|---|---|---|---|---|---|---|"]
    for (name, agent), rs in groups.items():
        rs = sorted(rs, key=lambda r: int(r["seed"]))
        mark = ["*" if str(r.get("shipped")) == "1" else "" for r in rs]
        succ = [100 * float(r["success"]) for r in rs]
        touch = [float(r["touches"]) for r in rs]
        lines.append(
            f"| {name} | {agent} | "
            + " / ".join(f"{v:.0f}%{m}" for v, m in zip(succ, mark, strict=True))
            + f" | {np.mean(succ):.0f}% | "
            + " / ".join(f"{v:.2f}{m}" for v, m in zip(touch, mark, strict=True))
            + f" | {np.mean(touch):.2f} | " + ", ".join(r["curve"] or "-" for r in rs) + " |")
    return "\n".join(lines)


def aggregate_table(rows: list[dict]) -> str:
    """The terminal table of :func:`baselines.jobs.aggregate.aggregates`."""
    by: dict = {}
    for r in rows:
        by.setdefault(r["agent"], {})[r["metric"]] = r
    lines = ["| agent | success mean | success IQM | optimality gap | touches mean | "
             "touches IQM |", "|---|---|---|---|---|---|"]
    for agent, m in by.items():
        cells = []
        for key in ("success_mean", "success_iqm", "success_optimality_gap", "touches_mean",
                    "touches_iqm"):
            r = m[key]
            cells.append(f"{r['estimate']:.2f} [{r['ci95_low']:.2f}, {r['ci95_high']:.2f}]")
        lines.append(f"| {agent} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


MARKERS = "osD^vP*Xhp<>"
STYLES = ("-", "--", "-.", ":")


def _style(i: int, n: int) -> dict:
    """Line i of n: a viridis colour, a marker and a dash style of its own."""
    import matplotlib

    color = matplotlib.colormaps["viridis"](0.9 * i / max(n - 1, 1))
    return {"color": color, "marker": MARKERS[i % len(MARKERS)],
            "linestyle": STYLES[i % len(STYLES)]}


def _curves_plot(models: Path, out: Path, algos=LEARNED) -> list[str]:
    try:
        import matplotlib
    except ImportError:
        return []
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ids = task_ids()
    fig, axes = plt.subplots(2, len(ids), figsize=(4.6 * len(ids), 6.4), squeeze=False)
    for j, env_id in enumerate(ids):
        for i, algo in enumerate(algos):
            path = model_path(algo, env_id, models).parent / "learning_curve.csv"
            if not path.is_file():
                continue
            curve = _curve(path)
            t = np.array([c["timesteps"] for c in curve], dtype=float)
            for k, key in enumerate(("reward", "touches")):
                v = np.array([c[key] for c in curve], dtype=float)
                x, y = moving_mean(t, v, 25)                      # over 4% of episodes
                axes[k][j].plot(x, y, label=algo, markevery=max(len(x) // 8, 1), ms=4,
                                **_style(i, len(algos)))
        axes[0][j].set_title(f"{env_id.split('/')[1]}: the shipped seed's training")
        axes[0][j].set_ylabel("training return [bits per episode]\n(moving mean)")
        axes[1][j].set_ylabel("touches per episode (moving mean)")
        axes[1][j].set_xlabel("training steps")
        for ax in axes[:, j]:
            ax.grid(alpha=0.3)
    for ax in axes[0]:
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=7)
    save_figure(fig, out / "learning_curves.png", pdf=True)
    return ["learning_curves.png"]


def table(summary: list[dict]) -> str:
    """The terminal table: per task and agent, touches, success, error, class / radius."""
    by = {}
    for r in summary:
        by.setdefault((r["task"], r["agent"]), {})[r["metric"]] = r
    lines = ["| task | agent | touches median (mean) | success [95% CI] | error mm [95% CI] "
             "| class correct | radius error mm |", "|---|---|---|---|---|---|---|"]

    def ci(m, scale=1.0, fmt=".2f"):
        return (f"{scale * m['mean']:{fmt}} [{scale * m['ci95_low']:{fmt}}, "
                f"{scale * m['ci95_high']:{fmt}}]")

    for (name, agent), m in by.items():
        rad = f"{m['radius_error_mm']['mean']:.2f}" if "radius_error_mm" in m else "-"
        cls = f"{100 * m['model_correct']['mean']:.0f}%" if task.get(name).n_models > 1 \
            else "-"
        mark = " (stale)" if m["touches"].get("stale") else ""
        lines.append(f"| {name} | {agent}{mark} | {m['touches']['median']:.0f} "
                     f"({m['touches']['mean']:.2f}) | {ci(m['success'], 100, '.0f')}% | "
                     f"{ci(m['error_mm'])} | {cls} | {rad} |")
    return "\n".join(lines)


def episode_plots(episodes, summary, out: Path) -> list[str]:
    """``touches.png``, ``entropy.png`` and ``success.png`` of ``episodes`` (EpisodeMetrics)
    and their ``summary`` rows into ``out`` (none without matplotlib); the file names."""
    try:
        import matplotlib
    except ImportError:
        return []
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tasks = list(dict.fromkeys(e.env for e in episodes))
    agents = list(dict.fromkeys(e.agent for e in episodes))
    colors = {a: _style(i, len(agents))["color"] for i, a in enumerate(agents)}
    files = []
    width = 4.6 * len(tasks)
    fig, axes = plt.subplots(1, len(tasks), figsize=(width, 3.8), squeeze=False)
    for ax, tid in zip(axes[0], tasks, strict=True):
        data = [[e.touches for e in episodes if e.env == tid and e.agent == a] for a in agents]
        keep = [i for i, d in enumerate(data) if d]
        box = ax.boxplot([data[i] for i in keep], tick_labels=[agents[i] for i in keep],
                         patch_artist=True)
        for patch, i in zip(box["boxes"], keep, strict=True):
            patch.set_facecolor(colors[agents[i]])
            patch.set_alpha(0.6)
        ax.set_title(tid.split("/")[1])
        ax.set_ylabel("touches per episode")
        ax.tick_params(axis="x", rotation=45)
        ax.grid(axis="y", alpha=0.3)
    save_figure(fig, out / "touches.png", pdf=True)
    files.append("touches.png")

    fig, axes = plt.subplots(1, len(tasks), figsize=(width, 3.8), squeeze=False)
    for ax, tid in zip(axes[0], tasks, strict=True):
        for i, a in enumerate(agents):
            runs = [e.entropy_bits for e in episodes if e.env == tid and e.agent == a]
            if not runs:
                continue
            n = max(len(r) for r in runs)
            arr = np.array([r + [r[-1]] * (n - len(r)) for r in runs])   # ended: stays
            mean = arr.mean(axis=0)
            lo, hi = np.percentile(arr, 25, axis=0), np.percentile(arr, 75, axis=0)
            x = np.arange(n)
            ax.plot(x, mean, label=a, ms=4, **_style(i, len(agents)))
            ax.fill_between(x, lo, hi, alpha=0.12, color=colors[a])
        ax.set_title(tid.split("/")[1])
        ax.set_xlabel("touches")
        ax.set_ylabel("belief entropy [bits]\n(mean; band: 25-75%)")
        ax.grid(alpha=0.3)
    axes[0][-1].legend(fontsize=7)
    save_figure(fig, out / "entropy.png", pdf=True)
    files.append("entropy.png")

    fig, axes = plt.subplots(1, len(tasks), figsize=(width, 3.8), squeeze=False)
    for ax, tid in zip(axes[0], tasks, strict=True):
        rows = [r for r in summary if r["task"] == tid.split("/")[1] and r["metric"] == "success"]
        names = [r["agent"] for r in rows]
        mean = np.array([r["mean"] for r in rows])
        err = np.array([[r["mean"] - r["ci95_low"] for r in rows],
                        [r["ci95_high"] - r["mean"] for r in rows]])
        ax.bar(names, mean, yerr=np.nan_to_num(err), capsize=3,
               color=[colors.get(n, "0.5") for n in names])
        ax.set_ylim(0, 1.05)
        ax.set_title(tid.split("/")[1])
        ax.set_ylabel("success rate (bars: 95% CI)")
        ax.tick_params(axis="x", rotation=45)
        ax.grid(axis="y", alpha=0.3)
    save_figure(fig, out / "success.png", pdf=True)
    files.append("success.png")
    return files


def reevaluate_shipped(models: str | Path, env_ids=None, algos=None, progress=None) -> list[dict]:
    """Run every shipped comparator in ``models`` again on the episodes its seed's
    evaluation recorded (the same seeds and count), with the env as it is now, and write
    them over that record (``seeds/seed<k>/episodes.csv``) and the shipped seed's row of
    ``seeds.csv`` (success, touches, error, model correct). For when the env's dynamics
    moved (a MuJoCo release, the fast touch) but not what the policies depend on: the
    other seeds' rows stay those of their training runs (their models are not shipped).
    Returns the updated rows."""
    from baselines.agents.learned import CONTINUOUS_ALGOS
    from baselines.jobs.train import env_keywords
    models = Path(models)
    out = []
    for env_id in env_ids or task_ids():
        for algo in algos or LEARNED:
            zip_path = model_path(algo, env_id, models)
            if algo in CONTINUOUS_ALGOS and not zip_path.is_file():
                continue                       # the continuous learners: where shipped
            folder = zip_path.parent
            rec = json.loads((folder / "training.json").read_text())
            record = folder / "seeds" / f"seed{rec['seed']}" / "episodes.csv"
            with open(record, newline="") as f:
                old = list(csv.DictReader(f))
            first = min(int(e["seed"]) for e in old)
            eps = run_job(env_id, algo, str(zip_path), len(old), first, None,
                          env_kwargs=env_keywords(algo, {}))
            write_csv(record, [e.row() for e in eps], list(old[0]))
            with open(folder / "seeds.csv", newline="") as f:
                rows = list(csv.DictReader(f))
            for r in rows:
                if int(r["seed"]) == int(rec["seed"]):
                    r.update(success=float(np.mean([e.success for e in eps])),
                             touches=float(np.mean([e.touches for e in eps])),
                             error_mm=float(np.mean([e.error_mm for e in eps])),
                             model_correct=float(np.mean([e.model_correct for e in eps])))
                    out.append(r)
            write_csv(folder / "seeds.csv", rows, list(rows[0]))
            if progress is not None:
                progress(1)
    return out
