"""Numpy joint-space pieces of Buchli Sec. 3-5: the variable-gain PD law and a kinematic
DMP backend.

- :func:`variable_gain_pd_torque`: Buchli Eq. (20), shared with the Drake
  :class:`~dsrl_drake.systems.variable_gain_pd.VariableGainPdController`;
- :class:`NumpyDmpBackend`: perfect tracking of a :class:`~dsrl_drake.policies.dmp.Dmp`
  reference (fast, for tests and studies), with the layout of the Drake backend of
  :mod:`dsrl_drake.scenarios.joint_pd`.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from dsrl_drake.core.checks import as_float_array
from dsrl_drake.learning.costs import TrajectoryBatch
from dsrl_drake.policies.dmp import Dmp

__all__ = ["NumpyDmpBackend", "variable_gain_pd_torque"]


def variable_gain_pd_torque(q_d, qd_d, K, q, qd, xi, k_min=0.0, k_max=np.inf,
                            tau_ff=None) -> tuple[np.ndarray, np.ndarray]:
    """Buchli Eq. (20): ``T = K (q_d - q) + xi sqrt(K) (qd_d - qd) + T_ff`` per joint.

    ``K`` is first clipped to ``[k_min, k_max]`` (Buchli note 3; ``k_min >= 0`` keeps
    ``sqrt(K)`` real). Everything broadcasts over leading axes; returns ``(tau,
    K_applied)``. Units: K in Nm/rad, xi in Nm s/rad per sqrt(Nm/rad) (so that
    ``xi sqrt(K)`` is a damping in Nm s/rad), torques in Nm.
    """
    K = np.minimum(np.maximum(np.asarray(K, dtype=float), k_min), k_max)
    tau = K * (np.asarray(q_d) - q) + np.asarray(xi) * np.sqrt(K) * (np.asarray(qd_d) - qd)
    if tau_ff is not None:
        tau = tau + tau_ff
    return tau, K


class NumpyDmpBackend:
    """Kinematic backend: perfect tracking of the DMP reference (fast, for tests/studies).

    ``run(thetas (N, P), seeds=None)`` returns a :class:`TrajectoryBatch` with ``x`` =
    the reference positions ``(N, 1, T+1, n)``, ``velocities`` the reference velocities,
    ``stiffness`` the clipped gains of steps 0..T-1, ``policy_states`` the phases
    ``(N, 1, T, 1)`` and, with ``fk`` (``(..., n) -> (..., 3)``), ``extras["ee"]``. The
    Drake backend of :mod:`dsrl_drake.scenarios.joint_pd` has the same layout with the
    measured trajectories.
    """

    def __init__(self, dmp: Dmp, fk: Callable[[np.ndarray], np.ndarray] | None = None):
        if not isinstance(dmp, Dmp):
            raise TypeError(f"dmp must be a Dmp, got {type(dmp).__name__}")
        self.dmp = dmp
        self.fk = fk
        self.n_params = dmp.n_params
        self.dt = dmp.dt
        self.n_steps = dmp.n_steps

    def run(self, thetas, seeds=None) -> TrajectoryBatch:
        th = as_float_array("thetas", thetas, ndim=2, shape=(self.n_params,), finite=False)
        bad = ~np.all(np.isfinite(th), axis=1)
        ro = self.dmp.rollout(np.where(bad[:, None], 0.0, th))
        N, T = th.shape[0], self.n_steps
        extras = {"q_d": ro.q[:, None].copy(), "qd_d": ro.qd[:, None].copy()}
        if self.fk is not None:
            extras["ee"] = np.asarray(self.fk(ro.q[:, None]), dtype=float)
        states = np.broadcast_to(self.dmp.learner_states(), (N, 1, T, 1)).copy()
        tb = TrajectoryBatch(x=ro.q[:, None], dt=self.dt, policy_states=states,
                             stiffness=ro.gains[:, None, :T], velocities=ro.qd[:, None],
                             extras=extras, failed=bad)
        for a in [tb.x, tb.velocities, tb.stiffness, *tb.extras.values()]:
            a[bad] = np.nan
        return tb

    def close(self) -> None:
        pass
