"""The papers' qualitative results, from the numbers behind nbt-bench figures."""

import numpy as np
import pytest

from baselines.jobs import figures


def test_mug_cup_handle_action_wins_and_moves_the_class():
    r = figures.compute_mug_cup()
    loc = r["localized"]
    assert r["actions"] == ["handle", "side", "top"]
    assert np.argmax(loc["ig_bits"]) == 0                     # Fig. 10d
    assert loc["class_ig_bits"][0] > 0.3
    assert max(loc["class_ig_bits"][1:]) < 0.01
    handle, side, top = (np.array(p) for p in loc["p_cup_null"])
    assert handle[0] == pytest.approx(0.5) and handle[-1] > 0.9  # Fig. 11: P(cup) rises
    np.testing.assert_allclose(side, 0.5, atol=0.01)
    np.testing.assert_allclose(top, 0.5, atol=0.01)


def test_screwdriver_radius_is_found_and_y_z_localized():
    r = figures.compute_screwdriver()
    # Fig. 8d's scale: the prior's summed variance near 1.6e-4 m^2 (std 7.3 mm per axis).
    assert r["trace_cov_mm2"][0] == pytest.approx(3 * figures.SCREWDRIVER_PRIOR_STD_MM ** 2,
                                                  rel=0.02)
    assert len(r["order"]) == 3 and set(r["order"]) <= set(r["actions"])  # NBT's choices
    assert all(r["executed"]) and not any(r["phantom"])
    assert abs(r["radius_mm"] - r["true_radius_mm"]) <= 1.0
    var = np.array(r["variance_mm2"])
    assert var[-1, 1] < 10 and var[-1, 2] < 10                 # y and z localized
    assert r["trace_cov_mm2"][-1] < r["trace_cov_mm2"][0]
    # Fig. 8d over every seed beside the example (which is one of them).
    o = r["over_seeds"]
    assert o["seeds"] == 20 and 0 <= o["phantom_episodes"] < 20
    assert o["trace_cov_mm2_median"][0] == pytest.approx(r["trace_cov_mm2"][0])
    assert len(o["trace_cov_mm2_median"]) == 4
    assert all(a <= b <= c for a, b, c in zip(o["trace_cov_mm2_q25"], o["trace_cov_mm2_median"],
                                              o["trace_cov_mm2_q75"], strict=True))


def test_door_best_actions_follow_the_prior_and_an_episode_reaches_the_threshold():
    r = figures.compute_door()
    assert r["priors"]["diffuse_z"]["paper"]["best"].startswith("top")      # Fig. 7a
    assert r["priors"]["diffuse_y"]["paper"]["best"] == "side"              # Fig. 7b
    dz = np.array(r["priors"]["diffuse_z"]["generated"]["best_direction"])
    dy = np.array(r["priors"]["diffuse_y"]["generated"]["best_direction"])
    assert abs(dz[2]) > 0.9 and abs(dy[1]) > 0.5     # moves along the diffuse axis
    for name, row in r["priors"].items():       # Fig. 7: the posterior after a contact
        assert row["paper"]["contact"], name
        before, after = row["paper"]["trace_cov_mm2"]
        assert after < 0.2 * before, name
    assert set(r["priors"]) == {"diffuse_z", "diffuse_y", "diffuse_zy", "diffuse_z_minus_y"}
    for key in ("episode", "paper_episode"):
        ep = r[key]
        assert ep["terminated"] and ep["trace_cov_mm2"][-1] <= ep["threshold_trace_mm2"]
        assert ep["touches"] <= 4                                           # Fig. 12: 3
    # Fig. 12 with the paper's templates: the side and the tops (the paper's order is the
    # side first; on the whole reading NBT tries the near top first, whose start pose hits
    # the door at seed 0's truth: the move does not start, and the side follows).
    acts = r["paper_episode"]["actions"]
    assert "side" in acts and acts[-1].startswith("top") and len(set(acts)) == len(acts)
    # Fig. 12's distribution: the example is seed 0's episode, the first of the seeds.
    for key, action_set in (("episode", "generated"), ("paper_episode", "paper")):
        o = r["over_seeds"][action_set]
        assert o["seeds"] == list(range(20)) and o["touches"][0] == r[key]["touches"]
        assert 0 < o["resolved"] <= 1
        # Another seed's episode, run on its own, took the touches the distribution says.
        assert o["touches"][7] == figures._door_episode(action_set, 7)["touches"]


def test_figures_command_writes_pngs_and_json(tmp_path):
    pytest.importorskip("matplotlib")
    res = figures.make_figures(tmp_path)
    for name in res["files"]:
        assert (tmp_path / name).stat().st_size > 1000
    # The printed / recorded tables carry the numbers of figures.json.
    tabs = figures.tables(res)
    assert len(tabs) == 7
    mug = res["mug_cup"]["localized"]
    handle = next(line for line in tabs[0][1].splitlines() if "| handle |" in line)
    assert f"| {mug['ig_bits'][0]:.2f} | {mug['class_ig_bits'][0]:.2f} |" in handle
    episode = tabs[5][1].splitlines()[-1]
    assert f"| {res['door']['episode']['touches']} |" in episode
