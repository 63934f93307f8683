"""The digging scenario's typed config (``diagrams/digging_scenario.yaml``), loaded once.

:func:`load_digging_config` reads a YAML file or a mapping into a
:class:`DiggingConfig`: one typed conversion (:func:`dsrl_drake.core.config.from_dict`
for the project's sections, Drake's ``yaml_load_typed`` for the plant's
``MultibodyPlantConfig``; unknown keys and wrong types raise
:class:`~dsrl_drake.core.config.ConfigError` naming the key path) and one value check
(:meth:`DiggingConfig.validate`). A :class:`DiggingConfig` is accepted as it is by the
builders of this subpackage, which do not check it again.

Paths in a scene YAML (``plant.directives``, ``beds``, ``demos``) resolve by
:func:`dsrl_drake.resources.resolve_path` (the rule run configs use): the YAML file's own
folder first (such paths are made absolute at load), then the working directory, then
:func:`dsrl_drake.resources.package_root` (the shipped ``data/digging/...`` and
``diagrams/...`` paths).
"""

from __future__ import annotations

import dataclasses
import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from dsrl_drake.core.config import ConfigError, from_dict, load_yaml, to_dict
from dsrl_drake.demos.demonstrations import Demonstrations
from dsrl_drake.learning.costs import Task
from dsrl_drake.learning.costs.digging import digging_task
from dsrl_drake.plants import cartesian as C
from dsrl_drake.plants.cartesian import CartesianImpedanceGains
from dsrl_drake.plants.cartesian_gains import CartesianGainFields
from dsrl_drake.plants.digging import (
    ScoopParams,
    level_fill_weight,
    teacher_demos,
    teacher_params,
)
from dsrl_drake.resources import resolve_path, resource_path
from dsrl_drake.scenarios.digging.plant_config import (
    CONTACT_APPROXIMATIONS,
    CONTACT_MODELS,
    DEFAULT_PLANT,
    PlantConfig,
)
from dsrl_drake.scenarios.models import GRAVEL_BOX_INNER, SHOVEL_BLADE_INNER

__all__ = [
    "DEFAULT_CONFIG_PATH",
    "DEFAULT_PLANT",
    "SMOKE_CONFIG_PATH",
    "ControllerConfig",
    "DiggingConfig",
    "EpisodeConfig",
    "GravelConfig",
    "PlantConfig",
    "PolicyConfig",
    "TeacherConfig",
    "as_digging_config",
    "load_digging_config",
    "rebase_scene_paths",
]

#: The shipped scenario config and its smoke variant (tests).
DEFAULT_CONFIG_PATH = resource_path("diagrams", "digging_scenario.yaml")
SMOKE_CONFIG_PATH = resource_path("diagrams", "digging_scenario_smoke.yaml")
PEBBLE_JOINTS = ("planar", "free")
#: The config keys holding file paths (resolved against the YAML's folder first).
_PATH_KEYS = (("plant", "directives"), ("demos",), ("beds",))


# ======================================================================= sections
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
        """Largest pebble radius (m)."""
        return self.radius * (1.0 + self.radius_spread)

    @property
    def slab_width(self) -> float:
        """Width (m, world y) of the bed slab one plane represents (``"planar"``)."""
        p = np.sort(np.asarray(self.planes, dtype=float))
        return float(np.mean(np.diff(p))) if p.size > 1 else float(SHOVEL_BLADE_INNER[1])


