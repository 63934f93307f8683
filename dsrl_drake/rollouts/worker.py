"""The worker side of the parallel backends: a backend built once, run per chunk.

:class:`WorkerBackend` lives in each pool process or Ray actor; it builds its
backend from a :class:`~dsrl_drake.rollouts.spec.BackendSpec` once and answers
chunks of rollouts with a :class:`ChunkResult`. :func:`nan_batch` and
:func:`batch_arrays` are shared with the parent's reassembly
(:class:`~dsrl_drake.rollouts.chunked.ChunkedBackend`).
"""

from __future__ import annotations

import os
import time
import traceback
from dataclasses import dataclass
from typing import Any

import numpy as np

from dsrl_drake.learning.costs import TrajectoryBatch
from dsrl_drake.rollouts.base import RolloutBackend
from dsrl_drake.rollouts.spec import BackendSpec

__all__ = ["ChunkResult", "WorkerBackend", "batch_arrays", "nan_batch"]


@dataclass
class ChunkResult:
    """What a worker sends back for one chunk of rollouts.

    Attributes
    ----------
    indices : int array (n,)
        Rollout indices of the chunk (into the run's thetas).
    batch : TrajectoryBatch or None
        The chunk's trajectories (leading axis n), None if the chunk raised.
    error : str or None
        Traceback of an exception raised by the backend's ``run``.
    build_failed : bool
        The worker could not build its backend (a configuration error: raised
        in the parent, never treated as a rollout failure).
    pid : int
        Worker process id.
    seconds : float
        Wall time of the chunk in the worker.
    """

    indices: np.ndarray
    batch: TrajectoryBatch | None = None
    error: str | None = None
    build_failed: bool = False
    pid: int = 0
    seconds: float = 0.0


def _nan_like(a: np.ndarray) -> np.ndarray:
    if np.issubdtype(a.dtype, np.floating) or np.issubdtype(a.dtype, np.complexfloating):
        return np.full_like(a, np.nan)
    return np.zeros_like(a)


def batch_arrays(tb: TrajectoryBatch) -> dict[str, np.ndarray | None]:
    """Every per-rollout array of a batch (leading axis = rollouts)."""
    out: dict[str, np.ndarray | None] = {
        "x": tb.x, "policy_states": tb.policy_states, "stiffness": tb.stiffness,
        "velocities": tb.velocities}
    out.update({f"extras.{k}": np.asarray(v) for k, v in tb.extras.items()})
    return out


class WorkerBackend:
    """The backend as it lives inside a worker: built once from a spec, run per chunk.

    Shared by :class:`~dsrl_drake.rollouts.parallel.ProcessPoolBackend` (one per
    worker process, in a module global) and
    :class:`~dsrl_drake.rollouts.ray_backend.RayBackend` (one per actor). A build
    error is kept and reported with every chunk, so the parent raises it instead of
    retrying.

    Parameters
    ----------
    spec : BackendSpec
    """

    def __init__(self, spec: BackendSpec) -> None:
        self.spec = spec
        self.backend: RolloutBackend | None = None
        self.build_error: str | None = None
        self.build_seconds = 0.0
        t0 = time.perf_counter()
        try:
            self.backend = spec.build()
        except Exception:  # reported to the parent with every chunk
            self.build_error = traceback.format_exc()
        self.build_seconds = time.perf_counter() - t0

    def info(self) -> dict[str, Any]:
        """``n_params``, ``pid``, ``build_seconds`` and ``build_error`` of this worker."""
        n = None if self.backend is None else int(self.backend.n_params)
        return dict(n_params=n, pid=os.getpid(), build_seconds=self.build_seconds,
                    build_error=self.build_error)

    def run_chunk(self, indices: np.ndarray, thetas: np.ndarray, seeds: np.ndarray | None,
                  situations: np.ndarray | None = None) -> ChunkResult:
        """Run the rollouts ``indices`` (thetas/seeds/situations already sliced to them).

        A non-finite ``x`` marks its rollout failed; an exception is returned as
        ``error`` (the parent retries the chunk's rollouts one by one).
        """
        res = ChunkResult(indices=np.asarray(indices), pid=os.getpid())
        if self.backend is None:
            res.error, res.build_failed = self.build_error, True
            return res
        t0 = time.perf_counter()
        try:
            if situations is None:
                tb = self.backend.run(thetas, seeds)
            else:
                tb = self.backend.run(thetas, seeds, situations)
            n = len(res.indices)
            if tb.batch_shape[:1] != (n,) or len(tb.batch_shape) != 1:
                raise ValueError(f"backend returned batch shape {tb.batch_shape} for {n} "
                                 "rollouts; parallel backends need (n_rollouts,)")
            failed = np.zeros(n, bool) if tb.failed is None else np.asarray(tb.failed, bool)
            finite = np.all(np.isfinite(tb.x.reshape(n, -1)), axis=1)
            tb.failed = failed | ~finite
            res.batch = tb
        except Exception:
            res.error = traceback.format_exc()
        res.seconds = time.perf_counter() - t0
        return res

    def template(self) -> TrajectoryBatch:
        """A one-rollout, NaN-filled, failed batch with this backend's shapes.

        Used to fill rollouts that never produced a result. Obtained by running
        a NaN theta (every backend reports it failed without simulating).
        """
        if self.backend is None:
            raise RuntimeError(f"backend not built:\n{self.build_error}")
        tb = self.backend.run(np.full((1, int(self.backend.n_params)), np.nan), None)
        return nan_batch(tb)


def nan_batch(tb: TrajectoryBatch) -> TrajectoryBatch:
    """A copy of ``tb`` with every float array NaN and every rollout failed."""
    ps = tb.policy_states
    return TrajectoryBatch(
        x=_nan_like(tb.x), dt=tb.dt, policy_states=None if ps is None else _nan_like(ps),
        stiffness=None if tb.stiffness is None else _nan_like(tb.stiffness),
        velocities=None if tb.velocities is None else _nan_like(tb.velocities),
        extras={k: _nan_like(np.asarray(v)) for k, v in tb.extras.items()},
        failed=np.ones(tb.x.shape[0], bool))

