"""Where a run config's file paths point (``policy.file``, ``policy.demos.file``, scenes)."""

from __future__ import annotations

import os
from pathlib import Path

from dsrl_drake.resources import package_root

__all__ = ["resolve_path"]


def resolve_path(file: str | os.PathLike, base: str | os.PathLike | None = None) -> Path:
    """A config's file path: as given if absolute or present, else relative to ``base``
    (the config file's folder), else to the shipped resources
    (:func:`dsrl_drake.resources.package_root`); unresolved: as given."""
    path = Path(file)
    if path.is_absolute() or path.exists():
        return path
    for root in (base, package_root()):
        if root is not None and (Path(root) / path).exists():
            return Path(root) / path
    return path
