"""Light switch (Buchli Sec. 5.2.1): model, detent, contact flip, cost term, experiment."""

import json

import numpy as np
import pytest
from support.experiments import load_experiment
from support.models import welded_model

from dsrl_drake.learning.costs import SwitchFlippedCost, Task, TrajectoryBatch
from dsrl_drake.plants.fixtures import detent_energy, detent_torque, regularized_coulomb


def _load_experiment():
    return load_experiment("buchli_switch", keep_path=True)


@pytest.fixture(scope="module")
def exp():
    return _load_experiment()


@pytest.fixture(scope="module")
def problem(exp):
    return exp.build(exp.load(exp.CONFIG))


def test_switch_model_parses():
    plant, j = welded_model("light_switch.sdf", "switch_base", "toggle")
    assert plant.num_positions() == 1 and plant.num_actuators() == 0
    np.testing.assert_allclose([j.position_lower_limits()[0], j.position_upper_limits()[0]],
                               [-0.6, 0.6])
    np.testing.assert_allclose(j.revolute_axis(), [1, 0, 0])


def test_detent_two_stable_positions_numpy():
    psi0, tb = 0.3, 0.05
    np.testing.assert_allclose(detent_torque([-psi0, 0.0, psi0], psi0, tb), 0.0, atol=1e-15)
    h = 1e-5
    slope = (detent_torque(np.array([-psi0, 0.0, psi0]) + h, psi0, tb)
             - detent_torque(np.array([-psi0, 0.0, psi0]) - h, psi0, tb)) / (2 * h)
    assert slope[0] < 0 and slope[2] < 0 and slope[1] > 0     # stable, unstable, stable
    psi = np.linspace(-psi0, psi0, 20001)
    assert abs(np.abs(detent_torque(psi, psi0, tb)).max() - tb) < 1e-6  # breakaway
    np.testing.assert_allclose(detent_energy(psi0, tb), tb * 3 * np.sqrt(3) * psi0 / 8)
    np.testing.assert_allclose(regularized_coulomb([-1.0, 0.0, 1.0], 2.0), [2.0, 0.0, -2.0],
                               atol=1e-12)


def _release(handle, psi_start):
    """Arm at rest at q0 (not touching), switch released at psi_start: final psi."""
    env = handle.environment
    T = handle.dmp.n_steps
    handle.reset(handle.dmp.theta)
    handle.plant.SetPositionsAndVelocities(handle.plant_context, env.instance,
                                           [psi_start, 0.0])
    handle.simulator.Initialize()
    handle.simulator.AdvanceTo(T * handle.dmp.dt)
    log = handle.loggers["switch"].GetLog(handle._log_contexts["switch"]).data()
    return log[0]


def test_detent_two_stable_positions_in_drake(exp):
    cfg = exp.load(exp.CONFIG)
    cfg.dmp.goal = list(cfg.dmp.q0)                  # the arm stays at its start pose
    be = exp.build(cfg).backend
    psi0 = be.handle.environment.cfg.psi0
    for start, end in ((-0.1, -psi0), (0.1, psi0), (-0.45, -psi0), (0.45, psi0)):
        psi = _release(be.handle, start)
        assert abs(psi[-1] - end) < 0.01, (start, psi[-1])
        assert np.all(np.sign(psi[1:]) == np.sign(start))   # never crosses the barrier


def test_initial_gains_do_not_flip_strong_push_does(problem):
    dmp, be = problem.dmp, problem.backend
    term = SwitchFlippedCost()
    th = dmp.theta.copy()
    np.testing.assert_allclose(th[dmp.gain_slice], 2.0)
    th_strong = th.copy()
    th_strong[dmp.gain_slice] = 10.0
    tb = be.run(np.stack([th, th_strong]))
    assert not tb.failed.any()
    psi_N = tb.extras["switch"][:, 0, -1, 0]
    assert psi_N[0] < -0.15                            # stalled against the detent
    assert psi_N[1] > 0.25                             # flipped into the "on" well
    assert term.flipped(tb)[:, 0].tolist() == [False, True]
    c = problem.task.cost(tb).totals()
    np.testing.assert_allclose(c["switch"], [500.0, 0.0])
    np.testing.assert_allclose(c["gain"], [6.0, 30.0], rtol=1e-9)   # sum K_P / N
    # the contact actually happens: the lever left its rest position at initial gains
    assert tb.extras["switch"][0, 0, :, 0].max() > -0.25
    # the robot's end effector is unaffected by the added model (FK on the instance)
    np.testing.assert_allclose(tb.extras["ee"][0, 0, 0], [0.173, 0.0, 0.054], atol=1e-3)


