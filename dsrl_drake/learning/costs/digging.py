"""Digging costs of Rey Eq. (35) from the logged F/T weld wrench (numpy).

The F/T sensor is the flange-shovel weld (Rey: a 6-axis F/T sensor between hand and
shovel). Its logged ``wrench (..., n_steps + 1, 6)`` is the spatial force the flange
applies *on the shovel*, expressed in world, ``[torque (3), force (3)]`` (Drake's
order). At rest with an empty shovel its force is ``(0, 0, m_s g)``; with a payload of
weight ``W`` resting in the blade it is ``(0, 0, m_s g + W)``, so

    W = mean over the last ``window`` samples of force_z  -  m_s g,    clipped at 0,

``m_s g`` being the empty-shovel reading (``empty_weight``), and the interaction force
with the payload's weight removed (Rey's ``F~``) is ``F~_i = force_i - (0, 0, m_s g + W)``.

Cost (Rey Eq. (35), signs explicit, :func:`digging_task`)::

    Phi   = w_gravel (W_target - W) + w_goal ||xi_goal - xi_N||^2
    q_i   = w_force ||F~_i||^2 + w_stiffness s_i + w_acc ||xi_dot_i - xi_dot_{i-1}||^2
    R     = 1e-12 I

with the paper's weights ``w_gravel = 1`` (per N), ``w_goal = 10``, ``w_force = 1e-6``,
``w_stiffness = 5e-7``, ``w_acc = 1e-4`` (``ERRATA.md``: the gravel term is
``W_target - W``). ``W_target`` is the weight of gravel filling the blade level
(:func:`dsrl_drake.plants.digging.level_fill_weight`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dsrl_drake.core.checks import as_float_array, check_int
from dsrl_drake.learning.costs.base import CostTerm, Task, TrajectoryBatch, register_term
from dsrl_drake.learning.costs.generic import AccelerationCost, GoalCost, StiffnessCost

__all__ = ["InteractionForceCost", "PayloadCost", "digging_task", "interaction_forces",
           "payload_weight"]


def _wrench(wrench) -> np.ndarray:
    w = as_float_array("wrench", wrench, min_ndim=2, finite=False)
    if w.shape[-1] != 6:
        raise ValueError(f"wrench must have last dimension 6 ([torque, force] in world), got "
                         f"shape {w.shape}")
    return w


def payload_weight(wrench, empty_weight, window: int = 1) -> np.ndarray:
    """Collected payload weight ``W >= 0`` (N) from the F/T weld log.

    Parameters
    ----------
    wrench : array (..., n_samples, 6)
        Logged weld wrench on the shovel, world frame, ``[torque, force]``.
    empty_weight : float or array (...)
        The empty-shovel reading ``m_s g`` (N).
    window : int
        Number of final samples averaged (a short window damps the last
        oscillations of the arm; 1 = the last sample only).

    Returns
    -------
    array (...,)
        ``max(0, mean(force_z[-window:]) - empty_weight)``.
    """
    w = _wrench(wrench)
    window = check_int("window", window, minimum=1)
    if window > w.shape[-2]:
        raise ValueError(f"window = {window} exceeds the {w.shape[-2]} logged samples")
    fz = w[..., -window:, 5].mean(axis=-1)
    return np.maximum(fz - np.asarray(empty_weight, dtype=float), 0.0)


def interaction_forces(wrench, empty_weight, payload) -> np.ndarray:
    """Rey's ``F~``: weld force minus the weight of shovel and payload, (..., n_samples, 3).

    ``payload (...)`` is :func:`payload_weight` (broadcast over the samples).
    """
    w = _wrench(wrench)
    f = w[..., 3:].copy()
    f[..., 2] -= (np.asarray(empty_weight, dtype=float)
                  + np.asarray(payload, dtype=float))[..., None]
    return f


def _require(traj: TrajectoryBatch, key: str, term: str) -> np.ndarray:
    if key not in traj.extras:
        raise ValueError(f"cost term {term!r} needs extras[{key!r}] in the trajectories "
                         f"(the digging backend logs it); have {sorted(traj.extras)}")
    return np.asarray(traj.extras[key], dtype=float)


@dataclass
class PayloadCost(CostTerm):
    """Terminal gravel term ``weight * (target - W)`` (Rey Eq. (35), sign explicit).

    ``W`` = :func:`payload_weight` of ``extras["wrench"]`` (..., S, n + 1, 6) with the
    empty reading ``extras["empty_weight"]`` (..., S) if logged, else ``empty_weight``.

    Attributes
    ----------
    target : float
        ``W_target`` (N): the level-fill weight of the blade.
    weight : float
    window : int
        Final samples averaged for ``W``.
    empty_weight : float or None
        Fallback empty-shovel reading (N) when the trajectories do not log it.
    """

    target: float
    weight: float = 1.0
    window: int = 1
    empty_weight: float | None = None
    name: str = "gravel"
    kind: str = "terminal"

    def payload(self, traj: TrajectoryBatch) -> np.ndarray:
        """``W`` (..., S) of every rollout and situation."""
        wrench = _require(traj, "wrench", self.name)
        return payload_weight(wrench, _empty_weight(traj, self.empty_weight, self.name),
                              self.window)

    def __call__(self, traj):
        return self.weight * (float(self.target) - self.payload(traj))


def _empty_weight(traj: TrajectoryBatch, fallback: float | None, term: str):
    if "empty_weight" in traj.extras:
        return np.asarray(traj.extras["empty_weight"], dtype=float)
    if fallback is None:
        raise ValueError(f"cost term {term!r} needs extras['empty_weight'] or its "
                         "empty_weight field")
    return float(fallback)


@dataclass
class InteractionForceCost(CostTerm):
    """Per-step ``weight * ||F~_i||^2`` (Rey Eq. (35)), F~ the weld force minus the weights.

    Steps ``i = 1..n`` use the wrench samples ``1..n`` (the force over step ``i``).
    The payload ``W`` subtracted is the episode's final one (:class:`PayloadCost`
    with the same ``window``).
    """

    weight: float = 1e-6
    window: int = 1
    empty_weight: float | None = None
    name: str = "force"
    kind: str = "step"

    def __call__(self, traj):
        wrench = _require(traj, "wrench", self.name)
        empty = _empty_weight(traj, self.empty_weight, self.name)
        f = interaction_forces(wrench[..., 1:, :], empty,
                               payload_weight(wrench, empty, self.window))
        return self.weight * np.sum(f * f, axis=-1)


def digging_task(target: float, *, window: int = 1, empty_weight: float | None = None,
                 w_gravel: float = 1.0, w_goal: float = 10.0, w_force: float = 1e-6,
                 w_stiffness: float = 5e-7, w_acceleration: float = 1e-4,
                 R: float = 1e-12) -> Task:
    """The cost of Rey Eq. (35) on goal-centred digging trajectories.

    Components: ``gravel`` (terminal, ``W_target - W``), ``goal`` (terminal,
    ``w_goal ||xi_N||^2``: the trajectories are goal-centred), ``force``
    (per step), ``stiffness`` (per step, ``w_stiffness |s|``), ``acceleration``
    (per step, squared change of the measured ``xi_dot``). Situations (beds) are
    averaged.
    """
    return Task(terms=[
        PayloadCost(target=target, weight=w_gravel, window=window, empty_weight=empty_weight),
        GoalCost(goal=np.zeros(3), weight=w_goal),
        InteractionForceCost(weight=w_force, window=window, empty_weight=empty_weight),
        StiffnessCost(weight=w_stiffness),
        AccelerationCost(weight=w_acceleration, squared=True),
    ], situation_reduce="mean", R=R)


register_term("payload", PayloadCost)
register_term("interaction_force", InteractionForceCost)
