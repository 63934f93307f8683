"""Gaussian recruitment (issue 15 item 4): recruit(), the criterion, the experiment."""

from __future__ import annotations

import json

import numpy as np
import pytest
from support.experiments import load_experiment

from dsrl_drake.policies.gmm import unpack_theta
from dsrl_drake.policies.recruit import (
    coverage,
    field_jacobian,
    propose_center,
    push_coverage,
    recruit,
    region_grid,
)

CENTER = np.array([-40.0, 25.0])  # mm, 20 mm above the N-shape's Gaussians


@pytest.fixture(scope="module")
def learned(nshape_policy):
    """The N-shape GMR with a non-trivial learned theta (delta parameterization)."""
    rng = np.random.default_rng(3)
    return nshape_policy.with_theta(rng.normal(0.0, 0.05, nshape_policy.n_params))


def test_field_jacobian_matches_finite_differences(learned):
    x = np.array([[-30.0, -20.0], [-40.0, 25.0], [-5.0, -3.0]])
    e = 1e-5
    fd = np.stack([(learned(x + e * d) - learned(x - e * d)) / (2 * e) for d in np.eye(2)], -1)
    J = field_jacobian(learned, x)
    assert J.shape == (3, 2, 2)
    np.testing.assert_allclose(J, fd, rtol=1e-6, atol=1e-7)


@pytest.mark.parametrize("param", ["delta", "absolute"])
def test_linearisation_equality_at_the_centre(learned, param):
    pol = learned.with_parameterization(param)
    new, info = recruit(pol, CENTER, prior=0.05)
    assert new.n_components == pol.n_components + 1
    assert info.n_params_added == 6
    np.testing.assert_allclose(new(CENTER), pol(CENTER), rtol=0, atol=1e-12)
    np.testing.assert_allclose(field_jacobian(new, CENTER), field_jacobian(pol, CENTER),
                               rtol=0, atol=1e-12)
    # theta layout (Rey Eq. (44)-(45)): the old theta, then the new kernel's [vec(A), b]
    np.testing.assert_array_equal(new.theta[:pol.n_params], pol.theta)
    A, b = unpack_theta(new.theta_abs, new.n_components, 2, 2)
    J = field_jacobian(pol, CENTER)
    np.testing.assert_allclose(A[-1], J, atol=1e-12)
    np.testing.assert_allclose(b[-1], pol(CENTER) - J @ CENTER, atol=1e-10)
    np.testing.assert_allclose(A[:-1], pol.A, atol=0)
    if param == "delta":   # the new joint Gaussian regresses to the linearisation itself
        assert np.max(np.abs(new.theta[pol.n_params:])) < 1e-10


def test_zero_prior_limit(learned):
    """The change over the region vanishes linearly with the prior."""
    grid = region_grid(learned, n_per_axis=101)
    y = learned(grid)
    changes = []
    for p in (1e-6, 1e-8, 1e-10):
        new, info = recruit(learned, CENTER, prior=p)
        assert not info.limited and info.prior == pytest.approx(p, rel=1e-12)
        changes.append(np.max(np.linalg.norm(new(grid) - y, axis=-1)))
    assert changes[0] > 0
    np.testing.assert_allclose(np.array(changes[1:]) / changes[0], [1e-2, 1e-4], rtol=1e-3)
    assert changes[-1] < 1e-6


@pytest.mark.parametrize("rel_tol", [0.01, 0.05])
def test_workspace_bound_on_a_dense_grid(learned, rel_tol):
    """recruit() lowers a large prior until the bound holds; a 6x denser grid confirms it."""
    new, info = recruit(learned, CENTER, prior=0.5, rel_tol=rel_tol)
    assert info.limited and info.prior < 0.5
    dense = region_grid(learned, n_per_axis=241)          # the region, 6x finer than 41
    y = learned(dense)
    change = np.max(np.linalg.norm(new(dense) - y, axis=-1))
    tol = rel_tol * np.max(np.linalg.norm(y, axis=-1))
    assert info.tol["velocity"] == pytest.approx(tol, rel=1e-3)
    assert change <= info.tol["velocity"]
    assert change > 0.5 * info.tol["velocity"]             # the bound is tight, not vacuous
    assert info.bound["velocity"] <= info.tol["velocity"]
    # the recruited Gaussian still acts at its own centre (so it gets a gradient)
    assert info.h_center > 0.5


