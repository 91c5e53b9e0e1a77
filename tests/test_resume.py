"""Resumable training and the budget set by the curve (baselines.jobs.resume).

The oracle of a resumed run is the same run left alone: a run killed (SIGKILL, in another
process) after a checkpoint and started again must train the very model, curve and
validation record that an uninterrupted run trains. The oracle of the checkpoints'
placement is SB3 itself: checkpointing must not change what one ``learn`` call trains."""

from __future__ import annotations

import csv
import hashlib
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytest.importorskip("stable_baselines3")
pytest.importorskip("sb3_contrib")

from baselines.jobs import resume
from baselines.jobs import train as training

ROOT = Path(__file__).resolve().parents[1]
RUN = dict(validation_episodes=3, evaluations=4, progress=False)


def _params(algo: str, path: Path) -> str:
    from baselines.agents.learned import algo_class
    model = algo_class(algo).load(path, device="cpu")
    return hashlib.sha256(b"".join(p.detach().numpy().tobytes()
                                   for p in model.policy.parameters())).hexdigest()


def _same_run(algo: str, a: Path, b: Path) -> None:
    assert _params(algo, a / "model.zip") == _params(algo, b / "model.zip")
    for name in ("learning_curve.csv", "evaluations.csv"):
        assert (a / name).read_bytes() == (b / name).read_bytes(), name
    ra, rb = (json.loads((d / "training.json").read_text()) for d in (a, b))
    for k in ("trained_timesteps", "episodes", "validation", "plateau", "hyperparameters"):
        assert ra[k] == rb[k], k


