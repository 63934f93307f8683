"""Planar Cartesian impedance control of a redundant arm (Rey Sec. 6): numpy core.

No Drake import: :class:`dsrl_drake.systems.cartesian_impedance.CartesianImpedanceController`
is a thin adapter that evaluates the robot model (Jacobian, mass matrix, gravity,
tool pose) with Drake and calls :func:`cartesian_impedance_torque`.

The task coordinates ``[x1, x2, phi, y, roll, yaw]``, the task Jacobian ``J_t = P J``
and the task error are in :mod:`dsrl_drake.plants.cartesian_kinematics`; the gains and
modes in :mod:`dsrl_drake.plants.cartesian_gains`. Both are re-exported here.

The control law
---------------
::

    A      = J_t M^-1 J_t^T + reg I,   Lambda = A^-1               task-space inertia
    K      = diag(s, s, c_phi s, k_y, k_rot, k_rot)                c_phi = 10 (Rey Sec. 6)
    D      = 2 zeta sqrt(K Lambda)                                 see damping modes
    F      = K e + D e_dot                                         task wrench
    tau    = J_t^T F + N^T (k_null (q_nom - q) - d_null v) - tau_g(q)
    N^T    = I - J_t^T Lambda J_t M^-1                             dynamically consistent
    tau    <- clip(tau, -tau_max, tau_max)

``F = [Fx, Fz, -My, Fy, Mx, Mz]`` in world (the ``phi`` entry is the moment about -y).
``tau_g`` is the generalized gravity force on the right-hand side of
``M vdot + C v = tau_g + tau`` (Drake's ``CalcGravityGeneralizedForces``), so
``-tau_g`` is the gravity compensation (of the model the caller evaluates, e.g. arm
plus empty shovel). No Coriolis/centrifugal compensation (as a gravity-compensated
impedance controller on the KUKA LWR; the digging motions are slow) and no inertia
shaping: around a configuration the closed loop is
``Lambda e_ddot + D e_dot + K e = -F_ext``.
The posture term acts only in the nullspace of the 6-D task (one DOF, the elbow
self-motion, for the 7-DOF arm); it uses the dynamically consistent projector
(Khatib 1987), so it produces no task-space acceleration.

Damping modes (``damping_mode``)
    ``"double_diagonalization"`` (default): the modal damping of Albu-Schaeffer et
    al. (2003). With ``S = K^1/2 A K^1/2 = U diag(w) U^T`` (``w_j = omega_j^2``, the
    squared natural frequencies of the linearized loop),
    ``D = 2 zeta K^1/2 U diag(w^-1/2) U^T K^1/2``, which equals
    ``2 zeta L (L^-1 K L^-T)^1/2 L^T`` for any ``Lambda = L L^T`` and damps every mode
    with ratio ``zeta`` exactly. Needs ``K > 0`` (``s_min > 0``).
    ``"diagonal"``: ``D = diag(2 zeta sqrt(K_ii Lambda_ii))``, the decoupled
    approximation (each axis as a 1-DOF mass-spring of mass ``Lambda_ii``), with
    ``Lambda_ii`` the diagonal of the full ``Lambda`` (``inertia_mode="full"``, the
    apparent mass when the other task axes are held) or ``1 / A_ii``
    (``"decoupled"``, the apparent mass when they are free). Caution: for the iiwa
    with the shovel the two differ by 10-20x on ``x1`` and ``phi`` (strong x1-phi
    inertia coupling), and ``"diagonal"`` + ``"full"`` then over-damps ``phi`` so much
    that the *sampled* loop chatters at 1 ms (explicit damping needs
    ``D dt < 2 / A_ii``); ``"diagonal"`` + ``"decoupled"`` is the safe diagonal variant.

Sampled-loop limit (``omega_max``)
    The controller's torque is held over a plant step ``dt``; with modal damping
    every mode needs ``omega_j dt < 0.83`` for stability (semi-implicit plant,
    explicit control force) and ``<~ 0.3`` for clean behaviour. The fastest mode is
    usually ``phi`` (``10 s`` on the small rotational inertia of the tool:
    ~200 rad/s at s = 400 N/m for the shovel). ``gains.omega_max`` (default ``inf``,
    off) caps every modal frequency: ``K_eff = K^1/2 U diag(min(w, omega_max^2) / w)
    U^T K^1/2`` (= ``K`` when nothing is capped), ``D`` built from the capped ``w``;
    in ``"diagonal"`` mode each ``K_ii`` is capped at ``omega_max^2 Lambda_ii``. The
    slow in-plane position modes (3-15 rad/s) are unaffected by any sensible cap.

The analytic reference for one axis is the critically damped mass-spring with
``omega_n = sqrt(K_ii / Lambda_ii)``: its 2 % settling time is
:func:`settling_time` ``(omega_n, zeta)`` (``~5.834 / omega_n`` for ``zeta = 1``).

Everything is batched over leading axes (``q (..., n)``, ``J (..., 6, n)``, ...); the
code avoids per-call overhead since the Drake adapter calls it once per plant step.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from dsrl_drake.plants.cartesian_gains import (
    DAMPING_MODES,
    GAIN_NAMES,
    INERTIA_MODES,
    CartesianImpedanceGains,
    DampingMode,
    InertiaMode,
)
from dsrl_drake.plants.cartesian_kinematics import (
    SPATIAL_TO_TASK,
    TASK_NAMES,
    planar_pose,
    planar_rotation,
    rotation_error,
    rotation_log,
    task_error,
    task_jacobian,
    task_velocity,
)

__all__ = [
    "DAMPING_MODES",
    "GAIN_NAMES",
    "INERTIA_MODES",
    "SPATIAL_TO_TASK",
    "TASK_NAMES",
    "CartesianImpedanceGains",
    "ImpedanceMatrices",
    "ImpedanceResult",
    "cartesian_impedance_torque",
    "clamp_stiffness",
    "modal_frequencies",
    "nullspace_projector",
    "planar_pose",
    "planar_rotation",
    "rotation_error",
    "rotation_log",
    "settling_time",
    "task_error",
    "task_impedance",
    "task_inertia",
    "task_jacobian",
    "task_stiffness",
    "task_velocity",
]

_EYE6 = np.eye(6)


# ----------------------------------------------------------------- impedance
def clamp_stiffness(s, s_min: float, s_max: float) -> np.ndarray:
    """Applied stiffness ``clip(s, s_min, s_max)``; ``ValueError`` if ``s`` < 0 or not finite."""
    s = np.asarray(s, dtype=float)
    total = s.sum()
    if not math.isfinite(total):
        raise ValueError(f"'stiffness' must be finite, got {s}")
    if s.ndim == 0 and total >= 0:
        return np.asarray(min(max(float(s), s_min), s_max))
    if (s < 0).any():
        raise ValueError(f"'stiffness' must be >= 0 (N/m), got {s}: a negative stiffness is a "
                         "sign error upstream (the policy's stiffness output), not clamped")
    return np.minimum(np.maximum(s, s_min), s_max)


def task_stiffness(s, gains: CartesianImpedanceGains) -> np.ndarray:
    """Diagonal task stiffness ``[s, s, c_phi s, k_y, k_rot, k_rot]`` (..., 6).

    ``s`` (...) is the applied (already clamped) scalar stiffness (N/m).
    """
    s = np.asarray(s, dtype=float)
    K = np.empty(s.shape + (6,))
    K[..., 0] = s
    K[..., 1] = s
    K[..., 2] = gains.orientation_scale * s
    K[..., 3] = gains.k_out_translation
    K[..., 4] = gains.k_out_rotation
    K[..., 5] = gains.k_out_rotation
    return K


def task_inertia(J_task, M, *, reg: float = 1e-9) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Task-space inertia.

    Parameters
    ----------
    J_task : array (..., 6, n)
    M : array (..., n, n)
        Joint-space mass matrix (symmetric positive definite).
    reg : float
        Tikhonov term added to ``A`` (keeps ``Lambda`` finite at a singular
        configuration; negligible elsewhere).

    Returns
    -------
    Lambda : (..., 6, 6)
        ``A^-1``.
    A : (..., 6, 6)
        ``J_t M^-1 J_t^T + reg I`` (the inverse task inertia, "mobility").
    M_inv_Jt : (..., n, 6)
        ``M^-1 J_t^T`` (reused by the nullspace projection).
    """
    J = np.asarray(J_task, dtype=float)
    M_inv_Jt = np.linalg.solve(np.asarray(M, dtype=float), J.swapaxes(-1, -2))
    A = J @ M_inv_Jt
    A = 0.5 * (A + A.swapaxes(-1, -2)) + reg * np.eye(A.shape[-1])
    Lam = np.linalg.inv(A)
    return 0.5 * (Lam + Lam.swapaxes(-1, -2)), A, M_inv_Jt


