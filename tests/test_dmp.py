"""DMP with gain schedules (Buchli Eq. (14)-(25)) and its plumbing into the PI² engine."""

import math

import numpy as np
import pytest

from dsrl_drake.learning.costs import (
    EndEffectorAccelerationCost,
    GainCost,
    Task,
    TimedViaPointCost,
    TrajectoryBatch,
    make_term,
)
from dsrl_drake.learning.dmp import DmpControl, DmpProblem, dmp_pi2_config
from dsrl_drake.learning.exploration import DiagonalNoise
from dsrl_drake.learning.pi2 import Pi2Config, Pi2Learner, RolloutResult, cost_weights
from dsrl_drake.plants.joint_pd import NumpyDmpBackend, variable_gain_pd_torque
from dsrl_drake.policies.dmp import DEFAULT_ALPHA_S, Dmp, PhaseBasis, minimum_jerk
from dsrl_drake.runs import train

Q0 = [0.0, 0.3, 2.0]
G = [-0.6, 0.8, 1.4]


@pytest.fixture(scope="module")
def dmp():
    return Dmp.from_minimum_jerk(Q0, G, 2.0, 0.002, n_basis=10, gains=6.0, k_min=1.0,
                                 k_max=30.0)


# ------------------------------------------------------------------------- basis
def test_phase_basis_centres_widths_and_normalization():
    b = PhaseBasis(5, alpha_s=3.0)
    t = np.linspace(0, 1, 5)
    np.testing.assert_allclose(b.centres, np.exp(-3.0 * t))
    mid = 0.5 * (b.centres[:-1] + b.centres[1:])
    a = b.activations(mid)
    np.testing.assert_allclose(a[np.arange(4), np.arange(4)], 0.5)      # half height
    np.testing.assert_allclose(b.widths[-1], b.widths[-2])              # half-way to the next
    s = np.linspace(1e-4, 1.0, 101)
    np.testing.assert_allclose(b.normalized(s).sum(-1), 1.0)
    assert b.normalized(np.array(-50.0)).sum() == pytest.approx(1.0)    # no 0/0 far away
    assert PhaseBasis(1).centres.shape == (1,)
    with pytest.raises(ValueError, match="intersection"):
        PhaseBasis(3, intersection=1.0)
    with pytest.raises(ValueError, match="n_basis"):
        PhaseBasis(0)
    with pytest.raises(ValueError, match="alpha_s"):
        PhaseBasis(3, alpha_s=-1.0)


def test_minimum_jerk_boundary_conditions():
    t = np.linspace(0, 2, 201)
    q, qd, qdd = minimum_jerk(Q0, G, 2.0, t)
    np.testing.assert_allclose(q[0], Q0)
    np.testing.assert_allclose(q[-1], G)
    np.testing.assert_allclose(q[100], 0.5 * (np.array(Q0) + G))
    np.testing.assert_allclose(qd[[0, -1]], 0.0, atol=1e-12)
    np.testing.assert_allclose(qdd[[0, -1]], 0.0, atol=1e-12)
    np.testing.assert_allclose(np.gradient(q, t, axis=0)[1:-1], qd[1:-1], atol=2e-3)
    with pytest.raises(ValueError, match="goal"):
        minimum_jerk(Q0, [1.0], 2.0, t)


# ---------------------------------------------------------------------- structure
def test_dmp_structure_and_validation(dmp):
    assert dmp.n_dofs == 3 and dmp.n_steps == 1000 and dmp.n_params == 60
    assert dmp.traj_slice == slice(0, 30) and dmp.gain_slice == slice(30, 60)
    np.testing.assert_allclose(dmp.theta[dmp.gain_slice], 6.0)
    wt, wk = dmp.split(dmp.theta)
    np.testing.assert_array_equal(dmp.pack(wt, wk), dmp.theta)
    th = np.random.default_rng(0).normal(size=(4, 2, dmp.n_params))
    np.testing.assert_array_equal(dmp.pack(*dmp.split(th)), th)
    lo, hi = dmp.param_bounds()
    assert np.all(np.isinf(lo[:30])) and np.all(lo[30:] == 1.0) and np.all(hi[30:] == 30.0)
    assert dmp.alpha_s == pytest.approx(math.log(100)) == DEFAULT_ALPHA_S
    assert dmp.phases[-1] == pytest.approx(0.01)
    assert dmp.beta == dmp.alpha / 4
    with pytest.raises(ValueError, match="q0"):
        Dmp([], [], 1.0, 0.1)
    with pytest.raises(ValueError, match="goal"):
        Dmp(Q0, [0.0], 1.0, 0.1)
    with pytest.raises(ValueError, match="duration / dt"):
        Dmp(Q0, G, 1.0, 0.3)
    with pytest.raises(ValueError, match="gain bounds"):
        Dmp(Q0, G, 1.0, 0.1, k_min=2.0, k_max=1.0)
    with pytest.raises(ValueError, match="theta"):
        Dmp(Q0, G, 1.0, 0.1, theta=np.zeros(5))
    with pytest.raises(ValueError, match="gains"):
        Dmp(Q0, G, 1.0, 0.1, gains=[1.0, 2.0])


