"""Variable impedance control of a point mass (Rey Sec. 5.2, Eq. (29)-(33), (50)): numpy core.

No Drake import: the Drake systems (:mod:`dsrl_drake.systems.impedance`,
:mod:`dsrl_drake.systems.disturbances`) are thin adapters over the functions here,
and :func:`simulate_impedance` is the vectorized numpy twin of the Drake diagram of
:mod:`dsrl_drake.scenarios.point_mass` (same discrete scheme, equal to round-off).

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

Disturbances (all in the plant's world frame, which is the policy's goal-centred frame):

- the divergent force field of Rey Eq. (50), :func:`divergent_force`:
  ``f = gain * (x - p(x))`` with ``p(x)`` the nearest point of a nominal polyline
  (distance to its *segments*, or to its vertices only as Eq. (50) literally
  writes), so ``|f| = gain * dist(x, path)``, pointing away from the path, and
  ``f = 0`` on the path;
- the constant half-plane force of Rey Sec. 5.4, :func:`half_plane_force`:
  ``f = force`` where ``normal . x > offset`` (``[0, 10]`` for ``x1 > -5`` in the
  paper's workspace), else 0.

Units: state units. In the LASA studies positions are mm, time s and the mass kg,
so forces are mN and stiffness mN/mm = N/m, damping mN s/mm = N s/m.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from dsrl_drake.core.checks import as_float_array, check_int, check_positive
from dsrl_drake.learning.tasks import TrajectoryBatch

__all__ = [
    "STIFFNESS_MODES",
    "DivergentFieldSpec",
    "HalfPlaneSpec",
    "PointMassConfig",
    "Situation",
    "clamp_stiffness",
    "critical_damping",
    "divergent_force",
    "expand_situations",
    "expand_stiffness",
    "half_plane_force",
    "impedance_force",
    "nearest_point_on_polyline",
    "point_mass_step",
    "simulate_impedance",
    "stiffness_mode_of",
]

#: ``"isotropic"``: one stiffness for every dimension; ``"diagonal"``: one per dimension.
STIFFNESS_MODES = ("isotropic", "diagonal")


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
    s_min, s_max = _check_bounds(s_min, s_max)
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


def stiffness_mode_of(n_stiffness: int, dims: int) -> str:
    """``"isotropic"`` for one stiffness, ``"diagonal"`` for ``dims`` (``dims > 1``)."""
    if n_stiffness == dims and dims > 1:
        return "diagonal"
    if n_stiffness == 1:
        return "isotropic"
    raise ValueError(f"a stiffness of size {n_stiffness} fits neither isotropic (1) nor "
                     f"diagonal ({dims}) control of {dims} dimensions")


def _impedance_force(x_ref, v_ref, x, v, s, mass, s_min, s_max):
    """Hot path of :func:`impedance_force` (no validation); returns ``(u, s_applied)``.

    The Drake controller and :func:`simulate_impedance` both call this, so they do
    the same arithmetic.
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
    s_min, s_max = _check_bounds(s_min, s_max)
    x_ref = as_float_array("x_ref", x_ref, min_ndim=1)
    d = x_ref.shape[-1]
    v_ref = as_float_array("v_ref", v_ref, shape=(d,))
    x = as_float_array("x", x, shape=(d,))
    v = as_float_array("v", v, shape=(d,))
    s = as_float_array("s", s, min_ndim=1)
    if s.shape[-1] not in (1, d):
        raise ValueError(f"s must have last dimension 1 (isotropic) or {d} (diagonal), "
                         f"got shape {s.shape}")
    u, s_applied = _impedance_force(x_ref, v_ref, x, v, s, mass, s_min, s_max)
    return (u, s_applied) if return_stiffness else u


