"""Models of the digging task: iiwa 14 (primitive geometry), shovel, gravel box, directives."""

import math
from xml.etree import ElementTree

import numpy as np
import pytest
from pydrake.geometry import Box, SceneGraph
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.multibody.parsing import LoadModelDirectives, Parser
from pydrake.multibody.plant import AddMultibodyPlantSceneGraph, MultibodyPlant
from pydrake.multibody.tree import JacobianWrtVariable
from pydrake.systems.framework import DiagramBuilder

from dsrl_drake.plants.cartesian import planar_pose
from dsrl_drake.scenarios import models

PI = math.pi
DRAKE = "{http://drake.mit.edu}"
# The published iiwa 14 numbers (issue 5, item 1).
JOINTS = [  # xyz, rpy, limit, velocity, effort
    ((0, 0, 0.1575), (0, 0, 0), 2.96706, 1.48353, 320),
    ((0, 0, 0.2025), (PI / 2, 0, PI), 2.09440, 1.48353, 320),
    ((0, 0.2045, 0), (PI / 2, 0, PI), 2.96706, 1.74533, 176),
    ((0, 0, 0.2155), (PI / 2, 0, 0), 2.09440, 1.30900, 176),
    ((0, 0.1845, 0), (-PI / 2, PI, 0), 2.96706, 2.26893, 110),
    ((0, 0, 0.2155), (PI / 2, 0, 0), 2.09440, 2.35619, 40),
    ((0, 0.081, 0), (-PI / 2, PI, 0), 3.05433, 2.35619, 40),
]
MASSES = [5, 5.76, 6.35, 3.5, 3.5, 3.5, 1.8, 1.2]
COMS = [(-0.1, 0, 0.07), (0, -0.03, 0.12), (0.0003, 0.059, 0.042), (0, 0.03, 0.13),
        (0, 0.067, 0.034), (0.0001, 0.021, 0.076), (0, 0.0006, 0.0004), (0, 0, 0.02)]
INERTIAS = [(0.05, 0.06, 0.03), (0.033, 0.0333, 0.0123), (0.0305, 0.011, 0.0304),
            (0.025, 0.0238, 0.0076), (0.017, 0.006, 0.0164), (0.01, 0.0087, 0.00449),
            (0.0049, 0.0047, 0.0036), (0.001, 0.001, 0.001)]


def _plant_with(files, time_step=0.0):
    plant = MultibodyPlant(time_step)
    scene_graph = SceneGraph()
    plant.RegisterAsSourceForSceneGraph(scene_graph)
    parser = Parser(plant)
    instances = [parser.AddModels(str(models.models_dir() / f))[0] for f in files]
    return plant, scene_graph, instances


@pytest.fixture(scope="module")
def iiwa():
    plant, _, (instance,) = _plant_with(["iiwa14_primitive.sdf"])
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("iiwa_link_0"))
    plant.Finalize()
    return plant, instance


def test_iiwa_joints_match_published_values(iiwa):
    plant, instance = iiwa
    assert plant.num_positions() == plant.num_actuators() == 7
    np.testing.assert_array_equal(plant.MakeActuationMatrix(), np.eye(7))
    for i, (xyz, rpy, limit, vel, effort) in enumerate(JOINTS, start=1):
        joint = plant.GetJointByName(f"iiwa_joint_{i}", instance)
        assert joint.parent_body().name() == f"iiwa_link_{i - 1}"
        assert joint.child_body().name() == f"iiwa_link_{i}"
        X_PF = joint.frame_on_parent().GetFixedPoseInBodyFrame()
        X_CM = joint.frame_on_child().GetFixedPoseInBodyFrame()
        np.testing.assert_allclose(X_PF.translation(), xyz, atol=1e-12)
        np.testing.assert_allclose(X_PF.rotation().matrix(),
                                   RollPitchYaw(rpy).ToRotationMatrix().matrix(), atol=1e-12)
        assert X_CM.IsExactlyIdentity() or np.allclose(X_CM.GetAsMatrix4(), np.eye(4))
        np.testing.assert_allclose(joint.revolute_axis(), [0, 0, 1], atol=1e-15)
        np.testing.assert_allclose(joint.position_lower_limits(), [-limit])
        np.testing.assert_allclose(joint.position_upper_limits(), [limit])
        np.testing.assert_allclose(joint.velocity_upper_limits(), [vel])
        np.testing.assert_allclose(joint.default_damping(), 0.0)
        actuator = plant.GetJointActuatorByName(f"iiwa_joint_{i}", instance)
        assert actuator.effort_limit() == pytest.approx(effort)


