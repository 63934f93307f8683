"""evaluation layer: the LASA benchmark harness and its metrics (numpy, no Drake).

- :mod:`~dsrl_drake.evaluation.metrics`: trajectory and dynamical-system metrics (RMSE,
  the SEDS velocity error, DTW, Fréchet, swept area, grid convergence, time to converge);
- :mod:`~dsrl_drake.evaluation.lasa`: the harness (preprocessing, leave-one-out protocol,
  the :class:`~dsrl_drake.evaluation.lasa.Method` interface and its GMR / SEDS / DMP
  implementations, resumable per-shape runs over a process pool, the summary table);
- :mod:`~dsrl_drake.evaluation.stats`: claims as statistics (exact sign-flip tests, Holm,
  intersection-union tests, one- and two-level bootstrap CIs, verdicts);
- :mod:`~dsrl_drake.evaluation.digging`: where the blade meets the gravel (bed surface,
  tip depth, the stiffness per phase of a scoop).

The top of the numpy layers: it may import core, demos, policies, learning, plants and
rollouts. The names below are imported on first use (PEP 562).
"""

from __future__ import annotations

from dsrl_drake.core.lazy import lazy_exports

#: Public name -> the module of this package that defines it.
_EXPORTS: dict[str, str] = {
    **dict.fromkeys(("SEDS_EDOT_EPS", "SEDS_EDOT_Q", "SEDS_EDOT_R", "dtw_distance",
                     "frechet_distance", "grid_convergence", "grid_starts", "position_rmse",
                     "seds_velocity_error", "swept_area", "time_to_converge",
                     "trajectory_convergence", "trajectory_distances", "velocity_mse"),
                    "metrics"),
    **dict.fromkeys(("DEFAULT_METHODS", "METHODS", "PREPROCESSING", "SUMMARY_METRICS",
                     "BenchmarkConfig", "DmpMethod", "DmpModel", "GmrEmMethod",
                     "GmrFamilyMethod", "Method", "SedsMethod", "best_stable_method",
                     "gmm_bic", "lasa_demos", "load_shape_result", "make_methods",
                     "run_benchmark", "run_shape", "subsample", "summarize",
                     "summary_markdown"), "lasa"),
    **dict.fromkeys(("bootstrap_ci", "crossed_bootstrap_ci", "holm", "intersection_union",
                     "sign_flip_test", "smallest_sign_flip_p", "tost_paired", "verdict"),
                    "stats"),
    **dict.fromkeys(("PHASES", "blade_depth", "blade_points", "deepest", "phase_means",
                     "surface_profile", "time_bins"), "digging"),
}

__all__ = sorted(_EXPORTS)

__getattr__, __dir__ = lazy_exports(
    globals(), {name: f"{__name__}.{module}" for name, module in _EXPORTS.items()})
