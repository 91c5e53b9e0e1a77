"""The measurement model keeps the truth: real contacts the simulator produces are explained
by the true cell (tactile factor above its floor)."""

import json

import gymnasium as gym
import numpy as np
import pytest

from baselines import diagnose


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
    nbt, rand = diagnose.touch_motion("nbt_envs/Screwdriver-v0", episodes=8, seed=5)
    assert (nbt["agent"], rand["agent"]) == ("nbt", "random")
    assert rand["touches"] >= 60 and nbt["touches"] >= 8
    assert rand["over_limit"] <= 3, rand
    assert nbt["over_limit"] <= 1, nbt
    assert rand["median_mm"] < 0.1                   # most touches do not move it at all


def test_the_touch_bound_is_the_bits_to_gather_over_the_best_ig():
    import math

    from baselines import diagnose

    r = diagnose.touch_bound("nbt_envs/DoorHandle-v0", episodes=3, seed=0)
    env = gym.make("nbt_envs/DoorHandle-v0").unwrapped
    cells = int(np.prod(env.inference.shape))
    assert r["prior_bits"] == pytest.approx(math.log2(cells), rel=1e-9)   # uniform prior
    assert 0 < r["end_bits"] < r["prior_bits"]
    assert r["need_bits"] == pytest.approx(r["prior_bits"] - r["end_bits"])
    # The whole reading tells at least what its stop alone tells.
    assert r["whole_ig_bits"] >= r["contact_ig_bits"] > 0
    assert r["bound"] == math.ceil(r["need_bits"] / r["whole_ig_bits"]) >= 1
    assert r["nbt_touches"] >= r["bound"]                                  # NBT obeys it
