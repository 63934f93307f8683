"""Issue 15, item 3: PI^BB, PI², PI^BB-CMA / PI²-CMA, CMA-ES and CEM on the papers' tasks.

Tasks and methods are in ``configs/optimizers.yaml`` (``--smoke``: ``optimizers_smoke.yaml``):
Rey Fig. 2 N-shape via points, Rey Fig. 6-8 constrained reaching with stable (SEDS)
sampling (episodic methods only), Rey Fig. 9-11 divergent field (trajectory +
stiffness) and Buchli's joint-space via-point task (DMP + gains, a Drake rollout).
Every method runs the task's own config with only its ``pi2:`` overrides, so the
rollouts per update and the budget are the same for all.

Resumable background work: each ``(task, method, seed)`` result is written atomically
as ``OUT/runs/<task>/<method>/seed_<s>.json`` and skipped when present; ``--summary``
only rebuilds ``OUT/summary.json``, ``OUT/table.md`` and the learning curves
(``OUT/curves_<task>.png``, median and IQR band over seeds) from what exists. The
statistics: median [IQR] final noiseless cost, rollouts to reach the task's target
(fixed before the runs: ``target_fraction`` x the initial cost), wall time, and a
two-sided Mann-Whitney U test (``scipy.stats.mannwhitneyu``) of each method's final
costs against the baseline (PI^BB), Holm-corrected over the methods of a task.

Usage::

    python experiments/optimizers.py --out results/optimizers --jobs 2   # all, 20 seeds
    python experiments/optimizers.py --tasks nshape --seeds 3            # a part
    python experiments/optimizers.py --smoke --out /tmp/opt_smoke        # < 1 min
"""

from __future__ import annotations

import argparse
import json
import math
import os
import tempfile
import time
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from _cli import CONFIGS  # noqa: E402
from scipy import stats  # noqa: E402

from dsrl_drake.core.config import load_yaml  # noqa: E402
from dsrl_drake.core.io import jsonable  # noqa: E402

#: Methods whose mean step is the time-averaged PI² (refused with stable sampling).
TIME_AVERAGED = ("pi2", "pi2-cma")


# ------------------------------------------------------------------------- plan
def load_plan(smoke: bool = False, path: str | Path | None = None) -> dict:
    """The experiment plan (tasks, methods, seeds, baseline)."""
    if path is None:
        path = CONFIGS / ("optimizers_smoke.yaml" if smoke else "optimizers.yaml")
    plan = load_yaml(path)
    for name, task in plan["tasks"].items():
        if task.get("kind") not in ("rey", "buchli"):
            raise ValueError(f"tasks.{name}.kind must be 'rey' or 'buchli'")
    return plan


def task_methods(plan: dict, task: str) -> list[str]:
    """The methods that run on ``task`` (episodic only where stable sampling is used)."""
    t = plan["tasks"][task]
    return [m for m in plan["methods"]
            if not (t.get("episodic_only") and m in TIME_AVERAGED)]


def method_overrides(plan: dict, task: str, method: str) -> dict:
    t = plan["tasks"][task]
    per_task = t.get("method_overrides") or {}
    return dict(per_task[method] if method in per_task else plan["methods"][method])


def result_path(out: Path, task: str, method: str, seed: int) -> Path:
    return out / "runs" / task / method / f"seed_{seed}.json"