class ImpedanceMatrices(NamedTuple):
    """Output of :func:`task_impedance` (all (..., 6, 6))."""

    K: np.ndarray
    """Applied stiffness matrix (``diag(K_diag)`` unless capped by ``omega_max``)."""
    D: np.ndarray
    """Damping matrix."""
    Lambda: np.ndarray
    """Task inertia ``A^-1``."""
    omega: np.ndarray
    """Natural frequencies (..., 6), ascending (modal for double diagonalization,
    per axis ``sqrt(K_ii / Lambda_ii)`` for ``"diagonal"``), after capping."""


def task_impedance(
    K_diag,
    A,
    damping_ratio: float,
    *,
    mode: DampingMode = "double_diagonalization",
    inertia_mode: InertiaMode = "full",
    omega_max: float = float("inf"),
) -> ImpedanceMatrices:
    """Stiffness, damping and inertia matrices of the task impedance (module docstring).

    Parameters
    ----------
    K_diag : (..., 6)
        Nominal diagonal stiffness.
    A : (..., 6, 6)
        ``J_t M^-1 J_t^T`` (+ reg), the inverse task inertia.
    damping_ratio : float
    mode : {"double_diagonalization", "diagonal"}
    inertia_mode : {"full", "decoupled"}
        Which ``Lambda_ii`` the ``"diagonal"`` mode uses.
    omega_max : float
        Cap on the natural frequencies (``inf``: none).
    """
    K_diag = np.asarray(K_diag, dtype=float)
    A = np.asarray(A, dtype=float)
    cap = omega_max * omega_max
    if mode == "double_diagonalization":
        if not (K_diag > 0).all():
            raise ValueError(f"double_diagonalization needs a positive stiffness on every "
                             f"task axis (s_min, orientation_scale, k_out_* > 0), got "
                             f"K = {K_diag}")
        k = np.sqrt(K_diag)
        S = k[..., :, None] * A * k[..., None, :]
        w, U = np.linalg.eigh(S)
        Uk = k[..., :, None] * U                      # K^1/2 U
        UkT = Uk.swapaxes(-1, -2)
        Lam = (Uk / w[..., None, :]) @ UkT             # K^1/2 U w^-1 U^T K^1/2 = A^-1
        if np.isfinite(cap) and (w > cap).any():
            w_c = np.minimum(w, cap)
            K = (Uk * (w_c / w)[..., None, :]) @ UkT
        else:
            w_c = w
            K = K_diag[..., :, None] * _EYE6
        D = (2.0 * damping_ratio) * ((Uk * (np.sqrt(w_c) / w)[..., None, :]) @ UkT)
        return ImpedanceMatrices(K, D, Lam, np.sqrt(w_c))
    if mode == "diagonal":
        Lam = np.linalg.inv(A)
        Lam = 0.5 * (Lam + Lam.swapaxes(-1, -2))
        if inertia_mode == "full":
            lam = np.diagonal(Lam, axis1=-2, axis2=-1)
        elif inertia_mode == "decoupled":
            lam = 1.0 / np.diagonal(A, axis1=-2, axis2=-1)
        else:
            raise ValueError(f"inertia_mode must be one of {INERTIA_MODES}, got {inertia_mode!r}")
        K_d = np.minimum(K_diag, cap * lam) if np.isfinite(cap) else K_diag
        d = (2.0 * damping_ratio) * np.sqrt(K_d * lam)
        return ImpedanceMatrices(K_d[..., :, None] * _EYE6, d[..., :, None] * _EYE6, Lam,
                                 np.sort(np.sqrt(K_d / lam), axis=-1))
    raise ValueError(f"mode must be one of {DAMPING_MODES}, got {mode!r}")


