"""Side-by-side comparison (issue 6, item 5): the numpy core, the Drake iiwa adapter,
the experiment's smoke config and its config errors."""

import json

import numpy as np
import pytest
from support.experiments import load_experiment

from dsrl_drake.core.config import ConfigError, load_yaml
from dsrl_drake.learning.costs import Task
from dsrl_drake.plants.comparison import (
    DmpFamily,
    GmrFamily,
    GoalShift,
    Hold,
    Perturbation,
    PlantSpec,
    Push,
    markdown_table,
    simulate_point_mass,
    summarize,
    task_for,
    with_constant_stiffness,
)
from dsrl_drake.plants.point_mass import PointMassConfig, simulate_impedance
from dsrl_drake.policies.dmp import Dmp
from dsrl_drake.policies.gmr import GmrPolicy

K_DS = 1.5            # 1/s: the linear DS v = -K_DS x of the hand-checkable cases
PLANT = PlantSpec(dt=0.01, n_steps=500, mass=0.1, damping=0.1, s_min=1.0, s_max=500.0)
X0 = np.array([-40.0, 20.0])


def linear_ds(k=K_DS, s0=10.0) -> GmrPolicy:
    """One Gaussian with Sigma_x = I, Sigma_vx = -k I: GMR is exactly v = -k x; constant
    isotropic stiffness s0."""
    cov = np.block([[np.eye(2), -k * np.eye(2)], [-k * np.eye(2), (k * k + 1) * np.eye(2)]])
    vel = GmrPolicy(np.ones(1), np.zeros((1, 4)), cov[None], 2)
    return with_constant_stiffness(vel, s0)


def load_script():
    return load_experiment("side_by_side")


def run(family, theta=None, pert=None, plant=PLANT, x0=X0):
    th = family.theta0 if theta is None else theta
    return simulate_point_mass(family, th[None], x0, plant, pert)


# ----------------------------------------------------------------------- core
def test_linear_ds_is_exact():
    pol = linear_ds()
    x = np.array([[3.0, -2.0], [-40.0, 20.0]])
    np.testing.assert_allclose(pol.velocity(x), -K_DS * x, atol=1e-12)
    np.testing.assert_allclose(pol.predict(x)["stiffness"], 10.0, atol=1e-12)


def test_unperturbed_open_loop_gmr_is_simulate_impedance(nshape_demos, nshape_policy):
    pol = with_constant_stiffness(nshape_policy, 10.0)
    x0 = nshape_demos.positions[:, 0].mean(0)
    cfg = PointMassConfig(dt=0.01, n_steps=300)
    ref = simulate_impedance(pol, pol.theta[None], x0[None], cfg)
    tb = run(GmrFamily(pol, [0.0, 0.0], 0.01), plant=PlantSpec(0.01, 300, 0.1, 0.1, 1.0, 500.0),
             x0=x0)
    np.testing.assert_allclose(tb.x, ref.x, atol=1e-12)
    np.testing.assert_allclose(tb.stiffness, ref.stiffness, atol=1e-12)
    np.testing.assert_allclose(tb.extras["x_ref"], ref.extras["x_ref"], atol=1e-12)


def test_hold_keeps_the_point_mass_still():
    fam = GmrFamily(linear_ds(), [0.0, 0.0], 0.01)
    tb = run(fam, pert=Perturbation("hold", hold=Hold(onset=1.0, duration=0.5)))
    x, v = tb.x[0, 0], tb.velocities[0, 0]
    np.testing.assert_array_equal(x[101:151], np.broadcast_to(x[100], (50, 2)))
    np.testing.assert_array_equal(v[101:151], 0.0)
    assert np.linalg.norm(v[152]) > 1.0                 # moving again after the window


