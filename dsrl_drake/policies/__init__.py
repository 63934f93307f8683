"""policies layer: the policy families (numpy, no learning, no Drake).

- :mod:`~dsrl_drake.policies.gmr`: GMR dynamical-system policies and reference rollouts
  (Rey Sec. 3), on the joint GMM of :mod:`~dsrl_drake.policies.gmm`;
- :mod:`~dsrl_drake.policies.seds`: SEDS, a stable GMR (Rey Sec. 4.2), with its
  parameterization in :mod:`~dsrl_drake.policies.seds_parameterization`;
- :mod:`~dsrl_drake.policies.dmp`: DMPs with gain schedules (Buchli Eq. (14)-(22));
- :mod:`~dsrl_drake.policies.synthetic`: random policies for tests and examples.

The names below are imported on first use (PEP 562), so ``import dsrl_drake.policies.gmr``
does not import SEDS (and its ``scipy.optimize``).
"""

from __future__ import annotations

from dsrl_drake.core.lazy import lazy_exports

#: Public name -> the module of this package that defines it.
_EXPORTS: dict[str, str] = {
    **dict.fromkeys(("DEFAULT_ALPHA_S", "Dmp", "DmpRollout", "PhaseBasis", "minimum_jerk"),
                    "dmp"),
    **dict.fromkeys(("ParamLayout", "control_matrix_from", "fit_gmm", "pack_theta",
                     "unpack_theta"), "gmm"),
    **dict.fromkeys(("PARAMETERIZATIONS", "GmrPolicy", "rollout"), "gmr"),
    **dict.fromkeys(("OBJECTIVES", "SedsResult", "check_seds_conditions", "fit_seds",
                     "fit_seds_demos", "gmm_to_seds_A", "regress_outputs",
                     "sym_max_eigenvalues"), "seds"),
    **dict.fromkeys(("RecruitInfo", "propose_center", "push_coverage", "recruit"), "recruit"),
    "random_gmr_policy": "synthetic",
}

__all__ = sorted(_EXPORTS)

__getattr__, __dir__ = lazy_exports(
    globals(), {name: f"{__name__}.{module}" for name, module in _EXPORTS.items()})
