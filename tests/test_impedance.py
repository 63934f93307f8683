"""Numpy core of the impedance-controlled point mass (Rey Eq. (29)-(33), (50), Sec. 5.4)."""

from __future__ import annotations

import numpy as np
import pytest

from dsrl_drake.plants.point_mass import (
    DivergentFieldSpec,
    HalfPlaneSpec,
    PointMassConfig,
    Situation,
    clamp_stiffness,
    critical_damping,
    divergent_force,
    expand_situations,
    expand_stiffness,
    half_plane_force,
    impedance_force,
    nearest_point_on_polyline,
    point_mass_step,
    simulate_impedance,
    stiffness_mode_of,
)
from dsrl_drake.policies.gmr import GmrPolicy

# ----------------------------------------------------------------- impedance law


def test_law_matches_hand_computation():
    # S = diag(4, 9), m = 1 -> D = diag(2 sqrt(4), 2 sqrt(9)) = diag(4, 6)
    u = impedance_force(x_ref=[1.0, 2.0], v_ref=[3.0, -1.0], x=[0.5, 1.0], v=[1.0, 1.0],
                        s=[4.0, 9.0], mass=1.0)
    np.testing.assert_allclose(u, [4 * 0.5 + 4 * 2.0, 9 * 1.0 + 6 * (-2.0)], rtol=0, atol=1e-14)
    # m = 0.25: D = 2 sqrt(s m) = [2, 3]
    u = impedance_force([1.0, 2.0], [3.0, -1.0], [0.5, 1.0], [1.0, 1.0], [4.0, 9.0], 0.25)
    np.testing.assert_allclose(u, [2.0 + 2 * 2.0, 9.0 + 3 * (-2.0)], rtol=0, atol=1e-14)


def test_damping_rule_is_critical():
    s, m = np.array([4.0, 9.0, 0.0]), 2.0
    D = critical_damping(s, m)
    np.testing.assert_allclose(D, [2 * np.sqrt(8.0), 2 * np.sqrt(18.0), 0.0])
    # m l^2 + D l + s has a double root: discriminant D^2 - 4 m s = 0
    np.testing.assert_allclose(D**2 - 4 * m * s, 0.0, atol=1e-12)
    with pytest.raises(ValueError, match="non-negative"):
        critical_damping([-1.0], 1.0)
    with pytest.raises(ValueError, match="mass"):
        critical_damping([1.0], 0.0)


def test_clamp_bounds_the_applied_stiffness():
    np.testing.assert_array_equal(clamp_stiffness([-5.0, 0.5, 3.0, 1e9], 1.0, 100.0),
                                  [1.0, 1.0, 3.0, 100.0])
    u, s_app = impedance_force([1.0, 1.0], [0.0, 0.0], [0.0, 0.0], [0.0, 0.0], [-3.0, 500.0],
                               1.0, s_min=2.0, s_max=50.0, return_stiffness=True)
    np.testing.assert_array_equal(s_app, [2.0, 50.0])
    np.testing.assert_allclose(u, [2.0, 50.0])  # S (x_ref - x), no velocity error
    with pytest.raises(ValueError, match="s_max"):
        clamp_stiffness([1.0], 2.0, 1.0)
    with pytest.raises(ValueError, match="s_min"):
        clamp_stiffness([1.0], -1.0, 1.0)


