"""GmrPolicySystem: ports, outputs == numpy core, theta through the Context, errors."""

from __future__ import annotations

import numpy as np
import pytest
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource

from dsrl_drake.policies.synthetic import random_gmr_policy
from dsrl_drake.systems import GmrPolicySystem, output_port_name


def make_policy(rng, **kw):
    return random_gmr_policy(rng, **kw)


class CountingPolicy:
    """Proxy that counts evaluations and ``with_theta`` calls (shared counters)."""

    def __init__(self, policy, counts=None):
        self._p = policy
        self.counts = {"calls": 0, "with_theta": 0} if counts is None else counts

    def __getattr__(self, name):
        if name.startswith("__") or name in ("_p", "counts"):  # copy/deepcopy probes
            raise AttributeError(name)
        return getattr(self._p, name)

    def with_theta(self, theta):
        self.counts["with_theta"] += 1
        return CountingPolicy(self._p.with_theta(theta), self.counts)

    def __call__(self, x, thetas=None):
        self.counts["calls"] += 1
        return self._p(x, thetas=thetas)


@pytest.fixture
def rng():
    return np.random.default_rng(7)


@pytest.fixture
def full_policy(rng):
    return make_policy(rng, n_in=2, extra=("omega",), n_stiff=2)


def test_output_port_name_rule():
    assert output_port_name("velocity") == "v_ref"
    assert output_port_name("omega") == "omega_ref"
    assert output_port_name("stiffness") == "stiffness"


def test_ports_velocity_only(rng):
    policy = make_policy(rng, n_in=2)
    system = GmrPolicySystem(policy)
    assert system.num_input_ports() == 1
    assert system.get_input_port(0).get_name() == "x_ref"
    assert system.get_input_port(0).size() == 2
    names = [system.get_output_port(i).get_name() for i in range(system.num_output_ports())]
    assert names == ["v_ref", "gmr_output"]
    assert system.GetOutputPort("v_ref").size() == 2
    assert system.num_numeric_parameter_groups() == 1
    assert system.integrated_blocks == (("velocity", 2),)


def test_ports_with_omega_and_stiffness(full_policy):
    system = GmrPolicySystem(full_policy)
    sizes = {system.get_output_port(i).get_name(): system.get_output_port(i).size()
             for i in range(system.num_output_ports())}
    assert sizes == {"v_ref": 2, "omega_ref": 1, "stiffness": 2, "gmr_output": 5}
    assert system.get_x_ref_input_port().size() == 2
    assert system.get_block_output_port("omega").get_name() == "omega_ref"
    assert system.integrated_blocks == (("velocity", 2), ("omega", 1))
    with pytest.raises(ValueError, match="block"):
        system.get_block_output_port("nope")


def test_outputs_match_numpy_core(full_policy, rng):
    system = GmrPolicySystem(full_policy)
    context = system.CreateDefaultContext()
    np.testing.assert_array_equal(system.get_theta(context), full_policy.theta)
    for _ in range(10):
        x = rng.normal(size=2) * 3
        theta = rng.normal(size=full_policy.n_params) * 0.2
        system.get_input_port(0).FixValue(context, x)
        system.set_theta(context, theta)
        expected = full_policy.predict(x, thetas=theta)
        for block, value in expected.items():
            got = system.get_block_output_port(block).Eval(context)
            np.testing.assert_allclose(got, value, rtol=1e-14, atol=1e-14)
        np.testing.assert_allclose(system.GetOutputPort("gmr_output").Eval(context),
                                   full_policy(x, thetas=theta), rtol=1e-14, atol=1e-14)


def test_default_theta_is_policy_theta(rng):
    base = make_policy(rng)
    theta = rng.normal(size=base.n_params)
    policy = base.with_theta(theta)
    system = GmrPolicySystem(policy)
    context = system.CreateDefaultContext()
    np.testing.assert_allclose(system.get_theta(context), theta, rtol=0, atol=1e-12)
    x = np.array([0.3, -1.2])
    system.get_input_port(0).FixValue(context, x)
    np.testing.assert_allclose(system.GetOutputPort("v_ref").Eval(context), policy(x),
                               rtol=1e-13, atol=1e-13)


