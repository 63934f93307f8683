"""The KUKA digging task of Rey Sec. 6 as one Drake Diagram, its gravel beds and its backend.

Diagram (Rey Eq. (36)-(38), built once by :func:`build_digging_diagram`)::

    ReferenceIntegrator --x_ref--> GmrPolicySystem (input_offset = goal)
      state [x1, x2, phi]_ref  <--v_ref, omega_ref--+    | stiffness
      (world frame)                                  |    v
      x_ref, phi_ref ---------------------------> CartesianImpedanceController
                                   v_ref, omega_ref  ^ state(iiwa)   | actuation
                                                     |               v
                            MultibodyPlant (iiwa + shovel + gravel box + pebbles) + SceneGraph
                                 | reaction forces, state(iiwa)
                                 v
                            WeldWrenchSensor (the F/T weld, world frame)

    loggers (period dt): controller ``task_state`` (xi, xi_dot of the shovel),
    integrator ``integrated_state`` (the reference), controller ``applied_stiffness``,
    sensor ``wrench``.

Everything physical is inside the Diagram (nothing hand-integrated): the plant is
discrete with ``time_step = dt`` (SAP), the controller is a feedthrough sampled by
the plant at each step (so it runs at the plant's time step), the policy and the
integrator run at the same ``dt`` (the explicit reading of Eq. (36)-(38) in
``ERRATA.md``: step i evaluates ``GMR(x^ref_{i-1})``).

Scene (``diagrams/digging.dmd.yaml`` + :class:`GravelConfig`)
-----------------------------------------------------------
The iiwa 14, the shovel welded to its flange (the weld is the F/T sensor) and the
gravel box come from model directives; the pebbles are added from the config
(count, radius, mass, friction, joint type), spheres with *rigid* hydroelastic
geometry, while the shovel is *compliant* hydroelastic (``models/shovel.sdf``), so
shovel-pebble contact is hydroelastic and pebble-pebble / pebble-box contact falls
back to point contact (``hydroelastic_with_fallback``). Arm links never touch the
gravel (collision filter). Two pebble models (``GravelConfig.joint``):

``"planar"`` (shipped): each pebble has a ``PlanarJoint`` in a vertical x-z plane
    (3 DOF: x, z, pitch), the planes at fixed world y (``GravelConfig.planes``)
    spread evenly across the blade width, each plane representing a slab of width
    ``plane spacing`` of a 2.5-D bed. Pebbles of different planes never touch
    (spacing > diameter).
``"free"``: free 3-D pebbles (6 DOF) over the whole box floor.

The shipped scene and why (``diagrams/digging_scenario.yaml``)
~~~~~~~~~~~~~~~~~~~~~~~~~~~~~~~~~~~~~~~~~~~~~~~~~~~~~~~~~~~~~~
- *Planar pebbles*, 4 planes at y = +-0.0175, +-0.0525 m (slabs of 3.5 cm, together
  the blade's 14 cm inner width). With the same 120 pebbles free 3-D pebbles spread
  over the whole 0.50 x 0.30 m floor into a single layer (~3 cm): no bed to dig;
  a 3-D bed as deep as the planar one needs ~2.1x the pebbles (the box is 2.1x
  wider than the blade), at a multiple of the cost (measured numbers in the
  report of issue 5). Planar pebbles halve the DOFs per pebble, spend every pebble
  in front of the blade and cannot escape sideways.
- *120 pebbles* (30 per plane), radius 1.4 cm +- 20 % (polydisperse: equal disks
  crystallize into a jammed hexagonal packing), mass 0.0122 kg at the mean radius
  (particle density 1060 kg/m^3: a lightweight expanded-clay/shale aggregate).
  Settled bed depth 5.8 cm, bulk density 396 kg/m^3 (pebble mass / (0.50 m x
  0.14 m x 5.8 cm)): ``W_target`` = level fill of the blade = 8.96e-4 m^3 x
  396 kg/m^3 x g = 3.48 N (the paper's target is 3.5 N).
- Why these: the weights of Eq. (35) are per N of payload; with rock pebbles
  (2650 kg/m^3, ``W_target`` 8.7 N) the gravel term dominated and the payload kept
  growing up to s = 700-1000 N/m (granular resistance scales with the weight, so a
  stiffer arm always dug more), i.e. the best constant stiffness lay far above
  400 N/m; the lighter aggregate moves the penetration threshold by the same factor
  (2.5) and the payload saturates at ~250 N/m. A *shallow bed* (1.5 x the blade's
  wall height) lets the box floor bound the dig: the deeper beds tried first
  (8.6 cm, 3 planes of 1.5 cm pebbles) heaped the blade to 130 % of the level fill.
- *Friction 0.6* for pebbles, shovel and box (the prototype's value); pebble
  friction 0.2-0.5 was tried: lower friction lets the blade heap more at high
  stiffness, it does not make the payload saturate earlier.
- *Measured trade-off*: see ``data/digging/make_digging_data.json`` (initial policy,
  5 beds, ``experiments/make_digging_data.py --evaluate``) and the report of issue
  5. Outcomes are bimodal per bed (the blade gets under the berm it pushes, or rides
  over it): compare means over beds.
- *Teacher*: slice in along the blade axis at -0.8 rad (so the edge, not the face,
  leads; a vertical plunge with a flat blade is a bearing-capacity test the arm
  loses below ~1000 N/m), the tip reaching the floor, drag 18 cm along the floor,
  scoop (tip up to 0.45 rad) and lift to the goal 20 cm above the floor.
- *15 s episodes* (Rey Sec. 6), demos of 10.4-12 s at 6 cm/s.
- *Pebble sleeping* (``GravelConfig.sleep``): pebbles at rest 8 cm or more from the
  shovel, none of whose neighbours moves, are locked (their DOFs and mutual
  contacts leave the SAP problem) and woken when the shovel or a moving neighbour
  comes near; about half of the pebbles sleep at any time, ~1.6x faster.

Beds
----
A :class:`Bed` is a settled pebble state (:func:`settle_bed`: pebbles dropped on a
jittered grid, seeded, and simulated with the arm locked at its start pose until
at rest), stored as npz (``data/digging/beds/bed_<seed>.npz``). Rollouts start from
a stored bed (no rollout spends time letting gravel fall).

Reset per rollout
-----------------
The default Context (built once) is restored with
``SetTimeStateAndParametersFrom``; then theta (the policy's numeric parameter),
the pebbles' positions and velocities (from the bed), the arm at ``q_start``
(at rest) and the integrator at the measured start pose ``xi(q_start)`` are set and
the logs cleared. Rollouts are deterministic: the same theta on the same bed gives
bit-identical logs.

Backend
-------
:class:`DiggingBackend` ``run(thetas, seeds=None, beds=None) -> TrajectoryBatch``.
Which bed a rollout uses (``bed_mode``): ``"seed"`` (default) -- rollout ``r`` uses
bed ``seeds[r] % n_beds`` (``r % n_beds`` without seeds), so a learner's seeds pick
the beds, as the gravel of a real robot changes between scoops; ``"all"`` -- every
rollout runs on every bed (the situations axis S = n_beds, averaged by the task),
for evaluations. ``beds=`` (N,) overrides both with explicit bed indices.
:func:`digging_backend_spec` makes the picklable
:class:`~dsrl_drake.rollouts.parallel.BackendSpec` a process-pool worker builds it
from (:func:`build_digging_backend`).
"""

import dataclasses
import hashlib
import math
import os
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from pydrake.geometry import (
    CollisionFilterDeclaration,
    ProximityProperties,
    SceneGraph,
    Sphere,
)
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.plant import (
    AddMultibodyPlant,
    CoulombFriction,
    MultibodyPlant,
    MultibodyPlantConfig,
)
from pydrake.multibody.tree import (
    FixedOffsetFrame,
    JacobianWrtVariable,
    ModelInstanceIndex,
    PlanarJoint,
    RigidBody,
    SpatialInertia,
)
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import BasicVector, Context, Diagram, DiagramBuilder, LeafSystem
from pydrake.systems.primitives import LogVectorOutput, VectorLogSink