def test_isotropic_equals_diagonal_with_equal_entries_and_batches(rng):
    x_ref, v_ref, x, v = (rng.normal(size=(4, 3, 2)) for _ in range(4))
    s = rng.uniform(1, 30, size=(4, 3, 1))
    iso = impedance_force(x_ref, v_ref, x, v, s, 0.7)
    diag = impedance_force(x_ref, v_ref, x, v, np.concatenate([s, s], -1), 0.7)
    np.testing.assert_array_equal(iso, diag)
    # batched == one by one; per-dimension stiffness acts per dimension
    s2 = rng.uniform(1, 30, size=(4, 3, 2))
    batched = impedance_force(x_ref, v_ref, x, v, s2, 0.7)
    for i in range(4):
        for j in range(3):
            one = impedance_force(x_ref[i, j], v_ref[i, j], x[i, j], v[i, j], s2[i, j], 0.7)
            np.testing.assert_allclose(batched[i, j], one, rtol=1e-15)
            S = np.diag(s2[i, j])
            D = np.diag(2 * np.sqrt(s2[i, j] * 0.7))
            np.testing.assert_allclose(one, S @ (x_ref[i, j] - x[i, j])
                                       + D @ (v_ref[i, j] - v[i, j]), rtol=1e-12)
    np.testing.assert_array_equal(expand_stiffness(s, 2), np.concatenate([s, s], -1))
    assert stiffness_mode_of(1, 2) == "isotropic" and stiffness_mode_of(2, 2) == "diagonal"
    with pytest.raises(ValueError, match="isotropic"):
        impedance_force(x_ref, v_ref, x, v, np.ones((4, 3, 3)), 1.0)
    with pytest.raises(ValueError, match="neither"):
        stiffness_mode_of(3, 2)


# ------------------------------------------------------------------- plant step


def test_point_mass_step_matches_hand_computation():
    # a = (u + f - c v) / m = ([2, 0] + [0, 1] - 0.5 [0.5, -1]) / 2 = [0.875, 0.75]
    x, v = point_mass_step([1.0, 2.0], [0.5, -1.0], [2.0, 0.0], [0.0, 1.0], mass=2.0,
                           damping=0.5, dt=0.1)
    np.testing.assert_allclose(v, [0.5 + 0.0875, -1.0 + 0.075], rtol=0, atol=1e-15)
    np.testing.assert_allclose(x, [1.0 + 0.1 * v[0], 2.0 + 0.1 * v[1]], rtol=0, atol=1e-15)
    with pytest.raises(ValueError, match="damping"):
        point_mass_step([0.0], [0.0], [0.0], [0.0], 1.0, -1.0, 0.1)


def test_max_stable_stiffness_is_the_discrete_stability_limit():
    cfg = PointMassConfig(mass=0.1, damping=0.1, dt=0.01)
    limit = cfg.max_stable_stiffness()
    assert 600 < limit < 700

    def growth(s):
        x, v = np.array([1.0]), np.array([0.0])
        D = 2 * np.sqrt(s * cfg.mass)
        for _ in range(3000):
            x, v = point_mass_step(x, v, -s * x - D * v, 0.0, cfg.mass, cfg.damping, cfg.dt)
        return abs(x[0]) + abs(v[0]) * cfg.dt

    assert growth(0.98 * limit) < 1.0
    assert growth(1.02 * limit) > 1e3
    with pytest.raises(ValueError, match="unstable"):
        PointMassConfig(mass=0.1, dt=0.01, s_max=1000.0)
    assert PointMassConfig(s_max=np.inf).s_max == np.inf


# ------------------------------------------------------------------ disturbances


def test_field_distance_to_segment_interior_and_direction():
    path = np.array([[0.0, 0.0], [10.0, 0.0]])
    # interior of the segment: nearest point (5, 0), not a vertex
    f = divergent_force([5.0, 2.0], path, gain=10.0)
    np.testing.assert_allclose(f, [0.0, 20.0], atol=1e-14)
    p, dist = nearest_point_on_polyline([5.0, 2.0], path)
    np.testing.assert_allclose(p, [5.0, 0.0], atol=1e-14)
    assert dist == pytest.approx(2.0)
    # Eq. (50) read literally (vertices only): nearest vertex (0, 0) (first on ties)
    np.testing.assert_allclose(divergent_force([5.0, 2.0], path, 10.0, segments=False),
                               [50.0, 20.0])
    # beyond an end: nearest point is the end vertex; magnitude gain * distance
    f = divergent_force([12.0, -1.0], path, gain=3.0)
    np.testing.assert_allclose(f, [6.0, -3.0], atol=1e-14)
    assert np.linalg.norm(f) == pytest.approx(3.0 * np.hypot(2.0, 1.0))
    # on the path (the ridge): zero force
    np.testing.assert_array_equal(divergent_force([3.0, 0.0], path, 10.0), [0.0, 0.0])


