"""Digging rollout speed: real-time factor alone / one simulation per core, planar vs 3-D.

Real-time factor (RTF) = simulated episode seconds / wall seconds of one rollout of
the demonstrated policy (4 Gaussians, uniform s0) on a shipped bed. Prints one table:

- ``planar, alone``: the shipped scene (120 planar pebbles), one process;
- ``planar, 1 per core``: the same rollout in every worker of a process pool sized
  to the cores, all at once (memory bandwidth and caches are shared);
- ``planar, no sleeping``: pebble sleeping off (what the sleeper buys);
- ``free 3-D, alone`` (``--free``): the same 120 pebbles as free bodies over the
  whole box (settled here first; see the scenario docstring for why the shipped
  scene is planar);

and, with ``--learning``, the wall time of the full 10 x 8 learning of
``experiments/configs/fig16_17_digging.yaml`` with the process pool, against the
80 x 15 s = 1200 s the real robot needed (Rey Sec. 6).

    .venv/bin/python benchmarks/digging.py [--duration 15] [--free] [--learning]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import tempfile
import time
from pathlib import Path

import numpy as np

from dsrl_drake.core.io import write_json
from dsrl_drake.scenarios.digging import (
    DEFAULT_CONFIG_PATH,
    DiggingBackend,
    digging_backend_spec,
    initial_policy,
    load_digging_config,
    settle_bed,
)


def _cfg(duration: float, **gravel):
    cfg = load_digging_config(DEFAULT_CONFIG_PATH)
    ep = dataclasses.replace(cfg.episode, duration=duration)
    g = dataclasses.replace(cfg.gravel, **gravel)
    return dataclasses.replace(cfg, episode=ep, gravel=g).validate()


def rtf_alone(cfg, beds=None, label="") -> dict:
    policy = initial_policy(cfg)
    backend = DiggingBackend(policy, cfg, beds)
    t0 = time.perf_counter()
    tb = backend.run(policy.theta[None], situations=[0])
    wall = time.perf_counter() - t0
    sim = float(tb.extras["wall_time"][0, 0])
    return {"case": label, "rtf": cfg.episode.duration / sim, "sim_wall_s": sim,
            "call_wall_s": wall, "failed": bool(tb.failed[0])}


def rtf_per_core(cfg, n_workers: int) -> dict:
    from dsrl_drake.rollouts.parallel import ProcessPoolBackend

    policy = initial_policy(cfg)
    pool = ProcessPoolBackend(digging_backend_spec(policy, cfg), n_workers=n_workers)
    try:
        pool.run(policy.theta[None], np.array([0]))            # start and warm the workers
        t0 = time.perf_counter()
        tb = pool.run(np.repeat(policy.theta[None], n_workers, 0),
                      np.zeros(n_workers, dtype=np.int64))       # bed 0 in every worker
        wall = time.perf_counter() - t0
    finally:
        pool.close()
    sims = tb.extras["wall_time"][:, 0]
    return {"case": f"planar, 1 per core ({n_workers})",
            "rtf": float(cfg.episode.duration / np.mean(sims)),
            "sim_wall_s": float(np.mean(sims)), "call_wall_s": wall,
            "throughput_rtf": n_workers * cfg.episode.duration / wall}


def learning_wall(workers: int | None) -> dict:
    from dsrl_drake.core.config import load_yaml
    from dsrl_drake.resources import config_path
    from dsrl_drake.runs import run_learning

    cfg = load_yaml(config_path("fig16_17_digging"))
    cfg["workers"] = workers
    with tempfile.TemporaryDirectory() as d:
        t0 = time.perf_counter()
        run = run_learning(cfg, out=Path(d) / "run")
        total = time.perf_counter() - t0
        summary = json.loads((run / "summary.json").read_text())
    return {"wall_s": total, "robot_s": 80 * 15.0, "final_total": summary["final_total"]}


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=15.0, help="episode seconds")
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--free", action="store_true", help="also free 3-D pebbles")
    ap.add_argument("--learning", action="store_true", help="also the 10 x 8 learning")
    ap.add_argument("--out", default=None, help="write the results as JSON here")
    args = ap.parse_args(argv)
    cfg = _cfg(args.duration)
    rows = [rtf_alone(cfg, label="planar, alone"),
            rtf_per_core(cfg, args.workers),
            rtf_alone(_cfg(args.duration, sleep=False), label="planar, no sleeping")]
    if args.free:
        fcfg = _cfg(args.duration, joint="free")
        t0 = time.perf_counter()
        bed = settle_bed(fcfg, 0)
        row = rtf_alone(fcfg, [bed], label="free 3-D, alone")
        row["settle_wall_s"] = time.perf_counter() - t0 - row["call_wall_s"]
        row["surface_m"] = bed.surface
        rows.append(row)
    print(f"{'case':32s} {'RTF':>6s} {'wall/rollout (s)':>17s}  ratio to planar alone")
    base = rows[0]["rtf"]
    for r in rows:
        print(f"{r['case']:32s} {r['rtf']:6.2f} {r['sim_wall_s']:17.1f}  {r['rtf'] / base:5.2f}")
    result = {"episode_s": args.duration, "rows": rows}
    if args.learning:
        lw = learning_wall(args.workers)
        print(f"10 x 8 learning with a pool of {args.workers}: {lw['wall_s']:.0f} s wall vs "
              f"{lw['robot_s']:.0f} s on the robot (ratio {lw['wall_s'] / lw['robot_s']:.2f})")
        result["learning"] = lw
    if args.out:
        write_json(args.out, result)
    return result


if __name__ == "__main__":
    main()