def test_theta_change_takes_effect_without_rebuild(full_policy, rng):
    system = GmrPolicySystem(full_policy)
    context = system.CreateDefaultContext()
    x = np.array([1.0, -0.5])
    system.get_input_port(0).FixValue(context, x)
    v0 = system.GetOutputPort("v_ref").Eval(context).copy()
    theta = rng.normal(size=full_policy.n_params)
    context.get_mutable_numeric_parameter(system.theta_index).SetFromVector(theta)
    v1 = system.GetOutputPort("v_ref").Eval(context)
    assert not np.allclose(v0, v1)
    np.testing.assert_allclose(v1, full_policy.velocity(x, thetas=theta), rtol=1e-14)
    system.set_theta(context, np.zeros(full_policy.n_params))
    np.testing.assert_allclose(system.GetOutputPort("v_ref").Eval(context), v0, rtol=1e-14)


def test_set_theta_through_root_context(full_policy, rng):
    builder = DiagramBuilder()
    system = builder.AddSystem(GmrPolicySystem(full_policy))
    source = builder.AddSystem(ConstantVectorSource(np.array([0.2, 0.4])))
    builder.Connect(source.get_output_port(), system.get_x_ref_input_port())
    builder.ExportOutput(system.GetOutputPort("stiffness"), "stiffness")
    diagram = builder.Build()
    root = diagram.CreateDefaultContext()
    theta = rng.normal(size=full_policy.n_params)
    system.set_theta(root, theta)
    np.testing.assert_array_equal(system.get_theta(root), theta)
    np.testing.assert_allclose(diagram.GetOutputPort("stiffness").Eval(root),
                               full_policy.predict([0.2, 0.4], thetas=theta)["stiffness"],
                               rtol=1e-14)


def test_policy_called_once_per_input_and_theta(full_policy):
    counting = CountingPolicy(full_policy)
    counts = counting.counts
    system = GmrPolicySystem(counting)
    context = system.CreateDefaultContext()
    system.get_input_port(0).FixValue(context, [0.1, 0.2])
    for name in ("v_ref", "omega_ref", "stiffness", "gmr_output"):
        system.GetOutputPort(name).Eval(context)
    assert counts == {"calls": 1, "with_theta": 1}
    context.SetTime(3.0)  # outputs do not depend on time
    system.GetOutputPort("v_ref").Eval(context)
    assert counts == {"calls": 1, "with_theta": 1}
    system.get_input_port(0).FixValue(context, [0.3, 0.2])  # new x: no new with_theta
    system.GetOutputPort("stiffness").Eval(context)
    assert counts == {"calls": 2, "with_theta": 1}
    system.set_theta(context, np.ones(full_policy.n_params))
    system.GetOutputPort("v_ref").Eval(context)
    assert counts == {"calls": 3, "with_theta": 2}


def test_input_offset(full_policy):
    offset = np.array([10.0, -4.0])
    system = GmrPolicySystem(full_policy, input_offset=offset)
    context = system.CreateDefaultContext()
    x = np.array([10.5, -3.0])
    system.get_input_port(0).FixValue(context, x)
    np.testing.assert_allclose(system.GetOutputPort("gmr_output").Eval(context),
                               full_policy(x - offset), rtol=1e-14)
    with pytest.raises(ValueError, match="input_offset"):
        GmrPolicySystem(full_policy, input_offset=[1.0, 2.0, 3.0])


@pytest.mark.parametrize("shape", [(3,), (2, 15), ()])
def test_set_theta_wrong_size(full_policy, shape):
    system = GmrPolicySystem(full_policy)
    context = system.CreateDefaultContext()
    P = full_policy.n_params
    with pytest.raises(ValueError, match=rf"theta must be a vector of size {P} .*got shape"):
        system.set_theta(context, np.zeros(shape))


def test_set_theta_non_finite(full_policy):
    system = GmrPolicySystem(full_policy)
    context = system.CreateDefaultContext()
    theta = np.zeros(full_policy.n_params)
    theta[4] = np.nan
    with pytest.raises(ValueError, match=r"theta contains non-finite values at indices \[4\]"):
        system.set_theta(context, theta)
    theta[4] = np.inf
    with pytest.raises(ValueError, match="theta contains non-finite"):
        system.set_theta(context, theta)
    np.testing.assert_array_equal(system.get_theta(context), full_policy.theta)  # unchanged


def test_non_finite_x_ref_raises(full_policy):
    system = GmrPolicySystem(full_policy)
    context = system.CreateDefaultContext()
    system.get_input_port(0).FixValue(context, [np.nan, 0.0])
    with pytest.raises(ValueError, match="x_ref.*non-finite"):
        system.GetOutputPort("v_ref").Eval(context)


def test_direct_feedthrough_only_from_x_ref(full_policy):
    system = GmrPolicySystem(full_policy)
    for i in range(system.num_output_ports()):
        assert system.HasDirectFeedthrough(0, i)
