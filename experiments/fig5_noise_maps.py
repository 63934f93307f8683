"""Rey Fig. 5: mean norm of the velocity noise over the workspace, uniform vs tuned.

Uniform: variance 1 on every parameter.  Tuned: homogeneous task-space noise with a
desired mean norm of 1 (absolute mode, Rey Eq. (14)-(18)).  N-shape, millimetres.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from _cli import parser  # noqa: E402

from dsrl_drake.demos.demonstrations import load_lasa  # noqa: E402
from dsrl_drake.learning.exploration import (  # noqa: E402
    DiagonalNoise,
    homogeneous_variances,
    velocity_noise_norm,
    velocity_noise_norm_map,
)
from dsrl_drake.policies.gmr import GmrPolicy, rollout  # noqa: E402
from dsrl_drake.runs.protocols import write_json  # noqa: E402
from dsrl_drake.viz.plots import gaussian_ellipses, save_figure  # noqa: E402


def main(argv=None):
    ap = parser(__doc__, runs=1, updates=None, out="runs/fig5")
    ap.add_argument("--samples", type=int, default=400, help="Monte Carlo samples per point")
    ap.add_argument("--grid", type=int, default=60, help="grid points per axis")
    ap.add_argument("--floor", type=float, default=5.0,
                    help="floor on |mu_d^k| (mm) for the tuned noise of the claims; the "
                         "authors' 1 in their unit-less drawings; 5 mm is 10 %% of LASA's "
                         "half-width (the map with floor 1 mm is drawn and reported too)")
    args = ap.parse_args(argv)
    out = Path(args.out)
    demos = load_lasa("NShape", demos=[0, 1, 2])
    policy = GmrPolicy.fit(demos, 4, seed=args.seed)
    uniform = DiagonalNoise(np.ones(policy.n_params))
    tuned = DiagonalNoise(homogeneous_variances(policy, 1.0, mode="absolute",
                                                floor=args.floor))
    tuned1 = DiagonalNoise(homogeneous_variances(policy, 1.0, mode="absolute", floor=1.0))
    gx = np.linspace(-60, 20, args.grid)
    gy = np.linspace(-60, 20, args.grid)
    ref = rollout(policy, demos.positions[:, 0].mean(0), 0.01, 600)
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.3))
    summary = {"units": "mm (noise norm in mm/s)", "floor_mm": args.floor,
               "samples": args.samples}
    panels = (("uniform", "uniform variance 1", uniform),
              ("tuned", f"tuned, desired norm 1 (floor {args.floor:g} mm)", tuned),
              ("tuned_floor_1mm", "tuned, desired norm 1 (floor 1 mm)", tuned1))
    for ax, (key, name, noise) in zip(axes, panels):
        m = velocity_noise_norm_map(policy, noise, gx, gy, args.samples, seed=args.seed)
        im = ax.pcolormesh(gx, gy, m, shading="auto", cmap="viridis",
                           vmin=0, vmax=np.quantile(m, 0.98))
        fig.colorbar(im, ax=ax, label="mean |velocity noise| [mm/s]")
        gaussian_ellipses(ax, policy)
        ax.plot(*ref.T, "w", lw=1.5)
        ax.set_title(name)
        ax.set_aspect("equal")
        along = velocity_noise_norm(policy, noise, ref, args.samples, seed=args.seed)
        dist = np.linalg.norm(ref, axis=-1)
        summary[key] = {
            "along_trajectory_min": float(along.min()), "along_trajectory_max": float(along.max()),
            "along_trajectory_mean": float(along.mean()),
            "corr_norm_vs_distance_to_origin": float(np.corrcoef(along, dist)[0, 1]),
            "fraction_of_trajectory_within_50pct": float(np.mean(np.abs(along - 1) <= 0.5)),
            "grid_corr_norm_vs_distance": float(np.corrcoef(
                m.ravel(), np.hypot(*np.meshgrid(gx, gy)).ravel())[0, 1]),
        }
    save_figure(fig, out / "fig5_noise_maps.png")
    t = summary["tuned"]
    summary["claims"] = {
        "tuned_within_50pct_along_trajectory": bool(t["along_trajectory_min"] >= 0.5
                                                    and t["along_trajectory_max"] <= 1.5),
        "uniform_grows_with_distance": bool(summary["uniform"]["grid_corr_norm_vs_distance"]
                                            > 0.5),
    }
    print(f"tuned noise norm along the trajectory: {t['along_trajectory_min']:.2f} .. "
          f"{t['along_trajectory_max']:.2f} (desired 1); uniform: corr(norm, distance) = "
          f"{summary['uniform']['grid_corr_norm_vs_distance']:.2f}")
    print(f"summary: {write_json(out / 'summary.json', summary)}")


if __name__ == "__main__":
    main()
