"""The digging task (Rey Sec. 6): scene, Diagram, F/T weld, reset, Eq. (35) costs, configs.

Drake parts run on the smoke scene (``diagrams/digging_scenario_smoke.yaml``: 9
pebbles, 1 s episode, 2 rollouts); beds for it are settled here.
"""

import pickle
import shutil

import numpy as np
import pytest
import yaml

from dsrl_drake.core.config import ConfigError
from dsrl_drake.demos.demonstrations import Demonstrations
from dsrl_drake.learning.costs import Task, TrajectoryBatch, make_term
from dsrl_drake.learning.costs import digging as DC
from dsrl_drake.plants import digging as D
from dsrl_drake.policies.gmr import pack_theta
from dsrl_drake.resources import package_root
from dsrl_drake.scenarios import digging as S
from dsrl_drake.scenarios.models import SHOVEL_BLADE_INNER


# ------------------------------------------------------------------ fixtures
@pytest.fixture(scope="module")
def smoke_cfg():
    return S.load_digging_config(S.SMOKE_CONFIG_PATH)


@pytest.fixture(scope="module")
def smoke_policy(smoke_cfg):
    demos = smoke_cfg.teacher.demos(smoke_cfg.episode.start, smoke_cfg.episode.goal)
    return S.initial_policy(smoke_cfg, 250.0, demos)


@pytest.fixture(scope="module")
def smoke_beds(smoke_cfg):
    return [S.settle_bed(smoke_cfg, seed) for seed in (0, 1)]


@pytest.fixture(scope="module")
def smoke_backend(smoke_policy, smoke_cfg, smoke_beds):
    return S.DiggingBackend(smoke_policy, smoke_cfg, smoke_beds)


def _still_theta(policy, s):
    """theta (delta parameterization) of a policy that outputs v = omega = 0, stiffness s."""
    K, n_out, n_in = policy.n_components, policy.n_out, policy.n_in
    b = np.zeros((K, n_out))
    b[:, policy.block_slices["stiffness"]] = s
    return pack_theta(np.zeros((K, n_out, n_in)), b) - pack_theta(policy.A0, policy.b0)


# ------------------------------------------------------------------- configs
def test_shipped_configs_load_and_state_the_scene(smoke_cfg):
    cfg = S.load_digging_config(S.DEFAULT_CONFIG_PATH)
    g = cfg.gravel
    assert g.count >= 100 and g.joint in ("planar", "free")
    assert g.radius > 0 and g.mass > 0 and g.bed_depth > 0 and g.bulk_density > 0
    assert cfg.plant.contact_model == "hydroelastic_with_fallback"
    assert cfg.target_payload == pytest.approx(
        np.prod(SHOVEL_BLADE_INNER) * g.bulk_density * 9.81)
    assert len(cfg.beds) >= 5
    assert smoke_cfg.gravel.count <= 10 and smoke_cfg.episode.duration <= 1.0
    assert smoke_cfg.n_steps == round(smoke_cfg.episode.duration / smoke_cfg.dt)


@pytest.mark.parametrize("bad, match", [
    ({"gravel": {"bogus": 1}}, r"gravel: unknown key\(s\) \['bogus'\]"),
    ({"extra": 1}, r"unknown key\(s\) \['extra'\]"),
    ({"gravel": {"count": "ten"}}, r"gravel.count: expected int"),
    ({"plant": {"time_step": -0.005}}, r"plant.time_step"),
    ({"plant": {"bogus": 1}}, r"plant: unknown key\(s\) \['bogus'\]"),
    ({"plant": {"discrete_contact_approximation": "magic"}},
     r"plant.discrete_contact_approximation"),
    ({"gravel": {"joint": "hinged"}}, r"gravel.joint"),
    ({"gravel": {"planes": [0.0, 0.02]}}, r"gravel.planes: spacing"),
    ({"controller": {"s_min": 500.0, "s_max": 100.0}}, r"controller"),
    ({"teacher": {"variation": {"spd": 0.01}}}, r"unknown variation keys"),
])
def test_bad_config_rejected(bad, match):
    with pytest.raises(ConfigError, match=match):
        S.load_digging_config(bad)


