"""The measurement model keeps the truth: real contacts the simulator produces are explained
by the true cell (tactile factor above its floor)."""

import json

import gymnasium as gym
import numpy as np
import pytest

from baselines.jobs import diagnose


@pytest.mark.parametrize("env_id, touches", [("nbt_envs/MugCup-v0", 80),
                                              ("nbt_envs/DoorHandle-v0", 60)])
def test_real_contacts_are_explained_by_the_true_cell(env_id, touches):
    r = diagnose.tactile_floor_share(env_id, touches, seed=3)
    assert r["contacts"] >= touches // 2
    # About 1% at the floor (README); the nearest face's normal alone put 16% (door) and
    # 29% (mug) there. Binomial: P(more than 5 of ~80 | 1.5%) < 1%.
    assert r["at_floor"] <= 5, r


def test_diagnose_prints_a_table_and_writes_json(tmp_path, capsys):
    from baselines.cli import main
    out = tmp_path / "d.json"
    assert main(["diagnose", "tactile", "-n", "8", "--json", str(out)]) == 0
    assert "true cell at the floor" in capsys.readouterr().out
    rows = json.loads(out.read_text())["rows"]
    assert [r["env"] for r in rows] == ["nbt_envs/DoorHandle-v0", "nbt_envs/Screwdriver-v0",
                                        "nbt_envs/MugCup-v0", "nbt_envs/MugCupYaw-v0"]
    assert all(0 <= r["at_floor"] <= r["contacts"] for r in rows)


def test_touches_barely_move_the_screwdriver():
    # DESIGN.md: a touch moves a free object by at most 1 mm. Measured (README, nbt-bench
    # diagnose motion): under 0.6% of random touches exceed it. Binomial, ~80 random
    # touches: P(more than 3 over | 0.6%) < 0.2%.
    # NBT on the stop alone: the physics is tested, not the IG (the sampled one: 45 s more).
    nbt, rand = diagnose.touch_motion("nbt_envs/Screwdriver-v0", episodes=8, seed=5,
                                      reading="contact")
    assert (nbt["agent"], rand["agent"]) == ("nbt", "random")
    assert rand["touches"] >= 60 and nbt["touches"] >= 8
    assert rand["over_limit"] <= 3, rand
    assert nbt["over_limit"] <= 1, nbt
    assert rand["median_mm"] < 0.1                   # most touches do not move it at all


def test_calibration_rows_are_the_agents_promise_and_the_envs_kl():
    """Replayed by hand: the first touch of an episode starts from the belief the agent
    scored (no diffusion yet), so its prediction is the agent's own score and its delivery
    the env's KL; later touches start from the diffused belief, which only Eq. 1 moves."""
    import copy

    from baselines.agents.nbt import NBTAgent
    from baselines.jobs import calibration
    from nbt_envs.model.information import reading_likelihood

    rows = calibration.touches_of("nbt_envs/MugCup-v0", "whole", episodes=2, seed=4)
    env = gym.make("nbt_envs/MugCup-v0")
    agent = NBTAgent(env, tactile=True)
    got = []
    for seed in (4, 5):
        obs, info = env.reset(seed=seed)
        done = False
        while not done:
            a = agent.act(obs, info)
            base = env.unwrapped
            pm = base.belief.model_probabilities()
            score = agent.scores()[a]
            before = base.belief.probs.reshape(-1).copy()
            aimed = copy.copy(base.inference)            # the aim the touch is made at
            obs, _, term, trunc, info = env.step(a)
            done = term or trunc
            if info["action_valid"]:
                after = base.belief.model_probabilities()
                kl = float(np.sum(after * np.log2(after / pm)))
                # The stop alone, by the definition (the first touch: no diffusion).
                z = base.last_reading
                lik = reading_likelihood(aimed, a, z.stop_index if z.stopped else
                                         aimed.candidates[a].T, None)
                post = before * lik / (before @ lik)
                on = post > 0
                stop = float(np.sum(post[on] * np.log2(post[on] / before[on])))
                got.append((seed, a, score, info["ig_bits"], kl, stop))
    assert [(r["seed"], r["action"]) for r in rows] == [g[:2] for g in got]
    for r, (_, _, score, ig, kl, stop) in zip(rows, got, strict=True):
        assert r["delivered"] == ig
        assert r["predicted_whole"] == r["predicted"] and r["predicted_update_se"] > 0
        if r["touch"] == 0:
            assert r["delivered_stop"] == pytest.approx(stop, rel=1e-9, abs=1e-12)
        assert r["delivered_model"] == pytest.approx(kl, abs=1e-9)
        if r["touch"] == 0:
            assert r["predicted"] == pytest.approx(score, rel=1e-12)
        else:
            assert r["predicted"] == pytest.approx(score, rel=0.05, abs=0.02)
        assert 0 <= r["predicted_model"] <= r["predicted"] + 1e-9


