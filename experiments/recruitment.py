"""Gaussian recruitment (issue 15 item 4): PI^BB with and without recruiting Gaussians.

Task (``configs/recruitment.yaml``): the N-shape of Rey Fig. 2 with one via point
38 mm above the demonstrations, which the 4 demonstrated Gaussians cannot bend the
reference to. Both arms run the same rollouts (``n_updates`` x ``n_rollouts`` plus
one noiseless evaluation per update), from the same seeds (so they are identical
until the first recruitment).

Per update of the recruiting arm, the criterion of
:func:`dsrl_drake.policies.recruit.push_coverage` is evaluated on that update's own
rollouts (no extra rollouts): the weights ``P_r`` are recovered exactly from the
update itself (``dtheta = sum_r P_r eps_r``, solved by least squares; ``N_r < P``, so
the eps rows are independent). When the uncovered share of the push exceeds
``threshold`` for ``patience`` consecutive updates, a Gaussian is recruited at
:func:`~dsrl_drake.policies.recruit.propose_center` (at most ``max_recruits``, none
after ``last_update``) and learning continues:

- theta: the old theta with the new kernel's parameters appended
  (:func:`~dsrl_drake.policies.recruit.recruit`, Rey Eq. (44)-(45) layout);
- exploration: the old per-parameter variances unchanged, the new kernel's from
  :func:`~dsrl_drake.learning.exploration.homogeneous_variances` of the recruited
  policy (relative mode: ``mu_v`` times the current speed at the new centre);
- learner: ``Pi2Learner.extended`` (theta and theta0 extended, the reused elites
  dropped, an adapted covariance extended); the update counter continues, so the
  annealing (Rey Alg. 1 line 11) and the seed streams ``(u, r)`` go on as in the
  baseline arm;
- backend: rebuilt by ``runs.build_problem`` for the recruited policy.

Results: ``<out>/seeds/<arm>_<seed>.json`` (atomic, one per run: a rerun skips the
finished ones), ``summary.json`` (median [IQR] final cost per arm, Mann-Whitney U,
the recruitments) and ``recruitment.png`` (learning curves, one field before/after).

    nice -n 10 .venv/bin/python experiments/recruitment.py --out results/recruitment
"""

from __future__ import annotations

import copy
import dataclasses
import hashlib
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _cli import CONFIGS, parser  # noqa: E402

from dsrl_drake.core.config import load_yaml  # noqa: E402
from dsrl_drake.core.io import write_json  # noqa: E402
from dsrl_drake.learning.exploration import DiagonalNoise, homogeneous_variances  # noqa: E402
from dsrl_drake.learning.pi2 import (  # noqa: E402
    GmrControlModel,
    RolloutResult,
    policy_basis_activation,
)
from dsrl_drake.policies.recruit import (  # noqa: E402
    propose_center,
    push_coverage,
    recruit,
)
from dsrl_drake.rollouts.numpy_backend import use_batch_kernel  # noqa: E402
from dsrl_drake.runs import build_problem, load_config, train  # noqa: E402

ARMS = ("baseline", "recruit")
COMPONENTS = ("via", "goal", "acceleration", "control", "total")


# ------------------------------------------------------------------ the setup
def load_setup(path: Path = CONFIGS / "recruitment.yaml", n_updates: int | None = None):
    """``(run config dict, recruitment options)`` of the experiment's YAML."""
    data = load_yaml(path)
    rec = dict(data.pop("recruitment"))
    if n_updates is not None:
        data["n_updates"] = int(n_updates)
    return data, rec


class _Recorder:
    """A backend wrapper that keeps the last batch (the criterion reads its states)."""

    def __init__(self, inner):
        self.inner = inner
        self.n_params = inner.n_params
        self.last = None

    def run(self, thetas, seeds=None, situations=None):
        self.last = (self.inner.run(thetas, seeds) if situations is None
                     else self.inner.run(thetas, seeds, situations))
        return self.last

    @property
    def last_stats(self):
        return getattr(self.inner, "last_stats", None)

    def close(self):
        self.inner.close()