def test_iiwa_inertias_match_published_values(iiwa):
    plant, instance = iiwa
    for i in range(8):
        body = plant.GetBodyByName(f"iiwa_link_{i}", instance)
        assert body.default_mass() == pytest.approx(MASSES[i])
        np.testing.assert_allclose(body.default_com(), COMS[i], atol=1e-12)
        I_BBcm = body.default_unit_inertia().ShiftToCenterOfMass(
            body.default_com()).CopyToFullMatrix3() * MASSES[i]
        np.testing.assert_allclose(I_BBcm, np.diag(INERTIAS[i]), atol=1e-9)


def test_zero_configuration_flange_height(iiwa):
    plant, instance = iiwa
    context = plant.CreateDefaultContext()
    plant.SetPositions(context, np.zeros(7))
    X = plant.GetFrameByName("iiwa_flange", instance).CalcPoseInWorld(context)
    expected = 0.1575 + 0.2025 + 0.2045 + 0.2155 + 0.1845 + 0.2155 + 0.081 + 0.045
    assert expected == pytest.approx(1.306)
    np.testing.assert_allclose(X.translation(), [0, 0, 1.306], atol=1e-12)
    np.testing.assert_allclose(X.rotation().matrix(), np.eye(3), atol=1e-12)


def test_iiwa_has_collision_and_visual_geometry():
    plant, scene_graph, (instance,) = _plant_with(["iiwa14_primitive.sdf"])
    plant.Finalize()
    inspector = scene_graph.model_inspector()
    for i in range(8):
        body = plant.GetBodyByName(f"iiwa_link_{i}", instance)
        assert plant.GetCollisionGeometriesForBody(body)
        assert plant.GetVisualGeometriesForBody(body)
    assert inspector.num_geometries() > 0


def _geometry(plant, inspector, body, name):
    for gid in plant.GetCollisionGeometriesForBody(body):
        if inspector.GetName(gid).endswith(name):
            return gid
    raise KeyError(name)


def _box_extent(inspector, gid, axis):
    """(min, max) of a Box geometry along a body axis (geometry not rotated)."""
    shape = inspector.GetShape(gid)
    assert isinstance(shape, Box)
    X_BG = inspector.GetPoseInFrame(gid)
    np.testing.assert_allclose(X_BG.rotation().matrix(), np.eye(3))
    half = shape.size()[axis] / 2
    c = X_BG.translation()[axis]
    return c - half, c + half


