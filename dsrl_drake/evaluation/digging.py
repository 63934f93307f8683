"""Where the blade meets the gravel: numpy analysis of digging rollouts (Rey Sec. 6).

Rey Sec. 6 reads the learned stiffness against the task: stiff where the blade must
push through the gravel, compliant where it only moves. This module gives the pieces
to check that on logged rollouts, with no Drake:

- :func:`surface_profile`: the surface of a settled bed as a step function of x1
  (bins along the box, each bin's highest pebble top);
- :func:`blade_points`: points fixed on the shovel (e.g. the bottom corners of its
  blade) in the task plane, from the logged tool pose ``[x1, x2, phi]``;
- :func:`blade_depth`: how far points are below that surface at each sample
  (positive: in the gravel); :func:`deepest` the deepest of several points;
- :func:`phase_means`: the mean of a signal (the applied stiffness) before the blade
  enters the gravel, from its first entry to its last exit, and after it;
- :func:`time_bins`: a signal averaged over bins of time (for curves over seeds).

The surface is the bed's *initial* surface: the blade moves gravel as it digs, so
"in the gravel" means "below where the surface was when the rollout started".
"""

from __future__ import annotations

import warnings

import numpy as np

from dsrl_drake.core.checks import as_float_array

__all__ = ["PHASES", "blade_depth", "blade_points", "deepest", "phase_means",
           "surface_profile", "time_bins"]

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


