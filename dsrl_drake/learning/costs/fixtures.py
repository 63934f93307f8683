"""Terminal costs of Buchli Sec. 5.2's fixtures: the light switch and the door.

They read the fixture states the Drake environments of
:mod:`dsrl_drake.scenarios.switch_door` log (``extras["switch"]``, ``extras["door"]``,
``[psi, psi_dot]`` per sample); pure numpy.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dsrl_drake.learning.costs.base import CostTerm, register_term, trajectory_signal

__all__ = ["DoorOpeningCost", "SwitchFlippedCost"]


@dataclass
class SwitchFlippedCost(CostTerm):
    """Buchli Sec. 5.2.1 terminal cost: 0 if the switch was flipped, else ``cost`` (500).

    Flipped: the final switch angle ``extras[signal][..., -1, index] > threshold``
    (psi past the detent's barrier at 0). A NaN angle (failed rollout) counts as not
    flipped.
    """

    cost: float = 500.0
    threshold: float = 0.0
    signal: str = "switch"
    index: int = 0
    name: str = "switch"
    kind: str = "terminal"

    def flipped(self, traj) -> np.ndarray:
        psi = trajectory_signal(traj, self.signal)[..., -1, self.index]
        with np.errstate(invalid="ignore"):
            return psi > self.threshold

    def __call__(self, traj):
        return np.where(self.flipped(traj), 0.0, float(self.cost))


@dataclass
class DoorOpeningCost(CostTerm):
    """Buchli Sec. 5.2.2 terminal cost ``weight (psi_max - psi_N)`` (10^4, 0.3 rad),
    clipped at 0 beyond psi_max; a NaN angle (failed rollout) costs ``weight psi_max``."""

    weight: float = 1e4
    psi_max: float = 0.3
    signal: str = "door"
    index: int = 0
    name: str = "door"
    kind: str = "terminal"

    def __call__(self, traj):
        psi = trajectory_signal(traj, self.signal)[..., -1, self.index]
        psi = np.nan_to_num(psi, nan=0.0)
        return self.weight * np.maximum(0.0, self.psi_max - psi)


register_term("switch_flipped", SwitchFlippedCost)
register_term("door_opening", DoorOpeningCost)
