"""The digging scene in one MultibodyPlant: iiwa + shovel on the F/T weld + gravel box + pebbles.

See ``docs/digging_design.md`` for the scene's design (planar pebbles, contact
models). Also the planar tool-pose helpers (:func:`solve_tool_pose`,
:func:`tool_pose`) on a fixed-base model plant.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from pydrake.geometry import (
    CollisionFilterDeclaration,
    ProximityProperties,
    SceneGraph,
    Sphere,
)
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.plant import AddMultibodyPlant, CoulombFriction, MultibodyPlant
from pydrake.multibody.tree import (
    FixedOffsetFrame,
    JacobianWrtVariable,
    ModelInstanceIndex,
    PlanarJoint,
    RigidBody,
    SpatialInertia,
)
from pydrake.systems.framework import DiagramBuilder

from dsrl_drake.core.checks import as_float_array
from dsrl_drake.plants import cartesian as C
from dsrl_drake.scenarios.digging.config import DiggingConfig, GravelConfig
from dsrl_drake.scenarios.models import NOMINAL_Q, IiwaShovel, load_iiwa_shovel

__all__ = ["GRAVEL_INSTANCE", "Scene", "add_scene", "solve_tool_pose", "tool_pose"]

#: Name of the pebbles' model instance.
GRAVEL_INSTANCE = "gravel"


def _pebble_properties(g: GravelConfig) -> ProximityProperties:
    from pydrake.geometry import AddContactMaterial, AddRigidHydroelasticProperties

    props = ProximityProperties()
    AddRigidHydroelasticProperties(g.resolution_factor * g.radius, props)
    AddContactMaterial(g.dissipation, g.point_stiffness, CoulombFriction(g.friction, g.friction),
                       props)
    props.AddProperty("material", "relaxation_time", g.relaxation_time)
    return props


@dataclass
class Scene:
    """Handles of the scene in one plant (see :func:`add_scene`)."""

    plant: MultibodyPlant
    scene_graph: SceneGraph
    models: IiwaShovel
    gravel: ModelInstanceIndex
    pebbles: list[RigidBody]


def add_scene(builder: DiagramBuilder, cfg: DiggingConfig) -> Scene:
    """Add the plant (iiwa, shovel, box, pebbles) + SceneGraph to ``builder``; finalized.

    The plant is ``AddMultibodyPlant(cfg.plant.multibody, builder)`` (Drake's
    ``MultibodyPlantConfig``: 5 ms, SAP, hydroelastic with fallback in the shipped
    scene); the fixed models come from ``cfg.plant.directives``, the pebbles from
    ``cfg.gravel`` (rigid-hydroelastic spheres, planar or free joints).
    """
    plant, scene_graph = AddMultibodyPlant(cfg.plant.multibody, builder)
    models = load_iiwa_shovel(plant, directives_path=cfg.resolve(cfg.plant.directives))
    g = cfg.gravel
    gravel = plant.AddModelInstance(GRAVEL_INSTANCE)
    props = _pebble_properties(g)
    radii, masses = g.sizes()
    pebbles = []
    planes = []
    if g.joint == "planar":
        for k, y in enumerate(g.planes):
            planes.append(plant.AddFrame(FixedOffsetFrame(
                f"gravel_plane_{k}", plant.world_frame(),
                RigidTransform(RotationMatrix.MakeXRotation(np.pi / 2), [0.0, float(y), 0.0]))))
    for i in range(g.count):
        r = float(radii[i])
        body = plant.AddRigidBody(f"pebble_{i:03d}", gravel,
                                  SpatialInertia.SolidSphereWithMass(float(masses[i]), r))
        props_i = ProximityProperties(props)
        props_i.UpdateProperty("hydroelastic", "resolution_hint", g.resolution_factor * r)
        plant.RegisterCollisionGeometry(body, RigidTransform(), Sphere(r), "collision", props_i)
        plant.RegisterVisualGeometry(body, RigidTransform(), Sphere(r), "visual",
                                     np.array([0.55, 0.5, 0.45, 1.0]))
        if g.joint == "planar":
            plant.AddJoint(PlanarJoint(f"pebble_{i:03d}_joint", planes[i % len(planes)],
                                       body.body_frame(), np.zeros(3)))
        pebbles.append(body)
    plant.Finalize()
    # The arm's links never touch the gravel: drop those pairs from the broadphase.
    arm = [plant.GetBodyByName(f"iiwa_link_{i}", models.iiwa) for i in range(8)]
    if pebbles:
        arm_set = plant.CollectRegisteredGeometries(arm)
        peb_set = plant.CollectRegisteredGeometries(pebbles)
        scene_graph.collision_filter_manager().Apply(
            CollisionFilterDeclaration().ExcludeBetween(arm_set, peb_set))
    return Scene(plant, scene_graph, models, gravel, pebbles)


def solve_tool_pose(plant: MultibodyPlant, tool_frame, xi: Sequence[float],
                    q0: Sequence[float] | None = None, *, tol: float = 1e-11,
                    max_iter: int = 100, y_plane: float = 0.0) -> np.ndarray:
    """Joint positions putting ``tool_frame`` at the planar pose ``xi`` (Newton, deterministic).

    Solves the 6-D task error (:func:`dsrl_drake.plants.cartesian.task_error`: ``xi`` in the
    plane ``y = y_plane``, roll = yaw = 0) by Gauss-Newton steps with the task
    Jacobian's pseudo-inverse, the nullspace step pulling towards ``q0`` (default
    :data:`~dsrl_drake.scenarios.models.NOMINAL_Q`). ``plant`` is a fixed-base model plant
    (:func:`~dsrl_drake.scenarios.models.make_control_plant`). Raises ``RuntimeError`` if it
    does not converge.
    """
    xi = as_float_array("xi", xi, ndim=1, shape=(3,))
    q0 = np.array(NOMINAL_Q if q0 is None else q0, dtype=float)
    q = q0.copy()
    ctx = plant.CreateDefaultContext()
    world = plant.world_frame()
    lo, hi = plant.GetPositionLowerLimits(), plant.GetPositionUpperLimits()
    for _ in range(max_iter):
        plant.SetPositions(ctx, q)
        X = tool_frame.CalcPoseInWorld(ctx)
        e = C.task_error(X.translation(), X.rotation().matrix(), xi[:2], xi[2], y_plane)
        if np.max(np.abs(e)) < tol:
            if np.any(q < lo) or np.any(q > hi):
                raise RuntimeError(f"solve_tool_pose: solution {q} violates joint limits")
            return q
        J = C.task_jacobian(plant.CalcJacobianSpatialVelocity(
            ctx, JacobianWrtVariable.kV, tool_frame, np.zeros(3), world, world))
        Jp = np.linalg.pinv(J)
        dq = Jp @ e + 0.5 * (np.eye(q.size) - Jp @ J) @ (q0 - q)
        q = q + dq
    raise RuntimeError(f"solve_tool_pose: no convergence to xi = {xi.tolist()}")


def tool_pose(plant: MultibodyPlant, tool_frame, q: Sequence[float]) -> np.ndarray:
    """The planar pose ``[x1, x2, phi]`` of ``tool_frame`` at joint positions ``q``."""
    ctx = plant.CreateDefaultContext()
    plant.SetPositions(ctx, np.asarray(q, dtype=float))
    X = tool_frame.CalcPoseInWorld(ctx)
    return C.planar_pose(X.translation(), X.rotation().matrix())
