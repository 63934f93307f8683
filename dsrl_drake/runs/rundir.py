"""A run directory: the one reader and writer of its layout.

::

    config.yaml          the run config (as loaded; resuming reads it back)
    versions.json        dsrl-drake, drake, numpy and scipy versions (at creation)
    checkpoint.npz       learner state after the last update (arrays + "__json__")
    thetas.npz           "thetas" (n_done + 1, P): row 0 initial, row u+1 after update u
    history.json / .csv  one record per update
    policy_initial.npz   the initial policy (policy_final.npz: the learned one)
    demos.npz            the demonstrations the initial policy was fitted to
    summary.json         final numbers (with the versions)
    evaluation.npz       digging: initial and final policy on every bed
    trajectories.npz     noiseless initial / final trajectories
    *.png                figures (:meth:`RunDir.figure`)

Every write goes through :mod:`dsrl_drake.core.io` (a unique temporary file in the
directory, renamed over the target), so a killed run leaves each file old or new,
never partial; resuming repairs a kill between two of the writes.
"""

from __future__ import annotations

import importlib.metadata
import json
import os
from pathlib import Path
from typing import Any

import numpy as np

from dsrl_drake.core.config import dump_yaml, load_yaml
from dsrl_drake.core.io import jsonable, load_npz, write_csv, write_json, write_npz

__all__ = ["RunDir", "load_thetas", "package_versions"]

#: Distributions whose versions every run directory records.
VERSIONED = ("dsrl-drake", "drake", "numpy", "scipy")


def package_versions() -> dict[str, str | None]:
    """Installed versions of dsrl-drake, drake, numpy and scipy (None: not installed)."""
    out: dict[str, str | None] = {}
    for dist in VERSIONED:
        try:
            out[dist] = importlib.metadata.version(dist)
        except importlib.metadata.PackageNotFoundError:
            out[dist] = None
    return out


