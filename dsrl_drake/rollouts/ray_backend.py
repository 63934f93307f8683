"""Rollouts on Ray: one actor per worker, each building the backend once.

The same chunking, retry and reassembly as
:class:`~dsrl_drake.rollouts.parallel.ProcessPoolBackend` (both are a
:class:`~dsrl_drake.rollouts.chunked.ChunkedBackend`), so the results are
identical for the same thetas and seeds. Ray is optional
(``pip install "dsrl-drake[ray]"``) and imported only when a
:class:`RayBackend` is made.

Each actor holds a :class:`~dsrl_drake.rollouts.worker.WorkerBackend`; the
driver keeps at most one task in flight per actor, so an actor that dies
(``RayActorError``, e.g. its node was lost) can be blamed on exactly the rollouts
it was running, which are retried on the others. A dead actor is replaced by a
fresh one (which rebuilds the backend); an actor gets tasks only once it is up, so
a replacement that cannot be placed (a lost node took the CPUs it needs) never
holds up a run: the remaining actors do the work, and only when no actor is up
for ``start_timeout`` seconds does a run raise. On a cluster,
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
from dsrl_drake.rollouts._preload import loaded_allocator, resolve_preload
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
        import ray

        return {**self.worker.info(), "node_id": ray.get_runtime_context().get_node_id(),
                "allocator": loaded_allocator()}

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
        :data:`LOCAL_OBJECT_STORE_BYTES` object store), never joining a cluster
        that happens to run on this machine. ``"auto"``, ``"ray://host:10001"``
        or ``"host:6379"``: join that cluster.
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
    preload : str, path or None
        Native allocator preloaded into the actors, as for the process pool
        (:func:`~dsrl_drake.rollouts.parallel.resolve_preload`): ``"auto"`` (default)
        jemalloc when this machine has it (``DSRL_PRELOAD`` overrides) for a Ray
        instance this backend starts here (``address=None`` or ``"local"``, Ray not yet
        initialized), nothing when joining an existing instance or a cluster; ``None``
        off.
        It goes in the actors' ``runtime_env`` (``env_vars: LD_PRELOAD``), merged
        with a job-level ``runtime_env``; on a cluster the library must exist at
        the same path on every node (else the dynamic loader ignores it with a
        warning). :attr:`preload` is the library asked for, ``actor_infos[i]
        ["allocator"]`` what each actor has mapped.
    start_timeout : float or None
        Seconds a run (or :meth:`start`) waits for an actor to be placed and built
        while no actor is up to take rollouts (the cluster lacks the CPUs, every
        node is lost, ...) before it raises ``RuntimeError``; None waits for ever.
        Actors still waiting to be placed while others work never make a run wait.

    Notes
    -----
    :meth:`close` kills the actors and, if this backend started Ray (or joined
    the cluster of ``address``), disconnects. Failure semantics and :attr:`stats`
    are those of :class:`~dsrl_drake.rollouts.chunked.ChunkedBackend`. An actor
    that dies before it is up counts in ``worker_deaths``; it is replaced at the
    next run, or at once if no actor is left (once per worker and run: if those die
    too, the run raises ``RuntimeError``).
    """

    def __init__(self, spec: BackendSpec, address: str | None = None,
                 n_workers: int | None = None, chunk: int | None = None, *,
                 cpus_per_worker: float = 1.0, init_kwargs: dict[str, Any] | None = None,
                 sys_path: Sequence[str | os.PathLike] = (),
                 start_timeout: float | None = 600.0,
                 preload: str | os.PathLike | None = "auto") -> None:
        ray = import_ray()
        if not isinstance(spec, BackendSpec):
            raise TypeError(f"spec must be a BackendSpec, got {type(spec).__name__}")
        if n_workers is not None:
            n_workers = check_int("n_workers", n_workers, minimum=1)
        if not cpus_per_worker > 0:
            raise ValueError(f"cpus_per_worker must be > 0, got {cpus_per_worker}")
        if start_timeout is not None and not start_timeout > 0:
            raise ValueError(f"start_timeout must be > 0 or None, got {start_timeout}")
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
            # "local": a new instance even if a cluster on this machine left its address
            # in Ray's temp folder (ray.init(address=None) would join that one)
            ray.init(address="local" if address is None else address, **kw)
            self._owns_ray = True
        if n_workers is None:
            cpus = float(ray.cluster_resources().get("CPU", 1.0))
            n_workers = max(1, int(cpus // cpus_per_worker))
        super().__init__(spec, n_workers, chunk)
        self.address = address
        self.cpus_per_worker = float(cpus_per_worker)
        self.sys_path = tuple(os.fspath(p) for p in sys_path)
        self.start_timeout = None if start_timeout is None else float(start_timeout)
        local = self._owns_ray and address in (None, "local")
        if not local and isinstance(preload, str) and preload.strip() == "auto":
            # joining a cluster: the library would have to exist on every node
            lib, note = None, ("preload: 'auto' preloads into a Ray instance this backend "
                               "starts on this machine only; pass preload='jemalloc' (or a "
                               "path present on every node) to preload on a cluster")
        else:
            lib, note = resolve_preload(preload)
        #: The library preloaded into the actors (None: the default allocator).
        self.preload: str | None = lib
        #: Why a requested preload is not used ("" when it is, or when none was asked).
        self.preload_note: str = note
        options: dict[str, Any] = dict(num_cpus=self.cpus_per_worker, max_restarts=0)
        if lib is not None:
            options["runtime_env"] = {"env_vars": {"LD_PRELOAD": lib}}
        self._actor_cls = ray.remote(**options)(_RayWorker)
        self._spec_ref = None
        # one slot per worker: its actor (None: none, e.g. it died while starting), its
        # info once it is up; _starting maps the info calls of actors not yet up to slots
        self._actors: list[Any] = []
        self._infos: list[dict[str, Any] | None] = []
        self._starting: dict[Any, int] = {}

    # --------------------------------------------------------------- actors
    @property
    def actor_infos(self) -> list[dict[str, Any] | None]:
        """Per worker slot, the info of its actor if it is up (``node_id``, ``pid``, ...)."""
        return list(self._infos)

    def _ensure_actors(self) -> int:
        """Start an actor in every empty slot (they come up in :meth:`_settle`); how many."""
        if self._closed:
            raise RuntimeError("RayBackend is closed")
        while len(self._actors) < self.n_workers:
            self._actors.append(None)
            self._infos.append(None)
        empty = [a for a, actor in enumerate(self._actors) if actor is None]
        for a in empty:
            self._start_actor(a)
        return len(empty)

    def _start_actor(self, a: int) -> None:
        if self._spec_ref is None:
            self._spec_ref = self._ray.put(self.spec)
        actor = self._actor_cls.remote(self._spec_ref, self.sys_path)
        self._actors[a], self._infos[a] = actor, None
        self._starting[actor.info.remote()] = a

    def _drop_actor(self, a: int) -> None:
        try:
            self._ray.kill(self._actors[a])
        except Exception:  # already gone (or its node is)
            pass
        self._actors[a], self._infos[a] = None, None
        for ref in [r for r, s in self._starting.items() if s == a]:
            del self._starting[ref]

    def _settle(self, ref, stats: RolloutStats) -> int | None:
        """A starting actor answered ``ref``: mark it up (its slot) or drop it (None)."""
        a = self._starting.pop(ref)
        try:
            info = self._ray.get(ref)
        except self._ray.exceptions.RayError as exc:
            stats.worker_deaths += 1
            stats.note(f"Ray actor died while starting: {exc}")
            self._drop_actor(a)
            return None
        self._infos[a] = info
        return a

    def _await_actor(self, stats: RolloutStats) -> int | None:
        """Wait (``start_timeout``) for a starting actor; its slot, or None if it died."""
        if not self._starting:
            raise RuntimeError("no Ray actor is left to run rollouts (each died while "
                               "starting); last messages:\n" + "\n".join(stats.messages[-3:]))
        done, _ = self._ray.wait(list(self._starting), num_returns=1,
                                 timeout=self.start_timeout)
        if not done:
            raise RuntimeError(self._placement_message())
        return self._settle(done[0], stats)

    def _placement_message(self) -> str:
        ray = self._ray
        try:
            total = ray.cluster_resources().get("CPU", 0.0)
            free = ray.available_resources().get("CPU", 0.0)
            where = f"the cluster has {total:g} CPUs, {free:g} free"
        except Exception:  # pragma: no cover - the cluster itself is unreachable
            where = "the cluster did not answer"
        return (f"no Ray actor came up within {self.start_timeout:g} s "
                f"({len(self._starting)} waiting to be placed, each needs "
                f"{self.cpus_per_worker:g} CPUs; {where})")

    def _ready_slot(self) -> int:
        """A slot whose actor is up, waiting for one if none is."""
        self._ensure_actors()
        while True:
            for a, info in enumerate(self._infos):
                if info is not None:
                    return a
            self._await_actor(self.stats)

    def start(self) -> list[dict[str, Any]]:
        """Create every actor now and wait until each has built its backend.

        Returns their infos; raises ``RuntimeError`` if an actor dies while starting,
        or is not up within ``start_timeout`` seconds (e.g. the cluster lacks the CPUs).
        """
        self._ensure_actors()
        while self._starting:
            if self._await_actor(self.stats) is None:
                raise RuntimeError("a Ray actor died while starting: "
                                   f"{self.stats.messages[-1]}")
        return self._accept_infos(list(self._infos), workers="Ray actors")

    def _info(self) -> dict[str, Any]:
        return self._infos[self._ready_slot()]

    def _template(self) -> TrajectoryBatch:
        try:
            return self._ray.get(self._actors[self._ready_slot()].template.remote())
        except self._ray.exceptions.RayError as exc:
            raise RuntimeError("every rollout failed and no actor could describe the "
                               "backend's output shapes") from exc

    def _execute(self, tasks, thetas, seeds, situations, stats: RolloutStats, *,
                 serial=False):
        # One task in flight per actor, so a death is always attributable to its task
        # (``serial`` needs nothing more here). Only actors that are up get tasks.
        ray = self._ray
        self._ensure_actors()
        respawns = self.n_workers  # for actors that die while starting (a node lost then)
        outcomes: list[Outcome | None] = [None] * len(tasks)
        pending = deque(range(len(tasks)))
        idle = deque(a for a, info in enumerate(self._infos) if info is not None)
        inflight: dict[Any, tuple[int, int]] = {}
        while pending or inflight:
            while pending and idle:
                a, i = idle.popleft(), pending.popleft()
                idx = tasks[i]
                ref = self._actors[a].run_chunk.remote(
                    idx, thetas[idx], None if seeds is None else seeds[idx],
                    None if situations is None else situations[idx])
                inflight[ref] = (i, a)
                stats.chunks += 1
            if not inflight:  # tasks wait and no actor is up: wait for one to come up
                if not self._starting and respawns > 0:
                    n = self._ensure_actors()
                    respawns -= n
                    stats.restarts += n
                a = self._await_actor(stats)
                if a is not None:
                    idle.append(a)
                continue
            (ref,), _ = ray.wait(list(inflight) + list(self._starting), num_returns=1)
            if ref in self._starting:
                a = self._settle(ref, stats)
                if a is not None:
                    idle.append(a)
                continue
            i, a = inflight.pop(ref)
            try:
                res: ChunkResult = ray.get(ref)
            except ray.exceptions.RayActorError as exc:  # the actor (or its node) died
                stats.worker_deaths += 1
                stats.note(f"Ray actor died running rollouts {tasks[i].tolist()}: {exc}")
                outcomes[i] = Outcome("lost", message=str(exc), attributable=True)
                self._drop_actor(a)
                self._start_actor(a)  # up (and given tasks) once placed and built
                stats.restarts += 1
                continue
            except ray.exceptions.ObjectLostError as exc:  # the result's node was lost
                stats.note(f"result of rollouts {tasks[i].tolist()} lost: {exc}")
                outcomes[i] = Outcome("lost", message=str(exc), attributable=True)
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
            self._chunk_done(len(tasks[i]))
            idle.append(a)
        return outcomes

    def close(self) -> None:
        """Kill the actors; disconnect from Ray if this backend connected (idempotent)."""
        if self._closed:
            return
        for actor in self._actors:
            if actor is None:
                continue
            try:
                self._ray.kill(actor)
            except Exception:  # pragma: no cover - already dead
                pass
        self._actors, self._infos, self._starting = [], [], {}
        self._spec_ref = None
        if self._owns_ray and self._ray.is_initialized():
            self._ray.shutdown()
        self._owns_ray = False
        super().close()
