"""nbt-bench compare: every agent on every task, files with the documented columns."""

import csv
import json

import numpy as np
import pytest

from baselines.agents import SIMPLE
from baselines.jobs import compare as cmp


def test_compare_writes_the_summary_files_and_plots(tmp_path):
    pytest.importorskip("matplotlib")
    pytest.importorskip("sb3_contrib")
    from baselines.jobs.train import train
    models = tmp_path / "models"
    # One learned comparator, trained a few steps, stands for the shipped ones.
    train("ppo", "nbt_envs/DoorHandle-v0", 200, 0, cmp.model_path("ppo", "nbt_envs/DoorHandle-v0",
                                                                 models).parent, progress=False,
          validation_episodes=1, evaluations=1)
    res = cmp.compare(1, 0, tmp_path / "out", max_touches=2, models=models, log=lambda m: None)
    out = tmp_path / "out"
    for name in ("summary.csv", "summary.json", "episodes.csv", "touches.png", "entropy.png",
                 "success.png"):
        assert (out / name).is_file(), name
    rows = list(csv.DictReader(open(out / "summary.csv")))
    assert list(rows[0]) == list(cmp.SUMMARY_COLUMNS)
    agents = {(r["task"], r["agent"]) for r in rows}
    for task in ("DoorHandle-v0", "Screwdriver-v0", "MugCup-v0", "MugCupYaw-v0"):
        for agent in SIMPLE:
            assert (task, agent) in agents
    assert ("DoorHandle-v0", "ppo") in agents
    assert any("dqn on nbt_envs/DoorHandle-v0" in s for s in res["skipped"])
    data = json.loads((out / "summary.json").read_text())
    assert data["summary"] and data["entropy_bits"]
    assert data["reading"] == "task" and data["nbt_scores"] == {
        "nbt_envs/DoorHandle-v0": "update", "nbt_envs/Screwdriver-v0": "update",
        "nbt_envs/MugCup-v0": "update", "nbt_envs/MugCupYaw-v0": "update"}
    assert "| DoorHandle-v0 | nbt |" in cmp.table(res["summary"])
    # The freshly trained model is of this env revision: not stale.
    assert not res["stale"] and all(r["stale"] == "" for r in rows)
    # The learned comparator's training budget and learning-curve verdict.
    assert (out / "learning_curves.png").is_file()
    train_rows = list(csv.DictReader(open(out / "training.csv")))
    assert list(train_rows[0]) == list(cmp.TRAINING_COLUMNS)
    # PPO finishes its rollout of 256 steps past the cap of 200.
    assert [(r["task"], r["agent"], r["steps"], r["cap"], r["stopped"]) for r in train_rows] \
        == [("DoorHandle-v0", "ppo", "256", "200", "cap")]
    assert train_rows[0]["verdict"] in ("declining", "flat", "still improving", "undecided")
    assert "| DoorHandle-v0 | ppo | 256 (200) |" in cmp.training_table(res["training"])
    # rliable's aggregates: the agents that ran every task (not the door-only ppo).
    agg = list(csv.DictReader(open(out / "aggregate.csv")))
    assert {r["agent"] for r in agg} == set(SIMPLE)
    assert {r["tasks"] for r in agg} == {str(len(cmp.task_ids()))}
    for name in ("aggregate_intervals.png", "aggregate_intervals.pdf", "performance_profile.png"):
        assert (out / name).is_file(), name


