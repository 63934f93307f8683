"""Figures of the pre-registered digging study (Rey Fig. 16 and 17), from its summary.

:func:`draw_study_figures` reads the study summary (``dsrl_drake.runs.digging_study``)
and the learning runs' histories in its directory, and writes

- ``fig17_sweep.png``: total cost of the demonstrated policy at each uniform stiffness,
  mean over the evaluation beds with its 95 % bootstrap CI as a band (the mean over all
  beds dashed), the learned policies as crosses at their mean stiffness with their
  crossed (seeds x beds) CI, the best constant (chosen on the selection beds) marked;
- ``fig16_learning.png``: per s0, three panels over the updates -- the cost components
  of the nominal rollout, its mean stiffness (N/m) and its payload (N) -- as the mean
  over seeds with a 95 % bootstrap band (the rollouts of an update run on that update's
  common bed, so the curves move with the bed as well as with theta);
- ``fig16_stiffness_profile.png`` (item 4): per s0, the applied stiffness over the
  episode, initial and learned, mean over the seeds' evaluation-bed means with a 95 %
  band (the band only with 2 seeds or more), the share of rollouts with the blade
  below the bed's initial surface shaded behind; below it the blade's depth in the
  gravel (its deepest bottom point; the y axis clipped to the scoop's few cm).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["draw_study_figures"]

_COMPONENTS = ("total", "gravel", "goal", "force", "stiffness", "acceleration")


def _band(vals: np.ndarray, seed: int = 0, n_boot: int = 2000) -> tuple[np.ndarray, ...]:
    """Mean and percentile-bootstrap 95 % band over axis 0 (seeds) of (seeds, T)."""
    mean = np.nanmean(vals, axis=0)
    if vals.shape[0] < 2:
        return mean, mean, mean
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, vals.shape[0], size=(n_boot, vals.shape[0]))
    boots = np.nanmean(vals[idx], axis=1)
    lo, hi = np.nanquantile(boots, [0.025, 0.975], axis=0)
    return mean, lo, hi


def draw_study_figures(summary: dict[str, Any], out: str | Path) -> list[Path]:
    """Write the study's Fig. 16 and Fig. 17 into ``out``; returns the paths written."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out)
    written = []
    sweep = summary.get("sweep") or []
    learning = summary.get("learning") or {}
    if sweep:
        s = np.array([r["s"] for r in sweep])
        mu = np.array([r["mean_evaluation"] for r in sweep])
        ci = np.array([r["ci_evaluation"] for r in sweep])
        fig, ax = plt.subplots(figsize=(6.4, 4.2))
        ax.fill_between(s, ci[:, 0], ci[:, 1], color="C0", alpha=0.2,
                        label="95 % CI (bootstrap over beds)")
        ax.plot(s, mu, "-o", color="C0", ms=4,
                label="demonstrated policy, uniform s: mean over evaluation beds")
        ax.plot(s, [r["mean_all"] for r in sweep], "--", color="C0", lw=1,
                label="the same, mean over all beds")
        best = summary.get("best_constant")
        if best:
            ax.axvline(best["s"], color="0.5", lw=0.8, ls=":")
            ax.annotate(f"best constant (selection beds): {best['s']:g} N/m",
                        (best["s"], ax.get_ylim()[1]), fontsize=7, ha="center", va="top")
        for i, (s0, d) in enumerate(sorted(learning.items(), key=lambda kv: float(kv[0]))):
            x = d["mean_stiffness"]["final"]
            y = d["final_mean"]
            lo, hi = d["final_ci"]
            ax.errorbar([x], [y], yerr=[[y - lo], [hi - y]], fmt="x", ms=10, mew=2,
                        color=f"C{i + 1}", capsize=4,
                        label=f"learned from s0 = {s0} N/m ({d['n_seeds']} seeds), 95 % CI")
        ax.set(xlabel="stiffness s (N/m); learned: mean stiffness along the rollout",
               ylabel="total cost, Rey Eq. (35)",
               title="Rey Fig. 17: constant stiffness vs learned (evaluation beds)")
        ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.16), ncol=2,
                  frameon=False)
        fig.tight_layout()
        p = out / "fig17_sweep.png"
        fig.savefig(p, dpi=120, bbox_inches="tight")
        plt.close(fig)
        written.append(p)
    hists = _histories(out, learning)
    if hists:
        fig, axes = plt.subplots(3, len(hists), figsize=(5.0 * len(hists), 8.0),
                                 squeeze=False, sharex=True)
        for j, (s0, hs) in enumerate(sorted(hists.items(), key=lambda kv: float(kv[0]))):
            n = min(len(h) for h in hs)
            u = np.arange(n)
            ax = axes[0, j]
            for c, comp in enumerate(_COMPONENTS):
                vals = np.array([[r.get(f"{comp}/noiseless", np.nan) for r in h[:n]]
                                 for h in hs])
                if np.all(~np.isfinite(vals)):
                    continue
                m, lo, hi = _band(vals)
                ax.plot(u, m, "-o" if comp == "total" else "-", ms=3, color=f"C{c}",
                        lw=2 if comp == "total" else 1, label=comp)
                ax.fill_between(u, lo, hi, color=f"C{c}", alpha=0.15)
            ax.set(ylabel="cost of the nominal rollout",
                   title=f"s0 = {s0} N/m ({len(hs)} seeds, mean and 95 % CI)")
            ax.axhline(0, color="k", lw=0.5)
            ax.legend(fontsize=7, ncol=3, loc="upper right")
            for row, key, unit in ((1, "mean_stiffness", "mean stiffness (N/m)"),
                                   (2, "payload", "payload (N)")):
                vals = np.array([[r.get(key, np.nan) for r in h[:n]] for h in hs])
                ax = axes[row, j]
                if np.any(np.isfinite(vals)):
                    m, lo, hi = _band(vals)
                    ax.plot(u, m, "-o", ms=3, color="k")
                    ax.fill_between(u, lo, hi, color="k", alpha=0.15)
                ax.set(ylabel=unit)
            axes[2, j].set(xlabel="update u")
        fig.suptitle("Rey Fig. 16: learning to dig (common bed per update; nominal rollout)")
        fig.tight_layout()
        p = out / "fig16_learning.png"
        fig.savefig(p, dpi=110)
        plt.close(fig)
        written.append(p)
    profiles = _profiles(out, summary)
    if profiles:
        written.append(_draw_profiles(plt, profiles, out / "fig16_stiffness_profile.png"))
    return written


