"""Replays of run directories: the nominal rollout of an update as a self-contained HTML page.

:func:`replay_run` reads a run directory (see :mod:`dsrl_drake.runs.learning`), picks the
policy parameters of update ``u`` (:func:`theta_of_update`), rebuilds the run's
scenario with a Meshcat visualizer, simulates the nominal (noiseless) rollout of
that theta and writes ``replay_update_<u>.html`` into the run directory: a
``MeshcatVisualizer`` recording saved with ``Meshcat.StaticHtml()``, viewable
offline in any browser (:func:`dsrl_drake.viz.record_html`).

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
A run is replayed by the replayer of its ``config.yaml``'s ``scenario.type``
(:func:`replayer_for`): the one its scenario registry record holds
(``ScenarioRecord(replayer="package.module:function")``, imported on first use, or a
callable). :func:`register_replayer` sets it on a registered record. The shipped ones
(``point_mass``, ``reference``, ``digging``) live in :mod:`dsrl_drake.runs.replayers`.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dsrl_drake.core.checks import check_int, check_positive
from dsrl_drake.core.config import ConfigError
from dsrl_drake.core.lazy import check_import_path
from dsrl_drake.runs.rundir import RunDir

__all__ = [
    "THETAS_FILE",
    "ReplayRequest",
    "available_thetas",
    "read_thetas",
    "register_replayer",
    "replay_run",
    "replayer_for",
    "replayers",
    "theta_of_update",
]

#: Per-update thetas of a run directory (:meth:`dsrl_drake.runs.rundir.RunDir.load_thetas`).
THETAS_FILE = RunDir.THETAS


# ====================================================================== thetas
def read_thetas(run_dir: str | os.PathLike | RunDir) -> np.ndarray | None:
    """The per-update thetas of ``run_dir``'s :data:`THETAS_FILE`, or None if absent.

    Format: an ``.npz`` (no pickle) with ``thetas`` of shape ``(n + 1, P)``, row u the
    theta after u updates (row 0 the initial theta), written atomically after every
    update (the whole file is rewritten: a resumed run continues it).

    Raises
    ------
    ValueError
        If the file exists but does not hold a 2-D finite ``thetas`` array.
    """
    rd = RunDir(run_dir)
    path = rd.file(THETAS_FILE)
    if not path.is_file():
        return None
    try:
        thetas = np.asarray(rd.load_thetas(), dtype=float)
    except KeyError:
        raise ValueError(f"{path}: no 'thetas' array") from None
    if thetas.ndim != 2 or thetas.shape[0] < 1 or not np.all(np.isfinite(thetas)):
        raise ValueError(f"{path}: 'thetas' must be a finite (n_updates + 1, P) array, got "
                         f"shape {thetas.shape}")
    return thetas


def _checkpoint(rd: RunDir) -> tuple[int, dict[int, np.ndarray]] | None:
    """(completed updates, {u: theta}) from the run's checkpoint, or None."""
    if not rd.has_checkpoint():
        return None
    state = rd.load_checkpoint()
    n = int(state.get("update", -1))
    found: dict[int, np.ndarray] = {}
    if "theta0" in state:
        found[0] = np.asarray(state["theta0"], dtype=float)
    if "theta" in state and n >= 0:
        found[n] = np.asarray(state["theta"], dtype=float)
    return n, found


def available_thetas(run_dir: str | os.PathLike | RunDir
                     ) -> tuple[int, dict[int, np.ndarray], str]:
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
    rd = RunDir(run_dir)
    rows = read_thetas(rd)
    ck = _checkpoint(rd)
    n_done = ck[0] if ck is not None else -1
    if rows is not None:
        if n_done >= 0 and rows.shape[0] < n_done + 1:
            raise ValueError(f"{rd.file(THETAS_FILE)} holds {rows.shape[0]} thetas but the "
                             f"checkpoint has {n_done} updates (expected {n_done + 1} rows)")
        n = rows.shape[0] - 1 if n_done < 0 else n_done
        return n, {u: rows[u].copy() for u in range(n + 1)}, THETAS_FILE
    found: dict[int, np.ndarray] = {}
    if rd.has_policy("initial"):
        found[0] = np.asarray(rd.policy("initial").theta, float)
    if rd.has_policy("final"):
        n_updates = _n_updates(rd)
        if n_updates is not None:
            found[n_updates] = np.asarray(rd.policy("final").theta, float)
            n_done = max(n_done, n_updates)
    if ck is not None:  # exact (the saved policies round-trip theta through A, b)
        found.update(ck[1])
    return n_done, found, "checkpoint/policies"


def _n_updates(rd: RunDir) -> int | None:
    try:
        return int(rd.load_config_data()["n_updates"])
    except (FileNotFoundError, KeyError, TypeError, ValueError):
        return None


