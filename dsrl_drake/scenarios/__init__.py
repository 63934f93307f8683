"""Scenarios: functions that build named Drake Diagrams from the systems in ``systems/``.

A scenario exposes which Context parameter holds theta, how to reset to an initial
state, and which loggers give the trajectory the task needs.

- ``reference_2d``: GMR policy + reference integrator (Rey Sec. 3-4).
- ``point_mass``: + variable impedance controller, planar point mass, disturbances (Sec. 5).
- ``digging``: + Cartesian impedance controller, iiwa, shovel, hydroelastic gravel (Sec. 6).
- ``joint_pd``: DMP + variable-gain PD on the 3-DOF arm or the iiwa (Buchli).
"""

from dsrl_drake.scenarios.reference_2d import (
    ReferenceDiagram,
    build_reference_diagram,
    simulate_reference,
)

__all__ = ["ReferenceDiagram", "build_reference_diagram", "simulate_reference"]
