"""Rey Fig. 9-11: reference and diagonal stiffness learned together in a divergent force field.

20 runs x 100 updates x 10 rollouts of ``configs/fig9_11_divergent_field.yaml`` (s0 =
[20, 20] N/m, cost Rey Eq. (49) on the measured trajectory and the applied stiffness),
trained in lockstep on the vectorized numpy backend; the initial and final policies are
re-simulated on the Drake diagram for the figures.  Writes Fig. 9 (initial reference vs
actual in the field), Fig. 10 (final trajectories, mean stiffness profile, stiffness
maps), Fig. 11 (mean learning curve) and ``summary.json`` (the numbers behind "both the
stiffness cost and the via-point cost fall").
"""

from __future__ import annotations

import time
from pathlib import Path

from _cli import CONFIGS, Progress, parser

from dsrl_drake.runs.protocols import run_protocol, write_json
from dsrl_drake.runs.stiffness_report import divergent_field_report

CONFIG = CONFIGS / "fig9_11_divergent_field.yaml"


def main(argv: list[str] | None = None) -> dict:
    """Run the protocol, draw the figures, write and return the summary."""
    args = parser(__doc__.splitlines()[0], runs=20, updates=None, out="runs/fig9_11",
                  numpy_figures=True).parse_args(argv)
    out = Path(args.out)
    t0 = time.perf_counter()
    res = run_protocol(CONFIG, args.runs, n_updates=args.updates, seed=args.seed,
                       progress=Progress("divergent field"))
    t_train = time.perf_counter() - t0
    summary, paths = divergent_field_report(res, out, drake=not args.numpy_figures)
    summary.update(config=str(CONFIG.relative_to(CONFIGS.parent.parent)),
                   wall_time_s={"training": t_train, "total": time.perf_counter() - t0})
    c = summary["claims"]
    print(f"stiffness cost {c['stiffness_cost_initial']:.4g} -> "
          f"{c['stiffness_cost_final_mean']:.4g} (mean of {args.runs}; "
          f"{c['stiffness_cost_runs_lower']} runs lower); via cost "
          f"{c['via_cost_initial']:.4g} -> {c['via_cost_final_mean']:.4g} "
          f"({c['via_cost_runs_lower']} lower); both fall: {c['both_fall']}")
    if summary.get("drake_vs_numpy"):
        print(f"Drake vs numpy, max |dx| = {summary['drake_vs_numpy']['x']:.3g}")
    print(f"figures: {', '.join(p.name for p in paths)}")
    print(f"summary: {write_json(out / 'summary.json', summary)}")
    return summary


if __name__ == "__main__":
    main()
