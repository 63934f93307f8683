"""The joint GMM behind a GMR policy (Rey Sec. 3.1-3.2): EM fit and parameter packing.

:func:`fit_gmm` fits the joint Gaussian mixture on ``(x, y)`` by EM (Rey Sec. 3.1);
:func:`pack_theta` / :func:`unpack_theta` map the per-kernel regression parameters
``A_k, b_k`` of Rey Eq. (2) to the learned vector theta and back (Rey Eq. (10)-(11),
(44)-(45)); :func:`control_matrix_from` assembles the control matrix ``G_x`` of Rey
Eq. (8)-(9). :class:`dsrl_drake.policies.gmr.GmrPolicy` builds on these; everything
is re-exported from :mod:`dsrl_drake.policies.gmr`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dsrl_drake.core.checks import as_float_array, as_generator

__all__ = ["ParamLayout", "control_matrix_from", "fit_gmm", "pack_theta", "unpack_theta"]


# --------------------------------------------------------------------- packing
def pack_theta(A: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Pack ``A (..., K, n_out, n_in)`` and ``b (..., K, n_out)`` into theta ``(..., P)``.

    Per kernel theta^k = [row-major vec(A^k), b^k] (Rey Eq. (10)-(11), (44)-(45)).
    """
    A = np.asarray(A, float)
    b = np.asarray(b, float)
    lead = A.shape[:-3]
    K, n_out, n_in = A.shape[-3:]
    per_k = np.concatenate([A.reshape(*lead, K, n_out * n_in), b], axis=-1)
    return per_k.reshape(*lead, K * n_out * (n_in + 1))


def unpack_theta(theta: np.ndarray, n_components: int, n_out: int, n_in: int):
    """Inverse of :func:`pack_theta`: theta ``(..., P)`` -> ``A (..., K, n_out, n_in), b``."""
    theta = np.asarray(theta, float)
    lead = theta.shape[:-1]
    per_k = theta.reshape(*lead, n_components, n_out * (n_in + 1))
    A = per_k[..., : n_out * n_in].reshape(*lead, n_components, n_out, n_in)
    b = per_k[..., n_out * n_in:]
    return A, b


@dataclass(frozen=True)
class ParamLayout:
    """What each entry of theta is: kernel, output row, input column (-1 for b), block."""

    kernel: np.ndarray
    row: np.ndarray
    col: np.ndarray
    block: np.ndarray

    @property
    def is_bias(self) -> np.ndarray:
        return self.col < 0


def control_matrix_from(h: np.ndarray, x: np.ndarray, n_out: int) -> np.ndarray:
    """Assemble G (..., n_out, P) from responsibilities ``h (..., K)`` and inputs ``x``."""
    lead = np.broadcast_shapes(h.shape[:-1], x.shape[:-1])
    K, n_in = h.shape[-1], x.shape[-1]
    G = np.zeros(lead + (n_out, K, n_out * (n_in + 1)))
    for j in range(n_out):
        G[..., j, :, j * n_in:(j + 1) * n_in] = h[..., :, None] * x[..., None, :]
        G[..., j, :, n_out * n_in + j] = h
    return G.reshape(lead + (n_out, K * n_out * (n_in + 1)))



# ------------------------------------------------------------------------- GMM
def fit_gmm(data, n_components: int, *, seed, reg_covar: float = 1e-6, max_iter: int = 500,
            n_init: int = 1, tol: float = 1e-6):
    """EM fit of a full-covariance GMM on standardized data (scikit-learn), mapped back.

    Returns ``priors (K,), means (K, D), covariances (K, D, D)`` in data units.
    ``reg_covar`` is relative to each dimension's variance; a constant column
    (e.g. a uniform default stiffness) gets an absolute variance ``reg_covar``.
    """
    from sklearn.mixture import GaussianMixture

    data = as_float_array("data", data, ndim=2)
    rng = as_generator(seed)
    mu = data.mean(axis=0)
    sd = data.std(axis=0)
    sd = np.where(sd > 1e-12 * np.maximum(1.0, np.abs(mu)), sd, 1.0)
    z = (data - mu) / sd
    gmm = GaussianMixture(n_components=n_components, covariance_type="full",
                          reg_covar=reg_covar, max_iter=max_iter, n_init=n_init, tol=tol,
                          random_state=int(rng.integers(2**31 - 1)))
    gmm.fit(z)
    means = gmm.means_ * sd + mu
    covs = gmm.covariances_ * sd[None, :, None] * sd[None, None, :]
    return gmm.weights_.copy(), means, covs