def test_calibration_summary_is_the_ratio_of_the_means():
    from baselines.jobs import calibration

    rows = [{"seed": s, "predicted": p, "delivered": d}
            for s, p, d in [(0, 1.0, 0.5), (0, 2.0, 2.5), (1, 1.0, 0.0), (2, 4.0, 5.0),
                            (3, 0.001, 3.0)]]
    out = calibration.summarize(rows, "e", "whole")
    assert out["touches"] == 5 and out["episodes"] == 4
    assert out["ratio"] == pytest.approx(11.0 / 8.001)
    assert 0 <= out["ratio_lo"] <= out["ratio_hi"] < np.inf
    # The touch promised under MIN_PREDICTED is left out of the per-touch median only.
    assert out["median_ratio"] == pytest.approx(np.median([0.5, 1.25, 0.0, 1.25]))
    assert out["model_ratio"] is None               # no model part in these rows


def test_calibration_writes_touches_and_the_reliability_plot(tmp_path, capsys):
    from baselines.cli import main
    from baselines.jobs import calibration
    out = tmp_path / "cal"
    rows = calibration.calibration(1, out=out, env_ids=["DoorHandle-v0", "MugCup-v0"])
    assert [(r["env"], r["ig"]) for r in rows] == [
        (e, k) for e in ("nbt_envs/DoorHandle-v0", "nbt_envs/MugCup-v0")
        for k in ("contact", "whole", "update")]
    lines = (out / "touches.csv").read_text().splitlines()
    assert len(lines) == 1 + sum(r["touches"] for r in rows)
    assert (out / "reliability.png").stat().st_size > 1000
    assert rows[0]["ratio_lo"] is None              # one episode: no interval
    assert rows[0]["model_ratio"] is None and rows[3]["model_ratio"] is not None
    assert main(["diagnose", "truth", "-n", "1", "--out", str(out)]) == 2
    assert "--out is for diagnose calibration" in capsys.readouterr().err
    with pytest.raises(ValueError, match="what must be one of"):
        diagnose.diagnose("bounds", 1)
    with pytest.raises(ValueError, match="episodes must be an integer"):
        calibration.touches_of("nbt_envs/DoorHandle-v0", "whole", episodes=0)
    with pytest.raises(ValueError, match="unknown task"):
        calibration.calibration(1, env_ids=["Door-v9"])


@pytest.mark.slow
def test_diagnose_calibration_prints_its_table(tmp_path, capsys):
    from baselines.cli import main
    assert main(["diagnose", "calibration", "-n", "1", "--out", str(tmp_path / "cal"),
                 "--json", str(tmp_path / "c.json")]) == 0
    assert "delivered / predicted" in capsys.readouterr().out
    rows = json.loads((tmp_path / "c.json").read_text())["rows"]
    assert len(rows) == 12 and (tmp_path / "cal" / "touches.csv").is_file()
