"""Rollout throughput: numpy vs Drake backends on the fig2 task, and the fig3 protocol.

Prints one table (rollouts per second and their ratio) and the wall time of the
full fig3 protocol (2 shapes x 2 methods x 20 runs x 50 updates x 10 rollouts).

    .venv/bin/python benchmarks/rollouts.py [--quick]
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import numpy as np

from dsrl_drake.core.config import load_yaml
from dsrl_drake.runs import build_problem, load_config
from dsrl_drake.runs.protocols import run_protocol

CONFIGS = Path(__file__).resolve().parents[1] / "experiments" / "configs"


def rollouts_per_second(backend_name: str, n: int, repeats: int) -> float:
    cfg = load_yaml(CONFIGS / "fig2_nshape.yaml")
    cfg["backend"] = backend_name
    problem = build_problem(load_config(cfg))
    learner = problem.make_learner(0)
    thetas, _ = learner.ask()
    thetas = np.resize(thetas, (n, thetas.shape[1]))
    problem.backend.run(thetas[:1])  # warm up
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        problem.backend.run(thetas)
        best = min(best, time.perf_counter() - t0)
    return n / best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer repeats, fig3 with 2 runs")
    ap.add_argument("--json", default=None, help="also write the numbers to this file")
    args = ap.parse_args()
    reps = 1 if args.quick else 3
    rps_np = rollouts_per_second("numpy", 200, reps)
    rps_dk = rollouts_per_second("drake", 4 if args.quick else 10, reps)
    print(f"fig2 N-shape task, 600 steps per rollout, {os.cpu_count()} cores")
    print(f"{'backend':<22}{'rollouts/s':>12}{'ratio':>10}")
    print(f"{'numpy (batch of 200)':<22}{rps_np:>12.1f}{rps_np / rps_dk:>10.1f}")
    print(f"{'drake (sequential)':<22}{rps_dk:>12.1f}{1.0:>10.1f}")
    runs = 2 if args.quick else 20
    t0 = time.perf_counter()
    for shape in ("nshape", "pshape"):
        for method in ("pi2", "pibb"):
            run_protocol(CONFIGS / f"fig2_{shape}.yaml", runs,
                         overrides={"pi2": {"update": method}})
    wall = time.perf_counter() - t0
    print(f"fig3 protocol (2 shapes x 2 methods x {runs} runs x 50 updates x 10 rollouts): "
          f"{wall:.1f} s wall")
    if args.json:
        Path(args.json).write_text(json.dumps(dict(numpy_rps=rps_np, drake_rps=rps_dk,
                                                   ratio=rps_np / rps_dk, fig3_runs=runs,
                                                   fig3_wall_s=wall), indent=1))


if __name__ == "__main__":
    main()
