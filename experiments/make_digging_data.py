"""Settle the digging task's gravel beds and generate its scripted demonstrations.

Writes (paths relative to the repository root):

- ``data/digging/beds/bed_<seed>.npz``: one settled bed per seed
  (:func:`dsrl_drake.scenarios.digging.settle_bed`: pebbles dropped on a jittered
  grid drawn from the seed, simulated with the arm locked at its start pose until at
  rest);
- ``data/digging/demos.npz``: the five scooping demonstrations of the scripted
  teacher (``teacher`` section of the scenario config: base scoop and the stated
  variation of entry point, depths, attack angle and speed), goal-centred
  ``xi = [x1, x2, phi] - xi_goal``, with the goal, the start and each demo's teacher
  parameters.

It prints the measured bed surface (depth) and bulk density, the numbers the
scenario config states (``gravel.bed_depth``, ``gravel.bulk_density``), and, with
``--evaluate S0[,S0...]``, the payload the initial policy (4 Gaussians, uniform
stiffness s0) collects on every bed.

Examples
--------
::

    python experiments/make_digging_data.py                      # 5 beds + demos
    python experiments/make_digging_data.py --beds 0,1,2,3,4,5,6 --demos-only
    python experiments/make_digging_data.py --skip-beds --evaluate 150,250,400
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from dsrl_drake.core.io import write_json
from dsrl_drake.plants.digging import load_digging_demos, save_digging_demos
from dsrl_drake.resources import package_root
from dsrl_drake.scenarios.digging import (
    DEFAULT_CONFIG_PATH,
    Bed,
    DiggingBackend,
    initial_policy,
    load_digging_config,
    settle_bed,
)
from dsrl_drake.scenarios.models import GRAVEL_BOX_INNER, SHOVEL_BLADE_INNER


def bed_numbers(cfg, bed: Bed) -> dict:
    """Surface height and bulk density of a settled bed."""
    _, masses = cfg.gravel.sizes()
    if cfg.gravel.joint == "planar":
        width = len(cfg.gravel.planes) * cfg.gravel.slab_width
    else:
        width = GRAVEL_BOX_INNER[1]
    volume = GRAVEL_BOX_INNER[0] * width * bed.surface
    return {"surface": bed.surface, "bulk_density": float(masses.sum() / volume),
            "settle_time": bed.settle_time, "digest": bed.digest()}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--config", default=str(DEFAULT_CONFIG_PATH),
                    help="scenario config (default: the shipped one)")
    ap.add_argument("--beds", default="0,1,2,3,4", help="bed seeds (comma-separated)")
    ap.add_argument("--out", default="data/digging", help="output directory")
    ap.add_argument("--skip-beds", action="store_true", help="do not settle beds")
    ap.add_argument("--demos-only", action="store_true", help="only write the demos")
    ap.add_argument("--evaluate", default="",
                    help="s0 values: run the initial policy on every bed of the config")
    ap.add_argument("--summary", default="make_digging_data.json",
                    help="JSON summary file name (in --out)")
    args = ap.parse_args(argv)

    cfg = load_digging_config(args.config)
    out = Path(args.out)
    out = out if out.is_absolute() else package_root() / out
    summary: dict = {"config": args.config}

    # --------------------------------------------------------------- demos
    start, goal = cfg.episode.start, cfg.episode.goal
    params = cfg.teacher.params()
    demos = cfg.teacher.demos(start, goal)
    path = save_digging_demos(out / "demos.npz", demos, goal, params, start)
    print(f"demos -> {path}: {demos.n_demos} x {demos.n_samples} samples, durations "
          f"{np.round(demos.times[:, -1], 2).tolist()} s")
    for i, p in enumerate(params):
        print(f"  demo {i}: entry_x {p.entry_x:.3f}  depth {p.depth:.3f}  drag_depth "
              f"{p.drag_depth:.3f}  angle {p.angle:.3f}  speed {p.speed:.3f}")
    summary["demos"] = {"path": str(path), "durations": demos.times[:, -1].tolist()}
    load_digging_demos(path)  # round trip

    # ---------------------------------------------------------------- beds
    if not (args.skip_beds or args.demos_only):
        rows = []
        for seed in [int(s) for s in args.beds.split(",") if s.strip()]:
            t0 = time.perf_counter()
            bed = settle_bed(cfg, seed)
            p = bed.save(out / "beds" / f"bed_{seed}.npz")
            row = bed_numbers(cfg, bed)
            rows.append(row)
            print(f"bed {seed} -> {p}: surface {row['surface']:.4f} m, bulk density "
                  f"{row['bulk_density']:.0f} kg/m^3, settled in {bed.settle_time:.1f} s "
                  f"({time.perf_counter() - t0:.1f} s wall)")
        depth = float(np.mean([r["surface"] for r in rows]))
        rho = float(np.mean([r["bulk_density"] for r in rows]))
        target = float(np.prod(SHOVEL_BLADE_INNER) * rho * 9.81)
        print(f"mean bed depth {depth:.4f} m, bulk density {rho:.0f} kg/m^3 -> level-fill "
              f"payload {target:.2f} N (config states bed_depth {cfg.gravel.bed_depth}, "
              f"bulk_density {cfg.gravel.bulk_density})")
        summary["beds"] = rows
        summary["mean_bed_depth"], summary["mean_bulk_density"] = depth, rho

    # ------------------------------------------------------------ evaluate
    if args.evaluate and not args.demos_only:
        s0s = [float(s) for s in args.evaluate.split(",") if s.strip()]
        summary["evaluate"] = {}
        for s0 in s0s:
            policy = initial_policy(cfg, s0, demos)
            backend = DiggingBackend(policy, cfg, bed_mode="all")
            t0 = time.perf_counter()
            tb = backend.run(policy.theta[None])
            costs = backend.task.cost(tb)
            W = backend.task.terms[0].payload(tb)[0]
            frac = W / cfg.target_payload
            tot = {k: float(v[0]) for k, v in costs.totals().items()}
            print(f"s0 = {s0:6.0f}: payload {np.round(W, 2).tolist()} N = "
                  f"{np.round(100 * frac).astype(int).tolist()} % of {cfg.target_payload:.2f}"
                  f" N (mean {100 * frac.mean():.0f} %), cost {sum(tot.values()):.3f} "
                  f"{ {k: round(v, 3) for k, v in tot.items()} }, wall "
                  f"{time.perf_counter() - t0:.0f} s", flush=True)
            summary["evaluate"][str(s0)] = {"payload": W.tolist(), "fraction": frac.tolist(),
                                            "cost": tot}
    write_json(out / args.summary, summary)
    return 0


if __name__ == "__main__":
    sys.exit(main())