def _profiles(out: Path, summary: dict) -> dict[str, list[dict]]:
    res: dict[str, list[dict]] = {}
    for s0, d in (summary.get("stiffness_profile") or {}).items():
        for seed in d.get("seeds", []):
            p = out / "profile" / f"s0_{s0}_seed{seed}.json"
            if p.is_file():
                res.setdefault(s0, []).append(json.loads(p.read_text()))
    return res


def _draw_profiles(plt: Any, profiles: dict[str, list[dict]], path: Path) -> Path:
    cols = sorted(profiles, key=float)
    fig, axes = plt.subplots(2, len(cols), figsize=(5.2 * len(cols), 6.0), squeeze=False,
                             sharex=True, gridspec_kw={"height_ratios": [2, 1]})
    for j, s0 in enumerate(cols):
        ps = profiles[s0]
        t = np.asarray(ps[0]["t"])
        ax, axd = axes[0, j], axes[1, j]
        inside = np.nanmean(np.array([p["final"]["curves"]["in_gravel"] for p in ps], float),
                            axis=0)
        inside0 = np.nanmean(np.array([p["initial"]["curves"]["in_gravel"] for p in ps],
                                      float), axis=0)
        top = 1.0
        for w, style, colour in (("initial", "--", "0.35"), ("final", "-", "C3")):
            k = np.array([p[w]["curves"]["stiffness"] for p in ps], float)
            m, lo, hi = _band(k)
            ax.plot(t, m, style, color=colour, lw=1.6,
                    label=f"{'learned' if w == 'final' else 'initial'} policy")
            ax.fill_between(t, lo, hi, color=colour, alpha=0.2)
            top = max(top, float(np.nanmax(hi)))
            d = np.array([p[w]["curves"]["depth"] for p in ps], float) * 100.0
            dm, dlo, dhi = _band(d)
            axd.plot(t, dm, style, color=colour, lw=1.4)
            axd.fill_between(t, dlo, dhi, color=colour, alpha=0.2)
        share = ax.twinx()
        share.fill_between(t, 0, 100 * inside, step="mid", color="C9", alpha=0.3, lw=0,
                           label="blade in the gravel, learned (% of rollouts)")
        share.step(t, 100 * inside0, where="mid", color="C9", lw=0.9, ls=":",
                   label="blade in the gravel, initial")
        share.set(ylim=(0, 100 / 0.45), ylabel="rollouts with the blade in the gravel (%)")
        share.set_yticks([0, 25, 50, 75, 100])
        ax.set_zorder(share.get_zorder() + 1)
        ax.patch.set_visible(False)
        ax.set(ylim=(0, top * 1.1), ylabel="applied stiffness (N/m)",
               title=f"s0 = {s0} N/m ({len(ps)} seeds: mean, 95 % CI over seeds)"
               if len(ps) > 1 else f"s0 = {s0} N/m (1 seed: mean over its beds)")
        h1, l1 = ax.get_legend_handles_labels()
        h2, l2 = share.get_legend_handles_labels()
        ax.legend(h1 + h2, l1 + l2, fontsize=7, loc="upper left", frameon=False)
        axd.axhline(0, color="k", lw=0.6)
        axd.set(xlabel="time (s)", ylabel="blade depth below the\nbed surface (cm)",
                ylim=(-6.0, 5.0))
    fig.suptitle("Stiffness along the scoop and where the blade is in the gravel "
                 "(evaluation beds)", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _histories(out: Path, learning: dict) -> dict[str, list[list[dict]]]:
    res: dict[str, list[list[dict]]] = {}
    for s0, d in learning.items():
        for seed in d.get("seeds", []):
            h = out / "runs" / f"s0_{s0}_seed{seed}" / "history.json"
            if h.is_file():
                res.setdefault(s0, []).append(json.loads(h.read_text()))
    return res
