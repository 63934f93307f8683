"""PI² / PI^BB policy improvement for time-invariant GMR policies (ask/tell).

Implements Rey Algorithm 1 (PI^BB update, Rey Sec. 3.2) and, selectable, the
time-averaged PI² update of Buchli Table 1, with the options both papers use:
exploration annealing (Rey Alg. 1 line 11, or Buchli's gamma^n), elite reuse
(Buchli Sec. 5), the nominal policy as one of the rollouts (Rey Sec. 6) and
parameter bounds. The learner is backend-agnostic::

    learner = Pi2Learner(theta0, sampler, Pi2Config(...), control_matrix=policy.control_matrix)
    for _ in range(n_updates):
        thetas, eps = learner.ask()            # (N_r, P) each
        result = backend.run(thetas, ...)      # per-step costs, terminal costs, states
        record = learner.tell(result)          # one history record per update

The learner computes the control cost itself from the visited states (Rey Alg. 1
lines 15-17), so ``result`` holds

- ``costs``: ``{name: (N_r, n_steps)}`` or ``{name: (N_r, n_situations, n_steps)}``
  per-step immediate cost components q (already multiplied by whatever weight and
  time step the task defines);
- ``terminal``: ``{name: (N_r,)}`` / ``{name: (N_r, n_situations)}``, or one array
  (component name ``"terminal"``);
- ``states``: ``(N_r, n_steps, d)`` or ``(N_r, n_situations, n_steps, d)``: the
  state at which the policy was evaluated at each step (an array with
  ``n_steps + 1`` states along time is accepted: its last state, where no control
  is applied, is dropped). Needed when R != 0 or for the time-averaged update.

Situations (several start states per rollout, Rey Sec. 3.3) are summed.

Seeding: one root seed. The noise of rollout r in update u comes from
``SeedSequence(seed, spawn_key=(u, r, 0))`` -- exactly the stream
``SeedSequence(seed).spawn(...)[u].spawn(...)[r].spawn(...)[0]`` -- and backends
that need randomness get ``SeedSequence(seed, spawn_key=(u, r, 1))`` from
:meth:`Pi2Learner.rollout_seeds`. Nothing depends on a generator's running
state, so a learner restored with :meth:`Pi2Learner.from_state` draws
bit-identical noise.

Pure numpy; never imports Drake.
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from dsrl_drake.core.checks import as_float_array, check_int

__all__ = [
    "Pi2Config",
    "Pi2Learner",
    "RolloutResult",
    "exploration_scale",
    "cost_weights",
    "weights_entropy",
    "project_noise",
    "projection_matrix",
    "control_cost_per_step",
    "policy_basis_activation",
]

_UPDATES = ("pibb", "pi2")
_TEMPERATURES = ("range", "median")
_ANNEALINGS = ("rey", "decay", "none")
_RESERVED = ("control", "total")
_PINV_RTOL = 1e-10
_CHUNK_ENTRIES = 2**21  # max entries of one G chunk (N_r * S * T_chunk * n_out * P)
_STATE_FORMAT = "dsrl_drake.Pi2Learner/1"


# --------------------------------------------------------------------------------------
# Configuration
# --------------------------------------------------------------------------------------


def _is_number(v) -> bool:
    return isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(
        v, (bool, np.bool_))


def _check_number(name: str, v, *, lo=None, hi=None, lo_open=False) -> float:
    if not _is_number(v):
        raise TypeError(f"Pi2Config.{name} must be a number, got {type(v).__name__} {v!r}")
    v = float(v)
    if not math.isfinite(v):
        raise ValueError(f"Pi2Config.{name} must be finite, got {v}")
    if lo is not None and (v < lo or (lo_open and v == lo)):
        raise ValueError(f"Pi2Config.{name} must be {'>' if lo_open else '>='} {lo}, got {v}")
    if hi is not None and v > hi:
        raise ValueError(f"Pi2Config.{name} must be <= {hi}, got {v}")
    return v


def _check_int_field(name: str, v, minimum: int) -> int:
    if isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, np.integer)):
        raise TypeError(f"Pi2Config.{name} must be an integer, got {type(v).__name__} {v!r}")
    if int(v) < minimum:
        raise ValueError(f"Pi2Config.{name} must be >= {minimum}, got {v}")
    return int(v)


def _check_choice(name: str, v, choices) -> str:
    if not isinstance(v, str):
        raise TypeError(f"Pi2Config.{name} must be a string, one of {choices}, "
                        f"got {type(v).__name__} {v!r}")
    if v not in choices:
        raise ValueError(f"Pi2Config.{name} must be one of {choices}, got {v!r}")
    return v


def _check_float_or_seq(name: str, v, *, allow_none: bool):
    """float | None | sequence of floats -> float | None | tuple (JSON-friendly)."""
    if v is None and allow_none:
        return None
    if _is_number(v):
        return float(v)
    if isinstance(v, (str, bytes, Mapping)) or not isinstance(v, (Sequence, np.ndarray)):
        raise TypeError(f"Pi2Config.{name} must be a number or a sequence of numbers, "
                        f"got {type(v).__name__}")
    out = []
    for i, x in enumerate(v):
        if not _is_number(x):
            raise TypeError(f"Pi2Config.{name}[{i}] must be a number, got {x!r}")
        out.append(float(x))
    if not out:
        raise ValueError(f"Pi2Config.{name} must not be empty")
    return tuple(out)


@dataclass(frozen=True)
class Pi2Config:
    """Validated options of :class:`Pi2Learner` (all JSON/YAML-friendly).

    Parameters
    ----------
    n_rollouts
        Rollouts executed per update, N_r (the nominal one included when
        ``include_nominal``). Reused elites come on top.
    update
        ``"pibb"``: Rey Alg. 1 line 23, ``dtheta = sum_r P_r eps_r`` (raw noise).
        ``"pi2"``: time-averaged PI² of Buchli Table 1 (see :meth:`Pi2Learner.tell`).
    temperature
        Rule for lambda (per time step for ``"pi2"``), with S the rollout costs:
        ``"range"``: ``lambda = (max S - min S) / h`` (Rey Alg. 1 line 19, h = 10).
        ``"median"``: ``lambda = (median S - min S) / h``, the normalisation of the
        authors' published code, so that ``P_r ∝ exp(-h (S_r - min S)/(median S -
        min S))``; if more than half the costs tie at the minimum (median = min)
        it falls back to the range rule. Equal costs give uniform weights.
    h
        Eliteness / temperature divisor (the 10 of Rey Alg. 1 line 19).
    annealing
        Covariance multiplier per update n_iter = 1, 2, ...: ``"rey"``:
        ``alpha = max(1/n_iter, alpha_floor)`` (Rey Alg. 1 line 11);
        ``"decay"``: ``gamma^(n_iter - 1)`` (Buchli Table 1, gamma^(#updates so far);
        it replaces alpha, it never stacks on it); ``"none"``: 1.
    alpha_floor
        The 0.1 of Rey Alg. 1 line 11.
    gamma
        Buchli's decay (0.98 / 0.99 in Buchli Sec. 5; ERRATA: the "lambda = 0.99" of
        Sec. 5.2.2 is this gamma).
    n_elite
        Reuse the best ``n_elite`` rollouts of the previous update (Buchli Sec. 5):
        a reused rollout keeps its theta^r, its eps is recomputed relative to the
        current theta, its immediate/terminal costs and states are reused, and its
        control cost is recomputed with the current theta and eps.
    include_nominal
        Rollout 0 is the current (previous update's) nominal policy with eps = 0
        (Rey Sec. 6); it doubles as the evaluation of the history record.
    bounds
        ``None`` or ``(lower, upper)``, each ``None``, a number or a sequence of P
        numbers; sampled theta^r and the updated theta are clipped to them.
    R
        Control cost matrix: a number (``R * I``) or a sequence of P numbers (the
        diagonal). 0 disables the control cost (M then uses the Euclidean metric;
        M does not depend on the scale of R). Mixed zero/positive diagonals are
        rejected (R^-1 is needed).
    seed
        Root seed (non-negative integer).
    """

    n_rollouts: int = 10
    update: str = "pibb"
    temperature: str = "range"
    h: float = 10.0
    annealing: str = "rey"
    alpha_floor: float = 0.1
    gamma: float = 0.99
    n_elite: int = 0
    include_nominal: bool = False
    bounds: tuple | None = None
    R: float | tuple = 0.0
    seed: int = 0

    def __post_init__(self) -> None:
        s = object.__setattr__
        s(self, "n_rollouts", _check_int_field("n_rollouts", self.n_rollouts, 1))
        s(self, "update", _check_choice("update", self.update, _UPDATES))
        s(self, "temperature", _check_choice("temperature", self.temperature, _TEMPERATURES))
        s(self, "h", _check_number("h", self.h, lo=0.0, lo_open=True))
        s(self, "annealing", _check_choice("annealing", self.annealing, _ANNEALINGS))
        s(self, "alpha_floor", _check_number("alpha_floor", self.alpha_floor, lo=0.0, hi=1.0,
                                             lo_open=True))
        s(self, "gamma", _check_number("gamma", self.gamma, lo=0.0, hi=1.0, lo_open=True))
        s(self, "n_elite", _check_int_field("n_elite", self.n_elite, 0))
        if not isinstance(self.include_nominal, (bool, np.bool_)):
            raise TypeError(f"Pi2Config.include_nominal must be a bool, got "
                            f"{type(self.include_nominal).__name__} {self.include_nominal!r}")
        s(self, "include_nominal", bool(self.include_nominal))
        if self.include_nominal and self.n_rollouts < 2:
            raise ValueError("Pi2Config.n_rollouts must be >= 2 with include_nominal "
                             "(the nominal rollout plus at least one noisy rollout)")
        b = self.bounds
        if b is not None:
            if isinstance(b, (str, bytes, Mapping)) or not isinstance(b, (Sequence, np.ndarray)) \
                    or len(b) != 2:
                raise TypeError("Pi2Config.bounds must be None or a pair (lower, upper)")
            b = (_check_float_or_seq("bounds[0] (lower)", b[0], allow_none=True),
                 _check_float_or_seq("bounds[1] (upper)", b[1], allow_none=True))
            for side, v in zip(("lower", "upper"), b):
                if v is not None and any(math.isnan(x) for x in np.atleast_1d(v)):
                    raise ValueError(f"Pi2Config.bounds {side} contains NaN")
            s(self, "bounds", b)
        R = _check_float_or_seq("R", self.R, allow_none=False)
        r_arr = np.atleast_1d(np.asarray(R, dtype=float))
        if not np.all(np.isfinite(r_arr)) or np.any(r_arr < 0):
            raise ValueError(f"Pi2Config.R must be finite and non-negative, got {R}")
        if np.any(r_arr == 0) and np.any(r_arr > 0):
            raise ValueError("Pi2Config.R: a diagonal mixing zero and positive entries is not "
                             "supported (M needs R^-1); use all-positive or 0")
        s(self, "R", R)
        if not isinstance(self.seed, (int, np.integer)) or isinstance(self.seed, (bool, np.bool_)):
            raise TypeError(f"Pi2Config.seed must be an integer, got {self.seed!r}")
        if int(self.seed) < 0:
            raise ValueError(f"Pi2Config.seed must be >= 0, got {self.seed}")
        s(self, "seed", int(self.seed))

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> Pi2Config:
        """Build from a mapping (YAML/JSON); unknown keys are rejected by name."""
        if not isinstance(d, Mapping):
            raise TypeError(f"Pi2Config.from_dict needs a mapping, got {type(d).__name__}")
        fields = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(str(k) for k in d if k not in fields)
        if unknown:
            raise ValueError(f"unknown Pi2Config key(s) {unknown}; allowed keys: "
                             f"{sorted(fields)}")
        return cls(**dict(d))

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-friendly dict (tuples become lists); ``from_dict`` inverts it."""
        out = dataclasses.asdict(self)
        if self.bounds is not None:
            out["bounds"] = [list(v) if isinstance(v, tuple) else v for v in self.bounds]
        if isinstance(self.R, tuple):
            out["R"] = list(self.R)
        return out


def exploration_scale(n_iter: int, annealing: str = "rey", *, alpha_floor: float = 0.1,
                      gamma: float = 0.99) -> float:
    """Covariance multiplier of update ``n_iter`` (counted from 1).

    ``"rey"``: ``max(1/n_iter, alpha_floor)`` (Rey Alg. 1 line 11, ERRATA);
    ``"decay"``: ``gamma^(n_iter - 1)`` (Buchli Table 1: gamma^(#updates so far));
    ``"none"``: 1. The standard deviation is scaled by the square root.
    """
    n_iter = check_int("n_iter", n_iter, minimum=1)
    _check_choice("annealing", annealing, _ANNEALINGS)
    if annealing == "rey":
        return max(1.0 / n_iter, float(alpha_floor))
    if annealing == "decay":
        return float(gamma) ** (n_iter - 1)
    return 1.0


# --------------------------------------------------------------------------------------
# Weights
# --------------------------------------------------------------------------------------


def cost_weights(costs, rule: str = "range", h: float = 10.0):
    """Probability weights ``P = softmax(-S / lambda)`` of rollout costs (Rey Alg. 1 l. 19-22).

    Parameters
    ----------
    costs
        ``(..., N_r)`` costs S; rollouts along the last axis, any leading axes
        (e.g. time steps for the time-averaged update) are independent.
    rule
        ``"range"``: ``lambda = (max - min)/h``; ``"median"``: ``(median - min)/h``,
        falling back to the range when median == min (see :class:`Pi2Config`).
    h
        Divisor (10 in Rey Alg. 1).

    Returns
    -------
    weights : numpy.ndarray
        ``(..., N_r)``, non-negative, summing to 1 along the last axis. Computed
        as ``exp(-(S - min S)/lambda)`` normalised (the log-sum-exp shift), so no
        overflow; all-equal costs (lambda = 0) give uniform weights.
    lam : numpy.ndarray
        ``(...)`` the temperature (0 where the costs are all equal).
    n_failed : numpy.ndarray
        ``(...)`` number of non-finite costs. A non-finite cost is replaced by the
        worst finite cost of its row before weighting (so it never reaches theta
        as NaN/inf); a row with no finite cost gets uniform weights (the learner
        then skips the update).
    """
    _check_choice("temperature", rule, _TEMPERATURES)
    h = _check_number("h", h, lo=0.0, lo_open=True)
    S = np.asarray(costs, dtype=float)
    if S.ndim == 0 or S.shape[-1] == 0:
        raise ValueError(f"costs must have at least one rollout on the last axis, got {S.shape}")
    finite = np.isfinite(S)
    n_failed = (~finite).sum(axis=-1)
    worst = np.max(np.where(finite, S, -np.inf), axis=-1, keepdims=True)
    worst = np.where(np.isfinite(worst), worst, 0.0)
    Sf = np.where(finite, S, worst)
    smin = Sf.min(axis=-1, keepdims=True)
    spread = Sf.max(axis=-1, keepdims=True) - smin
    if rule == "median":
        med = np.median(Sf, axis=-1, keepdims=True) - smin
        spread = np.where(med > 0, med, spread)
    lam = spread / h
    pos = lam > 0
    z = np.where(pos, -(Sf - smin) / np.where(pos, lam, 1.0), 0.0)
    w = np.exp(z)
    w /= w.sum(axis=-1, keepdims=True)
    return w, lam[..., 0], n_failed


def weights_entropy(weights) -> np.ndarray:
    """Shannon entropy (nats) of weights along the last axis (log N_r when uniform)."""
    w = np.asarray(weights, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(w > 0, -w * np.log(np.where(w > 0, w, 1.0)), 0.0)
    return t.sum(axis=-1)


# --------------------------------------------------------------------------------------
# Projection M and control cost (Rey Alg. 1 lines 15-16)
# --------------------------------------------------------------------------------------


def _r_vector(R, n_params: int) -> np.ndarray:
    r = np.asarray(R, dtype=float)
    if r.ndim == 0:
        return np.full(n_params, float(r))
    if r.shape != (n_params,):
        raise ValueError(f"R must be a scalar or have shape ({n_params},), got {r.shape}")
    return r.copy()


def _metric_inverse(r: np.ndarray) -> np.ndarray:
    """Diagonal of R^-1 used in M; R = 0 (no control cost) uses the identity metric."""
    if np.all(r == 0):
        return np.ones_like(r)
    if np.any(r <= 0):
        raise ValueError("R must be all-positive (or all zero) to form M = R^-1 G^T (...)^-1 G")
    return 1.0 / r


def _sym_pinv_solve(A: np.ndarray, g: np.ndarray) -> np.ndarray:
    """``A^+ g`` for a batch of small symmetric PSD ``A (..., o, o)``.

    Eigenvalues below ``1e-10 *`` the largest are dropped. When every A is
    diagonal -- always the case for GMR control matrices with a diagonal R, whose
    rows have disjoint supports (Rey Eq. (9), (43)) -- the exact diagonal
    pseudo-inverse is used instead of a batched eigendecomposition.
    """
    o = A.shape[-1]
    off = ~np.eye(o, dtype=bool)
    if o == 1 or not np.any(A[..., off]):
        d = np.diagonal(A, axis1=-2, axis2=-1)
        dmax = d.max(axis=-1, keepdims=True)
        keep = (d > _PINV_RTOL * dmax) & (dmax > 0)
        return np.where(keep, g / np.where(keep, d, 1.0), 0.0)
    lam, V = np.linalg.eigh(A)
    lmax = lam[..., -1:]
    keep = (lam > _PINV_RTOL * lmax) & (lmax > 0)
    inv = np.where(keep, 1.0 / np.where(keep, lam, 1.0), 0.0)
    return (V @ (inv * (np.swapaxes(V, -1, -2) @ g[..., None])[..., 0])[..., None])[..., 0]


def _solve(G: np.ndarray, eps: np.ndarray, rinv: np.ndarray):
    """Row-normalised ``Gn``, ``A = Gn R^-1 Gn^T`` and ``y = A^+ (Gn eps)``.

    ``M eps = R^-1 Gn^T y``. M is invariant to an invertible scaling of G's rows,
    so rows are first scaled to unit max-abs entry (zero rows stay zero; tiny
    rows, e.g. where h^k ~ 1e-250, do not underflow).
    """
    rn = np.max(np.abs(G), axis=-1, keepdims=True)
    Gn = G / np.where(rn > 0, rn, 1.0)
    GnT = np.swapaxes(Gn, -1, -2)
    if np.all(rinv == rinv[0]):                      # R = r I: skip a (..., o, P) temporary
        A = (Gn @ GnT) * rinv[0]
    else:
        A = (Gn * rinv) @ GnT                        # (..., o, o)
    g = (Gn @ eps[..., None])[..., 0]                # (..., o)
    return Gn, A, _sym_pinv_solve(A, g)


def _project(G: np.ndarray, eps: np.ndarray, rinv: np.ndarray) -> np.ndarray:
    """``M eps`` for ``G (..., n_out, P)``, ``eps (..., P)`` (broadcast), R^-1 = diag(rinv).

    Uses ``M eps = R^-1 G^T (G R^-1 G^T)^+ (G eps)``: never forms the P x P matrix.
    The pseudo-inverse replaces the inverse where ``G R^-1 G^T`` is singular (rank
    deficient G, or G -> 0 far from all Gaussians where h^k underflows): M is then
    the R-orthogonal projection onto the row space of G that remains (``M = 0``
    for ``G = 0``), and ``M^2 = M`` still holds.
    """
    Gn, _, y = _solve(G, eps, rinv)
    return rinv * (np.swapaxes(Gn, -1, -2) @ y[..., None])[..., 0]


def project_noise(G, eps, R=1.0) -> np.ndarray:
    """``M eps`` with ``M = R^-1 G^T (G R^-1 G^T)^-1 G`` (Rey Alg. 1 line 15).

    Parameters
    ----------
    G
        ``(..., n_out, P)`` control matrices.
    eps
        ``(..., P)`` noise, broadcast against G's leading axes.
    R
        Scalar or ``(P,)`` diagonal of R (> 0; 0 means the identity metric).

    Returns
    -------
    numpy.ndarray
        ``(..., P)``. A pseudo-inverse replaces the inverse where
        ``G R^-1 G^T`` is singular (see :func:`_project`).
    """
    G = as_float_array("G", G, min_ndim=2)
    eps = as_float_array("eps", eps, min_ndim=1, shape=(G.shape[-1],))
    return _project(G, eps, _metric_inverse(_r_vector(R, G.shape[-1])))


def projection_matrix(G, R=1.0) -> np.ndarray:
    """The matrix ``M (..., P, P)`` itself (for tests and small problems only)."""
    G = as_float_array("G", G, min_ndim=2)
    P = G.shape[-1]
    eye = np.eye(P)
    cols = _project(G[..., None, :, :], eye, _metric_inverse(_r_vector(R, P)))  # (..., P, P)
    return np.swapaxes(cols, -1, -2)


def control_cost_per_step(G, theta, eps, R) -> np.ndarray:
    """``Upsilon_t = (theta + M_t eps)^T R (theta + M_t eps)`` (Rey Alg. 1 line 16).

    The control cost of a rollout is ``1/2 sum_t Upsilon_t`` (line 17), with eps
    the rollout's fixed noise (ERRATA: eps_r, not eps_{t_j,r}).

    Parameters
    ----------
    G
        ``(..., n_out, P)``.
    theta
        ``(P,)`` current parameters (policy parameterization: in ``delta`` form this
        is theta* = theta - theta^0 of Rey App. A).
    eps
        ``(..., P)``.
    R
        Scalar or ``(P,)`` diagonal (0: no control cost).
    """
    G = as_float_array("G", G, min_ndim=2)
    P = G.shape[-1]
    theta = as_float_array("theta", theta, ndim=1, shape=(P,))
    eps = as_float_array("eps", eps, min_ndim=1, shape=(P,))
    r = _r_vector(R, P)
    u = theta + _project(G, eps, _metric_inverse(r))
    return np.einsum("...p,p,...p->...", u, r, u)


class StructuredControl:
    """A control matrix that also offers structured products (no (..., n_out, P) arrays).

    Subclasses implement ``__call__(x) -> G`` and, on features ``F = prepare(x)``
    (computed once per batch of states), ``apply(F, v) -> G v``,
    ``apply_T(F, y) -> G^T y``, ``gram_diag(F, rinv) -> diag(G R^-1 G^T)`` (for
    control matrices whose Gram matrix is diagonal) and ``activation(F) -> (..., P)``.
    The learner then computes M eps = R^-1 G^T (G R^-1 G^T)^+ G eps and the control
    cost in O(K n_out n_in) per state instead of O(n_out P).
    """


class GmrControlModel(StructuredControl):
    """The control matrix of a ``GmrPolicy`` (Rey Eq. (8)-(9), (42)-(43)).

    States may carry extra integrated dimensions beyond ``n_in`` (they are ignored).
    Features are ``(x, h(x))``: the responsibilities are computed once per batch.
    """

    def __init__(self, policy):
        self.policy = policy
        self.n_in = int(policy.n_in)
        self.kernel = np.asarray(policy.param_layout().kernel, dtype=int)

    def __call__(self, x):
        return self.policy.control_matrix(np.asarray(x, dtype=float)[..., : self.n_in])

    def prepare(self, x):
        x = np.asarray(x, dtype=float)[..., : self.n_in]
        return x, self.policy.responsibilities(x)

    def apply(self, F, v):
        return self.policy.control_apply(F[0], v, h=F[1])

    def apply_T(self, F, y):
        return self.policy.control_apply_T(F[0], y, h=F[1])

    def gram_diag(self, F, rinv):
        return self.policy.control_gram_diag(F[0], rinv, h=F[1])

    def activation(self, F):
        return F[1][..., self.kernel]


def _diag_pinv(a: np.ndarray, g: np.ndarray) -> np.ndarray:
    """``A^+ g`` for diagonal ``A = diag(a)`` (entries below 1e-10 max dropped)."""
    amax = a.max(axis=-1, keepdims=True)
    keep = (a > _PINV_RTOL * amax) & (amax > 0)
    return np.where(keep, g / np.where(keep, a, 1.0), 0.0)


def policy_basis_activation(policy) -> Callable[[np.ndarray], np.ndarray]:
    """Basis activation per parameter for the time-averaged update.

    Returns ``x (..., d) -> (..., P)`` with entry p equal to ``h^k(x[..., :n_in])``
    for the kernel k of parameter p (``policy.param_layout().kernel``); extra
    integrated states beyond ``n_in`` are ignored.
    """
    kernel = np.asarray(policy.param_layout().kernel, dtype=int)
    n_in = int(policy.n_in)

    def activation(x):
        x = np.asarray(x, dtype=float)
        return np.asarray(policy.responsibilities(x[..., :n_in]))[..., kernel]

    return activation


# --------------------------------------------------------------------------------------
# Results
# --------------------------------------------------------------------------------------


@dataclass
class RolloutResult:
    """What a backend returns for a batch of rollouts (any object with these fields works).

    Attributes
    ----------
    costs
        ``{name: (N, T) or (N, S, T)}`` per-step immediate cost components.
    terminal
        ``{name: (N,) or (N, S)}`` terminal components, or one array, or None.
    states
        ``(N, T[+1], d)`` or ``(N, S, T[+1], d)`` visited states, or None.
    """

    costs: Mapping[str, Any] = dataclasses.field(default_factory=dict)
    terminal: Any = None
    states: Any = None


@dataclass
class _Batch:
    costs: dict[str, np.ndarray]      # (N, Sc, T)
    terminal: dict[str, np.ndarray]   # (N, St)
    states: np.ndarray | None         # (N, S, T, d)
    n_steps: int

    def take(self, idx) -> _Batch:
        return _Batch({k: v[idx] for k, v in self.costs.items()},
                      {k: v[idx] for k, v in self.terminal.items()},
                      None if self.states is None else self.states[idx], self.n_steps)

    def signature(self):
        return ({k: v.shape[1:] for k, v in self.costs.items()},
                {k: v.shape[1:] for k, v in self.terminal.items()},
                None if self.states is None else self.states.shape[1:])


def _get(result, key):
    if isinstance(result, Mapping):
        return result.get(key)
    return getattr(result, key, None)


def _parse_result(result, n_rows: int, name: str = "result") -> _Batch:
    if isinstance(result, Mapping):
        unknown = set(result) - {"costs", "terminal", "states"}
        if unknown:
            raise ValueError(f"{name} has unknown keys {sorted(unknown)}; expected 'costs', "
                             "'terminal', 'states'")
    elif not any(hasattr(result, k) for k in ("costs", "terminal", "states")):
        raise TypeError(f"{name} must be a mapping or an object with costs/terminal/states, "
                        f"got {type(result).__name__}")
    costs_in = _get(result, "costs") or {}
    if not isinstance(costs_in, Mapping):
        raise TypeError(f"{name}.costs must be a dict of per-step cost components")
    costs: dict[str, np.ndarray] = {}
    T = None
    for k, v in costs_in.items():
        k = str(k)
        if k in _RESERVED:
            raise ValueError(f"{name}.costs uses the reserved component name {k!r}")
        a = as_float_array(f"{name}.costs[{k!r}]", v, ndim=(2, 3), finite=False)
        if a.shape[0] != n_rows:
            raise ValueError(f"{name}.costs[{k!r}] has {a.shape[0]} rollouts, expected {n_rows}")
        if a.ndim == 2:
            a = a[:, None, :]
        if T is None:
            T = a.shape[-1]
        elif a.shape[-1] != T:
            raise ValueError(f"{name}.costs components disagree on n_steps ({a.shape[-1]} vs {T})")
        costs[k] = a
    term_in = _get(result, "terminal")
    terminal: dict[str, np.ndarray] = {}
    if term_in is not None:
        items = term_in.items() if isinstance(term_in, Mapping) else [("terminal", term_in)]
        for k, v in items:
            k = str(k)
            if k in _RESERVED or k in costs:
                raise ValueError(f"{name}.terminal component {k!r} clashes with a reserved or "
                                 "per-step component name")
            a = as_float_array(f"{name}.terminal[{k!r}]", v, ndim=(1, 2), finite=False)
            if a.shape[0] != n_rows:
                raise ValueError(f"{name}.terminal[{k!r}] has {a.shape[0]} rollouts, "
                                 f"expected {n_rows}")
            terminal[k] = a[:, None] if a.ndim == 1 else a
    states = _get(result, "states")
    if states is not None:
        st = as_float_array(f"{name}.states", states, ndim=(3, 4), finite=False)
        if st.ndim == 3:
            st = st[:, None]
        if st.shape[0] != n_rows:
            raise ValueError(f"{name}.states has {st.shape[0]} rollouts, expected {n_rows}")
        if T is None:
            T = st.shape[2]
        elif st.shape[2] == T + 1:
            st = st[:, :, :T]
        elif st.shape[2] != T:
            raise ValueError(f"{name}.states has {st.shape[2]} time steps; the per-step costs "
                             f"have {T} (states must have n_steps or n_steps + 1)")
        S = st.shape[1]
        for k, a in list(costs.items()) + list(terminal.items()):
            if a.shape[1] not in (1, S):
                raise ValueError(f"{name} component {k!r} has {a.shape[1]} situations, the "
                                 f"states have {S}")
        states = st
    if not costs and not terminal:
        raise ValueError(f"{name} holds no cost components")
    return _Batch(costs, terminal, states, 0 if T is None else T)


# --------------------------------------------------------------------------------------
# The learner
# --------------------------------------------------------------------------------------


def _n_rows(result) -> int:
    for key in ("costs", "terminal", "states"):
        v = _get(result, key)
        if v is None:
            continue
        if isinstance(v, Mapping):
            if not v:
                continue
            v = next(iter(v.values()))
        return int(np.shape(v)[0]) if np.ndim(v) else 1
    raise ValueError("result holds no cost components")


def _to_py(v):
    if isinstance(v, (np.floating, float)):
        return float(v)
    if isinstance(v, (np.integer,)):
        return int(v)
    if isinstance(v, np.bool_):
        return bool(v)
    return v


class Pi2Learner:
    """Ask/tell PI² / PI^BB learner (Rey Alg. 1; Buchli Table 1).

    Parameters
    ----------
    theta0
        ``(P,)`` initial parameters (policy parameterization; 0 for ``delta``).
    sampler
        A :class:`dsrl_drake.learning.exploration.NoiseSampler`.
    config
        :class:`Pi2Config` or a mapping for :meth:`Pi2Config.from_dict`.
    control_matrix
        ``x (..., d) -> G (..., n_out, P)``, batched (e.g. ``policy.control_matrix``
        or :meth:`from_policy`). Required when R != 0 or ``update == "pi2"``.
    basis_activation
        ``x (..., d) -> (..., P)`` activation of each parameter's basis function
        (:func:`policy_basis_activation`); required for ``update == "pi2"``.

    Raises
    ------
    ValueError
        For a sampler with ``requires_convex_update`` (stable exploration)
        combined with the time-averaged update or with bounds: both break the
        convex-combination argument of Rey Eq. (28).
    """

    def __init__(self, theta0, sampler, config: Pi2Config | Mapping | None = None,
                 control_matrix: Callable | None = None,
                 basis_activation: Callable | None = None) -> None:
        if config is None:
            config = Pi2Config()
        elif isinstance(config, Mapping):
            config = Pi2Config.from_dict(config)
        elif not isinstance(config, Pi2Config):
            raise TypeError(f"config must be a Pi2Config or a mapping, got "
                            f"{type(config).__name__}")
        self.config = config
        theta0 = as_float_array("theta0", theta0, ndim=1)
        P = theta0.size
        if P == 0:
            raise ValueError("theta0 must not be empty")
        if not callable(getattr(sampler, "sample", None)):
            raise TypeError(f"sampler must have a sample(rng, theta, n, scale) method, got "
                            f"{type(sampler).__name__}")
        n_s = getattr(sampler, "n_params", None)
        if n_s is not None and int(n_s) != P:
            raise ValueError(f"sampler has n_params = {n_s}, theta0 has {P} parameters")
        if getattr(sampler, "requires_convex_update", False):
            if config.update != "pibb":
                raise ValueError(
                    f"{type(sampler).__name__} (stable exploration) needs the PI^BB update: the "
                    "time-averaged PI² update is not a convex combination of the sampled "
                    "parameters and breaks Rey Eq. (28); use update='pibb'")
            if config.bounds is not None:
                raise ValueError(
                    f"{type(sampler).__name__} (stable exploration) cannot be combined with "
                    "bounds: clipping breaks the convex-combination argument of Rey Eq. (28)")
        self.sampler = sampler
        self._r = _r_vector(config.R, P)
        self._rinv = _metric_inverse(self._r)
        self._has_control_cost = bool(np.any(self._r > 0))
        if self._has_control_cost and control_matrix is None:
            raise ValueError("control_matrix is required when R != 0 (the learner computes the "
                             "control cost from G(x_t), Rey Alg. 1 lines 15-17)")
        if config.update == "pi2":
            if control_matrix is None:
                raise ValueError("update='pi2' needs control_matrix (for M_{t,r})")
            if basis_activation is None:
                raise ValueError("update='pi2' needs basis_activation (the per-parameter "
                                 "weights w_{j,t_i} of Buchli Table 1); see "
                                 "policy_basis_activation")
        self.control_matrix = control_matrix
        self.basis_activation = basis_activation
        lo, hi = np.full(P, -np.inf), np.full(P, np.inf)
        if config.bounds is not None:
            for arr, v, side in ((lo, config.bounds[0], "lower"), (hi, config.bounds[1], "upper")):
                if v is None:
                    continue
                v = np.asarray(v, dtype=float)
                if v.ndim == 1 and v.shape != (P,):
                    raise ValueError(f"Pi2Config.bounds {side} has {v.size} entries, theta has {P}")
                arr[:] = v
            if np.any(lo > hi):
                raise ValueError("Pi2Config.bounds: lower > upper for parameters "
                                 f"{np.flatnonzero(lo > hi).tolist()}")
            if np.any(theta0 < lo) or np.any(theta0 > hi):
                raise ValueError("theta0 lies outside Pi2Config.bounds at parameters "
                                 f"{np.flatnonzero((theta0 < lo) | (theta0 > hi)).tolist()}")
        self._lo, self._hi = lo, hi
        self._theta0 = theta0.copy()
        self._theta = theta0.copy()
        self._update = 0
        self._history: list[dict[str, Any]] = []
        self._pending: tuple[np.ndarray, np.ndarray] | None = None
        self._elite_thetas = np.zeros((0, P))
        self._elite_batch: _Batch | None = None
        self._components: tuple[str, ...] | None = None

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_policy(cls, policy, sampler, config: Pi2Config | Mapping | None = None
                    ) -> Pi2Learner:
        """Learner for a ``GmrPolicy``: theta0 = ``policy.theta``, G from
        ``policy.control_matrix`` and activations from ``policy.responsibilities``
        (states may carry extra integrated dimensions beyond ``n_in``)."""
        return cls(policy.theta, sampler, config, control_matrix=GmrControlModel(policy),
                   basis_activation=policy_basis_activation(policy))

    # --------------------------------------------------------------------- properties
    @property
    def theta(self) -> np.ndarray:
        """Current parameters ``(P,)`` (a copy)."""
        return self._theta.copy()

    @property
    def theta0(self) -> np.ndarray:
        return self._theta0.copy()

    @property
    def n_params(self) -> int:
        return self._theta.size

    @property
    def update_index(self) -> int:
        """Number of updates performed so far (the next ask() is update ``update_index``)."""
        return self._update

    @property
    def history(self) -> list[dict[str, Any]]:
        """One flat record per update (see :meth:`tell`)."""
        return [dict(r) for r in self._history]

    @property
    def components(self) -> tuple[str, ...] | None:
        """Cost component names seen so far (immediate, terminal, ``control``, ``total``)."""
        return self._components

    @property
    def n_elite_available(self) -> int:
        return self._elite_thetas.shape[0]

    def exploration_scale(self, update_index: int | None = None) -> float:
        """alpha (covariance multiplier) of update ``update_index`` (default: the next)."""
        u = self._update if update_index is None else check_int("update_index", update_index,
                                                                minimum=0)
        c = self.config
        return exploration_scale(u + 1, c.annealing, alpha_floor=c.alpha_floor, gamma=c.gamma)

    # ---------------------------------------------------------------------- ask/tell
    def _clip(self, theta: np.ndarray) -> np.ndarray:
        return np.clip(theta, self._lo, self._hi)

    def _noise_seed(self, u: int, r: int) -> np.random.SeedSequence:
        return np.random.SeedSequence(self.config.seed, spawn_key=(u, r, 0))

    def rollout_seeds(self) -> list[np.random.SeedSequence]:
        """Per-rollout seeds of the current update for stochastic backends
        (``SeedSequence(seed, spawn_key=(u, r, 1))``), independent of the noise streams."""
        u = self._update
        return [np.random.SeedSequence(self.config.seed, spawn_key=(u, r, 1))
                for r in range(self.config.n_rollouts)]

    def ask(self) -> tuple[np.ndarray, np.ndarray]:
        """Parameter vectors to roll out in the current update.

        Returns
        -------
        thetas : numpy.ndarray
            ``(N_r, P)`` ``theta^r = clip(theta + eps^r)`` (Rey Alg. 1 line 13).
            With ``include_nominal``, row 0 is theta itself.
        eps : numpy.ndarray
            ``(N_r, P)`` the effective noise ``theta^r - theta`` (equal to the sampled
            noise unless clipped), ``eps ~ N(0, alpha Sigma_eps)``.

        Repeated calls before :meth:`tell` return the same batch. Reused elites are
        not part of it (they are not rolled out again).
        """
        if self._pending is None:
            c = self.config
            u = self._update
            alpha = self.exploration_scale()
            P = self.n_params
            thetas = np.empty((c.n_rollouts, P))
            first = 0
            if c.include_nominal:
                thetas[0] = self._theta
                first = 1
            for r in range(first, c.n_rollouts):
                rng = np.random.default_rng(self._noise_seed(u, r))
                e = np.asarray(self.sampler.sample(rng, self._theta.copy(), 1, alpha), float)
                if e.shape != (1, P):
                    raise ValueError(f"sampler returned shape {e.shape}, expected (1, {P})")
                thetas[r] = self._clip(self._theta + e[0])
            eps = thetas - self._theta
            if c.include_nominal:
                eps[0] = 0.0
            self._pending = (thetas, eps)
        thetas, eps = self._pending
        return thetas.copy(), eps.copy()

    # -- cost bookkeeping ---------------------------------------------------------
    def _chunks(self, states: np.ndarray, P: int):
        """Yield ``(t0, t1, x_chunk)`` over time, bounding G's memory."""
        N, S, T, _ = states.shape
        if T == 0:
            return
        g0 = np.asarray(self.control_matrix(np.zeros((1, 1, 1, states.shape[-1]))))
        if g0.ndim != 5 or g0.shape[-1] != P:
            raise ValueError(f"control_matrix(x (..., d)) must return (..., n_out, {P}); got "
                             f"shape {g0.shape} for x of shape (1, 1, 1, {states.shape[-1]})")
        n_out = g0.shape[-2]
        step = max(1, _CHUNK_ENTRIES // max(1, N * S * n_out * P))
        for t0 in range(0, T, step):
            t1 = min(T, t0 + step)
            yield t0, t1, states[:, :, t0:t1]

    def _G(self, x: np.ndarray):
        """G at finite states (non-finite states -- diverged rollouts -- give G = 0 and
        ``ok = False``; the callables never see NaN)."""
        ok = np.all(np.isfinite(x), axis=-1)
        xs = x if ok.all() else np.where(ok[..., None], x, 0.0)
        G = np.asarray(self.control_matrix(xs), dtype=float)
        if np.isfinite(G).all():
            return G, ok, xs
        ok &= np.all(np.isfinite(G), axis=(-2, -1))
        return np.where(ok[..., None, None], G, 0.0), ok, xs

    def _control_steps(self, states: np.ndarray | None, eps: np.ndarray, n_steps: int,
                       n_rows: int) -> np.ndarray:
        """``Upsilon (N, S, T)`` for all rollouts (Rey Alg. 1 line 16)."""
        if not self._has_control_cost:
            S = 1 if states is None else states.shape[1]
            return np.zeros((n_rows, S, n_steps))
        if states is None:
            raise ValueError("result.states is required when R != 0 (control cost from G(x_t))")
        N, S, T, _ = states.shape
        ups = np.empty((N, S, T))
        e = eps[:, None, None, :]
        th = self._theta
        thRth = float(th @ (self._r * th))
        if isinstance(self.control_matrix, StructuredControl):
            cm = self.control_matrix
            ok = np.all(np.isfinite(states), axis=-1)
            xs = np.where(ok[..., None], states, 0.0)
            F = cm.prepare(xs)
            a = cm.gram_diag(F, self._rinv)                           # (N, S, T, o)
            y = _diag_pinv(a, cm.apply(F, e))
            val = (thRth + 2.0 * np.sum(cm.apply(F, th) * y, axis=-1)
                   + np.sum(a * y * y, axis=-1))
            return np.where(ok, val, np.nan)
        for t0, t1, x in self._chunks(states, self.n_params):
            G, ok, _ = self._G(x)
            # (theta + M eps)^T R (theta + M eps) with M eps = R^-1 Gn^T y:
            # = theta^T R theta + 2 (Gn theta).y + y.(A y), no (..., P) temporaries
            Gn, A, y = _solve(G, e, self._rinv)
            val = (thRth + 2.0 * np.sum((Gn @ th) * y, axis=-1)
                   + np.sum(y * (A @ y[..., None])[..., 0], axis=-1))
            ups[:, :, t0:t1] = np.where(ok, val, np.nan)
        return ups

    def _components_of(self, batch: _Batch, control_steps: np.ndarray) -> dict[str, np.ndarray]:
        comp = {k: v.sum(axis=(1, 2)) for k, v in batch.costs.items()}
        comp.update({k: v.sum(axis=1) for k, v in batch.terminal.items()})
        comp["control"] = 0.5 * control_steps.sum(axis=(1, 2))
        comp["total"] = sum(v for k, v in comp.items())
        return comp

    def noiseless_costs(self, result, theta=None) -> dict[str, np.ndarray]:
        """Cost components ``{name: (n,)}`` of noiseless rollouts of ``theta``.

        With eps = 0 the control cost is ``1/2 sum_t theta^T R theta`` (Rey Alg. 1
        line 16) summed over the situations and steps of the result, so states are
        not needed. ``theta`` defaults to the current one.
        """
        th = self._theta if theta is None else as_float_array("theta", theta, ndim=1,
                                                              shape=(self.n_params,))
        return self._noiseless_components(result, float(th @ (self._r * th)))

    def _noiseless_components(self, result, quad: float) -> dict[str, np.ndarray]:
        batch = _parse_result(result, _n_rows(result), "noiseless")
        S = max([v.shape[1] for v in batch.costs.values()]
                + [v.shape[1] for v in batch.terminal.values()]
                + ([batch.states.shape[1]] if batch.states is not None else []))
        n = next(iter(list(batch.costs.values()) + list(batch.terminal.values()))).shape[0]
        return self._components_of(batch, np.full((n, S, batch.n_steps), quad))

    def tell(self, result, noiseless=None) -> dict[str, Any]:
        """Update theta from the costs of the rollouts of the last :meth:`ask`.

        Steps (Rey Alg. 1 lines 15-24):

        1. Append the reused elites (``n_elite``), eps recomputed as theta^r - theta.
        2. Control cost ``1/2 sum_t Upsilon_{t,r}``, ``Upsilon = (theta + M_{t,r} eps_r)^T
           R (theta + M_{t,r} eps_r)``, ``M = R^-1 G^T (G R^-1 G^T)^-1 G`` with G at the
           visited states (pseudo-inverse where singular).
        3. ``S_r = terminal + sum_t q_t + control``; weights ``P = softmax(-S/lambda)``
           (:func:`cost_weights`; non-finite S counted in ``n_failed`` and treated
           as the worst finite cost; if every S is non-finite the update is skipped).
        4. ``"pibb"``: ``dtheta = sum_r P_r eps_r``.
           ``"pi2"`` (Buchli Table 1): per step i the cost-to-go
           ``S_{i,r} = terminal + sum_{j>=i} (q_j + Upsilon_j / 2)``, its own
           ``lambda_i`` and ``P_{i,r}``; ``dtheta_i = sum_r P_{i,r} M_{t_i,r} eps_r``;
           ``[dtheta]_j = sum_i (N-i) w_{j,i} [dtheta_i]_j / sum_i (N-i) w_{j,i}``
           with ``N = n_steps``, i = 0..N-1, and ``w_{j,i} = sum_r P_{i,r} a_j(x_{i,r})``
           the basis activation of parameter j (``h^k(x)`` for kernel k) averaged
           over the rollouts with the step's weights (the DMP basis of Buchli is
           the same for every rollout; a GMR's depends on the visited state).
           Situations add up: their activations and projected noises enter the
           sums with the same time weight. Parameters never active get 0.
        5. ``theta <- clip(theta + dtheta)``; keep the best ``n_elite`` finite
           rollouts (new and reused) for the next update.

        Parameters
        ----------
        result
            :class:`RolloutResult` (or mapping / object) for the ``N_r`` rows of ask().
        noiseless
            Optional result of a noiseless rollout of the current theta (before this
            update); fills the record's ``<component>/noiseless`` fields. With
            ``include_nominal`` the nominal rollout fills them instead.

        Returns
        -------
        dict
            The history record (flat, JSON/CSV-friendly): ``update`` (0-based),
            ``alpha``, ``lambda`` (lambda of the whole-trajectory costs; step 0
            for ``"pi2"``), ``weights_entropy``, ``n_failed``, ``skipped``,
            ``n_rollouts`` (rows used, elites included), ``n_elite_reused``,
            ``theta_quad`` (``theta^T R theta`` of the theta this update started
            from), ``delta_theta_norm``, and for every component (immediate,
            terminal, ``control``, ``total``): ``<c>/noiseless`` (the rollout of
            the theta the update started from -- the nominal, or ``noiseless``, or
            :meth:`attach_noiseless`; NaN otherwise), ``<c>/mean`` and
            ``<c>/median`` over the N_r rollouts executed in this update (finite
            values only).
        """
        if self._pending is None:
            raise RuntimeError("tell() called without a pending ask()")
        c = self.config
        thetas_new, eps_new = self._pending
        N_new = thetas_new.shape[0]
        batch = _parse_result(result, N_new)
        names = tuple(batch.costs) + tuple(batch.terminal) + _RESERVED
        if self._components is not None and names != self._components:
            raise ValueError(f"result components {names[:-2]} differ from earlier updates' "
                             f"{self._components[:-2]}")
        # 1. elites
        n_reuse = self.n_elite_available
        if n_reuse:
            eb = self._elite_batch
            if eb.signature() != batch.signature():
                raise ValueError("elite reuse needs results of identical structure (components, "
                                 "situations, n_steps, states) in every update")
            batch_all = _Batch(
                {k: np.concatenate([v, eb.costs[k]]) for k, v in batch.costs.items()},
                {k: np.concatenate([v, eb.terminal[k]]) for k, v in batch.terminal.items()},
                None if batch.states is None else np.concatenate([batch.states, eb.states]),
                batch.n_steps)
            thetas_all = np.concatenate([thetas_new, self._elite_thetas])
        else:
            batch_all, thetas_all = batch, thetas_new
        eps_all = thetas_all - self._theta
        if c.include_nominal:
            eps_all[0] = 0.0
        N = thetas_all.shape[0]
        # 2-3. costs
        ups = self._control_steps(batch_all.states, eps_all, batch_all.n_steps, N)
        comp = self._components_of(batch_all, ups)
        S_tot = comp["total"]
        w, lam, n_failed = cost_weights(S_tot, c.temperature, c.h)
        skipped = bool(n_failed == N)
        # 4. update
        if skipped:
            dtheta = np.zeros(self.n_params)
        elif c.update == "pibb":
            dtheta = w @ eps_all
        else:
            dtheta, lam, w = self._time_averaged(batch_all, ups, eps_all)
        theta_before = self._theta
        quad = float(theta_before @ (self._r * theta_before))
        self._theta = self._clip(theta_before + dtheta)
        # record
        record: dict[str, Any] = {
            "update": self._update,
            "alpha": self.exploration_scale(),
            "lambda": float(lam),
            "weights_entropy": float(weights_entropy(w)),
            "n_failed": int(n_failed),
            "skipped": skipped,
            "n_rollouts": int(N),
            "n_elite_reused": int(n_reuse),
            "theta_quad": quad,
            "delta_theta_norm": float(np.linalg.norm(self._theta - theta_before)),
        }
        nominal = None
        if c.include_nominal:
            nominal = {k: float(v[0]) for k, v in comp.items()}
        elif noiseless is not None:
            nominal = {k: float(v[0]) for k, v in
                       self.noiseless_costs(noiseless, theta_before).items()}
        with np.errstate(all="ignore"):
            for k in names:
                vals = comp[k][:N_new]
                vals = vals[np.isfinite(vals)]
                record[f"{k}/noiseless"] = math.nan if nominal is None else nominal[k]
                record[f"{k}/mean"] = float(vals.mean()) if vals.size else math.nan
                record[f"{k}/median"] = float(np.median(vals)) if vals.size else math.nan
        self._history.append(record)
        self._components = names
        # 5. elites for the next update
        if c.n_elite:
            finite = np.flatnonzero(np.isfinite(S_tot))
            order = finite[np.argsort(S_tot[finite], kind="stable")][: c.n_elite]
            self._elite_thetas = thetas_all[order].copy()
            self._elite_batch = batch_all.take(order)
        self._update += 1
        self._pending = None
        return dict(record)

    def _time_averaged(self, batch: _Batch, ups: np.ndarray, eps: np.ndarray):
        """Buchli Table 1 time-averaged update; returns (dtheta, lambda_0, P_0)."""
        if batch.states is None:
            raise ValueError("update='pi2' needs result.states (M_{t,r} and h^k(x_t))")
        N, S, T, _ = batch.states.shape
        P = self.n_params
        q = np.zeros((N, T))
        for v in batch.costs.values():
            q += v.sum(axis=1)
        term = np.zeros(N)
        for v in batch.terminal.values():
            term += v.sum(axis=1)
        step = q + 0.5 * ups.sum(axis=1)                              # (N, T)
        ctg = term[:, None] + np.cumsum(step[:, ::-1], axis=1)[:, ::-1]  # (N, T)
        Pw, lam, _ = cost_weights(ctg.T, self.config.temperature, self.config.h)  # (T, N)
        num = np.zeros(P)
        den = np.zeros(P)
        e = eps[:, None, None, :]
        structured = isinstance(self.control_matrix, StructuredControl)
        for t0, t1, x in self._chunks(batch.states, P):
            if structured:
                cm = self.control_matrix
                ok = np.all(np.isfinite(x), axis=-1)
                xs = np.where(ok[..., None], x, 0.0)
                F = cm.prepare(xs)
                y = _diag_pinv(cm.gram_diag(F, self._rinv), cm.apply(F, e))
                Me = np.where(ok[..., None], self._rinv * cm.apply_T(F, y), 0.0)
                act = cm.activation(F)
            else:
                G, ok, xs = self._G(x)
                Me = np.where(ok[..., None], _project(G, e, self._rinv), 0.0)  # (N, S, Tc, P)
                act = np.asarray(self.basis_activation(xs), dtype=float)
            if act.shape != x.shape[:-1] + (P,):
                raise ValueError(f"basis_activation must return (..., {P}), got {act.shape}")
            act = np.where(ok[..., None] & np.isfinite(act), act, 0.0)
            Pc = Pw[t0:t1]                                             # (Tc, N)
            dth = np.einsum("tr,rstp->stp", Pc, Me)                    # (S, Tc, P)
            wj = np.einsum("tr,rstp->stp", Pc, act)                    # (S, Tc, P)
            tw = (T - np.arange(t0, t1)).astype(float)                 # (N - i)
            num += np.einsum("t,stp->p", tw, wj * dth)
            den += np.einsum("t,stp->p", tw, wj)
        dtheta = np.where(den > 0, num / np.where(den > 0, den, 1.0), 0.0)
        if T == 0:
            return dtheta, 0.0, np.full(N, 1.0 / N)
        return dtheta, float(lam[0]), Pw[0]

    def attach_noiseless(self, result, update: int = -1) -> dict[str, Any]:
        """Fill ``<c>/noiseless`` of history record ``update`` from a noiseless rollout.

        The rollout must be of the theta that update started from (the learner's
        ``theta`` before that ``tell``: ``theta0`` for update 0, the result of
        update u-1 for update u); its control cost uses the record's
        ``theta_quad``. Returns the updated record.
        """
        if not self._history:
            raise ValueError("no history record to attach a noiseless evaluation to")
        rec = self._history[update]
        comp = self._noiseless_components(result, float(rec["theta_quad"]))
        for k, v in comp.items():
            key = f"{k}/noiseless"
            if key not in rec:
                raise ValueError(f"noiseless component {k!r} is not in the record (components "
                                 f"{self._components})")
            rec[key] = float(v[0])
        return dict(rec)

    # ----------------------------------------------------------------- checkpoints
    def state(self) -> dict[str, Any]:
        """Checkpoint as a flat dict of numpy arrays and plain values (npz/JSON-able).

        ``np.savez(path, **learner.state())`` then ``np.load(path, allow_pickle=False)``
        round-trips; so does JSON after ``.tolist()`` of the arrays. The pending
        ask is not saved: it is re-drawn identically from (seed, update).
        """
        st: dict[str, Any] = {
            "format": _STATE_FORMAT,
            "config_json": json.dumps(self.config.to_dict()),
            "theta": self._theta.copy(),
            "theta0": self._theta0.copy(),
            "update": int(self._update),
            "history_json": json.dumps([{k: _to_py(v) for k, v in r.items()}
                                        for r in self._history]),
            "components_json": json.dumps(None if self._components is None
                                          else list(self._components)),
            "elite_thetas": self._elite_thetas.copy(),
        }
        eb = self._elite_batch
        if eb is not None and self._elite_thetas.shape[0]:
            st["elite_cost_names_json"] = json.dumps(list(eb.costs))
            st["elite_terminal_names_json"] = json.dumps(list(eb.terminal))
            st["elite_n_steps"] = int(eb.n_steps)
            for i, v in enumerate(eb.costs.values()):
                st[f"elite_cost_{i}"] = v.copy()
            for i, v in enumerate(eb.terminal.values()):
                st[f"elite_terminal_{i}"] = v.copy()
            if eb.states is not None:
                st["elite_states"] = eb.states.copy()
        return st

    @classmethod
    def from_state(cls, state: Mapping[str, Any], sampler,
                   control_matrix: Callable | None = None,
                   basis_activation: Callable | None = None) -> Pi2Learner:
        """Restore a learner written by :meth:`state` (dict or loaded ``.npz``)."""

        def get(key, default=None):
            if key not in state:
                if default is not None:
                    return default
                raise ValueError(f"learner state is missing {key!r}")
            v = state[key]
            if isinstance(v, np.ndarray) and v.ndim == 0:
                v = v.item()
            return v

        fmt = str(get("format"))
        if fmt != _STATE_FORMAT:
            raise ValueError(f"not a Pi2Learner state (format {fmt!r}, expected "
                             f"{_STATE_FORMAT!r})")
        config = Pi2Config.from_dict(json.loads(str(get("config_json"))))
        obj = cls(np.asarray(state["theta0"], dtype=float), sampler, config,
                  control_matrix=control_matrix, basis_activation=basis_activation)
        obj._theta = np.array(state["theta"], dtype=float)
        obj._update = int(get("update"))
        obj._history = [dict(r) for r in json.loads(str(get("history_json")))]
        comps = json.loads(str(get("components_json")))
        obj._components = None if comps is None else tuple(comps)
        elite = np.array(state["elite_thetas"], dtype=float).reshape(-1, obj.n_params)
        obj._elite_thetas = elite
        if elite.shape[0]:
            cn = json.loads(str(get("elite_cost_names_json")))
            tn = json.loads(str(get("elite_terminal_names_json")))
            costs = {k: np.array(state[f"elite_cost_{i}"], dtype=float) for i, k in enumerate(cn)}
            term = {k: np.array(state[f"elite_terminal_{i}"], dtype=float)
                    for i, k in enumerate(tn)}
            states = (np.array(state["elite_states"], dtype=float) if "elite_states" in state
                      else None)
            obj._elite_batch = _Batch(costs, term, states, int(get("elite_n_steps")))
        return obj

    def __repr__(self) -> str:
        c = self.config
        return (f"Pi2Learner(P={self.n_params}, update={c.update!r}, n_rollouts={c.n_rollouts}, "
                f"updates_done={self._update})")
