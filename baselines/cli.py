"""The ``nbt-bench`` command line.

Subcommands: ``compare`` (every agent on every task: the main job), ``run`` (one agent,
one task, N episodes, metrics; ``--video``), ``train`` (an SB3 comparator), ``figures``
(the papers' results), ``bench touch|scenes|envs|decide`` (speed), ``diagnose
tactile|truth`` (does the measurement model keep the truth). Bad arguments exit
non-zero with a one-line message.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

import gymnasium as gym
import numpy as np

import nbt_envs
from baselines.agents import (
    AGENTS,
    COMPARED,
    CONTINUOUS,
    CONTINUOUS_LEARNED,
    LEARNED,
    make_agent,
)
from baselines.agents.learned import LOADABLE, TRAINABLE
from baselines.io import StagedOutput, check_writable_file, write_file_atomically


class _Help(argparse.HelpFormatter):
    """Every option's help ends with its default, unless the text already states it."""

    def _get_help_string(self, action):
        text = action.help or ""
        if action.option_strings and "default" not in text and not any(
                action.default is v for v in (None, False, True, argparse.SUPPRESS)):
            text += " (default: %(default)s)"
        return text


class _Parser(argparse.ArgumentParser):
    def __init__(self, *args, **kwargs):
        kwargs.setdefault("formatter_class", _Help)
        super().__init__(*args, **kwargs)

    def error(self, message):  # one line, no usage dump
        self.exit(2, f"nbt-bench: error: {message}\n")


MAX_COUNT = 10 ** 9
"""The largest count (episodes, touches, steps) an option takes."""
MAX_SEED = 2 ** 32 - 1


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a positive integer, got {text!r}") from None
    if value <= 0:
        raise argparse.ArgumentTypeError(f"must be a positive integer, got {text!r}")
    if value > MAX_COUNT:
        raise argparse.ArgumentTypeError(f"must be at most {MAX_COUNT:,}, got {text!r}")
    return value


def _seed(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be an integer in [0, {MAX_SEED}], "
                                         f"got {text!r}") from None
    if not 0 <= value <= MAX_SEED:
        raise argparse.ArgumentTypeError(f"must be an integer in [0, {MAX_SEED}], got {text!r}")
    return value


def _table(rows: list[dict], columns: list[tuple[str, str, str]]) -> str:
    head = [c[1] for c in columns]
    def cell(v, f):
        if v is None:
            return "-"
        return format(v, f) if isinstance(v, (int, float)) else str(v)

    body = [[cell(r.get(k, ""), f) for k, _, f in columns] for r in rows]
    widths = [max(len(h), *(len(b[i]) for b in body)) for i, h in enumerate(head)]

    def line(cells):
        return "| " + " | ".join(c.ljust(w) for c, w in zip(cells, widths, strict=True)) + " |"

    return "\n".join([line(head), "|" + "|".join("-" * (w + 2) for w in widths) + "|",
                      *map(line, body)])


def _machine() -> str:
    import os

    import mujoco
    return (f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
            f"Python {platform.python_version()}, MuJoCo {mujoco.__version__}")


def _progress(total: int, desc: str, unit: str = "touch"):
    from tqdm import tqdm

    bar = tqdm(total=total, desc=desc, unit=unit, leave=False)
    return bar, bar.update


def _report(rows: list[dict], cols, json_path: str | None, args=None, extra=()) -> int:
    """Print a benchmark's table (and the ``extra`` (title, text) tables after it) and the
    machine; also write them as JSON, and as a Markdown record (``--record``), if asked."""
    text = _table(rows, cols)
    print(text)
    for title, t in extra:
        print(f"\n{title}\n\n{t}")
    print(f"machine: {_machine()}")
    if json_path:
        write_file_atomically(json_path, json.dumps({"machine": _machine(), "rows": rows},
                                                    indent=2))
    if args is not None and getattr(args, "record", None):
        from baselines import record
        path = record.write(args.record, "nbt-bench " + " ".join(args.argv),
                            [("", text), *extra])
        print(f"wrote the record {path}")
    return 0


def _check_record(args) -> None:
    if getattr(args, "record", None) is not None:
        if not args.record.endswith(".md"):
            raise ValueError(f"--record must name a Markdown file (.md), got {args.record!r}")
        check_writable_file(args.record, "--record")


def cmd_cache(args) -> int:
    """List the precompute's disk cache (where, what, how much of the cap), or clear it."""
    import datetime

    from nbt_envs.model import _cache

    where = _cache.cache_dir()
    if where is None:
        print("the disk cache is off (NBT_ENVS_CACHE=off)")
        return 0
    rows = _cache.contents(where)
    if args.clear:
        for r in rows:
            (where / r["file"]).unlink(missing_ok=True)
        print(f"removed {len(rows)} files ({sum(r['mb'] for r in rows):.0f} MB) from {where}")
        return 0
    cap_text = _cache.describe_cap()
    for r in rows:
        r["modified"] = datetime.datetime.fromtimestamp(r["modified"]).strftime("%Y-%m-%d %H:%M")
    if rows:
        print(_table(rows, [("file", "file", ""), ("mb", "MB", ".1f"),
                            ("modified", "last used", "")]))
    print(f"{where}: {len(rows)} files, {sum(r['mb'] for r in rows):.0f} MB ({cap_text}; "
          "NBT_ENVS_CACHE_MAX_MB sets it, the least recently used go first)")
    return 0


