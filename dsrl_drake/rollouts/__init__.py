"""Rollout backends: given parameter vectors, return logged trajectories.

All backends share one interface (``run(thetas, seeds=None, situations=None) ->
TrajectoryBatch``, :class:`RolloutBackend`) and give the same trajectories for
the same inputs, whatever the worker count: :class:`NumpyReferenceBackend`
(vectorized), the Drake backends of :mod:`dsrl_drake.scenarios` (one diagram,
reset per rollout, looped by :func:`run_each`), and :class:`ProcessPoolBackend` /
``RayBackend`` (any backend, built once per worker from the picklable
:class:`BackendSpec` its ``worker_spec()`` returns). This layer never imports a
scenario.

The names below are imported on first use (PEP 562); ``RayBackend`` imports ray then.
"""

from __future__ import annotations

from dsrl_drake.core.lazy import lazy_exports

#: Public name -> the module of this package that defines it.
_EXPORTS: dict[str, str] = {
    **dict.fromkeys(("RolloutBackend", "as_gmr_policy", "check_thetas"), "base"),
    **dict.fromkeys(("ChunkedBackend", "RolloutStats"), "chunked"),
    "NumpyReferenceBackend": "numpy_backend",
    "ProcessPoolBackend": "parallel",
    "RayBackend": "ray_backend",
    **dict.fromkeys(("RunOutcome", "mark_failed", "run_each", "situation_indices"), "runner"),
    **dict.fromkeys(("SCHEDULE_KEY", "SituationSchedule"), "schedule"),
    "BackendSpec": "spec",
    **dict.fromkeys(("ChunkResult", "WorkerBackend"), "worker"),
}

__all__ = sorted(_EXPORTS)

__getattr__, __dir__ = lazy_exports(
    globals(), {name: f"{__name__}.{module}" for name, module in _EXPORTS.items()})
