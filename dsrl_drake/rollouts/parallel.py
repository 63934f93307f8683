"""Parallel rollouts on a local process pool: each worker builds its backend once.

The pieces shared with :class:`~dsrl_drake.rollouts.ray_backend.RayBackend` live in
:mod:`dsrl_drake.rollouts.spec` (:class:`BackendSpec`), :mod:`dsrl_drake.rollouts.worker`
(:class:`WorkerBackend`, :class:`ChunkResult`) and :mod:`dsrl_drake.rollouts.chunked`
(:class:`ChunkedBackend`: chunking, the retry policy, reassembly; :class:`RolloutStats`);
they are re-exported here. Per run, only thetas, seeds, situations and rollout
indices go out and :class:`~dsrl_drake.learning.costs.TrajectoryBatch` pieces come
back; results are bit-identical to the in-process backend.

Start method
------------
Workers are started with ``"spawn"`` (default) or ``"forkserver"``, never
``"fork"``: forking a process that has loaded Drake (its threads, its
LCM/Meshcat sockets, its static state) is unsafe. ``spawn`` costs one Python +
pydrake import per worker (~0.5-1 s), paid once per pool. As with any
``spawn`` pool, a script that creates one must guard its entry point with
``if __name__ == "__main__":``. Spawned workers inherit the parent's ``sys.path``,
so a factory importable in the parent is importable in the workers.

Parent death
------------
A worker ends itself (``os._exit``) as soon as the process that created the pool
dies, even by SIGKILL: a daemon thread started first thing in the worker waits on
the :func:`multiprocessing.parent_process` sentinel (a pipe the parent holds open).
The resource tracker and, with ``"forkserver"``, the fork server then exit too
(they live until the last holder of their pipe is gone, the workers included).
Without it an orphaned pool (~160 MB per Drake worker) waited forever. It watches
the parent *process*, not the thread that started the worker
(``PR_SET_PDEATHSIG`` would kill healthy workers when a submitting thread exits).

Native allocator
----------------
With ``preload="auto"`` (default) and ``"spawn"``, the workers start with jemalloc
in ``LD_PRELOAD`` (Debian/Ubuntu: ``apt-get install -y libjemalloc2``): Drake's
contact step spends much of its time in ``malloc``/``free``; a 15 s digging rollout
needs 1.17x less CPU with it (median of 6 side-by-side pairs, 1.14-1.28x; 1.28x
alone in issue 12), with bit-identical results (a test checks the trajectories and
costs with and without). Only the workers get it: the variable is
put on their command line, not in this process's environment, and each worker
restores its own ``LD_PRELOAD`` first thing, so no other subprocess inherits it.
``preload=None`` (or ``DSRL_PRELOAD=none``) turns it off, a path or ``"tcmalloc"``
picks another library. When the library is absent (or with ``"forkserver"``, whose
workers fork from one shared server) the workers use the default allocator and
:attr:`ProcessPoolBackend.preload_note` says why (also in :attr:`stats` messages
and the infos of :meth:`ProcessPoolBackend.start`, whose ``allocator`` entry is
the library each worker has mapped). In-process rollouts: start the process with
``LD_PRELOAD`` (see :mod:`dsrl_drake.rollouts._preload`).
"""

from __future__ import annotations

import multiprocessing as mp
import os
import time
import traceback
from collections import deque
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from typing import Any

import numpy as np

from dsrl_drake.learning.costs import TrajectoryBatch
from dsrl_drake.rollouts._parent_watch import exit_with_parent
from dsrl_drake.rollouts._preload import (
    PreloadSpawnContext,
    find_allocator,
    loaded_allocator,
    resolve_preload,
)
from dsrl_drake.rollouts.chunked import ChunkedBackend, Outcome, RolloutStats
from dsrl_drake.rollouts.spec import BackendSpec
from dsrl_drake.rollouts.worker import ChunkResult, WorkerBackend

__all__ = [
    "START_METHODS",
    "BackendSpec",
    "ChunkResult",
    "ChunkedBackend",
    "ProcessPoolBackend",
    "RolloutStats",
    "WorkerBackend",
    "find_allocator",
    "loaded_allocator",
    "resolve_preload",
]

#: Start methods a pool may use (never "fork": Drake is not fork-safe).
START_METHODS = ("spawn", "forkserver")


# ---------------------------------------------------- process-pool worker globals
_WORKER: WorkerBackend | None = None


