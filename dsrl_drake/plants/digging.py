"""The digging task of Rey Sec. 6, numpy parts: scripted teacher and the payload scale.

No Drake import (numpy core): the Drake scene, the Diagram and its backend are in
:mod:`dsrl_drake.scenarios.digging`; the cost of Rey Eq. (35) on the arrays they log
(payload weight from the F/T weld, interaction forces, :func:`digging_task`) is in
:mod:`dsrl_drake.learning.costs.digging`.

Frames
------
Task state ``xi = [x1, x2, phi]``: x1 = world x (horizontal), x2 = world z (up), phi
the shovel's pitch in the x-z plane (a rotation about world -y, ``phi > 0`` lifts
the blade tip), see :mod:`dsrl_drake.plants.cartesian`. Demonstrations, policies and the
trajectories of :class:`~dsrl_drake.learning.costs.TrajectoryBatch` use the *goal-centred*
task frame ``xi - xi_goal`` (``xi_goal`` = the end pose of the scoop, lifted out of
the gravel). ``W_target`` of the gravel cost is a physical constant of the scene, the
weight of gravel filling the blade level (:func:`level_fill_weight`), not a tuning knob.

Scripted teacher (Rey: five human demonstrations in soil)
---------------------------------------------------------
:func:`scripted_scoop` turns a :class:`ScoopParams` into one demonstration
``xi(t)``: from the start pose (above the bed, blade level) the shovel tilts its
tip down to the attack angle and plunges at the entry point to the dig depth, drags
forward at that depth, rotates the tip up (scoops) while rising, and lifts to the
goal. The path is a shape-preserving cubic (PCHIP) through six waypoints,
parameterized by arc length in ``(x1, x2, l_phi phi)``; the time law is a
cruise speed with smooth (raised-cosine) acceleration from rest and deceleration to
rest at the goal. :func:`teacher_demos` draws the stated variation between demos:
entry point, dig depth, attack angle and speed (:data:`TEACHER_VARIATION`).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field

import numpy as np

from dsrl_drake.core.checks import as_float_array, as_generator, check_int, check_positive
from dsrl_drake.core.io import write_npz
from dsrl_drake.demos.demonstrations import Demonstrations

__all__ = [
    "GRAVITY",
    "TEACHER_VARIATION",
    "ScoopParams",
    "level_fill_weight",
    "load_digging_demos",
    "save_digging_demos",
    "scripted_scoop",
    "teacher_demos",
    "teacher_params",
]

#: Standard gravity (m/s^2), Drake's default.
GRAVITY = 9.81


# ========================================================================= payload
def level_fill_weight(blade_inner: Sequence[float], bulk_density: float,
                      gravity: float = GRAVITY) -> float:
    """Weight (N) of gravel filling the blade level: ``L W H rho_bulk g``.

    Parameters
    ----------
    blade_inner : (3,)
        Inner length, width and wall height of the blade (m).
    bulk_density : float
        Bulk density of the bed (kg/m^3): pebble mass per bed volume.
    gravity : float
    """
    dims = as_float_array("blade_inner", blade_inner, ndim=1, shape=(3,))
    if np.any(dims <= 0):
        raise ValueError(f"blade_inner must be positive, got {dims}")
    rho = check_positive("bulk_density", bulk_density)
    return float(np.prod(dims) * rho * check_positive("gravity", gravity))


# ========================================================================= teacher
@dataclass(frozen=True)
class ScoopParams:
    """One scripted scoop (world frame, SI); the tool point is the blade floor's centre.

    Attributes
    ----------
    entry_x : float
        x1 of the tool point at the bottom of the slice-in (m).
    depth : float
        Height of the tool point at the bottom of the slice-in (m, world z).
    angle : float
        Attack pitch of the slice-in (rad, < 0: tip down); the shovel slices in along
        its own blade axis, so the blade's edge, not its face, leads.
    drag_depth : float
        Height of the tool point at the end of the drag (m).
    drag : float
        Length of the drag (m).
    drag_angle : float
        Pitch at the end of the drag (rad).
    speed : float
        Cruise speed along the path (m/s, in ``(x1, x2, l_phi phi)``).
    scoop_angle : float
        Pitch at the end of the scoop rotation (rad, > 0: tip up).
    approach : float
        Height of the tool point above the slice-in's bottom where the slice starts (m).
    """

    entry_x: float = 0.56
    depth: float = 0.065
    angle: float = -0.80
    drag_depth: float = 0.025
    drag: float = 0.18
    drag_angle: float = -0.15
    speed: float = 0.06
    scoop_angle: float = 0.45
    approach: float = 0.09

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if not isinstance(v, (int, float)) or isinstance(v, bool) or not math.isfinite(v):
                raise ValueError(f"ScoopParams.{f.name} must be a finite number, got {v!r}")
        for name in ("speed", "drag", "approach"):
            check_positive(f"ScoopParams.{name}", getattr(self, name))
        if not -1.4 < self.angle < 0:
            raise ValueError(f"ScoopParams.angle must be in (-1.4, 0) (tip down), got "
                             f"{self.angle}")


#: The stated variation of the five teacher demonstrations (``teacher_demos``):
#: half-widths of uniform draws around :class:`ScoopParams` defaults.
TEACHER_VARIATION: dict[str, float] = {
    "entry_x": 0.02,        # entry point +- 2 cm
    "depth": 0.008,         # slice-in depth +- 8 mm
    "drag_depth": 0.008,    # drag depth +- 8 mm
    "angle": 0.10,          # attack angle +- 0.1 rad (5.7 deg)
    "speed": 0.01,          # cruise speed +- 1 cm/s
}


def _smooth_speed_law(length: float, speed: float, ramp: float, dt: float
                      ) -> tuple[np.ndarray, np.ndarray]:
    """Arc length ``u(t)`` and rate: raised-cosine ramps (duration ``ramp``) and a cruise.

    Returns samples ``u_k, u_dot_k`` at ``t_k = k dt`` from rest at 0 to rest at
    ``length``.
    """
    ramp = min(ramp, length / speed)  # short paths: ramps only
    cruise = max(length / speed - ramp, 0.0)  # each ramp covers speed * ramp / 2
    total = 2.0 * ramp + cruise
    n = int(math.ceil(total / dt))
    t = np.arange(n + 1) * dt
    v = np.full_like(t, speed)
    up = t < ramp
    v[up] = speed * 0.5 * (1.0 - np.cos(np.pi * t[up] / ramp))
    down = t > ramp + cruise
    td = np.minimum(t[down] - ramp - cruise, ramp)
    v[down] = speed * 0.5 * (1.0 + np.cos(np.pi * td / ramp))
    u = np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * dt)])
    scale = length / u[-1]
    return u * scale, v * scale


def scoop_waypoints(params: ScoopParams, start: Sequence[float], goal: Sequence[float]
                    ) -> np.ndarray:
    """The six waypoints (6, 3) ``[x1, x2, phi]`` of a scripted scoop (world).

    start; the slice-in start (``approach`` above the slice's bottom, on the line
    through it along the blade axis at ``angle``); the slice's bottom
    (``entry_x, depth, angle``); the end of the drag (``drag`` further,
    ``drag_depth``, ``drag_angle``); scooped (3 cm further and higher,
    ``scoop_angle``); the goal.
    """
    start = as_float_array("start", start, ndim=1, shape=(3,))
    goal = as_float_array("goal", goal, ndim=1, shape=(3,))
    p = params
    run = p.approach / math.tan(-p.angle)
    x_end = p.entry_x + p.drag
    return np.array([
        start,
        [p.entry_x - run, p.depth + p.approach, p.angle],   # slice-in start, tip down
        [p.entry_x, p.depth, p.angle],                      # bottom of the slice-in
        [x_end, p.drag_depth, p.drag_angle],                # end of the drag
        [x_end + 0.03, p.drag_depth + 0.03, p.scoop_angle],  # scooped: tip up
        goal,                                               # lifted out
    ])


def scripted_scoop(params: ScoopParams, start: Sequence[float], goal: Sequence[float], *,
                   dt: float = 0.01, ramp: float = 0.6, angle_length: float = 0.1,
                   hold: float = 0.5) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One demonstration of the scripted teacher (module docstring).

    Parameters
    ----------
    params : ScoopParams
    start, goal : (3,)
        World ``[x1, x2, phi]`` of the start (the robot's home) and of the goal.
    dt : float
        Sample period (s).
    ramp : float
        Duration of the acceleration from rest and of the final deceleration (s).
    angle_length : float
        ``l_phi`` (m/rad): weight of the pitch in the arc length.
    hold : float
        Time at rest at the goal appended at the end (s).

    Returns
    -------
    times (n,), xi (n, 3), xi_dot (n, 3)
        World-frame positions and their rates (``xi_dot`` analytic along the path).
    """
    from scipy.interpolate import PchipInterpolator

    dt = check_positive("dt", dt)
    wp = scoop_waypoints(params, start, goal)
    scale = np.array([1.0, 1.0, check_positive("angle_length", angle_length)])
    seg = np.linalg.norm(np.diff(wp * scale, axis=0), axis=1)
    if np.any(seg <= 1e-6):
        raise ValueError(f"scoop waypoints must be distinct, got {wp.tolist()}")
    knots = np.concatenate([[0.0], np.cumsum(seg)])
    path = PchipInterpolator(knots, wp, axis=0)
    dpath = path.derivative()
    # Normalize the rate by the true arc length of the interpolant (PCHIP overshoots
    # the chord slightly), sampled finely.
    uu = np.linspace(0.0, knots[-1], 4001)
    ds = np.linalg.norm(dpath(uu) * scale, axis=1)
    arc = np.concatenate([[0.0], np.cumsum(0.5 * (ds[1:] + ds[:-1]) * np.diff(uu))])
    s, s_dot = _smooth_speed_law(arc[-1], params.speed, ramp, dt)
    u = np.interp(s, arc, uu)
    u_dot = s_dot / np.maximum(np.interp(u, uu, ds), 1e-12)
    xi = path(u)
    xi_dot = dpath(u) * u_dot[:, None]
    xi[-1], xi_dot[-1] = wp[-1], 0.0
    n_hold = int(round(check_positive("hold", hold, allow_zero=True) / dt))
    if n_hold:
        xi = np.concatenate([xi, np.repeat(xi[-1:], n_hold, axis=0)])
        xi_dot = np.concatenate([xi_dot, np.zeros((n_hold, 3))])
    times = np.arange(xi.shape[0]) * dt
    return times, xi, xi_dot