def blade_points(pose: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Points fixed on the tool, in the task plane, from the planar tool pose.

    Parameters
    ----------
    pose : array (..., 3)
        ``[x1, x2, phi]``: the tool frame's position and pitch (world x, world z, the
        angle of its x axis from world x towards world z; the convention of
        :func:`~dsrl_drake.plants.cartesian_kinematics.planar_pose`).
    points : array (m, 2)
        ``(a, b)`` in the tool frame: ``a`` along its x axis, ``b`` along its z axis
        (m), e.g. :data:`~dsrl_drake.scenarios.models.SHOVEL_BLADE_BOTTOM`.

    Returns
    -------
    array (..., m, 2)
        ``[x1, x2] + a [cos phi, sin phi] + b [-sin phi, cos phi]``.
    """
    pose = as_float_array("pose", pose, min_ndim=1, shape=(3,), finite=False)
    pts = as_float_array("points", points, ndim=2, shape=(2,))
    c, s = np.cos(pose[..., 2])[..., None], np.sin(pose[..., 2])[..., None]
    a, b = pts[:, 0], pts[:, 1]
    x1 = pose[..., 0:1] + a * c - b * s
    x2 = pose[..., 1:2] + a * s + b * c
    return np.stack([x1, x2], axis=-1)


def deepest(points: np.ndarray, edges: np.ndarray, tops: np.ndarray,
            floor_z: float = 0.0) -> np.ndarray:
    """The largest :func:`blade_depth` over the points of axis -2 (``(..., m, 2)``)."""
    return np.max(blade_depth(points, edges, tops, floor_z), axis=-1)


def blade_depth(tip: np.ndarray, edges: np.ndarray, tops: np.ndarray,
                floor_z: float = 0.0) -> np.ndarray:
    """Depth of points below the bed surface (m; > 0: in the gravel).

    Parameters
    ----------
    tip : array (..., 2)
        Positions ``[x1, x2]`` (world, m): x along the box, x2 up.
    edges, tops : arrays
        :func:`surface_profile`.
    floor_z : float
        The floor height ``tops`` are measured from.

    Returns
    -------
    array (...)
        ``floor_z + surface(x1) - x2``; outside the box along x (``x1 < edges[0]`` or
        ``x1 > edges[-1]``) the surface is the floor (a point beside the box is never
        "in the gravel" unless below the floor); ``x1 = edges[-1]`` is in the last bin.
    """
    tip = as_float_array("tip", tip, min_ndim=1, shape=(2,), finite=False)
    edges, tops = np.asarray(edges, float), np.asarray(tops, float)
    if edges.shape != (tops.size + 1,):
        raise ValueError(f"edges must have {tops.size + 1} entries for {tops.size} bins, "
                         f"got {edges.shape}")
    x1, x2 = tip[..., 0], tip[..., 1]
    k = np.searchsorted(edges, x1, side="right") - 1
    k = np.where(x1 == edges[-1], tops.size - 1, k)
    inside = (k >= 0) & (k < tops.size)
    surface = np.where(inside, tops[np.clip(k, 0, tops.size - 1)], 0.0)
    return floor_z + surface - x2


def phase_means(signal: np.ndarray, depth: np.ndarray, threshold: float = 0.0
                ) -> dict[str, np.ndarray]:
    """Mean of ``signal`` over each phase of a scoop, per rollout.

    Phases (:data:`PHASES`), contiguous intervals of the samples of one rollout that
    cover them all: ``approach`` -- before the first sample deeper than
    ``threshold`` (the entry); ``in_gravel`` -- from the entry to the last such
    sample (the exit), both included, so a moment where the blade comes back above
    the surface in between still counts (``fraction_in`` counts only the samples
    below it); ``after`` -- after the exit. A rollout that never enters the gravel
    has all its samples in ``approach`` and NaN for the other two.

    Parameters
    ----------
    signal, depth : arrays (R, T)
        Per rollout and sample. A row with a non-finite entry in either (a failed
        rollout) gives NaN everywhere and ``entry = exit = -1``.
    threshold : float
        Depth (m) that counts as in the gravel.

    Returns
    -------
    dict
        ``"approach"``, ``"in_gravel"``, ``"after"``: (R,) means; ``"entry"``, ``"exit"``:
        (R,) first and last in-gravel sample index (-1 if none); ``"fraction_in"``:
        (R,) share of the samples deeper than ``threshold``.
    """
    signal = np.atleast_2d(np.asarray(signal, dtype=float))
    depth = np.atleast_2d(np.asarray(depth, dtype=float))
    if signal.shape != depth.shape:
        raise ValueError(f"signal {signal.shape} and depth {depth.shape} must match")
    R, T = signal.shape
    bad = ~np.isfinite(signal).all(axis=1) | ~np.isfinite(depth).all(axis=1)
    inside = (depth > threshold) & ~bad[:, None]
    any_in = inside.any(axis=1)
    entry = np.where(any_in, inside.argmax(axis=1), -1)
    exit_ = np.where(any_in, T - 1 - inside[:, ::-1].argmax(axis=1), -1)
    t = np.arange(T)[None]
    start = np.where(any_in, entry, T)[:, None]
    masks = {"approach": t < start,
             "in_gravel": (t >= start) & (t <= exit_[:, None]),
             "after": any_in[:, None] & (t > exit_[:, None])}
    out: dict[str, np.ndarray] = {}
    for name, m in masks.items():
        n = m.sum(axis=1)
        mean = np.where(m, signal, 0.0).sum(axis=1) / np.maximum(n, 1)
        out[name] = np.where((n > 0) & ~bad, mean, np.nan)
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
    per = int(round(bin_s / dt))
    if abs(per * dt - bin_s) > 1e-9 * bin_s:
        raise ValueError(f"bin_s = {bin_s} is not a whole number of steps dt = {dt}")
    n_bins = -(-T // per)
    pad = n_bins * per - T
    padded = np.concatenate([signal, np.full(signal.shape[:-1] + (pad,), np.nan)], axis=-1)
    with warnings.catch_warnings():  # an all-NaN bin (a failed rollout) stays NaN
        warnings.simplefilter("ignore", RuntimeWarning)
        binned = np.nanmean(padded.reshape(signal.shape[:-1] + (n_bins, per)), axis=-1)
    centres = dt * (per * np.arange(n_bins) + (np.minimum(per, T - per * np.arange(n_bins))
                                               - 1) / 2)
    return centres, binned