# ----------------------------------------------------------------------- dynamics
def test_zero_weights_converge_to_goal():
    d = Dmp(Q0, G, 1.0, 0.001, n_basis=5)
    ro = Dmp(Q0, G, 3.0, 0.001, n_basis=5).rollout()  # 3 s: the attractor has settled
    np.testing.assert_allclose(ro.q[-1], G, atol=1e-4)
    np.testing.assert_allclose(ro.qd[-1], 0.0, atol=1e-3)
    assert d.rollout().q.shape == (1001, 3)


def test_rollout_matches_step_by_step_and_is_batched(dmp):
    rng = np.random.default_rng(1)
    th = dmp.theta + rng.normal(size=(2, 3, dmp.n_params)) * 30
    ro = dmp.rollout(th)
    assert ro.q.shape == (2, 3, 1001, 3) and ro.qdd.shape == (2, 3, 1000, 3)
    one = dmp.rollout(th[1, 2])
    np.testing.assert_allclose(ro.q[1, 2], one.q, rtol=0, atol=1e-14)
    q, v = dmp.q0.copy(), np.zeros(3)
    for i in range(dmp.n_steps):
        np.testing.assert_allclose(q, one.q[i], atol=1e-12)
        np.testing.assert_allclose(dmp.tau * v, one.qd[i], atol=1e-12)
        q, v = dmp.step(q, v, dmp.times[i], th[1, 2])
    np.testing.assert_allclose(q, one.q[-1], atol=1e-12)
    np.testing.assert_allclose(np.diff(one.qd, axis=0) / dmp.dt, one.qdd, atol=1e-9)


def test_fit_recovers_weights_of_a_dmp_trajectory(dmp):
    """Regression is exact for a trajectory the DMP itself produced (Sec. 5.1.1)."""
    rng = np.random.default_rng(2)
    th = dmp.theta.copy()
    th[dmp.traj_slice] += rng.normal(size=30) * 100
    q = dmp.rollout(th).q
    fitted = dmp.fit(q, ridge=0.0)
    np.testing.assert_allclose(fitted.theta, th, rtol=1e-6, atol=1e-5)


def test_minimum_jerk_fit_and_demonstration_fit(dmp):
    q, _, _ = minimum_jerk(Q0, G, 2.0, dmp.times)
    assert np.abs(dmp.rollout().q - q).max() < 3.5e-3          # 10 basis functions
    d20 = Dmp.from_minimum_jerk(Q0, G, 2.0, 0.002, n_basis=20)
    assert np.abs(d20.rollout().q - q).max() < 5e-4
    # a demonstration sampled at another rate gives (nearly) the same weights
    t_demo = np.linspace(0, 2.0, 301)
    qd, _, _ = minimum_jerk(Q0, G, 2.0, t_demo)
    demo = Dmp.from_trajectory(t_demo, qd, 0.002, n_basis=10, gains=6.0)
    assert np.abs(demo.rollout().q - q).max() < 4e-3
    with pytest.raises(ValueError, match="increasing"):
        Dmp.from_trajectory(t_demo[::-1], qd, 0.002)
    # a DOF that does not move cannot be shaped: weights 0
    flat = Dmp.from_minimum_jerk([0.0, 1.0], [0.0, 2.0], 1.0, 0.01, n_basis=4)
    assert np.all(flat.split(flat.theta)[0][0] == 0.0)


