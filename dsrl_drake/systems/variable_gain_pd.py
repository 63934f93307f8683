"""``VariableGainPdController``: Buchli Eq. (20) as a Drake LeafSystem.

A thin adapter over :func:`dsrl_drake.plants.joint_pd.variable_gain_pd_torque`, per joint::

    K   = clip(K_P, k_min, k_max)                       (Buchli note 3)
    tau = K (q_d - q) + xi sqrt(K) (qd_d - qd) + T_ff,  T_ff = -tau_g(q)

``tau_g`` is the model plant's ``CalcGravityGeneralizedForces`` (the generalized
gravity force on the right-hand side of ``M vdot + C = tau_g + B u``), so ``T_ff``
is gravity compensation; the torque goes to the actuators as ``u = B^-1 tau``.
Units: gains in Nm/rad, ``xi`` in Nm s/rad per sqrt(Nm/rad) (``xi sqrt(K)`` is the
damping in Nm s/rad; critical damping of a joint of inertia ``I`` is ``xi = 2
sqrt(I)``), torques in Nm.

Ports
-----
=========  ==================  =====  ==============================================
direction  name                size   meaning
=========  ==================  =====  ==============================================
input      ``q_d``             n      reference positions (rad)
input      ``qd_d``            n      reference velocities (rad/s)
input      ``K_P``             n      proportional gains before clipping (Nm/rad)
input      ``state``           2n     plant state ``[q, v]``
output     ``actuation``       n      actuator torques ``u`` (Nm); feedthrough of all
output     ``applied_gains``   n      the clipped gains (feedthrough of ``K_P``)
output     ``feedforward``     n      ``T_ff`` (feedthrough of ``state``)
=========  ==================  =====  ==============================================

Numeric parameters (changeable per rollout through the Context): ``xi_index`` (n),
``bounds_index`` (``[k_min (n), k_max (n)]``), ``ff_scale_index`` (1; 1 = gravity
compensation on, 0 = off; scales ``T_ff``).

Timing: stateless, direct feedthrough; with a discrete plant the actuation is
sampled at each step's start state (zero-order hold, no extra delay, no algebraic
loop), as in :mod:`dsrl_drake.systems.impedance`.

Model evaluation: a scratch Context of the model plant is shared by all Contexts of
this system (fine for one single-threaded Simulator; build one diagram per worker).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.framework import BasicVector, Context, InputPort, LeafSystem, OutputPort

from dsrl_drake.core.checks import check_int
from dsrl_drake.plants.joint_pd import variable_gain_pd_torque
from dsrl_drake.systems.context import own_context

__all__ = ["VariableGainPdController"]


def _per_joint(name: str, value, n: int, *, allow_inf: bool = False) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0:
        arr = np.full(n, float(arr))
    if arr.shape != (n,):
        raise ValueError(f"{name} must be a number or have shape ({n},), got {arr.shape}")
    if np.any(np.isnan(arr)) or (not allow_inf and not np.all(np.isfinite(arr))):
        raise ValueError(f"{name} must be {'not NaN' if allow_inf else 'finite'}, got {arr}")
    return arr


def _check_bounds(k_min: np.ndarray, k_max: np.ndarray) -> None:
    if np.any(k_min < 0) or np.any(k_max < k_min) or not np.all(np.isfinite(k_min)):
        raise ValueError(f"gain bounds must satisfy 0 <= k_min <= k_max (k_min finite), got "
                         f"k_min = {k_min}, k_max = {k_max}")


class VariableGainPdController(LeafSystem):
    """Joint PD with time-varying gains, damping ``xi sqrt(K_P)`` (Buchli Eq. (20)).

    Parameters
    ----------
    plant : MultibodyPlant, optional
        Finalized model plant of the robot (``num_positions == num_velocities ==
        num_actuators == n``, invertible actuation matrix). Supplies ``T_ff = -tau_g(q)``
        and the actuation map; must outlive the controller. Without a plant, ``n`` is
        required, ``T_ff = 0`` and the actuation is the joint torque itself.
    n : int, optional
        Number of joints (checked against the plant when both are given).
    xi : float or array (n,)
        Damping multipliers (>= 0).
    k_min, k_max : float or array (n,)
        Gain bounds, ``0 <= k_min <= k_max`` (``k_max`` may be inf).
    gravity_compensation : bool
        Default of the ``ff_scale`` parameter (1 or 0).
    """

    def __init__(self, plant: MultibodyPlant | None = None, *, n: int | None = None,
                 xi: float | Sequence[float] = 0.0, k_min: float | Sequence[float] = 0.0,
                 k_max: float | Sequence[float] = np.inf,
                 gravity_compensation: bool = True) -> None:
        super().__init__()
        if plant is not None:
            if not isinstance(plant, MultibodyPlant):
                raise TypeError(f"plant must be a MultibodyPlant, got {type(plant).__name__}")
            if not plant.is_finalized():
                raise ValueError("plant must be finalized")
            nv = plant.num_velocities()
            if plant.num_positions() != nv or plant.num_actuators() != nv:
                raise ValueError(f"plant must have num_positions == num_velocities == "
                                 f"num_actuators, got {plant.num_positions()}, {nv}, "
                                 f"{plant.num_actuators()}")
            if n is not None and check_int("n", n, minimum=1) != nv:
                raise ValueError(f"n = {n} does not match the plant's {nv} velocities")
            n = nv
            B = plant.MakeActuationMatrix()
            if np.linalg.matrix_rank(B) != n:
                raise ValueError("the plant's actuation matrix must be invertible")
            self._B_inv = None if np.array_equal(B, np.eye(n)) else np.linalg.inv(B)
            self._plant = plant
            self._plant_context = plant.CreateDefaultContext()
        else:
            if n is None:
                raise ValueError("n is required without a plant")
            n = check_int("n", n, minimum=1)
            self._B_inv = None
            self._plant = None
            self._plant_context = None
        if not isinstance(gravity_compensation, (bool, np.bool_)):
            raise TypeError(f"gravity_compensation must be a bool, got {gravity_compensation!r}")
        self.n = n
        xi = _per_joint("xi", xi, n)
        if np.any(xi < 0):
            raise ValueError(f"xi must be non-negative, got {xi}")
        k_min = _per_joint("k_min", k_min, n)
        k_max = _per_joint("k_max", k_max, n, allow_inf=True)
        _check_bounds(k_min, k_max)
        self.xi_index = self.DeclareNumericParameter(BasicVector(xi))
        self.bounds_index = self.DeclareNumericParameter(BasicVector(np.r_[k_min, k_max]))
        self.ff_scale_index = self.DeclareNumericParameter(
            BasicVector([1.0 if gravity_compensation else 0.0]))
        self._q_d = self.DeclareVectorInputPort("q_d", n)
        self._qd_d = self.DeclareVectorInputPort("qd_d", n)
        self._gains = self.DeclareVectorInputPort("K_P", n)
        self._state = self.DeclareVectorInputPort("state", 2 * n)
        params = self.all_parameters_ticket()
        tick = self.input_port_ticket
        self.DeclareVectorOutputPort(
            "actuation", n, self._calc_actuation,
            prerequisites_of_calc={tick(p.get_index()) for p in
                                   (self._q_d, self._qd_d, self._gains, self._state)} | {params})
        self.DeclareVectorOutputPort(
            "applied_gains", n, self._calc_applied_gains,
            prerequisites_of_calc={tick(self._gains.get_index()), params})
        self.DeclareVectorOutputPort(
            "feedforward", n, self._calc_feedforward,
            prerequisites_of_calc={tick(self._state.get_index()), params})

    # ------------------------------------------------------------------ ports
    def get_q_d_input_port(self) -> InputPort:
        return self._q_d

    def get_qd_d_input_port(self) -> InputPort:
        return self._qd_d

    def get_gains_input_port(self) -> InputPort:
        return self._gains

    def get_state_input_port(self) -> InputPort:
        return self._state

    def get_actuation_output_port(self) -> OutputPort:
        return self.GetOutputPort("actuation")

    def get_applied_gains_output_port(self) -> OutputPort:
        return self.GetOutputPort("applied_gains")

    def get_feedforward_output_port(self) -> OutputPort:
        return self.GetOutputPort("feedforward")

    # ------------------------------------------------------------- parameters
    def get_params(self, context: Context) -> dict[str, np.ndarray | float]:
        """``{"xi", "k_min", "k_max", "ff_scale"}`` from ``context`` (own or root)."""
        c = own_context(self, context)
        b = c.get_numeric_parameter(self.bounds_index).CopyToVector()
        return {"xi": c.get_numeric_parameter(self.xi_index).CopyToVector(),
                "k_min": b[: self.n], "k_max": b[self.n:],
                "ff_scale": float(c.get_numeric_parameter(self.ff_scale_index).GetAtIndex(0))}

    def set_xi(self, context: Context, xi) -> None:
        """Set the damping multipliers (>= 0) in ``context`` (own or root)."""
        xi = _per_joint("xi", xi, self.n)
        if np.any(xi < 0):
            raise ValueError(f"xi must be non-negative, got {xi}")
        own_context(self, context).get_mutable_numeric_parameter(self.xi_index) \
            .SetFromVector(xi)

    def set_gain_bounds(self, context: Context, k_min, k_max) -> None:
        """Set ``0 <= k_min <= k_max`` in ``context`` (own or root)."""
        k_min = _per_joint("k_min", k_min, self.n)
        k_max = _per_joint("k_max", k_max, self.n, allow_inf=True)
        _check_bounds(k_min, k_max)
        own_context(self, context).get_mutable_numeric_parameter(self.bounds_index) \
            .SetFromVector(np.r_[k_min, k_max])

    def set_gravity_compensation(self, context: Context, on: bool) -> None:
        """Switch ``T_ff`` on (True) or off in ``context`` (own or root)."""
        if not isinstance(on, (bool, np.bool_)):
            raise TypeError(f"on must be a bool, got {on!r}")
        own_context(self, context).get_mutable_numeric_parameter(self.ff_scale_index) \
            .SetAtIndex(0, 1.0 if on else 0.0)

    # ------------------------------------------------------------------- calc
    def _feedforward(self, context: Context, q: np.ndarray) -> np.ndarray:
        scale = context.get_numeric_parameter(self.ff_scale_index).GetAtIndex(0)
        if self._plant is None or scale == 0.0:
            return np.zeros(self.n)
        self._plant.SetPositions(self._plant_context, q)
        return -scale * self._plant.CalcGravityGeneralizedForces(self._plant_context)

    def _check(self, context: Context, ports) -> None:
        for port in ports:
            val = port.Eval(context)
            if not np.all(np.isfinite(val)):
                raise ValueError(f"VariableGainPdController: input port {port.get_name()!r} "
                                 f"has non-finite values {val} at time {context.get_time()}")

    def _calc_actuation(self, context: Context, output: BasicVector) -> None:
        n = self.n
        x = self._state.Eval(context)
        q, v = x[:n], x[n:]
        b = context.get_numeric_parameter(self.bounds_index).value()
        xi = context.get_numeric_parameter(self.xi_index).value()
        if not np.all(np.isfinite(x)):
            self._check(context, (self._state,))
        tau, _ = variable_gain_pd_torque(self._q_d.Eval(context), self._qd_d.Eval(context),
                                         self._gains.Eval(context), q, v, xi, b[:n], b[n:],
                                         self._feedforward(context, q))
        if not np.all(np.isfinite(tau)):
            self._check(context, (self._q_d, self._qd_d, self._gains))
            raise ValueError(f"VariableGainPdController: non-finite torque {tau} at time "
                             f"{context.get_time()}")
        output.SetFromVector(tau if self._B_inv is None else self._B_inv @ tau)

    def _calc_applied_gains(self, context: Context, output: BasicVector) -> None:
        n = self.n
        K = self._gains.Eval(context)
        if not np.all(np.isfinite(K)):
            self._check(context, (self._gains,))
        b = context.get_numeric_parameter(self.bounds_index).value()
        output.SetFromVector(np.minimum(np.maximum(K, b[:n]), b[n:]))

    def _calc_feedforward(self, context: Context, output: BasicVector) -> None:
        x = self._state.Eval(context)
        if not np.all(np.isfinite(x)):
            self._check(context, (self._state,))
        output.SetFromVector(self._feedforward(context, x[: self.n]))

