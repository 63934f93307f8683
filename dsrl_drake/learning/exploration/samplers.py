"""Exploration-noise samplers (Rey Sec. 4): the interface, diagonal and stable noise.

Every sampler has one small interface, :class:`NoiseSampler`::

    eps = sampler.sample(rng, theta, n, scale)   # (n, P)

``scale`` multiplies the noise *covariance* (the annealing factor alpha of Rey
Alg. 1 line 11, or Buchli's gamma^n), so the standard deviation is multiplied by
``sqrt(scale)``. ``theta`` is the current parameter vector in the policy's
parameterization; only samplers whose noise depends on the current policy (the
stable sampler, Rey Sec. 4.2, Eq. (19)-(23)) use it.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

from dsrl_drake.core.checks import as_float_array, as_generator, check_int, check_positive

__all__ = ["DiagonalNoise", "NoiseSampler", "StableNoise", "layout_arrays", "seds_conditions"]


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

    def extended(self, variances) -> DiagonalNoise:
        """These variances with ``variances`` appended (new parameters, e.g. the kernel of
        a recruited Gaussian, :meth:`~dsrl_drake.learning.pi2.Pi2Learner.extended`)."""
        added = as_float_array("variances", variances, ndim=1)
        return DiagonalNoise(np.concatenate([self.variances, added]))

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

    def sample_each(self, rngs, theta=None, scale: float = 1.0) -> np.ndarray:
        """One noise vector from each generator of ``rngs``, ``(len(rngs), P)``.

        Row i equals ``sample(rngs[i], theta, 1, scale)[0]`` bit for bit (what a
        learner's rollouts need, each from its own seed stream), in one pass.
        """
        scale = check_positive("scale", scale, allow_zero=True)
        z = np.empty((len(rngs), self.n_params))
        for i, rng in enumerate(rngs):
            z[i] = as_generator(rng).standard_normal((1, self.n_params))[0]
        return z * np.sqrt(scale * self.variances)

    def __repr__(self) -> str:
        return f"DiagonalNoise(n_params={self.n_params})"


def layout_arrays(policy) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``(kernel, row, col, block)`` arrays of ``policy.param_layout()`` (one entry per
    parameter; ``col < 0`` marks a b entry)."""
    lay = policy.param_layout()
    kernel = np.asarray(lay.kernel, dtype=int)
    row = np.asarray(lay.row, dtype=int)
    col = np.asarray(lay.col, dtype=int)
    block = np.asarray(lay.block).astype(str)
    return kernel, row, col, block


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
        kernel, row, col, _ = layout_arrays(policy)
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
        return self._shape(theta, E)

    @property
    def tied(self) -> np.ndarray:
        """``(P,)`` bool: the velocity b entries, tied to A by ``eps_b = -eps_A x*``
        (Rey Eq. (23)); an adapted covariance lives on the other coordinates."""
        mask = np.zeros(self.n_params, dtype=bool)
        mask[self._idx_b.ravel()] = True
        return mask

    def shape(self, theta, draws) -> np.ndarray:
        """The stable noise of given raw draws ``(n, P)`` around ``theta``.

        What :meth:`sample` does to its diagonal Gaussian draws (Rey Eq. (19)-(23)),
        for draws from any distribution (e.g. an adapted covariance): the
        symmetric part of each kernel's velocity A-block is scaled by eta, the
        antisymmetric part and the other blocks are kept, and b follows from A.
        ``sample(rng, theta, n, scale) == shape(theta, DiagonalNoise(variances)
        .sample(rng, None, n, scale))`` bit for bit.
        """
        theta = as_float_array("theta", theta, ndim=1, shape=(self.n_params,))
        E = as_float_array("draws", draws, ndim=2, shape=(None, self.n_params))
        return self._shape(theta, E)

    def _shape(self, theta: np.ndarray, E: np.ndarray) -> np.ndarray:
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
