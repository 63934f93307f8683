"""VariableGainPdController (Buchli Eq. (20)): values, Context parameters, gravity, bad input."""

import math

import numpy as np
import pytest
from pydrake.multibody.plant import MultibodyPlant

from dsrl_drake.scenarios.joint_pd import make_robot_plant
from dsrl_drake.systems.variable_gain_pd import VariableGainPdController


def _fix(ctl, ctx, q_d, qd_d, K, x):
    ctl.get_q_d_input_port().FixValue(ctx, q_d)
    ctl.get_qd_d_input_port().FixValue(ctx, qd_d)
    ctl.get_gains_input_port().FixValue(ctx, K)
    ctl.get_state_input_port().FixValue(ctx, x)


def test_ports_and_hand_computed_torque():
    ctl = VariableGainPdController(n=2, xi=[2.0, 1.0], k_min=[1.0, 1.0], k_max=[3.0, 10.0])
    names = {ctl.get_input_port(i).get_name(): ctl.get_input_port(i).size()
             for i in range(ctl.num_input_ports())}
    assert names == {"q_d": 2, "qd_d": 2, "K_P": 2, "state": 4}
    outs = {ctl.get_output_port(i).get_name(): ctl.get_output_port(i).size()
            for i in range(ctl.num_output_ports())}
    assert outs == {"actuation": 2, "applied_gains": 2, "feedforward": 2}
    ctx = ctl.CreateDefaultContext()
    _fix(ctl, ctx, [1.0, 0.0], [0.5, 0.0], [4.0, -3.0], [0.5, 0.2, 0.0, 1.0])
    tau = ctl.get_actuation_output_port().Eval(ctx)
    np.testing.assert_allclose(tau, [3.0 * 0.5 + 2.0 * math.sqrt(3.0) * 0.5,
                                     1.0 * -0.2 + 1.0 * 1.0 * -1.0])
    np.testing.assert_allclose(ctl.get_applied_gains_output_port().Eval(ctx), [3.0, 1.0])
    np.testing.assert_allclose(ctl.get_feedforward_output_port().Eval(ctx), 0.0)


def test_parameters_through_the_context():
    ctl = VariableGainPdController(n=1, xi=1.0)
    ctx = ctl.CreateDefaultContext()
    _fix(ctl, ctx, [1.0], [1.0], [4.0], [0.0, 0.0])
    assert ctl.get_actuation_output_port().Eval(ctx)[0] == pytest.approx(4.0 + 2.0)
    ctl.set_xi(ctx, 0.5)
    assert ctl.get_actuation_output_port().Eval(ctx)[0] == pytest.approx(4.0 + 1.0)
    ctl.set_gain_bounds(ctx, 0.0, 1.0)
    assert ctl.get_actuation_output_port().Eval(ctx)[0] == pytest.approx(1.0 + 0.5)
    p = ctl.get_params(ctx)
    assert p["xi"][0] == 0.5 and p["k_max"][0] == 1.0 and p["ff_scale"] == 1.0
    ctl.set_gravity_compensation(ctx, False)
    assert ctl.get_params(ctx)["ff_scale"] == 0.0


def test_gravity_feedforward_from_the_model_plant():
    plant = make_robot_plant("phantom")
    ctl = VariableGainPdController(plant, xi=0.2)
    assert ctl.n == 3
    ctx = ctl.CreateDefaultContext()
    q = np.array([0.2, 0.5, 1.5])
    _fix(ctl, ctx, q, np.zeros(3), np.full(3, 6.0), np.r_[q, np.zeros(3)])
    pc = plant.CreateDefaultContext()
    plant.SetPositions(pc, q)
    tau_g = plant.CalcGravityGeneralizedForces(pc)
    assert abs(tau_g[1]) > 0.3                                   # SFE carries the arm
    np.testing.assert_allclose(ctl.get_feedforward_output_port().Eval(ctx), -tau_g)
    np.testing.assert_allclose(ctl.get_actuation_output_port().Eval(ctx), -tau_g)
    ctl.set_gravity_compensation(ctx, False)
    np.testing.assert_allclose(ctl.get_actuation_output_port().Eval(ctx), 0.0)


def test_bad_input():
    with pytest.raises(ValueError, match="n is required"):
        VariableGainPdController()
    with pytest.raises(ValueError, match="xi"):
        VariableGainPdController(n=2, xi=[-1.0, 0.0])
    with pytest.raises(ValueError, match="gain bounds"):
        VariableGainPdController(n=1, k_min=2.0, k_max=1.0)
    with pytest.raises(ValueError, match="k_min"):
        VariableGainPdController(n=2, k_min=[0.0, 1.0, 2.0])
    with pytest.raises(ValueError, match="finalized"):
        VariableGainPdController(MultibodyPlant(0.0))
    with pytest.raises(ValueError, match="does not match"):
        VariableGainPdController(make_robot_plant("phantom"), n=2)
    with pytest.raises(TypeError, match="gravity_compensation"):
        VariableGainPdController(n=1, gravity_compensation=1)
    ctl = VariableGainPdController(n=1, xi=1.0)
    ctx = ctl.CreateDefaultContext()
    _fix(ctl, ctx, [np.nan], [0.0], [1.0], [0.0, 0.0])
    with pytest.raises(ValueError, match="q_d"):
        ctl.get_actuation_output_port().Eval(ctx)
    _fix(ctl, ctx, [0.0], [0.0], [1.0], [np.inf, 0.0])
    with pytest.raises(ValueError, match="state"):
        ctl.get_actuation_output_port().Eval(ctx)
    with pytest.raises(ValueError, match="gain bounds"):
        ctl.set_gain_bounds(ctx, -1.0, 1.0)
