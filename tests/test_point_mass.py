"""Point-mass scenario: a real discrete MultibodyPlant; Drake diagram == numpy twin (1e-9)."""

from __future__ import annotations

import numpy as np
import pytest
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import PrismaticJoint

from dsrl_drake.plants.point_mass import (
    DivergentFieldSpec,
    HalfPlaneSpec,
    PointMassConfig,
    Situation,
    simulate_impedance,
)
from dsrl_drake.policies.gmr import GmrPolicy, rollout
from dsrl_drake.scenarios.point_mass import (
    DrakePointMassBackend,
    NumpyPointMassBackend,
    PointMassDiagram,
    build_point_mass_diagram,
    simulate_point_mass,
)

N_STEPS = 250
SITUATIONS = [Situation("both"), Situation("field", half_plane_scale=0.0),
              Situation("half", field_scale=0.0), Situation("none", 0.0, 0.0)]


@pytest.fixture(scope="module")
def setup(nshape_demos):
    """Isotropic and diagonal policies, a config with both disturbances, Drake backends."""
    policies = {"isotropic": GmrPolicy.fit(nshape_demos, 3, seed=0, default_stiffness=20.0),
                "diagonal": GmrPolicy.fit(nshape_demos, 3, seed=0,
                                          default_stiffness=[20.0, 15.0])}
    x0 = nshape_demos.positions[:, 0].mean(0)
    nominal = rollout(policies["isotropic"], x0, 0.01, N_STEPS)[::10] + [0.0, 1.5]
    cfg = PointMassConfig(n_steps=N_STEPS, s_min=12.0,
                          field=DivergentFieldSpec(path=nominal, gain=10.0),
                          half_plane=HalfPlaneSpec(force=(0.0, 40.0), offset=-30.0))
    start = x0 + [0.5, 0.0]
    drake = {k: DrakePointMassBackend(p, cfg, start, SITUATIONS) for k, p in policies.items()}
    return policies, cfg, start, drake


def _thetas(policy, rng, n=3):
    th = rng.normal(size=(n, policy.n_params)) * 0.02
    th[0] = 0.0
    return th


def test_plant_is_a_real_discrete_multibody_plant(setup):
    policies, cfg, start, drake = setup
    handle = drake["isotropic"].handle
    assert isinstance(handle, PointMassDiagram)
    plant = handle.plant
    assert isinstance(plant, MultibodyPlant) and plant.num_continuous_states() == 0
    assert plant.time_step() == cfg.dt
    assert plant.num_positions() == plant.num_velocities() == plant.num_actuators() == 2
    for name, axis in (("x1", [1, 0, 0]), ("x2", [0, 1, 0])):
        joint = plant.GetJointByName(name)
        assert isinstance(joint, PrismaticJoint)
        np.testing.assert_array_equal(joint.translation_axis(), axis)
        assert joint.default_damping() == 0.0
    ctx = handle.default_context.Clone()
    pc = plant.GetMyMutableContextFromRoot(ctx)
    np.testing.assert_array_equal(plant.CalcMassMatrix(pc), cfg.mass * np.eye(2))
    np.testing.assert_array_equal(plant.CalcGravityGeneralizedForces(pc), [0.0, 0.0])
    # q is the body's position in the world frame
    plant.SetPositions(pc, [-12.5, 7.25])
    pose = plant.EvalBodyPoseInWorld(pc, plant.GetBodyByName("point"))
    np.testing.assert_array_equal(pose.translation(), [-12.5, 7.25, 0.0])


@pytest.mark.parametrize("mode", ["isotropic", "diagonal"])
def test_drake_equals_numpy_with_and_without_each_disturbance(setup, mode):
    policies, cfg, start, drake = setup
    policy = policies[mode]
    thetas = _thetas(policy, np.random.default_rng(1))
    a = drake[mode].run(thetas)
    b = NumpyPointMassBackend(policy, cfg, start, SITUATIONS).run(thetas)
    n_s = 1 if mode == "isotropic" else 2
    assert a.x.shape == b.x.shape == (3, 4, N_STEPS + 1, 2)
    assert a.stiffness.shape == b.stiffness.shape == (3, 4, N_STEPS, n_s)
    assert not a.failed.any() and not b.failed.any()
    for name in ("x", "velocities", "policy_states", "stiffness"):
        np.testing.assert_allclose(getattr(a, name), getattr(b, name), rtol=0, atol=1e-9,
                                   err_msg=name)
    for name in ("x_ref", "actuation"):
        np.testing.assert_allclose(a.extras[name], b.extras[name], rtol=0, atol=1e-9,
                                   err_msg=name)
    # the comparison is not vacuous: each disturbance moves the point mass, the plant
    # does not just copy the reference, and the clamp is active somewhere
    x = a.x
    assert np.abs(x[:, 1] - x[:, 3]).max() > 0.5 and np.abs(x[:, 2] - x[:, 3]).max() > 0.5
    assert np.abs(x[:, 3] - a.extras["x_ref"][:, 3]).max() > 0.1
    np.testing.assert_array_equal(a.extras["x_ref"][:, 0], a.extras["x_ref"][:, 3])


