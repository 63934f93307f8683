"""The digging rollout backend: one Drake Diagram, reset per rollout, on stored gravel beds.

:class:`DiggingBackend` ``run(thetas, seeds=None, situations=None) -> TrajectoryBatch``
simulates through :func:`dsrl_drake.rollouts.runner.run_each` (the one failure policy).
Which bed a rollout uses (``bed_mode``): ``"seed"`` (default) -- rollout ``r`` uses
bed ``seeds[r] % n_beds`` (``r % n_beds`` without seeds), so a learner's seeds pick
the beds, as the gravel of a real robot changes between scoops; ``"update"`` --
common random numbers: every rollout of an update (the nominal included) on the same
bed(s), which the train loop passes as ``situations`` from the run's
:class:`~dsrl_drake.rollouts.schedule.SituationSchedule` (without ``situations`` it
behaves as ``"seed"``); ``"all"`` -- every rollout runs on every bed (the situations
axis S = n_beds, averaged by the task), for evaluations. ``situations`` (N,) or
(N, S) overrides them all with explicit bed indices.
:meth:`DiggingBackend.worker_spec` / :func:`digging_backend_spec` make the picklable
:class:`~dsrl_drake.rollouts.spec.BackendSpec` a process-pool worker builds it from
(:func:`build_digging_backend`).
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from dsrl_drake.learning.costs import TrajectoryBatch
from dsrl_drake.policies.gmr import GmrPolicy
from dsrl_drake.rollouts.base import check_thetas
from dsrl_drake.rollouts.runner import run_each, situation_indices
from dsrl_drake.rollouts.spec import BackendSpec
from dsrl_drake.scenarios.digging.beds import Bed, load_beds
from dsrl_drake.scenarios.digging.config import DiggingConfig, as_digging_config
from dsrl_drake.scenarios.digging.diagram import build_digging_diagram

__all__ = ["BED_MODES", "DiggingBackend", "build_digging_backend", "digging_backend_spec"]

BED_MODES = ("seed", "update", "all")
#: The importable factory a pool worker builds the backend with.
FACTORY = "dsrl_drake.scenarios.digging:build_digging_backend"


class DiggingBackend:
    """Digging rollouts on one Drake Diagram (built once, reset per rollout).

    Parameters
    ----------
    policy : GmrPolicy
    cfg : DiggingConfig, mapping or YAML path, optional
    beds : sequence of Bed or paths, optional
        Default ``cfg.beds``. At least one.
    bed_mode : {"seed", "update", "all"}
        See the module docstring.
    meshcat : Meshcat, optional

    ``run(thetas (N, P), seeds=None, situations=None)`` returns a
    :class:`TrajectoryBatch` in the goal-centred task frame: ``x (N, S, n+1, 3)``
    measured ``xi - goal``, ``velocities`` measured ``xi_dot``, ``policy_states
    (N, S, n, 2)`` the reference position (minus goal) where the policy was evaluated
    at steps 1..n, ``stiffness (N, S, n, 1)`` applied, and ``extras``: ``xi_ref
    (N, S, n+1, 3)`` reference minus goal, ``wrench (N, S, n+1, 6)`` F/T weld (world),
    ``empty_weight (N, S)``, ``bed (N, S)`` the bed index (float), ``wall_time``,
    ``cpu_time`` (N, S) (s). A rollout that raises inside the simulator or comes back
    non-finite is ``failed`` (:func:`~dsrl_drake.rollouts.runner.run_each`: its logs
    NaN-filled, ``bed`` and ``empty_weight`` kept; the reasons of the last call in
    :attr:`last_reasons`). ``task`` is the matching Eq. (35) cost.
    """

    def __init__(self, policy: GmrPolicy, cfg: DiggingConfig | Mapping | str | None = None,
                 beds: Sequence[Bed | str | os.PathLike] | None = None, *,
                 bed_mode: str = "seed", meshcat: Any = None) -> None:
        if not isinstance(policy, GmrPolicy):
            raise TypeError(f"policy must be a GmrPolicy, got {type(policy).__name__}")
        self.cfg = as_digging_config(cfg)
        if bed_mode not in BED_MODES:
            raise ValueError(f"bed_mode must be one of {BED_MODES}, got {bed_mode!r}")
        self.bed_mode = bed_mode
        beds = self.cfg.beds if beds is None else beds
        self.beds = [b if isinstance(b, Bed) else load_beds([b])[0] for b in beds]
        if not self.beds:
            raise ValueError("DiggingBackend needs at least one bed (cfg.beds or beds=)")
        for b in self.beds:  # once here: DiggingDiagram.reset does not check again
            b.check(self.cfg)
        self.policy = policy
        self.n_params = policy.n_params
        self.dt = self.cfg.dt
        self.n_steps = self.cfg.n_steps
        self.handle = build_digging_diagram(policy, self.cfg, meshcat=meshcat)
        self.task = self.cfg.task(self.handle.empty_weight)
        self.last_reasons: dict[int, str] = {}

    @property
    def n_beds(self) -> int:
        """Number of beds."""
        return len(self.beds)

    @property
    def n_situations(self) -> int:
        """``S``: the beds with ``bed_mode="all"``, else 1."""
        return self.n_beds if self.bed_mode == "all" else 1

    def bed_indices(self, n: int, seeds: Any = None, situations: Any = None) -> np.ndarray:
        """Bed index per rollout and situation, (n, S) (module docstring)."""
        if situations is not None:
            return situation_indices(situations, n, self.n_beds, what="bed")
        if self.bed_mode == "all":
            return np.broadcast_to(np.arange(self.n_beds), (n, self.n_beds)).copy()
        if seeds is None:
            return (np.arange(n) % self.n_beds)[:, None]
        seeds = np.asarray(seeds)
        if seeds.shape != (n,):
            raise ValueError(f"seeds must have shape ({n},), got {seeds.shape}")
        return (seeds.astype(np.int64) % self.n_beds)[:, None]

    def run(self, thetas: Any, seeds: Any = None, situations: Any = None) -> TrajectoryBatch:
        """Simulate each theta on its bed(s); see the class docstring for the layout."""
        thetas = check_thetas(thetas, self.n_params)
        idx = self.bed_indices(thetas.shape[0], seeds, situations)
        N, S = idx.shape
        n = self.n_steps
        goal = self.handle.goal

        def simulate(r: int, s: int, theta: np.ndarray) -> dict[str, Any]:
            out = self.handle.simulate(self.beds[idx[r, s]], theta)
            return {"x": out["xi"] - goal, "velocities": out["xi_dot"],
                    "xi_ref": out["xi_ref"] - goal, "stiffness": out["stiffness"][:n],
                    "wrench": out["wrench"], "wall_time": out["wall_time"],
                    "cpu_time": out["cpu_time"]}

        shapes = {"x": (n + 1, 3), "velocities": (n + 1, 3), "xi_ref": (n + 1, 3),
                  "stiffness": (n, 1), "wrench": (n + 1, 6), "wall_time": (),
                  "cpu_time": ()}
        res = run_each(thetas, S, simulate, shapes)
        self.last_reasons = res.reasons
        a = res.arrays
        # ``bed`` and ``empty_weight`` describe the rollout (known before it runs, even for
        # one never simulated), so a failed rollout keeps them.
        return TrajectoryBatch(
            x=a["x"], dt=self.dt, policy_states=a["xi_ref"][:, :, :-1, :2].copy(),
            stiffness=a["stiffness"], velocities=a["velocities"], failed=res.failed,
            extras={"xi_ref": a["xi_ref"], "wrench": a["wrench"],
                    "empty_weight": np.full((N, S), self.handle.empty_weight),
                    "bed": idx.astype(float), "wall_time": a["wall_time"],
                    "cpu_time": a["cpu_time"]})

    def worker_spec(self) -> BackendSpec:
        """The picklable spec a pool worker rebuilds this backend from (same policy, config,
        beds and bed mode; the beds travel as their arrays)."""
        return BackendSpec(FACTORY, dict(policy=self.policy.to_arrays(), cfg=self.cfg.to_dict(),
                                         beds=list(self.beds), bed_mode=self.bed_mode),
                           n_params=self.n_params, name="digging")

    def close(self) -> None:
        """Nothing to release."""


def build_digging_backend(policy: Any, cfg: Any = None, beds: Sequence[Any] | None = None,
                          bed_mode: str = "seed") -> DiggingBackend:
    """Factory of :class:`DiggingBackend` from plain data (what a pool worker calls).

    Parameters
    ----------
    policy : dict or GmrPolicy
        ``GmrPolicy.to_arrays()`` or the policy.
    cfg : dict, str path or DiggingConfig, optional
    beds : list of str paths or Bed, optional
        Default ``cfg.beds``.
    bed_mode : {"seed", "all"}
    """
    if not isinstance(policy, GmrPolicy):
        policy = GmrPolicy.from_arrays(policy)
    return DiggingBackend(policy, cfg, beds, bed_mode=bed_mode)


def digging_backend_spec(policy: GmrPolicy | Mapping, cfg: Any = None,
                         beds: Sequence[str | os.PathLike] | None = None,
                         bed_mode: str = "seed") -> BackendSpec:
    """The picklable :class:`~dsrl_drake.rollouts.spec.BackendSpec` of the digging backend,
    without building one.

    The policy travels as ``to_arrays()``, the config as a plain dict, the beds as
    absolute path strings; each worker calls :func:`build_digging_backend` once.
    """
    pol = policy if isinstance(policy, GmrPolicy) else GmrPolicy.from_arrays(policy)
    cfg = as_digging_config(cfg)
    bed_paths = [str(cfg.resolve(str(b))) for b in (cfg.beds if beds is None else beds)]
    kw = dict(policy=pol.to_arrays(), cfg=cfg.to_dict(), beds=bed_paths, bed_mode=bed_mode)
    return BackendSpec(FACTORY, kw, n_params=pol.n_params, name="digging")