def _check_bounds(s_min: float, s_max: float) -> tuple[float, float]:
    try:
        lo, hi = float(s_min), float(s_max)
    except (TypeError, ValueError) as exc:
        raise TypeError(f"s_min and s_max must be numbers, got {s_min!r}, {s_max!r}") from exc
    if not np.isfinite(lo) or lo < 0:
        raise ValueError(f"s_min must be finite and >= 0, got {lo}")
    if np.isnan(hi) or hi < lo:
        raise ValueError(f"s_max must be >= s_min = {lo}, got {hi}")
    return lo, hi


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
    return _point_mass_step(np.asarray(x, float), np.asarray(v, float), np.asarray(u, float),
                            np.asarray(f_ext, float), mass, damping, dt)


def _point_mass_step(x, v, u, f_ext, mass, damping, dt):
    # Force order matches the Drake diagram: u (actuation) + [disturbances + (-c v)]
    # (the Adder feeding the plant's applied generalized force).
    a = (u + (f_ext + (-damping) * v)) / mass
    v_new = v + a * dt
    return x + v_new * dt, v_new


# --------------------------------------------------------------------- disturbances
def nearest_point_on_polyline(x, path, *, segments: bool = True):
    """Nearest point of a polyline and the distance to it (batched).

    Parameters
    ----------
    x : array (..., d)
    path : array (M, d)
        Polyline vertices, M >= 1.
    segments : bool
        Distance to the segments (default), or to the vertices only (Rey Eq. (50)
        read literally: ``min_j ||x - x_j^nom||``).

    Returns
    -------
    p : array (..., d)
        Nearest point (the first one on ties).
    dist : array (...)
    """
    x = as_float_array("x", x, min_ndim=1)
    path = as_float_array("path", path, ndim=2, shape=(x.shape[-1],))
    if path.shape[0] < 1:
        raise ValueError("path must hold at least one vertex")
    p = _nearest_point(x, path, segments)
    diff = x - p
    return p, np.sqrt(np.sum(diff * diff, axis=-1))


def _segments_of(path: np.ndarray):
    """Start points, directions and inverse squared lengths of a polyline's segments."""
    if path.shape[0] == 1:
        a = path
        ab = np.zeros_like(path)
    else:
        a = path[:-1]
        ab = path[1:] - path[:-1]
    len2 = np.sum(ab * ab, axis=-1)
    inv = np.divide(1.0, len2, out=np.zeros_like(len2), where=len2 > 0)
    return a, ab, inv


def _nearest_point(x, path, segments=True, seg=None):
    """Nearest point of the polyline to ``x (..., d)`` (no validation; first on ties)."""
    if not segments:
        cand = np.broadcast_to(path, x.shape[:-1] + path.shape)
    else:
        a, ab, inv = _segments_of(path) if seg is None else seg
        t = np.sum((x[..., None, :] - a) * ab, axis=-1) * inv
        t = np.minimum(np.maximum(t, 0.0), 1.0)
        cand = a + t[..., None] * ab  # (..., M-1, d)
    diff = x[..., None, :] - cand
    j = np.argmin(np.sum(diff * diff, axis=-1), axis=-1)
    if x.ndim == 1:  # fast path for the Drake system (one point)
        return cand[j]
    return np.take_along_axis(cand, j[..., None, None], axis=-2)[..., 0, :]


def divergent_force(x, path, gain: float = 10.0, *, segments: bool = True) -> np.ndarray:
    """Divergent force field of Rey Eq. (50), batched over ``x (..., d)``.

    ``f(x) = gain * (x - p(x))`` with ``p(x)`` the nearest point of the nominal
    polyline ``path (M, d)``: magnitude ``gain * dist(x, path)``, direction away from
    the nearest point of the path, zero on the path (the field's ridge). At points
    equidistant from several parts of the path the first nearest point is used.

    Parameters
    ----------
    x : array (..., d)
    path : array (M, d)
    gain : float
        Force per unit distance (10 in the paper's workspace), >= 0.
    segments : bool
        Nearest point on the segments (default) or among the vertices only.

    Returns
    -------
    array (..., d)
    """
    gain = check_positive("gain", gain, allow_zero=True)
    x = as_float_array("x", x, min_ndim=1)
    path = as_float_array("path", path, ndim=2, shape=(x.shape[-1],))
    if path.shape[0] < 1:
        raise ValueError("path must hold at least one vertex")
    return gain * (x - _nearest_point(x, path, segments))


