"""Reports of the variable-stiffness experiments (Rey Sec. 5.4) and the ``dsrl demo`` run.

The experiment scripts ``experiments/fig9_11_divergent_field.py`` and
``experiments/fig12_14_random_disturbance.py`` train 20 seeded runs with
:func:`dsrl_drake.runs.protocols.run_protocol` (vectorized numpy backend) and hand the
results to :func:`divergent_field_report` / :func:`random_disturbance_report`, which

1. re-simulate the initial and final policies on the Drake diagram of
   :mod:`dsrl_drake.scenarios.point_mass` (the figures show Drake's trajectories) and
   record how far Drake and numpy differ on them;
2. draw the figures of Rey Fig. 9-11 / 12-14 (:mod:`dsrl_drake.viz.stiffness_plots`);
3. return a JSON-friendly summary with the numbers behind each claim of Rey Sec. 5.4.

:func:`demo_divergent_field` is a short divergent-field run for ``dsrl demo`` (seconds).

Conventions: costs are the noiseless costs of a policy, per component (the task's
terms); ``total`` is their sum (the control cost ``theta^T R theta`` of PI², R = 1e-6,
is left out: it is not a task cost). Learning curves have ``n_updates + 1`` columns,
column u holding the cost after u updates.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from dsrl_drake.learning.costs import TrajectoryBatch, ViaPointCost, via_distances
from dsrl_drake.plants.point_mass import HalfPlaneSpec, nearest_point_on_polyline
from dsrl_drake.resources import resource_dir
from dsrl_drake.runs.config import load_config
from dsrl_drake.runs.problem import Problem, build_problem
from dsrl_drake.runs.protocols import ProtocolResult, run_protocol, write_json
from dsrl_drake.viz.plots import workspace_limits

__all__ = [
    "CONFIGS",
    "demo_divergent_field",
    "divergent_field_report",
    "drake_problem",
    "field_normal_stiffness",
    "learning_curves",
    "random_disturbance_report",
    "resimulate",
    "stiffness_inside_outside",
]

#: The shipped experiment configs.
CONFIGS = resource_dir("experiments") / "configs"

_COMPONENT_ORDER = ("total", "via", "goal", "stiffness", "acceleration")


# ------------------------------------------------------------------------- helpers
def drake_problem(problem: Problem) -> Problem:
    """The same problem on the Drake backend (same policy, task and scenario)."""
    data = problem.config.to_data()
    data["backend"] = "drake"
    return build_problem(load_config(data, base=problem.config.base))


def resimulate(problem: Problem, thetas, *, drake: bool = True) -> dict:
    """Noiseless rollouts of ``thetas (N, P)`` on numpy and (optionally) Drake.

    Returns
    -------
    dict
        ``"numpy"``: TrajectoryBatch; ``"drake"``: TrajectoryBatch (if ``drake``);
        ``"max_abs_diff"``: ``{"x", "x_ref", "stiffness"}`` (if ``drake``), the largest
        absolute difference between the two over all rollouts, situations and steps;
        ``"figures"``: the batch the figures use (Drake's if ``drake``).
    """
    thetas = np.atleast_2d(np.asarray(thetas, float))
    tb_np = problem.backend.run(thetas)
    out = {"numpy": tb_np, "figures": tb_np}
    if drake:
        pd = drake_problem(problem)
        try:
            tb_d = pd.backend.run(thetas)
        finally:
            pd.backend.close()
        out["drake"] = tb_d
        out["figures"] = tb_d
        out["max_abs_diff"] = {
            "x": float(np.nanmax(np.abs(tb_d.x - tb_np.x))),
            "x_ref": float(np.nanmax(np.abs(tb_d.extras["x_ref"] - tb_np.extras["x_ref"]))),
            "stiffness": float(np.nanmax(np.abs(tb_d.stiffness - tb_np.stiffness))),
            "n_rollouts": int(thetas.shape[0] * tb_np.x.shape[1]),
        }
    return out


def learning_curves(res: ProtocolResult, components=None) -> dict[str, np.ndarray]:
    """Noiseless cost per component, ``(n_runs, n_updates + 1)``, plus their sum ``total``."""
    if components is None:
        components = [k for k in res.final_costs]
    out = {}
    for c in components:
        cur = res.curve(f"{c}/noiseless")
        out[c] = np.column_stack([cur, np.asarray(res.final_costs[c], float)])
    out["total"] = sum(out[c] for c in components)
    return out


def _stats(v) -> dict:
    v = np.asarray(v, float)
    return {"mean": float(np.mean(v)), "median": float(np.median(v)), "std": float(np.std(v)),
            "min": float(np.min(v)), "max": float(np.max(v)), "values": v.tolist()}


def _fmt(v) -> str:
    return "[" + ", ".join(f"{float(a):.4g}" for a in np.atleast_1d(v)) + "]"


def _via_points(problem: Problem) -> np.ndarray | None:
    for term in problem.task.terms:
        if isinstance(term, ViaPointCost):
            return np.asarray(term.points, float)
    return None


def _workspace_diameter(problem: Problem) -> float | None:
    if problem.demos is None:
        return None
    pts = problem.demos.positions.reshape(-1, problem.demos.dim)[:, :2]
    return float(np.linalg.norm(pts.max(0) - pts.min(0)))


def _point_mass(problem: Problem):
    """The PointMassConfig and situations of a point-mass problem."""
    inner = getattr(problem.backend, "inner", problem.backend)
    return inner.cfg, list(inner.situations)


def field_normal_stiffness(x, stiffness, path, goal=None, *, min_distance: float = 0.05):
    """Stiffness along the divergent field's direction, ``n^T S n`` (``S = diag(s)``).

    ``n`` is the unit vector from the nearest ridge point to the position the force
    is evaluated at (step i-1 for the stiffness applied in step i). Below the field's
    gain the mass cannot be held against the field in that direction. Steps closer
    than ``min_distance`` to the ridge (direction undefined) are NaN.

    Parameters
    ----------
    x : array (..., T + 1, 2)
        World-frame positions.
    stiffness : array (..., T, d_s)
        Applied stiffness (1 = isotropic or 2 = diagonal).
    path : array (M, 2)
        The ridge, goal-centred.
    goal : array (2,), optional
        World-frame goal.

    Returns
    -------
    array (..., T)
    """
    off = np.zeros(2) if goal is None else np.asarray(goal, float)[:2]
    xs = np.asarray(x, float)[..., :-1, :2] - off
    p, dist = nearest_point_on_polyline(xs, np.asarray(path, float))
    with np.errstate(invalid="ignore", divide="ignore"):
        n = (xs - p) / dist[..., None]
    s = np.asarray(stiffness, float)
    s = np.broadcast_to(s, s.shape[:-1] + (2,)) if s.shape[-1] == 1 else s
    out = np.sum(n * n * s, axis=-1)
    return np.where(dist > min_distance, out, np.nan)


def stiffness_inside_outside(tb: TrajectoryBatch, half_plane: HalfPlaneSpec, goal=None
                             ) -> dict[str, np.ndarray]:
    """Mean applied stiffness per axis inside and outside the half-plane, per rollout.

    The stiffness applied in step i is attributed to the position of step i-1 (where
    the disturbance force of that step is evaluated). An isotropic stiffness counts
    for both axes.

    Parameters
    ----------
    tb : TrajectoryBatch
        ``x (N, S, T + 1, 2)`` world-frame positions, ``stiffness (N, S, T, d_s)``.
    half_plane : HalfPlaneSpec
        Goal-centred, as in the scenario config.
    goal : array (2,), optional
        World-frame goal.

    Returns
    -------
    dict
        ``"inside"``, ``"outside"``: arrays ``(N, S, 2)`` (NaN where a trajectory never
        enters / leaves the half-plane); ``"fraction_inside"``: ``(N, S)`` the fraction of
        steps inside.
    """
    off = np.zeros(2) if goal is None else np.asarray(goal, float)[:2]
    xs = tb.x[..., :-1, :2] - off
    inside = xs @ np.asarray(half_plane.normal, float) > half_plane.offset  # (N, S, T)
    s = tb.stiffness
    s = np.broadcast_to(s, s.shape[:-1] + (2,)) if s.shape[-1] == 1 else s
    w_in = inside[..., None].astype(float)
    w_out = 1.0 - w_in
    with np.errstate(invalid="ignore", divide="ignore"):
        mean_in = np.sum(s * w_in, -2) / np.sum(w_in, -2)
        mean_out = np.sum(s * w_out, -2) / np.sum(w_out, -2)
    return {"inside": mean_in, "outside": mean_out, "fraction_inside": inside.mean(-1)}


def _headline(curves: dict) -> dict:
    """Initial and final statistics per component, from learning curves."""
    out = {}
    for name in _COMPONENT_ORDER:
        if name not in curves:
            continue
        c = curves[name]
        init = float(c[0, 0])
        fin = c[:, -1]
        st = _stats(fin)
        st.update(initial=init, fraction_removed_mean=float(1 - np.mean(fin) / init)
                  if init else None,
                  runs_lower_than_initial=int(np.sum(fin < init)), n_runs=int(fin.size))
        out[name] = st
    return out


# --------------------------------------------------------------- Fig. 9-11 report
def divergent_field_report(res: ProtocolResult, out: str | os.PathLike, *, drake: bool = True,
                           prefix: str = "") -> tuple[dict, list[Path]]:
    """Figures (Rey Fig. 9-11) and the summary of a divergent-field protocol.

    Parameters
    ----------
    res : ProtocolResult
        Runs of ``fig9_11_divergent_field.yaml`` (or a variant).
    out : path
        Directory for the PNGs.
    drake : bool
        Re-simulate the initial and final policies on the Drake diagram for the figures
        (and report the Drake/numpy difference); otherwise numpy.
    prefix : str
        File name prefix of the figures.

    Returns
    -------
    summary : dict
    paths : list of Path
        The figures written.
    """
    from dsrl_drake.viz.stiffness_plots import (
        plot_field_trajectories,
        plot_mean_learning_curves,
        plot_stiffness_maps,
        plot_stiffness_profile,
    )

    out = Path(out)
    p = res.problem
    pmc, _ = _point_mass(p)
    if pmc.field is None:
        raise ValueError("the problem has no divergent field")
    field, goal, via = pmc.field, p.policy.goal, _via_points(p)
    thetas = np.vstack([p.policy.theta[None], res.thetas])
    sims = resimulate(p, thetas, drake=drake)
    tb = sims["figures"]
    x, ref, s = tb.x[:, 0], tb.extras["x_ref"][:, 0], tb.stiffness[:, 0]
    curves = learning_curves(res)
    d_s = s.shape[-1]
    labels = ["s (both axes)"] if d_s == 1 else [f"s{j + 1} (x{j + 1})" for j in range(d_s)]
    n = res.thetas.shape[0]
    paths = [
        plot_field_trajectories(
            out / f"{prefix}fig09_initial_in_field.png", x[0], reference=ref[0], field=field,
            via_points=via, goal=goal, units=p.config.units,
            title=f"initial policy (s0 = {_fmt(s[0, 0])} N/m): reference and actual"),
        plot_field_trajectories(
            out / f"{prefix}fig10_final_trajectories.png", x[1:], field=field,
            via_points=via, goal=goal, units=p.config.units,
            title=f"final actual trajectories of {n} runs ({len(res.histories[0])} updates)"),
        plot_stiffness_profile(
            out / f"{prefix}fig10_stiffness_profile.png", s[1:], pmc.dt, initial=s[0],
            reference_level=field.gain, labels=labels,
            title=f"applied stiffness along the final trajectories ({n} runs)"),
        plot_stiffness_maps(
            out / f"{prefix}fig10_stiffness_maps.png", p.policy, res.thetas, via_points=via,
            trajectories=x[1:], field=field, s_min=pmc.s_min, s_max=pmc.s_max,
            vmax=float(max(np.nanmax(s[0]), np.nanpercentile(s[1:], 99))), labels=labels,
            units=p.config.units, title=f"mean final applied stiffness map ({n} runs)"),
        plot_mean_learning_curves(
            out / f"{prefix}fig11_learning_curve.png",
            {k: curves[k] for k in _COMPONENT_ORDER if k in curves},
            styles={"total": dict(lw=2.4, color="k")}, band=("total", "stiffness", "via"),
            normalized=("stiffness", "via"),
            title=f"divergent field: mean over {n} runs"),
    ]
    # numbers behind the claims
    diam = _workspace_diameter(p)
    miss0 = via_distances(sims["numpy"].x[0, 0], via) if via is not None else None
    missf = via_distances(sims["numpy"].x[1:, 0], via) if via is not None else None
    s_np = sims["numpy"].stiffness[:, 0]
    sn = field_normal_stiffness(sims["numpy"].x[:, 0], s_np, field.path_array, goal)
    head = _headline(curves)
    summary = {
        "name": p.config.name, "n_runs": n, "n_updates": len(res.histories[0]),
        "n_rollouts": p.pi2.n_rollouts, "seeds": res.seeds, "units": p.config.units,
        "costs": head,
        "mean_curve": {k: np.nanmean(v, 0).tolist() for k, v in curves.items()},
        "via_miss": None if via is None else {
            "via_points": via.tolist(), "initial": miss0.tolist(),
            "final_mean": missf.mean(0).tolist(), "final_median": np.median(missf, 0).tolist(),
            "final_per_run": missf.tolist(), "workspace_diameter": diam,
            "initial_fraction_of_diameter": None if diam is None else (miss0 / diam).tolist()},
        "stiffness": {
            "field_gain": field.gain,
            "initial_mean_per_axis": np.nanmean(s_np[0], 0).tolist(),
            "final_mean_per_axis": np.nanmean(s_np[1:], (0, 1)).tolist(),
            "final_mean_per_axis_per_run": np.nanmean(s_np[1:], 1).tolist(),
            "initial_against_field_mean": float(np.nanmean(sn[0])),
            "final_against_field_mean": float(np.nanmean(sn[1:])),
            "final_fraction_of_steps_against_field_below_gain": float(
                np.nanmean(sn[1:] < field.gain)),
            "note": "against_field = n^T diag(s) n with n the unit vector from the nearest "
                    "ridge point (the field's direction); below the gain the mass cannot "
                    "be held against the field in that direction"},
        "drake_vs_numpy": sims.get("max_abs_diff"),
        "figures_from": "drake" if drake else "numpy",
    }
    st, vi = head["stiffness"], head["via"]
    summary["claims"] = {
        "stiffness_cost_falls": bool(st["mean"] < st["initial"]),
        "stiffness_cost_initial": st["initial"], "stiffness_cost_final_mean": st["mean"],
        "stiffness_cost_fraction_removed": st["fraction_removed_mean"],
        "stiffness_cost_runs_lower": f"{st['runs_lower_than_initial']}/{n}",
        "via_cost_falls": bool(vi["mean"] < vi["initial"]),
        "via_cost_initial": vi["initial"], "via_cost_final_mean": vi["mean"],
        "via_cost_fraction_removed": vi["fraction_removed_mean"],
        "via_cost_runs_lower": f"{vi['runs_lower_than_initial']}/{n}",
        "both_fall": bool(st["mean"] < st["initial"] and vi["mean"] < vi["initial"]),
        "both_fall_in_every_run": bool(st["runs_lower_than_initial"] == n
                                       and vi["runs_lower_than_initial"] == n),
    }
    return summary, paths


# -------------------------------------------------------------- Fig. 12-14 report
def _situation_index(situations, disturbed: bool) -> int:
    for i, sit in enumerate(situations):
        if (sit.half_plane_scale > 0) == disturbed:
            return i
    raise ValueError(f"no {'disturbed' if disturbed else 'undisturbed'} situation in "
                     f"{[s.name for s in situations]}")


def _typical_run(final_total: np.ndarray) -> int:
    return int(np.argmin(np.abs(final_total - np.median(final_total))))


def random_disturbance_report(results: dict[str, ProtocolResult], out: str | os.PathLike, *,
                              drake: bool = True, main: str = "diagonal"
                              ) -> tuple[dict, list[Path]]:
    """Figures (Rey Fig. 12-14) and the summary of the random-disturbance protocols.

    Parameters
    ----------
    results : dict name -> ProtocolResult
        E.g. ``{"diagonal": ..., "isotropic": ...}``: runs of
        ``fig12_14_random_disturbance*.yaml`` (same scenario, different stiffness mode).
    out : path
        Directory for the PNGs.
    drake : bool
        Re-simulate initial and final policies on Drake for the figures and the stiffness
        numbers (and report the Drake/numpy difference).
    main : str
        The variant of Fig. 12, 13 and of the stiffness claim.

    Returns
    -------
    summary : dict
    paths : list of Path
    """
    from dsrl_drake.viz.stiffness_plots import (
        plot_disturbance_trajectories,
        plot_final_cost_boxplot,
        plot_mean_learning_curves,
        plot_stiffness_maps,
    )

    out = Path(out)
    summary: dict = {"variants": {}}
    paths: list[Path] = []
    finals, curves_all = {}, {}
    for name, res in results.items():
        p = res.problem
        pmc, situations = _point_mass(p)
        if pmc.half_plane is None:
            raise ValueError(f"{name}: the problem has no half-plane disturbance")
        hp, goal, via = pmc.half_plane, p.policy.goal, _via_points(p)
        i_d, i_u = _situation_index(situations, True), _situation_index(situations, False)
        thetas = np.vstack([p.policy.theta[None], res.thetas])
        sims = resimulate(p, thetas, drake=drake)
        tb = sims["figures"]
        curves = learning_curves(res)
        curves_all[name] = curves
        fin = curves["total"][:, -1]
        finals[name] = fin
        n = res.thetas.shape[0]
        typ = _typical_run(fin)
        io = stiffness_inside_outside(tb, hp, goal)
        # initial (row 0) vs final (rows 1..) mean applied stiffness, per situation and axis
        stiff = {}
        for sit_name, i_s in (("disturbed", i_d), ("undisturbed", i_u)):
            d = {}
            for ax in (0, 1):
                key = f"x{ax + 1}"
                ins, outs = io["inside"][:, i_s, ax], io["outside"][:, i_s, ax]
                d[key] = {
                    "initial_inside": float(ins[0]), "initial_outside": float(outs[0]),
                    "final_inside": _stats(ins[1:]), "final_outside": _stats(outs[1:]),
                    "runs_inside_rose": int(np.sum(ins[1:] > ins[0])),
                    "runs_outside_fell": int(np.sum(outs[1:] < outs[0])),
                }
            d["fraction_of_steps_inside_initial"] = float(io["fraction_inside"][0, i_s])
            d["fraction_of_steps_inside_final_mean"] = float(
                np.mean(io["fraction_inside"][1:, i_s]))
            stiff[sit_name] = d
        x = tb.x
        head = _headline(curves)
        via_miss = None
        if via is not None:
            via_miss = {
                "via_points": via.tolist(),
                "initial_disturbed": via_distances(sims["numpy"].x[0, i_d], via).tolist(),
                "initial_undisturbed": via_distances(sims["numpy"].x[0, i_u], via).tolist(),
                "final_mean_disturbed": via_distances(sims["numpy"].x[1:, i_d], via)
                .mean(0).tolist(),
                "final_mean_undisturbed": via_distances(sims["numpy"].x[1:, i_u], via)
                .mean(0).tolist(),
                "workspace_diameter": _workspace_diameter(p),
            }
        summary["variants"][name] = {
            "config": p.config.name, "n_runs": n, "n_updates": len(res.histories[0]),
            "n_rollouts": p.pi2.n_rollouts, "seeds": res.seeds, "units": p.config.units,
            "stiffness_size": int(tb.stiffness.shape[-1]),
            "costs": head, "final_total": _stats(fin), "typical_run": typ,
            "mean_curve": {k: np.nanmean(v, 0).tolist() for k, v in curves.items()},
            "applied_stiffness": stiff, "via_miss": via_miss,
            "drake_vs_numpy": sims.get("max_abs_diff"),
            "figures_from": "drake" if drake else "numpy",
        }
        if name == main:
            paths.append(plot_disturbance_trajectories(
                out / "fig12_initial_trajectories.png",
                [{"title": f"initial policy (s0 = {_fmt(tb.stiffness[0, 0, 0])} N/m)",
                  "disturbed": x[0, i_d], "undisturbed": x[0, i_u],
                  "reference": tb.extras["x_ref"][0, i_u]}],
                half_plane=hp, via_points=via, goal=goal, units=p.config.units))
        paths.append(plot_disturbance_trajectories(
            out / f"fig13_typical_final_{name}_trajectories.png",
            [{"title": f"{name}: typical final run (seed {res.seeds[typ]})",
              "disturbed": x[1 + typ, i_d], "undisturbed": x[1 + typ, i_u],
              "reference": tb.extras["x_ref"][1 + typ, i_u]},
             {"title": f"{name}: final actual trajectories of {n} runs",
              "disturbed": x[1:, i_d], "undisturbed": x[1:, i_u]}],
            half_plane=hp, via_points=via, goal=goal, units=p.config.units))
        d_s = tb.stiffness.shape[-1]
        labels = ["s (both axes)"] if d_s == 1 else [f"s{j + 1} (x{j + 1})" for j in range(d_s)]
        finite = x[np.all(np.isfinite(x), axis=-1)]
        xlim, ylim = workspace_limits(finite[:, :2], via, p.policy.means[:, :2] + goal,
                                      margin=0.08)
        vmax = float(np.nanpercentile(tb.stiffness, 99.5))
        paths.append(plot_stiffness_maps(
            out / f"fig13_typical_final_{name}_stiffness_maps.png", p.policy, res.thetas[typ],
            via_points=via, trajectories=np.stack([x[1 + typ, i_d], x[1 + typ, i_u]]),
            half_plane=hp, s_min=pmc.s_min, s_max=pmc.s_max, labels=labels, xlim=xlim,
            ylim=ylim, vmax=vmax,
            units=p.config.units, title=f"{name}: applied stiffness of the typical final run "
                                        f"(seed {res.seeds[typ]})"))
        paths.append(plot_stiffness_maps(
            out / f"fig13_mean_final_{name}_stiffness_maps.png", p.policy, res.thetas,
            via_points=via, half_plane=hp, s_min=pmc.s_min, s_max=pmc.s_max, labels=labels,
            xlim=xlim, ylim=ylim, vmax=vmax,
            units=p.config.units, title=f"{name}: mean final applied stiffness ({n} runs)"))
    # Fig. 14a: mean learning curves (main variant's components, the others' totals)
    curves_plot, styles = {}, {}
    colors = ["k", "tab:purple", "tab:brown"]
    for i, (name, curves) in enumerate(curves_all.items()):
        curves_plot[f"total ({name})"] = curves["total"]
        styles[f"total ({name})"] = dict(lw=2.4, color=colors[i % 3],
                                         ls="-" if name == main else "--")
        if name != main and "stiffness" in curves:
            curves_plot[f"stiffness ({name})"] = curves["stiffness"]
            styles[f"stiffness ({name})"] = dict(lw=1.4, ls="--", color="tab:olive")
    if main in curves_all:
        for k in _COMPONENT_ORDER[1:]:
            if k in curves_all[main]:
                curves_plot[f"{k} ({main})"] = curves_all[main][k]
    paths.append(plot_mean_learning_curves(
        out / "fig14a_learning_curve.png", curves_plot, styles=styles,
        band=tuple(k for k in curves_plot if k.startswith("total")),
        normalized=tuple(k for k in curves_plot if k.startswith(("total", "stiffness"))),
        title="random disturbance: mean over runs (cost = mean of the two trials)"))
    paths.append(plot_final_cost_boxplot(
        out / "fig14b_final_cost_boxplot.png", finals,
        ylabel="final cost (noiseless, mean of the two trials)",
        title=f"final cost over {len(next(iter(finals.values())))} runs"))
    # claims
    claims: dict = {}
    if main in summary["variants"]:
        sd = summary["variants"][main]["applied_stiffness"]["disturbed"]
        x2, x1 = sd["x2"], sd["x1"]
        claims.update({
            "x2_stiffness_inside_half_plane_initial": x2["initial_inside"],
            "x2_stiffness_inside_half_plane_final_mean": x2["final_inside"]["mean"],
            "x2_stiffness_outside_half_plane_initial": x2["initial_outside"],
            "x2_stiffness_outside_half_plane_final_mean": x2["final_outside"]["mean"],
            "x1_stiffness_inside_final_mean": x1["final_inside"]["mean"],
            "x1_stiffness_outside_final_mean": x1["final_outside"]["mean"],
            "x2_stiffness_rises_inside": bool(x2["final_inside"]["mean"] > x2["initial_inside"]),
            "x2_runs_rose_inside": f"{x2['runs_inside_rose']}/{len(x2['final_inside']['values'])}",
            "stiffness_falls_outside": bool(x2["final_outside"]["mean"] < x2["initial_outside"]
                                            and x1["final_outside"]["mean"]
                                            < x1["initial_outside"]),
            "x2_runs_fell_outside": f"{x2['runs_outside_fell']}/"
                                    f"{len(x2['final_outside']['values'])}",
            "x2_inside_above_outside_final": bool(x2["final_inside"]["mean"]
                                                  > x2["final_outside"]["mean"]),
            "measured_on": "the disturbed trial's measured trajectory (stiffness of step i "
                           "attributed to the position of step i-1)",
        })
    if "diagonal" in finals and "isotropic" in finals:
        a, b = finals["diagonal"], finals["isotropic"]
        claims.update({
            "final_cost_diagonal_median": float(np.median(a)),
            "final_cost_isotropic_median": float(np.median(b)),
            "final_cost_diagonal_mean": float(np.mean(a)),
            "final_cost_isotropic_mean": float(np.mean(b)),
            "diagonal_lower_final_cost": bool(np.median(a) < np.median(b)
                                              and np.mean(a) < np.mean(b)),
        })
        if a.size > 1 and b.size > 1:
            from scipy.stats import mannwhitneyu

            claims["mann_whitney_p_diagonal_lower"] = float(
                mannwhitneyu(a, b, alternative="less").pvalue)
    summary["claims"] = claims
    return summary, paths


# ------------------------------------------------------------------------ the demo
def demo_divergent_field(out_dir: str | os.PathLike, seed: int = 0, *, n_runs: int = 2,
                         n_updates: int = 15, drake: bool = True) -> list[Path]:
    """A short divergent-field run for ``dsrl demo`` (Rey Sec. 5.4, first experiment).

    Trains ``n_runs`` runs of ``experiments/configs/fig9_11_divergent_field.yaml`` for
    ``n_updates`` updates (numpy backend), re-simulates the initial and final policies on
    the Drake diagram and writes the Fig. 9-11 figures and ``summary.json`` to
    ``out_dir/divergent_field``. Takes seconds.

    Parameters
    ----------
    out_dir : path
    seed : int
        Root seed (run i uses ``seed + i``).
    n_runs, n_updates : int
    drake : bool
        Re-simulate on Drake for the figures (default) or use numpy only.

    Returns
    -------
    list of Path
        The figures and the summary JSON.
    """
    out = Path(out_dir) / "divergent_field"
    res = run_protocol(CONFIGS / "fig9_11_divergent_field.yaml", n_runs, n_updates=n_updates,
                       seed=seed)
    summary, paths = divergent_field_report(res, out, drake=drake)
    return paths + [write_json(out / "summary.json", summary)]
