"""Variable impedance control of a point mass (Rey Sec. 5.2, Eq. (29)-(33), (50)): numpy core.

No Drake import: the Drake systems (:mod:`dsrl_drake.systems.impedance`,
:mod:`dsrl_drake.systems.disturbances`) are thin adapters over the functions here,
and :func:`simulate_impedance` is the vectorized numpy twin of the Drake diagram of
:mod:`dsrl_drake.scenarios.point_mass` (same discrete scheme, equal to round-off).
:func:`run_impedance_loop` is the one time loop of that scheme: it serves
:func:`simulate_impedance` and the reference families of
:mod:`dsrl_drake.plants.comparison` (:func:`~dsrl_drake.plants.comparison.simulate_point_mass`).

The discrete system (the explicit reading of Rey Eq. (29)-(33), ``ERRATA.md``)
-------------------------------------------------------------------------------
Step i = 1..n maps the state of step i-1 to that of step i::

    v^ref_i, s_i = GMR(x^ref_{i-1}; theta)                         Eq. (34), (36)
    s_i <- clamp(s_i, s_min, s_max)  (applied stiffness)
    S_i = diag(s_i),  D_i = diag(2 sqrt(s_i m))                    Sec. 5.2 (critical damping)
    u_i = S_i (x^ref_{i-1} - x_{i-1}) + D_i (v^ref_i - v_{i-1})    Eq. (33), explicit
    a_i = (u_i + f_dist(x_{i-1}) - c v_{i-1}) / m                  Eq. (31) + disturbance
    v_i = v_{i-1} + a_i dt                                         Eq. (30)
    x_i = x_{i-1} + v_i dt                                         Eq. (29)
    x^ref_i = x^ref_{i-1} + v^ref_i dt                             Eq. (32)

i.e. semi-implicit (symplectic) Euler for the plant, which is exactly what Drake's
discrete ``MultibodyPlant`` computes for a free body on prismatic joints when all
forces are applied explicitly (no joint damping, no limits, no contact).

Stiffness modes: *isotropic* (the policy outputs one stiffness, used for every
dimension, Rey App. C.1) or *diagonal* (one stiffness per dimension, Rey Sec. 5.2).

The disturbances (the divergent field of Rey Eq. (50) and the half-plane force of Rey
Sec. 5.4) are in :mod:`dsrl_drake.plants.force_fields`, the configuration
(:class:`PointMassConfig`, :class:`Situation`) in :mod:`dsrl_drake.plants.point_mass_config`;
both are re-exported here.

Units: state units. In the LASA studies positions are mm, time s and the mass kg,
so forces are mN and stiffness mN/mm = N/m, damping mN s/mm = N s/m.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any, NamedTuple, Protocol

import numpy as np

from dsrl_drake.core.checks import as_float_array, check_int, check_positive
from dsrl_drake.learning.costs import TrajectoryBatch
from dsrl_drake.plants.force_fields import (
    DivergentFieldSpec,
    HalfPlaneSpec,
    divergent_force,
    half_plane_force,
    half_plane_force_unchecked,
    nearest_point_on_polyline,
    nearest_point_unchecked,
    polyline_segments,
)
from dsrl_drake.plants.point_mass_config import (
    STIFFNESS_MODES,
    PointMassConfig,
    Situation,
    check_stiffness_bounds,
    expand_situations,
    stiffness_mode_of,
)

__all__ = [
    "STIFFNESS_MODES",
    "DivergentFieldSpec",
    "HalfPlaneSpec",
    "ImpedanceLoop",
    "PointMassConfig",
    "ReferenceSource",
    "Situation",
    "check_stiffness_bounds",
    "clamp_stiffness",
    "critical_damping",
    "divergent_force",
    "expand_situations",
    "expand_stiffness",
    "half_plane_force",
    "half_plane_force_unchecked",
    "impedance_force",
    "impedance_force_unchecked",
    "nearest_point_on_polyline",
    "nearest_point_unchecked",
    "point_mass_step",
    "point_mass_step_unchecked",
    "polyline_segments",
    "run_impedance_loop",
    "simulate_impedance",
    "stiffness_mode_of",
]


# ----------------------------------------------------------------- impedance law
def clamp_stiffness(s, s_min: float = 0.0, s_max: float = np.inf) -> np.ndarray:
    """Applied stiffness ``clamp(s, s_min, s_max)`` (elementwise, batched).

    Parameters
    ----------
    s : array (...)
        Stiffness from the policy (may be below ``s_min``, even negative).
    s_min, s_max : float
        Bounds, ``0 <= s_min <= s_max`` (``s_max`` may be ``inf``).

    Returns
    -------
    array (...)
    """
    s_min, s_max = check_stiffness_bounds(s_min, s_max)
    s = as_float_array("s", s)
    return np.clip(s, s_min, s_max)


def critical_damping(s, mass: float) -> np.ndarray:
    """Damping gains ``2 sqrt(s m)`` of a critically damped impedance (Rey Sec. 5.2).

    ``D = diag(2 sqrt(s m))`` makes each axis of ``m xddot + D xdot + s x = 0``
    critically damped. ``s (...)`` must be >= 0 (clamp it first).
    """
    mass = check_positive("mass", mass)
    s = as_float_array("s", s)
    if np.any(s < 0):
        raise ValueError(f"s must be non-negative for critical damping, got min {s.min()}")
    return 2.0 * np.sqrt(s * mass)


def expand_stiffness(s, dims: int) -> np.ndarray:
    """The diagonal of ``S``: ``s (..., 1)`` (isotropic) or ``(..., dims)`` -> ``(..., dims)``."""
    dims = check_int("dims", dims, minimum=1)
    s = as_float_array("s", s, min_ndim=1)
    if s.shape[-1] not in (1, dims):
        raise ValueError(f"s must have last dimension 1 (isotropic) or {dims} (diagonal), "
                         f"got shape {s.shape}")
    return np.broadcast_to(s, s.shape[:-1] + (dims,))


def impedance_force_unchecked(x_ref: np.ndarray, v_ref: np.ndarray, x: np.ndarray,
                              v: np.ndarray, s: np.ndarray, mass: float, s_min: float,
                              s_max: float) -> tuple[np.ndarray, np.ndarray]:
    """:func:`impedance_force` without validation (the hot path), Rey Eq. (33).

    ``u = S (x_ref - x) + D (v_ref - v)`` with ``S = diag(clamp(s, s_min, s_max))``
    and ``D = diag(2 sqrt(S m))`` (critical damping, Rey Sec. 5.2). Arrays as in
    :func:`impedance_force` (already float, bounds already checked). The Drake
    controller (:mod:`dsrl_drake.systems.impedance`) and :func:`run_impedance_loop`
    both call this, so they do the same arithmetic.

    Returns
    -------
    u : array (..., d)
    s_applied : array, shape of ``s``
        The clamped stiffness.
    """
    s_applied = np.minimum(np.maximum(s, s_min), s_max)
    s_full = s_applied if s_applied.shape[-1] == x.shape[-1] else \
        np.broadcast_to(s_applied, s_applied.shape[:-1] + (x.shape[-1],))
    u = s_full * (x_ref - x) + 2.0 * np.sqrt(s_full * mass) * (v_ref - v)
    return u, s_applied


def impedance_force(x_ref, v_ref, x, v, s, mass: float, *, s_min: float = 0.0,
                    s_max: float = np.inf, return_stiffness: bool = False):
    """Variable impedance law, Rey Eq. (33): ``u = S (x_ref - x) + D (v_ref - v)``.

    ``S = diag(clamp(s, s_min, s_max))`` and ``D = diag(2 sqrt(s m))`` of the clamped
    ``s`` (critical damping, Rey Sec. 5.2). In the explicit reading (``ERRATA.md``)
    ``x, v`` are the plant state of the previous step, ``x_ref`` the reference of the
    previous step and ``v_ref = GMR(x_ref)``.

    Parameters
    ----------
    x_ref, v_ref, x, v : array (..., d)
        Reference position and velocity, measured position and velocity.
    s : array (..., 1) or (..., d)
        Stiffness: one value for every dimension (isotropic) or one per dimension
        (diagonal). Broadcast against the other leading dimensions.
    mass : float
        Point mass m (> 0), for the damping rule.
    s_min, s_max : float
        Bounds of the applied stiffness (``0 <= s_min <= s_max``).
    return_stiffness : bool
        Also return the applied (clamped) stiffness, shape of ``s``.

    Returns
    -------
    u : array (..., d)
    s_applied : array, shape of ``s`` (only if ``return_stiffness``)
    """
    mass = check_positive("mass", mass)
    s_min, s_max = check_stiffness_bounds(s_min, s_max)
    x_ref = as_float_array("x_ref", x_ref, min_ndim=1)
    d = x_ref.shape[-1]
    v_ref = as_float_array("v_ref", v_ref, shape=(d,))
    x = as_float_array("x", x, shape=(d,))
    v = as_float_array("v", v, shape=(d,))
    s = as_float_array("s", s, min_ndim=1)
    if s.shape[-1] not in (1, d):
        raise ValueError(f"s must have last dimension 1 (isotropic) or {d} (diagonal), "
                         f"got shape {s.shape}")
    u, s_applied = impedance_force_unchecked(x_ref, v_ref, x, v, s, mass, s_min, s_max)
    return (u, s_applied) if return_stiffness else u


# --------------------------------------------------------------------- plant step
def point_mass_step(x, v, u, f_ext, mass: float, damping: float, dt: float):
    """One step of the damped point mass, Rey Eq. (29)-(31) (semi-implicit Euler).

    ``a = (u + f_ext - c v) / m``, ``v' = v + a dt``, ``x' = x + v' dt``. The
    external force ``f_ext`` (the disturbance) and the viscous damping are evaluated
    at the old state, like the command ``u``; this is the step of Drake's discrete
    ``MultibodyPlant`` with these forces applied as inputs.

    Parameters
    ----------
    x, v, u, f_ext : array (..., d)
        Position, velocity, command and external force (broadcast).
    mass, damping, dt : float
        m > 0, c >= 0, dt > 0.

    Returns
    -------
    x_new, v_new : array (..., d)
    """
    mass = check_positive("mass", mass)
    damping = check_positive("damping", damping, allow_zero=True)
    dt = check_positive("dt", dt)
    return point_mass_step_unchecked(np.asarray(x, float), np.asarray(v, float),
                                     np.asarray(u, float), np.asarray(f_ext, float),
                                     mass, damping, dt)


def point_mass_step_unchecked(x: np.ndarray, v: np.ndarray, u: np.ndarray, f_ext,
                              mass: float, damping: float, dt: float
                              ) -> tuple[np.ndarray, np.ndarray]:
    """:func:`point_mass_step` without validation (the hot path), Rey Eq. (29)-(31).

    ``a = (u + (f_ext - c v)) / m``, ``v' = v + a dt``, ``x' = x + v' dt`` on float
    arrays (``f_ext`` broadcasts against ``x``).
    """
    # Force order matches the Drake diagram: u (actuation) + [disturbances + (-c v)]
    # (the Adder feeding the plant's applied generalized force).
    a = (u + (f_ext + (-damping) * v)) / mass
    v_new = v + a * dt
    return x + v_new * dt, v_new



# ------------------------------------------------------------------- the time loop
class ReferenceSource(Protocol):
    """What drives the impedance law at every step of :func:`run_impedance_loop`."""

    def outputs(self, i: int, x: np.ndarray) -> tuple:
        """``(x_ref, v_ref, s, learner_state or None)`` of step ``i`` given the
        measured positions ``x (..., d)`` of the previous step."""

    def advance(self, i: int, out: tuple) -> None:
        """Move to step ``i + 1`` (``out``: what :meth:`outputs` returned at step ``i``)."""


class ImpedanceLoop(NamedTuple):
    """Arrays of :func:`run_impedance_loop`, time on axis -2 (leading axes of ``x0``)."""

    x: np.ndarray
    """Plant positions ``x_0..x_n`` (..., n+1, d)."""
    v: np.ndarray
    """Plant velocities (..., n+1, d)."""
    x_ref: np.ndarray
    """References ``x^ref_0..x^ref_{n-1}`` the law used (..., n, d)."""
    stiffness: np.ndarray
    """Applied (clamped) stiffness (..., n, d_s)."""
    actuation: np.ndarray
    """Commands ``u_1..u_n`` (..., n, d)."""
    learner_states: np.ndarray | None
    """The reference's learner states (..., n, k), or None if it gives none."""