def test_switch_cost_term_hand_values():
    psi = np.zeros((4, 1, 6, 2))
    psi[:, 0, -1, 0] = [-0.3, 0.01, 0.0, np.nan]
    psi[2, 0, :-1, 0] = 0.3                            # only the final sample counts
    tb = TrajectoryBatch(x=np.zeros((4, 1, 6, 3)), dt=0.1, extras={"switch": psi})
    term = Task.from_config({"terms": [{"type": "switch_flipped"}]}).terms[0]
    assert isinstance(term, SwitchFlippedCost) and term.kind == "terminal"
    np.testing.assert_allclose(term(tb)[:, 0], [500.0, 0.0, 500.0, 500.0])
    t2 = SwitchFlippedCost(cost=7.0, threshold=-0.5)
    np.testing.assert_allclose(t2(tb)[:, 0], [0.0, 0.0, 0.0, 7.0])
    with pytest.raises(ValueError, match="no signal"):
        term(TrajectoryBatch(x=np.zeros((1, 1, 6, 3)), dt=0.1))


def test_experiment_smoke(exp, tmp_path):
    s = exp.main(["--runs", "1", "--updates", "2", "--out", str(tmp_path), "--no-plots"])
    data = json.loads((tmp_path / "summary.json").read_text())
    assert data["n_updates"] == 2 and s["flipped_at_initial_gains"] == [False]
    assert data["costs"]["total"]["0"]["mean"] == pytest.approx(506.0)
    assert data["gain_std_initial"] == pytest.approx(0.5)
    assert data["config"]["pi2"] == {"n_rollouts": 4, "n_elite": 4, "gamma": 0.98}
    th = np.load(tmp_path / "results.npz")["thetas"]
    assert th.shape == (1, 3, 3 * 20 + 3 * 10)
    np.testing.assert_array_equal(th[0, :, :60], 0.0 * th[0, :, :60] + th[0, 0, :60])
    assert np.all(th[0, :, 60:] >= 2.0 - 1e-12)        # k_min = initial gains


def test_detent_and_hinge_friction_systems():
    """DetentTorque / HingeFriction (LeafSystems): ports, torque at v_index only."""
    from dsrl_drake.systems.fixtures import DetentTorque, HingeFriction

    for system, x, expected in (
            (DetentTorque(5, 3, 0.3, 0.06), [0.1, 0.0], detent_torque(0.1, 0.3, 0.06)),
            (HingeFriction(5, 3, 6.0, 0.01), [0.0, 0.004], regularized_coulomb(0.004, 6.0))):
        assert system.get_input_port(0).get_name() == "state"
        assert system.get_input_port(0).size() == 2
        assert system.get_output_port(0).get_name() == "generalized_force"
        ctx = system.CreateDefaultContext()
        system.get_input_port(0).FixValue(ctx, x)
        f = system.get_output_port(0).Eval(ctx)
        assert f.shape == (5,) and np.count_nonzero(f[[0, 1, 2, 4]]) == 0
        assert f[3] == pytest.approx(float(expected), rel=1e-12) and f[3] != 0.0


def test_joint_torque_system_base_places_a_user_torque():
    """JointTorqueSystem (the fixtures' LeafSystem base): a user subclass (a linear spring)
    gets the ports and its torque at v_index; the bare base refuses to compute."""
    from dsrl_drake.systems.fixtures import JointTorqueSystem

    class Spring(JointTorqueSystem):
        def torque(self, state):
            return -2.5 * state[0] - 0.5 * state[1]

    system = Spring(4, 1)
    ctx = system.CreateDefaultContext()
    system.get_input_port(0).FixValue(ctx, [0.2, -0.4])
    np.testing.assert_array_equal(system.get_output_port(0).Eval(ctx), [0.0, -0.3, 0.0, 0.0])
    base = JointTorqueSystem(4, 1)
    bctx = base.CreateDefaultContext()
    base.get_input_port(0).FixValue(bctx, [0.2, -0.4])
    with pytest.raises(NotImplementedError, match="must define torque"):
        base.get_output_port(0).Eval(bctx)
