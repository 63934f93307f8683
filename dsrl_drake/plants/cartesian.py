"""Planar Cartesian impedance control of a redundant arm (Rey Sec. 6): numpy core.

No Drake import: :class:`dsrl_drake.systems.cartesian_impedance.CartesianImpedanceController`
is a thin adapter that evaluates the robot model (Jacobian, mass matrix, gravity,
tool pose) with Drake and calls :func:`cartesian_impedance_torque`.

The task (Rey Sec. 6, Fig. 15)
------------------------------
The shovel's tool frame T moves in the vertical world x-z plane. The task state is
``xi = [x1, x2, phi]``: ``x1`` = world x (horizontal), ``x2`` = world z (vertical),
``phi`` the pitch in that plane, counter-clockwise seen with x1 to the right and x2
up, i.e. a rotation about world **-y** (``phi > 0`` lifts the tool's +x axis)::

    R_WT(phi) = R_y(-phi) @ R0,        phi = atan2((R_WT R0^T)[2, 0], (R_WT R0^T)[0, 0])

with ``R0`` the tool orientation at ``phi = 0`` (identity for the shovel TCP of
``models/shovel.sdf`` mounted as in ``diagrams/iiwa_shovel.dmd.yaml``). The three
out-of-plane coordinates -- world ``y`` position, roll (about world x) and yaw (about
world z) -- are held by a fixed high stiffness ("the position and orientation
outside the task plane are fixed", Rey Sec. 6).

Task coordinates, ordering and Jacobian
---------------------------------------
The 6 task coordinates are ordered ``[x1, x2, phi, y, roll, yaw]``. Their rates are
a signed permutation of the tool's spatial velocity ``V_WT = [w; v]`` (Drake's
order, expressed in world): ``xi6_dot = P V_WT`` with :data:`SPATIAL_TO_TASK` ``= P``,
so the task Jacobian is ``J_t = P J`` with ``J`` the 6 x n spatial-velocity
Jacobian of the tool frame (``JacobianWrtVariable.kV``, about the tool origin,
expressed in world).

Errors: positions ``e = [x1_ref - x1, x2_ref - x2, ., y_plane - y, ., .]``;
orientation as a rotation vector ``r = log(R_ref R^T)`` in world, with
``R_ref = R_y(-phi_ref) R0``, mapped like the angular velocity
(``e_phi = -r_y``, ``e_roll = r_x``, ``e_yaw = r_z``). With no out-of-plane error,
``e_phi = phi_ref - phi`` (wrapped to (-pi, pi]). Rates: ``e_dot = xi6_ref_dot - J_t v``
with ``xi6_ref_dot = [v_ref, omega_ref, 0, 0, 0]``.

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
from collections.abc import Sequence
from dataclasses import asdict, dataclass, fields
from typing import Literal, NamedTuple

import numpy as np

from dsrl_drake.core.checks import as_float_array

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

#: Names of the 6 task coordinates, in order.
TASK_NAMES: tuple[str, ...] = ("x1", "x2", "phi", "y", "roll", "yaw")

#: ``P``: task rates ``[x1, x2, phi, y, roll, yaw]_dot = P @ [wx, wy, wz, vx, vy, vz]``
#: (Drake's spatial velocity of the tool, expressed in world). ``phi`` is a rotation
#: about world -y. Orthogonal, so ``P^-1 = P^T``.
SPATIAL_TO_TASK: np.ndarray = np.array([
    [0, 0, 0, 1, 0, 0],    # x1   = v_x
    [0, 0, 0, 0, 0, 1],    # x2   = v_z
    [0, -1, 0, 0, 0, 0],   # phi  = -w_y
    [0, 0, 0, 0, 1, 0],    # y    = v_y
    [1, 0, 0, 0, 0, 0],    # roll = w_x
    [0, 0, 1, 0, 0, 0],    # yaw  = w_z
], dtype=float)
SPATIAL_TO_TASK.setflags(write=False)
# Row gather of P (faster than a matmul): task row i = sign[i] * spatial row idx[i].
_P_IDX = np.array([3, 5, 1, 4, 0, 2])
_P_SIGN = np.array([1.0, 1.0, -1.0, 1.0, 1.0, 1.0])

DAMPING_MODES = ("double_diagonalization", "diagonal")
INERTIA_MODES = ("full", "decoupled")

DampingMode = Literal["double_diagonalization", "diagonal"]
InertiaMode = Literal["full", "decoupled"]

_EYE6 = np.eye(6)


# ----------------------------------------------------------------------- gains
@dataclass(frozen=True)
class CartesianImpedanceGains:
    """Gains of the planar Cartesian impedance law (Rey Sec. 6), SI units.

    Attributes
    ----------
    damping_ratio : float
        zeta of ``D = 2 zeta sqrt(K Lambda)`` (default 1: critical, Rey Sec. 5.2).
    orientation_scale : float
        ``c_phi``: the pitch stiffness is ``c_phi s`` (Nm/rad per N/m); 10 in Rey Sec. 6.
    k_out_translation : float
        Stiffness holding the world-y position on the task plane (N/m).
    k_out_rotation : float
        Stiffness holding roll and yaw (Nm/rad).
    k_null : float
        Nullspace posture stiffness towards ``q_nominal`` (Nm/rad).
    d_null : float
        Nullspace joint damping (Nm s/rad).
    s_min, s_max : float
        The applied stiffness is ``clip(s, s_min, s_max)`` (N/m); a negative or
        non-finite ``s`` is an error, not clamped.
    y_plane : float
        World y of the task plane (m).
    omega_max : float
        Cap on the closed loop's modal natural frequencies (rad/s), for the sampled
        loop (see the module docstring); ``inf`` (default) disables it. Set it to
        about ``0.3 / dt`` when the plant step ``dt`` is large.
    """

    damping_ratio: float = 1.0
    orientation_scale: float = 10.0
    k_out_translation: float = 2000.0
    k_out_rotation: float = 50.0
    k_null: float = 10.0
    d_null: float = 2.0
    s_min: float = 10.0
    s_max: float = 3000.0
    y_plane: float = 0.0
    omega_max: float = float("inf")

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            try:
                v = float(v)
            except (TypeError, ValueError) as exc:
                raise TypeError(f"gains.{f.name} must be a number, got {v!r}") from exc
            if np.isnan(v) or (np.isinf(v) and f.name != "omega_max"):
                raise ValueError(f"gains.{f.name} must be finite, got {v}")
            object.__setattr__(self, f.name, v)
        for name in ("damping_ratio", "orientation_scale", "k_out_translation",
                     "k_out_rotation", "k_null", "d_null", "s_min"):
            if getattr(self, name) < 0:
                raise ValueError(f"gains.{name} must be >= 0, got {getattr(self, name)}")
        if self.s_max < self.s_min:
            raise ValueError(f"gains.s_max ({self.s_max}) must be >= gains.s_min ({self.s_min})")
        if not self.omega_max > 0:
            raise ValueError(f"gains.omega_max must be > 0 (inf disables it), got "
                             f"{self.omega_max}")

    def to_vector(self) -> np.ndarray:
        """Pack as a vector in :data:`GAIN_NAMES` order."""
        return np.array([getattr(self, n) for n in GAIN_NAMES], dtype=float)

    @classmethod
    def from_vector(cls, vector: Sequence[float]) -> CartesianImpedanceGains:
        """Inverse of :meth:`to_vector` (validated)."""
        vector = as_float_array("gains vector", vector, ndim=1, shape=(len(GAIN_NAMES),),
                                finite=False)
        return cls(**dict(zip(GAIN_NAMES, vector.tolist())))

    def replace(self, **changes: float) -> CartesianImpedanceGains:
        """A copy with some fields changed (validated)."""
        unknown = set(changes) - set(GAIN_NAMES)
        if unknown:
            raise ValueError(f"unknown gain names {sorted(unknown)}; known: {list(GAIN_NAMES)}")
        return CartesianImpedanceGains(**{**asdict(self), **changes})


#: Field order of :meth:`CartesianImpedanceGains.to_vector`.
GAIN_NAMES: tuple[str, ...] = tuple(f.name for f in fields(CartesianImpedanceGains))


# ----------------------------------------------------------------- kinematics
def task_jacobian(J_spatial) -> np.ndarray:
    """Task Jacobian ``J_t = P J`` (..., 6, n) from the tool's spatial Jacobian (..., 6, n)."""
    J = np.asarray(J_spatial, dtype=float)
    return J[..., _P_IDX, :] * _P_SIGN[:, None]


