"""The PI² train loop: several learners of one problem in lockstep (Rey Alg. 1).

Per update, the rollouts of all learners and the noiseless rollouts of their
current thetas go to the backend as one batch (how the vectorized numpy backend
runs 20 runs x 10 rollouts at once). The noise of update u, rollout r is drawn
from ``SeedSequence(seed, spawn_key=(u, r))`` and the rollout seeds from
``spawn_key=(u, r, 1)``, so a run split into sittings (resumed) ends with exactly
the theta of an uninterrupted one. With a situation schedule (``problem.schedule``,
common random numbers: digging ``bed_mode: update``) every rollout of a learner's
update -- its separate noiseless rollout included -- runs in the situations the
schedule gives that learner's seed and update; the record notes them
(``"situations"``).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from dsrl_drake.learning.costs import TrajectoryBatch
from dsrl_drake.learning.pi2 import Pi2Learner, RolloutResult
from dsrl_drake.learning.pi2.seeding import spawn_states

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
          on_update: Callable[[int, list[dict]], None] | None = None,
          batched: bool | None = None) -> list[list[dict]]:
    """Run ``n_updates`` PI² updates of every learner in lockstep.

    Per update, the rollouts of all learners and the noiseless rollouts of
    their current thetas go to the backend as one batch.  ``on_update(u,
    records)`` is called after each update (for checkpoints and progress).
    Learners resume from their own update counter.

    ``batched``: tell the learners as one computation
    (:meth:`~dsrl_drake.learning.pi2.Pi2Learner.tell_many`: equal to their own tells
    to round-off, and a learner's result does not depend on the others in the batch);
    default: when there are several learners. A single learner (a run) is told on
    its own, bit-identical to earlier versions. Responsibilities the backend logged
    (``extras["responsibilities"]``) are handed to the batched tell.
    """
    histories: list[list[dict]] = [[] for _ in learners]
    start = learners[0].update_index
    if any(lr.update_index != start for lr in learners):
        raise ValueError("learners trained together must be at the same update")
    if batched is None:
        batched = len(learners) > 1
    # learners whose nominal is one of their rollouts (include_nominal, Rey Sec. 6)
    # need no separate noiseless rollout
    separate = not all(lr.config.include_nominal for lr in learners)
    record = getattr(getattr(problem, "config", None), "record", None)
    metrics = getattr(record, "update_metrics", None)
    lr_nominal_included = [lr.config.include_nominal for lr in learners]
    for u in range(start, n_updates):
        asks = Pi2Learner.ask_many(learners)
        sizes = [a[0].shape[0] for a in asks]
        nominal = np.stack([lr.theta for lr in learners])
        thetas = np.concatenate([a[0] for a in asks] + ([nominal] if separate else []))
        seeds = _update_seeds(learners, sizes, separate)
        schedule = getattr(problem, "schedule", None)
        if schedule is None:
            tb = problem.backend.run(thetas, seeds)
        else:
            situ = _update_situations(schedule, learners, sizes, separate)
            tb = problem.backend.run(thetas, seeds, situations=situ)
        costs = problem.task.cost(tb)
        offs = np.cumsum([0] + sizes)
        n_tot = offs[-1]
        stats = getattr(problem.backend, "last_stats", None)
        results, noms = [], []
        for i, lr in enumerate(learners):
            results.append(_result(costs, tb, slice(offs[i], offs[i + 1])))
            nom = None
            if separate and not lr.config.include_nominal:
                nom = _result(costs, tb, slice(n_tot + i, n_tot + i + 1))
            noms.append(nom)
        if batched:
            h = getattr(tb, "extras", {}).get("responsibilities")
            resp = [None if h is None else h[offs[i]:offs[i + 1]] for i in range(len(learners))]
            records = Pi2Learner.tell_many(learners, results, noms, resp)
        else:
            records = [lr.tell(res, noiseless=nom) for lr, res, nom in zip(learners, results,
                                                                           noms)]
        for i, rec in enumerate(records):
            if tb.failed is not None:
                rec["n_backend_failed"] = int(np.sum(tb.failed[offs[i]:offs[i + 1]]))
            if stats is not None and len(learners) == 1:
                rec["n_retried"] = int(getattr(stats, "retried", 0))
            if schedule is not None:
                rec["situations"] = situ[offs[i]].tolist()
            if metrics is not None:  # the nominal: rollout 0, else the separate one
                row = offs[i] if lr_nominal_included[i] else n_tot + i
                rec.update(metrics(problem, tb, row))
            histories[i].append(rec)
        if on_update is not None:
            on_update(u, records)
    return histories


def _update_seeds(learners: Sequence[Pi2Learner], sizes: Sequence[int], separate: bool
                  ) -> np.ndarray:
    """:func:`rollout_seeds` of every learner, then their :func:`nominal_seed` s, at once."""
    ents, keys = [], []
    for lr, n in zip(learners, sizes):
        ents += [lr.config.seed] * n
        keys += [(lr.update_index, r, 1) for r in range(n)]
    if separate:
        ents += [lr.config.seed for lr in learners]
        keys += [(lr.update_index, 2**20, 1) for lr in learners]
    if not keys:
        return np.zeros(0, dtype=np.int64)
    return spawn_states(np.array(ents, dtype=object), keys)[:, 0].astype(np.int64)


def _update_situations(schedule: Any, learners: Sequence[Pi2Learner], sizes: Sequence[int],
                       separate: bool) -> np.ndarray:
    """(N, k) situations of the batch: learner i's rows (and its noiseless rollout) in the
    situations of its seed and update."""
    rows = [schedule.rows(lr.config.seed, lr.update_index, n) for lr, n in zip(learners, sizes)]
    if separate:
        rows += [schedule.rows(lr.config.seed, lr.update_index, 1) for lr in learners]
    return np.concatenate(rows)


def rollout_seeds(learner: Pi2Learner, n: int) -> np.ndarray:
    """Integer seeds of the rollouts of the learner's current update (stochastic scenes).

    Derived from ``SeedSequence(seed, spawn_key=(u, r, 1))``: independent of the noise
    streams, of the worker count and of how the run is split into sittings.
    """
    u = learner.update_index
    keys = np.array([(u, r, 1) for r in range(n)], dtype=np.int64).reshape(n, 3)
    return spawn_states(learner.config.seed, keys)[:, 0].astype(np.int64)


def nominal_seed(learner: Pi2Learner) -> int:
    """Seed of the noiseless evaluation rollout of the current update."""
    u = learner.update_index
    return int(spawn_states(learner.config.seed, [(u, 2**20, 1)])[0, 0])
