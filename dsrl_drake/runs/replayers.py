"""The replayers of the shipped scenario types (:mod:`dsrl_drake.runs.replay`).

Each is ``fn(request: ReplayRequest) -> Path``: it rebuilds the run's scenario, simulates
the nominal (noiseless) rollout of ``request.theta`` and writes ``request.out`` with
:func:`dsrl_drake.viz.record_html`. They are registered by qualified name
(``"dsrl_drake.runs.replayers:replay_point_mass"``, ...), so this module is imported only
when a run of its type is replayed.

:func:`replay_point_mass` (``point_mass``)
    The Drake point-mass diagram (:func:`~dsrl_drake.scenarios.point_mass.build_point_mass_diagram`
    with a Meshcat), start/situation ``situation`` (default 0) of the run; drawn in a
    top-down orthographic view of the x1-x2 plane: the plant's sphere, the reference
    (blue, a moving marker and its path), the measured path (red marker and path),
    the divergent field's ridge (grey) if any, the goal (green) and via points
    (orange) of the task.
:func:`replay_reference` (``reference``)
    Kinematic runs (Rey Sec. 3-4) have no physical scene: the reference computed by
    the run's own backend is drawn as a moving sphere along its path, with the
    goal, via points and obstacle walls, in the same 2-D view (no Diagram is built;
    the animation is written with ``Meshcat.SetTransform(..., time_in_recording)``).
:func:`replay_digging` (``digging``)
    The iiwa digging scenario (:mod:`dsrl_drake.scenarios.digging`, Rey Sec. 6): the
    run's policy (``runs.problem.build_policy(cfg.policy, run_dir)``) with the theta
    of the update, on bed ``bed`` (default 0; index into the ``beds`` of the run's
    scene, ``runs.digging_runs.digging_config``), simulated once in the digging Diagram
    with a ``MeshcatVisualizer``; drawn in 3-D (iiwa, shovel, box, pebbles) with the
    reference path (blue) and the measured tool path (red). Writes a JSON file next
    to the HTML with the rollout's cost components and payload. With ``bed_mode:
    seed`` the learning's own nominal rollout of an update ran on the bed its seed
    selected: the replay on another bed is the same policy on other gravel.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from pydrake.geometry import Rgba, Sphere
from pydrake.math import RigidTransform

from dsrl_drake.core.checks import check_int
from dsrl_drake.core.config import ConfigError
from dsrl_drake.core.io import write_json
from dsrl_drake.runs.replay import ReplayRequest
from dsrl_drake.viz.drawing import (
    add_polyline,
    fit_bounds,
    record_marker,
    set_perspective_view,
    set_plane_view,
)
from dsrl_drake.viz.recording import record_html

__all__ = ["replay_digging", "replay_point_mass", "replay_reference"]

# colours (RGBA) of the replays
_REF = (0.15, 0.35, 0.95, 1.0)
_ACT = (0.9, 0.2, 0.1, 1.0)
_GOAL = (0.1, 0.7, 0.2, 1.0)
_VIA = (1.0, 0.55, 0.0, 1.0)
_RIDGE = (0.55, 0.55, 0.55, 1.0)
_WALL = (0.3, 0.3, 0.3, 1.0)

#: World y (m) of the paths drawn in digging replays: the task plane (y = 0) projected
#: onto the front of the gravel box (outer face at y = -0.17), on the camera's side.
_DIG_PATH_Y = -0.175


# ================================================================= 2-D helpers
def _task_marks(problem, offset: np.ndarray) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Goal points and via points of the task (world frame) minus ``offset``."""
    from dsrl_drake.learning.costs import GoalCost, ViaPointCost, ViaPointSetsCost

    goals, vias = [], []
    for term in problem.task.terms:
        if isinstance(term, GoalCost) and term.goal.size >= 2:
            goals.append(term.goal[:2] - offset)
        elif isinstance(term, ViaPointCost) and term.points.shape[1] >= 2:
            vias += list(term.points[:, :2] - offset)
        elif isinstance(term, ViaPointSetsCost):
            for s in term.sets:
                if s.shape[1] >= 2:
                    vias += list(s[:, :2] - offset)
    return goals, vias