def test_shipped_comparators_match_their_documented_training():
    """Every task ships all five comparators, each the median of its training seeds (five
    under the budget rule, three before it) by validation return, trained at this env
    revision on the cap of its RL Zoo file, with every seed's record (validation, plateau
    verdict, evaluation episodes) beside it; a run that stopped before its cap stopped on
    a flat curve, and not before its exploration schedule's end; and the shipped seed's recorded evaluation is what the shipped model
    does now."""
    pytest.importorskip("sb3_contrib")
    import gymnasium as gym

    from baselines.agents.learned import RLAgent
    from baselines.jobs import sweep
    from nbt_envs.envs.metrics import run_episode
    from nbt_envs.envs.task import ENV_REVISION
    for env_id in cmp.task_ids():
        env = gym.make(env_id)
        for algo in cmp.LEARNED:
            folder = cmp.model_path(algo, env_id).parent
            rec = json.loads((folder / "training.json").read_text())
            assert (rec["algo"], rec["env"]) == (algo, env_id)
            assert rec["steps"] == cmp.shipped_steps(algo, env_id)
            assert rec["env_revision"] == ENV_REVISION
            assert rec["env_kwargs"] == {}
            seeds = list(csv.DictReader(open(folder / "seeds.csv")))
            assert sorted(int(r["seed"]) for r in seeds) == list(cmp.shipped_seeds(rec))
            pick = sweep.median_seed(seeds)
            assert [r["seed"] for r in seeds if r["shipped"] == "1"] == [pick["seed"]]
            assert rec["seed"] == int(pick["seed"])
            for r in seeds:
                sub = folder / "seeds" / f"seed{r['seed']}"
                srec = json.loads((sub / "training.json").read_text())
                assert srec["validation"]["best_mean_return"] == float(r["validation_return"])
                if "budget" in srec:
                    stop = srec["budget"]
                    assert stop["reason"] in ("flat", "cap")
                    if stop["reason"] == "flat":
                        assert srec["plateau"]["flat"]
                        assert stop["min_steps"] <= stop["stopped_at"] < srec["steps"]
                        # DQN and QR-DQN ran their whole exploration schedule first.
                        explore = srec["hyperparameters"].get("exploration_fraction", 0)
                        assert stop["stopped_at"] >= explore * srec["steps"]
                assert srec["plateau"] is not None
                eps = list(csv.DictReader(open(sub / "episodes.csv")))
                assert [int(e["seed"]) for e in eps] == list(range(int(r["episodes"])))
            curve = list(csv.DictReader(open(folder / "learning_curve.csv")))
            assert len(curve) == rec["episodes"]
            # The shipped model replays the first episodes of its seed's evaluation.
            agent = RLAgent(env, algo, folder / "model.zip")
            sub = folder / "seeds" / f"seed{rec['seed']}"
            for e in list(csv.DictReader(open(sub / "episodes.csv")))[:2]:
                got = run_episode(env, agent, int(e["seed"]), env_id, algo)
                assert (got.touches, got.success) == (int(e["touches"]), e["success"] == "True")


def _files(out):
    # compare's episodes and summary, without the wall-clock decision times.
    rows = [{k: v for k, v in r.items() if not k.startswith("decision_ms")}
            for r in csv.DictReader(open(out / "episodes.csv"))]
    summary = [r for r in csv.DictReader(open(out / "summary.csv"))
               if not r["metric"].startswith("decision_ms")]
    return rows, summary


@pytest.mark.slow     # 45 s; the pool's results against the serial ones are also checked by
#                       test_the_bar_moves_per_episode_in_every_process_and_the_results_stay
def test_compare_over_two_processes_gives_the_in_process_results(tmp_path):
    # The shipped comparators included: every (task, agent) job in a fresh spawned process
    # against all of them in this one. Everything but the wall-clock decision times agrees.
    # One task, every agent (the other tasks run the same code; tests/test_records.py's
    # slow test reruns compare --quick on all four over every core).
    tasks = ["DoorHandle-v0"]
    got = {}
    for workers in (1, 2):
        out = tmp_path / f"w{workers}"
        cmp.compare(1, 5, out, max_touches=3, log=lambda m: None, workers=workers, tasks=tasks)
        got[workers] = _files(out)
    assert got[1] == got[2]
    shipped = sum(cmp.model_path(a, e).is_file() for e in cmp.task_ids() for a in cmp.LEARNED)
    assert shipped == len(cmp.task_ids()) * len(cmp.LEARNED)
    assert len(got[1][0]) == len(tasks) * (len(SIMPLE) + len(cmp.LEARNED))


