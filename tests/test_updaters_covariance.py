"""Covariance-adapting updates (pibb-cma, pi2-cma, cma-es, cem) behind the ask/tell learner.

One update from known eps and costs against hand computations, the nominal rollout,
the eigenvalue floor, elites measured against the current mean, configuration, and
the split-run resume identity (theta and covariance to the bit).
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from dsrl_drake.learning.exploration import DiagonalNoise
from dsrl_drake.learning.pi2 import Pi2Config, Pi2Learner
from dsrl_drake.learning.pi2.covariance import (
    cem_weights,
    clamp_relative_eigenvalues,
    time_averaged_weights,
    weighted_second_moment,
)
from dsrl_drake.policies.gmr import GmrPolicy

VAR = np.array([1.0, 4.0])


def cfg(update, **kw):
    base = dict(n_rollouts=3, update=update, annealing="none", eigenvalue_floor=0.0, seed=3)
    base.update(kw)
    return Pi2Config(**base)


def told(learner, costs):
    thetas, eps = learner.ask()
    rec = learner.tell({"terminal": np.asarray(costs, float)})
    return thetas, eps, rec


# ------------------------------------------------------------------- pure helpers
def test_helpers_by_hand():
    Y = np.array([[1.0, 0.0], [0.0, 2.0], [1.0, 1.0]])
    w = np.array([0.5, 0.25, 0.25])
    # sum w Y Y^T = 0.5 [[1,0],[0,0]] + 0.25 [[0,0],[0,4]] + 0.25 [[1,1],[1,1]]
    np.testing.assert_allclose(weighted_second_moment(Y, w), [[0.75, 0.25], [0.25, 1.25]])
    # centred at the weighted mean (0.75, 0.75)
    m = np.array([0.75, 0.75])
    ref = sum(wk * np.outer(y - m, y - m) for wk, y in zip(w, Y))
    np.testing.assert_allclose(weighted_second_moment(Y, w, center=True), ref)
    wc, mu = cem_weights([3.0, 1.0, np.nan, 0.0, 2.0], 0.5)
    assert mu == 2
    np.testing.assert_array_equal(wc, [0.0, 0.5, 0.0, 0.5, 0.0])
    # floor relative to diag(var0): whitened eigenvalues (0.01, 2) -> (0.1, 2)
    var0 = np.array([4.0, 1.0])
    C = np.diag([0.04, 2.0])
    np.testing.assert_allclose(clamp_relative_eigenvalues(C, var0, 0.1), np.diag([0.4, 2.0]))
    np.testing.assert_allclose(clamp_relative_eigenvalues(C, var0, 0.1, 1.5),
                               np.diag([0.4, 1.5]))
    np.testing.assert_array_equal(clamp_relative_eigenvalues(C, var0, 0.0), C)


def test_time_averaged_weights_by_hand():
    # two rollouts, two steps; control cost 0: ctg_0 = phi + q0 + q1, ctg_1 = phi + q1
    q = np.array([[1.0, 0.0], [0.0, 1.0]])
    term = np.array([0.0, 0.0])
    ctl = np.zeros((2, 2))
    # step 0: cost-to-go (1, 1) -> uniform; step 1: (0, 1) -> lambda = 0.1, (1, e^-10)/Z
    p0 = np.array([0.5, 0.5])
    p1 = np.array([1.0, math.exp(-10.0)]) / (1.0 + math.exp(-10.0))
    np.testing.assert_allclose(time_averaged_weights(q, term, ctl, "range", 10.0),
                               (2 * p0 + 1 * p1) / 3, rtol=1e-14)


# ------------------------------------------------------------ one update by hand
def test_pibb_cma_one_update_by_hand():
    lr = Pi2Learner(np.array([0.5, -1.0]), DiagonalNoise(VAR), cfg("pibb-cma"))
    theta0 = lr.theta
    thetas, eps, rec = told(lr, [0.0, 1.0, 2.0])
    # lambda = (2 - 0) / 10; P_k ∝ exp(-S_k / 0.2) = (1, e^-5, e^-10)
    P = np.array([1.0, math.exp(-5), math.exp(-10)])
    P /= P.sum()
    np.testing.assert_allclose(lr.theta, theta0 + P @ eps, rtol=0, atol=1e-15)
    ref = sum(P[k] * np.outer(eps[k], eps[k]) for k in range(3))
    np.testing.assert_allclose(lr.covariance, ref, rtol=1e-12, atol=1e-15)
    assert rec["sigma"] == 1.0 and rec["cov_trace"] == pytest.approx(np.trace(ref))
    # the draws of the first update are N(0, diag(VAR)) from the rollouts' streams
    z = np.stack([np.random.default_rng(np.random.SeedSequence(3, spawn_key=(0, r, 0)))
                  .standard_normal(2) for r in range(3)])
    np.testing.assert_allclose(eps, z * np.sqrt(VAR), rtol=1e-14, atol=1e-15)


def test_covariance_rate_smooths():
    lr = Pi2Learner(np.zeros(2), DiagonalNoise(VAR), cfg("pibb-cma", covariance_rate=0.25))
    _, eps, _ = told(lr, [0.0, 0.0, 0.0])                 # equal costs: uniform weights
    ref = 0.75 * np.diag(VAR) + 0.25 * (eps.T @ eps) / 3
    np.testing.assert_allclose(lr.covariance, ref, rtol=1e-12)


def test_nominal_is_left_out_of_the_covariance():
    """With include_nominal, the nominal (eps = 0) weighs in the mean step only."""
    lr = Pi2Learner(np.zeros(2), DiagonalNoise(VAR),
                    cfg("pibb-cma", n_rollouts=4, include_nominal=True))
    _, eps, _ = told(lr, [0.0, 1.0, 1.5, 2.0])            # the nominal is the best
    assert np.all(eps[0] == 0)
    P = np.exp(-np.array([0.0, 1.0, 1.5, 2.0]) / 0.2)
    P /= P.sum()
    np.testing.assert_allclose(lr.theta, P @ eps, atol=1e-15)
    Pc = P[1:] / P[1:].sum()
    ref = sum(Pc[k] * np.outer(eps[k + 1], eps[k + 1]) for k in range(3))
    np.testing.assert_allclose(lr.covariance, ref, rtol=1e-12)
    # had it counted, its weight (~0.99) would have shrunk Sigma 100-fold
    assert np.trace(lr.covariance) > 50 * np.trace(sum(P[k] * np.outer(eps[k], eps[k])
                                                       for k in range(4)))


def test_eigenvalue_floor_relative_to_initial_covariance():
    lr = Pi2Learner(np.zeros(2), DiagonalNoise(VAR), cfg("pibb-cma", eigenvalue_floor=0.05))
    told(lr, [0.0, 5.0, 10.0])                            # weights ~ (1, e^-5, e^-10)
    W = np.diag(1 / np.sqrt(VAR))
    ev = np.linalg.eigvalsh(W @ lr.covariance @ W)
    assert ev[0] == pytest.approx(0.05, rel=1e-9)         # floored, nearly rank one before
    lr2 = Pi2Learner(np.zeros(2), DiagonalNoise(VAR), cfg("pibb-cma"))
    told(lr2, [0.0, 5.0, 10.0])
    assert np.linalg.eigvalsh(W @ lr2.covariance @ W)[0] < 0.005     # below the floor


def test_elites_measured_against_the_current_mean():
    lr = Pi2Learner(np.zeros(2), DiagonalNoise(VAR), cfg("pibb-cma", n_elite=1))
    th1, _, _ = told(lr, [0.0, 1.0, 2.0])
    elite = th1[0]
    theta1 = lr.theta
    th2, eps2, rec = told(lr, [5.0, 6.0, 7.0])           # the elite (cost 0) stays best
    assert rec["n_elite_reused"] == 1
    S = np.array([5.0, 6.0, 7.0, 0.0])
    P = np.exp(-(S - 0.0) / 0.7)
    P /= P.sum()
    Y = np.vstack([eps2, elite - theta1])                  # not its old eps
    ref = sum(P[k] * np.outer(Y[k], Y[k]) for k in range(4))
    np.testing.assert_allclose(lr.covariance, ref, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(lr.theta, theta1 + P @ Y, atol=1e-14)


def test_cem_one_update_by_hand():
    lr = Pi2Learner(np.array([1.0, 2.0]), DiagonalNoise(VAR),
                    cfg("cem", n_rollouts=4, covariance_rate=0.5))
    theta0 = lr.theta
    _, eps, rec = told(lr, [3.0, 1.0, 2.0, 0.0])          # elites: rows 3 and 1
    np.testing.assert_allclose(lr.theta, theta0 + (eps[3] + eps[1]) / 2, atol=1e-15)
    d = eps[3] - eps[1]
    ref = 0.5 * np.diag(VAR) + 0.5 * np.outer(d, d) / 4
    np.testing.assert_allclose(lr.covariance, ref, rtol=1e-12)
    assert math.isnan(rec["lambda"])


def test_cma_es_one_update_by_hand():
    n, lam = 2, 4
    lr = Pi2Learner(np.array([1.0, -1.0]), DiagonalNoise(VAR), cfg("cma-es", n_rollouts=lam))
    theta0 = lr.theta
    _, eps, rec = told(lr, [4.0, 1.0, 3.0, 2.0])
    # Hansen (2016) Table 1 with n = 2, lambda = 4 (pycma's c_sigma and c_mu variants)
    mu = 2
    wp = np.array([math.log(2.5) - math.log(1), math.log(2.5) - math.log(2)])
    w = wp / wp.sum()
    mueff = 1 / (w @ w)
    cs = (mueff + 2) / (n + mueff + 3)
    damps = 1 + cs                                          # sqrt((mueff-1)/3) < 1
    cc = (4 + mueff / n) / (n + 4 + 2 * mueff / n)
    c1 = 2 / ((n + 1.3) ** 2 + mueff)
    cmu = min(1 - c1, 2 * (0.25 + mueff + 1 / mueff - 2) / ((n + 2) ** 2 + mueff))
    chi = math.sqrt(2) * (1 - 1 / 8 + 1 / 84)
    y = eps[[1, 3]]                                         # costs 1, 2: best first
    yw = w @ y
    np.testing.assert_allclose(lr.theta, theta0 + yw, atol=1e-15)
    ps = math.sqrt(cs * (2 - cs) * mueff) * yw / np.sqrt(VAR)
    hs = np.linalg.norm(ps) / math.sqrt(1 - (1 - cs) ** 2) < (1.4 + 2 / 3) * chi
    pc = math.sqrt(cc * (2 - cc) * mueff) * yw if hs else np.zeros(2)
    dh = 0.0 if hs else cc * (2 - cc)
    C = (1 - c1 - cmu + c1 * dh) * np.diag(VAR) + c1 * np.outer(pc, pc) + \
        cmu * (w[0] * np.outer(y[0], y[0]) + w[1] * np.outer(y[1], y[1]))
    sigma = math.exp(cs / damps * (np.linalg.norm(ps) / chi - 1))
    st = lr.covariance_state
    assert mu == 2 and st.sigma == pytest.approx(sigma, rel=1e-14)
    np.testing.assert_allclose(st.C, C, rtol=1e-13)
    np.testing.assert_allclose(st.p_s, ps, rtol=1e-13)
    np.testing.assert_allclose(st.p_c, pc, rtol=1e-13)
    np.testing.assert_allclose(lr.covariance, sigma ** 2 * C, rtol=1e-13)
    assert rec["sigma"] == pytest.approx(sigma)
    # the next draws come from sigma^2 C
    _, eps2 = lr.ask()
    z = np.stack([np.random.default_rng(np.random.SeedSequence(3, spawn_key=(1, r, 0)))
                  .standard_normal(2) for r in range(4)])
    ev, B = np.linalg.eigh(C)
    np.testing.assert_allclose(eps2, sigma * z @ (B * np.sqrt(ev)).T, rtol=1e-12,
                               atol=1e-14)


def linear_policy():
    """One kernel, 2-D, y = A x exactly (theta: A and b of the velocity rows)."""
    A = np.array([[-1.0, 0.3], [-0.2, -2.0]])
    Sx = np.eye(2)
    cov = np.block([[Sx, (A @ Sx).T], [A @ Sx, A @ Sx @ A.T + 0.1 * np.eye(2)]])
    mu_x = np.array([1.0, 2.0])
    return GmrPolicy(np.ones(1), np.concatenate([mu_x, A @ mu_x])[None], cov[None], 2)


def test_pi2_cma_uses_time_averaged_weights():
    pol = linear_policy()
    var = np.full(pol.n_params, 0.2)
    lr = Pi2Learner.from_policy(pol, DiagonalNoise(var),
                                cfg("pi2-cma", n_rollouts=4, include_nominal=True))
    assert lr.control_matrix is not None
    thetas, eps = lr.ask()
    T = 5
    rng = np.random.default_rng(0)
    q = rng.uniform(0, 1, (4, T))
    states = rng.normal(size=(4, T, 2))
    lr.tell({"costs": {"q": q}, "terminal": np.zeros(4), "states": states})
    Pbar = time_averaged_weights(q, np.zeros(4), np.zeros((4, T)), "range", 10.0)
    Pc = Pbar[1:] / Pbar[1:].sum()
    ref = sum(Pc[k] * np.outer(eps[k + 1], eps[k + 1]) for k in range(3))
    np.testing.assert_allclose(lr.covariance, ref, rtol=1e-12, atol=1e-15)
    # the mean step is the time-averaged PI² step of update='pi2' from the same rollouts
    ref_lr = Pi2Learner.from_policy(pol, DiagonalNoise(var),
                                    Pi2Config(n_rollouts=4, include_nominal=True,
                                              update="pi2", annealing="none", seed=3))
    np.testing.assert_array_equal(ref_lr.ask()[1], eps)
    ref_lr.tell({"costs": {"q": q}, "terminal": np.zeros(4), "states": states})
    np.testing.assert_array_equal(lr.theta, ref_lr.theta)


# ---------------------------------------------------------------- configuration
def test_config_checks_and_serialisation():
    with pytest.raises(ValueError, match="annealing: must be 'none'"):
        Pi2Config(update="cma-es")
    with pytest.raises(ValueError, match="covariance_rate: only applies"):
        Pi2Config(covariance_rate=0.5)
    with pytest.raises(ValueError, match="n_elite: must be 0"):
        Pi2Config(update="cma-es", annealing="none", n_elite=2)
    with pytest.raises(ValueError, match="at least 2 noisy"):
        Pi2Config(update="cem", annealing="none", n_rollouts=2, include_nominal=True)
    with pytest.raises(ValueError, match="config.pi2.adapt_on"):
        Pi2Config.from_dict({"update": "cem", "annealing": "none", "adapt_on": "x"},
                            where="config.pi2")
    assert "covariance_rate" not in Pi2Config().to_dict()      # fixed-covariance identity
    c = Pi2Config.from_dict({"update": "pibb-cma", "annealing": "none",
                             "eigenvalue_ceiling": 4, "covariance_rate": 0.3})
    d = c.to_dict()
    assert d["eigenvalue_ceiling"] == 4.0 and d["adapt_on"] == "draws"
    assert Pi2Config.from_dict(json.loads(json.dumps(d))) == c


# ------------------------------------------------------------------- resume
@pytest.mark.parametrize("update, extra", [
    ("pibb-cma", dict(n_elite=2, include_nominal=True, covariance_rate=0.7,
                      eigenvalue_floor=0.05)),
    ("cem", dict(n_elite=1, covariance_rate=0.8, eigenvalue_floor=0.01)),
    ("cma-es", dict(eigenvalue_floor=0.01)),
    ("cma-es", dict(include_nominal=True, eigenvalue_floor=0.0)),
])
def test_split_run_resumes_bit_identically(tmp_path, update, extra):
    target = np.array([2.0, -1.0, 0.5, 3.0])
    var = np.array([0.5, 0.5, 2.0, 0.0])                   # the last coordinate is frozen
    sampler = DiagonalNoise(var)
    config = cfg(update, n_rollouts=6, **{**extra, "seed": 11})

    def step(lr):
        thetas, _ = lr.ask()
        return lr.tell({"terminal": ((thetas - target) ** 2).sum(axis=1)})

    one = Pi2Learner(np.zeros(4), sampler, config)
    for _ in range(8):
        step(one)
    half = Pi2Learner(np.zeros(4), sampler, config)
    for _ in range(4):
        step(half)
    half.ask()                                             # a pending ask is re-drawn
    np.savez(tmp_path / "s.npz", **half.state())
    with np.load(tmp_path / "s.npz", allow_pickle=False) as z:
        back = Pi2Learner.from_state(dict(z), sampler)
    for _ in range(4):
        step(back)
    np.testing.assert_array_equal(back.theta, one.theta)
    np.testing.assert_array_equal(back.covariance, one.covariance)
    a, b = back.covariance_state, one.covariance_state
    assert a.sigma == b.sigma
    np.testing.assert_array_equal(a.p_c, b.p_c)
    np.testing.assert_array_equal(a.p_s, b.p_s)
    assert json.dumps(back.history) == json.dumps(one.history)
    np.testing.assert_array_equal(one.free_indices, [0, 1, 2])
    assert np.all(one.covariance[3] == 0)
    assert one.history[-1]["total/mean"] < one.history[0]["total/mean"]  # it learns


def test_ask_many_equals_ask_for_adaptive_learners():
    sampler = DiagonalNoise(VAR)
    a = [Pi2Learner(np.zeros(2), sampler, cfg("cma-es", n_rollouts=4, seed=s))
         for s in range(3)]
    b = [Pi2Learner(np.zeros(2), sampler, cfg("cma-es", n_rollouts=4, seed=s))
         for s in range(3)]
    for lr_a, lr_b in zip(a, b):
        th, _ = lr_a.ask()
        lr_a.tell({"terminal": (th ** 2).sum(axis=1)})
        th, _ = lr_b.ask()
        lr_b.tell({"terminal": (th ** 2).sum(axis=1)})
    many = Pi2Learner.ask_many(a)
    for (th, e), lr in zip(many, b):
        th_b, e_b = lr.ask()
        np.testing.assert_array_equal(th, th_b)
        np.testing.assert_array_equal(e, e_b)
    res = [{"terminal": (th ** 2).sum(axis=1)} for th, _ in many]
    recs = Pi2Learner.tell_many(a, res)
    for lr_a, lr_b, r, rec in zip(a, b, res, recs):
        assert lr_b.tell(r) == rec
        np.testing.assert_array_equal(lr_a.covariance, lr_b.covariance)


@pytest.mark.parametrize("update", ["pibb", "pibb-cma", "cem", "cma-es"])
def test_extended_learner_keeps_what_it_learned(tmp_path, update):
    """New parameters appended (a recruited Gaussian): theta, counter and history kept,
    the learned covariance block kept, the new coordinates at their initial variances,
    uncorrelated; the extended learner checkpoints and resumes bit-identically."""
    target = np.array([2.0, -1.0, 0.5, 3.0, 1.0, -2.0])
    var = np.array([0.5, 0.5, 2.0, 0.0])
    config = Pi2Config(n_rollouts=6, update=update, annealing="none", seed=5,
                       **({} if update == "pibb" else {"eigenvalue_floor": 0.01}))

    def step(lr, n):
        thetas, _ = lr.ask()
        return lr.tell({"terminal": ((thetas - target[:n]) ** 2).sum(axis=1)})

    lr = Pi2Learner(np.zeros(4), DiagonalNoise(var), config)
    for _ in range(3):
        step(lr, 4)
    new_var = np.array([0.3, 0.0])                          # the second new one frozen
    sampler = DiagonalNoise(var).extended(new_var)
    np.testing.assert_array_equal(sampler.variances, [0.5, 0.5, 2.0, 0.0, 0.3, 0.0])
    ext = lr.extended([0.25, -0.5], sampler)
    np.testing.assert_array_equal(ext.theta, np.concatenate([lr.theta, [0.25, -0.5]]))
    np.testing.assert_array_equal(ext.theta0, [0, 0, 0, 0, 0.25, -0.5])
    assert ext.update_index == lr.update_index == 3
    assert ext.history == lr.history and ext.n_elite_available == 0
    if update == "pibb":
        assert ext.covariance is None
    else:
        np.testing.assert_array_equal(ext.free_indices, [0, 1, 2, 4])
        C = ext.covariance
        np.testing.assert_array_equal(C[:4, :4], lr.covariance)
        assert C[4, 4] == pytest.approx(0.3, rel=1e-14)       # sigma^2 C' = v_new
        assert np.all(C[4, :4] == 0) and np.all(C[:, 5] == 0)
        a, b = ext.covariance_state, lr.covariance_state
        assert a.sigma == b.sigma
        np.testing.assert_array_equal(a.p_c, np.append(b.p_c, 0.0))
        np.testing.assert_array_equal(a.p_s, np.append(b.p_s, 0.0))
    if update in ("cma-es",):
        assert (lr._cma.n, ext._cma.n) == (3, 4)          # rates of the new dimension
    if update != "pibb":                                  # the floor: diag(v_old, v_new)
        np.testing.assert_array_equal(ext._var0, [0.5, 0.5, 2.0, 0.3])
    thetas, eps = ext.ask()
    assert thetas.shape == (6, 6) and np.all(eps[:, 5] == 0)
    # checkpoint / resume of the extended learner
    np.savez(tmp_path / "s.npz", **ext.state())
    with np.load(tmp_path / "s.npz", allow_pickle=False) as z:
        back = Pi2Learner.from_state(dict(z), sampler)
    for lr_ in (ext, back):
        for _ in range(2):
            step(lr_, 6)
    np.testing.assert_array_equal(back.theta, ext.theta)
    if update != "pibb":
        np.testing.assert_array_equal(back.covariance, ext.covariance)


def test_extended_learner_bad_input():
    lr = Pi2Learner(np.zeros(2), DiagonalNoise(VAR), cfg("pibb-cma"))
    told(lr, [0.0, 1.0, 2.0])
    with pytest.raises(ValueError, match="empty"):
        lr.extended([], DiagonalNoise(VAR))
    with pytest.raises(ValueError, match="explores 2 parameters; the extended theta has 3"):
        lr.extended([0.0], DiagonalNoise(VAR))
    with pytest.raises(ValueError, match="first P variances"):
        lr.extended([0.0], DiagonalNoise([2.0, 4.0, 1.0]))
    plain = Pi2Learner(np.zeros(2), DiagonalNoise(VAR), Pi2Config(n_rollouts=3, seed=0))
    with pytest.raises(ValueError, match="first P variances"):    # also without adaptation
        plain.extended([0.0], DiagonalNoise([100.0, 4.0, 1.0]))
    per = Pi2Learner(np.zeros(2), DiagonalNoise(VAR), Pi2Config(
        n_rollouts=3, seed=0, bounds=([-1.0, -2.0], None)))
    with pytest.raises(ValueError, match="pi2.bounds is given per parameter"):
        per.extended([0.0], DiagonalNoise(VAR).extended([1.0]))
    scalar = Pi2Learner(np.zeros(2), DiagonalNoise(VAR), Pi2Config(
        n_rollouts=3, seed=0, bounds=(-1.0, 1.0)))                 # scalar bounds extend
    assert scalar.extended([0.5], DiagonalNoise(VAR).extended([1.0])).n_params == 3


def test_extended_learner_refuses_stable_sampling(nshape_policy):
    from dsrl_drake.learning.exploration import StableNoise

    class Stable3(DiagonalNoise):                  # a stand-in with the stable flag
        requires_convex_update = True

    lr = Pi2Learner(np.zeros(2), DiagonalNoise(VAR), Pi2Config(n_rollouts=3, seed=0))
    with pytest.raises(ValueError, match="stable"):
        lr.extended([0.0], Stable3([1.0, 4.0, 1.0]))
    assert StableNoise.requires_convex_update            # the real one carries the flag
