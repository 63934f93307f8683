"""Exploration noise for GMR and DMP policies (Rey Sec. 4), pure numpy.

- :mod:`~dsrl_drake.learning.exploration.samplers`: :class:`NoiseSampler`,
  :class:`DiagonalNoise` (independent Gaussian noise per parameter), :class:`StableNoise`
  (Rey Sec. 4.2, Eq. (19)-(23): every sampled policy satisfies both SEDS conditions),
  :func:`seds_conditions`;
- :mod:`~dsrl_drake.learning.exploration.homogeneous`: :func:`homogeneous_variances`
  (Rey Sec. 4.1, Eq. (14)-(18)), :func:`chi_mean_factor`, :func:`velocity_noise_norm`,
  :func:`velocity_noise_norm_map` (Rey Fig. 5).

Everything is batched and seeded through ``dsrl_drake.core.checks.as_generator``.
Policies are used through the contract of ``dsrl_drake.policies.gmr.GmrPolicy``
(``param_layout()``, ``means``, ``n_in``, ``blocks``, ``block_slices``,
``control_matrix``, ``with_theta``, ``A``, ``b``, ``__call__``); inputs are goal-centred.
"""

from dsrl_drake.learning.exploration.homogeneous import (
    chi_mean_factor,
    homogeneous_variances,
    velocity_noise_norm,
    velocity_noise_norm_map,
)
from dsrl_drake.learning.exploration.samplers import (
    DiagonalNoise,
    NoiseSampler,
    StableNoise,
    seds_conditions,
)

__all__ = [
    "DiagonalNoise",
    "NoiseSampler",
    "StableNoise",
    "chi_mean_factor",
    "homogeneous_variances",
    "seds_conditions",
    "velocity_noise_norm",
    "velocity_noise_norm_map",
]