def cmd_bench(args) -> int:
    from baselines.jobs import bench
    from nbt_envs.envs import task

    _check_record(args)
    if args.json:
        check_writable_file(args.json)
    if args.what == "touch":
        bar, tick = _progress(args.touches * 4, "touches")
        rows = bench.bench_touch(args.touches, args.seed, progress=tick)
        bar.close()
        cols = [("scene", "scene", ""), ("touches_per_s", "touches/s", ".0f"),
                ("ms_per_touch", "ms/touch", ".2f"), ("steps_per_touch", "mj_steps/touch", ".0f"),
                ("dynamic_touches_per_s", "dynamic touches/s", ".0f"),
                ("speedup", "fast / dynamic", ".1f"),
                ("dynamic_steps_per_touch", "dynamic mj_steps/touch", ".0f"),
                ("us_per_mj_step", "us/mj_step", ".1f"),
                ("ratio_to_mj_step", "dynamic / raw mj_step", ".2f"),
                ("warnings", "warnings", "d")]
    elif args.what == "envs":
        bar, tick = _progress(args.touches * len(task.benchmark_tasks()), "steps")
        rows = bench.bench_envs(args.touches, args.seed, progress=tick)
        bar.close()
        cols = [("env", "env", ""), ("cells", "cells", "d"), ("candidates", "K", "d"),
                ("precompute_s", "precompute cold (s)", ".2f"),
                ("from_disk_s", "from disk cache (s)", ".2f"),
                ("step_ms", "step median (ms)", ".1f"),
                ("update_ms", "belief update median (ms)", ".1f"),
                ("gym_steps_per_s", "gymnasium benchmark_step (steps/s)", ".0f")]
    elif args.what == "decide":
        bar, tick = _progress(len(task.benchmark_tasks()), "decide", unit="task")
        rows = bench.bench_decide(seed=args.seed, progress=tick)
        bar.close()
        cols = [("env", "env", ""), ("cells", "cells", "d"), ("candidates", "K", "d"),
                ("score_ms", "score all K, median (ms)", ".2f"),
                ("whole_reading_ms", "whole reading (ms)", ".2f"),
                ("planner_ms", "planner decision (ms)", ".1f"),
                ("sum_pass_ms", "numpy sum over cells x K (ms)", ".2f"),
                ("ratio", "ratio", ".2f"),
                ("sampled_prior_ms", "NBT on the update at the prior (ms)", ".0f"),
                ("sampled_later_ms", "after 2 touches (ms)", ".0f"),
                ("continuous_prior_ms", "continuous NBT at the prior (ms)", ".0f"),
                ("continuous_later_ms", "after 2 touches (ms)", ".0f")]
    else:
        rows = bench.bench_scenes()
        cols = [("composer", "composition", ""), ("ms_per_variant", "ms", ".1f")]
    goals = bench.against_targets(args.what, rows)
    extra = [("Against the speed targets (baselines.jobs.bench.TARGETS):",
              _table(goals, [("row", "for", ""), ("metric", "metric", ""),
                             ("measured", "measured", ".2f"), ("target", "target", ".2f"),
                             ("verdict", "verdict", "")]))] if goals else []
    return _report(rows, cols, args.json, args, extra)


def _env_id(text: str) -> str:
    from nbt_envs.envs import task

    try:
        return task.get(text).id
    except ValueError:
        names = ", ".join(t.env_id for t in task.tasks())
        raise argparse.ArgumentTypeError(f"unknown env {text!r}: choose from {names}") from None


