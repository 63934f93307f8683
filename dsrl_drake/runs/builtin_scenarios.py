"""The shipped scenario types: ``reference``, ``point_mass`` and ``digging``.

Each is a config dataclass (the ``scenario`` mapping of a run config) and a
:class:`~dsrl_drake.runs.registry.ScenarioRecord`, registered once when
:mod:`dsrl_drake.runs.registry` first looks a name up.
"""

from __future__ import annotations

import copy
import dataclasses
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from dsrl_drake.core.config import ConfigError, from_dict
from dsrl_drake.plants.point_mass import PointMassConfig, Situation
from dsrl_drake.runs.config import RunConfig, WallSpec
from dsrl_drake.runs.registry import BuildContext, ScenarioRecord, register_scenario

__all__ = ["DIGGING", "POINT_MASS", "REFERENCE", "DiggingScenario", "PointMassScenario",
           "ReferenceScenario", "RidgeSpec", "goal_centred_starts", "point_mass_config"]


# ============================================================ reference (Rey Sec. 3-4)
@dataclass
class ReferenceScenario:
    """The kinematic reference of Rey Sec. 3-4: the cost sees the integrated reference.

    ``starts`` (world frame; default: the mean demo start), ``dt`` / ``n_steps`` of the
    policy, and optional box walls that stop the motion (Rey Sec. 4.3, numpy backend).
    """

    type: Literal["reference"] = "reference"
    starts: list[list[float]] | None = None
    dt: float = 0.01
    n_steps: int = 500
    obstacle: list[WallSpec] | None = None


def goal_centred_starts(ctx: BuildContext) -> np.ndarray:
    """The scenario's start states ``(S, n_integrated)``, goal-centred."""
    policy, sc = ctx.policy, ctx.scenario
    if sc.starts is None:
        if ctx.demos is None:
            raise ConfigError("scenario.starts is required when the policy comes from a file")
        starts_w = ctx.demos.positions[:, 0].mean(0)[None]
    else:
        starts_w = np.asarray(sc.starts, float)
        if starts_w.ndim != 2 or starts_w.shape[1] != policy.n_integrated:
            raise ConfigError(f"scenario.starts must be a list of {policy.n_integrated}-D "
                              f"points, got shape {starts_w.shape}")
    return starts_w - np.r_[policy.goal, np.zeros(policy.n_integrated - policy.n_in)]


def _obstacle(ctx: BuildContext):
    from dsrl_drake.learning.costs import BoxObstacle, BoxWalls

    if not ctx.scenario.obstacle:
        return None
    goal = ctx.policy.goal
    return BoxWalls([BoxObstacle(np.asarray(w.lower) - goal, np.asarray(w.upper) - goal)
                     for w in ctx.scenario.obstacle])


def _reference_backend(ctx: BuildContext):
    sc, starts, obstacle = ctx.scenario, goal_centred_starts(ctx), _obstacle(ctx)
    if ctx.config.backend == "numpy":
        from dsrl_drake.rollouts.numpy_backend import NumpyReferenceBackend

        return NumpyReferenceBackend(ctx.policy, starts, sc.dt, sc.n_steps, obstacle=obstacle)
    from dsrl_drake.scenarios.reference_2d import DrakeReferenceBackend

    if obstacle is not None:
        raise ConfigError("backend 'drake' does not model the box obstacle; use 'numpy'")
    return DrakeReferenceBackend(ctx.policy, starts, sc.dt, sc.n_steps)


REFERENCE = register_scenario(ScenarioRecord(
    name="reference", config=ReferenceScenario, backend=_reference_backend,
    replayer="dsrl_drake.runs.replayers:replay_reference", world_frame=True))


# ========================================================= point mass (Rey Sec. 5)
@dataclass(frozen=True)
class RidgeSpec:
    """``field.path: initial_reference``: the divergent field's ridge is the initial
    policy's reference from ``start`` (world frame; default: the first start),
    sampled every ``every`` steps (plus its last point)."""

    start: list[float] | None = None
    every: int = 5


