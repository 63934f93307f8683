"""SEDS parameterization and objectives (Khansari-Zadeh & Billard 2011; Rey Sec. 4.2).

The decision vector of :func:`dsrl_drake.policies.seds.fit_seds`, its packing
(:class:`DecisionLayout`), the stability-by-construction map :func:`stable_A` and the
objectives with analytic gradients (:func:`seds_objective`).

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

Everything here works in standardized units (goal at the origin, scalar scales; see
:mod:`dsrl_drake.policies.seds`). Pure numpy.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "LOG2PI",
    "LOGDIAG_BOUNDS",
    "LOGIT_BOUNDS",
    "DecisionLayout",
    "cov_grad",
    "gauss_terms",
    "log_gauss",
    "logsumexp",
    "seds_objective",
    "stable_A",
]

#: ``log(2 pi)``.
LOG2PI = np.log(2.0 * np.pi)
#: Box bounds (standardized units) on log-diagonals of Cholesky factors and on prior
#: logits: Cholesky diagonals in [e^-8, 10] times the data scale, prior ratios up to e^60.
LOGDIAG_BOUNDS = (-8.0, float(np.log(10.0)))
LOGIT_BOUNDS = (-30.0, 30.0)


def logsumexp(a: np.ndarray, axis=None, keepdims: bool = False) -> np.ndarray:
    """Plain log-sum-exp (scipy's adds ~50 us of overhead per call, this runs per iteration)."""
    m = np.max(a, axis=axis, keepdims=True)
    m = np.where(np.isfinite(m), m, 0.0)
    out = np.log(np.sum(np.exp(a - m), axis=axis, keepdims=True)) + m
    return out if keepdims else np.squeeze(out, axis=axis)


# ---------------------------------------------------------------------- parameter packing
class DecisionLayout:
    """Slices of the flat decision vector (standardized units).

    Per component ``k``: the prior logit ``w``, the input mean ``m``, the
    log-diagonal Cholesky factor ``lx`` of ``Sigma_x``, ``M`` (lower triangular) and
    ``W`` (strictly upper) of :func:`stable_A`, and for the likelihood objective the
    log-diagonal Cholesky factor ``lc`` of ``Sigma_xdot|x``.
    """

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
        """``{w, m, Lx, M, W[, Lc]}`` (per-component arrays) of the decision vector ``p``."""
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
        """The lower triangles of ``L (K, d, d)``, flat (diagonal as logs if ``log_diag``)."""
        v = L[:, self.tril[0], self.tril[1]].copy()
        if log_diag:
            v[:, self.is_diag] = np.log(v[:, self.is_diag])
        return v.ravel()

    def pack(self, w, m, Lx, M, W, Lc=None) -> np.ndarray:
        """Inverse of :meth:`unpack`."""
        parts = [w, m.ravel(), self.pack_tri(Lx, True), self.pack_tri(M, False),
                 W[:, self.triu1[0], self.triu1[1]].ravel()]
        if self.likelihood:
            parts.append(self.pack_tri(Lc, True))
        return np.concatenate(parts)

    def grad_tri(self, GL: np.ndarray, L: np.ndarray, log_diag: bool) -> np.ndarray:
        """Gradient w.r.t. the packed triangle of ``L`` from the gradient ``GL`` w.r.t. ``L``."""
        g = GL[:, self.tril[0], self.tril[1]].copy()
        if log_diag:  # dL_ii / dlog L_ii = L_ii
            g[:, self.is_diag] *= L[:, self.tril[0], self.tril[1]][:, self.is_diag]
        return g.ravel()

    def bounds(self, m_lo: np.ndarray, m_hi: np.ndarray) -> list[tuple[float | None, float | None]]:
        """L-BFGS-B box bounds: logits, means in ``[m_lo, m_hi]``, Cholesky log-diagonals."""
        b: list[tuple[float | None, float | None]] = [(None, None)] * self.size
        s = self.slices
        for i in range(s["w"].start, s["w"].stop):
            b[i] = LOGIT_BOUNDS
        lo, hi = np.tile(m_lo, self.k), np.tile(m_hi, self.k)
        for j, i in enumerate(range(s["m"].start, s["m"].stop)):
            b[i] = (float(lo[j]), float(hi[j]))
        names = ["lx", "lc"] if self.likelihood else ["lx"]
        diag_pos = np.nonzero(np.tile(self.is_diag, self.k))[0]
        for name in names:
            for i in s[name].start + diag_pos:
                b[int(i)] = LOGDIAG_BOUNDS
        return b


def stable_A(M: np.ndarray, W: np.ndarray, c: float) -> np.ndarray:
    """``A_k = -(M_k M_k^T + c I) + (W_k - W_k^T)``: ``max eig sym(A_k) <= -c`` by construction
    (second SEDS condition with margin ``c``), for ``M, W (K, d, d)``."""
    d = M.shape[-1]
    return -(M @ np.swapaxes(M, -1, -2) + c * np.eye(d)) + (W - np.swapaxes(W, -1, -2))


# ----------------------------------------------------------------------- objective
def log_gauss(u: np.ndarray, cov: np.ndarray) -> np.ndarray:
    """log N(u; 0, cov_k) for ``u (..., K, d)``, ``cov (K, d, d)``."""
    d = cov.shape[-1]
    chol = np.linalg.cholesky(cov)
    inv = np.linalg.inv(cov)
    quad = np.einsum("...ki,kij,...kj->...k", u, inv, u)
    logdet = 2.0 * np.sum(np.log(np.diagonal(chol, axis1=-2, axis2=-1)), axis=-1)
    return -0.5 * (d * LOG2PI + logdet + quad)


def gauss_terms(u: np.ndarray, cov: np.ndarray):
    """Log-density and its ingredients for ``u (N, K, d)``: (logN (N,K), inv (K,d,d), w)."""
    d = cov.shape[-1]
    chol = np.linalg.cholesky(cov)
    inv = np.linalg.inv(cov)
    w = np.einsum("kij,nkj->nki", inv, u)  # cov^-1 u
    quad = np.einsum("nki,nki->nk", u, w)
    logdet = 2.0 * np.sum(np.log(np.diagonal(chol, axis1=-2, axis2=-1)), axis=-1)
    return -0.5 * (d * LOG2PI + logdet + quad), inv, w


def cov_grad(g: np.ndarray, inv: np.ndarray, w: np.ndarray) -> np.ndarray:
    """sum_t g_tk dlogN_tk/dSigma_k = 1/2 (sum_t g w w^T - (sum_t g) Sigma^-1), (K,d,d)."""
    return 0.5 * (np.einsum("nk,nki,nkj->kij", g, w, w) - g.sum(0)[:, None, None] * inv)


def seds_objective(p: np.ndarray, lay: DecisionLayout, X: np.ndarray, V: np.ndarray, c: float,
                   reg: float, objective: str, want_grad: bool = True):
    """Objective (and its gradient w.r.t. ``p``) in standardized coordinates, goal at 0.

    ``objective`` is ``"mse"`` (``1/(2T) sum ||xdot_hat - xdot||^2``) or
    ``"likelihood"`` (negative mean log-density of ``(x, xdot)``); ``c`` the margin of
    :func:`stable_A`, ``reg`` the covariance regularization. Returns ``(value,
    gradient)``, or the value only if not ``want_grad``.
    """
    n, d = X.shape
    q = lay.unpack(p)
    w, m, Lx, M, Wm = q["w"], q["m"], q["Lx"], q["M"], q["W"]
    eye = np.eye(d)
    A = stable_A(M, Wm, c)
    Sx = Lx @ np.swapaxes(Lx, -1, -2) + reg * eye
    log_pi = w - logsumexp(w)
    ux = X[:, None, :] - m[None]  # (N,K,d)
    lnx, inv_x, wx = gauss_terms(ux, Sx)
    ell = log_pi + lnx  # (N,K)
    Y = np.einsum("kij,nj->nki", A, X)  # A_k x_t

    if objective == "mse":
        h = np.exp(ell - logsumexp(ell, axis=1, keepdims=True))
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
        lnc, inv_c, wc = gauss_terms(uv, Sc)
        r = ell + lnc
        lse = logsumexp(r, axis=1)
        val = -np.mean(lse)
        if not want_grad:
            return val
        gamma = np.exp(r - lse[:, None])
        G_ell = -gamma / n
        # dlogN(v; A x, Sc)/dA = Sc^-1 (v - A x) x^T
        GA = np.einsum("nk,nki,nj->kij", G_ell, wc, X)
        GSc = cov_grad(G_ell, inv_c, wc)
        grad_c = lay.grad_tri(2.0 * GSc @ q["Lc"], q["Lc"], True)

    # back-propagate into priors, means and input covariances through ell
    g_w = G_ell.sum(0) - np.exp(log_pi) * G_ell.sum()
    g_m = np.einsum("nk,nki->ki", G_ell, wx)
    GSx = cov_grad(G_ell, inv_x, wx)
    g_lx = lay.grad_tri(2.0 * GSx @ Lx, Lx, True)
    # A = -(M M^T + c I) + (W - W^T)
    g_M = lay.grad_tri(-(GA + np.swapaxes(GA, -1, -2)) @ M, M, False)
    g_W = (GA - np.swapaxes(GA, -1, -2))[:, lay.triu1[0], lay.triu1[1]].ravel()
    parts = [g_w, g_m.ravel(), g_lx, g_M, g_W]
    if grad_c is not None:
        parts.append(grad_c)
    return val, np.concatenate(parts)