def test_gain_schedule_is_a_bounded_convex_combination(dmp):
    s = dmp.phases
    np.testing.assert_allclose(dmp.gains(dmp.theta, s), 6.0)
    th = dmp.theta.copy()
    rng = np.random.default_rng(3)
    th[dmp.gain_slice] = rng.uniform(2.0, 20.0, size=30)
    K = dmp.gains(th, s, clip=False)
    wk = dmp.split(th)[1]
    assert np.all(K >= wk.min(-1) - 1e-12) and np.all(K <= wk.max(-1) + 1e-12)
    th[dmp.gain_slice] = 100.0
    np.testing.assert_allclose(dmp.gains(th, s), 30.0)             # clipped to k_max
    np.testing.assert_allclose(dmp.gains(th, s, clip=False), 100.0)


def test_exploration_variances_give_the_requested_reference_noise(dmp):
    var = dmp.exploration_variances(0.02, 0.5)
    sens = dmp.trajectory_sensitivity()
    assert sens.shape == (3, 10) and np.all(sens > 0)
    np.testing.assert_allclose(var[dmp.gain_slice], 0.25)
    j = 13                                                          # DOF 1, basis 3
    th = dmp.theta.copy()
    th[j] += math.sqrt(var[j])
    dq = np.abs(dmp.rollout(th).q - dmp.rollout().q).max(axis=0)
    np.testing.assert_allclose(dq[1], 0.02, rtol=1e-9)
    assert dq[0] == 0.0 and dq[2] == 0.0
    with pytest.raises(ValueError, match="non-negative"):
        dmp.exploration_variances(-1.0, 0.5)


# ------------------------------------------------------------------ PI² plumbing
def test_control_matrix_dense_and_structured_agree(dmp):
    cm = DmpControl(dmp)
    assert isinstance(cm, DmpControl) and cm.n_out == 6
    s = dmp.phases[[0, 100, 500, 999]][:, None]
    G_ = cm(s)
    assert G_.shape == (4, 6, 60)
    np.testing.assert_allclose(G_[:, 1, 10:20], dmp.amplitude[1] * dmp.forcing_features(s[:, 0]))
    np.testing.assert_allclose(G_[:, 4, 40:50], dmp.gain_features(s[:, 0]))
    assert np.count_nonzero(G_[:, 1, :10]) == 0 and np.count_nonzero(G_[:, 4, :40]) == 0
    rng = np.random.default_rng(4)
    v = rng.normal(size=60)
    y = rng.normal(size=(4, 6))
    rinv = rng.uniform(0.5, 2.0, size=60)
    F = cm.prepare(s)
    np.testing.assert_allclose(cm.apply(F, v), G_ @ v)
    np.testing.assert_allclose(cm.apply_T(F, y), np.einsum("top,to->tp", G_, y))
    np.testing.assert_allclose(cm.gram_diag(F, rinv),
                               np.diagonal((G_ * rinv) @ np.swapaxes(G_, -1, -2), 0, -2, -1))
    np.testing.assert_allclose(cm.activation(F), dmp.basis_activation(s))
    np.testing.assert_allclose(dmp.basis_activation(s)[:, 30:40],
                               dmp.gain_basis.activations(s[:, 0]))
    # the dynamics are f + G theta: the forcing and the gains are the rows of G theta
    th = dmp.theta
    np.testing.assert_allclose((G_ @ th)[:, :3], dmp.forcing(th, s[:, 0]))
    np.testing.assert_allclose((G_ @ th)[:, 3:], dmp.gains(th, s[:, 0], clip=False))
    with pytest.raises(TypeError, match="Dmp"):
        DmpControl("nope")


def _tiny_result(dmp, rng, n_roll=3):
    T = dmp.n_steps
    costs = {"q": rng.uniform(0, 1, size=(n_roll, T))}
    states = np.broadcast_to(dmp.learner_states(), (n_roll, T, 1)).copy()
    return RolloutResult(costs=costs, terminal={"phi": rng.uniform(0, 1, size=n_roll)},
                         states=states)