def test_step_indexing_and_reuse(setup):
    policies, cfg, start, drake = setup
    policy = policies["diagonal"]
    handle = drake["diagonal"].handle
    theta = _thetas(policy, np.random.default_rng(2))[1]
    out = simulate_point_mass(handle, theta, start, SITUATIONS[0])
    # reference: the kinematic rollout (Rey Eq. (32)); stiffness_k = clamp(GMR(x_ref_k))
    np.testing.assert_allclose(out["x_ref"], rollout(policy, start, cfg.dt, N_STEPS, theta),
                               rtol=0, atol=1e-12)
    y = policy(out["x_ref"][:-1], thetas=theta)
    np.testing.assert_allclose(out["stiffness"], np.clip(y[:, 2:], cfg.s_min, cfg.s_max),
                               rtol=0, atol=1e-12)
    # first step by hand: x = x_ref, v = 0 -> u = D v_ref_1; a = (u + f(x_0)) / m
    v_ref, s = y[0, :2], np.clip(y[0, 2:], cfg.s_min, cfg.s_max)
    f0 = cfg.field(start) + cfg.half_plane(start)
    v1 = (2 * np.sqrt(s * cfg.mass) * v_ref + f0) / cfg.mass * cfg.dt
    np.testing.assert_allclose(out["v"][1], v1, rtol=1e-12)
    np.testing.assert_allclose(out["x"][1], start + v1 * cfg.dt, rtol=1e-12)
    # one diagram, reused: another rollout in between does not leak into the next
    simulate_point_mass(handle, None, start + 3.0, SITUATIONS[3], v0=[5.0, -5.0])
    again = simulate_point_mass(handle, theta, start, SITUATIONS[0])
    for k in out:
        np.testing.assert_array_equal(again[k], out[k])
    default = simulate_point_mass(handle, None, start)
    np.testing.assert_array_equal(default["x"],
                                  simulate_point_mass(handle, policy.theta, start)["x"])


def test_fixed_stiffness_policy_and_failed_rollouts(nshape_policy, setup):
    _, cfg0, start, _ = setup
    cfg = PointMassConfig(n_steps=60, fixed_stiffness=(10.0, 14.0),
                          half_plane=HalfPlaneSpec(force=(0.0, 40.0), offset=-60.0))
    sits = [Situation("on"), Situation("off", half_plane_scale=0.0)]
    thetas = _thetas(nshape_policy, np.random.default_rng(3))
    thetas[2, 5] = np.nan
    a = DrakePointMassBackend(nshape_policy, cfg, start, sits).run(thetas)
    b = NumpyPointMassBackend(nshape_policy, cfg, start, sits).run(thetas)
    np.testing.assert_array_equal(a.failed, [False, False, True])
    np.testing.assert_array_equal(b.failed, a.failed)
    assert np.isnan(a.x[2]).all() and np.isnan(b.x[2]).all()
    np.testing.assert_allclose(a.x[:2], b.x[:2], rtol=0, atol=1e-9)
    np.testing.assert_array_equal(a.stiffness[:2], np.broadcast_to([10.0, 14.0], (2, 2, 60, 2)))
    assert np.abs(a.x[:2, 0] - a.x[:2, 1]).max() > 1.0
    # numpy twin called directly
    tb = simulate_impedance(nshape_policy, thetas[:2], np.stack([start, start]), cfg, sits)
    np.testing.assert_array_equal(tb.x, b.x[:2])


def test_errors(setup, nshape_policy):
    policies, cfg, start, _ = setup
    with pytest.raises(ValueError, match="fixed_stiffness"):
        build_point_mass_diagram(nshape_policy, PointMassConfig(n_steps=5))
    with pytest.raises(ValueError, match="do not also give"):
        build_point_mass_diagram(policies["isotropic"],
                                 PointMassConfig(n_steps=5, fixed_stiffness=(1.0,)))
    with pytest.raises(ValueError, match="stiffness_mode"):
        build_point_mass_diagram(policies["isotropic"],
                                 PointMassConfig(n_steps=5, stiffness_mode="diagonal"))
    with pytest.raises(TypeError, match="PointMassConfig"):
        build_point_mass_diagram(policies["isotropic"], {"dt": 0.01})
    with pytest.raises(FileNotFoundError, match="model"):
        build_point_mass_diagram(policies["isotropic"],
                                 PointMassConfig(n_steps=5, model_path="/nonexistent.sdf"))
    with pytest.raises(ValueError, match="thetas"):
        NumpyPointMassBackend(policies["isotropic"], cfg, start).run(np.zeros((2, 3)))
    handle = build_point_mass_diagram(policies["isotropic"], PointMassConfig(n_steps=5))
    with pytest.raises(ValueError, match="x0"):
        simulate_point_mass(handle, None, [0.0, 0.0, 0.0])
    with pytest.raises(TypeError, match="Situation"):
        simulate_point_mass(handle, None, start, {"field_scale": 0})
