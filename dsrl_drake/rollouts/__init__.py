"""Rollout backends: given parameter vectors, return logged trajectories.

All backends share one interface (``run(thetas, seeds=None, situations=None) ->
TrajectoryBatch``, :class:`RolloutBackend`) and give the same trajectories for
the same inputs, whatever the worker count: :class:`NumpyReferenceBackend`
(vectorized), the Drake backends of :mod:`dsrl_drake.scenarios` (one diagram,
reset per rollout, looped by :func:`run_each`), and :class:`ProcessPoolBackend` /
``RayBackend`` (any backend, built once per worker from the picklable
:class:`BackendSpec` its ``worker_spec()`` returns). This layer never imports a
scenario.
"""

from dsrl_drake.rollouts.base import RolloutBackend, as_gmr_policy, check_thetas
from dsrl_drake.rollouts.chunked import ChunkedBackend, RolloutStats
from dsrl_drake.rollouts.numpy_backend import NumpyReferenceBackend
from dsrl_drake.rollouts.parallel import ProcessPoolBackend
from dsrl_drake.rollouts.runner import RunOutcome, mark_failed, run_each, situation_indices
from dsrl_drake.rollouts.spec import BackendSpec
from dsrl_drake.rollouts.worker import ChunkResult, WorkerBackend

__all__ = ["BackendSpec", "ChunkResult", "ChunkedBackend", "NumpyReferenceBackend",
           "ProcessPoolBackend", "RayBackend", "RolloutBackend", "RolloutStats", "RunOutcome",
           "WorkerBackend", "as_gmr_policy", "check_thetas", "mark_failed", "run_each",
           "situation_indices"]


def __getattr__(name):  # RayBackend imports ray lazily
    if name == "RayBackend":
        from dsrl_drake.rollouts.ray_backend import RayBackend

        return RayBackend
    raise AttributeError(name)
