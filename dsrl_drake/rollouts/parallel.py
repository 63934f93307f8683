"""Parallel rollouts: picklable backend specs, a worker protocol and a process pool.

Drake diagrams cannot be pickled, so a parallel backend never ships a backend
to its workers. It ships a :class:`BackendSpec` -- an importable factory plus
plain data (policy arrays, frozen config dataclasses, start states) -- once per
worker; each worker builds its backend from it once (``spec.build()``, ~60 ms
for an iiwa diagram) and keeps it for its whole life, so a rollout costs only a
Context reset. Per run, only thetas, seeds and rollout indices go out and
:class:`~dsrl_drake.learning.tasks.TrajectoryBatch` pieces come back.

Results do not depend on the worker count or on chunking: the backends are
deterministic given theta and seed (rollout ``r``'s randomness may come only
from ``seeds[r]``), and pieces are reassembled in rollout order. A test checks
bit-identity against the in-process backend.

Failures (Rey digging task, issue 5 item 9)
-------------------------------------------
A rollout *fails* if the backend reports it ``failed`` (non-finite state,
simulator error it caught), if the pool sees a non-finite ``x``, if an exception
escapes the backend's ``run`` for its chunk, or if its worker process dies
(``BrokenProcessPool``). Every failed rollout with a finite theta is retried
once, alone (on a fresh pool if the pool broke). If the retry fails too, the
rollout is returned with ``failed = True`` and NaN-filled (the learner gives it
the worst cost) and learning goes on. Rollouts with a non-finite theta are
invalid input, not simulator failures: the backend reports them failed and they
are not retried (unless their whole task was lost, to get the backend's output).
A worker death breaks the whole process pool, so it cannot be attributed to one
of the rollouts in flight; rollouts lost that way in the retry round are re-run
one at a time (each death is then attributable), so an innocent rollout that
shared a pool with a crashing one is never reported failed. Counts are kept in
:attr:`ChunkedBackend.stats` (cumulative) and :attr:`ChunkedBackend.last_stats`.

Start method
------------
Workers are started with ``"spawn"`` (default) or ``"forkserver"``, never
``"fork"``: forking a process that has loaded Drake (its threads, its
LCM/Meshcat sockets, its static state) is unsafe. ``spawn`` costs one Python +
pydrake import per worker (~0.5-1 s), paid once per pool. As with any
``spawn`` pool, a script that creates one must guard its entry point with
``if __name__ == "__main__":``.

Adding a scenario
-----------------
Write a top-level factory taking plain data and returning a backend, e.g.
``def build_digging_backend(policy: dict, cfg: DiggingConfig, beds: list) ->
DrakeDiggingBackend`` in the scenario module, and a helper returning
``BackendSpec("dsrl_drake.scenarios.digging:build_digging_backend", {...},
n_params=...)``; :func:`spec_for` can learn the new backend type too.
"""

from __future__ import annotations

import importlib
import math
import multiprocessing as mp
import os
import time
import traceback
from collections import deque
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from dsrl_drake.core.checks import check_int
from dsrl_drake.learning.tasks import TrajectoryBatch
from dsrl_drake.rollouts.base import RolloutBackend, check_thetas

__all__ = [
    "BackendSpec",
    "ChunkResult",
    "ChunkedBackend",
    "ProcessPoolBackend",
    "RolloutStats",
    "WorkerBackend",
    "build_point_mass_backend",
    "build_reference_backend",
    "point_mass_spec",
    "reference_spec",
    "spec_for",
]

#: Start methods a pool may use (never "fork": Drake is not fork-safe).
START_METHODS = ("spawn", "forkserver")


