"""``CartesianImpedanceController``: Drake adapter of the planar Cartesian impedance law.

The law (Rey Sec. 6) lives in :mod:`dsrl_drake.plants.cartesian`
(:func:`~dsrl_drake.plants.cartesian.cartesian_impedance_torque`); this LeafSystem only
evaluates the robot model with Drake and moves numbers between ports, parameters
and the numpy core::

    tau = J_t^T (K e + D e_dot) + N^T (k_null (q_nom - q) - d_null v) - tau_g(q),
    K = diag(s, s, 10 s, k_y, k_rot, k_rot),  D = 2 zeta sqrt(K Lambda),  |tau| <= tau_max

on the task ``xi = [x1, x2, phi]`` (world x, world z, pitch about world -y) of a tool
frame, the out-of-plane y, roll and yaw held stiffly. Default damping: modal
("double diagonalization", exact damping ratio per mode of the linearized loop);
``damping_mode="diagonal"`` gives the decoupled approximation (see the core's
docstring for why ``"diagonal"`` with the full ``Lambda_ii`` is unsafe for this arm).
Pass ``time_step`` (the plant step) to cap the modal frequencies at
``OMEGA_DT_MAX / time_step`` so the sampled loop stays well damped: with the paper's
``10 s`` pitch stiffness the pitch mode of the iiwa + shovel reaches ~200 rad/s at
``s = 400`` N/m and ~310 rad/s at ``s = 1000`` (unstable beyond ``omega dt ~ 0.83``,
i.e. for ``dt`` > 4 ms at ``s = 400``).

Ports
-----
=========  =====================  =====  =============================================
direction  name                   size   meaning
=========  =====================  =====  =============================================
input      ``x_ref``              2      reference ``[x1, x2]`` (world x, z), m
input      ``phi_ref``            1      reference pitch, rad
input      ``v_ref``              2      reference rate ``[x1_dot, x2_dot]``, m/s
input      ``omega_ref``          1      reference pitch rate, rad/s
input      ``stiffness``          1      scalar stiffness ``s``, N/m (clamped to
                                         ``[s_min, s_max]``; negative is an error)
input      ``state``              2n     robot state ``[q, v]`` (e.g. the plant's
                                         ``get_state_output_port(iiwa)``)
output     ``actuation``          n      joint torques (actuator order), Nm
output     ``task_state``         6      ``[x1, x2, phi, x1_dot, x2_dot, phi_dot]`` of the
                                         tool frame (``phi`` in (-pi, pi])
output     ``applied_stiffness``  1      ``clip(s, s_min, s_max)``
=========  =====================  =====  =============================================

Model evaluation: the controller owns a Context of a *model plant* (``plant``, e.g.
:func:`dsrl_drake.scenarios.models.make_control_plant`: the arm with the shovel welded,
nothing else, so the empty shovel's weight is compensated and pebbles never enter
the mass matrix). Each evaluation writes ``[q, v]`` into that Context and calls
``CalcPoseInWorld``, ``CalcJacobianSpatialVelocity``, ``CalcMassMatrix`` and
``CalcGravityGeneralizedForces``. The scratch Context is shared by all Contexts of
this system (fine for the single-threaded Simulator; build one diagram per worker).

Timing: no state, direct feedthrough ``state -> actuation`` (no algebraic loop: a
MultibodyPlant's state output does not depend on its actuation input). With a
discrete MultibodyPlant (time step ``dt``) the plant samples its actuation input
once per step, at the step's start state, so the controller runs at the plant's
time step as a zero-order hold of ``tau(x_k)`` -- no extra delay and no separate
period to keep in sync. (With a continuous plant it would be evaluated at every
integrator stage.)

Caching (narrow prerequisites): *model* (prerequisite: ``state`` only), *gains*
(the gains parameter only; validated once per change), *torques* (model, gains,
``q_nominal``, and the five reference inputs). ``task_state`` depends on the model
entry only, ``applied_stiffness`` on ``stiffness`` and the gains.

Parameters (numeric, in the Context, so a rollout changes them without a rebuild):
``gains`` (:class:`~dsrl_drake.plants.cartesian.CartesianImpedanceGains` packed in
:data:`~dsrl_drake.plants.cartesian.GAIN_NAMES` order) and ``q_nominal`` (n).

Errors: a non-finite reference or state, or a negative / non-finite stiffness,
raises ``ValueError`` naming the port, the value and the time.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import Frame, JacobianWrtVariable
from pydrake.systems.framework import (
    BasicVector,
    Context,
    InputPort,
    LeafSystem,
    NumericParameterIndex,
    OutputPort,
    ValueProducer,
)

from dsrl_drake.core.checks import as_float_array, check_positive
from dsrl_drake.plants.cartesian import (
    DAMPING_MODES,
    INERTIA_MODES,
    CartesianImpedanceGains,
    ImpedanceResult,
    cartesian_impedance_torque,
    clamp_stiffness,
    planar_pose,
    task_jacobian,
    task_velocity,
)
from dsrl_drake.systems.context import own_context

__all__ = ["OMEGA_DT_MAX", "CartesianImpedanceController"]

#: Largest ``omega * dt`` the ``time_step`` argument allows (modal damping with an
#: explicit control force is stable below 0.83 and well behaved below ~0.5).
OMEGA_DT_MAX = 0.4

_REFERENCE_PORTS: tuple[tuple[str, int], ...] = (
    ("x_ref", 2), ("phi_ref", 1), ("v_ref", 2), ("omega_ref", 1), ("stiffness", 1))


class CartesianImpedanceController(LeafSystem):
    """Planar variable-stiffness Cartesian impedance controller (Rey Sec. 6).

    Parameters
    ----------
    plant : MultibodyPlant
        Finalized model plant of the robot (with its tool welded), with
        ``num_positions == num_velocities == num_actuators == n`` and an invertible
        actuation matrix (e.g. :func:`dsrl_drake.scenarios.models.make_control_plant`). Must
        outlive the controller.
    tool_frame : Frame
        The controlled frame of ``plant`` (e.g. ``shovel::shovel_tcp``).
    gains : CartesianImpedanceGains or mapping, optional
        Default gains (a mapping overrides fields of the defaults).
    q_nominal : array (n,), optional
        Default nullspace posture (default: the plant's default positions).
    torque_limits : array (n,), optional
        Symmetric torque limits (default: the plant's effort limits; ``inf`` entries
        disable clipping of a joint).
    damping_mode : {"double_diagonalization", "diagonal"}
    inertia_mode : {"full", "decoupled"}
        See :mod:`dsrl_drake.plants.cartesian`.
    R0 : array (3, 3), optional
        Tool orientation in world at ``phi = 0`` (default identity: the shovel TCP).
    reg : float
        Regularization of the task inertia.
    time_step : float, optional
        The plant step the controller is sampled at. When given, the default gains'
        ``omega_max`` becomes ``min(omega_max, OMEGA_DT_MAX / time_step)``
        (:data:`OMEGA_DT_MAX` = 0.4), so every closed-loop mode is resolved by the
        sampled loop (see :mod:`dsrl_drake.plants.cartesian`); gains set later through the
        Context are used as given.
    """

    def __init__(
        self,
        plant: MultibodyPlant,
        tool_frame: Frame,
        *,
        gains: CartesianImpedanceGains | Mapping[str, float] | None = None,
        q_nominal: Sequence[float] | None = None,
        torque_limits: Sequence[float] | None = None,
        damping_mode: str = "double_diagonalization",
        inertia_mode: str = "full",
        R0: Any = None,
        reg: float = 1e-9,
        time_step: float | None = None,
    ) -> None:
        super().__init__()
        if not isinstance(plant, MultibodyPlant):
            raise TypeError(f"plant must be a MultibodyPlant, got {type(plant).__name__}")
        if not plant.is_finalized():
            raise ValueError("plant must be finalized")
        n = plant.num_velocities()
        if plant.num_positions() != n or plant.num_actuators() != n or n == 0:
            raise ValueError(
                f"plant must have num_positions == num_velocities == num_actuators > 0 (a "
                f"fixed-base arm model without free bodies); got {plant.num_positions()}, "
                f"{n}, {plant.num_actuators()}. Use a separate model plant "
                "(dsrl_drake.scenarios.models.make_control_plant) for the controller.")
        try:
            own = plant.GetFrameByName(tool_frame.name(), tool_frame.model_instance())
        except RuntimeError as exc:
            raise ValueError(f"tool_frame {tool_frame.scoped_name()!r} is not a frame of "
                             "plant") from exc
        if own.index() != tool_frame.index():
            raise ValueError(f"tool_frame {tool_frame.scoped_name()!r} is not a frame of plant")
        if damping_mode not in DAMPING_MODES:
            raise ValueError(f"damping_mode must be one of {DAMPING_MODES}, got {damping_mode!r}")
        if inertia_mode not in INERTIA_MODES:
            raise ValueError(f"inertia_mode must be one of {INERTIA_MODES}, got {inertia_mode!r}")
        self.n = n
        self._plant = plant
        self._tool = own
        self._world = plant.world_frame()
        self._plant_context = plant.CreateDefaultContext()
        self.damping_mode = damping_mode
        self.inertia_mode = inertia_mode
        self._reg = float(reg)
        self._R0 = None if R0 is None else as_float_array("R0", R0, ndim=2, shape=(3, 3))

        B = plant.MakeActuationMatrix()
        self._B_inv = None if np.array_equal(B, np.eye(n)) else np.linalg.inv(B)
        if torque_limits is None:
            torque_limits = plant.GetEffortUpperLimits()
        self.torque_limits = as_float_array("torque_limits", torque_limits, ndim=1, shape=(n,),
                                            finite=False).copy()
        if np.any(np.isnan(self.torque_limits)) or np.any(self.torque_limits <= 0):
            raise ValueError(f"torque_limits must be positive, got {self.torque_limits}")

        default_gains = self._as_gains(gains)
        self.time_step = None
        if time_step is not None:
            self.time_step = check_positive("time_step", time_step)
            default_gains = default_gains.replace(
                omega_max=min(default_gains.omega_max, OMEGA_DT_MAX / self.time_step))
        if q_nominal is None:
            q_nominal = plant.GetPositions(self._plant_context)
        q_nominal = as_float_array("q_nominal", q_nominal, ndim=1, shape=(n,))

        # ---------------------------------------------------------- parameters
        self.gains_index = self.DeclareNumericParameter(BasicVector(default_gains.to_vector()))
        self.q_nominal_index = self.DeclareNumericParameter(BasicVector(q_nominal))
        gains_ticket = self.numeric_parameter_ticket(NumericParameterIndex(self.gains_index))
        qnom_ticket = self.numeric_parameter_ticket(NumericParameterIndex(self.q_nominal_index))

        # ---------------------------------------------------------------- ports
        self._ref_ports: dict[str, InputPort] = {
            name: self.DeclareVectorInputPort(name, size) for name, size in _REFERENCE_PORTS}
        self._state_port = self.DeclareVectorInputPort("state", 2 * n)

        # ---------------------------------------------------------------- cache
        self._gains_cache = self.DeclareCacheEntry(
            description="validated gains",
            value_producer=ValueProducer(
                allocate=lambda: AbstractValue.Make(default_gains), calc=self._calc_gains),
            prerequisites_of_calc={gains_ticket})
        self._model_cache = self.DeclareCacheEntry(
            description="robot model at the state (J, M, tau_g, tool pose)",
            value_producer=ValueProducer(
                allocate=lambda: AbstractValue.Make({}), calc=self._calc_model),
            prerequisites_of_calc={self.input_port_ticket(self._state_port.get_index())})
        torque_prereqs = {self._model_cache.ticket(), self._gains_cache.ticket(), qnom_ticket}
        torque_prereqs |= {self.input_port_ticket(p.get_index())
                           for p in self._ref_ports.values()}
        self._torque_cache = self.DeclareCacheEntry(
            description="impedance law result",
            value_producer=ValueProducer(
                allocate=lambda: AbstractValue.Make(object()), calc=self._calc_torques),
            prerequisites_of_calc=torque_prereqs)

        self._actuation_port = self.DeclareVectorOutputPort(
            "actuation", n, self._calc_actuation,
            prerequisites_of_calc={self._torque_cache.ticket()})
        self._task_state_port = self.DeclareVectorOutputPort(
            "task_state", 6, self._calc_task_state,
            prerequisites_of_calc={self._model_cache.ticket()})
        self._stiffness_port = self.DeclareVectorOutputPort(
            "applied_stiffness", 1, self._calc_applied_stiffness,
            prerequisites_of_calc={
                self.input_port_ticket(self._ref_ports["stiffness"].get_index()),
                self._gains_cache.ticket()})

    # ------------------------------------------------------------------ ports
    def get_state_input_port(self) -> InputPort:
        """The ``state`` input (size 2n)."""
        return self._state_port

    def get_reference_input_port(self, name: str) -> InputPort:
        """One of ``x_ref``, ``phi_ref``, ``v_ref``, ``omega_ref``, ``stiffness``."""
        if name not in self._ref_ports:
            raise ValueError(f"name must be one of {list(self._ref_ports)}, got {name!r}")
        return self._ref_ports[name]

    def get_actuation_output_port(self) -> OutputPort:
        """The ``actuation`` output (size n)."""
        return self._actuation_port

    def get_task_state_output_port(self) -> OutputPort:
        """The ``task_state`` output (size 6)."""
        return self._task_state_port

    @property
    def plant(self) -> MultibodyPlant:
        """The model plant."""
        return self._plant

    @property
    def tool_frame(self) -> Frame:
        """The controlled frame."""
        return self._tool

    # ------------------------------------------------------------- parameters
    def _my_context(self, context: Context) -> Context:
        return own_context(self, context)

    @staticmethod
    def _as_gains(gains: CartesianImpedanceGains | Mapping[str, float] | None
                  ) -> CartesianImpedanceGains:
        if gains is None:
            return CartesianImpedanceGains()
        if isinstance(gains, CartesianImpedanceGains):
            return gains
        if isinstance(gains, Mapping):
            return CartesianImpedanceGains().replace(**dict(gains))
        raise TypeError(f"gains must be CartesianImpedanceGains or a mapping, got "
                        f"{type(gains).__name__}")

    def set_gains(self, context: Context,
                  gains: CartesianImpedanceGains | Mapping[str, float]) -> None:
        """Set the gains in ``context`` (own or root Context).

        A mapping changes only the named fields of the Context's current gains.
        Invalid values raise ``ValueError`` naming the field.
        """
        ctx = self._my_context(context)
        if isinstance(gains, Mapping):
            gains = self.get_gains(ctx).replace(**dict(gains))
        gains = self._as_gains(gains)
        ctx.get_mutable_numeric_parameter(self.gains_index).SetFromVector(gains.to_vector())

    def get_gains(self, context: Context) -> CartesianImpedanceGains:
        """The gains stored in ``context`` (own or root Context)."""
        vec = self._my_context(context).get_numeric_parameter(self.gains_index).CopyToVector()
        return CartesianImpedanceGains.from_vector(vec)

    def set_q_nominal(self, context: Context, q_nominal: Sequence[float]) -> None:
        """Set the nullspace posture (n,) in ``context`` (own or root Context)."""
        q = as_float_array("q_nominal", q_nominal, ndim=1, shape=(self.n,))
        self._my_context(context).get_mutable_numeric_parameter(
            self.q_nominal_index).SetFromVector(q)

    def get_q_nominal(self, context: Context) -> np.ndarray:
        """The nullspace posture stored in ``context``."""
        return self._my_context(context).get_numeric_parameter(
            self.q_nominal_index).CopyToVector()

    def result(self, context: Context) -> ImpedanceResult:
        """The full :class:`~dsrl_drake.plants.cartesian.ImpedanceResult` at ``context``
        (its own or the root Context)."""
        return self._torque_cache.Eval(self._my_context(context))

    # ------------------------------------------------------------------- calc
    def _calc_gains(self, context: Context, value: AbstractValue) -> None:
        vec = context.get_numeric_parameter(self.gains_index).CopyToVector()
        try:
            value.set_value(CartesianImpedanceGains.from_vector(vec))
        except (TypeError, ValueError) as exc:
            raise ValueError(f"CartesianImpedanceController: invalid gains parameter: {exc}"
                             ) from exc

    def _calc_model(self, context: Context, value: AbstractValue) -> None:
        x = self._state_port.Eval(context)
        if not np.all(np.isfinite(x)):
            raise ValueError(f"CartesianImpedanceController: input port 'state' has "
                             f"non-finite values {x} at time {context.get_time()}")
        plant, ctx, tool, world = self._plant, self._plant_context, self._tool, self._world
        plant.SetPositionsAndVelocities(ctx, x)
        X = tool.CalcPoseInWorld(ctx)
        J = plant.CalcJacobianSpatialVelocity(ctx, JacobianWrtVariable.kV, tool,
                                              np.zeros(3), world, world)
        n = self.n
        value.set_value({
            "q": x[:n], "v": x[n:], "J": J, "M": plant.CalcMassMatrix(ctx),
            "tau_g": plant.CalcGravityGeneralizedForces(ctx),
            "p": X.translation(), "R": X.rotation().matrix()})

    def _calc_torques(self, context: Context, value: AbstractValue) -> None:
        m = self._model_cache.Eval(context)
        gains = self._gains_cache.Eval(context)
        p = self._ref_ports
        q_nom = context.get_numeric_parameter(self.q_nominal_index).get_value()
        try:  # the core validates the references (finite; stiffness >= 0) by port name
            result = cartesian_impedance_torque(
                q=m["q"], v=m["v"], J_spatial=m["J"], M=m["M"], tau_g=m["tau_g"],
                p_WT=m["p"], R_WT=m["R"], x_ref=p["x_ref"].Eval(context),
                phi_ref=p["phi_ref"].Eval(context)[0], v_ref=p["v_ref"].Eval(context),
                omega_ref=p["omega_ref"].Eval(context)[0],
                stiffness=p["stiffness"].Eval(context)[0], gains=gains, q_nominal=q_nom,
                torque_limits=self.torque_limits, R0=self._R0,
                damping_mode=self.damping_mode, inertia_mode=self.inertia_mode,
                reg=self._reg)
        except ValueError as exc:
            raise ValueError(f"CartesianImpedanceController at time {context.get_time()}: "
                             f"input port {exc}") from exc
        value.set_value(result)

    def _calc_actuation(self, context: Context, output: BasicVector) -> None:
        tau = self._torque_cache.Eval(context).tau
        output.SetFromVector(tau if self._B_inv is None else self._B_inv @ tau)

    def _calc_task_state(self, context: Context, output: BasicVector) -> None:
        m = self._model_cache.Eval(context)
        xi = planar_pose(m["p"], m["R"], self._R0)
        xi_dot = task_velocity(task_jacobian(m["J"]), m["v"])[:3]
        output.SetFromVector(np.concatenate([xi, xi_dot]))

    def _calc_applied_stiffness(self, context: Context, output: BasicVector) -> None:
        gains = self._gains_cache.Eval(context)
        s = self._ref_ports["stiffness"].Eval(context)
        try:
            output.SetFromVector(np.atleast_1d(clamp_stiffness(s, gains.s_min, gains.s_max)))
        except ValueError as exc:
            raise ValueError(f"CartesianImpedanceController: input port 'stiffness': {exc} "
                             f"(time {context.get_time()})") from exc
