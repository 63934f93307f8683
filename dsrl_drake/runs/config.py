"""The typed run config: YAML -> :class:`RunConfig`, validated once.

A run config names the policy, the task, the scenario (a tagged union on
``scenario.type``: each registered scenario has its own config dataclass, see
:mod:`dsrl_drake.runs.registry`), the exploration noise and the PI² options
(:class:`~dsrl_drake.learning.pi2.Pi2Config`). :func:`load_config` is the one
loader: unknown keys and wrong types are errors naming the full key path
(``config.scenario.point_mass.mass: expected a number, got str 'heavy'``).
"""

from __future__ import annotations

import copy
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any, Literal

from dsrl_drake.core.config import ConfigError, TaggedUnion, from_dict, load_yaml
from dsrl_drake.learning.costs import Task
from dsrl_drake.learning.pi2 import Pi2Config

__all__ = ["DemoSpec", "ExplorationSpec", "PolicySpec", "RunConfig", "WallSpec",
           "find_config", "load_config", "pi2_from_dict"]


@dataclass
class DemoSpec:
    """Where the demonstrations come from."""

    lasa: str | None = None
    file: str | None = None
    demos: list[int] | None = None
    n_samples: int | None = None
    scale: float = 1.0
    mirror: bool = False  # add the demos mirrored about x1 = 0 (Rey App. A.2)

    def __post_init__(self):
        if (self.lasa is None) == (self.file is None):
            raise ConfigError("policy.demos: give exactly one of 'lasa' (a LASA shape) or "
                              "'file' (a demonstrations .npz)")


@dataclass
class PolicySpec:
    """How the initial policy is obtained (Rey Sec. 3.1 / SEDS)."""

    demos: DemoSpec | None = None
    file: str | None = None  # a saved GmrPolicy .npz instead of fitting
    n_components: int = 4
    parameterization: Literal["delta", "absolute"] = "delta"
    init: Literal["em", "seds"] = "em"
    seds_objective: Literal["mse", "likelihood"] = "mse"
    fit_seed: int = 0
    reg_covar: float = 1e-6
    # uniform s0 when the demos carry no stiffness (Rey Sec. 5.3): a number gives an
    # isotropic stiffness (one output), a list a diagonal one (one per dimension)
    default_stiffness: float | list[float] | None = None
    # inputs = the first n_in demo dimensions (default all); the rest are extra
    # integrated outputs named by extra_names (the digging pitch: n_in 2, [omega])
    n_in: int | None = None
    extra_names: list[str] | None = None

    def __post_init__(self):
        if (self.demos is None) == (self.file is None):
            raise ConfigError("policy: give exactly one of 'demos' or 'file'")


@dataclass
class WallSpec:
    """An axis-aligned box wall (Rey Sec. 4.3), world frame."""

    lower: list[float]
    upper: list[float]


@dataclass
class ExplorationSpec:
    """Exploration noise (Rey Sec. 4)."""

    type: Literal["homogeneous", "diagonal", "stable"] = "homogeneous"
    mu_v: float = 0.1  # desired mean velocity-noise norm (homogeneous)
    mode: Literal["absolute", "relative"] = "relative"
    floor: float = 1.0  # floor on |mu_d^k| in input units
    variance: float = 1.0  # uniform variance (diagonal)
    margin: float = 1e-6  # stable: negative-definiteness margin
    base: Literal["homogeneous", "diagonal"] = "homogeneous"  # stable: variances from
    # scales of the non-velocity blocks (own units), e.g. {stiffness: {mu: 2.0,
    # mode: absolute}}: see dsrl_drake.learning.exploration.homogeneous_variances
    block_scales: dict = field(default_factory=dict)


def _scenario_class(name: str) -> type:
    from dsrl_drake.runs.registry import get_scenario

    return get_scenario(name).config


def _default_scenario():
    return _scenario_class("reference")()


def pi2_from_dict(data: Any, where: str = "config.pi2") -> Pi2Config:
    """:meth:`Pi2Config.from_dict` with the key path ``where`` in its errors."""
    if not isinstance(data, dict):
        raise ConfigError(f"{where}: expected a mapping, got {type(data).__name__} {data!r}")
    try:
        return Pi2Config.from_dict(data, where=where)
    except ConfigError:
        raise
    except (TypeError, ValueError) as exc:
        msg = str(exc)
        raise ConfigError(msg if msg.startswith(where) else f"{where}: {msg}") from None


