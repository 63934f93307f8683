"""ReferenceIntegrator: ports, explicit-Euler update (Rey Eq. (32), (37)-(38)), state I/O."""

from __future__ import annotations

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator

from dsrl_drake.policies.gmr import GmrPolicy
from dsrl_drake.systems import ReferenceIntegrator


def _names(system, kind):
    n = system.num_input_ports() if kind == "in" else system.num_output_ports()
    get = system.get_input_port if kind == "in" else system.get_output_port
    return {get(i).get_name(): get(i).size() for i in range(n)}


def test_ports_default():
    integ = ReferenceIntegrator(0.01, [1.0, 2.0])
    assert _names(integ, "in") == {"v_ref": 2}
    assert _names(integ, "out") == {"x_ref": 2, "integrated_state": 2}
    assert integ.n_in == 2 and integ.n_integrated == 2
    assert not integ.HasAnyDirectFeedthrough()


def test_ports_with_omega():
    integ = ReferenceIntegrator(0.01, [1.0, 2.0, 0.5],
                                blocks=(("velocity", 2), ("omega", 1)))
    assert _names(integ, "in") == {"v_ref": 2, "omega_ref": 1}
    assert _names(integ, "out") == {"x_ref": 2, "phi_ref": 1, "integrated_state": 3}
    assert integ.get_rate_input_port("omega").get_name() == "omega_ref"
    assert integ.get_state_output_port("omega").get_name() == "phi_ref"
    assert not integ.HasAnyDirectFeedthrough()
    context = integ.CreateDefaultContext()
    np.testing.assert_array_equal(integ.GetOutputPort("x_ref").Eval(context), [1.0, 2.0])
    np.testing.assert_array_equal(integ.GetOutputPort("phi_ref").Eval(context), [0.5])
    np.testing.assert_array_equal(integ.GetOutputPort("integrated_state").Eval(context),
                                  [1.0, 2.0, 0.5])


def test_custom_state_names_and_missing_name():
    integ = ReferenceIntegrator(0.1, np.zeros(3), blocks=(("velocity", 2), ("yaw_rate", 1)),
                                state_names={"yaw_rate": "yaw_ref"})
    assert _names(integ, "in") == {"v_ref": 2, "yaw_rate_ref": 1}
    assert "yaw_ref" in _names(integ, "out")
    with pytest.raises(ValueError, match=r"state_names needs .*\['yaw_rate'\]"):
        ReferenceIntegrator(0.1, np.zeros(3), blocks=(("velocity", 2), ("yaw_rate", 1)))


@pytest.mark.parametrize("kwargs, match", [
    (dict(dt=0.0, x0=[0.0]), "dt must be positive"),
    (dict(dt=-1.0, x0=[0.0]), "dt must be positive"),
    (dict(dt=0.1, x0=[np.nan, 0.0]), "x0 contains non-finite"),
    (dict(dt=0.1, x0=[0.0, 0.0], blocks=(("velocity", 3),)), "x0 must have 3 entries"),
    (dict(dt=0.1, x0=[0.0], blocks=(("omega", 1),)), "must start with the 'velocity'"),
    (dict(dt=0.1, x0=[0.0, 0.0], blocks=(("velocity", 1), ("stiffness", 1))),
     "must not contain 'stiffness'"),
])
def test_constructor_errors(kwargs, match):
    with pytest.raises(ValueError, match=match):
        ReferenceIntegrator(**kwargs)


def test_update_matches_hand_computation():
    dt = 0.02
    x0 = np.array([1.0, -2.0, 0.3])
    integ = ReferenceIntegrator(dt, x0, blocks=(("velocity", 2), ("omega", 1)))
    context = integ.CreateDefaultContext()
    v, w = np.array([0.5, 4.0]), np.array([-1.5])
    integ.GetInputPort("v_ref").FixValue(context, v)
    integ.GetInputPort("omega_ref").FixValue(context, w)
    nxt = integ.EvalUniquePeriodicDiscreteUpdate(context).get_vector(0).CopyToVector()
    np.testing.assert_array_equal(nxt, x0 + np.concatenate([v, w]) * dt)
    np.testing.assert_allclose(nxt, [1.01, -1.92, 0.27], rtol=0, atol=1e-15)


def test_simulated_steps_and_first_update_at_zero():
    dt, n = 0.1, 7
    integ = ReferenceIntegrator(dt, [0.0, 0.0])
    simulator = Simulator(integ)
    context = simulator.get_mutable_context()
    integ.GetInputPort("v_ref").FixValue(context, [1.0, -2.0])
    integ.set_initial_state(context, [3.0, 4.0])
    simulator.AdvanceTo(n * dt)
    # updates at t = 0, dt, ..., (n-1) dt: n of them (the one at n dt is still pending)
    expected = np.array([3.0, 4.0])
    for _ in range(n):
        expected = expected + np.array([1.0, -2.0]) * dt
    np.testing.assert_array_equal(integ.get_state(context), expected)
    period = integ.GetUniquePeriodicDiscreteUpdateAttribute()
    assert period.period_sec() == dt and period.offset_sec() == 0.0


def test_set_initial_state_validates():
    integ = ReferenceIntegrator(0.1, np.zeros(3), blocks=(("velocity", 2), ("omega", 1)))
    context = integ.CreateDefaultContext()
    integ.set_initial_state(context, [1.0, 2.0, 3.0])
    np.testing.assert_array_equal(integ.get_state(context), [1.0, 2.0, 3.0])
    with pytest.raises(ValueError, match="x0 must have trailing shape"):
        integ.set_initial_state(context, [1.0, 2.0])
    with pytest.raises(ValueError, match="x0 contains non-finite"):
        integ.set_initial_state(context, [1.0, np.inf, 0.0])


def test_non_finite_rate_raises():
    integ = ReferenceIntegrator(0.1, np.zeros(2))
    context = integ.CreateDefaultContext()
    integ.GetInputPort("v_ref").FixValue(context, [np.nan, 0.0])
    with pytest.raises(ValueError, match="v_ref.*non-finite"):
        integ.EvalUniquePeriodicDiscreteUpdate(context)


def test_from_policy():
    rng = np.random.default_rng(3)
    D = 2 + 2 + 1 + 1
    means = rng.normal(size=(2, D))
    covs = np.stack([np.eye(D) * 2.0, np.eye(D)])
    policy = GmrPolicy([1.0, 1.0], means, covs, 2,
                       blocks=(("velocity", 2), ("omega", 1), ("stiffness", 1)))
    integ = ReferenceIntegrator.from_policy(policy, 0.05)
    assert integ.blocks == (("velocity", 2), ("omega", 1))
    assert integ.n_integrated == policy.n_integrated == 3
    np.testing.assert_array_equal(integ.get_state(integ.CreateDefaultContext()), np.zeros(3))
