"""Joint-PD scenario: DMP -> VariableGainPdController -> MultibodyPlant (Phantom, iiwa)."""

import json

import numpy as np
import pytest
from support.experiments import load_experiment

from dsrl_drake.learning.costs import GainCost, Task, TimedViaPointCost
from dsrl_drake.learning.dmp import DmpProblem, dmp_pi2_config
from dsrl_drake.policies.dmp import Dmp
from dsrl_drake.runs import train
from dsrl_drake.scenarios.joint_pd import (
    DrakeJointPdBackend,
    JointPdConfig,
    build_joint_pd_diagram,
    critical_xi,
    make_robot_plant,
    simulate_joint_pd,
)

Q0 = [0.0, 0.3, 2.0]
G = [-0.6, 0.8, 1.4]


@pytest.fixture(scope="module")
def phantom():
    dmp = Dmp.from_minimum_jerk(Q0, G, 0.6, 0.002, n_basis=6, gains=6.0, k_min=1.0,
                                k_max=30.0)
    return DrakeJointPdBackend(dmp, JointPdConfig("phantom"))


def test_phantom_model_is_as_documented():
    plant = make_robot_plant("phantom")
    ctx = plant.CreateDefaultContext()
    plant.SetPositions(ctx, Q0)
    np.testing.assert_allclose(np.diag(plant.CalcMassMatrix(ctx)), [0.0121, 0.0149, 0.0066],
                               atol=1e-4)
    tip = plant.CalcPointsPositions(ctx, plant.GetFrameByName("tip"), np.zeros(3),
                                    plant.world_frame())[:, 0]
    np.testing.assert_allclose(tip, [0.173, 0.0, 0.054], atol=1e-3)
    tau_g = plant.CalcGravityGeneralizedForces(ctx)
    np.testing.assert_allclose(tau_g, [0.0, -0.69, -0.05], atol=0.01)
    np.testing.assert_allclose(critical_xi(plant, Q0),
                               2 * np.sqrt(np.diag(plant.CalcMassMatrix(ctx))))
    assert plant.num_actuators() == 3
    assert [plant.get_joint(plant.GetJointIndices(plant.GetModelInstanceByName(
        "phantom_3dof"))[i]).name() for i in range(3)] == ["SR", "SFE", "EB"]


def test_drake_reference_equals_numpy_dmp_and_tracks(phantom):
    dmp = phantom.dmp
    rng = np.random.default_rng(0)
    th = dmp.theta.copy()
    th[dmp.traj_slice] += rng.normal(size=18) * 30
    th[dmp.gain_slice] = rng.uniform(2.0, 12.0, size=18)
    out = simulate_joint_pd(phantom.handle, th)
    ro = dmp.rollout(th)
    T = dmp.n_steps
    np.testing.assert_allclose(out["q_d"], ro.q, rtol=0, atol=1e-12)
    np.testing.assert_allclose(out["qd_d"], ro.qd, rtol=0, atol=1e-12)
    np.testing.assert_allclose(out["gains"], ro.gains[:T], rtol=0, atol=1e-12)
    assert out["q"].shape == (T + 1, 3) and out["tau"].shape == (T, 3)
    np.testing.assert_allclose(out["q"][0], Q0)
    err = np.abs(out["q"] - out["q_d"]).max()
    assert 1e-4 < err < 0.05                                  # compliant, but tracking
    np.testing.assert_allclose(out["ee"][0], [0.173, 0.0, 0.054], atol=1e-3)
    # the controller's torque at step 0 is Eq. (20) by hand
    ctl = phantom.handle.controller
    xi = phantom.handle.xi
    K0 = out["gains"][0]
    plant = phantom.handle.model_plant
    pc = plant.CreateDefaultContext()
    plant.SetPositions(pc, out["q"][0])
    tau0 = K0 * (out["q_d"][0] - out["q"][0]) + xi * np.sqrt(K0) * (
        out["qd_d"][0] - out["qd"][0]) - plant.CalcGravityGeneralizedForces(pc)
    np.testing.assert_allclose(out["tau"][0], tau0, atol=1e-12)
    assert ctl.get_params(phantom.handle.context)["k_max"][0] == 30.0


def test_reset_reproduces_and_theta_changes_the_rollout(phantom):
    dmp = phantom.dmp
    a = simulate_joint_pd(phantom.handle)
    th = dmp.theta.copy()
    th[dmp.gain_slice] = 20.0
    b = simulate_joint_pd(phantom.handle, th)
    c = simulate_joint_pd(phantom.handle)
    np.testing.assert_array_equal(a["q"], c["q"])
    np.testing.assert_allclose(b["gains"], 20.0)
    assert np.abs(b["q"] - b["q_d"]).max() < np.abs(a["q"] - a["q_d"]).max()  # stiffer


def test_gravity_compensation_holds_the_arm():
    """A DMP that stays at q0: with T_ff the arm holds its pose, without it sags."""
    q = [0.2, 0.5, 1.5]
    dmp = Dmp(q, q, 0.4, 0.002, n_basis=3, gains=6.0)
    held = simulate_joint_pd(build_joint_pd_diagram(dmp, JointPdConfig("phantom")))
    assert np.abs(held["q"] - q).max() < 1e-9
    sag = simulate_joint_pd(build_joint_pd_diagram(
        dmp, JointPdConfig("phantom", gravity_compensation=False)))
    assert sag["q"][-1, 1] < q[1] - 0.05                       # SFE falls ~0.1 rad at 6 Nm/rad


