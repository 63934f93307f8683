"""Learning the DMP family of Buchli Sec. 3-4 with PI² (Buchli Table 1), numpy only.

The policy itself (:class:`~dsrl_drake.policies.dmp.Dmp`) knows nothing of learning;
this module adds what the engine :class:`~dsrl_drake.learning.pi2.Pi2Learner` needs
(``update="pi2"``):

- the "state" handed to the learner is the phase ``s_t`` (``(..., 1)``); the control
  matrix :class:`DmpControl` is block-diagonal, one row per DOF and function
  approximator, holding the basis vector ``g_t`` of Eq. (16) (trajectory) or Eq. (22)
  (gains), so the engine's ``M_{t,k} = R^-1 g g^T / (g^T R^-1 g)`` is Table 1's,
  applied to every function approximator independently (Buchli Sec. 4);
- :meth:`Dmp.basis_activation <dsrl_drake.policies.dmp.Dmp.basis_activation>` gives the
  Gaussian activation ``w_{j,t_i}`` (Eq. (17)) of every parameter, which with the
  engine's ``(N - i)`` weights is Table 1's time-averaging;
- :func:`dmp_pi2_config`: Table 1's options, the gain weights bounded to
  ``[k_min, k_max]`` (:meth:`Dmp.param_bounds <dsrl_drake.policies.dmp.Dmp.param_bounds>`;
  as the gain basis is normalized, ``K_P`` stays in the same interval, Buchli note 3);
- :class:`DmpProblem`, the small problem object :func:`dsrl_drake.runs.training.train`
  accepts.

The cost terms of Buchli Eq. (23)-(25) are in :mod:`dsrl_drake.learning.costs.dmp`.
The exploration noise is constant over a rollout (as in the engine and the authors'
implementations), not redrawn at every time step as Table 1's ``epsilon_t`` reads.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from dsrl_drake.core.checks import as_float_array
from dsrl_drake.learning.costs import Task
from dsrl_drake.learning.exploration import DiagonalNoise
from dsrl_drake.learning.pi2 import Pi2Config, Pi2Learner, StructuredControl
from dsrl_drake.policies.dmp import Dmp

__all__ = ["DmpControl", "DmpProblem", "dmp_pi2_config"]


def dmp_pi2_config(dmp: Dmp, **overrides) -> Pi2Config:
    """:class:`Pi2Config` of Buchli Table 1 for ``dmp``: time-averaged update, gamma^n
    annealing, range temperature with h = 10, no control cost, gain bounds
    (:meth:`Dmp.param_bounds <dsrl_drake.policies.dmp.Dmp.param_bounds>`); ``overrides``
    win."""
    lo, hi = dmp.param_bounds()
    opts: dict[str, Any] = dict(update="pi2", annealing="decay", temperature="range",
                                h=10.0, R=0.0, bounds=(tuple(lo), tuple(hi)))
    opts.update(overrides)
    return Pi2Config(**opts)


class DmpControl(StructuredControl):
    """Block-diagonal control matrix of a :class:`Dmp` at phase states ``x (..., >=1)``.

    Row d (d < n): DOF d's trajectory, ``g_t`` of Eq. (16) on the columns of
    ``theta_ref^d``; row n + d: DOF d's gain schedule, ``g_K`` of Eq. (22) on those of
    ``theta_K^d``. Rows have disjoint supports, so ``G R^-1 G^T`` is diagonal and the
    engine's ``M`` is Table 1's projection per function approximator. The structured
    products avoid the dense ``(..., 2n, P)`` array.
    """

    def __init__(self, dmp: Dmp) -> None:
        if not isinstance(dmp, Dmp):
            raise TypeError(f"dmp must be a Dmp, got {type(dmp).__name__}")
        self.dmp = dmp

    @property
    def n_out(self) -> int:
        return 2 * self.dmp.n_dofs

    def __call__(self, x) -> np.ndarray:
        dm = self.dmp
        F = self.prepare(x)
        ff, gk = F[0], F[1]
        n, B, Bk = dm.n_dofs, dm.n_basis, dm.n_gain_basis
        G = np.zeros(ff.shape[:-1] + (2 * n, dm.n_params))
        for d in range(n):
            G[..., d, d * B:(d + 1) * B] = dm.amplitude[d] * ff
            o = n * B + d * Bk
            G[..., n + d, o:o + Bk] = gk
        return G

    def prepare(self, x):
        s = np.asarray(x, dtype=float)[..., 0]
        dm = self.dmp
        return (dm.forcing_features(s), dm.gain_features(s), dm.basis.activations(s),
                dm.gain_basis.activations(s))

    def apply(self, F, v) -> np.ndarray:
        dm = self.dmp
        vt, vk = dm.split(v)
        yt = dm.amplitude * np.sum(F[0][..., None, :] * vt, axis=-1)
        yk = np.sum(F[1][..., None, :] * vk, axis=-1)
        return np.concatenate(np.broadcast_arrays(yt, yk), axis=-1)

    def apply_T(self, F, y) -> np.ndarray:
        dm = self.dmp
        n = dm.n_dofs
        y = np.asarray(y, dtype=float)
        ut = (dm.amplitude * y[..., :n])[..., None] * F[0][..., None, :]
        uk = y[..., n:, None] * F[1][..., None, :]
        return dm.pack(ut, uk)

    def gram_diag(self, F, rinv) -> np.ndarray:
        dm = self.dmp
        rt, rk = dm.split(np.broadcast_to(np.asarray(rinv, dtype=float), (dm.n_params,)))
        at = dm.amplitude**2 * np.sum(rt * F[0][..., None, :] ** 2, axis=-1)
        ak = np.sum(rk * F[1][..., None, :] ** 2, axis=-1)
        return np.concatenate([at, ak], axis=-1)

    def activation(self, F) -> np.ndarray:
        n = self.dmp.n_dofs
        return np.concatenate([np.tile(F[2], n), np.tile(F[3], n)], axis=-1)


@dataclass
class DmpProblem:
    """What :func:`dsrl_drake.runs.training.train` needs for the DMP family.

    Attributes
    ----------
    dmp : Dmp
        Initial policy (``dmp.theta`` is every learner's theta0).
    task : Task
    backend
        ``run(thetas (N, P), seeds=None) -> TrajectoryBatch`` with ``policy_states`` the
        phases (:class:`~dsrl_drake.plants.joint_pd.NumpyDmpBackend` or the Drake backend
        of :mod:`dsrl_drake.scenarios.joint_pd`).
    variances : array (P,)
        Exploration variances (:meth:`Dmp.exploration_variances`).
    pi2 : Pi2Config
        Learner options (seed overridden per learner); default :func:`dmp_pi2_config`.
    """

    dmp: Dmp
    task: Task
    backend: Any
    variances: np.ndarray
    pi2: Pi2Config | None = None

    def __post_init__(self):
        self.variances = as_float_array("variances", self.variances, ndim=1,
                                        shape=(self.dmp.n_params,))
        if self.pi2 is None:
            self.pi2 = dmp_pi2_config(self.dmp)
        self.sampler = DiagonalNoise(self.variances)
        self._control = DmpControl(self.dmp)

    def make_learner(self, seed: int) -> Pi2Learner:
        cfg = Pi2Config.from_dict({**self.pi2.to_dict(), "seed": int(seed)})
        return Pi2Learner(self.dmp.theta, self.sampler, cfg, control_matrix=self._control,
                          basis_activation=self.dmp.basis_activation)
