"""The digging task's models (iiwa 14, shovel, gravel box) and how to load them.

The SDF files live in the repository's ``models/`` directory and the scene's model
directives in ``diagrams/``; both refer to each other with
``package://dsrl_drake/...``, the package ``dsrl_drake`` being the repository root
(registered by :func:`add_package_paths`). This works from a clean clone (and an
editable install); a plain wheel install does not ship ``models/``.

Frames and conventions (Rey Sec. 6, see ``diagrams/iiwa_shovel.dmd.yaml``): the
task plane is world x-z; x1 = world x (forward), x2 = world z (up), phi the pitch
about world -y. The controlled tool frame is ``shovel::shovel_tcp`` (centre of the
blade floor), aligned with the world at phi = 0.

Sizes (also documented in the SDF files):

- shovel blade inner length x width x wall height :data:`SHOVEL_BLADE_INNER`
  = 0.16 x 0.14 x 0.04 m (level-fill volume 8.96e-4 m^3);
- gravel box inner length x width x height :data:`GRAVEL_BOX_INNER` = 0.50 x 0.30 x
  0.20 m, inner floor centre at :data:`GRAVEL_BOX_POSITION` = (0.65, 0, 0) in world.

This module imports Drake (it is a scenario-layer helper, not part of the numpy core).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pydrake.multibody.parsing import (
    LoadModelDirectives,
    ModelDirectives,
    Parser,
    ProcessModelDirectives,
)
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import Body, Frame, JointIndex, ModelInstanceIndex, WeldJoint

from dsrl_drake.resources import package_root, resource_dir

__all__ = [
    "GRAVEL_BOX_INNER",
    "GRAVEL_BOX_POSITION",
    "IIWA_JOINT_NAMES",
    "IIWA_SHOVEL_DIRECTIVES",
    "NOMINAL_Q",
    "NOMINAL_TCP",
    "PACKAGE_NAME",
    "SHOVEL_BLADE_BOTTOM",
    "SHOVEL_BLADE_INNER",
    "IiwaShovel",
    "add_package_paths",
    "diagrams_dir",
    "load_iiwa_shovel",
    "make_control_plant",
    "models_dir",
    "package_root",
]

#: Package name of the repository root in Drake's PackageMap.
PACKAGE_NAME = "dsrl_drake"
#: File name (in ``diagrams/``) of the scene directives.
IIWA_SHOVEL_DIRECTIVES = "iiwa_shovel.dmd.yaml"
#: Joint names of the arm, in actuator / velocity order.
IIWA_JOINT_NAMES: tuple[str, ...] = tuple(f"iiwa_joint_{i}" for i in range(1, 8))

#: Nominal digging configuration (rad): arm in the x-z plane (q1 = q3 = q5 = q7 = 0),
#: elbow up, flange pointing down, shovel TCP at about (0.60, 0, 0.15) m with the blade
#: level (phi ~ 0), 0.15 m above the box floor. Smallest singular value of the tool
#: Jacobian ~0.21 (far from singular); all joints >= 0.46 rad inside their limits.
#: Also the ``default_joint_positions`` of ``diagrams/iiwa_shovel.dmd.yaml``.
NOMINAL_Q: np.ndarray = np.array([0.0, 0.39, 0.0, -1.63, 0.0, 1.12, 0.0])
NOMINAL_Q.setflags(write=False)
#: Approximate shovel TCP pose ``[x1, x2, phi]`` at :data:`NOMINAL_Q` (m, m, rad).
NOMINAL_TCP: tuple[float, float, float] = (0.6, 0.15, 0.0)

#: Shovel blade inner length (along the blade), width, wall height (m).
SHOVEL_BLADE_INNER: tuple[float, float, float] = (0.16, 0.14, 0.04)
#: The bottom face of the blade floor in the TCP frame, heel to tip, 9 points ``(a, b)``
#: (m): ``a`` along the blade (the TCP sits 0.088 m from the heel, 0.08 m from the tip
#: ``shovel_tip``), ``b = -0.01`` the floor plate's thickness below the TCP
#: (``models/shovel.sdf``: floor box 0.168 x 0.01 m centred 0.005 m below the TCP).
SHOVEL_BLADE_BOTTOM: tuple[tuple[float, float], ...] = tuple(
    (float(a), -0.01) for a in np.linspace(-0.088, 0.08, 9))
#: Gravel box inner length (world x), width (world y), wall height (m).
GRAVEL_BOX_INNER: tuple[float, float, float] = (0.50, 0.30, 0.20)
#: World position of the gravel box frame (centre of the inner floor).
GRAVEL_BOX_POSITION: tuple[float, float, float] = (0.65, 0.0, 0.0)


def models_dir() -> Path:
    """The shipped ``models/`` folder (package data; ``FileNotFoundError`` if absent)."""
    return resource_dir("models")


def diagrams_dir() -> Path:
    """The shipped ``diagrams/`` folder (package data; ``FileNotFoundError`` if absent)."""
    return resource_dir("diagrams")


def add_package_paths(parser: Parser) -> None:
    """Register the package ``dsrl_drake`` (:func:`package_root`) in ``parser``'s PackageMap.

    Idempotent; raises ``ValueError`` if the name is already bound to another path.
    """
    models_dir()  # fail early with a clear message
    root = str(package_root())
    pm = parser.package_map()
    if pm.Contains(PACKAGE_NAME):
        if Path(pm.GetPath(PACKAGE_NAME)).resolve() != Path(root).resolve():
            raise ValueError(f"package {PACKAGE_NAME!r} already maps to "
                             f"{pm.GetPath(PACKAGE_NAME)}, not {root}")
        return
    pm.Add(PACKAGE_NAME, root)


@dataclass(frozen=True)
class IiwaShovel:
    """Handles of the loaded digging models in one plant.

    Attributes
    ----------
    iiwa, shovel : ModelInstanceIndex
    gravel_box : ModelInstanceIndex or None
        None when loaded without the box.
    flange : Frame
        ``iiwa::iiwa_flange``.
    tool_frame : Frame
        ``shovel::shovel_tcp`` (the controlled point).
    tip_frame : Frame
        ``shovel::shovel_tip``.
    shovel_body : Body
    shovel_weld : WeldJoint
        Flange-shovel weld; ``plant.get_reaction_forces_output_port()`` entry
        ``shovel_weld.index()`` is the F/T sensor (spatial force on the shovel at the
        weld's child frame, expressed in world).
    """

    iiwa: ModelInstanceIndex
    shovel: ModelInstanceIndex
    gravel_box: ModelInstanceIndex | None
    flange: Frame
    tool_frame: Frame
    tip_frame: Frame
    shovel_body: Body
    shovel_weld: WeldJoint

    @property
    def shovel_weld_index(self) -> JointIndex:
        """Index of the F/T weld in the reaction-forces output port."""
        return self.shovel_weld.index()


def _filtered_directives(directives: ModelDirectives, include_gravel_box: bool
                         ) -> ModelDirectives:
    if include_gravel_box:
        return directives
    kept = []
    for d in directives.directives:
        if d.add_model is not None and d.add_model.name == "gravel_box":
            continue
        if d.add_weld is not None and d.add_weld.child.startswith("gravel_box::"):
            continue
        kept.append(d)
    out = ModelDirectives()
    out.directives = kept
    return out


def load_iiwa_shovel(
    plant: MultibodyPlant,
    parser: Parser | None = None,
    *,
    include_gravel_box: bool = True,
    directives_path: str | Path | None = None,
) -> IiwaShovel:
    """Add the iiwa, the shovel (welded to the flange) and the gravel box to ``plant``.

    Processes ``diagrams/iiwa_shovel.dmd.yaml`` (or ``directives_path``) with
    ``ProcessModelDirectives``. The plant is not finalized.

    Parameters
    ----------
    plant : MultibodyPlant
        Unfinalized plant (registered with a SceneGraph if geometry is wanted).
    parser : Parser, optional
        Parser to use (default ``Parser(plant)``); the ``dsrl_drake`` package is
        registered in it.
    include_gravel_box : bool
        Drop the box (e.g. for a controller's model plant).
    directives_path : path, optional
        Alternative directives file with the same model names.
    """
    if plant.is_finalized():
        raise ValueError("plant must not be finalized before load_iiwa_shovel")
    parser = Parser(plant) if parser is None else parser
    add_package_paths(parser)
    path = Path(directives_path) if directives_path is not None else (
        diagrams_dir() / IIWA_SHOVEL_DIRECTIVES)
    directives = _filtered_directives(LoadModelDirectives(str(path)), include_gravel_box)
    ProcessModelDirectives(directives, plant, parser)
    iiwa = plant.GetModelInstanceByName("iiwa")
    shovel = plant.GetModelInstanceByName("shovel")
    box = plant.GetModelInstanceByName("gravel_box") if include_gravel_box else None
    body = plant.GetBodyByName("shovel", shovel)
    weld = None
    for index in plant.GetJointIndices(shovel) + plant.GetJointIndices(iiwa):
        joint = plant.get_joint(index)
        if isinstance(joint, WeldJoint) and joint.child_body().index() == body.index():
            weld = joint
    if weld is None:
        raise RuntimeError("no WeldJoint found between the flange and the shovel")
    return IiwaShovel(
        iiwa=iiwa, shovel=shovel, gravel_box=box,
        flange=plant.GetFrameByName("iiwa_flange", iiwa),
        tool_frame=plant.GetFrameByName("shovel_tcp", shovel),
        tip_frame=plant.GetFrameByName("shovel_tip", shovel),
        shovel_body=body, shovel_weld=weld)


def make_control_plant(time_step: float = 0.0) -> tuple[MultibodyPlant, IiwaShovel]:
    """A finalized model plant with only the iiwa and the shovel (7 DOF, no geometry).

    What a controller evaluates its model with (Jacobian, mass matrix, gravity,
    including the empty shovel's weight), independent of the simulated scene's
    pebbles. Returns ``(plant, handles)``.
    """
    plant = MultibodyPlant(time_step)
    handles = load_iiwa_shovel(plant, include_gravel_box=False)
    plant.Finalize()
    return plant, handles
