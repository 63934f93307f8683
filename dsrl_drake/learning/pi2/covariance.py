"""Covariance-adapting updates: PI^BB-CMA / PI²-CMA, CMA-ES and CEM (numpy only).

The learner (:class:`~dsrl_drake.learning.pi2.Pi2Learner`) keeps the mean theta; this
module holds the exploration distribution of the adaptive updates, a Gaussian on the
*free* coordinates f of theta (those with a positive initial variance that are not
tied to others, e.g. ``b = -A x*`` under stable sampling)::

    eps_f ~ N(0, sigma^2 C)        (sigma = 1 except for cma-es)

drawn as ``d = sigma B diag(sqrt(ev)) B^T z`` from standard normals ``z`` of the
learner's per-rollout seed streams (so runs resume bit-identically); the draws
``d`` may then be shaped (the eta-shrinking of stable sampling) or clipped, giving the
rollouts' ``eps = theta^k - theta``. ``Y`` below is what the covariance is estimated
from (``adapt_on``): the draws ``d`` of the new rollouts (``theta^k - theta`` of reused
elites), or ``theta^k - theta`` of all of them.

Updates (``P_k`` the learner's weights; theta the mean the rollouts were drawn at):

- ``pibb-cma`` (Stulp & Sigaud 2012, episodic): ``theta' = theta + sum_k P_k eps_k``;
  ``Sigma' = (1 - c) Sigma + c sum_k P'_k Y_k Y_k^T``.
- ``pi2-cma`` (Stulp & Sigaud, ICML 2012, time-averaged): theta' from the
  time-averaged PI² step; ``Sigma'_i = sum_k P_{i,k} Y_k Y_k^T`` per step i with the
  step's cost-to-go weights, averaged with ``(N - i)``, i.e. ``Sigma' = (1 - c) Sigma
  + c sum_k Pbar_k Y_k Y_k^T`` with ``Pbar_k = sum_i (N - i) P_{i,k} / sum_i (N - i)``
  (:func:`time_averaged_weights`).
- ``cma-es`` (Hansen 2016, Table 1; rank-one + rank-mu, cumulative step-size control,
  no active update): :func:`cma_step`.
- ``cem``: the best ``mu_e`` candidates with equal weights; ``theta' = theta + mean_e
  eps``; ``Sigma' = (1 - c) Sigma + c cov_e(Y)`` (the elites' covariance about their
  own mean, the maximum-likelihood Gaussian of the elites, smoothed by c).

The nominal rollout (``include_nominal``, eps = 0) keeps its weight in the mean step
of ``pibb-cma`` / ``pi2-cma`` (as in PI^BB) but is left out of every covariance
estimate (``P'`` renormalised over the other rollouts): its zero step would pull
Sigma towards 0 by its weight. For ``cma-es`` and ``cem`` it is an evaluation only,
not a candidate. After ``pibb-cma``, ``pi2-cma`` and ``cem`` updates (and on
``sigma^2 C`` of ``cma-es``) the eigenvalues relative to the initial covariance are
clamped: ``floor <= eig(Sigma0^-1/2 Sigma Sigma0^-1/2) <= ceiling``
(:func:`clamp_relative_eigenvalues`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from dsrl_drake.learning.pi2.update import cost_to_go, cost_weights

__all__ = ["CmaEs", "CmaParameters", "CovarianceState", "cem_weights",
           "clamp_relative_eigenvalues", "cma_step", "eigen_factor", "rank_order",
           "time_averaged_weights", "weighted_second_moment"]


@dataclass
class CovarianceState:
    """The adapted distribution on the free coordinates: ``eps_f ~ N(0, sigma^2 C)``.

    ``p_c``, ``p_s``: the CMA-ES evolution paths (zero and unused by the other updates).
    """

    C: np.ndarray
    sigma: float
    p_c: np.ndarray
    p_s: np.ndarray

    @classmethod
    def initial(cls, variances: np.ndarray) -> CovarianceState:
        v = np.asarray(variances, dtype=float)
        n = v.size
        return cls(np.diag(v), 1.0, np.zeros(n), np.zeros(n))

    @property
    def covariance(self) -> np.ndarray:
        """``sigma^2 C`` (a copy)."""
        return (self.sigma ** 2) * self.C


def eigen_factor(C: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(B, ev)`` with ``C = B diag(ev) B^T`` (``ev`` clipped at 0); symmetrised first."""
    Cs = 0.5 * (C + C.T)
    ev, B = np.linalg.eigh(Cs)
    return B, np.maximum(ev, 0.0)


