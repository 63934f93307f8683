"""Smoke and small real-number tests of the variable-stiffness experiments (Rey Sec. 5.4).

The full protocols (20 runs x 100 updates) live in ``experiments/``; here each script runs
with ``--runs 1 --updates 2`` and must write its figures and JSON, the shipped configs must
hold the numbers their comments state, and a few updates of the divergent-field problem on
a short episode must reduce the via-point cost.
"""

from __future__ import annotations

import importlib
import json
from pathlib import Path

import numpy as np
import pytest

from dsrl_drake.core.config import load_yaml
from dsrl_drake.learning.costs import StiffnessCost, TrajectoryBatch, via_distances
from dsrl_drake.plants.point_mass import HalfPlaneSpec, nearest_point_on_polyline
from dsrl_drake.policies.gmr import rollout
from dsrl_drake.runs import build_problem, evaluate, load_config, run_protocol
from dsrl_drake.runs.stiffness_report import (
    CONFIGS,
    demo_divergent_field,
    field_normal_stiffness,
    stiffness_inside_outside,
)

EXPERIMENTS = Path(__file__).resolve().parent.parent / "experiments"
FIG9 = CONFIGS / "fig9_11_divergent_field.yaml"
FIG12 = CONFIGS / "fig12_14_random_disturbance.yaml"
FIG12_ISO = CONFIGS / "fig12_14_random_disturbance_isotropic.yaml"


def _script(monkeypatch, name: str):
    monkeypatch.syspath_prepend(str(EXPERIMENTS))
    return importlib.import_module(name)


def test_fig9_11_script_smoke(tmp_path, monkeypatch):
    mod = _script(monkeypatch, "fig9_11_divergent_field")
    summary = mod.main(["--runs", "1", "--updates", "2", "--out", str(tmp_path)])
    for name in ("fig09_initial_in_field", "fig10_final_trajectories",
                 "fig10_stiffness_profile", "fig10_stiffness_maps", "fig11_learning_curve"):
        assert (tmp_path / f"{name}.png").stat().st_size > 1000, name
    saved = json.loads((tmp_path / "summary.json").read_text())
    assert saved["n_runs"] == 1 and saved["n_updates"] == 2
    for key in ("stiffness_cost_falls", "via_cost_falls", "both_fall"):
        assert isinstance(saved["claims"][key], bool)
    assert len(saved["mean_curve"]["total"]) == 3  # initial + 2 updates
    # the figures come from Drake, which agrees with the numpy backend that trained
    assert saved["figures_from"] == "drake"
    assert saved["drake_vs_numpy"]["x"] < 1e-9
    assert summary["claims"] == saved["claims"]


def test_fig12_14_script_smoke(tmp_path, monkeypatch):
    mod = _script(monkeypatch, "fig12_14_random_disturbance")
    mod.main(["--runs", "1", "--updates", "2", "--out", str(tmp_path)])
    names = ["fig12_initial_trajectories", "fig14a_learning_curve", "fig14b_final_cost_boxplot"]
    for variant in ("diagonal", "isotropic"):
        names += [f"fig13_typical_final_{variant}_trajectories",
                  f"fig13_typical_final_{variant}_stiffness_maps",
                  f"fig13_mean_final_{variant}_stiffness_maps"]
    for name in names:
        assert (tmp_path / f"{name}.png").stat().st_size > 1000, name
    saved = json.loads((tmp_path / "summary.json").read_text())
    claims = saved["claims"]
    for key in ("x2_stiffness_rises_inside", "stiffness_falls_outside",
                "diagonal_lower_final_cost"):
        assert isinstance(claims[key], bool)
    assert claims["x2_stiffness_inside_half_plane_initial"] == pytest.approx(10.0)
    for variant, size in (("diagonal", 2), ("isotropic", 1)):
        v = saved["variants"][variant]
        assert v["stiffness_size"] == size
        assert v["drake_vs_numpy"]["x"] < 1e-9


def test_divergent_field_config_numbers():
    """The ridge, start offset and via-point misses the config's comments state."""
    cfg = load_config(FIG9)
    problem = build_problem(cfg)
    policy = problem.policy
    ridge = np.asarray(load_yaml(FIG9)["scenario"]["point_mass"]["field"]["path"])
    nominal = rollout(policy, np.array([-43.1, -44.4]) - policy.goal, cfg.scenario.dt,
                      cfg.scenario.n_steps) + policy.goal
    _, dist = nearest_point_on_polyline(nominal, ridge)
    assert dist.max() < 0.35  # the ridge is the reference from the nominal start
    start = np.asarray(cfg.scenario.starts[0])
    assert np.linalg.norm(start - ridge[0]) == pytest.approx(2.0)
    via = np.asarray(problem.task.terms[1].points)
    _, d_via = nearest_point_on_polyline(via, nominal)
    assert d_via.max() < 0.1  # the via-points lie on the nominal path ...
    _, d_via = nearest_point_on_polyline(via, ridge)
    assert d_via.max() < 0.25  # ... and next to its polyline (the field's ridge)
    tb, costs = evaluate(problem, policy.theta[None])
    diameter = np.linalg.norm(np.ptp(problem.demos.positions.reshape(-1, 2), axis=0))
    assert np.all(via_distances(tb.x[0, 0], via) >= 0.1 * diameter)
    np.testing.assert_allclose(tb.stiffness[0, 0], 20.0)


