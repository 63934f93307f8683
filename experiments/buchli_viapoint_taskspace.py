"""Buchli Sec. 5.1.2 (Figs 5-7): a task-space via point on the iiwa 14.

DMP references and gain schedules learned together with PI² (Buchli Table 1) on the
Drake plant (DmpSystem -> VariableGainPdController -> MultibodyPlant, 500 Hz). Writes
the learning curve with its components, the end-effector paths and gain schedules at
0/30/100 updates, the gain statistics per update and ``summary.json``.
"""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import _buchli  # noqa: E402
from _cli import CONFIGS  # noqa: E402

CONFIG = CONFIGS / "buchli_viapoint_taskspace.yaml"


def main(argv=None):
    args, out, res = _buchli.run_from_cli(
        __doc__, CONFIG, "runs/buchli_viapoint_taskspace", argv)
    title = "iiwa, task-space via point"
    _buchli.plot_learning_curve(res, out / "fig5_learning_curve.png", title)
    _buchli.plot_ee_paths(res, out / "fig6_ee_paths.png", title)
    _buchli.plot_joints_and_gains(res, out / "fig7_gain_schedules.png", title,
                                  [f"joint {i}" for i in range(1, 8)], show_joints=False)
    _buchli.plot_gain_phases(res, out / "gain_phases.png", title)
    dmp = res.problem.dmp
    K = res.gain_schedules()                       # (R, U+1, T, n)
    k_via = _buchli.via_term(res.problem.task).steps(dmp.dt, dmp.n_steps)[0]
    peak_t = dmp.times[:-1][K.argmax(axis=2)]      # (R, U+1, n)
    extra = {"gain_peaks": {
        "note": "time (s) of each joint's gain maximum, per snapshot, mean over runs (Buchli: "
                "'the peaks of most gains occur just before the end-effector passes through "
                "the intermediate goal'); via time 0.5 s",
        **{str(u): peak_t[:, u].mean(0).tolist() for u in sorted(res.snapshots)}},
        "gain_at_via_time_per_joint": {
        str(u): K[:, u, k_via - 1].mean(0).tolist() for u in sorted(res.snapshots)}}
    _buchli.write_and_print_summary(res, out, extra, args.runs)


if __name__ == "__main__":
    main()