@dataclass
class PointMassScenario:
    """The impedance-controlled point mass of Rey Sec. 5.

    The cost sees the measured trajectory and the applied stiffness. ``point_mass``
    holds the :class:`~dsrl_drake.plants.point_mass.PointMassConfig` fields but
    ``dt`` / ``n_steps`` (taken from here); ``field.path: initial_reference`` places
    the ridge of the divergent field on the initial policy's reference
    (:class:`RidgeSpec`); ``situations`` lists the situations every rollout is
    evaluated in (their costs combine as the task's ``situation_reduce`` says).
    """

    type: Literal["point_mass"] = "point_mass"
    starts: list[list[float]] | None = None
    dt: float = 0.01
    n_steps: int = 500
    point_mass: PointMassConfig | None = None
    situations: list[Situation] | None = None
    ridge: RidgeSpec | None = field(default=None, init=False)

    @classmethod
    def from_dict(cls, data: dict, where: str = "config.scenario") -> PointMassScenario:
        """Validate the mapping once; ``point_mass`` becomes a PointMassConfig."""
        data = copy.deepcopy(dict(data))
        pm = data.pop("point_mass", None) or {}
        if not isinstance(pm, dict):
            raise ConfigError(f"{where}.point_mass: expected a mapping, got "
                              f"{type(pm).__name__}")
        for k in ("dt", "n_steps"):
            if k in pm:
                raise ConfigError(f"{where}.point_mass.{k}: set it as {where}.{k}")
        sc = from_dict(cls, data, where)
        fld = pm.get("field")
        if isinstance(fld, dict) and fld.get("path") == "initial_reference":
            fld = dict(fld)
            sc.ridge = from_dict(RidgeSpec, {k: fld.pop(k) for k in ("start", "every")
                                             if k in fld}, f"{where}.point_mass.field")
            fld["path"] = [[0.0, 0.0]]  # placeholder: the reference, at build time
            pm["field"] = fld
        sc.point_mass = from_dict(PointMassConfig, {**pm, "dt": sc.dt, "n_steps": sc.n_steps},
                                  f"{where}.point_mass")
        return sc


def point_mass_config(ctx: BuildContext, starts: np.ndarray) -> PointMassConfig:
    """The scenario's PointMassConfig, the ridge placed on the initial reference."""
    from dsrl_drake.policies.gmr import rollout

    sc = ctx.scenario
    pmc = sc.point_mass
    if sc.ridge is None:
        return pmc
    x0 = starts[0] if sc.ridge.start is None else \
        np.asarray(sc.ridge.start, float) - ctx.policy.goal
    ref = rollout(ctx.policy, x0, sc.dt, sc.n_steps)
    path = ref[::int(sc.ridge.every), :2].tolist() + [ref[-1, :2].tolist()]
    return dataclasses.replace(pmc, field=dataclasses.replace(pmc.field, path=path))


def _point_mass_backend(ctx: BuildContext):
    from dsrl_drake.scenarios.point_mass import DrakePointMassBackend, NumpyPointMassBackend

    starts = goal_centred_starts(ctx)
    cls = NumpyPointMassBackend if ctx.config.backend == "numpy" else DrakePointMassBackend
    return cls(ctx.policy, point_mass_config(ctx, starts), starts, ctx.scenario.situations)


POINT_MASS = register_scenario(ScenarioRecord(
    name="point_mass", config=PointMassScenario, backend=_point_mass_backend,
    replayer="dsrl_drake.runs.replayers:replay_point_mass", world_frame=True))


# ============================================================== digging (Rey Sec. 6)
@dataclass
class DiggingScenario:
    """The KUKA digging task of Rey Sec. 6 (Drake only).

    ``digging``: the scene config (a YAML path -- relative to the run config's
    folder, else the shipped resources -- or a mapping; default
    ``diagrams/digging_scenario.yaml``), which fixes dt, the episode, the start, the
    beds and, with an empty ``task``, the Eq. (35) cost. ``bed_mode``: ``"seed"`` --
    each rollout on bed (seed mod n_beds); ``"update"`` -- common random numbers: every
    rollout of an update, the nominal included, on the same ``beds_per_update`` beds
    (cost averaged over them), drawn per update by a balanced seeded schedule
    (:class:`~dsrl_drake.rollouts.schedule.SituationSchedule`); ``"all"`` -- on every
    bed. ``learn_beds`` (``bed_mode: update`` only): the indices of the scene's beds
    the schedule draws from (default all); ``eval_beds``: the beds a run's policies
    are evaluated on (``dsrl evaluate``, the final summary; default all) -- learn on
    some beds, compare on held-out ones.
    """

    type: Literal["digging"] = "digging"
    digging: str | dict | None = None
    bed_mode: Literal["seed", "update", "all"] = "seed"
    beds_per_update: int = 1
    learn_beds: list[int] | None = None
    eval_beds: list[int] | None = None
    #: the loaded :class:`~dsrl_drake.scenarios.digging.DiggingConfig` (at load time)
    scene: Any = field(default=None, init=False, repr=False, compare=False)