def test_shovel_blade_geometry_and_hydroelastic_properties():
    plant, scene_graph, (instance,) = _plant_with(["shovel.sdf"])
    plant.Finalize()
    inspector = scene_graph.model_inspector()
    body = plant.GetBodyByName("shovel", instance)
    assert body.default_mass() == pytest.approx(0.8)
    floor = _geometry(plant, inspector, body, "blade_floor_collision")
    left = _geometry(plant, inspector, body, "blade_wall_left_collision")
    right = _geometry(plant, inspector, body, "blade_wall_right_collision")
    back = _geometry(plant, inspector, body, "blade_wall_back_collision")
    length = _box_extent(inspector, floor, 0)[1] - _box_extent(inspector, back, 0)[1]
    width = _box_extent(inspector, left, 1)[0] - _box_extent(inspector, right, 1)[1]
    height = _box_extent(inspector, left, 2)[1] - _box_extent(inspector, floor, 2)[1]
    np.testing.assert_allclose((length, width, height), models.SHOVEL_BLADE_INNER, atol=1e-12)
    # The TCP frame sits on the blade floor's top face, centred.
    X_ST = plant.GetFrameByName("shovel_tcp", instance).GetFixedPoseInBodyFrame()
    np.testing.assert_allclose(X_ST.translation(),
                               [length / 2, 0, _box_extent(inspector, floor, 2)[1]], atol=1e-12)
    for gid in (floor, left, right, back, _geometry(plant, inspector, body, "handle_collision")):
        props = inspector.GetProximityProperties(gid)
        # (the compliance type's value has no Python binding; the SDF is checked below)
        assert props.HasProperty("hydroelastic", "compliance_type")
        assert props.GetProperty("hydroelastic", "hydroelastic_modulus") == pytest.approx(1e6)
        assert props.GetProperty("hydroelastic", "resolution_hint") > 0
        assert props.GetProperty("material", "hunt_crossley_dissipation") == pytest.approx(20)
        assert props.GetProperty("material", "coulomb_friction").static_friction() == 0.6
        assert props.GetProperty("material", "point_contact_stiffness") == pytest.approx(1e5)
    tree = ElementTree.parse(models.models_dir() / "shovel.sdf")
    for col in tree.iter("collision"):
        assert col.find(f"{DRAKE}proximity_properties/{DRAKE}compliant_hydroelastic") is not None


def test_gravel_box_geometry_is_rigid_hydroelastic():
    plant, scene_graph, (instance,) = _plant_with(["gravel_box.sdf"])
    plant.Finalize()
    inspector = scene_graph.model_inspector()
    body = plant.GetBodyByName("gravel_box", instance)
    g = {n: _geometry(plant, inspector, body, f"{n}_collision")
         for n in ("floor", "wall_front", "wall_back", "wall_left", "wall_right")}
    ext = {n: [_box_extent(inspector, gid, axis) for axis in range(3)] for n, gid in g.items()}
    length = ext["wall_front"][0][0] - ext["wall_back"][0][1]
    width = ext["wall_left"][1][0] - ext["wall_right"][1][1]
    height = ext["wall_left"][2][1] - ext["floor"][2][1]
    np.testing.assert_allclose((length, width, height), models.GRAVEL_BOX_INNER, atol=1e-12)
    assert _box_extent(inspector, g["floor"], 2)[1] == pytest.approx(0.0)
    for gid in g.values():
        props = inspector.GetProximityProperties(gid)
        assert props.HasProperty("hydroelastic", "compliance_type")
        assert not props.HasProperty("hydroelastic", "hydroelastic_modulus")
    tree = ElementTree.parse(models.models_dir() / "gravel_box.sdf")
    cols = list(tree.iter("collision"))
    assert len(cols) == 5
    for col in cols:
        assert col.find(f"{DRAKE}proximity_properties/{DRAKE}rigid_hydroelastic") is not None


