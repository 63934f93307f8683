"""Digging learning runs (Rey Sec. 6): evaluation on every bed and the run's finalize step."""

from __future__ import annotations

from typing import Any

import numpy as np

from dsrl_drake.learning.costs import PayloadCost, TrajectoryBatch
from dsrl_drake.learning.pi2 import Pi2Learner
from dsrl_drake.runs.config import RunConfig
from dsrl_drake.runs.learning import draw_figures
from dsrl_drake.runs.rundir import RunDir

__all__ = ["digging_config", "eval_bed_indices", "evaluate_on_beds", "finalize_digging_run"]


def digging_config(cfg: RunConfig):
    """The :class:`~dsrl_drake.scenarios.digging.DiggingConfig` of a ``type: digging`` run.

    Loaded (and validated) once, by :func:`dsrl_drake.runs.config.load_config`
    (relative paths resolved against the config's own folder).
    """
    if cfg.scenario.type != "digging":
        raise ValueError(f"not a digging run (scenario.type {cfg.scenario.type!r})")
    return cfg.scenario.scene


def evaluate_on_beds(problem: Any, thetas: np.ndarray) -> tuple[TrajectoryBatch, dict]:
    """Digging: every theta on every evaluation bed (explicit per-rollout bed indices).

    The evaluation beds are ``scenario.eval_beds`` (default all the scene's beds, in
    order); they are the backend's ``situations`` (one bed per rollout), so the result
    is the same whatever the run's ``bed_mode``. Returns the batch (``n_thetas *
    n_beds`` rollouts, theta-major, ``S = 1``) and the cost components ``(n_thetas,
    n_beds)`` (failed rollouts: NaN), column j for evaluation bed j.
    """
    thetas = np.atleast_2d(thetas)
    beds = eval_bed_indices(problem.config)
    n_beds = len(beds)
    rep = np.repeat(thetas, n_beds, axis=0)
    tb = problem.backend.run(rep, situations=np.tile(beds, thetas.shape[0]))
    totals = problem.task.cost(tb).totals()
    out = {}
    for k, v in totals.items():
        v = np.asarray(v, float).copy()
        if tb.failed is not None:
            v[tb.failed] = np.nan
        out[k] = v.reshape(thetas.shape[0], n_beds)
    term = next((t for t in problem.task.terms if isinstance(t, PayloadCost)), None)
    out["payload"] = None if term is None else \
        np.asarray(term.payload(tb), float).reshape(thetas.shape[0], n_beds)
    return tb, out


def eval_bed_indices(cfg: RunConfig) -> np.ndarray:
    """The scene bed indices a digging run evaluates on (``scenario.eval_beds``, else all)."""
    idx = cfg.scenario.eval_beds
    return np.arange(len(digging_config(cfg).beds)) if idx is None else \
        np.asarray(idx, dtype=np.int64)


def finalize_digging_run(rundir: RunDir, problem: Any, learner: Pi2Learner,
                         history: list[dict]) -> dict:
    """Digging: initial and final policy evaluated on every evaluation bed; the summary,
    figures.

    Returns the summary (:func:`~dsrl_drake.runs.learning.finalize_run` writes it).
    """
    thetas = np.stack([problem.policy.theta, learner.theta])
    tb, comp = evaluate_on_beds(problem, thetas)
    payload = comp.pop("payload")
    total = sum(comp.values())
    n_beds = total.shape[1]
    stiff = tb.stiffness[..., 0].reshape(2, n_beds, -1)
    rundir.write_evaluation(thetas=thetas, total=total, payload=np.asarray(payload, float),
                            **{f"cost_{k}": v for k, v in comp.items()},
                            x=tb.x.reshape(2, n_beds, *tb.x.shape[2:]), stiffness=stiff)

    def row(i):
        return {"total": float(np.nanmean(total[i])), "total_std": float(np.nanstd(total[i])),
                "per_bed": total[i].tolist(),
                "components": {k: float(np.nanmean(v[i])) for k, v in comp.items()},
                "payload": float(np.nanmean(payload[i])), "payload_per_bed":
                payload[i].tolist(), "mean_stiffness": float(np.nanmean(stiff[i]))}

    summary = dict(name=problem.config.name, n_updates=problem.config.n_updates,
                   seed=problem.config.seed, n_beds=int(n_beds),
                   eval_beds=eval_bed_indices(problem.config).tolist(),
                   initial=row(0), final=row(1),
                   initial_total=row(0)["total"], final_total=row(1)["total"],
                   n_failed=int(sum(r.get("n_failed", 0) for r in history)),
                   n_backend_failed=int(sum(r.get("n_backend_failed", 0) for r in history)),
                   units="m")

    def curves():
        from dsrl_drake.viz.plots import plot_learning_curves

        plot_learning_curves(history, rundir.figure("learning_curve"),
                             title=problem.config.name)

    return draw_figures(summary, {"learning_curve": curves})
