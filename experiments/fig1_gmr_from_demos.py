"""Rey Fig. 1: GMR policies fitted to 3 demos (4 Gaussians) of the N and P shapes."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from _cli import parser

from dsrl_drake.demos.demonstrations import load_lasa
from dsrl_drake.policies.gmr import GmrPolicy, rollout
from dsrl_drake.runs.protocols import write_json
from dsrl_drake.viz.plots import plot_policy


def main(argv=None):
    args = parser(__doc__, runs=1, updates=None, out="runs/fig1").parse_args(argv)
    out = Path(args.out)
    summary = {"units": "mm", "n_components": 4, "demos": [0, 1, 2], "seed": args.seed}
    for shape in ("NShape", "PShape"):
        demos = load_lasa(shape, demos=[0, 1, 2])
        policy = GmrPolicy.fit(demos, 4, seed=args.seed)
        policy.save(out / f"{shape.lower()}_policy.npz")
        png = plot_policy(policy, demos, path=out / f"fig1_{shape.lower()}.png",
                          title=f"{shape}: 3 demos, 4 Gaussians")
        x0 = demos.positions[:, 0].mean(0)
        dt = float(np.mean(np.diff(demos.times, axis=1)))
        ref = rollout(policy, x0, dt, demos.n_samples)
        summary[shape] = {"figure": str(png), "start": x0, "end": ref[-1],
                          "end_distance_to_goal_mm": float(np.linalg.norm(ref[-1])),
                          "velocity_rmse_on_demos_mm_s": float(np.sqrt(np.mean(
                              (policy(demos.positions) - demos.velocities) ** 2)))}
        print(f"{shape}: wrote {png}")
    print(f"summary: {write_json(out / 'summary.json', summary)}")


if __name__ == "__main__":
    main()
