"""Figures (matplotlib, Agg): policies, streamlines, Gaussians, learning curves.

Never imported by the numeric core; everything here reads policies, demos and
run histories and draws them.
"""

from __future__ import annotations

import os
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.patches import Ellipse  # noqa: E402

from .policy import GmrPolicy, rollout  # noqa: E402


def gaussian_ellipses(ax, policy: GmrPolicy, dims=(0, 1), n_std: float = 1.0, offset=None,
                      **kwargs) -> None:
    """Draw the ``n_std`` ellipses of the Gaussians projected on two input dims."""
    i, j = dims
    off = np.zeros(2) if offset is None else np.asarray(offset)[[i, j]]
    style = dict(facecolor="none", edgecolor="m", lw=1.2, alpha=0.9)
    style.update(kwargs)
    for k in range(policy.n_components):
        c = policy.covariances[k][np.ix_([i, j], [i, j])]
        w, v = np.linalg.eigh(c)
        ang = np.degrees(np.arctan2(v[1, 1], v[0, 1]))
        ax.add_patch(Ellipse(policy.means[k, [i, j]] + off, 2 * n_std * np.sqrt(w[1]),
                             2 * n_std * np.sqrt(w[0]), angle=ang, **style))


def streamlines(ax, policy: GmrPolicy, xlim, ylim, *, n: int = 60, theta=None,
                color="0.55", density: float = 1.2, offset=None) -> None:
    """GMR velocity streamlines over a box (2-D inputs)."""
    if policy.n_in != 2:
        raise ValueError(f"streamlines need a 2-D input policy, got n_in = {policy.n_in}")
    off = np.zeros(2) if offset is None else np.asarray(offset, float)
    xs = np.linspace(*xlim, n)
    ys = np.linspace(*ylim, n)
    X, Y = np.meshgrid(xs, ys)
    pts = np.stack([X, Y], -1) - off
    V = policy.velocity(pts, theta)
    ax.streamplot(X, Y, V[..., 0], V[..., 1], color=color, density=density, linewidth=0.7,
                  arrowsize=0.8)


def workspace_limits(*arrays, margin: float = 0.15):
    """Square-ish limits covering all ``(..., 2)`` arrays, with a relative margin."""
    pts = np.concatenate([np.asarray(a, float).reshape(-1, 2) for a in arrays])
    lo, hi = pts.min(0), pts.max(0)
    pad = margin * (hi - lo).max()
    return (lo[0] - pad, hi[0] + pad), (lo[1] - pad, hi[1] + pad)


def plot_policy(policy: GmrPolicy, demos=None, *, x0=None, dt: float | None = None,
                n_steps: int | None = None, ax=None, title: str | None = None,
                path: str | os.PathLike | None = None, theta=None, units: str = "mm"):
    """What Rey Fig. 1 shows: demos, GMR streamlines, 1-sigma ellipses, a reference.

    Parameters
    ----------
    policy : GmrPolicy
        2-D input policy (goal-centred; drawn in the world frame using ``policy.goal``).
    demos : Demonstrations, optional
        Drawn in orange.
    x0 : array (2,), optional
        World-frame start of the reference (default: mean demo start).
    dt, n_steps : optional
        Reference integration (default: the demos' mean step and length).
    path : path, optional
        Write a PNG there; the figure is closed and the path returned.
    """
    own = ax is None
    if own:
        fig, ax = plt.subplots(figsize=(5.2, 4.6))
    goal = policy.goal
    if x0 is None:
        x0 = demos.positions[:, 0].mean(0) if demos is not None else policy.means[0, :2] + goal
    if dt is None:
        dt = float(np.mean(np.diff(demos.times, axis=1))) if demos is not None else 0.01
    if n_steps is None:
        n_steps = demos.n_samples if demos is not None else 500
    ref = rollout(policy, np.asarray(x0, float) - goal, dt, n_steps, thetas=theta) + goal
    arrays = [ref, policy.means[:, :2] + goal]
    if demos is not None:
        arrays.append(demos.positions)
    xlim, ylim = workspace_limits(*arrays)
    streamlines(ax, policy, xlim, ylim, theta=theta, offset=goal)
    if demos is not None:
        for i in range(demos.n_demos):
            ax.plot(*demos.positions[i].T, color="tab:orange", lw=1.5,
                    label="demonstrations" if i == 0 else None)
    gaussian_ellipses(ax, policy, offset=np.r_[goal, np.zeros(policy.means.shape[1] - 2)])
    ax.plot(*ref.T, color="tab:red", lw=2, label="reference")
    ax.plot(*np.asarray(x0)[:2], "ks", ms=7, label="start")
    ax.plot(*goal, "k*", ms=10, label="goal")
    ax.set_xlim(xlim)
    ax.set_ylim(ylim)
    ax.set_aspect("equal")
    ax.set_xlabel(f"x1 [{units}]")
    ax.set_ylabel(f"x2 [{units}]")
    ax.legend(loc="best", fontsize=7)
    if title:
        ax.set_title(title)
    if own and path is not None:
        return save_figure(fig, path)
    return ax


def save_figure(fig, path: str | os.PathLike) -> Path:
    """Save a PNG atomically and close the figure."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.stem + ".tmp" + path.suffix)
    fig.tight_layout()
    fig.savefig(tmp, dpi=120)
    plt.close(fig)
    os.replace(tmp, path)
    return path
