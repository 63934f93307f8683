"""Scenarios: functions that build named Drake Diagrams from the systems in ``systems/``.

A scenario exposes which Context parameter holds theta, how to reset to an initial
state, and which loggers give the trajectory the task needs.
"""

from .reference_2d import ReferenceDiagram, build_reference_diagram, simulate_reference

__all__ = ["ReferenceDiagram", "build_reference_diagram", "simulate_reference"]