def test_iiwa_holds_and_tracks():
    q0 = np.array([1.0, 1.04, 0.2, -0.65, 0.3, 0.95, 0.4])
    dmp = Dmp(q0, q0, 0.2, 0.002, n_basis=3, gains=[60, 60, 60, 60, 25, 6, 6])
    h = build_joint_pd_diagram(dmp, JointPdConfig("iiwa"))
    out = simulate_joint_pd(h)
    assert np.abs(out["q"] - q0).max() < 1e-8
    assert out["ee"].shape == (101, 3)
    np.testing.assert_allclose(out["ee"][0], [0.354, 0.740, 0.431], atol=2e-3)
    move = Dmp.from_minimum_jerk(q0, q0 - 0.1, 0.3, 0.002, n_basis=4,
                                 gains=[60, 60, 60, 60, 25, 6, 6])
    be = DrakeJointPdBackend(move, JointPdConfig("iiwa"))
    tb = be.run(np.stack([move.theta, np.full(move.n_params, np.nan)]))
    assert tb.x.shape == (2, 1, 151, 7) and list(tb.failed) == [False, True]
    assert np.all(np.isnan(tb.x[1]))
    assert np.abs(tb.x[0, 0, -1] - tb.extras["q_d"][0, 0, -1]).max() < 0.05


def test_backend_batch_layout_and_bad_input(phantom):
    dmp = phantom.dmp
    tb = phantom.run(np.stack([dmp.theta, dmp.theta]))
    T = dmp.n_steps
    assert tb.x.shape == (2, 1, T + 1, 3) and tb.stiffness.shape == (2, 1, T, 3)
    assert tb.policy_states.shape == (2, 1, T, 1)
    assert set(tb.extras) == {"ee", "q_d", "qd_d", "tau"}
    np.testing.assert_array_equal(tb.x[0], tb.x[1])
    with pytest.raises(ValueError, match="thetas"):
        phantom.run(np.zeros((1, 3)))
    with pytest.raises(ValueError, match="joints"):
        build_joint_pd_diagram(Dmp([0.0], [1.0], 0.1, 0.01), JointPdConfig("phantom"))
    with pytest.raises(ValueError, match="robot"):
        JointPdConfig("nao")


def test_backend_fails_bad_rollouts_and_rebuilds_from_its_worker_spec(phantom):
    """One failure policy (run_each): a NaN theta is failed, NaN-filled, its reason kept;
    the picklable worker spec rebuilds a backend giving the same rollouts, bit for bit."""
    import pickle

    dmp = phantom.dmp
    th = np.stack([dmp.theta, np.full_like(dmp.theta, np.nan), dmp.theta + 0.01])
    tb = phantom.run(th)
    assert tb.failed.tolist() == [False, True, False]
    assert np.all(np.isnan(tb.x[1])) and np.all(np.isnan(tb.extras["tau"][1]))
    assert np.all(np.isfinite(tb.x[[0, 2]]))
    assert phantom.last_reasons == {1: "non-finite theta"}
    np.testing.assert_array_equal(tb.policy_states[1], tb.policy_states[0])  # phases stay
    spec = pickle.loads(pickle.dumps(phantom.worker_spec()))
    twin = spec.build().run(th[[0, 2]])
    np.testing.assert_array_equal(twin.x, tb.x[[0, 2]])
    np.testing.assert_array_equal(twin.extras["ee"], tb.extras["ee"][[0, 2]])
    with pytest.raises(ValueError, match="situation"):
        phantom.run(th[:1], situations=np.array([1]))  # one situation only


def test_pi2_on_the_drake_arm_reduces_the_via_cost(phantom):
    dmp = phantom.dmp
    task = Task([GainCost(), TimedViaPointCost(times=[0.3], targets=[[-0.2]], indices=[[0]])])
    pb = DmpProblem(dmp, task, phantom, dmp.exploration_variances(0.01, 0.5),
                    dmp_pi2_config(dmp, n_rollouts=4))
    lr = pb.make_learner(0)
    hist = train(pb, [lr], 6)[0]
    assert hist[-1]["via/noiseless"] < 0.7 * hist[0]["via/noiseless"]


def _load(name):
    return load_experiment(name)


@pytest.mark.parametrize("name, files", [
    ("buchli_viapoint_jointspace", ["fig3_learning_curve.png", "fig4_joints_and_gains.png"]),
    ("buchli_viapoint_taskspace", ["fig5_learning_curve.png", "fig6_ee_paths.png",
                                   "fig7_gain_schedules.png"]),
])
def test_experiment_smoke(tmp_path, name, files):
    _load(name).main(["--runs", "1", "--updates", "2", "--out", str(tmp_path)])
    for f in files + ["gain_phases.png", "summary.json", "results.npz"]:
        assert (tmp_path / f).is_file(), f
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["n_updates"] == 2 and "two_phases" in s
    assert s["costs"]["via"]["0"]["mean"] > s["costs"]["via"]["2"]["mean"] * 0.5
