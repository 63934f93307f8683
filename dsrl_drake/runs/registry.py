"""The scenario registry: one record per scenario type, looked up by name.

A scenario type (the ``scenario.type`` of a run config) is one
:class:`ScenarioRecord`: its config dataclass, how to build its in-process
backend and the :class:`~dsrl_drake.rollouts.spec.BackendSpec` a pool or Ray
worker builds it from, an optional finalize step, replayer, default task and the
cost-term types it adds. ``runs`` (problem building, finalize), the CLI and
``replay`` look records up with :func:`get_scenario`.

A name is either a registered one (``"reference"``, ``"point_mass"``,
``"digging"``, or one passed to :func:`register_scenario`) or a qualified
``"package.module:attr"`` naming a record, imported on first use -- so a
third-party scenario needs no registration call, and a process started with
``spawn`` finds it by importing its module. See ``docs/adding_a_scenario.md``.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from dsrl_drake.core.lazy import check_import_path, import_object

if TYPE_CHECKING:
    from dsrl_drake.demos.demonstrations import Demonstrations
    from dsrl_drake.policies.gmr import GmrPolicy
    from dsrl_drake.runs.config import RunConfig

__all__ = ["BuildContext", "ScenarioRecord", "get_scenario", "register_scenario",
           "scenario_names"]


@dataclass(frozen=True)
class BuildContext:
    """What a scenario's backend factory gets: the run config and its initial policy."""

    config: RunConfig
    policy: GmrPolicy
    demos: Demonstrations | None = None

    @property
    def scenario(self) -> Any:
        """The typed scenario config (``config.scenario``)."""
        return self.config.scenario

    @property
    def base(self) -> Path | None:
        """The folder relative config paths resolve against first."""
        return self.config.base


@dataclass(frozen=True)
class ScenarioRecord:
    """Everything ``runs`` needs to know about one scenario type.

    Parameters
    ----------
    name : str
        The ``scenario.type`` value.
    config : type
        The dataclass read from the ``scenario`` mapping (with a ``type`` field);
        unknown keys are errors naming their key path.
    backend : callable(BuildContext) -> backend
        The in-process backend (``run(thetas, seeds=None, situations=None)``,
        ``n_params``, ``close()``, ``worker_spec()``).
    worker_spec : callable(BuildContext) -> BackendSpec, optional
        The spec pool / Ray workers build the backend from; default
        ``backend(ctx).worker_spec()`` (the in-process backend is then closed).
    finalize : callable(RunDir, Problem, Pi2Learner, history) -> dict, optional
        Writes the final evaluation and figures of a finished run and returns its
        summary (which :func:`dsrl_drake.runs.learning.finalize_run` writes last);
        default :func:`dsrl_drake.runs.learning.default_finalize`'s noiseless evaluation.
    replayer : str or callable, optional
        The function replaying a run directory, or its ``"package.module:function"``
        (imported on first use); see :mod:`dsrl_drake.runs.replay`.
    cost_terms : mapping str -> str or type
        Cost-term types the scenario adds (``"module:Class"`` or the class),
        registered with :func:`dsrl_drake.learning.costs.register_term` on first use.
    default_task : callable(RunConfig) -> Task, optional
        The task of a config whose ``task`` is empty.
    evaluate : callable(Problem, thetas (n, P)) -> (TrajectoryBatch, dict), optional
        Noiseless rollouts of ``thetas`` on every situation the scenario evaluates a
        policy on (digging: every bed): the batch and the cost components
        ``(n, n_situations)``; default :func:`dsrl_drake.runs.problem.evaluate` (one
        column). Used by ``dsrl evaluate`` (:mod:`dsrl_drake.runs.evaluation`).
    schedule : callable(RunConfig) -> SituationSchedule or None, optional
        Common random numbers: the situations every rollout of an update runs in
        (:class:`~dsrl_drake.rollouts.schedule.SituationSchedule`; digging with
        ``bed_mode: update``), passed by the train loop as ``situations``.
    update_metrics : callable(Problem, TrajectoryBatch, row) -> dict, optional
        Scenario quantities of an update's noiseless (nominal) rollout ``row`` of the
        batch, added to its history record (digging: ``payload`` in N and
        ``mean_stiffness`` in N/m, Rey Fig. 16).
    check : callable(RunConfig) -> None, optional
        Load-time checks across config sections (raises ``ConfigError``); may load
        and keep resources the scenario config names.
    world_frame : bool
        The backend's trajectories are goal-centred: shift them by the policy's goal
        so costs see world coordinates (:class:`dsrl_drake.runs.problem.WorldFrame`).
    """

    name: str
    config: type
    backend: Callable[[BuildContext], Any]
    worker_spec: Callable[[BuildContext], Any] | None = None
    finalize: Callable[..., dict] | None = None
    replayer: str | Callable[..., Any] | None = None
    cost_terms: Mapping[str, str | type] = field(default_factory=dict)
    default_task: Callable[[RunConfig], Any] | None = None
    evaluate: Callable[..., Any] | None = None
    check: Callable[[RunConfig], None] | None = None
    world_frame: bool = False
    schedule: Callable[[RunConfig], Any] | None = None
    update_metrics: Callable[..., dict] | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise ValueError(f"ScenarioRecord.name must be a non-empty string, got "
                             f"{self.name!r}")
        if not isinstance(self.config, type):
            raise TypeError(f"ScenarioRecord {self.name!r}: config must be a dataclass type")
        if not callable(self.backend):
            raise TypeError(f"ScenarioRecord {self.name!r}: backend must be callable")
        if isinstance(self.replayer, str):
            check_import_path(self.replayer, f"ScenarioRecord {self.name!r}: replayer")
        elif self.replayer is not None and not callable(self.replayer):
            raise TypeError(f"ScenarioRecord {self.name!r}: replayer must be callable or "
                            f"'package.module:attr', got {type(self.replayer).__name__}")

    def build_backend(self, ctx: BuildContext) -> Any:
        """The in-process backend."""
        return self.backend(ctx)

    def build_worker_spec(self, ctx: BuildContext) -> Any:
        """The :class:`~dsrl_drake.rollouts.spec.BackendSpec` of the backend."""
        if self.worker_spec is not None:
            return self.worker_spec(ctx)
        backend = self.backend(ctx)
        try:
            make = getattr(backend, "worker_spec", None)
            if make is None:
                raise TypeError(f"scenario {self.name!r}: its backend "
                                f"{type(backend).__name__} has no worker_spec(), so it "
                                "cannot run in a process pool or on Ray")
            return make()
        finally:
            close = getattr(backend, "close", None)
            if close is not None:
                close()

    def register_terms(self) -> None:
        """Make the scenario's cost-term types known to ``Task.from_config``."""
        if not self.cost_terms:
            return
        from dsrl_drake.learning.costs import TERM_TYPES, register_term

        for type_name, cls in self.cost_terms.items():
            if isinstance(cls, str):
                cls = import_object(cls, f"scenario {self.name!r} cost term {type_name!r}")
            if TERM_TYPES.get(type_name) is not cls:
                register_term(type_name, cls)

    def load_replayer(self) -> Callable[..., Any] | None:
        """The replayer function (imported if named by a string), or None."""
        if self.replayer is None or callable(self.replayer):
            return self.replayer
        fn = import_object(self.replayer, f"the replayer of {self.name!r}")
        if not callable(fn):
            raise TypeError(f"the replayer of {self.name!r} is not callable: {fn!r}")
        return fn


