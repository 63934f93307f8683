"""The projection M of PI² and the control cost (Rey Alg. 1 lines 15-17, Buchli Table 1).

``M = R^-1 G^T (G R^-1 G^T)^-1 G`` is never formed: ``M eps = R^-1 G^T y`` with
``y = (G R^-1 G^T)^+ (G eps)``; a pseudo-inverse replaces the inverse where ``G R^-1
G^T`` is singular.
"""

from __future__ import annotations

import numpy as np

from dsrl_drake.core.checks import as_float_array

__all__ = ["PINV_RTOL", "control_cost_per_step", "diag_pinv", "metric_inverse", "project",
           "project_noise", "projection_matrix", "r_vector", "solve_projection",
           "sym_pinv_solve"]

#: Relative threshold below which eigenvalues of ``G R^-1 G^T`` count as zero.
PINV_RTOL = 1e-10


def r_vector(R, n_params: int) -> np.ndarray:
    """The diagonal ``(P,)`` of R from a scalar (``R I``) or a ``(P,)`` array."""
    r = np.asarray(R, dtype=float)
    if r.ndim == 0:
        return np.full(n_params, float(r))
    if r.shape != (n_params,):
        raise ValueError(f"R must be a scalar or have shape ({n_params},), got {r.shape}")
    return r.copy()


def metric_inverse(r: np.ndarray) -> np.ndarray:
    """Diagonal of R^-1 used in M; R = 0 (no control cost) uses the identity metric."""
    if np.all(r == 0):
        return np.ones_like(r)
    if np.any(r <= 0):
        raise ValueError("R must be all-positive (or all zero) to form M = R^-1 G^T (...)^-1 G")
    return 1.0 / r


def sym_pinv_solve(A: np.ndarray, g: np.ndarray) -> np.ndarray:
    """``A^+ g`` for a batch of small symmetric PSD ``A (..., o, o)``.

    Eigenvalues below ``1e-10 *`` the largest are dropped. When every A is
    diagonal -- always the case for GMR control matrices with a diagonal R, whose
    rows have disjoint supports (Rey Eq. (9), (43)) -- the exact diagonal
    pseudo-inverse is used instead of a batched eigendecomposition.
    """
    o = A.shape[-1]
    off = ~np.eye(o, dtype=bool)
    if o == 1 or not np.any(A[..., off]):
        return diag_pinv(np.diagonal(A, axis1=-2, axis2=-1), g)
    lam, V = np.linalg.eigh(A)
    lmax = lam[..., -1:]
    keep = (lam > PINV_RTOL * lmax) & (lmax > 0)
    inv = np.where(keep, 1.0 / np.where(keep, lam, 1.0), 0.0)
    return (V @ (inv * (np.swapaxes(V, -1, -2) @ g[..., None])[..., 0])[..., None])[..., 0]


def solve_projection(G: np.ndarray, eps: np.ndarray, rinv: np.ndarray
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Row-normalised ``Gn``, ``A = Gn R^-1 Gn^T`` and ``y = A^+ (Gn eps)``.

    ``M eps = R^-1 Gn^T y``. M is invariant to an invertible scaling of G's rows,
    so rows are first scaled to unit max-abs entry (zero rows stay zero; tiny
    rows, e.g. where h^k ~ 1e-250, do not underflow).
    """
    rn = np.max(np.abs(G), axis=-1, keepdims=True)
    Gn = G / np.where(rn > 0, rn, 1.0)
    GnT = np.swapaxes(Gn, -1, -2)
    if np.all(rinv == rinv[0]):                      # R = r I: skip a (..., o, P) temporary
        A = (Gn @ GnT) * rinv[0]
    else:
        A = (Gn * rinv) @ GnT                        # (..., o, o)
    g = (Gn @ eps[..., None])[..., 0]                # (..., o)
    return Gn, A, sym_pinv_solve(A, g)


def project(G: np.ndarray, eps: np.ndarray, rinv: np.ndarray) -> np.ndarray:
    """``M eps`` for ``G (..., n_out, P)``, ``eps (..., P)`` (broadcast), R^-1 = diag(rinv).

    Uses ``M eps = R^-1 G^T (G R^-1 G^T)^+ (G eps)``: never forms the P x P matrix.
    The pseudo-inverse replaces the inverse where ``G R^-1 G^T`` is singular (rank
    deficient G, or G -> 0 far from all Gaussians where h^k underflows): M is then
    the R-orthogonal projection onto the row space of G that remains (``M = 0``
    for ``G = 0``), and ``M^2 = M`` still holds.
    """
    Gn, _, y = solve_projection(G, eps, rinv)
    return rinv * (np.swapaxes(Gn, -1, -2) @ y[..., None])[..., 0]


def project_noise(G, eps, R=1.0) -> np.ndarray:
    """``M eps`` with ``M = R^-1 G^T (G R^-1 G^T)^-1 G`` (Rey Alg. 1 line 15).

    Parameters
    ----------
    G
        ``(..., n_out, P)`` control matrices.
    eps
        ``(..., P)`` noise, broadcast against G's leading axes.
    R
        Scalar or ``(P,)`` diagonal of R (> 0; 0 means the identity metric).

    Returns
    -------
    numpy.ndarray
        ``(..., P)``. A pseudo-inverse replaces the inverse where
        ``G R^-1 G^T`` is singular (see :func:`project`).
    """
    G = as_float_array("G", G, min_ndim=2)
    eps = as_float_array("eps", eps, min_ndim=1, shape=(G.shape[-1],))
    return project(G, eps, metric_inverse(r_vector(R, G.shape[-1])))


def projection_matrix(G, R=1.0) -> np.ndarray:
    """The matrix ``M (..., P, P)`` itself (for tests and small problems only)."""
    G = as_float_array("G", G, min_ndim=2)
    P = G.shape[-1]
    eye = np.eye(P)
    cols = project(G[..., None, :, :], eye, metric_inverse(r_vector(R, P)))  # (..., P, P)
    return np.swapaxes(cols, -1, -2)


def control_cost_per_step(G, theta, eps, R) -> np.ndarray:
    """``Upsilon_t = (theta + M_t eps)^T R (theta + M_t eps)`` (Rey Alg. 1 line 16).

    The control cost of a rollout is ``1/2 sum_t Upsilon_t`` (line 17), with eps
    the rollout's fixed noise (ERRATA: eps_r, not eps_{t_j,r}).

    Parameters
    ----------
    G
        ``(..., n_out, P)``.
    theta
        ``(P,)`` current parameters (policy parameterization: in ``delta`` form this
        is theta* = theta - theta^0 of Rey App. A).
    eps
        ``(..., P)``.
    R
        Scalar or ``(P,)`` diagonal (0: no control cost).
    """
    G = as_float_array("G", G, min_ndim=2)
    P = G.shape[-1]
    theta = as_float_array("theta", theta, ndim=1, shape=(P,))
    eps = as_float_array("eps", eps, min_ndim=1, shape=(P,))
    r = r_vector(R, P)
    u = theta + project(G, eps, metric_inverse(r))
    return np.einsum("...p,p,...p->...", u, r, u)


def diag_pinv(a: np.ndarray, g: np.ndarray) -> np.ndarray:
    """``A^+ g`` for diagonal ``A = diag(a)`` (entries below 1e-10 max dropped)."""
    amax = a.max(axis=-1, keepdims=True)
    keep = (a > PINV_RTOL * amax) & (amax > 0)
    return np.where(keep, g / np.where(keep, a, 1.0), 0.0)
