"""Rey Fig. 4: one time-invariant policy learns different behaviours for two start states."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from _cli import CONFIGS, Progress, parser

from dsrl_drake.learning.costs import via_distances
from dsrl_drake.runs.protocols import run_protocol, write_json
from dsrl_drake.viz.plots import plot_learning_curves, plot_run_policy


def main(argv=None):
    args = parser(__doc__, runs=3, updates=None, out="runs/fig4").parse_args(argv)
    out = Path(args.out)
    res = run_protocol(CONFIGS / "fig4_two_starts.yaml", args.runs, n_updates=args.updates,
                       seed=args.seed, progress=Progress("fig4"))
    p = res.problem
    x0 = p.backend.run(p.policy.theta[None]).x[0]
    final = p.policy.with_theta(res.thetas[0])
    plot_run_policy(p, final, x0, res.final_x[0], out / "fig4_policy.png",
                    title="two starts: final policy (run 0)")
    plot_learning_curves(res.histories[0], out / "fig4_learning.png", title="fig4 (run 0)")
    sets = p.task.terms[1].sets
    mirror = np.array([-1.0, 1.0])

    def asym(x):  # mean distance between the left trajectory and the mirrored right one
        return float(np.mean(np.linalg.norm(x[0] - x[1] * mirror, axis=-1)))

    runs = []
    for r in range(args.runs):
        xf = res.final_x[r]
        runs.append({
            "left_misses_left_set_mm": via_distances(xf[0], sets[0]),
            "right_misses_right_set_mm": via_distances(xf[1], sets[1]),
            "asymmetry_mm": asym(xf),
        })
    summary = res.summary()
    summary["initial"] = {"left_misses_left_set_mm": via_distances(x0[0], sets[0]),
                          "right_misses_right_set_mm": via_distances(x0[1], sets[1]),
                          "asymmetry_mm": asym(x0)}
    summary["runs"] = runs
    med_asym = float(np.median([r["asymmetry_mm"] for r in runs]))
    summary["claims"] = {
        "different_behaviours": bool(med_asym > 3 * summary["initial"]["asymmetry_mm"] + 1.0),
        "median_final_asymmetry_mm": med_asym,
        "total_cost_falls": bool(summary["total"]["final_median"] < summary["total"]["initial"]),
    }
    print(f"asymmetry (mean |x_left - mirror(x_right)|): initial "
          f"{summary['initial']['asymmetry_mm']:.2f} mm -> final {med_asym:.2f} mm; total "
          f"{summary['total']['initial']:.4g} -> {summary['total']['final_median']:.4g}")
    print(f"summary: {write_json(out / 'summary.json', summary)}")


if __name__ == "__main__":
    main()