def test_config_file_errors(tmp_path):
    with pytest.raises(FileNotFoundError):
        S.load_digging_config(tmp_path / "missing.yaml")
    path = tmp_path / "bad.yaml"
    path.write_text("gravel:\n  radius: 0.01\n  colour: red\n")
    with pytest.raises(ConfigError, match="colour"):
        S.load_digging_config(path)


# --------------------------------------------------------------------- costs
def _batch(wrench, x=None, s=None, v=None, empty=7.0, dt=0.01):
    n1 = wrench.shape[-2]
    x = np.zeros(wrench.shape[:-2] + (n1, 3)) if x is None else x
    s = np.full(wrench.shape[:-2] + (n1 - 1, 1), 100.0) if s is None else s
    v = np.zeros_like(x) if v is None else v
    return TrajectoryBatch(x=x, dt=dt, stiffness=s, velocities=v,
                           extras={"wrench": wrench,
                                   "empty_weight": np.full(wrench.shape[:-2], empty)})


def test_payload_and_force_terms_against_hand_computation():
    rng = np.random.default_rng(3)
    n1, empty = 6, 7.0
    wrench = rng.normal(size=(2, 1, n1, 6))
    wrench[..., 5] += 10.0
    wrench[1, 0, -2:, 5] = 5.0                                  # below the empty reading
    W = np.maximum(wrench[:, 0, -2:, 5].mean(axis=1) - empty, 0.0)
    assert W[1] == 0.0 and W[0] > 0
    tb = _batch(wrench, empty=empty)
    pay = DC.PayloadCost(target=8.0, window=2)
    np.testing.assert_allclose(pay.payload(tb)[:, 0], W)
    np.testing.assert_allclose(pay(tb)[:, 0], 8.0 - W)           # W_target - W
    np.testing.assert_allclose(DC.payload_weight(wrench, empty, 2)[:, 0], W)
    force = DC.InteractionForceCost(weight=1e-6, window=2)(tb)    # (2, 1, n)
    for r in range(2):
        for i in range(1, n1):
            f = wrench[r, 0, i, 3:].copy()
            f[2] -= empty + W[r]
            assert force[r, 0, i - 1] == pytest.approx(1e-6 * f @ f)
    # the fallback empty weight when the backend does not log it
    tb2 = _batch(wrench)
    del tb2.extras["empty_weight"]
    with pytest.raises(ValueError, match="empty_weight"):
        pay(tb2)
    np.testing.assert_allclose(DC.PayloadCost(target=8.0, window=2, empty_weight=empty)(tb2),
                               pay(tb))
    with pytest.raises(ValueError, match="wrench"):
        pay(TrajectoryBatch(x=np.zeros((1, 1, 3, 3)), dt=0.1))


def test_digging_task_is_eq35():
    rng = np.random.default_rng(4)
    n1, dt, empty = 5, 0.005, 7.8
    x = rng.normal(scale=0.05, size=(1, 1, n1, 3))
    v = rng.normal(scale=0.1, size=(1, 1, n1, 3))
    s = rng.uniform(100, 500, size=(1, 1, n1 - 1, 1))
    wrench = rng.normal(size=(1, 1, n1, 6))
    wrench[..., 5] += 12.0
    task = DC.digging_task(9.0, window=1)
    assert isinstance(task, Task) and task.R == 1e-12
    tot = task.cost(_batch(wrench, x=x, s=s, v=v, empty=empty, dt=dt)).totals()
    W = max(wrench[0, 0, -1, 5] - empty, 0.0)
    f = wrench[0, 0, 1:, 3:].copy()
    f[:, 2] -= empty + W
    dv = np.diff(v[0, 0, 1:], axis=0)
    hand = {"gravel": 9.0 - W, "goal": 10 * np.sum(x[0, 0, -1] ** 2),
            "force": 1e-6 * np.sum(f * f), "stiffness": 5e-7 * s.sum(),
            "acceleration": 1e-4 * np.sum(dv * dv)}
    assert set(tot) == set(hand)
    for k, val in hand.items():
        assert tot[k][0] == pytest.approx(val, rel=1e-12), k


def test_cost_terms_registered():
    assert isinstance(make_term({"type": "payload", "target": 3.5}), DC.PayloadCost)
    assert isinstance(make_term({"type": "interaction_force"}), DC.InteractionForceCost)