def weighted_second_moment(Y: np.ndarray, w: np.ndarray, center: bool = False) -> np.ndarray:
    """``sum_k w_k (Y_k - c)(Y_k - c)^T``, ``c = 0`` or (``center``) ``sum_k w_k Y_k``.

    ``w`` must sum to 1 for the centred form.
    """
    Y = np.asarray(Y, dtype=float)
    w = np.asarray(w, dtype=float)
    if center:
        Y = Y - w @ Y
    return (Y * w[:, None]).T @ Y


def clamp_relative_eigenvalues(C: np.ndarray, var0: np.ndarray, floor: float,
                               ceiling: float | None = None) -> np.ndarray:
    """``C`` with the eigenvalues of ``W C W`` (``W = diag(var0)^-1/2``) in ``[floor, ceiling]``.

    The floor and ceiling are relative to the initial covariance ``diag(var0)``: the
    result satisfies ``floor diag(var0) <= C <= ceiling diag(var0)`` in the Loewner
    order. Returns ``C`` itself (symmetrised) when nothing is clamped.
    """
    w = 1.0 / np.sqrt(np.asarray(var0, dtype=float))
    M = w[:, None] * C * w[None, :]
    M = 0.5 * (M + M.T)
    ev, B = np.linalg.eigh(M)
    hi = np.inf if ceiling is None else float(ceiling)
    ev_c = np.clip(ev, float(floor), hi)
    if np.array_equal(ev_c, ev):
        return 0.5 * (C + C.T)
    M = (B * ev_c) @ B.T
    s = 1.0 / w
    out = s[:, None] * M * s[None, :]
    return 0.5 * (out + out.T)


def rank_order(costs: np.ndarray) -> np.ndarray:
    """Indices of ``costs`` best first; non-finite costs last (stable in ties)."""
    S = np.asarray(costs, dtype=float)
    key = np.where(np.isfinite(S), S, np.inf)
    return np.argsort(key, kind="stable")


def cem_weights(costs: np.ndarray, fraction: float) -> tuple[np.ndarray, int]:
    """Equal weights ``1/mu_e`` on the best ``mu_e = max(1, floor(fraction n))`` finite
    candidates (0 elsewhere) and ``mu_e``."""
    S = np.asarray(costs, dtype=float)
    n = S.size
    mu = max(1, int(math.floor(fraction * n + 1e-12)))
    mu = min(mu, max(1, int(np.isfinite(S).sum())))
    w = np.zeros(n)
    w[rank_order(S)[:mu]] = 1.0 / mu
    return w, mu


def time_averaged_weights(q: np.ndarray, terminal: np.ndarray, control: np.ndarray,
                          temperature: str, h: float) -> np.ndarray:
    """``Pbar_k = sum_i (N - i) P_{i,k} / sum_i (N - i)`` of the per-step weights.

    ``P_{i,k}`` are the weights of step i's cost-to-go (Buchli Table 1,
    :func:`~dsrl_drake.learning.pi2.update.cost_to_go`); ``q (K, N)``, ``terminal (K,)``,
    ``control (K, N)`` as there. With no steps, uniform.
    """
    K, T = q.shape
    if T == 0:
        return np.full(K, 1.0 / K)
    ctg = cost_to_go(q, terminal, control)
    Pw, _, _ = cost_weights(ctg.T, temperature, h)              # (T, K)
    tw = (T - np.arange(T)).astype(float)
    return (tw @ Pw) / tw.sum()


# ------------------------------------------------------------------------ CMA-ES
@dataclass(frozen=True)
class CmaParameters:
    """The default strategy parameters of CMA-ES, no active update.

    Hansen (2016), Table 1, with the two choices of pycma 4.x's defaults:
    ``c_sigma = (mueff + 2) / (n + mueff + 3)`` and the rank-mu offset 1/4 in
    ``c_mu = min(1 - c_1, 2 (1/4 + mueff + 1/mueff - 2) / ((n + 2)^2 + mueff))``.
    """

    n: int
    lam: int
    mu: int
    weights: np.ndarray
    mueff: float
    cc: float
    cs: float
    c1: float
    cmu: float
    damps: float
    chi_n: float

    @classmethod
    def standard(cls, n: int, lam: int) -> CmaParameters:
        if n < 1 or lam < 2:
            raise ValueError(f"CMA-ES needs n >= 1 and lambda >= 2, got n={n}, lambda={lam}")
        mu = lam // 2
        wp = math.log((lam + 1) / 2.0) - np.log(np.arange(1, mu + 1))
        w = wp / wp.sum()
        mueff = 1.0 / float(w @ w)
        cc = (4.0 + mueff / n) / (n + 4.0 + 2.0 * mueff / n)
        cs = (mueff + 2.0) / (n + mueff + 3.0)
        c1 = 2.0 / ((n + 1.3) ** 2 + mueff)
        cmu = min(1.0 - c1, 2.0 * (0.25 + mueff + 1.0 / mueff - 2.0) / ((n + 2.0) ** 2 + mueff))
        damps = 1.0 + 2.0 * max(0.0, math.sqrt((mueff - 1.0) / (n + 1.0)) - 1.0) + cs
        chi_n = math.sqrt(n) * (1.0 - 1.0 / (4.0 * n) + 1.0 / (21.0 * n * n))
        return cls(n, lam, mu, w, mueff, cc, cs, c1, cmu, damps, chi_n)


