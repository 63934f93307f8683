"""The backend interface."""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

from dsrl_drake.learning.tasks import TrajectoryBatch


@runtime_checkable
class RolloutBackend(Protocol):
    """Runs a batch of policies.

    ``run(thetas (N, P), seeds=None) -> TrajectoryBatch`` with ``x`` of shape
    ``(N, n_situations, n_steps + 1, d)``.  ``seeds`` (N,) are per-rollout
    integer seeds for stochastic scenarios (ignored by deterministic ones), so
    results never depend on how rollouts are distributed over workers.
    """

    n_params: int

    def run(self, thetas: np.ndarray, seeds: np.ndarray | None = None) -> TrajectoryBatch: ...

    def close(self) -> None: ...


class ReferenceBackendBase:
    """Shared validation of the reference-scenario backends (numpy and Drake)."""

    def __init__(self, policy, starts, dt: float, n_steps: int):
        from dsrl_drake.core.checks import as_float_array, check_int, check_positive
        from dsrl_drake.policies.gmr import GmrPolicy

        if not isinstance(policy, GmrPolicy):
            raise TypeError(f"policy must be a GmrPolicy, got {type(policy).__name__}")
        self.policy = policy
        self.starts = as_float_array("starts", np.atleast_2d(starts), ndim=2,
                                     shape=(policy.n_integrated,))
        self.dt = check_positive("dt", dt)
        self.n_steps = check_int("n_steps", n_steps, minimum=1)
        self.n_params = policy.n_params

    def close(self) -> None:
        pass


def check_thetas(thetas, n_params: int) -> np.ndarray:
    """Validate a ``(N, P)`` batch of parameter vectors (NaN allowed: reported as failed)."""
    arr = np.asarray(thetas, dtype=float)
    if arr.ndim != 2 or arr.shape[1] != n_params:
        raise ValueError(f"thetas must have shape (n_rollouts, {n_params}), got {arr.shape}")
    return arr