def test_random_disturbance_configs_numbers():
    """Half-plane between the via-points; s0 = 10 visibly cannot hold the path; the
    isotropic cost is the diagonal one on the stiffness applied to both axes."""
    pd = build_problem(load_config(FIG12))
    pi = build_problem(load_config(FIG12_ISO))
    hp = pd.backend.inner.cfg.half_plane
    via = np.asarray(pd.task.terms[1].points)
    inside = (via - pd.policy.goal) @ np.asarray(hp.normal) > hp.offset
    assert inside.tolist() == [False, True]
    tbd, _ = evaluate(pd, pd.policy.theta[None])
    tbi, _ = evaluate(pi, pi.policy.theta[None])
    np.testing.assert_allclose(tbi.x, tbd.x, atol=1e-12)  # s0 = 10 either way
    # disturbed (situation 0) vs undisturbed (1): the end is pushed up by f / s0 = 5 mm
    shift = tbd.x[0, 0, -1] - tbd.x[0, 1, -1]
    assert shift[1] == pytest.approx(hp.force[1] / 10.0, rel=0.05)
    assert via_distances(tbd.x[0, 0], via)[1] > via_distances(tbd.x[0, 1], via)[1] + 4.0
    # Eq. (51)'s 2e-4 ||s|| on the applied 2-D stiffness, for both modes
    s_iso = tbi.stiffness
    expanded = TrajectoryBatch(x=tbi.x, dt=tbi.dt, stiffness=np.repeat(s_iso, 2, axis=-1))
    np.testing.assert_allclose(pi.task.cost(tbi).per_step["stiffness"],
                               StiffnessCost(2e-4)(expanded).mean(-2), rtol=1e-10)
    np.testing.assert_allclose(pi.task.cost(tbi).per_step["stiffness"],
                               pd.task.cost(tbd).per_step["stiffness"], rtol=1e-10)


def test_divergent_field_reduces_via_cost():
    """A few PI^BB updates on a short (3 s) episode: both runs cut the via-point cost."""
    res = run_protocol(FIG9, 2, n_updates=6, seed=3, overrides={"scenario": {"n_steps": 300}})
    via = res.curve("via/noiseless")
    final = np.asarray(res.final_costs["via"])
    assert np.all(via[:, 0] > 5.0)
    assert np.all(final < 0.5 * via[:, 0]), (via[:, 0], final)


def test_stiffness_measures_by_hand():
    # stiffness against the field: n^T diag(s) n, n from the ridge to the point
    path = np.array([[0.0, 0.0], [10.0, 0.0]])
    x = np.array([[[5.0, 2.0], [5.0, -3.0], [5.0, 0.0]]])  # (1, T+1=3, 2)
    s = np.array([[[4.0, 9.0], [4.0, 9.0]]])
    np.testing.assert_allclose(field_normal_stiffness(x, s, path), [[9.0, 9.0]])
    x2 = np.array([[[12.0, 0.0], [5.0, 0.0], [5.0, 0.0]]])  # beyond the end: n = +x1
    np.testing.assert_allclose(field_normal_stiffness(x2, s, path)[0, 0], 4.0)
    assert np.isnan(field_normal_stiffness(x2, s, path)[0, 1])  # on the ridge
    # inside / outside the half-plane x1 > 0: step i's stiffness at x_{i-1}
    tb = TrajectoryBatch(x=np.array([[[[-1.0, 0], [1.0, 0], [2.0, 0]]]]), dt=0.1,
                         stiffness=np.array([[[[1.0, 2.0], [3.0, 4.0]]]]))
    io = stiffness_inside_outside(tb, HalfPlaneSpec((0.0, 1.0), (1.0, 0.0), 0.0))
    np.testing.assert_allclose(io["outside"][0, 0], [1.0, 2.0])
    np.testing.assert_allclose(io["inside"][0, 0], [3.0, 4.0])
    np.testing.assert_allclose(io["fraction_inside"], [[0.5]])


def test_demo_divergent_field(tmp_path):
    paths = demo_divergent_field(tmp_path, seed=1, n_runs=1, n_updates=2, drake=False)
    assert all(p.is_file() for p in paths)
    assert paths[-1].name == "summary.json"
    assert json.loads(paths[-1].read_text())["n_updates"] == 2
