"""Typed configuration: YAML -> dataclasses, with unknown keys and wrong types rejected.

Every config section is a dataclass; :func:`from_dict` builds it from a plain
dict and raises a ``ValueError`` naming the offending key path
(``"pi2.n_rollouts: expected int, got str 'ten'"``).

Two extensions of plain dataclass fields:

- a nested dataclass with its own ``from_dict(data, where=...)`` classmethod is built
  by it (so it can validate itself, e.g. ``Pi2Config``, keeping the key path);
- ``Annotated[Any, TaggedUnion(...)]`` is a tagged union: the mapping's tag key (e.g.
  ``type``) selects the dataclass that reads it (the scenario of a run config).

:func:`load_yaml` reads ``1e-3`` and ``1e9`` as numbers (PyYAML's YAML 1.1 resolver
wants a dot: ``1.0e-3``).
"""

from __future__ import annotations

import dataclasses
import inspect
import re
import types
import typing
from collections.abc import Callable
from pathlib import Path
from typing import Annotated, Any, Union, get_args, get_origin

import yaml

from dsrl_drake.core.io import write_text

__all__ = ["ConfigError", "TaggedUnion", "YamlLoader", "dump_yaml", "from_dict", "load_yaml",
           "parse_yaml", "to_dict"]


class ConfigError(ValueError):
    """A config key is unknown, missing or of the wrong type."""


@dataclasses.dataclass(frozen=True)
class TaggedUnion:
    """Marker of a tagged-union field: ``Annotated[Any, TaggedUnion("type", lookup)]``.

    Parameters
    ----------
    tag : str
        The key naming the variant (``scenario.type``).
    lookup : callable(str) -> type
        The dataclass of a tag value; raises ``KeyError`` / ``ValueError`` for an
        unknown one (the message is passed on, prefixed by the key path).
    default : str, optional
        The variant when the mapping has no tag key.
    """

    tag: str
    lookup: Callable[[str], type]
    default: str | None = None

    def coerce(self, value: Any, where: str) -> Any:
        """The variant dataclass built from ``value`` (already one: returned as is)."""
        if dataclasses.is_dataclass(value) and not isinstance(value, type):
            return value
        if value is None:
            value = {}
        if not isinstance(value, dict):
            raise ConfigError(f"{where}: expected a mapping, got {type(value).__name__} "
                              f"{value!r}")
        name = value.get(self.tag, self.default)
        if name is None:
            raise ConfigError(f"{where}: missing required key {self.tag!r}")
        try:
            cls = self.lookup(name)
        except (KeyError, ValueError, ImportError) as exc:
            msg = exc.args[0] if exc.args else str(exc)
            raise ConfigError(f"{where}.{self.tag}: {msg}") from None
        allowed = {f.name for f in dataclasses.fields(cls) if f.init}
        unknown = sorted(set(value) - allowed)
        if unknown:
            raise ConfigError(f"{where}.{unknown[0]}: not a key of {self.tag} {name!r} "
                              f"(unknown: {unknown}; allowed: {sorted(allowed)})")
        return _build(cls, value, where)


def _build(cls, value: Any, where: str):
    """A nested dataclass: through its own ``from_dict(data, where=...)`` if it has one."""
    hook = getattr(cls, "from_dict", None)
    if callable(hook) and "where" in _parameters(hook):
        try:
            return hook({} if value is None else value, where=where)
        except ConfigError:
            raise
        except (TypeError, ValueError) as exc:
            msg = str(exc)
            raise ConfigError(msg if msg.startswith(where) else f"{where}: {msg}") from None
    return from_dict(cls, value, where)


def _parameters(fn) -> tuple[str, ...]:
    try:
        return tuple(inspect.signature(fn).parameters)
    except (TypeError, ValueError):  # pragma: no cover - builtins
        return ()


def _type_name(tp) -> str:
    return getattr(tp, "__name__", str(tp))


