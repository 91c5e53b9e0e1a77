"""The papers' qualitative results, from the numbers behind nbt-bench figures."""

import numpy as np
import pytest

from baselines import figures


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
    assert all(r["executed"])
    assert abs(r["radius_mm"] - r["true_radius_mm"]) <= 1.0
    var = np.array(r["variance_mm2"])
    assert var[-1, 1] < 10 and var[-1, 2] < 10                 # y and z localized
    assert r["trace_cov_mm2"][-1] < r["trace_cov_mm2"][0]


def test_door_best_actions_follow_the_prior_and_an_episode_reaches_the_threshold():
    r = figures.compute_door()
    assert r["priors"]["diffuse_z"]["paper"]["best"].startswith("top")      # Fig. 7a
    assert r["priors"]["diffuse_y"]["paper"]["best"] == "side"              # Fig. 7b
    dz = np.array(r["priors"]["diffuse_z"]["generated"]["best_direction"])
    dy = np.array(r["priors"]["diffuse_y"]["generated"]["best_direction"])
    assert abs(dz[2]) > 0.9 and abs(dy[1]) > 0.5     # moves along the diffuse axis
    ep = r["episode"]
    assert ep["terminated"] and ep["trace_cov_mm2"][-1] <= ep["threshold_trace_mm2"]
    assert ep["touches"] <= 4                                               # Fig. 12: 3


def test_figures_command_writes_pngs_and_json(tmp_path):
    pytest.importorskip("matplotlib")
    res = figures.make_figures(tmp_path)
    for name in res["files"]:
        assert (tmp_path / name).stat().st_size > 1000
