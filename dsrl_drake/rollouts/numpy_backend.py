"""Vectorized numpy backend for the kinematic 2-D studies (Rey Sec. 3-4)."""

from __future__ import annotations

import numpy as np

from dsrl_drake.learning.tasks import TrajectoryBatch
from dsrl_drake.policies.gmr import GmrPolicy, rollout
from dsrl_drake.rollouts.base import ReferenceBackendBase, check_thetas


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
    """

    def __init__(self, policy: GmrPolicy, starts, dt: float, n_steps: int, obstacle=None):
        super().__init__(policy, starts, dt, n_steps)
        self.obstacle = obstacle

    def run(self, thetas, seeds=None) -> TrajectoryBatch:
        thetas = check_thetas(thetas, self.n_params)
        bad = ~np.all(np.isfinite(thetas), axis=1)
        safe = np.where(bad[:, None], 0.0, thetas)
        with np.errstate(over="ignore", invalid="ignore"):
            x = rollout(self.policy, self.starts[None], self.dt, self.n_steps,
                        thetas=safe[:, None, :], obstacle=self.obstacle)
        failed = bad | ~np.all(np.isfinite(x), axis=(1, 2, 3))
        return TrajectoryBatch(x=x, dt=self.dt, failed=failed)