def _digging_check(cfg: RunConfig) -> None:
    from dsrl_drake.scenarios.digging import load_digging_config

    if cfg.backend != "drake":
        raise ConfigError("backend: the digging scenario runs in Drake only (backend: drake)")
    # a scene path, or an inline scene's paths, resolve against the run config's folder
    cfg.scenario.scene = load_digging_config(cfg.scenario.digging, base=cfg.base,
                                             where="config.scenario.digging")
    n_beds = len(cfg.scenario.scene.beds)
    for key in ("learn_beds", "eval_beds"):
        idx = getattr(cfg.scenario, key)
        if idx is None:
            continue
        if not idx or any(isinstance(i, bool) or not isinstance(i, int) or not 0 <= i < n_beds
                          for i in idx) or len(set(idx)) != len(idx):
            raise ConfigError(f"config.scenario.{key}: must be distinct bed indices in "
                              f"0..{n_beds - 1} (the scene has {n_beds} beds), got {idx!r}")
    if cfg.scenario.learn_beds is not None and cfg.scenario.bed_mode != "update":
        raise ConfigError(f"config.scenario.learn_beds needs bed_mode: update (got bed_mode: "
                          f"{cfg.scenario.bed_mode})")
    k = cfg.scenario.beds_per_update
    n_learn = n_beds if cfg.scenario.learn_beds is None else len(cfg.scenario.learn_beds)
    if isinstance(k, bool) or not isinstance(k, int) or k < 1:
        raise ConfigError(f"config.scenario.beds_per_update: must be an integer >= 1, got {k!r}")
    if k != 1 and cfg.scenario.bed_mode != "update":
        raise ConfigError(f"config.scenario.beds_per_update: {k} needs bed_mode: update "
                          f"(got bed_mode: {cfg.scenario.bed_mode})")
    if cfg.scenario.bed_mode == "update" and k > n_learn:
        raise ConfigError(f"config.scenario.beds_per_update: {k} is more than the "
                          f"{n_learn} beds to learn on")


def _digging_schedule(cfg: RunConfig):
    if cfg.scenario.bed_mode != "update":
        return None
    from dsrl_drake.rollouts.schedule import SituationSchedule

    pool = cfg.scenario.learn_beds
    n = len(cfg.scenario.scene.beds) if pool is None else len(pool)
    return SituationSchedule(n, cfg.scenario.beds_per_update,
                             None if pool is None else tuple(pool))


def _digging_task(cfg: RunConfig):
    # the empty-shovel reading travels with each rollout (extras['empty_weight'])
    return cfg.scenario.scene.task()


def _digging_backend(ctx: BuildContext):
    from dsrl_drake.scenarios.digging import DiggingBackend

    return DiggingBackend(ctx.policy, ctx.scenario.scene, bed_mode=ctx.scenario.bed_mode)


def _digging_worker_spec(ctx: BuildContext):
    from dsrl_drake.scenarios.digging import digging_backend_spec

    return digging_backend_spec(ctx.policy, ctx.scenario.scene, bed_mode=ctx.scenario.bed_mode)


def _digging_evaluate(problem: Any, thetas: Any):
    from dsrl_drake.runs.digging_runs import evaluate_on_beds

    tb, comps = evaluate_on_beds(problem, thetas)
    comps.pop("payload", None)
    return tb, comps


def _digging_update_metrics(problem: Any, tb: Any, row: int) -> dict:
    from dsrl_drake.learning.costs import PayloadCost

    out = {"mean_stiffness": float(np.mean(tb.stiffness[row]))}
    term = next((t for t in problem.task.terms if isinstance(t, PayloadCost)), None)
    if term is not None:
        out["payload"] = float(np.mean(np.asarray(term.payload(tb), float)[row]))
    return out


def _digging_finalize(*args: Any) -> dict:
    from dsrl_drake.runs.digging_runs import finalize_digging_run

    return finalize_digging_run(*args)


DIGGING = register_scenario(ScenarioRecord(
    name="digging", config=DiggingScenario, backend=_digging_backend,
    worker_spec=_digging_worker_spec, finalize=_digging_finalize, evaluate=_digging_evaluate,
    replayer="dsrl_drake.runs.replayers:replay_digging",
    cost_terms={"payload": "dsrl_drake.learning.costs:PayloadCost",
                "interaction_force": "dsrl_drake.learning.costs:InteractionForceCost"},
    default_task=_digging_task, check=_digging_check, schedule=_digging_schedule,
    update_metrics=_digging_update_metrics))
