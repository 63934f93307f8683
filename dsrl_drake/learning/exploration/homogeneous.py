"""Homogeneous task-space noise (Rey Sec. 4.1) and its Monte Carlo maps (Rey Fig. 5).

- :func:`homogeneous_variances`: Rey Sec. 4.1, Eq. (14)-(18), per-parameter variances
  that give a prescribed mean norm of the velocity noise at every Gaussian's centre
  (absolute or relative to the local GMR speed).
- :func:`velocity_noise_norm` / :func:`velocity_noise_norm_map`: Monte Carlo mean
  norm of the task-space noise ``G(x) eps`` (Rey Fig. 5).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
from scipy.special import gammaln

from dsrl_drake.core.checks import as_float_array, as_generator, check_int, check_positive
from dsrl_drake.learning.exploration.samplers import DiagonalNoise, NoiseSampler, layout_arrays

__all__ = ["chi_mean_factor", "homogeneous_variances", "velocity_noise_norm",
           "velocity_noise_norm_map"]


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

    kernel, _row, col, block = layout_arrays(policy)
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
