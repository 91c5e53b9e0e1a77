"""The measurement model keeps the truth: real contacts the simulator produces are explained
by the true cell (tactile factor above its floor)."""

import json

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
                                        "nbt_envs/MugCup-v0"]
    assert all(0 <= r["at_floor"] <= r["contacts"] for r in rows)
