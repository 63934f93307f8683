"""Side by side: a time-dependent (DMP + gain schedule) and a time-invariant (GMR DS +
stiffness) policy on one task, under pushes, holds and goal shifts. Numpy core.

The two policy families of the project drive the *same* impedance-controlled plant
through one small interface, a *reference family*: at every control step it turns its
state, the parameters and the measured position into the impedance reference
``(x_ref, v_ref, s)`` (world frame; ``s`` one isotropic stiffness), then advances its
state. The plant-side code (the numpy point mass here, the Drake iiwa in
:mod:`dsrl_drake.scenarios.side_by_side`) never knows which family it runs.

- :class:`DmpFamily` (Buchli Eq. (14)-(22)): the DMP of :mod:`dsrl_drake.policies.dmp` in task
  space (one DOF per task axis), open loop -- its phase is the clock, so a push or a
  hold does not change the reference (it "runs on"). Its first gain schedule is the
  isotropic stiffness (the others get no exploration: :meth:`DmpFamily.variances`).
  A goal shift moves the goal attractor of the transformation system (Eq. (14)) from
  the shift on; the forcing keeps its amplitude ``g_0 - q_0``.
- :class:`GmrFamily` (Rey Eq. (1), (4), (29)-(36)): the GMR policy of
  :mod:`dsrl_drake.policies.gmr` with a stiffness block of size 1. Its state is the
  integrated reference ``x_ref`` (world). ``anchor`` = 0 is Rey's open-loop reference
  (``x_ref_i = x_ref_{i-1} + GMR(x_ref_{i-1}) dt``); ``anchor`` = 1 is the closed loop
  that time-invariance allows: before each evaluation the reference is re-anchored to
  the measured position, ``x_ref <- x_ref + anchor (x - x_ref)``, so ``v_ref =
  GMR(x)``. The policy's input is goal-centred, ``x_ref - g(t)``: a goal shift moves
  the target frame and with it the whole field (Rey's "moving target frame").

Perturbations (:class:`Perturbation`, all in the config): a *push* (a constant
world-frame force on the end effector during ``[onset, onset + duration)``), a *hold*
(the end effector held still during its window: zero velocity, position kept) and a
*goal shift* (the goal moves by ``offset`` at ``onset``). A step ``i`` is in a window
when ``onset <= i dt < onset + duration`` (on the step-start time, as the discrete
plants sample their inputs).

:func:`simulate_point_mass` runs the one point-mass time loop of
:mod:`dsrl_drake.plants.point_mass` (:func:`~dsrl_drake.plants.point_mass.run_impedance_loop`:
Rey Eq. (29)-(33), the step and impedance law of ``simulate_impedance``, critical damping
``2 sqrt(s m)``; Buchli Eq. (20) with ``xi = 2 sqrt(m)`` is the same law), with the
perturbations. :func:`task_for` moves a task's goal term to the shifted goal, and
:func:`summarize` makes the mean +- std table.

Pure numpy; never imports Drake.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from typing import Any

import numpy as np

from dsrl_drake.core.checks import as_float_array, check_int, check_positive
from dsrl_drake.learning.costs import GoalCost, Task, TrajectoryBatch
from dsrl_drake.plants.point_mass import run_impedance_loop
from dsrl_drake.policies.dmp import Dmp

__all__ = [
    "DmpFamily",
    "GmrFamily",
    "GoalShift",
    "Hold",
    "Perturbation",
    "PlantSpec",
    "PointMassBackend",
    "Push",
    "goal_error",
    "markdown_table",
    "simulate_point_mass",
    "summarize",
    "task_for",
    "with_constant_stiffness",
]


# --------------------------------------------------------------- perturbations
def _set_window(obj: Any, name: str) -> None:
    """Check and store ``obj.onset`` (>= 0) and ``obj.duration`` (> 0) as floats."""
    object.__setattr__(obj, "onset", check_positive(f"{name}.onset", obj.onset,
                                                    allow_zero=True))
    object.__setattr__(obj, "duration", check_positive(f"{name}.duration", obj.duration))


def _vector(name: str, value: Any) -> tuple[float, ...]:
    """A non-empty finite vector as a tuple of floats."""
    v = as_float_array(name, value, ndim=1)
    if v.size == 0:
        raise ValueError(f"{name} must not be empty")
    return tuple(v.tolist())


@dataclass(frozen=True)
class Push:
    """A constant world-frame force on the end effector during ``[onset, onset + duration)``.

    ``force`` in the platform's force unit (point mass in mm: mN; iiwa: N), one entry per
    task axis.
    """

    force: tuple[float, ...]
    onset: float
    duration: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "force", _vector("push.force", self.force))
        _set_window(self, "push")


@dataclass(frozen=True)
class Hold:
    """The end effector held still (zero velocity) during ``[onset, onset + duration)``."""

    onset: float
    duration: float

    def __post_init__(self) -> None:
        _set_window(self, "hold")


@dataclass(frozen=True)
class GoalShift:
    """The goal (the target frame) moves by ``offset`` at ``onset`` and stays there."""

    offset: tuple[float, ...]
    onset: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "offset", _vector("goal_shift.offset", self.offset))
        object.__setattr__(self, "onset", check_positive("goal_shift.onset", self.onset,
                                                         allow_zero=True))


@dataclass(frozen=True)
class Perturbation:
    """One evaluation condition: any combination of a push, a hold and a goal shift
    (none of them: the unperturbed run)."""

    name: str = "none"
    push: Push | None = None
    hold: Hold | None = None
    goal_shift: GoalShift | None = None

    def check(self, dims: int, dt: float, n_steps: int) -> None:
        """``ValueError`` if a vector has the wrong size or a window starts after the
        horizon ``n_steps dt``."""
        horizon = n_steps * dt
        for kind in ("push", "hold", "goal_shift"):
            p = getattr(self, kind)
            if p is None:
                continue
            if p.onset >= horizon:
                raise ValueError(f"perturbation {self.name!r}: {kind}.onset = {p.onset} s is not "
                                 f"inside the horizon of {horizon:g} s")
        if self.push is not None and len(self.push.force) != dims:
            raise ValueError(f"perturbation {self.name!r}: push.force has {len(self.push.force)} "
                             f"entries, the task {dims}")
        if self.goal_shift is not None and len(self.goal_shift.offset) != dims:
            raise ValueError(f"perturbation {self.name!r}: goal_shift.offset has "
                             f"{len(self.goal_shift.offset)} entries, the task {dims}")

    def masks(self, dt: float, n_steps: int) -> dict[str, np.ndarray]:
        """Per step i (start time ``i dt``): ``push`` and ``hold`` (bool ``(n_steps,)``)."""
        t = np.arange(n_steps) * dt
        eps = 1e-9 * dt

        def win(p):
            if p is None:
                return np.zeros(n_steps, dtype=bool)
            return (t >= p.onset - eps) & (t < p.onset + p.duration - eps)

        return {"push": win(self.push), "hold": win(self.hold)}

    def goal_offsets(self, dims: int, dt: float, n_steps: int) -> np.ndarray:
        """``(n_steps + 1, dims)`` goal displacement at the sample times ``i dt``."""
        out = np.zeros((n_steps + 1, dims))
        g = self.goal_shift
        if g is not None:
            t = np.arange(n_steps + 1) * dt
            out[t >= g.onset - 1e-9 * dt] = np.asarray(g.offset)
        return out

    def push_forces(self, dims: int, dt: float, n_steps: int) -> np.ndarray:
        """``(n_steps, dims)`` the push force applied in each step."""
        f = np.zeros((n_steps, dims))
        if self.push is not None:
            f[self.masks(dt, n_steps)["push"]] = np.asarray(self.push.force)
        return f


def with_constant_stiffness(policy: Any, s0: float, *, length_scale: float = 1.0,
                            rel_std: float = 1e-3):
    """The GMR velocity field of ``policy`` (goal-centred inputs, a ``velocity`` block
    only) scaled in length by ``length_scale`` and given an isotropic stiffness block
    that is ``s0`` everywhere (Rey Sec. 5.3's uniform initial stiffness).

    The GMM gains one output dimension with mean ``s0``, standard deviation ``rel_std
    s0`` and no covariance with the others, so the velocity regression is unchanged
    (``v'(x) = length_scale v(x / length_scale)``, exact for GMR) and ``A0 = 0, b0 = s0``
    on the stiffness row. Works for EM and SEDS policies (a SEDS policy keeps its
    stability conditions).
    """
    from dsrl_drake.policies.gmr import GmrPolicy

    if tuple(policy.blocks) != (("velocity", policy.n_in),):
        raise ValueError(f"expected a policy with a velocity block only, got {policy.blocks}")
    s0 = check_positive("s0", s0)
    length_scale = check_positive("length_scale", length_scale)
    n_in = int(policy.n_in)
    D = 2 * n_in
    K = policy.n_components
    means = np.zeros((K, D + 1))
    means[:, :D] = policy.means * length_scale
    means[:, D] = s0
    covs = np.zeros((K, D + 1, D + 1))
    covs[:, :D, :D] = policy.covariances * length_scale**2
    covs[:, D, D] = (rel_std * s0) ** 2
    return GmrPolicy(policy.priors, means, covs, n_in,
                     blocks=(("velocity", n_in), ("stiffness", 1)),
                     goal=np.asarray(policy.goal) * length_scale,
                     parameterization=policy.parameterization)


# --------------------------------------------------------------- the families
class DmpFamily:
    """A task-space DMP with gain schedules as a reference family (open loop).

    Parameters
    ----------
    dmp : Dmp
        DOF d = task axis d (world frame, start ``q0``, goal ``goal``); ``dmp.n_steps``
        and ``dmp.dt`` are the episode's. The gain schedule of DOF 0 is the isotropic
        stiffness (clipped to ``[k_min, k_max]`` of DOF 0).
    """

    n_state = 0
    name = "dmp"

    def __init__(self, dmp: Dmp) -> None:
        if not isinstance(dmp, Dmp):
            raise TypeError(f"dmp must be a Dmp, got {type(dmp).__name__}")
        self.dmp = dmp
        self.dims = dmp.n_dofs
        self.n_params = dmp.n_params
        self.dt = dmp.dt
        self.n_steps = dmp.n_steps
        self.goal = dmp.goal.copy()

    @property
    def theta0(self) -> np.ndarray:
        return self.dmp.theta

    def variances(self, traj_std, gain_std) -> np.ndarray:
        """Exploration variances (:meth:`Dmp.exploration_variances`) with the unused gain
        schedules (DOFs 1..n-1) frozen (variance 0)."""
        v = self.dmp.exploration_variances(traj_std, gain_std)
        d = self.dmp
        gs = d.gain_slice.start
        v[gs + d.n_gain_basis:] = 0.0
        return v

    def reference(self, thetas, goal_offsets=None) -> dict[str, np.ndarray]:
        """Open-loop reference of ``thetas (N, P)``: ``x_ref, v_ref (N, T+1, d)``,
        ``s (N, T+1, 1)`` (clipped gain of DOF 0), ``phase (T+1,)``.

        ``goal_offsets (T+1, d)`` (world displacement of the goal at each sample time):
        the transformation system of step i attracts to ``goal + goal_offsets[i]``.
        """
        dm = self.dmp
        th = as_float_array("thetas", thetas, ndim=2, shape=(self.n_params,))
        T = dm.n_steps
        s = dm.phases
        gains = dm.gains(th[:, None, :], s)[..., :1]
        if goal_offsets is None or not np.any(goal_offsets):
            ro = dm.rollout(th)
            return {"x_ref": ro.q, "v_ref": ro.qd, "s": gains, "phase": s}
        off = as_float_array("goal_offsets", goal_offsets, ndim=2, shape=(T + 1, self.dims))
        f = dm.forcing(th[:, None, :], s[:T])                          # (N, T, d)
        shifted = {}
        q = np.empty((th.shape[0], T + 1, self.dims))
        v = np.zeros_like(q)
        q[:, 0] = dm.q0
        for i in range(T):
            key = tuple(off[i])
            if key not in shifted:
                shifted[key] = dm._copy(goal=dm.goal + off[i]) if any(key) else dm
            q[:, i + 1], v[:, i + 1] = shifted[key].step_forced(q[:, i], v[:, i], f[:, i])
        return {"x_ref": q, "v_ref": dm.tau * v, "s": gains, "phase": s}

    # the per-step interface (what a plant loop or a Drake system calls)
    def prepare(self, thetas, goal_offsets=None) -> dict[str, np.ndarray]:
        return self.reference(thetas, goal_offsets)

    def initial_state(self, x0) -> np.ndarray:
        return np.zeros((np.shape(x0)[0], 0))

    def learner_states(self, x_ref, goal_offsets=None) -> np.ndarray:
        """``(N, T, 1)`` the phases of steps 0..T-1 (what the PI² learner sees)."""
        n = np.shape(x_ref)[0]
        return np.broadcast_to(self.dmp.learner_states(), (n,) + (self.n_steps, 1)).copy()

    def outputs(self, i: int, state, x, prepared):
        """``(x_ref, v_ref, s, learner_state)`` of step i (``x`` is ignored: open loop)."""
        p = prepared
        k = min(i, p["x_ref"].shape[1] - 1)
        n = p["x_ref"].shape[0]
        return (p["x_ref"][:, k], p["v_ref"][:, k], p["s"][:, k],
                np.full((n, 1), p["phase"][k]))

    def next_state(self, i: int, state, out):
        return state


class GmrFamily:
    """A GMR dynamical system with an isotropic stiffness output as a reference family.

    Parameters
    ----------
    policy : GmrPolicy
        Goal-centred inputs (``dims``), blocks ``velocity`` and ``stiffness`` (size 1).
    goal : array (dims,)
        World position of the policy's origin (the target frame).
    dt : float
        Integration step of the reference (Rey Eq. (4), (32)).
    anchor : float
        0: open-loop integrated reference (Rey); 1: re-anchored to the measured
        position at every step (closed loop, ``v_ref = GMR(x)``); in between: a
        partial pull of the reference towards the measurement.
    """

    name = "gmr"

    def __init__(self, policy: Any, goal, dt: float, *, anchor: float = 0.0) -> None:
        slices = getattr(policy, "block_slices", None)
        if slices is None or "velocity" not in slices or "stiffness" not in slices:
            raise ValueError("the GMR family needs a policy with 'velocity' and 'stiffness' "
                             "blocks")
        st = slices["stiffness"]
        if st.stop - st.start != 1:
            raise ValueError(f"the GMR family uses one isotropic stiffness, the policy has "
                             f"{st.stop - st.start}")
        if int(policy.n_integrated) != int(policy.n_in):
            raise ValueError("the GMR family integrates only the velocity block")
        self.policy = policy
        self.dims = int(policy.n_in)
        self.n_state = self.dims
        self.n_params = int(policy.n_params)
        self.goal = as_float_array("goal", goal, ndim=1, shape=(self.dims,)).copy()
        self.dt = check_positive("dt", dt)
        anchor = float(anchor)
        if not 0.0 <= anchor <= 1.0:
            raise ValueError(f"anchor must be in [0, 1], got {anchor}")
        self.anchor = anchor
        self._vel, self._stiff = slices["velocity"], st

    @property
    def theta0(self) -> np.ndarray:
        return self.policy.theta

    def with_anchor(self, anchor: float) -> GmrFamily:
        return GmrFamily(self.policy, self.goal, self.dt, anchor=anchor)

    def prepare(self, thetas, goal_offsets=None) -> dict[str, Any]:
        th = as_float_array("thetas", thetas, ndim=2, shape=(self.n_params,))
        A, b = self.policy.kernel_parameters(th)
        return {"A": A, "b": b, "offsets": goal_offsets}

    def initial_state(self, x0) -> np.ndarray:
        """The reference starts at the (world) start positions ``x0 (N, dims)``."""
        return np.array(x0, dtype=float, copy=True)

    def outputs(self, i: int, state, x, prepared):
        """``(x_ref, v_ref, s, learner_state)``: the (re-anchored) reference, the policy's
        velocity and stiffness there, and its goal-centred input."""
        z = state if self.anchor == 0.0 else state + self.anchor * (x - state)
        g = self.goal
        off = prepared["offsets"]
        if off is not None:
            g = g + off[min(i, off.shape[0] - 1)]
        u = z - g
        y = self.policy.evaluate(u, prepared["A"], prepared["b"])
        return z, y[..., self._vel], y[..., self._stiff], u

    def learner_states(self, x_ref, goal_offsets=None) -> np.ndarray:
        """``(N, T, d)`` the goal-centred policy inputs of steps 0..T-1 from the logged
        (re-anchored) references ``x_ref (N, T+1, d)``."""
        x_ref = np.asarray(x_ref, dtype=float)
        g = self.goal if goal_offsets is None else self.goal + np.asarray(goal_offsets)
        return (x_ref - g)[:, :-1]

    def next_state(self, i: int, state, out):
        z, v_ref = out[0], out[1]
        return z + v_ref * self.dt


# ------------------------------------------------------------------ the plant
@dataclass(frozen=True)
class PlantSpec:
    """The impedance-controlled point mass (Rey Sec. 5.2; :mod:`dsrl_drake.plants.point_mass`)."""

    dt: float
    n_steps: int
    mass: float
    damping: float = 0.0
    s_min: float = 0.0
    s_max: float = float("inf")

    def __post_init__(self) -> None:
        object.__setattr__(self, "dt", check_positive("dt", self.dt))
        object.__setattr__(self, "n_steps", check_int("n_steps", self.n_steps, minimum=1))
        object.__setattr__(self, "mass", check_positive("mass", self.mass))
        object.__setattr__(self, "damping", check_positive("damping", self.damping,
                                                           allow_zero=True))
        if not 0.0 <= self.s_min <= self.s_max:
            raise ValueError(f"need 0 <= s_min <= s_max, got {self.s_min}, {self.s_max}")


class _FamilyReference:
    """A reference family with its state, as the :class:`ReferenceSource` of
    :func:`dsrl_drake.plants.point_mass.run_impedance_loop`."""

    def __init__(self, family, state, prepared) -> None:
        self.family, self.state, self.prepared = family, state, prepared

    def outputs(self, i: int, x: np.ndarray) -> tuple:
        return self.family.outputs(i, self.state, x, self.prepared)

    def advance(self, i: int, out: tuple) -> None:
        self.state = self.family.next_state(i, self.state, out)


def simulate_point_mass(family, thetas, x0, plant: PlantSpec,
                        perturbation: Perturbation | None = None) -> TrajectoryBatch:
    """Reference family + impedance law + point mass for ``thetas (N, P)`` at once.

    Step i (``i = 0..n-1``): the family gives ``(x_ref, v_ref, s)`` from its state and
    the measured ``x_i``; ``u = S (x_ref - x_i) + D (v_ref - v_i)``, ``S = clip(s)``,
    ``D = 2 sqrt(S m)``; the plant steps with ``u`` + push force (semi-implicit Euler), or
    stays put with zero velocity when held; then the family advances. This is
    :func:`dsrl_drake.plants.point_mass.run_impedance_loop` with the family as its
    reference, so without perturbation and with a GMR family at ``anchor = 0`` it is
    :func:`dsrl_drake.plants.point_mass.simulate_impedance`.

    Returns
    -------
    TrajectoryBatch
        ``x, velocities (N, 1, n+1, d)`` world positions and velocities, ``stiffness (N,
        1, n, 1)`` applied, ``policy_states (N, 1, n, k)`` what the learner sees (GMR: its
        goal-centred input; DMP: the phase), ``extras``: ``x_ref (N, 1, n+1, d)``, ``goal
        (n+1, d)`` the (shifted) world goal, ``failed (N,)``.
    """
    if not isinstance(plant, PlantSpec):
        raise TypeError(f"plant must be a PlantSpec, got {type(plant).__name__}")
    pert = Perturbation() if perturbation is None else perturbation
    d = family.dims
    n, dt = plant.n_steps, plant.dt
    if abs(family.dt - dt) > 1e-12:
        raise ValueError(f"the family's dt {family.dt} differs from the plant's {dt}")
    pert.check(d, dt, n)
    th = as_float_array("thetas", thetas, ndim=2, shape=(family.n_params,))
    N = th.shape[0]
    x0 = as_float_array("x0", x0, ndim=1, shape=(d,))
    offsets = pert.goal_offsets(d, dt, n)
    prepared = family.prepare(th, offsets if pert.goal_shift is not None else None)
    masks = pert.masks(dt, n)
    push = pert.push_forces(d, dt, n)
    x = np.broadcast_to(x0, (N, d)).copy()
    ref = _FamilyReference(family, family.initial_state(x), prepared)
    loop = run_impedance_loop(ref, x, np.zeros((N, d)), n, dt=dt, mass=plant.mass,
                              damping=plant.damping, s_min=plant.s_min, s_max=plant.s_max,
                              external_force=lambda i, x: push[i], held=masks["hold"])
    xs, vs, ss, ls = loop.x, loop.v, loop.stiffness, loop.learner_states
    last = family.outputs(n, ref.state, xs[:, n], prepared)[0]
    refs = np.concatenate([loop.x_ref, last[:, None]], axis=1)
    failed = ~(np.all(np.isfinite(xs), axis=(1, 2)) & np.all(np.isfinite(vs), axis=(1, 2)))
    goal = family.goal + offsets
    return TrajectoryBatch(x=xs[:, None], dt=dt, policy_states=ls[:, None],
                           stiffness=ss[:, None], velocities=vs[:, None],
                           extras={"x_ref": refs[:, None], "goal": goal}, failed=failed)


class PointMassBackend:
    """:func:`simulate_point_mass` as a rollout backend (``run(thetas, seeds=None,
    situations=None)``, ``situations`` the batch's :class:`Perturbation`; deterministic:
    ``seeds`` are ignored)."""

    def __init__(self, family, x0, plant: PlantSpec) -> None:
        self.family = family
        self.x0 = as_float_array("x0", x0, ndim=1, shape=(family.dims,))
        self.plant = plant
        self.n_params = family.n_params
        self.dt = plant.dt
        self.n_steps = plant.n_steps

    def run(self, thetas, seeds=None, situations: Perturbation | None = None
            ) -> TrajectoryBatch:
        th = as_float_array("thetas", thetas, ndim=2, shape=(self.n_params,), finite=False)
        bad = ~np.all(np.isfinite(th), axis=1)
        tb = simulate_point_mass(self.family, np.where(bad[:, None], 0.0, th), self.x0,
                                 self.plant, situations)
        tb.failed = tb.failed | bad
        for a in (tb.x, tb.velocities, tb.stiffness, tb.extras["x_ref"]):
            a[tb.failed] = np.nan
        return tb

    def close(self) -> None:
        pass


# ------------------------------------------------------------------ evaluation
def task_for(task: Task, goal_offset) -> Task:
    """A copy of ``task`` whose goal terms aim at ``goal + goal_offset`` (the shifted
    target); the other terms are shared."""
    off = np.asarray(goal_offset, dtype=float)
    if not np.any(off):
        return task
    terms = []
    for t in task.terms:
        if isinstance(t, GoalCost):
            t = copy.copy(t)
            t.goal = t.goal + off[: t.goal.shape[0]]
        terms.append(t)
    return Task(terms, situation_reduce=task.situation_reduce, R=task.R)


def goal_error(traj: TrajectoryBatch, goal) -> np.ndarray:
    """``||x_T - goal||`` of every rollout (first situation), shape ``(N,)``."""
    g = np.asarray(goal, dtype=float)
    e = traj.x[..., 0, -1, : g.shape[-1]] - g
    return np.sqrt(np.sum(e * e, axis=-1))


def _ms(a) -> dict:
    a = np.asarray(a, dtype=float)
    ok = a[np.isfinite(a)]
    return {"mean": float(ok.mean()) if ok.size else float("nan"),
            "std": float(ok.std()) if ok.size else float("nan"),
            "n": int(ok.size), "n_failed": int(a.size - ok.size), "per_seed": a.tolist()}


def summarize(results: dict) -> dict:
    """``{row: {perturbation: {"cost": array (seeds,), "goal_error": ...}}}`` -> the same
    nesting with mean, std, n and the per-seed values (non-finite values are failures,
    left out of mean and std and counted)."""
    return {row: {p: {k: _ms(v) for k, v in cell.items()} for p, cell in cols.items()}
            for row, cols in results.items()}


def markdown_table(summary: dict, columns, *, unit: str, digits: int = 3,
                   labels: dict | None = None) -> str:
    """One markdown table: a row per policy family / mode, a column per perturbation,
    each cell ``cost mean ± std / goal error mean ± std`` (``n/a`` where not run)."""
    labels = labels or {}
    head = "| policy | " + " | ".join(columns) + " |"
    sep = "|---|" + "---|" * len(columns)
    lines = [head, sep]

    def f(x):
        return f"{x:.{digits}g}"

    for row, cols in summary.items():
        cells = []
        for c in columns:
            if c not in cols:
                cells.append("n/a")
                continue
            cost, ge = cols[c]["cost"], cols[c]["goal_error"]
            fail = f" ({cost['n_failed']} failed)" if cost["n_failed"] else ""
            cells.append(f"{f(cost['mean'])} ± {f(cost['std'])} / "
                         f"{f(ge['mean'])} ± {f(ge['std'])} {unit}{fail}")
        lines.append(f"| {labels.get(row, row)} | " + " | ".join(cells) + " |")
    return "\n".join(lines)
