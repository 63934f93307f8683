"""``DmpSystem``: a DMP with gain schedules (Buchli Eq. (14)-(22)) as a Drake LeafSystem.

A thin adapter over :class:`dsrl_drake.policies.dmp.Dmp`: the discrete update is
:meth:`Dmp.step_forced` with the forcing of Eq. (16) and the gain output that of
:meth:`Dmp.gains` (basis features on the ``dt`` grid tabulated once with the numpy
core), so a Diagram reproduces :meth:`Dmp.rollout` to round-off.

Ports
-----
=========  ==========  =====  ==========================================================
direction  name        size   meaning
=========  ==========  =====  ==========================================================
output     ``q_d``     n      reference joint positions ``q_d,i`` (rad), Eq. (19)
output     ``qd_d``    n      reference joint velocities ``tau v_i`` (rad/s), Eq. (19)
output     ``K_P``     n      gains ``g_K(s(t))^T theta_K`` clipped to ``[k_min, k_max]``
                              (Nm/rad), Eq. (21)-(22)
output     ``phase``   1      ``s(t) = exp(-alpha_s tau t)``, Eq. (15)
=========  ==========  =====  ==========================================================

No inputs: the DMP is open loop (its phase is the Context time). ``q_d``/``qd_d`` depend
on the discrete state only, ``K_P``/``phase`` on the time (and theta), so nothing
feeds through.

State and timing: discrete state ``[q (n), v (n)]`` (v the DMP's internal velocity,
``qd_d = tau v``), default ``[q0, 0]``, one periodic update every ``dmp.dt`` from
t = 0: ``(q_i, v_i) -> Dmp.step(q_i, v_i, t_i, theta)``. Wired to a discrete
``MultibodyPlant`` with the same time step, every update at ``t_i`` reads the
pre-update Context, so the controller sees ``q_d,i, qd_d,i, K_P(s_i)`` together with
the plant state ``x_i`` -- the indexing of :meth:`Dmp.rollout`.

Parameter: theta ``(P,)`` is the numeric parameter ``theta_index`` (default
``dmp.theta``); :meth:`DmpSystem.set_theta` changes it per rollout without a rebuild.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from pydrake.systems.framework import (
    BasicVector,
    Context,
    DiscreteValues,
    LeafSystem,
    NumericParameterIndex,
    OutputPort,
)

from dsrl_drake.core.checks import as_float_array
from dsrl_drake.policies.dmp import Dmp
from dsrl_drake.systems.context import own_context

__all__ = ["DmpSystem"]


class DmpSystem(LeafSystem):
    """Open-loop DMP reference and gain-schedule generator (Buchli Eq. (14)-(22)).

    Parameters
    ----------
    dmp : Dmp
        The DMP (structure, start, goal, ``dt``, gain bounds); its ``theta`` is the
        default of the ``theta`` parameter.

    Notes
    -----
    double only. A non-finite theta is rejected by :meth:`set_theta`.
    """

    def __init__(self, dmp: Dmp) -> None:
        super().__init__()
        if not isinstance(dmp, Dmp):
            raise TypeError(f"dmp must be a Dmp, got {type(dmp).__name__}")
        self.dmp = dmp
        n = dmp.n_dofs
        self.n_dofs = n
        self.n_params = dmp.n_params
        self.dt = dmp.dt
        self.theta_index = self.DeclareNumericParameter(BasicVector(dmp.theta))
        self._state_index = self.DeclareDiscreteState(
            BasicVector(np.concatenate([dmp.q0, np.zeros(n)])))
        state = {self.discrete_state_ticket(self._state_index)}
        timed = {self.time_ticket(),
                 self.numeric_parameter_ticket(NumericParameterIndex(self.theta_index))}
        tau = dmp.tau
        index = self._state_index

        def calc_q(context: Context, output: BasicVector) -> None:
            output.SetFromVector(context.get_discrete_state(index).value()[:n])

        def calc_qd(context: Context, output: BasicVector) -> None:
            output.SetFromVector(tau * context.get_discrete_state(index).value()[n:])

        self.DeclareVectorOutputPort("q_d", n, calc_q, prerequisites_of_calc=state)
        self.DeclareVectorOutputPort("qd_d", n, calc_qd, prerequisites_of_calc=state)
        self.DeclareVectorOutputPort("K_P", n, self._calc_gains, prerequisites_of_calc=timed)
        self.DeclareVectorOutputPort("phase", 1, self._calc_phase,
                                     prerequisites_of_calc={self.time_ticket()})
        self.DeclarePeriodicDiscreteUpdateEvent(period_sec=self.dt, offset_sec=0.0,
                                                update=self._update)
        # Basis features on the sample grid t_k = k dt (the times of every update of a
        # simulation started at t = 0), computed once with the numpy core; other times
        # fall back to evaluating the basis.
        s = dmp.phases
        self._ff_table = dmp.forcing_features(s) * dmp.amplitude[:, None, None]  # (n, T+1, B)
        self._gk_table = dmp.gain_features(s)                                    # (T+1, B_K)

    def _grid_index(self, t: float) -> int | None:
        k = int(round(t / self.dt))
        if 0 <= k <= self.dmp.n_steps and k * self.dt == t:
            return k
        return None

    def forcing(self, theta: np.ndarray, t: float) -> np.ndarray:
        """``g_t^T theta_ref`` per DOF at time ``t`` (Eq. (14), (16)), ``(n,)``."""
        k = self._grid_index(t)
        if k is None:
            return self.dmp.forcing(theta, self.dmp.phase(t))
        w = theta[self.dmp.traj_slice].reshape(self.n_dofs, self.dmp.n_basis)
        return np.einsum("db,db->d", w, self._ff_table[:, k])

    def gains(self, theta: np.ndarray, t: float) -> np.ndarray:
        """Clipped ``K_P`` at time ``t`` (Eq. (21)-(22)), ``(n,)``."""
        k = self._grid_index(t)
        if k is None:
            return self.dmp.gains(theta, self.dmp.phase(t))
        dm = self.dmp
        wk = theta[dm.gain_slice].reshape(self.n_dofs, dm.n_gain_basis)
        return np.minimum(np.maximum(wk @ self._gk_table[k], dm.k_min), dm.k_max)

    # ------------------------------------------------------------------ ports
    def get_q_d_output_port(self) -> OutputPort:
        """``q_d`` (n)."""
        return self.GetOutputPort("q_d")

    def get_qd_d_output_port(self) -> OutputPort:
        """``qd_d`` (n)."""
        return self.GetOutputPort("qd_d")

    def get_gains_output_port(self) -> OutputPort:
        """``K_P`` (n)."""
        return self.GetOutputPort("K_P")

    def get_phase_output_port(self) -> OutputPort:
        """``phase`` (1)."""
        return self.GetOutputPort("phase")

    # ------------------------------------------------------------- parameters
    def set_theta(self, context: Context, theta: Sequence[float]) -> None:
        """Set theta ``(P,)`` in ``context`` (own or root Context)."""
        theta = as_float_array("theta", theta, ndim=1, shape=(self.n_params,))
        own_context(self, context).get_mutable_numeric_parameter(
            self.theta_index).SetFromVector(theta)

    def get_theta(self, context: Context) -> np.ndarray:
        """A copy of theta from ``context`` (own or root)."""
        return own_context(self, context).get_numeric_parameter(
            self.theta_index).CopyToVector()

    # ------------------------------------------------------------------ state
    def set_initial_state(self, context: Context, q: Sequence[float] | None = None,
                          qd: Sequence[float] | None = None) -> None:
        """Set the DMP state (default: ``q0`` at rest) in ``context`` (own or root).

        ``qd`` is the reference velocity (rad/s); the stored ``v`` is ``qd / tau``.
        """
        n = self.n_dofs
        q = self.dmp.q0 if q is None else as_float_array("q", q, ndim=1, shape=(n,))
        qd = np.zeros(n) if qd is None else as_float_array("qd", qd, ndim=1, shape=(n,))
        own_context(self, context).get_mutable_discrete_state(self._state_index) \
            .SetFromVector(np.concatenate([q, qd / self.dmp.tau]))

    def get_state(self, context: Context) -> np.ndarray:
        """A copy of the discrete state ``[q, v]`` (own or root Context)."""
        return own_context(self, context).get_discrete_state(self._state_index).CopyToVector()

    # ------------------------------------------------------------------- calc
    def _calc_gains(self, context: Context, output: BasicVector) -> None:
        theta = context.get_numeric_parameter(self.theta_index).value()
        output.SetFromVector(self.gains(theta, context.get_time()))

    def _calc_phase(self, context: Context, output: BasicVector) -> None:
        output.SetFromVector([float(self.dmp.phase(context.get_time()))])

    def _update(self, context: Context, discrete_state: DiscreteValues) -> None:
        """Eq. (14) / (19): one :meth:`Dmp.step` from the Context time."""
        n = self.n_dofs
        z = context.get_discrete_state(self._state_index).value()
        theta = context.get_numeric_parameter(self.theta_index).value()
        q, v = self.dmp.step_forced(z[:n], z[n:], self.forcing(theta, context.get_time()))
        discrete_state.get_mutable_vector(self._state_index).SetFromVector(
            np.concatenate([q, v]))
