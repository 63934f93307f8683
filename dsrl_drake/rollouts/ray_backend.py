"""Rollouts on Ray: one actor per worker, each building the backend once.

The same chunking, retry and reassembly as
:class:`~dsrl_drake.rollouts.parallel.ProcessPoolBackend` (both are a
:class:`~dsrl_drake.rollouts.chunked.ChunkedBackend`), so the results are
identical for the same thetas and seeds. Ray is optional
(``pip install "dsrl-drake[ray]"``) and imported only when a
:class:`RayBackend` is made.

Each actor holds a :class:`~dsrl_drake.rollouts.worker.WorkerBackend`; the
driver keeps at most one task in flight per actor, so an actor that dies
(``RayActorError``) can be blamed on exactly the rollouts it was running. A dead
actor is replaced by a fresh one (which rebuilds the backend). On a cluster,
every node needs ``dsrl_drake`` (and Drake) importable by the actors' Python --
install the package on the nodes or pass a ``runtime_env`` through
``init_kwargs``. Code outside the package (e.g. a test's backend factory) is
found through ``sys_path``: folders each actor puts on its ``sys.path`` before
building the backend (name such a factory by a ``"module:function"`` string, so
the spec unpickles before the path is set).
"""

from __future__ import annotations

import os
import sys
from collections import deque
from collections.abc import Sequence
from typing import Any

import numpy as np

from dsrl_drake.core.checks import check_int
from dsrl_drake.learning.costs import TrajectoryBatch
from dsrl_drake.rollouts.chunked import ChunkedBackend, Outcome, RolloutStats
from dsrl_drake.rollouts.spec import BackendSpec
from dsrl_drake.rollouts.worker import ChunkResult, WorkerBackend

__all__ = ["RayBackend", "import_ray"]

INSTALL_HINT = 'RayBackend needs Ray: pip install "dsrl-drake[ray]" (or pip install "ray[default]")'
#: Object store of a local Ray instance started by :class:`RayBackend` (bytes): rollouts
#: return small arrays, so Ray's default (30 % of RAM) is far more than needed.
LOCAL_OBJECT_STORE_BYTES = 128 * 1024 ** 2


def import_ray():
    """Import Ray, or raise an ImportError that says how to install it."""
    try:
        import ray
    except ImportError as exc:
        raise ImportError(INSTALL_HINT) from exc
    return ray


class _RayWorker:
    """The actor body: a :class:`WorkerBackend` built once in the actor's process."""

    def __init__(self, spec: BackendSpec, sys_path: Sequence[str] = ()) -> None:
        for p in reversed(list(sys_path)):
            if p not in sys.path:
                sys.path.insert(0, p)
        self.worker = WorkerBackend(spec)

    def info(self) -> dict[str, Any]:
        return self.worker.info()

    def run_chunk(self, indices, thetas, seeds, situations=None) -> ChunkResult:
        return self.worker.run_chunk(np.asarray(indices), np.asarray(thetas),
                                     None if seeds is None else np.asarray(seeds),
                                     None if situations is None else np.asarray(situations))

    def template(self) -> TrajectoryBatch:
        return self.worker.template()


