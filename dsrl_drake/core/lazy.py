"""Lazy imports: package exports imported on first use, objects named ``"module:attr"``."""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping
from typing import Any

__all__ = ["check_import_path", "import_object", "lazy_exports"]


def lazy_exports(namespace: dict[str, Any], where: Mapping[str, str]
                 ) -> tuple[Callable[[str], Any], Callable[[], list[str]]]:
    """The module ``__getattr__`` and ``__dir__`` of a package with lazy exports.

    Parameters
    ----------
    namespace
        The package's ``globals()``; a name once imported is stored there, so later
        look-ups skip ``__getattr__``.
    where
        Exported name -> absolute name of the module that defines it.

    Usage: ``__getattr__, __dir__ = lazy_exports(globals(), {"Foo": "pkg.foo"})``.
    """
    package = namespace["__name__"]

    def __getattr__(name: str) -> Any:
        module = where.get(name)
        if module is None:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        value = getattr(importlib.import_module(module), name)
        namespace[name] = value
        return value

    def __dir__() -> list[str]:
        return sorted(set(namespace) | set(where))

    return __getattr__, __dir__


def check_import_path(path: str, what: str = "object") -> str:
    """``path`` if it has the form ``"package.module:attr"``; else ``ValueError``.

    ``what`` names the value in the message (e.g. ``"factory"``, ``"replayer"``).
    """
    if not isinstance(path, str):
        raise TypeError(f"{what} must be a 'package.module:attr' string, got "
                        f"{type(path).__name__}")
    module, sep, attr = path.partition(":")
    if not sep or not module or not attr:
        raise ValueError(f"{what} must be 'package.module:attr', got {path!r}")
    return path


def import_object(path: str, what: str = "object") -> Any:
    """The object named ``"package.module:attr"`` (``attr`` may be dotted).

    Raises ``ValueError`` for a malformed name and ``ImportError`` ("cannot import
    ..." / "... has no attribute ...") when the module or attribute is missing;
    ``what`` names the value in the messages.
    """
    module, _, attr = check_import_path(path, what).partition(":")
    try:
        obj: Any = importlib.import_module(module)
    except ImportError as exc:
        raise ImportError(f"{what} {path!r}: cannot import {module!r}: {exc}") from exc
    for part in attr.split("."):
        try:
            obj = getattr(obj, part)
        except AttributeError:
            raise ImportError(f"{what} {path!r}: module {module!r} has no attribute "
                              f"{attr!r}") from None
    return obj
