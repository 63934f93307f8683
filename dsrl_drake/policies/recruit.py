"""Gaussian recruitment for GMR policies (Rey Sec. 7, future work; issue 15 item 4).

The parameterization of a GMR policy (Rey Eq. (1)-(2), (44)-(45)) can only express
what its Gaussians cover: where no input Gaussian sits, the output is the tail of
whichever component decays slowest, a single linear field. :func:`recruit` adds a
Gaussian there without (noticeably) changing the policy, :func:`push_coverage`
measures whether the reward-weighted update keeps pushing into an uncovered
region, and :func:`propose_center` says where.

Insertion (:func:`recruit`). With the old densities ``p_k(x) = pi_k N(x; mu_k, S_k)``,
``S(x) = sum_k p_k(x)`` and a new component of prior ``p`` (the others scaled by
``1 - p``) and input density ``N_c(x) = N(x; c, Sigma_c)``, every old
responsibility becomes ``h'_k = (1 - h_c) h_k`` with

    h_c(x) = p N_c(x) / ((1 - p) S(x) + p N_c(x)),

so the new field is ``y'(x) = y(x) + h_c(x) (L(x) - y(x))`` exactly, ``L`` the new
component's regression. Choosing ``L(x) = y(c) + J(c) (x - c)`` (the local
linearisation of the current field at the centre, Jacobian ``J`` analytic) gives
``y'(c) = y(c)`` and ``J'(c) = J(c)`` for any ``p``, and the change anywhere is
``|y' - y| = h_c |L - y|``: zero for ``p = 0`` (which would also give the new
parameters no gradient, since ``dy'/dtheta_c = h_c [x, 1]``), and increasing in
``p`` at every ``x``. The requested ``p`` is lowered, in closed form, to the
largest value for which ``h_c(x) |L_b(x) - y_b(x)| <= tol_b`` at every point of
the bound region, for every output block ``b`` (so a stiffness block is bounded
in its own units), and the bound actually reached is measured on the new policy.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from dsrl_drake.core.checks import as_float_array, check_positive
from dsrl_drake.policies.gmm import pack_theta
from dsrl_drake.policies.gmr import GmrPolicy

__all__ = ["RecruitInfo", "coverage", "field_jacobian", "propose_center", "push_coverage",
           "recruit", "region_grid"]

#: The prior is chosen so the bound holds with this margin (grid round-off).
_SAFETY = 0.98


@dataclass(frozen=True)
class RecruitInfo:
    """What :func:`recruit` did (JSON-friendly through :meth:`to_dict`).

    ``prior`` is the new component's normalised mixture weight, ``prior_requested``
    what was asked, ``limited`` whether the bound lowered it; ``tol`` (per block),
    ``bound`` the measured ``max |y' - y|`` per block over the region, and
    ``bound_relative`` that divided by the block's ``max |y|`` there.
    ``h_center`` is the new component's responsibility at its centre.
    """

    center: tuple[float, ...]
    prior: float
    prior_requested: float
    prior_max: float
    limited: bool
    length_scale: float | None
    input_covariance: tuple[tuple[float, ...], ...]
    tol: dict[str, float]
    bound: dict[str, float]
    bound_relative: dict[str, float]
    h_center: float
    n_region: int
    n_params_added: int

    def to_dict(self) -> dict:
        return asdict(self)


# ------------------------------------------------------------------- the field
def _log_densities(policy: GmrPolicy, x: np.ndarray) -> np.ndarray:
    """``log pi_k N(x; mu_k, S_k)`` of the input marginals, shape (..., K)."""
    n = policy.n_in
    mu = policy.means[:, :n]
    S = policy.covariances[:, :n, :n]
    L = np.linalg.cholesky(S)
    d = x[..., None, :] - mu                                   # (..., K, n)
    z = np.linalg.solve(L, d[..., None])[..., 0]               # (..., K, n)
    logdet = 2.0 * np.log(np.diagonal(L, axis1=-2, axis2=-1)).sum(-1)
    return (np.log(policy.priors) - 0.5 * (z * z).sum(-1) - 0.5 * logdet
            - 0.5 * n * np.log(2.0 * np.pi))


def _logsumexp(a: np.ndarray) -> np.ndarray:
    m = a.max(axis=-1, keepdims=True)
    m = np.where(np.isfinite(m), m, 0.0)
    return (m + np.log(np.exp(a - m).sum(-1, keepdims=True)))[..., 0]


def field_jacobian(policy: GmrPolicy, x) -> np.ndarray:
    """Jacobian ``dy/dx (..., n_out, n_in)`` of the current GMR field (analytic).

    ``y = sum_k h_k l_k`` with ``l_k = A_k x + b_k`` gives
    ``J = sum_k h_k A_k + sum_k h_k l_k (g_k - sum_j h_j g_j)^T``,
    ``g_k = -S_k^-1 (x - mu_k)`` the gradient of ``log p_k``.
    """
    x = as_float_array("x", x, min_ndim=1)
    n = policy.n_in
    h = policy.responsibilities(x)                             # (..., K)
    A, b = policy.A, policy.b
    lin = np.einsum("koi,...i->...ko", A, x) + b               # (..., K, o)
    prec = np.linalg.inv(policy.covariances[:, :n, :n])
    g = -np.einsum("kij,...kj->...ki", prec, x[..., None, :] - policy.means[:, :n])
    gbar = np.einsum("...k,...ki->...i", h, g)
    dh = h[..., None] * (g - gbar[..., None, :])               # (..., K, n)
    return np.einsum("...k,koi->...oi", h, A) + np.einsum("...ko,...ki->...oi", lin, dh)


def coverage(policy: GmrPolicy, x) -> np.ndarray:
    """Total un-normalised activation ``sum_k exp(-d_k(x)^2 / 2)``, shape (...,).

    ``d_k`` is the Mahalanobis distance to the input marginal of Gaussian k: about 1
    at a centre, 0.61 one standard deviation out, ~0 where no feature sits. Unlike
    the responsibilities (which always sum to 1) it tells covered from uncovered.
    """
    x = as_float_array("x", x, min_ndim=1)
    n = policy.n_in
    L = np.linalg.cholesky(policy.covariances[:, :n, :n])
    d = x[..., None, :] - policy.means[:, :n]
    z = np.linalg.solve(L, d[..., None])[..., 0]
    return np.exp(-0.5 * (z * z).sum(-1)).sum(-1)


def region_grid(policy: GmrPolicy, *, n_sd: float = 2.0, n_per_axis: int = 41,
                extra_points=None) -> np.ndarray:
    """A grid ``(M, n_in)`` over the box of the Gaussians' input ellipsoids (+- ``n_sd``).

    The default bound region of :func:`recruit`: the workspace the demonstrations'
    features cover (goal-centred). ``extra_points (m, n_in)`` widen the box.
    """
    n = policy.n_in
    mu = policy.means[:, :n]
    sd = np.sqrt(np.diagonal(policy.covariances[:, :n, :n], axis1=1, axis2=2))
    lo, hi = (mu - n_sd * sd).min(0), (mu + n_sd * sd).max(0)
    if extra_points is not None:
        e = as_float_array("extra_points", extra_points, ndim=2)
        lo, hi = np.minimum(lo, e.min(0)), np.maximum(hi, e.max(0))
    axes = [np.linspace(lo[d], hi[d], n_per_axis) for d in range(n)]
    return np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, n)


# ------------------------------------------------------------------- recruit
def recruit(policy: GmrPolicy, center, *, prior: float = 0.05,
            length_scale: float | None = None, covariance=None, region=None,
            tol: float | dict | None = None, rel_tol: float = 0.02,
            output_variance: float | None = None) -> tuple[GmrPolicy, RecruitInfo]:
    """Insert a Gaussian at ``center``: the linearisation of the current field, small prior.

    Parameters
    ----------
    policy : GmrPolicy
        Current policy (its theta is the learned one).
    center : array (n_in,)
        Goal-centred centre of the new Gaussian.
    prior : float in (0, 1)
        Requested normalised mixture weight of the new component (the others are
        scaled by ``1 - prior``); lowered if the bound needs it.
    length_scale : float, optional
        Input covariance ``length_scale^2 I``. Default: the mean over the Gaussians
        of their geometric-mean input standard deviation ``det(S_k)^(1 / 2 n_in)``
        (the typical feature width). Ignored when ``covariance`` is given.
    covariance : array (n_in, n_in), optional
        Input covariance of the new Gaussian (symmetric positive definite).
    region : array (M, n_in), optional
        Points where the change is bounded (default :func:`region_grid`).
    tol : float or {block: float}, optional
        Absolute bound on ``max_x |y'_b(x) - y_b(x)|`` (Euclidean norm per output
        block ``b``). Default: ``rel_tol * max_x |y_b(x)|`` over the region.
    rel_tol : float
        See ``tol``.
    output_variance : float, optional
        Conditional output variance of the new joint Gaussian (does not change the
        regression; default: the mean conditional output variance of the others).

    Returns
    -------
    new_policy : GmrPolicy
        Same parameterization and blocks; ``K + 1`` components, the new one last.
        Its theta is the old theta with the new kernel's ``[vec(A), b]`` appended
        (Rey Eq. (44)-(45) layout): ``A = J(c)``, ``b = y(c) - J(c) c`` in the
        absolute parameterization; with ``delta``, the new joint Gaussian already
        regresses to ``(J, b)`` (its ``S_yx = J S_x``, ``mu_y = y(c)``), so the
        appended entries are that regression's round-off (~0).
    info : RecruitInfo
    """
    if not isinstance(policy, GmrPolicy):
        raise TypeError(f"policy must be a GmrPolicy, got {type(policy).__name__}")
    n, o = policy.n_in, policy.n_out
    c = as_float_array("center", center, ndim=1, shape=(n,))
    prior = float(prior)
    if not 0.0 < prior < 1.0:
        raise ValueError(f"prior must be in (0, 1), got {prior}")
    if covariance is not None:
        Sc = as_float_array("covariance", covariance, ndim=2, shape=(n, n))
        Sc = 0.5 * (Sc + Sc.T)
        np.linalg.cholesky(Sc)  # raises when not positive definite
        ell = None
    else:
        if length_scale is None:
            dets = np.linalg.det(policy.covariances[:, :n, :n])
            length_scale = float(np.mean(dets ** (1.0 / (2 * n))))
        ell = check_positive("length_scale", length_scale)
        Sc = ell ** 2 * np.eye(n)
    pts = region_grid(policy) if region is None else as_float_array("region", region, ndim=2)
    if pts.shape[1] != n:
        raise ValueError(f"region has {pts.shape[1]} columns, the policy has {n} inputs")

    # the linearisation L(x) = y(c) + J (x - c)
    yc = policy(c)
    J = field_jacobian(policy, c)
    A_new, b_new = J, yc - J @ c
    y_old = policy(pts)
    resid = pts @ A_new.T + b_new - y_old                      # L - y on the region, (M, o)

    # per-block tolerances
    slices = policy.block_slices
    scale = {nm: float(np.max(np.linalg.norm(y_old[:, sl], axis=-1))) for nm, sl in slices.items()}
    if tol is None:
        tols = {nm: check_positive("rel_tol", rel_tol) * scale[nm] for nm in slices}
    elif isinstance(tol, dict):
        missing = set(slices) - set(tol)
        if missing:
            raise ValueError(f"tol has no entry for blocks {sorted(missing)}")
        tols = {nm: check_positive(f"tol[{nm!r}]", tol[nm]) for nm in slices}
    else:
        tols = dict.fromkeys(slices, check_positive("tol", tol))

    # largest prior: h_c <= t = tol / |r| at every point  <=>  p / (1 - p) <= t S / ((1 - t) N_c)
    log_S = _logsumexp(_log_densities(policy, pts))
    Lc = np.linalg.cholesky(Sc)
    zc = np.linalg.solve(Lc, (pts - c).T).T
    log_Nc = (-0.5 * (zc * zc).sum(-1) - np.log(np.diag(Lc)).sum() - 0.5 * n * np.log(2 * np.pi))
    t = np.ones(pts.shape[0])
    for nm, sl in slices.items():
        r = np.linalg.norm(resid[:, sl], axis=-1)
        with np.errstate(divide="ignore"):
            t = np.minimum(t, _SAFETY * tols[nm] / r)
    active = t < 1.0
    if np.any(active):
        log_rho = np.min(np.log(t[active]) - np.log1p(-t[active]) + log_S[active] - log_Nc[active])
        rho_max = float(np.exp(min(log_rho, 700.0)))
        p_max = rho_max / (1.0 + rho_max)
    else:
        p_max = 1.0
    p = min(prior, p_max)
    if p <= 0.0:
        raise ValueError("the bound leaves no positive prior (tolerance too small for "
                         "double precision)")

    # the new joint Gaussian: [c, y(c)], S_xy = S_c J^T so that A0 = J, b0 = y(c) - J c
    if output_variance is None:
        cond = [np.trace(C[n:, n:] - C[n:, :n] @ np.linalg.solve(C[:n, :n], C[:n, n:])) / o
                for C in policy.covariances]
        output_variance = max(float(np.mean(cond)), 1e-12)
    sv = check_positive("output_variance", output_variance)
    C_new = np.zeros((n + o, n + o))
    C_new[:n, :n] = Sc
    C_new[:n, n:] = Sc @ J.T
    C_new[n:, :n] = J @ Sc
    C_new[n:, n:] = J @ Sc @ J.T + sv * np.eye(o)
    priors = np.concatenate([(1.0 - p) * policy.priors, [p]])
    means = np.vstack([policy.means, np.concatenate([c, yc])])
    covs = np.concatenate([policy.covariances, C_new[None]])
    probe = GmrPolicy(priors, means, covs, n, blocks=policy.blocks, goal=policy.goal,
                      parameterization=policy.parameterization)
    new_block = pack_theta(A_new[None], b_new[None])
    if policy.parameterization == "delta":
        new_block = new_block - pack_theta(probe.A0[-1:], probe.b0[-1:])
    new = probe.with_theta(np.concatenate([policy.theta, new_block]))

    # the bound actually reached on the region
    dy = new(pts) - y_old
    bound = {nm: float(np.max(np.linalg.norm(dy[:, sl], axis=-1))) for nm, sl in slices.items()}
    info = RecruitInfo(
        center=tuple(float(v) for v in c), prior=float(new.priors[-1]),
        prior_requested=prior, prior_max=float(p_max), limited=bool(p < prior),
        length_scale=ell, input_covariance=tuple(tuple(float(v) for v in row) for row in Sc),
        tol=tols, bound=bound,
        bound_relative={nm: bound[nm] / scale[nm] if scale[nm] > 0 else float("nan")
                        for nm in slices},
        h_center=float(new.responsibilities(c)[-1]), n_region=int(pts.shape[0]),
        n_params_added=int(new.n_params - policy.n_params))
    return new, info


# ------------------------------------------------------------------- criterion
def push_coverage(policy: GmrPolicy, states, weights, *, covered: float = 0.5
                  ) -> dict[str, np.ndarray | float]:
    """Where the reward-weighted update pushes the trajectory, and how covered that is.

    Criterion (one update). With the rollouts' goal-centred states ``x_{r,i}`` and
    the update's weights ``P_r`` (``dtheta = sum_r P_r eps_r``, Rey Alg. 1), the
    reward-weighted state ``x*_i = sum_r P_r x_{r,i}`` and the push
    ``d_i = x*_i - mean_r x_{r,i}`` say where the update moves the trajectory at
    step i. A step is uncovered when the features' total activation there,
    :func:`coverage` ``a(x*_i)``, is below ``covered`` (0.5: beyond ~1.2 standard
    deviations of every Gaussian). The statistic is the uncovered share of the push,
    ``u = sum_i |d_i| [a(x*_i) < covered] / sum_i |d_i|`` in [0, 1].

    When to recruit (the rule of ``experiments/recruitment.py``): ``u`` above a
    threshold (0.5) in each of ``patience`` (10) consecutive updates while the
    noiseless cost fell by less than 5 % over them -- the update keeps pushing where
    no feature can bend the field locally, and learning has stalled.

    Parameters
    ----------
    states : array (N_r, T, n_in) or (N_r, S, T, n_in)
        Goal-centred states of the update's rollouts (situations are pooled).
    weights : array (N_r,)
        The update's weights P_r (non-negative; normalised here).

    Returns
    -------
    dict with ``uncovered_share`` (float), ``target (T', n_in)``, ``push (T',)``
    (``|d_i|``), ``activation (T',)``.
    """
    X = as_float_array("states", states, ndim=(3, 4))
    w = as_float_array("weights", weights, ndim=1)
    if X.shape[0] != w.shape[0]:
        raise ValueError(f"{X.shape[0]} rollouts of states, {w.shape[0]} weights")
    if np.any(w < 0) or not np.any(w > 0):
        raise ValueError("weights must be non-negative, not all zero")
    w = w / w.sum()
    X = X[..., :policy.n_in]
    if X.ndim == 4:  # pool the situations along time
        X = X.reshape(X.shape[0], -1, X.shape[-1])
    target = np.einsum("r,rti->ti", w, X)
    push = np.linalg.norm(target - X.mean(0), axis=-1)
    act = coverage(policy, target)
    tot = float(push.sum())
    share = float(push[act < covered].sum() / tot) if tot > 0 else 0.0
    return {"uncovered_share": share, "target": target, "push": push, "activation": act}


def propose_center(policy: GmrPolicy, states, weights, *, covered: float = 0.5) -> np.ndarray:
    """The centre for a new Gaussian: the uncovered reward-weighted state pushed hardest.

    Among the steps of :func:`push_coverage` with ``a(x*_i) < covered``, the
    push-weighted mean of the targets ``x*_i`` within one feature width (the
    ``length_scale`` default of :func:`recruit`) of the step with the largest
    ``|d_i| (1 - a(x*_i))``. Goal-centred, ``(n_in,)``; ``ValueError`` if no step is
    uncovered.
    """
    pc = push_coverage(policy, states, weights, covered=covered)
    act, push, tgt = pc["activation"], pc["push"], pc["target"]
    unc = act < covered
    if not np.any(unc):
        raise ValueError("the update pushes only into covered regions: nothing to recruit")
    score = np.where(unc, push * (1.0 - np.minimum(act, 1.0)), -np.inf)
    i = int(np.argmax(score))
    n = policy.n_in
    width = float(np.mean(np.linalg.det(policy.covariances[:, :n, :n]) ** (1.0 / (2 * n))))
    near = unc & (np.linalg.norm(tgt - tgt[i], axis=-1) <= width)
    m = push * near
    if m.sum() <= 0:
        return tgt[i].copy()
    return (m[:, None] * tgt).sum(0) / m.sum()
