"""Import the scripts of ``experiments/`` as modules (they are not a package)."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path
from types import ModuleType

#: The repository's ``experiments/`` folder.
EXP = Path(__file__).resolve().parents[2] / "experiments"


def load_experiment(name: str, keep_path: bool = False) -> ModuleType:
    """``experiments/<name>.py`` executed as module ``name`` and registered in
    ``sys.modules`` (dataclasses look their module up), with ``experiments/`` on
    ``sys.path`` while it runs (its ``_buchli``, ``_cli`` imports), or kept there with
    ``keep_path``."""
    sys.path.insert(0, str(EXP))
    try:
        spec = importlib.util.spec_from_file_location(name, EXP / f"{name}.py")
        mod = importlib.util.module_from_spec(spec)
        sys.modules[name] = mod
        spec.loader.exec_module(mod)
        return mod
    finally:
        if not keep_path:
            sys.path.remove(str(EXP))
