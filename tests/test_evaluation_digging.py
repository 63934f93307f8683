"""Where the blade meets the gravel (``dsrl_drake.evaluation.digging``): hand-computed cases,
and the bed's pebble centres read from its positions against the Drake plant."""

import numpy as np
import pytest

from dsrl_drake.evaluation.digging import (
    blade_depth,
    blade_points,
    deepest,
    phase_means,
    surface_profile,
    time_bins,
)


def test_surface_profile_by_hand():
    # box [0, 1] m, bins of 0.25 m; pebbles (x, y, z) with radius 0.05
    centres = np.array([[0.10, 0.0, 0.20], [0.20, 0.3, 0.40], [0.65, 0.0, 0.10],
                        [1.30, 0.0, 0.05]])      # the last one lies beyond the box end
    edges, tops = surface_profile(centres, 0.05, x_min=0.0, length=1.0, floor_z=0.1,
                                  bin_width=0.25)
    np.testing.assert_allclose(edges, [0.0, 0.25, 0.5, 0.75, 1.0])
    # bin 0: max(0.20, 0.40) + 0.05 - 0.1; bin 1 empty; bin 2: 0.10 + 0.05 - 0.1;
    # bin 3: the pebble beyond the box counts in the last bin: 0.05 + 0.05 - 0.1 = 0
    np.testing.assert_allclose(tops, [0.35, 0.0, 0.05, 0.0], atol=1e-15)
    # default bin width: two mean radii; the remainder goes to the last bin
    edges, tops = surface_profile(centres, np.full(4, 0.15), x_min=0.0, length=1.0)
    np.testing.assert_allclose(edges, [0.0, 0.3, 0.6, 1.0])
    np.testing.assert_allclose(tops, [0.55, 0.0, 0.25])


@pytest.mark.parametrize("kwargs, match", [
    ({"centres": np.zeros((3, 2))}, "centres"),
    ({"length": 0.0}, "length"),
    ({"bin_width": -1.0}, "bin_width"),
])
def test_surface_profile_bad_input(kwargs, match):
    args = {"centres": np.zeros((3, 3)), "radii": 0.01, "x_min": 0.0, "length": 1.0}
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        surface_profile(**args)


def test_blade_depth_by_hand():
    edges = np.array([0.0, 0.5, 1.0])
    tops = np.array([0.2, 0.1])
    tip = np.array([[0.25, 0.15], [0.75, 0.15], [1.5, 0.15], [-0.1, 0.0], [0.5, 0.3]])
    # surface world height = floor (0.05) + top; beside the box: the floor; x = 0.5
    # belongs to the second bin
    np.testing.assert_allclose(blade_depth(tip, edges, tops, floor_z=0.05),
                               [0.25 - 0.15, 0.15 - 0.15, 0.05 - 0.15, 0.05, 0.15 - 0.3],
                               atol=1e-15)
    # the box's far end belongs to the last bin, as in surface_profile
    assert blade_depth(np.array([1.0, 0.0]), edges, tops) == pytest.approx(0.1)
    with pytest.raises(ValueError, match="edges must have 3"):
        blade_depth(tip, edges[:2], tops)
    with pytest.raises(ValueError, match="tip"):
        blade_depth(np.zeros((4, 3)), edges, tops)


def test_phase_means_by_hand():
    signal = np.array([[1.0, 2, 3, 10, 5, 6],
                       [1.0, 2, 3, 4, 5, 6],
                       [1.0, 2, np.nan, 4, 5, 6]])
    depth = np.array([[-1.0, -1, 1, -1, 1, -1],
                      [-1.0] * 6,                     # never enters the gravel
                      [-1.0, -1, 1, -1, 1, -1]])      # a failed (NaN) rollout
    p = phase_means(signal, depth)
    np.testing.assert_allclose(p["approach"], [1.5, 3.5, np.nan])
    # from entry (2) to exit (4), both included: the sample above the surface in
    # between (10) counts
    np.testing.assert_allclose(p["in_gravel"], [(3 + 10 + 5) / 3, np.nan, np.nan])
    np.testing.assert_allclose(p["after"], [6.0, np.nan, np.nan])
    np.testing.assert_array_equal(p["entry"], [2, -1, -1])
    np.testing.assert_array_equal(p["exit"], [4, -1, -1])
    np.testing.assert_allclose(p["fraction_in"], [2 / 6, 0.0, np.nan])
    # a threshold: only samples deeper than it count
    q = phase_means(signal[:1], 2 * depth[:1], threshold=1.5)
    np.testing.assert_allclose([q["approach"][0], q["in_gravel"][0]], [1.5, 6.0])
    with pytest.raises(ValueError, match="must match"):
        phase_means(signal, depth[:, :3])