@dataclass(frozen=True)
class ControllerConfig(CartesianGainFields):
    """Cartesian impedance gains (:class:`~dsrl_drake.plants.cartesian.CartesianImpedanceGains`).

    The gain fields are those of :class:`~dsrl_drake.plants.cartesian_gains.CartesianGainFields`
    (same names and defaults). ``s_min``/``s_max`` are the stiffness bounds (N/m) the
    applied stiffness is clamped to. ``cap_at_time_step``: cap the modal frequencies at
    ``0.4 / dt`` (the pitch mode of ``10 s`` would otherwise reach 120-310 rad/s, unstable
    at 5 ms).
    """

    damping_mode: str = "double_diagonalization"
    cap_at_time_step: bool = True

    def gains(self) -> CartesianImpedanceGains:
        """The gains (``omega_max`` left to the controller's ``time_step`` cap)."""
        return CartesianImpedanceGains(**self.gain_values())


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

    def scoop_params(self) -> ScoopParams:
        """The base :class:`~dsrl_drake.plants.digging.ScoopParams`."""
        names = [f.name for f in dataclasses.fields(ScoopParams)]
        return ScoopParams(**{n: getattr(self, n) for n in names})

    def params(self) -> list[ScoopParams]:
        """The ``n_demos`` drawn :class:`~dsrl_drake.plants.digging.ScoopParams`."""
        return teacher_params(self.n_demos, seed=self.seed, base=self.scoop_params(),
                              variation=self.variation)

    def demos(self, start: Sequence[float], goal: Sequence[float]) -> Demonstrations:
        """The goal-centred demonstrations (``teacher_demos``)."""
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
        Bed files, default of the backend: absolute, or relative to the scene YAML's
        folder, the working directory or :func:`~dsrl_drake.resources.package_root`
        (``data/digging/...``), in that order (:func:`~dsrl_drake.resources.resolve_path`).
    demos : str
        Demonstrations file (same resolution).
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
        """Plant step = controller, policy and integrator period (s)."""
        return self.plant.time_step

    @property
    def n_steps(self) -> int:
        """Plant steps per episode."""
        return int(round(self.episode.duration / self.plant.time_step))

    @property
    def target_payload(self) -> float:
        """``W_target`` (N)."""
        if self.episode.target_payload is not None:
            return float(self.episode.target_payload)
        return level_fill_weight(SHOVEL_BLADE_INNER, self.gravel.bulk_density)

    @property
    def payload_window_steps(self) -> int:
        """Steps of the final payload window."""
        return max(1, int(round(self.episode.payload_window / self.plant.time_step)))

    def task(self, empty_weight: float | None = None) -> Task:
        """The cost of Rey Eq. (35) for this scene (``learning.costs.digging_task``)."""
        e = self.episode
        return digging_task(self.target_payload, window=self.payload_window_steps,
                            empty_weight=empty_weight, w_gravel=e.w_gravel, w_goal=e.w_goal,
                            w_force=e.w_force, w_stiffness=e.w_stiffness,
                            w_acceleration=e.w_acceleration, R=e.R)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any] | None, where: str = "digging config",
                  base: str | os.PathLike | None = None) -> DiggingConfig:
        """The one typed load and check of a mapping (errors name the key path from
        ``where``); relative paths that exist under ``base`` are made absolute. Also what
        :func:`dsrl_drake.core.config.from_dict` calls for a nested ``DiggingConfig``."""
        raw = {} if data is None else data
        if not isinstance(raw, Mapping):
            raise ConfigError(f"{where}: expected a mapping, got {type(raw).__name__}")
        raw = dict(raw) if base is None else rebase_scene_paths(raw, base)
        plant = PlantConfig.from_mapping(raw.pop("plant", None), f"{where}.plant")
        cfg = from_dict(cls, raw, where)
        cfg.plant = plant
        try:
            return cfg.validate()
        except ConfigError as exc:
            raise ConfigError(f"{where}.{exc}") from None

    def to_dict(self) -> dict:
        """Plain data (the YAML layout; ``plant`` flat)."""
        d = to_dict(dataclasses.replace(self, plant=None))
        d["plant"] = self.plant.to_dict()
        return d

    def resolve(self, path: str | os.PathLike) -> Path:
        """Where a config path points (:func:`dsrl_drake.resources.resolve_path`; paths
        relative to the scene YAML were made absolute when it was loaded)."""
        return resolve_path(path)

    def validate(self) -> DiggingConfig:
        """Check values (``ConfigError`` naming the key); returns self."""
        def pos(where: str, v: float) -> None:
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ConfigError(f"{where}: must be a positive number, got {v!r}")

        pos("plant.time_step", self.plant.time_step)
        if not isinstance(self.plant, PlantConfig):
            raise ConfigError(f"plant: expected a PlantConfig, got {type(self.plant).__name__}")
        if self.plant.contact_model not in CONTACT_MODELS:
            raise ConfigError(f"plant.contact_model: unknown {self.plant.contact_model!r}")
        if self.plant.discrete_contact_approximation not in CONTACT_APPROXIMATIONS:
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


