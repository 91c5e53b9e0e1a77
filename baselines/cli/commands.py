"""The ``nbt-bench`` subcommands' handlers, ``cmd_<subcommand>(args) -> exit code``: each
checks its arguments, runs its job (:mod:`baselines.jobs`) into a staged output folder and
prints what it did. Bad arguments raise ``ValueError``, which ``main`` turns into a
one-line message."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from baselines.agents import COMPARED, CONTINUOUS
from baselines.agents.learned import LOADABLE
from baselines.cli import columns
from baselines.cli.options import reading
from baselines.cli.report import check_record, progress, report, write_record
from baselines.io import StagedOutput, check_writable_file
from baselines.tables import machine, table


def cmd_cache(args) -> int:
    """List the precompute's disk cache (where, what, how much of the cap), or clear it."""
    import datetime

    from nbt_envs.model import _cache

    where = _cache.cache_dir()
    if where is None:
        print("the disk cache is off (NBT_ENVS_CACHE=off)")
        return 0
    if args.clear:
        rows = _cache.clear(where)
        print(f"removed {len(rows)} files ({sum(r['mb'] for r in rows):.0f} MB) from {where}")
        return 0
    rows = _cache.contents(where)
    cap_text = _cache.describe_cap()
    for r in rows:
        r["modified"] = datetime.datetime.fromtimestamp(r["modified"]).strftime("%Y-%m-%d %H:%M")
    if rows:
        print(table(rows, columns.CACHE))
    print(f"{where}: {len(rows)} files, {sum(r['mb'] for r in rows):.0f} MB ({cap_text}; "
          "NBT_ENVS_CACHE_MAX_MB sets it, the least recently used go first)")
    return 0


def cmd_bench(args) -> int:
    from baselines.jobs import bench
    from nbt_envs.envs import task

    check_record(args)
    if args.json:
        check_writable_file(args.json)
    if args.what == "touch":
        bar, tick = progress(args.touches * 4, "touches")
        rows = bench.bench_touch(args.touches, args.seed, progress=tick)
        bar.close()
    elif args.what == "envs":
        # Each task's discrete steps, then as many continuous ones.
        bar, tick = progress(2 * args.touches * len(task.benchmark_tasks()), "steps")
        rows = bench.bench_envs(args.touches, args.seed, progress=tick)
        bar.close()
    elif args.what == "decide":
        bar, tick = progress(len(task.benchmark_tasks()), "decide", unit="task")
        rows = bench.bench_decide(seed=args.seed, progress=tick)
        bar.close()
    else:
        rows = bench.bench_scenes()
    cols = columns.BENCH.get(args.what, columns.BENCH["scenes"])
    goals = bench.against_targets(args.what, rows)
    extra = [("Against the speed targets (baselines.jobs.bench.TARGETS):",
              table(goals, columns.TARGETS))] if goals else []
    return report(rows, cols, args.json, args, extra)