def test_blade_points_by_hand():
    # phi = 90 deg: the tool x axis points up (world z), its z axis points to -x
    pose = np.array([[1.0, 2.0, 0.0], [1.0, 2.0, np.pi / 2]])
    pts = blade_points(pose, [[0.1, 0.0], [0.0, -0.01]])
    np.testing.assert_allclose(pts[0], [[1.1, 2.0], [1.0, 1.99]], atol=1e-15)
    np.testing.assert_allclose(pts[1], [[1.0, 2.1], [1.01, 2.0]], atol=1e-15)
    # the deepest of the points below a flat surface at height 2.05 (box [0, 2])
    edges, tops = np.array([0.0, 2.0]), np.array([2.05])
    np.testing.assert_allclose(deepest(pts, edges, tops), [0.06, 0.05], atol=1e-12)
    with pytest.raises(ValueError, match="pose"):
        blade_points(np.zeros((3, 2)), [[0.1, 0.0]])


def test_time_bins_by_hand():
    t, b = time_bins(np.array([[1.0, 2, 3, 4, 5], [np.nan] * 5]), dt=1.0, bin_s=2.0)
    np.testing.assert_allclose(t, [0.5, 2.5, 4.0])
    np.testing.assert_allclose(b, [[1.5, 3.5, 5.0], [np.nan] * 3])
    with pytest.raises(ValueError, match="bin_s"):
        time_bins(np.ones(4), dt=1.0, bin_s=0.5)
    with pytest.raises(ValueError, match="whole number of steps"):
        time_bins(np.ones(4), dt=1.0, bin_s=1.5)


def test_blade_bottom_points_are_the_shovel_geometry():
    """SHOVEL_BLADE_BOTTOM on the logged TCP pose lands on the plant's shovel: its tip
    point on the ``shovel_tip`` frame, its heel point at the blade floor's back edge."""
    from pydrake.systems.framework import DiagramBuilder

    from dsrl_drake.plants.cartesian_kinematics import planar_pose
    from dsrl_drake.scenarios.digging import SMOKE_CONFIG_PATH, load_digging_config
    from dsrl_drake.scenarios.digging.scene import add_scene
    from dsrl_drake.scenarios.models import NOMINAL_Q, SHOVEL_BLADE_BOTTOM

    cfg = load_digging_config(SMOKE_CONFIG_PATH)
    builder = DiagramBuilder()
    scene = add_scene(builder, cfg)
    diagram = builder.Build()
    plant = scene.plant
    pc = plant.GetMyContextFromRoot(diagram.CreateDefaultContext())
    q = np.array(NOMINAL_Q) + np.array([0.0, 0.2, 0.0, 0.3, 0.0, -0.4, 0.0])   # pitched
    plant.SetPositions(pc, scene.models.iiwa, q)
    X_tcp = scene.models.tool_frame.CalcPoseInWorld(pc)
    pose = planar_pose(X_tcp.translation(), X_tcp.rotation().matrix())
    assert abs(pose[2]) > 0.1                                      # not level
    pts = blade_points(pose, SHOVEL_BLADE_BOTTOM)
    # the tip frame sits on the top face of the floor (b = 0) at a = 0.08
    tip = blade_points(pose, [[SHOVEL_BLADE_BOTTOM[-1][0], 0.0]])[0]
    p_tip = scene.models.tip_frame.CalcPoseInWorld(pc).translation()
    np.testing.assert_allclose(tip, p_tip[[0, 2]], atol=1e-12)
    # the bottom face: 0.01 m below the top face, perpendicular to the blade
    u = np.array([np.cos(pose[2]), np.sin(pose[2])])
    np.testing.assert_allclose((pts[-1] - tip) @ u, 0.0, atol=1e-12)
    assert np.linalg.norm(pts[-1] - tip) == pytest.approx(0.01, abs=1e-12)
    assert np.linalg.norm(pts[-1] - pts[0]) == pytest.approx(0.168, abs=1e-12)
    # against the collision box of the blade floor: the centre of its bottom face
    inspector = scene.scene_graph.model_inspector()
    shovel = plant.GetBodyByName("shovel")
    (gid,) = [g for g in plant.GetCollisionGeometriesForBody(shovel)
              if inspector.GetName(g).endswith("blade_floor_collision")]
    half = inspector.GetShape(gid).size()[2] / 2
    X_WG = plant.EvalBodyPoseInWorld(pc, shovel) @ inspector.GetPoseInFrame(gid)
    bottom_centre = X_WG.multiply(np.array([0.0, 0.0, -half]))[[0, 2]]
    np.testing.assert_allclose((pts[0] + pts[-1]) / 2, bottom_centre, atol=1e-12)