@dataclass
class RunConfig:
    """A learning job (see ``experiments/configs/*.yaml``).

    ``pi2`` holds the effective PI² options: its ``seed`` is the run's root ``seed``
    and its ``R`` defaults to the task's. :meth:`to_data` gives the mapping it was
    loaded from (what a run directory's ``config.yaml`` holds).
    """

    name: str
    policy: PolicySpec
    task: dict
    scenario: Annotated[Any, TaggedUnion("type", _scenario_class, default="reference")] = \
        field(default_factory=_default_scenario)
    exploration: ExplorationSpec = field(default_factory=ExplorationSpec)
    pi2: Pi2Config = field(default_factory=Pi2Config)
    backend: Literal["numpy", "drake"] = "numpy"
    # where rollouts run: in this process, a local process pool (workers build the
    # scenario once), or Ray actors (a local instance, or ray_address of a cluster)
    parallel: Literal["none", "pool", "ray"] = "none"
    workers: int | None = None
    ray_address: str | None = None
    n_updates: int = 50
    seed: int = 0
    out: str | None = None
    units: str = "mm"
    #: the folder relative config paths resolve against first (the config file's)
    base: Path | None = field(default=None, init=False, repr=False, compare=False)
    _data: dict = field(default_factory=dict, init=False, repr=False, compare=False)
    _task: Task | None = field(default=None, init=False, repr=False, compare=False)

    def __post_init__(self):
        if self.n_updates < 1:
            raise ConfigError(f"config.n_updates must be >= 1, got {self.n_updates}")
        # the default run directory is runs/<name>: a name is one path component
        if (not self.name or self.name in (".", "..") or "/" in self.name
                or "\\" in self.name or self.name != self.name.strip()):
            raise ConfigError(f"config.name must be a single folder name (no '/', '\\', "
                              f"'..' or surrounding spaces), got {self.name!r}")

    def to_data(self) -> dict:
        """The plain mapping this config was loaded from (a deep copy)."""
        return copy.deepcopy(self._data)

    @property
    def record(self):
        """The :class:`~dsrl_drake.runs.registry.ScenarioRecord` of ``scenario.type``."""
        from dsrl_drake.runs.registry import get_scenario

        return get_scenario(self.scenario.type)

    def make_task(self) -> Task:
        """The run's cost: ``Task.from_config(task)``, or with an empty ``task`` the
        scenario's default task; built on the first call (by :func:`load_config`) and kept."""
        if self._task is None:
            record = self.record
            self._task = Task.from_config(self.task) if self.task or record.default_task is None \
                else record.default_task(self)
        return self._task


def load_config(source: str | os.PathLike | dict, base: str | os.PathLike | None = None
                ) -> RunConfig:
    """A validated :class:`RunConfig` from a YAML path or a dict.

    Parameters
    ----------
    source : path or mapping
        A YAML file, a mapping, or the bare name of a shipped config
        (``"fig2_nshape"``, see :func:`dsrl_drake.resources.config_path`).
    base : path, optional
        Folder that relative paths in the config resolve against first (default:
        the YAML file's folder; then the shipped resources).
    """
    if isinstance(source, dict):
        data = copy.deepcopy(source)
    else:
        path = find_config(source)
        data = load_yaml(path)
        if base is None:
            base = path.parent
    pi2_raw = data.get("pi2") or {}
    if not isinstance(pi2_raw, dict):
        raise ConfigError(f"config.pi2: expected a mapping, got {type(pi2_raw).__name__}")
    if "seed" in pi2_raw:
        raise ConfigError("config.pi2.seed: set the run's root seed with the top-level "
                          "'seed' key")
    cfg = from_dict(RunConfig, {k: v for k, v in data.items() if k != "pi2"}, "config")
    cfg.base = None if base is None else Path(base)
    record = cfg.record
    record.register_terms()
    if record.check is not None:
        record.check(cfg)
    try:
        task = cfg.make_task()
    except (TypeError, ValueError) as exc:
        if isinstance(exc, ConfigError):
            raise
        raise ConfigError(f"config.task: {exc}") from None
    cfg.pi2 = pi2_from_dict({"R": task.R, **pi2_raw, "seed": cfg.seed})
    cfg._data = data
    return cfg


def find_config(source: str | os.PathLike) -> Path:
    """A config file: the path as given, else a shipped config of that bare name."""
    path = Path(source)
    if path.is_file():
        return path
    name = str(source)
    if os.sep not in name and "/" not in name:  # a bare name: a shipped config
        from dsrl_drake.resources import config_path

        try:
            return config_path(name)
        except FileNotFoundError:
            pass
    raise FileNotFoundError(f"config file not found: {path}")