def test_level_fill_weight():
    assert D.level_fill_weight((0.16, 0.14, 0.04), 1000.0) == pytest.approx(
        0.16 * 0.14 * 0.04 * 1000.0 * 9.81)
    with pytest.raises(ValueError):
        D.level_fill_weight((0.16, 0.14, -0.04), 1000.0)


# ------------------------------------------------------------------- teacher
def test_teacher_demos_and_their_file(tmp_path, smoke_cfg):
    t = smoke_cfg.teacher
    params = t.params()
    assert len(params) == 5
    for name in t.variation:
        values = [getattr(p, name) for p in params]
        assert np.ptp(values) > 0                     # the stated variation is there
        base = getattr(t, name)
        assert np.all(np.abs(np.array(values) - base) <= t.variation[name] + 1e-12)
    start, goal = smoke_cfg.episode.start, smoke_cfg.episode.goal
    demos = t.demos(start, goal)
    np.testing.assert_allclose(demos.positions[:, -1], 0.0, atol=1e-12)  # goal-centred
    np.testing.assert_allclose(demos.positions[:, 0] + goal, np.tile(start, (5, 1)),
                               atol=1e-9)
    # velocities are the rates of the positions: integrating them gives the path
    for d in range(5):
        tt, xi, v = demos.times[d], demos.positions[d], demos.velocities[d]
        integral = xi[0] + np.concatenate(
            [np.zeros((1, 3)), np.cumsum(0.5 * (v[1:] + v[:-1]) * np.diff(tt)[:, None], 0)])
        assert np.max(np.abs(integral - xi)) < 3e-3
    path = D.save_digging_demos(tmp_path / "demos.npz", demos, goal, params, start)
    back = D.load_digging_demos(path)
    np.testing.assert_array_equal(back.demos.positions, demos.positions)
    assert back.params == params
    assert isinstance(Demonstrations.load(path), Demonstrations)


def test_shipped_demos_and_beds():
    cfg = S.load_digging_config(S.DEFAULT_CONFIG_PATH)
    data = D.load_digging_demos(cfg.resolve(cfg.demos))
    assert data.demos.n_demos == 5 and data.demos.dim == 3
    np.testing.assert_allclose(data.goal, cfg.episode.goal)
    beds = S.load_beds(cfg.beds, cfg)                   # checked against the config
    assert len({b.digest() for b in beds}) == len(beds) >= 5
    surfaces = np.array([b.surface for b in beds])
    assert np.all(np.abs(surfaces - cfg.gravel.bed_depth) < 0.01)


# ----------------------------------------------------------------- the Diagram
def test_diagram_holds_plant_pebbles_weld_controller_policy(smoke_backend, smoke_cfg):
    h = smoke_backend.handle
    names = {s.get_name() for s in h.diagram.GetSystems()}
    assert {"plant", "scene_graph", "controller", "policy", "integrator", "ft_weld",
            "task_state_logger", "reference_logger", "stiffness_logger",
            "wrench_logger"} <= names
    plant = h.plant
    pebbles = [plant.get_body(i) for i in plant.GetBodyIndices(h.scene.gravel)]
    assert len(pebbles) == smoke_cfg.gravel.count
    assert plant.num_positions(h.scene.gravel) == 3 * smoke_cfg.gravel.count   # planar
    shipped = S.load_digging_config(S.DEFAULT_CONFIG_PATH).gravel
    for name in ("radius", "radius_spread", "mass", "planes", "friction", "joint"):
        assert getattr(smoke_cfg.gravel, name) == getattr(shipped, name)   # same pebbles
    assert h.scene.models.shovel_weld.type_name() == "weld"
    # the sensor reads the plant's reaction forces; the controller drives the iiwa
    conns = {(src.get_name(), src.get_output_port(int(o)).get_name(), dst.get_name(),
              dst.get_input_port(int(i)).get_name())
             for (dst, i), (src, o) in h.diagram.connection_map().items()}
    assert ("plant", "reaction_forces", "ft_weld", "reaction_forces") in conns
    assert ("controller", "actuation", "plant", "iiwa_actuation") in conns
    assert ("policy", "stiffness", "controller", "stiffness") in conns
    assert ("integrator", "x_ref", "policy", "x_ref") in conns
    assert h.empty_weight == pytest.approx(0.8 * 9.81)
    np.testing.assert_allclose(h.xi_start, smoke_cfg.episode.start, atol=1e-9)


