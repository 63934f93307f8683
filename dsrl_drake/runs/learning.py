"""Learning runs: typed YAML config -> problem -> PI² updates -> run directory.

:func:`run_learning` writes a self-describing :class:`~dsrl_drake.runs.rundir.RunDir`
(the validated config, a checkpoint after every update, the thetas, the history,
the initial / final policies, the summary and figures). One process owns a run
directory at a time (its lock). Resuming continues from the checkpoint with the
files the directory holds, after checking ``config.yaml`` against the identity the
checkpoint stores, and ends with exactly the theta, history and summary of an
uninterrupted run (see :mod:`dsrl_drake.runs.training`). A finished run ends with
its scenario's finalize step (the registry record's, default :func:`default_finalize`).
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from dsrl_drake.core.config import load_yaml
from dsrl_drake.core.io import jsonable
from dsrl_drake.learning.pi2 import Pi2Learner
from dsrl_drake.resources import config_path
from dsrl_drake.runs.config import RunConfig, config_differences, load_config
from dsrl_drake.runs.problem import Problem, build_problem, evaluate
from dsrl_drake.runs.rundir import CorruptRunError, RunDir
from dsrl_drake.runs.training import train

__all__ = ["SAFE_CHANGES", "RunChangedError", "RunFinishedError", "default_finalize",
           "demo_learning", "draw_figures", "finalize_run", "run_learning"]


class _Stop(Exception):
    pass


class RunChangedError(ValueError):
    """A resume's ``config.yaml`` differs from the run's checkpoint (keys listed)."""


class RunFinishedError(FileExistsError):
    """The run to resume is already finished."""


#: config keys a resume may change when named in ``allow_config_change``
SAFE_CHANGES = ("n_updates",)


def run_learning(config: str | os.PathLike | dict | None = None, *,
                 out: str | os.PathLike | None = None,
                 resume: str | os.PathLike | None = None,
                 progress: Callable[[int, int, dict], None] | None = None,
                 rollout_progress: Callable[[int, int], None] | None = None,
                 stop_after: int | None = None, force: bool = False,
                 allow_config_change: Sequence[str] = ()) -> Path:
    """Run (or resume) one learning job and write its run directory.

    Parameters
    ----------
    config : path, name or dict, optional
        The job (see :class:`~dsrl_drake.runs.config.RunConfig`): a YAML path, the bare
        name of a shipped config (``"fig2_nshape"``) or a mapping; not needed with
        ``resume``.
    out : path, optional
        Run directory (default: ``config.out`` or ``runs/<name>``).
    resume : path, optional
        An existing run directory: continue from its last checkpoint, with the
        initial policy and demonstrations it holds.
    progress : callable(done, total, record), optional
        Called once before the first update of this call (``record`` ``{}``), after
        every update (its history record), and after the finalize with
        ``{"final_total": ...}`` (the summary's final cost).
    rollout_progress : callable(done, total), optional
        Called as the rollouts of each backend call finish (an update's rollouts, then
        the final evaluation's), with a process pool or Ray (``parallel: pool | ray``);
        in-process backends do not report.
    stop_after : int, optional
        Stop after this many updates of this call (for tests of resumption).
    force : bool
        Take over a stale lock (left by a killed process; :meth:`RunDir.lock`).
    allow_config_change : sequence of str
        Keys of ``config.yaml`` a resume may find changed since the run started
        (``"n_updates"`` to extend a run; ``"*"`` for any, recorded in the summary).
        Execution keys (``parallel``, ``workers``, ``ray_address``) may always change.

    Returns
    -------
    pathlib.Path
        The run directory.

    Raises
    ------
    FileExistsError
        ``out`` already holds a started run (:class:`RunFinishedError`: resuming a
        finished one; :class:`~dsrl_drake.runs.rundir.RunLockedError`: another process
        owns it).
    RunChangedError
        On resume, ``config.yaml`` differs from the checkpoint's identity.
    ~dsrl_drake.runs.limits.RunTooLargeError
        The run's arrays would exceed the memory limit (checked before anything is
        created).
    """
    if resume is not None:
        rundir = RunDir.open(resume)
        with rundir.lock(force=force):
            cfg = rundir.load_config()
            state = _resume_state(rundir, cfg, allow_config_change) \
                if rundir.has_checkpoint() else None
            if state is None:  # killed before its first checkpoint: nothing was computed
                problem = build_problem(cfg)
            else:
                problem = build_problem(cfg, policy=_stored_policy(rundir),
                                        demos=rundir.demos())
            with contextlib.closing(problem.backend):  # pool / Ray workers end with the run
                _attach_rollout_progress(problem, rollout_progress)
                _learn(cfg, rundir, problem, state, progress, stop_after)
        return rundir.path
    cfg = load_config(config)
    rundir = RunDir(out or cfg.out or Path("runs") / cfg.name)
    rundir.check_not_started()  # early; checked again under the lock
    problem = build_problem(cfg)  # limits are checked here, before anything is created
    with contextlib.closing(problem.backend):
        with rundir.lock(force=force):
            RunDir.create(rundir.path, cfg.to_data())
            _attach_rollout_progress(problem, rollout_progress)
            _learn(cfg, rundir, problem, None, progress, stop_after)
    return rundir.path


def _attach_rollout_progress(problem: Problem, cb: Callable[[int, int], None] | None) -> None:
    """Per-rollout progress from a pool / Ray backend (``ChunkedBackend.on_progress``)."""
    if cb is not None and hasattr(problem.backend, "on_progress"):
        problem.backend.on_progress = cb


def _stored_policy(rundir: RunDir):
    try:
        return rundir.policy("initial")
    except FileNotFoundError:
        raise CorruptRunError(f"{rundir.path}: the checkpoint exists but policy_initial.npz "
                              f"is missing") from None
    except ValueError as exc:
        raise CorruptRunError(f"{rundir.path}: unreadable policy_initial.npz ({exc})") \
            from None


def _resume_state(rundir: RunDir, cfg: RunConfig, allow: Sequence[str]) -> dict:
    """The checkpoint, checked against the run's files and ``config.yaml``.

    Nothing is written before every check has passed.
    """
    state = rundir.load_checkpoint()
    where = rundir.file(RunDir.CHECKPOINT)
    stored = state.get("run_identity")
    if not isinstance(stored, dict) or "config" not in stored:
        raise CorruptRunError(f"{where} holds no run identity (written before dsrl-drake "
                              f"0.2, or edited); its config cannot be checked: start the run "
                              f"again")
    now = cfg.identity()
    if stored.get("results_version") != now["results_version"]:
        raise RunChangedError(
            f"{rundir.path} was computed by results version {stored.get('results_version')}; "
            f"this dsrl-drake computes version {now['results_version']}, so its updates would "
            f"not continue the run: start a new run")
    try:
        update = int(np.asarray(state["update"]).item())
        thetas = np.asarray(state["run_thetas"], float)
    except (KeyError, TypeError, ValueError):
        raise CorruptRunError(f"corrupt checkpoint {where}: no update counter or thetas") \
            from None
    theta = np.asarray(state["theta"], float)
    history = state.get("run_history")
    if not (0 <= update <= stored.get("n_updates", update)) or thetas.ndim != 2 \
            or thetas.shape[0] != update + 1 or theta.shape != thetas.shape[1:] \
            or not np.array_equal(thetas[-1], theta) or not isinstance(history, list) \
            or len(history) != update:
        raise CorruptRunError(
            f"corrupt checkpoint {where}: update {update} with {thetas.shape[0]} theta rows "
            f"of the {stored.get('n_updates')} updates; delete the run directory to restart")
    allow = set(allow)
    for key in allow - {"*", *SAFE_CHANGES}:
        raise ValueError(f"allow_config_change: {key!r} is not a key a resume may change "
                         f"(safe: {', '.join(SAFE_CHANGES)}; '*' allows any change, listed "
                         f"in the summary)")
    diffs = config_differences(stored["config"], now["config"])
    if stored.get("n_updates") != now["n_updates"]:
        diffs.append(("n_updates", stored.get("n_updates"), now["n_updates"]))
    refused = [d for d in diffs if "*" not in allow
               and not any(d[0] == a or d[0].startswith(a + ".") for a in allow)]
    if refused:
        listed = "; ".join(f"{k}: {old!r} -> {new!r}" for k, old, new in refused[:8])
        more = f" (and {len(refused) - 8} more)" if len(refused) > 8 else ""
        hint = (" (allowed with --allow-config-change n_updates)"
                if any(k == "n_updates" for k, _, _ in refused) else "")
        raise RunChangedError(
            f"{rundir.path}/config.yaml differs from the run's checkpoint at {listed}{more}"
            f"{hint}; restore it, or start a new run in another directory")
    if now["n_updates"] < update:
        raise RunChangedError(f"{rundir.path}: config.yaml asks for n_updates "
                              f"{now['n_updates']} but {update} updates are done")
    if update == now["n_updates"] and rundir.is_finished():
        raise RunFinishedError(
            f"{rundir.path} is finished ({update} of {update} updates, summary.json): nothing "
            f"to resume; to extend it raise n_updates in its config.yaml and resume with "
            f"--allow-config-change n_updates")
    changes = list(stored.get("changes", []))
    changes += [{"at_update": update, "key": k, "old": old, "new": new} for k, old, new in diffs]
    state["run_changes"] = changes
    return state


def _learn(cfg: RunConfig, rundir: RunDir, problem: Problem, state: dict | None,
           progress: Callable[[int, int, dict], None] | None, stop_after: int | None) -> None:
    """The updates of :func:`run_learning` (from ``state``, a checkpoint) and the finalize.

    Per update the checkpoint (learner state, every theta, the identity) is written
    first; ``thetas.npz`` and the history files are rewritten from it, so a kill between
    any two writes loses nothing.
    """
    identity = cfg.identity()
    if state is None:
        learner = problem.make_learner(cfg.seed)
        rundir.save_policy("initial", problem.policy)
        if problem.demos is not None:
            rundir.save_demos(problem.demos)
        thetas = learner.theta[None].copy()
        history: list[dict] = []
        identity["changes"] = []
        rundir.save_checkpoint(learner.state(), thetas=thetas, identity=identity,
                               history=history)
    else:
        learner = problem.learner_from_state(state)
        thetas = np.asarray(state["run_thetas"], float)
        history = list(state["run_history"])
        identity["changes"] = state["run_changes"]
        if rundir.is_finished():  # extended: the old summary no longer describes the run
            rundir.file(RunDir.SUMMARY).unlink()
        rundir.save_checkpoint(learner.state(), thetas=thetas, identity=identity,
                               history=history)
    rundir.write_thetas(thetas)
    rundir.write_history(history)
    n_done = 0
    if progress is not None:
        progress(learner.update_index, cfg.n_updates, {})

    def on_update(u, records):
        nonlocal thetas, n_done
        thetas = np.vstack([thetas, learner.theta[None]])
        history.append(jsonable(records[0]))
        rundir.save_checkpoint(learner.state(), thetas=thetas, identity=identity,
                               history=history)
        rundir.write_thetas(thetas)
        rundir.write_history(history)
        n_done += 1
        if progress is not None:
            progress(u + 1, cfg.n_updates, records[0])
        if stop_after is not None and n_done >= stop_after:
            raise _Stop

    try:
        train(problem, [learner], cfg.n_updates, on_update=on_update)
    except _Stop:
        return
    summary = finalize_run(rundir, problem, learner, history, changes=identity["changes"])
    if progress is not None:
        progress(cfg.n_updates, cfg.n_updates, {"final_total": summary.get("final_total")})


def finalize_run(rundir: RunDir | str | os.PathLike, problem: Problem, learner: Pi2Learner,
                 history: list[dict], *, changes: list[dict] | None = None) -> dict:
    """Final policy, evaluation, figures and (last) ``summary.json`` of a finished run.

    The scenario's registry record may supply its own step (digging: every bed); the
    default evaluates the initial and final policy noiselessly. Either returns the
    summary, which is written last, so its presence marks a finished run. Figures
    never fail the run: a figure that cannot be drawn is listed under
    ``figure_errors``; config changes a resume allowed are listed under
    ``config_changes``.
    """
    rundir = rundir if isinstance(rundir, RunDir) else RunDir(rundir)
    final = problem.policy.with_theta(learner.theta)
    rundir.save_policy("final", final)
    hook = problem.record.finalize or default_finalize
    summary = dict(hook(rundir, problem, learner, history))
    if changes:
        summary["config_changes"] = changes
    rundir.write_summary(summary)
    return summary


def draw_figures(summary: dict, figures: dict[str, Callable[[], Any]]) -> dict:
    """Draw each figure; one that fails is named in ``summary["figure_errors"]``.

    Numbers are the result of a run and figures a view of them: a figure error (or a
    missing matplotlib) never loses the numbers.
    """
    errors = {}
    for name, draw in figures.items():
        try:
            draw()
        except ImportError as exc:  # matplotlib missing: figures are optional
            errors[name] = f"not drawn: {exc}"
        except Exception as exc:  # noqa: BLE001 - see the docstring
            errors[name] = f"{type(exc).__name__}: {exc}"
    if errors:
        summary["figure_errors"] = errors
    return summary


def default_finalize(rundir: RunDir, problem: Problem, learner: Pi2Learner,
                     history: list[dict]) -> dict:
    """Noiseless rollouts of the initial and final theta; learning curve, policy figure."""
    final = problem.policy.with_theta(learner.theta)
    tb0, c0 = evaluate(problem, problem.policy.theta[None])
    tb1, c1 = evaluate(problem, learner.theta[None])
    rundir.write_trajectories(initial=tb0.x[0], final=tb1.x[0])
    summary = dict(
        name=problem.config.name, n_updates=problem.config.n_updates, seed=problem.config.seed,
        initial={k: float(v[0]) for k, v in c0.items()},
        final={k: float(v[0]) for k, v in c1.items()},
        initial_total=float(sum(float(v[0]) for v in c0.values())),
        final_total=float(sum(float(v[0]) for v in c1.values())),
        n_failed=int(sum(r.get("n_failed", 0) for r in history)),
        units=problem.config.units)

    def curves():
        from dsrl_drake.viz.plots import plot_learning_curves

        plot_learning_curves(history, rundir.figure("learning_curve"),
                             title=problem.config.name)

    def policy_figure():
        from dsrl_drake.viz.plots import plot_run_policy

        plot_run_policy(problem, final, tb0.x[0], tb1.x[0], rundir.figure("policy_final"))

    figures = {"learning_curve": curves}
    if problem.policy.n_in == 2:  # the policy figure draws a planar field
        figures["policy_final"] = policy_figure
    return draw_figures(summary, figures)


def demo_learning(out: str | os.PathLike, seed: int = 0, progress=None) -> list[Path]:
    """The N-shape via-point learning of ``dsrl demo`` (seconds)."""
    cfg = load_yaml(config_path("fig2_nshape"))
    cfg.update(seed=seed, n_updates=min(int(cfg.get("n_updates", 50)), 50))
    run_dir = Path(out) / "nshape_viapoints"
    if RunDir(run_dir).has_checkpoint() or RunDir(run_dir).is_finished():
        import shutil

        shutil.rmtree(run_dir)
    run_learning(cfg, out=run_dir, progress=progress)
    return [run_dir / "learning_curve.png", run_dir / "policy_final.png",
            run_dir / "summary.json"]

