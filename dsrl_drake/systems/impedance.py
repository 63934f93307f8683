"""``VariableImpedanceController``: Rey Eq. (33) as a Drake LeafSystem.

A thin adapter over :func:`dsrl_drake.plants.point_mass.impedance_force` (the same
arithmetic, :func:`dsrl_drake.plants.point_mass.impedance_force_unchecked`)::

    s_applied = clamp(s, s_min, s_max)
    u = diag(s_applied) (x_ref - q) + diag(2 sqrt(s_applied m)) (v_ref - v)

Ports (the project's port table, ``DESIGN.md``):

=========  =====================  ==================================================
direction  name                   size / meaning
=========  =====================  ==================================================
input      ``x_ref``              ``dims``: reference position x^ref_{i-1}
input      ``v_ref``              ``dims``: reference velocity v^ref_i = GMR(x^ref_{i-1})
input      ``stiffness``          ``n_stiffness`` (1: isotropic, ``dims``: diagonal):
                                  the policy's stiffness s_i, before clamping
input      ``state``              ``2 dims``: plant state ``[q, v]`` (q = position)
output     ``actuation``          ``dims``: the command u_i (for the plant's actuation
                                  input; direct feedthrough of all four inputs)
output     ``applied_stiffness``  ``n_stiffness``: the clamped s (for logging and the
                                  stiffness cost; feedthrough of ``stiffness`` only)
=========  =====================  ==================================================

Numeric parameter ``params_index``: ``[mass, s_min, s_max]`` (changeable per trial
through the Context, :meth:`set_mass`, :meth:`set_stiffness_bounds`).

Timing: direct feedthrough, not a sampled copy
----------------------------------------------
The controller is stateless and reads the plant state through direct feedthrough.
A discrete ``MultibodyPlant`` samples its actuation input inside its periodic
discrete update; Drake evaluates every discrete update due at ``t_{i-1} = (i-1) dt``
on the same, not yet updated Context. So the actuation the plant reads at
``t_{i-1}`` is computed from ``q_{i-1}, v_{i-1}`` (the plant state), ``x^ref_{i-1}``
(the integrator's state) and ``v^ref_i = GMR(x^ref_{i-1})`` -- exactly the explicit
reading of Rey Eq. (31)-(33) (``ERRATA.md``), with no extra delay. A sampled
(discrete-state) copy of the state would add a step of delay and is not needed:
there is no algebraic loop because the plant's state output does not depend on
its inputs. Run the reference integrator and the plant at the same period, offset 0.
"""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import BasicVector, Context, LeafSystem

from dsrl_drake.core.checks import check_int, check_positive
from dsrl_drake.plants.point_mass import check_stiffness_bounds, impedance_force_unchecked
from dsrl_drake.systems.context import own_context

__all__ = ["VariableImpedanceController"]