# =========================================================================== spec
@dataclass(frozen=True)
class BackendSpec:
    """How to build a backend inside a worker: an importable factory and plain data.

    Parameters
    ----------
    factory : str or callable
        ``"package.module:function"`` or a top-level function (pickled by
        reference, so it must be importable in the worker: no lambdas, no
        nested functions).
    kwargs : mapping
        Keyword arguments of the factory: plain, picklable data (arrays, dicts,
        lists, dataclasses) -- never a Drake object.
    n_params : int, optional
        Length of theta, so the parent can validate thetas without building the
        backend; if None it is asked from a worker on first use.
    name : str
        For messages.

    Examples
    --------
    >>> spec = point_mass_spec(policy, cfg, starts)       # doctest: +SKIP
    >>> backend = spec.build()    # in-process; a pool calls this in each worker
    """

    factory: str | Callable[..., Any]
    kwargs: Mapping[str, Any] = field(default_factory=dict)
    n_params: int | None = None
    name: str = ""

    def __post_init__(self) -> None:
        f = self.factory
        if isinstance(f, str):
            module, sep, attr = f.partition(":")
            if not sep or not module or not attr:
                raise ValueError(f"factory must be 'module:function', got {f!r}")
        elif callable(f):
            qual = getattr(f, "__qualname__", "")
            if not qual or "<" in qual or not getattr(f, "__module__", None):
                raise ValueError(f"factory must be an importable top-level callable, got {f!r} "
                                 "(no lambdas or nested functions: workers import it by name)")
        else:
            raise TypeError(f"factory must be a 'module:function' string or a callable, got "
                            f"{type(f).__name__}")
        if not isinstance(self.kwargs, Mapping):
            raise TypeError(f"kwargs must be a mapping, got {type(self.kwargs).__name__}")
        object.__setattr__(self, "kwargs", dict(self.kwargs))
        if self.n_params is not None:
            object.__setattr__(self, "n_params", check_int("n_params", self.n_params,
                                                           minimum=1))
        if not self.name:
            object.__setattr__(self, "name", self.factory_path)

    @property
    def factory_path(self) -> str:
        """The factory as ``"module:qualname"``."""
        f = self.factory
        return f if isinstance(f, str) else f"{f.__module__}:{f.__qualname__}"

    def resolve(self) -> Callable[..., Any]:
        """The factory callable (imported if given as a string)."""
        if callable(self.factory):
            return self.factory
        module, _, attr = self.factory.partition(":")
        try:
            obj: Any = importlib.import_module(module)
        except ImportError as exc:
            raise ImportError(f"BackendSpec factory {self.factory!r}: cannot import "
                              f"{module!r}: {exc}") from exc
        for part in attr.split("."):
            try:
                obj = getattr(obj, part)
            except AttributeError:
                raise ImportError(f"BackendSpec factory {self.factory!r}: {module!r} has no "
                                  f"attribute {attr!r}") from None
        if not callable(obj):
            raise TypeError(f"BackendSpec factory {self.factory!r} is not callable")
        return obj

    def build(self) -> RolloutBackend:
        """Construct the backend (in the calling process)."""
        backend = self.resolve()(**self.kwargs)
        if not callable(getattr(backend, "run", None)):
            raise TypeError(f"{self.factory_path} returned {type(backend).__name__}, which has "
                            "no run(thetas, seeds) method")
        n = getattr(backend, "n_params", None)
        if self.n_params is not None and n is not None and int(n) != self.n_params:
            raise ValueError(f"spec {self.name!r} says n_params = {self.n_params} but the "
                             f"backend has {n}")
        return backend


# ------------------------------------------------------------------ factories
def _as_policy(policy: Any):
    from dsrl_drake.policies.gmr import GmrPolicy

    if isinstance(policy, GmrPolicy):
        return policy
    if isinstance(policy, Mapping):
        return GmrPolicy.from_arrays(policy)
    raise TypeError(f"policy must be a GmrPolicy or its to_arrays() dict, got "
                    f"{type(policy).__name__}")


def _check_kind(kind: str) -> str:
    if kind not in ("drake", "numpy"):
        raise ValueError(f"kind must be 'drake' or 'numpy', got {kind!r}")
    return kind


def build_point_mass_backend(policy: Any, cfg: Any = None, starts: Any = None,
                             situations: Sequence[Any] | None = None, kind: str = "drake"):
    """Factory of the point-mass backends (Rey Sec. 5), for :class:`BackendSpec`.

    Parameters
    ----------
    policy : dict or GmrPolicy
        ``GmrPolicy.to_arrays()`` (what a spec carries) or the policy itself.
    cfg : PointMassConfig, optional
    starts : array (n_starts, 2)
    situations : sequence of Situation, optional
    kind : {"drake", "numpy"}
        :class:`~dsrl_drake.scenarios.point_mass.DrakePointMassBackend` or its numpy twin.
    """
    if starts is None:
        raise ValueError("starts is required")
    if _check_kind(kind) == "drake":
        from dsrl_drake.scenarios.point_mass import DrakePointMassBackend as cls
    else:
        from dsrl_drake.scenarios.point_mass import NumpyPointMassBackend as cls
    return cls(_as_policy(policy), cfg, starts, situations)