def test_time_averaged_update_is_buchli_table_1():
    """The engine + DmpControl + basis_activation compute Table 1 by hand."""
    d = Dmp([0.0, 1.0], [1.0, -1.0], 0.1, 0.01, n_basis=3, n_gain_basis=2, gains=5.0)
    rng = np.random.default_rng(5)
    P, T, N = d.n_params, d.n_steps, 3
    cfg = Pi2Config(n_rollouts=N, update="pi2", annealing="none", R=0.0, seed=3)
    sampler = DiagonalNoise(np.full(P, 0.3))
    res = _tiny_result(d, rng, N)
    lr = Pi2Learner(d.theta, sampler, cfg, control_matrix=DmpControl(d),
                    basis_activation=d.basis_activation)
    _, eps = lr.ask()
    lr.tell(res)
    # by hand: per step the cost-to-go, its weights, M_t eps per function approximator
    q, phi = res.costs["q"], res.terminal["phi"]
    S = phi[:, None] + np.cumsum(q[:, ::-1], axis=1)[:, ::-1]      # (N, T)
    Pw, _, _ = cost_weights(S.T, "range", 10.0)                     # (T, N)
    num, den = np.zeros(P), np.zeros(P)
    s = d.phases[:T]
    for i in range(T):
        g_blocks = [(d.traj_slice.start + k * 3, d.amplitude[k] * d.forcing_features(s[i]))
                    for k in range(2)]
        g_blocks += [(d.gain_slice.start + k * 2, d.gain_features(s[i])) for k in range(2)]
        dth = np.zeros(P)
        for r in range(N):
            for o, g in g_blocks:
                e = eps[r, o:o + g.size]
                dth[o:o + g.size] += Pw[i, r] * g * (g @ e) / (g @ g)   # M_{t,k} eps
        w = d.basis_activation(s[i:i + 1, None])[0]                  # w_{j,t_i}
        num += (T - i) * w * dth
        den += (T - i) * w
    np.testing.assert_allclose(lr.theta - d.theta, num / den, rtol=1e-10, atol=1e-12)
    # same update through the dense control matrix (no structured products)
    lr2 = Pi2Learner(d.theta, sampler, cfg, control_matrix=lambda x: DmpControl(d)(x),
                     basis_activation=d.basis_activation)
    lr2.ask()
    lr2.tell(res)
    np.testing.assert_allclose(lr2.theta, lr.theta, rtol=1e-10, atol=1e-12)


def test_pi2_config_defaults_follow_table_1(dmp):
    cfg = dmp_pi2_config(dmp, n_rollouts=4)
    assert cfg.update == "pi2" and cfg.annealing == "decay" and cfg.R == 0.0
    assert cfg.temperature == "range" and cfg.h == 10.0
    lo, hi = cfg.bounds
    assert lo[40] == 1.0 and hi[40] == 30.0 and lo[0] == -math.inf
    assert Pi2Config.from_dict(cfg.to_dict()) == cfg


# ---------------------------------------------------------------------- control law
def test_variable_gain_pd_torque_values():
    tau, K = variable_gain_pd_torque([1.0, 0.0], [0.5, 0.0], [4.0, -3.0], [0.5, 0.2],
                                     [0.0, 1.0], [2.0, 1.0], k_min=[1.0, 1.0],
                                     k_max=[3.0, 10.0], tau_ff=[0.1, -0.1])
    np.testing.assert_allclose(K, [3.0, 1.0])
    np.testing.assert_allclose(tau, [3.0 * 0.5 + 2.0 * math.sqrt(3.0) * 0.5 + 0.1,
                                     1.0 * -0.2 + 1.0 * 1.0 * -1.0 - 0.1])


# --------------------------------------------------------------------- cost terms
def _batch(x, dt, stiffness=None, ee=None):
    extras = {} if ee is None else {"ee": ee}
    return TrajectoryBatch(x=x, dt=dt, stiffness=stiffness, extras=extras)


def test_gain_cost_is_mean_gain_sum():
    K = np.full((2, 1, 10, 3), 6.0)
    tb = _batch(np.zeros((2, 1, 11, 3)), 0.1, stiffness=K)
    c = GainCost()(tb)
    assert c.shape == (2, 1, 10)
    np.testing.assert_allclose(c.sum(-1), 18.0)                   # W_gain = 1/N
    np.testing.assert_allclose(GainCost(weight=1.0)(tb).sum(-1), 180.0)
    with pytest.raises(ValueError, match="gains"):
        GainCost()(_batch(np.zeros((1, 1, 3, 1)), 0.1))


