"""The learning layer (numpy): PI² / PI^BB, exploration noise, task costs, DMP learning.

- :mod:`dsrl_drake.learning.pi2`: :class:`Pi2Config`, :class:`Pi2Learner` (Rey Alg. 1,
  Buchli Table 1), the weights, the projection M and the control matrices;
- :mod:`dsrl_drake.learning.exploration`: the noise samplers (Rey Sec. 4);
- :mod:`dsrl_drake.learning.costs`: :class:`Task`, :class:`TrajectoryBatch`, every cost
  term and the term registry (all re-exported here: keep the list below in step with
  ``costs.__all__``);
- :mod:`dsrl_drake.learning.dmp`: what PI² needs for the DMP family (Buchli Sec. 4).

The names below are imported on first use (PEP 562), so importing one learning module
does not import the others.
"""

from __future__ import annotations

from dsrl_drake.core.lazy import lazy_exports

#: Public name -> the module of this package that defines it.
_EXPORTS: dict[str, str] = {
    **dict.fromkeys(("AccelerationCost", "BoxObstacle", "BoxWalls", "CostResult", "CostTerm",
                     "DoorOpeningCost", "EndEffectorAccelerationCost", "GainCost", "GoalCost",
                     "InteractionForceCost", "PathLengthCost", "PayloadCost", "StiffnessCost",
                     "SwitchFlippedCost", "TERM_TYPES", "Task", "TimedViaPointCost",
                     "TrajectoryBatch", "ViaPointCost", "ViaPointSetsCost", "digging_task",
                     "interaction_forces", "make_term", "min_path_length", "payload_weight",
                     "register_term", "trajectory_signal", "via_distances"), "costs"),
    **dict.fromkeys(("DmpControl", "DmpProblem", "dmp_pi2_config"), "dmp"),
    **dict.fromkeys(("DiagonalNoise", "NoiseSampler", "StableNoise",
                     "homogeneous_variances"), "exploration"),
    **dict.fromkeys(("GmrControlModel", "Pi2Config", "Pi2Learner", "RolloutResult",
                     "StructuredControl", "policy_basis_activation"), "pi2"),
}

__all__ = sorted(_EXPORTS)

__getattr__, __dir__ = lazy_exports(
    globals(), {name: f"{__name__}.{module}" for name, module in _EXPORTS.items()})
