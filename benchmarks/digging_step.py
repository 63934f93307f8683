"""Is a larger plant step equivalent? The paired equivalence test (TOST) of issue 12 item 3.

A speed lever that changes the physics (here the plant / controller step, 5 ms in the
shipped scene) is only allowed if the task does not change: per bed, the payload and the
total cost of the demonstrated policy at the candidate step must equal those at the
reference step within margins fixed before measuring (payload +- 0.3 N, total cost +-
0.15, issue 12), at s = 150 and s = 250 N/m. Beds are re-settled at each step (a bed
settled at 5 ms is not at rest at 10 ms), from the same seeds as the shipped beds, so the
pairs are "the same drop of gravel, settled and dug with each step".

For every step: settle (or load, cached under ``results/bench_beds/``) beds 0..n-1, run
the demonstrated policy at each s on each bed (a process pool), record payload, total
cost and the real-time factor; then per s and quantity :func:`~dsrl_drake.evaluation.
stats.tost_paired` of candidate - reference. Writes ``results/benchmarks_digging_step.json``.

    .venv/bin/python benchmarks/digging_step.py [--steps 0.005,0.01] [--beds 10]
        [--stiffness 150,250] [--workers 2] [--smoke]

(``--smoke``: the 10-pebble, 1 s smoke scene and 2 beds, for the tests.)
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path

if __package__ in (None, ""):  # run as a script: the repository on sys.path
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np

from benchmarks.digging import BED_CACHE, bed_for
from benchmarks.harness import ROOT, say

__all__ = ["MARGINS", "equivalence", "run_step", "scene_at_step"]

#: Equivalence margins, fixed before any measurement (issue 12 item 3).
MARGINS = {"payload": 0.3, "total": 0.15}


def scene_at_step(cfg, dt: float):
    """``cfg`` with the plant (and so the controller, policy and integrator) step ``dt``."""
    import copy

    plant = copy.deepcopy(cfg.plant)
    plant.time_step = float(dt)
    return dataclasses.replace(cfg, plant=plant, beds=[]).validate()


def run_step(cfg, dt: float, stiffness: list[float], n_beds: int, workers: int,
             cache_dir: Path) -> dict:
    """Payload, total cost and RTF of the demonstrated policy per (s, bed) at step ``dt``."""
    from dsrl_drake.learning import payload_weight
    from dsrl_drake.rollouts.parallel import ProcessPoolBackend
    from dsrl_drake.scenarios.digging import digging_backend_spec, initial_policy

    scene = scene_at_step(cfg, dt)
    beds = []
    for i in range(n_beds):
        keep = dataclasses.replace(scene, beds=list(cfg.beds)) if dt == cfg.dt else scene
        path, _ = bed_for(keep, cache_dir, seed=i)
        beds.append(str(path))
    scene = dataclasses.replace(scene, beds=beds)
    out = {"dt": dt, "beds": beds, "s": {}}
    for s in stiffness:
        policy = initial_policy(scene, s)
        spec = digging_backend_spec(policy, scene)
        pool = ProcessPoolBackend(spec, n_workers=workers)
        try:
            t0 = time.perf_counter()
            tb = pool.run(np.repeat(policy.theta[None], n_beds, 0),
                          situations=np.arange(n_beds))
            wall = time.perf_counter() - t0
        finally:
            pool.close()
        task = scene.task(float(tb.extras["empty_weight"][0, 0]))
        total = sum(np.asarray(v, float) for v in task.cost(tb).totals().values())
        payload = payload_weight(tb.extras["wrench"], tb.extras["empty_weight"],
                                 scene.payload_window_steps)[:, 0]
        sims = tb.extras["wall_time"][:, 0]
        out["s"][f"{s:g}"] = {"payload": np.asarray(payload, float).tolist(),
                              "total": total.tolist(),
                              "failed": np.asarray(tb.failed, bool).reshape(-1).tolist(),
                              "rtf": float(scene.episode.duration / np.mean(sims)),
                              "wall_s": wall}
        say(f"  dt = {1e3 * dt:g} ms, s = {s:g}: payload {np.nanmean(payload):.3f} N, total "
            f"{np.nanmean(total):.3f}, RTF {out['s'][f'{s:g}']['rtf']:.2f} per worker")
    return out


def equivalence(ref: dict, cand: dict, margins: dict[str, float] = MARGINS) -> dict:
    """TOST of candidate - reference per s and quantity (failed beds dropped in pairs)."""
    from dsrl_drake.evaluation.stats import tost_paired

    res = {}
    for s, r in ref["s"].items():
        c = cand["s"][s]
        ok = ~(np.asarray(r["failed"]) | np.asarray(c["failed"]))
        res[s] = {"n_pairs": int(ok.sum()), "rtf_ratio": c["rtf"] / r["rtf"]}
        for q, m in margins.items():
            d = np.asarray(c[q], float)[ok] - np.asarray(r[q], float)[ok]
            res[s][q] = tost_paired(d, m) if d.size >= 2 else {"equivalent": False,
                                                              "reason": "fewer than 2 pairs"}
    res["equivalent"] = bool(all(v[q]["equivalent"] for v in res.values()
                                 if isinstance(v, dict) for q in margins))
    return res


def main(argv: list[str] | None = None) -> dict:
    from dsrl_drake.core.io import write_json
    from dsrl_drake.scenarios.digging import (
        DEFAULT_CONFIG_PATH,
        SMOKE_CONFIG_PATH,
        load_digging_config,
    )

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", default="0.005,0.01",
                    help="plant steps (s), the reference first (default: 0.005,0.01)")
    ap.add_argument("--beds", type=int, default=10, help="beds per step (default: 10)")
    ap.add_argument("--stiffness", default="150,250",
                    help="uniform stiffness values (N/m) (default: 150,250)")
    ap.add_argument("--workers", type=int, default=2, help="pool workers (default: 2)")
    ap.add_argument("--out", default=str(ROOT / "results" / "benchmarks_digging_step.json"),
                    help="result JSON (default: results/benchmarks_digging_step.json)")
    ap.add_argument("--smoke", action="store_true", help="the smoke scene, 2 beds (tests)")
    args = ap.parse_args(argv)
    steps = [float(x) for x in args.steps.split(",")]
    stiff = [float(x) for x in args.stiffness.split(",")]
    cfg = load_digging_config(SMOKE_CONFIG_PATH if args.smoke else DEFAULT_CONFIG_PATH)
    n_beds = 2 if args.smoke else args.beds
    cache = Path(args.out).parent / "bench_beds" if args.smoke else BED_CACHE
    runs = [run_step(cfg, dt, stiff, n_beds, args.workers, cache) for dt in steps]
    result = {"margins": MARGINS, "steps": steps, "stiffness": stiff, "n_beds": n_beds,
              "scene": cfg.name, "runs": runs,
              "tests": {f"{1e3 * r['dt']:g}ms": equivalence(runs[0], r) for r in runs[1:]}}
    write_json(args.out, result, parents=True)
    for name, t in result["tests"].items():
        say(f"{name} vs {1e3 * steps[0]:g} ms: equivalent = {t['equivalent']}")
    return result


if __name__ == "__main__":
    main()