def _killed_after_a_checkpoint(algo: str, steps: int, seed: int, out: Path,
                               signum=signal.SIGKILL) -> int:
    """Start the run in another process, SIGKILL it once it has written a checkpoint and
    before it finishes; the checkpoint's steps."""
    code = ("import sys; from baselines.jobs.train import train; "
            f"train({algo!r}, 'DoorHandle-v0', {steps}, {seed}, sys.argv[1], "
            "validation_episodes=3, evaluations=4, progress=False)")
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen([sys.executable, "-c", code, str(out)], env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + 600
        while not (out / resume.CHECKPOINT).is_file():
            assert proc.poll() is None, proc.stderr.read().decode()[-2000:]
            assert time.monotonic() < deadline, "no checkpoint within 10 minutes"
            time.sleep(0.02)
        proc.send_signal(signum)
        proc.wait()
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert not (out / "training.json").exists(), "the run finished before it was killed"
    import pickle
    with open(out / resume.CHECKPOINT, "rb") as f:
        return pickle.load(f)["timesteps"]


@pytest.mark.parametrize("algo, steps", [
    ("ppo", 1536), ("dqn", 1500), pytest.param("recurrent_ppo", 3000, marks=pytest.mark.slow),
    pytest.param("maskable_ppo", 3000, marks=pytest.mark.slow),
    pytest.param("qrdqn", 3000, marks=pytest.mark.slow),
    pytest.param("sac", 800, marks=pytest.mark.slow)])
def test_a_killed_run_resumed_trains_what_an_uninterrupted_run_trains(algo, steps, tmp_path):
    whole = training.train(algo, "DoorHandle-v0", steps, 5, tmp_path / "whole", **RUN)
    assert not (tmp_path / "whole" / resume.CHECKPOINT).exists()   # cleared when done
    at = _killed_after_a_checkpoint(algo, steps, 5, tmp_path / "cut")
    assert 0 < at < steps
    assert json.loads((tmp_path / "cut" / resume.KEY).read_text())["seed"] == 5
    again = training.train(algo, "DoorHandle-v0", steps, 5, tmp_path / "cut", **RUN)
    assert again["record"]["budget"]["resumed_from"] == at
    assert whole["record"]["budget"]["resumed_from"] is None
    _same_run(algo, tmp_path / "whole", tmp_path / "cut")
    assert not (tmp_path / "cut" / resume.CHECKPOINT).exists()


def test_checkpoints_do_not_change_what_one_learn_call_trains(tmp_path):
    """SB3 alone, one ``learn`` call with the same callbacks' effects (the validation
    callback, seeded as train seeds it) against train(): the same parameters, so the
    checkpoints (taken at every rollout's start here) leave the run as it was."""
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import CallbackList

    res = training.train("ppo", "DoorHandle-v0", 1024, 2, tmp_path / "t", **RUN)
    assert res["record"]["validation"]["every"] == 256
    torch.set_num_threads(1)
    cfg = training.config("ppo", "DoorHandle-v0")
    env = training.make_env("ppo", "DoorHandle-v0")
    env.reset(seed=2)
    env.action_space.seed(2)
    hyper = {k: v for k, v in cfg.items() if k not in ("n_timesteps", "policy", "env_wrapper")}
    model = PPO(cfg["policy"], env, seed=2, verbose=0, device="cpu", **hyper)
    evaluator = training._evaluation_callback("ppo", training.make_env("ppo", "DoorHandle-v0"),
                                              256, 3, tmp_path / "sb3")
    model.learn(1024, callback=CallbackList([evaluator]))
    best = PPO.load(tmp_path / "sb3" / "best_model.zip", device="cpu")
    mine = PPO.load(tmp_path / "t" / "model.zip", device="cpu")
    for p, q in zip(best.policy.parameters(), mine.policy.parameters(), strict=True):
        assert torch.equal(p, q)
    assert evaluator.evaluations_timesteps == [256, 512, 768, 1024]


def test_the_budget_stops_at_the_first_flat_checkpoint(tmp_path, monkeypatch):
    """With the rule replaced by one whose answer is known (flat the third time it is
    asked), the run stops at the third checkpoint from min_steps on, and says so; without
    until_flat it trains its whole budget."""
    judged = []

    def flat(curve, seed):
        judged.append(curve[-1]["timesteps"])
        return len(judged) == 3

    monkeypatch.setattr(training, "_is_flat", flat)
    res = training.train("ppo", "DoorHandle-v0", 4096, 0, tmp_path / "a", min_steps=1024,
                         validation_episodes=2, evaluations=16, progress=False)
    budget = res["record"]["budget"]
    # Checkpoints at every rollout (256 steps): judged from 1,024 on, flat at 1,536.
    assert (budget["reason"], budget["stopped_at"]) == ("flat", 1536)
    assert res["record"]["trained_timesteps"] == 1537       # the step that stopped it
    # The curve recorded is the one the rule judged.
    assert max(c["timesteps"] for c in res["curve"]) <= 1536
    # Asked at 1,024, 1,280 and 1,536 (the curve's last episode ended at or before each).
    assert len(judged) == 3 and judged == sorted(judged) and judged[-1] <= 1536
    with open(tmp_path / "a" / "learning_curve.csv", newline="") as f:
        assert max(int(r["timesteps"]) for r in csv.DictReader(f)) <= 1536
    res = training.train("ppo", "DoorHandle-v0", 1024, 0, tmp_path / "b", until_flat=False,
                         min_steps=0, validation_episodes=2, evaluations=4, progress=False)
    assert res["record"]["budget"]["reason"] == "cap"
    assert res["record"]["trained_timesteps"] == 1024


def test_the_budget_waits_for_the_end_of_an_exploration_schedule(tmp_path, monkeypatch):
    """A rule that says flat at every checkpoint stops PPO at the first one from min_steps
    on, but DQN (epsilon decaying over 30% of the cap, dqn.yml) only from the schedule's
    end, where its epsilon has reached its floor; the record says from where it could."""
    from types import SimpleNamespace

    assert resume.first_check(SimpleNamespace(), 50_000, 200_000) == 50_000
    assert resume.first_check(SimpleNamespace(exploration_fraction=0.3), 50_000,
                              200_000) == 60_000
    assert resume.first_check(SimpleNamespace(exploration_fraction=0.1), 50_000,
                              200_000) == 50_000
    monkeypatch.setattr(training, "_is_flat", lambda curve, seed: True)
    res = training.train("dqn", "DoorHandle-v0", 2000, 0, tmp_path / "dqn", min_steps=0,
                         validation_episodes=2, evaluations=8, progress=False)
    budget = res["record"]["budget"]
    assert (budget["reason"], budget["min_steps"], budget["first_check"]) == ("flat", 0, 600)
    # Checkpoints every 250 steps at DQN's 4-step rollouts: the first from 600 on is 752.
    assert budget["stopped_at"] == 752
    assert res["record"]["trained_timesteps"] == 753
    assert res["record"]["hyperparameters"]["exploration_fraction"] == 0.3


def test_a_checkpoint_of_another_run_is_refused_by_name_unread(tmp_path):
    out = tmp_path / "run"
    _killed_after_a_checkpoint("ppo", 1536, 1, out)
    with pytest.raises(ValueError, match="checkpoint of another run .*seed"):
        training.train("ppo", "DoorHandle-v0", 1536, 2, out, **RUN)
    # Refused by its description alone: the pickle is not read.
    (out / resume.CHECKPOINT).write_bytes(b"not a pickle")
    with pytest.raises(ValueError, match="differs in seed"):
        training.train("ppo", "DoorHandle-v0", 1536, 2, out, **RUN)
    (out / (resume.CHECKPOINT + ".123.tmp")).write_bytes(b"a killed write")
    resume.clear(out)
    assert not [p for p in out.iterdir() if "checkpoint" in p.name]
    with pytest.raises(ValueError, match="until_flat must be True or False"):
        training.train("ppo", "DoorHandle-v0", 300, 0, out, until_flat="yes")
    with pytest.raises(ValueError, match="min_steps must be an integer >= 0, got -1"):
        training.train("ppo", "DoorHandle-v0", 300, 0, out, min_steps=-1)


def test_the_default_validation_count_follows_the_budget():
    assert training.evaluation_count(10_000) == 8             # 1,250 steps apart
    assert training.evaluation_count(200_000) == 40           # 5,000 steps apart
    assert training.evaluation_count(201_000) == 41
    assert training.evaluation_count(4) == 4                  # never more than the steps


def test_the_cli_passes_the_budget_rule(capsys):
    from baselines.cli.parser import build_parser
    parser = build_parser()
    args = parser.parse_args(["train", "--algo", "ppo", "--env", "DoorHandle-v0",
                              "--no-until-flat", "--min-steps", "7"])
    assert (args.until_flat, args.min_steps) == (False, 7)
    args = parser.parse_args(["sweep", "--algos", "ppo"])
    assert (args.until_flat, args.min_steps) == (True, None)
    with pytest.raises(SystemExit):
        parser.parse_args(["sweep", "--min-steps", "-1"])
    assert "--min-steps: must be an integer in [0, " in capsys.readouterr().err
