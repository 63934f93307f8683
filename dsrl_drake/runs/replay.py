"""Replays of run directories: the nominal rollout of an update as a self-contained HTML page.

:func:`replay_run` reads a run directory (see :mod:`dsrl_drake.runs.learning`), picks the
policy parameters of update ``u`` (:func:`theta_of_update`), rebuilds the run's
scenario with a Meshcat visualizer, simulates the nominal (noiseless) rollout of
that theta and writes ``replay_update_<u>.html`` into the run directory: a
``MeshcatVisualizer`` recording saved with ``Meshcat.StaticHtml()``, viewable
offline in any browser (:func:`dsrl_drake.viz.meshcat_viz.record_html`).

Updates
-------
"Update u" is the theta the learner held after ``u`` updates: ``u = 0`` is the
initial policy, ``u = n`` (the number of completed updates, the default) the
latest, and for ``0 <= u < n`` it is the theta update ``u`` started from, whose
nominal rollout is the ``<component>/noiseless`` entry of history record ``u``.
Sources, in order:

1. ``thetas.npz`` (:data:`THETAS_FILE`): array ``thetas (n + 1, P)``, row u = theta
   after u updates, rewritten atomically by :mod:`dsrl_drake.runs.learning` after every
   update (see :func:`read_thetas` for the format);
2. without it: ``checkpoint.npz`` (``theta0`` at u = 0, ``theta`` at its ``update``),
   ``policy_initial.npz`` (u = 0) and ``policy_final.npz`` (u = n_updates);
3. any other u with ``recompute=True``: the learning is re-run in memory for u
   updates from the run's config and root seed (deterministic: the noise of update
   u, rollout r comes from ``SeedSequence(seed, spawn_key=(u, r))``), which costs
   u updates' rollouts.

Scenarios
---------
A dispatch table on ``config.yaml``'s ``scenario.type`` (:func:`register_replayer`):

``point_mass``
    The Drake point-mass diagram (:func:`~dsrl_drake.scenarios.point_mass.build_point_mass_diagram`
    with a Meshcat), start/situation ``situation`` (default 0) of the run; drawn in a
    top-down orthographic view of the x1-x2 plane: the plant's sphere, the reference
    (blue, a moving marker and its path), the measured path (red marker and path),
    the divergent field's ridge (grey) if any, the goal (green) and via points
    (orange) of the task.
``reference``
    Kinematic runs (Rey Sec. 3-4) have no physical scene: the reference computed by
    the run's own backend is drawn as a moving sphere along its path, with the
    goal, via points and obstacle walls, in the same 2-D view (no Diagram is built;
    the animation is written with ``Meshcat.SetTransform(..., time_in_recording)``).
``digging``
    The iiwa digging scenario (:mod:`dsrl_drake.scenarios.digging`, Rey Sec. 6): the
    run's policy (``runs.build_policy(cfg.policy, run_dir)``) with the theta of the
    update, on bed ``bed`` (default 0; index into the ``beds`` of the run's scene,
    ``runs.digging_config``), simulated once in the digging Diagram with a
    ``MeshcatVisualizer``; drawn in 3-D (iiwa, shovel, box, pebbles) with the
    reference path (blue) and the measured tool path (red). Writes a JSON file next
    to the HTML with the rollout's cost components and payload. With ``bed_mode:
    seed`` the learning's own nominal rollout of an update ran on the bed its seed
    selected: the replay on another bed is the same policy on other gravel.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from dsrl_drake.core.checks import check_int, check_positive
from dsrl_drake.core.config import ConfigError, load_yaml

__all__ = [
    "THETAS_FILE",
    "ReplayRequest",
    "available_thetas",
    "read_thetas",
    "register_replayer",
    "replay_run",
    "replayers",
    "theta_of_update",
]

#: Per-update thetas of a run directory (written by :mod:`dsrl_drake.runs.learning`).
THETAS_FILE = "thetas.npz"

# colours (RGBA) of the 2-D replays
_REF = (0.15, 0.35, 0.95, 1.0)
_ACT = (0.9, 0.2, 0.1, 1.0)
_GOAL = (0.1, 0.7, 0.2, 1.0)
_VIA = (1.0, 0.55, 0.0, 1.0)
_RIDGE = (0.55, 0.55, 0.55, 1.0)
_WALL = (0.3, 0.3, 0.3, 1.0)


# ====================================================================== thetas
def read_thetas(run_dir: str | os.PathLike) -> np.ndarray | None:
    """The per-update thetas of ``run_dir``'s :data:`THETAS_FILE`, or None if absent.

    Format: an ``.npz`` (no pickle) with ``thetas`` of shape ``(n + 1, P)``, row u the
    theta after u updates (row 0 the initial theta), written atomically after every
    update (the whole file is rewritten: a resumed run continues it).

    Raises
    ------
    ValueError
        If the file exists but does not hold a 2-D finite ``thetas`` array.
    """
    path = Path(run_dir) / THETAS_FILE
    if not path.is_file():
        return None
    with np.load(path, allow_pickle=False) as z:
        if "thetas" not in z.files:
            raise ValueError(f"{path}: no 'thetas' array (found {z.files})")
        thetas = np.asarray(z["thetas"], dtype=float)
    if thetas.ndim != 2 or thetas.shape[0] < 1 or not np.all(np.isfinite(thetas)):
        raise ValueError(f"{path}: 'thetas' must be a finite (n_updates + 1, P) array, got "
                         f"shape {thetas.shape}")
    return thetas


def _checkpoint(run_dir: Path) -> tuple[int, dict[int, np.ndarray]] | None:
    """(completed updates, {u: theta}) from checkpoint.npz, or None."""
    path = run_dir / "checkpoint.npz"
    if not path.is_file():
        return None
    with np.load(path, allow_pickle=False) as z:
        meta = json.loads(str(z["__json__"])) if "__json__" in z.files else {}
        n = int(meta.get("update", -1))
        found: dict[int, np.ndarray] = {}
        if "theta0" in z.files:
            found[0] = np.asarray(z["theta0"], dtype=float)
        if "theta" in z.files and n >= 0:
            found[n] = np.asarray(z["theta"], dtype=float)
    return n, found


def available_thetas(run_dir: str | os.PathLike) -> tuple[int, dict[int, np.ndarray], str]:
    """All thetas a run directory stores, without recomputation.

    Returns
    -------
    n_done : int
        Completed updates (``-1`` if unknown: no checkpoint and no thetas file).
    thetas : dict[int, array (P,)]
        Theta after u updates, for every u the directory holds.
    source : str
        ``"thetas.npz"`` or ``"checkpoint/policies"``.
    """
    from dsrl_drake.policies.gmr import GmrPolicy

    run_dir = Path(run_dir)
    rows = read_thetas(run_dir)
    ck = _checkpoint(run_dir)
    n_done = ck[0] if ck is not None else -1
    if rows is not None:
        if n_done >= 0 and rows.shape[0] < n_done + 1:
            raise ValueError(f"{run_dir / THETAS_FILE} holds {rows.shape[0]} thetas but the "
                             f"checkpoint has {n_done} updates (expected {n_done + 1} rows)")
        n = rows.shape[0] - 1 if n_done < 0 else n_done
        return n, {u: rows[u].copy() for u in range(n + 1)}, THETAS_FILE
    found: dict[int, np.ndarray] = {}
    if (run_dir / "policy_initial.npz").is_file():
        found[0] = np.asarray(GmrPolicy.load(run_dir / "policy_initial.npz").theta, float)
    final = run_dir / "policy_final.npz"
    if final.is_file():
        n_updates = _n_updates(run_dir)
        if n_updates is not None:
            found[n_updates] = np.asarray(GmrPolicy.load(final).theta, float)
            n_done = max(n_done, n_updates)
    if ck is not None:  # exact (the saved policies round-trip theta through A, b)
        found.update(ck[1])
    return n_done, found, "checkpoint/policies"


def _n_updates(run_dir: Path) -> int | None:
    try:
        return int(load_yaml(run_dir / "config.yaml")["n_updates"])
    except (FileNotFoundError, KeyError, TypeError, ValueError):
        return None


def theta_of_update(run_dir: str | os.PathLike, update: int | None = None, *,
                    recompute: bool = False) -> tuple[np.ndarray, int]:
    """The theta after ``update`` updates of a run (see the module docstring).

    Parameters
    ----------
    run_dir : path
    update : int, optional
        ``0..n`` (n = completed updates); negative counts from the end (``-1`` = n);
        default n.
    recompute : bool
        If the directory does not store that theta, re-run the learning in memory.

    Returns
    -------
    theta : array (P,)
    update : int
        The (non-negative) update index.
    """
    run_dir = Path(run_dir)
    if not (run_dir / "config.yaml").is_file():
        raise FileNotFoundError(f"not a run directory (no config.yaml): {run_dir}")
    n_done, found, source = available_thetas(run_dir)
    if n_done < 0:
        raise ValueError(f"{run_dir}: no completed update (no checkpoint.npz / {THETAS_FILE})"
                         if 0 not in found else
                         f"{run_dir}: the number of completed updates is unknown (no "
                         "checkpoint.npz); only update 0 is available")
    if update is None:
        u = n_done
    else:
        u = check_int("update", update)
        if u < 0:
            u += n_done + 1
        if not 0 <= u <= n_done:
            raise ValueError(f"update must be in 0..{n_done} (or -{n_done + 1}..-1) for "
                             f"{run_dir} ({n_done} completed updates), got {update}")
    if u in found:
        return found[u], u
    if not recompute:
        raise ValueError(
            f"{run_dir} does not store the theta of update {u} (it has {THETAS_FILE}: no; "
            f"stored updates {sorted(found)} from the checkpoint and policies); pass "
            f"recompute=True (`dsrl replay --recompute`) to re-run {u} updates in memory")
    return _recompute(run_dir, u), u


def _recompute(run_dir: Path, u: int) -> np.ndarray:
    from dsrl_drake.runs.learning import build_problem, load_config, train

    cfg = load_config(run_dir / "config.yaml")
    problem = build_problem(cfg, run_dir)
    try:
        learner = problem.make_learner(cfg.seed)
        if u:
            train(problem, [learner], u)
        theta = learner.theta
    finally:
        problem.backend.close()
    ck = _checkpoint(run_dir)
    if ck is not None and 0 in ck[1] and ck[1][0].shape != theta.shape:
        raise ValueError(f"recomputed theta has {theta.size} parameters, the checkpoint "
                         f"{ck[1][0].size}: the config no longer builds the run's policy")
    return theta


# =================================================================== dispatch
@dataclass
class ReplayRequest:
    """What a replayer gets.

    Attributes
    ----------
    run_dir : Path
    config : dict
        ``config.yaml`` of the run, as plain data.
    theta : array (P,)
        Policy parameters of the replayed update (the policy's parameterization).
    update : int
    out : Path
        The HTML file to write.
    fps : float
        Frames per second of the animation.
    situation : int
        Which start / situation of the run to show (scenario-specific meaning).
    bed : int or None
        Digging runs: index into the scene's ``beds`` (None: bed 0). Replayers of
        scenarios without beds reject a bed.
    """

    run_dir: Path
    config: dict
    theta: np.ndarray
    update: int
    out: Path
    fps: float = 32.0
    situation: int = 0
    bed: int | None = None


Replayer = Callable[[ReplayRequest], Path]
_REPLAYERS: dict[str, Replayer] = {}


def register_replayer(scenario_type: str, fn: Replayer, *, replace: bool = False) -> None:
    """Register ``fn(request) -> Path`` for runs whose ``scenario.type`` is ``scenario_type``."""
    if not isinstance(scenario_type, str) or not scenario_type:
        raise TypeError(f"scenario_type must be a non-empty str, got {scenario_type!r}")
    if not callable(fn):
        raise TypeError(f"fn must be callable, got {type(fn).__name__}")
    if scenario_type in _REPLAYERS and not replace:
        raise ValueError(f"a replayer for {scenario_type!r} is already registered; pass "
                         "replace=True")
    _REPLAYERS[scenario_type] = fn


def replayers() -> dict[str, Replayer]:
    """The registered replayers by scenario type (a copy)."""
    return dict(_REPLAYERS)


def replay_run(run_dir: str | os.PathLike, update: int | None = None,
               out: str | os.PathLike | None = None, *, recompute: bool = False,
               situation: int = 0, fps: float = 32.0, bed: int | None = None) -> Path:
    """Write an HTML animation of the nominal rollout of one update of a run.

    Parameters
    ----------
    run_dir : path
        A run directory (``config.yaml`` plus checkpoint / policies).
    update : int, optional
        Default: the latest (see :func:`theta_of_update`).
    out : path, optional
        Default ``<run_dir>/replay_update_<u>.html``.
    recompute : bool
        Re-run the learning in memory when the directory does not store that update.
    situation : int
        Start / situation index (point mass: into the run's starts x situations).
    fps : float
        Animation frames per second.
    bed : int, optional
        Digging runs: the bed (index into the scene's ``beds``; default 0).

    Returns
    -------
    pathlib.Path
        The HTML file (written atomically).
    """
    run_dir = Path(run_dir)
    if not (run_dir / "config.yaml").is_file():
        raise FileNotFoundError(f"not a run directory (no config.yaml): {run_dir}")
    raw = load_yaml(run_dir / "config.yaml")
    scenario = raw.get("scenario") or {}
    if not isinstance(scenario, dict):
        raise ConfigError(f"{run_dir / 'config.yaml'}: 'scenario' must be a mapping")
    kind = str(scenario.get("type", "reference"))
    fn = _REPLAYERS.get(kind)
    if fn is None:
        raise ValueError(f"no replayer for scenario type {kind!r} (known: "
                         f"{sorted(_REPLAYERS)}); register one with "
                         "dsrl_drake.runs.replay.register_replayer")
    theta, u = theta_of_update(run_dir, update, recompute=recompute)
    path = Path(out) if out is not None else run_dir / f"replay_update_{u}.html"
    req = ReplayRequest(run_dir=run_dir, config=raw, theta=theta, update=u, out=path,
                        fps=check_positive("fps", fps),
                        situation=check_int("situation", situation, minimum=0),
                        bed=None if bed is None else check_int("bed", bed, minimum=0))
    return fn(req)


def _no_bed(req: ReplayRequest) -> None:
    if req.bed is not None:
        kind = (req.config.get("scenario") or {}).get("type", "reference")
        raise ValueError(f"bed applies to digging runs only; {req.run_dir} is a "
                         f"{kind!r} run (choose its start with situation= / --situation)")


# ================================================================= 2-D helpers
def _task_marks(problem, offset: np.ndarray) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Goal points and via points of the task (world frame) minus ``offset``."""
    from dsrl_drake.learning.tasks import GoalCost, ViaPointCost, ViaPointSetsCost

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
    from pydrake.geometry import Rgba, Sphere
    from pydrake.math import RigidTransform

    for i, g in enumerate(goals):
        meshcat.SetObject(f"{prefix}/goal_{i}", Sphere(1.3 * radius), Rgba(*_GOAL))
        meshcat.SetTransform(f"{prefix}/goal_{i}", RigidTransform([g[0], g[1], z]))
    for i, v in enumerate(vias):
        meshcat.SetObject(f"{prefix}/via_{i}", Sphere(radius), Rgba(*_VIA))
        meshcat.SetTransform(f"{prefix}/via_{i}", RigidTransform([v[0], v[1], z]))


def _draw_walls(meshcat, prefix: str, walls, offset: np.ndarray, z: float) -> None:
    from dsrl_drake.viz.meshcat_viz import add_polyline

    for i, w in enumerate(walls):
        lo, hi = np.asarray(w.lower, float)[:2] - offset, np.asarray(w.upper, float)[:2] - offset
        box = np.array([[lo[0], lo[1]], [hi[0], lo[1]], [hi[0], hi[1]], [lo[0], hi[1]],
                        [lo[0], lo[1]]])
        add_polyline(meshcat, f"{prefix}/wall_{i}", box, rgba=_WALL, width=3.0, z=z)


def _problem(req: ReplayRequest):
    """Problem of the run, with the run's stored initial policy where there is one."""
    from dsrl_drake.runs.learning import build_problem, load_config

    cfg = load_config({**req.config, "parallel": "none"} if "parallel" in req.config
                      else req.config)  # one nominal rollout: no worker pool
    problem = build_problem(cfg, req.run_dir)
    if problem.policy.n_params != req.theta.size:
        problem.backend.close()
        raise ValueError(f"theta has {req.theta.size} parameters, the run's policy "
                         f"{problem.policy.n_params}")
    return cfg, problem


# ================================================================== point mass
def _replay_point_mass(req: ReplayRequest) -> Path:
    from dsrl_drake.policies.gmr import GmrPolicy
    from dsrl_drake.scenarios.point_mass import build_point_mass_diagram, simulate_point_mass
    from dsrl_drake.viz.meshcat_viz import (add_polyline, fit_bounds, record_html, record_marker, set_plane_view)

    _no_bed(req)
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
def _replay_reference(req: ReplayRequest) -> Path:
    from dsrl_drake.viz.meshcat_viz import (add_polyline, fit_bounds, record_html, record_marker, set_plane_view)

    _no_bed(req)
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


def _replay_digging(req: ReplayRequest) -> Path:
    """The nominal rollout of a ``scenario.type: digging`` run on one bed, in 3-D.

    The policy is the run's (``runs.build_policy(cfg.policy, run_dir)``), the scene
    ``runs.digging_config(cfg, run_dir)``, the bed ``req.bed`` (default 0) of its
    ``beds``. The recording shows the iiwa, the shovel, the box and the pebbles
    (``MeshcatVisualizer``), plus the reference path (blue) and the measured tool path
    (red), x1-x2 projected onto the box's front face, with markers moving along them.
    Next to the HTML, a JSON file (same name, ``.json``) holds the rollout's Eq. (35)
    cost components, payload, mean stiffness, bed and wall time.
    """
    from dsrl_drake.runs.learning import build_policy, digging_config, jsonable, load_config
    from dsrl_drake.scenarios.digging import DiggingBackend
    from dsrl_drake.learning.tasks import Task
    from dsrl_drake.viz.meshcat_viz import (add_polyline, record_html, record_marker, set_perspective_view, write_text_atomic)

    if req.situation != 0:
        raise ValueError(f"situation must be 0 for a digging run (it has one situation per "
                         f"bed; choose the bed with bed= / --bed), got {req.situation}")
    cfg = load_config(req.config)
    policy, _ = build_policy(cfg.policy, req.run_dir)
    if policy.n_params != req.theta.size:
        raise ValueError(f"theta has {req.theta.size} parameters, the run's policy "
                         f"{policy.n_params}: config.yaml no longer builds the run's policy")
    dcfg = digging_config(cfg, req.run_dir)
    b, bed_path, bed = _digging_bed(dcfg, req.bed)
    bed.check(dcfg)
    out: dict[str, Any] = {}

    def build(mc):
        return DiggingBackend(policy, dcfg, [bed], bed_mode="seed", meshcat=mc)

    def simulate(backend):
        tb = backend.run(req.theta[None], beds=np.array([0]))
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
        meshcat.SetObject("/replay/goal", _sphere(0.012), _rgba_of(_GOAL))
        meshcat.SetTransform("/replay/goal", _translation([goal[0], y, goal[1]]))
        record_marker(meshcat, "/replay/reference", t, ref[ok, :2], radius=0.008, rgba=_REF,
                      fps=fps, z=y, plane="xz")
        record_marker(meshcat, "/replay/tool", t, xi[ok, :2], radius=0.008, rgba=_ACT,
                      fps=fps, z=y, plane="xz")

    page = record_html(build, simulate, req.out, fps=req.fps, decorate=decorate,
                       view=set_perspective_view)
    tb, backend = out["batch"], out["backend"]
    failed = bool(np.asarray(tb.failed).reshape(-1)[0])
    task = backend.task if not cfg.task else Task.from_config(cfg.task)  # as runs.py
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
    write_text_atomic(page.with_suffix(".json"), json.dumps(jsonable(info), indent=1))
    if failed:
        raise ValueError(f"the nominal rollout of update {req.update} on bed {b} failed in "
                         f"the simulator (the recording up to the failure is in {page})")
    return page


#: World y (m) of the paths drawn in digging replays: the task plane (y = 0) projected
#: onto the front of the gravel box (outer face at y = -0.17), on the camera's side.
_DIG_PATH_Y = -0.175


def _sphere(r: float):
    from pydrake.geometry import Sphere

    return Sphere(r)


def _rgba_of(c):
    from pydrake.geometry import Rgba

    return Rgba(*c)


def _translation(p):
    from pydrake.math import RigidTransform

    return RigidTransform(np.asarray(p, float))


register_replayer("point_mass", _replay_point_mass)
register_replayer("reference", _replay_reference)
register_replayer("digging", _replay_digging)
