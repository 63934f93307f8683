"""Rollout backends: given parameter vectors, return logged trajectories.

All backends share one interface (``run(thetas, seeds=None) -> TrajectoryBatch``)
and give the same trajectories for the same inputs, whatever the worker count:
``NumpyReferenceBackend`` (vectorized), ``DrakeReferenceBackend`` (Simulator),
``ProcessPoolBackend`` and ``RayBackend`` (any backend, built once per worker
from a picklable :class:`BackendSpec`).
"""

from dsrl_drake.rollouts.base import RolloutBackend
from dsrl_drake.rollouts.numpy_backend import NumpyReferenceBackend
from dsrl_drake.rollouts.parallel import BackendSpec, ProcessPoolBackend, spec_for

__all__ = ["BackendSpec", "NumpyReferenceBackend", "ProcessPoolBackend", "RolloutBackend",
           "spec_for"]


def __getattr__(name):  # RayBackend imports ray lazily
    if name == "RayBackend":
        from dsrl_drake.rollouts.ray_backend import RayBackend

        return RayBackend
    raise AttributeError(name)
