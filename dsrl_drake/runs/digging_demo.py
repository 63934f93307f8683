"""The digging step of ``dsrl demo`` (Rey Sec. 6 in miniature): learn a little, replay it.

:func:`demo_digging` runs a few PI^BB updates of the iiwa digging task
(``experiments/configs/fig16_17_digging.yaml``: the demonstrated policy, 4 Gaussians,
uniform s0 = 150 N/m, homogeneous exploration, the nominal policy one of the
rollouts) on the shipped scene (``diagrams/digging_scenario.yaml``, 120 pebbles,
15 s episodes), by default 2 updates x 4 rollouts in a process pool of 2 workers.
:func:`dsrl_drake.runs.learning.run_learning` ends every digging run by evaluating the initial
and the final policy on every bed of the scene, so the demo's scene lists only the
first ``n_beds`` (default 2) of the shipped beds. Then it writes the HTML replay
(:func:`dsrl_drake.runs.replay.replay_run`) of the final policy's nominal rollout on bed 0.

Cost on the 2-core machine: 8 learning rollouts + 4 evaluation rollouts in the pool
(two at a time) + 1 replay rollout in this process, each 15 s of simulated time at
a real-time factor of about 0.5-0.7: a few minutes (the measured time is printed by
``dsrl demo``).
"""

from __future__ import annotations

import os
import shutil
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

from dsrl_drake.core.checks import check_int
from dsrl_drake.core.config import ConfigError, load_yaml
from dsrl_drake.resources import config_path

__all__ = ["DEMO_CONFIG", "DEMO_ROLLOUTS", "DEMO_UPDATES", "demo_digging",
           "demo_digging_config"]

#: The run config the demo shortens (the Fig. 16 learning run).
DEMO_CONFIG = config_path("fig16_17_digging")
#: Updates and rollouts per update of ``dsrl demo``'s digging step.
DEMO_UPDATES = 2
DEMO_ROLLOUTS = 4


def _scene_mapping(scene: str | os.PathLike | Mapping | None, n_beds: int) -> dict:
    """The scene config as plain data, its ``beds`` cut to the first ``n_beds``.

    A YAML file's relative paths are made absolute against its folder
    (:func:`~dsrl_drake.scenarios.digging.rebase_scene_paths`), so the data keeps
    meaning the same files; it is validated once, when the run config is loaded
    (errors name ``config.scenario.digging``).
    """
    from dsrl_drake.scenarios.digging import DEFAULT_CONFIG_PATH, rebase_scene_paths

    if scene is None:
        scene = DEFAULT_CONFIG_PATH
    if isinstance(scene, Mapping):
        data = dict(scene)
    else:
        path = Path(scene)
        if not path.is_file():
            raise FileNotFoundError(f"digging scene config not found: {path}")
        data = rebase_scene_paths(load_yaml(path), path.resolve().parent)
    beds = list(data.get("beds") or [])
    if not beds:
        raise ConfigError("scene.beds: the digging demo needs at least one settled bed (the "
                          "shipped scene lists data/digging/beds/bed_*.npz)")
    data["beds"] = [str(b) for b in beds[:n_beds]]
    return data