def task_velocity(J_task, v) -> np.ndarray:
    """Task rates ``[x1, x2, phi, y, roll, yaw]_dot = J_t v`` (..., 6)."""
    return (np.asarray(J_task) @ np.asarray(v)[..., None])[..., 0]


def planar_rotation(phi, R0=None) -> np.ndarray:
    """Tool orientation ``R_y(-phi) @ R0`` (..., 3, 3) of pitch ``phi`` in the x-z plane."""
    phi = np.asarray(phi, dtype=float)
    c, s = np.cos(phi), np.sin(phi)
    R = np.zeros(phi.shape + (3, 3))
    # R_y(-phi) = [[c, 0, -s], [0, 1, 0], [s, 0, c]]: maps x to (c, 0, s).
    R[..., 0, 0] = c
    R[..., 0, 2] = -s
    R[..., 1, 1] = 1.0
    R[..., 2, 0] = s
    R[..., 2, 2] = c
    return R if R0 is None else R @ np.asarray(R0, dtype=float)


def planar_pose(p_WT, R_WT, R0=None) -> np.ndarray:
    """Planar task pose ``xi = [x1, x2, phi]`` (..., 3), ``phi`` in (-pi, pi].

    ``p_WT (..., 3)`` and ``R_WT (..., 3, 3)`` are the tool frame's position and
    orientation in world; ``R0`` its orientation at ``phi = 0`` (default identity).
    """
    p = np.asarray(p_WT, dtype=float)
    R = np.asarray(R_WT, dtype=float)
    if R0 is not None:
        R = R @ np.asarray(R0, dtype=float).T
    out = np.empty(p.shape[:-1] + (3,))
    out[..., 0] = p[..., 0]
    out[..., 1] = p[..., 2]
    out[..., 2] = np.arctan2(R[..., 2, 0], R[..., 0, 0])
    return out


