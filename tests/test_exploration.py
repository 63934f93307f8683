"""Tests for dsrl_drake.learning.exploration (Rey Sec. 4.1-4.2)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dsrl_drake.learning.exploration import (
    DiagonalNoise,
    NoiseSampler,
    StableNoise,
    chi_mean_factor,
    homogeneous_variances,
    seds_conditions,
    velocity_noise_norm,
    velocity_noise_norm_map,
)
from dsrl_drake.learning.pi2 import Pi2Config, Pi2Learner
from dsrl_drake.policies.gmr import GmrPolicy, unpack_theta


# ----------------------------------------------------------------------------- helpers
def linear_gmm(A_list, mu_x, *, goal=None, sx=1.0, extra_rows=None, parameterization="delta"):
    """A GmrPolicy whose kernel k regresses exactly ``A_k (x - x*)``.

    Sigma_x = sx I, Sigma_yx = A Sigma_x, mu_y = A (mu_x - x*) (+ extra output rows
    ``extra_rows[k] = (C_k, c_k)``, giving y_extra = C_k x + c_k).
    """
    A_list = [np.asarray(A, float) for A in A_list]
    mu_x = np.asarray(mu_x, float)
    K, n = mu_x.shape
    goal = np.zeros(n) if goal is None else np.asarray(goal, float)
    means, covs = [], []
    for k in range(K):
        Ak = A_list[k]
        bk = -Ak @ goal
        if extra_rows is not None:
            C, c = extra_rows[k]
            Ak = np.vstack([Ak, C])
            bk = np.concatenate([bk, c])
        Sx = sx * np.eye(n)
        Syx = Ak @ Sx
        Sy = Ak @ Sx @ Ak.T + 0.1 * np.eye(Ak.shape[0])
        covs.append(np.block([[Sx, Syx.T], [Syx, Sy]]))
        means.append(np.concatenate([mu_x[k], Ak @ mu_x[k] + bk]))
    n_out = A_list[0].shape[0] + (0 if extra_rows is None else len(extra_rows[0][1]))
    blocks = None if extra_rows is None else (("velocity", n), ("stiffness", n_out - n))
    return GmrPolicy(np.ones(K), np.array(means), np.array(covs), n, blocks=blocks,
                     parameterization=parameterization)


def single_kernel(n, centre, A=None):
    A = -np.eye(n) if A is None else A
    return linear_gmm([A], [centre])


# ----------------------------------------------------------------------------- chi
def test_chi_mean_factor_known_values():
    assert chi_mean_factor(1) == pytest.approx(math.sqrt(2 / math.pi))
    assert chi_mean_factor(2) == pytest.approx(math.sqrt(math.pi / 2))  # Rayleigh
    assert chi_mean_factor(3) == pytest.approx(2 * math.sqrt(2 / math.pi))  # footnote 1
    rng = np.random.default_rng(0)
    for n in (4, 6):
        mc = np.linalg.norm(rng.standard_normal((200_000, n)), axis=1).mean()
        assert chi_mean_factor(n) == pytest.approx(mc, rel=5e-3)


# ----------------------------------------------------------------------------- diagonal
def test_diagonal_noise_shape_scale_and_seed():
    var = np.array([1.0, 4.0, 0.0])
    s = DiagonalNoise(var)
    assert isinstance(s, NoiseSampler) and not s.requires_convex_update
    e1 = s.sample(np.random.default_rng(3), None, 50_000, 0.25)
    e2 = s.sample(3, None, 50_000, 0.25)
    np.testing.assert_array_equal(e1, e2)
    assert e1.shape == (50_000, 3)
    np.testing.assert_allclose(e1.var(axis=0), 0.25 * var, rtol=0.03, atol=1e-12)
    assert np.all(e1[:, 2] == 0)
    u = DiagonalNoise.uniform(5, 2.0)
    np.testing.assert_array_equal(u.variances, np.full(5, 2.0))


def test_diagonal_noise_rejects_bad_input():
    with pytest.raises(ValueError, match="non-negative"):
        DiagonalNoise([1.0, -1.0])
    with pytest.raises(ValueError, match="variances"):
        DiagonalNoise([[1.0]])
    with pytest.raises(ValueError, match="seed is required"):
        DiagonalNoise([1.0]).sample(None, None, 2)
    with pytest.raises(ValueError, match="scale"):
        DiagonalNoise([1.0]).sample(0, None, 2, -1.0)


# ----------------------------------------------------------------------------- homogeneous
def test_homogeneous_variances_match_rey_eq_16_18_with_input_index():
    mu = np.array([[3.0, -2.0], [0.2, 5.0]])
    pol = linear_gmm([-np.eye(2), -2 * np.eye(2)], mu)
    mu_v = 0.7
    var = homogeneous_variances(pol, mu_v, floor=1.0)
    lay = pol.param_layout()
    s2 = 2 * mu_v**2 / (3 * math.pi)  # Eq. (18)
    for p in range(pol.n_params):
        k, c = lay.kernel[p], lay.col[p]
        if c < 0:
            assert var[p] == pytest.approx(s2)
        else:  # Eq. (16)-(17) with the INPUT index d (ERRATA), floored at 1
            assert var[p] == pytest.approx(s2 / max(abs(mu[k, c]), 1.0) ** 2)
    # A_{1,2} and A_{2,2} of kernel 0 share mu_2 (input index), not mu_1 (row index)
    i12 = np.flatnonzero((lay.kernel == 0) & (lay.row == 0) & (lay.col == 1))[0]
    i22 = np.flatnonzero((lay.kernel == 0) & (lay.row == 1) & (lay.col == 1))[0]
    assert var[i12] == var[i22] == pytest.approx(s2 / 4.0)


@pytest.mark.parametrize("n, centre", [(2, [4.0, -3.0]), (3, [2.0, -5.0, 3.0])])
def test_isolated_kernel_mean_noise_norm_equals_mu_v(n, centre):
    pol = single_kernel(n, centre)
    mu_v = 0.5
    var = homogeneous_variances(pol, mu_v)
    m = velocity_noise_norm(pol, var, np.array(centre), 40_000, seed=1)
    assert m == pytest.approx(mu_v, rel=0.05)
    # same with the noise scale alpha: norm scales with sqrt(alpha)
    m4 = velocity_noise_norm(pol, var, np.array(centre), 40_000, seed=2, scale=0.25)
    assert m4 == pytest.approx(0.5 * mu_v, rel=0.05)


def test_well_separated_kernels_each_get_mu_v_at_their_centre():
    centres = np.array([[-30.0, 10.0], [25.0, 20.0], [5.0, -40.0]])
    pol = linear_gmm([-np.eye(2)] * 3, centres, sx=1.0)
    var = homogeneous_variances(pol, 1.0)
    m = velocity_noise_norm(pol, var, centres, 20_000, seed=0)
    np.testing.assert_allclose(m, 1.0, rtol=0.05)


def test_relative_mode_uses_local_gmr_speed():
    centre = np.array([4.0, -3.0])
    A = np.array([[-1.0, 0.5], [-0.5, -2.0]])
    pol = single_kernel(2, centre, A)
    speed = np.linalg.norm(pol(centre))
    var = homogeneous_variances(pol, 0.1, mode="relative")
    lay = pol.param_layout()
    # authors' code: sigma_b^k = sqrt(2/(3 pi)) ||GMR(mu^k)|| * 0.1
    np.testing.assert_allclose(np.sqrt(var[lay.col < 0]),
                               math.sqrt(2 / (3 * math.pi)) * speed * 0.1)
    m = velocity_noise_norm(pol, var, centre, 40_000, seed=4)
    assert m == pytest.approx(0.1 * speed, rel=0.05)


def test_floor_bounds_variance_near_goal():
    pol = single_kernel(2, [0.0, 1e-9])
    var = homogeneous_variances(pol, 1.0, floor=0.5)
    assert np.all(np.isfinite(var))
    assert var.max() == pytest.approx(2 / (3 * math.pi) / 0.25)


def test_block_scales_for_stiffness_block():
    centre = np.array([3.0, 4.0])
    pol = linear_gmm([-np.eye(2)], [centre],
                     extra_rows=[(np.array([[0.5, 0.2]]), np.array([20.0]))])
    assert [b[0] for b in pol.blocks] == ["velocity", "stiffness"]
    var = homogeneous_variances(pol, 0.3, block_scales={"stiffness": 2.0})
    m_v = velocity_noise_norm(pol, var, centre, 40_000, seed=0)
    m_s = velocity_noise_norm(pol, var, centre, 40_000, seed=0, block="stiffness")
    assert m_v == pytest.approx(0.3, rel=0.05)
    assert m_s == pytest.approx(2.0, rel=0.05)  # chi with 1 dof (half-normal)
    # relative stiffness scale via a mapping
    var_r = homogeneous_variances(pol, 0.3, block_scales={"stiffness": {"mu": 0.1,
                                                                        "mode": "relative"}})
    s_here = np.linalg.norm(pol.predict(centre)["stiffness"])
    assert velocity_noise_norm(pol, var_r, centre, 40_000, seed=0, block="stiffness") \
        == pytest.approx(0.1 * s_here, rel=0.05)
    # explicit (hand-tuned) variances
    lay = pol.param_layout()
    n_s = int((lay.block == "stiffness").sum())
    var_e = homogeneous_variances(pol, 0.3, block_scales={"stiffness": np.full(n_s, 7.0)})
    np.testing.assert_array_equal(var_e[lay.block == "stiffness"], 7.0)
    np.testing.assert_array_equal(var_e[lay.block == "velocity"], var[lay.block == "velocity"])


def test_block_scales_errors():
    pol = linear_gmm([-np.eye(2)], [[3.0, 4.0]],
                     extra_rows=[(np.array([[0.5, 0.2]]), np.array([20.0]))])
    with pytest.raises(ValueError, match="stiffness"):
        homogeneous_variances(pol, 0.3)
    with pytest.raises(ValueError, match="unknown block names"):
        homogeneous_variances(pol, 0.3, block_scales={"stiffness": 1.0, "omega": 1.0})
    with pytest.raises(ValueError, match="velocity"):
        homogeneous_variances(pol, 0.3, block_scales={"stiffness": 1.0, "velocity": 1.0})
    with pytest.raises(ValueError, match="shape"):
        homogeneous_variances(pol, 0.3, block_scales={"stiffness": [1.0, 2.0]})
    with pytest.raises(ValueError, match="mode"):
        homogeneous_variances(pol, 0.3, mode="relativ", block_scales={"stiffness": 1.0})


# ----------------------------------------------------------------------------- maps
def test_noise_norm_map_layout_and_uniform_growth():
    pol = single_kernel(2, [1.0, 1.0])
    uni = DiagonalNoise.uniform(pol.n_params, 1.0)
    gx = np.array([-10.0, 0.0, 5.0, 20.0])
    gy = np.array([-3.0, 0.0, 8.0])
    mp = velocity_noise_norm_map(pol, uni, gx, gy, 2000, seed=0)
    assert mp.shape == (3, 4)
    assert mp[2, 3] == pytest.approx(
        velocity_noise_norm(pol, uni, np.array([20.0, 8.0]), 2000, seed=0))
    # Rey Fig. 5 (left): uniform noise grows with the distance from the origin; the
    # variance of each output is 1 + x1^2 + x2^2 -> mean norm sqrt(pi/2) sqrt(1 + |x|^2)
    X, Y = np.meshgrid(gx, gy)
    np.testing.assert_allclose(mp, math.sqrt(math.pi / 2) * np.sqrt(1 + X**2 + Y**2), rtol=0.06)
    pol3 = single_kernel(3, [1.0, 1.0, 1.0])
    with pytest.raises(ValueError, match="n_in == 2"):
        velocity_noise_norm_map(pol3, np.ones(pol3.n_params), gx, gy, 10, 0)


def test_tuned_noise_flatter_than_uniform_along_a_line():
    centres = np.array([[-20.0, 10.0], [-5.0, 5.0], [10.0, -2.0]])
    pol = linear_gmm([-np.eye(2)] * 3, centres, sx=30.0)
    pts = np.linspace(centres[0], centres[-1], 25)
    tuned = velocity_noise_norm(pol, homogeneous_variances(pol, 1.0), pts, 4000, seed=0)
    uni = velocity_noise_norm(pol, np.ones(pol.n_params), pts, 4000, seed=0)
    # exact at the centres, partially compensated in between (Rey Sec. 4.1): where two
    # kernels mix equally the noise adds as h1 eps1 + h2 eps2, so it dips below mu_v
    assert tuned[0] == pytest.approx(1.0, rel=0.05) and tuned[-1] == pytest.approx(1.0, rel=0.05)
    assert tuned.min() > 0.35 and tuned.max() < 1.5
    assert uni.max() / uni.min() > 2 * tuned.max() / tuned.min()


# ----------------------------------------------------------------------------- SEDS
def random_stable_A(rng, n, closeness=0.05):
    """A with sym part negative definite, largest eigenvalue -closeness (near the edge)."""
    Q, _ = np.linalg.qr(rng.standard_normal((n, n)))
    ev = -np.concatenate([[closeness], rng.uniform(0.5, 3.0, n - 1)])
    sym = Q @ np.diag(ev) @ Q.T
    W = rng.standard_normal((n, n))
    return sym + 2.0 * (W - W.T)


def test_seds_conditions_helper():
    A = np.array([[[-1.0, 3.0], [-3.0, -2.0]], [[1.0, 0.0], [0.0, -1.0]]])
    b = np.zeros((2, 2))
    me, res = seds_conditions(A, b)
    np.testing.assert_allclose(me, [-1.0, 1.0])
    np.testing.assert_allclose(res, 0.0)
    _, res = seds_conditions(A, b, goal=[1.0, 0.0])
    np.testing.assert_allclose(res, [3.0, 1.0])


@pytest.mark.parametrize("eta_rule", ["max", "halving"])
@pytest.mark.parametrize("n, goal", [(2, None), (3, [1.0, -2.0, 0.5])])
def test_stable_noise_every_sample_satisfies_seds(n, goal, eta_rule):
    rng = np.random.default_rng(7)
    K = 3
    As = [random_stable_A(rng, n) for _ in range(K)]
    pol = linear_gmm(As, rng.normal(size=(K, n)) * 3, goal=goal)
    g = np.zeros(n) if goal is None else np.asarray(goal)
    margin = 1e-3
    sampler = StableNoise(pol, np.full(pol.n_params, 0.5), margin, goal=g, eta_rule=eta_rule)
    assert sampler.requires_convex_update
    theta = pol.theta
    eps = sampler.sample(0, theta, 3000, 1.0)
    A_all = pol.A[None] + eps_to_A(eps, pol)
    b_all = pol.b[None] + unpack_theta(eps, K, n, n)[1]
    me, res = seds_conditions(A_all, b_all, goal=g)
    assert me.shape == (3000, K)
    assert np.all(me < -margin)
    assert np.max(res) < 1e-9
    # the same theta through the policy's own unpacking
    p0 = pol.with_theta(theta + eps[0])
    np.testing.assert_allclose(p0.A, A_all[0], atol=1e-12)
    # the raw (unshaped) noise of the same seed would often break condition 2 ...
    raw = DiagonalNoise(sampler.variances).sample(0, None, 3000, 1.0)
    me_raw, _ = seds_conditions(pol.A[None] + eps_to_A(raw, pol), b_all, goal=g)
    assert np.mean(me_raw >= -margin) > 0.1
    # ... and shaping keeps its antisymmetric part (Rey Eq. (21)-(22))
    dA, dA_raw = eps_to_A(eps, pol), eps_to_A(raw, pol)
    np.testing.assert_allclose(dA - np.swapaxes(dA, -1, -2),
                               dA_raw - np.swapaxes(dA_raw, -1, -2), atol=1e-12)
    if eta_rule == "halving":  # eta = 2^-m: the symmetric part is raw / 2^m
        sym, sym_raw = dA + np.swapaxes(dA, -1, -2), dA_raw + np.swapaxes(dA_raw, -1, -2)
        ratio = np.abs(sym).sum(axis=(-1, -2)) / np.abs(sym_raw).sum(axis=(-1, -2))
        np.testing.assert_allclose(np.log2(ratio), np.round(np.log2(ratio)), atol=1e-9)


def eps_to_A(eps, pol):
    A, _ = unpack_theta(eps, pol.n_components, pol.n_out, pol.n_in)
    return A[..., :pol.n_in, :]


def test_stable_noise_is_plain_noise_when_no_shrinking_needed():
    pol = linear_gmm([-5 * np.eye(2)] * 2, [[1.0, 2.0], [-3.0, 1.0]])
    var = np.full(pol.n_params, 1e-4)
    st = StableNoise(pol, var, 1e-6)
    raw = DiagonalNoise(var).sample(11, None, 200, 1.0)
    got = st.sample(11, pol.theta, 200, 1.0)
    lay = pol.param_layout()
    A_idx = lay.col >= 0
    np.testing.assert_allclose(got[:, A_idx], raw[:, A_idx], rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(got[:, ~A_idx], 0.0, atol=1e-15)  # b = -eps_A x*, x* = 0


def test_stable_noise_leaves_stiffness_rows_free():
    rng = np.random.default_rng(1)
    pol = linear_gmm([random_stable_A(rng, 2)], [[1.0, 2.0]],
                     extra_rows=[(np.array([[0.5, 0.2]]), np.array([20.0]))])
    var = np.full(pol.n_params, 1.0)
    st = StableNoise(pol, var, 1e-3)
    got = st.sample(5, pol.theta, 100)
    raw = DiagonalNoise(var).sample(5, None, 100)
    s_rows = pol.param_layout().block == "stiffness"
    np.testing.assert_array_equal(got[:, s_rows], raw[:, s_rows])


def test_stable_noise_rejects_unstable_policy_and_bad_args():
    pol = linear_gmm([np.array([[0.1, 0.0], [0.0, -1.0]])], [[1.0, 2.0]])
    st = StableNoise(pol, np.ones(pol.n_params), 1e-3)
    with pytest.raises(ValueError, match="SEDS condition 2"):
        st.sample(0, pol.theta, 5)
    with pytest.raises(ValueError, match="eta_rule"):
        StableNoise(pol, np.ones(pol.n_params), eta_rule="bisect")
    with pytest.raises(ValueError, match="n_params"):
        StableNoise(pol, np.ones(3))


def test_thousands_of_pibb_updates_keep_seds():
    """Rey Eq. (28): PI^BB updates are convex combinations, so SEDS holds after each."""
    rng = np.random.default_rng(3)
    K, n = 2, 2
    pol = linear_gmm([random_stable_A(rng, n, 0.2) for _ in range(K)],
                     rng.normal(size=(K, n)) * 3)
    margin = 1e-4
    st = StableNoise(pol, np.full(pol.n_params, 0.3), margin)
    target = rng.normal(size=pol.n_params) * 3  # pulls theta towards instability
    cfg = Pi2Config(n_rollouts=4, annealing="none", seed=5, n_elite=1, include_nominal=True)
    lrn = Pi2Learner(pol.theta, st, cfg)
    worst = -np.inf
    for _ in range(2000):
        thetas, _ = lrn.ask()
        lrn.tell({"terminal": ((thetas - target) ** 2).sum(axis=1)})
        p = pol.with_theta(lrn.theta)
        me, res = seds_conditions(p.A, p.b)
        worst = max(worst, me.max())
        assert np.all(me < -margin) and res.max() < 1e-9
    assert worst > -0.2  # the learner did push towards the stability boundary


def test_learner_refuses_stable_noise_with_pi2_or_bounds():
    pol = linear_gmm([-np.eye(2)], [[1.0, 2.0]])
    st = StableNoise(pol, np.ones(pol.n_params))
    with pytest.raises(ValueError, match="Eq. \\(28\\)"):
        Pi2Learner.from_policy(pol, st, Pi2Config(update="pi2"))
    with pytest.raises(ValueError, match="bounds"):
        Pi2Learner(pol.theta, st, Pi2Config(bounds=(-1.0, 1.0)))