def write_json_atomic(path: Path, data: Any) -> Path:
    """Write JSON to ``path`` atomically (a temporary file in its folder, then rename)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name, suffix=".tmp")
    try:
        with os.fdopen(fd, "w") as f:
            json.dump(jsonable(data), f, indent=1)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


# ------------------------------------------------------------------------ one run
def _run_rey(task: dict, pi2: dict, seed: int) -> tuple[np.ndarray, int, dict, float]:
    """One seed of a run config (the steps of ``run_protocol``, timed without the build)."""
    from dsrl_drake.rollouts.numpy_backend import use_batch_kernel
    from dsrl_drake.runs.config import load_config
    from dsrl_drake.runs.problem import build_problem, evaluate
    from dsrl_drake.runs.protocols import merge
    from dsrl_drake.runs.training import train

    path = CONFIGS / task["config"]
    data = merge(load_yaml(path), merge(task.get("overrides") or {}, {"pi2": pi2}))
    if task.get("n_updates") is not None:
        data["n_updates"] = int(task["n_updates"])
    data["seed"] = int(seed)
    cfg = load_config(data, base=path.parent)
    problem = build_problem(cfg)                      # the SEDS fit is cached per process
    try:
        use_batch_kernel(problem.backend, "auto")
        learner = problem.make_learner(int(seed))
        t0 = time.perf_counter()
        hist = train(problem, [learner], cfg.n_updates, batched=True)[0]
        _, costs = evaluate(problem, learner.theta[None])
        wall = time.perf_counter() - t0
    finally:
        problem.backend.close()
    curve = np.array([float(r["total/noiseless"]) for r in hist]
                     + [float(sum(v[0] for v in costs.values()))])
    return curve, int(problem.pi2.n_rollouts), problem.pi2.to_dict(), wall


def _run_buchli(task: dict, pi2: dict, seed: int) -> tuple[np.ndarray, int, dict, float]:
    import _buchli

    cfg = _buchli.load(CONFIGS / task["config"])
    cfg.pi2 = {**cfg.pi2, **pi2}
    res = _buchli.run(cfg, 1, seed, task.get("n_updates"))
    try:
        curve = res.curve("total")[0]
        return (curve, int(res.problem.pi2.n_rollouts), res.problem.pi2.to_dict(),
                float(res.wall_time))
    finally:
        close = getattr(res.problem.backend, "close", None)
        if close is not None:
            close()


def run_one(plan: dict, task: str, method: str, seed: int) -> dict:
    """Train one seed of one method on one task; the JSON-able result."""
    t = plan["tasks"][task]
    pi2 = method_overrides(plan, task, method)
    runner = _run_rey if t["kind"] == "rey" else _run_buchli
    curve, n_rollouts, pi2_cfg, wall = runner(t, pi2, seed)       # wall: training only
    target = float(t["target_fraction"]) * float(curve[0])
    hit = np.flatnonzero(np.isfinite(curve) & (curve <= target))
    return {"task": task, "method": method, "seed": int(seed), "pi2": pi2_cfg,
            "n_rollouts_per_update": n_rollouts,
            "curve": [float(c) for c in curve],           # theta before update u; last: final
            "initial_cost": float(curve[0]), "final_cost": float(curve[-1]),
            "target": target,
            "rollouts_to_target": None if hit.size == 0 else int(hit[0]) * n_rollouts,
            "wall_time_s": wall}


def _job(plan: dict, out: Path, task: str, method: str, seed: int) -> tuple[Path, dict]:
    r = run_one(plan, task, method, seed)
    return write_json_atomic(result_path(out, task, method, seed), r), r


def _log_line(r: dict) -> str:
    return (f"{r['task']:>13} {r['method']:>9} seed {r['seed']:>2}: final {r['final_cost']:.4g} "
            f"(initial {r['initial_cost']:.4g}, target {r['target']:.4g}) "
            f"{r['wall_time_s']:.1f} s")


def pending_jobs(plan: dict, out: Path, tasks=None, methods=None, seeds: int | None = None,
                 seed0: int = 0) -> list[tuple[str, str, int]]:
    """The ``(task, method, seed)`` triples whose result file is missing."""
    n_seeds = int(plan["seeds"] if seeds is None else seeds)
    todo = []
    for task in tasks or list(plan["tasks"]):
        for method in task_methods(plan, task):
            if methods and method not in methods:
                continue
            for seed in range(seed0, seed0 + n_seeds):
                if not result_path(out, task, method, seed).is_file():
                    todo.append((task, method, seed))
    return todo


def run_all(plan: dict, out: Path, tasks=None, methods=None, seeds: int | None = None,
            seed0: int = 0, log=print, jobs: int = 1) -> list[Path]:
    """Every missing ``(task, method, seed)`` result; returns the paths written.

    ``jobs > 1`` runs them in that many worker processes (each writes its own file,
    atomically, so an interrupted run resumes from whatever finished).
    """
    todo = pending_jobs(plan, out, tasks, methods, seeds, seed0)
    written = []
    if jobs <= 1:
        for job in todo:
            path, r = _job(plan, out, *job)
            written.append(path)
            log(_log_line(r))
        return written
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor, as_completed

    with ProcessPoolExecutor(jobs, mp_context=mp.get_context("spawn")) as ex:
        futs = [ex.submit(_job, plan, out, *job) for job in todo]
        for f in as_completed(futs):
            path, r = f.result()
            written.append(path)
            log(_log_line(r))
    return sorted(written)


# ------------------------------------------------------------------------ summary
def holm(pvalues: dict[str, float]) -> dict[str, float]:
    """Holm-adjusted p-values by name (:func:`dsrl_drake.evaluation.stats.holm`)."""
    from dsrl_drake.evaluation.stats import holm as holm_adjust

    keys = list(pvalues)
    return dict(zip(keys, map(float, holm_adjust([pvalues[k] for k in keys]))))


def _iqr(a: np.ndarray) -> list[float]:
    """Quartiles as order statistics (``inverted_cdf``: no interpolation, so an
    unreached target (inf) stays inf without NaN arithmetic)."""
    return [float(np.quantile(a, 0.25, method="inverted_cdf")),
            float(np.quantile(a, 0.75, method="inverted_cdf"))]


def load_results(out: Path) -> dict[str, dict[str, list[dict]]]:
    res: dict[str, dict[str, list[dict]]] = {}
    for p in sorted((out / "runs").glob("*/*/seed_*.json")):
        r = json.loads(p.read_text())
        res.setdefault(r["task"], {}).setdefault(r["method"], []).append(r)
    for t in res.values():
        for rs in t.values():
            rs.sort(key=lambda r: r["seed"])
    return res


def summarise(plan: dict, out: Path) -> dict:
    """``summary.json``, ``table.md`` and the learning-curve figures from the results."""
    res = load_results(out)
    base = plan.get("baseline", "pibb")
    summary: dict[str, Any] = {"baseline": base, "tasks": {}}
    rows = ["| task | method | seeds | final cost median [IQR] | reached target | "
            "rollouts to target median [IQR] | wall time / run (s) | MWU p vs PI^BB (Holm) |",
            "|---|---|---|---|---|---|---|---|"]
    for task, by_method in res.items():
        tsum: dict[str, Any] = {"target": None, "methods": {}}
        finals = {m: np.array([r["final_cost"] for r in rs]) for m, rs in by_method.items()}
        pvals = {}
        if base in finals:
            for m, f in finals.items():
                if m != base and f.size and finals[base].size:
                    pvals[m] = float(stats.mannwhitneyu(f, finals[base],
                                                        alternative="two-sided").pvalue)
        adj = holm(pvals) if pvals else {}
        for m in [m for m in plan["methods"] if m in by_method]:
            rs = by_method[m]
            f = finals[m]
            rt = np.array([np.inf if r["rollouts_to_target"] is None else r["rollouts_to_target"]
                           for r in rs], dtype=float)
            wall = np.array([r["wall_time_s"] for r in rs])
            tsum["target"] = rs[0]["target"]
            reached = np.isfinite(rt)
            tsum["methods"][m] = {
                "n_seeds": len(rs), "seeds": [r["seed"] for r in rs],
                "final_median": float(np.median(f)), "final_iqr": _iqr(f),
                "reached_target": int(reached.sum()),
                "rollouts_to_target_median": (
                    float(np.quantile(rt, 0.5, method="inverted_cdf"))
                    if np.isfinite(np.quantile(rt, 0.5, method="inverted_cdf")) else None),
                "rollouts_to_target_iqr": [None if not math.isfinite(v) else v
                                           for v in _iqr(rt)] if rt.size else None,
                "wall_time_median_s": float(np.median(wall)),
                "mwu_p": pvals.get(m), "mwu_p_holm": adj.get(m),
                "n_rollouts_per_update": rs[0]["n_rollouts_per_update"],
            }
            s = tsum["methods"][m]
            q = s["rollouts_to_target_iqr"] or [None, None]
            rtt = ("—" if s["rollouts_to_target_median"] is None else
                   f"{s['rollouts_to_target_median']:.0f} "
                   f"[{'—' if q[0] is None else f'{q[0]:.0f}'}, "
                   f"{'—' if q[1] is None else f'{q[1]:.0f}'}]")
            p = "—" if s["mwu_p_holm"] is None else f"{s['mwu_p_holm']:.3g}"
            rows.append(f"| {task} | {m} | {s['n_seeds']} | {s['final_median']:.4g} "
                        f"[{s['final_iqr'][0]:.4g}, {s['final_iqr'][1]:.4g}] | "
                        f"{s['reached_target']}/{s['n_seeds']} | {rtt} | "
                        f"{s['wall_time_median_s']:.1f} | {p} |")
        summary["tasks"][task] = tsum
        plot_curves(by_method, plan, out / f"curves_{task}.png", task, tsum["target"])
    write_json_atomic(out / "summary.json", summary)
    (out / "table.md").write_text("\n".join(rows) + "\n")
    return summary


def plot_curves(by_method: dict[str, list[dict]], plan: dict, path: Path, task: str,
                target: float | None) -> None:
    fig, ax = plt.subplots(figsize=(6.0, 4.0))
    for m in [m for m in plan["methods"] if m in by_method]:
        rs = by_method[m]
        C = np.array([r["curve"] for r in rs])
        x = np.arange(C.shape[1]) * rs[0]["n_rollouts_per_update"]
        med = np.median(C, axis=0)
        lo, hi = np.quantile(C, 0.25, axis=0), np.quantile(C, 0.75, axis=0)
        (line,) = ax.plot(x, med, label=f"{m} (n={len(rs)})", lw=1.6)
        ax.fill_between(x, lo, hi, color=line.get_color(), alpha=0.2, lw=0)
    if target is not None:
        ax.axhline(target, color="k", ls=":", lw=1, label="target")
    ax.set_yscale("log")
    ax.set_xlabel("rollouts")
    ax.set_ylabel("noiseless total cost (median, IQR band)")
    ax.set_title(task)
    ax.legend(fontsize=7)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)


# ---------------------------------------------------------------------------- CLI
def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", default="results/optimizers", help="result folder")
    ap.add_argument("--smoke", action="store_true", help="the smoke plan (< 1 min)")
    ap.add_argument("--plan", default=None, help="another plan YAML")
    ap.add_argument("--tasks", nargs="*", default=None, help="subset of tasks")
    ap.add_argument("--methods", nargs="*", default=None, help="subset of methods")
    ap.add_argument("--seeds", type=int, default=None, help="seeds per (task, method)")
    ap.add_argument("--seed0", type=int, default=0, help="first seed")
    ap.add_argument("--summary", action="store_true", help="only rebuild the summary")
    ap.add_argument("--jobs", type=int, default=1, help="worker processes (default 1)")
    args = ap.parse_args(argv)
    plan = load_plan(args.smoke, args.plan)
    out = Path(args.out)
    for t in args.tasks or []:
        if t not in plan["tasks"]:
            raise SystemExit(f"unknown task {t!r}; tasks: {list(plan['tasks'])}")
    if not args.summary:
        run_all(plan, out, args.tasks, args.methods, args.seeds, args.seed0, jobs=args.jobs)
    summary = summarise(plan, out)
    print((out / "table.md").read_text())
    return summary


if __name__ == "__main__":
    main()