@pytest.mark.slow     # 54 s: a local Ray cluster starts and stops
def test_compare_on_a_local_ray_gives_the_in_process_results(tmp_path):
    # issue 14: `compare --quick --ray` equals `compare --quick`, file for file (the
    # decision times, wall clock, aside), on a local Ray of 2 CPUs.
    pytest.importorskip("ray")
    from baselines.cli import main

    quick = ["compare", "--quick", "--episodes", "1", "--max-touches", "2", "--tasks",
             "MugCup-v0"]
    assert main([*quick, "--workers", "1", "--out", str(tmp_path / "here")]) == 0
    assert main([*quick, "--workers", "2", "--ray", "--out", str(tmp_path / "ray")]) == 0
    here, there = _files(tmp_path / "here"), _files(tmp_path / "ray")
    assert here == there and len(here[0]) > 0
    assert (tmp_path / "ray" / "training.csv").read_bytes() == \
        (tmp_path / "here" / "training.csv").read_bytes()
    for name in ("aggregate.csv", "seeds.csv"):
        assert (tmp_path / "ray" / name).read_bytes() == (tmp_path / "here" / name).read_bytes()


def test_a_bad_ray_address_is_a_clear_error(tmp_path):
    pytest.importorskip("ray")
    from baselines.jobs.cluster import ray_session
    with pytest.raises(ValueError, match="non-empty string"):
        with ray_session(""):
            pass


def _sweep_rows(path):
    return [{k: v for k, v in r.items() if k not in ("steps_per_s", "wall_s")}
            for r in csv.DictReader(open(path))]


SWEEP_ARGS = (["ppo"], ["DoorHandle-v0"], [0, 1], 64, 2)


def test_a_sweep_trains_and_evaluates_each_run(tmp_path):
    # issue 14: seeds x algorithms x tasks, each run trained then evaluated.
    pytest.importorskip("sb3_contrib")
    from baselines.jobs import sweep

    rows, args = _sweep_rows, SWEEP_ARGS
    sweep.sweep(*args, tmp_path / "here", workers=1, validation_episodes=1)
    got = rows(tmp_path / "here" / "sweep.csv")
    assert [(r["algo"], r["task"], r["seed"]) for r in got] == \
        [("ppo", "DoorHandle-v0", "0"), ("ppo", "DoorHandle-v0", "1")]
    assert tuple(next(csv.reader(open(tmp_path / "here" / "sweep.csv")))) == sweep.COLUMNS
    for seed in (0, 1):
        folder = tmp_path / "here" / f"ppo-DoorHandle-v0-seed{seed}"
        assert (folder / "model.zip").is_file() and (folder / "training.json").is_file()
        eps = list(csv.DictReader(open(folder / "episodes.csv")))
        assert [int(e["seed"]) for e in eps] == [sweep.EVAL_SEED, sweep.EVAL_SEED + 1]
    for bad, match in ((([], ["DoorHandle-v0"], [0]), "algos must not be empty"),
                       ((["a2c"], ["DoorHandle-v0"], [0]), "'a2c' is not one of"),
                       ((["ppo"], ["DoorHandle-v0"], [0, 0]), "must not repeat"),
                       ((["ppo"], ["DoorHandle-v0"], [-1]), "seeds must be integers")):
        with pytest.raises(ValueError, match=match):
            sweep.sweep(*bad, 64, 1, tmp_path / "bad", validation_episodes=1)


