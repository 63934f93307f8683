"""The files dsrl_drake ships: models, diagrams, experiment configs and data.

The repository keeps them at its top (``models/``, ``diagrams/``, ``experiments/``,
``data/``); ``pyproject.toml`` maps each folder into this package
(``dsrl_drake.resources.models = models``, ...), so an editable checkout and a
non-editable wheel find them the same way, from any working directory.

>>> from dsrl_drake.resources import resource_path
>>> resource_path("models", "iiwa14_primitive.sdf").is_file()
True
"""

from __future__ import annotations

import importlib.util
import os
from pathlib import Path

__all__ = ["RESOURCE_KINDS", "config_path", "package_root", "resolve_path", "resource_dir",
           "resource_path", "shipped_configs"]

#: The resource folders and the repository folder each one maps.
RESOURCE_KINDS = ("models", "diagrams", "experiments", "data")


def resource_dir(kind: str) -> Path:
    """The folder of a resource kind: ``"models"``, ``"diagrams"``, ``"experiments"``, ``"data"``.

    Raises
    ------
    ValueError
        For an unknown kind.
    FileNotFoundError
        When the installation lacks the folder (a broken install).
    """
    if kind not in RESOURCE_KINDS:
        raise ValueError(f"unknown resource kind {kind!r}; one of {RESOURCE_KINDS}")
    spec = importlib.util.find_spec(f"{__name__}.{kind}")
    locations = [] if spec is None else list(spec.submodule_search_locations or [])
    for loc in locations:
        if Path(loc).is_dir():
            return Path(loc)
    raise FileNotFoundError(f"dsrl_drake's {kind!r} resources are not installed "
                            f"(package {__name__}.{kind} not found); reinstall dsrl-drake")


def package_root() -> Path:
    """The folder holding every resource kind side by side (``models/``, ``data/``, ...).

    The repository root in a checkout, ``dsrl_drake/resources`` in an installed wheel;
    Drake's ``package://dsrl_drake/`` and repository-relative paths in configs
    (``data/digging/beds/bed_0.npz``) resolve against it.
    """
    return resource_dir("models").parent


def resource_path(kind: str, *parts: str) -> Path:
    """A file or folder inside a resource kind, e.g. ``resource_path("models", "door.sdf")``.

    Raises ``FileNotFoundError`` naming the path when it does not exist.
    """
    path = resource_dir(kind).joinpath(*parts)
    if not path.exists():
        raise FileNotFoundError(f"no shipped resource {kind}/{'/'.join(parts)} (looked at {path})")
    return path


def resolve_path(path: str | os.PathLike, base: str | os.PathLike | None = None) -> Path:
    """Where a config's file path points: the one rule for run configs and scene YAMLs.

    In order: an absolute path as it is; ``base / path`` (``base``: the config file's
    folder) if that exists; ``path`` itself if it exists relative to the working
    directory; ``package_root() / path`` (the shipped ``data/...``, ``diagrams/...``) if
    that exists; else ``path`` as given, so the caller's "not found" error names it.
    """
    path = Path(path)
    if path.is_absolute():
        return path
    if base is not None and (Path(base) / path).exists():
        return Path(base) / path
    if path.exists():
        return path
    if (package_root() / path).exists():
        return package_root() / path
    return path


def shipped_configs() -> list[str]:
    """Names of the shipped experiment configs (``experiments/configs/<name>.yaml``)."""
    return sorted(p.stem for p in (resource_dir("experiments") / "configs").glob("*.yaml"))


def config_path(name: str) -> Path:
    """A shipped experiment config by name (``"fig2_nshape"``) or file name.

    Raises ``FileNotFoundError`` listing the shipped names when there is none.
    """
    stem = name[:-5] if name.endswith(".yaml") else name
    path = resource_dir("experiments") / "configs" / f"{stem}.yaml"
    if not path.is_file():
        raise FileNotFoundError(f"no shipped config {name!r}; shipped: "
                                f"{', '.join(shipped_configs())}")
    return path
