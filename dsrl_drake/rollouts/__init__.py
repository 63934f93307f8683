"""Rollout backends: given parameter vectors, return logged trajectories.

All backends share one interface (``run(thetas, seeds=None) -> TrajectoryBatch``)
and give the same trajectories for the same inputs, whatever the worker count.
"""

from .base import RolloutBackend
from .numpy_backend import NumpyReferenceBackend

__all__ = ["RolloutBackend", "NumpyReferenceBackend"]