def cmd_train(args) -> int:
    from baselines.jobs.train import train

    out = StagedOutput(args.out or f"results/train-{args.algo}-{args.env.split('/')[1]}")
    with out as folder:
        if args.ray is None:
            res = train(args.algo, args.env, args.steps, args.seed, folder,
                        action_set=args.action_set)
        else:
            from baselines.jobs.train import train_on_ray
            res = train_on_ray(args.ray, args.algo, args.env, args.steps, args.seed, folder,
                               action_set=args.action_set)
    curve = res["curve"]
    if curve:
        tail = curve[-max(1, len(curve) // 10):]
        print(f"{args.algo} on {args.env}: {len(curve)} episodes in {res['record']['steps']} "
              f"steps; last "
              f"10%: reward {np.mean([c['reward'] for c in tail]):.2f}, touches "
              f"{np.mean([c['touches'] for c in tail]):.2f}")
    p = res["record"]["plateau"]
    if p is not None:
        from baselines.jobs.train import verdict as _verdict
        verdict = _verdict(p)
        print(f"learning curve: last 20% of steps vs the 20% before: reward "
              f"{p['difference']:+.3f} bits [{p['ci95_low']:+.3f}, {p['ci95_high']:+.3f}] "
              f"({verdict})")
    print("wrote " + ", ".join(str(out.target / Path(f).name) for f in res["files"]))
    return 0


class MotionVideo(gym.Wrapper):
    """The first episode as an MP4 of every frame the ``rgb_array_list`` render returns:
    each touch's motion (the hand moving and stopping) and its posterior, at ``fps``.
    Hand-written: Gymnasium's ``RecordVideo`` keeps only the last frame of such a list per
    step. Needs moviepy (the video extra)."""

    def __init__(self, env, path: str | Path, fps: int = 6):
        super().__init__(env)
        if env.render_mode != "rgb_array_list":
            raise ValueError(f"MotionVideo needs render_mode='rgb_array_list', got "
                             f"{env.render_mode!r}")
        self.path, self.fps = Path(path), int(fps)
        self.frames: list = []
        self.episode = -1

    def reset(self, **kwargs):
        self._write()
        out = self.env.reset(**kwargs)
        self.episode += 1
        self._grab()
        return out

    def step(self, action):
        out = self.env.step(action)
        self._grab()
        return out

    def _grab(self):
        frames = self.env.render()
        if self.episode == 0:
            self.frames.extend(frames)

    def _write(self):
        if self.episode == 0 and self.frames:
            from moviepy import ImageSequenceClip
            self.path.parent.mkdir(parents=True, exist_ok=True)
            ImageSequenceClip(self.frames, fps=self.fps).write_videofile(str(self.path),
                                                                         logger=None)
        self.frames = []

    def close(self):
        self._write()
        self.episode = -1
        super().close()


def cmd_run(args) -> int:
    staged = StagedOutput(args.out or f"results/run-{args.env.split('/')[1]}-{args.agent}")
    with staged as out:
        _run_into(args, out)
    print(f"wrote {staged.target / 'episodes.csv'} and {staged.target / 'summary.json'}")
    return 0


def _run_into(args, out: Path) -> None:
    from tqdm import tqdm

    from baselines.io import write_csv
    from nbt_envs.envs.metrics import run_episode, summarize

    kwargs = {} if args.max_touches is None else {"max_touches": args.max_touches}
    if args.no_reaim:
        kwargs["reaim"] = False
    if args.path_share is not None:
        kwargs["path_share"] = args.path_share
    name = args.agent
    if args.continuous:
        name = {"nbt": "nbt-continuous", "random": "random-continuous"}.get(name, name)
        if name not in CONTINUOUS:
            raise ValueError(f"--continuous runs nbt, random or "
                             f"{', '.join(CONTINUOUS_LEARNED)}, not {args.agent!r}")
        kwargs["continuous"] = True
    elif name in CONTINUOUS:
        raise ValueError(f"agent {args.agent!r} acts on the continuous touches: add "
                         "--continuous")
    if args.video:
        try:
            import moviepy  # noqa: F401
        except ImportError:
            raise ValueError('--video needs moviepy: pip install ".[video]"') from None
        kwargs["render_mode"] = "rgb_array_list"
    env = gym.make(args.env, action_set=args.action_set, **kwargs)
    if args.video:
        env = MotionVideo(env, out / "video" / f"{args.agent}-{args.env.split('/')[1]}.mp4")
    model = args.model
    if model is None and name in (*LEARNED, *CONTINUOUS_LEARNED):
        # The shipped comparator (trained on the generated candidates, default settings).
        from baselines.jobs.compare import model_path
        if args.action_set != "generated":
            raise ValueError(f"agent {args.agent!r} needs --model PATH: the shipped models "
                             "are for the generated action set")
        model = model_path(name, args.env)
        if not model.is_file():
            raise ValueError(f"agent {args.agent!r} needs --model PATH (a zip from nbt-bench "
                             f"train): none is shipped for {args.env}")
        model = str(model)
        print(f"using the shipped model {model}")
    if args.trust_model and args.agent not in (*LEARNED, *CONTINUOUS_LEARNED):
        raise ValueError(f"--trust-model is for the learned agents, not {args.agent!r}")
    reading = _reading(args)
    if reading != "task" and name not in ("nbt", "nbt-continuous"):
        raise ValueError(f"--reading / --whole-reading are for the nbt agent, not "
                         f"{args.agent!r}")
    agent = make_agent(name, env, args.seed, model, trusted=args.trust_model, reading=reading)
    episodes = []
    for i in tqdm(range(args.episodes), desc=f"{args.agent} on {args.env}", unit="episode",
                  leave=False):
        episodes.append(run_episode(env, agent, args.seed + i, args.env, name))
    summary = summarize(episodes, args.seed)
    print(_table(summary, [("metric", "metric", ""), ("mean", "mean", ".3f"),
                           ("median", "median", ".3f"), ("ci95_low", "95% CI low", ".3f"),
                           ("ci95_high", "95% CI high", ".3f"), ("n", "n", "d")]))
    env.close()
    write_csv(out / "episodes.csv", [e.row() for e in episodes])
    (out / "summary.json").write_text(json.dumps({
        "env": args.env, "agent": args.agent, "episodes": args.episodes, "seed": args.seed,
        "action_set": args.action_set, "reaim": not args.no_reaim,
        "continuous": args.continuous, "path_share": args.path_share,
        "ig": getattr(agent, "reading", None) if args.agent == "nbt" else None,
        "machine": _machine(),
        "summary": summary,
        "per_episode": [vars(e) for e in episodes]}, indent=2))


def cmd_figures(args) -> int:
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        raise ValueError("figures need matplotlib: pip install \".[plots]\"") from None
    from tqdm import tqdm

    from baselines.jobs.figures import make_figures, tables

    _check_record(args)
    staged = StagedOutput(args.out)
    with staged as folder, tqdm(total=3, desc="figures", unit="figure", leave=False) as bar:
        res = make_figures(folder, progress=bar.update)
    tabs = tables(res)
    for k, (caption, text) in enumerate(tabs):
        print(("\n" if k else "") + caption + "\n" + text)
    if args.record:
        from baselines import record
        path = record.write(args.record, "nbt-bench " + " ".join(args.argv), tabs)
        print(f"wrote the record {path}")
    print(f"wrote {', '.join(res['files'])} into {args.out}")
    return 0


def cmd_compare(args) -> int:
    from tqdm import tqdm

    from baselines.jobs import compare as cmp

    _check_record(args)
    episodes = args.episodes if args.episodes is not None else (3 if args.quick else 30)
    max_touches = args.max_touches if args.max_touches is not None else \
        (5 if args.quick else None)
    agents = args.agents or list(CONTINUOUS if args.continuous else COMPARED)
    allowed = CONTINUOUS if args.continuous else COMPARED
    wrong = [a for a in agents if a not in allowed]
    if wrong:
        raise ValueError(f"--agents {' '.join(wrong)}: "
                         f"{'--continuous compares' if args.continuous else 'choose from'} "
                         f"{', '.join(allowed)}")
    tasks = args.tasks or list(cmp.task_ids())
    total = episodes * len(tasks) * len(agents)
    _check_reference(args, episodes, max_touches)
    print(_plan(agents, tasks, episodes, args.workers, args.action_set, args.ray,
                args.continuous), flush=True)
    started = time.perf_counter()
    staged = StagedOutput(args.out)
    with staged as folder, tqdm(total=total, desc="compare", unit="episode", leave=False) as bar:
        res = cmp.compare(episodes, args.seed, folder, train=args.train,
                          train_steps=args.train_steps, max_touches=max_touches,
                          progress=bar.update, log=lambda m: tqdm.write(m),
                          workers=args.workers, ray=args.ray, agents=agents, tasks=tasks,
                          action_set=args.action_set, reading=_reading(args),
                          reaim=not args.no_reaim, continuous=args.continuous,
                          path_share=args.path_share)
    tables = [("", cmp.table(res["summary"]))]
    if res["training"]:
        tables.append(("Learned comparators' training, the shipped seed (learning_curves.png):",
                       cmp.training_table(res["training"])))
    if res["seeds"]:
        tables.append(("Learned comparators across their training seeds, each evaluated on "
                       "held-out episodes (seeds.csv; * the shipped seed):",
                       cmp.seeds_table(res["seeds"])))
    if res["aggregate"]:
        tables.append(("Across tasks, rliable's estimates [95% stratified-bootstrap CI] "
                       "(aggregate.csv):", cmp.aggregate_table(res["aggregate"])))
    for i, (caption, text) in enumerate(tables):
        print(("\n" if i else "") + (caption + "\n" if caption else "") + text)
    print(f"machine: {_machine()}")
    if args.record:
        from baselines import record
        path = record.write(args.record, "nbt-bench " + " ".join(args.argv), tables)
        print(f"wrote the record {path}")
    if args.reference:
        _write_reference(args, {**res, "tasks": tasks, "episodes_n": episodes,
                                "wall_s": round(time.perf_counter() - started, 1)})
    print(f"wrote {', '.join(res['files'])} into {args.out}")
    return 0


def _write_reference(args, res) -> None:
    from baselines import record
    from baselines.jobs.evaluate import budgets, protocol_fields, write_reference

    meta = {**protocol_fields(budgets(res["tasks"]), res["episodes_n"], args.seed),
            "commit": record.commit(), "command": "nbt-bench " + " ".join(args.argv),
            "versions": record.versions(), "machine": record.machine(),
            "workers": args.workers, "wall_s": res["wall_s"],
            "agents": sorted({e.agent for e in res["episodes"]})}
    files = write_reference(args.reference, res["episodes"], meta)
    print("wrote the reference " + ", ".join(str(f) for f in files))


def _plan(agents, tasks, episodes: int, workers: int, action_set: str, ray,
          continuous: bool = False) -> str:
    """What compare will do, said before it starts: the episodes, the processes, the
    tasks whose precompute comes first, and how long the compare record's run took."""
    import inspect

    from baselines.jobs.evaluate import protocol
    from nbt_envs.envs import task
    from nbt_envs.envs.base import TouchEnv
    from nbt_envs.model import precompute

    spacing = inspect.signature(TouchEnv.__init__).parameters["grid_spacing"].default
    jobs = len(agents) * len(tasks)
    where = f"as Ray tasks ({ray})" if ray else \
        f"on {min(workers, jobs)} process{'es' if min(workers, jobs) > 1 else ''}"
    def n(k, word):
        return f"{k} {word}{'' if k == 1 else 's'}"
    text = (f"compare: {n(len(agents), 'agent')} x {n(len(tasks), 'task')} x "
            f"{n(episodes, 'episode')} = {n(jobs * episodes, 'episode')}, {where}")
    cold = [t.split("/")[1] for t in tasks
            if not precompute.cached(task.get(t), spacing, action_set)]
    if cold:
        text += (f"; first the precompute of {', '.join(cold)}, not in the disk cache "
                 "(once: later runs read it)")
    try:
        ref = protocol()
    except ValueError:
        ref = {}
    if ref.get("wall_s") and not continuous:
        text += (f". The compare record's run ({ref['episodes']} episodes of every agent "
                 f"and task, precompute cached) took {ref['wall_s'] / 60:.0f} min on "
                 f"{ref['machine']}, {ref['workers']} processes")
    return text + "."


def _share(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        v = float("nan")
    if not 0.0 <= v <= 1.0:
        raise argparse.ArgumentTypeError(f"must be a number in [0, 1], got {text!r}")
    return v


def _action_set_argument(p, note: str = "") -> None:
    from nbt_envs.model.tables import ACTION_SETS
    p.add_argument("--action-set", choices=list(ACTION_SETS), default=ACTION_SETS[0],
                   help="the candidates: generated from the model's normals, or the paper's "
                        f"3{note}")


def _path_share_argument(p) -> None:
    p.add_argument("--path-share", type=_share, default=None, metavar="SHARE",
                   help="also mask a candidate whose path meets something it does not aim "
                        "at (the table, another part of the object) for more than SHARE of "
                        "the belief: the paper's path pruning, the env's path_share "
                        "(default: off; not for the learned comparators)")


def _check_reference(args, episodes: int, max_touches) -> None:
    # The reference is the protocol's run: every agent and task at their defaults.
    if args.reference is None:
        return
    from baselines.jobs.evaluate import PROTOCOL_EPISODES, PROTOCOL_SEED
    off = [flag for flag, bad in (
        ("--episodes", episodes != PROTOCOL_EPISODES), ("--seed", args.seed != PROTOCOL_SEED),
        ("--quick / --max-touches", max_touches is not None), ("--train", args.train),
        ("--agents", args.agents is not None), ("--tasks", args.tasks is not None),
        ("--action-set", args.action_set != "generated"), ("--no-reaim", args.no_reaim),
        ("--path-share", args.path_share is not None),
        ("--reading / --whole-reading", _reading(args) != "task")) if bad]
    if off:
        raise ValueError(f"--reference records the protocol's run (every agent and task, "
                         f"{PROTOCOL_EPISODES} episodes from seed {PROTOCOL_SEED}, the "
                         f"defaults): leave out {', '.join(off)}")


def cmd_evaluate(args) -> int:
    from tqdm import tqdm

    from baselines.jobs import compare as cmp
    from baselines.jobs import evaluate as ev

    _check_record(args)
    if (args.agent is None) == (args.model is None):
        raise ValueError("evaluate takes --agent MODULE:FACTORY or --model PATH.zip --algo "
                         "ALGO, one of them")
    if args.model is not None:
        if args.algo is None:
            raise ValueError(f"--model needs --algo, one of {', '.join(LOADABLE)}")
        factory = ev.model_factory(args.algo, args.model)
        spec = f"{args.algo}:{args.model}"
    else:
        if args.algo is not None:
            raise ValueError("--algo goes with --model, not --agent")
        factory = ev.load_factory(args.agent)
        spec = args.agent
    tasks = args.tasks or list(cmp.task_ids())
    staged = StagedOutput(args.out)
    with staged as folder, tqdm(total=args.episodes * len(tasks), desc=f"evaluate {args.name}",
                                unit="episode", leave=False) as bar:
        res = ev.evaluate(factory, args.name, tasks, args.episodes, args.seed, folder,
                          progress=bar.update, spec=spec, log=lambda m: tqdm.write(m))
    tables = [("", cmp.table(res["summary"]))]
    if res["aggregate"]:
        tables.append(("Across tasks, rliable's estimates [95% stratified-bootstrap CI] "
                       "(aggregate.csv):", cmp.aggregate_table(res["aggregate"])))
    ref = res["reference"]
    if ref is not None:
        tables.append(("", f"The shipped agents' rows: their reference episodes on the same "
                           f"seeds (commit {ref['commit']}, {ref['machine']}), not rerun."))
    for i, (caption, text) in enumerate(tables):
        print(("\n" if i else "") + (caption + "\n" if caption else "") + text)
    print(f"machine: {_machine()}")
    if args.record:
        from baselines import record
        path = record.write(args.record, "nbt-bench " + " ".join(args.argv), tables)
        print(f"wrote the record {path}")
    print(f"wrote {', '.join(res['files'])} into {args.out}")
    return 0


def cmd_sweep(args) -> int:
    from baselines.jobs import sweep
    from nbt_envs.envs import task

    envs = args.envs or [t.id for t in task.benchmark_tasks()]
    if args.reevaluate:
        bar, tick = _progress(len(args.algos) * len(envs), "reevaluate", unit="model")
        from baselines.jobs.compare import reevaluate_shipped
        rows = reevaluate_shipped(args.reevaluate, envs, args.algos, progress=tick)
        bar.close()
        print(f"re-recorded the evaluation of {len(rows)} shipped models in {args.reevaluate}")
        return 0
    n = len(args.algos) * len(envs) * len(args.seeds)
    bar, tick = _progress(n, "sweep", unit="run")
    # Not staged: the folder keeps every finished run (its job.json last), so the same
    # command run again after an interruption goes on where it stopped.
    folder = Path(args.out)
    if folder.exists() and not folder.is_dir():
        raise ValueError(f"--out {str(folder)!r} exists and is not a folder")
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise ValueError(f"--out {str(folder)!r} cannot be written: {err.strerror or err}") \
            from None
    rows = sweep.sweep(args.algos, envs, args.seeds, args.steps, args.episodes, folder,
                       workers=args.workers, ray=args.ray, progress=tick,
                       eval_seed=args.eval_seed)
    bar.close()
    if args.ship:
        shipped = sweep.ship(args.out, args.ship)
        print(f"shipped {len(shipped)} models (median seed by validation) into {args.ship}")
    cols = [("algo", "algo", ""), ("task", "task", ""), ("seed", "seed", "d"),
            ("steps", "steps", "d"), ("success", "success", ".2f"),
            ("touches", "touches", ".2f"), ("error_mm", "error mm", ".2f"),
            ("curve", "curve", "")]
    print(_table(rows, cols))
    print(f"machine: {_machine()}")
    print(f"wrote sweep.csv, sweep.json and one folder per run into {args.out}")
    return 0


def cmd_diagnose(args) -> int:
    from baselines.jobs import diagnose

    _check_record(args)
    if args.json:
        check_writable_file(args.json)
    if args.out is not None and args.what != "calibration":
        raise ValueError(f"--out is for diagnose calibration, not {args.what}")
    n = args.n or {"tactile": 400, "truth": 50, "motion": 30, "calibration": 50,
                   "physics": 1000}[args.what]
    desc = "touches" if args.what in ("tactile", "physics") else "episodes"
    from baselines.jobs.calibration import KINDS
    per_task = {"motion": 2 * n, "calibration": len(KINDS) * n}.get(args.what, n)
    staged = StagedOutput(args.out or "results/calibration") \
        if args.what == "calibration" else None
    bar, tick = _progress(per_task * len(diagnose.task.benchmark_tasks()), desc,
                          unit=desc[:-1])
    if staged is not None:
        with staged as folder:
            rows = diagnose.diagnose(args.what, n, args.seed, progress=tick, out=folder)
    else:
        rows = diagnose.diagnose(args.what, n, args.seed, progress=tick)
    bar.close()
    if staged is not None:
        print(f"wrote touches.csv and reliability.png into {staged.target}")
    if args.what == "tactile":
        cols = [("env", "env", ""), ("touches", "touches", "d"), ("contacts", "real contacts", "d"),
                ("at_floor", "true cell at the floor", "d"),
                ("at_floor_share", "share", ".2%"),
                ("median_log_ratio", "median log(factor / floor)", ".1f")]
    elif args.what == "motion":
        cols = [("env", "env", ""), ("agent", "agent", ""), ("touches", "touches", "d"),
                ("median_mm", "median mm", ".3f"), ("p99_mm", "p99 mm", ".2f"),
                ("max_mm", "max mm", ".2f"), ("rms_xyz_mm", "RMS x / y / z mm", ""),
                ("over_limit", f"over {diagnose.MOTION_LIMIT_MM:g} mm", "d")]
    elif args.what == "physics":
        cols = [("env", "env", ""), ("touches", "touches", "d")]
        for key, label in (("fast", "fast"), ("perturbed", "dynamic, 1 nm away")):
            cols += [(f"same_stop_{key}", f"same stop, {label}", ".1%"),
                     (f"agree_{key}", "contacts within noise", ".1%"),
                     (f"max_point_mm_{key}", "max point diff mm", ".2g"),
                     (f"moved_diff_mm_{key}", "max motion diff mm", ".1g"),
                     (f"moved_ks_p_{key}", "motion KS p", ".2f"),
                     (f"steps_{key}", "steps/touch", ".0f")]
        cols += [("steps_dynamic", "steps/touch, dynamic", ".0f"),
                 ("moved_mm", "object moved, median mm", ".4f"), ("warnings", "warnings", "d")]
    elif args.what == "calibration":
        cols = [("env", "env", ""), ("ig", "NBT's IG", ""), ("touches", "touches", "d"),
                ("predicted", "predicted, mean bits", ".2f"),
                ("delivered", "delivered, mean bits", ".2f"),
                ("ratio", "delivered / predicted", ".2f"), ("ratio_lo", "95% low", ".2f"),
                ("ratio_hi", "95% high", ".2f"), ("median_ratio", "median per touch", ".2f"),
                ("model_predicted", "model: predicted", ".2f"),
                ("model_delivered", "model: delivered", ".2f"),
                ("model_ratio", "model: ratio", ".2f"),
                ("model_ratio_lo", "95% low", ".2f"), ("model_ratio_hi", "95% high", ".2f")]
    else:
        cols = [("env", "env", ""), ("episodes", "NBT episodes", "d"),
                ("lost", f"true cell below the {diagnose.TAIL:g} quantile", "d"),
                ("lost_share", "share", ".1%"),
                ("min_mass_below", "least mass below the true cell", ".2e")]
    return _report(rows, cols, args.json, args)


def _reading_arguments(parser) -> None:
    g = parser.add_mutually_exclusive_group()
    g.add_argument("--reading", choices=["task", "contact", "whole", "update"],
                   default="task",
                   help="what NBT scores: the task's default (task: update on every "
                        "task; continuous NBT: the whole reading on the door and the mug, "
                        "the stop alone elsewhere), the stop alone (contact), the stop and "
                        "the tactile reading's class (whole), or what the env's update "
                        "delivers, sampled (update)")
    g.add_argument("--whole-reading", action="store_true",
                   help="the same as --reading whole")


def _reading(args) -> str:
    return "whole" if args.whole_reading else args.reading


def build_parser() -> argparse.ArgumentParser:
    from nbt_envs.envs import task

    ids = ", ".join(t.env_id for t in task.tasks())
    parser = _Parser(prog="nbt-bench", description="nbt-envs benchmark tools")
    parser.add_argument("--version", action="version",
                        version=f"%(prog)s {nbt_envs.__version__}",
                        help="print the installed nbt-envs version and exit")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    b = sub.add_parser("bench", help="speed benchmarks")
    b.add_argument("what", choices=["touch", "scenes", "envs", "decide"],
                   help="touch: touches/s and overhead over raw mj_step; scenes: build times; "
                        "envs: env.step, belief update and precompute times per task; "
                        "decide: NBT's scoring of all candidates")
    b.add_argument("--touches", type=_positive_int, default=300,
                   help="touches per scene (touch) or steps per task (envs, try 60)")
    b.add_argument("--seed", type=_seed, default=0, help="seed of the touches and episodes")
    b.add_argument("--json", help="also write the table as JSON to this path")
    b.add_argument("--record", metavar="PATH.md", default=None,
                   help="also write the table as a Markdown record (command, commit, machine, "
                        "versions) to PATH.md")
    b.set_defaults(func=cmd_bench)
    r = sub.add_parser("run", help="run one agent on one task for N episodes")
    r.add_argument("--env", type=_env_id, required=True, help=f"a registered task: {ids}")
    r.add_argument("--agent", choices=AGENTS, default="nbt", help="the agent to run")
    r.add_argument("--episodes", type=_positive_int, default=50, help="episodes to run")
    r.add_argument("--seed", type=_seed, default=0,
                   help="first episode's seed (episode i is reset with seed + i)")
    _action_set_argument(r)
    r.add_argument("--max-touches", type=_positive_int, default=None,
                   help="touch budget per episode (default: the task's)")
    r.add_argument("--continuous", action="store_true",
                   help="touch anywhere: the env's continuous=True, with NBT over it "
                        "(the cross-entropy method) or uniform random pokes")
    r.add_argument("--no-reaim", action="store_true",
                   help="keep the candidates aimed at the prior's mean (reaim=False): the "
                        "fixed set, to measure what re-aiming at the belief does")
    _path_share_argument(r)
    _reading_arguments(r)
    r.add_argument("--out", help="output folder (default results/run-<env>-<agent>)")
    r.add_argument("--model", help="model zip of a learned agent (default: the shipped one), "
                                   "loaded as weights and plain data")
    r.add_argument("--trust-model", action="store_true",
                   help="load the model with Stable-Baselines3's own loader instead: it "
                        "unpickles the file, so a crafted file runs arbitrary code on this "
                        "machine. Only for files you trust (and custom policies)")
    r.add_argument("--video", action="store_true",
                   help="record the first episode as an MP4 into <out>/video (needs moviepy)")
    r.set_defaults(func=cmd_run)
    t = sub.add_parser("train", help="train an SB3 comparator")
    t.add_argument("--algo", choices=TRAINABLE, required=True,
                   help="the algorithm (hyperparameters from baselines/zoo/<algo>.yml; "
                        f"{', '.join(CONTINUOUS_LEARNED)} train on the continuous touches)")
    t.add_argument("--env", type=_env_id, required=True, help=f"a registered task: {ids}")
    t.add_argument("--steps", type=_positive_int, default=None,
                   help="training steps (default: the shipped budget, n_timesteps in the "
                        "algorithm's RL Zoo file)")
    t.add_argument("--seed", type=_seed, default=0, help="training seed")
    _action_set_argument(t)
    t.add_argument("--out", help="output folder (default results/train-<algo>-<env>)")
    t.add_argument("--ray", nargs="?", const="local", default=None, metavar="ADDRESS",
                   help="train as a Ray task on the cluster at ADDRESS (a local Ray when no "
                        "address is given); the same model (needs the ray extra)")
    t.set_defaults(func=cmd_train)
    c = sub.add_parser("compare", help="every agent on every task (the main job)")
    c.add_argument("--episodes", type=_positive_int, default=None,
                   help="seeds per agent and task (default 30; 3 with --quick)")
    c.add_argument("--seed", type=_seed, default=0,
                   help="first episode's seed (episode i is reset with seed + i)")
    c.add_argument("--quick", action="store_true",
                   help="smoke version: 3 episodes of at most 5 touches")
    c.add_argument("--max-touches", type=_positive_int, default=None,
                   help="touch budget per episode (default: each task's)")
    c.add_argument("--train", action="store_true",
                   help="retrain the learned comparators first, into <out>/models (the "
                        "shipped ones stay as they are), and compare those")
    c.add_argument("--train-steps", type=_positive_int, default=None,
                   help="steps per comparator with --train (default: the shipped budgets, "
                        "n_timesteps in baselines/zoo/<algo>.yml)")
    c.add_argument("--workers", type=_positive_int, default=os.cpu_count() or 1,
                   help="processes running (task, agent) jobs side by side (default: every "
                        "core); the results do not depend on it")
    c.add_argument("--ray", nargs="?", const="local", default=None, metavar="ADDRESS",
                   help="run the (task, agent) jobs as Ray tasks on the cluster at ADDRESS "
                        "(e.g. ray://head:10001 or auto), or on a local Ray of --workers "
                        "CPUs when no address is given; the same results (needs the ray "
                        "extra)")
    c.add_argument("--agents", nargs="+", choices=AGENTS, default=None,
                   help=f"agents to run (default: all of {', '.join(COMPARED)}; with "
                        "--continuous, of those of the continuous touches)")
    c.add_argument("--tasks", nargs="+", type=_env_id, default=None,
                   help="tasks to run (default: every benchmark task)")
    _action_set_argument(c, " (the learned comparators need the generated ones)")
    _reading_arguments(c)
    c.add_argument("--no-reaim", action="store_true",
                   help="keep the candidates aimed at the prior's mean (the env's "
                        "reaim=False; not for the learned comparators)")
    _path_share_argument(c)
    c.add_argument("--continuous", action="store_true",
                   help="compare on the continuous touches (continuous=True): "
                        f"{', '.join(CONTINUOUS)}, the learners where a model is shipped")
    c.add_argument("--record", metavar="PATH.md", default=None,
                   help="also write the tables as a Markdown record (the command, commit, "
                        "machine and versions first) to PATH.md, e.g. docs/results/compare.md")
    c.add_argument("--out", default="results", help="output folder (default results)")
    c.add_argument("--reference", metavar="DIR", default=None,
                   help="also write every episode and the protocol into DIR, the shipped "
                        "agents' reference that nbt-bench evaluate puts beside a user's "
                        "agent (the protocol's run only: no other option)")
    c.set_defaults(func=cmd_compare)
    e = sub.add_parser("evaluate", help="your own agent on the benchmark's protocol, "
                                        "beside the shipped agents")
    e.add_argument("--agent", metavar="MODULE:FACTORY", default=None,
                   help="factory(env, seed) -> agent with act(obs, info) and reset(): "
                        "module:name (importable) or path/to/file.py:name")
    e.add_argument("--model", metavar="PATH.zip", default=None,
                   help="instead of --agent: a model zip trained as the comparators are "
                        "(nbt-bench train, or RL Zoo with baselines/zoo's files), loaded "
                        "as weights only; needs --algo")
    e.add_argument("--algo", choices=[a for a in LOADABLE if a not in CONTINUOUS_LEARNED],
                   default=None,
                   help="the algorithm of --model (the comparators', or A2C, TRPO, QR-DQN "
                        "on BeliefFeatures)")
    e.add_argument("--name", default="yours", help="the agent's label in the tables")
    e.add_argument("--tasks", nargs="+", type=_env_id, default=None,
                   help="a subset of the benchmark's tasks (default all)")
    e.add_argument("--episodes", type=_positive_int, default=30,
                   help="episodes per task (default 30, the protocol's)")
    e.add_argument("--seed", type=_seed, default=0,
                   help="seed of the first episode (default 0, the protocol's)")
    e.add_argument("--out", default="results/evaluate",
                   help="output folder (default results/evaluate)")
    e.add_argument("--record", metavar="PATH.md", default=None,
                   help="also write the tables as a Markdown record (command, commit, "
                        "machine, versions) to PATH.md")
    e.set_defaults(func=cmd_evaluate)
    d = sub.add_parser("diagnose", help="does the belief's measurement model keep the truth?")
    d.add_argument("what", choices=["tactile", "truth", "motion", "calibration", "physics"],
                   help="tactile: share of simulated real contacts whose true cell's tactile "
                        "factor is at its floor; truth: share of NBT episodes whose true cell "
                        "ends in the posterior's far tail; motion: how far each touch moves "
                        "the object, NBT and random touches; calibration: the information "
                        "NBT's touches were promised (each IG it offers) against what the "
                        "update delivered; physics: the fast touch against the fully "
                        "stepped one (stop step, contact, object motion)")
    d.add_argument("-n", type=_positive_int, default=None,
                   help="touches per task (tactile, default 400; physics, 1000) or "
                        "episodes (truth, 50; motion, 30 per agent; calibration, 50 per "
                        "IG)")
    d.add_argument("--seed", type=_seed, default=0, help="seed of the touches and episodes")
    d.add_argument("--json", help="also write the table as JSON to this path")
    d.add_argument("--record", metavar="PATH.md", default=None,
                   help="also write the table as a Markdown record (command, commit, machine, "
                        "versions) to PATH.md")
    d.add_argument("--out", default=None,
                   help="calibration only: the folder of touches.csv (every touch) and "
                        "reliability.png (default results/calibration)")
    d.set_defaults(func=cmd_diagnose)
    k = sub.add_parser("cache", help="list the precompute's disk cache, or clear it")
    k.add_argument("--clear", action="store_true", help="remove every cached precompute")
    k.set_defaults(func=cmd_cache)
    w = sub.add_parser("sweep", help="learned comparators over seeds x algorithms x tasks: "
                                     "each trained, then evaluated on held-out seeds")
    w.add_argument("--algos", nargs="+", choices=TRAINABLE, default=list(LEARNED),
                   help="algorithms (default: the four discrete ones; sac, tqc, crossq train "
                        "on the continuous touches)")
    w.add_argument("--envs", nargs="+", type=_env_id, default=None,
                   help="tasks (default: every benchmark task)")
    w.add_argument("--seeds", nargs="+", type=_seed, default=[0, 1, 2],
                   help="training seeds (default 0 1 2)")
    w.add_argument("--steps", type=_positive_int, default=None,
                   help="training steps per run (default: each algorithm's shipped budget, "
                        "n_timesteps in baselines/zoo/<algo>.yml)")
    w.add_argument("--episodes", type=_positive_int, default=30,
                   help="evaluation episodes per run (default 30)")
    w.add_argument("--eval-seed", type=_seed, default=0,
                   help="first evaluation seed (default 0: compare's episodes)")
    w.add_argument("--reevaluate", metavar="MODELS", default=None,
                   help="instead of training: run the shipped comparators in MODELS again on "
                        "their seed's recorded evaluation episodes with the env as it is now, "
                        "and write that record and its seeds.csv row anew")
    w.add_argument("--ship", metavar="MODELS", default=None,
                   help="then write the shipped comparators into MODELS: the median seed "
                        "by validation return, every seed's records beside it")
    w.add_argument("--workers", type=_positive_int, default=os.cpu_count() or 1,
                   help="runs side by side (default: every core)")
    w.add_argument("--ray", nargs="?", const="local", default=None, metavar="ADDRESS",
                   help="run as Ray tasks on the cluster at ADDRESS, or on a local Ray of "
                        "--workers CPUs when no address is given (needs the ray extra)")
    w.add_argument("--out", default="results/sweep",
                   help="output folder (default results/sweep): a folder per run, kept as "
                        "each finishes, so the same command run again after an "
                        "interruption runs only what is left")
    w.set_defaults(func=cmd_sweep)
    f = sub.add_parser("figures", help="reproduce the papers' results (PNGs + figures.json)")
    f.add_argument("--out", default="results/figures", help="output folder")
    f.add_argument("--record", metavar="PATH.md", default=None,
                   help="also write the figures' numbers as a Markdown record (command, "
                        "commit, machine, versions) to PATH.md")
    f.set_defaults(func=cmd_figures)
    return parser


def main(argv: list[str] | None = None) -> int:
    import os
    os.environ.setdefault("MUJOCO_GL", "egl")       # headless rendering (before mujoco loads)
    args = build_parser().parse_args(argv)
    args.argv = list(sys.argv[1:] if argv is None else argv)
    previous = _on_sigterm()
    try:
        return args.func(args)
    except _Terminated:
        _abort_unfinished()
        print("nbt-bench: terminated (no results written)", file=sys.stderr)
        return 143
    except ValueError as err:
        print(f"nbt-bench: error: {err}", file=sys.stderr)
        return 2
    except OSError as err:
        print(f"nbt-bench: error: {err}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        _abort_unfinished()
        print("nbt-bench: interrupted (no results written)", file=sys.stderr)
        return 130
    finally:
        if previous is not None:
            import signal
            signal.signal(signal.SIGTERM, previous)


def _abort_unfinished() -> None:
    from baselines.io import abort_unfinished
    abort_unfinished()


class _Terminated(BaseException):
    """SIGTERM (what ``timeout``, ``kill`` and schedulers send), raised where the command
    is, so it unwinds as Ctrl-C does: staged outputs removed, pool workers stopped."""


def _on_sigterm():
    # In the main thread only (signal handlers can be set nowhere else); returns the
    # handler it replaced, or None.
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        return None

    def raise_terminated(signum, frame):
        raise _Terminated()

    return signal.signal(signal.SIGTERM, raise_terminated)


if __name__ == "__main__":
    sys.exit(main())