class VariableImpedanceController(LeafSystem):
    """Variable impedance controller of Rey Eq. (33), critically damped (Rey Sec. 5.2).

    Parameters
    ----------
    mass : float
        The point mass m of the damping rule D = diag(2 sqrt(s m)); must equal the
        plant's mass.
    dims : int
        Number of controlled dimensions (2 for the planar point mass).
    s_min, s_max : float
        Bounds of the applied stiffness, ``0 <= s_min <= s_max`` (``s_max`` may be
        ``inf``).
    n_stiffness : int, optional
        Size of the ``stiffness`` input: 1 (isotropic: one stiffness for every
        dimension) or ``dims`` (diagonal). Default ``dims``.

    Notes
    -----
    double only; non-finite inputs raise ``ValueError`` naming the port.
    """

    def __init__(self, mass: float, dims: int = 2, s_min: float = 0.0,
                 s_max: float = np.inf, *, n_stiffness: int | None = None) -> None:
        super().__init__()
        mass = check_positive("mass", mass)
        self.dims = check_int("dims", dims, minimum=1)
        s_min, s_max = check_stiffness_bounds(s_min, s_max)
        n_s = self.dims if n_stiffness is None else check_int("n_stiffness", n_stiffness,
                                                              minimum=1)
        if n_s not in (1, self.dims):
            raise ValueError(f"n_stiffness must be 1 (isotropic) or dims = {self.dims} "
                             f"(diagonal), got {n_s}")
        self.n_stiffness = n_s
        d = self.dims
        self.params_index = self.DeclareNumericParameter(BasicVector([mass, s_min, s_max]))
        self._x_ref = self.DeclareVectorInputPort("x_ref", d)
        self._v_ref = self.DeclareVectorInputPort("v_ref", d)
        self._stiffness = self.DeclareVectorInputPort("stiffness", n_s)
        self._state = self.DeclareVectorInputPort("state", 2 * d)
        params = self.all_parameters_ticket()
        self.DeclareVectorOutputPort(
            "actuation", d, self._calc_actuation,
            prerequisites_of_calc={
                self.input_port_ticket(p.get_index())
                for p in (self._x_ref, self._v_ref, self._stiffness, self._state)} | {params})
        self.DeclareVectorOutputPort(
            "applied_stiffness", n_s, self._calc_applied_stiffness,
            prerequisites_of_calc={self.input_port_ticket(self._stiffness.get_index()), params})

    # ------------------------------------------------------------------ ports
    def get_x_ref_input_port(self):
        """``x_ref`` (size ``dims``)."""
        return self._x_ref

    def get_v_ref_input_port(self):
        """``v_ref`` (size ``dims``)."""
        return self._v_ref

    def get_stiffness_input_port(self):
        """``stiffness`` (size ``n_stiffness``)."""
        return self._stiffness

    def get_state_input_port(self):
        """``state`` = plant ``[q, v]`` (size ``2 dims``)."""
        return self._state

    def get_actuation_output_port(self):
        """``actuation`` u (size ``dims``)."""
        return self.GetOutputPort("actuation")

    def get_applied_stiffness_output_port(self):
        """``applied_stiffness`` (clamped s, size ``n_stiffness``)."""
        return self.GetOutputPort("applied_stiffness")

    # ------------------------------------------------------------- parameters
    def get_params(self, context: Context) -> dict[str, float]:
        """``{"mass", "s_min", "s_max"}`` from ``context`` (own or root Context)."""
        p = own_context(self, context).get_numeric_parameter(self.params_index).value()
        return {"mass": float(p[0]), "s_min": float(p[1]), "s_max": float(p[2])}

    def set_mass(self, context: Context, mass: float) -> None:
        """Set m (> 0) in ``context`` (own or root); keep it equal to the plant's."""
        mass = check_positive("mass", mass)
        own_context(self, context).get_mutable_numeric_parameter(
            self.params_index).SetAtIndex(0, mass)

    def set_stiffness_bounds(self, context: Context, s_min: float, s_max: float) -> None:
        """Set the clamp bounds (``0 <= s_min <= s_max``) in ``context`` (own or root)."""
        s_min, s_max = check_stiffness_bounds(s_min, s_max)
        p = own_context(self, context).get_mutable_numeric_parameter(self.params_index)
        p.SetAtIndex(1, s_min)
        p.SetAtIndex(2, s_max)

    # ------------------------------------------------------------------- calc
    def _raise_non_finite(self, context: Context, ports) -> None:
        for port in ports:
            val = port.Eval(context)
            if not np.isfinite(val).all():
                raise ValueError(f"VariableImpedanceController: input port "
                                 f"{port.get_name()!r} has non-finite values {val} at time "
                                 f"{context.get_time()}")

    def _calc_actuation(self, context: Context, output: BasicVector) -> None:
        d = self.dims
        x_ref = self._x_ref.Eval(context)
        v_ref = self._v_ref.Eval(context)
        state = self._state.Eval(context)
        s = self._stiffness.Eval(context)
        m, s_min, s_max = context.get_numeric_parameter(self.params_index).value()
        u, _ = impedance_force_unchecked(x_ref, v_ref, state[:d], state[d:], s, m, s_min, s_max)
        if not np.isfinite(u).all():  # one check on the result; name the culprit if any
            self._raise_non_finite(context, (self._stiffness, self._x_ref, self._v_ref,
                                             self._state))
        output.SetFromVector(u)

    def _calc_applied_stiffness(self, context: Context, output: BasicVector) -> None:
        s = self._stiffness.Eval(context)
        _, s_min, s_max = context.get_numeric_parameter(self.params_index).value()
        s_applied = np.minimum(np.maximum(s, s_min), s_max)
        if not np.isfinite(s_applied).all():
            self._raise_non_finite(context, (self._stiffness,))
        output.SetFromVector(s_applied)
