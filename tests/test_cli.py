"""The nbt-bench command line: benchmarks run and print tables; bad input exits cleanly."""

import json
import subprocess
import sys

import numpy as np
import pytest

from baselines.cli import main


def test_bench_touch_prints_a_table_and_writes_json(tmp_path, capsys):
    out = tmp_path / "touch.json"
    assert main(["bench", "touch", "--touches", "3", "--json", str(out)]) == 0
    text = capsys.readouterr().out
    assert "dynamic / raw mj_step" in text and "fast / dynamic" in text
    assert "door_handle" in text and "machine:" in text
    rows = json.loads(out.read_text())["rows"]
    assert [r["scene"] for r in rows] == ["door_handle", "screwdriver", "mug", "cup"]
    for r in rows:
        assert r["touches_per_s"] > 0 and r["ratio_to_mj_step"] > 0 and r["warnings"] == 0
        assert r["steps_per_touch"] < r["dynamic_steps_per_touch"]


def test_the_benchmarks_are_read_against_their_targets(capsys):
    from baselines.jobs.bench import TARGETS, against_targets
    rows = [{"scene": "door_handle", "touches_per_s": 2500.0},
            {"scene": "mug", "touches_per_s": 500.0}]
    got = against_targets("touch", rows)
    assert [(g["row"], g["target"], g["verdict"]) for g in got] == [
        ("door_handle", 2000.0, "met"), ("mug", 1000.0, "2.0x short")]
    envs = against_targets("envs", [{"env": "nbt_envs/Screwdriver-v0", "step_ms": 12.0,
                                     "precompute_s": 0.5, "gym_steps_per_s": 100.0}])
    assert [(g["metric"], g["verdict"]) for g in envs] == [
        ("step median (ms)", "3.0x short"), ("first env, empty disk cache (s)", "met"),
        ("benchmark_step (steps/s)", "2.0x short")]
    assert against_targets("scenes", [{"composer": "x"}]) == [] and "decide" in TARGETS
    main(["bench", "touch", "--touches", "2"])
    assert "Against the speed targets" in capsys.readouterr().out


@pytest.mark.parametrize("argv, needle", [
    (["bench", "kettle"], "invalid choice: 'kettle'"),
    (["bench", "touch", "--touches", "-3"], "must be a positive integer, got '-3'"),
    (["fly"], "invalid choice: 'fly'"),
    (["run", "--env", "Kettle-v0"], "unknown env 'Kettle-v0'"),
    (["run", "--env", "DoorHandle-v0", "--agent", "genius"], "invalid choice: 'genius'"),
    (["run", "--env", "DoorHandle-v0", "--episodes", "-2"], "must be a positive integer"),
    (["run", "--env", "DoorHandle-v0", "--agent", "ppo", "--model", "/no/such.zip"],
     "does not exist"),
    (["run", "--env", "DoorHandle-v0", "--agent", "ppo", "--action-set", "paper"],
     "needs --model"),
    (["train", "--algo", "a2c", "--env", "DoorHandle-v0"], "invalid choice: 'a2c'"),
    (["run", "--env", "DoorHandle-v0", "--agent", "sac"], "continuous touches: add --continuous"),
    (["run", "--env", "MugCupYaw-v0", "--agent", "sac", "--continuous"],
     "none is shipped for nbt_envs/MugCupYaw-v0"),
    (["compare", "--continuous", "--agents", "ppo"],
     "--agents ppo: --continuous compares nbt-continuous"),
    (["compare", "--agents", "sac"], "--agents sac: choose from nbt, planner"),
    (["run", "--env", "DoorHandle-v0", "--agent", "ppo", "--continuous"],
     "--continuous runs nbt, random or sac, tqc, crossq, not 'ppo'"),
    (["evaluate", "--model", "x.zip", "--algo", "sac"], "invalid choice: 'sac'"),
])
def test_bad_arguments_exit_nonzero_with_one_line(argv, needle):
    proc = subprocess.run([sys.executable, "-m", "baselines.cli", *argv], capture_output=True,
                          text=True)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0], proc.stderr
    assert "Traceback" not in proc.stderr