def modal_frequencies(K_diag, A) -> np.ndarray:
    """Natural frequencies ``sqrt(eig(Lambda^-1 K))`` (..., 6) of the undamped task loop.

    ``A = Lambda^-1``. The sampled loop at plant step ``dt`` needs
    ``max(modal_frequencies) * dt`` well below 1 (see the module docstring).
    """
    k = np.sqrt(np.asarray(K_diag, dtype=float))
    S = k[..., :, None] * np.asarray(A, dtype=float) * k[..., None, :]
    return np.sqrt(np.clip(np.linalg.eigvalsh(S), 0.0, None))


def nullspace_projector(J_task, Lambda, M_inv_Jt) -> np.ndarray:
    """Dynamically consistent torque projector ``N^T = I - J_t^T Lambda J_t M^-1`` (..., n, n).

    Uses ``J_t M^-1 = (M^-1 J_t^T)^T`` (``M`` symmetric). A torque ``N^T tau0`` produces
    no task-space acceleration (Khatib 1987).
    """
    J = np.asarray(J_task, dtype=float)
    n = J.shape[-1]
    return np.eye(n) - J.swapaxes(-1, -2) @ (np.asarray(Lambda) @ np.asarray(
        M_inv_Jt).swapaxes(-1, -2))


def settling_time(omega_n: float, damping_ratio: float = 1.0, tol: float = 0.02) -> float:
    """Exact ``tol``-band settling time of a unit step of ``x'' + 2 zeta w x' + w^2 x = w^2``.

    The last time the error ``|1 - x(t)|`` leaves the band ``tol``; ``~5.834 / omega_n``
    for ``zeta = 1``, ``tol = 0.02``.
    """
    from scipy.optimize import brentq

    w, z = float(omega_n), float(damping_ratio)
    if not (w > 0 and z > 0 and 0 < tol < 1):
        raise ValueError(f"need omega_n > 0, damping_ratio > 0, 0 < tol < 1; got "
                         f"{omega_n}, {damping_ratio}, {tol}")

    def err(t):  # 1 - x(t), the step error (scalar or array t)
        if abs(z - 1.0) < 1e-9:
            return (1.0 + w * t) * np.exp(-w * t)
        if z < 1.0:
            r = np.sqrt(1 - z * z)
            return np.exp(-z * w * t) * (np.cos(w * r * t) + z / r * np.sin(w * r * t))
        r = np.sqrt(z * z - 1)
        p1, p2 = -w * (z - r), -w * (z + r)
        return (p2 * np.exp(p1 * t) - p1 * np.exp(p2 * t)) / (p2 - p1)

    t_env = (-np.log(tol * np.sqrt(max(1 - z * z, 1e-12))) / (z * w) if z < 1 else 40.0 / w)
    grid = np.linspace(0.0, 2.0 * t_env + 20.0 / w, 20001)
    k = int(np.nonzero(np.abs(err(grid)) > tol)[0][-1])
    return float(brentq(lambda t: abs(err(t)) - tol, grid[k], grid[k + 1]))


