"""Chunking, retry and reassembly shared by the process-pool and Ray backends.

Results do not depend on the worker count or on chunking: the backends are
deterministic given theta and seed (rollout ``r``'s randomness may come only
from ``seeds[r]``), and pieces are reassembled in rollout order. A test checks
bit-identity against the in-process backend.

Failures (Rey digging task, issue 5 item 9)
-------------------------------------------
A rollout *fails* if the backend reports it ``failed`` (non-finite state,
simulator error it caught), if the worker sees a non-finite ``x``, if an exception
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
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from dsrl_drake.core.checks import check_int
from dsrl_drake.learning.costs import TrajectoryBatch
from dsrl_drake.rollouts.base import check_thetas
from dsrl_drake.rollouts.spec import BackendSpec
from dsrl_drake.rollouts.worker import ChunkResult, batch_arrays, nan_batch

__all__ = ["ChunkedBackend", "Outcome", "RolloutStats", "check_seeds"]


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
class Outcome:
    """The fate of one task: ``ok`` (a :class:`ChunkResult`), ``error`` or ``lost``.

    What a subclass's ``_execute`` reports per task (shared by the pool and Ray).
    """

    kind: str
    result: ChunkResult | None = None
    message: str = ""
    attributable: bool = True  # a "lost" task was the only one its worker death could hit


class ChunkedBackend(ABC):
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
        #: ``on_progress(done, total)``, optional: called as the chunks of a run's first
        #: round finish (rollouts done of the run's ``total``; retries not counted)
        self.on_progress: Callable[[int, int], None] | None = None
        self._progress: list[int] | None = None

    def _chunk_done(self, n: int) -> None:
        """Subclasses call this as each first-round chunk of ``n`` rollouts settles."""
        if self._progress is None or self.on_progress is None:
            return
        self._progress[0] += int(n)
        self.on_progress(min(self._progress[0], self._progress[1]), self._progress[1])

    # -------------------------------------------------------------- subclass API
    @abstractmethod
    def _execute(self, tasks: list[np.ndarray], thetas: np.ndarray, seeds: np.ndarray | None,
                 situations: np.ndarray | None, stats: RolloutStats, *,
                 serial: bool = False) -> list[Outcome]:
        ...

    @abstractmethod
    def _info(self) -> dict[str, Any]:
        ...

    @abstractmethod
    def _template(self) -> TrajectoryBatch:
        ...

    # ------------------------------------------------------------------ public
    @property
    def n_params(self) -> int:
        """Length of theta (from the spec, else asked from a worker)."""
        if self._n_params is None:
            self._accept_infos([self._info()])
        return self._n_params

    def chunks(self, n_rollouts: int) -> list[np.ndarray]:
        """The index chunks of a run of ``n_rollouts`` (contiguous, in order)."""
        size = self.chunk or max(1, math.ceil(n_rollouts / (2 * self.n_workers)))
        return [np.arange(a, min(a + size, n_rollouts)) for a in range(0, n_rollouts, size)]

    def run(self, thetas: np.ndarray, seeds: np.ndarray | None = None,
            situations: np.ndarray | None = None) -> TrajectoryBatch:
        """Run ``thetas (N, P)`` (per-rollout ``seeds (N,)``) on the workers.

        ``situations`` (N, ...), optional, is sliced with the rollouts and passed
        to the workers' backends (``run(thetas, seeds, situations)``; omitted
        when None, so backends without situations work unchanged).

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
        seeds = check_seeds(seeds, N)
        situations = _check_situations(situations, N)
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
        self._progress = [0, N]
        try:
            round1 = self._execute(tasks, thetas, seeds, situations, st)
        finally:
            self._progress = None
        for task, out in zip(tasks, round1):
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
            for r, out in zip(suspects, self._execute(singles, thetas, seeds, situations, st)):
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
            for r, out in zip(ambiguous, self._execute(singles, thetas, seeds, situations,
                                                       st, serial=True)):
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
    def _accept_infos(self, infos: list[dict[str, Any]], workers: str = "workers"
                      ) -> list[dict[str, Any]]:
        """Raise the first build error of the workers' infos (``RuntimeError``), else note
        ``n_params`` (when the spec did not give it); returns ``infos``."""
        for info in infos:
            if info.get("build_error"):
                raise RuntimeError(f"the {workers} could not build {self.spec.name!r}:\n"
                                   f"{info['build_error']}")
        if self._n_params is None:
            self._n_params = int(infos[0]["n_params"])
        return infos

    def _raise_build_error(self, out: Outcome) -> None:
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
        nan_ref = nan_batch(ref)
        ref_arrays = batch_arrays(ref)
        nan_arrays = batch_arrays(nan_ref)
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
                    cache[id(p[0])] = batch_arrays(p[0])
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


def check_seeds(seeds: Any, n: int) -> np.ndarray | None:
    """Validate per-rollout integer ``seeds`` (n,) (None passes)."""
    if seeds is None:
        return None
    arr = np.asarray(seeds)
    if arr.ndim != 1 or arr.shape[0] != n:
        raise ValueError(f"seeds must have shape ({n},), got {arr.shape}")
    if arr.dtype.kind not in "iu" and not (arr.dtype == object and
                                           all(isinstance(s, (int, np.integer)) for s in arr)):
        raise TypeError(f"seeds must be integers, got dtype {arr.dtype}")
    return arr



def _check_situations(situations: Any, n: int) -> np.ndarray | None:
    if situations is None:
        return None
    arr = np.asarray(situations)
    if arr.ndim < 1 or arr.shape[0] != n:
        raise ValueError(f"situations must have one entry per rollout ({n}), got shape "
                         f"{arr.shape}")
    return arr

