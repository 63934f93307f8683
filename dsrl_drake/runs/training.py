"""The PI² train loop: several learners of one problem in lockstep (Rey Alg. 1).

Per update, the rollouts of all learners and the noiseless rollouts of their
current thetas go to the backend as one batch (how the vectorized numpy backend
runs 20 runs x 10 rollouts at once). The noise of update u, rollout r is drawn
from ``SeedSequence(seed, spawn_key=(u, r))`` and the rollout seeds from
``spawn_key=(u, r, 1)``, so a run split into sittings (resumed) ends with exactly
the theta of an uninterrupted one.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from dsrl_drake.learning.costs import TrajectoryBatch
from dsrl_drake.learning.pi2 import Pi2Learner, RolloutResult

__all__ = ["nominal_seed", "rollout_seeds", "train"]


def _result(costs, tb: TrajectoryBatch, rows) -> RolloutResult:
    per_step = {k: v[rows] for k, v in costs.per_step.items()}
    terminal = {k: v[rows].copy() for k, v in costs.terminal.items()}
    if tb.failed is not None and np.any(tb.failed[rows]):
        bad = tb.failed[rows]
        for k in terminal:
            terminal[k][bad] = np.inf  # failed rollouts: worst cost, never into theta
    return RolloutResult(costs=per_step, terminal=terminal, states=tb.policy_states[rows])


def train(problem: Any, learners: Sequence[Pi2Learner], n_updates: int, *,
          on_update: Callable[[int, list[dict]], None] | None = None) -> list[list[dict]]:
    """Run ``n_updates`` PI² updates of every learner in lockstep.

    Per update, the rollouts of all learners and the noiseless rollouts of
    their current thetas go to the backend as one batch.  ``on_update(u,
    records)`` is called after each update (for checkpoints and progress).
    Learners resume from their own update counter.
    """
    histories: list[list[dict]] = [[] for _ in learners]
    start = learners[0].update_index
    if any(lr.update_index != start for lr in learners):
        raise ValueError("learners trained together must be at the same update")
    # learners whose nominal is one of their rollouts (include_nominal, Rey Sec. 6)
    # need no separate noiseless rollout
    separate = not all(lr.config.include_nominal for lr in learners)
    for u in range(start, n_updates):
        asks = [lr.ask() for lr in learners]
        sizes = [a[0].shape[0] for a in asks]
        nominal = np.stack([lr.theta for lr in learners])
        thetas = np.concatenate([a[0] for a in asks] + ([nominal] if separate else []))
        seeds = np.concatenate([rollout_seeds(lr, n) for lr, n in zip(learners, sizes)]
                               + ([[nominal_seed(lr) for lr in learners]] if separate
                                  else []))
        tb = problem.backend.run(thetas, seeds)
        costs = problem.task.cost(tb)
        offs = np.cumsum([0] + sizes)
        n_tot = offs[-1]
        records = []
        stats = getattr(problem.backend, "last_stats", None)
        for i, lr in enumerate(learners):
            res = _result(costs, tb, slice(offs[i], offs[i + 1]))
            nom = None
            if separate and not lr.config.include_nominal:
                nom = _result(costs, tb, slice(n_tot + i, n_tot + i + 1))
            rec = lr.tell(res, noiseless=nom)
            if tb.failed is not None:
                rec["n_backend_failed"] = int(np.sum(tb.failed[offs[i]:offs[i + 1]]))
            if stats is not None and len(learners) == 1:
                rec["n_retried"] = int(getattr(stats, "retried", 0))
            histories[i].append(rec)
            records.append(rec)
        if on_update is not None:
            on_update(u, records)
    return histories


def rollout_seeds(learner: Pi2Learner, n: int) -> np.ndarray:
    """Integer seeds of the rollouts of the learner's current update (stochastic scenes).

    Derived from ``SeedSequence(seed, spawn_key=(u, r, 1))``: independent of the noise
    streams, of the worker count and of how the run is split into sittings.
    """
    u = learner.update_index
    return np.array([np.random.SeedSequence(learner.config.seed, spawn_key=(u, r, 1))
                     .generate_state(1)[0] for r in range(n)], dtype=np.int64)


def nominal_seed(learner: Pi2Learner) -> int:
    """Seed of the noiseless evaluation rollout of the current update."""
    u = learner.update_index
    return int(np.random.SeedSequence(learner.config.seed, spawn_key=(u, 2**20, 1))
               .generate_state(1)[0])
