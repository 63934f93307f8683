"""VariableImpedanceController: ports, Rey Eq. (33) vs numpy and hand values, clamp, Context."""

from __future__ import annotations

import numpy as np
import pytest
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource

from dsrl_drake.plants.point_mass import impedance_force
from dsrl_drake.systems.impedance import VariableImpedanceController


def _eval(ctrl, x_ref, v_ref, s, state, context=None):
    context = ctrl.CreateDefaultContext() if context is None else context
    ctrl.get_x_ref_input_port().FixValue(context, x_ref)
    ctrl.get_v_ref_input_port().FixValue(context, v_ref)
    ctrl.get_stiffness_input_port().FixValue(context, s)
    ctrl.get_state_input_port().FixValue(context, state)
    u = ctrl.get_actuation_output_port().Eval(context)
    s_app = ctrl.get_applied_stiffness_output_port().Eval(context)
    return u, s_app, context


@pytest.mark.parametrize("n_s", [1, 2])
def test_ports(n_s):
    ctrl = VariableImpedanceController(1.0, 2, 1.0, 100.0, n_stiffness=n_s)
    sizes = {ctrl.get_input_port(i).get_name(): ctrl.get_input_port(i).size()
             for i in range(ctrl.num_input_ports())}
    assert sizes == {"x_ref": 2, "v_ref": 2, "stiffness": n_s, "state": 4}
    outs = {ctrl.get_output_port(i).get_name(): ctrl.get_output_port(i).size()
            for i in range(ctrl.num_output_ports())}
    assert outs == {"actuation": 2, "applied_stiffness": n_s}
    # direct feedthrough of the plant state (exact explicit step); stiffness log only
    # depends on the stiffness input
    act = ctrl.get_actuation_output_port().get_index()
    stiff = ctrl.get_applied_stiffness_output_port().get_index()
    for port in ("x_ref", "v_ref", "stiffness", "state"):
        assert ctrl.HasDirectFeedthrough(ctrl.GetInputPort(port).get_index(), act)
    assert not ctrl.HasDirectFeedthrough(ctrl.get_state_input_port().get_index(), stiff)
    assert ctrl.HasDirectFeedthrough(ctrl.get_stiffness_input_port().get_index(), stiff)
    assert ctrl.num_discrete_state_groups() == 0 and ctrl.num_continuous_states() == 0
    assert VariableImpedanceController(1.0).n_stiffness == 2


def test_output_matches_hand_values():
    # m = 1, s = [4, 9] -> D = [4, 6]; u = S (x_ref - q) + D (v_ref - v)
    ctrl = VariableImpedanceController(1.0, 2, 0.0, np.inf)
    u, s_app, _ = _eval(ctrl, [1.0, 2.0], [3.0, -1.0], [4.0, 9.0], [0.5, 1.0, 1.0, 1.0])
    np.testing.assert_allclose(u, [10.0, -3.0], rtol=0, atol=1e-14)
    np.testing.assert_array_equal(s_app, [4.0, 9.0])
    # isotropic: one s = 4 for both dims
    ctrl = VariableImpedanceController(1.0, 2, 0.0, np.inf, n_stiffness=1)
    u, s_app, _ = _eval(ctrl, [1.0, 2.0], [3.0, -1.0], [4.0], [0.5, 1.0, 1.0, 1.0])
    np.testing.assert_allclose(u, [4 * 0.5 + 4 * 2.0, 4 * 1.0 + 4 * (-2.0)], atol=1e-14)
    assert s_app.shape == (1,)


@pytest.mark.parametrize("n_s", [1, 2])
def test_output_matches_numpy_law(n_s, rng):
    ctrl = VariableImpedanceController(0.3, 2, 2.0, 40.0, n_stiffness=n_s)
    context = ctrl.CreateDefaultContext()
    for _ in range(5):
        x_ref, v_ref, q, v = (rng.normal(size=2) * 10 for _ in range(4))
        s = rng.uniform(-5, 60, size=n_s)
        u, s_app, _ = _eval(ctrl, x_ref, v_ref, s, np.concatenate([q, v]), context)
        ref, ref_s = impedance_force(x_ref, v_ref, q, v, s, 0.3, s_min=2.0, s_max=40.0,
                                     return_stiffness=True)
        np.testing.assert_array_equal(u, ref)
        np.testing.assert_array_equal(s_app, ref_s)


