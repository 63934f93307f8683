"""Tests for dsrl_drake.policies.seds (SEDS: stable GMR fitted under the SEDS conditions)."""

import numpy as np
import pytest

from dsrl_drake.demos.demonstrations import load_lasa
from dsrl_drake.policies.seds import (
    SedsResult,
    check_seds_conditions,
    fit_seds,
    fit_seds_demos,
    gmm_to_seds_A,
    sym_max_eigenvalues,
)
from dsrl_drake.policies.seds_parameterization import DecisionLayout, seds_objective

K = 4
MARGIN = 0.05
FIT_KW = dict(seed=3, margin=MARGIN, max_iter=600)


@pytest.fixture(scope="module")
def demos():
    # 3 demos x 100 samples of NShape (mm, mm/s, goal at the origin)
    return load_lasa("NShape", demos=[0, 1, 2], n_samples=100)


@pytest.fixture(scope="module", params=["mse", "likelihood"])
def fit(request, demos):
    return fit_seds(demos.positions, demos.velocities, K, objective=request.param, **FIT_KW)


def _grid_ends(velocity, demos, factor=5.0, n=20):
    """Explicit Euler from an n x n grid over 1.5x the demos' bounding box, factor x duration."""
    pos = demos.positions.reshape(-1, demos.dim)
    lo, hi = pos.min(0), pos.max(0)
    centre, half = 0.5 * (lo + hi), 0.75 * (hi - lo)
    axes = [np.linspace(centre[i] - half[i], centre[i] + half[i], n) for i in range(2)]
    x = np.stack(np.meshgrid(*axes), axis=-1).reshape(-1, 2)
    dt = demos.duration / 500
    for _ in range(int(np.ceil(factor * demos.duration / dt))):
        x = x + velocity(x) * dt
    return x, float(np.max(hi - lo))


def _mse(velocity, demos):
    x, v = demos.positions.reshape(-1, 2), demos.velocities.reshape(-1, 2)
    return float(np.mean(np.sum((velocity(x) - v) ** 2, axis=-1)))


# ------------------------------------------------------------------------ gradients
@pytest.mark.parametrize("objective", ["mse", "likelihood"])
@pytest.mark.parametrize("d", [2, 3])
def test_gradient_matches_finite_differences(objective, d):
    rng = np.random.default_rng(7)
    lay = DecisionLayout(3, d, objective == "likelihood")
    X = rng.normal(size=(40, d))
    A_true = -np.eye(d) + 0.5 * rng.normal(size=(d, d))
    V = X @ A_true.T + 0.1 * rng.normal(size=(40, d))
    p = 0.4 * rng.normal(size=lay.size)
    args = (lay, X, V, 0.05, 1e-6, objective)
    val, grad = seds_objective(p, *args)
    assert np.isclose(val, seds_objective(p, *args, want_grad=False))
    h = 1e-6
    num = np.array([(seds_objective(p + h * e, *args, want_grad=False)
                     - seds_objective(p - h * e, *args, want_grad=False)) / (2 * h)
                    for e in np.eye(lay.size)])
    np.testing.assert_allclose(grad, num, rtol=1e-5, atol=1e-7 * max(1.0, np.abs(num).max()))


# --------------------------------------------------------------------- constraints
def test_constraints_hold_strictly(fit):
    lam = sym_max_eigenvalues(fit.A)
    assert lam.shape == (K,)
    assert np.all(lam <= -MARGIN * (1 - 1e-9))
    assert np.all(lam < -MARGIN / 2)
    assert check_seds_conditions(fit.A, fit.b, fit.goal, margin=MARGIN / 2)
    np.testing.assert_allclose(fit.b, -fit.A @ fit.goal)
    assert fit.margin == MARGIN


def test_joint_gmm_reproduces_A_and_b(fit):
    d = fit.dim
    assert fit.priors.shape == (K,) and np.isclose(fit.priors.sum(), 1.0)
    assert fit.means.shape == (K, 2 * d) and fit.covariances.shape == (K, 2 * d, 2 * d)
    np.testing.assert_allclose(fit.covariances, np.swapaxes(fit.covariances, 1, 2))
    assert np.all(np.linalg.eigvalsh(fit.covariances) > 0)
    A, b = gmm_to_seds_A(fit.means, fit.covariances, d)
    scale = np.abs(fit.A).max()
    np.testing.assert_allclose(A, fit.A, atol=1e-9 * scale)
    np.testing.assert_allclose(b, -fit.A @ fit.goal, atol=1e-9 * scale * (1 + np.abs(
        fit.means[:, :d]).max()))
    # mu_xdot = A (mu_x - x*) and Sigma_xdot,x = A Sigma_x
    np.testing.assert_allclose(fit.means[:, d:], np.einsum("kij,kj->ki", fit.A,
                                                           fit.means[:, :d] - fit.goal),
                               atol=1e-9 * scale * 100)