def rotation_log(R) -> np.ndarray:
    """Rotation vector (axis * angle, angle in [0, pi]) of rotation matrices (..., 3, 3)."""
    R = np.asarray(R, dtype=float)
    if R.ndim == 2:
        return _rotation_log_single(R)
    w = np.empty(R.shape[:-1])
    w[..., 0] = R[..., 2, 1] - R[..., 1, 2]
    w[..., 1] = R[..., 0, 2] - R[..., 2, 0]
    w[..., 2] = R[..., 1, 0] - R[..., 0, 1]
    w *= 0.5
    sin = np.sqrt((w * w).sum(-1))
    cos = 0.5 * (R[..., 0, 0] + R[..., 1, 1] + R[..., 2, 2] - 1.0)
    angle = np.arctan2(sin, cos)
    small = sin < 1e-9
    scale = np.where(small, 1.0 + angle * angle / 6.0, angle / np.where(small, 1.0, sin))
    out = w * scale[..., None]
    near_pi = cos < -0.999
    if np.any(near_pi):  # axis from the symmetric part (R + R^T)/2 - cos I = (1 - cos) a a^T
        idxs = list(zip(*np.nonzero(near_pi))) if out.ndim > 1 else [()]
        for idx in idxs:
            Ri = R[idx]
            B = 0.5 * (Ri + Ri.T) - cos[idx] * np.eye(3)
            k = int(np.argmax(np.diag(B)))
            a = B[:, k] / np.sqrt(max(B[k, k], 1e-300))
            if np.dot(a, w[idx]) < 0:
                a = -a
            out[idx] = a / np.linalg.norm(a) * angle[idx]
    return out


def _rotation_log_single(R: np.ndarray) -> np.ndarray:
    """:func:`rotation_log` of one 3 x 3 matrix with Python floats (the per-step path)."""
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = R.tolist()
    wx, wy, wz = 0.5 * (r21 - r12), 0.5 * (r02 - r20), 0.5 * (r10 - r01)
    sin = math.sqrt(wx * wx + wy * wy + wz * wz)
    cos = 0.5 * (r00 + r11 + r22 - 1.0)
    angle = math.atan2(sin, cos)
    if cos < -0.999:  # near pi: the batched path's symmetric-part branch
        return rotation_log(R[None])[0]
    scale = 1.0 + angle * angle / 6.0 if sin < 1e-9 else angle / sin
    return np.array([wx * scale, wy * scale, wz * scale])


def rotation_error(R_ref, R) -> np.ndarray:
    """World-frame rotation vector ``log(R_ref R^T)`` (..., 3) taking ``R`` to ``R_ref``."""
    R_ref = np.asarray(R_ref, dtype=float)
    R = np.asarray(R, dtype=float)
    return rotation_log(R_ref @ R.swapaxes(-1, -2))


def task_error(p_WT, R_WT, x_ref, phi_ref, y_plane: float = 0.0, R0=None) -> np.ndarray:
    """Task error ``[x1, x2, phi, y, roll, yaw]`` (..., 6), reference minus actual.

    ``x_ref (..., 2)`` = [x1, x2] reference (world x, z), ``phi_ref (...)``. The
    rotational part is the ``P``-mapped ``log(R_ref R^T)`` (see module docstring), so
    ``e_phi = phi_ref - phi`` (wrapped) when roll = yaw = 0.
    """
    p = np.asarray(p_WT, dtype=float)
    x_ref = np.asarray(x_ref, dtype=float)
    r = rotation_error(planar_rotation(phi_ref, R0), R_WT)
    e = np.empty(r.shape[:-1] + (6,))
    e[..., 0] = x_ref[..., 0] - p[..., 0]
    e[..., 1] = x_ref[..., 1] - p[..., 2]
    e[..., 2] = -r[..., 1]
    e[..., 3] = y_plane - p[..., 1]
    e[..., 4] = r[..., 0]
    e[..., 5] = r[..., 2]
    return e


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
