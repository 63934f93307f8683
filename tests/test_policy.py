import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dsrl_drake.demos.demonstrations import Demonstrations
from dsrl_drake.policies.gmr import GmrPolicy, pack_theta, rollout, unpack_theta


def test_attributes_and_shapes(nshape_policy):
    p = nshape_policy
    assert (p.n_in, p.n_out, p.n_components, p.n_params) == (2, 2, 4, 24)
    assert p.priors.shape == (4,) and p.means.shape == (4, 4) and p.covariances.shape == (4, 4, 4)
    assert p.A.shape == (4, 2, 2) and p.b.shape == (4, 2)
    np.testing.assert_array_equal(p.theta, np.zeros(24))  # delta parameterization


def test_responsibilities_sum_to_one_even_far_away(nshape_policy, rng):
    x = rng.normal(size=(50, 2)) * 40
    far = np.array([[1e5, -1e5], [1e8, 1e8]])
    for pts in (x, far):
        h = nshape_policy.responsibilities(pts)
        assert np.all(np.isfinite(h))
        np.testing.assert_allclose(h.sum(-1), 1.0, rtol=1e-12)


def test_gmr_matches_eq1_by_hand(nshape_policy, rng):
    p = nshape_policy
    x = rng.normal(size=2) * 20
    mu, S = p.means, p.covariances
    def dens(k):
        e = x - mu[k, :2]
        q = e @ np.linalg.solve(S[k, :2, :2], e)
        return np.exp(-0.5 * q) / np.sqrt(np.linalg.det(2 * np.pi * S[k, :2, :2]))

    w = np.array([p.priors[k] * dens(k) for k in range(4)])
    h = w / w.sum()
    v = sum(h[k] * (mu[k, 2:] + S[k, 2:, :2] @ np.linalg.solve(S[k, :2, :2], x - mu[k, :2]))
            for k in range(4))
    np.testing.assert_allclose(p.responsibilities(x), h, rtol=1e-10)
    np.testing.assert_allclose(p(x), v, rtol=1e-10)


@pytest.mark.parametrize("parameterization", ["delta", "absolute"])
def test_f_plus_G_theta_equals_policy(nshape_policy, rng, parameterization):
    p = nshape_policy.with_parameterization(parameterization)
    x = rng.normal(size=(3, 11, 2)) * 30
    theta = p.theta + rng.normal(size=p.n_params)
    q = p.with_theta(theta)
    lhs = q.f(x) + np.einsum("...op,p->...o", q.control_matrix(x), q.theta)
    np.testing.assert_allclose(lhs, q(x), rtol=1e-12, atol=1e-12 * np.abs(q(x)).max())


def test_parameterizations_agree_and_theta0(nshape_policy):
    p = nshape_policy
    a = p.with_parameterization("absolute")
    np.testing.assert_allclose(a.theta, pack_theta(p.A0, p.b0))
    np.testing.assert_array_equal(a.theta0, a.theta)
    x = np.array([[-30.0, -20.0]])
    np.testing.assert_allclose(a(x), p(x), rtol=1e-13)


def test_theta_packing_order_matches_eq_11_and_45():
    K, n_out, n_in = 2, 3, 2  # 2-D velocity + one stiffness row
    A = np.arange(K * n_out * n_in, dtype=float).reshape(K, n_out, n_in)
    b = 100 + np.arange(K * n_out, dtype=float).reshape(K, n_out)
    th = pack_theta(A, b)
    # theta^k = [A11 A12 A21 A22 A31 A32 b1 b2 b3]
    np.testing.assert_array_equal(th[:9], [0, 1, 2, 3, 4, 5, 100, 101, 102])
    np.testing.assert_array_equal(th[9:], [6, 7, 8, 9, 10, 11, 103, 104, 105])
    A2, b2 = unpack_theta(th, K, n_out, n_in)
    np.testing.assert_array_equal(A2, A)
    np.testing.assert_array_equal(b2, b)


def test_param_layout(nshape_policy):
    lay = nshape_policy.param_layout()
    assert lay.kernel.shape == (24,)
    np.testing.assert_array_equal(lay.kernel[:6], 0)
    np.testing.assert_array_equal(lay.row[:6], [0, 0, 1, 1, 0, 1])
    np.testing.assert_array_equal(lay.col[:6], [0, 1, 0, 1, -1, -1])
    assert set(lay.block) == {"velocity"}


@settings(max_examples=30, deadline=None)
@given(st.integers(1, 4), st.integers(1, 3), st.integers(0, 10_000))
def test_control_matrix_structure(n_in, n_out_extra, seed):
    rng = np.random.default_rng(seed)
    K = 3
    D = n_in + n_in + n_out_extra
    L = rng.normal(size=(K, D, D))
    covs = L @ np.swapaxes(L, 1, 2) + D * np.eye(D)
    blocks = (("velocity", n_in), ("stiffness", n_out_extra))
    p = GmrPolicy(np.ones(K), rng.normal(size=(K, D)), covs, n_in, blocks=blocks,
                  parameterization="absolute", theta=rng.normal(size=K * (D - n_in) * (n_in + 1)))
    x = rng.normal(size=(5, n_in))
    G = p.control_matrix(x)
    assert G.shape == (5, D - n_in, p.n_params)
    np.testing.assert_allclose(np.einsum("nop,p->no", G, p.theta), p(x), rtol=1e-10, atol=1e-10)