def test_objective_improves_on_feasible_init(fit):
    assert fit.objective_value < fit.initial_value
    assert fit.n_iter >= 1 and fit.fit_time > 0
    assert isinstance(fit.converged, bool) and isinstance(fit.message, str)


def test_grid_starts_converge_to_goal(fit, demos):
    ends, size = _grid_ends(fit.velocity, demos)
    dist = np.linalg.norm(ends - fit.goal, axis=-1)
    assert np.all(np.isfinite(dist))
    assert dist.max() < 1e-3 * size, f"worst end {dist.max():.3g} mm from the goal"


def test_mse_comparable_to_em(fit, demos):
    from dsrl_drake.policies.gmr import GmrPolicy

    em = GmrPolicy.fit(demos, K, seed=3)
    em_mse = _mse(lambda x: em.velocity(x - demos.goal), demos)
    seds_mse = _mse(fit.velocity, demos)
    # Measured (NShape, demos 0-2, 100 samples, K=4, seeds 0-4): SEDS/EM velocity MSE ratio
    # 1.0-1.8 for the MSE objective, 1.6-2.8 for the likelihood. SEDS trades accuracy for
    # stability (NShape moves away from its goal, which no V = |x|^2-decreasing field can do).
    bound = 2.5 if fit.objective == "mse" else 4.0
    assert seds_mse < bound * em_mse, (seds_mse, em_mse)


# --------------------------------------------------------------------- correctness
def test_recovers_a_stable_linear_system():
    A_true = np.array([[-1.0, 2.0], [-2.5, -0.5]])  # sym part negative definite
    assert sym_max_eigenvalues(A_true) < 0
    goal = np.array([3.0, -2.0])
    t = np.linspace(0.0, 4.0, 60)
    rng = np.random.default_rng(0)
    from scipy.linalg import expm

    x0 = rng.uniform(-5, 5, size=(3, 2))
    x = goal + np.stack([np.stack([expm(A_true * ti) @ z for ti in t]) for z in x0])
    v = np.einsum("ij,ntj->nti", A_true, x - goal)
    res = fit_seds(x, v, 1, seed=0, goal=goal, margin=0.01)
    np.testing.assert_allclose(res.A[0], A_true, rtol=1e-4, atol=1e-4)
    assert res.objective_value < 1e-8
    np.testing.assert_allclose(res.velocity(x[0]), v[0], atol=1e-3)


def test_units_and_goal_do_not_change_the_fit(demos):
    # few iterations: the two runs see round-off-different data, and a long run would amplify
    # that difference (measured: 4e-11 relative after 50 iterations)
    kw = dict(seed=0, margin=0.1, max_iter=50)
    x, v = demos.positions[:, 1::2], demos.velocities[:, 1::2]
    ref = fit_seds(x, v, 2, **kw)
    shift = np.array([100.0, -40.0])
    # metres and a goal away from the origin (taken as the mean final position of 3-D input)
    other = fit_seds((x + shift) * 1e-3, v * 1e-3, 2, **kw)
    np.testing.assert_allclose(other.goal, shift * 1e-3, atol=1e-12)
    np.testing.assert_allclose(other.A, ref.A, rtol=1e-6, atol=1e-8)
    np.testing.assert_allclose(other.objective_value * 1e6, ref.objective_value, rtol=1e-6)
    np.testing.assert_allclose(other.means[:, :2], (ref.means[:, :2] + shift) * 1e-3,
                               rtol=1e-6, atol=1e-9)
    assert np.all(sym_max_eigenvalues(other.A) <= -0.1 * (1 - 1e-9))


def test_init_from_result_is_feasible_and_not_worse(demos):
    x, v = demos.positions[:, 1::2], demos.velocities[:, 1::2]
    first = fit_seds(x, v, 2, seed=0, max_iter=100)
    again = fit_seds(x, v, 2, seed=0, max_iter=20, init=first)
    # a warm start is only nudged inside the feasible set: its value is (nearly) kept
    assert again.initial_value <= first.objective_value * (1 + 1e-4)
    assert again.objective_value <= again.initial_value
    tup = fit_seds(x, v, 2, seed=0, max_iter=5, init=(first.priors, first.means,
                                                      first.covariances))
    assert np.all(sym_max_eigenvalues(tup.A) <= -MARGIN * (1 - 1e-9))


def test_restarts_keep_the_best(demos):
    x, v = demos.positions[:, 1::2], demos.velocities[:, 1::2]
    best = fit_seds(x, v, 2, seed=1, max_iter=60, n_init=3)
    values = best.info["restart_values"]
    assert len(values) == 3
    assert np.isclose(best.objective_value, min(values))


