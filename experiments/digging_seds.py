"""Issue 14 item 5: can a SEDS-stable policy learn the digging scoop? (Rey Sec. 4.2 + 6)

The digging policy of Rey Sec. 6 is an EM-fitted GMR whose field does not contract,
which is why its velocity exploration is held at 1 % (``fig16_17_digging.yaml``). A
SEDS fit of the same demonstrations (position inputs; the pitch rate omega and the
stiffness regressed on its Gaussians, ``fit_seds_demos(n_in=2, extra_names=["omega"],
default_stiffness=s0)``) keeps its position field stable for any exploration
(``StableNoise``; the pitch rate and the stiffness get plain noise). Before spending ~2 h
of digging rollouts on it, this script checks, with no simulation, whether such a field
can dig at all:

- the distance of each demonstration to the goal over time: SEDS's Lyapunov function is
  ``|x - x*|^2`` (Rey Eq. (19)-(20)), so every SEDS trajectory moves monotonically closer
  to the goal; a demonstration that first moves away cannot be reproduced;
- a reference rollout of the SEDS and of the EM policy from the demonstrations' mean
  start (Euler, the scene's 5 ms step, 15 s): how deep it goes (the teacher drives the
  blade to the box floor) and where it ends;
- the velocity and omega errors of both fits on the demonstrations.

Writes ``summary.json`` and ``digging_seds.png`` into ``--out`` (default
``results/digging_seds``)::

    python experiments/digging_seds.py
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from dsrl_drake.core.io import write_json
from dsrl_drake.demos import load_demonstrations
from dsrl_drake.policies import GmrPolicy
from dsrl_drake.policies.gmr import rollout
from dsrl_drake.policies.seds import check_seds_conditions, fit_seds_demos
from dsrl_drake.resources import resource_path

ROOT = Path(__file__).resolve().parent.parent


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(ROOT / "results" / "digging_seds"),
                    help="output folder (default: results/digging_seds)")
    ap.add_argument("--components", type=int, default=4, help="N_G (default: 4, Rey Sec. 6)")
    ap.add_argument("--s0", type=float, default=150.0, help="uniform stiffness (default: 150)")
    ap.add_argument("--seed", type=int, default=1, help="fit seed (default: 1, the study's)")
    ap.add_argument("--max-iter", type=int, default=2000,
                    help="SEDS optimizer iterations (default: 2000)")
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    demos = load_demonstrations(resource_path("data", "digging", "demos.npz"))
    kw = dict(n_in=2, extra_names=["omega"], default_stiffness=args.s0)
    t0 = time.perf_counter()
    seds = fit_seds_demos(demos, args.components, seed=args.seed, max_iter=args.max_iter, **kw)
    t_seds = time.perf_counter() - t0
    em = GmrPolicy.fit(demos, args.components, seed=args.seed, **kw)
    vel = seds.block_slices["velocity"]
    stable = bool(check_seds_conditions(seds.A[:, vel, :], seds.b[:, vel]))
    r = np.linalg.norm(demos.positions[..., :2], axis=-1)            # goal-centred demos
    rise = r.max(axis=1) - r[:, 0]
    x = demos.positions[..., :2].reshape(-1, 2)
    v = demos.velocities[..., :2].reshape(-1, 2)
    om = demos.velocities[..., 2].reshape(-1)
    dt, n = 0.005, 3000
    x0 = demos.positions[:, 0, :].mean(axis=0)
    res = {"n_demos": int(demos.n_demos), "components": args.components, "s0": args.s0,
           "seds_fit_s": t_seds, "seds_conditions_hold": stable,
           "demo_distance_to_goal": {"start_m": r[:, 0].tolist(), "max_m": r.max(1).tolist(),
                                     "rise_m": rise.tolist()},
           "demo_lowest_x2_m": demos.positions[..., 1].min(axis=1).tolist(), "fits": {}}
    paths = {}
    for name, pol in (("seds", seds), ("em", em)):
        y = pol(x)
        path = rollout(pol, x0, dt, n)
        paths[name] = path
        res["fits"][name] = {
            "velocity_rmse_m_s": float(np.sqrt(np.mean((y[:, :2] - v) ** 2))),
            "omega_rmse_rad_s": float(np.sqrt(np.mean((y[:, 2] - om) ** 2))),
            "rollout_lowest_x2_m": float(path[:, 1].min()),
            "rollout_end_distance_m": float(np.linalg.norm(path[-1, :2])),
            "rollout_end_phi_rad": float(path[-1, 2])}
    from dsrl_drake.scenarios.digging import DEFAULT_CONFIG_PATH, load_beds, load_digging_config

    cfg = load_digging_config(DEFAULT_CONFIG_PATH)
    surface = float(load_beds(cfg.beds, cfg)[0].surface) - float(cfg.episode.goal[1])
    res["bed_surface_minus_goal_x2_m"] = surface
    low = res["fits"]["seds"]["rollout_lowest_x2_m"]
    res["seds_rollout_reaches_the_gravel"] = bool(low < surface)
    res["verdict"] = (
        f"every demonstration first moves away from the goal (by {1e3 * rise.min():.0f}-"
        f"{1e3 * rise.max():.0f} mm), which no field with SEDS's Lyapunov function "
        f"|x - x*|^2 can reproduce; this fit's rollout goes down to x2 - goal = "
        f"{low:.3f} m, the bed surface is at {surface:.3f} m (demonstrations down to "
        f"{min(res['demo_lowest_x2_m']):.3f} m, the EM rollout "
        f"{res['fits']['em']['rollout_lowest_x2_m']:.3f} m): this SEDS fit "
        f"{'reaches' if low < surface else 'does not reach'} the gravel (one fit: "
        f"N_G = {args.components}, MSE objective, seed {args.seed})")
    write_json(out / "summary.json", res)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7.5, 4.0))
    for i, d in enumerate(demos.positions):
        ax.plot(d[:, 0], d[:, 1], color="0.7", lw=1, label="demonstrations" if i == 0 else None)
    for name, colour in (("seds", "C0"), ("em", "C1")):
        p = paths[name]
        ax.plot(p[:, 0], p[:, 1], color=colour, lw=2,
                label=f"{name.upper()} field, rollout from the mean start (15 s)")
    ax.axhline(surface, color="0.4", ls="--", lw=1, label="bed surface (bed 0, mean)")
    ax.plot(0, 0, "o", color="C2", label="goal")
    ax.set(xlabel="x1 - goal (m)", ylabel="x2 - goal (m)", aspect="equal",
           title="Digging demonstrations: EM-GMR vs SEDS reference rollouts")
    ax.legend(fontsize=7, loc="lower left")
    fig.tight_layout()
    fig.savefig(out / "digging_seds.png", dpi=110)
    plt.close(fig)
    print(res["verdict"])
    return res


if __name__ == "__main__":
    main()