def run_impedance_loop(reference: ReferenceSource, x0: np.ndarray, v0: np.ndarray,
                       n_steps: int, *, dt: float, mass: float, damping: float,
                       s_min: float, s_max: float,
                       external_force: Callable[[int, np.ndarray], Any] | None = None,
                       held: np.ndarray | None = None) -> ImpedanceLoop:
    """The discrete impedance-controlled point mass, Rey Eq. (29)-(33) (module docstring).

    Step ``i = 0..n-1``: ``(x_ref, v_ref, s) = reference.outputs(i, x_i)``; ``u =``
    :func:`impedance_force_unchecked`; the plant steps by
    :func:`point_mass_step_unchecked` with ``external_force(i, x_i)`` (zero if None),
    or, where ``held[i]``, keeps its position with zero velocity; then
    ``reference.advance(i, out)``. Inputs are not validated (the callers do).

    Parameters
    ----------
    reference : ReferenceSource
    x0, v0 : array (..., d)
        Start state of every rollout (float, full leading shape; copied).
    n_steps : int
    dt, mass, damping, s_min, s_max : float
        Time step, m, c and the stiffness bounds (already checked).
    external_force : callable ``(i, x) -> f``, optional
        Force on the plant at step ``i`` (broadcasts against ``x``).
    held : bool array (n_steps,), optional
        Steps at which the plant is held still.

    Returns
    -------
    ImpedanceLoop
    """
    lead, d = x0.shape[:-1], x0.shape[-1]
    n = n_steps
    xs = np.empty(lead + (n + 1, d))
    vs = np.empty(lead + (n + 1, d))
    refs = np.empty(lead + (n, d))
    us = np.empty(lead + (n, d))
    ss = ls = None
    x, v = x0.copy(), v0.copy()
    xs[..., 0, :], vs[..., 0, :] = x, v
    zero_force = np.zeros(lead + (d,))
    with np.errstate(over="ignore", invalid="ignore"):
        for i in range(n):
            out = reference.outputs(i, x)
            z, v_ref, s, learner_state = out
            u, s_app = impedance_force_unchecked(z, v_ref, x, v, s, mass, s_min, s_max)
            if ss is None:
                ss = np.empty(lead + (n, s_app.shape[-1]))
            if ls is None and learner_state is not None:
                ls = np.empty(lead + (n, learner_state.shape[-1]))
            refs[..., i, :], ss[..., i, :], us[..., i, :] = z, s_app, u
            if ls is not None:
                ls[..., i, :] = learner_state
            if held is not None and held[i]:
                v = np.zeros_like(v)
            else:
                f = zero_force if external_force is None else external_force(i, x)
                x, v = point_mass_step_unchecked(x, v, u, f, mass, damping, dt)
            reference.advance(i, out)
            xs[..., i + 1, :], vs[..., i + 1, :] = x, v
    if ss is None:
        ss = np.empty(lead + (0, 0))
    return ImpedanceLoop(xs, vs, refs, ss, us, ls)


