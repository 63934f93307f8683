"""SEDS: Stable Estimator of Dynamical Systems (Khansari-Zadeh & Billard, T-RO 27(5), 2011).

The model is a Gaussian mixture regression (GMR) whose components are linear systems
converging to the goal ``x*``::

    xdot = sum_k h_k(x) A_k (x - x*),    h_k(x) = pi_k N(x; mu_x^k, Sigma_x^k) / sum_i (...)

i.e. a joint GMM on ``(x, xdot)`` whose blocks satisfy ``mu_xdot^k = A_k (mu_x^k - x*)`` and
``Sigma_xdot,x^k = A_k Sigma_x^k``, so that Rey et al. Eq. (2) gives back ``A_k`` and
``b_k = -A_k x*`` (first SEDS condition, Rey Sec. 4.2). The second condition,
``A_k + A_k^T`` negative definite, makes ``V(x) = ||x - x*||^2`` a Lyapunov function of the
continuous-time system (global asymptotic stability at ``x*``).

The parameterization (stability by construction), its packing and the objectives are in
:mod:`dsrl_drake.policies.seds_parameterization`.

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
from dsrl_drake.policies.seds_parameterization import (
    LOGIT_BOUNDS,
    DecisionLayout,
    log_gauss,
    logsumexp,
    seds_objective,
    stable_A,
)

__all__ = [
    "OBJECTIVES",
    "SedsResult",
    "check_seds_conditions",
    "fit_seds",
    "fit_seds_demos",
    "gmm_to_seds_A",
    "regress_outputs",
    "sym_max_eigenvalues",
]

#: Objectives accepted by :func:`fit_seds`.
OBJECTIVES: tuple[str, ...] = ("mse", "likelihood")

# Means are kept in the data's bounding box enlarged by _MEAN_BOX on each side (see fit_seds).
_MEAN_BOX = 0.5
# The feasible initialization clips sym(A_k)'s eigenvalues to <= -(c + _INIT_CLIP)
# (standardized units): strictly inside, since at the boundary (M_k singular) the gradient
# with respect to M_k vanishes in the singular directions.
_INIT_CLIP = 1e-2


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
        ll = log_gauss(x[..., None, :] - self.means[:, :d], self.covariances[:, :d, :d])
        ll = ll + np.log(self.priors)
        return np.exp(ll - logsumexp(ll, axis=-1, keepdims=True))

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


# -------------------------------------------------------------------------- helpers
def _residual_cov(X, V, A, m, Sx, log_pi, reg):
    """Responsibility-weighted covariance of ``v - A_k x`` per component, (K,d,d)."""
    d = X.shape[1]
    ell = log_pi + log_gauss(X[:, None, :] - m[None], Sx)
    h = np.exp(ell - logsumexp(ell, axis=1, keepdims=True))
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
    w0 = np.clip(log_pi - log_pi.max(), *LOGIT_BOUNDS)
    Lc0 = None
    if lay.likelihood:
        Sx_full = Lx0 @ np.swapaxes(Lx0, -1, -2) + reg * np.eye(d)
        Sc0 = _residual_cov(X, V, A0, m0, Sx_full, w0 - logsumexp(w0), reg)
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

    lay = DecisionLayout(k, d, objective == "likelihood")
    lo, hi = Xs.min(0), Xs.max(0)
    bounds = lay.bounds(lo - _MEAN_BOX * (hi - lo), hi + _MEAN_BOX * (hi - lo))
    args = (lay, Xs, Vs, c, reg_covar, objective)
    res, f0, values = None, np.inf, []
    for _ in range(n_init):  # restarts from independently seeded EM fits; keep the best
        p0 = _init_params(Xs, Vs, k, lay, c, reg_covar, rng, init, sx, sv, goal, bounds)
        f0_i = float(seds_objective(p0, *args, want_grad=False))
        res_i = minimize(seds_objective, p0, args=args, jac=True, method="L-BFGS-B",
                         bounds=bounds,
                         options={"maxiter": max_iter, "ftol": tol, "gtol": 1e-8, "maxcor": 20})
        values.append(float(res_i.fun))
        if res is None or res_i.fun < res.fun:
            res, f0 = res_i, f0_i
    p = res.x
    q = lay.unpack(p)
    eye = np.eye(d)
    As = stable_A(q["M"], q["W"], c)
    Sxs = q["Lx"] @ np.swapaxes(q["Lx"], -1, -2) + reg_covar * eye
    log_pi = q["w"] - logsumexp(q["w"])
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


def fit_seds_demos(demos, n_components: int, *, seed, objective: str = "mse",
                   n_in: int | None = None, extra_names=(), default_stiffness=None,
                   **kwargs):
    """Fit SEDS to :class:`~dsrl_drake.demos.demonstrations.Demonstrations`; a ``GmrPolicy``.

    The goal is ``demos.goal`` (mean final position); the policy's inputs are goal-centred
    (``x - x*``, see ``docs/CONTRACT.md``), so its GMM means are shifted by ``-goal`` in the
    position block and its kernels have ``b_k = 0`` (first SEDS condition in that frame).

    Parameters
    ----------
    demos : Demonstrations
    n_components : int
    seed : int, SeedSequence or Generator
    objective : {"mse", "likelihood"}
    n_in : int, optional
        Policy inputs (default: every position dimension). As in
        :meth:`~dsrl_drake.policies.gmr.GmrPolicy.fit`, the other position dimensions
        are integrated states whose rates become output blocks named ``extra_names``
        (e.g. the digging pitch -> ``"omega"``). SEDS is fitted on the first ``n_in``
        dimensions only (the stable field, Rey Sec. 3.2); the extra rates and the
        stiffness are regressed on its Gaussians (:func:`regress_outputs`), which the
        SEDS conditions do not concern.
    extra_names : sequence of str
    default_stiffness : float or array, optional
        A uniform stiffness output (s0) when the demonstrations carry none.
    **kwargs
        Passed to :func:`fit_seds` (``max_iter``, ``margin``, ``init``, ...).

    Returns
    -------
    GmrPolicy
        ``policy.A0`` equals the SEDS ``A_k`` in its velocity rows and ``policy.b0`` is
        zero there. To also keep the :class:`SedsResult` (objective, iterations,
        timing), call :func:`fit_seds` and :meth:`SedsResult.to_policy`.
    """
    from dsrl_drake.demos.demonstrations import Demonstrations

    if not isinstance(demos, Demonstrations):
        raise TypeError(f"demos must be a Demonstrations, got {type(demos).__name__}")
    if "goal" in kwargs:
        raise TypeError("fit_seds_demos uses demos.goal; pass goal to fit_seds instead")
    d = demos.dim
    n_in = d if n_in is None else check_int("n_in", n_in, minimum=1)
    if n_in > d:
        raise ValueError(f"n_in = {n_in} exceeds the demonstrations' dimension {d}")
    extra_names = tuple(extra_names)
    if len(extra_names) != d - n_in:
        raise ValueError(f"{d - n_in} extra integrated dimension(s) need as many "
                         f"extra_names, got {extra_names}")
    res = fit_seds(demos.positions[..., :n_in], demos.velocities[..., :n_in], n_components,
                   objective=objective, seed=seed, goal=demos.goal[:n_in], **kwargs)
    policy = res.to_policy()
    x, xdot, s = demos.flat()
    if s is not None and default_stiffness is not None:
        raise ValueError("demos carry stiffness; do not also pass default_stiffness")
    cols, blocks = [], []
    for j, name in enumerate(extra_names):
        cols.append(xdot[:, n_in + j:n_in + j + 1])
        blocks.append((name, 1))
    if s is None and default_stiffness is not None:
        s0 = as_float_array("default_stiffness", default_stiffness, ndim=(0, 1))
        if np.any(s0 <= 0):
            raise ValueError(f"default_stiffness must be positive, got {s0}")
        s = np.broadcast_to(np.atleast_1d(s0), (x.shape[0], np.atleast_1d(s0).size))
    if s is not None:
        cols.append(np.asarray(s, dtype=float))
        blocks.append(("stiffness", cols[-1].shape[1]))
    if not cols:
        return policy
    return regress_outputs(policy, x[:, :n_in] - demos.goal[:n_in],
                           np.concatenate(cols, axis=1), blocks)


def regress_outputs(policy, x, y, blocks, *, reg: float = 1e-9):
    """``policy`` with output blocks appended, each regressed on its input Gaussians.

    For every component k, the new outputs get the responsibility-weighted linear
    regression ``y = B_k x + c_k`` (weights ``h_k(x)`` of the policy's own input
    marginals, Rey Eq. (2)) and its weighted residual covariance ``R_k``; the joint
    Gaussian is extended as the distribution of ``y = B_k x + c_k + e`` with ``e``
    independent of the old variables, so the GMR prediction of the new block is
    ``sum_k h_k(x) (B_k x + c_k)`` and the old blocks, the priors and the input
    Gaussians are unchanged (the SEDS conditions of a velocity block still hold).

    Parameters
    ----------
    policy : GmrPolicy
    x : array (N, n_in)
        Inputs in the policy's (goal-centred) frame.
    y : array (N, m)
        The new outputs.
    blocks : sequence of (name, size)
        Names and sizes of the new blocks, sizes summing to m.
    reg : float
        Ridge on the slopes ``B_k`` (not the intercept) in the weighted normal equations,
        and added to ``R_k``, relative to the data's scale. A component with no weight on
        the data gets the unweighted regression.

    Returns
    -------
    GmrPolicy
        Same parameterization and goal; theta0 for the new kernel entries.
    """
    from dsrl_drake.policies.gmr import GmrPolicy

    n = policy.n_in
    x = as_float_array("x", x, ndim=2, shape=(n,))
    y = as_float_array("y", y, ndim=2)
    if y.shape[0] != x.shape[0]:
        raise ValueError(f"x has {x.shape[0]} rows, y has {y.shape[0]}")
    blocks = [(str(b), int(k)) for b, k in blocks]
    if sum(k for _, k in blocks) != y.shape[1]:
        raise ValueError(f"blocks {blocks} do not add up to y's {y.shape[1]} columns")
    arr = policy.to_arrays()
    means, covs = arr["means"], arr["covariances"]
    K, D = means.shape
    m = y.shape[1]
    h = policy.responsibilities(x)                                  # (N, K)
    X1 = np.concatenate([x, np.ones((x.shape[0], 1))], axis=1)
    scale = max(1.0, float(np.mean(X1 ** 2)))
    y_scale = np.maximum(np.var(y, axis=0), 1.0)
    new_means = np.zeros((K, D + m))
    new_covs = np.zeros((K, D + m, D + m))
    ridge = reg * scale * np.diag(np.r_[np.ones(n), 0.0])          # the intercept is free
    for k in range(K):
        w = h[:, k]
        if w.sum() < 1e-9 * x.shape[0]:           # no data near the component: the mean
            w = np.full(x.shape[0], 1.0)
        G = (X1 * w[:, None]).T @ X1 + ridge
        beta = np.linalg.solve(G, (X1 * w[:, None]).T @ y)          # (n + 1, m)
        B, c = beta[:n].T, beta[n]
        resid = y - X1 @ beta
        R = (resid * w[:, None]).T @ resid / float(w.sum())
        R = 0.5 * (R + R.T) + reg * np.diag(y_scale)
        mu, S = means[k], covs[k]
        Sx, S_all_x = S[:n, :n], S[:, :n]                           # (n, n), (D, n)
        new_means[k, :D] = mu
        new_means[k, D:] = B @ mu[:n] + c
        new_covs[k, :D, :D] = S
        new_covs[k, :D, D:] = S_all_x @ B.T
        new_covs[k, D:, :D] = B @ S_all_x.T
        new_covs[k, D:, D:] = B @ Sx @ B.T + R
    return GmrPolicy(arr["priors"], new_means, new_covs, n, blocks=list(policy.blocks) + blocks,
                     goal=policy.goal, parameterization=policy.parameterization)