@pytest.mark.parametrize("joint", ["planar", "free"])
def test_bed_centres_equal_the_plant(joint):
    """``Bed.centres`` (numpy, from q) against the plant's body poses; and the surface of
    the shipped bed's profile averages to its stored mean surface."""
    from pydrake.systems.framework import DiagramBuilder

    from dsrl_drake.scenarios.digging import (
        DEFAULT_CONFIG_PATH,
        SMOKE_CONFIG_PATH,
        Bed,
        bed_surface_profile,
        load_beds,
        load_digging_config,
    )
    from dsrl_drake.scenarios.digging.scene import add_scene
    from dsrl_drake.scenarios.models import GRAVEL_BOX_POSITION

    if joint == "planar":
        cfg = load_digging_config(DEFAULT_CONFIG_PATH)
        bed = load_beds(cfg.beds[:1], cfg)[0]
    else:
        raw = load_digging_config(SMOKE_CONFIG_PATH).to_dict()
        raw["gravel"].update(joint="free", count=3)
        cfg = load_digging_config(raw)
        rng = np.random.default_rng(0)
        quat = rng.normal(size=(3, 4))
        quat /= np.linalg.norm(quat, axis=1, keepdims=True)
        xyz = np.array([0.6, 0.0, 0.05]) + 0.05 * rng.normal(size=(3, 3))
        q = np.hstack([quat, xyz]).ravel()
        bed = Bed(q=q, v=np.zeros(18), joint="free", count=3, radii=cfg.gravel.sizes()[0])
    builder = DiagramBuilder()
    scene = add_scene(builder, cfg)
    diagram = builder.Build()
    pc = scene.plant.GetMyContextFromRoot(diagram.CreateDefaultContext())
    scene.plant.SetPositions(pc, scene.gravel, bed.q)
    plant_centres = np.array([scene.plant.EvalBodyPoseInWorld(pc, b).translation()
                              for b in scene.pebbles])
    np.testing.assert_allclose(bed.centres(cfg), plant_centres, rtol=0, atol=1e-12)
    with pytest.raises(ValueError, match="q has shape"):
        Bed(q=bed.q[:-1], v=bed.v, joint=bed.joint, count=bed.count,
            radii=bed.radii).centres(cfg)
    if joint == "planar":
        prof = bed_surface_profile(bed, cfg)
        floor = GRAVEL_BOX_POSITION[2]
        assert prof["floor_z"] == floor
        assert np.mean(prof["heights"] - floor) == pytest.approx(bed.surface, abs=1e-12)
        with pytest.raises(ValueError, match="scene config"):
            bed.centres()
