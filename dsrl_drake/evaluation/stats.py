"""Statistics for paper claims: exact sign-flip tests, Holm, intersection-union, bootstrap.

A claim such as "the learned policy costs less than the best constant stiffness" is
decided over *seeds* (the unit of analysis: one learning run's mean over the
evaluation beds), on beds shared by every policy (a crossed seeds x beds design):

- :func:`sign_flip_test`: the exact one-sided permutation test of a mean paired
  difference (all ``2**n`` sign flips; with 5 seeds the smallest p is 1/32);
- :func:`holm`: Holm's step-down adjustment over a family of claims;
- :func:`intersection_union`: "better than *every* alternative" rejects only when every
  component test does (Berger 1982), ``p = max p_k``, no multiplicity correction;
- :func:`bootstrap_ci` (one level) and :func:`crossed_bootstrap_ci` (seeds and beds
  resampled independently, the two-level bootstrap of a crossed design);
- :func:`verdict`: ``"yes"`` / ``"no"`` / ``"undecided"`` from an adjusted p and a CI;
- :func:`tost_paired`: the paired two one-sided tests (TOST) of equivalence within a
  margin fixed beforehand (a speed lever that changes results at round-off must not
  change them beyond it).

Everything is numpy (no Drake), seeded, and deterministic for a given seed.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

__all__ = ["ALTERNATIVES", "bootstrap_ci", "crossed_bootstrap_ci", "holm",
           "intersection_union", "sign_flip_test", "smallest_sign_flip_p", "tost_paired",
           "verdict"]

ALTERNATIVES = ("less", "greater", "two-sided")
_MAX_EXACT = 20  # 2**20 sign patterns: exact up to 20 pairs


def _finite_1d(d: Any, what: str) -> np.ndarray:
    d = np.asarray(d, dtype=float)
    if d.ndim != 1 or d.size == 0:
        raise ValueError(f"{what} must be a non-empty 1-D array, got shape {d.shape}")
    if not np.all(np.isfinite(d)):
        raise ValueError(f"{what} must be finite, got {d.tolist()}")
    return d


def sign_flip_test(d: Sequence[float], alternative: str = "less") -> float:
    """Exact one-sample sign-flip (permutation) test of the mean of paired differences.

    Under H0 each difference is symmetric about 0, so all ``2**n`` sign patterns
    are equally likely; the p-value is the share of patterns whose mean is at least
    as extreme as the observed one (the observed pattern included, so ``p >= 2**-n``).

    Parameters
    ----------
    d : array (n,)
        Paired differences, e.g. per seed ``mean_beds(learned) - mean_beds(constant)``.
    alternative : {"less", "greater", "two-sided"}
        H1: the mean difference is < 0, > 0, or != 0.

    Returns
    -------
    float
        The exact p-value.
    """
    d = _finite_1d(d, "d")
    if alternative not in ALTERNATIVES:
        raise ValueError(f"alternative must be one of {ALTERNATIVES}, got {alternative!r}")
    n = d.size
    if n > _MAX_EXACT:
        raise ValueError(f"sign_flip_test is exact up to {_MAX_EXACT} pairs, got {n}")
    signs = np.array(list(itertools.product((1.0, -1.0), repeat=n)))
    means = signs @ np.abs(d) / n
    obs = d.mean()
    tol = 1e-12 * max(1.0, float(np.abs(d).max()))
    if alternative == "less":
        hits = means <= obs + tol
    elif alternative == "greater":
        hits = means >= obs - tol
    else:
        hits = np.abs(means) >= abs(obs) - tol
    return float(hits.mean())


def smallest_sign_flip_p(n: int, alternative: str = "less") -> float:
    """The smallest p :func:`sign_flip_test` can give with ``n`` pairs (``2**-n``;
    ``2**(1-n)`` two-sided): a bound on what ``n`` seeds can decide."""
    if n < 1:
        raise ValueError(f"n must be >= 1, got {n}")
    return 2.0 ** (-(n - (alternative == "two-sided")))


def holm(pvalues: Sequence[float]) -> np.ndarray:
    """Holm's step-down adjusted p-values (family-wise error control, any dependence).

    ``p_(i)`` sorted ascending is adjusted to ``max_{j<=i} min(1, (m - j + 1) p_(j))``;
    reject claim k at level alpha when its adjusted p <= alpha.
    """
    p = _finite_1d(pvalues, "pvalues")
    if np.any((p < 0) | (p > 1)):
        raise ValueError(f"p-values must be in [0, 1], got {p.tolist()}")
    m = p.size
    order = np.argsort(p, kind="stable")
    adj = np.minimum(1.0, (m - np.arange(m)) * p[order])
    adj = np.maximum.accumulate(adj)
    out = np.empty(m)
    out[order] = adj
    return out


def intersection_union(pvalues: Sequence[float]) -> float:
    """The p-value of an intersection-union test: H1 is "every component H1 holds".

    ``max p_k`` (Berger 1982): level alpha without a multiplicity correction,
    because the claim needs *every* component test to reject.
    """
    p = _finite_1d(pvalues, "pvalues")
    return float(p.max())


def bootstrap_ci(values: Sequence[float], *, stat: Callable[[np.ndarray], float] = np.mean,
                 n_boot: int = 10000, level: float = 0.95, seed: int = 0
                 ) -> tuple[float, float]:
    """Percentile bootstrap confidence interval of ``stat(values)`` (one level)."""
    v = _finite_1d(values, "values")
    _check_level(level, n_boot)
    rng = np.random.default_rng(np.random.SeedSequence(seed))
    idx = rng.integers(0, v.size, size=(n_boot, v.size))
    boots = np.array([stat(v[i]) for i in idx]) if stat is not np.mean else v[idx].mean(1)
    a = (1 - level) / 2
    lo, hi = np.quantile(boots, [a, 1 - a])
    return float(lo), float(hi)


def crossed_bootstrap_ci(matrix: Any, *, n_boot: int = 10000, level: float = 0.95,
                         seed: int = 0) -> tuple[float, float]:
    """Two-level bootstrap CI of the grand mean of a crossed ``(seeds, beds)`` matrix.

    Each replicate draws seeds with replacement and, independently, beds with
    replacement, and takes the mean of the selected rows x columns: both sources of
    variation (the learning run and the bed) enter the interval. A single row (one
    policy evaluated on beds, e.g. a constant stiffness) reduces to the bootstrap over
    beds; a single column to the bootstrap over seeds.

    Parameters
    ----------
    matrix : array (n_seeds, n_beds)
        Finite values (e.g. cost per seed and bed, or a paired difference).
    """
    m = np.asarray(matrix, dtype=float)
    if m.ndim != 2 or m.size == 0:
        raise ValueError(f"matrix must be 2-D (seeds, beds), got shape {m.shape}")
    if not np.all(np.isfinite(m)):
        raise ValueError("matrix must be finite (drop failed rollouts first)")
    _check_level(level, n_boot)
    rng = np.random.default_rng(np.random.SeedSequence(seed))
    n_s, n_b = m.shape
    rows = rng.integers(0, n_s, size=(n_boot, n_s))
    cols = rng.integers(0, n_b, size=(n_boot, n_b))
    # mean over the selected rows of the mean over the selected columns, by counts
    row_w = np.stack([np.bincount(r, minlength=n_s) for r in rows]) / n_s
    col_w = np.stack([np.bincount(c, minlength=n_b) for c in cols]) / n_b
    boots = np.einsum("bi,ij,bj->b", row_w, m, col_w)
    a = (1 - level) / 2
    lo, hi = np.quantile(boots, [a, 1 - a])
    return float(lo), float(hi)


def verdict(p_adjusted: float | None, ci: tuple[float, float] | None, *,
            alternative: str = "less", alpha: float = 0.05) -> str:
    """``"yes"`` (adjusted p <= alpha), ``"no"`` (the CI of the effect lies entirely on
    the wrong side of 0, or on 0's wrong side and touching it: the claimed direction is
    excluded) or ``"undecided"`` (neither: not decidable at this sample size)."""
    if alternative not in ("less", "greater"):
        raise ValueError(f"alternative must be 'less' or 'greater', got {alternative!r}")
    if p_adjusted is not None and p_adjusted <= alpha:
        return "yes"
    if ci is not None:
        lo, hi = ci
        if (alternative == "less" and lo >= 0) or (alternative == "greater" and hi <= 0):
            return "no"
    return "undecided"


def tost_paired(d: Sequence[float], margin: float, alpha: float = 0.05) -> dict[str, Any]:
    """Paired equivalence test: two one-sided t-tests of ``|mean(d)| < margin``.

    H0: ``mean <= -margin`` or ``mean >= margin``; each one-sided t-test (n - 1 degrees
    of freedom) is run at level ``alpha`` and the p-value is the larger one (Schuirmann
    1987). Equivalence is declared when ``p <= alpha``, which is the same as the
    ``1 - 2 alpha`` t confidence interval of the mean lying inside ``[-margin, margin]``.

    Parameters
    ----------
    d : array (n,), n >= 2
        Paired differences (e.g. per bed: candidate - reference payload).
    margin : float
        Equivalence margin (> 0), fixed before the measurement.
    alpha : float

    Returns
    -------
    dict
        ``mean``, ``se``, ``n``, ``t_lower`` / ``p_lower`` (H1: mean > -margin),
        ``t_upper`` / ``p_upper`` (H1: mean < margin), ``p``, ``ci`` (the 1 - 2 alpha
        interval), ``margin``, ``alpha``, ``equivalent`` (bool).
    """
    from scipy import stats

    d = _finite_1d(d, "d")
    if d.size < 2:
        raise ValueError("tost_paired needs at least 2 paired differences")
    if not margin > 0:
        raise ValueError(f"margin must be > 0, got {margin}")
    if not 0 < alpha < 0.5:
        raise ValueError(f"alpha must be in (0, 0.5), got {alpha}")
    n = d.size
    mean = float(d.mean())
    se = float(d.std(ddof=1) / np.sqrt(n))
    df = n - 1
    if se == 0.0:  # no spread: the mean is known exactly
        p_lo = 0.0 if mean > -margin else 1.0
        p_hi = 0.0 if mean < margin else 1.0
        t_lo = math.copysign(math.inf, mean + margin) if mean != -margin else 0.0
        t_hi = math.copysign(math.inf, mean - margin) if mean != margin else 0.0
        half = 0.0
    else:
        t_lo, t_hi = (mean + margin) / se, (mean - margin) / se
        p_lo, p_hi = float(stats.t.sf(t_lo, df)), float(stats.t.cdf(t_hi, df))
        half = float(stats.t.ppf(1 - alpha, df) * se)
    p = max(p_lo, p_hi)
    return {"mean": mean, "se": se, "n": int(n), "t_lower": float(t_lo), "p_lower": p_lo,
            "t_upper": float(t_hi), "p_upper": p_hi, "p": p,
            "ci": (mean - half, mean + half), "margin": float(margin), "alpha": float(alpha),
            "equivalent": bool(p <= alpha)}


def _check_level(level: float, n_boot: int) -> None:
    if not 0 < level < 1:
        raise ValueError(f"level must be in (0, 1), got {level}")
    if int(n_boot) < 100:
        raise ValueError(f"n_boot must be >= 100, got {n_boot}")