def test_absolute_tolerance_and_bad_inputs(learned):
    new, info = recruit(learned, CENTER, prior=0.5, tol=0.5)
    assert info.tol == {"velocity": 0.5} and info.bound["velocity"] <= 0.5
    with pytest.raises(ValueError, match="prior"):
        recruit(learned, CENTER, prior=0.0)
    with pytest.raises(ValueError):
        recruit(learned, CENTER, covariance=-np.eye(2))
    with pytest.raises(TypeError):
        recruit("policy", CENTER)


def test_criterion_on_a_planted_case(nshape_policy):
    """Rollouts between two Gaussians' centres; the best ones bend out at steps 30-40."""
    pol = nshape_policy
    T, n_r = 50, 8
    mu = pol.means[:, :2]
    path = np.linspace(mu[0], mu[2], T)
    rng = np.random.default_rng(0)
    X = np.repeat(path[None], n_r, 0) + rng.normal(0, 0.3, (n_r, T, 2))
    # the best two rollouts (weights 0.45 each) leave towards (-25, 30) at steps 30-40
    out = np.array([-25.0, 30.0])
    bump = np.zeros((T, 1))
    bump[30:41, 0] = 1.0
    X[:2] += bump * (out - path)
    w = np.array([0.45, 0.45] + [0.1 / 6] * 6)
    assert np.all(coverage(pol, path) > 0.5)               # the path is covered ...
    assert coverage(pol, out) < 0.01                       # ... the bend is not
    pc = push_coverage(pol, X, w)
    assert pc["uncovered_share"] > 0.8
    c = propose_center(pol, X, w)
    np.testing.assert_allclose(c, 0.9 * out + 0.1 * path[30:41].mean(0), atol=3.0)
    # no bend: the push is noise inside the covered region, the criterion stays low
    pc0 = push_coverage(pol, X[:, :, :] * 0 + np.repeat(path[None], n_r, 0)
                        + rng.normal(0, 0.3, (n_r, T, 2)), w)
    assert pc0["uncovered_share"] < 0.1
    with pytest.raises(ValueError, match="covered"):
        propose_center(pol, np.repeat(path[None], n_r, 0) + 0.1, w)


def test_experiment_smoke(tmp_path):
    """2 seeds x 12 updates, recruiting early (patience 2): files, resume, the summary."""
    mod = load_experiment("recruitment")
    data, rec = mod.load_setup(n_updates=12)
    rec.update(patience=2, stall=1.0, last_update=10, max_recruits=1)
    s = mod.run_all(data, rec, [0, 1], tmp_path, progress=lambda m: None)
    files = sorted(p.name for p in (tmp_path / "seeds").iterdir())
    assert files == ["baseline_00.json", "baseline_01.json", "recruit_00.json",
                     "recruit_01.json"]
    r = json.loads((tmp_path / "seeds" / "recruit_00.json").read_text())
    b = json.loads((tmp_path / "seeds" / "baseline_00.json").read_text())
    assert r["n_rollouts"] == b["n_rollouts"] == 120        # the same budget
    assert len(r["recruitments"]) == 1
    e = r["recruitments"][0]
    assert len(r["theta"]) == 30 and len(b["theta"]) == 24
    # identical until the recruitment (same seeds), then the arms differ
    k = e["after_update"] + 1
    assert r["curve"]["total"][:k] == b["curve"]["total"][:k]
    assert e["info"]["bound"]["velocity"] <= e["info"]["tol"]["velocity"]
    assert s["arms"]["recruit"]["n_recruited"] == [1, 1]
    assert 0.0 <= s["tests"]["total"]["p_two_sided"] <= 1.0
    # resumable: a second call reads the per-seed files (no run)
    before = (tmp_path / "seeds" / "recruit_01.json").stat().st_mtime_ns
    s2 = mod.run_all(data, rec, [0, 1], tmp_path, progress=lambda m: None)
    assert (tmp_path / "seeds" / "recruit_01.json").stat().st_mtime_ns == before
    assert s2["arms"] == s["arms"]
    png = mod.plot(tmp_path / "seeds", data, rec, tmp_path / "f.png")
    assert png.is_file()