def cma_step(state: CovarianceState, par: CmaParameters, y_sel: np.ndarray,
             generation: int) -> CovarianceState:
    """One CMA-ES update of ``(C, sigma, p_c, p_s)`` from the selected steps.

    Parameters
    ----------
    state
        The distribution the steps were drawn from.
    par
        :class:`CmaParameters`.
    y_sel
        ``(mu, n)`` the selected steps in units of sigma, ``(x_i - m) / sigma``, best
        first (the mean moves by ``sigma sum_i w_i y_i``, done by the caller).
    generation
        Number of updates before this one (0 for the first), for ``h_sigma``.
    """
    w = par.weights
    y_w = w @ y_sel
    B, ev = eigen_factor(state.C)
    with np.errstate(divide="ignore"):
        inv_d = np.where(ev > 0, 1.0 / np.sqrt(np.where(ev > 0, ev, 1.0)), 0.0)
    c_inv_sqrt_y = B @ (inv_d * (B.T @ y_w))
    cs, cc, c1, cmu = par.cs, par.cc, par.c1, par.cmu
    p_s = (1.0 - cs) * state.p_s + math.sqrt(cs * (2.0 - cs) * par.mueff) * c_inv_sqrt_y
    ps_norm = float(np.linalg.norm(p_s))
    h_sig = ps_norm / math.sqrt(1.0 - (1.0 - cs) ** (2 * (generation + 1))) < \
        (1.4 + 2.0 / (par.n + 1.0)) * par.chi_n
    p_c = (1.0 - cc) * state.p_c
    if h_sig:
        p_c = p_c + math.sqrt(cc * (2.0 - cc) * par.mueff) * y_w
    delta_h = (0.0 if h_sig else 1.0) * cc * (2.0 - cc)
    rank_mu = (y_sel * w[:, None]).T @ y_sel
    C = (1.0 + c1 * delta_h - c1 - cmu) * state.C + c1 * np.outer(p_c, p_c) + cmu * rank_mu
    C = 0.5 * (C + C.T)
    sigma = state.sigma * math.exp((cs / par.damps) * (ps_norm / par.chi_n - 1.0))
    return CovarianceState(C, sigma, p_c, p_s)


class CmaEs:
    """A plain CMA-ES on :func:`cma_step` for black-box minimisation (ask/tell).

    The same arithmetic as the learner's ``update="cma-es"``, with its own seeded
    generator; used to check it against pycma (``tests/test_updaters_cma.py``).

    Parameters
    ----------
    mean
        ``(n,)`` initial mean.
    sigma
        Initial step size.
    lam
        Population size (default ``4 + floor(3 ln n)``).
    seed
        Seed of ``numpy.random.default_rng`` (the draws are ``standard_normal((lam, n))``
        per iteration).
    """

    def __init__(self, mean, sigma: float, lam: int | None = None, seed=None) -> None:
        self.mean = np.array(mean, dtype=float)
        n = self.mean.size
        lam = 4 + int(3 * math.log(n)) if lam is None else int(lam)
        self.par = CmaParameters.standard(n, lam)
        self.state = CovarianceState(np.eye(n), float(sigma), np.zeros(n), np.zeros(n))
        self.rng = np.random.default_rng(seed)
        self.generation = 0
        self._y: np.ndarray | None = None

    def ask(self) -> np.ndarray:
        """``(lam, n)`` candidates ``m + sigma B D z``."""
        B, ev = eigen_factor(self.state.C)
        z = self.rng.standard_normal((self.par.lam, self.par.n))
        self._y = z @ (B * np.sqrt(ev)).T
        return self.mean + self.state.sigma * self._y

    def tell(self, f) -> None:
        """Update from the costs ``(lam,)`` of the last :meth:`ask`."""
        if self._y is None:
            raise RuntimeError("tell() without ask()")
        order = rank_order(f)[: self.par.mu]
        y_sel = self._y[order]
        self.mean = self.mean + self.state.sigma * (self.par.weights @ y_sel)
        self.state = cma_step(self.state, self.par, y_sel, self.generation)
        self.generation += 1
        self._y = None