def test_closed_loop_recovers_from_a_hold_better_than_open_loop():
    """Held for 0.5 s at x_h: the open-loop reference runs on (x_ref -> x0 exp(-k t)), so at
    release the spring yanks the mass after it; the re-anchored DS just resumes v = -k x_h."""
    hold = Perturbation("hold", hold=Hold(onset=1.0, duration=0.5))
    ol, cl = (run(GmrFamily(linear_ds(), [0.0, 0.0], 0.01, anchor=a), pert=hold)
              for a in (0.0, 1.0))
    after = slice(151, None)
    for tb, factor in ((cl, (0.0, 1.001)), (ol, (1.3, np.inf))):
        bound = K_DS * np.linalg.norm(tb.x[0, 0, 150])   # the DS speed at the release point
        speed = np.linalg.norm(tb.velocities[0, 0, after], axis=-1).max()
        assert factor[0] * bound < speed <= factor[1] * bound
    acc = Task.from_config({"terms": [{"type": "acceleration", "weight": 1.0}]})
    # after the release (the stop at the onset costs both the same)
    a_cl, a_ol = (acc.cost(tb).per_step["acceleration"][0, 152:].sum() for tb in (cl, ol))
    assert a_cl < 0.6 * a_ol
    for tb in (ol, cl):                                 # both still reach the goal
        assert np.linalg.norm(tb.x[0, 0, -1]) < 0.1


def test_closed_loop_after_a_push_flows_straight_to_the_goal():
    """The flow of v = -k x is radial: re-anchored, the pushed mass heads straight for the
    goal from where the push left it; open loop, it first returns to the old reference."""
    push = Perturbation("push", push=Push(force=(0.0, -100.0), onset=1.0, duration=0.3))
    ol, cl = (run(GmrFamily(linear_ds(), [0.0, 0.0], 0.01, anchor=a), pert=push)
              for a in (0.0, 1.0))
    free = run(GmrFamily(linear_ds(), [0.0, 0.0], 0.01))
    for tb in (ol, cl):
        dev = np.linalg.norm(tb.x[0, 0] - free.x[0, 0], axis=-1)
        assert dev.max() > 3.0                          # the push did displace the mass
        assert np.linalg.norm(tb.x[0, 0, -1]) < 0.05

    def angle(tb, ks):                                  # direction seen from the goal
        return np.arctan2(tb.x[0, 0, ks, 1], tb.x[0, 0, ks, 0])

    a0 = np.arctan2(X0[1], X0[0])
    late = slice(200, 400)                              # 0.7-2.7 s after the push
    # open loop: back on the old ray (the reference ran on along it) ...
    assert np.abs(angle(ol, slice(300, 400)) - a0).max() < 0.01
    # ... closed loop: a new ray from where the push left it, kept to the goal
    assert np.abs(angle(cl, late) - a0).min() > 0.1
    assert np.ptp(angle(cl, late)) < 0.01


def test_goal_shift_moves_the_gmr_endpoint_to_the_new_goal():
    shift = np.array([8.0, -8.0])
    pert = Perturbation("goal_shift", goal_shift=GoalShift(offset=tuple(shift), onset=1.5))
    for anchor in (0.0, 1.0):
        fam = GmrFamily(linear_ds(), [0.0, 0.0], 0.01, anchor=anchor)
        assert np.linalg.norm(run(fam).x[0, 0, -1]) < 0.05
        tb = run(fam, pert=pert)
        assert np.linalg.norm(tb.x[0, 0, -1] - shift) < 0.15     # |shift| = 11.3
        np.testing.assert_allclose(tb.extras["goal"][-1], shift)
        # before the shift nothing changed
        np.testing.assert_allclose(tb.x[0, 0, :151], run(fam).x[0, 0, :151])


def _dmp():
    return Dmp.from_minimum_jerk(X0, [0.0, 0.0], 4.0, 0.01, n_basis=8, gains=10.0, k_min=1.0,
                                 k_max=500.0)


def test_dmp_under_a_push_keeps_its_phase():
    fam = DmpFamily(_dmp())
    push = Perturbation("push", push=Push(force=(0.0, -100.0), onset=1.0, duration=0.3))
    plant = PlantSpec(0.01, 400, 0.1, 0.1, 1.0, 500.0)
    free, pushed = run(fam, plant=plant), run(fam, pert=push, plant=plant)
    # the reference and the phase run on, untouched by the push ...
    np.testing.assert_array_equal(pushed.extras["x_ref"], free.extras["x_ref"])
    np.testing.assert_array_equal(pushed.policy_states, free.policy_states)
    np.testing.assert_allclose(pushed.policy_states[0, 0, :, 0], fam.dmp.phases[:-1])
    # ... the plant is pushed off it (f / s = 10 mm at s = 10 N/m) and pulled back
    dev = np.linalg.norm(pushed.x[0, 0] - free.x[0, 0], axis=-1)
    assert 4.0 < dev.max() < 12.0
    assert dev[-1] < 0.05