class RunDir:
    """The files of one learning run (see the module docstring for the layout).

    Parameters
    ----------
    path : path
        The directory (need not exist yet; :meth:`create` makes it).
    """

    CONFIG = "config.yaml"
    VERSIONS = "versions.json"
    CHECKPOINT = "checkpoint.npz"
    THETAS = "thetas.npz"
    HISTORY_JSON = "history.json"
    HISTORY_CSV = "history.csv"
    DEMOS = "demos.npz"
    SUMMARY = "summary.json"
    EVALUATION = "evaluation.npz"
    TRAJECTORIES = "trajectories.npz"
    POLICY_KINDS = ("initial", "final")

    def __init__(self, path: str | os.PathLike) -> None:
        self.path = Path(path)

    def __repr__(self) -> str:
        return f"RunDir({str(self.path)!r})"

    def __fspath__(self) -> str:
        return str(self.path)

    def file(self, name: str) -> Path:
        """The path of a file in the directory."""
        return self.path / name

    # ------------------------------------------------------------ open / create
    @classmethod
    def create(cls, path: str | os.PathLike, config_data: dict) -> RunDir:
        """A new run directory holding ``config.yaml`` and ``versions.json``.

        Raises ``FileExistsError`` if ``path`` already holds a started run.
        """
        rd = cls(path)
        if rd.has_checkpoint():
            raise FileExistsError(f"{rd.path} already holds a run; resume it with "
                                  f"`dsrl learn --resume {rd.path}` or choose another --out")
        rd.path.mkdir(parents=True, exist_ok=True)
        dump_yaml(config_data, rd.file(cls.CONFIG))
        write_json(rd.file(cls.VERSIONS), package_versions(), newline=False)
        return rd

    @classmethod
    def open(cls, path: str | os.PathLike) -> RunDir:
        """An existing run directory (it must hold ``config.yaml``)."""
        rd = cls(path)
        if not rd.file(cls.CONFIG).is_file():
            raise FileNotFoundError(f"not a run directory (no config.yaml): {rd.path}")
        return rd

    # ------------------------------------------------------------------ config
    def load_config_data(self) -> dict:
        """``config.yaml`` as plain data."""
        return load_yaml(self.file(self.CONFIG))

    def load_config(self):
        """The validated :class:`~dsrl_drake.runs.config.RunConfig` (paths resolve here)."""
        from dsrl_drake.runs.config import load_config

        return load_config(self.file(self.CONFIG))

    def versions(self) -> dict:
        """The versions recorded at creation (``{}`` for a directory without them)."""
        p = self.file(self.VERSIONS)
        return json.loads(p.read_text()) if p.is_file() else {}

    # -------------------------------------------------------------- checkpoint
    def has_checkpoint(self) -> bool:
        """True once the run has done an update."""
        return self.file(self.CHECKPOINT).is_file()

    def save_checkpoint(self, state: dict) -> Path:
        """Learner state -> npz (arrays) + JSON (everything else), atomically, no pickle."""
        arrays = {k: v for k, v in state.items() if isinstance(v, np.ndarray)}
        rest = {k: v for k, v in state.items() if not isinstance(v, np.ndarray)}
        arrays["__json__"] = np.array(json.dumps(jsonable(rest)))
        return write_npz(self.file(self.CHECKPOINT), **arrays)

    def load_checkpoint(self) -> dict:
        """The learner state of :meth:`save_checkpoint` (``Pi2Learner.from_state``)."""
        z = load_npz(self.file(self.CHECKPOINT))
        meta = z.pop("__json__", None)
        if meta is not None:
            z.update(json.loads(str(meta)))
        return z

    # ------------------------------------------------------------------ thetas
    def write_thetas(self, rows: np.ndarray) -> Path:
        """Replace ``thetas.npz`` by ``rows (n, P)``."""
        return write_npz(self.file(self.THETAS), thetas=np.asarray(rows, float))

    def append_theta(self, theta: np.ndarray) -> Path:
        """Append the theta after an update (row u+1; row 0 = initial)."""
        rows = load_npz(self.file(self.THETAS))["thetas"]
        return self.write_thetas(np.vstack([rows, np.asarray(theta, float)[None]]))

    def load_thetas(self) -> np.ndarray:
        """``(n_updates_done + 1, P)``: the initial theta and the theta after each update."""
        path = self.file(self.THETAS)
        if not path.is_file():
            raise FileNotFoundError(f"no thetas.npz in run directory {self.path}")
        return load_npz(path)["thetas"]

    # ----------------------------------------------------------------- history
    def write_history(self, history: list[dict]) -> None:
        """history.json and history.csv (one row per update)."""
        write_json(self.file(self.HISTORY_JSON), history, newline=False)
        if history:
            write_csv(self.file(self.HISTORY_CSV), history)

    def load_history(self) -> list[dict]:
        """The update records (``[]`` before the first update)."""
        p = self.file(self.HISTORY_JSON)
        return json.loads(p.read_text()) if p.is_file() else []

    # ------------------------------------------------------- policies and demos
    def policy_path(self, kind: str) -> Path:
        """``policy_initial.npz`` or ``policy_final.npz``."""
        if kind not in self.POLICY_KINDS:
            raise ValueError(f"policy kind must be one of {self.POLICY_KINDS}, got {kind!r}")
        return self.file(f"policy_{kind}.npz")

    def save_policy(self, kind: str, policy) -> Path:
        """Write a :class:`~dsrl_drake.policies.gmr.GmrPolicy` as ``policy_<kind>.npz``."""
        return write_npz(self.policy_path(kind), **policy.to_arrays())

    def has_policy(self, kind: str) -> bool:
        """Whether ``policy_<kind>.npz`` exists."""
        return self.policy_path(kind).is_file()

    def policy(self, kind: str = "initial"):
        """The stored ``policy_<kind>.npz`` as a GmrPolicy."""
        from dsrl_drake.policies.gmr import GmrPolicy

        return GmrPolicy.load(self.policy_path(kind))

    def save_demos(self, demos) -> Path:
        """Write the demonstrations (``demos.npz``)."""
        return demos.save(self.file(self.DEMOS))  # Demonstrations.save writes atomically

    def demos(self):
        """The stored demonstrations, or None."""
        from dsrl_drake.demos.demonstrations import Demonstrations

        p = self.file(self.DEMOS)
        return Demonstrations.load(p) if p.is_file() else None

    # ----------------------------------------------------------------- outputs
    def write_summary(self, summary: dict) -> Path:
        """``summary.json`` (the package versions added under ``versions``)."""
        return write_json(self.file(self.SUMMARY), {**summary, "versions": package_versions()},
                          newline=False)

    def load_summary(self) -> dict:
        """``summary.json`` of a finished run."""
        return json.loads(self.file(self.SUMMARY).read_text())

    def write_evaluation(self, **arrays: Any) -> Path:
        """``evaluation.npz`` (the digging per-bed evaluation)."""
        return write_npz(self.file(self.EVALUATION), **arrays)

    def load_evaluation(self) -> dict[str, np.ndarray]:
        """The arrays of ``evaluation.npz``."""
        return load_npz(self.file(self.EVALUATION))

    def write_trajectories(self, **arrays: Any) -> Path:
        """``trajectories.npz`` (noiseless initial / final trajectories)."""
        return write_npz(self.file(self.TRAJECTORIES), **arrays)

    def load_trajectories(self) -> dict[str, np.ndarray]:
        """The arrays of ``trajectories.npz``."""
        return load_npz(self.file(self.TRAJECTORIES))

    def figure(self, name: str) -> Path:
        """Path of a figure (``"learning_curve"`` -> ``learning_curve.png``)."""
        return self.file(name if Path(name).suffix else f"{name}.png")


def load_thetas(run_dir: str | os.PathLike) -> np.ndarray:
    """``(n_updates_done + 1, P)`` thetas of a run directory (:meth:`RunDir.load_thetas`)."""
    return RunDir(run_dir).load_thetas()