def test_fit_seds_demos_returns_goal_centred_policy(demos):
    from dsrl_drake.policies.gmr import GmrPolicy

    sub = demos.subset([0, 1])
    pol = fit_seds_demos(sub, 2, seed=0, max_iter=100)
    res = fit_seds(sub.positions, sub.velocities, 2, seed=0, max_iter=100)
    assert isinstance(pol, GmrPolicy)
    np.testing.assert_allclose(pol.goal, sub.goal)
    np.testing.assert_allclose(pol.A0, res.A, atol=1e-10)
    np.testing.assert_allclose(pol.b0, 0.0, atol=1e-9)
    x = sub.positions.reshape(-1, 2)
    np.testing.assert_allclose(pol.velocity(x - sub.goal), res.velocity(x), atol=1e-9)
    absolute = res.to_policy(parameterization="absolute")
    np.testing.assert_allclose(absolute.theta, absolute.theta_abs)
    np.testing.assert_allclose(absolute.A, res.A, atol=1e-10)
    assert check_seds_conditions(pol.A0, pol.b0, margin=0.9 * res.margin, atol=1e-9)


# ------------------------------------------------------------------ checks / errors
def test_check_seds_conditions_detects_violations():
    A = np.array([[[-1.0, 3.0], [-3.0, -1.0]], [[-0.5, 0.0], [0.0, -2.0]]])
    goal = np.array([1.0, 2.0])
    b = -A @ goal
    assert check_seds_conditions(A, b, goal)
    assert check_seds_conditions(A, b, goal, margin=0.4)
    assert not check_seds_conditions(A, b, goal, margin=0.6)
    assert not check_seds_conditions(A, b + 1e-3, goal)
    bad = A.copy()
    bad[1, 0, 1] = bad[1, 1, 0] = 1.5  # sym part indefinite, though eigenvalues of A are < 0
    assert not check_seds_conditions(bad, -bad @ goal, goal)
    assert check_seds_conditions(A[:, :, :], np.zeros((2, 2)))  # goal-centred default
    np.testing.assert_allclose(sym_max_eigenvalues(A), [-1.0, -0.5])
    with pytest.raises(ValueError, match="square"):
        sym_max_eigenvalues(np.zeros((2, 2, 3)))
    with pytest.raises(ValueError, match="b must have"):
        check_seds_conditions(A, np.zeros((3, 2)))
    with pytest.raises(ValueError, match="margin"):
        check_seds_conditions(A, b, goal, margin=-1.0)


@pytest.mark.parametrize(
    ("kwargs", "exc", "match"),
    [
        (dict(xdot=np.zeros((10, 3))), ValueError, "xdot shape"),
        (dict(x=np.zeros(10)), ValueError, "x must have 2 or 3 dimensions"),
        (dict(x=np.full((10, 2), np.nan)), ValueError, "x contains non-finite"),
        (dict(xdot=np.array([[np.inf, 0.0]] * 10)), ValueError, "xdot contains non-finite"),
        (dict(n_components=12), ValueError, r"n_components \(12\) exceeds the number of samp"),
        (dict(n_components=0), ValueError, "n_components must be >= 1"),
        (dict(n_components=2.0), TypeError, "n_components must be an integer"),
        (dict(objective="em"), ValueError, "objective must be one of"),
        (dict(seed=None), ValueError, "seed"),
        (dict(margin=-0.1), ValueError, "margin must be non-negative"),
        (dict(max_iter=0), ValueError, "max_iter must be >= 1"),
        (dict(goal=np.zeros(3)), ValueError, "goal must have"),
        (dict(init="em"), TypeError, "init must be None"),
        (dict(n_init=0), ValueError, "n_init must be >= 1"),
        (dict(init=(np.ones(3), np.zeros((2, 4)), np.zeros((2, 4, 4)))), ValueError,
         "init priors"),
        (dict(x=[["a", "b"]] * 10), TypeError, "x must be a numeric array"),
    ],
)
def test_bad_inputs_raise_clear_errors(kwargs, exc, match):
    rng = np.random.default_rng(0)
    args = dict(x=rng.normal(size=(10, 2)), xdot=rng.normal(size=(10, 2)), n_components=2,
                seed=0)
    args.update(kwargs)
    x, xdot, k = args.pop("x"), args.pop("xdot"), args.pop("n_components")
    with pytest.raises(exc, match=match):
        fit_seds(x, xdot, k, **args)


def test_fit_seds_demos_rejects_non_demonstrations():
    with pytest.raises(TypeError, match="demos must be a Demonstrations"):
        fit_seds_demos(np.zeros((3, 10, 2)), 2, seed=0)


