"""Scenarios: named Drake Diagrams built from the systems in ``systems/``, and their backends.

A scenario exposes which Context parameter holds theta, how to reset to an initial
state, which loggers give the trajectory the task needs, and a backend
``run(thetas, seeds=None, situations=None)`` with a picklable ``worker_spec()``.

- ``reference_2d``: GMR policy + reference integrator (Rey Sec. 3-4).
- ``point_mass``: + variable impedance controller, planar point mass, disturbances (Sec. 5).
- ``digging``: + Cartesian impedance controller, iiwa, shovel, hydroelastic gravel (Sec. 6).
- ``joint_pd``: DMP + variable-gain PD on the 3-DOF arm or the iiwa (Buchli);
  ``switch_door``: its light-switch and door environments.
- ``side_by_side``: the iiwa task-space scenario comparing both policy families.
- ``models``: loading our SDFs and directives.

Names are imported on first use, so importing one scenario module does not build
the others.
"""

from __future__ import annotations

from dsrl_drake.core.lazy import lazy_exports

_EXPORTS: dict[str, tuple[str, ...]] = {
    "reference_2d": ("DrakeReferenceBackend", "ReferenceDiagram", "build_reference_backend",
                     "build_reference_diagram", "simulate_reference"),
    "point_mass": ("DrakePointMassBackend", "NumpyPointMassBackend", "PointMassDiagram",
                   "build_point_mass_backend", "build_point_mass_diagram",
                   "simulate_point_mass"),
    "joint_pd": ("DrakeJointPdBackend", "JointPdConfig", "JointPdDiagram", "JointPdEnvironment",
                 "build_joint_pd_backend", "build_joint_pd_diagram", "simulate_joint_pd"),
    "switch_door": ("DoorConfig", "DoorEnvironment", "LightSwitchEnvironment", "SwitchConfig"),
    "side_by_side": ("DrakeIiwaTaskBackend", "IiwaTaskSpec", "build_iiwa_task_diagram",
                     "simulate_iiwa_task"),
    "digging": ("DiggingBackend", "DiggingConfig", "DiggingDiagram", "build_digging_diagram",
                "load_digging_config", "settle_bed"),
    "models": ("IiwaShovel", "load_iiwa_shovel", "make_control_plant"),
}
_WHERE = {name: f"{__name__}.{mod}" for mod, names in _EXPORTS.items() for name in names}

__all__ = sorted(_WHERE)

__getattr__, __dir__ = lazy_exports(globals(), _WHERE)
