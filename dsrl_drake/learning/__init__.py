"""The learning layer (numpy): PI² / PI^BB, exploration noise, task costs, DMP learning.

- :mod:`dsrl_drake.learning.pi2`: :class:`Pi2Config`, :class:`Pi2Learner` (Rey Alg. 1,
  Buchli Table 1), the weights, the projection M and the control matrices;
- :mod:`dsrl_drake.learning.exploration`: the noise samplers (Rey Sec. 4);
- :mod:`dsrl_drake.learning.costs`: :class:`Task`, :class:`TrajectoryBatch`, every cost
  term and the term registry (all re-exported here);
- :mod:`dsrl_drake.learning.dmp`: what PI² needs for the DMP family (Buchli Sec. 4).
"""

from dsrl_drake.learning.costs import *  # noqa: F403  (every name of costs.__all__)
from dsrl_drake.learning.costs import __all__ as _costs_all
from dsrl_drake.learning.dmp import DmpControl, DmpProblem, dmp_pi2_config
from dsrl_drake.learning.exploration import (
    DiagonalNoise,
    NoiseSampler,
    StableNoise,
    homogeneous_variances,
)
from dsrl_drake.learning.pi2 import (
    GmrControlModel,
    Pi2Config,
    Pi2Learner,
    RolloutResult,
    StructuredControl,
    policy_basis_activation,
)

__all__ = [
    "DiagonalNoise",
    "DmpControl",
    "DmpProblem",
    "GmrControlModel",
    "NoiseSampler",
    "Pi2Config",
    "Pi2Learner",
    "RolloutResult",
    "StableNoise",
    "StructuredControl",
    "dmp_pi2_config",
    "homogeneous_variances",
    "policy_basis_activation",
    *_costs_all,
]