def build_reference_backend(policy: Any, starts: Any, dt: float, n_steps: int,
                            kind: str = "drake", obstacle: Any = None):
    """Factory of the kinematic reference backends (Rey Sec. 3-4), for :class:`BackendSpec`.

    Parameters
    ----------
    policy : dict or GmrPolicy
    starts : array (S, n_integrated)
    dt, n_steps : float, int
    kind : {"drake", "numpy"}
        :class:`~dsrl_drake.scenarios.reference_backend.DrakeReferenceBackend` or
        :class:`~dsrl_drake.rollouts.numpy_backend.NumpyReferenceBackend`.
    obstacle : BoxObstacle or BoxWalls, optional
        Numpy backend only.
    """
    policy = _as_policy(policy)
    if _check_kind(kind) == "drake":
        if obstacle is not None:
            raise ValueError("the Drake reference backend does not model obstacles")
        from dsrl_drake.scenarios.reference_backend import DrakeReferenceBackend

        return DrakeReferenceBackend(policy, starts, dt, n_steps)
    from dsrl_drake.rollouts.numpy_backend import NumpyReferenceBackend

    return NumpyReferenceBackend(policy, starts, dt, n_steps, obstacle=obstacle)


def point_mass_spec(policy: Any, cfg: Any = None, starts: Any = None,
                    situations: Sequence[Any] | None = None, kind: str = "drake") -> BackendSpec:
    """A :class:`BackendSpec` of the point-mass scenario (same arguments as its backends).

    The policy travels as ``policy.to_arrays()``; ``cfg`` (a frozen
    :class:`~dsrl_drake.plants.point_mass.PointMassConfig`) and the
    :class:`~dsrl_drake.plants.point_mass.Situation` list pickle as they are.
    """
    pol = _as_policy(policy)
    if starts is None:
        raise ValueError("starts is required")
    kw = dict(policy=pol.to_arrays(), cfg=cfg, starts=np.array(starts, dtype=float),
              situations=None if situations is None else list(situations),
              kind=_check_kind(kind))
    return BackendSpec(build_point_mass_backend, kw, n_params=pol.n_params,
                       name=f"point_mass[{kind}]")


def reference_spec(policy: Any, starts: Any, dt: float, n_steps: int, kind: str = "drake",
                   obstacle: Any = None) -> BackendSpec:
    """A :class:`BackendSpec` of the kinematic reference scenario (Rey Sec. 3-4)."""
    pol = _as_policy(policy)
    kw = dict(policy=pol.to_arrays(), starts=np.array(starts, dtype=float), dt=float(dt),
              n_steps=int(n_steps), kind=_check_kind(kind), obstacle=obstacle)
    return BackendSpec(build_reference_backend, kw, n_params=pol.n_params,
                       name=f"reference[{kind}]")


def spec_for(backend: Any) -> BackendSpec:
    """The :class:`BackendSpec` that rebuilds an in-process backend in a worker.

    Knows :class:`~dsrl_drake.scenarios.point_mass.DrakePointMassBackend`,
    :class:`~dsrl_drake.scenarios.point_mass.NumpyPointMassBackend`,
    :class:`~dsrl_drake.scenarios.reference_backend.DrakeReferenceBackend` and
    :class:`~dsrl_drake.rollouts.numpy_backend.NumpyReferenceBackend`.
    """
    from dsrl_drake.rollouts.numpy_backend import NumpyReferenceBackend
    from dsrl_drake.scenarios.reference_backend import DrakeReferenceBackend

    if isinstance(backend, DrakeReferenceBackend):
        return reference_spec(backend.policy, backend.starts, backend.dt, backend.n_steps,
                              kind="drake")
    if isinstance(backend, NumpyReferenceBackend):
        return reference_spec(backend.policy, backend.starts, backend.dt, backend.n_steps,
                              kind="numpy", obstacle=backend.obstacle)
    mod = type(backend).__module__
    if mod.endswith("scenarios.point_mass"):
        from dsrl_drake.scenarios.point_mass import DrakePointMassBackend, NumpyPointMassBackend

        if isinstance(backend, (DrakePointMassBackend, NumpyPointMassBackend)):
            kind = "drake" if isinstance(backend, DrakePointMassBackend) else "numpy"
            n_sit = backend.n_situations // backend.starts.shape[0]  # start-major expansion
            return point_mass_spec(backend.policy, backend.cfg, backend.starts,
                                   backend.situations[:n_sit], kind=kind)
    raise TypeError(f"no BackendSpec known for {type(backend).__name__}; build a BackendSpec "
                    "with its factory")