def teacher_params(n_demos: int = 5, *, seed=0, base: ScoopParams | None = None,
                   variation: dict[str, float] | None = None) -> list[ScoopParams]:
    """The teacher's :class:`ScoopParams` of ``n_demos`` demos (uniform draws, stated widths).

    Each parameter of ``base`` named in ``variation`` (default
    :data:`TEACHER_VARIATION`) is drawn uniformly in ``base +- half-width``; per demo,
    the draws are taken in alphabetical order of the names.
    """
    n_demos = check_int("n_demos", n_demos, minimum=1)
    base = ScoopParams() if base is None else base
    variation = dict(TEACHER_VARIATION if variation is None else variation)
    unknown = set(variation) - set(asdict(base))
    if unknown:
        raise ValueError(f"unknown variation keys {sorted(unknown)}; ScoopParams has "
                         f"{sorted(asdict(base))}")
    rng = as_generator(seed)
    out = []
    for _ in range(n_demos):
        values = asdict(base)
        for name in sorted(variation):  # a fixed order: the draws do not depend on the dict's
            half = variation[name]
            values[name] = float(values[name] + rng.uniform(-half, half))
        out.append(ScoopParams(**values))
    return out


def teacher_demos(params: Sequence[ScoopParams], start: Sequence[float],
                  goal: Sequence[float], *, dt: float = 0.01, n_samples: int = 400,
                  **scoop_kw) -> Demonstrations:
    """Goal-centred :class:`~dsrl_drake.demos.demonstrations.Demonstrations` from scripted scoops.

    Each scoop (:func:`scripted_scoop`) is resampled to ``n_samples`` samples equally
    spaced in its own time (the demos differ in speed, hence duration);
    ``positions`` = ``xi - goal``, ``velocities`` = ``xi_dot``. The goal (world) is in
    ``meta["goal"]``.
    """
    n_samples = check_int("n_samples", n_samples, minimum=2)
    goal = as_float_array("goal", goal, ndim=1, shape=(3,))
    pos, vel, tim = [], [], []
    for p in params:
        t, xi, xd = scripted_scoop(p, start, goal, dt=dt, **scoop_kw)
        tt = np.linspace(0.0, t[-1], n_samples)
        pos.append(np.stack([np.interp(tt, t, xi[:, j]) for j in range(3)], axis=1) - goal)
        vel.append(np.stack([np.interp(tt, t, xd[:, j]) for j in range(3)], axis=1))
        tim.append(tt)
    return Demonstrations(np.array(pos), np.array(vel), np.array(tim), units="m",
                          name="scripted_scoop", meta={"goal": goal.tolist()})


