"""Cost terms of Buchli Eq. (23)-(25) for DMP tasks: gains, timed via points, acceleration."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from dsrl_drake.core.checks import as_float_array, check_int, check_positive
from dsrl_drake.learning.costs.base import (
    CostTerm,
    TrajectoryBatch,
    register_term,
    trajectory_signal,
)

__all__ = ["EndEffectorAccelerationCost", "GainCost", "TimedViaPointCost"]


@dataclass
class GainCost(CostTerm):
    """``W_gain sum_i K_P,t^i`` per step (Buchli Eq. (23)) on the applied gains
    (``traj.stiffness``); ``weight`` None means ``1/N`` (Buchli Sec. 5.1: W_gain = 1/N)."""

    weight: float | None = None
    name: str = "gain"
    kind: str = "step"

    def __call__(self, traj):
        k = traj.logged_stiffness("gain", "gains (stiffness)")
        w = 1.0 / traj.n_steps if self.weight is None else float(self.weight)
        return w * np.sum(k, axis=-1)


@dataclass
class TimedViaPointCost(CostTerm):
    """``W_via sum_l delta(t - t_l) ||x_{idx_l}(t) - target_l||`` (Buchli Eq. (24), (25)).

    Un-squared Euclidean distance (for one index: ``|x_i - target|``) of the sample at
    ``t_l`` (index ``k_l = round(t_l / dt)``) of ``signal`` (``"x"``: the measured joint
    positions; else a key of ``traj.extras``, e.g. ``"ee"``). The cost of sample ``k``
    is booked at step ``k - 1``, the step that reached it, so the cost-to-go of the
    time-averaged PI² update sees it from the steps that can influence it.

    Parameters
    ----------
    times
        Via times ``t_l`` in s (``0 < t_l <= T dt``).
    targets
        One target per via (a list of numbers, one per index).
    indices
        Per via, the components of the signal compared (default: the first
        ``len(target)``).
    weight
        W_via (2000 in Buchli Sec. 5.1).
    """

    times: list = field(default_factory=list)
    targets: list = field(default_factory=list)
    indices: list | None = None
    signal: str = "x"
    weight: float = 2000.0
    name: str = "via"
    kind: str = "step"

    def __post_init__(self):
        if len(self.times) == 0 or len(self.times) != len(self.targets):
            raise ValueError(f"timed via points need one target per time, got "
                             f"{len(self.times)} times and {len(self.targets)} targets")
        self.times = [check_positive(f"times[{i}]", t) for i, t in enumerate(self.times)]
        self.targets = [as_float_array(f"targets[{i}]", np.atleast_1d(t), ndim=1)
                        for i, t in enumerate(self.targets)]
        if self.indices is None:
            self.indices = [list(range(t.shape[0])) for t in self.targets]
        if len(self.indices) != len(self.targets):
            raise ValueError("indices must give one list of components per via point")
        idx = []
        for i, (ix, t) in enumerate(zip(self.indices, self.targets)):
            ix = [check_int(f"indices[{i}]", j, minimum=0) for j in np.atleast_1d(ix).tolist()]
            if len(ix) != t.shape[0]:
                raise ValueError(f"via point {i}: {len(ix)} indices for a {t.shape[0]}-D target")
            idx.append(ix)
        self.indices = idx

    def steps(self, dt: float, n_steps: int) -> list[int]:
        """Sample indices ``k_l`` of the via times (validated against the horizon)."""
        ks = []
        for t in self.times:
            k = int(round(t / dt))
            if abs(k * dt - t) > 1e-6 * max(1.0, t) or not 1 <= k <= n_steps:
                raise ValueError(f"via time {t} s is not a sample time in (0, {n_steps * dt}] "
                                 f"of the dt = {dt} grid")
            ks.append(k)
        return ks

    def distances(self, traj: TrajectoryBatch) -> np.ndarray:
        """``(..., S, L)`` un-weighted distances at the via times (for reports)."""
        x = trajectory_signal(traj, self.signal)
        ks = self.steps(traj.dt, traj.n_steps)
        out = []
        for k, ix, tgt in zip(ks, self.indices, self.targets):
            if max(ix) >= x.shape[-1]:
                raise ValueError(f"via index {max(ix)} out of range for signal {self.signal!r} "
                                 f"of dimension {x.shape[-1]}")
            e = x[..., k, ix] - tgt
            out.append(np.sqrt(np.sum(e * e, axis=-1)))
        return np.stack(out, axis=-1)

    def __call__(self, traj):
        dist = self.distances(traj)
        out = np.zeros(dist.shape[:-1] + (traj.n_steps,))
        for l, k in enumerate(self.steps(traj.dt, traj.n_steps)):
            out[..., k - 1] += self.weight * dist[..., l]
        return out


@dataclass
class EndEffectorAccelerationCost(CostTerm):
    """``W_acc ||xdd||`` per step (Buchli Eq. (23)), ``xdd`` the end-effector acceleration.

    Central second differences of ``signal`` (default the logged end-effector positions
    ``extras["ee"]``): ``xdd_k = (x_{k+1} - 2 x_k + x_{k-1}) / dt^2`` for samples
    k = 1..T-1, booked at step k - 1 (the last step costs 0). ``weight`` None means
    ``1/N`` (Buchli Sec. 5.1: W_acc = 1/N).
    """

    weight: float | None = None
    signal: str = "ee"
    name: str = "acc"
    kind: str = "step"

    def __call__(self, traj):
        x = trajectory_signal(traj, self.signal)
        w = 1.0 / traj.n_steps if self.weight is None else float(self.weight)
        a = (x[..., 2:, :] - 2.0 * x[..., 1:-1, :] + x[..., :-2, :]) / traj.dt**2
        q = np.sqrt(np.sum(a * a, axis=-1))
        pad = np.zeros(q.shape[:-1] + (1,))
        return w * np.concatenate([q, pad], axis=-1)


register_term("dmp_gain", GainCost)
register_term("timed_via", TimedViaPointCost)
register_term("ee_acceleration", EndEffectorAccelerationCost)