def test_field_on_a_bent_path_picks_the_nearest_segment(rng):
    path = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 10.0]])
    # 5 from the first segment, 2 from the second -> pushed away from (10, 5)
    np.testing.assert_allclose(divergent_force([8.0, 5.0], path, 1.0), [-2.0, 0.0])
    # batched == brute force over densely sampled path points
    x = rng.uniform(-5, 15, size=(3, 4, 2))
    f = divergent_force(x, path, 2.0)
    dense = np.concatenate([np.linspace(path[i], path[i + 1], 20001) for i in range(2)])
    d = np.linalg.norm(x[..., None, :] - dense, axis=-1)
    nearest = dense[np.argmin(d, axis=-1)]
    np.testing.assert_allclose(f, 2.0 * (x - nearest), atol=2e-3)
    np.testing.assert_allclose(np.linalg.norm(f, axis=-1), 2.0 * d.min(-1), atol=2e-3)
    # single-vertex path and degenerate (repeated) vertices
    np.testing.assert_allclose(divergent_force([1.0, 1.0], [[0.0, 0.0]], 2.0), [2.0, 2.0])
    np.testing.assert_allclose(divergent_force([1.0, 1.0], [[0.0, 0.0], [0.0, 0.0]], 2.0),
                               [2.0, 2.0])
    spec = DivergentFieldSpec(path=path.tolist(), gain=2.0)
    np.testing.assert_array_equal(spec(x), f)


def test_half_plane_force():
    f = half_plane_force([[-4.0, 0.0], [-6.0, 3.0], [-5.0, 1.0]], [0.0, 10.0], [1.0, 0.0],
                         -5.0)
    np.testing.assert_array_equal(f, [[0.0, 10.0], [0.0, 0.0], [0.0, 0.0]])  # strict >
    # oblique half-plane x1 + x2 > 1
    f = half_plane_force([[1.0, 1.0], [0.0, 0.5]], [2.0, -1.0], [1.0, 1.0], 1.0)
    np.testing.assert_array_equal(f, [[2.0, -1.0], [0.0, 0.0]])
    spec = HalfPlaneSpec()  # the paper's numbers
    np.testing.assert_array_equal(spec([0.0, 0.0]), [0.0, 10.0])
    with pytest.raises(ValueError, match="normal"):
        HalfPlaneSpec(normal=(0.0, 0.0))
    with pytest.raises(ValueError, match="same size"):
        HalfPlaneSpec(force=(1.0, 2.0, 3.0))


# -------------------------------------------------------------- batched rollout


def _policy(demos, stiffness):
    return GmrPolicy.fit(demos, 3, seed=0, default_stiffness=stiffness)


def _loop_reference(policy, theta, x0, cfg, sit):
    """One rollout with the public functions, step by step (Rey Eq. (29)-(34))."""
    p = policy.with_theta(theta)
    sl = p.block_slices
    x, v, z = np.array(x0, float), np.zeros(2), np.array(x0, float)
    xs, ss = [x], []
    for _ in range(cfg.n_steps):
        y = p(z)
        v_ref, s = y[sl["velocity"]], y[sl["stiffness"]]
        u, s_app = impedance_force(z, v_ref, x, v, s, cfg.mass, s_min=cfg.s_min,
                                   s_max=cfg.s_max, return_stiffness=True)
        f = sit.field_scale * cfg.field(x) + sit.half_plane_scale * cfg.half_plane(x)
        x, v = point_mass_step(x, v, u, f, cfg.mass, cfg.damping, cfg.dt)
        z = z + v_ref * cfg.dt
        xs.append(x)
        ss.append(s_app)
    return np.array(xs), np.array(ss)


