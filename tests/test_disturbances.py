"""Disturbance systems: ports, values == numpy core, switching per trial without rebuild."""

from __future__ import annotations

import numpy as np
import pytest
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import Adder, ConstantVectorSource

from dsrl_drake.plants.point_mass import divergent_force, half_plane_force
from dsrl_drake.systems.disturbances import DivergentForceField, HalfPlaneForce, ViscousDamping

PATH = np.array([[-40.0, -40.0], [-20.0, 0.0], [0.0, 0.0]])


def _force(system, state, context=None):
    context = system.CreateDefaultContext() if context is None else context
    system.get_state_input_port().FixValue(context, np.asarray(state, float))
    return system.get_force_output_port().Eval(context)


@pytest.mark.parametrize("system", [DivergentForceField(PATH), HalfPlaneForce(),
                                    ViscousDamping(0.5, 2)])
def test_ports_and_feedthrough(system):
    assert system.num_input_ports() == 1 and system.num_output_ports() == 1
    assert system.get_input_port(0).get_name() == "state"
    assert system.get_input_port(0).size() == 4
    assert system.get_output_port(0).get_name() == "generalized_force"
    assert system.get_output_port(0).size() == 2
    assert system.HasDirectFeedthrough(0, 0)
    assert system.num_discrete_state_groups() == 0


@pytest.mark.parametrize("segments", [True, False])
def test_field_matches_numpy(segments, rng):
    field = DivergentForceField(PATH, 7.0, segments=segments)
    context = field.CreateDefaultContext()
    for _ in range(10):
        q = rng.uniform(-50, 10, size=2)
        f = _force(field, np.concatenate([q, rng.normal(size=2)]), context)
        np.testing.assert_array_equal(f, divergent_force(q, PATH, 7.0, segments=segments))
    # hand values: 3 above the interior of the last segment -> pushed up with 7 * 3;
    # among the vertices only, (-18, 3) is nearest to (-20, 0)
    if segments:
        np.testing.assert_allclose(_force(field, [-10.0, 3.0, 0.0, 0.0], context),
                                   [0.0, 21.0], atol=1e-12)
    else:
        np.testing.assert_allclose(_force(field, [-18.0, 3.0, 0.0, 0.0], context),
                                   [14.0, 21.0], atol=1e-12)


def test_half_plane_and_damping_match_numpy(rng):
    half = HalfPlaneForce([0.0, 10.0], [1.0, 0.0], -5.0)
    damp = ViscousDamping(0.3, 2)
    for _ in range(10):
        state = rng.uniform(-10, 5, size=4)
        np.testing.assert_array_equal(
            _force(half, state), half_plane_force(state[:2], [0.0, 10.0], [1.0, 0.0], -5.0))
        np.testing.assert_array_equal(_force(damp, state), -0.3 * state[2:])
    np.testing.assert_array_equal(_force(half, [-4.0, 0.0, 0.0, 0.0]), [0.0, 10.0])
    np.testing.assert_array_equal(_force(half, [-5.0, 0.0, 0.0, 0.0]), [0.0, 0.0])


def test_switch_per_trial_without_rebuild():
    """One built diagram, the root Context changes which forces act (Rey Sec. 5.4)."""
    builder = DiagramBuilder()
    state = builder.AddSystem(ConstantVectorSource(np.array([-10.0, 3.0, 1.0, -2.0])))
    field = builder.AddSystem(DivergentForceField(PATH, 2.0))
    half = builder.AddSystem(HalfPlaneForce([0.0, 10.0], [1.0, 0.0], -15.0))
    damp = builder.AddSystem(ViscousDamping(0.5, 2))
    adder = builder.AddSystem(Adder(3, 2))
    for i, sys in enumerate((field, half, damp)):
        builder.Connect(state.get_output_port(), sys.get_state_input_port())
        builder.Connect(sys.get_force_output_port(), adder.get_input_port(i))
    builder.ExportOutput(adder.get_output_port(), "f")
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    out = diagram.GetOutputPort("f")
    f_field, f_half, f_damp = np.array([0.0, 6.0]), np.array([0.0, 10.0]), np.array([-0.5, 1.0])
    np.testing.assert_allclose(out.Eval(context), f_field + f_half + f_damp)
    half.set_enabled(context, False)
    np.testing.assert_allclose(out.Eval(context), f_field + f_damp)
    field.set_scale(context, 0.0)
    half.set_enabled(context, True)
    np.testing.assert_allclose(out.Eval(context), f_half + f_damp)
    field.set_scale(context, 1.0)
    field.set_gain(context, 4.0)
    half.set_force(context, [1.0, 0.0])
    damp.set_damping(context, 0.0)
    np.testing.assert_allclose(out.Eval(context), 2 * f_field + [1.0, 0.0])
    assert field.get_gain(context) == 4.0 and field.get_scale(context) == 1.0
    np.testing.assert_array_equal(half.get_force(context), [1.0, 0.0])
    assert damp.get_damping(context) == 0.0
    # a fresh Context has the constructor's values again
    np.testing.assert_allclose(out.Eval(diagram.CreateDefaultContext()),
                               f_field + f_half + f_damp)


def test_errors():
    with pytest.raises(ValueError, match="path"):
        DivergentForceField(np.zeros((0, 2)))
    with pytest.raises(ValueError, match="gain"):
        DivergentForceField(PATH, -1.0)
    with pytest.raises(ValueError, match="normal"):
        HalfPlaneForce([0.0, 1.0], [0.0, 0.0])
    with pytest.raises(ValueError, match="normal"):
        HalfPlaneForce([0.0, 1.0], [1.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="damping"):
        ViscousDamping(-0.1)
    field = DivergentForceField(PATH)
    with pytest.raises(ValueError, match="'state'"):
        _force(field, [np.nan, 0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="force"):
        HalfPlaneForce().set_force(HalfPlaneForce().CreateDefaultContext(), [1.0])


def test_state_force_system_base_ports_and_nonfinite_state():
    """_StateForceSystem (the LeafSystem base of the disturbances): ports, NaN rejected."""
    from dsrl_drake.systems.disturbances import _StateForceSystem

    for system in (HalfPlaneForce([0.0, 10.0], [1.0, 0.0], -5.0), ViscousDamping(0.5, 2)):
        assert isinstance(system, _StateForceSystem)
        assert system.get_state_input_port().get_name() == "state"
        assert system.get_state_input_port().size() == 4
        assert system.get_force_output_port().size() == 2
        ctx = system.CreateDefaultContext()
        system.get_state_input_port().FixValue(ctx, [0.0, np.nan, 0.0, 0.0])
        with pytest.raises(ValueError, match="non-finite"):
            system.get_force_output_port().Eval(ctx)
