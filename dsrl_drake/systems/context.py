"""Context helpers shared by the LeafSystems."""

from __future__ import annotations

from collections.abc import Mapping

from pydrake.systems.framework import Context, System

__all__ = ["own_context", "sub_contexts"]


def own_context(system: System, context: Context) -> Context:
    """``system``'s own Context, given either it or the root Context of a Diagram.

    The own context is checked first (cheap); a root context takes the exception
    path (~0.1 ms), so per-rollout code should keep the subcontext
    (``GetMyMutableContextFromRoot``).
    """
    try:
        system.ValidateContext(context)
    except RuntimeError:
        return system.GetMyMutableContextFromRoot(context)
    return context


def sub_contexts(root: Context, systems: Mapping[str, System | None]) -> dict[str, Context]:
    """Each named system's mutable sub-context of the Diagram's ``root`` Context (``None``
    entries skipped), looked up once: setting values through them costs microseconds."""
    return {k: s.GetMyMutableContextFromRoot(root) for k, s in systems.items() if s is not None}