def make_problem(cfg, policy=None, demos=None):
    """``runs.build_problem`` with the fused numpy kernel and a recording backend."""
    p = build_problem(cfg, policy=policy, demos=demos)
    use_batch_kernel(p.backend, "auto")
    return dataclasses.replace(p, backend=_Recorder(p.backend))


def extended_sampler(old_sampler, new_policy, spec):
    """Old variances kept; the appended kernel's from the homogeneous rule (Rey Eq. (14)-(18))."""
    if not isinstance(old_sampler, DiagonalNoise):
        raise TypeError("recruitment extends diagonal (homogeneous) exploration only, got "
                        f"{type(old_sampler).__name__}")
    hv = homogeneous_variances(new_policy, spec.mu_v, mode=spec.mode, floor=spec.floor,
                               block_scales=spec.block_scales)
    return old_sampler.extended(hv[old_sampler.n_params:])


def extended_learner(problem, learner, new_policy):
    """A learner of ``new_policy`` continuing ``learner`` (:meth:`Pi2Learner.extended`)."""
    return learner.extended(new_policy.theta[learner.n_params:], problem.sampler,
                            control_matrix=GmrControlModel(new_policy),
                            basis_activation=policy_basis_activation(new_policy))


def update_weights(eps: np.ndarray, dtheta: np.ndarray) -> np.ndarray:
    """The weights ``P_r`` of an update from ``dtheta = eps^T P`` (least squares, exact)."""
    w, *_ = np.linalg.lstsq(eps.T, dtheta, rcond=None)
    return np.clip(w, 0.0, None)


# -------------------------------------------------------------------- one run
def _stalled(history: list[dict], rec: dict) -> bool:
    """The noiseless total cost fell by less than ``stall`` (relative) over ``patience`` updates."""
    n = rec["patience"]
    if len(history) <= n:
        return False
    now, then = history[-1]["total/noiseless"], history[-1 - n]["total/noiseless"]
    return bool(now > (1.0 - rec["stall"]) * then)


def run_one(data: dict, rec: dict, seed: int, arm: str) -> dict:
    """One run of one arm; returns the JSON record (curves, final costs, recruitments)."""
    cfg = load_config(copy.deepcopy(data), base=CONFIGS)
    p = make_problem(cfg)
    base_policy, demos, sampler = p.policy, p.demos, p.sampler
    lr = p.make_learner(seed)
    events, shares, streak = [], [], 0
    t0 = time.perf_counter()
    for u in range(cfg.n_updates):
        thetas, eps = lr.ask()
        before = lr.theta
        train(p, [lr], u + 1)
        if arm != "recruit":
            continue
        w = update_weights(eps, lr.theta - before)
        if w.sum() <= 0:
            shares.append(0.0)
            continue
        states = p.backend.last.policy_states[: thetas.shape[0]]
        cur = base_policy.with_theta(lr.theta)
        share = push_coverage(cur, states, w, covered=rec["covered"])["uncovered_share"]
        shares.append(share)
        streak = streak + 1 if share > rec["threshold"] else 0
        if (streak >= rec["patience"] and len(events) < rec["max_recruits"]
                and u + 1 <= rec["last_update"] and _stalled(lr.history, rec)):
            c = propose_center(cur, states, w, covered=rec["covered"])
            new, info = recruit(cur, c, prior=rec["prior"], rel_tol=rec["rel_tol"])
            sampler = extended_sampler(sampler, new, cfg.exploration)
            p.backend.close()
            p = dataclasses.replace(make_problem(cfg, policy=new, demos=demos), sampler=sampler)
            lr = extended_learner(p, lr, new)
            base_policy = new
            events.append({"after_update": u, "theta_before": cur.theta.tolist(),
                           "center": list(info.center), "info": info.to_dict()})
            streak = 0
    final = final_costs(p, lr)
    p.backend.close()
    hist = lr.history
    return {
        "seed": seed, "arm": arm, "n_updates": cfg.n_updates,
        "n_rollouts": int(sum(r["n_rollouts"] for r in hist)),
        "wall_s": time.perf_counter() - t0,
        "curve": {c: [r[f"{c}/noiseless"] for r in hist] + [float(final[c][0])]
                  for c in COMPONENTS},
        "final": {c: float(final[c][0]) for c in COMPONENTS},
        "uncovered_share": shares, "recruitments": events, "theta": lr.theta.tolist(),
    }


