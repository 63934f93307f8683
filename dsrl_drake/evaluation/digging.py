"""Where the blade meets the gravel: numpy analysis of digging rollouts (Rey Sec. 6).

Rey Sec. 6 reads the learned stiffness against the task: stiff where the blade must
push through the gravel, compliant where it only moves. This module gives the pieces
to check that on logged rollouts, with no Drake:

- :func:`surface_profile`: the surface of a settled bed as a step function of x1
  (bins along the box, each bin's highest pebble top);
- :func:`blade_depth`: how far the shovel tip is below that surface at each sample
  (positive: in the gravel);
- :func:`phase_means`: the mean of a signal (the applied stiffness) before the blade
  enters the gravel, while it is in it, and after it leaves;
- :func:`time_bins`: a signal averaged over bins of time (for curves over seeds).

The surface is the bed's *initial* surface: the blade moves gravel as it digs, so
"in the gravel" means "below where the surface was when the rollout started".
"""

from __future__ import annotations

import warnings

import numpy as np

from dsrl_drake.core.checks import as_float_array

__all__ = ["PHASES", "blade_depth", "phase_means", "surface_profile", "time_bins"]

#: The phases of a scoop, in order (see :func:`phase_means`).
PHASES: tuple[str, ...] = ("approach", "in_gravel", "after")


