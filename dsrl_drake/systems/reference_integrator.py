"""``ReferenceIntegrator``: explicit-Euler integration of the policy's reference rates.

Discrete state ``z = [x^ref, phi^ref, ...]`` (size ``n_integrated``), one periodic
discrete update every ``dt`` seconds, first at t = 0:

    x^ref_i   = x^ref_{i-1}   + v^ref_i     dt      (Rey Eq. (4), (32), (37))
    phi^ref_i = phi^ref_{i-1} + omega^ref_i dt      (Rey Eq. (38))

with ``v^ref_i, omega^ref_i`` read from the input ports at the update instant, i.e.
``GMR(x^ref_{i-1})`` when wired to a :class:`GmrPolicySystem` (Rey Eq. (36)).

Ports (the project's port table, ``DESIGN.md``):

=========  ====================  ======================================================
direction  name                  size / meaning
=========  ====================  ======================================================
input      ``v_ref``             rate of the ``velocity`` block (size ``n_in``)
input      ``<rate>_ref``        one per extra rate block, e.g. ``omega_ref``
output     ``x_ref``             the ``velocity`` block's integral (the policy input)
output     ``<state name>``      one per extra block, named by ``state_names``
                                 (default ``"omega" -> "phi_ref"``)
output     ``integrated_state``  the whole state ``[x_ref, phi_ref, ...]``
=========  ====================  ======================================================

Every output depends on the discrete state only (no direct feedthrough), so the
loop integrator -> policy -> integrator is not algebraic. Timing: with the Simulator
and a logger sampling at ``k dt`` (see :mod:`dsrl_drake.scenarios.reference_2d`) the
value read at t = k dt is the k-th Euler iterate, exactly as
``dsrl_drake.policies.gmr.rollout``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from pydrake.systems.framework import (
    BasicVector,
    Context,
    DiscreteValues,
    LeafSystem,
    OutputPort,
)

from dsrl_drake.core.checks import as_float_array, check_positive
from dsrl_drake.systems.context import own_context
from dsrl_drake.systems.gmr_policy import STIFFNESS_BLOCK, VELOCITY_BLOCK, output_port_name

__all__ = ["DEFAULT_STATE_NAMES", "ReferenceIntegrator"]

#: Default output-port names of the integral of each rate block.
DEFAULT_STATE_NAMES: dict[str, str] = {VELOCITY_BLOCK: "x_ref", "omega": "phi_ref"}


class ReferenceIntegrator(LeafSystem):
    """Periodic explicit-Euler integrator of reference rates (Rey Eq. (4), (32), (37)-(38)).

    Parameters
    ----------
    dt : float
        Update period (s), > 0. The first update happens at t = 0.
    x0 : array, shape (n_integrated,)
        Default initial state ``[x^ref_0, phi^ref_0, ...]`` (per rollout use
        :meth:`set_initial_state`).
    blocks : sequence of (name, size), optional
        The integrated rate blocks in state order, e.g.
        ``(("velocity", 2), ("omega", 1))``. Default ``(("velocity", len(x0)),)``.
        The first block must be ``"velocity"``; ``"stiffness"`` is not integrated.
    state_names : mapping, optional
        Rate block name -> output-port name of its integral, merged over
        :data:`DEFAULT_STATE_NAMES` (``velocity -> x_ref``, ``omega -> phi_ref``).
        Extra blocks without a default need an entry.

    Notes
    -----
    Input port names follow :func:`dsrl_drake.systems.gmr_policy.output_port_name`
    (``velocity -> v_ref``, ``omega -> omega_ref``), so they match the policy's
    output ports one to one.
    """

    def __init__(
        self,
        dt: float,
        x0: Sequence[float],
        *,
        blocks: Sequence[tuple[str, int]] | None = None,
        state_names: Mapping[str, str] | None = None,
    ) -> None:
        super().__init__()
        self.dt = check_positive("dt", dt)
        x0 = as_float_array("x0", x0, ndim=1)
        if x0.size < 1:
            raise ValueError("x0 must have at least one entry")
        if blocks is None:
            blocks = ((VELOCITY_BLOCK, x0.size),)
        self.blocks = tuple((str(n), int(s)) for n, s in blocks)
        if not self.blocks or self.blocks[0][0] != VELOCITY_BLOCK:
            raise ValueError(f"blocks must start with the 'velocity' block, got {self.blocks}")
        names = [n for n, _ in self.blocks]
        if len(set(names)) != len(names):
            raise ValueError(f"blocks has duplicate names: {names}")
        if STIFFNESS_BLOCK in names:
            raise ValueError("blocks must not contain 'stiffness' (it is not integrated)")
        if any(s < 1 for _, s in self.blocks):
            raise ValueError(f"block sizes must be >= 1, got {self.blocks}")
        self.n_integrated = sum(s for _, s in self.blocks)
        if x0.size != self.n_integrated:
            raise ValueError(f"x0 must have {self.n_integrated} entries (blocks {self.blocks}), "
                             f"got {x0.size}")
        self.n_in = self.blocks[0][1]
        mapping = dict(DEFAULT_STATE_NAMES)
        mapping.update(state_names or {})
        missing = [n for n in names if n not in mapping]
        if missing:
            raise ValueError(f"state_names needs an output-port name for blocks {missing}")
        self.state_names = {n: str(mapping[n]) for n in names}
        self.rate_port_names = {n: output_port_name(n) for n in names}
        all_ports = (list(self.state_names.values()) + list(self.rate_port_names.values())
                     + ["integrated_state"])
        if len(set(all_ports)) != len(all_ports):
            raise ValueError(f"port names clash: {all_ports}")

        self._state_index = self.DeclareDiscreteState(BasicVector(x0))
        self._rate_ports = [self.DeclareVectorInputPort(self.rate_port_names[n], s)
                            for n, s in self.blocks]
        state_ticket = {self.discrete_state_ticket(self._state_index)}
        self.block_slices: dict[str, slice] = {}
        start = 0
        for name, size in self.blocks:
            sl = slice(start, start + size)
            start += size
            self.block_slices[name] = sl
            self.DeclareVectorOutputPort(self.state_names[name], size,
                                         self._make_state_calc(sl),
                                         prerequisites_of_calc=state_ticket)
        self.DeclareStateOutputPort("integrated_state", self._state_index)
        self.DeclarePeriodicDiscreteUpdateEvent(period_sec=self.dt, offset_sec=0.0,
                                                update=self._update)

    @classmethod
    def from_policy(
        cls,
        policy: Any,
        dt: float,
        x0: Sequence[float] | None = None,
        *,
        state_names: Mapping[str, str] | None = None,
    ) -> ReferenceIntegrator:
        """Integrator of every integrated output block of ``policy`` (all but stiffness).

        ``x0`` defaults to zeros of size ``policy.n_integrated``.
        """
        blocks = getattr(policy, "blocks", None) or ((VELOCITY_BLOCK, int(policy.n_in)),)
        blocks = tuple((str(n), int(s)) for n, s in blocks if n != STIFFNESS_BLOCK)
        n_int = sum(s for _, s in blocks)
        if x0 is None:
            x0 = np.zeros(n_int)
        return cls(dt, x0, blocks=blocks, state_names=state_names)

    # ------------------------------------------------------------------ ports
    def get_rate_input_port(self, block: str = VELOCITY_BLOCK):
        """Input port of the rate of ``block`` (``"velocity"`` -> ``v_ref``)."""
        if block not in self.rate_port_names:
            raise ValueError(f"block must be one of {list(self.rate_port_names)}, got {block!r}")
        return self.GetInputPort(self.rate_port_names[block])

    def get_state_output_port(self, block: str = VELOCITY_BLOCK) -> OutputPort:
        """Output port of the integral of ``block`` (``"velocity"`` -> ``x_ref``)."""
        if block not in self.state_names:
            raise ValueError(f"block must be one of {list(self.state_names)}, got {block!r}")
        return self.GetOutputPort(self.state_names[block])

    # ------------------------------------------------------------------ state
    def _my_context(self, context: Context) -> Context:
        return own_context(self, context)

    def set_initial_state(self, context: Context, x0: Sequence[float]) -> None:
        """Set the integrator state ``[x^ref_0, phi^ref_0, ...]`` in ``context``.

        ``context`` may be this system's context or the root Context of a Diagram.
        Raises ``ValueError`` naming ``x0`` on a wrong size or non-finite entries.
        """
        x0 = as_float_array("x0", x0, ndim=1, shape=(self.n_integrated,))
        self._my_context(context).get_mutable_discrete_state(
            self._state_index).SetFromVector(x0)

    def get_state(self, context: Context) -> np.ndarray:
        """Return a copy of the integrator state stored in ``context`` (own or root)."""
        return self._my_context(context).get_discrete_state(
            self._state_index).CopyToVector()

    # ------------------------------------------------------------------ calc
    def _make_state_calc(self, sl: slice):
        index = self._state_index

        def calc(context: Context, output: BasicVector) -> None:
            output.SetFromVector(context.get_discrete_state(index).value()[sl])

        return calc

    def _update(self, context: Context, discrete_state: DiscreteValues) -> None:
        """Rey Eq. (32), (37)-(38): ``z_i = z_{i-1} + rate_i dt``."""
        z = context.get_discrete_state(self._state_index).value()
        rates = [port.Eval(context) for port in self._rate_ports]
        rate = rates[0] if len(rates) == 1 else np.concatenate(rates)
        if not np.all(np.isfinite(rate)):
            ports = list(self.rate_port_names.values())
            raise ValueError(f"ReferenceIntegrator: rate inputs {ports} have non-finite "
                             f"values {rate} at time {context.get_time()}")
        discrete_state.get_mutable_vector(self._state_index).SetFromVector(z + rate * self.dt)