# ------------------------------------------------------------------- the law
@dataclass(frozen=True)
class ImpedanceResult:
    """Everything :func:`cartesian_impedance_torque` computed (arrays batched like the inputs).

    Attributes
    ----------
    tau : (..., n)
        Joint torques after clipping to the torque limits.
    tau_unclipped : (..., n)
    tau_task, tau_null, tau_gravity : (..., n)
        ``J_t^T F``, the projected posture term, and ``-tau_g``.
    wrench : (..., 6)
        Task wrench ``F = K e + D e_dot`` in task coordinates.
    error, error_rate : (..., 6)
        ``e`` and ``e_dot`` in task coordinates.
    xi, xi_dot : (..., 3)
        Planar task state ``[x1, x2, phi]`` and its rate.
    stiffness : (...)
        The applied (clamped) scalar stiffness.
    K_diag : (..., 6)
        Nominal diagonal task stiffness.
    K, D, Lambda : (..., 6, 6)
        Applied stiffness (``diag(K_diag)`` unless capped), damping, task inertia.
    omega : (..., 6)
        Natural frequencies after capping (ascending).
    """

    tau: np.ndarray
    tau_unclipped: np.ndarray
    tau_task: np.ndarray
    tau_null: np.ndarray
    tau_gravity: np.ndarray
    wrench: np.ndarray
    error: np.ndarray
    error_rate: np.ndarray
    xi: np.ndarray
    xi_dot: np.ndarray
    stiffness: np.ndarray
    K_diag: np.ndarray
    K: np.ndarray
    D: np.ndarray
    Lambda: np.ndarray
    omega: np.ndarray


