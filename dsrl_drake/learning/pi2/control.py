"""Control matrices G(x) for the learner and the projection of the noise at visited states.

:class:`StructuredControl` is the interface of control matrices that offer structured
products (:class:`GmrControlModel` for a ``GmrPolicy``,
:class:`~dsrl_drake.learning.dmp.DmpControl` for a DMP); any callable ``x -> G`` works
as a dense one. :func:`project_states` is the one place where ``M_{t,r} eps_r`` and the
control cost ``(theta + M eps)^T R (theta + M eps)`` (Rey Alg. 1 lines 15-16) are
computed from either kind, for the control cost and the time-averaged update alike.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable, Iterator

import numpy as np

from dsrl_drake.learning.pi2.projection import diag_pinv, solve_projection

__all__ = ["CHUNK_ENTRIES", "GmrControlModel", "StateProjection", "StructuredControl",
           "policy_basis_activation", "project_states", "time_chunks"]

#: Max entries of one dense G chunk (N_r * S * T_chunk * n_out * P).
CHUNK_ENTRIES = 2**21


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

    def __init__(self, policy) -> None:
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


# --------------------------------------------------------------- states -> M eps
def time_chunks(control_matrix, states: np.ndarray, n_params: int, *, whole: bool = False
                ) -> Iterator[tuple[int, int, np.ndarray]]:
    """Yield ``(t0, t1, states[:, :, t0:t1])`` over time, bounding a dense G's memory
    (:data:`CHUNK_ENTRIES`); ``whole``: one chunk (structured products need no G)."""
    N, S, T, d = states.shape
    if T == 0:
        return
    if whole:
        yield 0, T, states
        return
    g0 = np.asarray(control_matrix(np.zeros((1, 1, 1, d))))
    if g0.ndim != 5 or g0.shape[-1] != n_params:
        raise ValueError(f"control_matrix(x (..., d)) must return (..., n_out, {n_params}); got "
                         f"shape {g0.shape} for x of shape (1, 1, 1, {d})")
    n_out = g0.shape[-2]
    step = max(1, CHUNK_ENTRIES // max(1, N * S * n_out * n_params))
    for t0 in range(0, T, step):
        t1 = min(T, t0 + step)
        yield t0, t1, states[:, :, t0:t1]


class StateProjection(ABC):
    """``M eps``, the control cost and the basis activations at a batch of states.

    Built by :func:`project_states`. ``ok (...)`` marks usable states (finite, with a
    finite G); non-finite states -- diverged rollouts -- never reach the callables
    (they see 0 instead) and give NaN control cost, zero ``M eps`` and zero activation.
    """

    ok: np.ndarray
    xs: np.ndarray

    @abstractmethod
    def _control_terms(self, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``((G theta) * y (..., o), y.(A y) (...))``: the parts of :meth:`control_cost`."""

    @abstractmethod
    def _noise(self) -> np.ndarray:
        """``M eps`` at every state."""

    @abstractmethod
    def _activation(self, basis_activation) -> np.ndarray:
        """The basis activation of every parameter at every state."""

    def control_cost(self, theta: np.ndarray, theta_quad: float) -> np.ndarray:
        """``Upsilon = (theta + M eps)^T R (theta + M eps)`` (Rey Alg. 1 line 16), ``(...)``.

        With ``M eps = R^-1 G^T y``: ``theta^T R theta + 2 (G theta).y + y.(A y)``,
        ``A = G R^-1 G^T``; no ``(..., P)`` temporaries. NaN where not :attr:`ok`.
        """
        cross, quad = self._control_terms(theta)
        val = theta_quad + 2.0 * np.sum(cross, axis=-1) + quad
        return np.where(self.ok, val, np.nan)

    def noise(self) -> np.ndarray:
        """``M_{t,r} eps_r`` ``(..., P)``, 0 where not :attr:`ok`."""
        return np.where(self.ok[..., None], self._noise(), 0.0)

    def activation(self, basis_activation, n_params: int) -> np.ndarray:
        """Per-parameter basis activation ``(..., P)`` (0 where not ok or non-finite)."""
        act = self._activation(basis_activation)
        if act.shape != self.ok.shape + (n_params,):
            raise ValueError(f"basis_activation must return (..., {n_params}), got {act.shape}")
        return np.where(self.ok[..., None] & np.isfinite(act), act, 0.0)


class _DenseProjection(StateProjection):
    def __init__(self, control_matrix, x, eps, rinv):
        ok = np.all(np.isfinite(x), axis=-1)
        xs = x if ok.all() else np.where(ok[..., None], x, 0.0)
        G = np.asarray(control_matrix(xs), dtype=float)
        if not np.isfinite(G).all():
            ok &= np.all(np.isfinite(G), axis=(-2, -1))
            G = np.where(ok[..., None, None], G, 0.0)
        self.ok, self.xs, self.rinv = ok, xs, rinv
        self.Gn, self.A, self.y = solve_projection(G, eps, rinv)

    def _control_terms(self, theta):
        y = self.y
        return (self.Gn @ theta) * y, np.sum(y * (self.A @ y[..., None])[..., 0], axis=-1)

    def _noise(self):
        return self.rinv * (np.swapaxes(self.Gn, -1, -2) @ self.y[..., None])[..., 0]

    def _activation(self, basis_activation):
        return np.asarray(basis_activation(self.xs), dtype=float)


class _StructuredProjection(StateProjection):
    def __init__(self, control_matrix: StructuredControl, x, eps, rinv):
        self.ok = np.all(np.isfinite(x), axis=-1)
        self.xs = np.where(self.ok[..., None], x, 0.0)
        self.cm, self.rinv = control_matrix, rinv
        self.F = control_matrix.prepare(self.xs)
        self.a = control_matrix.gram_diag(self.F, rinv)               # (..., o)
        self.y = diag_pinv(self.a, control_matrix.apply(self.F, eps))

    def _control_terms(self, theta):
        y = self.y
        return self.cm.apply(self.F, theta) * y, np.sum(self.a * y * y, axis=-1)

    def _noise(self):
        return self.rinv * self.cm.apply_T(self.F, self.y)

    def _activation(self, basis_activation):
        return self.cm.activation(self.F)


def project_states(control_matrix, x: np.ndarray, eps: np.ndarray, rinv: np.ndarray
                   ) -> StateProjection:
    """Project ``eps (..., P)`` at states ``x (..., d)`` (broadcast): structured products
    for a :class:`StructuredControl`, else the dense ``G = control_matrix(x)``."""
    if isinstance(control_matrix, StructuredControl):
        return _StructuredProjection(control_matrix, x, eps, rinv)
    return _DenseProjection(control_matrix, x, eps, rinv)
