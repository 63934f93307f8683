"""A run config -> the problem a learner solves: policy, task, backend, sampler, PI² options.

The scenario part goes through the registry (:mod:`dsrl_drake.runs.registry`): the
record of ``scenario.type`` builds the in-process backend, or the
:class:`~dsrl_drake.rollouts.spec.BackendSpec` a process pool / Ray workers build it
from (``parallel: pool | ray``; same results).
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from dsrl_drake.core.config import ConfigError, to_dict
from dsrl_drake.demos.demonstrations import Demonstrations, load_lasa
from dsrl_drake.demos.files import load_demonstrations
from dsrl_drake.learning.costs import Task, TrajectoryBatch
from dsrl_drake.learning.exploration import DiagonalNoise, StableNoise, homogeneous_variances
from dsrl_drake.learning.pi2 import (
    GmrControlModel,
    Pi2Config,
    Pi2Learner,
    policy_basis_activation,
)
from dsrl_drake.policies.gmr import GmrPolicy
from dsrl_drake.rollouts.schedule import SituationSchedule
from dsrl_drake.runs.config import DemoSpec, ExplorationSpec, PolicySpec, RunConfig
from dsrl_drake.runs.paths import resolve_path
from dsrl_drake.runs.registry import BuildContext, ScenarioRecord

__all__ = ["Problem", "WorldFrame", "build_backend", "build_policy", "build_problem",
           "build_sampler", "evaluate", "load_demos"]


@dataclass
class Problem:
    """Everything a learner needs, built once from a config."""

    config: RunConfig
    demos: Demonstrations | None
    policy: GmrPolicy
    task: Task
    backend: Any
    sampler: Any
    pi2: Pi2Config
    #: the situations of each update (common random numbers), or None
    schedule: SituationSchedule | None = None

    @property
    def record(self) -> ScenarioRecord:
        """The scenario's registry record."""
        return self.config.record

    def make_learner(self, seed: int) -> Pi2Learner:
        """A fresh learner of the initial policy with root seed ``seed``."""
        cfg = Pi2Config.from_dict({**self.pi2.to_dict(), "seed": int(seed)})
        return Pi2Learner.from_policy(self.policy, self.sampler, cfg)

    def learner_from_state(self, state: dict) -> Pi2Learner:
        """The learner of a checkpoint (:meth:`dsrl_drake.runs.rundir.RunDir.load_checkpoint`)."""
        return Pi2Learner.from_state(state, self.sampler,
                                     control_matrix=GmrControlModel(self.policy),
                                     basis_activation=policy_basis_activation(self.policy))


def load_demos(spec: DemoSpec, base: str | os.PathLike | None = None) -> Demonstrations:
    """The demonstrations of a :class:`DemoSpec` (LASA or a file; optionally mirrored)."""
    base = None if base is None else Path(base)
    if spec.lasa is not None:
        d = load_lasa(spec.lasa, demos=spec.demos, n_samples=spec.n_samples, scale=spec.scale)
    else:
        path = resolve_path(spec.file, base)
        d = load_demonstrations(path, **({"units": spec.units or "m"}
                                         if path.suffix.lower() == ".csv" else {}))
        if spec.demos is not None:
            d = d.subset(spec.demos)
    if spec.mirror:
        m = np.ones(d.dim)
        m[0] = -1.0
        d = Demonstrations(np.concatenate([d.positions, d.positions * m]),
                           np.concatenate([d.velocities, d.velocities * m]),
                           np.concatenate([d.times, d.times]), units=d.units,
                           name=d.name + "+mirror")
    return d


_POLICY_CACHE: dict = {}


def build_policy(spec: PolicySpec, base: str | os.PathLike | None = None
                 ) -> tuple[GmrPolicy, Demonstrations | None]:
    """The initial policy (and its demos, None for a policy file) of a :class:`PolicySpec`.

    Fits are deterministic (seeded) and policies immutable, so identical specs share
    one fit within a process (a protocol comparing methods fits once).
    """
    base = None if base is None else Path(base)
    key = (json.dumps(to_dict(spec), sort_keys=True), str(base))
    if key not in _POLICY_CACHE:
        if len(_POLICY_CACHE) > 32:
            _POLICY_CACHE.clear()
        _POLICY_CACHE[key] = _build_policy(spec, base)
    return _POLICY_CACHE[key]


