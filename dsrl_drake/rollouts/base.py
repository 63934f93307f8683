"""The backend interface and the checks every backend shares."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, Protocol, runtime_checkable

import numpy as np

from dsrl_drake.learning.costs import TrajectoryBatch

__all__ = ["ReferenceBackendBase", "RolloutBackend", "as_gmr_policy", "check_kind",
           "check_thetas"]


@runtime_checkable
class RolloutBackend(Protocol):
    """Runs a batch of policies.

    ``run(thetas (N, P), seeds=None, situations=None) -> TrajectoryBatch`` with
    ``x`` of shape ``(N, n_situations, n_steps + 1, d)``.  ``seeds`` (N,) are
    per-rollout integer seeds for stochastic scenarios (ignored by deterministic
    ones), so results never depend on how rollouts are distributed over workers.
    ``situations`` (N,), optional, picks the one situation each rollout runs in
    (an index into the backend's situations: start states, disturbance settings,
    digging beds; the S axis is then 1); None runs every rollout in every
    situation. A failed rollout is ``failed`` and NaN-filled, never dropped
    (:mod:`dsrl_drake.rollouts.runner`). ``worker_spec()`` (optional) gives the
    picklable :class:`~dsrl_drake.rollouts.spec.BackendSpec` that rebuilds the
    backend in a worker process.
    """

    n_params: int

    def run(self, thetas: np.ndarray, seeds: np.ndarray | None = None,
            situations: np.ndarray | None = None) -> TrajectoryBatch: ...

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


def as_gmr_policy(policy: Any) -> Any:
    """A :class:`~dsrl_drake.policies.gmr.GmrPolicy` from itself or its ``to_arrays()`` dict.

    What a backend factory receives from a :class:`~dsrl_drake.rollouts.spec.BackendSpec`.
    """
    from dsrl_drake.policies.gmr import GmrPolicy

    if isinstance(policy, GmrPolicy):
        return policy
    if isinstance(policy, Mapping):
        return GmrPolicy.from_arrays(policy)
    raise TypeError(f"policy must be a GmrPolicy or its to_arrays() dict, got "
                    f"{type(policy).__name__}")


def check_thetas(thetas, n_params: int) -> np.ndarray:
    """Validate a ``(N, P)`` batch of parameter vectors (NaN allowed: reported as failed)."""
    arr = np.asarray(thetas, dtype=float)
    if arr.ndim != 2 or arr.shape[1] != n_params:
        raise ValueError(f"thetas must have shape (n_rollouts, {n_params}), got {arr.shape}")
    return arr


def check_kind(kind: str) -> str:
    """A backend factory's ``kind``: ``"drake"`` (the diagram) or ``"numpy"`` (its twin)."""
    if kind not in ("drake", "numpy"):
        raise ValueError(f"kind must be 'drake' or 'numpy', got {kind!r}")
    return kind