def test_dmp_goal_shift_moves_its_attractor():
    fam = DmpFamily(_dmp())
    plant = PlantSpec(0.01, 400, 0.1, 0.1, 1.0, 500.0)
    shift = np.array([5.0, 5.0])
    tb = run(fam, pert=Perturbation("g", goal_shift=GoalShift(tuple(shift), 2.0)), plant=plant)
    free = run(fam, plant=plant)
    np.testing.assert_array_equal(tb.extras["x_ref"][..., :201, :],
                                  free.extras["x_ref"][..., :201, :])
    assert np.linalg.norm(tb.extras["x_ref"][0, 0, -1] - shift) < 0.2
    assert np.linalg.norm(free.extras["x_ref"][0, 0, -1]) < 0.1


def test_dmp_family_uses_the_first_gain_schedule_only():
    dmp = _dmp()
    fam = DmpFamily(dmp)
    v = fam.variances(1.0, 2.0)
    g = dmp.gain_slice.start
    assert np.all(v[g:g + dmp.n_gain_basis] == 4.0)
    assert np.all(v[g + dmp.n_gain_basis:] == 0.0)
    th = dmp.theta.copy()
    th[g:g + dmp.n_gain_basis] = 42.0
    tb = run(fam, theta=th, plant=PlantSpec(0.01, 400, 0.1, 0.1, 1.0, 500.0))
    np.testing.assert_allclose(tb.stiffness, 42.0)


def test_task_for_shifts_only_the_goal_terms():
    task = Task.from_config({"terms": [{"type": "goal", "goal": [1.0, 2.0]},
                                       {"type": "via_points", "points": [[0.0, 5.0]]}]})
    moved = task_for(task, [3.0, -1.0])
    np.testing.assert_allclose(moved.terms[0].goal, [4.0, 1.0])
    np.testing.assert_allclose(task.terms[0].goal, [1.0, 2.0])
    assert moved.terms[1] is task.terms[1]
    assert task_for(task, [0.0, 0.0]) is task


def test_summary_and_table_count_failures():
    res = {"dmp": {"none": {"cost": np.array([1.0, 3.0]), "goal_error": np.array([0.1, 0.3])}},
           "gmr_open": {"none": {"cost": np.array([2.0, np.nan]),
                                 "goal_error": np.array([0.2, np.nan])}}}
    s = summarize(res)
    assert s["dmp"]["none"]["cost"]["mean"] == 2.0 and s["dmp"]["none"]["cost"]["std"] == 1.0
    assert s["gmr_open"]["none"]["cost"]["n_failed"] == 1
    md = markdown_table(s, ["none", "push"], unit="mm")
    assert "| dmp | 2 ± 1 / 0.2 ± 0.1 mm | n/a |" in md
    assert "(1 failed)" in md


@pytest.mark.parametrize("make, match", [
    (lambda: Push(force=(1.0, 0.0), onset=1.0, duration=0.0), "push.duration"),
    (lambda: Hold(onset=-1.0, duration=0.5), "hold.onset"),
    (lambda: GoalShift(offset=(), onset=1.0), "goal_shift.offset"),
    (lambda: GmrFamily(linear_ds(), [0.0, 0.0], 0.01, anchor=1.5), "anchor"),
    (lambda: GmrFamily(GmrPolicy(np.ones(1), np.zeros((1, 4)), np.eye(4)[None], 2),
                       [0.0, 0.0], 0.01), "stiffness"),
    (lambda: run(GmrFamily(linear_ds(), [0.0, 0.0], 0.01),
                 pert=Perturbation("p", push=Push((1.0, 2.0, 3.0), 1.0, 0.1))), "3 entries"),
    (lambda: run(GmrFamily(linear_ds(), [0.0, 0.0], 0.01),
                 pert=Perturbation("p", hold=Hold(9.0, 0.1))), "inside the horizon"),
    (lambda: run(GmrFamily(linear_ds(), [0.0, 0.0], 0.02)), "dt"),
])
def test_bad_arguments(make, match):
    with pytest.raises(ValueError, match=match):
        make()