def _draw_marks(meshcat, prefix: str, goals, vias, radius: float, z: float) -> None:
    for i, g in enumerate(goals):
        meshcat.SetObject(f"{prefix}/goal_{i}", Sphere(1.3 * radius), Rgba(*_GOAL))
        meshcat.SetTransform(f"{prefix}/goal_{i}", RigidTransform([g[0], g[1], z]))
    for i, v in enumerate(vias):
        meshcat.SetObject(f"{prefix}/via_{i}", Sphere(radius), Rgba(*_VIA))
        meshcat.SetTransform(f"{prefix}/via_{i}", RigidTransform([v[0], v[1], z]))


def _draw_walls(meshcat, prefix: str, walls, offset: np.ndarray, z: float) -> None:
    for i, w in enumerate(walls):
        lo, hi = np.asarray(w.lower, float)[:2] - offset, np.asarray(w.upper, float)[:2] - offset
        box = np.array([[lo[0], lo[1]], [hi[0], lo[1]], [hi[0], hi[1]], [lo[0], hi[1]],
                        [lo[0], lo[1]]])
        add_polyline(meshcat, f"{prefix}/wall_{i}", box, rgba=_WALL, width=3.0, z=z)


def _problem(req: ReplayRequest):
    """``(cfg, problem)`` of the run, rebuilt in process (no pool) from its ``config.yaml``.

    The problem's policy is refitted from the config (as the run fitted it); a replayer
    that needs the run's stored ``policy_initial.npz`` loads it itself. Raises
    ``ValueError`` (the backend closed) if that policy's size differs from the theta's.
    """
    from dsrl_drake.runs.config import load_config
    from dsrl_drake.runs.problem import build_problem

    cfg = load_config({**req.config, "parallel": "none"} if "parallel" in req.config
                      else req.config, base=req.run_dir)  # one nominal rollout: no pool
    problem = build_problem(cfg, req.run_dir)
    if problem.policy.n_params != req.theta.size:
        problem.backend.close()
        raise ValueError(f"theta has {req.theta.size} parameters, the run's policy "
                         f"{problem.policy.n_params}")
    return cfg, problem


# ================================================================== point mass
def replay_point_mass(req: ReplayRequest) -> Path:
    """The nominal rollout of a ``scenario.type: point_mass`` run, top-down in 2-D."""
    from dsrl_drake.policies.gmr import GmrPolicy
    from dsrl_drake.scenarios.point_mass import build_point_mass_diagram, simulate_point_mass

    req.check_no_bed()
    cfg, problem = _problem(req)
    try:
        inner = problem.backend.inner
        pmc, x0s, situations = inner.cfg, inner.x0s, inner.situations
    finally:
        problem.backend.close()
    stored = req.run_dir / "policy_initial.npz"
    policy = GmrPolicy.load(stored) if stored.is_file() else problem.policy
    s = req.situation
    if s >= len(x0s):
        raise ValueError(f"situation must be < {len(x0s)} (starts x situations of the run), "
                         f"got {s}")
    goal = np.asarray(problem.policy.goal, float)[:2]  # plant frame = goal-centred frame
    goals, vias = _task_marks(problem, goal)
    ridge = pmc.field.path_array if pmc.field is not None else None
    out: dict[str, Any] = {}

    def simulate(handle):
        out.update(simulate_point_mass(handle, req.theta, x0s[s], situations[s]))
        return out

    def decorate(meshcat, res, fps):
        pts = [res["x"], res["x_ref"], *(np.atleast_2d(g) for g in goals)]
        if vias:
            pts.append(np.array(vias))
        if ridge is not None:
            pts.append(ridge)
        bounds = fit_bounds(np.vstack(pts))
        out["bounds"] = bounds
        r = 0.018 * (bounds[1] - bounds[0])
        t = np.arange(res["x"].shape[0]) * pmc.dt
        if ridge is not None:
            add_polyline(meshcat, "/replay/ridge", ridge, rgba=_RIDGE, width=2.0, z=-r)
        add_polyline(meshcat, "/replay/reference_path", res["x_ref"], rgba=_REF, width=2.0)
        add_polyline(meshcat, "/replay/measured_path", res["x"], rgba=_ACT, width=2.0)
        _draw_marks(meshcat, "/replay", goals, vias, 0.8 * r, z=0.0)
        record_marker(meshcat, "/replay/reference", t, res["x_ref"], radius=r, rgba=_REF,
                      fps=fps, z=2 * r)
        record_marker(meshcat, "/replay/measured", t, res["x"], radius=r, rgba=_ACT, fps=fps,
                      z=3 * r)

    return record_html(
        lambda mc: build_point_mass_diagram(policy, pmc, meshcat=mc), simulate, req.out,
        fps=req.fps, decorate=decorate,
        view=lambda mc: set_plane_view(mc, out["bounds"], "xy"))


