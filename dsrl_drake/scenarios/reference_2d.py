"""The reference-only scenario: GMR policy + reference integrator, no plant.

Diagram (Rey Eq. (4), (32), (36)-(38))::

    ReferenceIntegrator --x_ref--> GmrPolicySystem --v_ref [, omega_ref]--> ReferenceIntegrator
            |                               |
            +--integrated_state--> state_logger   +--gmr_output--> output_logger

theta is the numeric parameter ``policy_system.theta_index`` of the policy system's
Context; the initial state is the integrator's discrete state. The diagram is built
once; :func:`simulate_reference` resets it per rollout (no rebuild), which costs
microseconds.

Timing (the exact step indexing)
--------------------------------
The integrator's periodic update fires at ``t = i dt``, i = 0, 1, ...; the loggers
publish periodically at ``t = k dt`` (the Simulator publishes the t = 0 sample in
``Initialize()``). At each event time Drake publishes *before* it applies the
discrete update of that time, so the sample at ``t = k dt`` holds the state after
k updates: ``z_k = z_{k-1} + y(z_{k-1}) dt`` -- the k-th row of
``dsrl_drake.policies.gmr.rollout``. Advancing to ``n_steps dt`` therefore gives exactly
``n_steps + 1`` samples ``z_0 .. z_n`` (the update due at ``n_steps dt`` is left
for a later ``AdvanceTo``). The output logger's sample k is ``y(z_k)``; the first
``n_steps`` of them match ``rollout(..., return_outputs=True)``.

Backend
-------
:class:`DrakeReferenceBackend` runs each rollout (and each start state) in one
reused diagram through :func:`dsrl_drake.rollouts.runner.run_each`; it gives the
same trajectories as :class:`~dsrl_drake.rollouts.numpy_backend.NumpyReferenceBackend`
(a test checks 1e-9), at the cost of one Python loop over rollouts.
:func:`build_reference_backend` / :func:`reference_spec` build either from plain
data (what a pool worker receives).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import Context, Diagram, DiagramBuilder
from pydrake.systems.primitives import LogVectorOutput, VectorLogSink

from dsrl_drake.core.checks import as_float_array, check_int, check_positive
from dsrl_drake.learning.costs import TrajectoryBatch
from dsrl_drake.policies.gmr import GmrPolicy
from dsrl_drake.rollouts.base import (
    ReferenceBackendBase,
    as_gmr_policy,
    check_kind,
    check_thetas,
)
from dsrl_drake.rollouts.numpy_backend import NumpyReferenceBackend
from dsrl_drake.rollouts.runner import run_each, situation_indices
from dsrl_drake.rollouts.spec import BackendSpec
from dsrl_drake.systems.gmr_policy import GmrPolicySystem
from dsrl_drake.systems.reference_integrator import ReferenceIntegrator

__all__ = ["DrakeReferenceBackend", "ReferenceDiagram", "build_reference_backend",
           "build_reference_diagram", "reference_spec", "simulate_reference"]


@dataclass
class ReferenceDiagram:
    """A built reference diagram and what a rollout needs to reuse it.

    Attributes
    ----------
    diagram : Diagram
    policy_system : GmrPolicySystem
        Holds theta (numeric parameter ``policy_system.theta_index``).
    integrator : ReferenceIntegrator
        Holds the state ``[x^ref, phi^ref, ...]``.
    state_logger : VectorLogSink
        Logs ``integrated_state`` every ``dt`` (from t = 0).
    output_logger : VectorLogSink or None
        Logs ``gmr_output`` every ``dt`` (if built with ``log_outputs``).
    simulator : Simulator
        Owns ``context``.
    context : Context
        The simulator's root Context.
    default_context : Context
        A saved copy of the freshly built Context (default theta and x0), restored at
        the start of every rollout.
    policy_context, integrator_context : Context
        The two subsystems' contexts inside ``context`` (set after construction).
    dt : float
    policy : GmrPolicy
    """

    diagram: Diagram
    policy_system: GmrPolicySystem
    integrator: ReferenceIntegrator
    state_logger: VectorLogSink
    output_logger: VectorLogSink | None
    simulator: Simulator
    context: Context
    default_context: Context
    dt: float
    policy: Any
    policy_context: Context = field(init=False, repr=False)
    integrator_context: Context = field(init=False, repr=False)

    def __post_init__(self) -> None:
        # Subcontexts, looked up once: setting theta/x0 through them costs a few us.
        self.policy_context = self.policy_system.GetMyMutableContextFromRoot(self.context)
        self.integrator_context = self.integrator.GetMyMutableContextFromRoot(self.context)

    @property
    def n_integrated(self) -> int:
        return self.integrator.n_integrated

    def reset(self, x0: Sequence[float] | None = None,
              theta: Sequence[float] | None = None) -> None:
        """Restore the saved default Context, then set ``theta`` and ``x0`` if given.

        Restoring also restores the default theta (``policy.theta``), so theta is
        set after it. The logs are cleared.
        """
        self.context.SetTimeStateAndParametersFrom(self.default_context)
        if theta is not None:
            self.policy_system.set_theta(self.policy_context, theta)
        if x0 is not None:
            self.integrator.set_initial_state(self.integrator_context, x0)
        for logger in (self.state_logger, self.output_logger):
            if logger is not None:
                logger.FindMutableLog(self.context).Clear()


def build_reference_diagram(policy: Any, dt: float, x0: Sequence[float] | None = None, *,
                            log_outputs: bool = True) -> ReferenceDiagram:
    """Build policy + reference integrator + loggers once (Rey Eq. (4), (32), (36)-(38)).

    Parameters
    ----------
    policy : GmrPolicy
        Inputs are goal-centred; the integrator state is in the same frame.
    dt : float
        Integration and logging period (s).
    x0 : array (n_integrated,), optional
        Default initial state (zeros if omitted); rollouts usually pass their own.
    log_outputs : bool
        Also log the policy outputs ``gmr_output``.

    Returns
    -------
    ReferenceDiagram
    """
    dt = check_positive("dt", dt)
    builder = DiagramBuilder()
    policy_system = builder.AddNamedSystem("policy", GmrPolicySystem(policy))
    integrator = builder.AddNamedSystem(
        "integrator", ReferenceIntegrator.from_policy(policy, dt, x0))
    builder.Connect(integrator.get_state_output_port("velocity"),
                    policy_system.get_x_ref_input_port())
    for name, _ in integrator.blocks:
        builder.Connect(policy_system.get_block_output_port(name),
                        integrator.get_rate_input_port(name))
    state_logger = LogVectorOutput(integrator.GetOutputPort("integrated_state"), builder, dt)
    state_logger.set_name("state_logger")
    output_logger = None
    if log_outputs:
        output_logger = LogVectorOutput(policy_system.GetOutputPort("gmr_output"), builder, dt)
        output_logger.set_name("output_logger")
    diagram = builder.Build()
    diagram.set_name("reference_2d")
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    return ReferenceDiagram(diagram=diagram, policy_system=policy_system, integrator=integrator,
                            state_logger=state_logger, output_logger=output_logger,
                            simulator=simulator, context=context,
                            default_context=context.Clone(), dt=dt, policy=policy)


def simulate_reference(handle: ReferenceDiagram, x0: Sequence[float], n_steps: int,
                       theta: Sequence[float] | None = None, *,
                       return_outputs: bool = False):
    """One reference rollout on a built diagram (reset, set theta and x0, simulate).

    Equals ``dsrl_drake.policies.gmr.rollout(policy, x0, dt, n_steps, thetas=theta)`` to
    round-off (see the module docstring for the step indexing).

    Parameters
    ----------
    handle : ReferenceDiagram
        From :func:`build_reference_diagram`; reused across rollouts.
    x0 : array (n_integrated,)
        Goal-centred start state ``[x^ref_0, phi^ref_0, ...]``.
    n_steps : int
        Number of Euler steps (>= 0).
    theta : array (P,), optional
        Policy parameters (the policy's parameterization); default ``policy.theta``.
    return_outputs : bool
        Also return the policy outputs ``y(z_i)``, i = 0..n_steps-1 (needs a diagram
        built with ``log_outputs=True``).

    Returns
    -------
    array (n_steps + 1, n_integrated)
        ``z_0 .. z_n``; with ``return_outputs`` also ``(n_steps, n_out)``.
    """
    if not isinstance(handle, ReferenceDiagram):
        raise TypeError(f"handle must be a ReferenceDiagram, got {type(handle).__name__}")
    n_steps = check_int("n_steps", n_steps, minimum=0)
    x0 = as_float_array("x0", x0, ndim=1, shape=(handle.n_integrated,))
    if return_outputs and handle.output_logger is None:
        raise ValueError("return_outputs=True needs a diagram built with log_outputs=True")
    handle.reset(x0=x0, theta=theta)
    simulator = handle.simulator
    simulator.Initialize()
    simulator.AdvanceTo(n_steps * handle.dt)
    log = handle.state_logger.FindLog(handle.context)
    data = log.data()
    if data.shape[1] != n_steps + 1:  # pragma: no cover - guards Drake's event timing
        raise RuntimeError(f"expected {n_steps + 1} logged samples, got {data.shape[1]} "
                           f"(dt = {handle.dt}, n_steps = {n_steps})")
    traj = data.T.copy()
    if not return_outputs:
        return traj
    outs = handle.output_logger.FindLog(handle.context).data().T[:n_steps].copy()
    return traj, outs


# ------------------------------------------------------------------------ backends
class DrakeReferenceBackend(ReferenceBackendBase):
    """Runs each rollout (and each start state) in one reused Drake diagram.

    Parameters
    ----------
    policy : GmrPolicy
    starts : array (S, n_integrated)
        Goal-centred start states.
    dt, n_steps : float, int

    ``run(thetas (N, P), seeds=None, situations=None)`` returns ``x (N, S, n+1,
    n_integrated)``; ``situations`` (N,) start indices (one start per rollout) or
    None (every start). A rollout whose theta is not finite, whose simulation raises
    or whose trajectory is not finite is ``failed`` and NaN-filled; why is kept in
    :attr:`last_reasons` (rollout index -> reason). Deterministic (``seeds`` ignored).
    """

    def __init__(self, policy: GmrPolicy, starts, dt: float, n_steps: int):
        super().__init__(policy, starts, dt, n_steps)
        self.handle = build_reference_diagram(policy, self.dt, self.starts[0],
                                              log_outputs=False)
        self.last_reasons: dict[int, str] = {}

    def run(self, thetas, seeds=None, situations=None) -> TrajectoryBatch:
        thetas = check_thetas(thetas, self.n_params)
        idx = situation_indices(situations, thetas.shape[0], self.starts.shape[0])

        def simulate(r: int, s: int, theta) -> dict:
            return {"x": simulate_reference(self.handle, self.starts[idx[r, s]], self.n_steps,
                                            theta=theta)}

        out = run_each(thetas, idx.shape[1], simulate,
                       {"x": (self.n_steps + 1, self.policy.n_integrated)})
        self.last_reasons = out.reasons
        return TrajectoryBatch(x=out.arrays["x"], dt=self.dt, failed=out.failed)

    def worker_spec(self) -> BackendSpec:
        """The picklable spec that rebuilds this backend in a worker."""
        return reference_spec(self.policy, self.starts, self.dt, self.n_steps, kind="drake")


def build_reference_backend(policy: Any, starts: Any, dt: float, n_steps: int,
                            kind: str = "drake", obstacle: Any = None):
    """Factory of the kinematic reference backends (Rey Sec. 3-4), for :class:`BackendSpec`.

    Parameters
    ----------
    policy : dict or GmrPolicy
        ``GmrPolicy.to_arrays()`` (what a spec carries) or the policy itself.
    starts : array (S, n_integrated)
    dt, n_steps : float, int
    kind : {"drake", "numpy"}
        :class:`DrakeReferenceBackend` or
        :class:`~dsrl_drake.rollouts.numpy_backend.NumpyReferenceBackend`.
    obstacle : BoxObstacle or BoxWalls, optional
        Numpy backend only.
    """
    policy = as_gmr_policy(policy)
    if check_kind(kind) == "drake":
        if obstacle is not None:
            raise ValueError("the Drake reference backend does not model obstacles")
        return DrakeReferenceBackend(policy, starts, dt, n_steps)
    return NumpyReferenceBackend(policy, starts, dt, n_steps, obstacle=obstacle)


def reference_spec(policy: Any, starts: Any, dt: float, n_steps: int, kind: str = "drake",
                   obstacle: Any = None) -> BackendSpec:
    """A :class:`BackendSpec` of the kinematic reference scenario (Rey Sec. 3-4)."""
    pol = as_gmr_policy(policy)
    kw = dict(policy=pol.to_arrays(), starts=np.array(starts, dtype=float), dt=float(dt),
              n_steps=int(n_steps), kind=check_kind(kind), obstacle=obstacle)
    return BackendSpec(build_reference_backend, kw, n_params=pol.n_params,
                       name=f"reference[{kind}]")