def half_plane_force(x, force, normal, offset: float) -> np.ndarray:
    """Constant force in a half-plane (Rey Sec. 5.4), batched over ``x (..., d)``.

    ``f(x) = force`` where ``normal . x > offset`` (strict), else 0. The paper's
    disturbance ``f = [0, 10]`` for ``x1 > -5`` is ``normal = [1, 0], offset = -5``.
    """
    x = as_float_array("x", x, min_ndim=1)
    d = x.shape[-1]
    force = as_float_array("force", force, ndim=1, shape=(d,))
    normal = as_float_array("normal", normal, ndim=1, shape=(d,))
    offset = float(as_float_array("offset", offset, ndim=0))
    return _half_plane(x, force, normal, offset)


def _half_plane(x, force, normal, offset):
    inside = (x @ normal) > offset
    return np.where(inside[..., None], force, 0.0)


# ------------------------------------------------------------------- configuration
def _as_tuple(name: str, value, ndim: int) -> tuple:
    arr = as_float_array(name, value, ndim=ndim)
    return tuple(map(tuple, arr.tolist())) if ndim == 2 else tuple(arr.tolist())


@dataclass(frozen=True)
class DivergentFieldSpec:
    """The divergent force field of Rey Eq. (50) (see :func:`divergent_force`).

    Attributes
    ----------
    path : tuple of points, (M, d)
        Nominal path (polyline vertices) where the force is zero, in the plant's
        world frame (the policy's goal-centred frame).
    gain : float
        Force per unit distance (paper: 10), >= 0.
    segments : bool
        Distance to the polyline's segments (default) or its vertices only.
    """

    path: tuple[tuple[float, ...], ...]
    gain: float = 10.0
    segments: bool = True

    def __post_init__(self) -> None:
        path = as_float_array("path", self.path, ndim=2)
        if path.shape[0] < 1 or path.shape[1] < 1:
            raise ValueError(f"path must have shape (M >= 1, d >= 1), got {path.shape}")
        object.__setattr__(self, "path", _as_tuple("path", path, 2))
        object.__setattr__(self, "gain", check_positive("gain", self.gain, allow_zero=True))
        object.__setattr__(self, "segments", bool(self.segments))

    @property
    def path_array(self) -> np.ndarray:
        """The path as an array (M, d)."""
        return np.array(self.path, dtype=float)

    def __call__(self, x) -> np.ndarray:
        """The force at ``x (..., d)``."""
        return divergent_force(x, self.path_array, self.gain, segments=self.segments)


@dataclass(frozen=True)
class HalfPlaneSpec:
    """A constant force in the half-plane ``normal . x > offset`` (Rey Sec. 5.4).

    Defaults are the paper's numbers (its unit-less workspace): ``f = [0, 10]`` for
    ``x1 > -5``; a scenario maps them to its own workspace.
    """

    force: tuple[float, ...] = (0.0, 10.0)
    normal: tuple[float, ...] = (1.0, 0.0)
    offset: float = -5.0

    def __post_init__(self) -> None:
        force = _as_tuple("force", self.force, 1)
        normal = _as_tuple("normal", self.normal, 1)
        if len(force) != len(normal) or not force:
            raise ValueError(f"force and normal must have the same size >= 1, got "
                             f"{len(force)} and {len(normal)}")
        if not np.any(np.asarray(normal)):
            raise ValueError("normal must not be zero")
        object.__setattr__(self, "force", force)
        object.__setattr__(self, "normal", normal)
        object.__setattr__(self, "offset", float(as_float_array("offset", self.offset, ndim=0)))

    def __call__(self, x) -> np.ndarray:
        """The force at ``x (..., d)``."""
        return half_plane_force(x, self.force, self.normal, self.offset)


