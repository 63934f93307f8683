"""plants layer: numpy models of the controlled plants (no Drake).

- :mod:`~dsrl_drake.plants.point_mass`: the impedance-controlled point mass (Rey Sec. 5.2):
  impedance law, plant step and the one time loop / batched simulator, with its
  configuration (:mod:`~dsrl_drake.plants.point_mass_config`) and disturbances
  (:mod:`~dsrl_drake.plants.force_fields`, Rey Eq. (50), Sec. 5.4);
- :mod:`~dsrl_drake.plants.cartesian`: the planar Cartesian impedance law (Rey Sec. 6),
  with :mod:`~dsrl_drake.plants.cartesian_kinematics` and
  :mod:`~dsrl_drake.plants.cartesian_gains`;
- :mod:`~dsrl_drake.plants.comparison`: DMP and GMR reference families on one point mass;
- :mod:`~dsrl_drake.plants.joint_pd`: the joint-space variable-gain PD (Buchli Eq. (20));
- :mod:`~dsrl_drake.plants.digging`: the scripted digging teacher;
- :mod:`~dsrl_drake.plants.fixtures`: detent and friction models of the fixtures.

``clamp_stiffness`` exists in both :mod:`~dsrl_drake.plants.point_mass` and
:mod:`~dsrl_drake.plants.cartesian` (different contracts); import it from its module.

The names below are imported on first use (PEP 562), so importing one plant module
does not import the others.
"""

from __future__ import annotations

from dsrl_drake.core.lazy import lazy_exports

#: Public name -> the module of this package that defines it.
_EXPORTS: dict[str, str] = {
    **dict.fromkeys(("DAMPING_MODES", "GAIN_NAMES", "INERTIA_MODES", "SPATIAL_TO_TASK",
                     "TASK_NAMES", "CartesianImpedanceGains", "ImpedanceMatrices",
                     "ImpedanceResult", "cartesian_impedance_torque", "modal_frequencies",
                     "nullspace_projector", "planar_pose", "planar_rotation", "rotation_error",
                     "rotation_log", "settling_time", "task_error", "task_impedance",
                     "task_inertia", "task_jacobian", "task_stiffness", "task_velocity"),
                    "cartesian"),
    "CartesianGainFields": "cartesian_gains",
    **dict.fromkeys(("DmpFamily", "GmrFamily", "GoalShift", "Hold", "Perturbation", "PlantSpec",
                     "PointMassBackend", "Push", "goal_error", "markdown_table",
                     "simulate_point_mass", "summarize", "task_for",
                     "with_constant_stiffness"), "comparison"),
    **dict.fromkeys(("GRAVITY", "TEACHER_VARIATION", "ScoopParams", "level_fill_weight",
                     "load_digging_demos", "save_digging_demos", "scripted_scoop", "teacher_demos",
                     "teacher_params"), "digging"),
    **dict.fromkeys(("detent_energy", "detent_torque", "regularized_coulomb"), "fixtures"),
    **dict.fromkeys(("NumpyDmpBackend", "variable_gain_pd_torque"), "joint_pd"),
    **dict.fromkeys(("STIFFNESS_MODES", "DivergentFieldSpec", "HalfPlaneSpec", "ImpedanceLoop",
                     "PointMassConfig", "ReferenceSource", "Situation", "check_stiffness_bounds",
                     "critical_damping", "divergent_force", "expand_situations",
                     "expand_stiffness", "half_plane_force", "half_plane_force_unchecked",
                     "impedance_force", "impedance_force_unchecked", "nearest_point_on_polyline",
                     "nearest_point_unchecked", "point_mass_step", "point_mass_step_unchecked",
                     "polyline_segments", "run_impedance_loop", "simulate_impedance",
                     "stiffness_mode_of"), "point_mass"),
}

__all__ = sorted(_EXPORTS)

__getattr__, __dir__ = lazy_exports(
    globals(), {name: f"{__name__}.{module}" for name, module in _EXPORTS.items()})
