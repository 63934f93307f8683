"""Buchli Sec. 5.2.2 (Figs 11-12): the iiwa pushes open a door with static friction.

Drake plant: DmpSystem -> VariableGainPdController -> MultibodyPlant holding the iiwa
and ``models/door.sdf`` (a 10 kg panel on a vertical hinge with a regularized Coulomb
friction torque system), contact between the arm and the panel. Cost: terminal
``10^4 max(0, 0.3 - psi_N)`` plus the gain cost sum over the 7 joints of K_P / N per
step. PI² (Buchli Table 1) learns trajectories and gains together, minimum gain 5,
variances x 0.99^n, 5 new + 5 elite rollouts per update.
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
from dsrl_drake.learning.costs import DoorOpeningCost, Task  # noqa: E402
from dsrl_drake.learning.dmp import DmpProblem  # noqa: E402
from dsrl_drake.runs.protocols import write_json  # noqa: E402
from dsrl_drake.scenarios.switch_door import DoorEnvironment  # noqa: E402

CONFIG = CONFIGS / "buchli_door.yaml"


DoorExperimentConfig = environment_config("DoorExperimentConfig", "door", n_updates=100,
                                          snapshots=[0, 6, 100], module=__name__)


def load(path) -> DoorExperimentConfig:
    return load_config(DoorExperimentConfig, path)


def build(cfg: DoorExperimentConfig) -> DmpProblem:
    return environment_build(cfg, "door", DoorEnvironment)


def door_term(task: Task) -> DoorOpeningCost:
    return first_term(task, DoorOpeningCost)


def run(cfg: DoorExperimentConfig, n_runs: int, seed: int, n_updates: int | None = None,
        progress=None) -> dict:
    U = cfg.n_updates if n_updates is None else int(n_updates)
    problem = build(cfg)
    seeds, histories, th, t0 = train_runs(problem, n_runs, seed, U, progress)  # th (R, U+1, P)
    R = len(seeds)
    # noiseless costs of every update's theta: from the history (the learner's own
    # noiseless rollout of the theta before update u), plus a final evaluation
    hist = {k[: -len("/noiseless")]: np.array([[r[k] for r in h] for h in histories])
            for k in histories[0][0] if k.endswith("/noiseless")}
    snaps = sorted({min(max(int(s), 0), U) for s in cfg.snapshots} | {U})
    tb = problem.backend.run(th[:, snaps].reshape(-1, th.shape[-1]))
    c = problem.task.cost(tb).totals()
    psi = tb.extras["door"][:, 0, -1, 0].reshape(R, len(snaps))
    cs = {k: v.reshape(R, len(snaps)) for k, v in c.items()}
    cs["total"] = sum(cs.values())
    curves = {k: np.concatenate([hist[k], cs[k][:, -1:]], axis=1) for k in cs if k in hist}
    return dict(cfg=cfg, problem=problem, seeds=seeds, histories=histories, thetas=th,
                curves=curves, snaps=snaps, snap_costs=cs, psi_N=psi,
                                          snapshots={u: _take(tb, np.arange(R) * len(snaps) + i)
                           for i, u in enumerate(snaps)},
                wall_time=time.perf_counter() - t0)


def summary(res: dict) -> dict:
    dmp = res["problem"].dmp
    th, U = res["thetas"], res["thetas"].shape[1] - 1
    K = dmp.gains(th[:, :, None, :], dmp.phases[:-1])            # (R, U+1, T, n)
    gs = K.sum(-1).mean(-1)
    snaps = res["snaps"]
    psi = res["psi_N"]
    out = {
        "name": res["cfg"].name, "n_runs": len(res["seeds"]), "seeds": res["seeds"],
        "n_updates": U, "wall_time_s": res["wall_time"], "config": to_dict(res["cfg"]),
        "n_params": dmp.n_params,
        "psi_N": {str(u): _stats(psi[:, i]) for i, u in enumerate(snaps)},
        "opened_fully_after_learning": (psi[:, -1] >= 0.3 - 1e-9).tolist(),
        "costs": {k: {str(u): _stats(v[:, i]) for i, u in enumerate(snaps)}
                  for k, v in res["snap_costs"].items()},
        "gain_sum": {"initial": _stats(gs[:, 0]), "max": _stats(gs.max(1)),
                     "update_of_max": gs.argmax(1).tolist(), "final": _stats(gs[:, -1]),
                     "final_over_initial": (gs[:, -1] / gs[:, 0]).tolist()},
        "curves_per_run": {k: v.tolist() for k, v in res["curves"].items()}
        | {"gain_sum": gs.tolist()},
        "n_failed_rollouts": int(sum(r.get("n_backend_failed", 0)
                                     for h in res["histories"] for r in h)),
    }
    return jsonable(out)


def plots(res: dict, out: Path) -> None:
    import matplotlib.pyplot as plt

    from dsrl_drake.viz.plots import save_figure

    cur = res["curves"]
    fig, ax = plt.subplots(figsize=(6.5, 3.8))
    for k, st in (("total", dict(color="k", lw=2)), ("gain", dict(color="tab:blue")),
                  ("door", dict(color="tab:red", ls="--"))):
        if k in cur:
            ax.plot(np.arange(cur[k].shape[1]), np.maximum(cur[k].mean(0), 1e-3), label=k, **st)
    ax.set_yscale("log")
    ax.set_xlabel("update")
    ax.set_ylabel("noiseless cost")
    ax.legend()
    ax.set_title(f"iiwa door (mean of {len(res['seeds'])} runs)")
    save_figure(fig, out / "fig11_learning_curve.png")


def main(argv=None):
    ap = parser(__doc__, runs=1, updates=None, out="runs/buchli_door")
    ap.add_argument("--config", default=str(CONFIG), help="experiment config (YAML)")
    ap.add_argument("--no-plots", action="store_true")
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    cfg = load(args.config)
    res = run(cfg, args.runs, args.seed, args.updates, progress=Progress(cfg.name))
    np.savez(out / "results.npz", thetas=res["thetas"], psi_N=res["psi_N"])
    (out / "history.json").write_text(json.dumps(jsonable(res["histories"]), indent=1))
    if not args.no_plots:
        plots(res, out)
    s = summary(res)
    print(f"summary: {write_json(out / 'summary.json', s)}")
    U = s["n_updates"]
    ps, ct, gs = s["psi_N"], s["costs"]["total"], s["gain_sum"]
    print(f"psi_N {ps['0']['mean']:.3f} -> {ps[str(U)]['mean']:.3f} rad; total cost "
          f"{ct['0']['mean']:.4g} -> {ct[str(U)]['mean']:.4g}; gain sum "
          f"{gs['initial']['mean']:.3g} -> max {gs['max']['mean']:.3g} -> "
          f"{gs['final']['mean']:.3g}; wall {s['wall_time_s']:.0f} s")
    return s


if __name__ == "__main__":
    main()