@pytest.mark.parametrize("stiffness", [15.0, [15.0, 12.0]])
def test_simulate_impedance_equals_step_by_step_loop(nshape_demos, stiffness, rng):
    policy = _policy(nshape_demos, stiffness)
    x0 = nshape_demos.positions[:, 0].mean(0)
    cfg = PointMassConfig(n_steps=80, s_min=13.0,
                          field=DivergentFieldSpec(path=[x0 + [0.0, 1.0], [0.0, 0.0]], gain=5.0),
                          half_plane=HalfPlaneSpec(force=(0.0, 30.0), offset=-40.0))
    sits = [Situation("both"), Situation("half", field_scale=0.0), Situation("none", 0.0, 0.0)]
    x0s = np.stack([x0, x0 + [1.0, -2.0], x0])
    thetas = rng.normal(size=(2, policy.n_params)) * 0.02
    tb = simulate_impedance(policy, thetas, x0s, cfg, sits)
    n_s = np.size(stiffness)
    assert tb.x.shape == (2, 3, 81, 2) and tb.velocities.shape == (2, 3, 81, 2)
    assert tb.stiffness.shape == (2, 3, 80, n_s) and tb.policy_states.shape == (2, 3, 80, 2)
    assert not tb.failed.any()
    assert tb.stiffness.min() >= 13.0
    for r in range(2):
        for s in range(3):
            xs, ss = _loop_reference(policy, thetas[r], x0s[s], cfg, sits[s])
            np.testing.assert_allclose(tb.x[r, s], xs, rtol=0, atol=1e-9)
            np.testing.assert_allclose(tb.stiffness[r, s], ss, rtol=0, atol=1e-9)
    # the reference ignores the plant: it is the kinematic rollout (Rey Eq. (32))
    from dsrl_drake.policies.gmr import rollout
    ref = rollout(policy, x0s[None], cfg.dt, cfg.n_steps, thetas=thetas[:, None])
    np.testing.assert_allclose(tb.extras["x_ref"], ref, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(tb.policy_states, tb.extras["x_ref"][:, :, :-1])
    # the disturbance changes the trajectory, the situation switch turns it off
    assert np.abs(tb.x[:, 0] - tb.x[:, 2]).max() > 0.1


def test_fixed_stiffness_and_config_errors(nshape_demos, nshape_policy):
    x0 = nshape_demos.positions[:, 0].mean(0)
    cfg = PointMassConfig(n_steps=50, fixed_stiffness=(20.0,))
    tb = simulate_impedance(nshape_policy, None, x0[None], cfg)
    np.testing.assert_array_equal(tb.stiffness, 20.0)
    with pytest.raises(ValueError, match="fixed_stiffness"):
        simulate_impedance(nshape_policy, None, x0[None], PointMassConfig(n_steps=5))
    with pytest.raises(ValueError, match="stiffness_mode"):
        simulate_impedance(nshape_policy, None, x0[None],
                           PointMassConfig(n_steps=5, fixed_stiffness=(1.0,),
                                           stiffness_mode="diagonal"))
    iso = _policy(nshape_demos, 10.0)
    with pytest.raises(ValueError, match="do not also give"):
        simulate_impedance(iso, None, x0[None], cfg)
    with pytest.raises(ValueError, match="one Situation per start"):
        simulate_impedance(iso, None, x0[None], PointMassConfig(n_steps=5),
                           [Situation(), Situation()])
    with pytest.raises(ValueError, match="stiffness_mode"):
        PointMassConfig(stiffness_mode="full")
    with pytest.raises(TypeError, match="DivergentFieldSpec"):
        PointMassConfig(field={"path": [[0, 0]]})


def test_expand_situations_is_start_major():
    x0s, sits = expand_situations([[0.0, 0.0], [1.0, 1.0]],
                                  [Situation("a"), Situation("b", half_plane_scale=0.0)])
    np.testing.assert_array_equal(x0s, [[0, 0], [0, 0], [1, 1], [1, 1]])
    assert [s.name for s in sits] == ["a", "b", "a", "b"]


def test_config_from_yaml_dict():
    from dsrl_drake.core.config import from_dict, to_dict

    cfg = from_dict(PointMassConfig, {
        "dt": 0.01, "n_steps": 100, "mass": 0.1, "stiffness_mode": "diagonal",
        "field": {"path": [[0.0, 0.0], [1.0, 2.0]], "gain": 10.0},
        "half_plane": {"force": [0.0, 10.0], "normal": [1.0, 0.0], "offset": -5.0}})
    assert isinstance(cfg.field, DivergentFieldSpec) and cfg.field.path[1] == (1.0, 2.0)
    assert cfg.half_plane == HalfPlaneSpec()
    assert from_dict(PointMassConfig, to_dict(cfg)) == cfg