def test_an_interrupted_sweep_goes_on_where_it_stopped(tmp_path, monkeypatch):
    # Each job's folder is written as it finishes; a rerun runs only the jobs whose
    # job.json is missing or of other arguments, and writes the same sweep.csv.
    pytest.importorskip("sb3_contrib")
    from baselines.jobs import sweep

    out = tmp_path / "s"
    sweep.sweep(*SWEEP_ARGS, out, workers=1, validation_episodes=1)
    first = _sweep_rows(out / "sweep.csv")
    (out / "ppo-DoorHandle-v0-seed1" / "job.json").unlink()       # as if killed there
    ran = []
    real = sweep._job
    monkeypatch.setattr(sweep, "_job", lambda *job: ran.append(job) or real(*job))
    sweep.sweep(*SWEEP_ARGS, out, workers=1, validation_episodes=1)
    assert [j[2] for j in ran] == [1]
    assert _sweep_rows(out / "sweep.csv") == first          # the wall-clock columns aside
    ran.clear()
    sweep.sweep(*SWEEP_ARGS, out, workers=1, validation_episodes=2)   # other arguments
    assert [j[2] for j in ran] == [0, 1]


def test_a_sweep_of_a_continuous_learner_evaluates_it_on_the_continuous_touches(tmp_path):
    pytest.importorskip("sb3_contrib")
    from baselines.jobs import sweep
    rows = sweep.sweep(["sac"], ["DoorHandle-v0"], [0], 40, 2, tmp_path, validation_episodes=1)
    assert rows[0]["algo"] == "sac" and rows[0]["episodes"] == 2
    rec = json.loads((tmp_path / "sac-DoorHandle-v0-seed0" / "training.json").read_text())
    assert rec["env_kwargs"] == {"continuous": True}


@pytest.mark.slow
def test_a_sweep_on_ray_gives_the_in_process_rows(tmp_path):
    # The same runs as Ray tasks: the rows equal the in-process ones but for the
    # wall-clock columns (slow: a local Ray; compare's Ray test runs by default).
    pytest.importorskip("sb3_contrib")
    pytest.importorskip("ray")
    from baselines.jobs import sweep

    sweep.sweep(*SWEEP_ARGS, tmp_path / "here", workers=1, validation_episodes=1)
    sweep.sweep(*SWEEP_ARGS, tmp_path / "ray", workers=2, ray="local", validation_episodes=1)
    assert _sweep_rows(tmp_path / "ray" / "sweep.csv") == \
        _sweep_rows(tmp_path / "here" / "sweep.csv")


def test_compare_without_reaiming_runs_the_env_with_reaim_false(tmp_path):
    import gymnasium as gym

    from baselines.agents.nbt import NBTAgent
    from nbt_envs.envs.metrics import run_episode

    # NBT on the stop alone: what is tested is the un-aimed env, not the IG (and the
    # sampled one would cost 20 s here).
    res = cmp.compare(2, 3, tmp_path / "out", max_touches=3, agents=["nbt"],
                      tasks=["Screwdriver-v0"], reaim=False, log=lambda m: None,
                      reading="contact")
    data = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert data["reaim"] is False
    got = list(csv.DictReader(open(tmp_path / "out" / "episodes.csv")))
    env = gym.make("nbt_envs/Screwdriver-v0", reaim=False, max_touches=3)
    assert env.unwrapped.inference.reaims is False
    agent = NBTAgent(env, seed=3, reading="contact")
    for row, seed in zip(got, (3, 4), strict=True):
        ep = run_episode(env, agent, seed)
        assert int(row["touches"]) == ep.touches
        assert float(row["error_mm"]) == pytest.approx(ep.error_mm, rel=1e-12)
    assert res["summary"][0]["agent"] == "nbt"
    with pytest.raises(ValueError, match="re-aimed candidates"):
        cmp.compare(1, 0, tmp_path / "x", agents=["ppo"], reaim=False)
    with pytest.raises(TypeError, match="reaim must be True or False"):
        cmp.compare(1, 0, tmp_path / "x", agents=["nbt"], reaim="no")


