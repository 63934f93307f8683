"""Task coordinates of the planar Cartesian impedance task (Rey Sec. 6, Fig. 15): numpy core.

Kinematics only (no dynamics, no gains): the task Jacobian, planar pose and rotation,
rotation vectors and the task error that :mod:`dsrl_drake.plants.cartesian`'s law uses.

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
"""

from __future__ import annotations

import math

import numpy as np

__all__ = [
    "SPATIAL_TO_TASK",
    "TASK_NAMES",
    "planar_pose",
    "planar_rotation",
    "rotation_error",
    "rotation_log",
    "task_error",
    "task_jacobian",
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