# ---------------------------------------------------------------------- Drake
@pytest.fixture(scope="module")
def iiwa_spec():
    from dsrl_drake.scenarios.side_by_side import IiwaTaskSpec

    return IiwaTaskSpec(start=[0.45, 0.35], dt=0.01, n_steps=150)


def test_iiwa_open_loop_references_match_the_numpy_core(iiwa_spec):
    """Open loop the reference does not see the plant: Drake's logged x_ref is the numpy
    family's to round-off (GMR integrated reference, DMP rollout)."""
    from dsrl_drake.scenarios.side_by_side import DrakeIiwaTaskBackend

    start = np.array(iiwa_spec.start)
    goal = np.array([0.6, 0.3])
    vel = linear_ds(k=1.5, s0=300.0)
    gmr = GmrFamily(vel, goal, 0.01)
    dmp = DmpFamily(Dmp.from_minimum_jerk(start, goal, 1.5, 0.01, n_basis=6, gains=300.0,
                                          k_min=50.0, k_max=2000.0))
    plant = PlantSpec(0.01, 150, 5.0, 0.0, 50.0, 2000.0)
    for fam in (gmr, dmp):
        tb = DrakeIiwaTaskBackend(fam, iiwa_spec).run(fam.theta0[None])
        assert not tb.failed[0]
        ref = simulate_point_mass(fam, fam.theta0[None], start, plant)
        np.testing.assert_allclose(tb.extras["x_ref"], ref.extras["x_ref"], atol=1e-12)
        np.testing.assert_allclose(tb.x[0, 0, 0], start, atol=1e-9)
        err = np.linalg.norm(tb.x[0, 0, -1] - goal)
        assert err < 0.03                             # the flange tracks to the goal


def test_iiwa_push_hold_and_closed_loop(iiwa_spec):
    from dsrl_drake.scenarios.side_by_side import DrakeIiwaTaskBackend

    goal = np.array([0.6, 0.3])
    fam = GmrFamily(linear_ds(k=1.5, s0=300.0), goal, 0.01)
    be = DrakeIiwaTaskBackend(fam, iiwa_spec)
    th = fam.theta0[None]
    free = be.run(th)
    push = be.run(th, situations=Perturbation("p", push=Push((0.0, -12.0), 0.3, 0.3)))
    dev = np.linalg.norm(push.x[0, 0] - free.x[0, 0], axis=-1)
    assert dev[:31].max() < 1e-9 and dev.max() > 0.01          # nothing before the onset
    np.testing.assert_allclose(push.extras["x_ref"], free.extras["x_ref"])   # open loop
    hold = be.run(th, situations=Perturbation("h", hold=Hold(0.3, 0.3)))
    np.testing.assert_allclose(hold.velocities[0, 0, 31:61], 0.0, atol=1e-12)
    np.testing.assert_allclose(hold.x[0, 0, 31:61], np.broadcast_to(hold.x[0, 0, 30], (30, 2)),
                               atol=1e-12)
    closed = DrakeIiwaTaskBackend(fam.with_anchor(1.0), iiwa_spec).run(
        th, situations=Perturbation("h", hold=Hold(0.3, 0.3)))
    # re-anchored: the reference waits with the held flange instead of running on
    np.testing.assert_allclose(closed.extras["x_ref"][0, 0, 31:61], closed.x[0, 0, 31:61],
                               atol=1e-12)
    assert np.linalg.norm(hold.extras["x_ref"][0, 0, 60] - hold.x[0, 0, 60]) > 0.03
    with pytest.raises(TypeError, match="Perturbation"):  # one situation per batch
        be.run(th, situations=np.array([0]))


