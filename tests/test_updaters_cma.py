"""Our CMA-ES (seeded draws, resumable state) against pycma on a quadratic and Rosenbrock.

The learner's ``update="cma-es"`` runs :func:`~dsrl_drake.learning.pi2.covariance.cma_step`
on draws from its own per-rollout seed streams (pycma draws from numpy's global
generator, which would break the learner's seeding and resume). The check of the
issue: over 20 seeds, the ratio of the median iterations-to-target (ours / pycma) has
a 95 % bootstrap CI inside [0.9, 1.1]. pycma runs with ``CMA_active=False`` (the
standard, non-active rank-one + rank-mu update we implement) and the same population.
"""

from __future__ import annotations

import cma
import numpy as np
import pytest

from dsrl_drake.learning.pi2.covariance import CmaEs

N, LAM, SEEDS, TARGET, MAXIT = 6, 10, 20, 1e-8, 3000


def ellipsoid(x):
    return float(np.sum(10.0 ** (2.0 * np.arange(N) / (N - 1)) * x * x))


def rosenbrock(x):
    return float(np.sum(100.0 * (x[1:] - x[:-1] ** 2) ** 2 + (1.0 - x[:-1]) ** 2))


def ours(f, x0, sigma0, seed):
    es = CmaEs(x0, sigma0, LAM, seed)
    for it in range(1, MAXIT + 1):
        X = es.ask()
        fx = np.array([f(x) for x in X])
        es.tell(fx)
        if fx.min() <= TARGET:
            return it
    return np.inf


def pycma(f, x0, sigma0, seed):
    opts = {"popsize": LAM, "CMA_active": False, "seed": seed + 1, "verbose": -9,
            "tolfun": 0, "tolx": 0, "tolfunhist": 0, "tolstagnation": 10**9,
            "tolflatfitness": 10**9, "maxiter": MAXIT}
    es = cma.CMAEvolutionStrategy(x0, sigma0, opts)
    for it in range(1, MAXIT + 1):
        X = es.ask()
        fx = [f(x) for x in X]
        es.tell(X, fx)
        if min(fx) <= TARGET:
            return it
    return np.inf


def median_ratio_ci(a, b, n_boot=4000, seed=0):
    rng = np.random.default_rng(seed)
    a, b = np.asarray(a, float), np.asarray(b, float)
    ia = rng.integers(0, a.size, (n_boot, a.size))
    ib = rng.integers(0, b.size, (n_boot, b.size))
    r = np.median(a[ia], axis=1) / np.median(b[ib], axis=1)
    return float(np.median(a) / np.median(b)), np.quantile(r, [0.025, 0.975])


@pytest.mark.parametrize("f, x0, sigma0", [
    (ellipsoid, np.full(N, 3.0), 1.0),
    (rosenbrock, np.zeros(N), 0.5),
], ids=["quadratic", "rosenbrock"])
def test_iterations_to_target_match_pycma(f, x0, sigma0):
    saved = np.random.get_state()  # noqa: NPY002 - pycma seeds numpy's global generator
    try:
        a = [ours(f, x0, sigma0, s) for s in range(SEEDS)]
        b = [pycma(f, x0, sigma0, s) for s in range(SEEDS)]
    finally:
        np.random.set_state(saved)  # noqa: NPY002
    ratio, (lo, hi) = median_ratio_ci(a, b)
    assert 0.9 <= lo and hi <= 1.1, (ratio, lo, hi, sorted(a), sorted(b))
    assert np.isfinite(a).sum() >= SEEDS - 2     # at most a rare local optimum


def test_cmaes_is_seeded_by_its_own_generator():
    a, b = CmaEs(np.ones(3), 0.3, seed=5), CmaEs(np.ones(3), 0.3, seed=5)
    np.random.seed(1)  # noqa: NPY002
    xa = a.ask()
    np.random.seed(2)  # noqa: NPY002
    np.testing.assert_array_equal(xa, b.ask())