def test_run_writes_per_episode_rows_and_a_summary(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["run", "--env", "DoorHandle-v0", "--agent", "nbt", "--episodes", "2",
                 "--action-set", "paper", "--seed", "3", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "touches" in text and "95% CI low" in text
    import csv
    rows = list(csv.DictReader(open(out / "episodes.csv")))
    assert len(rows) == 2 and [r["seed"] for r in rows] == ["3", "4"]
    for col in ("touches", "success", "error_mm", "model_correct", "path_length_m",
                "decision_ms_mean", "entropy_bits_final", "ig_bits_mean"):
        assert col in rows[0]
    summary = json.loads((out / "summary.json").read_text())
    metrics = {r["metric"]: r for r in summary["summary"]}
    assert metrics["touches"]["n"] == 2
    assert metrics["touches"]["ci95_low"] <= metrics["touches"]["mean"] <= \
        metrics["touches"]["ci95_high"]


def test_run_uses_the_shipped_model_of_a_learned_agent(tmp_path, capsys):
    pytest.importorskip("sb3_contrib")
    out = tmp_path / "run"
    assert main(["run", "--env", "DoorHandle-v0", "--agent", "dqn", "--episodes", "1",
                 "--out", str(out)]) == 0
    assert "using the shipped model" in capsys.readouterr().out
    assert (out / "summary.json").is_file()


def test_run_records_a_video_of_the_first_episode(tmp_path):
    pytest.importorskip("moviepy")
    out = tmp_path / "run"
    assert main(["run", "--env", "DoorHandle-v0", "--agent", "random", "--episodes", "1",
                 "--action-set", "paper", "--max-touches", "2", "--video", "--out",
                 str(out)]) == 0
    videos = list((out / "video").glob("*.mp4"))
    assert len(videos) == 1 and videos[0].stat().st_size > 1000


def test_run_without_reaiming_keeps_the_prior_aim(tmp_path, capsys):
    runs = {}
    for flag in ([], ["--no-reaim"]):
        out = tmp_path / ("fixed" if flag else "reaimed")
        assert main(["run", "--env", "DoorHandle-v0", "--episodes", "2", "--action-set",
                     "paper", "--seed", "3", "--out", str(out), *flag]) == 0
        runs[bool(flag)] = json.loads((out / "summary.json").read_text())
    assert runs[False]["reaim"] is True and runs[True]["reaim"] is False
    capsys.readouterr()


def test_run_with_the_whole_reading_scores_it(tmp_path, capsys):
    import gymnasium as gym

    from nbt_envs.model.information import InformationGain
    env = gym.make("nbt_envs/MugCup-v0", action_set="paper").unwrapped
    env.reset(seed=2)
    first = {}
    for tactile in (True, False):
        s = InformationGain(env.inference, tactile=tactile).scores(env.belief)
        first[tactile] = int(np.argmax(np.where(env.action_masks(), s, -np.inf)))
    assert first == {True: 0, False: 1}     # the handle on the whole reading, else the side
    # --reading contact and --whole-reading pick (the default, the update, is sampled).
    for flags, ig, tactile in ((["--reading", "contact"], "contact", False),
                               (["--whole-reading"], "whole", True),
                               (["--reading", "whole"], "whole", True)):
        out = tmp_path / f"r{len(flags)}{ig[0]}"
        assert main(["run", "--env", "MugCup-v0", "--episodes", "1", "--action-set", "paper",
                     "--seed", "2", "--max-touches", "1", "--out", str(out), *flags]) == 0
        summary = json.loads((out / "summary.json").read_text())
        assert summary["ig"] == ig
        # The first touch is the argmax of that IG at reset: the env stepped with it by
        # hand delivers the same information.
        twin = gym.make("nbt_envs/MugCup-v0", action_set="paper", max_touches=1)
        twin.reset(seed=2)
        *_, info = twin.step(first[tactile])
        assert summary["per_episode"][0]["ig_bits"] == [info["ig_bits"]]
    assert main(["run", "--env", "MugCup-v0", "--agent", "random", "--episodes", "1",
                 "--whole-reading", "--out", str(tmp_path / "r")]) == 2
    assert "--reading / --whole-reading are for the nbt agent" in capsys.readouterr().err
    with pytest.raises(SystemExit) as stop:
        main(["run", "--env", "MugCup-v0", "--episodes", "1", "--reading", "whole",
              "--whole-reading", "--out", str(tmp_path / "w")])
    assert stop.value.code == 2
    assert "not allowed with argument" in capsys.readouterr().err


@pytest.mark.slow
def test_bench_decide_times_every_decision_on_every_task(tmp_path):
    from baselines.jobs import bench
    rows = bench.bench_decide(repeats=1)
    assert [r["env"].split("/")[1] for r in rows] == ["DoorHandle-v0", "Screwdriver-v0",
                                                      "MugCup-v0", "MugCupYaw-v0"]
    for r in rows:
        for key in ("score_ms", "whole_reading_ms", "planner_ms", "sum_pass_ms",
                    "continuous_prior_ms", "continuous_later_ms", "sampled_prior_ms",
                    "sampled_later_ms"):
            assert r[key] > 0, (r["env"], key)


@pytest.mark.slow
def test_bench_envs_times_the_discrete_and_the_continuous_step_of_every_task():
    from baselines.cli import columns
    from baselines.jobs import bench
    rows = bench.bench_envs(steps=3)
    assert [r["env"].split("/")[1] for r in rows] == ["DoorHandle-v0", "Screwdriver-v0",
                                                      "MugCup-v0", "MugCupYaw-v0"]
    for r in rows:
        assert set(r) == {key for key, _, _ in columns.BENCH["envs"]}, r
        assert r["step_ms"] > 0 and r["continuous_step_ms"] > 0, r
        assert r["continuous_ratio"] == r["continuous_step_ms"] / r["step_ms"]
