"""Claims as statistics (dsrl_drake.evaluation.stats): hand-computed cases."""

import numpy as np
import pytest

from dsrl_drake.evaluation import stats


def test_sign_flip_hand_cases():
    # all five seeds better: only the observed pattern is as extreme -> 1/32
    assert stats.sign_flip_test([-1, -2, -3, -4, -5]) == 1 / 32
    assert stats.sign_flip_test([-1, -2, -3, -4, -5], "greater") == 1.0
    # |d| = (3, 1, 2), observed sum -2: sums of the 8 patterns 6, 4, 2, 0, 0, -2, -4, -6
    assert stats.sign_flip_test([-3, -1, 2]) == pytest.approx(3 / 8)
    assert stats.sign_flip_test([-3, -1, 2], "greater") == pytest.approx(6 / 8)
    # two-sided: |sum| >= 2 -> 6, 4, 2, -2, -4, -6
    assert stats.sign_flip_test([-3, -1, 2], "two-sided") == pytest.approx(6 / 8)
    # ties with zero differences count as extreme (conservative)
    assert stats.sign_flip_test([0.0, 0.0]) == 1.0
    assert stats.smallest_sign_flip_p(5) == 1 / 32
    assert stats.smallest_sign_flip_p(5, "two-sided") == 1 / 16


def test_sign_flip_bad_input():
    with pytest.raises(ValueError, match="finite"):
        stats.sign_flip_test([1.0, np.nan])
    with pytest.raises(ValueError, match="alternative"):
        stats.sign_flip_test([1.0], "lower")
    with pytest.raises(ValueError, match="1-D"):
        stats.sign_flip_test([])


def test_holm_hand_case():
    # sorted 0.01, 0.03, 0.04 -> x3, x2, x1 = 0.03, 0.06, 0.04 -> monotone 0.03, 0.06, 0.06
    np.testing.assert_allclose(stats.holm([0.01, 0.04, 0.03]), [0.03, 0.06, 0.06])
    np.testing.assert_allclose(stats.holm([0.5, 0.6]), [1.0, 1.0])
    with pytest.raises(ValueError, match=r"\[0, 1\]"):
        stats.holm([1.5])


def test_intersection_union_is_the_largest_p():
    assert stats.intersection_union([0.01, 0.2, 0.03]) == 0.2


def test_bootstrap_constant_and_coverage():
    assert stats.bootstrap_ci([2.0] * 7) == (2.0, 2.0)
    np.testing.assert_allclose(stats.crossed_bootstrap_ci(np.full((5, 20), 1.5)), 1.5, rtol=1e-12)
    # additive seeds + beds model: the crossed CI covers the true grand mean (0) about
    # 95 % of the time, clearly more often than a beds-only interval on the same data
    rng = np.random.default_rng(3)
    cover, cover_beds = 0, 0
    n = 200
    for i in range(n):
        m = rng.normal(0, 1, (5, 1)) + rng.normal(0, 1, (1, 20))
        lo, hi = stats.crossed_bootstrap_ci(m, n_boot=1000, seed=i)
        cover += lo <= 0 <= hi
        lo, hi = stats.bootstrap_ci(m.mean(0), n_boot=1000, seed=i)
        cover_beds += lo <= 0 <= hi
    assert 0.80 <= cover / n <= 1.0
    assert cover_beds / n < cover / n - 0.1
    # deterministic per seed
    m = rng.normal(size=(3, 4))
    assert stats.crossed_bootstrap_ci(m, seed=1) == stats.crossed_bootstrap_ci(m, seed=1)
    with pytest.raises(ValueError, match="finite"):
        stats.crossed_bootstrap_ci(np.array([[1.0, np.nan]]))


def test_verdicts():
    assert stats.verdict(0.03, (-1.0, -0.1)) == "yes"
    assert stats.verdict(0.2, (0.1, 0.5)) == "no"
    assert stats.verdict(0.2, (-0.3, 0.5)) == "undecided"
    assert stats.verdict(None, None) == "undecided"
    assert stats.verdict(0.5, (-0.5, -0.1), alternative="greater") == "no"


def test_tost_paired_by_hand():
    # d = (0.1, 0.2, 0.3): mean 0.2, sd 0.1, se 0.1 / sqrt(3); margin 0.5, alpha 0.05
    import math

    from scipy.stats import t as student

    d = [0.1, 0.2, 0.3]
    r = stats.tost_paired(d, margin=0.5)
    se = 0.1 / math.sqrt(3)
    assert r["mean"] == pytest.approx(0.2) and r["se"] == pytest.approx(se)
    assert r["t_lower"] == pytest.approx(0.7 / se) and r["t_upper"] == pytest.approx(-0.3 / se)
    assert r["p_upper"] == pytest.approx(student.cdf(-0.3 / se, 2))
    assert r["p"] == pytest.approx(max(student.sf(0.7 / se, 2), student.cdf(-0.3 / se, 2)))
    half = student.ppf(0.95, 2) * se
    assert r["ci"] == pytest.approx((0.2 - half, 0.2 + half))
    # equivalent <=> the 90 % CI inside (-margin, margin)
    assert r["equivalent"] == (-0.5 < r["ci"][0] and r["ci"][1] < 0.5) == (r["p"] <= 0.05)
    tight = stats.tost_paired(d, margin=0.25)                 # the CI reaches past 0.25
    assert not tight["equivalent"] and tight["ci"][1] > 0.25
    exact = stats.tost_paired([0.1, 0.1, 0.1], margin=0.2)    # no spread (sd ~1e-17)
    assert exact["equivalent"] and exact["p"] < 1e-10
    zero = stats.tost_paired([0.0, 0.0], margin=0.2)          # sd exactly 0
    assert zero["se"] == 0.0 and zero["equivalent"] and zero["p"] == 0.0
    assert (zero["t_lower"], zero["t_upper"]) == (float("inf"), float("-inf"))
    out = stats.tost_paired([0.5, 0.5], margin=0.2)            # exactly outside
    assert not out["equivalent"] and out["p"] == 1.0 and out["t_upper"] == float("inf")
    with pytest.raises(ValueError, match="margin"):
        stats.tost_paired(d, margin=0.0)
    with pytest.raises(ValueError, match="at least 2"):
        stats.tost_paired([0.1], margin=1.0)
    with pytest.raises(ValueError, match="finite"):
        stats.tost_paired([0.1, float("nan")], margin=1.0)


def test_tost_size_is_at_most_alpha_at_the_margin():
    """Simulated: true mean exactly at the margin, equivalence declared in <= 5 %."""
    rng = np.random.default_rng(7)
    hits = sum(stats.tost_paired(rng.normal(0.3, 0.5, 10), margin=0.3)["equivalent"]
               for _ in range(2000))
    assert hits / 2000 <= 0.05 + 3 * (0.05 * 0.95 / 2000) ** 0.5
    # and it has power when the true difference is 0 and the noise small
    power = sum(stats.tost_paired(rng.normal(0.0, 0.1, 10), margin=0.3)["equivalent"]
                for _ in range(500))
    assert power / 500 > 0.95
