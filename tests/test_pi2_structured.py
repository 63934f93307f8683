"""The GMR fast path of the learner (structured G products) equals the generic G path."""

import numpy as np
import pytest

from dsrl_drake.learning.exploration import DiagonalNoise
from dsrl_drake.learning.pi2 import (
    GmrControlModel,
    Pi2Learner,
    RolloutResult,
    policy_basis_activation,
)


@pytest.fixture
def stiff_policy(nshape_policy):
    return nshape_policy


def test_structured_products_match_dense_G(nshape_policy, rng):
    p = nshape_policy
    cm = GmrControlModel(p)
    x = rng.normal(size=(3, 5, 2)) * 30
    F = cm.prepare(x)
    G = p.control_matrix(x)
    v = rng.normal(size=p.n_params)
    y = rng.normal(size=(3, 5, 2))
    rinv = rng.uniform(0.5, 2.0, size=p.n_params)
    np.testing.assert_allclose(cm.apply(F, v), G @ v, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(cm.apply_T(F, y), np.einsum("...op,...o->...p", G, y),
                               rtol=1e-12, atol=1e-14)
    gram = np.einsum("...op,p,...qp->...oq", G, rinv, G)
    np.testing.assert_allclose(cm.gram_diag(F, rinv), np.diagonal(gram, axis1=-2, axis2=-1),
                               rtol=1e-12)
    off = gram - np.einsum("...o,oq->...oq", np.diagonal(gram, axis1=-2, axis2=-1), np.eye(2))
    assert np.abs(off).max() == 0.0  # disjoint row supports: the Gram matrix is diagonal
    np.testing.assert_array_equal(cm.activation(F),
                                  p.responsibilities(x)[..., p.param_layout().kernel])


@pytest.mark.parametrize("update", ["pibb", "pi2"])
def test_fast_and_generic_learners_agree(nshape_policy, update):
    p = nshape_policy
    sampler = DiagonalNoise(np.full(p.n_params, 0.01))
    cfg = {"n_rollouts": 6, "update": update, "R": 0.0005, "seed": 4}
    fast = Pi2Learner.from_policy(p, sampler, cfg)
    slow = Pi2Learner(p.theta, sampler, cfg, control_matrix=lambda x: p.control_matrix(x),
                      basis_activation=policy_basis_activation(p))
    rng = np.random.default_rng(1)
    for _ in range(3):
        ta, _ = fast.ask()
        tb, _ = slow.ask()
        np.testing.assert_allclose(ta, tb, rtol=1e-10, atol=1e-12)
        states = rng.normal(size=(6, 40, 2)) * 25
        res = RolloutResult(costs={"q": rng.uniform(size=(6, 40))},
                            terminal={"phi": rng.uniform(size=6)}, states=states)
        ra = fast.tell(res)
        rb = slow.tell(res)
        np.testing.assert_allclose(ra["control/mean"], rb["control/mean"], rtol=1e-10)
        np.testing.assert_allclose(fast.theta, slow.theta, rtol=1e-9, atol=1e-12)