def cartesian_impedance_torque(
    *,
    q,
    v,
    J_spatial,
    M,
    tau_g,
    p_WT,
    R_WT,
    x_ref,
    phi_ref,
    v_ref,
    omega_ref,
    stiffness,
    gains: CartesianImpedanceGains,
    q_nominal,
    torque_limits=None,
    R0=None,
    damping_mode: DampingMode = "double_diagonalization",
    inertia_mode: InertiaMode = "full",
    reg: float = 1e-9,
) -> ImpedanceResult:
    """Joint torques of the planar Cartesian impedance law (Rey Sec. 6; module docstring).

    Parameters
    ----------
    q, v : (..., n)
        Joint positions and velocities.
    J_spatial : (..., 6, n)
        Spatial-velocity Jacobian of the tool frame (rows ``[w; v]``, about the tool
        origin, in world).
    M : (..., n, n)
        Mass matrix.
    tau_g : (..., n)
        Generalized gravity forces (right-hand side; compensation is ``-tau_g``).
    p_WT : (..., 3), R_WT : (..., 3, 3)
        Tool pose in world.
    x_ref : (..., 2)
        Reference ``[x1, x2]`` (world x, z).
    phi_ref : (...)
    v_ref : (..., 2)
    omega_ref : (...)
    stiffness : (...)
        Scalar stiffness ``s`` (N/m), clamped to ``[gains.s_min, gains.s_max]``;
        negative or non-finite raises ``ValueError``.
    gains : CartesianImpedanceGains
    q_nominal : (..., n)
        Nullspace posture.
    torque_limits : (n,), optional
        Symmetric limits ``|tau_j| <= torque_limits[j]``; None: no clipping.
    R0 : (3, 3), optional
        Tool orientation at ``phi = 0`` (default identity).
    damping_mode, inertia_mode : str
        See the module docstring.
    reg : float
        Regularization of the task inertia.

    Returns
    -------
    ImpedanceResult
    """
    q = np.asarray(q, dtype=float)
    v = np.asarray(v, dtype=float)
    x_ref = np.asarray(x_ref, dtype=float)
    v_ref = np.asarray(v_ref, dtype=float)
    phi_ref = np.asarray(phi_ref, dtype=float)
    omega_ref = np.asarray(omega_ref, dtype=float)
    if not math.isfinite(x_ref.sum() + phi_ref.sum() + v_ref.sum() + omega_ref.sum()):
        for name, val in (("x_ref", x_ref), ("phi_ref", phi_ref), ("v_ref", v_ref),
                          ("omega_ref", omega_ref)):
            if not np.isfinite(val).all():
                raise ValueError(f"'{name}' must be finite, got {val}")
    s = clamp_stiffness(stiffness, gains.s_min, gains.s_max)

    J_t = task_jacobian(J_spatial)
    Jt_T = J_t.swapaxes(-1, -2)
    M_inv_Jt = np.linalg.solve(np.asarray(M, dtype=float), Jt_T)
    A = J_t @ M_inv_Jt  # symmetric up to round-off (eigh reads one triangle)
    if reg:
        A += reg * _EYE6
    K_diag = task_stiffness(s, gains)
    K, D, Lam, omega = task_impedance(K_diag, A, gains.damping_ratio, mode=damping_mode,
                                      inertia_mode=inertia_mode, omega_max=gains.omega_max)

    e = task_error(p_WT, R_WT, x_ref, phi_ref, gains.y_plane, R0)
    xi6_dot = (J_t @ v[..., None])[..., 0]
    e_dot = -xi6_dot
    e_dot[..., 0:2] += v_ref
    e_dot[..., 2] += omega_ref
    F = ((K @ e[..., None]) + (D @ e_dot[..., None]))[..., 0]
    tau_task = (Jt_T @ F[..., None])[..., 0]
    # N^T tau0 = tau0 - J_t^T Lambda (J_t M^-1 tau0), without forming N^T.
    tau0 = gains.k_null * (np.asarray(q_nominal, dtype=float) - q) - gains.d_null * v
    y = (M_inv_Jt.swapaxes(-1, -2) @ tau0[..., None])
    tau_null = tau0 - (Jt_T @ (Lam @ y))[..., 0]
    tau_grav = -np.asarray(tau_g, dtype=float)
    tau_raw = tau_task + tau_null + tau_grav
    if torque_limits is None:
        tau = tau_raw
    else:
        lim = np.asarray(torque_limits, dtype=float)
        tau = np.minimum(np.maximum(tau_raw, -lim), lim)
    return ImpedanceResult(
        tau=tau, tau_unclipped=tau_raw, tau_task=tau_task, tau_null=tau_null,
        tau_gravity=tau_grav, wrench=F, error=e, error_rate=e_dot,
        xi=planar_pose(p_WT, R_WT, R0), xi_dot=xi6_dot[..., :3], stiffness=s,
        K_diag=K_diag, K=K, D=D, Lambda=Lam, omega=omega)
