"""Test-only backends for the parallel backends' failure paths.

Spawned pool workers and Ray actors import the factory by name
(``"support.flaky:build_flaky_backend"``): pool workers inherit the parent's
``sys.path`` (which holds ``tests/`` under pytest); Ray actors are given it with
``RayBackend(..., sys_path=[TESTS_DIR])``.

:class:`FlakyBackend` wraps a real backend and misbehaves on sentinel values of
``theta[0]`` (checked over the whole chunk before anything runs):

- :data:`DIE` (666): the worker process dies (``os._exit(1)``), every time;
- :data:`DIE_ONCE` (444): dies the first time only (a marker file in ``once_dir``);
- :data:`RAISE` (777): ``run`` raises ``RuntimeError``, every time;
- :data:`RAISE_ONCE` (333): raises the first time only;
- :data:`DIVERGE` (555): the rollout comes back non-finite (``x`` NaN), unflagged.

It also adds ``extras["seed_noise"] (N, 4)``, drawn from ``seeds[r]`` alone, so
tests see that every rollout gets its own seed whatever the chunking.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from dsrl_drake.learning.costs import TrajectoryBatch
from dsrl_drake.rollouts.spec import BackendSpec

#: The folder that must be on a worker's ``sys.path`` for ``support.flaky`` to import.
TESTS_DIR = str(Path(__file__).resolve().parent.parent)

DIE, DIE_ONCE, RAISE, RAISE_ONCE, DIVERGE = 666.0, 444.0, 777.0, 333.0, 555.0


class FlakyBackend:
    """A backend that fails on purpose (see the module docstring).

    Parameters
    ----------
    inner : backend
        The real backend (built from a spec).
    once_dir : str, optional
        Directory of the marker files of the ``*_ONCE`` sentinels.
    """

    def __init__(self, inner: Any, once_dir: str | None = None) -> None:
        self.inner = inner
        self.n_params = inner.n_params
        self.once_dir = once_dir

    def _first_time(self, tag: str) -> bool:
        if self.once_dir is None:
            return True
        marker = Path(self.once_dir) / tag
        try:
            fd = os.open(marker, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
        except FileExistsError:
            return False
        os.close(fd)
        return True

    def run(self, thetas, seeds=None, situations=None) -> TrajectoryBatch:
        thetas = np.asarray(thetas, dtype=float)
        first = thetas[:, 0]
        if np.any(first == DIE):
            os._exit(1)
        if np.any(first == DIE_ONCE) and self._first_time("die_once"):
            os._exit(1)
        if np.any(first == RAISE):
            raise RuntimeError("FlakyBackend: theta[0] == RAISE")
        if np.any(first == RAISE_ONCE) and self._first_time("raise_once"):
            raise RuntimeError("FlakyBackend: theta[0] == RAISE_ONCE (first time)")
        tb = self.inner.run(thetas, seeds, situations)
        tb.x[first == DIVERGE] = np.nan  # a non-finite state the backend did not flag
        if seeds is not None:
            tb.extras["seed_noise"] = np.stack(
                [np.random.default_rng(int(s)).normal(size=4) for s in seeds])
        return tb

    def close(self) -> None:
        self.inner.close()


def build_flaky_backend(inner: BackendSpec, once_dir: str | None = None) -> FlakyBackend:
    """Factory of :class:`FlakyBackend` (for :class:`BackendSpec`)."""
    return FlakyBackend(inner.build(), once_dir)


def flaky_spec(inner: BackendSpec, once_dir: str | os.PathLike | None = None) -> BackendSpec:
    """A spec of :class:`FlakyBackend` around ``inner``."""
    return BackendSpec("support.flaky:build_flaky_backend",
                       dict(inner=inner, once_dir=None if once_dir is None else str(once_dir)),
                       n_params=inner.n_params, name=f"flaky[{inner.name}]")


def build_broken_backend() -> Any:
    """A factory that always fails (tests that build errors are raised, not retried)."""
    raise ValueError("build_broken_backend: this backend cannot be built")