def test_the_bar_moves_per_episode_in_every_process_and_the_results_stay():
    # issue 28, item 3: the workers report each episode as it ends, not each job.
    from baselines.agents import run_job
    from baselines.jobs.cluster import map_jobs
    jobs = [("nbt_envs/DoorHandle-v0", "random", None, 3, 0, 2, None, "task"),
            ("nbt_envs/DoorHandle-v0", "scripted", None, 3, 5, 2, None, "task")]
    serial = [run_job(*job) for job in jobs]
    for workers in (1, 2):
        seen = []
        got = map_jobs(run_job, jobs, workers, progress=seen.append, step=3, ticks=True)
        assert seen == [1] * 6, (workers, seen)
        def rows(results):                 # the decision times aside
            return [[{k: v for k, v in e.row().items() if k != "decision_ms_mean"}
                     for e in eps] for eps in results]
        assert rows(got) == rows(serial)
    seen = []
    map_jobs(run_job, jobs, 1, progress=seen.append, step=3)       # a job at a time
    assert seen == [3, 3]


def test_compare_says_what_it_will_do_before_it_starts(tmp_path, capsys, monkeypatch):
    # issue 28, item 3: the plan, the tasks whose precompute comes first, the reference
    # run's time; then the table.
    from baselines.cli import main
    from baselines.jobs.evaluate import protocol
    monkeypatch.setenv("NBT_ENVS_CACHE", str(tmp_path / "cache"))
    from nbt_envs.model import precompute
    precompute.clear_tables()
    try:
        assert main(["compare", "--quick", "--agents", "random", "scripted", "--tasks",
                     "DoorHandle-v0", "--workers", "1", "--out", str(tmp_path / "a")]) == 0
        first = capsys.readouterr().out
        assert first.startswith("compare: 2 agents x 1 task x 3 episodes = 6 episodes, on 1 "
                                "process; first the precompute of DoorHandle-v0, not in the "
                                "disk cache")
        assert first.index("compare: ") < first.index("| DoorHandle-v0 | random |")
        if protocol().get("wall_s"):
            assert "The compare record's run" in first
        assert main(["compare", "--quick", "--agents", "random", "--tasks", "DoorHandle-v0",
                     "--workers", "1", "--out", str(tmp_path / "b")]) == 0
        assert "first the precompute" not in capsys.readouterr().out.split("\n")[0]  # cached
    finally:
        precompute.clear_tables()


@pytest.mark.parametrize("env_id", ["nbt_envs/DoorHandle-v0", "nbt_envs/MugCup-v0"])
def test_shipped_continuous_learners_match_their_documented_training(env_id):
    """The continuous learners shipped (SAC, TQC, CrossQ on the door and the mug): the
    median of three training seeds by validation return, on the continuous touches, at
    this env revision, the budget of their RL Zoo files, every seed's record beside it;
    and the shipped seed's recorded evaluation is what the shipped model does now."""
    pytest.importorskip("sb3_contrib")
    import gymnasium as gym

    from baselines.agents.learned import CONTINUOUS_ALGOS, RLAgent
    from baselines.jobs import sweep
    from nbt_envs.envs.metrics import run_episode
    from nbt_envs.envs.task import ENV_REVISION
    env = gym.make(env_id, continuous=True)
    for algo in CONTINUOUS_ALGOS:
        folder = cmp.model_path(algo, env_id).parent
        rec = json.loads((folder / "training.json").read_text())
        assert (rec["algo"], rec["env"], rec["env_kwargs"]) == (algo, env_id,
                                                                {"continuous": True})
        assert rec["steps"] == cmp.shipped_steps(algo, env_id)
        assert rec["env_revision"] == ENV_REVISION
        seeds = list(csv.DictReader(open(folder / "seeds.csv")))
        assert sorted(int(r["seed"]) for r in seeds) == list(cmp.shipped_seeds(rec))
        pick = sweep.median_seed(seeds)
        assert [r["seed"] for r in seeds if r["shipped"] == "1"] == [pick["seed"]]
        assert rec["seed"] == int(pick["seed"])
        eps = list(csv.DictReader(open(folder / "seeds" / f"seed{pick['seed']}" /
                                       "episodes.csv")))
        agent = RLAgent(env, algo, folder / "model.zip")
        # On the CPU that trained them, the recorded episodes come out bit for bit. On
        # another, torch rounds the policy's continuous action differently in its last
        # bits, and a touch of the object amplifies that (seen: 0.003 mm on the door, a
        # touch more on the mug): there, the same policy gives the same outcomes in
        # aggregate (5 episodes: the mean touches within 1, the successes within 1).
        now = [run_episode(env, agent, int(e["seed"]), env_id, algo) for e in eps[:5]]
        same_cpu = all(m.touches == int(e["touches"]) and m.error_mm == float(e["error_mm"])
                       for m, e in zip(now, eps, strict=False))
        if not same_cpu:
            touches = np.mean([m.touches for m in now]) - np.mean(
                [int(e["touches"]) for e in eps[:5]])
            wins = sum(m.success for m in now) - sum(e["success"] == "True" for e in eps[:5])
            assert abs(touches) <= 1.0 and abs(wins) <= 1, (algo, touches, wins)