def final_costs(problem, learner) -> dict[str, np.ndarray]:
    """The noiseless costs of the learner's final theta, as its records count them."""
    tb = problem.backend.run(learner.theta[None])
    c = problem.task.cost(tb)
    res = RolloutResult(costs=c.per_step, terminal=c.terminal, states=tb.policy_states)
    return learner.noiseless_costs(res)


def setup_hash(data: dict, rec: dict) -> str:
    return hashlib.sha256(json.dumps([data, rec], sort_keys=True).encode()).hexdigest()[:16]


def run_all(data: dict, rec: dict, seeds, out: Path, progress=print) -> dict:
    """Every (arm, seed) not yet in ``out/seeds`` (same setup hash), then the summary."""
    h = setup_hash(data, rec)
    runs = {arm: [] for arm in ARMS}
    for seed in seeds:
        for arm in ARMS:
            f = out / "seeds" / f"{arm}_{seed:02d}.json"
            r = json.loads(f.read_text()) if f.is_file() else None
            if r is None or r.get("setup") != h:
                r = run_one(data, rec, seed, arm)
                r["setup"] = h
                write_json(f, r, parents=True)
                progress(f"{arm} seed {seed}: total {r['final']['total']:.4g}, via "
                         f"{r['final']['via']:.4g}, {len(r['recruitments'])} recruited, "
                         f"{r['wall_s']:.1f} s")
            runs[arm].append(r)
    return summarize(runs, data, rec, h)


def _stats(v) -> dict:
    v = np.asarray(v, float)
    q1, med, q3 = np.percentile(v, [25, 50, 75])
    return {"median": float(med), "q1": float(q1), "q3": float(q3), "n": int(v.size)}


def summarize(runs: dict, data: dict, rec: dict, h: str) -> dict:
    from scipy.stats import mannwhitneyu, wilcoxon

    out = {"task": "N-shape (LASA, mm), via point (-40, 40) mm, 38 mm above the demos",
           "setup": h, "recruitment_options": rec, "n_updates": data["n_updates"],
           "n_rollouts_per_update": data["pi2"]["n_rollouts"],
           "budget": "same rollouts in both arms: n_updates x n_rollouts + 1 noiseless "
                     "evaluation per update; the criterion uses the update's own rollouts",
           "arms": {}, "tests": {}}
    for arm, rs in runs.items():
        out["arms"][arm] = {c: _stats([r["final"][c] for r in rs]) for c in COMPONENTS}
        out["arms"][arm]["n_rollouts"] = sorted({r["n_rollouts"] for r in rs})
        out["arms"][arm]["n_recruited"] = [len(r["recruitments"]) for r in rs]
        out["arms"][arm]["wall_s_total"] = float(sum(r["wall_s"] for r in rs))
    for c in ("total", "via"):
        a = [r["final"][c] for r in runs["recruit"]]
        b = [r["final"][c] for r in runs["baseline"]]
        mw = mannwhitneyu(a, b, alternative="two-sided")
        d = np.subtract(a, b)
        wx = wilcoxon(a, b) if np.any(d != 0) else None
        out["tests"][c] = {
            "mann_whitney_U": float(mw.statistic), "p_two_sided": float(mw.pvalue),
            "wilcoxon_paired_p": None if wx is None else float(wx.pvalue),
            "recruit_better_in": int(np.sum(d < 0)), "n": int(d.size)}
    ev = [e["info"] for r in runs["recruit"] for e in r["recruitments"]]
    if ev:
        out["recruitments"] = {
            "count": len(ev),
            "after_update": _stats([e["after_update"] for r in runs["recruit"]
                                    for e in r["recruitments"]]),
            "prior": _stats([e["prior"] for e in ev]),
            "prior_limited_by_bound": int(sum(e["limited"] for e in ev)),
            "h_center": _stats([e["h_center"] for e in ev]),
            "bound_relative_velocity": _stats([e["bound_relative"]["velocity"] for e in ev]),
            "bound_holds": bool(all(e["bound"][b] <= e["tol"][b] for e in ev
                                    for b in e["tol"])),
        }
    return out