# =================================================================== reference
def replay_reference(req: ReplayRequest) -> Path:
    """The reference of a kinematic (``scenario.type: reference``) run, as a moving sphere."""
    req.check_no_bed()
    cfg, problem = _problem(req)
    try:
        tb = problem.backend.run(req.theta[None])
    finally:
        problem.backend.close()
    x = tb.x[0]  # (S, n+1, d), world frame
    s = req.situation
    if s >= x.shape[0]:
        raise ValueError(f"situation must be < {x.shape[0]} (the run's starts), got {s}")
    path = x[s, :, :2]
    if tb.failed is not None and bool(np.asarray(tb.failed).reshape(-1)[0]):
        raise ValueError(f"the nominal rollout of update {req.update} failed (non-finite)")
    path = path[np.all(np.isfinite(path), axis=1)]
    zero = np.zeros(2)
    goals, vias = _task_marks(problem, zero)
    walls = cfg.scenario.obstacle or []
    pts = [path, *(np.atleast_2d(g) for g in goals)]
    if vias:
        pts.append(np.array(vias))
    for w in walls:
        pts.append(np.array([w.lower[:2], w.upper[:2]], float))
    bounds = fit_bounds(np.vstack(pts))
    r = 0.018 * (bounds[1] - bounds[0])
    t = np.arange(path.shape[0]) * tb.dt

    def simulate(_):
        return None

    def decorate(meshcat, _res, fps):
        _draw_walls(meshcat, "/replay", walls, zero, z=-r)
        add_polyline(meshcat, "/replay/reference_path", path, rgba=_REF, width=2.0)
        _draw_marks(meshcat, "/replay", goals, vias, 0.8 * r, z=0.0)
        record_marker(meshcat, "/replay/reference", t, path, radius=r, rgba=_REF, fps=fps,
                      z=2 * r)

    return record_html(lambda mc: None, simulate, req.out, fps=req.fps, decorate=decorate,
                       view=lambda mc: set_plane_view(mc, bounds, "xy"))


# ===================================================================== digging
def _digging_bed(dcfg, bed: int | None):
    """(index, resolved path, Bed) of bed ``bed`` (default 0) of a DiggingConfig."""
    from dsrl_drake.scenarios.digging import Bed

    if not dcfg.beds:
        raise ConfigError("scenario.digging.beds: the run's digging scene lists no bed (a "
                          "replay needs at least one settled bed)")
    b = 0 if bed is None else check_int("bed", bed, minimum=0)
    if b >= len(dcfg.beds):
        raise ValueError(f"bed must be in 0..{len(dcfg.beds) - 1} (the run's scene has "
                         f"{len(dcfg.beds)} beds), got {bed}")
    path = dcfg.resolve(str(dcfg.beds[b]))
    return b, path, Bed.load(path)


