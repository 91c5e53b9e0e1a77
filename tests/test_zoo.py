"""The comparators' RL Zoo files: complete, consistent with the code that evaluates the
models, and runnable by RL Zoo itself; the kept checkpoint is the best on validation; the
shipped seed is the median one."""

import csv
import json
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

pytest.importorskip("stable_baselines3")
pytest.importorskip("yaml")

from baselines import zoo
from baselines.agents import learned
from baselines.jobs import sweep
from baselines.jobs import train as training
from nbt_envs.envs import task
from nbt_envs.envs.wrappers import EntropyReward

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("algo", learned.TRAINABLE)
def test_every_task_has_hyperparameters_that_match_the_evaluation_features(algo):
    base = gym.make("nbt_envs/DoorHandle-v0").unwrapped
    for t in task.benchmark_tasks():
        cfg = zoo.hyperparameters(algo, t.id)
        assert cfg["n_timesteps"] >= 1 and cfg["policy"] in ("MlpPolicy", "MlpLstmPolicy")
        reward, feats = cfg["env_wrapper"]
        assert reward == {"nbt_envs.envs.wrappers.EntropyReward": {"touch_cost": training.TOUCH_COST}}
        assert feats.rsplit(".", 1)[1] == type(learned.features(algo, base)).__name__
        env = training.make_env(algo, t.id)
        assert isinstance(env.unwrapped, gym.Env)
        assert env.get_wrapper_attr("touch_cost") == training.TOUCH_COST
        assert any(isinstance(w, EntropyReward) for w in _chain(env))
    with pytest.raises(ValueError, match="unknown algo"):
        zoo.config_path("a2c")


def _chain(env):
    while hasattr(env, "env"):
        yield env
        env = env.env


def test_the_kept_checkpoint_is_the_best_on_the_validation_episodes(tmp_path):
    """Re-evaluated here with SB3's evaluate_policy on the validation seeds, model.zip
    scores the record's best validation return (so it is that checkpoint)."""
    from stable_baselines3 import PPO
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.evaluation import evaluate_policy

    res = training.train("ppo", "DoorHandle-v0", 512, 0, tmp_path, progress=False,
                   validation_episodes=4, evaluations=4)
    rec = res["record"]["validation"]
    with open(tmp_path / "evaluations.csv", newline="") as f:
        evals = list(csv.DictReader(f))
    assert [int(e["timesteps"]) for e in evals] == [128, 256, 384, 512]
    assert rec["best_mean_return"] == max(float(e["mean_return"]) for e in evals)
    model = PPO.load(tmp_path / "model.zip", device="cpu")
    venv = make_vec_env(lambda: training.make_env("ppo", "DoorHandle-v0"), n_envs=1)
    venv.seed(training.VALIDATION_SEED)
    venv.action_space.seed(training.VALIDATION_SEED)
    successes = []

    def on_step(loc, _glob):
        if loc["done"]:                 # the env's is_success on each episode's last step
            successes.append(loc["info"]["is_success"])

    returns, _ = evaluate_policy(model, venv, n_eval_episodes=4, deterministic=True,
                                 return_episode_rewards=True, warn=False, callback=on_step)
    assert round(float(np.mean(returns)), 4) == rec["best_mean_return"]
    assert len(successes) == 4
    assert round(float(np.mean(successes)), 4) == rec["best_success_rate"]
    assert all(0 <= float(e["success_rate"]) <= 1 for e in evals)
    assert json.loads((tmp_path / "training.json").read_text())["config"] == \
        "baselines/zoo/ppo.yml"
    with pytest.raises(ValueError, match="evaluations must be"):
        training.train("ppo", "DoorHandle-v0", 2, 0, tmp_path / "x", evaluations=3)


@pytest.mark.parametrize("module, algo", [
    ("baselines.zoo", "ppo_mask"),
    pytest.param("rl_zoo3.train", "ppo_lstm", marks=pytest.mark.slow),
    pytest.param("rl_zoo3.train", "ppo", marks=pytest.mark.slow),
    pytest.param("rl_zoo3.train", "dqn", marks=pytest.mark.slow),
    pytest.param("rl_zoo3.train", "sac", marks=pytest.mark.slow)])
def test_rl_zoo_trains_from_the_files(tmp_path, module, algo):
    pytest.importorskip("rl_zoo3")
    cmd = [sys.executable, "-m", module, "--algo", algo, "--env", "nbt_envs/DoorHandle-v0",
           "--gym-packages", "nbt_envs", "-conf", str(ROOT / "baselines" / "zoo" / f"{algo}.yml"),
           "-n", "128", "--seed", "0", "--eval-freq", "64", "--eval-episodes", "2",
           "-f", str(tmp_path)]
    if learned.is_continuous(algo):                 # the file's header: the env's keyword
        cmd += ["--env-kwargs", "continuous:True"]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert done.returncode == 0, done.stderr[-2000:]
    assert list(tmp_path.glob(f"{algo}/*/best_model.zip"))


def test_ship_keeps_the_median_seed_and_every_seeds_records(tmp_path):
    swept, models = tmp_path / "sweep", tmp_path / "models"
    rows = []
    for seed, ret in ((0, 5.0), (1, 9.0), (2, 7.0)):
        folder = swept / f"ppo-DoorHandle-v0-seed{seed}"
        folder.mkdir(parents=True)
        (folder / "model.zip").write_bytes(f"model {seed}".encode())
        for name in sweep.SEED_FILES:
            (folder / name).write_text(f"{name} {seed}")
        rows.append({c: "" for c in sweep.COLUMNS} | {"algo": "ppo", "task": "DoorHandle-v0",
                                                      "seed": seed, "validation_return": ret})
    from baselines.io import write_csv
    write_csv(swept / "sweep.csv", rows, sweep.COLUMNS)
    shipped = sweep.ship(swept, models)
    assert [int(r["seed"]) for r in shipped] == [2]
    dest = models / "ppo-DoorHandle-v0"
    assert (dest / "model.zip").read_bytes() == b"model 2"
    for seed in (0, 1, 2):
        assert (dest / "seeds" / f"seed{seed}" / "episodes.csv").read_text() == \
            f"episodes.csv {seed}"
        assert not (dest / "seeds" / f"seed{seed}" / "model.zip").exists()
    with open(dest / "seeds.csv", newline="") as f:
        assert [r["shipped"] for r in csv.DictReader(f)] == ["0", "0", "1"]
    with pytest.raises(ValueError, match="no sweep.csv"):
        sweep.ship(tmp_path / "nothing", models)