def test_directives_load_scene_at_nominal_configuration():
    directives = LoadModelDirectives(str(models.diagrams_dir() / models.IIWA_SHOVEL_DIRECTIVES))
    assert len(directives.directives) >= 6
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, 0.002)
    h = models.load_iiwa_shovel(plant)
    plant.Finalize()
    assert plant.num_positions() == 7 and plant.num_actuators() == 7
    assert h.gravel_box is not None
    assert h.shovel_weld.parent_body().name() == "iiwa_link_7"
    assert h.shovel_weld.child_body().name() == "shovel"
    assert h.shovel_weld_index == h.shovel_weld.index()
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    pc = plant.GetMyContextFromRoot(context)
    # default_joint_positions of the directive == NOMINAL_Q
    np.testing.assert_allclose(plant.GetPositions(pc), models.NOMINAL_Q)
    X_WT = h.tool_frame.CalcPoseInWorld(pc)
    xi = planar_pose(X_WT.translation(), X_WT.rotation().matrix())
    np.testing.assert_allclose(xi, models.NOMINAL_TCP, atol=0.005)
    assert abs(X_WT.translation()[1]) < 1e-9
    np.testing.assert_allclose(X_WT.rotation().matrix(), np.eye(3), atol=0.005)
    # Over the box: the whole blade inside the box's inner footprint, above its floor.
    bx, by, bz = models.GRAVEL_BOX_POSITION
    Lx, Wy, _ = models.GRAVEL_BOX_INNER
    tip = h.tip_frame.CalcPoseInWorld(pc).translation()
    back = X_WT.translation() - [models.SHOVEL_BLADE_INNER[0] / 2, 0, 0]
    assert bx - Lx / 2 < back[0] and tip[0] < bx + Lx / 2
    assert X_WT.translation()[2] - 0.01 > bz
    # Well inside the joint limits and far from singular.
    q = models.NOMINAL_Q
    assert np.all(np.abs(q) < plant.GetPositionUpperLimits() - 0.45)
    J = plant.CalcJacobianSpatialVelocity(pc, JacobianWrtVariable.kV, h.tool_frame,
                                          np.zeros(3), plant.world_frame(), plant.world_frame())
    assert np.linalg.svd(J, compute_uv=False)[-1] > 0.1
    # No contact at the nominal configuration (arm, shovel, box).
    query = plant.get_geometry_query_input_port().Eval(pc)
    assert len(query.ComputePointPairPenetration()) == 0


def test_control_plant_and_package_paths():
    plant, h = models.make_control_plant()
    assert plant.is_finalized() and plant.num_positions() == 7 and h.gravel_box is None
    total = sum(plant.get_body(i).default_mass() for i in plant.GetBodyIndices(h.iiwa))
    assert total == pytest.approx(sum(MASSES))
    assert h.shovel_body.default_mass() == pytest.approx(0.8)
    parser = Parser(MultibodyPlant(0.0))
    models.add_package_paths(parser)
    models.add_package_paths(parser)  # idempotent
    assert parser.package_map().GetPath(models.PACKAGE_NAME) == str(models.package_root())
    # A weld pose that keeps the tool level at the nominal pose (documented in the dmd).
    X = RigidTransform(RollPitchYaw(0, PI, 0), np.zeros(3))
    np.testing.assert_allclose(
        (h.flange.CalcPoseInWorld(plant.CreateDefaultContext()) @ X).rotation().matrix(),
        np.eye(3), atol=0.005)


def test_shovel_box_contact_is_hydroelastic():
    """Lowering the nominal pose pushes the compliant blade into the rigid box floor."""
    from pydrake.multibody.plant import ContactModel

    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlantSceneGraph(builder, 0.0)
    plant.set_contact_model(ContactModel.kHydroelasticWithFallback)
    models.load_iiwa_shovel(plant)
    plant.Finalize()
    diagram = builder.Build()
    context = plant.GetMyContextFromRoot(diagram.CreateDefaultContext())
    q = models.NOMINAL_Q.copy()
    q[1] += 0.22  # shoulder forward: the blade floor reaches z ~ 0.02 at x ~ 0.54
    plant.SetPositions(context, q)
    results = plant.get_contact_results_output_port().Eval(context)
    assert results.num_point_pair_contacts() == 0
    assert results.num_hydroelastic_contacts() == 1
    surface = results.hydroelastic_contact_info(0).contact_surface()
    names = {scene_graph.model_inspector().GetName(g) for g in (surface.id_M(), surface.id_N())}
    assert names == {"shovel::blade_floor_collision", "gravel_box::floor_collision"}
    assert surface.total_area() > 1e-4
    assert results.hydroelastic_contact_info(0).F_Ac_W().translational()[2] != 0