@dataclass(frozen=True)
class Situation:
    """One trial condition of a rollout (Rey Sec. 5.4: with or without disturbance).

    Each disturbance of the config is multiplied by its scale (1: as configured,
    0: off). A scale for a disturbance the config does not have is ignored.
    """

    name: str = "nominal"
    field_scale: float = 1.0
    half_plane_scale: float = 1.0

    def __post_init__(self) -> None:
        for attr in ("field_scale", "half_plane_scale"):
            v = float(as_float_array(attr, getattr(self, attr), ndim=0))
            object.__setattr__(self, attr, v)


@dataclass(frozen=True)
class PointMassConfig:
    """The impedance-controlled point mass of Rey Sec. 5 (state units: mm, s, kg).

    The paper gives no mass, damping, time step or horizon. Defaults, for the LASA
    millimetre workspace (~50 mm wide, demos of 2.5-5 s, speeds up to ~60 mm/s):

    - ``dt = 0.01`` s and ``n_steps = 600`` (6 s): the PI² studies' policy time step
      and horizon.
    - ``mass = 0.1`` kg: with positions in mm, forces are mN and stiffness N/m
      (mN/mm). Rey's s0 = 10-20 N/m then give natural frequencies sqrt(s/m) of
      10-14 rad/s, fast against the ~0.25 Hz LASA motions, so the undisturbed point
      mass tracks the reference closely (Rey Fig. 12: "tracks almost perfectly";
      NShape, s = 10: max error 1.4 mm, mean 0.4 mm), while a constant disturbance f
      still moves it by f / s. With m = 1 kg the lag would be ~5 mm (10 % of the
      workspace) from inertia alone.
    - ``damping = 0.1`` N s/m ("some damping", Rey Sec. 5.2): a lag of ``c v / s``
      ~ 0.6 mm at 60 mm/s with s = 10.
    - ``s_min = 1`` N/m: keeps ``sqrt(s m)`` real and the controller alive when the
      learned stiffness goes to or below zero.
    - ``s_max = 500`` N/m: ``omega dt = 0.71``, inside the stability limit of
      semi-implicit Euler for a critically damped axis,
      ``s dt^2/m + 4 sqrt(s dt^2/m) + 2 c dt/m < 4`` (``s < 680`` N/m here; see
      :meth:`max_stable_stiffness`, checked at construction).

    Attributes
    ----------
    dt : float
        Time step of the policy, the reference integrator, the controller and the
        plant (s).
    n_steps : int
        Episode length in steps.
    mass : float
        Point mass m (the plant's body mass and the controller's m, Rey Sec. 5.2).
    damping : float
        Viscous damping c of Rey Eq. (31) (force per unit velocity), applied
        explicitly at the previous step's velocity.
    s_min, s_max : float
        Bounds of the applied stiffness.
    stiffness_mode : {"auto", "isotropic", "diagonal"}
        Checked against the policy's stiffness block (``"auto"``: from its size).
    fixed_stiffness : tuple of float, optional
        Constant stiffness (1 or d values) for a policy without a stiffness block.
    field : DivergentFieldSpec, optional
        The divergent force field (Rey Eq. (50)); None: none.
    half_plane : HalfPlaneSpec, optional
        The half-plane constant force (Rey Sec. 5.4); None: none.
    model_path : str, optional
        SDF of the point mass (default: the repository's ``models/point_mass_2d.sdf``).
    """

    dt: float = 0.01
    n_steps: int = 600
    mass: float = 0.1
    damping: float = 0.1
    s_min: float = 1.0
    s_max: float = 500.0
    stiffness_mode: Literal["auto", "isotropic", "diagonal"] = "auto"
    fixed_stiffness: tuple[float, ...] | None = None
    field: DivergentFieldSpec | None = None
    half_plane: HalfPlaneSpec | None = None
    model_path: str | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "dt", check_positive("dt", self.dt))
        object.__setattr__(self, "n_steps", check_int("n_steps", self.n_steps, minimum=1))
        object.__setattr__(self, "mass", check_positive("mass", self.mass))
        object.__setattr__(self, "damping",
                           check_positive("damping", self.damping, allow_zero=True))
        lo, hi = _check_bounds(self.s_min, self.s_max)
        object.__setattr__(self, "s_min", lo)
        object.__setattr__(self, "s_max", hi)
        limit = self.max_stable_stiffness()
        if np.isfinite(hi) and hi >= limit:
            raise ValueError(f"s_max = {hi} makes the discrete point mass unstable (semi-"
                             f"implicit Euler, critically damped: needs s < {limit:.4g} for "
                             f"mass {self.mass}, damping {self.damping}, dt {self.dt}); "
                             "lower s_max or dt (s_max = inf skips this check)")
        if self.stiffness_mode not in ("auto",) + STIFFNESS_MODES:
            raise ValueError(f"stiffness_mode must be 'auto', 'isotropic' or 'diagonal', got "
                             f"{self.stiffness_mode!r}")
        if self.fixed_stiffness is not None:
            fs = _as_tuple("fixed_stiffness", self.fixed_stiffness, 1)
            if not fs or min(fs) < 0:
                raise ValueError(f"fixed_stiffness must be non-empty and >= 0, got {fs}")
            object.__setattr__(self, "fixed_stiffness", fs)
        if self.field is not None and not isinstance(self.field, DivergentFieldSpec):
            raise TypeError(f"field must be a DivergentFieldSpec, got {type(self.field).__name__}")
        if self.half_plane is not None and not isinstance(self.half_plane, HalfPlaneSpec):
            raise TypeError(f"half_plane must be a HalfPlaneSpec, got "
                            f"{type(self.half_plane).__name__}")

    def max_stable_stiffness(self) -> float:
        """Largest stiffness for which one undisturbed axis is stable (discrete).

        The step of one axis with stiffness s, damping ``D + c`` (``D = 2 sqrt(s m)``)
        has the characteristic polynomial ``l^2 - (2 - a - b) l + (1 - b)`` with
        ``a = s dt^2 / m``, ``b = (D + c) dt / m``; it is stable (Jury) iff
        ``b < 2`` and ``a + 2 b < 4``, i.e. ``a + 4 sqrt(a) + 2 c dt / m < 4``.
        (The first condition then holds too.) Returns 0 if ``2 c dt / m >= 4``.
        """
        k = 4.0 - 2.0 * self.damping * self.dt / self.mass
        if k <= 0:
            return 0.0
        root = -2.0 + np.sqrt(4.0 + k)  # sqrt(a) solving a + 4 sqrt(a) = k
        # b < 2 also needs 2 sqrt(a) + c dt/m < 2, weaker than the above when k > 0.
        return float(root * root * self.mass / self.dt ** 2)

    def stiffness_size(self, policy: Any, dims: int) -> int:
        """Size of the stiffness the controller receives (the policy's block or fixed).

        Raises ``ValueError`` if the policy has no stiffness block and no
        ``fixed_stiffness`` is given, if both are given, or if the size disagrees
        with ``stiffness_mode``.
        """
        slices = getattr(policy, "block_slices", {})
        if "stiffness" in slices:
            if self.fixed_stiffness is not None:
                raise ValueError("the policy has a stiffness block; do not also give "
                                 "fixed_stiffness")
            sl = slices["stiffness"]
            n = sl.stop - sl.start
        elif self.fixed_stiffness is not None:
            n = len(self.fixed_stiffness)
        else:
            raise ValueError("the policy has no 'stiffness' output block: give "
                             "fixed_stiffness in the config")
        mode = stiffness_mode_of(n, dims)
        if self.stiffness_mode != "auto" and mode != self.stiffness_mode:
            raise ValueError(f"stiffness_mode is {self.stiffness_mode!r} but the stiffness "
                             f"has size {n} ({mode}) for {dims} dimensions")
        return n