def test_one_component_recovers_linear_system():
    A_true = np.array([[-1.0, 2.0], [-3.0, -0.5]])
    rng = np.random.default_rng(3)
    x = rng.uniform(-1, 1, size=(4, 50, 2))
    xdot = x @ A_true.T
    t = np.tile(np.arange(50) * 0.1, (4, 1))
    d = Demonstrations(x, xdot, t)
    p = GmrPolicy.fit(d, 1, seed=0, reg_covar=1e-12, goal=np.zeros(2))
    np.testing.assert_allclose(p.A0[0], A_true, rtol=1e-6, atol=1e-6 * np.abs(A_true).max())
    np.testing.assert_allclose(p.b0[0], 0.0, atol=1e-6)


def test_fit_default_stiffness_and_extra_outputs():
    rng = np.random.default_rng(0)
    pos = np.cumsum(rng.normal(size=(2, 60, 3)), axis=1) * 0.01
    t = np.tile(np.arange(60) * 0.05, (2, 1))
    d = Demonstrations(pos, np.gradient(pos, 0.05, axis=1), t)
    p = GmrPolicy.fit(d, 2, seed=1, n_in=2, extra_names=("omega",), default_stiffness=400.0)
    assert p.blocks == (("velocity", 2), ("omega", 1), ("stiffness", 1))
    assert p.n_integrated == 3 and p.n_out == 4
    s = p.predict(rng.normal(size=(7, 2)) * 0.01)["stiffness"]
    np.testing.assert_allclose(s, 400.0, rtol=1e-9)
    q = GmrPolicy.fit(d, 2, seed=1, n_in=2, extra_names=("omega",),
                      default_stiffness=[150.0, 300.0])
    np.testing.assert_allclose(q.predict(np.zeros(2))["stiffness"], [150.0, 300.0], rtol=1e-9)


def test_fit_is_seeded(nshape_demos):
    a = GmrPolicy.fit(nshape_demos, 4, seed=7)
    b = GmrPolicy.fit(nshape_demos, 4, seed=7)
    np.testing.assert_array_equal(a.means, b.means)


def test_bad_inputs_raise_clear_errors(nshape_policy, nshape_demos):
    p = nshape_policy
    with pytest.raises(ValueError, match="fewer than n_components"):
        GmrPolicy.fit(nshape_demos.subset([0]), 500, seed=0)
    with pytest.raises(ValueError, match="x has last dimension 3.*n_in = 2"):
        p(np.zeros(3))
    with pytest.raises(ValueError, match="x contains non-finite"):
        p(np.array([np.nan, 0.0]))
    with pytest.raises(ValueError, match="theta has size 5.*24 parameters"):
        p.with_theta(np.zeros(5))
    with pytest.raises(ValueError, match="theta contains non-finite"):
        p.with_theta(np.full(24, np.inf))
    bad = p.covariances.copy()
    bad[2] = -np.eye(4)
    with pytest.raises(ValueError, match="component 2 is not positive definite"):
        GmrPolicy(p.priors, p.means, bad, 2)
    with pytest.raises(ValueError, match="parameterization"):
        GmrPolicy(p.priors, p.means, p.covariances, 2, parameterization="relative")
    with pytest.raises(TypeError, match="Demonstrations"):
        GmrPolicy.fit(np.zeros((3, 4)), 2, seed=0)
    with pytest.raises(ValueError, match="seed is required"):
        GmrPolicy.fit(nshape_demos, 2, seed=None)


def test_save_load_roundtrip(nshape_policy, tmp_path, rng):
    q = nshape_policy.with_theta(rng.normal(size=24) * 0.1)
    path = q.save(tmp_path / "p.npz")
    r = GmrPolicy.load(path)
    x = rng.normal(size=(9, 2)) * 20
    np.testing.assert_array_equal(r(x), q(x))
    np.testing.assert_array_equal(r.theta, q.theta)
    with np.load(path, allow_pickle=False) as z:  # no object arrays inside
        assert all(z[k].dtype != object for k in z.files)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["p.npz"]  # no temporary left


def test_load_names_a_truncated_or_foreign_file(nshape_policy, tmp_path):
    path = nshape_policy.save(tmp_path / "p.npz")
    path.write_bytes(path.read_bytes()[:100])  # truncated mid-archive
    with pytest.raises(ValueError, match="p.npz"):
        GmrPolicy.load(path)
    np.savez(tmp_path / "other.npz", a=np.zeros(3))
    with pytest.raises(ValueError, match=r"other\.npz: not a GmrPolicy archive"):
        GmrPolicy.load(tmp_path / "other.npz")
    with pytest.raises(FileNotFoundError, match="policy file not found"):
        GmrPolicy.load(tmp_path / "missing.npz")


def test_rollout_batched_equals_loop(nshape_policy, rng):
    p = nshape_policy
    thetas = rng.normal(size=(6, 24)) * 0.05
    x0 = np.array([-40.0, -42.0])
    tr = rollout(p, x0, 0.02, 50, thetas=thetas)
    assert tr.shape == (6, 51, 2)
    for r in range(6):
        q = p.with_theta(thetas[r])
        x = x0.copy()
        for _ in range(50):
            x = x + q(x) * 0.02
        np.testing.assert_allclose(tr[r, -1], x, rtol=1e-12)
    tr2, outs = rollout(p, np.stack([x0, x0 + 1]), 0.02, 10, return_outputs=True)
    assert tr2.shape == (2, 11, 2) and outs.shape == (2, 10, 2)
    np.testing.assert_allclose(tr2[:, 1], tr2[:, 0] + outs[:, 0] * 0.02)


def test_demonstrated_policy_reaches_goal(nshape_policy, nshape_demos):
    x0 = nshape_demos.positions[:, 0].mean(0)
    tr = rollout(nshape_policy, x0, 0.01, 1500)
    assert np.linalg.norm(tr[-1]) < 0.05 * np.linalg.norm(x0)