class _PolicyReference:
    """The GMR reference of Rey Eq. (32), (34): ``x^ref_i = x^ref_{i-1} + GMR(x^ref_{i-1}) dt``."""

    def __init__(self, policy: Any, A, b, z0: np.ndarray, dt: float, vel: slice,
                 stiff: slice | None, fixed: np.ndarray | None, n_s: int) -> None:
        self.policy, self.A, self.b, self.z, self.dt = policy, A, b, z0.copy(), dt
        self.vel, self.stiff, self.fixed, self.n_s = vel, stiff, fixed, n_s

    def outputs(self, i: int, x: np.ndarray) -> tuple:
        y = self.policy.evaluate(self.z, self.A, self.b)
        s = (y[..., self.stiff] if self.stiff is not None
             else np.broadcast_to(self.fixed, self.z.shape[:-1] + (self.n_s,)))
        return self.z, y[..., self.vel], s, None

    def advance(self, i: int, out: tuple) -> None:
        self.z = self.z + out[1] * self.dt


# ----------------------------------------------------------------- batched rollout
def simulate_impedance(policy: Any, thetas, x0s, cfg: PointMassConfig,
                       situations: Sequence[Situation] | None = None, *, v0s=None):
    """Reference + impedance controller + point mass for all rollouts at once (numpy).

    Integrates the explicit reading of Rey Eq. (29)-(34) (module docstring) for
    every parameter vector and every situation, looping only over time. Equal to
    the Drake diagram of :mod:`dsrl_drake.scenarios.point_mass` to round-off.

    Parameters
    ----------
    policy : GmrPolicy
        Inputs are the (goal-centred) reference position; outputs ``velocity`` (size
        d = n_in) and optionally ``stiffness`` (1 or d); no extra integrated blocks.
    thetas : array (N, P) or None
        Parameter vectors in the policy's parameterization (None: ``policy.theta``,
        N = 1). Must be finite.
    x0s : array (S, d)
        Start positions (the reference and the plant start there, at rest unless
        ``v0s``), in the policy's goal-centred frame.
    cfg : PointMassConfig
    situations : sequence of Situation, optional
        One per start (length S); default: every configured disturbance on.
    v0s : array (S, d), optional
        Initial plant velocities (default 0).

    Returns
    -------
    TrajectoryBatch
        ``x (N, S, n+1, d)`` measured positions, ``velocities (N, S, n+1, d)``,
        ``policy_states (N, S, n, d)`` the reference ``x^ref_0..x^ref_{n-1}`` where
        the policy was evaluated, ``stiffness (N, S, n, d_s)`` the applied (clamped)
        stiffness, ``extras = {"x_ref": (N, S, n+1, d), "actuation": (N, S, n, d)}``,
        ``failed (N,)`` where any value became non-finite.
    """
    if not isinstance(cfg, PointMassConfig):
        raise TypeError(f"cfg must be a PointMassConfig, got {type(cfg).__name__}")
    d = int(policy.n_in)
    if int(policy.n_integrated) != d:
        raise ValueError(f"the point mass integrates only the velocity block; the policy "
                         f"integrates {policy.n_integrated} states for {d} inputs")
    n_s = cfg.stiffness_size(policy, d)
    slices = policy.block_slices
    vel = slices["velocity"]
    stiff = slices.get("stiffness")
    if thetas is None:
        thetas = policy.theta[None]
    thetas = as_float_array("thetas", thetas, ndim=2, shape=(policy.n_params,))
    N = thetas.shape[0]
    x0s = as_float_array("x0s", np.atleast_2d(x0s), ndim=2, shape=(d,))
    S = x0s.shape[0]
    situations = [Situation()] * S if situations is None else list(situations)
    if len(situations) != S:
        raise ValueError(f"situations must hold one Situation per start ({S}), got "
                         f"{len(situations)}")
    v0s = np.zeros_like(x0s) if v0s is None else as_float_array("v0s", v0s, ndim=2,
                                                                shape=(d,))
    if v0s.shape != x0s.shape:
        raise ValueError(f"v0s must have shape {x0s.shape}, got {v0s.shape}")

    field_spec, half = cfg.field, cfg.half_plane
    if field_spec is not None:
        path = field_spec.path_array
        if path.shape[1] != d:
            raise ValueError(f"field.path has {path.shape[1]}-D points, the policy {d}-D")
        seg = polyline_segments(path)
        f_scale = np.array([s.field_scale for s in situations])[:, None]  # (S, 1)
    if half is not None:
        h_force = np.asarray(half.force)
        h_normal = np.asarray(half.normal)
        if h_force.shape != (d,):
            raise ValueError(f"half_plane.force has size {h_force.size}, the policy {d}-D")
        h_scale = np.array([s.half_plane_scale for s in situations])[:, None]
    fixed = None if cfg.fixed_stiffness is None else np.asarray(cfg.fixed_stiffness)

    A, b = policy.kernel_parameters(thetas[:, None, :])  # (N, 1, K, n_out, n_in)
    shape = (N, S)
    x = np.broadcast_to(x0s, shape + (d,)).copy()
    ref = _PolicyReference(policy, A, b, x, cfg.dt, vel, stiff, fixed, n_s)
    force = None
    if field_spec is not None or half is not None:
        zero_force = np.zeros(shape + (d,))

        def force(i, x):  # Rey Eq. (50) and Sec. 5.4, scaled per situation
            f = zero_force
            if field_spec is not None:
                f = f_scale * (field_spec.gain
                               * (x - nearest_point_unchecked(x, path, field_spec.segments, seg)))
            if half is not None:
                f = f + h_scale * half_plane_force_unchecked(x, h_force, h_normal, half.offset)
            return f
    loop = run_impedance_loop(ref, x, np.broadcast_to(v0s, shape + (d,)), cfg.n_steps,
                              dt=cfg.dt, mass=cfg.mass, damping=cfg.damping, s_min=cfg.s_min,
                              s_max=cfg.s_max, external_force=force)
    xs, vs = loop.x, loop.v
    refs = np.concatenate([loop.x_ref, ref.z[:, :, None]], axis=2)
    failed = ~(np.all(np.isfinite(xs), axis=(1, 2, 3)) & np.all(np.isfinite(vs), axis=(1, 2, 3))
               & np.all(np.isfinite(refs), axis=(1, 2, 3)))
    return TrajectoryBatch(x=xs, dt=cfg.dt, policy_states=refs[:, :, :-1],
                           stiffness=loop.stiffness, velocities=vs,
                           extras={"x_ref": refs, "actuation": loop.actuation}, failed=failed)
