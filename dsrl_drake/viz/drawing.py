"""Drawing in Meshcat: static polylines, recorded moving markers, 2-D and 3-D cameras.

What a planar task needs on top of a ``MeshcatVisualizer``: :func:`add_polyline`
(reference and measured paths), :func:`record_marker` (a sphere moving along a path in
the current recording), :func:`fit_bounds` and :func:`set_plane_view` (an orthographic
view of the x-y or x-z plane) and :func:`set_perspective_view` (the digging scene's
3-D camera, :data:`DIGGING_CAMERA`).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from pydrake.geometry import Meshcat, Rgba, Sphere
from pydrake.math import RigidTransform, RotationMatrix

from dsrl_drake.core.checks import as_float_array, check_positive

__all__ = ["DEFAULT_FPS", "DIGGING_CAMERA", "add_polyline", "fit_bounds", "record_marker",
           "set_perspective_view", "set_plane_view"]

#: Frames per second of recordings (Meshcat animations).
DEFAULT_FPS = 32.0
#: Camera ``(position, target)`` (world, m) framing the iiwa, the shovel and the box.
DIGGING_CAMERA: tuple[tuple[float, float, float], tuple[float, float, float]] = (
    (1.05, -0.95, 0.75), (0.4, 0.0, 0.38))


def _rgba(color: Rgba | Sequence[float]) -> Rgba:
    if isinstance(color, Rgba):
        return color
    c = as_float_array("color", color, ndim=1)
    if c.size not in (3, 4):
        raise ValueError(f"color must have 3 or 4 entries, got {c.size}")
    return Rgba(*c) if c.size == 4 else Rgba(*c, 1.0)


def _points3(name: str, points, z: float = 0.0, plane: str = "xy") -> np.ndarray:
    """(n, 2) or (n, 3) points -> (n, 3); 2-D points lie in ``plane`` at offset ``z``."""
    p = as_float_array(name, points, ndim=2)
    if p.shape[1] == 3:
        return p
    if p.shape[1] != 2:
        raise ValueError(f"{name} must have 2 or 3 columns, got shape {p.shape}")
    if plane == "xy":
        return np.column_stack([p, np.full(len(p), z)])
    if plane == "xz":
        return np.column_stack([p[:, 0], np.full(len(p), z), p[:, 1]])
    raise ValueError(f"plane must be 'xy' or 'xz', got {plane!r}")


def add_polyline(meshcat: Meshcat, path: str, points, *, rgba: Rgba | Sequence[float] =
                 (0.1, 0.1, 0.1, 1.0), width: float = 2.0, z: float = 0.0,
                 plane: str = "xy") -> None:
    """Draw a static polyline (``Meshcat.SetLine``).

    Parameters
    ----------
    points : array (n, 2) or (n, 3)
        2-D points lie in ``plane`` (``"xy"``: at height ``z``; ``"xz"``: at ``y = z``).
    """
    p = _points3("points", points, z, plane)
    meshcat.SetLine(path, np.asfortranarray(p.T), float(width), _rgba(rgba))


def record_marker(meshcat: Meshcat, path: str, times, points, *, radius: float,
                  rgba: Rgba | Sequence[float], fps: float = DEFAULT_FPS, z: float = 0.0,
                  plane: str = "xy") -> int:
    """A sphere that moves along ``points`` in the current recording.

    Call between ``Meshcat.StartRecording()`` and ``StopRecording()``; the sphere's
    pose is recorded at every frame ``k / fps`` of ``[times[0], times[-1]]``
    (linearly interpolated).

    Parameters
    ----------
    times : array (n,)
        Increasing sample times (s).
    points : array (n, 2) or (n, 3)
    radius : float
    rgba : Rgba or sequence

    Returns
    -------
    int
        Number of recorded frames.
    """
    t = as_float_array("times", times, ndim=1)
    p = _points3("points", points, z, plane)
    if t.size != p.shape[0] or t.size < 1:
        raise ValueError(f"times ({t.size}) and points ({p.shape[0]}) must have the same "
                         "non-zero length")
    if np.any(np.diff(t) <= 0):
        raise ValueError("times must be strictly increasing")
    fps = check_positive("fps", fps)
    meshcat.SetObject(path, Sphere(check_positive("radius", radius)), _rgba(rgba))
    k0, k1 = int(np.ceil(t[0] * fps - 1e-9)), int(np.floor(t[-1] * fps + 1e-9))
    frames = np.arange(k0, k1 + 1) / fps
    for tf in frames:
        q = np.array([np.interp(tf, t, p[:, j]) for j in range(3)])
        meshcat.SetTransform(path, RigidTransform(q), time_in_recording=float(tf))
    return int(frames.size)


def fit_bounds(points, *, margin: float = 0.08, aspect: float = 4.0 / 3.0,
               min_size: float = 1e-6) -> tuple[float, float, float, float]:
    """``(xmin, xmax, ymin, ymax)`` around 2-D ``points`` with a margin, at a given aspect.

    The box is widened (never shrunk) to ``width / height = aspect`` so an
    orthographic view of that aspect shows both axes at the same scale.
    """
    p = as_float_array("points", points, ndim=2, finite=False)
    p = p[np.all(np.isfinite(p), axis=1)]
    if p.shape[0] == 0 or p.shape[1] < 2:
        raise ValueError("points must hold at least one finite 2-D point")
    lo, hi = p[:, :2].min(0), p[:, :2].max(0)
    centre, size = (lo + hi) / 2, np.maximum(hi - lo, min_size) * (1 + 2 * margin)
    w, h = size
    if w / h < aspect:
        w = h * aspect
    else:
        h = w / aspect
    return (float(centre[0] - w / 2), float(centre[0] + w / 2),
            float(centre[1] - h / 2), float(centre[1] + h / 2))


def set_plane_view(meshcat: Meshcat, bounds: Sequence[float], plane: str = "xy",
                   distance: float | None = None) -> None:
    """Orthographic 2-D view of a plane (``Meshcat.Set2dRenderMode`` + ``SetCameraPose``).

    Parameters
    ----------
    bounds : (xmin, xmax, ymin, ymax)
        Range of the plane's two axes to show (world units): world x-y seen from above
        (``plane="xy"``, x right, y up) or world x-z seen from -y (``"xz"``, x right,
        z up). The browser keeps square pixels and the vertical range: a window wider
        (narrower) than the bounds' aspect shows more (less) horizontally, so pad them
        with :func:`fit_bounds`. Background, grid and axes are hidden (Drake's 2-D mode).
    distance : float, optional
        Camera offset from the plane (default: the bounds' size); geometry must lie
        within Meshcat's orthographic depth range (+-1000) of the camera.
    """
    b = as_float_array("bounds", bounds, ndim=1, shape=(4,))
    xmin, xmax, ymin, ymax = b
    if not (xmax > xmin and ymax > ymin):
        raise ValueError(f"bounds must be (xmin, xmax, ymin, ymax) with max > min, got {b}")
    d = float(max(xmax - xmin, ymax - ymin)) if distance is None else float(distance)
    cx, cy = (xmin + xmax) / 2, (ymin + ymax) / 2
    hw, hh = (xmax - xmin) / 2, (ymax - ymin) / 2
    # Set2dRenderMode places the camera; SetCameraPose then moves the browser's orbit
    # target from the world origin to the centre (else the view tilts towards the
    # origin). Looking straight down, "up" = +W_z is degenerate: a tiny -y offset of
    # the camera makes +W_y the image's up.
    if plane == "xy":  # camera above, looking down: C_x = W_x, C_y = -W_z, C_z = W_y
        X_WC = RigidTransform(RotationMatrix.MakeXRotation(-np.pi / 2), [cx, cy, d])
        eye, target = np.array([cx, cy - 1e-4 * d, d]), np.array([cx, cy, 0.0])
    elif plane == "xz":  # Drake's default 2-D camera, looking along +W_y
        X_WC = RigidTransform([cx, -d, cy])
        eye, target = np.array([cx, -d, cy]), np.array([cx, 0.0, cy])
    else:
        raise ValueError(f"plane must be 'xy' or 'xz', got {plane!r}")
    meshcat.Set2dRenderMode(X_WC, -hw, hw, -hh, hh)
    meshcat.SetCameraPose(eye, target)


def set_perspective_view(meshcat: Meshcat, position: Sequence[float] = DIGGING_CAMERA[0],
                         target: Sequence[float] = DIGGING_CAMERA[1]) -> None:
    """3-D perspective camera at ``position`` looking at ``target`` (world, z up)."""
    p = as_float_array("position", position, ndim=1, shape=(3,))
    t = as_float_array("target", target, ndim=1, shape=(3,))
    if np.linalg.norm(p - t) < 1e-9:
        raise ValueError("position and target must differ")
    meshcat.SetCameraPose(p, t)
