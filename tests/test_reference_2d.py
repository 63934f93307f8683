"""Reference diagram: Drake Simulator rollout == numpy ``policy.rollout`` (Rey Eq. (4))."""

from __future__ import annotations

import numpy as np
import pytest

from dsrl_drake.policies.gmr import rollout
from dsrl_drake.policies.synthetic import random_gmr_policy
from dsrl_drake.scenarios import ReferenceDiagram, build_reference_diagram, simulate_reference


def make_policy(rng, **kw):
    return random_gmr_policy(rng, **kw)


DT = 0.01


@pytest.fixture(scope="module")
def dig_like():
    """Policy with velocity, omega and stiffness blocks, and its diagram (built once)."""
    policy = make_policy(np.random.default_rng(11), n_in=2, extra=("omega",), n_stiff=1)
    return policy, build_reference_diagram(policy, DT)


def test_diagram_structure(dig_like):
    policy, handle = dig_like
    assert isinstance(handle, ReferenceDiagram)
    assert handle.n_integrated == policy.n_integrated == 3
    assert handle.policy_system.GetOutputPort("omega_ref").size() == 1
    assert handle.integrator.GetOutputPort("phi_ref").size() == 1
    np.testing.assert_array_equal(handle.policy_system.get_theta(handle.context), policy.theta)


def test_drake_equals_numpy_several_thetas_and_starts(dig_like):
    policy, handle = dig_like
    rng = np.random.default_rng(0)
    n_steps = 150
    for trial in range(4):
        x0 = rng.normal(size=3) * 2
        theta = None if trial == 0 else rng.normal(size=policy.n_params) * 0.3
        traj, outs = simulate_reference(handle, x0, n_steps, theta, return_outputs=True)
        ref, ref_outs = rollout(policy, x0, DT, n_steps, thetas=theta, return_outputs=True)
        assert traj.shape == (n_steps + 1, 3) and outs.shape == (n_steps, policy.n_out)
        np.testing.assert_allclose(traj, ref, rtol=0, atol=1e-9)
        np.testing.assert_allclose(outs, ref_outs, rtol=0, atol=1e-9)
        np.testing.assert_array_equal(traj[0], x0)
        if theta is not None:
            np.testing.assert_array_equal(handle.policy_system.get_theta(handle.context), theta)


def test_reset_restores_default_theta(dig_like):
    policy, handle = dig_like
    x0 = np.array([1.0, -1.0, 0.2])
    simulate_reference(handle, x0, 20, np.ones(policy.n_params))
    traj = simulate_reference(handle, x0, 20)  # theta=None -> policy.theta again
    np.testing.assert_allclose(traj, rollout(policy, x0, DT, 20), rtol=0, atol=1e-9)
    np.testing.assert_array_equal(handle.policy_system.get_theta(handle.context), policy.theta)


def test_log_times_and_zero_steps(dig_like):
    _, handle = dig_like
    simulate_reference(handle, np.zeros(3), 25)
    times = handle.state_logger.FindLog(handle.context).sample_times()
    np.testing.assert_allclose(times, np.arange(26) * DT, rtol=0, atol=1e-12)
    traj = simulate_reference(handle, [0.5, 0.5, 0.5], 0)
    np.testing.assert_array_equal(traj, [[0.5, 0.5, 0.5]])


@pytest.mark.parametrize("dt", [0.003, 0.05, 1.0 / 3.0])
def test_other_time_steps(dt):
    policy = make_policy(np.random.default_rng(5), n_in=2)
    handle = build_reference_diagram(policy, dt, log_outputs=False)
    rng = np.random.default_rng(1)
    for _ in range(2):
        x0 = rng.normal(size=2)
        theta = rng.normal(size=policy.n_params) * 0.2
        traj = simulate_reference(handle, x0, 40, theta)
        np.testing.assert_allclose(traj, rollout(policy, x0, dt, 40, thetas=theta),
                                   rtol=0, atol=1e-9)
    with pytest.raises(ValueError, match="log_outputs"):
        simulate_reference(handle, x0, 5, return_outputs=True)


def test_lasa_policy_mm_scale(nshape_policy, nshape_demos):
    """A fitted LASA policy (mm): 500 steps from the demos' starts, a few thetas."""
    policy = nshape_policy
    handle = build_reference_diagram(policy, DT)
    starts = nshape_demos.positions[:, 0] - policy.goal
    rng = np.random.default_rng(2)
    for i, x0 in enumerate(starts[:2]):
        theta = None if i == 0 else rng.normal(size=policy.n_params) * 0.05
        traj = simulate_reference(handle, x0, 500, theta)
        ref = rollout(policy, x0, DT, 500, thetas=theta)
        np.testing.assert_allclose(traj, ref, rtol=1e-12, atol=1e-9)


def test_bad_arguments(dig_like):
    policy, handle = dig_like
    with pytest.raises(ValueError, match="x0 must have trailing shape"):
        simulate_reference(handle, [0.0, 0.0], 5)
    with pytest.raises(ValueError, match="theta must be a vector of size"):
        simulate_reference(handle, np.zeros(3), 5, theta=np.zeros(3))
    with pytest.raises(ValueError, match="theta contains non-finite"):
        simulate_reference(handle, np.zeros(3), 5, theta=np.full(policy.n_params, np.nan))
    with pytest.raises(ValueError, match="n_steps must be >= 0"):
        simulate_reference(handle, np.zeros(3), -1)
    with pytest.raises(TypeError, match="handle must be a ReferenceDiagram"):
        simulate_reference(object(), np.zeros(3), 5)
    with pytest.raises(ValueError, match="dt must be positive"):
        build_reference_diagram(policy, 0.0)
    # the handle still works after the errors
    traj = simulate_reference(handle, np.zeros(3), 5)
    np.testing.assert_allclose(traj, rollout(policy, np.zeros(3), DT, 5), rtol=0, atol=1e-9)


@pytest.mark.filterwarnings("ignore::RuntimeWarning")
def test_diverging_rollout_raises_clear_error():
    """A theta that sends the reference to infinity fails with a named error, not NaNs."""
    policy = make_policy(np.random.default_rng(4), n_in=2)
    handle = build_reference_diagram(policy, 0.5, log_outputs=False)
    theta = np.zeros(policy.n_params)
    layout = policy.param_layout()
    theta[(layout.row == layout.col)] = 200.0  # A_jj += 200: explosive growth
    with pytest.raises(ValueError, match="GmrPolicySystem: .*non-finite"):
        simulate_reference(handle, np.ones(2), 400, theta)


def test_absolute_parameterization(dig_like):
    base, _ = dig_like
    policy = base.with_parameterization("absolute")
    handle = build_reference_diagram(policy, DT, log_outputs=False)
    x0 = np.array([0.5, -1.5, 0.1])
    theta = policy.theta + np.random.default_rng(9).normal(size=policy.n_params) * 0.1
    for th in (None, theta):
        np.testing.assert_allclose(simulate_reference(handle, x0, 60, th),
                                   rollout(policy, x0, DT, 60, thetas=th), rtol=0, atol=1e-9)