# ====================================================================== worker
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


def _batch_arrays(tb: TrajectoryBatch) -> dict[str, np.ndarray | None]:
    """Every per-rollout array of a batch (leading axis = rollouts)."""
    out: dict[str, np.ndarray | None] = {
        "x": tb.x, "policy_states": tb.policy_states, "stiffness": tb.stiffness,
        "velocities": tb.velocities}
    out.update({f"extras.{k}": np.asarray(v) for k, v in tb.extras.items()})
    return out


class WorkerBackend:
    """The backend as it lives inside a worker: built once from a spec, run per chunk.

    Shared by :class:`ProcessPoolBackend` (one per worker process, in a module
    global) and :class:`~dsrl_drake.rollouts.ray_backend.RayBackend` (one per
    actor). A build error is kept and reported with every chunk, so the parent
    raises it instead of retrying.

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

    def run_chunk(self, indices: np.ndarray, thetas: np.ndarray,
                  seeds: np.ndarray | None) -> ChunkResult:
        """Run the rollouts ``indices`` (thetas/seeds already sliced to them).

        A non-finite ``x`` marks its rollout failed; an exception is returned as
        ``error`` (the parent retries the chunk's rollouts one by one).
        """
        res = ChunkResult(indices=np.asarray(indices), pid=os.getpid())
        if self.backend is None:
            res.error, res.build_failed = self.build_error, True
            return res
        t0 = time.perf_counter()
        try:
            tb = self.backend.run(thetas, seeds)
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
        return _nan_batch(tb)


def _nan_batch(tb: TrajectoryBatch) -> TrajectoryBatch:
    """A copy of ``tb`` with every float array NaN and every rollout failed."""
    ps = tb.policy_states
    return TrajectoryBatch(
        x=_nan_like(tb.x), dt=tb.dt, policy_states=None if ps is None else _nan_like(ps),
        stiffness=None if tb.stiffness is None else _nan_like(tb.stiffness),
        velocities=None if tb.velocities is None else _nan_like(tb.velocities),
        extras={k: _nan_like(np.asarray(v)) for k, v in tb.extras.items()},
        failed=np.ones(tb.x.shape[0], bool))


# ---------------------------------------------------- process-pool worker globals
_WORKER: WorkerBackend | None = None


def _pool_init(spec: BackendSpec) -> None:
    """Process-pool initializer: build the backend once, keep it in a module global."""
    global _WORKER
    _WORKER = WorkerBackend(spec)


def _pool_run_chunk(indices: np.ndarray, thetas: np.ndarray,
                    seeds: np.ndarray | None) -> ChunkResult:
    if _WORKER is None:  # pragma: no cover - the initializer always runs first
        raise RuntimeError("worker not initialized")
    return _WORKER.run_chunk(indices, thetas, seeds)


def _pool_info() -> dict[str, Any]:
    if _WORKER is None:  # pragma: no cover
        raise RuntimeError("worker not initialized")
    info = _WORKER.info()
    time.sleep(0.05)  # keeps this worker busy so concurrent info calls reach others
    return info


def _pool_template() -> TrajectoryBatch:
    if _WORKER is None:  # pragma: no cover
        raise RuntimeError("worker not initialized")
    return _WORKER.template()


# ======================================================================= engine
@dataclass
class RolloutStats:
    """Failure and retry counts of a parallel backend (cumulative or of one run).

    Attributes
    ----------
    runs, rollouts : int
        ``run`` calls and rollouts requested.
    chunks : int
        Tasks sent to workers (retries included).
    retried : int
        Rollouts run a second time: failed ones with a finite theta, and every
        rollout of a task that raised or whose worker died.
    recovered : int
        Retried rollouts that then succeeded.
    failed : int
        Rollouts returned with ``failed = True`` (after the retry, and invalid thetas).
    errors : int
        Tasks that raised inside the backend.
    worker_deaths : int
        Worker processes (or Ray actors) that died; for a pool, each death breaks it.
    restarts : int
        Fresh pools (or replacement actors) started after a death.
    messages : list of str
        The last few error messages (tracebacks, deaths), newest last.
    """

    runs: int = 0
    rollouts: int = 0
    chunks: int = 0
    retried: int = 0
    recovered: int = 0
    failed: int = 0
    errors: int = 0
    worker_deaths: int = 0
    restarts: int = 0
    messages: list[str] = field(default_factory=list)

    MAX_MESSAGES = 10

    def note(self, message: str) -> None:
        self.messages.append(message)
        del self.messages[:-self.MAX_MESSAGES]

    def add(self, other: RolloutStats) -> None:
        """Accumulate ``other`` into this record."""
        for k in ("runs", "rollouts", "chunks", "retried", "recovered", "failed", "errors",
                  "worker_deaths", "restarts"):
            setattr(self, k, getattr(self, k) + getattr(other, k))
        for m in other.messages:
            self.note(m)

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


@dataclass
class _Outcome:
    """The fate of one task: ``ok`` (a :class:`ChunkResult`), ``error`` or ``lost``."""

    kind: str
    result: ChunkResult | None = None
    message: str = ""
    attributable: bool = True  # a "lost" task was the only one its worker death could hit


class ChunkedBackend:
    """Chunking, retry and reassembly shared by the process pool and Ray backends.

    Subclasses provide :meth:`_execute` (run tasks on workers, report each
    task's outcome), :meth:`_template` and :meth:`_info`.

    Parameters
    ----------
    spec : BackendSpec
    n_workers : int
    chunk : int, optional
        Rollouts per task; default ``ceil(N / (2 n_workers))`` (two tasks per
        worker: some load balancing, little messaging). Results do not depend on it.
    """

    def __init__(self, spec: BackendSpec, n_workers: int, chunk: int | None = None) -> None:
        if not isinstance(spec, BackendSpec):
            raise TypeError(f"spec must be a BackendSpec, got {type(spec).__name__}")
        self.spec = spec
        self.n_workers = check_int("n_workers", n_workers, minimum=1)
        self.chunk = None if chunk is None else check_int("chunk", chunk, minimum=1)
        self.stats = RolloutStats()
        self.last_stats = RolloutStats()
        self._n_params = spec.n_params
        self._template_batch: TrajectoryBatch | None = None
        self._closed = False

    # -------------------------------------------------------------- subclass API
    def _execute(self, tasks: list[np.ndarray], thetas: np.ndarray, seeds: np.ndarray | None,
                 stats: RolloutStats, *, serial: bool = False) -> list[_Outcome]:
        raise NotImplementedError

    def _info(self) -> dict[str, Any]:
        raise NotImplementedError

    def _template(self) -> TrajectoryBatch:
        raise NotImplementedError

    # ------------------------------------------------------------------ public
    @property
    def n_params(self) -> int:
        """Length of theta (from the spec, else asked from a worker)."""
        if self._n_params is None:
            info = self._info()
            if info.get("build_error"):
                raise RuntimeError(f"the workers could not build {self.spec.name!r}:\n"
                                   f"{info['build_error']}")
            self._n_params = int(info["n_params"])
        return self._n_params

    def chunks(self, n_rollouts: int) -> list[np.ndarray]:
        """The index chunks of a run of ``n_rollouts`` (contiguous, in order)."""
        size = self.chunk or max(1, math.ceil(n_rollouts / (2 * self.n_workers)))
        return [np.arange(a, min(a + size, n_rollouts)) for a in range(0, n_rollouts, size)]

    def run(self, thetas: np.ndarray, seeds: np.ndarray | None = None) -> TrajectoryBatch:
        """Run ``thetas (N, P)`` (per-rollout ``seeds (N,)``) on the workers.

        Returns
        -------
        TrajectoryBatch
            Leading axis N in the order of ``thetas``, equal to what the
            in-process backend returns; failed rollouts (after one retry) are
            NaN-filled and ``failed``. Counts go to :attr:`last_stats` / :attr:`stats`.
        """
        if self._closed:
            raise RuntimeError(f"{type(self).__name__} is closed")
        thetas = check_thetas(thetas, self.n_params)
        N = thetas.shape[0]
        seeds = _check_seeds(seeds, N)
        if N == 0:
            raise ValueError("thetas must hold at least one rollout")
        st = RolloutStats(runs=1, rollouts=N)
        rows: list[tuple[TrajectoryBatch, int] | None] = [None] * N
        valid = np.all(np.isfinite(thetas), axis=1)

        def store(res: ChunkResult) -> list[int]:
            """Keep a chunk's rows; return its failed rollouts worth a retry."""
            bad = []
            for j, r in enumerate(res.indices):
                rows[int(r)] = (res.batch, j)
                if res.batch.failed[j] and valid[r]:
                    bad.append(int(r))
            return bad

        # round 1: every rollout, in chunks
        tasks = self.chunks(N)
        suspects: list[int] = []
        for task, out in zip(tasks, self._execute(tasks, thetas, seeds, st)):
            self._raise_build_error(out)
            if out.kind == "ok":
                suspects += store(out.result)
            else:  # invalid thetas too: the backend's own output for them, as in-process
                suspects += [int(r) for r in task]
        # round 2: each suspect once more, alone
        suspects = sorted(set(suspects))
        st.retried = len(suspects)
        ambiguous: list[int] = []
        if suspects:
            singles = [np.array([r]) for r in suspects]
            for r, out in zip(suspects, self._execute(singles, thetas, seeds, st)):
                self._raise_build_error(out)
                if out.kind == "ok":
                    store(out.result)
                elif out.kind == "lost" and not out.attributable:
                    ambiguous.append(r)
                else:
                    rows[r] = None
        # a pool death in round 2 hit several rollouts: isolate them, one at a time
        if ambiguous:
            singles = [np.array([r]) for r in ambiguous]
            for r, out in zip(ambiguous, self._execute(singles, thetas, seeds, st,
                                                       serial=True)):
                self._raise_build_error(out)
                if out.kind == "ok":
                    store(out.result)
                else:
                    rows[r] = None
        tb = self._assemble(rows)
        st.recovered = int(np.count_nonzero(~tb.failed[suspects])) if suspects else 0
        st.failed = int(np.count_nonzero(tb.failed))
        self.last_stats = st
        self.stats.add(st)
        return tb

    def close(self) -> None:
        """Stop the workers (idempotent)."""
        self._closed = True

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # ----------------------------------------------------------------- helpers
    def _raise_build_error(self, out: _Outcome) -> None:
        if out.result is not None and out.result.build_failed:
            raise RuntimeError(f"the workers could not build {self.spec.name!r} "
                               f"({self.spec.factory_path}):\n{out.result.error}")

    def _assemble(self, rows: list[tuple[TrajectoryBatch, int] | None]) -> TrajectoryBatch:
        N = len(rows)
        pieces = [p for p in rows if p is not None]
        if pieces:
            ref = pieces[0][0]
        else:
            if self._template_batch is None:
                self._template_batch = self._template()
            ref = self._template_batch
        nan_ref = _nan_batch(ref)
        ref_arrays = _batch_arrays(ref)
        nan_arrays = _batch_arrays(nan_ref)
        cache: dict[int, dict[str, np.ndarray | None]] = {}
        out: dict[str, np.ndarray | None] = {}
        for key, a in ref_arrays.items():
            if a is None:
                out[key] = None
                continue
            arr = np.empty((N,) + a.shape[1:], dtype=a.dtype)
            for r, p in enumerate(rows):
                if p is None:
                    arr[r] = nan_arrays[key][0]
                    continue
                if id(p[0]) not in cache:
                    cache[id(p[0])] = _batch_arrays(p[0])
                src = cache[id(p[0])].get(key)
                if src is None or src.shape[1:] != a.shape[1:] or p[0].dt != ref.dt:
                    raise ValueError(f"rollout {r}: its batch does not match the others "
                                     f"in {key!r} (shape or dt)")
                arr[r] = src[p[1]]
            out[key] = arr
        failed = np.array([True if p is None else bool(p[0].failed[p[1]]) for p in rows])
        extras = {k[len("extras."):]: v for k, v in out.items() if k.startswith("extras.")}
        return TrajectoryBatch(x=out["x"], dt=ref.dt, policy_states=out["policy_states"],
                               stiffness=out["stiffness"], velocities=out["velocities"],
                               extras=extras, failed=failed)


def _check_seeds(seeds: Any, n: int) -> np.ndarray | None:
    if seeds is None:
        return None
    arr = np.asarray(seeds)
    if arr.ndim != 1 or arr.shape[0] != n:
        raise ValueError(f"seeds must have shape ({n},), got {arr.shape}")
    if arr.dtype.kind not in "iu" and not (arr.dtype == object and
                                           all(isinstance(s, (int, np.integer)) for s in arr)):
        raise TypeError(f"seeds must be integers, got dtype {arr.dtype}")
    return arr


# ================================================================== process pool
class ProcessPoolBackend(ChunkedBackend):
    """Rollouts on a local process pool; each worker builds the backend once.

    Parameters
    ----------
    spec : BackendSpec
        How each worker builds its backend (e.g. :func:`point_mass_spec`).
    n_workers : int, optional
        Worker processes; default ``os.cpu_count()``.
    chunk : int, optional
        Rollouts per task (default: two tasks per worker). Results do not depend on it.
    start_method : {"spawn", "forkserver"}
        Never ``"fork"`` (Drake is not fork-safe). See the module docstring.

    Notes
    -----
    Workers start lazily on the first :meth:`run` (or :meth:`start`) and live
    until :meth:`close` (also on ``with`` exit). A worker death breaks the pool;
    the next task starts a fresh one. Use :attr:`stats` for failure counts.

    Examples
    --------
    >>> with ProcessPoolBackend(point_mass_spec(policy, cfg, starts), 2) as pool:  # doctest: +SKIP
    ...     tb = pool.run(thetas, seeds)
    """

    def __init__(self, spec: BackendSpec, n_workers: int | None = None,
                 chunk: int | None = None, *, start_method: str = "spawn") -> None:
        super().__init__(spec, (os.cpu_count() or 1) if n_workers is None else n_workers, chunk)
        if start_method not in START_METHODS:
            raise ValueError(f"start_method must be one of {START_METHODS} (fork is unsafe "
                             f"with Drake), got {start_method!r}")
        self.start_method = start_method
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
            self._pool = ProcessPoolExecutor(
                max_workers=self.n_workers, mp_context=mp.get_context(self.start_method),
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
        infos = [f.result() for f in futs]
        for info in infos:
            if info.get("build_error"):
                raise RuntimeError(f"the workers could not build {self.spec.name!r}:\n"
                                   f"{info['build_error']}")
        if self._n_params is None:
            self._n_params = int(infos[0]["n_params"])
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

    def _execute(self, tasks, thetas, seeds, stats, *, serial=False):
        outcomes: list[_Outcome | None] = [None] * len(tasks)

        def submit(pool, i):
            idx = tasks[i]
            return pool.submit(_pool_run_chunk, idx, thetas[idx],
                               None if seeds is None else seeds[idx])

        def settle(i, fut: Future, n_lost_peers: int) -> None:
            try:
                res: ChunkResult = fut.result()
            except BrokenProcessPool as exc:
                outcomes[i] = _Outcome("lost", message=str(exc),
                                       attributable=n_lost_peers <= 1)
                return
            except Exception:  # e.g. an unpicklable result
                stats.errors += 1
                msg = traceback.format_exc()
                stats.note(msg)
                outcomes[i] = _Outcome("error", message=msg)
                return
            if res.error is not None:
                if not res.build_failed:
                    stats.errors += 1
                    stats.note(f"rollouts {res.indices.tolist()} (pid {res.pid}):\n{res.error}")
                outcomes[i] = _Outcome("error", result=res, message=res.error)
            else:
                outcomes[i] = _Outcome("ok", result=res)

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
                settle(inflight.pop(f), f, len(lost))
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