from dsrl_drake.core.checks import as_float_array, check_int
from dsrl_drake.core.config import ConfigError, from_dict, load_yaml, to_dict
from dsrl_drake.learning.tasks import Task, TrajectoryBatch
from dsrl_drake.plants import cartesian as C
from dsrl_drake.plants.cartesian import CartesianImpedanceGains
from dsrl_drake.plants.digging import GRAVITY, ScoopParams, digging_task, level_fill_weight
from dsrl_drake.policies.gmr import GmrPolicy
from dsrl_drake.rollouts.base import check_thetas
from dsrl_drake.scenarios.models import (
    GRAVEL_BOX_INNER,
    GRAVEL_BOX_POSITION,
    NOMINAL_Q,
    SHOVEL_BLADE_INNER,
    IiwaShovel,
    diagrams_dir,
    load_iiwa_shovel,
    make_control_plant,
    package_root,
)
from dsrl_drake.systems.cartesian_impedance import CartesianImpedanceController
from dsrl_drake.systems.gmr_policy import GmrPolicySystem
from dsrl_drake.systems.reference_integrator import ReferenceIntegrator

__all__ = [
    "DEFAULT_CONFIG_PATH",
    "SMOKE_CONFIG_PATH",
    "Bed",
    "ControllerConfig",
    "DiggingBackend",
    "DiggingConfig",
    "DiggingDiagram",
    "EpisodeConfig",
    "GravelConfig",
    "PlantConfig",
    "PolicyConfig",
    "TeacherConfig",
    "WeldWrenchSensor",
    "build_digging_backend",
    "build_digging_diagram",
    "digging_backend_spec",
    "initial_policy",
    "load_beds",
    "load_digging_config",
    "settle_bed",
    "solve_tool_pose",
]

#: The shipped scenario config and its smoke variant (tests).
DEFAULT_CONFIG_PATH = diagrams_dir() / "digging_scenario.yaml"
SMOKE_CONFIG_PATH = diagrams_dir() / "digging_scenario_smoke.yaml"
#: Name of the pebbles' model instance.
GRAVEL_INSTANCE = "gravel"
PEBBLE_JOINTS = ("planar", "free")


# ========================================================================== config
@dataclass
class PlantConfig:
    """MultibodyPlant settings.

    Attributes
    ----------
    time_step : float
        Plant step = controller, policy and integrator period ``dt`` (s).
    contact_model : str
        ``MultibodyPlantConfig.contact_model`` (``"hydroelastic_with_fallback"``).
    discrete_contact_approximation : str
        ``"sap"``, ``"lagged"``, ``"similar"`` or ``"tamsi"``.
    directives : str
        Model directives of the fixed scene, a path relative to the repository root
        or absolute (default ``diagrams/digging.dmd.yaml``).
    """

    time_step: float = 0.005
    contact_model: str = "hydroelastic_with_fallback"
    discrete_contact_approximation: str = "sap"
    directives: str = "diagrams/digging.dmd.yaml"


@dataclass
class GravelConfig:
    """The pebbles (SI units).

    Attributes
    ----------
    count : int
        Number of pebbles.
    radius : float
        Mean pebble radius (m).
    radius_spread : float
        Polydispersity: pebble radii are ``radius (1 + radius_spread u_i)``, ``u_i``
        uniform in [-1, 1] from ``radius_seed`` (the same for every bed: the sizes
        are part of the plant). Monodisperse disks crystallize into a jammed
        hexagonal packing; a spread keeps the bed amorphous, as gravel is.
    radius_seed : int
    mass : float
        Mass of a pebble of the mean radius (kg); a pebble's mass scales with
        ``r^3`` (constant rock density).
    joint : {"planar", "free"}
        A ``PlanarJoint`` in an x-z plane per pebble, or free 3-D bodies.
    planes : list of float
        World y of the planes (``"planar"``); pebble i goes to plane ``i % len``.
    friction : float
        Pebble Coulomb friction (static = dynamic); Drake combines a pair's
        coefficients as ``2 mu1 mu2 / (mu1 + mu2)`` (the shovel and box have 0.6).
    resolution_factor : float
        Hydroelastic mesh resolution hint as a fraction of the radius.
    dissipation : float
        Hunt-Crossley dissipation (s/m).
    relaxation_time : float
        SAP relaxation time (s).
    point_stiffness : float
        Point-contact stiffness (N/m) of the fallback contacts.
    spawn_gap : float
        Gap between neighbouring pebbles on the drop grid (m).
    spawn_jitter : float
        Uniform jitter of the drop positions (m).
    settle_time : float
        Maximum settling time (s).
    settle_speed : float
        Settled when every pebble is slower than this (m/s), checked every 0.1 s
        after 0.5 s.
    sleep : bool
        Pebble sleeping (see :meth:`DiggingDiagram.simulate`): every ``sleep_interval``
        plant steps, pebbles farther than ``sleep_distance`` (m) from the shovel and
        slower than ``sleep_speed`` (m/s), none of whose neighbours is moving, are
        locked (``Joint::Lock``: SAP drops their DOFs and their mutual contacts);
        locked pebbles wake when the shovel comes within ``sleep_distance`` or a
        touching neighbour moves.
    sleep_distance, sleep_speed : float
    sleep_interval : int
    bed_depth : float
        Mean surface height of the settled beds above the box floor (m), stated (the
        data script measures it; tests check the shipped beds against it).
    bulk_density : float
        Pebble mass per bed volume (kg/m^3) of the settled beds: for ``"planar"``
        the bed volume is box length x (number of planes x plane spacing) x
        ``bed_depth``; stated, like ``bed_depth``.
    """

    count: int = 120
    radius: float = 0.014
    radius_spread: float = 0.2
    radius_seed: int = 0
    mass: float = 0.0122
    joint: str = "planar"
    planes: list[float] = field(default_factory=lambda: [-0.0525, -0.0175, 0.0175, 0.0525])
    friction: float = 0.6
    resolution_factor: float = 0.5
    dissipation: float = 20.0
    relaxation_time: float = 0.01
    point_stiffness: float = 1e5
    spawn_gap: float = 0.004
    spawn_jitter: float = 0.003
    settle_time: float = 3.0
    settle_speed: float = 0.005
    sleep: bool = True
    sleep_distance: float = 0.08
    sleep_speed: float = 0.01
    sleep_interval: int = 10
    bed_depth: float = 0.058
    bulk_density: float = 396.0

    def sizes(self) -> tuple[np.ndarray, np.ndarray]:
        """Per-pebble radii and masses, arrays (count,)."""
        u = np.random.default_rng(self.radius_seed).uniform(-1.0, 1.0, size=self.count)
        radii = self.radius * (1.0 + self.radius_spread * u)
        return radii, self.mass * (radii / self.radius) ** 3

    @property
    def max_radius(self) -> float:
        return self.radius * (1.0 + self.radius_spread)

    @property
    def slab_width(self) -> float:
        """Width (m, world y) of the bed slab one plane represents (``"planar"``)."""
        p = np.sort(np.asarray(self.planes, dtype=float))
        return float(np.mean(np.diff(p))) if p.size > 1 else float(SHOVEL_BLADE_INNER[1])


@dataclass
class ControllerConfig:
    """Cartesian impedance gains (:class:`~dsrl_drake.plants.cartesian.CartesianImpedanceGains`).

    ``s_min``/``s_max`` are the stiffness bounds (N/m) the applied stiffness is
    clamped to. ``cap_at_time_step``: cap the modal frequencies at ``0.4 / dt`` (the
    pitch mode of ``10 s`` would otherwise reach 120-310 rad/s, unstable at 5 ms).
    """

    damping_ratio: float = 1.0
    orientation_scale: float = 10.0
    k_out_translation: float = 2000.0
    k_out_rotation: float = 50.0
    k_null: float = 10.0
    d_null: float = 2.0
    s_min: float = 10.0
    s_max: float = 3000.0
    damping_mode: str = "double_diagonalization"
    cap_at_time_step: bool = True

    def gains(self) -> CartesianImpedanceGains:
        """The gains (``omega_max`` left to the controller's ``time_step`` cap)."""
        return CartesianImpedanceGains(
            damping_ratio=self.damping_ratio, orientation_scale=self.orientation_scale,
            k_out_translation=self.k_out_translation, k_out_rotation=self.k_out_rotation,
            k_null=self.k_null, d_null=self.d_null, s_min=self.s_min, s_max=self.s_max)