def expand_situations(starts, situations: Sequence[Situation] | None = None):
    """The S axis of a rollout: every start state with every situation (start-major).

    Parameters
    ----------
    starts : array (n_starts, d) or (d,)
    situations : sequence of Situation, optional
        Default: one :class:`Situation` (every configured disturbance on).

    Returns
    -------
    x0s : array (n_starts * n_situations, d)
    sits : list of Situation (same length)
        Index ``s = i_start * n_situations + i_situation``.
    """
    starts = as_float_array("starts", np.atleast_2d(starts), ndim=2)
    situations = [Situation()] if situations is None else list(situations)
    if not situations:
        raise ValueError("situations must hold at least one Situation")
    for i, sit in enumerate(situations):
        if not isinstance(sit, Situation):
            raise TypeError(f"situations[{i}] must be a Situation, got {type(sit).__name__}")
    x0s = np.repeat(starts, len(situations), axis=0)
    return x0s, situations * starts.shape[0]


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
        seg = _segments_of(path)
        f_scale = np.array([s.field_scale for s in situations])[:, None]  # (S, 1)
    if half is not None:
        h_force = np.asarray(half.force)
        h_normal = np.asarray(half.normal)
        if h_force.shape != (d,):
            raise ValueError(f"half_plane.force has size {h_force.size}, the policy {d}-D")
        h_scale = np.array([s.half_plane_scale for s in situations])[:, None]
    fixed = None if cfg.fixed_stiffness is None else np.asarray(cfg.fixed_stiffness)

    A, b = policy._thetas_to_Ab(thetas[:, None, :])  # (N, 1, K, n_out, n_in)
    n, dt, m, c = cfg.n_steps, cfg.dt, cfg.mass, cfg.damping
    shape = (N, S)
    xs = np.empty(shape + (n + 1, d))
    vs = np.empty(shape + (n + 1, d))
    refs = np.empty(shape + (n + 1, d))
    ss = np.empty(shape + (n, n_s))
    us = np.empty(shape + (n, d))
    x = np.broadcast_to(x0s, shape + (d,)).copy()
    v = np.broadcast_to(v0s, shape + (d,)).copy()
    z = x.copy()
    xs[:, :, 0], vs[:, :, 0], refs[:, :, 0] = x, v, z
    zero_force = np.zeros(shape + (d,))
    with np.errstate(over="ignore", invalid="ignore"):
        for i in range(n):
            y = policy._evaluate(z, A, b)
            v_ref = y[..., vel]
            s = y[..., stiff] if stiff is not None else np.broadcast_to(fixed, shape + (n_s,))
            u, s_app = _impedance_force(z, v_ref, x, v, s, m, cfg.s_min, cfg.s_max)
            f = zero_force
            if field_spec is not None:
                f = f_scale * (field_spec.gain * (x - _nearest_point(x, path, field_spec.segments,
                                                                     seg)))
            if half is not None:
                f = f + h_scale * _half_plane(x, h_force, h_normal, half.offset)
            x, v = _point_mass_step(x, v, u, f, m, c, dt)
            z = z + v_ref * dt
            xs[:, :, i + 1], vs[:, :, i + 1], refs[:, :, i + 1] = x, v, z
            ss[:, :, i], us[:, :, i] = s_app, u
    failed = ~(np.all(np.isfinite(xs), axis=(1, 2, 3)) & np.all(np.isfinite(vs), axis=(1, 2, 3))
               & np.all(np.isfinite(refs), axis=(1, 2, 3)))
    return TrajectoryBatch(x=xs, dt=dt, policy_states=refs[:, :, :-1], stiffness=ss,
                           velocities=vs, extras={"x_ref": refs, "actuation": us},
                           failed=failed)
