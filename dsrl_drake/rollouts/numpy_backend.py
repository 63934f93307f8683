"""Vectorized numpy backend for the kinematic 2-D studies (Rey Sec. 3-4)."""

from __future__ import annotations

from typing import Any

import numpy as np

from dsrl_drake.learning.costs import TrajectoryBatch
from dsrl_drake.policies.gmr import GmrPolicy, rollout
from dsrl_drake.rollouts.base import ReferenceBackendBase, as_gmr_policy, check_thetas
from dsrl_drake.rollouts.runner import mark_failed, situation_indices
from dsrl_drake.rollouts.spec import BackendSpec

__all__ = ["NumpyReferenceBackend", "build_numpy_reference_backend"]


class NumpyReferenceBackend(ReferenceBackendBase):
    """Integrates the reference of every rollout and start state at once (Rey Eq. (4)).

    Parameters
    ----------
    policy : GmrPolicy
        Gives the GMM; the thetas of :meth:`run` are in its parameterization.
    starts : array (S, n_integrated)
        Goal-centred start states (the situations of one rollout).
    dt, n_steps : float, int
        Policy time step and episode length.
    obstacle : BoxObstacle or BoxWalls, optional
        Stops a trajectory on collision (Rey Sec. 4.3).

    ``run(thetas, seeds=None, situations=None)``: ``situations`` (N,) start indices
    (one start per rollout) or None (every start). A rollout whose theta or
    trajectory is not finite is ``failed`` and NaN-filled
    (:func:`~dsrl_drake.rollouts.runner.mark_failed`).
    """

    def __init__(self, policy: GmrPolicy, starts, dt: float, n_steps: int, obstacle=None):
        super().__init__(policy, starts, dt, n_steps)
        self.obstacle = obstacle

    def run(self, thetas, seeds=None, situations=None) -> TrajectoryBatch:
        thetas = check_thetas(thetas, self.n_params)
        bad = ~np.all(np.isfinite(thetas), axis=1)
        safe = np.where(bad[:, None], 0.0, thetas)
        if situations is None:
            starts = self.starts[None]
        else:
            starts = self.starts[situation_indices(situations, thetas.shape[0],
                                                   self.starts.shape[0])]
        with np.errstate(over="ignore", invalid="ignore"):
            x = rollout(self.policy, starts, self.dt, self.n_steps,
                        thetas=safe[:, None, :], obstacle=self.obstacle)
        return mark_failed(TrajectoryBatch(x=x, dt=self.dt, failed=bad))

    def worker_spec(self) -> BackendSpec:
        """The picklable spec that rebuilds this backend in a worker."""
        kw = dict(policy=self.policy.to_arrays(), starts=self.starts.copy(), dt=self.dt,
                  n_steps=self.n_steps, obstacle=self.obstacle)
        return BackendSpec(build_numpy_reference_backend, kw, n_params=self.n_params,
                           name="reference[numpy]")


def build_numpy_reference_backend(policy: Any, starts: Any, dt: float, n_steps: int,
                                  obstacle: Any = None) -> NumpyReferenceBackend:
    """Factory of :class:`NumpyReferenceBackend` from plain data (for :class:`BackendSpec`).

    ``policy`` is a :class:`GmrPolicy` or its ``to_arrays()`` dict.
    """
    return NumpyReferenceBackend(as_gmr_policy(policy), starts, dt, n_steps, obstacle=obstacle)
