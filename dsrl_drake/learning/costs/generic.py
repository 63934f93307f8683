"""Generic cost terms of Rey App. A-C: goal, via points, acceleration, path length, stiffness."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dsrl_drake.core.checks import as_float_array
from dsrl_drake.learning.costs.base import CostTerm, TrajectoryBatch, register_term

__all__ = ["AccelerationCost", "GoalCost", "PathLengthCost", "StiffnessCost", "ViaPointCost",
           "ViaPointSetsCost", "via_distances"]


@dataclass
class GoalCost(CostTerm):
    """weight * ||x_goal - x_{t_N}||^2 (Rey Eq. (39)-(41), (49), (51))."""

    goal: np.ndarray
    weight: float = 1.0
    name: str = "goal"
    kind: str = "terminal"

    def __post_init__(self):
        self.goal = as_float_array("goal", self.goal, ndim=1)

    def __call__(self, traj):
        _check_dim(self.name, self.goal.shape[0], traj)
        e = traj.x[..., -1, : self.goal.shape[0]] - self.goal
        return self.weight * np.sum(e * e, axis=-1)


@dataclass
class ViaPointCost(CostTerm):
    """weight * sum_l min_j ||x_l^via - x_{t_j}||^2 (Rey Eq. (39))."""

    points: np.ndarray
    weight: float = 1.0
    name: str = "via"
    kind: str = "terminal"

    def __post_init__(self):
        self.points = as_float_array("points", self.points, ndim=2)

    def __call__(self, traj):
        _check_dim(self.name, self.points.shape[1], traj)
        return self.weight * _via_sum(traj.x[..., : self.points.shape[1]], self.points)


@dataclass
class ViaPointSetsCost(CostTerm):
    """weight * min_b sum_l min_j ||x_{l,b}^via - x_{t_j}||^2 (Rey Eq. (40))."""

    sets: list
    weight: float = 1.0
    name: str = "via"
    kind: str = "terminal"

    def __post_init__(self):
        if not self.sets:
            raise ValueError("via_point_sets needs at least one set of points")
        self.sets = [as_float_array(f"sets[{i}]", s, ndim=2) for i, s in enumerate(self.sets)]

    def __call__(self, traj):
        d = self.sets[0].shape[1]
        _check_dim(self.name, d, traj)
        costs = np.stack([_via_sum(traj.x[..., :d], s) for s in self.sets], axis=-1)
        return self.weight * costs.min(axis=-1)


@dataclass
class AccelerationCost(CostTerm):
    """weight * ||xdot_i - xdot_{i-1}|| per step (Rey Eq. (39)-(41)); squared if asked (Eq. (35)).

    Step 0 (no previous velocity) costs 0.
    """

    weight: float = 1e-4
    squared: bool = False
    dims: int | None = None
    name: str = "acceleration"
    kind: str = "step"

    def __call__(self, traj):
        v = traj.step_velocities()
        if self.dims is not None:
            v = v[..., : self.dims]
        dv = np.diff(v, axis=-2)
        n2 = np.sum(dv * dv, axis=-1)
        q = n2 if self.squared else np.sqrt(n2)
        pad = np.zeros(q.shape[:-1] + (1,))
        return self.weight * np.concatenate([pad, q], axis=-1)


@dataclass
class PathLengthCost(CostTerm):
    """weight * ||xdot_i|| dt - min_length / N_t per step (Rey Eq. (41))."""

    weight: float = 1.0
    min_length: float = 0.0
    dims: int | None = None
    name: str = "length"
    kind: str = "step"

    def __call__(self, traj):
        v = traj.step_velocities()
        if self.dims is not None:
            v = v[..., : self.dims]
        speed = np.sqrt(np.sum(v * v, axis=-1))
        return self.weight * speed * traj.dt - self.min_length / traj.n_steps


@dataclass
class StiffnessCost(CostTerm):
    """weight * ||s_{t_i}|| per step (Rey Eq. (49), (51)).

    ``dims``: an isotropic (1-D) stiffness is applied to ``dims`` axes; its norm is
    taken over the stiffness applied to all of them (``||[s, s]||`` in 2-D), so
    isotropic and diagonal policies pay for the same physical stiffness.
    """

    weight: float = 5e-4
    dims: int | None = None
    name: str = "stiffness"
    kind: str = "step"

    def __call__(self, traj):
        s = traj.logged_stiffness("stiffness")
        if self.dims and s.shape[-1] == 1:
            s = np.broadcast_to(s, s.shape[:-1] + (int(self.dims),))
        return self.weight * np.sqrt(np.sum(s * s, axis=-1))


def _check_dim(name: str, d: int, traj: TrajectoryBatch) -> None:
    if traj.x.shape[-1] < d:
        raise ValueError(f"cost term {name!r} needs {d}-D positions, trajectories have "
                         f"{traj.x.shape[-1]}")


def _via_sum(x: np.ndarray, points: np.ndarray) -> np.ndarray:
    """sum_l min_j ||p_l - x_j||^2 for x (..., T, d) -> (...)."""
    d2 = np.sum((x[..., None, :, :] - points[:, None, :]) ** 2, axis=-1)  # (..., L, T)
    return d2.min(axis=-1).sum(axis=-1)


def via_distances(x: np.ndarray, points: np.ndarray) -> np.ndarray:
    """min_j ||p_l - x_j|| per via-point, shape (..., L) (for reports)."""
    x = np.asarray(x, float)
    points = np.asarray(points, float)
    d2 = np.sum((x[..., None, :, : points.shape[1]] - points[:, None, :]) ** 2, axis=-1)
    return np.sqrt(d2.min(axis=-1))


register_term("goal", GoalCost)
register_term("via_points", ViaPointCost)
register_term("via_point_sets", ViaPointSetsCost)
register_term("acceleration", AccelerationCost)
register_term("path_length", PathLengthCost)
register_term("stiffness", StiffnessCost)
