"""Rey Fig. 12-14: stiffness learned against a disturbance present in half of the trials.

20 runs x 100 updates x 10 rollouts of ``configs/fig12_14_random_disturbance.yaml``
(diagonal stiffness, s0 = [10, 10] N/m) and of its isotropic twin
``configs/fig12_14_random_disturbance_isotropic.yaml``; every rollout is evaluated with
and without the half-plane force and the two costs (Rey Eq. (51)) are averaged.  Trained
on the vectorized numpy backend; initial and final policies re-simulated on Drake for the
figures and the stiffness numbers.  Writes Fig. 12 (initial trajectories with/without the
disturbance), Fig. 13 (typical final trajectories and stiffness maps), Fig. 14a (mean
learning curves), Fig. 14b (final-cost boxplots, isotropic vs diagonal) and
``summary.json`` (x2 stiffness inside vs outside the half-plane, initial vs final;
diagonal vs isotropic final costs).
"""

from __future__ import annotations

import time
from pathlib import Path

from _cli import CONFIGS, Progress, parser

from dsrl_drake.runs.protocols import run_protocol, write_json
from dsrl_drake.runs.stiffness_report import random_disturbance_report

VARIANTS = {
    "diagonal": CONFIGS / "fig12_14_random_disturbance.yaml",
    "isotropic": CONFIGS / "fig12_14_random_disturbance_isotropic.yaml",
}


def main(argv: list[str] | None = None) -> dict:
    """Run both protocols, draw the figures, write and return the summary."""
    args = parser(__doc__.splitlines()[0], runs=20, updates=None, out="runs/fig12_14",
                  numpy_figures=True).parse_args(argv)
    out = Path(args.out)
    results, times = {}, {}
    t0 = time.perf_counter()
    for name, cfg in VARIANTS.items():
        t = time.perf_counter()
        results[name] = run_protocol(cfg, args.runs, n_updates=args.updates, seed=args.seed,
                                     progress=Progress(name))
        times[f"training_{name}"] = time.perf_counter() - t
    summary, paths = random_disturbance_report(results, out, drake=not args.numpy_figures)
    times["total"] = time.perf_counter() - t0
    summary.update(configs={k: str(v.relative_to(CONFIGS.parent.parent))
                            for k, v in VARIANTS.items()}, wall_time_s=times)
    c = summary["claims"]
    print(f"diagonal, x2 stiffness inside the half-plane "
          f"{c['x2_stiffness_inside_half_plane_initial']:.3g} -> "
          f"{c['x2_stiffness_inside_half_plane_final_mean']:.3g} N/m "
          f"({c['x2_runs_rose_inside']} runs rose), outside "
          f"{c['x2_stiffness_outside_half_plane_initial']:.3g} -> "
          f"{c['x2_stiffness_outside_half_plane_final_mean']:.3g} N/m")
    print(f"final cost median: diagonal {c['final_cost_diagonal_median']:.4g}, isotropic "
          f"{c['final_cost_isotropic_median']:.4g}; diagonal lower: "
          f"{c['diagonal_lower_final_cost']}")
    print(f"figures: {', '.join(p.name for p in paths)}")
    print(f"summary: {write_json(out / 'summary.json', summary)}")
    return summary


if __name__ == "__main__":
    main()