class RayBackend(ChunkedBackend):
    """Rollouts on Ray actors (a local instance or a cluster).

    Parameters
    ----------
    spec : BackendSpec
        How each actor builds its backend.
    address : str, optional
        None: use the Ray instance this process is already connected to, or
        start a local one (``num_cpus = os.cpu_count()``, or more if
        ``n_workers * cpus_per_worker`` needs it; no dashboard; a
        :data:`LOCAL_OBJECT_STORE_BYTES` object store). ``"auto"``,
        ``"ray://host:10001"`` or ``"host:6379"``: join that cluster.
    n_workers : int, optional
        Actors; default: the Ray instance's CPUs divided by ``cpus_per_worker``
        (``os.cpu_count()`` for a local instance this backend starts).
    chunk : int, optional
        Rollouts per task (default: two tasks per worker); results do not depend on it.
    cpus_per_worker : float
        Ray CPUs each actor reserves (default 1: one simulation per core; a
        fraction lets several backends share a small instance, as the tests do).
    init_kwargs : dict, optional
        Extra ``ray.init`` arguments (e.g. ``runtime_env``, ``object_store_memory``).
    sys_path : sequence of str
        Folders each actor prepends to its ``sys.path`` before building the backend
        (module docstring).

    Notes
    -----
    :meth:`close` kills the actors and, if this backend started Ray, shuts it
    down. Failure semantics and :attr:`stats` are those of
    :class:`~dsrl_drake.rollouts.chunked.ChunkedBackend`.
    """

    def __init__(self, spec: BackendSpec, address: str | None = None,
                 n_workers: int | None = None, chunk: int | None = None, *,
                 cpus_per_worker: float = 1.0, init_kwargs: dict[str, Any] | None = None,
                 sys_path: Sequence[str | os.PathLike] = ()) -> None:
        ray = import_ray()
        if not isinstance(spec, BackendSpec):
            raise TypeError(f"spec must be a BackendSpec, got {type(spec).__name__}")
        if n_workers is not None:
            n_workers = check_int("n_workers", n_workers, minimum=1)
        if not cpus_per_worker > 0:
            raise ValueError(f"cpus_per_worker must be > 0, got {cpus_per_worker}")
        self._ray = ray
        self._owns_ray = False
        if not ray.is_initialized():
            kw: dict[str, Any] = dict(include_dashboard=False)
            if address is None:  # a local instance sized to the machine
                n_local = n_workers if n_workers is not None else 1
                kw.update(num_cpus=max(os.cpu_count() or 1,
                                       int(np.ceil(n_local * cpus_per_worker))),
                          object_store_memory=LOCAL_OBJECT_STORE_BYTES)
            kw.update(init_kwargs or {})
            ray.init(address=address, **kw)
            self._owns_ray = True
        if n_workers is None:
            cpus = float(ray.cluster_resources().get("CPU", 1.0))
            n_workers = max(1, int(cpus // cpus_per_worker))
        super().__init__(spec, n_workers, chunk)
        self.address = address
        self.cpus_per_worker = float(cpus_per_worker)
        self.sys_path = tuple(os.fspath(p) for p in sys_path)
        self._actor_cls = ray.remote(num_cpus=self.cpus_per_worker, max_restarts=0)(_RayWorker)
        self._spec_ref = None
        self._actors: list[Any] = []

    # --------------------------------------------------------------- actors
    def _new_actor(self):
        if self._spec_ref is None:
            self._spec_ref = self._ray.put(self.spec)
        return self._actor_cls.remote(self._spec_ref, self.sys_path)

    def _ensure_actors(self) -> list[Any]:
        if self._closed:
            raise RuntimeError("RayBackend is closed")
        while len(self._actors) < self.n_workers:
            self._actors.append(self._new_actor())
        return self._actors

    def start(self) -> list[dict[str, Any]]:
        """Create every actor now (each builds its backend); return their infos."""
        actors = self._ensure_actors()
        return self._accept_infos(self._ray.get([a.info.remote() for a in actors]),
                                  workers="Ray actors")

    def _info(self) -> dict[str, Any]:
        return self._ray.get(self._ensure_actors()[0].info.remote())

    def _template(self) -> TrajectoryBatch:
        try:
            return self._ray.get(self._ensure_actors()[0].template.remote())
        except self._ray.exceptions.RayError as exc:
            raise RuntimeError("every rollout failed and no actor could describe the "
                               "backend's output shapes") from exc

    def _execute(self, tasks, thetas, seeds, situations, stats: RolloutStats, *,
                 serial=False):
        # One task in flight per actor, so a death is always attributable to its task
        # (``serial`` needs nothing more here).
        ray = self._ray
        actors = self._ensure_actors()
        outcomes: list[Outcome | None] = [None] * len(tasks)
        pending = deque(range(len(tasks)))
        idle = deque(range(len(actors)))
        inflight: dict[Any, tuple[int, int]] = {}
        while pending or inflight:
            while pending and idle:
                a, i = idle.popleft(), pending.popleft()
                idx = tasks[i]
                ref = actors[a].run_chunk.remote(
                    idx, thetas[idx], None if seeds is None else seeds[idx],
                    None if situations is None else situations[idx])
                inflight[ref] = (i, a)
                stats.chunks += 1
            (ref,), _ = ray.wait(list(inflight), num_returns=1)
            i, a = inflight.pop(ref)
            try:
                res: ChunkResult = ray.get(ref)
            except ray.exceptions.RayActorError as exc:
                stats.worker_deaths += 1
                stats.note(f"Ray actor died running rollouts {tasks[i].tolist()}: {exc}")
                outcomes[i] = Outcome("lost", message=str(exc), attributable=True)
                try:
                    ray.kill(actors[a])
                except Exception:  # already gone
                    pass
                actors[a] = self._new_actor()
                stats.restarts += 1
            except ray.exceptions.RayError as exc:  # e.g. a result that would not pickle
                stats.errors += 1
                stats.note(f"rollouts {tasks[i].tolist()}: {exc}")
                outcomes[i] = Outcome("error", message=str(exc))
            else:
                if res.error is not None:
                    if not res.build_failed:
                        stats.errors += 1
                        stats.note(f"rollouts {res.indices.tolist()} (pid {res.pid}):\n"
                                   f"{res.error}")
                    outcomes[i] = Outcome("error", result=res, message=res.error)
                else:
                    outcomes[i] = Outcome("ok", result=res)
            idle.append(a)
        return outcomes

    def close(self) -> None:
        """Kill the actors; shut Ray down if this backend started it (idempotent)."""
        if self._closed:
            return
        for actor in self._actors:
            try:
                self._ray.kill(actor)
            except Exception:  # pragma: no cover - already dead
                pass
        self._actors = []
        self._spec_ref = None
        if self._owns_ray and self._ray.is_initialized():
            self._ray.shutdown()
        self._owns_ray = False
        super().close()