def _pool_init(spec: BackendSpec) -> None:
    """Process-pool initializer: end with the parent; build the backend once (a global)."""
    global _WORKER
    exit_with_parent()  # first: a worker orphaned while importing pydrake ends too
    _WORKER = WorkerBackend(spec)


def _pool_run_chunk(indices: np.ndarray, thetas: np.ndarray, seeds: np.ndarray | None,
                    situations: np.ndarray | None = None) -> ChunkResult:
    if _WORKER is None:  # pragma: no cover - the initializer always runs first
        raise RuntimeError("worker not initialized")
    return _WORKER.run_chunk(indices, thetas, seeds, situations)


def _pool_info() -> dict[str, Any]:
    if _WORKER is None:  # pragma: no cover
        raise RuntimeError("worker not initialized")
    info = _WORKER.info()
    info["allocator"] = loaded_allocator()
    time.sleep(0.05)  # keeps this worker busy so concurrent info calls reach others
    return info


def _pool_template() -> TrajectoryBatch:
    if _WORKER is None:  # pragma: no cover
        raise RuntimeError("worker not initialized")
    return _WORKER.template()



# ================================================================== process pool
class ProcessPoolBackend(ChunkedBackend):
    """Rollouts on a local process pool; each worker builds the backend once.

    Parameters
    ----------
    spec : BackendSpec
        How each worker builds its backend (e.g. ``backend.worker_spec()``).
    n_workers : int, optional
        Worker processes; default ``os.cpu_count()``.
    chunk : int, optional
        Rollouts per task (default: two tasks per worker). Results do not depend on it.
    start_method : {"spawn", "forkserver"}
        Never ``"fork"`` (Drake is not fork-safe). See the module docstring.
    preload : str, path or None
        Native allocator preloaded into the workers (``"spawn"`` only): ``"auto"``
        (default: ``$DSRL_PRELOAD`` if set, else jemalloc if installed), ``None``
        (none), ``"jemalloc"``, ``"tcmalloc"`` or a library path. See "Native
        allocator" in the module docstring; :attr:`preload` is the library used
        (None: the default allocator) and :attr:`preload_note` why it is missing.

    Notes
    -----
    Workers start lazily on the first :meth:`run` (or :meth:`start`) and live
    until :meth:`close` (also on ``with`` exit), or until this process dies: they
    then exit within moments, with the resource tracker and the fork server (see
    "Parent death" in the module docstring). A worker death breaks the pool; the
    next task starts a fresh one. Use :attr:`stats` for failure counts.

    Examples
    --------
    >>> with ProcessPoolBackend(backend.worker_spec(), 2) as pool:  # doctest: +SKIP
    ...     tb = pool.run(thetas, seeds)
    """

    def __init__(self, spec: BackendSpec, n_workers: int | None = None,
                 chunk: int | None = None, *, start_method: str = "spawn",
                 preload: str | os.PathLike | None = "auto") -> None:
        super().__init__(spec, (os.cpu_count() or 1) if n_workers is None else n_workers, chunk)
        if start_method not in START_METHODS:
            raise ValueError(f"start_method must be one of {START_METHODS} (fork is unsafe "
                             f"with Drake), got {start_method!r}")
        self.start_method = start_method
        lib, note = resolve_preload(preload)
        if lib is not None and start_method != "spawn":
            lib, note = None, (f"preload: {lib} needs start_method='spawn' ({start_method} "
                               "workers fork from one shared server); default allocator")
        #: The library preloaded into the workers (None: the default allocator).
        self.preload: str | None = lib
        #: Why a requested preload is not used ("" when it is, or when none was asked).
        self.preload_note: str = note
        if note:
            self.stats.note(note)
        self._pool: ProcessPoolExecutor | None = None
        self._broken = False  # the last pool died: the next one is a restart
        self._started_pids: set[int] = set()

    # ----------------------------------------------------------------- the pool
    def _ensure_pool(self, stats: RolloutStats | None = None) -> ProcessPoolExecutor:
        if self._closed:
            raise RuntimeError("ProcessPoolBackend is closed")
        if self._pool is None:
            if self._broken and stats is not None:
                stats.restarts += 1
            self._broken = False
            ctx = (PreloadSpawnContext(self.preload) if self.preload is not None
                   else mp.get_context(self.start_method))
            self._pool = ProcessPoolExecutor(
                max_workers=self.n_workers, mp_context=ctx,
                initializer=_pool_init, initargs=(self.spec,))
        return self._pool

    def _discard_pool(self) -> None:
        self.worker_pids  # noqa: B018 - records them
        pool, self._pool = self._pool, None
        if pool is not None:
            pool.shutdown(wait=True, cancel_futures=True)

    def start(self) -> list[dict[str, Any]]:
        """Start every worker now (each builds its backend); return their infos.

        Optional: :meth:`run` starts the pool lazily. Useful to keep the start-up
        cost out of a timing, or to surface a build error early.
        """
        pool = self._ensure_pool()
        futs = [pool.submit(_pool_info) for _ in range(self.n_workers)]
        infos = self._accept_infos([f.result() for f in futs])
        for info in infos:
            info["preload_note"] = self.preload_note
        return infos

    @property
    def worker_pids(self) -> list[int]:
        """Process ids of the current workers (empty before start / after close)."""
        procs = getattr(self._pool, "_processes", None) or {}
        pids = sorted(int(p) for p in procs)
        self._started_pids.update(pids)
        return pids

    @property
    def started_pids(self) -> list[int]:
        """Process ids of every worker this backend has started (dead ones too)."""
        self.worker_pids  # noqa: B018 - records the current ones
        return sorted(self._started_pids)

    def _info(self) -> dict[str, Any]:
        return self._ensure_pool().submit(_pool_info).result()

    def _template(self) -> TrajectoryBatch:
        try:
            return self._ensure_pool().submit(_pool_template).result()
        except BrokenProcessPool as exc:
            self._discard_pool()
            raise RuntimeError("every rollout failed and no worker could describe the "
                               "backend's output shapes") from exc

    def _execute(self, tasks, thetas, seeds, situations, stats, *, serial=False):
        outcomes: list[Outcome | None] = [None] * len(tasks)

        def submit(pool, i):
            idx = tasks[i]
            return pool.submit(_pool_run_chunk, idx, thetas[idx],
                               None if seeds is None else seeds[idx],
                               None if situations is None else situations[idx])

        def settle(i, fut: Future, n_lost_peers: int) -> None:
            try:
                res: ChunkResult = fut.result()
            except BrokenProcessPool as exc:
                outcomes[i] = Outcome("lost", message=str(exc),
                                       attributable=n_lost_peers <= 1)
                return
            except Exception:  # e.g. an unpicklable result
                stats.errors += 1
                msg = traceback.format_exc()
                stats.note(msg)
                outcomes[i] = Outcome("error", message=msg)
                return
            if res.error is not None:
                if not res.build_failed:
                    stats.errors += 1
                    stats.note(f"rollouts {res.indices.tolist()} (pid {res.pid}):\n{res.error}")
                outcomes[i] = Outcome("error", result=res, message=res.error)
            else:
                outcomes[i] = Outcome("ok", result=res)

        # At most n_workers tasks in flight (1 if serial): a worker death breaks the
        # pool and fails every unfinished future, so this bounds what one death loses
        # (and makes it attributable when serial).
        limit = 1 if serial else self.n_workers
        pending = deque(range(len(tasks)))
        inflight: dict[Future, int] = {}
        while pending or inflight:
            pool = self._ensure_pool(stats)
            broken = False
            while pending and len(inflight) < limit:
                i = pending.popleft()
                try:
                    inflight[submit(pool, i)] = i
                except BrokenProcessPool:
                    pending.appendleft(i)
                    broken = True
                    break
                stats.chunks += 1
            self.worker_pids  # noqa: B018 - records the workers the submits started
            done, _ = wait(list(inflight), return_when=FIRST_COMPLETED)
            if broken or any(isinstance(f.exception(), BrokenProcessPool) for f in done):
                wait(list(inflight))  # a broken pool fails every unfinished future
                done = set(inflight)
                broken = True
            lost = [f for f in done if isinstance(f.exception(), BrokenProcessPool)]
            lost_rollouts = sorted(int(r) for f in lost for r in tasks[inflight[f]])
            for f in done:
                i = inflight.pop(f)
                settle(i, f, len(lost))
                self._chunk_done(len(tasks[i]))
            if broken:
                stats.worker_deaths += 1
                stats.note(f"a worker died; rollouts lost: {lost_rollouts}")
                self._discard_pool()
                self._broken = True
        return outcomes

    def close(self) -> None:
        """Shut the pool down and join its workers (idempotent)."""
        self._discard_pool()
        super().close()

    def __del__(self) -> None:  # best effort; prefer close() / with
        try:
            if getattr(self, "_pool", None) is not None:
                self._pool.shutdown(wait=False, cancel_futures=True)
        except Exception:  # pragma: no cover
            pass