@dataclass
class EpisodeConfig:
    """The task: poses, episode length, stiffness and the cost of Rey Eq. (35).

    Attributes
    ----------
    duration : float
        Episode length (s); ``n_steps = round(duration / dt)``.
    start : list (3,)
        World ``[x1, x2, phi]`` of the tool at the start (robot at rest there; the
        reference starts at the pose measured at the solved ``q_start``).
    goal : list (3,)
        World ``[x1, x2, phi]`` of the goal (the end of the scoop, lifted out).
    target_payload : float or None
        ``W_target`` (N); None: the level-fill weight of the blade
        (:func:`~dsrl_drake.plants.digging.level_fill_weight` of the blade's inner size and
        ``gravel.bulk_density``).
    payload_window : float
        Final time window averaged for the payload reading (s).
    w_gravel, w_goal, w_force, w_stiffness, w_acceleration, R : float
        Weights of Rey Eq. (35).
    """

    duration: float = 15.0
    start: list[float] = field(default_factory=lambda: [0.50, 0.17, 0.0])
    goal: list[float] = field(default_factory=lambda: [0.78, 0.20, 0.45])
    target_payload: float | None = None
    payload_window: float = 0.1
    w_gravel: float = 1.0
    w_goal: float = 10.0
    w_force: float = 1e-6
    w_stiffness: float = 5e-7
    w_acceleration: float = 1e-4
    R: float = 1e-12


@dataclass
class TeacherConfig:
    """The scripted teacher (:mod:`dsrl_drake.plants.digging`): base scoop, stated variation.

    The fields ``entry_x`` ... ``approach`` are the base
    :class:`~dsrl_drake.plants.digging.ScoopParams`; ``variation`` maps some of them to the
    half-width of a uniform draw per demo (``teacher_params``), with ``seed``.
    ``dt`` is the teacher's sample period, ``n_samples`` the samples per demo.
    """

    n_demos: int = 5
    seed: int = 0
    # defaults: the base scoop of dsrl_drake.plants.digging (one source of the numbers)
    entry_x: float = ScoopParams.entry_x
    depth: float = ScoopParams.depth
    angle: float = ScoopParams.angle
    drag_depth: float = ScoopParams.drag_depth
    drag: float = ScoopParams.drag
    drag_angle: float = ScoopParams.drag_angle
    speed: float = ScoopParams.speed
    scoop_angle: float = ScoopParams.scoop_angle
    approach: float = ScoopParams.approach
    variation: dict[str, float] = field(default_factory=lambda: {
        "entry_x": 0.02, "depth": 0.008, "drag_depth": 0.008, "angle": 0.10, "speed": 0.01})
    dt: float = 0.01
    n_samples: int = 400

    def scoop_params(self):
        """The base :class:`~dsrl_drake.plants.digging.ScoopParams`."""
        names = [f.name for f in dataclasses.fields(ScoopParams)]
        return ScoopParams(**{n: getattr(self, n) for n in names})

    def params(self) -> list:
        """The ``n_demos`` drawn :class:`~dsrl_drake.plants.digging.ScoopParams`."""
        from dsrl_drake.plants.digging import teacher_params

        return teacher_params(self.n_demos, seed=self.seed, base=self.scoop_params(),
                              variation=self.variation)

    def demos(self, start: Sequence[float], goal: Sequence[float]):
        """The goal-centred demonstrations (``teacher_demos``)."""
        from dsrl_drake.plants.digging import teacher_demos

        return teacher_demos(self.params(), start, goal, dt=self.dt, n_samples=self.n_samples)


@dataclass
class PolicyConfig:
    """The initial policy (:func:`initial_policy`).

    Attributes
    ----------
    n_components : int
        Gaussians of the GMM (4, Rey Sec. 6).
    default_stiffness : float
        Uniform stiffness ``s0`` (N/m) of the initial policy.
    em_seed : int
        Seed of the EM's k-means initialization (``GmrPolicy.fit``).
    """

    n_components: int = 4
    default_stiffness: float = 150.0
    em_seed: int = 1


@dataclass
class DiggingConfig:
    """The digging scenario (``diagrams/digging_scenario.yaml``).

    Attributes
    ----------
    plant, gravel, controller, episode, policy, teacher
        See :class:`PlantConfig`, :class:`GravelConfig`, :class:`ControllerConfig`,
        :class:`EpisodeConfig`, :class:`PolicyConfig`, :class:`TeacherConfig`.
    beds : list of str
        Bed files (repository-relative or absolute), default of the backend.
    demos : str
        Demonstrations file (repository-relative or absolute).
    name : str
    """

    plant: PlantConfig = field(default_factory=PlantConfig)
    gravel: GravelConfig = field(default_factory=GravelConfig)
    controller: ControllerConfig = field(default_factory=ControllerConfig)
    episode: EpisodeConfig = field(default_factory=EpisodeConfig)
    policy: PolicyConfig = field(default_factory=PolicyConfig)
    teacher: TeacherConfig = field(default_factory=TeacherConfig)
    beds: list[str] = field(default_factory=list)
    demos: str = "data/digging/demos.npz"
    name: str = "digging"

    # ------------------------------------------------------------ derived
    @property
    def dt(self) -> float:
        return self.plant.time_step

    @property
    def n_steps(self) -> int:
        return int(round(self.episode.duration / self.plant.time_step))

    @property
    def target_payload(self) -> float:
        """``W_target`` (N)."""
        if self.episode.target_payload is not None:
            return float(self.episode.target_payload)
        return level_fill_weight(SHOVEL_BLADE_INNER, self.gravel.bulk_density)

    @property
    def payload_window_steps(self) -> int:
        return max(1, int(round(self.episode.payload_window / self.plant.time_step)))

    def task(self, empty_weight: float | None = None) -> Task:
        """The cost of Rey Eq. (35) for this scene (:func:`dsrl_drake.plants.digging.digging_task`)."""
        e = self.episode
        return digging_task(self.target_payload, window=self.payload_window_steps,
                            empty_weight=empty_weight, w_gravel=e.w_gravel, w_goal=e.w_goal,
                            w_force=e.w_force, w_stiffness=e.w_stiffness,
                            w_acceleration=e.w_acceleration, R=e.R)

    def to_dict(self) -> dict:
        return to_dict(self)

    def resolve(self, path: str) -> Path:
        """A config path (repository-relative or absolute) as an absolute path."""
        p = Path(path)
        return p if p.is_absolute() else package_root() / p

    def validate(self) -> "DiggingConfig":
        """Check values (``ConfigError`` naming the key); returns self."""
        def pos(where: str, v: float) -> None:
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ConfigError(f"{where}: must be a positive number, got {v!r}")

        pos("plant.time_step", self.plant.time_step)
        if self.plant.contact_model not in ("hydroelastic_with_fallback", "hydroelastic",
                                            "point"):
            raise ConfigError(f"plant.contact_model: unknown {self.plant.contact_model!r}")
        if self.plant.discrete_contact_approximation not in ("sap", "lagged", "similar",
                                                             "tamsi"):
            raise ConfigError("plant.discrete_contact_approximation: unknown "
                              f"{self.plant.discrete_contact_approximation!r}")
        g = self.gravel
        if not isinstance(g.count, int) or g.count < 0:
            raise ConfigError(f"gravel.count: must be an int >= 0, got {g.count!r}")
        if not (0 <= g.radius_spread < 1):
            raise ConfigError(f"gravel.radius_spread: must be in [0, 1), got {g.radius_spread}")
        for name in ("radius", "mass", "friction", "resolution_factor", "settle_time",
                     "bed_depth", "bulk_density", "point_stiffness", "settle_speed"):
            pos(f"gravel.{name}", getattr(g, name))
        if not isinstance(g.sleep_interval, int) or g.sleep_interval < 1:
            raise ConfigError(f"gravel.sleep_interval: must be an int >= 1, got "
                              f"{g.sleep_interval!r}")
        for name in ("dissipation", "relaxation_time", "spawn_gap", "spawn_jitter",
                     "sleep_distance", "sleep_speed"):
            v = getattr(g, name)
            if not (math.isfinite(v) and v >= 0):
                raise ConfigError(f"gravel.{name}: must be >= 0, got {v!r}")
        if g.joint not in PEBBLE_JOINTS:
            raise ConfigError(f"gravel.joint: must be one of {PEBBLE_JOINTS}, got {g.joint!r}")
        if g.joint == "planar":
            if not g.planes:
                raise ConfigError("gravel.planes: planar pebbles need at least one plane")
            p = np.sort(np.asarray(g.planes, dtype=float))
            if p.size > 1 and np.min(np.diff(p)) <= 2 * g.max_radius:
                raise ConfigError(f"gravel.planes: spacing {np.min(np.diff(p)):.4f} m must "
                                  f"exceed the largest pebble diameter {2 * g.max_radius} m")
            if np.max(np.abs(p)) + g.max_radius >= GRAVEL_BOX_INNER[1] / 2:
                raise ConfigError("gravel.planes: pebbles must fit inside the box width")
        c = self.controller
        try:
            c.gains()
        except (TypeError, ValueError) as exc:
            raise ConfigError(f"controller: {exc}") from None
        if c.damping_mode not in C.DAMPING_MODES:
            raise ConfigError(f"controller.damping_mode: must be one of {C.DAMPING_MODES}")
        e = self.episode
        pos("episode.duration", e.duration)
        pos("policy.default_stiffness", self.policy.default_stiffness)
        if not isinstance(self.policy.n_components, int) or self.policy.n_components < 1:
            raise ConfigError("policy.n_components: must be an int >= 1")
        try:
            self.teacher.params()
        except (TypeError, ValueError) as exc:
            raise ConfigError(f"teacher: {exc}") from None
        pos("episode.payload_window", e.payload_window)
        for name in ("start", "goal"):
            v = getattr(e, name)
            if len(v) != 3 or not all(math.isfinite(x) for x in v):
                raise ConfigError(f"episode.{name}: must be 3 finite numbers [x1, x2, phi]")
        if e.target_payload is not None:
            pos("episode.target_payload", e.target_payload)
        if self.n_steps < 2:
            raise ConfigError("episode.duration: must span at least 2 plant steps")
        if self.payload_window_steps > self.n_steps:
            raise ConfigError("episode.payload_window: longer than the episode")
        return self


