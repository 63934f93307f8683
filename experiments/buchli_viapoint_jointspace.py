"""Buchli Sec. 5.1.1 (Figs 3-4): joint-space via points on the 3-DOF Phantom-shaped arm.

DMP references and gain schedules learned together with PI² (Buchli Table 1) on the
Drake plant (DmpSystem -> VariableGainPdController -> MultibodyPlant, 500 Hz). Writes
the learning curve with its components, the joint trajectories and gain schedules at
0/30/100 updates, the gain statistics per update and ``summary.json``.
"""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import _buchli  # noqa: E402
from _cli import CONFIGS  # noqa: E402

CONFIG = CONFIGS / "buchli_viapoint_jointspace.yaml"


def main(argv=None):
    args, out, res = _buchli.run_from_cli(
        __doc__, CONFIG, "runs/buchli_viapoint_jointspace", argv)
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
    _buchli.write_and_print_summary(res, out, extra, args.runs)


if __name__ == "__main__":
    main()
