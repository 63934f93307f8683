"""Smoke runs of the Rey Sec. 3-4 experiment scripts (--runs 1 --updates 2)."""

import json

import pytest
from support.experiments import EXP, load_experiment


def load(name):
    return load_experiment(name)


@pytest.mark.parametrize("name, extra, files", [
    ("fig1_gmr_from_demos", [], ["fig1_nshape.png", "fig1_pshape.png"]),
    ("fig2_viapoints", ["--runs", "1", "--updates", "2"],
     ["fig2_nshape_policy.png", "fig2_pshape_learning.png", "fig2_nshape_median_curves.png"]),
    ("fig3_pi2_vs_pibb", ["--runs", "2", "--updates", "2"], ["fig3_range.png",
                                                             "fig3_median.png"]),
    ("fig4_two_starts", ["--runs", "1", "--updates", "2"], ["fig4_policy.png"]),
    ("fig5_noise_maps", ["--samples", "20", "--grid", "8"], ["fig5_noise_maps.png"]),
    ("fig6_8_constrained_reaching", ["--runs", "1", "--updates", "2"],
     ["fig6_scene.png", "fig7_final_policy.png", "fig8_stable_vs_unconstrained.png"]),
])
def test_experiment_smoke(tmp_path, name, extra, files):
    load(name).main(extra + ["--out", str(tmp_path)])
    for f in files + ["summary.json"]:
        assert (tmp_path / f).is_file(), f
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary


def test_fig6_8_min_path_length_matches_config():
    """The subtracted minimal path length in the config is the one of our geometry."""
    from dsrl_drake.core.config import load_yaml
    from dsrl_drake.learning.costs import min_path_length

    cfg = load_yaml(EXP / "configs" / "fig6_8_constrained_reaching.yaml")
    walls = [(w["lower"], w["upper"]) for w in cfg["scenario"]["obstacle"]]
    L = min_path_length(cfg["scenario"]["starts"][0], [0.0, 0.0], walls)
    term = next(t for t in cfg["task"]["terms"] if t["type"] == "path_length")
    assert term["min_length"] == pytest.approx(L, abs=1e-4)


def test_digging_seds_check_smoke(tmp_path):
    """Item 5's check runs (a short SEDS fit) and reports the numbers it rests on."""
    s = load("digging_seds").main(["--out", str(tmp_path), "--max-iter", "30"])
    assert (tmp_path / "digging_seds.png").is_file()
    assert s["seds_conditions_hold"] is True
    # the shipped demonstrations first move away from the goal (the slice-in)
    assert min(s["demo_distance_to_goal"]["rise_m"]) > 0.005
    for fit in s["fits"].values():
        assert 0 < fit["velocity_rmse_m_s"] < 0.05
    assert s["fits"]["em"]["rollout_lowest_x2_m"] < s["bed_surface_minus_goal_x2_m"]
