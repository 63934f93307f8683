"""Adapted exploration under stable (SEDS) sampling (issue 15, item 2).

The adaptive episodic updates (pibb-cma, cma-es, cem) move the mean by a convex
combination of the eta-shrunk samples, so Rey Eq. (28) keeps both SEDS conditions
after every update, for any adapted covariance; the covariance lives on the free
coordinates (A entries; b is tied by b = -A x*). A planted violation (eta-scaling
disabled) must be caught by the same check. See docs/covariance_adaptation.md.
"""

from __future__ import annotations

import numpy as np
import pytest

from dsrl_drake.learning.exploration import DiagonalNoise, StableNoise, seds_conditions
from dsrl_drake.learning.pi2 import Pi2Config, Pi2Learner
from dsrl_drake.policies.gmr import GmrPolicy

MARGIN = 1e-4


def kernel_policy(A_list, mu_x, goal):
    """GMR whose kernel k regresses ``A_k (x - goal)`` exactly."""
    means, covs = [], []
    for A, m in zip(A_list, mu_x):
        S = np.eye(2)
        covs.append(np.block([[S, (A @ S).T], [A @ S, A @ S @ A.T + 0.1 * np.eye(2)]]))
        means.append(np.concatenate([m, A @ (np.asarray(m) - goal)]))
    return GmrPolicy(np.ones(len(A_list)), np.array(means), np.array(covs), 2)


GOAL = np.array([0.5, -0.25])
POLICY = kernel_policy([np.array([[-0.2, 1.0], [-1.0, -1.5]]),
                        np.array([[-0.3, 0.2], [-0.4, -2.0]])],
                       [[1.0, 2.0], [-2.0, 1.0]], GOAL)


def seds_ok(theta) -> bool:
    p = POLICY.with_theta(theta)
    me, res = seds_conditions(p.A, p.b, goal=GOAL)
    return bool(np.all(me < -MARGIN) and res.max() < 1e-9)


class NoEta(StableNoise):
    """The planted violation: eta-scaling disabled (eta = 1 for every sample)."""

    def _eta(self, lmax):
        return np.ones_like(lmax)


def run(sampler, update, n_updates, **kw):
    """Pull theta towards an unstable target; check SEDS on every sample and mean."""
    target = POLICY.theta.copy()
    p = POLICY.param_layout()
    diag = (np.asarray(p.col) >= 0) & (np.asarray(p.col) == np.asarray(p.row))
    target[diag] += 3.0                                  # sym(A) positive: unstable
    cfg = Pi2Config(n_rollouts=8, update=update, annealing="none", seed=2, **kw)
    lr = Pi2Learner(POLICY.theta, sampler, cfg)
    means_ok, samples_ok = [], []
    for _ in range(n_updates):
        thetas, _ = lr.ask()
        samples_ok.append(all(seds_ok(t) for t in thetas))
        lr.tell({"terminal": ((thetas - target) ** 2).sum(axis=1)})
        means_ok.append(seds_ok(lr.theta))
        if not means_ok[-1]:
            break                                        # caught
    return lr, means_ok, samples_ok


@pytest.mark.parametrize("update, kw", [
    ("pibb-cma", dict(n_elite=2, include_nominal=True)),
    ("cma-es", {}),
    ("cem", dict(n_elite=1, covariance_rate=0.5)),
])
def test_adapted_mean_satisfies_seds_after_every_update(update, kw):
    sampler = StableNoise(POLICY, np.full(POLICY.n_params, 0.3), MARGIN, goal=GOAL)
    lr, means_ok, samples_ok = run(sampler, update, 40, **kw)
    assert len(means_ok) == 40 and all(means_ok) and all(samples_ok)
    # it was pushed to the boundary: the largest sym eigenvalue approaches -margin
    p = POLICY.with_theta(lr.theta)
    assert seds_conditions(p.A, p.b, goal=GOAL)[0].max() > -0.05
    # the covariance lives on the free coordinates: the tied b entries are left out
    assert not np.any(np.isin(lr.free_indices, np.flatnonzero(sampler.tied)))
    assert np.all(lr.covariance[sampler.tied] == 0)
    assert lr.free_indices.size == 8                    # 2 kernels x 2 x 2 A entries


@pytest.mark.parametrize("update", ["pibb-cma", "cma-es", "cem"])
def test_planted_violation_is_caught(update):
    sampler = NoEta(POLICY, np.full(POLICY.n_params, 0.3), MARGIN, goal=GOAL)
    _, means_ok, samples_ok = run(sampler, update, 40)
    assert not all(samples_ok)                           # unshaped samples break SEDS ...
    assert not means_ok[-1]                              # ... and the check catches the mean


def test_time_averaged_cma_is_refused_with_stable_sampling():
    sampler = StableNoise(POLICY, np.full(POLICY.n_params, 0.3), MARGIN, goal=GOAL)
    with pytest.raises(ValueError, match="Eq. \\(28\\)"):
        Pi2Learner.from_policy(POLICY, sampler, Pi2Config(update="pi2-cma", annealing="none"))


def test_shape_of_diagonal_draws_is_sample():
    sampler = StableNoise(POLICY, np.full(POLICY.n_params, 0.3), MARGIN, goal=GOAL)
    raw = DiagonalNoise(sampler.variances).sample(4, None, 50, 0.7)
    np.testing.assert_array_equal(sampler.shape(POLICY.theta, raw),
                                  sampler.sample(4, POLICY.theta, 50, 0.7))


def test_adapting_on_draws_keeps_sigma_from_collapsing():
    """Costs without information: the covariance of the shrunk samples is biased low."""
    A1 = np.array([[-0.05, 1.0], [-1.0, -1.5]])          # near the stability edge
    pol = kernel_policy([A1, np.array([[-0.1, 0.0], [0.0, -2.0]])],
                        [[1.0, 2.0], [-2.0, 1.0]], np.zeros(2))
    sampler = StableNoise(pol, np.full(pol.n_params, 0.5), MARGIN)
    ratio = {}
    for adapt_on in ("draws", "samples"):
        tr = []
        for seed in range(8):
            cfg = Pi2Config(n_rollouts=10, update="cma-es", annealing="none",
                            adapt_on=adapt_on, eigenvalue_floor=0.0, seed=seed)
            lr = Pi2Learner(pol.theta, sampler, cfg)
            tr0 = np.trace(lr.covariance)
            rng = np.random.default_rng(seed)
            for _ in range(30):
                th, _ = lr.ask()
                lr.tell({"terminal": rng.uniform(size=th.shape[0])})
            tr.append(np.trace(lr.covariance) / tr0)
        ratio[adapt_on] = float(np.median(tr))
    assert ratio["draws"] > 2.0 * ratio["samples"], ratio
    assert ratio["draws"] > 0.5 and ratio["samples"] < 0.5, ratio
