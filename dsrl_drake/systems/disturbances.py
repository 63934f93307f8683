"""External forces on the point mass as Drake LeafSystems (Rey Eq. (31), (50), Sec. 5.4).

Thin adapters over :mod:`dsrl_drake.plants.point_mass`. Each system reads the plant state
``[q, v]`` and outputs a generalized force on the plant's ``dims`` prismatic joints
(for ``MultibodyPlant.get_applied_generalized_force_input_port()``, through an
``Adder`` when there are several); each is switchable per trial through a numeric
Context parameter, so no rebuild is needed between trials:

- :class:`DivergentForceField`: ``scale * gain * (q - p(q))``, Rey Eq. (50), with
  ``p(q)`` the nearest point of the nominal polyline. Parameters ``gain`` and
  ``scale``.
- :class:`HalfPlaneForce`: ``scale * force`` where ``normal . q > offset``
  (Rey Sec. 5.4). Parameters ``force`` and ``scale``.
- :class:`ViscousDamping`: ``-c v``, the damping term of Rey Eq. (31), applied
  explicitly at the previous step's velocity (Drake's joint damping would be
  integrated implicitly, which is not Eq. (31)). Parameter ``damping``.

Ports (all three):

=========  ======================  ================================================
direction  name                    size / meaning
=========  ======================  ================================================
input      ``state``               ``2 dims``: plant state ``[q, v]``
output     ``generalized_force``   ``dims``: force on the joints (direct
                                   feedthrough of ``state``; no algebraic loop since
                                   a discrete plant's state output has none)
=========  ======================  ================================================

Because Drake evaluates the discrete plant's inputs on the Context before its
update, the force applied in step i is evaluated at ``q_{i-1}, v_{i-1}``, as in
:func:`dsrl_drake.plants.point_mass.point_mass_step`.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from pydrake.systems.framework import BasicVector, Context, LeafSystem

from dsrl_drake.core.checks import as_float_array, check_int, check_positive
from dsrl_drake.plants.force_fields import (
    half_plane_force_unchecked,
    nearest_point_unchecked,
    polyline_segments,
)
from dsrl_drake.systems.context import own_context

__all__ = ["DivergentForceField", "HalfPlaneForce", "ViscousDamping"]


class _StateForceSystem(LeafSystem):
    """Base: input ``state`` (2 dims), output ``generalized_force`` (dims)."""

    def __init__(self, dims: int) -> None:
        super().__init__()
        self.dims = check_int("dims", dims, minimum=1)
        self._state = self.DeclareVectorInputPort("state", 2 * self.dims)

    def _declare_output(self) -> None:
        # Declared after the parameters, so that their tickets exist.
        self.DeclareVectorOutputPort(
            "generalized_force", self.dims, self._calc_force,
            prerequisites_of_calc={self.input_port_ticket(self._state.get_index()),
                                   self.all_parameters_ticket()})

    def get_state_input_port(self):
        """``state`` = plant ``[q, v]`` (size ``2 dims``)."""
        return self._state

    def get_force_output_port(self):
        """``generalized_force`` (size ``dims``)."""
        return self.GetOutputPort("generalized_force")

    def _eval_state(self, context: Context) -> np.ndarray:
        x = self._state.Eval(context)
        if not np.isfinite(x).all():
            raise ValueError(f"{type(self).__name__}: input port 'state' has non-finite "
                             f"values {x} at time {context.get_time()}")
        return x

    def _set_scalar(self, context: Context, index: int, value: float) -> None:
        own_context(self, context).get_mutable_numeric_parameter(index).SetAtIndex(0, value)

    def _get_scalar(self, context: Context, index: int) -> float:
        return float(own_context(self, context).get_numeric_parameter(index).GetAtIndex(0))

    def _calc_force(self, context: Context, output: BasicVector) -> None:  # pragma: no cover
        # what each disturbance defines (LeafSystem's metaclass excludes abc.ABCMeta)
        raise NotImplementedError(f"{type(self).__name__} must define _calc_force")


class _Switchable(_StateForceSystem):
    """A force with a numeric parameter ``scale`` (1: on as specified, 0: off)."""

    def __init__(self, dims: int, scale: float) -> None:
        super().__init__(dims)
        scale = float(as_float_array("scale", scale, ndim=0))
        self.scale_index = self.DeclareNumericParameter(BasicVector([scale]))

    def set_scale(self, context: Context, scale: float) -> None:
        """Multiply the force by ``scale`` (finite) in ``context`` (own or root)."""
        self._set_scalar(context, self.scale_index,
                         float(as_float_array("scale", scale, ndim=0)))

    def get_scale(self, context: Context) -> float:
        """The current ``scale`` in ``context`` (own or root)."""
        return self._get_scalar(context, self.scale_index)

    def set_enabled(self, context: Context, enabled: bool) -> None:
        """Switch the force on (scale 1) or off (scale 0) for the next trial."""
        self.set_scale(context, 1.0 if enabled else 0.0)


class DivergentForceField(_Switchable):
    """Divergent force field of Rey Eq. (50): ``f = scale * gain * (q - p(q))``.

    ``p(q)`` is the nearest point of the nominal polyline ``path`` (on its segments,
    or among its vertices with ``segments=False``), so ``|f| = gain * dist`` away from
    the path, zero on it. See :func:`dsrl_drake.plants.point_mass.divergent_force`.

    Parameters
    ----------
    path : array (M, dims)
        Nominal path (polyline), in the plant's world frame.
    gain : float
        Force per unit distance (paper: 10), >= 0; numeric parameter ``gain_index``.
    segments : bool
        Distance to the segments (default) or to the vertices only.
    scale : float
        Initial switch value (numeric parameter ``scale_index``).
    """

    def __init__(self, path: Sequence[Sequence[float]], gain: float = 10.0, *,
                 segments: bool = True, scale: float = 1.0) -> None:
        path = as_float_array("path", path, ndim=2)
        if path.shape[0] < 1 or path.shape[1] < 1:
            raise ValueError(f"path must have shape (M >= 1, dims >= 1), got {path.shape}")
        super().__init__(path.shape[1], scale)
        gain = check_positive("gain", gain, allow_zero=True)
        self.path = path.copy()
        self.path.setflags(write=False)
        self.segments = bool(segments)
        self._seg = polyline_segments(self.path)
        self.gain_index = self.DeclareNumericParameter(BasicVector([gain]))
        self._declare_output()

    def set_gain(self, context: Context, gain: float) -> None:
        """Set the gain (>= 0) in ``context`` (own or root)."""
        self._set_scalar(context, self.gain_index,
                         check_positive("gain", gain, allow_zero=True))

    def get_gain(self, context: Context) -> float:
        """The current gain in ``context`` (own or root)."""
        return self._get_scalar(context, self.gain_index)

    def _calc_force(self, context: Context, output: BasicVector) -> None:
        q = self._eval_state(context)[: self.dims]
        gain = context.get_numeric_parameter(self.gain_index).GetAtIndex(0)
        scale = context.get_numeric_parameter(self.scale_index).GetAtIndex(0)
        p = nearest_point_unchecked(q, self.path, self.segments, self._seg)
        output.SetFromVector(scale * (gain * (q - p)))


class HalfPlaneForce(_Switchable):
    """Constant force in a half-plane (Rey Sec. 5.4): ``scale * force`` if ``normal . q > offset``.

    Parameters
    ----------
    force : array (dims,)
        The force (paper: ``[0, 10]``); numeric parameter ``force_index``.
    normal : array (dims,)
        Normal of the boundary (paper: ``[1, 0]``, i.e. the half-plane ``x1 > offset``).
    offset : float
        The boundary ``normal . q = offset`` (paper: -5).
    scale : float
        Initial switch value (numeric parameter ``scale_index``).
    """

    def __init__(self, force: Sequence[float] = (0.0, 10.0),
                 normal: Sequence[float] = (1.0, 0.0), offset: float = -5.0, *,
                 scale: float = 1.0) -> None:
        force = as_float_array("force", force, ndim=1)
        super().__init__(force.shape[0], scale)
        self.normal = as_float_array("normal", normal, ndim=1, shape=(self.dims,)).copy()
        if not np.any(self.normal):
            raise ValueError("normal must not be zero")
        self.normal.setflags(write=False)
        self.offset = float(as_float_array("offset", offset, ndim=0))
        self.force_index = self.DeclareNumericParameter(BasicVector(force))
        self._declare_output()

    def set_force(self, context: Context, force: Sequence[float]) -> None:
        """Set the force vector (finite, size ``dims``) in ``context`` (own or root)."""
        force = as_float_array("force", force, ndim=1, shape=(self.dims,))
        own_context(self, context).get_mutable_numeric_parameter(
            self.force_index).SetFromVector(force)

    def get_force(self, context: Context) -> np.ndarray:
        """The current force vector in ``context`` (own or root)."""
        return own_context(self, context).get_numeric_parameter(
            self.force_index).CopyToVector()

    def _calc_force(self, context: Context, output: BasicVector) -> None:
        q = self._eval_state(context)[: self.dims]
        force = context.get_numeric_parameter(self.force_index).value()
        scale = context.get_numeric_parameter(self.scale_index).GetAtIndex(0)
        output.SetFromVector(scale * half_plane_force_unchecked(q, force, self.normal, self.offset))


class ViscousDamping(_StateForceSystem):
    """Viscous damping of Rey Eq. (31) as an explicit force: ``f = -c v``.

    Parameters
    ----------
    damping : float
        c >= 0 (numeric parameter ``damping_index``).
    dims : int
        Number of joints.
    """

    def __init__(self, damping: float, dims: int = 2) -> None:
        super().__init__(dims)
        c = check_positive("damping", damping, allow_zero=True)
        self.damping_index = self.DeclareNumericParameter(BasicVector([c]))
        self._declare_output()

    def set_damping(self, context: Context, damping: float) -> None:
        """Set c (>= 0) in ``context`` (own or root)."""
        self._set_scalar(context, self.damping_index,
                         check_positive("damping", damping, allow_zero=True))

    def get_damping(self, context: Context) -> float:
        """The current c in ``context`` (own or root)."""
        return self._get_scalar(context, self.damping_index)

    def _calc_force(self, context: Context, output: BasicVector) -> None:
        v = self._eval_state(context)[self.dims:]
        c = context.get_numeric_parameter(self.damping_index).GetAtIndex(0)
        output.SetFromVector((-c) * v)
