"""Small generators for tests and examples (like scikit-learn's ``make_*`` datasets)."""

from __future__ import annotations

import numpy as np

from dsrl_drake.core.checks import as_generator
from dsrl_drake.policies.gmr import GmrPolicy

__all__ = ["random_gmr_policy"]


def random_gmr_policy(seed, n_in: int = 2, extra=(), n_stiff: int = 0, K: int = 3,
                      scale: float = 1.0, parameterization: str = "delta") -> GmrPolicy:
    """A random contracting GMR: per kernel a joint Gaussian of ``y = A x + b + noise``.

    Parameters
    ----------
    seed : int, SeedSequence or Generator
    n_in : int
        Number of inputs (and of velocity outputs).
    extra : sequence of str
        Extra integrated output blocks of size 1 (e.g. ``("omega",)``).
    n_stiff : int
        Size of the stiffness block (0: none).
    K : int
        Number of kernels.
    scale : float
        Length scale of the means and covariances.
    """
    rng = as_generator(seed)
    blocks = [("velocity", n_in)] + [(name, 1) for name in extra]
    if n_stiff:
        blocks.append(("stiffness", n_stiff))
    n_out = sum(s for _, s in blocks)
    means, covs = [], []
    for _ in range(K):
        mu_x = rng.normal(size=n_in) * scale
        M = rng.normal(size=(n_in, n_in))
        S = (M @ M.T + n_in * np.eye(n_in)) * scale**2
        A = 0.3 * rng.normal(size=(n_out, n_in))
        A[:n_in] -= np.eye(n_in)
        b = rng.normal(size=n_out) * scale
        C = 0.1 * np.eye(n_out) * scale**2
        means.append(np.concatenate([mu_x, A @ mu_x + b]))
        covs.append(np.block([[S, S @ A.T], [A @ S, A @ S @ A.T + C]]))
    return GmrPolicy(rng.uniform(0.5, 1.5, K), np.array(means), np.array(covs), n_in,
                     blocks=tuple(blocks), parameterization=parameterization)