def test_timed_via_point_cost_eq_24_and_25():
    x = np.zeros((1, 1, 11, 3))
    x[0, 0, 4] = [0.5, -1.0, 2.0]
    term = TimedViaPointCost(times=[0.4, 0.8], targets=[[0.2], [1.0, 0.0]],
                             indices=[[0], [1, 2]], weight=2000.0)
    c = term(_batch(x, 0.1))
    assert c.shape == (1, 1, 10)
    assert c[0, 0, 3] == pytest.approx(2000 * 0.3)                # sample 4 -> step 3
    assert c[0, 0, 7] == pytest.approx(2000 * 1.0)                # |[0,0] - [1,0]|
    assert np.count_nonzero(c) == 2
    np.testing.assert_allclose(term.distances(_batch(x, 0.1))[0, 0], [0.3, 1.0])
    ee = np.zeros((1, 1, 11, 3))
    ee[0, 0, 5] = [0.7, 0.3, 0.5]
    t2 = make_term({"type": "timed_via", "times": [0.5], "targets": [[0.7, 0.3, 0.1]],
                    "signal": "ee"})
    assert t2(_batch(x, 0.1, ee=ee))[0, 0, 4] == pytest.approx(2000 * 0.4)
    with pytest.raises(ValueError, match="sample time"):
        TimedViaPointCost(times=[0.45], targets=[[0.0]])(_batch(x, 0.1))
    with pytest.raises(ValueError, match="one target per time"):
        TimedViaPointCost(times=[0.4, 0.5], targets=[[0.0]])
    with pytest.raises(ValueError, match="indices"):
        TimedViaPointCost(times=[0.4], targets=[[0.0]], indices=[[0, 1]])
    with pytest.raises(ValueError, match="no signal"):
        t2(_batch(x, 0.1))


def test_end_effector_acceleration_cost():
    dt, a = 0.01, np.array([3.0, 4.0, 0.0])
    t = np.arange(11) * dt
    ee = (0.5 * a * t[:, None] ** 2)[None, None]
    c = EndEffectorAccelerationCost()(_batch(np.zeros((1, 1, 11, 1)), dt, ee=ee))
    np.testing.assert_allclose(c[0, 0, :-1], 5.0 / 10, rtol=1e-9)   # ||a|| / N
    assert c[0, 0, -1] == 0.0


# --------------------------------------------------------------- backend, learning
def test_numpy_backend_layout_and_failures(dmp):
    be = NumpyDmpBackend(dmp, fk=lambda q: np.concatenate([q, q[..., :1]], axis=-1)[..., :3])
    th = np.stack([dmp.theta, dmp.theta])
    th[1, 0] = np.nan
    tb = be.run(th)
    assert tb.x.shape == (2, 1, 1001, 3) and tb.stiffness.shape == (2, 1, 1000, 3)
    assert tb.policy_states.shape == (2, 1, 1000, 1) and tb.extras["ee"].shape == (2, 1, 1001, 3)
    np.testing.assert_allclose(tb.policy_states[0, 0, :, 0], dmp.phases[:-1])
    assert list(tb.failed) == [False, True] and np.all(np.isnan(tb.x[1]))
    with pytest.raises(ValueError, match="thetas"):
        be.run(np.zeros((1, 5)))


def test_pi2_learns_joint_via_points_kinematically(dmp):
    """Buchli Sec. 5.1.1 with perfect tracking: the via cost falls, so do the gains."""
    task = Task([GainCost(), TimedViaPointCost(times=[0.4, 0.8, 1.2],
                                               targets=[[-0.2], [0.4], [1.5]],
                                               indices=[[0], [1], [2]])])
    pb = DmpProblem(dmp, task, NumpyDmpBackend(dmp), dmp.exploration_variances(0.02, 0.5),
                    dmp_pi2_config(dmp, n_rollouts=4))
    lrs = [pb.make_learner(s) for s in (0, 1)]
    hist = train(pb, lrs, 40)
    for h, lr in zip(hist, lrs):
        assert h[0]["via/noiseless"] > 600
        assert h[-1]["via/noiseless"] < 0.15 * h[0]["via/noiseless"]
        assert h[-1]["gain/noiseless"] < 0.85 * h[0]["gain/noiseless"]  # no use for gains
        assert np.all(lr.theta[dmp.gain_slice] >= 1.0)                 # bounded (note 3)
