"""``ReferenceSource``: a reference family of the side-by-side comparison as a LeafSystem.

A thin adapter over a reference family of :mod:`dsrl_drake.plants.comparison` (DMP
or GMR, open or closed loop): theta and the goal schedule are numeric parameters,
the family's state (the GMR reference) discrete state updated every ``dt``. Used by
:func:`dsrl_drake.scenarios.side_by_side.build_iiwa_task_diagram`.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import BasicVector, Context, LeafSystem, ValueProducer

from dsrl_drake.core.checks import as_float_array, check_int
from dsrl_drake.systems.context import own_context

__all__ = ["ReferenceSource"]


class ReferenceSource(LeafSystem):
    """A reference family of :mod:`dsrl_drake.plants.comparison` as a Drake system (batch of one).

    Ports: input ``task_state`` (6: ``[x1, x2, phi, x1_dot, x2_dot, phi_dot]``, the
    controller's output); outputs ``x_ref`` (2), ``v_ref`` (2), ``stiffness`` (1). The
    outputs of step i come from :meth:`outputs` of the family at the state and
    measurement of ``t_i = i dt``; the periodic update at ``t_i`` applies
    ``next_state``. A negative policy stiffness is output as 0 (the controller then
    applies ``s_min``), the clamp of the point mass. Numeric parameters: ``theta`` (P)
    and ``goal_offsets`` ((n_steps + 1) d, the goal schedule).
    """

    def __init__(self, family: Any, n_steps: int) -> None:
        super().__init__()
        self.family = family
        self.dims = d = family.dims
        self.dt = float(family.dt)
        self.n_steps = check_int("n_steps", n_steps, minimum=1)
        self.theta_index = self.DeclareNumericParameter(BasicVector(family.theta0))
        self.offsets_index = self.DeclareNumericParameter(
            BasicVector(np.zeros((self.n_steps + 1) * d)))
        self._n_state = int(family.n_state)
        if self._n_state:
            self._state_index = self.DeclareDiscreteState(self._n_state)
            self.DeclarePeriodicDiscreteUpdateEvent(self.dt, 0.0, self._update)
        self._meas = self.DeclareVectorInputPort("task_state", 6)
        self._prepared = self.DeclareCacheEntry(
            description="family.prepare(theta, goal_offsets)",
            value_producer=ValueProducer(allocate=lambda: AbstractValue.Make({}),
                                         calc=self._calc_prepared),
            prerequisites_of_calc={self.all_parameters_ticket()})
        self._out = self.DeclareCacheEntry(
            description="family outputs of the current step",
            value_producer=ValueProducer(allocate=lambda: AbstractValue.Make(()),
                                         calc=self._calc_out),
            prerequisites_of_calc={self.all_sources_ticket()})
        for k, (name, size) in enumerate((("x_ref", d), ("v_ref", d), ("stiffness", 1))):
            self.DeclareVectorOutputPort(name, size, self._make_calc(k),
                                         prerequisites_of_calc={self._out.ticket()})

    def set_theta(self, context: Context, theta) -> None:
        th = as_float_array("theta", theta, ndim=1, shape=(self.family.n_params,))
        own_context(self, context).get_mutable_numeric_parameter(
            self.theta_index).SetFromVector(th)

    def set_goal_offsets(self, context: Context, offsets) -> None:
        off = as_float_array("goal_offsets", offsets, ndim=2,
                             shape=(self.n_steps + 1, self.dims))
        own_context(self, context).get_mutable_numeric_parameter(
            self.offsets_index).SetFromVector(off.ravel())

    def set_initial_state(self, context: Context, x0) -> None:
        if self._n_state:
            st = self.family.initial_state(np.asarray(x0, dtype=float)[None])[0]
            own_context(self, context).get_mutable_discrete_state(
                self._state_index).SetFromVector(st)

    def _step(self, context: Context) -> int:
        return int(round(context.get_time() / self.dt))

    def _calc_prepared(self, context: Context, value: AbstractValue) -> None:
        th = context.get_numeric_parameter(self.theta_index).CopyToVector()
        off = context.get_numeric_parameter(self.offsets_index).CopyToVector().reshape(
            self.n_steps + 1, self.dims)
        value.set_value(self.family.prepare(th[None], off if np.any(off) else None))

    def _state(self, context: Context) -> np.ndarray:
        if not self._n_state:
            return np.zeros((1, 0))
        return context.get_discrete_state(self._state_index).CopyToVector()[None]

    def _calc_out(self, context: Context, value: AbstractValue) -> None:
        x = self._meas.Eval(context)[: self.dims][None]
        if not np.all(np.isfinite(x)):
            raise ValueError(f"ReferenceSource: input port 'task_state' is not finite at "
                             f"time {context.get_time()}: {x}")
        out = self.family.outputs(self._step(context), self._state(context), x,
                                  self._prepared.Eval(context))
        value.set_value(out)

    def _output(self, context: Context, k: int) -> np.ndarray:
        y = np.asarray(self._out.Eval(context)[k])[0]
        # a policy stiffness below 0 is applied as 0 (then s_min), as the point mass does
        return np.maximum(y, 0.0) if k == 2 else y

    def _make_calc(self, k: int):
        def calc(context: Context, output: BasicVector) -> None:
            output.SetFromVector(self._output(context, k))
        return calc

    def _update(self, context: Context, discrete_state) -> None:
        out = self._out.Eval(context)
        new = self.family.next_state(self._step(context), self._state(context), out)
        discrete_state.get_mutable_vector(self._state_index).SetFromVector(new[0])
