"""Obstacle geometry of Rey Sec. 4.3 / App. B: boxes that stop the motion, shortest paths."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dsrl_drake.core.checks import as_float_array

__all__ = ["BoxObstacle", "BoxWalls", "min_path_length"]


@dataclass
class BoxObstacle:
    """An axis-aligned box that stops the motion on collision (Rey Sec. 4.3).

    Used by rollout backends: once a trajectory enters the box it stays at its
    last free position until the end of the episode.
    """

    lower: np.ndarray
    upper: np.ndarray

    def __post_init__(self):
        self.lower = as_float_array("lower", self.lower, ndim=1)
        self.upper = as_float_array("upper", self.upper, ndim=1, shape=self.lower.shape)
        if np.any(self.upper <= self.lower):
            raise ValueError(f"box upper {self.upper} must exceed lower {self.lower}")

    def contains(self, x: np.ndarray) -> np.ndarray:
        d = self.lower.shape[0]
        return np.all((x[..., :d] > self.lower) & (x[..., :d] < self.upper), axis=-1)

    def segment_hits(self, x0: np.ndarray, x1: np.ndarray, n_checks: int = 4) -> np.ndarray:
        """Whether the segment x0 -> x1 enters the box (sampled at ``n_checks`` points)."""
        hit = self.contains(x1)
        for a in np.linspace(0, 1, n_checks + 1)[1:-1]:
            hit |= self.contains(x0 + a * (x1 - x0))
        return hit


@dataclass
class BoxWalls:
    """A box with an opening: several :class:`BoxObstacle` walls (the goal sits inside)."""

    walls: list

    def contains(self, x):
        return np.any(np.stack([w.contains(x) for w in self.walls]), axis=0)

    def segment_hits(self, x0, x1, n_checks: int = 4):
        return np.any(np.stack([w.segment_hits(x0, x1, n_checks) for w in self.walls]), axis=0)


def min_path_length(start, goal, boxes, clearance: float = 0.0) -> float:
    """Shortest collision-free path length from ``start`` to ``goal`` among 2-D boxes.

    The minimal path length that Rey App. B subtracts (8.815 for the paper's
    geometry), recomputed for any set of axis-aligned boxes ``[(lower, upper), ...]``:
    Dijkstra on the visibility graph of the box corners (exact for polygonal
    obstacles in the plane; ``clearance`` inflates the boxes).
    """
    start = as_float_array("start", start, ndim=1, shape=(2,))
    goal = as_float_array("goal", goal, ndim=1, shape=(2,))
    rects = [(np.asarray(lo, float) - clearance, np.asarray(hi, float) + clearance)
             for lo, hi in boxes]
    nodes = [start, goal]
    for lo, hi in rects:
        nodes += [np.array([lo[0], lo[1]]), np.array([lo[0], hi[1]]),
                  np.array([hi[0], lo[1]]), np.array([hi[0], hi[1]])]

    def inside_open(p, lo, hi, tol=1e-9):
        return np.all(p > lo + tol) and np.all(p < hi - tol)

    def visible(a, b):
        # sampled check of the open segment against the open boxes (corners may touch)
        for t in np.linspace(0, 1, 401)[1:-1]:
            p = a + t * (b - a)
            if any(inside_open(p, lo, hi) for lo, hi in rects):
                return False
        return True

    n = len(nodes)
    dist = np.full(n, np.inf)
    dist[0] = 0.0
    done = np.zeros(n, bool)
    for _ in range(n):
        i = int(np.argmin(np.where(done, np.inf, dist)))
        if not np.isfinite(dist[i]):
            break
        done[i] = True
        for j in range(n):
            if not done[j] and visible(nodes[i], nodes[j]):
                dist[j] = min(dist[j], dist[i] + float(np.linalg.norm(nodes[j] - nodes[i])))
    return float(dist[1])