def test_result_is_a_frozen_dataclass(fit):
    assert isinstance(fit, SedsResult)
    with pytest.raises(AttributeError):
        fit.A = None
    np.testing.assert_allclose(fit.responsibilities(fit.goal).sum(), 1.0)
    np.testing.assert_allclose(fit.velocity(fit.goal), 0.0, atol=1e-12)


def _scoop_demos():
    """3-D demonstrations (x1, x2, phi) moving straight to the goal, phi turning."""
    from dsrl_drake.demos.demonstrations import Demonstrations

    t = np.linspace(0, 1, 60)
    pos, vel = [], []
    for k, start in enumerate(([-0.3, -0.1], [-0.25, -0.15], [-0.3, -0.05])):
        s = np.asarray(start)
        e = np.exp(-8 * t)[:, None]
        p = np.concatenate([s * e, (0.4 * (1 - t) + 0.05 * k)[:, None]], axis=1)
        v = np.concatenate([-8 * s * e, np.full((60, 1), -0.4)], axis=1)
        pos.append(p)
        vel.append(v)
    return Demonstrations(positions=np.array(pos), velocities=np.array(vel),
                          times=np.tile(t, (3, 1)))


def test_regress_outputs_is_the_weighted_regression_and_keeps_the_field():
    """New output blocks on a SEDS policy: their GMR prediction is sum_k h_k (B_k x + c_k)
    with (B_k, c_k) the h_k-weighted least squares (solved here by hand); the velocity
    block, the priors and the SEDS conditions are unchanged."""
    from dsrl_drake.policies.seds import regress_outputs

    demos = _scoop_demos()
    base = fit_seds_demos(
        type(demos)(positions=demos.positions[..., :2], velocities=demos.velocities[..., :2],
                    times=demos.times), 2, seed=0, max_iter=50)
    x = demos.positions[..., :2].reshape(-1, 2) - demos.goal[:2]
    y = np.stack([demos.velocities[..., 2].reshape(-1), 5.0 + x[:, 0]], axis=1)
    pol = regress_outputs(base, x, y, [("omega", 1), ("stiffness", 1)])
    assert [b for b, _ in pol.blocks] == ["velocity", "omega", "stiffness"]
    xq = np.random.default_rng(0).uniform(-0.3, 0.05, size=(50, 2))
    np.testing.assert_allclose(pol(xq)[:, :2], base(xq), rtol=0, atol=1e-12)
    np.testing.assert_allclose(pol.responsibilities(xq), base.responsibilities(xq),
                               rtol=0, atol=1e-12)
    h = base.responsibilities(x)
    X1 = np.column_stack([x, np.ones(len(x))])
    want = np.zeros((len(xq), 2))
    hq = base.responsibilities(xq)
    for k in range(2):
        W = h[:, k]
        beta = np.linalg.lstsq(X1 * np.sqrt(W)[:, None], y * np.sqrt(W)[:, None],
                               rcond=None)[0]
        want += hq[:, k:k + 1] * (np.column_stack([xq, np.ones(len(xq))]) @ beta)
    np.testing.assert_allclose(pol(xq)[:, 2:], want, rtol=1e-6, atol=1e-8)
    # stiffness = 5 + x1 is linear: every component reproduces it
    np.testing.assert_allclose(pol(xq)[:, 3], 5.0 + xq[:, 0], atol=1e-6)
    vel = pol.block_slices["velocity"]
    assert check_seds_conditions(pol.A[:, vel, :], pol.b[:, vel])
    with pytest.raises(ValueError, match="do not add up"):
        regress_outputs(base, x, y, [("omega", 1)])


def test_fit_seds_demos_with_integrated_extra_and_stiffness():
    demos = _scoop_demos()
    pol = fit_seds_demos(demos, 2, seed=0, max_iter=50, n_in=2, extra_names=["omega"],
                         default_stiffness=150.0)
    assert pol.n_in == 2 and dict(pol.blocks) == {"velocity": 2, "omega": 1, "stiffness": 1}
    x = demos.positions[..., :2].reshape(-1, 2) - demos.goal[:2]
    out = pol(x)
    np.testing.assert_allclose(out[:, 3], 150.0, atol=1e-6)         # the uniform s0
    np.testing.assert_allclose(out[:, 2], -0.4, atol=1e-6)           # the constant rate
    vel = pol.block_slices["velocity"]
    assert check_seds_conditions(pol.A[:, vel, :], pol.b[:, vel])
    with pytest.raises(ValueError, match="extra_names"):
        fit_seds_demos(demos, 2, seed=0, max_iter=5, n_in=2)
