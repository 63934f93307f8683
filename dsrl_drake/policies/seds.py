"""SEDS: Stable Estimator of Dynamical Systems (Khansari-Zadeh & Billard, T-RO 27(5), 2011).

The model is a Gaussian mixture regression (GMR) whose components are linear systems
converging to the goal ``x*``::

    xdot = sum_k h_k(x) A_k (x - x*),    h_k(x) = pi_k N(x; mu_x^k, Sigma_x^k) / sum_i (...)

i.e. a joint GMM on ``(x, xdot)`` whose blocks satisfy ``mu_xdot^k = A_k (mu_x^k - x*)`` and
``Sigma_xdot,x^k = A_k Sigma_x^k``, so that Rey et al. Eq. (2) gives back ``A_k`` and
``b_k = -A_k x*`` (first SEDS condition, Rey Sec. 4.2). The second condition,
``A_k + A_k^T`` negative definite, makes ``V(x) = ||x - x*||^2`` a Lyapunov function of the
continuous-time system (global asymptotic stability at ``x*``).

Parameterization (our choice, differs from the paper)
------------------------------------------------------
The original SEDS optimizes ``A_k`` directly under nonlinear constraints on the eigenvalues
of ``A_k + A_k^T``. Here the constraint holds *by construction*::

    A_k = -(M_k M_k^T + c I) + (W_k - W_k^T),   M_k lower triangular, W_k strictly upper,

so ``sym(A_k) = -(M_k M_k^T + c I) <= -c I`` (``c`` the margin) and every ``A_k`` with
``max eig sym(A_k) <= -c`` is reachable (Cholesky of the PSD part plus any skew part). The
problem is then unconstrained apart from simple box bounds and is solved with L-BFGS-B with
analytic gradients (checked against finite differences in the tests). The box bounds keep the
log-parameters in a safe numeric range and the component centres within the data's bounding
box enlarged by 50 % per side: without them the MSE objective (which sees the mixture only
through the responsibilities on the data) tends to push small, stiff components far outside
the data, which is harmless on the data but gives a stiff, badly integrable field elsewhere.

The other decision variables are the priors (softmax of logits), the input means ``mu_x^k``
and Cholesky factors of ``Sigma_x^k`` (log-diagonal, plus ``reg_covar * I``); for the
likelihood objective also a Cholesky factor of the conditional velocity covariance
``Sigma_xdot|x^k``, so the joint covariance is ``[[Sx, Sx A^T], [A Sx, A Sx A^T + Sc]]``
and the joint density factorizes as ``N(x; mu_x, Sx) N(xdot; A (x - x*), Sc)``.

Objectives: ``"mse"`` = ``1/(2T) sum_t ||xdot_hat(x_t) - xdot_t||^2``; ``"likelihood"`` = the
negative mean log-likelihood of the pairs ``(x_t, xdot_t)`` under the joint GMM.

Preprocessing (as SEDS): the goal is moved to the origin and a sample ``(x*, 0)`` is appended
per demonstration. The optimizer works on data standardized by *scalar* scales ``s_x`` (RMS of
``x - x*`` per coordinate) and ``s_v`` (RMS velocity per coordinate); a scalar (isotropic)
scaling is used on purpose: it maps ``A -> A s_x / s_v`` and therefore preserves the negative
definiteness of ``sym(A)`` exactly (a per-axis scaling would not). Results are mapped back to
the original units.

Pure numpy/scipy; scikit-learn only for the EM initialization.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import minimize

from dsrl_drake.core.checks import as_float_array, as_generator, check_int, check_positive

__all__ = [
    "OBJECTIVES",
    "SedsResult",
    "check_seds_conditions",
    "fit_seds",
    "fit_seds_demos",
    "gmm_to_seds_A",
    "sym_max_eigenvalues",
]

#: Objectives accepted by :func:`fit_seds`.
OBJECTIVES: tuple[str, ...] = ("mse", "likelihood")

_LOG2PI = np.log(2.0 * np.pi)
# Box bounds (standardized units) on log-diagonals of Cholesky factors and on prior logits:
# Cholesky diagonals in [e^-8, 10] times the data scale, prior ratios up to e^60. Means are
# kept in the data's bounding box enlarged by _MEAN_BOX on each side (see fit_seds).
_LOGDIAG_BOUNDS = (-8.0, float(np.log(10.0)))
_LOGIT_BOUNDS = (-30.0, 30.0)
_MEAN_BOX = 0.5
# The feasible initialization clips sym(A_k)'s eigenvalues to <= -(c + _INIT_CLIP)
# (standardized units): strictly inside, since at the boundary (M_k singular) the gradient
# with respect to M_k vanishes in the singular directions.
_INIT_CLIP = 1e-2


def _logsumexp(a: np.ndarray, axis=None, keepdims: bool = False) -> np.ndarray:
    """Plain log-sum-exp (scipy's adds ~50 us of overhead per call, this runs per iteration)."""
    m = np.max(a, axis=axis, keepdims=True)
    m = np.where(np.isfinite(m), m, 0.0)
    out = np.log(np.sum(np.exp(a - m), axis=axis, keepdims=True)) + m
    return out if keepdims else np.squeeze(out, axis=axis)


# --------------------------------------------------------------------------- conditions
def sym_max_eigenvalues(A) -> np.ndarray:
    """Largest eigenvalue of the symmetric part ``(A + A^T) / 2`` of each matrix.

    Parameters
    ----------
    A : array, shape (..., d, d)
        Square matrices (e.g. the velocity block ``A[:, :d, :d]`` of a GMR policy).

    Returns
    -------
    array, shape (...)
        ``max eig((A + A^T)/2)``; negative means the second SEDS condition holds.
    """
    A = as_float_array("A", A, min_ndim=2)
    if A.shape[-1] != A.shape[-2]:
        raise ValueError(f"A must be square in its last two dimensions, got shape {A.shape}")
    sym = 0.5 * (A + np.swapaxes(A, -1, -2))
    return np.linalg.eigvalsh(sym)[..., -1]


def check_seds_conditions(A, b, goal=None, margin: float = 0.0, *, atol: float = 1e-8) -> bool:
    """Whether ``(A_k, b_k)`` satisfy both SEDS conditions (Rey Sec. 4.2).

    1. ``b_k = -A_k x*`` (to ``atol`` relative to ``max(1, |A_k| |x*|)``);
    2. ``max eig sym(A_k) < -margin``.

    Parameters
    ----------
    A : array, shape (..., d, d)
    b : array, shape (..., d)
    goal : array, shape (d,), optional
        ``x*``; default the origin (goal-centred frame, as GMR policies use).
    margin : float
        Required distance of the symmetric parts' eigenvalues below zero.
    atol : float
        Tolerance of condition 1.

    Returns
    -------
    bool
        True if every kernel satisfies both conditions.
    """
    A = as_float_array("A", A, min_ndim=2)
    d = A.shape[-1]
    b = as_float_array("b", b, shape=(d,))
    if b.shape != A.shape[:-1]:
        raise ValueError(f"b must have shape {A.shape[:-1]} to match A {A.shape}, got {b.shape}")
    goal = np.zeros(d) if goal is None else as_float_array("goal", goal, ndim=1, shape=(d,))
    margin = check_positive("margin", margin, allow_zero=True)
    atol = check_positive("atol", atol, allow_zero=True)
    lam = sym_max_eigenvalues(A)
    expected = -A @ goal
    scale = np.maximum(1.0, np.linalg.norm(A, axis=(-2, -1)) * np.linalg.norm(goal))
    cond1 = np.all(np.linalg.norm(b - expected, axis=-1) <= atol * scale)
    return bool(cond1 and np.all(lam < -margin))


def gmm_to_seds_A(means, covariances, n_in: int):
    """``A_k = Sigma_xdot,x Sigma_x^-1`` and ``b_k = mu_xdot - A_k mu_x`` (Rey Eq. (2)).

    Parameters
    ----------
    means : array, shape (K, D)
    covariances : array, shape (K, D, D)
    n_in : int
        Number of input dimensions (the first ``n_in`` of ``D``).

    Returns
    -------
    A : array, shape (K, D - n_in, n_in)
    b : array, shape (K, D - n_in)
    """
    means = as_float_array("means", means, ndim=2)
    k, dd = means.shape
    covariances = as_float_array("covariances", covariances, ndim=3, shape=(k, dd, dd))
    n_in = check_int("n_in", n_in, minimum=1)
    if n_in >= dd:
        raise ValueError(f"n_in must be smaller than the GMM dimension {dd}, got {n_in}")
    sx = covariances[:, :n_in, :n_in]
    syx = covariances[:, n_in:, :n_in]
    A = np.linalg.solve(sx, np.swapaxes(syx, -1, -2)).swapaxes(-1, -2)  # Sx symmetric
    b = means[:, n_in:] - np.einsum("kij,kj->ki", A, means[:, :n_in])
    return A, b


# ------------------------------------------------------------------------------ result
@dataclass(frozen=True)
class SedsResult:
    """A fitted SEDS model: a joint GMM on ``(x, xdot)`` satisfying the SEDS block relations.

    Attributes
    ----------
    priors : array, shape (K,)
    means : array, shape (K, 2d)
        ``[mu_x^k, mu_xdot^k]`` in the original (not goal-centred) frame and units, with
        ``mu_xdot^k = A_k (mu_x^k - x*)``.
    covariances : array, shape (K, 2d, 2d)
        ``[[Sx, Sx A^T], [A Sx, A Sx A^T + Sc]]``. For the ``"mse"`` objective ``Sc`` (which the
        MSE does not determine) is the responsibility-weighted residual covariance.
    A : array, shape (K, d, d)
        ``max eig sym(A_k) <= -margin`` by construction.
    goal : array, shape (d,)
    objective : str
        ``"mse"`` or ``"likelihood"``.
    objective_value : float
        Final objective in the original units (MSE: ``1/(2T) sum ||e||^2``; likelihood: mean
        negative log-density), on the preprocessed data (including the appended goal samples).
    initial_value : float
        The same objective at the (feasible) initialization.
    n_iter : int
        L-BFGS-B iterations (of the best restart).
    fit_time : float
        Wall-clock seconds (EM initialization included).
    converged : bool
        The optimizer's success flag (a tolerance was met before ``max_iter``).
    message : str
        The optimizer's message.
    margin : float
        Margin used, in the units of ``A`` (1 / time).
    """

    priors: np.ndarray
    means: np.ndarray
    covariances: np.ndarray
    A: np.ndarray
    goal: np.ndarray
    objective: str
    objective_value: float
    initial_value: float
    n_iter: int
    fit_time: float
    converged: bool
    message: str = ""
    margin: float = 0.0
    info: dict = field(default_factory=dict, compare=False)
    """Diagnostics: the scales ``scale_x``, ``scale_v``, ``n_samples``, ``n_fev`` and the final
    objective of every restart (``restart_values``)."""

    @property
    def n_components(self) -> int:
        return self.priors.shape[0]

    @property
    def dim(self) -> int:
        return self.A.shape[-1]

    @property
    def b(self) -> np.ndarray:
        """``b_k = -A_k x*``, shape (K, d)."""
        return -self.A @ self.goal

    def responsibilities(self, x) -> np.ndarray:
        """``h_k(x)``, shape (..., K), for positions ``x (..., d)`` in the original frame."""
        d = self.dim
        x = as_float_array("x", x, shape=(d,))
        ll = _log_gauss(x[..., None, :] - self.means[:, :d], self.covariances[:, :d, :d])
        ll = ll + np.log(self.priors)
        return np.exp(ll - _logsumexp(ll, axis=-1, keepdims=True))

    def velocity(self, x) -> np.ndarray:
        """GMR velocity ``sum_k h_k(x) A_k (x - x*)``, shape (..., d)."""
        x = as_float_array("x", x, shape=(self.dim,))
        h = self.responsibilities(x)
        y = np.einsum("kij,...j->...ki", self.A, x - self.goal)
        return np.einsum("...k,...ki->...i", h, y)

    __call__ = velocity

    def to_policy(self, **kwargs):
        """This model as a :class:`dsrl_drake.policies.gmr.GmrPolicy` (goal-centred inputs).

        The position block of the means is shifted by ``-goal``; the policy's ``A0`` equals
        :attr:`A` and its ``b0`` is zero. ``kwargs`` go to ``GmrPolicy`` (e.g.
        ``parameterization``).
        """
        from dsrl_drake.policies.gmr import GmrPolicy

        means = self.means.copy()
        means[:, : self.dim] -= self.goal
        return GmrPolicy(self.priors, means, self.covariances, n_in=self.dim, goal=self.goal,
                         **kwargs)


# ---------------------------------------------------------------------- parameter packing
class _Layout:
    """Slices of the flat decision vector (standardized units)."""

    def __init__(self, k: int, d: int, likelihood: bool):
        self.k, self.d, self.likelihood = k, d, likelihood
        self.tril = np.tril_indices(d)
        self.triu1 = np.triu_indices(d, 1)
        self.is_diag = self.tril[0] == self.tril[1]
        nt, ns = len(self.tril[0]), len(self.triu1[0])
        sizes = [("w", k), ("m", k * d), ("lx", k * nt), ("M", k * nt), ("W", k * ns)]
        if likelihood:
            sizes.append(("lc", k * nt))
        self.slices, start = {}, 0
        for name, n in sizes:
            self.slices[name] = slice(start, start + n)
            start += n
        self.size = start
        self.nt, self.ns = nt, ns

    def _tri(self, flat: np.ndarray, log_diag: bool) -> np.ndarray:
        k, d = self.k, self.d
        v = flat.reshape(k, self.nt)
        L = np.zeros((k, d, d))
        vals = np.where(self.is_diag, np.exp(v), v) if log_diag else v
        L[:, self.tril[0], self.tril[1]] = vals
        return L

    def unpack(self, p: np.ndarray) -> dict:
        k, d, s = self.k, self.d, self.slices
        out = {
            "w": p[s["w"]],
            "m": p[s["m"]].reshape(k, d),
            "Lx": self._tri(p[s["lx"]], True),
            "M": self._tri(p[s["M"]], False),
        }
        W = np.zeros((k, d, d))
        W[:, self.triu1[0], self.triu1[1]] = p[s["W"]].reshape(k, self.ns)
        out["W"] = W
        if self.likelihood:
            out["Lc"] = self._tri(p[s["lc"]], True)
        return out

    def pack_tri(self, L: np.ndarray, log_diag: bool) -> np.ndarray:
        v = L[:, self.tril[0], self.tril[1]].copy()
        if log_diag:
            v[:, self.is_diag] = np.log(v[:, self.is_diag])
        return v.ravel()

    def pack(self, w, m, Lx, M, W, Lc=None) -> np.ndarray:
        parts = [w, m.ravel(), self.pack_tri(Lx, True), self.pack_tri(M, False),
                 W[:, self.triu1[0], self.triu1[1]].ravel()]
        if self.likelihood:
            parts.append(self.pack_tri(Lc, True))
        return np.concatenate(parts)

    def grad_tri(self, GL: np.ndarray, L: np.ndarray, log_diag: bool) -> np.ndarray:
        g = GL[:, self.tril[0], self.tril[1]].copy()
        if log_diag:  # dL_ii / dlog L_ii = L_ii
            g[:, self.is_diag] *= L[:, self.tril[0], self.tril[1]][:, self.is_diag]
        return g.ravel()

    def bounds(self, m_lo: np.ndarray, m_hi: np.ndarray) -> list[tuple[float | None, float | None]]:
        b: list[tuple[float | None, float | None]] = [(None, None)] * self.size
        s = self.slices
        for i in range(s["w"].start, s["w"].stop):
            b[i] = _LOGIT_BOUNDS
        lo, hi = np.tile(m_lo, self.k), np.tile(m_hi, self.k)
        for j, i in enumerate(range(s["m"].start, s["m"].stop)):
            b[i] = (float(lo[j]), float(hi[j]))
        names = ["lx", "lc"] if self.likelihood else ["lx"]
        diag_pos = np.nonzero(np.tile(self.is_diag, self.k))[0]
        for name in names:
            for i in s[name].start + diag_pos:
                b[int(i)] = _LOGDIAG_BOUNDS
        return b


def _A_from(M: np.ndarray, W: np.ndarray, c: float) -> np.ndarray:
    d = M.shape[-1]
    return -(M @ np.swapaxes(M, -1, -2) + c * np.eye(d)) + (W - np.swapaxes(W, -1, -2))


# ----------------------------------------------------------------------- objective
def _log_gauss(u: np.ndarray, cov: np.ndarray) -> np.ndarray:
    """log N(u; 0, cov_k) for ``u (..., K, d)``, ``cov (K, d, d)``."""
    d = cov.shape[-1]
    chol = np.linalg.cholesky(cov)
    inv = np.linalg.inv(cov)
    quad = np.einsum("...ki,kij,...kj->...k", u, inv, u)
    logdet = 2.0 * np.sum(np.log(np.diagonal(chol, axis1=-2, axis2=-1)), axis=-1)
    return -0.5 * (d * _LOG2PI + logdet + quad)


def _gauss_terms(u: np.ndarray, cov: np.ndarray):
    """Log-density and its ingredients for ``u (N, K, d)``: (logN (N,K), inv (K,d,d), w)."""
    d = cov.shape[-1]
    chol = np.linalg.cholesky(cov)
    inv = np.linalg.inv(cov)
    w = np.einsum("kij,nkj->nki", inv, u)  # cov^-1 u
    quad = np.einsum("nki,nki->nk", u, w)
    logdet = 2.0 * np.sum(np.log(np.diagonal(chol, axis1=-2, axis2=-1)), axis=-1)
    return -0.5 * (d * _LOG2PI + logdet + quad), inv, w


def _cov_grad(g: np.ndarray, inv: np.ndarray, w: np.ndarray) -> np.ndarray:
    """sum_t g_tk dlogN_tk/dSigma_k = 1/2 (sum_t g w w^T - (sum_t g) Sigma^-1), (K,d,d)."""
    return 0.5 * (np.einsum("nk,nki,nkj->kij", g, w, w) - g.sum(0)[:, None, None] * inv)


def _objective(p: np.ndarray, lay: _Layout, X: np.ndarray, V: np.ndarray, c: float,
               reg: float, objective: str, want_grad: bool = True):
    """Objective and gradient in standardized coordinates (goal at the origin)."""
    n, d = X.shape
    q = lay.unpack(p)
    w, m, Lx, M, Wm = q["w"], q["m"], q["Lx"], q["M"], q["W"]
    eye = np.eye(d)
    A = _A_from(M, Wm, c)
    Sx = Lx @ np.swapaxes(Lx, -1, -2) + reg * eye
    log_pi = w - _logsumexp(w)
    ux = X[:, None, :] - m[None]  # (N,K,d)
    lnx, inv_x, wx = _gauss_terms(ux, Sx)
    ell = log_pi + lnx  # (N,K)
    Y = np.einsum("kij,nj->nki", A, X)  # A_k x_t

    if objective == "mse":
        h = np.exp(ell - _logsumexp(ell, axis=1, keepdims=True))
        f = np.einsum("nk,nki->ni", h, Y)
        e = f - V
        val = 0.5 * np.sum(e * e) / n
        if not want_grad:
            return val
        GA = np.einsum("nk,ni,nj->kij", h, e, X) / n
        G_ell = h * np.einsum("ni,nki->nk", e, Y - f[:, None, :]) / n
        grad_c = None
    else:
        Sc = q["Lc"] @ np.swapaxes(q["Lc"], -1, -2) + reg * eye
        uv = V[:, None, :] - Y
        lnc, inv_c, wc = _gauss_terms(uv, Sc)
        r = ell + lnc
        lse = _logsumexp(r, axis=1)
        val = -np.mean(lse)
        if not want_grad:
            return val
        gamma = np.exp(r - lse[:, None])
        G_ell = -gamma / n
        # dlogN(v; A x, Sc)/dA = Sc^-1 (v - A x) x^T
        GA = np.einsum("nk,nki,nj->kij", G_ell, wc, X)
        GSc = _cov_grad(G_ell, inv_c, wc)
        grad_c = lay.grad_tri(2.0 * GSc @ q["Lc"], q["Lc"], True)

    # back-propagate into priors, means and input covariances through ell
    g_w = G_ell.sum(0) - np.exp(log_pi) * G_ell.sum()
    g_m = np.einsum("nk,nki->ki", G_ell, wx)
    GSx = _cov_grad(G_ell, inv_x, wx)
    g_lx = lay.grad_tri(2.0 * GSx @ Lx, Lx, True)
    # A = -(M M^T + c I) + (W - W^T)
    g_M = lay.grad_tri(-(GA + np.swapaxes(GA, -1, -2)) @ M, M, False)
    g_W = (GA - np.swapaxes(GA, -1, -2))[:, lay.triu1[0], lay.triu1[1]].ravel()
    parts = [g_w, g_m.ravel(), g_lx, g_M, g_W]
    if grad_c is not None:
        parts.append(grad_c)
    return val, np.concatenate(parts)


# -------------------------------------------------------------------------- helpers
def _residual_cov(X, V, A, m, Sx, log_pi, reg):
    """Responsibility-weighted covariance of ``v - A_k x`` per component, (K,d,d)."""
    d = X.shape[1]
    ell = log_pi + _log_gauss(X[:, None, :] - m[None], Sx)
    h = np.exp(ell - _logsumexp(ell, axis=1, keepdims=True))
    R = V[:, None, :] - np.einsum("kij,nj->nki", A, X)
    wsum = h.sum(0)
    cov = np.einsum("nk,nki,nkj->kij", h, R, R) / np.maximum(wsum, 1e-12)[:, None, None]
    # components without support get an isotropic unit covariance (data are standardized)
    cov[wsum < 1e-8] = np.eye(d)
    return cov + reg * np.eye(d)


def _project_A(A: np.ndarray, c_clip: float) -> np.ndarray:
    """Clip the symmetric part's eigenvalues of each ``A_k`` to ``<= -c_clip``."""
    sym = 0.5 * (A + np.swapaxes(A, -1, -2))
    skew = A - sym
    lam, Q = np.linalg.eigh(sym)
    lam = np.minimum(lam, -c_clip)
    return np.einsum("kij,kj,klj->kil", Q, lam, Q) + skew


def _init_params(X, V, k, lay, c, reg, rng, init, sx, sv, goal, bounds):
    """Feasible initial decision vector from EM (or a given joint GMM)."""
    d = X.shape[1]
    if init is None:
        from sklearn.mixture import GaussianMixture

        gm = GaussianMixture(n_components=k, covariance_type="full", reg_covar=reg,
                             random_state=int(rng.integers(2**31 - 1)), n_init=1,
                             max_iter=200)
        gm.fit(np.hstack([X, V]))
        priors, means, covs = gm.weights_, gm.means_, gm.covariances_
    else:
        priors, means, covs = _as_gmm(init, k, d)
        # to standardized units
        scale = np.concatenate([np.full(d, sx), np.full(d, sv)])
        means = (means - np.concatenate([goal, np.zeros(d)])) / scale
        covs = covs / np.outer(scale, scale)
    A0, _ = gmm_to_seds_A(means, covs, d)
    # a given init is only nudged inside (warm starts keep their value); EM's is moved further
    A0 = _project_A(A0, c + (_INIT_CLIP if init is None else 1e-6))
    M0 = _lower_factor(-(0.5 * (A0 + np.swapaxes(A0, -1, -2)) + c * np.eye(d)))
    W0 = np.triu(0.5 * (A0 - np.swapaxes(A0, -1, -2)), 1)
    m0 = means[:, :d]
    Sx0 = covs[:, :d, :d]
    Lx0 = _chol_minus_reg(Sx0, reg)  # the model adds reg back
    log_pi = np.log(np.clip(priors, 1e-12, None))
    w0 = np.clip(log_pi - log_pi.max(), *_LOGIT_BOUNDS)
    Lc0 = None
    if lay.likelihood:
        Sx_full = Lx0 @ np.swapaxes(Lx0, -1, -2) + reg * np.eye(d)
        Sc0 = _residual_cov(X, V, A0, m0, Sx_full, w0 - _logsumexp(w0), reg)
        Lc0 = _chol_minus_reg(Sc0, reg)
    p0 = lay.pack(w0, m0, Lx0, M0, W0, Lc0)
    lo = np.array([b[0] if b[0] is not None else -np.inf for b in bounds])
    hi = np.array([b[1] if b[1] is not None else np.inf for b in bounds])
    return np.clip(p0, lo, hi)


def _lower_factor(P: np.ndarray) -> np.ndarray:
    """Lower-triangular ``M_k`` with ``M_k M_k^T = P_k`` for PSD (possibly singular) ``P_k``."""
    lam, Q = np.linalg.eigh(0.5 * (P + np.swapaxes(P, -1, -2)))
    B = Q * np.sqrt(np.maximum(lam, 0.0))[:, None, :]
    R = np.linalg.qr(np.swapaxes(B, -1, -2), mode="r")  # B^T = Q' R  =>  B B^T = R^T R
    return np.swapaxes(R, -1, -2)


def _chol_minus_reg(S: np.ndarray, reg: float) -> np.ndarray:
    """Cholesky factors of ``S_k - reg I`` with eigenvalues floored at ``0.01 reg``."""
    lam, Q = np.linalg.eigh(0.5 * (S + np.swapaxes(S, -1, -2)))
    lam = np.maximum(lam - reg, 0.01 * reg)
    return np.linalg.cholesky(np.einsum("kij,kj,klj->kil", Q, lam, Q))


def _as_gmm(init, k: int, d: int):
    if isinstance(init, tuple) and len(init) == 3:
        priors, means, covs = init
    elif all(hasattr(init, a) for a in ("priors", "means", "covariances")):
        priors, means, covs = init.priors, init.means, init.covariances
    else:
        raise TypeError("init must be None, a (priors, means, covariances) tuple or an object "
                        f"with those attributes (e.g. SedsResult), got {type(init).__name__}")
    priors = as_float_array("init priors", priors, ndim=1, shape=(k,))
    means = as_float_array("init means", means, ndim=2, shape=(k, 2 * d))
    covs = as_float_array("init covariances", covs, ndim=3, shape=(k, 2 * d, 2 * d))
    if np.any(priors <= 0):
        raise ValueError("init priors must be positive")
    try:
        np.linalg.cholesky(covs[:, :d, :d])
    except np.linalg.LinAlgError as exc:
        raise ValueError("init covariances must have positive definite position blocks") from exc
    return priors / priors.sum(), means, covs


def _preprocess(x, xdot, goal, append_goal):
    """Validate, flatten, and append ``(goal, 0)`` samples; returns (X, V, goal, n_demos)."""
    x = as_float_array("x", x, ndim=(2, 3))
    xdot = as_float_array("xdot", xdot, ndim=(2, 3))
    if xdot.shape != x.shape:
        raise ValueError(f"xdot shape {xdot.shape} must match x shape {x.shape}")
    d = x.shape[-1]
    if d < 1:
        raise ValueError("x must have at least one coordinate (last dimension >= 1)")
    if goal is None:
        goal = x[:, -1, :].mean(axis=0) if x.ndim == 3 else np.zeros(d)
    else:
        goal = as_float_array("goal", goal, ndim=1, shape=(d,))
    n_demos = x.shape[0] if x.ndim == 3 else 1
    X = x.reshape(-1, d)
    V = xdot.reshape(-1, d)
    if append_goal:
        X = np.vstack([X, np.repeat(goal[None], n_demos, axis=0)])
        V = np.vstack([V, np.zeros((n_demos, d))])
    return X, V, goal


# ----------------------------------------------------------------------------- fitting
def fit_seds(
    x,
    xdot,
    n_components: int,
    *,
    objective: str = "mse",
    seed,
    goal=None,
    max_iter: int = 2000,
    margin: float = 0.05,
    init=None,
    reg_covar: float = 1e-6,
    tol: float = 1e-10,
    append_goal: bool = True,
    n_init: int = 1,
) -> SedsResult:
    """Fit a SEDS model (a stable GMR) to position/velocity samples.

    Parameters
    ----------
    x, xdot : array, shape (N, d) or (n_demos, n_samples, d)
        Positions and velocities. With 3-D input the goal defaults to the mean final position
        and one ``(goal, 0)`` sample is appended per demo; with 2-D input the goal defaults to
        the origin (goal-centred data, as LASA) and one such sample is appended.
    n_components : int
        Number of Gaussians ``K`` (at most the number of samples).
    objective : {"mse", "likelihood"}
        Velocity mean squared error ``1/(2T) sum ||xdot_hat - xdot||^2`` or the negative mean
        log-likelihood of ``(x, xdot)`` under the joint GMM.
    seed : int, SeedSequence or Generator
        Seeds the EM initialization.
    goal : array, shape (d,), optional
        Attractor ``x*``.
    max_iter : int
        L-BFGS-B iteration limit.
    margin : float
        Stability margin ``c`` in the units of ``A`` (1 / time, independent of the length
        unit): the result has ``max eig sym(A_k) <= -c`` for every ``k``, so
        ``||x(t) - x*|| <= exp(-c t) ||x(0) - x*||`` for the continuous-time system. The
        default 0.05 /s suits demonstrations lasting seconds (LASA: ~2-5 s); larger margins
        converge faster far from the data but fit curved motions less closely.
    init : None, SedsResult or (priors, means, covariances), optional
        Joint GMM (original frame and units) to start from instead of EM; it is made feasible
        (``A_k`` from Rey Eq. (2), symmetric parts' eigenvalues clipped below ``-margin``).
    reg_covar : float
        Added to the diagonal of every covariance, in standardized units (as sklearn's).
    tol : float
        Relative objective tolerance (L-BFGS-B ``ftol``).
    append_goal : bool
        Append the zero-velocity goal samples (SEDS preprocessing).
    n_init : int
        Number of optimizations from independently seeded EM initializations; the best
        objective wins (both objectives are non-convex, with seed-dependent local optima).
        Must be 1 when ``init`` is given.

    Returns
    -------
    SedsResult
    """
    t_start = time.perf_counter()
    if not isinstance(objective, str) or objective not in OBJECTIVES:
        raise ValueError(f"objective must be one of {OBJECTIVES}, got {objective!r}")
    k = check_int("n_components", n_components, minimum=1)
    max_iter = check_int("max_iter", max_iter, minimum=1)
    margin = check_positive("margin", margin, allow_zero=True)
    reg_covar = check_positive("reg_covar", reg_covar)
    tol = check_positive("tol", tol)
    n_init = check_int("n_init", n_init, minimum=1)
    if init is not None and n_init != 1:
        raise ValueError(f"n_init must be 1 when init is given, got {n_init}")
    rng = as_generator(seed)
    X, V, goal = _preprocess(x, xdot, goal, bool(append_goal))
    n, d = X.shape
    if k > n:
        raise ValueError(f"n_components ({k}) exceeds the number of samples ({n})")

    # isotropic standardization: preserves negative definiteness of sym(A)
    Xc = X - goal
    sx = float(np.sqrt(np.mean(Xc**2)))
    sv = float(np.sqrt(np.mean(V**2)))
    if sx == 0 or sv == 0:
        raise ValueError("x and xdot must not be constant at the goal (zero spread)")
    Xs, Vs = Xc / sx, V / sv
    c = margin * sx / sv  # margin in standardized units

    lay = _Layout(k, d, objective == "likelihood")
    lo, hi = Xs.min(0), Xs.max(0)
    bounds = lay.bounds(lo - _MEAN_BOX * (hi - lo), hi + _MEAN_BOX * (hi - lo))
    args = (lay, Xs, Vs, c, reg_covar, objective)
    res, f0, values = None, np.inf, []
    for _ in range(n_init):  # restarts from independently seeded EM fits; keep the best
        p0 = _init_params(Xs, Vs, k, lay, c, reg_covar, rng, init, sx, sv, goal, bounds)
        f0_i = float(_objective(p0, *args, want_grad=False))
        res_i = minimize(_objective, p0, args=args, jac=True, method="L-BFGS-B",
                         bounds=bounds,
                         options={"maxiter": max_iter, "ftol": tol, "gtol": 1e-8, "maxcor": 20})
        values.append(float(res_i.fun))
        if res is None or res_i.fun < res.fun:
            res, f0 = res_i, f0_i
    p = res.x
    q = lay.unpack(p)
    eye = np.eye(d)
    As = _A_from(q["M"], q["W"], c)
    Sxs = q["Lx"] @ np.swapaxes(q["Lx"], -1, -2) + reg_covar * eye
    log_pi = q["w"] - _logsumexp(q["w"])
    if objective == "likelihood":
        Scs = q["Lc"] @ np.swapaxes(q["Lc"], -1, -2) + reg_covar * eye
    else:
        Scs = _residual_cov(Xs, Vs, As, q["m"], Sxs, log_pi, reg_covar)

    # back to the original frame and units
    A = As * (sv / sx)
    mu_x = goal + sx * q["m"]
    Sx = sx**2 * Sxs
    mu_v = np.einsum("kij,kj->ki", A, mu_x - goal)
    Svx = A @ Sx
    Sv = Svx @ np.swapaxes(A, -1, -2) + sv**2 * Scs
    covs = np.block([[Sx, np.swapaxes(Svx, -1, -2)], [Svx, Sv]])
    covs = 0.5 * (covs + np.swapaxes(covs, -1, -2))
    to_orig = (lambda v: v * sv**2) if objective == "mse" else (
        lambda v: v + d * np.log(sx * sv))
    return SedsResult(
        priors=np.exp(log_pi), means=np.hstack([mu_x, mu_v]), covariances=covs, A=A,
        goal=goal.copy(), objective=objective, objective_value=float(to_orig(res.fun)),
        initial_value=float(to_orig(f0)), n_iter=int(res.nit),
        fit_time=time.perf_counter() - t_start, converged=bool(res.success),
        message=str(res.message), margin=margin,
        info={"scale_x": sx, "scale_v": sv, "n_samples": n, "n_fev": int(res.nfev),
              "restart_values": [float(to_orig(v)) for v in values]})


def fit_seds_demos(demos, n_components: int, *, seed, objective: str = "mse", **kwargs):
    """Fit SEDS to :class:`dsrl_drake.demos.demonstrations.Demonstrations` and return a ``GmrPolicy``.

    The goal is ``demos.goal`` (mean final position); the policy's inputs are goal-centred
    (``x - x*``, see ``docs/CONTRACT.md``), so its GMM means are shifted by ``-goal`` in the
    position block and its kernels have ``b_k = 0`` (first SEDS condition in that frame).

    Parameters
    ----------
    demos : Demonstrations
    n_components : int
    seed : int, SeedSequence or Generator
    objective : {"mse", "likelihood"}
    **kwargs
        Passed to :func:`fit_seds` (``max_iter``, ``margin``, ``init``, ...).

    Returns
    -------
    GmrPolicy
        ``policy.A0`` equals the SEDS ``A_k`` and ``policy.b0`` is zero. To also keep the
        :class:`SedsResult` (objective, iterations, timing), call :func:`fit_seds` and
        :meth:`SedsResult.to_policy`.
    """
    from dsrl_drake.demos.demonstrations import Demonstrations

    if not isinstance(demos, Demonstrations):
        raise TypeError(f"demos must be a Demonstrations, got {type(demos).__name__}")
    if "goal" in kwargs:
        raise TypeError("fit_seds_demos uses demos.goal; pass goal to fit_seds instead")
    res = fit_seds(demos.positions, demos.velocities, n_components, objective=objective,
                   seed=seed, goal=demos.goal, **kwargs)
    return res.to_policy()
