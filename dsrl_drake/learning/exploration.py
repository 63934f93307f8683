"""Exploration-noise samplers for GMR policies (Rey Sec. 4).

Every sampler has one small interface, :class:`NoiseSampler`::

    eps = sampler.sample(rng, theta, n, scale)   # (n, P)

``scale`` multiplies the noise *covariance* (the annealing factor alpha of Rey
Alg. 1 line 11, or Buchli's gamma^n), so the standard deviation is multiplied by
``sqrt(scale)``. ``theta`` is the current parameter vector in the policy's
parameterization; only samplers whose noise depends on the current policy (the
stable sampler) use it.

Contents
--------
- :class:`DiagonalNoise`: independent Gaussian noise per parameter (uniform or
  hand-tuned variances).
- :func:`homogeneous_variances`: Rey Sec. 4.1, Eq. (14)-(18), per-parameter
  variances that give a prescribed mean norm of the velocity noise at every
  Gaussian's centre (absolute or relative to the local GMR speed).
- :func:`velocity_noise_norm` / :func:`velocity_noise_norm_map`: Monte Carlo mean
  norm of the task-space noise ``G(x) eps`` (Rey Fig. 5).
- :class:`StableNoise`: Rey Sec. 4.2, Eq. (19)-(23), noise under which every
  sampled policy satisfies both SEDS conditions.
- :func:`seds_conditions`: the two SEDS conditions of a set of (A, b).

Everything is pure numpy (no Drake), batched, and seeded through
``dsrl_drake.core.checks.as_generator``. Policies are used through the contract of
``dsrl_drake.policies.gmr.GmrPolicy`` (``param_layout()``, ``means``, ``n_in``,
``blocks``, ``block_slices``, ``control_matrix``, ``with_theta``, ``A``, ``b``,
``__call__``); inputs are goal-centred.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, Protocol, runtime_checkable

import numpy as np
from scipy.special import gammaln

from dsrl_drake.core.checks import as_float_array, as_generator, check_int, check_positive

__all__ = [
    "NoiseSampler",
    "DiagonalNoise",
    "StableNoise",
    "chi_mean_factor",
    "homogeneous_variances",
    "velocity_noise_norm",
    "velocity_noise_norm_map",
    "seds_conditions",
]


@runtime_checkable
class NoiseSampler(Protocol):
    """Interface shared by all exploration samplers.

    Attributes
    ----------
    n_params
        Length ``P`` of the parameter vector.
    requires_convex_update
        True for samplers whose guarantees only survive updates that are convex
        combinations of the sampled parameter vectors (the PI^BB update without
        bounds, Rey Eq. (28)). The learner refuses to combine such a sampler with
        the time-averaged PI² update or with parameter bounds.
    """

    n_params: int
    requires_convex_update: bool

    def sample(self, rng, theta, n: int, scale: float = 1.0) -> np.ndarray:
        """Draw ``n`` noise vectors ``(n, P)``; ``scale`` multiplies the covariance."""
        ...


# --------------------------------------------------------------------------------------
# Plain diagonal noise
# --------------------------------------------------------------------------------------


class DiagonalNoise:
    """Independent zero-mean Gaussian noise, ``eps ~ N(0, scale * diag(variances))``.

    Parameters
    ----------
    variances
        ``(P,)`` non-negative per-parameter variances (the diagonal of Sigma_eps of
        Rey Alg. 1). A zero variance freezes that parameter.

    Notes
    -----
    ``theta`` is ignored: the noise does not depend on the current policy.
    """

    requires_convex_update = False

    def __init__(self, variances) -> None:
        var = as_float_array("variances", variances, ndim=1)
        if var.size == 0:
            raise ValueError("variances must not be empty")
        if np.any(var < 0):
            raise ValueError(f"variances must be non-negative, got min {var.min()}")
        self.variances = var
        self.variances.flags.writeable = False
        self.n_params = int(var.size)

    @classmethod
    def uniform(cls, n_params: int, variance: float = 1.0) -> DiagonalNoise:
        """The same ``variance`` for all ``n_params`` parameters (Rey Fig. 5, left)."""
        n = check_int("n_params", n_params, minimum=1)
        v = check_positive("variance", variance, allow_zero=True)
        return cls(np.full(n, v))

    def sample(self, rng, theta=None, n: int = 1, scale: float = 1.0) -> np.ndarray:
        """Draw ``n`` noise vectors.

        Parameters
        ----------
        rng
            Seed, ``SeedSequence`` or ``Generator``.
        theta
            Unused (accepted for the common interface).
        n
            Number of samples.
        scale
            Covariance multiplier (alpha of Rey Alg. 1 line 13).

        Returns
        -------
        numpy.ndarray
            ``(n, P)``.
        """
        rng = as_generator(rng)
        n = check_int("n", n, minimum=0)
        scale = check_positive("scale", scale, allow_zero=True)
        std = np.sqrt(scale * self.variances)
        return rng.standard_normal((n, self.n_params)) * std

    def __repr__(self) -> str:
        return f"DiagonalNoise(n_params={self.n_params})"


# --------------------------------------------------------------------------------------
# Homogeneous task-space noise, Rey Sec. 4.1
# --------------------------------------------------------------------------------------


def chi_mean_factor(n: int) -> float:
    """Mean of the chi distribution with ``n`` degrees of freedom.

    The norm of an ``n``-dimensional isotropic Gaussian with per-axis standard
    deviation ``sigma`` has mean ``sigma * chi_mean_factor(n)`` with
    ``chi_mean_factor(n) = sqrt(2) Gamma((n+1)/2) / Gamma(n/2)``: ``sqrt(2/pi)`` for
    1 (half-normal), ``sqrt(pi/2)`` for 2 (Rayleigh, Rey Sec. 4.1) and
    ``2 sqrt(2/pi)`` for 3 (Maxwell-Boltzmann, Rey footnote 1 as corrected in
    ERRATA.md).
    """
    n = check_int("n", n, minimum=1)
    return float(np.sqrt(2.0) * np.exp(gammaln((n + 1) / 2.0) - gammaln(n / 2.0)))


def _layout(policy) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    lay = policy.param_layout()
    kernel = np.asarray(lay.kernel, dtype=int)
    row = np.asarray(lay.row, dtype=int)
    col = np.asarray(lay.col, dtype=int)
    block = np.asarray(lay.block).astype(str)
    return kernel, row, col, block


def _block_spec(name: str, spec, default_mode: str, n_block_params: int):
    """Normalise a block scale spec to ("mu", mu, mode) or ("var", array)."""
    if isinstance(spec, Mapping):
        unknown = set(spec) - {"mu", "mode"}
        if unknown:
            raise ValueError(f"block_scales[{name!r}] has unknown keys {sorted(unknown)}; "
                             "allowed: 'mu', 'mode'")
        if "mu" not in spec:
            raise ValueError(f"block_scales[{name!r}] needs a 'mu' entry")
        mode = spec.get("mode", default_mode)
        return ("mu", check_positive(f"block_scales[{name!r}]['mu']", spec["mu"],
                                     allow_zero=True), _check_mode(mode))
    if np.ndim(spec) == 0:
        return ("mu", check_positive(f"block_scales[{name!r}]", spec, allow_zero=True),
                default_mode)
    var = as_float_array(f"block_scales[{name!r}]", spec, ndim=1)
    if var.shape != (n_block_params,):
        raise ValueError(f"block_scales[{name!r}] as explicit variances must have shape "
                         f"({n_block_params},) (the block's parameters in theta order), "
                         f"got {var.shape}")
    if np.any(var < 0):
        raise ValueError(f"block_scales[{name!r}] variances must be non-negative")
    return ("var", var)


def _check_mode(mode) -> str:
    if mode not in ("absolute", "relative"):
        raise ValueError(f"mode must be 'absolute' or 'relative', got {mode!r}")
    return mode


def homogeneous_variances(
    policy,
    mu_v: float,
    *,
    mode: str = "absolute",
    floor: float = 1.0,
    block_scales: Mapping[str, Any] | None = None,
) -> np.ndarray:
    """Per-parameter variances for homogeneous task-space noise (Rey Sec. 4.1).

    For an isolated kernel k, the noise on output j is (Rey Eq. (14)-(15))
    ``eps_vj = eps_bj^k + sum_d x_d eps_Ajd^k`` with variance
    ``sigma_bj^2 + sum_d x_d^2 sigma_Ajd^2``. Sharing the variance equally over the
    ``N_in + 1`` terms and cancelling the state dependency at the kernel's centre
    ``mu^k`` (input index d, as the text of Sec. 4.1 and ERRATA.md say; the printed
    Eq. (16)-(17) group by output row) gives

    - ``sigma^2(b_j^k) = sigma_tilde^2 / (N_in + 1)``
    - ``sigma^2(A_{j,d}^k) = sigma_tilde^2 / ((N_in + 1) max(|mu_d^k|, floor)^2)``

    so that at ``x = mu^k`` (with ``|mu_d^k| >= floor``) every output has variance
    ``sigma_tilde^2`` and the noise vector of a block with ``n`` outputs is
    isotropic, its norm chi-distributed with mean
    ``sigma_tilde * chi_mean_factor(n)``. ``sigma_tilde`` is chosen so this mean
    equals the desired norm. For 2-D this is Rey Eq. (16)-(18):
    ``sigma^2 = 2 mu_v^2 / (3 pi)`` (divided by ``mu_d^2`` for A).

    Parameters
    ----------
    policy
        A ``GmrPolicy`` (contract): uses ``param_layout()``, ``means[:, :n_in]``
        (goal-centred input means), ``blocks``, ``block_slices`` and, in relative
        mode, ``policy(x)``.
    mu_v
        Desired mean norm of the velocity noise. Absolute mode: in velocity units.
        Relative mode: a fraction of the GMR speed at each Gaussian's centre, i.e.
        the desired norm of kernel k is ``mu_v * ||GMR(mu^k)||`` with the policy at
        its current theta (recompute after large updates if wanted) -- the authors'
        published code, ``sigma_b^k = sqrt(2/(3 pi)) ||GMR(mu^k)|| * 0.1`` for
        ``mu_v = 0.1`` in 2-D (a kernel whose centre has zero speed gets zero noise).
    mode
        ``"absolute"`` or ``"relative"`` (default for every block).
    floor
        Lower bound on ``|mu_d^k|`` in input units, so a Gaussian centred on the
        goal (the origin) does not get infinite A-variance (1 in the authors'
        unit-less drawings).
    block_scales
        Scales of the output blocks other than ``"velocity"`` (e.g. ``"omega"``,
        ``"stiffness"``), which have their own units. Each value is either a float
        (desired mean norm of that block's noise, in ``mode``), a mapping
        ``{"mu": float, "mode": "absolute" | "relative"}``, or an array of explicit
        variances for the block's parameters in theta order (hand-tuned, as for
        the stiffness rows). Every non-velocity block must be given.

    Returns
    -------
    numpy.ndarray
        ``(P,)`` variances, usable with :class:`DiagonalNoise` or
        :class:`StableNoise`.
    """
    mode = _check_mode(mode)
    mu_v = check_positive("mu_v", mu_v, allow_zero=True)
    floor = check_positive("floor", floor)
    block_scales = dict(block_scales or {})
    names = [str(nm) for nm, _ in policy.blocks]
    unknown = set(block_scales) - set(names)
    if unknown:
        raise ValueError(f"block_scales has unknown block names {sorted(unknown)}; "
                         f"policy blocks are {names}")
    if "velocity" in block_scales:
        raise ValueError("block_scales must not contain 'velocity': its scale is mu_v")
    missing = [nm for nm in names if nm != "velocity" and nm not in block_scales]
    if missing:
        raise ValueError(f"block_scales must give a scale for the non-velocity blocks "
                         f"{missing} (they have their own units)")

    kernel, _row, col, block = _layout(policy)
    n_in = int(policy.n_in)
    mu_in = np.asarray(policy.means, dtype=float)[:, :n_in]
    K = mu_in.shape[0]
    denom = np.ones(kernel.size)
    a_mask = col >= 0
    denom[a_mask] = np.maximum(np.abs(mu_in[kernel[a_mask], col[a_mask]]), floor) ** 2

    gmr_at_centres = None
    var = np.zeros(kernel.size)
    for name, size in policy.blocks:
        name = str(name)
        in_block = block == name
        spec = ("mu", mu_v, mode) if name == "velocity" else _block_spec(
            name, block_scales[name], mode, int(in_block.sum()))
        if spec[0] == "var":
            var[in_block] = spec[1]
            continue
        _, mu, block_mode = spec
        if block_mode == "relative":
            if gmr_at_centres is None:
                gmr_at_centres = np.asarray(policy(mu_in), dtype=float)  # (K, n_out)
            sl = policy.block_slices[name]
            norms = mu * np.linalg.norm(gmr_at_centres[:, sl], axis=-1)
        else:
            norms = np.full(K, mu)
        sigma_tilde2 = (norms / chi_mean_factor(int(size))) ** 2  # (K,)
        base = sigma_tilde2 / (n_in + 1)
        var[in_block] = base[kernel[in_block]] / denom[in_block]
    return var


# --------------------------------------------------------------------------------------
# Monte Carlo maps of the task-space noise, Rey Fig. 5
# --------------------------------------------------------------------------------------


def _as_sampler(noise) -> NoiseSampler:
    if hasattr(noise, "sample"):
        return noise
    return DiagonalNoise(noise)


def velocity_noise_norm(
    policy,
    noise,
    points,
    n_samples: int,
    seed,
    *,
    theta=None,
    scale: float = 1.0,
    block: str = "velocity",
    chunk_size: int = 256,
) -> np.ndarray:
    """Monte Carlo mean norm of the task-space noise ``G(x) eps`` at given points.

    Parameters
    ----------
    policy
        A ``GmrPolicy`` (uses ``control_matrix`` and ``block_slices``).
    noise
        ``(P,)`` variances or a :class:`NoiseSampler`.
    points
        ``(..., n_in)`` goal-centred inputs.
    n_samples
        Number of noise vectors (the same ones are used at every point).
    seed
        Seed for the noise.
    theta
        Current parameters, passed to the sampler (default ``policy.theta``).
    scale
        Covariance multiplier.
    block
        Output block whose noise norm is measured.
    chunk_size
        Samples processed at once (memory ~ points x chunk_size x block size).

    Returns
    -------
    numpy.ndarray
        ``(...)`` mean norm of the block's noise at each point.
    """
    sampler = _as_sampler(noise)
    n_samples = check_int("n_samples", n_samples, minimum=1)
    chunk_size = check_int("chunk_size", chunk_size, minimum=1)
    pts = as_float_array("points", points, min_ndim=1, shape=(int(policy.n_in),))
    if block not in policy.block_slices:
        raise ValueError(f"block {block!r} is not a policy block {list(policy.block_slices)}")
    theta = np.asarray(policy.theta if theta is None else theta, dtype=float)
    eps = np.asarray(sampler.sample(as_generator(seed), theta, n_samples, scale))
    G = np.asarray(policy.control_matrix(pts))[..., policy.block_slices[block], :]
    lead = G.shape[:-2]
    G = G.reshape((-1,) + G.shape[-2:])  # (M, n_b, P)
    total = np.zeros(G.shape[0])
    for start in range(0, n_samples, chunk_size):
        e = eps[start:start + chunk_size]  # (s, P)
        v = np.einsum("mop,sp->mso", G, e)
        total += np.linalg.norm(v, axis=-1).sum(axis=1)
    return (total / n_samples).reshape(lead)


def velocity_noise_norm_map(
    policy,
    noise,
    grid_x,
    grid_y,
    n_samples: int,
    seed,
    **kwargs,
) -> np.ndarray:
    """Mean norm of the velocity noise over a 2-D grid (Rey Fig. 5).

    Parameters
    ----------
    policy
        A ``GmrPolicy`` with ``n_in == 2``.
    noise
        ``(P,)`` variances (e.g. uniform 1, or :func:`homogeneous_variances`) or a
        :class:`NoiseSampler`.
    grid_x, grid_y
        ``(nx,)`` and ``(ny,)`` goal-centred coordinates.
    n_samples, seed
        Monte Carlo sample count and seed.
    **kwargs
        Passed to :func:`velocity_noise_norm` (``theta``, ``scale``, ``block``,
        ``chunk_size``).

    Returns
    -------
    numpy.ndarray
        ``(ny, nx)``: entry ``[iy, ix]`` is the mean norm at
        ``(grid_x[ix], grid_y[iy])`` (the ``pcolormesh``/``imshow`` layout).
    """
    if int(policy.n_in) != 2:
        raise ValueError(f"velocity_noise_norm_map needs a policy with n_in == 2, "
                         f"got n_in = {policy.n_in}; use velocity_noise_norm")
    gx = as_float_array("grid_x", grid_x, ndim=1)
    gy = as_float_array("grid_y", grid_y, ndim=1)
    X, Y = np.meshgrid(gx, gy, indexing="xy")
    return velocity_noise_norm(policy, noise, np.stack([X, Y], axis=-1), n_samples, seed,
                               **kwargs)


# --------------------------------------------------------------------------------------
# Stable exploration, Rey Sec. 4.2
# --------------------------------------------------------------------------------------


def seds_conditions(A, b, goal=None) -> tuple[np.ndarray, np.ndarray]:
    """The two SEDS conditions (Rey Sec. 4.2) for a batch of linear systems.

    Parameters
    ----------
    A
        ``(..., K, n, n)`` velocity rows of the kernels' matrices.
    b
        ``(..., K, n)``.
    goal
        ``(n,)`` goal in the input frame (default 0: goal-centred inputs).

    Returns
    -------
    max_sym_eig : numpy.ndarray
        ``(..., K)`` largest eigenvalue of ``(A + A^T)/2`` (condition 2: < 0).
    b_residual : numpy.ndarray
        ``(..., K)`` ``||b + A x*||_inf`` (condition 1: == 0).
    """
    A = as_float_array("A", A, min_ndim=2)
    if A.shape[-1] != A.shape[-2]:
        raise ValueError(f"A must be square in its last two axes, got shape {A.shape}")
    n = A.shape[-1]
    b = as_float_array("b", b)
    if b.shape != A.shape[:-1]:
        raise ValueError(f"b must have shape {A.shape[:-1]} (A.shape[:-1]), got {b.shape}")
    goal = np.zeros(n) if goal is None else as_float_array("goal", goal, shape=(n,), ndim=1)
    sym = 0.5 * (A + np.swapaxes(A, -1, -2))
    max_eig = np.linalg.eigvalsh(sym)[..., -1]
    resid = np.abs(b + A @ goal).max(axis=-1)
    return max_eig, resid


class StableNoise:
    """Exploration noise that keeps both SEDS conditions (Rey Sec. 4.2, Eq. (19)-(23)).

    For each kernel k a raw Gaussian matrix ``E^k`` is drawn for the velocity rows
    of ``A^k`` (per-entry variances from ``variances``); it is split into its
    antisymmetric part (kept as is, Eq. (21)) and its symmetric part ``S^k``,
    which is scaled by ``eta^k`` so that ``sym(A^k) + eta^k S^k`` stays negative
    definite with a margin (Eq. (22)). The b noise follows from the first SEDS
    condition, ``eps_b^k = -eps_A^k x*`` (Eq. (23); 0 for goal-centred inputs).
    Parameters of other output blocks (omega, stiffness) get their plain
    diagonal noise: the SEDS conditions only concern the velocity rows.

    With ``eta = 1`` the noise equals the diagonal noise ``E``, so shaping only
    shrinks the symmetric part when it would break stability.

    Parameters
    ----------
    policy
        A ``GmrPolicy`` whose velocity block has ``n_in`` outputs; ``sample`` uses
        ``policy.with_theta(theta).A`` for the current A.
    variances
        ``(P,)`` variances (or a :class:`DiagonalNoise`).
    margin
        Every sample satisfies ``lambda_max((A^{k,r} + A^{k,rT})/2) < -margin``.
        The current policy must satisfy it as well (``ValueError`` otherwise).
    goal
        ``(n_in,)`` goal in the policy's input frame (default 0: goal-centred).
    eta_rule
        ``"max"`` (default): closed form, ``eta = min(1, 0.99 eta_max)`` with
        ``eta_max = 1 / lambda_max(L^-1 S L^-T)`` where
        ``L L^T = -(sym(A) + margin I)`` (a generalized eigenvalue problem: the
        largest eta keeping ``sym(A) + eta S + margin I`` negative definite).
        ``"halving"``: the paper's decreasing sequence, ``eta = 2^-m`` with the
        smallest ``m >= 0`` passing the check (computed from ``eta_max``, no loop).

    Notes
    -----
    Every update that is a convex combination of the sampled parameter vectors
    (PI^BB without bounds, Rey Eq. (28)) keeps the conditions, because both are
    convex in (A, b) and theta is affine in (A, b). ``requires_convex_update`` is
    therefore True, and the learner refuses the time-averaged PI² update and
    parameter bounds with this sampler.
    """

    requires_convex_update = True
    _ETA_SAFETY = 0.99

    def __init__(self, policy, variances, margin: float = 1e-6, *, goal=None,
                 eta_rule: str = "max") -> None:
        if isinstance(variances, DiagonalNoise):
            variances = variances.variances
        self._diag = DiagonalNoise(variances)
        self.policy = policy
        self.n_params = int(policy.n_params)
        if self._diag.n_params != self.n_params:
            raise ValueError(f"variances must have shape ({self.n_params},) (policy.n_params), "
                             f"got ({self._diag.n_params},)")
        self.margin = check_positive("margin", margin, allow_zero=True)
        if eta_rule not in ("max", "halving"):
            raise ValueError(f"eta_rule must be 'max' or 'halving', got {eta_rule!r}")
        self.eta_rule = eta_rule
        n_in = int(policy.n_in)
        self.goal = (np.zeros(n_in) if goal is None
                     else as_float_array("goal", goal, ndim=1, shape=(n_in,)))
        if "velocity" not in policy.block_slices:
            raise ValueError("StableNoise needs a policy with a 'velocity' block")
        vsl = policy.block_slices["velocity"]
        vel_rows = np.arange(int(policy.n_out))[vsl]
        if vel_rows.size != n_in:
            raise ValueError(f"StableNoise needs a velocity block of size n_in = {n_in}, "
                             f"got {vel_rows.size}")
        self._vel_rows = vel_rows
        kernel, row, col, _ = _layout(policy)
        K = int(policy.n_components)
        local = {int(r): i for i, r in enumerate(vel_rows)}
        idx_A = -np.ones((K, n_in, n_in), dtype=int)
        idx_b = -np.ones((K, n_in), dtype=int)
        for p, (k, r, c) in enumerate(zip(kernel, row, col)):
            if int(r) in local:
                if c >= 0:
                    idx_A[k, local[int(r)], c] = p
                else:
                    idx_b[k, local[int(r)]] = p
        if np.any(idx_A < 0) or np.any(idx_b < 0):
            raise ValueError("policy.param_layout() does not cover every velocity A/b entry")
        self._idx_A = idx_A
        self._idx_b = idx_b

    @property
    def variances(self) -> np.ndarray:
        """``(P,)`` variances of the underlying diagonal noise."""
        return self._diag.variances

    def current_A(self, theta) -> np.ndarray:
        """``(K, n_in, n_in)`` velocity rows of A for parameters ``theta``."""
        A = np.asarray(self.policy.with_theta(theta).A, dtype=float)
        return A[:, self._vel_rows, :]

    def _eta(self, lmax: np.ndarray) -> np.ndarray:
        with np.errstate(divide="ignore"):
            eta_max = np.where(lmax > 0, 1.0 / np.where(lmax > 0, lmax, 1.0), np.inf)
        if self.eta_rule == "max":
            return np.minimum(1.0, self._ETA_SAFETY * eta_max)
        # halving: largest 2^-m (m >= 0) strictly below eta_max
        with np.errstate(divide="ignore"):
            m = np.where(eta_max > 1.0, 0.0, np.floor(-np.log2(eta_max)) + 1.0)
        return 2.0 ** (-m)

    def sample(self, rng, theta, n: int = 1, scale: float = 1.0) -> np.ndarray:
        """Draw ``n`` SEDS-preserving noise vectors around ``theta``.

        Parameters
        ----------
        rng
            Seed, ``SeedSequence`` or ``Generator``.
        theta
            ``(P,)`` current parameters (policy parameterization).
        n
            Number of samples.
        scale
            Covariance multiplier of the raw noise (alpha).

        Returns
        -------
        numpy.ndarray
            ``(n, P)``; for every sample r and kernel k,
            ``lambda_max(sym(A^k + eps_A^{k,r})) < -margin`` and
            ``eps_b^{k,r} = -eps_A^{k,r} x*``.
        """
        theta = as_float_array("theta", theta, ndim=1, shape=(self.n_params,))
        E = self._diag.sample(rng, None, n, scale)  # (n, P)
        A = self.current_A(theta)
        d = A.shape[1]
        Nm = 0.5 * (A + np.swapaxes(A, -1, -2)) + self.margin * np.eye(d)
        try:
            L = np.linalg.cholesky(-Nm)  # (K, d, d)
        except np.linalg.LinAlgError:
            lmax = np.linalg.eigvalsh(0.5 * (A + np.swapaxes(A, -1, -2)))[:, -1]
            raise ValueError(
                f"the current policy violates SEDS condition 2 with margin {self.margin}: "
                f"largest eigenvalue of sym(A^k) per kernel {lmax.tolist()}") from None
        EA = E[:, self._idx_A]  # (n, K, d, d)
        EAt = np.swapaxes(EA, -1, -2)
        S = 0.5 * (EA + EAt)
        anti = 0.5 * (EA - EAt)
        Lb = np.broadcast_to(L, S.shape)
        X = np.linalg.solve(Lb, S)                           # L^-1 S
        C = np.linalg.solve(Lb, np.swapaxes(X, -1, -2))      # L^-1 S L^-T
        C = 0.5 * (C + np.swapaxes(C, -1, -2))
        lmax = np.linalg.eigvalsh(C)[..., -1]                # (n, K)
        eta = self._eta(lmax)
        eps_A = eta[..., None, None] * S + anti
        eps_b = -eps_A @ self.goal                           # (n, K, d)
        out = E.copy()
        out[:, self._idx_A] = eps_A
        out[:, self._idx_b] = eps_b
        return out

    def __repr__(self) -> str:
        return (f"StableNoise(n_params={self.n_params}, margin={self.margin}, "
                f"eta_rule={self.eta_rule!r})")
