"""Drake Simulator backend for the reference scenario (Rey Eq. (4) through a Diagram).

The diagram is built once; each rollout resets the Context, sets theta as a
numeric parameter and simulates (no rebuild).  Gives the same trajectories as
:class:`~dsrl_drake.rollouts.numpy_backend.NumpyReferenceBackend` (a test checks
1e-9), at the cost of one Python loop over rollouts.
"""

from __future__ import annotations

import numpy as np

from dsrl_drake.learning.tasks import TrajectoryBatch
from dsrl_drake.policies.gmr import GmrPolicy
from dsrl_drake.rollouts.base import ReferenceBackendBase, check_thetas


class DrakeReferenceBackend(ReferenceBackendBase):
    """Runs each rollout (and each start state) in one reused Drake diagram."""

    def __init__(self, policy: GmrPolicy, starts, dt: float, n_steps: int):
        from dsrl_drake.scenarios.reference_2d import build_reference_diagram

        super().__init__(policy, starts, dt, n_steps)
        self.handle = build_reference_diagram(policy, self.dt, self.starts[0],
                                              log_outputs=False)

    def run(self, thetas, seeds=None) -> TrajectoryBatch:
        from dsrl_drake.scenarios.reference_2d import simulate_reference

        thetas = check_thetas(thetas, self.n_params)
        N, S = thetas.shape[0], self.starts.shape[0]
        x = np.full((N, S, self.n_steps + 1, self.policy.n_integrated), np.nan)
        failed = np.zeros(N, dtype=bool)
        for r in range(N):
            for s in range(S):
                try:
                    x[r, s] = simulate_reference(self.handle, self.starts[s], self.n_steps,
                                                 theta=thetas[r])
                except (ValueError, RuntimeError):
                    failed[r] = True  # diverged or invalid theta: reported, worst cost
        return TrajectoryBatch(x=x, dt=self.dt, failed=failed)
