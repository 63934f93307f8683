"""Rey Fig. 6-8: constrained reaching with a SEDS policy, with vs without stable exploration.

Fig. 6: demos, SEDS streamlines and reference; Fig. 7: final policy and learning
curves with components (medians); Fig. 8: median learning curves over the runs
with and without the SEDS-preserving exploration of Rey Sec. 4.2.
``--make-demos`` regenerates the shipped demonstrations (a scripted teacher).
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from _cli import CONFIGS, Progress, parser  # noqa: E402
from scipy.interpolate import CubicSpline  # noqa: E402

from dsrl_drake.core.config import load_yaml  # noqa: E402
from dsrl_drake.demos.demonstrations import Demonstrations  # noqa: E402
from dsrl_drake.learning.costs import min_path_length  # noqa: E402
from dsrl_drake.learning.exploration import seds_conditions  # noqa: E402
from dsrl_drake.runs.protocols import run_protocol, write_json  # noqa: E402
from dsrl_drake.viz.plots import (  # noqa: E402
    draw_walls,
    gaussian_ellipses,
    plot_run_policy,
    save_figure,
    streamlines,
)

DEMOS = Path(__file__).resolve().parent / "data" / "constrained_reaching_demos.npz"


def make_demos(path: Path = DEMOS) -> Demonstrations:
    """Four sub-optimal demos: wide detours left of and above the box, 12 s each."""
    starts = [(-4.0, -2.4), (-3.0, -3.6), (-3.9, -3.5), (-2.7, -2.6)]
    lift = [2.2, 1.9, 2.5, 2.0]
    T, dt = 12.0, 0.1
    t = np.arange(0, T + dt / 2, dt)
    s = t / T
    phase = 10 * s**3 - 15 * s**4 + 6 * s**5  # minimum-jerk timing along the path
    pos, vel = [], []
    for (x0, y0), h in zip(starts, lift):
        way = np.array([[x0, y0], [-2.6, 0.2], [-1.6, h], [0.0, h - 0.1], [0.0, 0.0]])
        u = np.r_[0, np.cumsum(np.linalg.norm(np.diff(way, axis=0), axis=1))]
        u /= u[-1]
        spline = CubicSpline(u, way, bc_type="clamped")
        p = spline(phase)
        pos.append(p)
        vel.append(np.gradient(p, dt, axis=0))
    pos, vel = np.array(pos), np.array(vel)
    vel[:, -1] = 0.0
    d = Demonstrations(pos, vel, np.tile(t, (len(starts), 1)), units="unit-less",
                       name="constrained_reaching")
    d.save(path)
    return d


def main(argv=None):
    ap = parser(__doc__, runs=20, updates=None, out="runs/fig6_8")
    ap.add_argument("--make-demos", action="store_true", help="regenerate the demos first")
    args = ap.parse_args(argv)
    out = Path(args.out)
    if args.make_demos or not DEMOS.is_file():
        make_demos()
    cfg_path = CONFIGS / "fig6_8_constrained_reaching.yaml"
    cfg = load_yaml(cfg_path)
    walls = [(w["lower"], w["upper"]) for w in cfg["scenario"]["obstacle"]]
    L = min_path_length(cfg["scenario"]["starts"][0], [0.0, 0.0], walls)
    results = {}
    for name, typ in (("stable", "stable"), ("unconstrained", "homogeneous")):
        results[name] = run_protocol(cfg_path, args.runs, n_updates=args.updates,
                                     seed=args.seed,
                                     overrides={"exploration": {"type": typ}},
                                     progress=Progress(name))
    st = results["stable"]
    p = st.problem
    demos = p.demos
    x0 = p.backend.run(p.policy.theta[None]).x[0]
    # Fig. 6: the scene
    fig, ax = plt.subplots(figsize=(5.2, 4.8))
    streamlines(ax, p.policy, (-5, 3), (-5, 3.5))
    gaussian_ellipses(ax, p.policy)
    draw_walls(ax, walls)
    for i in range(demos.n_demos):
        ax.plot(*demos.positions[i].T, "--", color="tab:orange", lw=1.3)
    ax.plot(*x0[0].T, color="tab:red", lw=2.2, label="SEDS reference")
    ax.plot(*x0[0, 0], "s", color="tab:red", ms=8)
    ax.plot(0, 0, "ks", ms=7)
    ax.set_aspect("equal")
    ax.set_xlim(-5, 3)
    ax.set_ylim(-5, 3.5)
    ax.legend(fontsize=7)
    ax.set_title("Fig. 6: demos, SEDS policy (3 Gaussians)")
    save_figure(fig, out / "fig6_scene.png")
    # Fig. 7: final policy (stable exploration, run 0) and median learning curves
    best = int(np.argmin(st.final_total()))
    plot_run_policy(p, p.policy.with_theta(st.thetas[best]), x0, st.final_x[best],
                    out / "fig7_final_policy.png", title="Fig. 7: final policy (best run)")
    fig, ax = plt.subplots(figsize=(5.5, 3.8))
    for c in ("goal", "length", "acceleration", "control", "total"):
        cur = st.curve(f"{c}/noiseless")
        ax.plot(np.arange(1, cur.shape[1] + 1) * 10, np.median(cur, 0), label=c,
                lw=2.2 if c == "total" else 1.2)
    ax.set_yscale("symlog", linthresh=1e-2)
    ax.set_xlabel("rollouts")
    ax.set_ylabel(f"median cost over {args.runs} runs")
    ax.legend(fontsize=7)
    save_figure(fig, out / "fig7_learning.png")
    # Fig. 8: with vs without stable exploration
    fig, ax = plt.subplots(figsize=(5.5, 3.8))
    curves = {}
    for name, style in (("stable", "-"), ("unconstrained", "--")):
        cur = results[name].curve("total/noiseless")
        curves[name] = np.median(cur, 0)
        ax.plot(np.arange(1, cur.shape[1] + 1) * 10, curves[name], style, lw=2,
                label=f"{name} exploration")
    ax.set_yscale("log")
    ax.set_xlabel("rollouts")
    ax.set_ylabel(f"median total cost ({args.runs} runs)")
    ax.legend()
    save_figure(fig, out / "fig8_stable_vs_unconstrained.png")
    # every sampled and updated policy of the stable runs keeps the SEDS conditions
    worst_eig, worst_b = -np.inf, 0.0
    for th in st.thetas:
        q = p.policy.with_theta(th)
        eig, resid = seds_conditions(q.A, q.b)
        worst_eig, worst_b = max(worst_eig, float(eig.max())), max(worst_b, float(resid.max()))
    summary = {"min_path_length": L, "runs": args.runs,
               "stable": st.summary(), "unconstrained": results["unconstrained"].summary(),
               "final_stable_policies": {"max_sym_eig": worst_eig, "max_b_residual": worst_b}}
    n = max(1, len(curves["stable"]) // 4)  # the first quarter of the updates
    summary["claims"] = {
        "stable_final_median_lower": bool(curves["stable"][-1] < curves["unconstrained"][-1]),
        "stable_falls_faster": bool(np.mean(curves["stable"][:n])
                                    < np.mean(curves["unconstrained"][:n])),
        "median_total_curve_stable": curves["stable"],
        "median_total_curve_unconstrained": curves["unconstrained"],
    }
    print(f"min path length {L:.4f}; final median total: stable {curves['stable'][-1]:.4g} "
          f"vs unconstrained {curves['unconstrained'][-1]:.4g}")
    print(f"summary: {write_json(out / 'summary.json', summary)}")


if __name__ == "__main__":
    main()
