"""Tasks: cost terms computed once, in numpy, from logged trajectories.

A :class:`Task` is a named collection of cost terms. Each term is either
*per-step* (an array ``(..., n_steps)``, summed by the learner) or *terminal*
(``(...,)``).  Costs follow Rey App. A-C (Eq. (39)-(41), (49), (51)): per-step
sums are taken at the policy's time step ``dt`` of the trajectories.

Trajectories are batched ``(..., n_situations, n_steps + 1, d)``: one rollout
may hold several situations (start states, with/without disturbance) whose
costs are summed (Rey Sec. 3.3) or averaged (Rey Sec. 5.4), as the task says.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields

import numpy as np

from dsrl_drake.core.checks import as_float_array, check_positive


# ------------------------------------------------------------------ trajectories
@dataclass
class TrajectoryBatch:
    """Logged rollouts.

    Attributes
    ----------
    x : array (..., S, n_steps + 1, d)
        The positions the cost looks at (the reference in the kinematic 2-D
        studies, the measured position with an impedance-controlled plant).
    dt : float
        Time step of the samples (the policy's time step).
    policy_states : array (..., S, n_steps, n_in), optional
        Where the policy was evaluated at each step (the reference state); the
        learner evaluates the control matrix G there.  Default: ``x[..., :-1, :]``.
    stiffness : array (..., S, n_steps, d_s), optional
        Applied (clamped) stiffness at each step.
    velocities : array (..., S, n_steps + 1, d), optional
        Measured velocities; default: finite differences of ``x``.
    extras : dict
        Further logged signals for task-specific terms (e.g. ``force``).
    failed : array (...,) of bool, optional
        Rollouts that failed inside the simulator (their costs become the worst).
    """

    x: np.ndarray
    dt: float
    policy_states: np.ndarray | None = None
    stiffness: np.ndarray | None = None
    velocities: np.ndarray | None = None
    extras: dict = field(default_factory=dict)
    failed: np.ndarray | None = None

    def __post_init__(self) -> None:
        self.x = as_float_array("x", self.x, min_ndim=3, finite=False)
        self.dt = check_positive("dt", self.dt)
        if self.policy_states is None:
            self.policy_states = self.x[..., :-1, :]

    @property
    def n_steps(self) -> int:
        return self.x.shape[-2] - 1

    @property
    def batch_shape(self) -> tuple[int, ...]:
        return self.x.shape[:-3]

    def step_velocities(self) -> np.ndarray:
        """xdot_i = (x_{i+1} - x_i) / dt, shape (..., S, n_steps, d)."""
        if self.velocities is not None:
            return self.velocities[..., 1:, :]
        return np.diff(self.x, axis=-2) / self.dt


# --------------------------------------------------------------------- terms
class CostTerm:
    """Base class: ``kind`` is ``"step"`` or ``"terminal"``."""

    kind: str = "step"
    name: str = ""

    def __call__(self, traj: TrajectoryBatch) -> np.ndarray:  # (..., S, n_steps) or (..., S)
        raise NotImplementedError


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
        if traj.stiffness is None:
            raise ValueError("the stiffness cost needs trajectories with logged stiffness")
        s = traj.stiffness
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


# ---------------------------------------------------------------- obstacles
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


# ----------------------------------------------------------------------- task
@dataclass
class CostResult:
    """Costs of a batch: per-step ``(..., n_steps)`` and terminal ``(...,)`` by component."""

    per_step: dict
    terminal: dict

    def totals(self) -> dict:
        """Each component summed over time, shape (...,)."""
        out = {k: v.sum(axis=-1) for k, v in self.per_step.items()}
        out.update(self.terminal)
        return out

    def total(self) -> np.ndarray:
        return sum(self.totals().values())


@dataclass
class Task:
    """A cost function: a list of terms and how situations combine.

    Parameters
    ----------
    terms : list of CostTerm
    situation_reduce : {"sum", "mean"}
        How the costs of the situations of one rollout combine: summed (Rey
        Sec. 3.3, two start states) or averaged (Rey Sec. 5.4).
    R : float or array (P,)
        Control cost weight (Rey Eq. (6)), passed to the learner.
    """

    terms: list
    situation_reduce: str = "sum"
    R: float = 0.0

    def __post_init__(self):
        if self.situation_reduce not in ("sum", "mean"):
            raise ValueError(f"situation_reduce must be 'sum' or 'mean', got "
                             f"{self.situation_reduce!r}")
        names = [t.name for t in self.terms]
        if len(set(names)) != len(names):
            raise ValueError(f"duplicate cost term names {names}")

    def cost(self, traj: TrajectoryBatch) -> CostResult:
        """Per-step and terminal costs by component; situations reduced."""
        red = np.sum if self.situation_reduce == "sum" else np.mean
        per_step, terminal = {}, {}
        for term in self.terms:
            c = np.asarray(term(traj), float)
            if term.kind == "step":
                per_step[term.name] = red(c, axis=-2)
            else:
                terminal[term.name] = red(c, axis=-1)
        return CostResult(per_step, terminal)

    @classmethod
    def from_config(cls, cfg: dict) -> Task:
        """Build from a config dict ``{terms: [{type: goal, ...}, ...], situation_reduce, R}``."""
        cfg = dict(cfg)
        unknown = set(cfg) - {"terms", "situation_reduce", "R"}
        if unknown:
            raise ValueError(f"unknown task config key(s) {sorted(unknown)}; allowed: "
                             "terms, situation_reduce, R")
        if "terms" not in cfg or not isinstance(cfg["terms"], list):
            raise ValueError("task config needs a list 'terms'")
        terms = [make_term(t) for t in cfg["terms"]]
        return cls(terms, situation_reduce=cfg.get("situation_reduce", "sum"),
                   R=cfg.get("R", 0.0))


TERM_TYPES = {
    "goal": GoalCost,
    "via_points": ViaPointCost,
    "via_point_sets": ViaPointSetsCost,
    "acceleration": AccelerationCost,
    "path_length": PathLengthCost,
    "stiffness": StiffnessCost,
}


# core modules that register scenario-specific cost terms when imported
_TERM_PLUGINS = ("dsrl_drake.policies.dmp", "dsrl_drake.scenarios.switch_door", "dsrl_drake.plants.digging")


def _load_plugins() -> None:
    import importlib

    for mod in _TERM_PLUGINS:
        importlib.import_module(mod)


def register_term(type_name: str, cls) -> None:
    """Make a new cost term class available to :meth:`Task.from_config`."""
    TERM_TYPES[type_name] = cls


def make_term(spec: dict) -> CostTerm:
    """A cost term from ``{type: ..., <its fields>}``; unknown types/keys are errors."""
    if not isinstance(spec, dict) or "type" not in spec:
        raise ValueError(f"each cost term needs a 'type' key, got {spec!r}")
    spec = dict(spec)
    typ = spec.pop("type")
    if typ not in TERM_TYPES:
        _load_plugins()
    if typ not in TERM_TYPES:
        raise ValueError(f"unknown cost term type {typ!r}; known: {sorted(TERM_TYPES)}")
    cls = TERM_TYPES[typ]
    allowed = {f.name for f in fields(cls) if f.name != "kind"}
    unknown = set(spec) - allowed
    if unknown:
        raise ValueError(f"unknown key(s) {sorted(unknown)} for cost term {typ!r}; "
                         f"allowed: {sorted(allowed)}")
    try:
        return cls(**spec)
    except TypeError as exc:
        raise ValueError(f"cost term {typ!r}: {exc}") from None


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
