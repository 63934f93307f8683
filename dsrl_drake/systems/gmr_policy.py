"""``GmrPolicySystem``: a Drake LeafSystem around the numpy GMR policy.

The system is a thin adapter: every output is computed by the numpy core,
``policy(x, thetas=theta)`` (Rey Eq. (1)-(2), with ``A^k, b^k`` taken from theta),
so the policy math lives once, in :mod:`dsrl_drake.policies.gmr`.

Ports (the project's port table, ``DESIGN.md``):

=========  ==============  ==========================================================
direction  name            size / meaning
=========  ==============  ==========================================================
input      ``x_ref``       ``n_in``: the policy input (the reference position in the
                           policy's frame, goal-centred unless ``input_offset`` given)
output     ``v_ref``       size of the ``velocity`` block: ``xdot^ref`` (Rey Eq. (36))
output     ``<name>_ref``  one per extra integrated block, e.g. ``omega_ref`` for the
                           block ``omega`` (the pitch rate of Rey Eq. (36), (38))
output     ``stiffness``   the ``stiffness`` block, when the policy has one
output     ``gmr_output``  all ``n_out`` outputs, in block order (for logging)
=========  ==============  ==========================================================

theta is the numeric parameter of the Context (``theta_index``), initialised to
``policy.theta``; a rollout changes it without rebuilding anything, through
:meth:`GmrPolicySystem.set_theta`. If the integrator's state holds more than the
policy inputs (e.g. ``[x, phi]`` in the digging task, where the GMR only sees the
position, Rey Sec. 6), the integrator exposes ``x_ref`` (the first ``n_in`` entries)
as its own port, so this system's input is always exactly the policy input.

Two cache entries: ``policy.with_theta(theta)`` (prerequisite: the theta parameter
only, so rebuilt once per rollout, not per step) and the outputs
``y = policy_theta(x_ref)`` (prerequisites: the ``x_ref`` input port and the first
entry), shared by all output ports, so the policy is evaluated once per step and the
outputs do not depend on time or state (no false algebraic loops).
``policy.with_theta(theta)(x)`` and ``policy(x, thetas=theta)`` are the same
arithmetic (bitwise), which is what ``dsrl_drake.policies.gmr.rollout`` does.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import (
    BasicVector,
    Context,
    LeafSystem,
    NumericParameterIndex,
    OutputPort,
    ValueProducer,
)

from dsrl_drake.core.checks import as_float_array
from dsrl_drake.systems.context import own_context

__all__ = ["GmrPolicySystem", "output_port_name"]

#: Name of the (non-integrated) stiffness block of a policy.
STIFFNESS_BLOCK = "stiffness"
#: Name of the velocity block (the rates of the policy inputs).
VELOCITY_BLOCK = "velocity"


def output_port_name(block: str) -> str:
    """Port name of a policy output block.

    ``"velocity"`` -> ``"v_ref"``, ``"stiffness"`` -> ``"stiffness"``, any other
    (integrated) block ``name`` -> ``"<name>_ref"`` (e.g. ``"omega_ref"``).
    """
    if block == VELOCITY_BLOCK:
        return "v_ref"
    if block == STIFFNESS_BLOCK:
        return STIFFNESS_BLOCK
    return f"{block}_ref"


def _policy_blocks(policy: Any) -> tuple[tuple[str, int], ...]:
    blocks = getattr(policy, "blocks", None)
    if blocks is None:
        blocks = ((VELOCITY_BLOCK, int(policy.n_in)),)
    return tuple((str(name), int(size)) for name, size in blocks)


class GmrPolicySystem(LeafSystem):
    """Drake adapter of a :class:`dsrl_drake.policies.gmr.GmrPolicy`.

    Computes ``y = GMR(x_ref; theta)`` (Rey Eq. (1), (36)) with the numpy core and
    splits ``y`` into one output port per policy block (see the module docstring
    for the port table).

    Parameters
    ----------
    policy : GmrPolicy
        The numpy policy (needs ``n_in, n_out, n_params, blocks, theta``,
        ``with_theta`` and ``__call__``). Its ``theta`` (in its own parameterization)
        is the default value of the theta parameter; outputs are
        ``policy.with_theta(theta)(x_ref)`` with the Context's theta.
    input_offset : array, shape (n_in,), optional
        If given, the policy is evaluated at ``x_ref - input_offset`` (e.g. the goal,
        when ``x_ref`` lives in a world frame while the policy is goal-centred).
        Default: ``x_ref`` is already in the policy's input frame.

    Notes
    -----
    double only (no AutoDiff/symbolic scalar conversion): the math is numpy.
    Non-finite ``x_ref`` or non-finite policy outputs raise ``ValueError``.
    """

    def __init__(self, policy: Any, *, input_offset: Sequence[float] | None = None) -> None:
        super().__init__()
        self._policy = policy
        self.n_in = int(policy.n_in)
        self.n_out = int(policy.n_out)
        self.n_params = int(policy.n_params)
        self.blocks = _policy_blocks(policy)
        if sum(size for _, size in self.blocks) != self.n_out:
            raise ValueError(f"policy blocks {self.blocks} do not cover n_out = {self.n_out}")
        theta0 = as_float_array("policy.theta", policy.theta, ndim=1, shape=(self.n_params,))
        if input_offset is None:
            self._offset = None
        else:
            self._offset = as_float_array("input_offset", input_offset, ndim=1,
                                          shape=(self.n_in,)).copy()

        self.theta_index = self.DeclareNumericParameter(BasicVector(theta0))
        self._x_port = self.DeclareVectorInputPort("x_ref", self.n_in)
        # Cache 1: the numpy policy at the Context's theta, rebuilt only when theta changes.
        self._policy_cache = self.DeclareCacheEntry(
            description="policy.with_theta(theta)",
            value_producer=ValueProducer(
                allocate=lambda: AbstractValue.Make(policy),
                calc=self._calc_theta_policy,
            ),
            prerequisites_of_calc={
                self.numeric_parameter_ticket(NumericParameterIndex(self.theta_index))},
        )
        # Cache 2: all outputs y = GMR(x_ref; theta), shared by every output port.
        n_out = self.n_out
        self._cache = self.DeclareCacheEntry(
            description="GMR outputs y = policy(x_ref, theta)",
            value_producer=ValueProducer(
                allocate=lambda: AbstractValue.Make(np.zeros(n_out)),
                calc=self._calc_outputs,
            ),
            prerequisites_of_calc={
                self.input_port_ticket(self._x_port.get_index()),
                self._policy_cache.ticket(),
            },
        )
        cache_ticket = {self._cache.ticket()}

        self.port_names: dict[str, str] = {}
        start = 0
        for name, size in self.blocks:
            port = output_port_name(name)
            if port in self.port_names.values() or port in ("x_ref", "gmr_output"):
                raise ValueError(f"policy block {name!r} gives a duplicate port name {port!r}")
            self.port_names[name] = port
            sl = slice(start, start + size)
            start += size
            self.DeclareVectorOutputPort(
                port, size, self._make_block_calc(sl), prerequisites_of_calc=cache_ticket)
        self.DeclareVectorOutputPort(
            "gmr_output", n_out, self._make_block_calc(slice(0, n_out)),
            prerequisites_of_calc=cache_ticket)

    # ------------------------------------------------------------------ ports
    def get_x_ref_input_port(self):
        """The ``x_ref`` input port (size ``n_in``)."""
        return self._x_port

    def get_block_output_port(self, block: str) -> OutputPort:
        """Output port of the policy block ``block`` (e.g. ``"velocity"`` -> ``v_ref``)."""
        if block not in self.port_names:
            raise ValueError(f"block must be one of {list(self.port_names)}, got {block!r}")
        return self.GetOutputPort(self.port_names[block])

    @property
    def integrated_blocks(self) -> tuple[tuple[str, int], ...]:
        """The integrated output blocks ``(name, size)`` (all but ``stiffness``)."""
        return tuple(b for b in self.blocks if b[0] != STIFFNESS_BLOCK)

    # ------------------------------------------------------------------ theta
    def _my_context(self, context: Context) -> Context:
        return own_context(self, context)

    def set_theta(self, context: Context, theta: Sequence[float]) -> None:
        """Set theta (shape ``(n_params,)``, finite) in ``context``.

        ``context`` may be this system's context or the root Context of a Diagram
        containing it. Raises ``ValueError`` naming ``theta`` on a wrong size or
        non-finite entries.
        """
        theta = self._check_theta(theta)
        self._my_context(context).get_mutable_numeric_parameter(
            self.theta_index).SetFromVector(theta)

    def _check_theta(self, theta: Sequence[float]) -> np.ndarray:
        theta = as_float_array("theta", theta, finite=False)
        if theta.shape != (self.n_params,):
            raise ValueError(f"theta must be a vector of size {self.n_params} (the policy's "
                             f"n_params), got shape {theta.shape}")
        bad = np.flatnonzero(~np.isfinite(theta))
        if bad.size:
            raise ValueError(f"theta contains non-finite values at indices {bad.tolist()}")
        return theta

    def get_theta(self, context: Context) -> np.ndarray:
        """Return a copy of theta stored in ``context`` (own or root Context)."""
        return self._my_context(context).get_numeric_parameter(
            self.theta_index).CopyToVector()

    # ------------------------------------------------------------------ calc
    def _calc_theta_policy(self, context: Context, value: AbstractValue) -> None:
        theta = context.get_numeric_parameter(self.theta_index).CopyToVector()
        value.set_value(self._policy.with_theta(theta))

    def _calc_outputs(self, context: Context, value: AbstractValue) -> None:
        x = self._x_port.Eval(context)
        if not np.all(np.isfinite(x)):
            raise ValueError(f"GmrPolicySystem: input port 'x_ref' has non-finite values "
                             f"{x} at time {context.get_time()}")
        if self._offset is not None:
            x = x - self._offset
        policy = self._policy_cache.Eval(context)
        y = np.asarray(policy(x), dtype=float).reshape(self.n_out)
        if not np.all(np.isfinite(y)):
            raise ValueError(f"GmrPolicySystem: policy output {y} is non-finite at "
                             f"x_ref = {x} (time {context.get_time()})")
        value.set_value(y)

    def _make_block_calc(self, sl: slice):
        cache = self._cache

        def calc(context: Context, output: BasicVector) -> None:
            output.SetFromVector(cache.Eval(context)[sl])

        return calc