def test_clamp_below_and_above():
    ctrl = VariableImpedanceController(1.0, 2, 5.0, 50.0)
    u, s_app, _ = _eval(ctrl, [1.0, 1.0], [0.0, 0.0], [-3.0, 80.0], [0.0, 0.0, 0.0, 0.0])
    np.testing.assert_array_equal(s_app, [5.0, 50.0])
    np.testing.assert_allclose(u, [5.0, 50.0])
    # damping uses the clamped s: velocity error 1, s = 5 -> D = 2 sqrt(5)
    u, _, _ = _eval(ctrl, [0.0, 0.0], [1.0, 0.0], [-3.0, 80.0], [0.0, 0.0, 0.0, 0.0])
    np.testing.assert_allclose(u, [2 * np.sqrt(5.0), 0.0])


def test_parameters_change_through_context():
    ctrl = VariableImpedanceController(1.0, 2, 0.0, np.inf)
    context = ctrl.CreateDefaultContext()
    assert ctrl.get_params(context) == {"mass": 1.0, "s_min": 0.0, "s_max": np.inf}
    ctrl.set_mass(context, 4.0)
    ctrl.set_stiffness_bounds(context, 10.0, 20.0)
    u, s_app, _ = _eval(ctrl, [0.0, 0.0], [1.0, 1.0], [1.0, 100.0], np.zeros(4), context)
    np.testing.assert_array_equal(s_app, [10.0, 20.0])
    np.testing.assert_allclose(u, 2 * np.sqrt(np.array([10.0, 20.0]) * 4.0))
    # through the root Context of a Diagram
    builder = DiagramBuilder()
    c = builder.AddSystem(VariableImpedanceController(1.0, 2, 0.0, np.inf))
    for port, value in (("x_ref", [1.0, 0.0]), ("v_ref", [0.0, 0.0]), ("stiffness", [4.0, 4.0]),
                        ("state", np.zeros(4))):
        src = builder.AddSystem(ConstantVectorSource(np.asarray(value, float)))
        builder.Connect(src.get_output_port(), c.GetInputPort(port))
    builder.ExportOutput(c.get_actuation_output_port(), "u")
    diagram = builder.Build()
    root = diagram.CreateDefaultContext()
    np.testing.assert_allclose(diagram.GetOutputPort("u").Eval(root), [4.0, 0.0])
    c.set_stiffness_bounds(root, 8.0, 9.0)
    np.testing.assert_allclose(diagram.GetOutputPort("u").Eval(root), [8.0, 0.0])
    assert c.get_params(root)["s_min"] == 8.0


def test_bad_inputs_raise_clear_errors():
    ctrl = VariableImpedanceController(1.0, 2, 1.0, 10.0)
    with pytest.raises(ValueError, match="'stiffness'"):
        _eval(ctrl, [0.0, 0.0], [0.0, 0.0], [np.nan, 1.0], np.zeros(4))
    with pytest.raises(ValueError, match="'state'"):
        _eval(ctrl, [0.0, 0.0], [0.0, 0.0], [1.0, 1.0], [0.0, np.inf, 0.0, 0.0])
    with pytest.raises(ValueError, match="'x_ref'"):
        _eval(ctrl, [np.nan, 0.0], [0.0, 0.0], [1.0, 1.0], np.zeros(4))
    with pytest.raises(ValueError, match="n_stiffness"):
        VariableImpedanceController(1.0, 2, n_stiffness=3)
    with pytest.raises(ValueError, match="s_max"):
        VariableImpedanceController(1.0, 2, 5.0, 1.0)
    with pytest.raises(ValueError, match="mass"):
        VariableImpedanceController(0.0)
    with pytest.raises(ValueError, match="s_min"):
        ctrl.set_stiffness_bounds(ctrl.CreateDefaultContext(), -1.0, 1.0)
    # an unconnected input is Drake's own clear error
    context = ctrl.CreateDefaultContext()
    with pytest.raises(RuntimeError, match="not connected"):
        ctrl.get_actuation_output_port().Eval(context)