def replay_digging(req: ReplayRequest) -> Path:
    """The nominal rollout of a ``scenario.type: digging`` run on one bed, in 3-D.

    The policy is the run's (``runs.problem.build_policy(cfg.policy, run_dir)``), the
    scene ``runs.digging_runs.digging_config(cfg)``, the bed ``req.bed`` (default 0)
    of its ``beds``. The recording shows the iiwa, the shovel, the box and the pebbles
    (``MeshcatVisualizer``), plus the reference path (blue) and the measured tool path
    (red), x1-x2 projected onto the box's front face, with markers moving along them.
    Next to the HTML, a JSON file (same name, ``.json``) holds the rollout's Eq. (35)
    cost components, payload, mean stiffness, bed and wall time.
    """
    from dsrl_drake.learning.costs import Task
    from dsrl_drake.runs.config import load_config
    from dsrl_drake.runs.digging_runs import digging_config
    from dsrl_drake.runs.problem import build_policy
    from dsrl_drake.scenarios.digging import DiggingBackend

    if req.situation != 0:
        raise ValueError(f"situation must be 0 for a digging run (it has one situation per "
                         f"bed; choose the bed with bed= / --bed), got {req.situation}")
    cfg = load_config(req.config, base=req.run_dir)
    policy, _ = build_policy(cfg.policy, req.run_dir)
    if policy.n_params != req.theta.size:
        raise ValueError(f"theta has {req.theta.size} parameters, the run's policy "
                         f"{policy.n_params}: config.yaml no longer builds the run's policy")
    dcfg = digging_config(cfg)
    b, bed_path, bed = _digging_bed(dcfg, req.bed)
    bed.check(dcfg)
    out: dict[str, Any] = {}

    def build(mc):
        return DiggingBackend(policy, dcfg, [bed], bed_mode="seed", meshcat=mc)

    def simulate(backend):
        tb = backend.run(req.theta[None], situations=np.array([0]))
        out.update(batch=tb, backend=backend)
        return tb

    def decorate(meshcat, tb, fps):
        goal = out["backend"].handle.goal
        xi = tb.x[0, 0] + goal  # world [x1, x2, phi]
        ref = tb.extras["xi_ref"][0, 0] + goal
        ok = np.all(np.isfinite(xi), axis=1) & np.all(np.isfinite(ref), axis=1)
        if not np.any(ok):
            return
        t = np.arange(xi.shape[0])[ok] * tb.dt
        y = _DIG_PATH_Y
        add_polyline(meshcat, "/replay/reference_path", ref[ok, :2], rgba=_REF, width=3.0,
                     z=y, plane="xz")
        add_polyline(meshcat, "/replay/tool_path", xi[ok, :2], rgba=_ACT, width=3.0, z=y,
                     plane="xz")
        meshcat.SetObject("/replay/goal", Sphere(0.012), Rgba(*_GOAL))
        meshcat.SetTransform("/replay/goal", RigidTransform(np.asarray([goal[0], y, goal[1]],
                                                                       float)))
        record_marker(meshcat, "/replay/reference", t, ref[ok, :2], radius=0.008, rgba=_REF,
                      fps=fps, z=y, plane="xz")
        record_marker(meshcat, "/replay/tool", t, xi[ok, :2], radius=0.008, rgba=_ACT,
                      fps=fps, z=y, plane="xz")

    page = record_html(build, simulate, req.out, fps=req.fps, decorate=decorate,
                       view=set_perspective_view)
    tb, backend = out["batch"], out["backend"]
    failed = bool(np.asarray(tb.failed).reshape(-1)[0])
    task = backend.task if not cfg.task else Task.from_config(cfg.task)  # as runs.learning
    costs = {k: float(np.asarray(v, float).reshape(-1)[0])
             for k, v in task.cost(tb).totals().items()}
    term = next((t for t in task.terms if hasattr(t, "payload")), None)
    info = {
        "run_dir": str(req.run_dir), "update": req.update, "bed": b, "bed_file": str(bed_path),
        "failed": failed, "html": str(page),
        "total": None if failed else float(sum(costs.values())),
        "components": None if failed else costs,
        "payload": None if failed or term is None else
        float(np.asarray(term.payload(tb), float).reshape(-1)[0]),
        "target_payload": float(dcfg.target_payload),
        "mean_stiffness": None if failed else float(np.mean(tb.stiffness[0, 0])),
        "episode_s": float(dcfg.episode.duration),
        "wall_time_s": float(np.asarray(tb.extras["wall_time"]).reshape(-1)[0]),
    }
    write_json(page.with_suffix(".json"), info)
    if failed:
        raise ValueError(f"the nominal rollout of update {req.update} on bed {b} failed in "
                         f"the simulator (the recording up to the failure is in {page})")
    return page