# ----------------------------------------------------------------- experiment
def test_smoke_config_runs_and_writes_the_table(tmp_path):
    mod = load_script()
    s = mod.main(["--smoke", "--out", str(tmp_path)])
    for f in ("summary.json", "table.md", "paths.png", "learning_curves.png", "results.npz"):
        assert (tmp_path / f).is_file(), f
    data = json.loads((tmp_path / "summary.json").read_text())
    assert [p["name"] for p in data["platforms"]] == ["point_mass", "iiwa"]
    for p in data["platforms"]:
        assert p["columns"] == ["none", "push", "hold", "goal_shift"]
        assert set(p["table"]) == {"dmp", "gmr_open", "gmr_closed", "gmr_closed_trained"}
        for row in p["table"].values():
            for cell in row.values():
                assert len(cell["cost"]["per_seed"]) == 2
        assert p["budget"]["rollouts_per_seed"] == 3 * (3 + 1)
        dmp = p["table"]["dmp"]
        assert np.isfinite(dmp["none"]["cost"]["mean"])
        assert np.isfinite(dmp["none"]["goal_error"]["mean"])
    md = (tmp_path / "table.md").read_text()
    assert md.count("| DMP + gain schedule (Buchli) |") == 6     # 3 tables x 2 platforms
    with np.load(tmp_path / "results.npz", allow_pickle=False) as z:
        assert z["iiwa_dmp_thetas"].shape[:2] == (2, 4)
    assert s["name"] == "side_by_side_smoke"


def _cfg(mutate):
    mod = load_script()
    data = load_yaml(mod.SMOKE)
    mutate(data)
    from dsrl_drake.core.config import from_dict

    return from_dict(mod.SideBySideConfig, data, "config")


@pytest.mark.parametrize("mutate, match", [
    (lambda d: d.update(colour="red"), r"unknown key\(s\) \['colour'\]"),
    (lambda d: d["platforms"][0]["dmp"]["pi2"].update(n_rollouts=4), "budget"),
    (lambda d: d["platforms"][1]["gmr"]["pi2"].update(seed=3), "budget"),
    (lambda d: d["platforms"][0]["perturbations"][0]["push"].update(onset=9.0),
     "inside the horizon"),
    (lambda d: d["platforms"][0]["perturbations"][0]["push"].update(force=[1.0]), "1 entries"),
    (lambda d: d["platforms"][0]["perturbations"][1].update(name="none"), "not 'none'"),
    (lambda d: d["platforms"][0]["perturbations"][0]["push"].update(duration="long"),
     "expected a number"),
    (lambda d: d["platforms"][0].update(kind="ur5"), "must be one of"),
    (lambda d: d["platforms"][1]["task"]["terms"].append({"type": "nope"}), "nope"),
    (lambda d: d.update(n_seeds=0), "n_seeds"),
])
def test_bad_configs(mutate, match):
    with pytest.raises(ConfigError, match=match):
        _cfg(mutate)


def test_reference_source_system_ports_outputs_and_theta():
    """ReferenceSource (LeafSystem): ports, outputs == the numpy family, theta via Context."""
    from dsrl_drake.systems.reference_source import ReferenceSource

    goal = np.array([0.6, 0.3])
    fam = GmrFamily(linear_ds(k=1.5, s0=300.0), goal, 0.01)
    src = ReferenceSource(fam, 20)
    assert src.get_input_port(0).get_name() == "task_state" and src.get_input_port(0).size() == 6
    assert [(src.get_output_port(k).get_name(), src.get_output_port(k).size())
            for k in range(3)] == [("x_ref", 2), ("v_ref", 2), ("stiffness", 1)]
    ctx = src.CreateDefaultContext()
    x0 = np.array([0.4, 0.2])
    src.set_initial_state(ctx, x0)
    src.get_input_port(0).FixValue(ctx, np.r_[x0, 0.0, 0.0, 0.0, 0.0])
    np.testing.assert_allclose(src.GetOutputPort("x_ref").Eval(ctx), x0, atol=1e-12)
    np.testing.assert_allclose(src.GetOutputPort("v_ref").Eval(ctx), -1.5 * (x0 - goal),
                               rtol=1e-9)                 # GMR of the linear DS: v = -k x
    assert src.GetOutputPort("stiffness").Eval(ctx)[0] == pytest.approx(300.0)
    theta = fam.theta0.copy()
    theta[:] = 0.0                                      # new theta through the Context
    src.set_theta(ctx, theta)
    np.testing.assert_allclose(src.GetOutputPort("v_ref").Eval(ctx),
                               fam.outputs(0, fam.initial_state(x0[None]), x0[None],
                                           fam.prepare(theta[None]))[1][0], rtol=1e-12)
    with pytest.raises(ValueError, match="theta"):
        src.set_theta(ctx, theta[:-1])