def test_compare_on_the_continuous_touches_runs_their_agents_and_learners(tmp_path):
    # NBT over the Box, uniform pokes, and a SAC trained here: every one on envs made with
    # continuous=True (a SAC model refuses any other); learners without a model skipped.
    pytest.importorskip("sb3_contrib")
    from baselines.jobs.train import train
    models = tmp_path / "models"
    train("sac", "DoorHandle-v0", 60, 0, models / "sac-DoorHandle-v0", progress=False,
          validation_episodes=1, evaluations=1)
    logged = []
    res = cmp.compare(2, 0, tmp_path / "out", max_touches=2, models=models,
                      agents=["nbt-continuous", "random-continuous", "sac", "tqc"],
                      tasks=["DoorHandle-v0"], continuous=True, log=logged.append)
    assert {r["agent"] for r in res["summary"]} == {"nbt-continuous", "random-continuous",
                                                     "sac"}
    assert {r["agent"] for r in res["training"]} <= {"sac"}
    assert any("tqc on nbt_envs/DoorHandle-v0: no model" in m for m in logged)
    assert all(e.touches <= 2 for e in res["episodes"])
    data = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert data["continuous"] is True
    with pytest.raises(ValueError, match="agents"):
        cmp.compare(1, 0, tmp_path / "x", agents=["ppo"], continuous=True)
    with pytest.raises(ValueError, match="no train, action_set or reaim"):
        cmp.compare(1, 0, tmp_path / "x", continuous=True, action_set="paper")


def test_the_learned_verdict_reads_the_intervals_of_both_counts():
    # By hand: a learner matches NBT when its success interval reaches NBT's lower bound
    # and its touches interval reaches NBT's upper bound; both, not one.
    from baselines.jobs.report import learned_verdict, learned_verdict_table

    def rows(agent, success, touches):
        return [{"task": "T", "agent": agent, "metric": m, "mean": v[0], "ci95_low": v[1],
                 "ci95_high": v[2]} for m, v in (("success", success), ("touches", touches))]

    summary = (rows("nbt", (0.9, 0.8, 1.0), (3.0, 2.5, 3.5))
               + rows("ppo", (0.6, 0.45, 0.75), (3.0, 2.5, 3.5))     # success short
               + rows("dqn", (0.85, 0.7, 1.0), (5.0, 4.0, 6.0))      # touches short
               + rows("recurrent_ppo", (0.8, 0.6, 0.95), (3.8, 3.4, 4.2))   # both within
               + rows("random", (1.0, 1.0, 1.0), (2.0, 2.0, 2.0)))   # not a learner
    (got,) = learned_verdict(summary, ("ppo", "dqn", "recurrent_ppo"))
    assert got["matching"] == "recurrent_ppo"
    assert got["best_learned"] == "dqn"            # the highest success first
    assert (got["success"], got["best_touches_high"]) == (0.9, 6.0)
    assert "| T | 90 [80, 100]% | 3.00 [2.50, 3.50] | dqn |" in learned_verdict_table([got])
    assert learned_verdict(summary, ("a2c",)) == []
    summary = [r for r in summary if r["agent"] != "recurrent_ppo"]
    assert learned_verdict(summary, ("ppo", "dqn"))[0]["matching"] == ""
