"""SEDS (MSE and likelihood objectives) vs unconstrained EM GMR on LASA shapes.

For each shape and method: velocity MSE on the demonstrations, the fraction of a 20 x 20 grid
of starts (over 1.5x the demos' bounding box) that end within 1e-3 x the workspace size of the
goal after 5x the demonstrated duration (explicit Euler), and the fit time. Prints a table and
writes ``report.json`` (and the fitted policies as .npz) to ``--out``.
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from pathlib import Path

import numpy as np

from dsrl_drake.demos.demonstrations import load_lasa
from dsrl_drake.policies.gmr import GmrPolicy
from dsrl_drake.policies.seds import fit_seds, sym_max_eigenvalues

METHODS = ("em", "seds-mse", "seds-likelihood")


def grid_convergence(policy: GmrPolicy, demos, *, n: int = 20, extent: float = 1.5,
                     duration_factor: float = 5.0, tol: float = 1e-3, dt: float | None = None):
    """Fraction of grid starts ending within ``tol`` x workspace size of the goal.

    Explicit Euler (Rey Eq. (4)) with ``dt`` (default: the demos' original sample period,
    duration / 1000) for ``duration_factor`` x the mean demo duration. Non-finite ends (EM's
    divergent trajectories) count as not converged.
    """
    pos = demos.positions.reshape(-1, demos.dim)
    lo, hi = pos.min(0), pos.max(0)
    centre, half = 0.5 * (lo + hi), 0.5 * extent * (hi - lo)
    axes = [np.linspace(centre[i] - half[i], centre[i] + half[i], n) for i in range(2)]
    x = np.stack(np.meshgrid(*axes), axis=-1).reshape(-1, 2) - policy.goal
    dt = demos.duration / 1000 if dt is None else dt
    n_steps = int(np.ceil(duration_factor * demos.duration / dt))
    alive = np.ones(len(x), dtype=bool)
    with np.errstate(over="ignore", invalid="ignore"):
        for _ in range(n_steps):
            x[alive] = x[alive] + policy.velocity(x[alive]) * dt
            alive &= np.all(np.isfinite(x), axis=1) & (np.abs(x).max(1) < 1e12)
    size = float(np.max(hi - lo))
    dist = np.where(alive, np.linalg.norm(np.where(alive[:, None], x, 0.0), axis=1), np.inf)
    return {
        "fraction_converged": float(np.mean(dist < tol * size)),
        "n_diverged": int(np.sum(~alive)),
        "median_end_distance_rel": float(np.median(dist) / size),
        "workspace_size": size, "dt": dt, "n_steps": n_steps,
    }


def velocity_mse(policy: GmrPolicy, demos) -> float:
    """mean_t ||xdot_hat(x_t) - xdot_t||^2 over all samples of ``demos``."""
    x = demos.positions.reshape(-1, demos.dim) - policy.goal
    v = demos.velocities.reshape(-1, demos.dim)
    return float(np.mean(np.sum((policy.velocity(x) - v) ** 2, axis=1)))


def run_shape(shape: str, args) -> list[dict]:
    demo_idx = list(range(args.demos))
    full = load_lasa(shape, demos=demo_idx)  # 1000 samples per demo, for evaluation
    train = load_lasa(shape, demos=demo_idx, n_samples=args.n_samples)
    rows = []
    for method in METHODS:
        t0 = time.perf_counter()
        extra = {}
        if method == "em":
            policy = GmrPolicy.fit(train, args.n_components, seed=args.seed)
        else:
            res = fit_seds(train.positions, train.velocities, args.n_components,
                           objective=method.split("-", 1)[1], seed=args.seed,
                           margin=args.margin, max_iter=args.max_iter, n_init=args.n_init)
            policy = res.to_policy()
            extra = {"n_iter": res.n_iter, "converged": res.converged,
                     "objective_value": res.objective_value, "restarts": res.info[
                         "restart_values"]}
        fit_time = time.perf_counter() - t0
        policy.save(Path(args.out) / f"{shape}_{method}.npz")
        lam = sym_max_eigenvalues(policy.A0[:, :2, :2])
        b_res = float(np.max(np.abs(policy.b0)))
        row = {"shape": shape, "method": method, "fit_time_s": fit_time,
               "velocity_mse_train": velocity_mse(policy, train),
               "velocity_mse_full": velocity_mse(policy, full),
               "max_sym_eig_A": float(lam.max()), "max_abs_b": b_res,
               **grid_convergence(policy, full), **extra}
        rows.append(row)
        print(f"  {shape:8s} {method:16s} mse={row['velocity_mse_full']:8.1f} "
              f"conv={row['fraction_converged']:.3f} t={fit_time:5.1f}s", flush=True)
    return rows


def format_table(rows: list[dict]) -> str:
    head = (f"| {'shape':8s} | {'method':16s} | {'vel. MSE (mm/s)^2':>17s} | "
            f"{'grid conv.':>10s} | {'median end dist (mm)':>20s} | {'diverged':>8s} | "
            f"{'max eig sym(A)':>14s} | "
            f"{'fit time (s)':>12s} |")
    sep = "|" + "|".join("-" * (len(c)) for c in head.split("|")[1:-1]) + "|"
    lines = [head, sep]
    for r in rows:
        lines.append(f"| {r['shape']:8s} | {r['method']:16s} | {r['velocity_mse_full']:17.1f} | "
                     f"{r['fraction_converged']:10.3f} | "
                     f"{r['median_end_distance_rel'] * r['workspace_size']:20.2e} | "
                     f"{r['n_diverged']:8d} | "
                     f"{r['max_sym_eig_A']:14.3f} | {r['fit_time_s']:12.2f} |")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--shapes", nargs="+", default=["NShape", "PShape", "Sshape", "Angle"])
    ap.add_argument("--demos", type=int, default=7, help="use demos 0..N-1 (default 7 = all)")
    ap.add_argument("--n-samples", type=int, default=200,
                    help="samples per demo used for fitting (default 200 of 1000)")
    ap.add_argument("--n-components", type=int, default=5)
    ap.add_argument("--margin", type=float, default=0.05, help="SEDS margin, 1/s")
    ap.add_argument("--max-iter", type=int, default=2000)
    ap.add_argument("--n-init", type=int, default=3, help="SEDS restarts (best kept)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default="runs/seds_report")
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    for shape in args.shapes:
        rows.extend(run_shape(shape, args))
    table = format_table(rows)
    print(table)
    report = {
        "config": vars(args),
        "definitions": {
            "velocity_mse_full": "mean_t ||xdot_hat - xdot||^2 over all 1000 samples of the "
                                 "demos used (fit on --n-samples per demo), (mm/s)^2",
            "fraction_converged": "20x20 grid over 1.5x the demos' bounding box, explicit "
                                  "Euler dt = duration/1000 for 5x the duration; converged if "
                                  "the end is within 1e-3 x workspace size (max bbox extent) "
                                  "of the goal",
            "fit_time_s": "wall clock, including EM initialization and all SEDS restarts",
        },
        "platform": platform.platform(),
        "rows": rows,
        "table": table,
    }
    path = out / "report.json"
    path.write_text(json.dumps(report, indent=2, default=float))
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