def _coerce(value: Any, tp, where: str):
    """Check ``value`` against the annotation ``tp`` (a small, strict subset of typing)."""
    origin = get_origin(tp)
    if tp is Any:
        return value
    if origin is Annotated:
        inner, *meta = get_args(tp)
        for m in meta:
            if isinstance(m, TaggedUnion):
                return m.coerce(value, where)
        return _coerce(value, inner, where)
    if origin in (Union, types.UnionType):
        args = get_args(tp)
        if value is None and type(None) in args:
            return None
        errors = []
        for a in args:
            if a is type(None):
                continue
            try:
                return _coerce(value, a, where)
            except ConfigError as exc:
                errors.append(str(exc))
        raise ConfigError(errors[0] if len(errors) == 1 else
                          f"{where}: {value!r} matches none of "
                          f"{[_type_name(a) for a in args]}")
    if origin is typing.Literal:
        if value not in get_args(tp):
            raise ConfigError(f"{where}: must be one of {list(get_args(tp))}, got {value!r}")
        return value
    if origin in (list, tuple):
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{where}: expected a list, got {type(value).__name__} {value!r}")
        args = get_args(tp)
        if origin is tuple and args and args[-1] is not Ellipsis:
            if len(args) != len(value):
                raise ConfigError(f"{where}: expected {len(args)} items, got {len(value)}")
            return tuple(_coerce(v, a, f"{where}[{i}]") for i, (v, a) in
                         enumerate(zip(value, args)))
        inner = args[0] if args else Any
        out = [_coerce(v, inner, f"{where}[{i}]") for i, v in enumerate(value)]
        return tuple(out) if origin is tuple else out
    if origin is dict:
        if not isinstance(value, dict):
            raise ConfigError(f"{where}: expected a mapping, got {type(value).__name__}")
        return dict(value)
    if dataclasses.is_dataclass(tp):
        if isinstance(value, tp):
            return value
        return _build(tp, value, where)
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{where}: expected a number, got {type(value).__name__} "
                              f"{value!r}")
        return float(value)
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{where}: expected int, got {type(value).__name__} {value!r}")
        return value
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{where}: expected true/false, got {value!r}")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{where}: expected a string, got {type(value).__name__} "
                              f"{value!r}")
        return value
    if isinstance(tp, type) and not isinstance(value, tp):
        raise ConfigError(f"{where}: expected {tp.__name__}, got {type(value).__name__}")
    return value


def from_dict[T](cls: type[T], data: Any, where: str = "config") -> T:
    """Build dataclass ``cls`` from ``data``; unknown keys and wrong types raise ConfigError."""
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ConfigError(f"{where}: expected a mapping, got {type(data).__name__} {data!r}")
    hints = typing.get_type_hints(cls, include_extras=True)
    flds = {f.name: f for f in dataclasses.fields(cls) if f.init}
    unknown = sorted(set(data) - set(flds))
    if unknown:
        raise ConfigError(f"{where}: unknown key(s) {unknown}; allowed: {sorted(flds)}")
    kwargs = {}
    for name, f in flds.items():
        if name in data:
            kwargs[name] = _coerce(data[name], hints[name], f"{where}.{name}")
        elif f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
            raise ConfigError(f"{where}: missing required key {name!r}")
    try:
        return cls(**kwargs)
    except (TypeError, ValueError) as exc:
        if isinstance(exc, ConfigError):
            raise
        raise ConfigError(f"{where}: {exc}") from None


def to_dict(obj) -> Any:
    """Dataclass (nested) -> plain dict/list values suitable for YAML/JSON.

    Only ``init`` fields are written (derived ``init=False`` fields are not config
    keys), so :func:`from_dict` reads the result back.
    """
    if dataclasses.is_dataclass(obj):
        return {f.name: to_dict(getattr(obj, f.name)) for f in dataclasses.fields(obj)
                if f.init}
    if isinstance(obj, (list, tuple)):
        return [to_dict(v) for v in obj]
    if isinstance(obj, dict):
        return {k: to_dict(v) for k, v in obj.items()}
    if hasattr(obj, "tolist"):
        return obj.tolist()
    return obj


class YamlLoader(yaml.SafeLoader):
    """PyYAML's safe loader that also reads ``1e-3``, ``1e9``, ``-2E+5`` as floats.

    YAML 1.1 (PyYAML) requires a dot in a float (``1.0e-3``); YAML 1.2 and every
    reader of a config expect the plain exponent form to be a number too.
    """


YamlLoader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?(?:[0-9][0-9_]*)(?:\.[0-9_]*)?[eE][-+]?[0-9]+$"),
    list("-+0123456789"))


def parse_yaml(text: str, where: str = "<string>") -> Any:
    """YAML text -> plain data (safe, with :class:`YamlLoader`'s exponent floats)."""
    try:
        return yaml.load(text, Loader=YamlLoader)  # noqa: S506 - a SafeLoader subclass
    except yaml.YAMLError as exc:
        raise ConfigError(f"{where}: invalid YAML: {exc}") from None


def load_yaml(path: str | Path) -> dict:
    """Read a YAML mapping (safe loader), with clear errors for missing/invalid files."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"config file not found: {path}")
    data = parse_yaml(path.read_text(), str(path))
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: the config must be a mapping at top level")
    return data


def dump_yaml(data: dict, path: str | Path) -> Path:
    """Write ``data`` as YAML atomically (through :func:`dsrl_drake.core.io.write_text`)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    return write_text(path, yaml.safe_dump(to_dict(data), sort_keys=False))
