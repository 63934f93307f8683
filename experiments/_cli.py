"""Shared argument parsing and progress bars for the experiment scripts."""

from __future__ import annotations

import argparse

from tqdm import tqdm

from dsrl_drake.resources import resource_dir

#: The shipped experiment configs (``dsrl_drake.resources``: a checkout or a wheel).
CONFIGS = resource_dir("experiments") / "configs"


def parser(description: str, *, runs: int, updates: int | None, out: str,
           numpy_figures: bool = False) -> argparse.ArgumentParser:
    """The common options; ``numpy_figures``: also ``--numpy-figures`` (the stiffness
    studies: draw the figures from the numpy rollouts, skip the Drake re-simulation)."""
    ap = argparse.ArgumentParser(description=description)
    ap.add_argument("--runs", type=int, default=runs, help=f"independent runs (default {runs})")
    ap.add_argument("--updates", type=int, default=updates,
                    help="PI² updates per run (default: the paper's)")
    ap.add_argument("--seed", type=int, default=0, help="root seed (run i uses seed + i)")
    ap.add_argument("--out", default=out, help="run directory for figures and the JSON summary")
    if numpy_figures:
        ap.add_argument("--numpy-figures", action="store_true",
                        help="draw the figures from the numpy rollouts (skip the Drake "
                             "re-simulation)")
    return ap


class Progress:
    """A tqdm bar usable as the ``progress(done, total)`` callback of the protocols."""

    def __init__(self, desc: str):
        self.desc = desc
        self.bar = None

    def __call__(self, done: int, total: int) -> None:
        if self.bar is None:
            self.bar = tqdm(total=total, desc=self.desc, unit="upd", leave=False)
        self.bar.update(1)
        if done >= total:
            self.bar.close()
            self.bar = None
