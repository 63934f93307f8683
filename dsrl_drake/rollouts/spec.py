"""A picklable recipe of a rollout backend: an importable factory plus plain data.

Drake diagrams cannot be pickled, so a parallel backend never ships a backend
to its workers. It ships a :class:`BackendSpec` -- an importable factory plus
plain data (policy arrays, frozen config dataclasses, start states) -- once per
worker; each worker builds its backend from it once (``spec.build()``, ~60 ms
for an iiwa diagram) and keeps it for its whole life, so a rollout costs only a
Context reset.

Adding a scenario
-----------------
Write a top-level factory taking plain data and returning a backend, e.g.
``def build_digging_backend(policy: dict, cfg: dict, beds: list) -> DiggingBackend``
in the scenario module, and give the backend a ``worker_spec()`` method returning
``BackendSpec("dsrl_drake.scenarios.digging:build_digging_backend", {...},
n_params=...)``. This layer never imports a scenario: the factory is named by a
string (or passed as a callable) and imported in the worker.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

from dsrl_drake.core.checks import check_int
from dsrl_drake.core.lazy import check_import_path, import_object
from dsrl_drake.rollouts.base import RolloutBackend

__all__ = ["BackendSpec"]


@dataclass(frozen=True)
class BackendSpec:
    """How to build a backend inside a worker: an importable factory and plain data.

    Parameters
    ----------
    factory : str or callable
        ``"package.module:function"`` or a top-level function (pickled by
        reference, so it must be importable in the worker: no lambdas, no
        nested functions).
    kwargs : mapping
        Keyword arguments of the factory: plain, picklable data (arrays, dicts,
        lists, dataclasses) -- never a Drake object.
    n_params : int, optional
        Length of theta, so the parent can validate thetas without building the
        backend; if None it is asked from a worker on first use.
    name : str
        For messages.

    Examples
    --------
    >>> spec = backend.worker_spec()   # doctest: +SKIP
    >>> twin = spec.build()    # in-process; a pool calls this in each worker
    """

    factory: str | Callable[..., Any]
    kwargs: Mapping[str, Any] = field(default_factory=dict)
    n_params: int | None = None
    name: str = ""

    def __post_init__(self) -> None:
        f = self.factory
        if isinstance(f, str):
            check_import_path(f, "factory")
        elif callable(f):
            qual = getattr(f, "__qualname__", "")
            if not qual or "<" in qual or not getattr(f, "__module__", None):
                raise ValueError(f"factory must be an importable top-level callable, got {f!r} "
                                 "(no lambdas or nested functions: workers import it by name)")
        else:
            raise TypeError(f"factory must be a 'package.module:attr' string or a callable, got "
                            f"{type(f).__name__}")
        if not isinstance(self.kwargs, Mapping):
            raise TypeError(f"kwargs must be a mapping, got {type(self.kwargs).__name__}")
        object.__setattr__(self, "kwargs", dict(self.kwargs))
        if self.n_params is not None:
            object.__setattr__(self, "n_params", check_int("n_params", self.n_params,
                                                           minimum=1))
        if not self.name:
            object.__setattr__(self, "name", self.factory_path)

    @property
    def factory_path(self) -> str:
        """The factory as ``"module:qualname"``."""
        f = self.factory
        return f if isinstance(f, str) else f"{f.__module__}:{f.__qualname__}"

    def resolve(self) -> Callable[..., Any]:
        """The factory callable (imported if given as a string)."""
        if callable(self.factory):
            return self.factory
        obj = import_object(self.factory, "BackendSpec factory")
        if not callable(obj):
            raise TypeError(f"BackendSpec factory {self.factory!r} is not callable")
        return obj

    def build(self) -> RolloutBackend:
        """Construct the backend (in the calling process)."""
        backend = self.resolve()(**self.kwargs)
        if not callable(getattr(backend, "run", None)):
            raise TypeError(f"{self.factory_path} returned {type(backend).__name__}, which has "
                            "no run(thetas, seeds, situations) method")
        n = getattr(backend, "n_params", None)
        if self.n_params is not None and n is not None and int(n) != self.n_params:
            raise ValueError(f"spec {self.name!r} says n_params = {self.n_params} but the "
                             f"backend has {n}")
        return backend