def theta_of_update(run_dir: str | os.PathLike | RunDir, update: int | None = None, *,
                    recompute: bool = False) -> tuple[np.ndarray, int]:
    """The theta after ``update`` updates of a run (see the module docstring).

    Parameters
    ----------
    run_dir : path or RunDir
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
    rd = RunDir.open(run_dir)
    run_dir = rd.path
    n_done, found, source = available_thetas(rd)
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
    return _recompute(rd, u), u


def _recompute(rd: RunDir, u: int) -> np.ndarray:
    from dsrl_drake.runs.problem import build_problem
    from dsrl_drake.runs.training import train

    cfg = rd.load_config()
    problem = build_problem(cfg, rd.path)
    try:
        learner = problem.make_learner(cfg.seed)
        if u:
            train(problem, [learner], u)
        theta = learner.theta
    finally:
        problem.backend.close()
    ck = _checkpoint(rd)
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

    def check_no_bed(self) -> None:
        """Raise ``ValueError`` if a bed was asked for (replayers of scenarios without beds)."""
        if self.bed is not None:
            kind = (self.config.get("scenario") or {}).get("type", "reference")
            raise ValueError(f"bed applies to digging runs only; {self.run_dir} is a "
                             f"{kind!r} run (choose its start with situation= / --situation)")


Replayer = Callable[[ReplayRequest], Path]


def register_replayer(scenario_type: str, fn: Replayer | str, *, replace: bool = False) -> None:
    """Set the replayer of the registered scenario type ``scenario_type``.

    The replayer is stored on the type's registry record (``ScenarioRecord.replayer``,
    :mod:`dsrl_drake.runs.registry`), the one place replayers live; a record that
    names its replayer needs no call here.

    Parameters
    ----------
    scenario_type : str
        A type registered with :func:`dsrl_drake.runs.registry.register_scenario`.
    fn : callable(ReplayRequest) -> Path, or str
        The replayer, or its qualified name ``"package.module:function"`` (imported
        when a run of that type is first replayed).
    replace : bool
        Replace the record's replayer instead of raising ``ValueError`` when it has one.
    """
    from dsrl_drake.runs.registry import get_scenario, register_scenario

    if not isinstance(scenario_type, str) or not scenario_type:
        raise TypeError(f"scenario_type must be a non-empty str, got {scenario_type!r}")
    if isinstance(fn, str):
        check_import_path(fn, "a replayer name")
    elif not callable(fn):
        raise TypeError(f"fn must be callable or 'package.module:attr', got "
                        f"{type(fn).__name__}")
    rec = get_scenario(scenario_type)
    if rec.name != scenario_type:
        raise ValueError(f"{scenario_type!r} is a qualified name: name its replayer in the "
                         "record (ScenarioRecord(replayer=...))")
    if rec.replayer is not None and not replace:
        raise ValueError(f"a replayer for {scenario_type!r} is already registered; pass "
                         "replace=True")
    register_scenario(dataclasses.replace(rec, replayer=fn), replace=True)


def replayer_for(scenario_type: str) -> Replayer:
    """The replayer of ``scenario_type``: its registry record's, imported if named.

    Raises ``ValueError`` naming the types with a replayer if there is none.
    """
    from dsrl_drake.runs.registry import get_scenario, scenario_names

    known = scenario_type in scenario_names() or ":" in scenario_type
    fn = get_scenario(scenario_type).load_replayer() if known else None
    if fn is None:
        raise ValueError(f"no replayer for scenario type {scenario_type!r} "
                         f"({'its record names none' if known else 'not a registered type'};"
                         f" with a replayer: {sorted(replayers(resolve=False))}); name one in "
                         "its ScenarioRecord(replayer='package.module:attr') or set it with "
                         "dsrl_drake.runs.replay.register_replayer")
    return fn


def replayers(*, resolve: bool = True) -> dict[str, Replayer | str]:
    """Every registered scenario type with a replayer (a new dict; ``resolve``: imported)."""
    from dsrl_drake.runs.registry import get_scenario, scenario_names

    records = [get_scenario(name) for name in scenario_names()]
    return {rec.name: rec.load_replayer() if resolve else rec.replayer
            for rec in records if rec.replayer is not None}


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
    rd = RunDir.open(run_dir)
    run_dir = rd.path
    raw = rd.load_config_data()
    scenario = raw.get("scenario") or {}
    if not isinstance(scenario, dict):
        raise ConfigError(f"{rd.file(rd.CONFIG)}: 'scenario' must be a mapping")
    fn = replayer_for(str(scenario.get("type", "reference")))
    theta, u = theta_of_update(rd, update, recompute=recompute)
    path = Path(out) if out is not None else run_dir / f"replay_update_{u}.html"
    req = ReplayRequest(run_dir=run_dir, config=raw, theta=theta, update=u, out=path,
                        fps=check_positive("fps", fps),
                        situation=check_int("situation", situation, minimum=0),
                        bed=None if bed is None else check_int("bed", bed, minimum=0))
    return fn(req)