def load_digging_config(source: DiggingConfig | Mapping[str, Any] | str | os.PathLike | None
                        = None) -> DiggingConfig:
    """A validated :class:`DiggingConfig` from a config, a mapping or a YAML file.

    YAML files are read with ``pydrake.common.yaml.yaml_load_typed`` (unknown keys and
    wrong types raise :class:`~dsrl_drake.core.config.ConfigError` naming them); a mapping
    goes through the same loader. Default: :data:`DEFAULT_CONFIG_PATH`.
    """
    import yaml
    from pydrake.common.yaml import yaml_load_typed

    if source is None:
        source = DEFAULT_CONFIG_PATH
    if isinstance(source, DiggingConfig):
        return dataclasses.replace(source).validate()
    if isinstance(source, Mapping):
        raw, where = dict(source), "digging config"
    else:
        path = Path(source)
        if not path.is_file():
            raise FileNotFoundError(f"digging config not found: {path}")
        raw, where = load_yaml(path), str(path)
    # The project's strict checker first (its messages name the key path, e.g.
    # "digging config.gravel: unknown key(s) ['bogus']"), then Drake's typed loader.
    from_dict(DiggingConfig, raw, where)
    try:
        cfg = yaml_load_typed(schema=DiggingConfig, data=yaml.safe_dump(raw),
                              retain_map_defaults=False)
    except (RuntimeError, ValueError, TypeError) as exc:
        raise ConfigError(f"{where}: {exc}") from None
    return cfg.validate()


def initial_policy(cfg: DiggingConfig | Mapping | str | None = None,
                   default_stiffness: float | None = None, demos: Any = None) -> GmrPolicy:
    """The initial policy of Rey Sec. 6: GMR of the demos, uniform stiffness ``s0``.

    ``GmrPolicy.fit(demos, cfg.policy.n_components, n_in=2, extra_names=("omega",),
    default_stiffness=s0, seed=cfg.policy.em_seed)`` on the goal-centred demos
    (default: ``cfg.demos``); ``s0`` defaults to ``cfg.policy.default_stiffness``.
    """
    from dsrl_drake.demos.demonstrations import Demonstrations
    from dsrl_drake.plants.digging import load_digging_demos

    cfg = load_digging_config(cfg)
    if demos is None:
        demos = load_digging_demos(cfg.resolve(cfg.demos)).demos
    if not isinstance(demos, Demonstrations):
        raise TypeError(f"demos must be Demonstrations, got {type(demos).__name__}")
    s0 = cfg.policy.default_stiffness if default_stiffness is None else default_stiffness
    return GmrPolicy.fit(demos, cfg.policy.n_components, seed=cfg.policy.em_seed, n_in=2,
                         extra_names=("omega",), default_stiffness=float(s0))


# ========================================================================== scene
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
    """Add the plant (iiwa, shovel, box, pebbles) + SceneGraph to ``builder``; finalized."""
    p = cfg.plant
    plant, scene_graph = AddMultibodyPlant(MultibodyPlantConfig(
        time_step=p.time_step, contact_model=p.contact_model,
        discrete_contact_approximation=p.discrete_contact_approximation), builder)
    models = load_iiwa_shovel(plant, directives_path=cfg.resolve(p.directives))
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


# ========================================================================== sensor
class WeldWrenchSensor(LeafSystem):
    """The F/T weld: the reaction wrench of a ``WeldJoint``, expressed in world.

    MultibodyPlant's reaction-forces output gives, per joint, the spatial force
    ``F_CJc_Jc`` on the child body C at the joint's child frame Jc, expressed in Jc.
    This system rotates it to world: ``wrench = [R_WJc tau, R_WJc f]`` (6), the force
    the flange applies on the shovel at the mount, world frame (at rest, empty:
    ``f = (0, 0, m_s g)``).

    Parameters
    ----------
    plant : MultibodyPlant
        The simulated plant.
    weld : WeldJoint
        The sensor weld of ``plant``.
    model_plant : MultibodyPlant, optional
        A fixed-base model plant holding the same weld child frame (same names), e.g.
        :func:`~dsrl_drake.scenarios.models.make_control_plant`. If given, ``R_WJc`` comes from
        forward kinematics of the robot state (input ``state``, the arm's
        ``[q, v]``); otherwise from the plant's body poses (input ``body_poses``).
        The first is cheaper in scenes with many bodies (it does not convert every
        body's pose to Python each step).

    Ports: input ``reaction_forces`` (abstract, the plant's
    ``get_reaction_forces_output_port()``), input ``body_poses`` (abstract) or
    ``state`` (vector), output ``wrench`` (6).
    """

    def __init__(self, plant: MultibodyPlant, weld, *,
                 model_plant: MultibodyPlant | None = None) -> None:
        super().__init__()
        self._index = int(weld.index())
        child = weld.frame_on_child()
        self._R_BJc = child.GetFixedPoseInBodyFrame().rotation().matrix()
        self._forces = self.DeclareAbstractInputPort(
            "reaction_forces", plant.get_reaction_forces_output_port().Allocate())
        self._model = model_plant
        if model_plant is None:
            self._body = int(child.body().index())
            self._poses = self.DeclareAbstractInputPort(
                "body_poses", plant.get_body_poses_output_port().Allocate())
            self._state = None
        else:
            body = child.body()
            self._model_frame = model_plant.GetBodyByName(
                body.name(), model_plant.GetModelInstanceByName(
                    plant.GetModelInstanceName(body.model_instance()))).body_frame()
            self._model_context = model_plant.CreateDefaultContext()
            self._state = self.DeclareVectorInputPort(
                "state", model_plant.num_positions() + model_plant.num_velocities())
            self._poses = None
        self.DeclareVectorOutputPort("wrench", 6, self._calc)

    def get_reaction_forces_input_port(self):
        return self._forces

    def get_body_poses_input_port(self):
        if self._poses is None:
            raise RuntimeError("this WeldWrenchSensor reads the robot state, not body poses")
        return self._poses

    def get_state_input_port(self):
        if self._state is None:
            raise RuntimeError("this WeldWrenchSensor reads body poses, not the robot state")
        return self._state

    def _calc(self, context: Context, output: BasicVector) -> None:
        F = self._forces.Eval(context)[self._index]
        if self._model is None:
            R_WB = self._poses.Eval(context)[self._body].rotation().matrix()
        else:
            x = self._state.Eval(context)
            self._model.SetPositions(self._model_context, x[:self._model.num_positions()])
            R_WB = self._model_frame.CalcPoseInWorld(self._model_context).rotation().matrix()
        R = R_WB @ self._R_BJc
        output.SetFromVector(np.concatenate([R @ F.rotational(), R @ F.translational()]))