_REGISTRY: dict[str, ScenarioRecord] = {}
_BUILTINS_LOADED = False


def _load_builtins() -> None:
    global _BUILTINS_LOADED
    if _BUILTINS_LOADED:
        return
    # flagged only after a successful import, so a failing one raises again on the next
    # look-up instead of being hidden as "unknown scenario type"; records registered by
    # the failed import are dropped, so a retry does not hit "already registered"
    before = dict(_REGISTRY)
    try:
        importlib.import_module("dsrl_drake.runs.builtin_scenarios")
    except BaseException:
        _REGISTRY.clear()
        _REGISTRY.update(before)
        raise
    _BUILTINS_LOADED = True


def register_scenario(record: ScenarioRecord, *, replace: bool = False) -> ScenarioRecord:
    """Register ``record`` under ``record.name``; returns it.

    Registering a second, different record under a taken name raises
    ``ValueError`` unless ``replace``; registering the same record again is a no-op.
    """
    if not isinstance(record, ScenarioRecord):
        raise TypeError(f"register_scenario needs a ScenarioRecord, got "
                        f"{type(record).__name__}")
    old = _REGISTRY.get(record.name)
    if old is not None and old is not record and not replace:
        raise ValueError(f"scenario type {record.name!r} is already registered; pass "
                         "replace=True to replace it")
    _REGISTRY[record.name] = record
    return record


def get_scenario(name: str) -> ScenarioRecord:
    """The record of scenario type ``name`` (registered, or ``"package.module:attr"``).

    Raises ``ValueError`` listing the known types for an unknown name.
    """
    if isinstance(name, ScenarioRecord):
        return name
    if not isinstance(name, str):
        raise ValueError(f"a scenario type is a string, got {type(name).__name__} {name!r}")
    _load_builtins()
    rec = _REGISTRY.get(name)
    if rec is not None:
        return rec
    if ":" in name:
        obj = import_object(name, "scenario type")
        if not isinstance(obj, ScenarioRecord):
            raise ValueError(f"{name!r} is a {type(obj).__name__}, not a ScenarioRecord")
        return obj
    raise ValueError(f"unknown scenario type {name!r}; known: {scenario_names()} (or give "
                     "'package.module:attr' naming a ScenarioRecord)")


def scenario_names() -> list[str]:
    """The registered scenario types."""
    _load_builtins()
    return sorted(_REGISTRY)