def save_digging_demos(path, demos: Demonstrations, goal: Sequence[float],
                       params: Sequence[ScoopParams], start: Sequence[float]):
    """Write the demos (``Demonstrations.save`` layout) plus the goal, start and teacher
    parameters (``teacher_<field>`` arrays), so :meth:`Demonstrations.load` still reads it."""
    from pathlib import Path

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    arrays = dict(positions=demos.positions, velocities=demos.velocities, times=demos.times,
                  units=np.array(demos.units), name=np.array(demos.name),
                  goal=as_float_array("goal", goal, ndim=1, shape=(3,)),
                  start=as_float_array("start", start, ndim=1, shape=(3,)))
    for name in asdict(ScoopParams()):
        arrays[f"teacher_{name}"] = np.array([getattr(p, name) for p in params])
    return write_npz(path, **arrays)


@dataclass
class DiggingDemos:
    """What :func:`load_digging_demos` returns."""

    demos: Demonstrations
    goal: np.ndarray
    start: np.ndarray
    params: list[ScoopParams] = field(default_factory=list)


def load_digging_demos(path) -> DiggingDemos:
    """Read a file written by :func:`save_digging_demos`."""
    demos = Demonstrations.load(path)
    with np.load(path, allow_pickle=False) as data:
        if "goal" not in data.files or "start" not in data.files:
            raise ValueError(f"{path} is not a digging demos file (no goal/start)")
        goal, start = data["goal"].copy(), data["start"].copy()
        names = list(asdict(ScoopParams()))
        params = []
        if all(f"teacher_{n}" in data.files for n in names):
            cols = {n: data[f"teacher_{n}"] for n in names}
            params = [ScoopParams(**{n: float(cols[n][i]) for n in names})
                      for i in range(demos.n_demos)]
    return DiggingDemos(demos=demos, goal=goal, start=start, params=params)