# ============================================================================ beds
@dataclass
class Bed:
    """A settled gravel bed (the pebbles' positions and velocities in the plant's order).

    Attributes
    ----------
    q, v : arrays
        ``plant.GetPositions/GetVelocities(context, gravel)`` of the settled bed.
    joint : str
    count : int
    radii : array (count,)
        Pebble radii the bed was settled with (checked against the config).
    seed : int
    settle_time : float
        Simulated time until settled (s).
    surface : float
        Mean bed surface height above the box floor (m) (:func:`bed_surface`).
    name : str
    """

    q: np.ndarray
    v: np.ndarray
    joint: str
    count: int
    radii: np.ndarray
    seed: int = 0
    settle_time: float = 0.0
    surface: float = 0.0
    name: str = ""

    def check(self, cfg: DiggingConfig) -> None:
        """``ValueError`` if the bed was not settled for ``cfg``'s pebbles."""
        g = cfg.gravel
        radii = g.sizes()[0]
        if (self.joint, self.count) != (g.joint, g.count) or self.radii.shape != radii.shape \
                or not np.allclose(self.radii, radii, rtol=0, atol=1e-12):
            raise ValueError(f"bed {self.name!r} holds {self.count} {self.joint} pebbles (mean "
                             f"radius {np.mean(self.radii):.4f}); the config has {g.count} "
                             f"{g.joint} pebbles (mean radius {g.radius}, spread "
                             f"{g.radius_spread}, seed {g.radius_seed})")

    def save(self, path: str | os.PathLike) -> Path:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(path.name + ".tmp.npz")
        np.savez(tmp, q=self.q, v=self.v, joint=np.array(self.joint), count=np.array(self.count),
                 radii=np.asarray(self.radii), seed=np.array(self.seed),
                 settle_time=np.array(self.settle_time), surface=np.array(self.surface))
        os.replace(tmp, path)
        return path

    @classmethod
    def load(cls, path: str | os.PathLike) -> "Bed":
        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"bed file not found: {path}")
        with np.load(path, allow_pickle=False) as d:
            missing = {"q", "v", "joint", "count", "radii"} - set(d.files)
            if missing:
                raise ValueError(f"{path} is not a bed file: missing {sorted(missing)}")
            return cls(q=d["q"].copy(), v=d["v"].copy(), joint=str(d["joint"]),
                       count=int(d["count"]), radii=d["radii"].copy(),
                       seed=int(d["seed"]) if "seed" in d.files else 0,
                       settle_time=float(d["settle_time"]) if "settle_time" in d.files else 0.0,
                       surface=float(d["surface"]) if "surface" in d.files else 0.0,
                       name=path.stem)

    def digest(self) -> str:
        """Short hash of the state (to tell beds apart in logs)."""
        return hashlib.sha1(np.concatenate([self.q, self.v]).tobytes()).hexdigest()[:10]


def load_beds(paths: Sequence[str | os.PathLike], cfg: DiggingConfig | None = None
              ) -> list[Bed]:
    """Load beds (repository-relative or absolute paths), checked against ``cfg``."""
    beds = []
    for p in paths:
        p = Path(p)
        bed = Bed.load(p if p.is_absolute() else package_root() / p)
        if cfg is not None:
            bed.check(cfg)
        beds.append(bed)
    return beds


def _pebble_centres(scene: Scene, context: Context) -> np.ndarray:
    plant = scene.plant
    return np.array([plant.EvalBodyPoseInWorld(context, b).translation()
                     for b in scene.pebbles]).reshape(-1, 3)


