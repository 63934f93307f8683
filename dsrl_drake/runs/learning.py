"""Learning runs: typed YAML config -> problem -> PI² updates -> run directory.

:func:`run_learning` writes a self-describing :class:`~dsrl_drake.runs.rundir.RunDir`
(the validated config, a checkpoint after every update, the thetas, the history,
the initial / final policies, the summary and figures). Running on an existing run
directory resumes it, and a resumed run ends with exactly the theta of an
uninterrupted one (see :mod:`dsrl_drake.runs.training`). A finished run ends with
its scenario's finalize step (the registry record's, default :func:`finalize_run`).
"""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path

import numpy as np

from dsrl_drake.core.config import load_yaml
from dsrl_drake.core.io import jsonable
from dsrl_drake.learning.pi2 import Pi2Learner
from dsrl_drake.resources import config_path
from dsrl_drake.runs.config import RunConfig, load_config
from dsrl_drake.runs.problem import Problem, build_problem, evaluate
from dsrl_drake.runs.rundir import RunDir
from dsrl_drake.runs.training import train

__all__ = ["demo_learning", "finalize_run", "run_learning"]


class _Stop(Exception):
    pass


def run_learning(config: str | os.PathLike | dict | None = None, *,
                 out: str | os.PathLike | None = None,
                 resume: str | os.PathLike | None = None,
                 progress: Callable[[int, int, dict], None] | None = None,
                 stop_after: int | None = None) -> Path:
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
        An existing run directory: continue from its last checkpoint.
    progress : callable(done, total, record), optional
        Called after every update.
    stop_after : int, optional
        Stop after this many updates of this call (for tests of resumption).

    Returns
    -------
    pathlib.Path
        The run directory.
    """
    if resume is not None:
        rundir = RunDir.open(resume)
        cfg = rundir.load_config()
    else:
        cfg = load_config(config)
        rundir = RunDir.create(out or cfg.out or Path("runs") / cfg.name, cfg.to_data())
    problem = build_problem(cfg)
    try:
        _learn(cfg, rundir, problem, progress, stop_after)
    finally:  # a pool / Ray backend's workers end with the run
        problem.backend.close()
    return rundir.path


def _learn(cfg: RunConfig, rundir: RunDir, problem: Problem,
           progress: Callable[[int, int, dict], None] | None, stop_after: int | None) -> None:
    """The updates of :func:`run_learning` (from its checkpoint, if any) and the finalize."""
    history: list[dict] = []
    if rundir.has_checkpoint():
        learner = problem.learner_from_state(rundir.load_checkpoint())
        n = learner.update_index
        history = rundir.load_history()[:n]  # a kill between checkpoint and history write
        rows = rundir.load_thetas()[: n + 1]  # ... or between theta append and checkpoint
        if rows.shape[0] < n + 1:
            rows = np.vstack([rows, learner.theta[None]])
        rundir.write_thetas(rows)
    else:
        learner = problem.make_learner(cfg.seed)
        rundir.write_thetas(learner.theta[None])
        rundir.save_policy("initial", problem.policy)
        if problem.demos is not None:
            rundir.save_demos(problem.demos)
    n_done = [0]

    def on_update(u, records):
        history.append(jsonable(records[0]))
        rundir.append_theta(learner.theta)
        rundir.save_checkpoint(learner.state())
        rundir.write_history(history)
        n_done[0] += 1
        if progress is not None:
            progress(u + 1, cfg.n_updates, records[0])
        if stop_after is not None and n_done[0] >= stop_after:
            raise _Stop

    try:
        train(problem, [learner], cfg.n_updates, on_update=on_update)
    except _Stop:
        return
    finalize_run(rundir, problem, learner, history)


def finalize_run(rundir: RunDir | str | os.PathLike, problem: Problem, learner: Pi2Learner,
                 history: list[dict]) -> dict:
    """Final policy, summary.json and figures of a finished run.

    The scenario's registry record may supply its own step (digging: every bed);
    the default evaluates the initial and final policy noiselessly.
    """
    rundir = rundir if isinstance(rundir, RunDir) else RunDir(rundir)
    final = problem.policy.with_theta(learner.theta)
    rundir.save_policy("final", final)
    if problem.record.finalize is not None:
        return problem.record.finalize(rundir, problem, learner, history)
    tb0, c0 = evaluate(problem, problem.policy.theta[None])
    tb1, c1 = evaluate(problem, learner.theta[None])
    rundir.write_trajectories(initial=tb0.x[0], final=tb1.x[0])
    summary = dict(
        name=problem.config.name, n_updates=problem.config.n_updates, seed=problem.config.seed,
        initial={k: float(v[0]) for k, v in c0.items()},
        final={k: float(v[0]) for k, v in c1.items()},
        initial_total=float(sum(v[0] for v in c0.values())),
        final_total=float(sum(v[0] for v in c1.values())),
        n_failed=int(sum(r.get("n_failed", 0) for r in history)),
        units=problem.config.units)
    rundir.write_summary(summary)
    try:
        from dsrl_drake.viz.plots import plot_learning_curves, plot_run_policy

        plot_learning_curves(history, rundir.figure("learning_curve"),
                             title=problem.config.name)
        if problem.policy.n_in == 2:  # the policy figure draws a planar field
            plot_run_policy(problem, final, tb0.x[0], tb1.x[0],
                            rundir.figure("policy_final"))
    except ImportError:  # matplotlib missing: figures are optional, numbers are not
        pass
    return summary


def demo_learning(out: str | os.PathLike, seed: int = 0, progress=None) -> list[Path]:
    """The N-shape via-point learning of ``dsrl demo`` (seconds)."""
    cfg = load_yaml(config_path("fig2_nshape"))
    cfg.update(seed=seed, n_updates=min(int(cfg.get("n_updates", 50)), 50))
    run_dir = Path(out) / "nshape_viapoints"
    if RunDir(run_dir).has_checkpoint():
        import shutil

        shutil.rmtree(run_dir)
    run_learning(cfg, out=run_dir, progress=progress)
    return [run_dir / "learning_curve.png", run_dir / "policy_final.png",
            run_dir / "summary.json"]

