"""Context helpers shared by the LeafSystems."""

from __future__ import annotations

from pydrake.systems.framework import Context, System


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
