"""Buchli Sec. 5.2.1 (Figs 9-10): the 3-DOF Phantom-shaped arm flips a light switch.

Drake plant: DmpSystem -> VariableGainPdController -> MultibodyPlant holding the arm
and ``models/light_switch.sdf`` (lever on a revolute joint, a double-well detent torque
system, point contact with the arm's tip). Cost: Boolean terminal cost 0 if the switch
was flipped else 500, plus the gain cost sum_i K_P^i / N per step. PI² (Buchli Table 1)
learns the gain schedules only (trajectory noise 0), minimum gains = initial gains,
gain-noise variance (1e-4 x unit scale^2) x 0.98^n, 4 new + 4 elite rollouts.
Writes the learning curve, the gain schedules at the snapshots, ``summary.json``.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import numpy as np  # noqa: E402
from _buchli import (  # noqa: E402
    _stats,
    _take,
    environment_build,
    environment_config,
    first_term,
    load_config,
    train_runs,
)
from _cli import CONFIGS, Progress, parser  # noqa: E402

from dsrl_drake.core.config import to_dict  # noqa: E402
from dsrl_drake.core.io import jsonable  # noqa: E402
from dsrl_drake.learning.costs import SwitchFlippedCost, Task  # noqa: E402
from dsrl_drake.learning.dmp import DmpProblem  # noqa: E402
from dsrl_drake.runs.protocols import write_json  # noqa: E402
from dsrl_drake.scenarios.switch_door import LightSwitchEnvironment  # noqa: E402

CONFIG = CONFIGS / "buchli_switch.yaml"


SwitchExperimentConfig = environment_config("SwitchExperimentConfig", "switch", n_updates=50,
                                            snapshots=[0, 4, 30], module=__name__)


def load(path) -> SwitchExperimentConfig:
    return load_config(SwitchExperimentConfig, path)


def build(cfg: SwitchExperimentConfig) -> DmpProblem:
    return environment_build(cfg, "switch", LightSwitchEnvironment)


def switch_term(task: Task) -> SwitchFlippedCost:
    return first_term(task, SwitchFlippedCost)


def run(cfg: SwitchExperimentConfig, n_runs: int, seed: int, n_updates: int | None = None,
        progress=None) -> dict:
    U = cfg.n_updates if n_updates is None else int(n_updates)
    problem = build(cfg)
    seeds, histories, th, t0 = train_runs(problem, n_runs, seed, U, progress)  # th (R, U+1, P)
    # noiseless evaluation of every update's theta (cheap: ~0.15 s per rollout)
    tb = problem.backend.run(th.reshape(-1, th.shape[-1]))
    c = problem.task.cost(tb).totals()
    term = switch_term(problem.task)
    R = len(seeds)
    curves = {k: v.reshape(R, U + 1) for k, v in c.items()}
    curves["total"] = sum(curves.values())
    flipped = term.flipped(tb)[:, 0].reshape(R, U + 1)
    psi_N = tb.extras["switch"][:, 0, -1, 0].reshape(R, U + 1)
    snaps = sorted({min(max(int(s), 0), U) for s in cfg.snapshots} | {U})
    rows = {u: np.arange(R) * (U + 1) + u for u in snaps}
    return dict(cfg=cfg, problem=problem, seeds=seeds, histories=histories, thetas=th,
                curves=curves, flipped=flipped, psi_N=psi_N, snaps=snaps,
                                            snapshots={u: _take(tb, r) for u, r in rows.items()},
                wall_time=time.perf_counter() - t0)


def summary(res: dict) -> dict:
    dmp = res["problem"].dmp
    th, U = res["thetas"], res["thetas"].shape[1] - 1
    K = dmp.gains(th[:, :, None, :], dmp.phases[:-1])            # (R, U+1, T, n)
    gs = K.sum(-1).mean(-1)                                      # (R, U+1) = gain cost
    fl, cur = res["flipped"], res["curves"]
    first = [int(np.argmax(f)) if f.any() else None for f in fl]
    out = {
        "name": res["cfg"].name, "n_runs": len(res["seeds"]), "seeds": res["seeds"],
        "n_updates": U, "wall_time_s": res["wall_time"], "config": to_dict(res["cfg"]),
        "n_params": dmp.n_params, "xi": res["problem"].backend.handle.xi.tolist(),
        "gain_std_initial": float(np.sqrt(res["problem"].variances[dmp.gain_slice][0])),
        "flipped_at_initial_gains": fl[:, 0].tolist(),
        "flipped_after_learning": fl[:, -1].tolist(),
        "psi_N_initial": res["psi_N"][:, 0].tolist(),
        "psi_N_final": res["psi_N"][:, -1].tolist(),
        "first_update_flipped": first,
        "fraction_of_updates_flipped": fl.mean(1).tolist(),
        "costs": {k: {str(u): _stats(v[:, u]) for u in res["snaps"]} for k, v in cur.items()},
        "gain_sum": {"initial": _stats(gs[:, 0]), "max": _stats(gs.max(1)),
                     "update_of_max": gs.argmax(1).tolist(), "final": _stats(gs[:, -1])},
        "peak_gain_per_joint": {str(u): K[:, u].max(1).mean(0).tolist() for u in res["snaps"]},
        "time_of_peak_SR_gain_s": {str(u): (dmp.times[:-1][K[:, u, :, 0].argmax(-1)]).tolist()
                                   for u in res["snaps"]},
        "curves_per_run": {"total": cur["total"].tolist(), "gain_sum": gs.tolist(),
                           "flipped": fl.astype(int).tolist()},
        "n_failed_rollouts": int(sum(r.get("n_backend_failed", 0)
                                     for h in res["histories"] for r in h)),
    }
    return jsonable(out)


def plots(res: dict, out: Path) -> None:
    import matplotlib.pyplot as plt

    from dsrl_drake.viz.plots import save_figure

    cur = res["curves"]
    u = np.arange(res["thetas"].shape[1])
    fig, ax = plt.subplots(figsize=(6.5, 3.8))
    for k, st in (("total", dict(color="k", lw=2)), ("gain", dict(color="tab:blue")),
                  ("switch", dict(color="tab:red", ls="--"))):
        if k in cur:
            ax.plot(u, cur[k].mean(0), label=k, **st)
    ax.set_yscale("log")
    ax.set_xlabel("update")
    ax.set_ylabel("noiseless cost")
    ax.legend()
    ax.set_title(f"Phantom light switch (mean of {len(res['seeds'])} runs)")
    save_figure(fig, out / "fig9_learning_curve.png")
    dmp = res["problem"].dmp
    fig, axes = plt.subplots(1, 3, figsize=(11, 3.3))
    for i, s in enumerate(res["snaps"]):
        K = dmp.gains(res["thetas"][0, s], dmp.phases[:-1])
        for j, name in enumerate(("SR", "SFE", "EB")):
            axes[j].plot(dmp.times[:-1], K[:, j], label=f"{s} updates", lw=1 + 0.4 * i)
            axes[j].set_title(name)
            axes[j].set_xlabel("t [s]")
    axes[0].set_ylabel("K_P [Nm/rad]")
    axes[0].legend(fontsize=8)
    save_figure(fig, out / "fig10_gain_schedules.png")


def main(argv=None):
    ap = parser(__doc__, runs=1, updates=None, out="runs/buchli_switch")
    ap.add_argument("--config", default=str(CONFIG), help="experiment config (YAML)")
    ap.add_argument("--no-plots", action="store_true")
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    cfg = load(args.config)
    res = run(cfg, args.runs, args.seed, args.updates, progress=Progress(cfg.name))
    np.savez(out / "results.npz", thetas=res["thetas"], psi_N=res["psi_N"],
             flipped=res["flipped"])
    (out / "history.json").write_text(json.dumps(jsonable(res["histories"]), indent=1))
    if not args.no_plots:
        plots(res, out)
    s = summary(res)
    print(f"summary: {write_json(out / 'summary.json', s)}")
    c = s["costs"]["total"]
    U = s["n_updates"]
    print(f"flipped at initial gains {s['flipped_at_initial_gains']}, after {U} updates "
          f"{s['flipped_after_learning']} (first at update {s['first_update_flipped']}); "
          f"total cost {c['0']['mean']:.4g} -> {c[str(U)]['mean']:.4g}; gain sum "
          f"{s['gain_sum']['initial']['mean']:.3g} -> max {s['gain_sum']['max']['mean']:.3g}"
          f" -> {s['gain_sum']['final']['mean']:.3g}; wall {s['wall_time_s']:.0f} s")
    return s


if __name__ == "__main__":
    main()