def _build_policy(spec: PolicySpec, base: Path | None):
    if spec.file is not None:
        return GmrPolicy.load(resolve_path(spec.file, base)), None
    demos = load_demos(spec.demos, base)
    if spec.init == "seds":
        from dsrl_drake.policies.seds import fit_seds_demos

        extra = {} if spec.n_in is None else {"n_in": spec.n_in}
        if spec.extra_names is not None:
            extra["extra_names"] = tuple(spec.extra_names)
        try:
            policy = fit_seds_demos(demos, spec.n_components, seed=spec.fit_seed,
                                    objective=spec.seds_objective,
                                    default_stiffness=spec.default_stiffness, **extra)
        except ValueError as exc:
            raise ConfigError(f"policy: {exc}") from None
        if spec.parameterization != policy.parameterization:
            policy = policy.with_parameterization(spec.parameterization)
    else:
        extra = {} if spec.n_in is None else {"n_in": spec.n_in}
        if spec.extra_names is not None:
            extra["extra_names"] = tuple(spec.extra_names)
        try:
            policy = GmrPolicy.fit(demos, spec.n_components, seed=spec.fit_seed,
                                   reg_covar=spec.reg_covar,
                                   parameterization=spec.parameterization,
                                   default_stiffness=spec.default_stiffness, **extra)
        except (TypeError, ValueError) as exc:
            raise ConfigError(f"policy: {exc}") from None
    return policy, demos


def build_sampler(spec: ExplorationSpec, policy: GmrPolicy):
    """The exploration noise sampler of a config (Rey Sec. 4.1 / 4.2)."""
    if spec.type == "diagonal" or (spec.type == "stable" and spec.base == "diagonal"):
        variances = np.full(policy.n_params, spec.variance)
    else:
        variances = homogeneous_variances(policy, spec.mu_v, mode=spec.mode, floor=spec.floor,
                                          block_scales=spec.block_scales)
    if spec.type == "stable":
        return StableNoise(policy, variances, margin=spec.margin)
    return DiagonalNoise(variances)


def build_backend(cfg: RunConfig, policy: GmrPolicy, demos: Demonstrations | None = None):
    """The rollout backend of a config: in this process, a process pool or Ray actors."""
    record = cfg.record
    ctx = BuildContext(cfg, policy, demos)
    if cfg.parallel == "none":
        backend = record.build_backend(ctx)
    else:
        spec = record.build_worker_spec(ctx)
        if cfg.parallel == "pool":
            from dsrl_drake.rollouts.parallel import ProcessPoolBackend

            backend = ProcessPoolBackend(spec, n_workers=cfg.workers)
        else:
            from dsrl_drake.rollouts.ray_backend import RayBackend

            backend = RayBackend(spec, address=cfg.ray_address, n_workers=cfg.workers)
    return WorldFrame(backend, policy.goal) if record.world_frame else backend


def build_problem(cfg: RunConfig, base: str | os.PathLike | None = None, *,
                  policy: GmrPolicy | None = None, demos: Demonstrations | None = None,
                  check_memory: bool = True) -> Problem:
    """Policy, task, backend, sampler and PI² options of a config.

    Parameters
    ----------
    cfg : RunConfig
    base : path, optional
        Overrides the folder relative paths resolve against (default: ``cfg.base``,
        the config file's folder).
    policy, demos : optional
        The initial policy (and its demonstrations) instead of building them from
        ``cfg.policy``: a resumed run uses the ones its run directory holds.
    check_memory : bool
        Refuse a run whose arrays would not fit the memory limit
        (:func:`~dsrl_drake.runs.limits.check_run_memory`), before any backend exists.
    """
    if base is not None and cfg.base is None:
        cfg.base = Path(base)
    base = cfg.base if base is None else Path(base)
    if policy is None:
        policy, demos = build_policy(cfg.policy, base)
    if check_memory:
        from dsrl_drake.runs.limits import check_run_memory

        check_run_memory(cfg, policy)
    task = cfg.make_task()  # built once, by load_config
    backend = build_backend(cfg, policy, demos)
    schedule = None if cfg.record.schedule is None else cfg.record.schedule(cfg)
    return Problem(cfg, demos, policy, task, backend, build_sampler(cfg.exploration, policy),
                   cfg.pi2, schedule)


class WorldFrame:
    """Wraps a backend so trajectories come out in the world frame (x + goal).

    Costs are configured in world coordinates; the policy (and so G) works on
    goal-centred states, which stay in ``policy_states``.
    """

    def __init__(self, backend, goal):
        self.inner = backend
        self.goal = np.asarray(goal, float)
        self.n_params = backend.n_params

    def run(self, thetas, seeds=None, situations=None) -> TrajectoryBatch:
        """The inner backend's rollouts, positions shifted by the goal."""
        if situations is None:
            tb = self.inner.run(thetas, seeds)
        else:
            tb = self.inner.run(thetas, seeds, situations)
        off = np.zeros(tb.x.shape[-1])
        off[: self.goal.shape[0]] = self.goal
        ps = tb.policy_states
        tb.x = tb.x + off
        tb.policy_states = ps
        return tb

    @property
    def last_stats(self):
        return getattr(self.inner, "last_stats", None)

    def close(self):
        self.inner.close()


def evaluate(problem: Problem, thetas: np.ndarray) -> tuple[TrajectoryBatch, dict]:
    """Noiseless rollouts of ``thetas (n, P)``: trajectories and cost totals by component."""
    tb = problem.backend.run(np.atleast_2d(thetas))
    costs = problem.task.cost(tb)
    return tb, costs.totals()