def demo_digging_config(seed: int = 0, *, scene: str | os.PathLike | Mapping | None = None,
                        n_updates: int = DEMO_UPDATES,
                        n_rollouts: int = DEMO_ROLLOUTS, n_beds: int = 2,
                        parallel: str = "pool", workers: int | None = 2) -> dict:
    """The run config of the digging demo, as plain data (see :func:`demo_digging`).

    Parameters
    ----------
    seed : int
        Root seed of the run.
    scene : path or mapping, optional
        Digging scene config (:class:`~dsrl_drake.scenarios.digging.DiggingConfig` as a
        YAML path or a mapping); default the shipped ``diagrams/digging_scenario.yaml``.
        Its ``beds`` must list at least one bed.
    n_updates, n_rollouts : int
        PI^BB updates and rollouts per update (>= 2: the nominal is one of them).
    n_beds : int
        Keep only the first ``n_beds`` beds of the scene (the final evaluation runs
        the initial and final policy on each).
    parallel : {"pool", "none", "ray"}
    workers : int or None
        Pool size (None: the cores).

    Returns
    -------
    dict
        A config for :func:`dsrl_drake.runs.learning.run_learning`.
    """
    n_updates = check_int("n_updates", n_updates, minimum=1)
    n_rollouts = check_int("n_rollouts", n_rollouts, minimum=2)
    n_beds = check_int("n_beds", n_beds, minimum=1)
    if parallel not in ("pool", "none", "ray"):
        raise ValueError(f"parallel must be 'pool', 'none' or 'ray', got {parallel!r}")
    if workers is not None:
        workers = check_int("workers", workers, minimum=1)
    cfg = load_yaml(DEMO_CONFIG)
    cfg.update(name="digging_demo", seed=check_int("seed", seed), n_updates=n_updates,
               parallel=parallel, workers=workers)
    cfg["pi2"] = {**cfg.get("pi2", {}), "n_rollouts": n_rollouts}
    cfg["scenario"] = {**cfg["scenario"], "digging": _scene_mapping(scene, n_beds)}
    return cfg


def demo_digging(out_dir: str | os.PathLike, seed: int = 0, *,
                 scene: str | os.PathLike | Mapping | None = None,
                 n_updates: int = DEMO_UPDATES, n_rollouts: int = DEMO_ROLLOUTS,
                 n_beds: int = 2, parallel: str = "pool", workers: int | None = 2,
                 progress: Callable[[int, int, dict], None] | None = None,
                 log: Callable[[str], Any] | None = None) -> list[Path]:
    """A short digging learning run and the HTML replay of its final nominal rollout.

    Writes the run directory ``out_dir/digging`` (:func:`dsrl_drake.runs.learning.run_learning`;
    an existing one is replaced) and ``out_dir/digging/replay_update_<n>.html`` (+
    ``.json`` with the replayed rollout's cost and payload) of the final policy on bed 0.

    Parameters
    ----------
    out_dir : path
    seed : int
    scene, n_updates, n_rollouts, n_beds, parallel, workers
        See :func:`demo_digging_config`.
    progress : callable(done, total, record), optional
        Called after every update (``dsrl demo`` draws a progress bar with it).
    log : callable(str), optional
        Receives one line per stage (e.g. ``print``).

    Returns
    -------
    list of Path
        ``summary.json``, ``learning_curve.png`` (if matplotlib is installed), the
        replay HTML and its JSON.
    """
    from dsrl_drake.runs.learning import run_learning
    from dsrl_drake.runs.replay import replay_run

    cfg = demo_digging_config(seed, scene=scene, n_updates=n_updates, n_rollouts=n_rollouts,
                              n_beds=n_beds, parallel=parallel, workers=workers)
    say = log if log is not None else (lambda _msg: None)
    run_dir = Path(out_dir) / "digging"
    if run_dir.exists():
        shutil.rmtree(run_dir)
    scn = cfg["scenario"]["digging"]
    n_b = len(scn["beds"])
    dur = float((scn.get("episode") or {}).get("duration", 15.0))
    say(f"digging: {n_updates} updates x {n_rollouts} rollouts of {dur:g} s "
        f"({parallel}, {workers or 'all'} workers), then the initial and final policy on "
        f"{n_b} beds, then the replay")
    t0 = time.perf_counter()
    run_learning(cfg, out=run_dir, progress=progress)
    t1 = time.perf_counter()
    say(f"digging: learning + evaluation {t1 - t0:.0f} s; recording the replay ...")
    page = replay_run(run_dir)
    say(f"digging: replay {time.perf_counter() - t1:.0f} s")
    paths = [run_dir / "summary.json", run_dir / "learning_curve.png", page,
             page.with_suffix(".json")]
    return [p for p in paths if p.is_file()]
