"""Buchli Sec. 5.1.1 (Figs 3-4): joint-space via points on the 3-DOF Phantom-shaped arm.

DMP references and gain schedules learned together with PI² (Buchli Table 1) on the
Drake plant (DmpSystem -> VariableGainPdController -> MultibodyPlant, 500 Hz). Writes
the learning curve with its components, the joint trajectories and gain schedules at
0/30/100 updates, the gain statistics per update and ``summary.json``.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import _buchli  # noqa: E402
from _cli import CONFIGS, Progress, parser  # noqa: E402

from dsrl_drake.protocols import write_json  # noqa: E402

CONFIG = CONFIGS / "buchli_viapoint_jointspace.yaml"


def main(argv=None):
    ap = parser(__doc__, runs=3, updates=None, out="runs/buchli_viapoint_jointspace")
    ap.add_argument("--config", default=str(CONFIG), help="experiment config (YAML)")
    args = ap.parse_args(argv)
    out = Path(args.out)
    cfg = _buchli.load(args.config)
    res = _buchli.run(cfg, args.runs, args.seed, args.updates, progress=Progress(cfg.name))
    _buchli.save(res, out)
    title = "Phantom, joint-space via points"
    _buchli.plot_learning_curve(res, out / "fig3_learning_curve.png", title)
    _buchli.plot_joints_and_gains(res, out / "fig4_joints_and_gains.png", title,
                                  ["SR", "SFE", "EB"])
    _buchli.plot_gain_phases(res, out / "gain_phases.png", title)
    dmp = res.problem.dmp
    K = res.gain_schedules()                       # (R, U+1, T, n)
    late = dmp.times[:-1] > 1.6
    extra = {"gains_after_1.6s": {
        "note": "mean K_P over t > 1.6 s (after the last via point, Buchli: 'all gains drop "
                "to their pre-specified minimum values'), per joint, mean over runs",
        "k_min": dmp.k_min.tolist(),
        **{str(u): K[:, u][:, late].mean(axis=(0, 1)).tolist() for u in sorted(res.snapshots)}}}
    s = _buchli.summary(res, extra)
    print(f"summary: {write_json(out / 'summary.json', s)}")
    tp = s["two_phases"]
    c = s["costs"]["total"]
    U = s["n_updates"]
    print(f"total cost {c['0']['mean']:.4g} -> {c[str(U)]['mean']:.4g} (mean of {args.runs}); "
          f"gain sum {tp['gain_sum']['initial']['mean']:.3g} -> max "
          f"{tp['gain_sum']['max']['mean']:.3g} -> {tp['gain_sum']['final']['mean']:.3g}; "
          f"via-time gains {tp['via_gain']['initial']['mean']:.3g} -> max "
          f"{tp['via_gain']['max']['mean']:.3g} (updates {tp['via_gain']['update_of_max']}) -> "
          f"{tp['via_gain']['final']['mean']:.3g}; wall {res.wall_time:.0f} s")


if __name__ == "__main__":
    main()
