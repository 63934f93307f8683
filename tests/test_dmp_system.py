"""DmpSystem: ports, agreement with the numpy DMP, theta through the Context, bad input."""

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import LogVectorOutput

from dsrl_drake.policies.dmp import Dmp
from dsrl_drake.systems.dmp import DmpSystem


@pytest.fixture(scope="module")
def dmp():
    return Dmp.from_minimum_jerk([0.0, 0.3, 2.0], [-0.6, 0.8, 1.4], 0.5, 0.002, n_basis=6,
                                 gains=6.0, k_min=1.0, k_max=20.0)


def _random_theta(dmp, seed=0):
    rng = np.random.default_rng(seed)
    th = dmp.theta + rng.normal(size=dmp.n_params) * 40.0
    th[dmp.gain_slice] = rng.uniform(0.0, 25.0, size=dmp.n_gain_basis * dmp.n_dofs)
    return th


def _simulate(dmp, theta=None):
    builder = DiagramBuilder()
    sys = builder.AddSystem(DmpSystem(dmp))
    logs = {k: LogVectorOutput(sys.GetOutputPort(k), builder, dmp.dt)
            for k in ("q_d", "qd_d", "K_P", "phase")}
    diagram = builder.Build()
    sim = Simulator(diagram)
    ctx = sim.get_mutable_context()
    if theta is not None:
        sys.set_theta(ctx, theta)                      # through the root Context
    sim.AdvanceTo(dmp.n_steps * dmp.dt)
    return {k: lg.FindLog(ctx).data().T for k, lg in logs.items()}


def test_ports_and_no_feedthrough(dmp):
    sys = DmpSystem(dmp)
    assert sys.num_input_ports() == 0
    sizes = {sys.get_output_port(i).get_name(): sys.get_output_port(i).size()
             for i in range(sys.num_output_ports())}
    assert sizes == {"q_d": 3, "qd_d": 3, "K_P": 3, "phase": 1}
    assert sys.get_q_d_output_port().get_name() == "q_d"
    assert sys.get_gains_output_port().get_name() == "K_P"
    ctx = sys.CreateDefaultContext()
    np.testing.assert_allclose(sys.get_q_d_output_port().Eval(ctx), dmp.q0)
    np.testing.assert_allclose(sys.get_qd_d_output_port().Eval(ctx), 0.0)
    np.testing.assert_allclose(sys.get_gains_output_port().Eval(ctx), 6.0)
    np.testing.assert_allclose(sys.get_phase_output_port().Eval(ctx), 1.0)
    np.testing.assert_array_equal(sys.get_theta(ctx), dmp.theta)


def test_drake_matches_numpy_rollout(dmp):
    th = _random_theta(dmp)
    out = _simulate(dmp, th)
    ro = dmp.rollout(th)
    T = dmp.n_steps
    assert out["q_d"].shape == (T + 1, 3)
    np.testing.assert_allclose(out["q_d"], ro.q, rtol=0, atol=1e-12)
    np.testing.assert_allclose(out["qd_d"], ro.qd, rtol=0, atol=1e-12)
    np.testing.assert_allclose(out["K_P"], ro.gains, rtol=0, atol=1e-12)
    np.testing.assert_allclose(out["phase"][:, 0], ro.s, rtol=1e-14)
    assert out["K_P"].min() >= 1.0 and out["K_P"].max() <= 20.0     # clipped (note 3)


def test_theta_parameter_changes_outputs(dmp):
    sys = DmpSystem(dmp)
    ctx = sys.CreateDefaultContext()
    th = dmp.theta.copy()
    th[dmp.gain_slice] = 9.0
    sys.set_theta(ctx, th)
    np.testing.assert_allclose(sys.get_gains_output_port().Eval(ctx), 9.0)
    np.testing.assert_array_equal(sys.get_theta(ctx), th)
    # off the dt grid the gains come from the basis directly
    ctx.SetTime(0.0013)
    th2 = _random_theta(dmp, 1)
    sys.set_theta(ctx, th2)
    np.testing.assert_allclose(sys.get_gains_output_port().Eval(ctx),
                               dmp.gains(th2, dmp.phase(0.0013)), rtol=1e-13)
    np.testing.assert_allclose(sys.forcing(th2, 0.0013), dmp.forcing(th2, dmp.phase(0.0013)),
                               rtol=1e-12)
    np.testing.assert_allclose(sys.forcing(th2, 10 * dmp.dt),
                               dmp.forcing(th2, dmp.phase(10 * dmp.dt)), rtol=1e-12)


def test_initial_state(dmp):
    sys = DmpSystem(dmp)
    ctx = sys.CreateDefaultContext()
    sys.set_initial_state(ctx, [0.1, 0.2, 0.3], qd=[1.0, 0.0, -1.0])
    np.testing.assert_allclose(sys.get_q_d_output_port().Eval(ctx), [0.1, 0.2, 0.3])
    np.testing.assert_allclose(sys.get_qd_d_output_port().Eval(ctx), [1.0, 0.0, -1.0])
    np.testing.assert_allclose(sys.get_state(ctx)[3:], np.array([1.0, 0.0, -1.0]) / dmp.tau)
    sys.set_initial_state(ctx)
    np.testing.assert_allclose(sys.get_state(ctx), np.r_[dmp.q0, np.zeros(3)])


def test_bad_input(dmp):
    sys = DmpSystem(dmp)
    ctx = sys.CreateDefaultContext()
    with pytest.raises(ValueError, match="theta"):
        sys.set_theta(ctx, np.zeros(3))
    bad = dmp.theta.copy()
    bad[0] = np.nan
    with pytest.raises(ValueError, match="theta"):
        sys.set_theta(ctx, bad)
    with pytest.raises(ValueError, match="q"):
        sys.set_initial_state(ctx, [0.0])
    with pytest.raises(TypeError, match="Dmp"):
        DmpSystem("not a dmp")