# ------------------------------------------------------------------- figure
def plot(runs_dir: Path, data: dict, rec: dict, path: Path, example_seed: int = 0) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from dsrl_drake.policies.gmr import rollout
    from dsrl_drake.viz.plots import draw_task, gaussian_ellipses, save_figure, streamlines

    cfg = load_config(copy.deepcopy(data), base=CONFIGS)
    p = build_problem(cfg)
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.4))
    ax = axes[0]
    for arm, col in zip(ARMS, ("C0", "C3")):
        rs = [json.loads(f.read_text()) for f in sorted(runs_dir.glob(f"{arm}_*.json"))]
        cur = np.array([r["curve"]["total"] for r in rs])
        x = np.arange(cur.shape[1])
        q1, med, q3 = np.percentile(cur, [25, 50, 75], axis=0)
        ax.plot(x, med, color=col, label=f"{arm} (median, n={len(rs)})")
        ax.fill_between(x, q1, q3, color=col, alpha=0.25)
        if arm == "recruit":
            for r in rs:
                for e in r["recruitments"]:
                    ax.axvline(e["after_update"] + 1, color=col, lw=0.4, alpha=0.3)
    ax.set_yscale("log")
    ax.set_xlabel("update (10 rollouts each)")
    ax.set_ylabel("noiseless total cost [IQR band]")
    ax.legend(fontsize=8)
    ex = json.loads((runs_dir / f"recruit_{example_seed:02d}.json").read_text())
    base = json.loads((runs_dir / f"baseline_{example_seed:02d}.json").read_text())
    pol = p.policy
    lim = ((-80, 25), (-50, 85))
    panels = [(axes[1], pol.with_theta(np.array(base["theta"])), "baseline: final field")]
    new = pol
    for e in ex["recruitments"]:
        new, _ = recruit(new.with_theta(np.array(e["theta_before"])), e["center"],
                         prior=rec["prior"], rel_tol=rec["rel_tol"])
    panels.append((axes[2], new.with_theta(np.array(ex["theta"])),
                   f"recruitment: final field ({len(ex['recruitments'])} recruited)"))
    x0 = np.mean(p.demos.positions[:, 0], 0) - pol.goal
    for ax, q, title in panels:
        streamlines(ax, q, *lim, offset=q.goal)
        gaussian_ellipses(ax, q, n_std=1.0, offset=q.goal)
        gaussian_ellipses(ax, pol, n_std=1.0, offset=q.goal, edgecolor="0.3", ls=":")
        traj = q.goal + rollout(q, x0, cfg.scenario.dt, cfg.scenario.n_steps)
        ax.plot(*traj.T, "C1", lw=2)
        for d in p.demos.positions:
            ax.plot(*d.T, "k", lw=0.6, alpha=0.5)
        draw_task(ax, p.task)
        ax.set_xlim(lim[0])
        ax.set_ylim(lim[1])
        ax.set_aspect("equal")
        ax.set_title(title + f", seed {example_seed}", fontsize=9)
    p.backend.close()
    return save_figure(fig, path)


def main(argv=None):
    ap = parser(__doc__.splitlines()[0], runs=20, updates=None, out="results/recruitment")
    args = ap.parse_args(argv)
    data, rec = load_setup(n_updates=args.updates)
    out = Path(args.out)
    seeds = [args.seed + i for i in range(args.runs)]
    summary = run_all(data, rec, seeds, out)
    for arm, s in summary["arms"].items():
        t = s["total"]
        print(f"{arm}: total {t['median']:.4g} [{t['q1']:.4g}, {t['q3']:.4g}], via "
              f"{s['via']['median']:.4g}")
    print("Mann-Whitney (total):", summary["tests"]["total"])
    summary["figure"] = str(plot(out / "seeds", data, rec, out / "recruitment.png",
                                 example_seed=seeds[0]))
    print(f"summary: {write_json(out / 'summary.json', summary, parents=True)}")
    return summary


if __name__ == "__main__":
    main()