def surface_profile(centres: np.ndarray, radii: np.ndarray | float, x_min: float,
                    length: float, floor_z: float = 0.0, bin_width: float | None = None
                    ) -> tuple[np.ndarray, np.ndarray]:
    """The bed surface along the box: bin edges and each bin's highest pebble top.

    Parameters
    ----------
    centres : array (n, 3)
        Pebble centres (world, m); ``x`` along the box, ``z`` up.
    radii : float or array (n,)
    x_min, length : float
        The box interior along x: ``[x_min, x_min + length]`` (m).
    floor_z : float
        Height of the box floor (m); tops are measured from it.
    bin_width : float, optional
        Default two mean radii. The last bin absorbs the remainder.

    Returns
    -------
    edges : array (n_bins + 1,)
        Bin edges along x (m), ``edges[0] = x_min``, ``edges[-1] = x_min + length``.
    tops : array (n_bins,)
        Surface height above the floor in each bin (m): the largest ``z + r - floor_z``
        of the pebbles whose centre falls in the bin (0 for an empty bin). Pebbles
        outside the box along x count in the nearest bin.
    """
    centres = as_float_array("centres", centres, ndim=2, shape=(3,))
    radii = np.broadcast_to(np.asarray(radii, dtype=float), centres.shape[:1])
    if not length > 0:
        raise ValueError(f"length must be > 0, got {length}")
    width = 2 * float(np.mean(radii)) if bin_width is None else float(bin_width)
    if not width > 0:
        raise ValueError(f"bin_width must be > 0, got {width}")
    n_bins = max(1, int(length // width))
    edges = x_min + width * np.arange(n_bins + 1, dtype=float)
    edges[-1] = x_min + length
    tops = np.zeros(n_bins)
    k = np.clip(((centres[:, 0] - x_min) / width).astype(int), 0, n_bins - 1)
    np.maximum.at(tops, k, centres[:, 2] + radii - floor_z)
    return edges, tops


def blade_depth(tip: np.ndarray, edges: np.ndarray, tops: np.ndarray,
                floor_z: float = 0.0) -> np.ndarray:
    """Depth of the shovel tip below the bed surface (m; > 0: in the gravel).

    Parameters
    ----------
    tip : array (..., 2)
        Tip positions ``[x1, x2]`` (world, m): x along the box, x2 up.
    edges, tops : arrays
        :func:`surface_profile`.
    floor_z : float
        The floor height ``tops`` are measured from.

    Returns
    -------
    array (...)
        ``floor_z + surface(x1) - x2``; outside the box along x the surface is the
        floor (a tip beside the box is never "in the gravel" unless below the floor).
    """
    tip = as_float_array("tip", tip, min_ndim=1, shape=(2,), finite=False)
    edges, tops = np.asarray(edges, float), np.asarray(tops, float)
    if edges.shape != (tops.size + 1,):
        raise ValueError(f"edges must have {tops.size + 1} entries for {tops.size} bins, "
                         f"got {edges.shape}")
    x1, x2 = tip[..., 0], tip[..., 1]
    k = np.searchsorted(edges, x1, side="right") - 1
    inside = (k >= 0) & (k < tops.size)
    surface = np.where(inside, tops[np.clip(k, 0, tops.size - 1)], 0.0)
    return floor_z + surface - x2


def phase_means(signal: np.ndarray, depth: np.ndarray, threshold: float = 0.0
                ) -> dict[str, np.ndarray]:
    """Mean of ``signal`` over each phase of a scoop, per rollout.

    Phases (:data:`PHASES`) on the samples of one rollout: ``approach`` -- before the
    tip first goes deeper than ``threshold``; ``in_gravel`` -- the samples deeper than
    ``threshold``; ``after`` -- after the last such sample. A rollout that never
    enters the gravel has NaN for ``in_gravel`` and ``after``, and all its samples in
    ``approach``.

    Parameters
    ----------
    signal, depth : arrays (R, T)
        Per rollout and sample (NaN rows, e.g. failed rollouts, give NaN).
    threshold : float
        Depth (m) that counts as in the gravel.

    Returns
    -------
    dict
        ``"approach"``, ``"in_gravel"``, ``"after"``: (R,) means; ``"entry"``, ``"exit"``:
        (R,) first and last in-gravel sample index (-1 if none); ``"fraction_in"``:
        (R,) share of the samples in the gravel.
    """
    signal = np.atleast_2d(np.asarray(signal, dtype=float))
    depth = np.atleast_2d(np.asarray(depth, dtype=float))
    if signal.shape != depth.shape:
        raise ValueError(f"signal {signal.shape} and depth {depth.shape} must match")
    R, T = signal.shape
    inside = depth > threshold
    any_in = inside.any(axis=1)
    entry = np.where(any_in, inside.argmax(axis=1), -1)
    exit_ = np.where(any_in, T - 1 - inside[:, ::-1].argmax(axis=1), -1)
    t = np.arange(T)[None]
    masks = {"approach": t < np.where(any_in, entry, T)[:, None],
             "in_gravel": inside,
             "after": any_in[:, None] & (t > exit_[:, None])}
    out: dict[str, np.ndarray] = {}
    for name, m in masks.items():
        n = m.sum(axis=1)
        out[name] = np.where(n > 0, np.where(m, signal, 0.0).sum(axis=1) / np.maximum(n, 1),
                             np.nan)
    bad = ~np.isfinite(signal).all(axis=1) | ~np.isfinite(depth).all(axis=1)
    for name in PHASES:
        out[name][bad] = np.nan
    out["entry"], out["exit"] = entry, exit_
    out["fraction_in"] = np.where(bad, np.nan, inside.mean(axis=1))
    return out


def time_bins(signal: np.ndarray, dt: float, bin_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Average ``signal (..., T)`` over consecutive bins of ``bin_s`` seconds.

    Returns the bin centres (s) and the binned signal ``(..., n_bins)``; a last partial
    bin is averaged over the samples it holds.
    """
    signal = np.asarray(signal, dtype=float)
    if not (dt > 0 and bin_s >= dt):
        raise ValueError(f"need dt > 0 and bin_s >= dt, got dt={dt}, bin_s={bin_s}")
    T = signal.shape[-1]
    per = max(1, int(round(bin_s / dt)))
    n_bins = -(-T // per)
    pad = n_bins * per - T
    padded = np.concatenate([signal, np.full(signal.shape[:-1] + (pad,), np.nan)], axis=-1)
    with warnings.catch_warnings():  # an all-NaN bin (a failed rollout) stays NaN
        warnings.simplefilter("ignore", RuntimeWarning)
        binned = np.nanmean(padded.reshape(signal.shape[:-1] + (n_bins, per)), axis=-1)
    centres = dt * (per * np.arange(n_bins) + (np.minimum(per, T - per * np.arange(n_bins))
                                               - 1) / 2)
    return centres, binned
