"""Where a run config's file paths point (``policy.file``, ``policy.demos.file``, scenes).

The rule is :func:`dsrl_drake.resources.resolve_path` (shared with the scene YAMLs);
re-exported here for the run layer.
"""

from __future__ import annotations

from dsrl_drake.resources import resolve_path

__all__ = ["resolve_path"]