def test_weld_reading_equals_payload_weight_static(smoke_cfg, smoke_policy):
    """Pebbles resting in the held blade: W from the weld == their weight within 2 %."""
    h = S.build_digging_diagram(smoke_policy, smoke_cfg)
    g = smoke_cfg.gravel
    radii, masses = g.sizes()
    x0, z0 = h.xi_start[0], h.xi_start[1]
    n_planes = len(g.planes)
    q = np.zeros((g.count, 3))
    in_blade = np.arange(g.count) < 2 * n_planes       # 2 per plane on the blade floor
    assert in_blade.sum() >= 6 and (~in_blade).sum() >= 1
    for i in range(g.count):
        if in_blade[i]:
            q[i] = [x0 - 0.035 + 0.07 * (i // n_planes), z0 + radii[i] + 1e-3, 0.0]
        else:                                          # on the box floor, far away
            q[i] = [0.85 - 0.04 * (i % 2), radii[i] + 1e-3, 0.0]
    bed = S.Bed(q=q.ravel(), v=np.zeros(3 * g.count), joint="planar", count=g.count,
                radii=radii)
    out = h.simulate(bed, _still_theta(smoke_policy, 800.0), duration=1.0)
    # which pebbles rest on the blade at the end (shovel frame)
    centres, _ = h.sleeper.centres_and_speeds(h.plant_context)
    assert np.all(h.sleeper.shovel_distance(h.plant_context, centres)[in_blade] < 2e-3)
    weight = masses[in_blade].sum() * 9.81
    W = DC.payload_weight(out["wrench"], h.empty_weight, smoke_cfg.payload_window_steps)
    assert W == pytest.approx(weight, rel=0.02)
    # and the reading is the weight in world: no horizontal force at rest
    np.testing.assert_allclose(out["wrench"][-1, 3:5], 0.0, atol=0.05 * weight)
    assert np.max(np.abs(out["xi"][-1] - h.xi_start)) < 0.02


def test_rollouts_are_bit_identical_after_reset(smoke_backend):
    th = np.zeros((2, smoke_backend.n_params))
    lay = smoke_backend.policy.param_layout()
    th[1, (lay.block == "stiffness") & (lay.col < 0)] = 300.0   # a second rollout: s + 300
    a = smoke_backend.run(th, seeds=np.array([4, 4]))
    b = smoke_backend.run(th[::-1], seeds=np.array([4, 4]))
    c = smoke_backend.run(th, seeds=np.array([4, 4]))
    for key in ("x", "velocities", "stiffness", "policy_states"):
        np.testing.assert_array_equal(getattr(a, key), getattr(c, key))
        np.testing.assert_array_equal(getattr(a, key)[0], getattr(b, key)[1])
    for key in ("wrench", "xi_ref"):
        np.testing.assert_array_equal(a.extras[key], c.extras[key])
    assert not np.array_equal(a.x[0], a.x[1])


def test_backend_batch_layout_beds_and_costs(smoke_backend, smoke_cfg):
    n, N = smoke_cfg.n_steps, 2
    th = np.zeros((N, smoke_backend.n_params))
    tb = smoke_backend.run(th, seeds=np.array([7, 10]))
    assert tb.x.shape == (N, 1, n + 1, 3) and tb.velocities.shape == (N, 1, n + 1, 3)
    assert tb.policy_states.shape == (N, 1, n, 2) and tb.stiffness.shape == (N, 1, n, 1)
    assert tb.extras["wrench"].shape == (N, 1, n + 1, 6)
    np.testing.assert_array_equal(tb.extras["bed"][:, 0], [7 % 2, 10 % 2])  # seed % n_beds
    assert not tb.failed.any()
    # policy_states = the goal-centred reference where the policy was evaluated
    np.testing.assert_allclose(tb.policy_states[:, 0, 0],
                               np.tile(np.subtract(smoke_backend.handle.xi_start[:2],
                                                   smoke_cfg.episode.goal[:2]), (N, 1)))
    np.testing.assert_allclose(tb.stiffness, 250.0, rtol=1e-6)     # uniform s0
    costs = smoke_backend.task.cost(tb)
    for v in list(costs.per_step.values()) + list(costs.terminal.values()):
        assert np.all(np.isfinite(v))
    assert costs.per_step["stiffness"].shape == (N, n)
    # explicit beds, non-finite theta -> failed
    th[1, 0] = np.nan
    tb = smoke_backend.run(th, situations=np.array([1, 0]))
    np.testing.assert_array_equal(tb.extras["bed"][:, 0], [1, 0])   # kept for failures
    assert tb.failed.tolist() == [False, True] and np.isnan(tb.x[1]).all()
    assert smoke_backend.last_reasons == {1: "non-finite theta"}
    with pytest.raises(ValueError, match="beds"):
        smoke_backend.run(th, situations=np.array([0, 5]))


def test_spec_is_picklable_and_builds(smoke_policy, smoke_cfg, smoke_beds, tmp_path):
    paths = [str(b.save(tmp_path / f"bed_{i}.npz")) for i, b in enumerate(smoke_beds)]
    spec = S.digging_backend_spec(smoke_policy, smoke_cfg, paths)
    spec = pickle.loads(pickle.dumps(spec))
    assert spec.n_params == smoke_policy.n_params
    backend = spec.build()
    assert isinstance(backend, S.DiggingBackend) and backend.n_beds == 2
    other = S.load_digging_config({**smoke_cfg.to_dict(), "gravel": {
        **smoke_cfg.to_dict()["gravel"], "count": 6}})
    with pytest.raises(ValueError, match="pebbles"):
        smoke_beds[0].check(other)


def test_weld_wrench_sensor_system_rotates_the_reaction_to_world(smoke_backend):
    """WeldWrenchSensor (LeafSystem): ports; output = the weld's reaction wrench rotated to
    world by hand (the plant state after 0.2 s of the smoke episode)."""
    h = smoke_backend.handle
    sensor, plant = h.sensor, h.plant
    assert isinstance(sensor, S.WeldWrenchSensor)
    assert sensor.get_output_port().get_name() == "wrench"
    assert sensor.get_output_port().size() == 6
    assert sensor.get_state_input_port().size() == 14          # iiwa [q, v]
    with pytest.raises(RuntimeError, match="robot state"):
        sensor.get_body_poses_input_port()
    h.reset(None)
    h.simulator.Initialize()
    h.simulator.AdvanceTo(0.2)
    ctx = sensor.GetMyContextFromRoot(h.context)
    pc = h.plant_context
    weld = h.scene.models.shovel_weld
    F = plant.get_reaction_forces_output_port().Eval(pc)[int(weld.index())]
    R = weld.frame_on_child().CalcPoseInWorld(pc).rotation().matrix()
    w = sensor.get_output_port().Eval(ctx)
    np.testing.assert_allclose(w, np.r_[R @ F.rotational(), R @ F.translational()],
                               atol=1e-9)


def test_worker_spec_rebuilds_the_same_backend(smoke_backend):
    spec = pickle.loads(pickle.dumps(smoke_backend.worker_spec()))
    assert spec.factory == "dsrl_drake.scenarios.digging:build_digging_backend"
    assert spec.n_params == smoke_backend.n_params
    twin = spec.build()
    assert twin.n_beds == smoke_backend.n_beds and twin.bed_mode == smoke_backend.bed_mode
    assert twin.cfg == smoke_backend.cfg
    th = np.zeros((1, smoke_backend.n_params))
    a = smoke_backend.run(th, situations=np.array([1]))
    b = twin.run(th, situations=np.array([1]))
    np.testing.assert_array_equal(a.x, b.x)
    np.testing.assert_array_equal(a.extras["wrench"], b.extras["wrench"])


# ------------------------------------------------------------------ the plant
def test_built_plant_keeps_the_scene_settings(smoke_backend):
    """The digging plant's settings, as the scene set them before it used Drake's
    MultibodyPlantConfig (5 ms, SAP, hydroelastic with fallback; Drake's defaults
    for the rest), hard-coded."""
    from pydrake.geometry import HydroelasticContactRepresentation
    from pydrake.multibody.plant import (
        ContactModel,
        DiscreteContactApproximation,
        DiscreteContactSolver,
    )

    plant = smoke_backend.handle.plant
    assert plant.time_step() == 0.005
    assert plant.get_contact_model() == ContactModel.kHydroelasticWithFallback
    assert plant.get_discrete_contact_approximation() == DiscreteContactApproximation.kSap
    assert plant.get_discrete_contact_solver() == DiscreteContactSolver.kSap
    assert plant.get_sap_near_rigid_threshold() == 1.0
    assert plant.get_contact_surface_representation() == \
        HydroelasticContactRepresentation.kPolygon
    assert plant.get_adjacent_bodies_collision_filters() is True
    assert plant.has_sampled_output_ports() is True
    # penetration_allowance 1e-3 sets the penalty time scale (with the plant's masses)
    assert plant.get_contact_penalty_method_time_scale() == pytest.approx(
        0.010096375546923044, rel=1e-12)
    for path in (S.DEFAULT_CONFIG_PATH, S.SMOKE_CONFIG_PATH):
        mb = S.load_digging_config(path).plant.multibody
        assert (mb.time_step, mb.contact_model, mb.discrete_contact_approximation,
                mb.penetration_allowance, mb.stiction_tolerance, mb.sap_near_rigid_threshold,
                mb.contact_surface_representation, mb.use_sampled_output_ports,
                mb.adjacent_bodies_collision_filters) == (
            0.005, "hydroelastic_with_fallback", "sap", 1e-3, 1e-4, 1.0, "polygon", True, True)


def test_plant_section_takes_multibody_plant_config_fields():
    cfg = S.load_digging_config({"plant": {"penetration_allowance": 0.002,
                                           "stiction_tolerance": 0.001}})
    mb = cfg.plant.multibody
    assert (mb.penetration_allowance, mb.stiction_tolerance) == (0.002, 0.001)
    assert (cfg.plant.time_step, mb.discrete_contact_approximation) == (0.005, "sap")
    back = S.load_digging_config(pickle.loads(pickle.dumps(cfg)).to_dict())
    assert back.plant == cfg.plant and back.to_dict() == cfg.to_dict()


# ------------------------------------------------------------------ resources
def test_scene_paths_resolve_against_the_yaml_folder(tmp_path, monkeypatch, smoke_cfg,
                                                     smoke_policy, smoke_beds):
    """A scene YAML copied with its bed, demos and directives, relative paths, loaded from
    another working directory; the shipped data/... paths resolve in the package."""
    scene_dir = tmp_path / "scene"
    smoke_beds[1].save(scene_dir / "beds" / "mine.npz")
    shutil.copy(package_root() / "data" / "digging" / "demos.npz", scene_dir / "demos.npz")
    shutil.copy(package_root() / "diagrams" / "digging.dmd.yaml", scene_dir / "fixed.dmd.yaml")
    raw = yaml.safe_load(S.SMOKE_CONFIG_PATH.read_text())
    raw["plant"]["directives"] = "fixed.dmd.yaml"
    raw.update(beds=["beds/mine.npz"], demos="demos.npz")
    (scene_dir / "scene.yaml").write_text(yaml.safe_dump(raw))
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    cfg = S.load_digging_config("../scene/scene.yaml")
    assert cfg.beds == [str((scene_dir / "beds" / "mine.npz").resolve())]
    assert cfg.resolve(cfg.demos) == (scene_dir / "demos.npz").resolve()
    assert cfg.resolve(cfg.plant.directives) == (scene_dir / "fixed.dmd.yaml").resolve()
    bed = S.load_beds(cfg.beds, cfg)[0]
    assert bed.digest() == smoke_beds[1].digest()
    assert S.initial_policy(cfg).n_params == smoke_policy.n_params
    backend = S.DiggingBackend(smoke_policy, cfg)
    assert backend.n_beds == 1 and backend.beds[0].digest() == smoke_beds[1].digest()
    # the shipped config's paths are package-relative and resolve there, from any cwd
    shipped = S.load_digging_config(S.DEFAULT_CONFIG_PATH)
    assert shipped.beds[0] == "data/digging/beds/bed_0.npz"
    assert shipped.resolve(shipped.beds[0]) == package_root() / "data/digging/beds/bed_0.npz"
    assert shipped.resolve(shipped.beds[0]).is_file()
