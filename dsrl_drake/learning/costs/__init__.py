"""Tasks and cost terms, computed once in numpy from logged trajectories.

- :mod:`~dsrl_drake.learning.costs.base`: :class:`TrajectoryBatch`, :class:`CostTerm`,
  :class:`CostResult`, :class:`Task` and the term registry (:data:`TERM_TYPES`,
  :func:`register_term`, :func:`make_term`);
- :mod:`~dsrl_drake.learning.costs.generic`: Rey App. A-C terms (goal, via points,
  acceleration, path length, stiffness);
- :mod:`~dsrl_drake.learning.costs.geometry`: box obstacles and :func:`min_path_length`;
- :mod:`~dsrl_drake.learning.costs.dmp`: Buchli Eq. (23)-(25) terms;
- :mod:`~dsrl_drake.learning.costs.fixtures`: Buchli Sec. 5.2 switch and door terms;
- :mod:`~dsrl_drake.learning.costs.digging`: Rey Eq. (35) digging terms.

Importing this package registers every term type, so ``make_term({"type": ...})``
needs no other import (and never pydrake).
"""

from dsrl_drake.learning.costs.base import (
    TERM_TYPES,
    CostResult,
    CostTerm,
    Task,
    TrajectoryBatch,
    make_term,
    register_term,
    trajectory_signal,
)
from dsrl_drake.learning.costs.digging import (
    InteractionForceCost,
    PayloadCost,
    digging_task,
    interaction_forces,
    payload_weight,
)
from dsrl_drake.learning.costs.dmp import EndEffectorAccelerationCost, GainCost, TimedViaPointCost
from dsrl_drake.learning.costs.fixtures import DoorOpeningCost, SwitchFlippedCost
from dsrl_drake.learning.costs.generic import (
    AccelerationCost,
    GoalCost,
    PathLengthCost,
    StiffnessCost,
    ViaPointCost,
    ViaPointSetsCost,
    via_distances,
)
from dsrl_drake.learning.costs.geometry import BoxObstacle, BoxWalls, min_path_length

__all__ = [
    "TERM_TYPES",
    "AccelerationCost",
    "BoxObstacle",
    "BoxWalls",
    "CostResult",
    "CostTerm",
    "DoorOpeningCost",
    "EndEffectorAccelerationCost",
    "GainCost",
    "GoalCost",
    "InteractionForceCost",
    "PathLengthCost",
    "PayloadCost",
    "StiffnessCost",
    "SwitchFlippedCost",
    "Task",
    "TimedViaPointCost",
    "TrajectoryBatch",
    "ViaPointCost",
    "ViaPointSetsCost",
    "digging_task",
    "interaction_forces",
    "make_term",
    "min_path_length",
    "payload_weight",
    "register_term",
    "trajectory_signal",
    "via_distances",
]