def rebase_scene_paths(raw: Mapping[str, Any], base: str | os.PathLike) -> dict:
    """A copy of scene data ``raw`` with its relative paths (``plant.directives``,
    ``demos``, ``beds``) that :func:`~dsrl_drake.resources.resolve_path` finds under
    ``base`` made absolute; the others stay as written (working-directory or
    package-relative, resolved where they are used). What loading a scene YAML does with
    its own folder, for callers that edit the data before loading it."""
    base = Path(base)

    def one(p: Any) -> Any:
        if not isinstance(p, str) or Path(p).is_absolute():
            return p
        found = resolve_path(p, base)
        return str(found.resolve()) if found == base / p else p

    raw = dict(raw)
    if isinstance(raw.get("plant"), Mapping) and "directives" in raw["plant"]:
        raw["plant"] = {**raw["plant"], "directives": one(raw["plant"]["directives"])}
    if "demos" in raw:
        raw["demos"] = one(raw["demos"])
    if isinstance(raw.get("beds"), list):
        raw["beds"] = [one(b) for b in raw["beds"]]
    return raw


def load_digging_config(source: DiggingConfig | Mapping[str, Any] | str | os.PathLike | None
                        = None, *, base: str | os.PathLike | None = None,
                        where: str | None = None) -> DiggingConfig:
    """A validated :class:`DiggingConfig` from a config, a mapping or a YAML file.

    The one typed load and check: unknown keys and wrong types raise
    :class:`~dsrl_drake.core.config.ConfigError` naming the key path (e.g.
    ``"digging config.gravel: unknown key(s) ['bogus']"``), then
    :meth:`DiggingConfig.validate`. A :class:`DiggingConfig` is validated as a copy.
    Default source: :data:`DEFAULT_CONFIG_PATH`.

    Parameters
    ----------
    source : DiggingConfig, mapping, path or None
    base : path, optional
        The folder ``source`` was written in (e.g. a run config's folder): a relative
        YAML path, and a mapping's relative paths, resolve against it first
        (:func:`~dsrl_drake.resources.resolve_path`). A YAML file's own paths resolve
        against the file's folder.
    where : str, optional
        Where ``source`` sits, for the errors (e.g. ``"config.scenario.digging"``): a
        mapping's key paths start with it (default ``"digging config"``); a file's
        errors are prefixed with it (default: the file path alone).
    """
    if source is None:
        source = DEFAULT_CONFIG_PATH
    if isinstance(source, DiggingConfig):
        return dataclasses.replace(source).validate()
    if isinstance(source, Mapping):
        return DiggingConfig.from_dict(source, where=where or "digging config", base=base)
    path = resolve_path(source, base)
    if not path.is_file():
        raise FileNotFoundError(f"{where + ': ' if where else ''}digging config not found: "
                                f"{path}")
    try:
        return DiggingConfig.from_dict(load_yaml(path), where=str(path),
                                       base=path.resolve().parent)
    except ConfigError as exc:
        if where is None:
            raise
        raise ConfigError(f"{where}: {exc}") from None


def as_digging_config(cfg: DiggingConfig | Mapping | str | os.PathLike | None) -> DiggingConfig:
    """``cfg`` itself if it is a :class:`DiggingConfig` (checked where it was made), else
    :func:`load_digging_config` of it: what the builders of this subpackage call, so a
    config is loaded and checked once."""
    return cfg if isinstance(cfg, DiggingConfig) else load_digging_config(cfg)