def cmd_train(args) -> int:
    from baselines.jobs import resume
    from baselines.jobs.train import train

    out = StagedOutput(args.out or f"results/train-{args.algo}-{args.env.split('/')[1]}")
    rule = _budget_rule(args)
    # Beside the staged folder, so that a killed run's checkpoint survives it.
    checkpoints = out.target.with_name(out.target.name + ".checkpoint")
    with out as folder:
        if args.ray is None:
            res = train(args.algo, args.env, args.steps, args.seed, folder,
                        checkpoints=checkpoints, keep_checkpoint=True,
                        action_set=args.action_set, **rule)
        else:
            from baselines.jobs.train import train_on_ray
            res = train_on_ray(args.ray, args.algo, args.env, args.steps, args.seed, folder,
                               action_set=args.action_set, **rule)
    resume.clear(checkpoints)                  # only now: the results are in place
    curve = res["curve"]
    budget = res["record"]["budget"]
    print(f"trained {res['record']['trained_timesteps']} steps (cap "
          f"{res['record']['steps']}): "
          + ("stopped on a flat curve" if budget["reason"] == "flat" else "the cap"))
    if curve:
        tail = curve[-max(1, len(curve) // 10):]
        print(f"{args.algo} on {args.env}: {len(curve)} episodes in "
              f"{res['record']['trained_timesteps']} steps; last "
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


def _budget_rule(args) -> dict:
    """``train``'s keywords of the budget rule from --until-flat / --min-steps."""
    rule = {"until_flat": args.until_flat}
    if args.min_steps is not None:
        rule["min_steps"] = args.min_steps
    return rule


def cmd_run(args) -> int:
    from baselines.jobs import run

    staged = StagedOutput(args.out or f"results/run-{args.env.split('/')[1]}-{args.agent}")
    with staged as out:
        run.run(args.env, args.agent, args.episodes, args.seed, out,
                action_set=args.action_set, max_touches=args.max_touches,
                reaim=not args.no_reaim, path_share=args.path_share,
                continuous=args.continuous, video=args.video, model=args.model,
                trusted=args.trust_model, reading=reading(args))
    print(f"wrote {staged.target / 'episodes.csv'} and {staged.target / 'summary.json'}")
    return 0


def cmd_figures(args) -> int:
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        raise ValueError("figures need matplotlib: pip install \".[plots]\"") from None
    from tqdm import tqdm

    from baselines.jobs.figures import make_figures, tables

    check_record(args)
    staged = StagedOutput(args.out)
    with staged as folder, tqdm(total=3, desc="figures", unit="figure", leave=False) as bar:
        res = make_figures(folder, progress=bar.update)
    tabs = tables(res)
    for k, (caption, text) in enumerate(tabs):
        print(("\n" if k else "") + caption + "\n" + text)
    if args.record:
        write_record(args, tabs)
    print(f"wrote {', '.join(res['files'])} into {args.out}")
    return 0


def cmd_compare(args) -> int:
    from tqdm import tqdm

    from baselines.jobs import compare as cmp
    from baselines.jobs import plan

    check_record(args)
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
    print(plan.plan(agents, tasks, episodes, args.workers, args.action_set, args.ray,
                    args.continuous), flush=True)
    started = time.perf_counter()
    staged = StagedOutput(args.out)
    with staged as folder, tqdm(total=total, desc="compare", unit="episode", leave=False) as bar:
        res = cmp.compare(episodes, args.seed, folder, train=args.train,
                          train_steps=args.train_steps, max_touches=max_touches,
                          progress=bar.update, log=lambda m: tqdm.write(m),
                          workers=args.workers, ray=args.ray, agents=agents, tasks=tasks,
                          action_set=args.action_set, reading=reading(args),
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
    if res["verdict"]:
        tables.append(("Does a learned agent match NBT? A learner matches when its 95% "
                       "intervals reach NBT's on both success and mean touches "
                       "(verdict.csv):", cmp.learned_verdict_table(res["verdict"])))
    _print_tables(tables, args)
    if args.reference:
        files = plan.write_reference(
            args.reference, {**res, "tasks": tasks, "episodes_n": episodes,
                             "wall_s": round(time.perf_counter() - started, 1)},
            args.seed, args.workers, "nbt-bench " + " ".join(args.argv))
        print("wrote the reference " + ", ".join(str(f) for f in files))
    print(f"wrote {', '.join(res['files'])} into {args.out}")
    return 0


def _print_tables(tables: list[tuple[str, str]], args) -> None:
    # compare's and evaluate's tables, the machine, and the record if asked.
    for i, (caption, text) in enumerate(tables):
        print(("\n" if i else "") + (caption + "\n" if caption else "") + text)
    print(f"machine: {machine()}")
    if args.record:
        write_record(args, tables)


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
        ("--reading / --whole-reading", reading(args) != "task")) if bad]
    if off:
        raise ValueError(f"--reference records the protocol's run (every agent and task, "
                         f"{PROTOCOL_EPISODES} episodes from seed {PROTOCOL_SEED}, the "
                         f"defaults): leave out {', '.join(off)}")


def cmd_evaluate(args) -> int:
    from tqdm import tqdm

    from baselines.jobs import compare as cmp
    from baselines.jobs import evaluate as ev

    check_record(args)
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
    _print_tables(tables, args)
    print(f"wrote {', '.join(res['files'])} into {args.out}")
    return 0


def cmd_sweep(args) -> int:
    from baselines.jobs import sweep
    from nbt_envs.envs import task

    envs = args.envs or [t.id for t in task.benchmark_tasks()]
    if args.reevaluate:
        bar, tick = progress(len(args.algos) * len(envs), "reevaluate", unit="model")
        from baselines.jobs.compare import reevaluate_shipped
        rows = reevaluate_shipped(args.reevaluate, envs, args.algos, progress=tick)
        bar.close()
        print(f"re-recorded the evaluation of {len(rows)} shipped models in {args.reevaluate}")
        return 0
    n = len(args.algos) * len(envs) * len(args.seeds)
    bar, tick = progress(n, "sweep", unit="run")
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
                       eval_seed=args.eval_seed, **_budget_rule(args))
    bar.close()
    if args.ship:
        shipped = sweep.ship(args.out, args.ship)
        print(f"shipped {len(shipped)} models (median seed by validation) into {args.ship}")
    print(table(rows, columns.SWEEP))
    print(f"machine: {machine()}")
    print(f"wrote sweep.csv, sweep.json and one folder per run into {args.out}")
    return 0


def cmd_diagnose(args) -> int:
    from baselines.jobs import diagnose

    check_record(args)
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
    bar, tick = progress(per_task * len(diagnose.task.benchmark_tasks()), desc,
                         unit=desc[:-1])
    if staged is not None:
        with staged as folder:
            rows = diagnose.diagnose(args.what, n, args.seed, progress=tick, out=folder)
    else:
        rows = diagnose.diagnose(args.what, n, args.seed, progress=tick)
    bar.close()
    if staged is not None:
        print(f"wrote touches.csv and reliability.png into {staged.target}")
    return report(rows, columns.diagnose(args.what), args.json, args)