def bed_surface(centres: np.ndarray, radii, bin_width: float | None = None) -> float:
    """Mean surface height of a bed above the box floor (m).

    The box length is cut into bins of ``bin_width`` (default 2 mean radii); the
    surface of a bin is its highest pebble top ``z + r``; the mean over the bins
    (empty bins count 0) is returned.
    """
    centres = np.asarray(centres, dtype=float).reshape(-1, 3)
    radii = np.broadcast_to(np.asarray(radii, dtype=float), centres.shape[:1])
    x0 = GRAVEL_BOX_POSITION[0] - GRAVEL_BOX_INNER[0] / 2
    width = 2 * float(np.mean(radii)) if bin_width is None else bin_width
    n_bins = max(1, int(GRAVEL_BOX_INNER[0] // width))
    tops = np.zeros(n_bins)
    k = np.clip(((centres[:, 0] - x0) / width).astype(int), 0, n_bins - 1)
    np.maximum.at(tops, k, centres[:, 2] + radii - GRAVEL_BOX_POSITION[2])
    return float(tops.mean())


def _spawn_positions(cfg: DiggingConfig, rng: np.random.Generator) -> np.ndarray:
    """Jittered drop grid (count, 3) filling the box from the floor up."""
    g = cfg.gravel
    r, gap = g.max_radius, g.spawn_gap
    pitch = 2 * r + gap
    bx, by, bz = GRAVEL_BOX_POSITION
    L, W, _ = GRAVEL_BOX_INNER
    xs = np.arange(bx - L / 2 + r + gap, bx + L / 2 - r - gap + 1e-9, pitch)
    if g.joint == "planar":
        cols = [(x, y) for x in xs for y in g.planes]
    else:
        ys = np.arange(by - W / 2 + r + gap, by + W / 2 - r - gap + 1e-9, pitch)
        cols = [(x, y) for x in xs for y in ys]
    out = np.empty((g.count, 3))
    for i in range(g.count):
        layer, c = divmod(i, len(cols))
        x, y = cols[c]
        z = bz + r + gap + layer * pitch
        jit = rng.uniform(-g.spawn_jitter, g.spawn_jitter, size=3)
        jit[2] = abs(jit[2])
        if g.joint == "planar":
            jit[1] = 0.0
        # Alternate rows shift by half a pitch so the grid does not stack in columns.
        out[i] = [x + (0.5 * pitch if layer % 2 else 0.0) * (x + pitch < bx + L / 2 - r)
                  + jit[0], y + jit[1], z + jit[2]]
    return out


def _set_pebble_positions(scene: Scene, context: Context, centres: np.ndarray,
                          rng: np.random.Generator) -> None:
    plant = scene.plant
    for body, p in zip(scene.pebbles, centres):
        if scene.plant.HasJointNamed(f"{body.name()}_joint", scene.gravel):
            joint = plant.GetJointByName(f"{body.name()}_joint", scene.gravel)
            joint.set_translation(context, [p[0], p[2]])
            joint.set_rotation(context, float(rng.uniform(-np.pi, np.pi)))
        else:
            from pydrake.math import RollPitchYaw

            rpy = RollPitchYaw(*rng.uniform(-np.pi, np.pi, size=3))
            plant.SetFreeBodyPose(context, body, RigidTransform(rpy, p))


def settle_bed(cfg: DiggingConfig | Mapping | str | os.PathLike | None = None, seed: int = 0,
               *, verbose: bool = False) -> Bed:
    """Drop the pebbles on a seeded jittered grid and simulate until the bed is at rest.

    The arm is locked at ``q_start`` (the blade above the bed). Settled when every
    pebble is slower than ``gravel.settle_speed`` (checked every 0.1 s after 0.5 s) or
    at ``gravel.settle_time``. Returns the :class:`Bed` (positions, velocities,
    measured surface height).
    """
    cfg = load_digging_config(cfg)
    seed = check_int("seed", seed, minimum=0)
    rng = np.random.default_rng(seed)
    builder = DiagramBuilder()
    scene = add_scene(builder, cfg)
    diagram = builder.Build()
    sim = Simulator(diagram)
    ctx = sim.get_mutable_context()
    pc = scene.plant.GetMyMutableContextFromRoot(ctx)
    cplant, ch = make_control_plant()
    q_start = solve_tool_pose(cplant, ch.tool_frame, cfg.episode.start)
    scene.plant.SetPositions(pc, scene.models.iiwa, q_start)
    for i in range(1, 8):
        scene.plant.GetJointByName(f"iiwa_joint_{i}", scene.models.iiwa).Lock(pc)
    _set_pebble_positions(scene, pc, _spawn_positions(cfg, rng), rng)
    sim.Initialize()
    g = cfg.gravel
    t_wall = time.perf_counter()
    t = 0.0
    while t < g.settle_time - 1e-9:
        t = min(t + 0.1, g.settle_time)
        sim.AdvanceTo(t)
        v = scene.plant.GetVelocities(pc, scene.gravel)
        speed = _max_pebble_speed(v, g.joint)
        if verbose:
            print(f"  settle seed {seed}: t = {t:.1f} s, max speed {speed:.4f} m/s")
        if t >= 0.5 and speed < g.settle_speed:
            break
    centres = _pebble_centres(scene, pc)
    bed = Bed(q=scene.plant.GetPositions(pc, scene.gravel).copy(),
              v=scene.plant.GetVelocities(pc, scene.gravel).copy(), joint=g.joint,
              count=g.count, radii=g.sizes()[0], seed=seed, settle_time=t,
              surface=bed_surface(centres, g.sizes()[0]), name=f"bed_{seed}")
    if verbose:
        print(f"  settled in {t:.1f} s sim ({time.perf_counter() - t_wall:.1f} s wall), "
              f"surface {bed.surface:.4f} m")
    return bed


def _max_pebble_speed(v: np.ndarray, joint: str) -> float:
    if v.size == 0:
        return 0.0
    if joint == "planar":
        lin = v.reshape(-1, 3)[:, :2]
    else:
        lin = v.reshape(-1, 6)[:, 3:]
    return float(np.max(np.linalg.norm(lin, axis=1)))


# ======================================================================== sleeping
#: The shovel's collision volume in its body frame (``models/shovel.sdf``): the blade
#: as a box ``[lower, upper]`` and the handle as a segment (axis ends) of radius
#: ``_HANDLE_RADIUS``; used for the sleeping distance only.
_BLADE_BOX = (np.array([-0.008, -0.078, -0.31]), np.array([0.16, 0.078, -0.26]))
_HANDLE_AXIS = (np.array([-0.004, 0.0, -0.26]), np.array([-0.004, 0.0, -0.01]))
_HANDLE_RADIUS = 0.015


class PebbleSleeper:
    """Locks pebbles at rest far from the shovel, wakes them when it comes near.

    See :class:`GravelConfig` (``sleep*``). Operates on a plant Context between
    ``AdvanceTo`` calls (a system cannot change another system's parameters from
    inside the Diagram); joint locks are Context parameters, so restoring the
    default Context unlocks every pebble.
    """

    def __init__(self, scene: Scene, cfg: DiggingConfig) -> None:
        g = cfg.gravel
        self.scene = scene
        self.planar = g.joint == "planar"
        self.radii = g.sizes()[0]
        self.distance = g.sleep_distance
        self.speed = g.sleep_speed
        plant = scene.plant
        if self.planar:
            self.locks = [plant.GetJointByName(f"{b.name()}_joint", scene.gravel)
                          for b in scene.pebbles]
            self.plane_y = np.array([g.planes[i % len(g.planes)] for i in range(g.count)])
        else:
            self.locks = list(scene.pebbles)
        self.locked = np.zeros(g.count, dtype=bool)
        self._touch = (self.radii[:, None] + self.radii[None, :]) + 0.002

    def reset(self) -> None:
        """Call after the Context was restored (every pebble unlocked)."""
        self.locked[:] = False

    def centres_and_speeds(self, context: Context) -> tuple[np.ndarray, np.ndarray]:
        plant, gravel = self.scene.plant, self.scene.gravel
        q = plant.GetPositions(context, gravel)
        v = plant.GetVelocities(context, gravel)
        if self.planar:
            q, v = q.reshape(-1, 3), v.reshape(-1, 3)
            centres = np.stack([q[:, 0], self.plane_y, q[:, 1]], axis=1)
            speeds = np.hypot(v[:, 0], v[:, 1])
        else:
            centres = q.reshape(-1, 7)[:, 4:]
            speeds = np.linalg.norm(v.reshape(-1, 6)[:, 3:], axis=1)
        return centres, speeds

    def shovel_distance(self, context: Context, centres: np.ndarray) -> np.ndarray:
        """Distance (m) from each pebble's surface to the shovel's blade or handle."""
        X_WS = self.scene.plant.EvalBodyPoseInWorld(context, self.scene.models.shovel_body)
        p = (centres - X_WS.translation()) @ X_WS.rotation().matrix()  # in the shovel frame
        lo, hi = _BLADE_BOX
        d_box = np.linalg.norm(np.maximum(np.maximum(lo - p, p - hi), 0.0), axis=1)
        a, b = _HANDLE_AXIS
        ab = b - a
        u = np.clip((p - a) @ ab / (ab @ ab), 0.0, 1.0)
        d_handle = np.linalg.norm(p - (a + u[:, None] * ab), axis=1) - _HANDLE_RADIUS
        return np.minimum(d_box, d_handle) - self.radii

    def update(self, context: Context) -> int:
        """Lock / unlock pebbles in ``context``; returns the number locked."""
        centres, speeds = self.centres_and_speeds(context)
        moving = (speeds > self.speed) & ~self.locked
        near = self.shovel_distance(context, centres) < self.distance
        d = np.linalg.norm(centres[:, None, :] - centres[None, :, :], axis=-1)
        touching_moving = np.any((d < self._touch) & moving[None, :], axis=1)
        awake = near | moving | touching_moving
        for i in np.flatnonzero(~awake & ~self.locked):
            self.locks[i].Lock(context)
        for i in np.flatnonzero(awake & self.locked):
            self.locks[i].Unlock(context)
        self.locked = ~awake
        return int(self.locked.sum())


# ========================================================================= diagram
@dataclass
class DiggingDiagram:
    """A built digging Diagram and what a rollout needs to reuse it.

    Attributes
    ----------
    diagram : Diagram
    scene : Scene
        Plant, SceneGraph, model handles, the gravel instance and the pebble bodies.
    controller : CartesianImpedanceController
    policy_system : GmrPolicySystem
        Holds theta (numeric parameter); evaluates the policy at ``x_ref - goal``.
    integrator : ReferenceIntegrator
        State ``[x1, x2, phi]`` of the reference, world frame.
    sensor : WeldWrenchSensor
    loggers : dict[str, VectorLogSink]
        ``"task_state"`` (6), ``"reference"`` (3), ``"stiffness"`` (1), ``"wrench"`` (6).
    simulator : Simulator
    context, default_context : Context
    cfg : DiggingConfig
    policy : GmrPolicy
    q_start : array (7,)
        Arm configuration at the start (solved for ``cfg.episode.start``).
    xi_start : array (3,)
        Tool pose at ``q_start`` (world), the start of the reference.
    goal : array (3,)
        ``cfg.episode.goal`` (world).
    empty_weight : float
        The empty-shovel reading ``m_s g`` (N).
    visualizer : MeshcatVisualizer or None
    """

    diagram: Diagram
    scene: Scene
    controller: CartesianImpedanceController
    policy_system: GmrPolicySystem
    integrator: ReferenceIntegrator
    sensor: WeldWrenchSensor
    loggers: dict[str, VectorLogSink]
    simulator: Simulator
    context: Context
    default_context: Context
    cfg: DiggingConfig
    policy: Any
    q_start: np.ndarray
    xi_start: np.ndarray
    goal: np.ndarray
    empty_weight: float
    visualizer: Any = None
    sleeper: PebbleSleeper | None = None
    _sub: dict = field(init=False, repr=False)

    def __post_init__(self) -> None:
        systems = {"policy": self.policy_system, "integrator": self.integrator,
                   "plant": self.scene.plant}
        self._sub = {k: s.GetMyMutableContextFromRoot(self.context) for k, s in systems.items()}
        self._log_contexts = {k: lg.GetMyMutableContextFromRoot(self.context)
                              for k, lg in self.loggers.items()}

    @property
    def plant(self) -> MultibodyPlant:
        return self.scene.plant

    @property
    def plant_context(self) -> Context:
        return self._sub["plant"]

    @property
    def n_steps(self) -> int:
        return self.cfg.n_steps

    def reset(self, bed: Bed | None, theta: Sequence[float] | None = None) -> None:
        """Restore the default Context; set theta, the bed, the arm at rest and the reference.

        ``bed=None`` keeps the pebbles at their default (unsettled) positions (for
        scenes without gravel). Logs are cleared.
        """
        self.context.SetTimeStateAndParametersFrom(self.default_context)
        if theta is not None:
            self.policy_system.set_theta(self._sub["policy"], theta)
        pc = self._sub["plant"]
        plant = self.scene.plant
        if bed is not None:
            bed.check(self.cfg)
            plant.SetPositions(pc, self.scene.gravel, bed.q)
            plant.SetVelocities(pc, self.scene.gravel, bed.v)
        iiwa = self.scene.models.iiwa
        plant.SetPositions(pc, iiwa, self.q_start)
        plant.SetVelocities(pc, iiwa, np.zeros(self.q_start.size))
        self.integrator.set_initial_state(self._sub["integrator"], self.xi_start)
        for k, logger in self.loggers.items():
            logger.GetMutableLog(self._log_contexts[k]).Clear()
        if self.sleeper is not None:
            self.sleeper.reset()

    def simulate(self, bed: Bed | None, theta: Sequence[float] | None = None,
                 duration: float | None = None) -> dict[str, np.ndarray]:
        """One rollout: reset, simulate ``duration`` (default the episode), return the logs.

        With pebble sleeping (``cfg.gravel.sleep``) the Simulator advances in chunks
        of ``sleep_interval`` plant steps and :class:`PebbleSleeper` updates the locks
        in between (the same steps and events as one ``AdvanceTo``: without lock
        changes the logs are identical).

        Returns
        -------
        dict
            ``"t" (n+1,)``, ``"xi" (n+1, 3)`` measured tool pose (world),
            ``"xi_dot" (n+1, 3)``, ``"xi_ref" (n+1, 3)`` reference (world),
            ``"stiffness" (n+1, 1)`` applied, ``"wrench" (n+1, 6)`` weld wrench on the
            shovel (world), ``"wall_time"`` and ``"cpu_time"`` (s, this process) of the
            simulation, ``"locked"`` (n_chunks,) pebbles asleep after each chunk.
        """
        dt = self.cfg.dt
        n = self.n_steps if duration is None else int(round(duration / dt))
        self.reset(bed, theta)
        t0, c0 = time.perf_counter(), time.process_time()
        self.simulator.Initialize()
        locked = []
        if self.sleeper is None:
            self.simulator.AdvanceTo(n * dt)
        else:
            k = self.cfg.gravel.sleep_interval
            pc = self._sub["plant"]
            for end in range(k, n + k, k):
                self.simulator.AdvanceTo(min(end, n) * dt)
                if end < n:
                    locked.append(self.sleeper.update(pc))
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        data = {k: lg.GetLog(self._log_contexts[k]) for k, lg in self.loggers.items()}
        ts = data["task_state"].data().T
        if ts.shape[0] != n + 1:  # pragma: no cover - guards Drake's event timing
            raise RuntimeError(f"expected {n + 1} logged samples, got {ts.shape[0]}")
        return {"t": data["task_state"].sample_times().copy(), "xi": ts[:, :3].copy(),
                "xi_dot": ts[:, 3:].copy(), "xi_ref": data["reference"].data().T.copy(),
                "stiffness": data["stiffness"].data().T.copy(),
                "wrench": data["wrench"].data().T.copy(), "wall_time": np.array(wall),
                "cpu_time": np.array(cpu), "locked": np.array(locked, dtype=float)}


def build_digging_diagram(policy: GmrPolicy, cfg: DiggingConfig | Mapping | str | None = None,
                          *, meshcat: Any = None, publish_period: float | None = None
                          ) -> DiggingDiagram:
    """Build policy + integrator + Cartesian impedance controller + plant + F/T weld, once.

    Parameters
    ----------
    policy : GmrPolicy
        Goal-centred inputs ``[x1, x2]`` (n_in = 2), blocks ``velocity`` (2),
        ``omega`` (1), ``stiffness`` (1) (``GmrPolicy.fit(demos, 4, n_in=2,
        extra_names=("omega",), default_stiffness=s0)``).
    cfg : DiggingConfig, mapping or YAML path, optional
        Default :data:`DEFAULT_CONFIG_PATH`.
    meshcat : pydrake.geometry.Meshcat, optional
        Adds a ``MeshcatVisualizer`` (illustration geometry) publishing every
        ``publish_period`` (default ``max(dt, 1/32 s)``). Create it bound to localhost:
        ``Meshcat(MeshcatParams(host="localhost"))``.
    """
    cfg = load_digging_config(cfg)
    if not isinstance(policy, GmrPolicy):
        raise TypeError(f"policy must be a GmrPolicy, got {type(policy).__name__}")
    blocks = dict(policy.blocks)
    if policy.n_in != 2 or blocks.get("velocity") != 2 or blocks.get("omega") != 1 \
            or blocks.get("stiffness") != 1:
        raise ValueError(f"the digging policy needs n_in = 2 and blocks velocity(2), omega(1), "
                         f"stiffness(1); got n_in = {policy.n_in}, blocks {policy.blocks}")
    dt = cfg.dt
    builder = DiagramBuilder()
    scene = add_scene(builder, cfg)
    plant, models = scene.plant, scene.models
    cplant, ch = make_control_plant()
    q_start = solve_tool_pose(cplant, ch.tool_frame, cfg.episode.start)
    xi_start = tool_pose(cplant, ch.tool_frame, q_start)
    goal = np.array(cfg.episode.goal, dtype=float)
    c = cfg.controller
    controller = builder.AddNamedSystem("controller", CartesianImpedanceController(
        cplant, ch.tool_frame, gains=c.gains(), q_nominal=q_start, damping_mode=c.damping_mode,
        time_step=dt if c.cap_at_time_step else None))
    policy_system = builder.AddNamedSystem("policy", GmrPolicySystem(
        policy, input_offset=goal[:2]))
    integrator = builder.AddNamedSystem("integrator", ReferenceIntegrator.from_policy(
        policy, dt, xi_start))
    sensor = builder.AddNamedSystem("ft_weld", WeldWrenchSensor(plant, models.shovel_weld,
                                                                model_plant=cplant))

    builder.Connect(integrator.get_state_output_port("velocity"),
                    policy_system.get_x_ref_input_port())
    for block in ("velocity", "omega"):
        builder.Connect(policy_system.get_block_output_port(block),
                        integrator.get_rate_input_port(block))
    builder.Connect(integrator.get_state_output_port("velocity"),
                    controller.get_reference_input_port("x_ref"))
    builder.Connect(integrator.get_state_output_port("omega"),
                    controller.get_reference_input_port("phi_ref"))
    builder.Connect(policy_system.get_block_output_port("velocity"),
                    controller.get_reference_input_port("v_ref"))
    builder.Connect(policy_system.get_block_output_port("omega"),
                    controller.get_reference_input_port("omega_ref"))
    builder.Connect(policy_system.get_block_output_port("stiffness"),
                    controller.get_reference_input_port("stiffness"))
    builder.Connect(plant.get_state_output_port(models.iiwa), controller.get_state_input_port())
    builder.Connect(controller.get_actuation_output_port(),
                    plant.get_actuation_input_port(models.iiwa))
    builder.Connect(plant.get_reaction_forces_output_port(),
                    sensor.get_reaction_forces_input_port())
    builder.Connect(plant.get_state_output_port(models.iiwa), sensor.get_state_input_port())

    loggers = {
        "task_state": LogVectorOutput(controller.get_task_state_output_port(), builder, dt),
        "reference": LogVectorOutput(integrator.GetOutputPort("integrated_state"), builder, dt),
        "stiffness": LogVectorOutput(controller.GetOutputPort("applied_stiffness"), builder,
                                     dt),
        "wrench": LogVectorOutput(sensor.get_output_port(), builder, dt),
    }
    for name, logger in loggers.items():
        logger.set_name(f"{name}_logger")
    visualizer = None
    if meshcat is not None:
        from pydrake.geometry import MeshcatVisualizer, MeshcatVisualizerParams

        params = MeshcatVisualizerParams()
        params.publish_period = max(dt, 1.0 / 32) if publish_period is None else publish_period
        visualizer = MeshcatVisualizer.AddToBuilder(builder, scene.scene_graph, meshcat, params)
    diagram = builder.Build()
    diagram.set_name("iiwa_digging")
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    m_s = plant.CalcTotalMass(plant.CreateDefaultContext(), [models.shovel])
    handle = DiggingDiagram(
        diagram=diagram, scene=scene, controller=controller, policy_system=policy_system,
        integrator=integrator, sensor=sensor, loggers=loggers, simulator=simulator,
        context=context, default_context=context.Clone(), cfg=cfg, policy=policy,
        q_start=q_start, xi_start=xi_start, goal=goal, empty_weight=float(m_s * GRAVITY),
        visualizer=visualizer,
        sleeper=PebbleSleeper(scene, cfg) if cfg.gravel.sleep and cfg.gravel.count else None)
    plant.SetPositions(handle.plant_context, models.iiwa, q_start)
    handle.default_context.SetTimeStateAndParametersFrom(context)
    return handle


# ========================================================================= backend
BED_MODES = ("seed", "all")


#: Extras that describe the rollout, not its outcome: kept for failed rollouts.
_DESCRIPTIVE_EXTRAS = ("bed", "empty_weight")


def _mark_failed(tb: TrajectoryBatch) -> TrajectoryBatch:
    """Fail rollouts with non-finite logs and NaN-fill every failed rollout's logs."""
    finite = np.ones(tb.x.shape[0], dtype=bool)
    arrays = [tb.x, tb.velocities, tb.stiffness,
              *(v for k, v in tb.extras.items() if k not in _DESCRIPTIVE_EXTRAS)]
    for a in arrays:
        finite &= np.all(np.isfinite(a.reshape(a.shape[0], -1)), axis=1)
    tb.failed = tb.failed | ~finite
    for a in arrays + [tb.policy_states]:
        a[tb.failed] = np.nan
    return tb


class DiggingBackend:
    """Digging rollouts on one Drake Diagram (built once, reset per rollout).

    Parameters
    ----------
    policy : GmrPolicy
    cfg : DiggingConfig, mapping or YAML path, optional
    beds : sequence of Bed or paths, optional
        Default ``cfg.beds``. At least one.
    bed_mode : {"seed", "all"}
        See the module docstring.
    meshcat : Meshcat, optional

    ``run(thetas (N, P), seeds=None, beds=None)`` returns a :class:`TrajectoryBatch`
    in the goal-centred task frame: ``x (N, S, n+1, 3)`` measured ``xi - goal``,
    ``velocities`` measured ``xi_dot``, ``policy_states (N, S, n, 2)`` the reference
    position (minus goal) where the policy was evaluated at steps 1..n,
    ``stiffness (N, S, n, 1)`` applied, and ``extras``: ``xi_ref (N, S, n+1, 3)``
    reference minus goal, ``wrench (N, S, n+1, 6)`` F/T weld (world), ``empty_weight
    (N, S)``, ``bed (N, S)`` the bed index (float), ``wall_time``, ``cpu_time`` (N, S)
    (s). A rollout that raises inside the simulator or comes back non-finite is
    ``failed`` (its logs NaN-filled; ``bed`` and ``empty_weight`` kept). ``task`` is
    the matching Eq. (35) cost.
    """

    def __init__(self, policy: GmrPolicy, cfg: DiggingConfig | Mapping | str | None = None,
                 beds: Sequence[Bed | str | os.PathLike] | None = None, *,
                 bed_mode: str = "seed", meshcat: Any = None) -> None:
        if not isinstance(policy, GmrPolicy):
            raise TypeError(f"policy must be a GmrPolicy, got {type(policy).__name__}")
        self.cfg = load_digging_config(cfg)
        if bed_mode not in BED_MODES:
            raise ValueError(f"bed_mode must be one of {BED_MODES}, got {bed_mode!r}")
        self.bed_mode = bed_mode
        beds = self.cfg.beds if beds is None else beds
        self.beds = [b if isinstance(b, Bed) else load_beds([b])[0] for b in beds]
        if not self.beds:
            raise ValueError("DiggingBackend needs at least one bed (cfg.beds or beds=)")
        for b in self.beds:
            b.check(self.cfg)
        self.policy = policy
        self.n_params = policy.n_params
        self.dt = self.cfg.dt
        self.n_steps = self.cfg.n_steps
        self.handle = build_digging_diagram(policy, self.cfg, meshcat=meshcat)
        self.task = self.cfg.task(self.handle.empty_weight)

    @property
    def n_beds(self) -> int:
        return len(self.beds)

    @property
    def n_situations(self) -> int:
        return self.n_beds if self.bed_mode == "all" else 1

    def bed_indices(self, n: int, seeds=None, beds=None) -> np.ndarray:
        """Bed index per rollout and situation, (n, S) (module docstring)."""
        if beds is not None:
            idx = np.asarray(beds)
            if idx.shape != (n,) or idx.dtype.kind not in "iu":
                raise ValueError(f"beds must be {n} integer bed indices, got {beds!r}")
            if np.any(idx < 0) or np.any(idx >= self.n_beds):
                raise ValueError(f"bed indices {idx.tolist()} out of range ({self.n_beds} beds)")
            return idx[:, None].astype(int)
        if self.bed_mode == "all":
            return np.broadcast_to(np.arange(self.n_beds), (n, self.n_beds)).copy()
        if seeds is None:
            return (np.arange(n) % self.n_beds)[:, None]
        seeds = np.asarray(seeds)
        if seeds.shape != (n,):
            raise ValueError(f"seeds must have shape ({n},), got {seeds.shape}")
        return (seeds.astype(np.int64) % self.n_beds)[:, None]

    def run(self, thetas, seeds=None, beds=None) -> TrajectoryBatch:
        thetas = check_thetas(thetas, self.n_params)
        idx = self.bed_indices(thetas.shape[0], seeds, beds)
        N, S = idx.shape
        n = self.n_steps
        x = np.full((N, S, n + 1, 3), np.nan)
        v = np.full_like(x, np.nan)
        ref = np.full_like(x, np.nan)
        stiff = np.full((N, S, n, 1), np.nan)
        wrench = np.full((N, S, n + 1, 6), np.nan)
        wall = np.full((N, S), np.nan)
        cpu = np.full((N, S), np.nan)
        failed = np.zeros(N, dtype=bool)
        goal = self.handle.goal
        for r in range(N):
            if not np.all(np.isfinite(thetas[r])):
                failed[r] = True
                continue
            for s in range(S):
                try:
                    out = self.handle.simulate(self.beds[idx[r, s]], thetas[r])
                except (ValueError, RuntimeError):
                    failed[r] = True
                    break
                x[r, s] = out["xi"] - goal
                v[r, s] = out["xi_dot"]
                ref[r, s] = out["xi_ref"] - goal
                stiff[r, s] = out["stiffness"][:n]
                wrench[r, s] = out["wrench"]
                wall[r, s] = out["wall_time"]
                cpu[r, s] = out["cpu_time"]
        tb = TrajectoryBatch(
            x=x, dt=self.dt, policy_states=ref[:, :, :-1, :2].copy(), stiffness=stiff,
            velocities=v, failed=failed,
            extras={"xi_ref": ref, "wrench": wrench,
                    "empty_weight": np.full((N, S), self.handle.empty_weight),
                    "bed": idx.astype(float), "wall_time": wall, "cpu_time": cpu})
        return _mark_failed(tb)

    def close(self) -> None:
        pass


def build_digging_backend(policy: Any, cfg: Any = None, beds: Sequence[Any] | None = None,
                          bed_mode: str = "seed") -> DiggingBackend:
    """Factory of :class:`DiggingBackend` from plain data (what a pool worker calls).

    Parameters
    ----------
    policy : dict or GmrPolicy
        ``GmrPolicy.to_arrays()`` or the policy.
    cfg : dict, str path or DiggingConfig, optional
    beds : list of str paths, optional
        Default ``cfg.beds``.
    bed_mode : {"seed", "all"}
    """
    if not isinstance(policy, GmrPolicy):
        policy = GmrPolicy.from_arrays(policy)
    return DiggingBackend(policy, cfg, beds, bed_mode=bed_mode)


def digging_backend_spec(policy: GmrPolicy | Mapping, cfg: Any = None,
                         beds: Sequence[str | os.PathLike] | None = None,
                         bed_mode: str = "seed"):
    """The picklable :class:`~dsrl_drake.rollouts.parallel.BackendSpec` of the digging backend.

    The policy travels as ``to_arrays()``, the config as a plain dict, the beds as
    path strings; each worker calls :func:`build_digging_backend` once.
    """
    from dsrl_drake.rollouts.parallel import BackendSpec

    pol = policy if isinstance(policy, GmrPolicy) else GmrPolicy.from_arrays(policy)
    cfg = load_digging_config(cfg)
    bed_paths = [str(cfg.resolve(str(b))) for b in (cfg.beds if beds is None else beds)]
    kw = dict(policy=pol.to_arrays(), cfg=cfg.to_dict(), beds=bed_paths, bed_mode=bed_mode)
    return BackendSpec(build_digging_backend, kw, n_params=pol.n_params, name="digging")
