"""Tests for dsrl_drake.learning.pi2 (Rey Alg. 1, Buchli Table 1)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import dsrl_drake.learning.pi2.control as pi2control
from dsrl_drake.learning.exploration import DiagonalNoise, homogeneous_variances
from dsrl_drake.learning.pi2 import (
    Pi2Config,
    Pi2Learner,
    RolloutResult,
    control_cost_per_step,
    cost_weights,
    exploration_scale,
    project_noise,
    projection_matrix,
    weights_entropy,
)
from dsrl_drake.policies.gmr import GmrPolicy, rollout


# ----------------------------------------------------------------------------- helpers
def quad_result(thetas, target):
    """Terminal-only cost ||theta - target||^2 (no states needed when R = 0)."""
    return {"terminal": ((np.asarray(thetas) - target) ** 2).sum(axis=1)}


def small_policy(seed=0, K=3):
    rng = np.random.default_rng(seed)
    means = np.c_[rng.normal(size=(K, 2)) * 4, rng.normal(size=(K, 2))]
    covs = np.stack([np.diag([4.0, 4.0, 1.0, 1.0])] * K)
    return GmrPolicy(np.ones(K), means, covs, 2)


def policy_result(pol, thetas, x0=(8.0, 4.0), n_steps=40, dt=0.1):
    tr = rollout(pol, np.asarray(x0), dt, n_steps, thetas=thetas)
    acc = 1e-2 * np.linalg.norm(np.diff(tr, axis=1), axis=-1)          # (N, n_steps)
    return RolloutResult(costs={"acc": acc}, terminal={"goal": (tr[:, -1] ** 2).sum(-1)},
                         states=tr)                                     # n_steps + 1 states


# ----------------------------------------------------------------------------- weights
def test_pibb_weights_match_hand_computation():
    S = np.array([1.0, 2.0, 3.0, 5.0])
    w, lam, nf = cost_weights(S)
    assert lam == pytest.approx(0.4)  # (max - min)/10, Rey Alg. 1 line 19
    e = np.exp(-(S - 1.0) / 0.4)
    np.testing.assert_allclose(w, e / e.sum(), rtol=1e-14)
    assert nf == 0
    # shift invariance (log-sum-exp) and no overflow for large costs
    w2, _, _ = cost_weights(S + 1e8)
    np.testing.assert_allclose(w2, w, rtol=1e-6)


def test_learner_pibb_update_is_weighted_raw_noise():
    P = 4
    cfg = Pi2Config(n_rollouts=6, seed=3, annealing="none")
    lrn = Pi2Learner(np.zeros(P), DiagonalNoise(np.ones(P)), cfg)
    target = np.array([1.0, -2.0, 0.5, 0.0])
    thetas, eps = lrn.ask()
    np.testing.assert_array_equal(thetas, eps)
    S = ((thetas - target) ** 2).sum(1)
    rec = lrn.tell(quad_result(thetas, target))
    lam = (S.max() - S.min()) / 10
    w = np.exp(-(S - S.min()) / lam)
    w /= w.sum()
    np.testing.assert_allclose(lrn.theta, w @ eps, rtol=1e-12)  # Rey Alg. 1 line 23
    assert rec["lambda"] == pytest.approx(lam)
    assert rec["weights_entropy"] == pytest.approx(-(w * np.log(w)).sum())
    assert rec["total/mean"] == pytest.approx(S.mean())
    assert rec["total/median"] == pytest.approx(np.median(S))
    assert math.isnan(rec["total/noiseless"])


def test_lambda_rules():
    S = np.array([0.0, 1.0, 2.0, 10.0])
    _, lam, _ = cost_weights(S, "range", 10.0)
    assert lam == pytest.approx(1.0)
    _, lam, _ = cost_weights(S, "median", 10.0)
    assert lam == pytest.approx(0.15)  # (median 1.5 - min 0)/10
    w, lam, _ = cost_weights(S, "median", 1.0)
    e = np.exp(-S / 1.5)
    np.testing.assert_allclose(w, e / e.sum())
    # median == min (more than half tie at the minimum): falls back to the range rule
    _, lam, _ = cost_weights(np.array([0.0, 0.0, 0.0, 4.0]), "median")
    assert lam == pytest.approx(0.4)
    # batched along leading axes
    w, lam, _ = cost_weights(np.stack([S, 2 * S]))
    np.testing.assert_allclose(lam, [1.0, 2.0])
    np.testing.assert_allclose(w[0], w[1])
    with pytest.raises(ValueError, match="temperature"):
        cost_weights(S, "mean")


@settings(max_examples=200, deadline=None)
@given(st.lists(st.one_of(st.floats(-1e12, 1e12), st.just(np.nan), st.just(np.inf)),
                min_size=1, max_size=12),
       st.sampled_from(["range", "median"]), st.floats(0.1, 100.0))
def test_weights_always_a_finite_distribution(costs, rule, h):
    S = np.array(costs)
    w, lam, nf = cost_weights(S, rule, h)
    assert np.all(np.isfinite(w)) and np.all(w >= 0)
    assert w.sum() == pytest.approx(1.0)
    assert nf == np.sum(~np.isfinite(S)) and np.isfinite(lam) and lam >= 0
    fin = np.isfinite(S)
    if fin.any():  # the best finite rollout has the largest weight
        assert w[np.argmin(np.where(fin, S, np.inf))] == pytest.approx(w.max())


@pytest.mark.parametrize("rule", ["range", "median"])
def test_equal_costs_give_uniform_weights(rule):
    w, lam, _ = cost_weights(np.full(7, 3.25), rule)
    np.testing.assert_allclose(w, 1 / 7)
    assert lam == 0
    assert weights_entropy(w) == pytest.approx(math.log(7))


def test_non_finite_costs_are_worst_and_never_reach_theta():
    S = np.array([1.0, np.nan, 3.0, np.inf, -np.inf])
    w, lam, nf = cost_weights(S)
    assert nf == 3
    ref, _, _ = cost_weights(np.array([1.0, 3.0, 3.0, 3.0, 3.0]))
    np.testing.assert_allclose(w, ref)
    # in the learner
    P = 3
    lrn = Pi2Learner(np.zeros(P), DiagonalNoise(np.ones(P)), Pi2Config(n_rollouts=5, seed=1))
    thetas, eps = lrn.ask()
    rec = lrn.tell({"terminal": S})
    assert rec["n_failed"] == 3 and not rec["skipped"]
    assert np.all(np.isfinite(lrn.theta))
    np.testing.assert_allclose(lrn.theta, ref @ eps)
    assert rec["total/mean"] == pytest.approx(2.0)  # finite values only
    # every rollout failed: the update is skipped
    before = lrn.theta
    lrn.ask()
    rec = lrn.tell({"terminal": np.full(5, np.nan)})
    assert rec["skipped"] and rec["n_failed"] == 5
    np.testing.assert_array_equal(lrn.theta, before)
    assert math.isnan(rec["total/mean"])


def test_diverged_states_count_as_failed():
    pol = small_policy()
    var = homogeneous_variances(pol, 0.2)
    lrn = Pi2Learner.from_policy(pol, DiagonalNoise(var), Pi2Config(n_rollouts=4, R=1e-3))
    thetas, _ = lrn.ask()
    res = policy_result(pol, thetas)
    res.states[1, 5:] = np.nan
    rec = lrn.tell(res)
    assert rec["n_failed"] == 1
    assert np.all(np.isfinite(lrn.theta))


# ----------------------------------------------------------------------------- annealing
def test_annealing_schedules():
    alphas = [exploration_scale(n, "rey") for n in range(1, 13)]
    expected = [1, 1 / 2, 1 / 3, 1 / 4, 1 / 5, 1 / 6, 1 / 7, 1 / 8, 1 / 9, 0.1, 0.1, 0.1]
    np.testing.assert_allclose(alphas, expected)
    np.testing.assert_allclose([exploration_scale(n, "decay", gamma=0.98) for n in (1, 2, 5)],
                               [1.0, 0.98, 0.98**4])
    assert exploration_scale(7, "none") == 1.0
    with pytest.raises(ValueError, match="n_iter"):
        exploration_scale(0)


@pytest.mark.parametrize("annealing", ["rey", "decay"])
def test_learner_noise_scaled_by_alpha_and_seeded(annealing):
    """eps of rollout r in update u: sqrt(alpha_u) sigma z, z from SeedSequence(seed, (u, r, 0))."""
    P, seed = 5, 42
    var = np.linspace(0.5, 2.0, P)
    cfg = Pi2Config(n_rollouts=3, seed=seed, annealing=annealing, gamma=0.9)
    lrn = Pi2Learner(np.zeros(P), DiagonalNoise(var), cfg)
    for u in range(12):
        theta = lrn.theta
        _, eps = lrn.ask()
        alpha = max(1 / (u + 1), 0.1) if annealing == "rey" else 0.9**u
        for r in range(3):
            z = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(u, r, 0))) \
                .standard_normal((1, P))[0]
            np.testing.assert_allclose(eps[r], np.sqrt(alpha * var) * z, rtol=1e-12)
        rec = lrn.tell(quad_result(theta + eps, np.ones(P)))
        assert rec["alpha"] == pytest.approx(alpha)
    seeds = lrn.rollout_seeds()
    assert len(seeds) == 3 and seeds[1].spawn_key == (12, 1, 1)


# ----------------------------------------------------------------------------- M and control cost
def test_projection_properties():
    rng = np.random.default_rng(0)
    P, n_out = 8, 3
    G = rng.normal(size=(5, n_out, P))
    for R in (1.0, 0.3, rng.uniform(0.1, 2.0, P)):
        M = projection_matrix(G, R)
        np.testing.assert_allclose(M @ M, M, atol=1e-10)  # idempotent
        eps = rng.normal(size=(5, P))
        Me = project_noise(G, eps, R)
        np.testing.assert_allclose(Me, np.einsum("tij,tj->ti", M, eps), atol=1e-12)
        np.testing.assert_allclose(np.einsum("top,tp->to", G, Me),
                                   np.einsum("top,tp->to", G, eps), atol=1e-10)  # G M = G
        r = np.broadcast_to(R, (P,))
        # R M eps lies in the row space of G: M eps = R^-1 G^T y
        coef, *_ = np.linalg.lstsq(G[0].T, r * Me[0], rcond=None)
        np.testing.assert_allclose(G[0].T @ coef, r * Me[0], atol=1e-10)
    # M does not depend on the scale of R, and for R = c I is the orthogonal projector
    M = projection_matrix(G[0], 1.0)
    np.testing.assert_allclose(projection_matrix(G[0], 123.0), M, atol=1e-12)
    pinvG = np.linalg.pinv(G[0])
    np.testing.assert_allclose(M, pinvG @ G[0], atol=1e-10)


def test_projection_singular_G():
    P = 6
    # G -> 0 far from all Gaussians: M = 0
    np.testing.assert_array_equal(projection_matrix(np.zeros((2, P))), np.zeros((P, P)))
    # tiny but non-zero G (h ~ 1e-250): same projector as the unscaled G
    rng = np.random.default_rng(1)
    G = rng.normal(size=(2, P))
    np.testing.assert_allclose(projection_matrix(1e-250 * G), projection_matrix(G), atol=1e-10)
    # rank deficient (duplicate rows): still a projection onto the row space
    Gd = np.vstack([G[0], G[0], G[1]])
    M = projection_matrix(Gd)
    np.testing.assert_allclose(M @ M, M, atol=1e-10)
    np.testing.assert_allclose(M, projection_matrix(G), atol=1e-10)


def test_control_cost_hand_computation():
    g = np.array([[2.0, 1.0]])          # G: 1 x 2
    R = np.array([0.5, 2.0])
    theta = np.array([0.3, -0.4])
    eps = np.array([1.0, 2.0])
    Rinv = np.diag(1 / R)
    M = Rinv @ g.T @ g / (g @ Rinv @ g.T)
    u = theta + M @ eps
    expected = u @ np.diag(R) @ u
    assert control_cost_per_step(g, theta, eps, R) == pytest.approx(expected, rel=1e-12)
    # by hand: g eps = 4, g R^-1 g^T = 8.5, M eps = R^-1 g^T 4/8.5 = [16/8.5, 2/8.5]
    me = np.array([16 / 8.5, 2 / 8.5])
    assert expected == pytest.approx(0.5 * (0.3 + me[0]) ** 2 + 2 * (-0.4 + me[1]) ** 2)


def test_learner_control_cost_uses_visited_states():
    """control = 1/2 sum_t (theta + M_t eps)^T R (theta + M_t eps) with G = G(x_t)."""
    P = 2
    R = (0.5, 2.0)

    def cm(x):  # G(x) = [x1, 1] (..., 1, 2)
        x = np.asarray(x)
        return np.stack([x[..., 0], np.ones(x.shape[:-1])], axis=-1)[..., None, :]

    cfg = Pi2Config(n_rollouts=3, R=R, seed=0)
    lrn = Pi2Learner(np.array([0.3, -0.4]), DiagonalNoise(np.ones(P)), cfg, control_matrix=cm)
    thetas, eps = lrn.ask()
    T = 4
    states = np.random.default_rng(2).normal(size=(3, T, 1))
    costs = {"q": np.zeros((3, T))}
    rec = lrn.tell({"costs": costs, "terminal": np.zeros(3), "states": states})
    th0 = np.array([0.3, -0.4])
    ctrl = [0.5 * sum(control_cost_per_step(cm(states[r, t]), th0, eps[r], np.array(R))
                      for t in range(T)) for r in range(3)]
    assert rec["control/mean"] == pytest.approx(np.mean(ctrl), rel=1e-12)
    assert rec["total/median"] == pytest.approx(np.median(ctrl), rel=1e-12)


def test_chunking_over_time_gives_same_result(monkeypatch):
    pol = small_policy()
    var = homogeneous_variances(pol, 0.3)
    cfgs = [Pi2Config(n_rollouts=5, R=1e-3, seed=9), Pi2Config(n_rollouts=5, R=1e-3, seed=9,
                                                                update="pi2")]
    for cfg in cfgs:
        out = []
        for chunk in (2**21, 40):
            monkeypatch.setattr(pi2control, "CHUNK_ENTRIES", chunk)
            lrn = Pi2Learner.from_policy(pol, DiagonalNoise(var), cfg)
            for _ in range(2):
                thetas, _ = lrn.ask()
                lrn.tell(policy_result(pol, thetas))
            out.append((lrn.theta, lrn.history[-1]["control/mean"]))
        np.testing.assert_allclose(out[0][0], out[1][0], rtol=1e-12, atol=1e-15)
        assert out[0][1] == pytest.approx(out[1][1], rel=1e-12)


# ----------------------------------------------------------------------------- time-averaged PI2
def reference_pi2(theta, eps, q, term, states, cm, act, R, h=10.0):
    """Straight loops over Buchli Table 1 (one situation)."""
    N, T = q.shape
    P = theta.size
    r = np.broadcast_to(np.asarray(R, float), (P,))
    Rinv = np.diag(1 / r)
    Me = np.zeros((N, T, P))
    ups = np.zeros((N, T))
    for k in range(N):
        for i in range(T):
            G = cm(states[k, i])
            M = Rinv @ G.T @ np.linalg.pinv(G @ Rinv @ G.T) @ G
            Me[k, i] = M @ eps[k]
            u = theta + Me[k, i]
            ups[k, i] = u @ (r * u)
    num, den = np.zeros(P), np.zeros(P)
    for i in range(T):
        # Table 1: the control cost of step i itself is not in S(tau_i)
        S = np.array([term[k] + q[k, i:].sum() + 0.5 * ups[k, i + 1:].sum() for k in range(N)])
        lam = (S.max() - S.min()) / h
        Pk = np.exp(-(S - S.min()) / lam) if lam > 0 else np.ones(N)
        Pk /= Pk.sum()
        d = sum(Pk[k] * Me[k, i] for k in range(N))
        w = sum(Pk[k] * act(states[k, i]) for k in range(N))
        num += (T - i) * w * d
        den += (T - i) * w
    return np.where(den > 0, num / np.where(den > 0, den, 1), 0.0)


def test_time_averaged_terminal_only_equals_pibb_when_M_is_identity():
    """With G = I (M = I), unit activations and only a terminal cost, every step has the
    same cost-to-go, so the time average reduces to sum_r P_r eps_r."""
    P = 3

    def cm(x):
        return np.broadcast_to(np.eye(P), np.shape(x)[:-1] + (P, P))

    def act(x):
        return np.ones(np.shape(x)[:-1] + (P,))

    target = np.array([1.0, 2.0, -1.0])
    cfg = dict(n_rollouts=6, seed=4)
    a = Pi2Learner(np.zeros(P), DiagonalNoise(np.ones(P)), Pi2Config(update="pi2", **cfg),
                   control_matrix=cm, basis_activation=act)
    b = Pi2Learner(np.zeros(P), DiagonalNoise(np.ones(P)), Pi2Config(**cfg))
    for _ in range(3):
        ta, _ = a.ask()
        tb, _ = b.ask()
        np.testing.assert_allclose(ta, tb, rtol=1e-12, atol=1e-14)
        states = np.zeros((6, 10, 2))
        a.tell({"costs": {"q": np.zeros((6, 10))}, **quad_result(ta, target), "states": states})
        b.tell(quad_result(tb, target))
        np.testing.assert_allclose(a.theta, b.theta, rtol=1e-12)


def test_time_averaged_matches_reference_loops():
    rng = np.random.default_rng(5)
    P, N, T = 4, 5, 7

    def cm(x):  # G(x) = [x1 x2 0 1; 0 x1 1 x2]  (..., 2, 4)
        x = np.asarray(x)
        z, o = np.zeros(x.shape[:-1]), np.ones(x.shape[:-1])
        return np.stack([np.stack([x[..., 0], x[..., 1], z, o], -1),
                         np.stack([z, x[..., 0], o, x[..., 1]], -1)], axis=-2)

    def act(x):  # two "kernels" over the first coordinate
        x = np.asarray(x)
        h1 = 1 / (1 + np.exp(-3 * x[..., 0]))
        return np.stack([h1, h1, 1 - h1, 1 - h1], axis=-1)

    theta = rng.normal(size=P)
    R = 0.05
    cfg = Pi2Config(n_rollouts=N, update="pi2", R=R, seed=8, annealing="none")
    lrn = Pi2Learner(theta, DiagonalNoise(np.full(P, 0.5)), cfg, control_matrix=cm,
                     basis_activation=act)
    thetas, eps = lrn.ask()
    states = rng.normal(size=(N, T, 2))
    q = rng.uniform(0, 1, size=(N, T))
    term = rng.uniform(0, 3, size=N)
    lrn.tell({"costs": {"q": q}, "terminal": term, "states": states})
    expected = theta + reference_pi2(theta, eps, q, term, states, cm, act, R)
    np.testing.assert_allclose(lrn.theta, expected, rtol=1e-10, atol=1e-12)


class FixedNoise:
    """A sampler returning given noise rows in order (one row per sample call)."""

    requires_convex_update = False

    def __init__(self, rows):
        self.rows = [np.asarray(r, dtype=float) for r in rows]
        self.n_params = self.rows[0].size
        self.calls = 0

    def sample(self, rng, theta, n, scale=1.0):
        out = np.stack([self.rows[(self.calls + i) % len(self.rows)] for i in range(n)])
        self.calls += n
        return out


def _table1_by_hand(theta, eps, x, q, phi, R, control_from):
    """Buchli Table 1 written out with scalar loops; G(x) = [1, x] (one output), activation
    a(x) = [1, 1 + x^2]. ``control_from`` = 1 sums the control cost from j = i + 1 (Table 1),
    0 from j = i (the pre-fix code)."""
    N, T = len(q), len(q[0])
    P = len(theta)

    def M_eps(xv, e):  # M = R^-1 g g^T / (g^T R^-1 g) for the single row g = [1, x]
        g = [1.0, xv]
        den = sum(g[m] * g[m] / R[m] for m in range(P))
        ge = sum(g[m] * e[m] for m in range(P))
        return [g[p] / R[p] * ge / den for p in range(P)]

    def ups(k, j):
        me = M_eps(x[k][j], eps[k])
        return sum((theta[p] + me[p]) * R[p] * (theta[p] + me[p]) for p in range(P))

    num, den = [0.0] * P, [0.0] * P
    for i in range(T):
        S = []
        for k in range(N):
            s = phi[k]
            for j in range(i, T):
                s += q[k][j]
            for j in range(i + control_from, T):
                s += 0.5 * ups(k, j)
            S.append(s)
        lam = (max(S) - min(S)) / 10.0
        w = [math.exp(-(S[k] - min(S)) / lam) for k in range(N)]
        w = [v / sum(w) for v in w]
        for p in range(P):
            d_ip = sum(w[k] * M_eps(x[k][i], eps[k])[p] for k in range(N))
            a_ip = sum(w[k] * [1.0, 1.0 + x[k][i] ** 2][p] for k in range(N))
            num[p] += (T - i) * a_ip * d_ip
            den[p] += (T - i) * a_ip
    return np.array([num[p] / den[p] for p in range(P)])


def test_time_averaged_update_is_table_1_by_hand():
    """Buchli Table 1 with R > 0: S(tau_i) = phi + sum_{j>=i} q_j + 1/2 sum_{j>=i+1} Upsilon_j
    (the control cost of step i itself excluded), computed by hand and by the learner."""
    theta = [0.5, -0.25]
    eps = [[0.25, -0.5], [-0.375, 0.125], [0.5, 0.75]]            # exact in binary
    x = [[0.0, 1.0, -2.0], [0.5, -1.0, 1.5], [2.0, 0.25, -0.5]]   # (N, T) 1-D states
    q = [[0.2, 0.1, 0.4], [0.3, 0.5, 0.1], [0.1, 0.2, 0.2]]
    phi = [1.0, 0.4, 0.7]
    R = [0.5, 2.0]

    def cm(xs):
        xs = np.asarray(xs, dtype=float)
        return np.stack([np.ones(xs.shape[:-1]), xs[..., 0]], axis=-1)[..., None, :]

    def act(xs):
        xs = np.asarray(xs, dtype=float)
        return np.stack([np.ones(xs.shape[:-1]), 1.0 + xs[..., 0] ** 2], axis=-1)

    cfg = Pi2Config(n_rollouts=3, update="pi2", R=R, annealing="none", seed=0)
    lrn = Pi2Learner(theta, FixedNoise(eps), cfg, control_matrix=cm, basis_activation=act)
    _, got_eps = lrn.ask()
    np.testing.assert_array_equal(got_eps, eps)
    lrn.tell({"costs": {"q": np.array(q)}, "terminal": np.array(phi),
              "states": np.array(x)[..., None]})
    expected = _table1_by_hand(theta, eps, x, q, phi, R, control_from=1)
    np.testing.assert_allclose(lrn.theta - np.array(theta), expected, rtol=1e-12, atol=1e-15)
    # the pre-fix reading (control cost from j = i) is a different update: the test can fail
    wrong = _table1_by_hand(theta, eps, x, q, phi, R, control_from=0)
    assert np.max(np.abs(wrong - expected)) > 1e-4


def test_time_averaged_inactive_parameter_does_not_move():
    P = 3

    def cm(x):  # the third parameter never reaches the output
        G = np.zeros(np.shape(x)[:-1] + (2, P))
        G[..., 0, 0] = 1.0
        G[..., 1, 1] = 1.0
        return G

    def act(x):
        a = np.ones(np.shape(x)[:-1] + (P,))
        a[..., 2] = 0.0
        return a

    lrn = Pi2Learner(np.zeros(P), DiagonalNoise(np.ones(P)), Pi2Config(update="pi2", seed=1),
                     control_matrix=cm, basis_activation=act)
    thetas, _ = lrn.ask()
    lrn.tell({"costs": {"q": np.abs(thetas[:, :1]) * np.ones((1, 5))},
              "states": np.zeros((10, 5, 1))})
    assert lrn.theta[2] == 0.0
    assert np.any(lrn.theta[:2] != 0.0)


def test_time_averaged_with_real_policy_and_situations():
    pol = small_policy()
    var = homogeneous_variances(pol, 0.3)
    lrn = Pi2Learner.from_policy(pol, DiagonalNoise(var), Pi2Config(update="pi2", R=1e-3,
                                                                    n_rollouts=6))
    for _ in range(3):
        thetas, _ = lrn.ask()
        tr = rollout(pol, np.array([[8.0, 4.0], [-6.0, 5.0]])[None], 0.1, 30,
                     thetas=thetas[:, None])                         # (N, 2 situations, 31, 2)
        rec = lrn.tell({"costs": {"acc": np.linalg.norm(np.diff(tr, axis=2), axis=-1)},
                        "terminal": {"goal": (tr[:, :, -1] ** 2).sum(-1)}, "states": tr})
    assert np.all(np.isfinite(lrn.theta)) and rec["n_failed"] == 0


def test_pi2_requires_control_matrix_and_activation():
    with pytest.raises(ValueError, match="control_matrix"):
        Pi2Learner(np.zeros(2), DiagonalNoise(np.ones(2)), Pi2Config(update="pi2"))
    with pytest.raises(ValueError, match="basis_activation"):
        Pi2Learner(np.zeros(2), DiagonalNoise(np.ones(2)), Pi2Config(update="pi2"),
                   control_matrix=lambda x: np.zeros(np.shape(x)[:-1] + (1, 2)))
    with pytest.raises(ValueError, match="control_matrix is required"):
        Pi2Learner(np.zeros(2), DiagonalNoise(np.ones(2)), Pi2Config(R=0.1))


# ----------------------------------------------------------------------------- options
def test_elite_reuse_recomputes_eps_and_reuses_costs():
    P = 3
    target = np.array([2.0, -1.0, 0.5])
    cfg = Pi2Config(n_rollouts=4, n_elite=2, seed=11, annealing="none")
    lrn = Pi2Learner(np.zeros(P), DiagonalNoise(np.ones(P)), cfg)
    th0, _ = lrn.ask()
    S0 = ((th0 - target) ** 2).sum(1)
    rec0 = lrn.tell(quad_result(th0, target))
    assert rec0["n_rollouts"] == 4 and rec0["n_elite_reused"] == 0
    elite = th0[np.argsort(S0)[:2]]
    theta1 = lrn.theta
    th1, eps1 = lrn.ask()
    assert th1.shape == (4, P)  # elites are not rolled out again
    # the stored elite costs are reused: pass garbage-free new costs only
    rec1 = lrn.tell(quad_result(th1, target))
    assert rec1["n_rollouts"] == 6 and rec1["n_elite_reused"] == 2
    all_th = np.vstack([th1, elite])
    S = ((all_th - target) ** 2).sum(1)
    w, _, _ = cost_weights(S)
    np.testing.assert_allclose(lrn.theta, theta1 + w @ (all_th - theta1), rtol=1e-12)
    # mean/median statistics only over the executed rollouts
    assert rec1["total/mean"] == pytest.approx(S[:4].mean())


def test_elite_reuse_with_states_and_control_cost():
    pol = small_policy()
    var = homogeneous_variances(pol, 0.3)
    lrn = Pi2Learner.from_policy(pol, DiagonalNoise(var),
                                 Pi2Config(n_rollouts=4, n_elite=2, R=1e-2, seed=2))
    for _ in range(3):
        thetas, _ = lrn.ask()
        rec = lrn.tell(policy_result(pol, thetas))
    assert rec["n_rollouts"] == 6
    with pytest.raises(ValueError, match="identical structure"):
        thetas, _ = lrn.ask()
        lrn.tell(policy_result(pol, thetas, n_steps=20))


def test_bounds_clip_samples_and_theta():
    P = 4
    lo, hi = [-0.5, -1.0, 0.0, -2.0], 0.5
    cfg = Pi2Config(n_rollouts=8, bounds=(lo, hi), seed=0, annealing="none")
    lrn = Pi2Learner(np.zeros(P), DiagonalNoise(np.full(P, 25.0)), cfg)
    target = np.array([3.0, -3.0, -3.0, 3.0])
    for _ in range(10):
        thetas, eps = lrn.ask()
        assert np.all(thetas >= np.array(lo) - 0) and np.all(thetas <= hi)
        np.testing.assert_allclose(eps, thetas - lrn.theta)
        lrn.tell(quad_result(thetas, target))
        assert np.all(lrn.theta >= lo) and np.all(lrn.theta <= hi)
    np.testing.assert_allclose(lrn.theta, [0.5, -1.0, 0.0, 0.5], atol=0.2)
    with pytest.raises(ValueError, match="outside"):
        Pi2Learner(np.ones(P), DiagonalNoise(np.ones(P)), cfg)
    with pytest.raises(ValueError, match="entries"):
        Pi2Learner(np.zeros(3), DiagonalNoise(np.ones(3)), cfg)


def test_include_nominal_is_rollout_zero_and_the_evaluation():
    P = 3
    target = np.array([1.0, 1.0, 1.0])
    cfg = Pi2Config(n_rollouts=5, include_nominal=True, seed=3)
    lrn = Pi2Learner(np.full(P, 0.2), DiagonalNoise(np.ones(P)), cfg)
    for _ in range(3):
        theta = lrn.theta
        thetas, eps = lrn.ask()
        np.testing.assert_array_equal(thetas[0], theta)
        np.testing.assert_array_equal(eps[0], 0.0)
        rec = lrn.tell(quad_result(thetas, target))
        assert rec["total/noiseless"] == pytest.approx(((theta - target) ** 2).sum())
        assert rec["terminal/noiseless"] == rec["total/noiseless"]


def test_noiseless_passed_to_tell_or_attached_later():
    pol = small_policy()
    var = homogeneous_variances(pol, 0.3)
    R = 1e-2
    a = Pi2Learner.from_policy(pol, DiagonalNoise(var), Pi2Config(n_rollouts=4, R=R, seed=1))
    b = Pi2Learner.from_policy(pol, DiagonalNoise(var), Pi2Config(n_rollouts=4, R=R, seed=1))
    for _ in range(3):
        theta = a.theta
        ta, _ = a.ask()
        tb, _ = b.ask()
        ev = policy_result(pol, theta[None])
        ra = a.tell(policy_result(pol, ta), noiseless=ev)
        b.tell(policy_result(pol, tb))
        rb = b.attach_noiseless(ev)
        for k in ("acc", "goal", "control", "total"):
            assert ra[f"{k}/noiseless"] == pytest.approx(rb[f"{k}/noiseless"], rel=1e-12)
        n_steps = ev.costs["acc"].shape[1]
        assert ra["control/noiseless"] == pytest.approx(0.5 * n_steps * R * theta @ theta)
        assert ra["total/noiseless"] == pytest.approx(
            ev.costs["acc"].sum() + ev.terminal["goal"][0] + ra["control/noiseless"])


def test_ask_is_idempotent_and_tell_validates():
    lrn = Pi2Learner(np.zeros(2), DiagonalNoise(np.ones(2)), Pi2Config(n_rollouts=3))
    with pytest.raises(RuntimeError, match="ask"):
        lrn.tell({"terminal": np.zeros(3)})
    a, _ = lrn.ask()
    b, _ = lrn.ask()
    np.testing.assert_array_equal(a, b)
    with pytest.raises(ValueError, match="expected 3"):
        lrn.tell({"terminal": np.zeros(4)})
    with pytest.raises(ValueError, match="unknown keys"):
        lrn.tell({"terminal": np.zeros(3), "cost": {}})
    with pytest.raises(ValueError, match="reserved"):
        lrn.tell({"costs": {"total": np.zeros((3, 2))}})
    with pytest.raises(ValueError, match="no cost components"):
        lrn.tell({"costs": {}})
    lrn.tell({"terminal": np.zeros(3)})
    assert lrn.update_index == 1


# ----------------------------------------------------------------------------- checkpoints
@pytest.mark.parametrize("update", ["pibb", "pi2"])
def test_state_from_state_resume_is_bit_identical(tmp_path, update):
    pol = small_policy()
    var = homogeneous_variances(pol, 0.3)
    cfg = Pi2Config(n_rollouts=5, n_elite=2, include_nominal=update == "pibb", R=1e-3,
                    seed=123, update=update)

    def make(state=None):
        if state is None:
            return Pi2Learner.from_policy(pol, DiagonalNoise(var), cfg)
        ref = Pi2Learner.from_policy(pol, DiagonalNoise(var), cfg)
        return Pi2Learner.from_state(state, DiagonalNoise(var), ref.control_matrix,
                                     ref.basis_activation)

    def run(lrn, n):
        for _ in range(n):
            thetas, _ = lrn.ask()
            lrn.tell(policy_result(pol, thetas))

    full = make()
    run(full, 6)
    half = make()
    run(half, 3)
    half.ask()  # a pending ask is not part of the checkpoint
    path = tmp_path / "ckpt.npz"
    np.savez(path, **half.state())
    with np.load(path, allow_pickle=False) as data:
        resumed = make({k: data[k] for k in data.files})
    assert resumed.update_index == 3
    run(resumed, 3)
    np.testing.assert_array_equal(resumed.theta, full.theta)
    assert json.dumps(resumed.history) == json.dumps(full.history)


# ----------------------------------------------------------------------------- config
def test_config_from_dict_and_round_trip():
    d = {"n_rollouts": 20, "update": "pi2", "temperature": "median", "annealing": "decay",
         "gamma": 0.98, "n_elite": 4, "bounds": [[0.0, 1.0], None], "R": [1e-3, 2e-3],
         "seed": 7}
    c = Pi2Config.from_dict(d)
    assert c.bounds == ((0.0, 1.0), None) and c.R == (1e-3, 2e-3)
    assert Pi2Config.from_dict(json.loads(json.dumps(c.to_dict()))) == c


def test_config_rejects_unknown_keys_by_name():
    with pytest.raises(ValueError, match=r"Pi2Config: unknown key\(s\) \['lamda', 'nrollouts'\]"):
        Pi2Config.from_dict({"nrollouts": 5, "lamda": 1.0, "seed": 1})


@pytest.mark.parametrize("d, exc, msg", [
    ({"h": -1}, ValueError, r"^config\.pi2\.h: must be > 0\.0, got -1\.0$"),
    ({"n_rollouts": 2.5}, TypeError, r"^config\.pi2\.n_rollouts: must be an integer"),
    ({"bounds": [[0.0, "a"], None]}, TypeError,
     r"^config\.pi2\.bounds\[0\]\[1\]: must be a number"),
    ({"R": [0.0, 1.0]}, ValueError, r"^config\.pi2\.R: a diagonal mixing zero"),
    ({"include_nominal": True, "n_rollouts": 1}, ValueError,
     r"^config\.pi2\.n_rollouts: must be >= 2 with include_nominal"),
    ({"lamda": 1.0}, ValueError, r"^config\.pi2: unknown key\(s\) \['lamda'\]"),
])
def test_config_errors_carry_the_key_path(d, exc, msg):
    with pytest.raises(exc, match=msg):
        Pi2Config.from_dict(d, where="config.pi2")
    with pytest.raises(exc, match=msg.replace(r"config\.pi2", "Pi2Config")):
        Pi2Config.from_dict(d)


@pytest.mark.parametrize("kw, exc, msg", [
    ({"n_rollouts": "10"}, TypeError, "n_rollouts: must be an integer"),
    ({"n_rollouts": 10.0}, TypeError, "n_rollouts: must be an integer"),
    ({"n_rollouts": True}, TypeError, "n_rollouts: must be an integer"),
    ({"n_rollouts": 0}, ValueError, "n_rollouts: must be >= 1"),
    ({"update": "PI2"}, ValueError, "update: must be one of"),
    ({"update": 2}, TypeError, "update: must be a string"),
    ({"temperature": "max"}, ValueError, "temperature"),
    ({"h": 0}, ValueError, "h: must be >"),
    ({"h": "10"}, TypeError, "h: must be a number"),
    ({"annealing": "exp"}, ValueError, "annealing"),
    ({"gamma": 1.5}, ValueError, "gamma"),
    ({"n_elite": -1}, ValueError, "n_elite"),
    ({"include_nominal": 1}, TypeError, "include_nominal: must be a bool"),
    ({"include_nominal": True, "n_rollouts": 1}, ValueError, "include_nominal"),
    ({"bounds": (0.0,)}, TypeError, "bounds"),
    ({"bounds": ("a", 1.0)}, TypeError, "bounds"),
    ({"R": -1.0}, ValueError, "R: must be"),
    ({"R": [0.0, 1.0]}, ValueError, "mixing zero"),
    ({"R": "big"}, TypeError, "R: must be"),
    ({"seed": 1.5}, TypeError, "seed"),
    ({"seed": -1}, ValueError, "seed"),
])
def test_config_rejects_bad_values(kw, exc, msg):
    with pytest.raises(exc, match=msg):
        Pi2Config(**kw)
    with pytest.raises(exc, match=msg):
        Pi2Config.from_dict(kw)


def test_learner_rejects_mismatched_sampler_and_config_type():
    with pytest.raises(ValueError, match="n_params"):
        Pi2Learner(np.zeros(3), DiagonalNoise(np.ones(4)))
    with pytest.raises(TypeError, match="sample"):
        Pi2Learner(np.zeros(3), object())
    with pytest.raises(TypeError, match="config"):
        Pi2Learner(np.zeros(3), DiagonalNoise(np.ones(3)), config=[1])
    lrn = Pi2Learner(np.zeros(3), DiagonalNoise(np.ones(3)), {"n_rollouts": 4})
    assert lrn.config.n_rollouts == 4


def test_pibb_learns_viapoint_like_task():
    """End-to-end sanity: the total cost falls on a small GMR reaching task."""
    pol = small_policy()
    var = homogeneous_variances(pol, 0.3)
    lrn = Pi2Learner.from_policy(pol, DiagonalNoise(var), Pi2Config(n_rollouts=10, R=1e-4,
                                                                    include_nominal=True))
    for _ in range(25):
        thetas, _ = lrn.ask()
        lrn.tell(policy_result(pol, thetas))
    h = lrn.history
    assert h[-1]["total/noiseless"] < 0.5 * h[0]["total/noiseless"]
