"""policies layer: the policy families (numpy, no learning, no Drake).

- :mod:`~dsrl_drake.policies.gmr`: GMR dynamical-system policies and reference rollouts
  (Rey Sec. 3), on the joint GMM of :mod:`~dsrl_drake.policies.gmm`;
- :mod:`~dsrl_drake.policies.seds`: SEDS, a stable GMR (Rey Sec. 4.2), with its
  parameterization in :mod:`~dsrl_drake.policies.seds_parameterization`;
- :mod:`~dsrl_drake.policies.dmp`: DMPs with gain schedules (Buchli Eq. (14)-(22));
- :mod:`~dsrl_drake.policies.synthetic`: random policies for tests and examples.
"""

from dsrl_drake.policies.dmp import DEFAULT_ALPHA_S, Dmp, DmpRollout, PhaseBasis, minimum_jerk
from dsrl_drake.policies.gmm import (
    ParamLayout,
    control_matrix_from,
    fit_gmm,
    pack_theta,
    unpack_theta,
)
from dsrl_drake.policies.gmr import PARAMETERIZATIONS, GmrPolicy, rollout
from dsrl_drake.policies.seds import (
    OBJECTIVES,
    SedsResult,
    check_seds_conditions,
    fit_seds,
    fit_seds_demos,
    gmm_to_seds_A,
    sym_max_eigenvalues,
)
from dsrl_drake.policies.synthetic import random_gmr_policy

__all__ = [
    "DEFAULT_ALPHA_S",
    "OBJECTIVES",
    "PARAMETERIZATIONS",
    "Dmp",
    "DmpRollout",
    "GmrPolicy",
    "ParamLayout",
    "PhaseBasis",
    "SedsResult",
    "check_seds_conditions",
    "control_matrix_from",
    "fit_gmm",
    "fit_seds",
    "fit_seds_demos",
    "gmm_to_seds_A",
    "minimum_jerk",
    "pack_theta",
    "random_gmr_policy",
    "rollout",
    "sym_max_eigenvalues",
    "unpack_theta",
]
