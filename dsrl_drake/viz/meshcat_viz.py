"""Meshcat helpers: a localhost-only server, HTML recordings, scene checks, headless Chromium.

Layer: scenarios / visualization (imports Drake; the numpy core never imports this).

Meshcat server
    :func:`start_meshcat` binds to ``localhost`` only (Drake's default host is every
    interface) on a free port, and raises :class:`MeshcatPortError` with a clear
    message when a requested port is taken.
Recordings
    :func:`record_html` builds (or takes) a Diagram wired to a Meshcat visualizer,
    records one simulation with ``Meshcat.StartRecording`` / ``StopRecording`` /
    ``PublishRecording`` and writes ``Meshcat.StaticHtml()`` atomically: one
    self-contained page (three.js, the scene and the animation inlined; no server,
    no network). :func:`record_marker`, :func:`add_polyline`, :func:`set_plane_view`
    and :func:`set_perspective_view` draw what a planar task needs (reference and
    measured paths, moving markers, a 2-D camera). :func:`static_html_summary`
    decodes what a page holds (objects, animated paths, frames).
Scene checks
    :func:`scene_paths_present` (``Meshcat.HasPath``); :func:`build_iiwa_scene` the
    iiwa + shovel + gravel box + a few free pebbles, held at
    :data:`~dsrl_drake.scenarios.models.NOMINAL_Q` by an inverse-dynamics PD controller (the
    scene of ``dsrl dig`` until the digging scenario ships its own, and of the tests).
Headless Chromium
    :class:`HeadlessChromium` drives Debian's ``chromium`` over the DevTools protocol
    (``--remote-debugging-pipe``): it opens a page, waits until it has rendered,
    takes a screenshot and collects console errors and uncaught exceptions;
    :func:`image_difference` compares screenshots.

Meshcat paths of a ``MeshcatVisualizer`` (default prefix ``visualizer``):
``/drake/visualizer/<model instance>/<body>/...``, e.g. ``/drake/visualizer/iiwa``,
``/drake/visualizer/shovel``, ``/drake/visualizer/gravel/pebble_000``.
``AddDefaultVisualization`` (the point-mass scenario) uses ``/drake/illustration``.
"""

from __future__ import annotations

import base64
import contextlib
import fcntl
import json
import os
import re
import select
import shutil
import signal
import subprocess
import tempfile
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any
from urllib.parse import urlparse

import numpy as np
from pydrake.geometry import Meshcat, MeshcatParams, Rgba, Sphere
from pydrake.math import RigidTransform, RotationMatrix

from dsrl_drake.core.checks import as_float_array, check_int, check_positive

__all__ = [
    "CHROMIUM_FLAGS",
    "DEFAULT_FPS",
    "DIGGING_CAMERA",
    "IIWA_SCENE_PATHS",
    "LOCALHOST",
    "ChromiumError",
    "HeadlessChromium",
    "IiwaScene",
    "ImageDiff",
    "MeshcatPortError",
    "PageRender",
    "add_polyline",
    "build_iiwa_scene",
    "find_chromium",
    "fit_bounds",
    "image_difference",
    "is_loopback_url",
    "non_loopback_addresses",
    "record_html",
    "record_marker",
    "render_html",
    "scene_paths_present",
    "set_perspective_view",
    "set_plane_view",
    "start_meshcat",
    "static_html_summary",
    "write_text_atomic",
]

#: The only host :func:`start_meshcat` binds to.
LOCALHOST = "localhost"
#: Frames per second of recordings (Meshcat animations).
DEFAULT_FPS = 32.0
#: Camera ``(position, target)`` (world, m) framing the iiwa, the shovel and the box.
DIGGING_CAMERA: tuple[tuple[float, float, float], tuple[float, float, float]] = (
    (1.05, -0.95, 0.75), (0.4, 0.0, 0.38))
#: Scene-tree paths of :func:`build_iiwa_scene` (and of the digging scenario's visualizer).
IIWA_SCENE_PATHS: dict[str, str] = {
    "robot": "/drake/visualizer/iiwa",
    "shovel": "/drake/visualizer/shovel",
    "gravel_box": "/drake/visualizer/gravel_box",
    "gravel": "/drake/visualizer/gravel",
}


# ====================================================================== server
class MeshcatPortError(RuntimeError):
    """Meshcat could not listen on the requested port (taken or not permitted)."""


def start_meshcat(port: int | None = None) -> Meshcat:
    """A Meshcat server bound to ``localhost`` only.

    Parameters
    ----------
    port : int, optional
        ``None``: the first free port from 7000 (Drake's scan of 7000-7999);
        ``0``: an ephemeral port chosen by the OS (tests); otherwise that port
        (>= 1024).

    Returns
    -------
    pydrake.geometry.Meshcat
        ``web_url()`` is ``http://localhost:<port>``; it stops serving when the
        object is garbage-collected.

    Raises
    ------
    MeshcatPortError
        If the requested port is taken (or no port of 7000-7999 is free).
    """
    if port is not None:
        port = check_int("port", port, minimum=0)
        if 0 < port < 1024 or port > 65535:
            raise ValueError(f"port must be 0 (any free port) or in 1024..65535, got {port}")
    params = MeshcatParams(host=LOCALHOST, port=port)
    try:
        meshcat = Meshcat(params)
    except RuntimeError as exc:
        where = f"port {port}" if port else "any port of 7000-7999"
        raise MeshcatPortError(
            f"Meshcat could not listen on {LOCALHOST}, {where}: it is already in use (or not "
            f"permitted); choose another port, or none to pick a free one ({exc})") from None
    if not is_loopback_url(meshcat.web_url()):  # pragma: no cover - guards Drake's behaviour
        raise RuntimeError(f"Meshcat is not on localhost: {meshcat.web_url()}")
    return meshcat


def is_loopback_url(url: str) -> bool:
    """Whether ``url``'s host is ``localhost`` or a loopback address (127.0.0.0/8, ::1)."""
    host = (urlparse(url).hostname or "").lower()
    return host == "localhost" or host == "::1" or host.startswith("127.")


def non_loopback_addresses() -> list[str]:
    """IPv4 addresses of this machine's non-loopback interfaces (Linux; ``[]`` elsewhere).

    Used to check that a server bound to localhost is not reachable from the network.
    """
    import socket
    import struct

    out: list[str] = []
    try:
        names = [name for _, name in socket.if_nameindex()]
    except OSError:  # pragma: no cover - not Linux
        return out
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        for name in names:
            try:
                raw = fcntl.ioctl(s.fileno(), 0x8915,  # SIOCGIFADDR
                                  struct.pack("256s", name[:15].encode()))
            except OSError:
                continue
            addr = socket.inet_ntoa(raw[20:24])
            if not addr.startswith("127.") and addr not in out:
                out.append(addr)
    return out


def scene_paths_present(meshcat: Meshcat, paths: Iterable[str]) -> dict[str, bool]:
    """``{path: Meshcat.HasPath(path)}`` for every path of ``paths``."""
    if not isinstance(meshcat, Meshcat):
        raise TypeError(f"meshcat must be a pydrake.geometry.Meshcat, got "
                        f"{type(meshcat).__name__}")
    out = {}
    for p in paths:
        if not isinstance(p, str) or not p.startswith("/"):
            raise ValueError(f"paths must be absolute scene-tree paths ('/...'), got {p!r}")
        out[p] = bool(meshcat.HasPath(p))
    return out


# ====================================================================== drawing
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


# ==================================================================== recording
def write_text_atomic(path: str | os.PathLike, text: str) -> Path:
    """Write ``text`` to ``path`` via a temporary file in the same directory + rename."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(text)
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise
    return path


def record_html(build: Callable[[Meshcat], Any] | Any, simulate: Callable[[Any], Any],
                path: str | os.PathLike, *, meshcat: Meshcat | None = None,
                fps: float = DEFAULT_FPS,
                decorate: Callable[[Meshcat, Any, float], None] | None = None,
                view: Callable[[Meshcat], None] | None = None) -> Path:
    """Record one simulation with Meshcat and write a self-contained HTML animation.

    Steps: ``handle = build(meshcat)`` (or ``build`` itself if it is an already built
    handle whose visualizer publishes to ``meshcat``); ``meshcat.StartRecording(fps)``;
    ``result = simulate(handle)`` (must initialize and advance the simulator, so the
    visualizer sends the geometry and records its poses); ``decorate(meshcat, result,
    fps)`` (optional: lines, recorded markers, see :func:`record_marker`);
    ``StopRecording()``, ``PublishRecording()``; ``view(meshcat)`` (optional camera);
    ``StaticHtml()`` written atomically to ``path``.

    Parameters
    ----------
    build : callable(meshcat) -> handle, or a built handle
        E.g. ``lambda mc: build_point_mass_diagram(policy, cfg, meshcat=mc)``.
    simulate : callable(handle) -> result
        E.g. ``lambda h: simulate_point_mass(h, theta, x0)``.
    path : path
        The HTML file (parent directories are created).
    meshcat : Meshcat, optional
        Required with a built handle; default :func:`start_meshcat` on an ephemeral
        localhost port (a recording needs a Meshcat instance, its page is not served
        to anyone).
    fps : float
        Frames per second of the animation.

    Returns
    -------
    pathlib.Path
    """
    fps = check_positive("fps", fps)
    if not callable(build) and meshcat is None:
        raise ValueError("record_html: a built handle needs the meshcat its visualizer uses")
    mc = start_meshcat(0) if meshcat is None else meshcat
    handle = build(mc) if callable(build) else build
    mc.DeleteRecording()
    mc.StartRecording(frames_per_second=fps)
    try:
        result = simulate(handle)
        if decorate is not None:
            decorate(mc, result, fps)
    finally:
        mc.StopRecording()
    mc.PublishRecording()
    if view is not None:
        view(mc)
    return write_text_atomic(path, mc.StaticHtml())


_DATA_URL = re.compile(r"data:application/octet-binary;base64,([A-Za-z0-9+/=]+)")


def static_html_summary(html: str) -> dict[str, Any]:
    """What a ``Meshcat.StaticHtml()`` page holds.

    The page replays the server's commands, each a base64 msgpack ``data:`` URL.

    Returns
    -------
    dict
        ``n_commands``; ``objects`` (paths of ``set_object`` commands);
        ``animated`` (paths with animation tracks); ``n_frames`` (the longest track's
        keyframe count); ``fps``; ``duration`` (s, last keyframe time / fps);
        ``has_animation``. Without the ``msgpack`` package, ``objects`` and
        ``animated`` are found by a byte search and ``n_frames``/``fps``/``duration``
        are None.
    """
    if not isinstance(html, str):
        raise TypeError(f"html must be a str, got {type(html).__name__}")
    blobs = [base64.b64decode(b) for b in _DATA_URL.findall(html)]
    out: dict[str, Any] = dict(n_commands=len(blobs), objects=[], animated=[], n_frames=None,
                               fps=None, duration=None, has_animation=False)
    try:
        import msgpack
    except ImportError:  # pragma: no cover - msgpack ships with the test extras
        msgpack = None
    for blob in blobs:
        if msgpack is None:  # pragma: no cover
            paths = [m.decode() for m in re.findall(rb"/drake/[\x21-\x7e]+", blob)]
            if b"set_animation" in blob:
                out["has_animation"] = True
                out["animated"] += paths
            elif b"set_object" in blob and paths:
                out["objects"].append(paths[0])
            continue
        cmd = msgpack.unpackb(blob, raw=False, strict_map_key=False)
        kind = cmd.get("type")
        if kind == "set_object":
            out["objects"].append(cmd.get("path"))
        elif kind == "set_animation":
            out["has_animation"] = True
            for anim in cmd.get("animations", []):
                out["animated"].append(anim.get("path"))
                clip = anim.get("clip", {})
                fps = clip.get("fps")
                for track in clip.get("tracks", []):
                    keys = track.get("keys", [])
                    if out["n_frames"] is None or len(keys) > out["n_frames"]:
                        out["n_frames"] = len(keys)
                        out["fps"] = fps
                        if keys and fps:
                            out["duration"] = float(keys[-1]["time"]) / float(fps)
    return out


# =================================================================== iiwa scene
@dataclass
class IiwaScene:
    """The iiwa + shovel + gravel box + pebbles, held at a posture (:func:`build_iiwa_scene`).

    Attributes
    ----------
    diagram, plant, scene_graph, simulator, context
    models : dsrl_drake.scenarios.models.IiwaShovel
    pebbles : list of RigidBody
        Free bodies of model instance ``gravel`` named ``pebble_000``, ...
    pebble_positions : array (n, 3)
        Their initial positions (world).
    q_hold : array (7,)
    visualizer : MeshcatVisualizer or None
    """

    diagram: Any
    plant: Any
    scene_graph: Any
    simulator: Any
    context: Any
    models: Any
    pebbles: list
    pebble_positions: np.ndarray
    q_hold: np.ndarray
    visualizer: Any = None
    _default: Any = field(default=None, repr=False)

    @property
    def plant_context(self):
        return self.plant.GetMyMutableContextFromRoot(self.context)

    def reset(self) -> None:
        """Restore the initial state (arm at ``q_hold`` at rest, pebbles at their spots)."""
        self.context.SetTimeStateAndParametersFrom(self._default)

    def simulate(self, duration: float, *, realtime_rate: float = 0.0) -> dict[str, np.ndarray]:
        """Reset and simulate ``duration`` s (``realtime_rate`` > 0 paces it, for live views).

        Returns
        -------
        dict
            ``"q"`` final arm positions (7,), ``"q_error"`` max |q - q_hold| (rad),
            ``"pebbles"`` final pebble positions (n, 3), ``"wall_time"`` (s).
        """
        duration = check_positive("duration", duration)
        self.reset()
        self.simulator.set_target_realtime_rate(float(realtime_rate))
        t0 = time.perf_counter()
        self.simulator.Initialize()
        self.simulator.AdvanceTo(duration)
        wall = time.perf_counter() - t0
        pc = self.plant_context
        q = self.plant.GetPositions(pc, self.models.iiwa)
        peb = np.array([self.plant.EvalBodyPoseInWorld(pc, b).translation()
                        for b in self.pebbles]).reshape(-1, 3)
        return {"q": q.copy(), "q_error": np.array(np.max(np.abs(q - self.q_hold))),
                "pebbles": peb, "wall_time": np.array(wall)}


def _pebble_grid(n: int, radius: float, rng: np.random.Generator) -> np.ndarray:
    """Spots on the box floor (world), rows along x, away from walls; seeded jitter."""
    from dsrl_drake.scenarios.models import GRAVEL_BOX_INNER, GRAVEL_BOX_POSITION

    L, W, _ = GRAVEL_BOX_INNER
    cx, cy, cz = GRAVEL_BOX_POSITION
    pitch = 2 * radius + 0.012
    nx = max(1, int((L - 4 * radius) // pitch))
    ny = max(1, int((W - 4 * radius) // pitch))
    if n > nx * ny:
        raise ValueError(f"n_pebbles must be <= {nx * ny} (one layer on the box floor), got {n}")
    ix, iy = np.arange(n) % nx, np.arange(n) // nx
    x = cx - (nx - 1) * pitch / 2 + ix * pitch
    y = cy + ((iy + 1) // 2) * pitch * np.where(iy % 2 == 1, 1.0, -1.0)
    jitter = rng.uniform(-0.002, 0.002, size=(n, 2))
    return np.column_stack([x + jitter[:, 0], y + jitter[:, 1],
                            np.full(n, cz + radius + 0.002)])


def build_iiwa_scene(meshcat: Meshcat | None = None, *, n_pebbles: int = 6,
                     pebble_radius: float = 0.015, pebble_mass: float = 0.0375,
                     time_step: float = 0.005, q_hold: Sequence[float] | None = None,
                     kp: float = 100.0, kd: float = 20.0, seed: int = 0,
                     publish_period: float = 1.0 / DEFAULT_FPS) -> IiwaScene:
    """The digging scene's models with a few free pebbles, the arm held still.

    ``dsrl_drake.scenarios.models.load_iiwa_shovel`` (iiwa 14 + shovel welded to the flange +
    gravel box) in a discrete plant (SAP, hydroelastic with point-contact fallback:
    the shovel is compliant-hydroelastic, the pebbles have point contact only), plus
    ``n_pebbles`` free spheres (model instance ``gravel``, bodies ``pebble_000``...) on
    the box floor. The arm is held at ``q_hold`` by Drake's
    ``InverseDynamicsController`` on the 7-DOF model plant
    (:func:`~dsrl_drake.scenarios.models.make_control_plant`: gravity and the shovel's weight
    compensated, PD gains ``kp``, ``kd``). With ``meshcat``, a ``MeshcatVisualizer``
    (prefix ``visualizer``, see :data:`IIWA_SCENE_PATHS`) publishes every
    ``publish_period``.
    """
    from pydrake.multibody.plant import AddMultibodyPlant, CoulombFriction, MultibodyPlantConfig
    from pydrake.multibody.tree import SpatialInertia
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.controllers import InverseDynamicsController
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import ConstantVectorSource

    from dsrl_drake.scenarios.models import NOMINAL_Q, load_iiwa_shovel, make_control_plant

    n_pebbles = check_int("n_pebbles", n_pebbles, minimum=0)
    r = check_positive("pebble_radius", pebble_radius)
    q_hold = as_float_array("q_hold", NOMINAL_Q if q_hold is None else q_hold, ndim=1,
                            shape=(7,))
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlant(MultibodyPlantConfig(
        time_step=check_positive("time_step", time_step),
        contact_model="hydroelastic_with_fallback", discrete_contact_approximation="sap"),
        builder)
    models = load_iiwa_shovel(plant)
    gravel = plant.AddModelInstance("gravel")
    inertia = SpatialInertia.SolidSphereWithMass(check_positive("pebble_mass", pebble_mass), r)
    pebbles = []
    for i in range(n_pebbles):
        body = plant.AddRigidBody(f"pebble_{i:03d}", gravel, inertia)
        plant.RegisterCollisionGeometry(body, RigidTransform(), Sphere(r), "collision",
                                        CoulombFriction(0.6, 0.6))
        plant.RegisterVisualGeometry(body, RigidTransform(), Sphere(r), "visual",
                                     np.array([0.55, 0.5, 0.45, 1.0]))
        pebbles.append(body)
    plant.Finalize()
    cplant, _ = make_control_plant()
    n = cplant.num_positions()
    ctrl = builder.AddNamedSystem("hold_controller", InverseDynamicsController(
        cplant, np.full(n, float(kp)), np.zeros(n), np.full(n, float(kd)), False))
    desired = builder.AddNamedSystem("hold_posture",
                                     ConstantVectorSource(np.r_[q_hold, np.zeros(n)]))
    builder.Connect(plant.get_state_output_port(models.iiwa),
                    ctrl.get_input_port_estimated_state())
    builder.Connect(desired.get_output_port(), ctrl.get_input_port_desired_state())
    builder.Connect(ctrl.get_output_port_control(), plant.get_actuation_input_port(models.iiwa))
    visualizer = None
    if meshcat is not None:
        from pydrake.geometry import MeshcatVisualizer, MeshcatVisualizerParams

        params = MeshcatVisualizerParams()
        params.publish_period = check_positive("publish_period", publish_period)
        visualizer = MeshcatVisualizer.AddToBuilder(builder, scene_graph, meshcat, params)
    diagram = builder.Build()
    diagram.set_name("iiwa_hold_scene")
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    pc = plant.GetMyMutableContextFromRoot(context)
    plant.SetPositions(pc, models.iiwa, q_hold)
    spots = _pebble_grid(n_pebbles, r, np.random.default_rng(seed))
    for body, p in zip(pebbles, spots):
        plant.SetFreeBodyPose(pc, body, RigidTransform(p))
    return IiwaScene(diagram=diagram, plant=plant, scene_graph=scene_graph,
                     simulator=simulator, context=context, models=models, pebbles=pebbles,
                     pebble_positions=spots, q_hold=q_hold, visualizer=visualizer,
                     _default=context.Clone())


# ============================================================== headless chromium
#: Flags of every headless Chromium run (see :class:`HeadlessChromium`).
CHROMIUM_FLAGS: tuple[str, ...] = (
    "--headless",
    "--no-sandbox",  # needed as root (CI containers)
    "--disable-gpu",
    "--use-angle=swiftshader",  # software WebGL
    "--enable-unsafe-swiftshader",
    "--disable-quic",
    "--no-first-run",
    "--no-default-browser-check",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--disable-extensions",
    "--disable-dev-shm-usage",
    "--hide-scrollbars",
    "--mute-audio",
)


class ChromiumError(RuntimeError):
    """Headless Chromium failed (did not start, closed the pipe, timed out)."""


def find_chromium() -> str | None:
    """Path of a Chromium binary: ``$DSRL_CHROMIUM``, ``/usr/bin/chromium``, or on PATH."""
    env = os.environ.get("DSRL_CHROMIUM")
    if env:
        return env if os.access(env, os.X_OK) else None
    for cand in ("/usr/bin/chromium", "chromium", "chromium-browser", "google-chrome"):
        found = shutil.which(cand)
        if found:
            return found
    return None


@dataclass
class PageRender:
    """What :meth:`HeadlessChromium.render` saw.

    Attributes
    ----------
    image : uint8 array (height, width, 3)
        The screenshot (RGB).
    errors : list of str
        Uncaught exceptions, ``console.error``/``console.assert`` calls and browser log
        entries of level ``error`` (e.g. failed loads).
    warnings : list of str
        Console warnings and browser log warnings (e.g. swiftshader's "GPU stall due
        to ReadPixels"); informational.
    load_time : float
        Seconds from navigation to the load event.
    """

    image: np.ndarray
    errors: list[str]
    warnings: list[str]
    load_time: float

    def save(self, path: str | os.PathLike) -> Path:
        """Write the screenshot as PNG."""
        from PIL import Image

        path = Path(path)
        Image.fromarray(self.image).save(path)
        return path


class HeadlessChromium:
    """Headless Chromium driven over the DevTools protocol on a pipe.

    Chromium is started with :data:`CHROMIUM_FLAGS`, a fresh ``--user-data-dir``
    (deleted on close) and ``--remote-debugging-pipe`` (the protocol on file
    descriptors 3/4: no port is opened), in its own process group. Use as a
    context manager; :meth:`render` opens one page per call.

    Parameters
    ----------
    executable : str, optional
        Default :func:`find_chromium`.
    timeout : float
        Seconds to wait for any protocol reply / page load.
    """

    def __init__(self, executable: str | None = None, *, timeout: float = 60.0) -> None:
        exe = executable or find_chromium()
        if exe is None:
            raise ChromiumError("chromium not found: install Debian's 'chromium' "
                                "(.ci/install_chromium.sh) or set DSRL_CHROMIUM")
        self.executable = exe
        self.timeout = check_positive("timeout", timeout)
        self._user_data = tempfile.mkdtemp(prefix="dsrl-chromium-")
        self._buf = b""
        self._id = 0
        self._events: list[dict] = []
        to_r, to_w = os.pipe()
        from_r, from_w = os.pipe()

        def child_fds() -> None:  # runs in the child before exec
            a = fcntl.fcntl(to_r, fcntl.F_DUPFD, 10)
            b = fcntl.fcntl(from_w, fcntl.F_DUPFD, 10)
            os.dup2(a, 3)
            os.dup2(b, 4)

        self._stderr = tempfile.TemporaryFile()
        try:
            self.proc = subprocess.Popen(
                [exe, *CHROMIUM_FLAGS, f"--user-data-dir={self._user_data}",
                 "--remote-debugging-pipe", "about:blank"],
                stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=self._stderr,
                preexec_fn=child_fds, close_fds=False, start_new_session=True)
        except OSError as exc:
            for fd in (to_w, from_r):
                os.close(fd)
            self._stderr.close()
            shutil.rmtree(self._user_data, ignore_errors=True)
            raise ChromiumError(f"could not start {exe}: {exc}") from None
        finally:
            os.close(to_r)
            os.close(from_w)
        self._w, self._r = to_w, from_r
        try:
            self.version = self.send("Browser.getVersion").get("product", "")
        except BaseException:
            self.close()
            raise

    # ---------------------------------------------------------- protocol
    def _read_message(self, deadline: float) -> dict:
        while b"\0" not in self._buf:
            left = deadline - time.monotonic()
            if left <= 0:
                raise TimeoutError
            ready, _, _ = select.select([self._r], [], [], left)
            if ready:
                chunk = os.read(self._r, 1 << 20)
                if not chunk:
                    raise ChromiumError(f"chromium closed the DevTools pipe; stderr:\n"
                                        f"{self.stderr_tail()}")
                self._buf += chunk
        raw, self._buf = self._buf.split(b"\0", 1)
        return json.loads(raw)

    def send(self, method: str, params: Mapping | None = None, session: str | None = None,
             timeout: float | None = None) -> dict:
        """Send one DevTools command and return its result (events are queued)."""
        self._id += 1
        msg: dict[str, Any] = {"id": self._id, "method": method, "params": dict(params or {})}
        if session is not None:
            msg["sessionId"] = session
        os.write(self._w, json.dumps(msg).encode() + b"\0")
        deadline = time.monotonic() + (self.timeout if timeout is None else timeout)
        while True:
            try:
                reply = self._read_message(deadline)
            except TimeoutError:
                raise ChromiumError(f"no reply to {method} within the timeout") from None
            if reply.get("id") == self._id:
                if "error" in reply:
                    raise ChromiumError(f"{method}: {reply['error']}")
                return reply.get("result", {})
            self._events.append(reply)

    def _pump(self, seconds: float, until: Callable[[dict], bool] | None = None) -> bool:
        """Queue events for ``seconds`` (or until an event satisfies ``until``)."""
        deadline = time.monotonic() + seconds
        while True:
            try:
                ev = self._read_message(deadline)
            except TimeoutError:
                return False
            self._events.append(ev)
            if until is not None and until(ev):
                return True

    def stderr_tail(self, n: int = 2000) -> str:
        """The last ``n`` characters Chromium wrote to stderr."""
        self._stderr.seek(0)
        return self._stderr.read().decode(errors="replace")[-n:]

    # --------------------------------------------------------------- pages
    def render(self, url: str | os.PathLike, *, size: tuple[int, int] = (800, 600),
               settle: float = 1.5) -> PageRender:
        """Open ``url`` (a path becomes a ``file://`` URL), wait for it to render, screenshot.

        Waits for the load event, then for two animation frames
        (``requestAnimationFrame``), then ``settle`` seconds more (WebGL under
        swiftshader is slow), and takes a screenshot of a ``size`` viewport.
        """
        url = str(url)
        if "://" not in url:
            url = Path(url).resolve().as_uri()
        w, h = (check_int("size[0]", size[0], minimum=16), check_int("size[1]", size[1],
                                                                      minimum=16))
        target = self.send("Target.createTarget", {"url": "about:blank"})["targetId"]
        session = self.send("Target.attachToTarget",
                            {"targetId": target, "flatten": True})["sessionId"]
        try:
            self._events = []
            for domain in ("Page", "Runtime", "Log"):
                self.send(f"{domain}.enable", session=session)
            self.send("Emulation.setDeviceMetricsOverride",
                      {"width": w, "height": h, "deviceScaleFactor": 1, "mobile": False},
                      session=session)
            t0 = time.monotonic()
            nav = self.send("Page.navigate", {"url": url}, session=session)
            if nav.get("errorText"):
                raise ChromiumError(f"navigation to {url} failed: {nav['errorText']}")
            if not any(e.get("method") == "Page.loadEventFired" for e in self._events):
                if not self._pump(self.timeout,
                                  lambda e: e.get("method") == "Page.loadEventFired"):
                    raise ChromiumError(f"{url} did not finish loading within "
                                        f"{self.timeout} s")
            load_time = time.monotonic() - t0
            self.send("Runtime.evaluate", {
                "expression": "new Promise(r => requestAnimationFrame(() => "
                              "requestAnimationFrame(() => r(true))))",
                "awaitPromise": True}, session=session)
            self._pump(check_positive("settle", settle, allow_zero=True))
            shot = self.send("Page.captureScreenshot", {"format": "png"}, session=session)
            self._pump(0.05)
            errors, warnings = self._console(session)
        finally:
            with contextlib.suppress(ChromiumError):
                self.send("Target.closeTarget", {"targetId": target})
        from io import BytesIO

        from PIL import Image

        image = np.asarray(Image.open(BytesIO(base64.b64decode(shot["data"]))).convert("RGB"))
        return PageRender(image=image.copy(), errors=errors, warnings=warnings,
                          load_time=load_time)

    def _console(self, session: str) -> tuple[list[str], list[str]]:
        errors: list[str] = []
        warnings: list[str] = []
        for ev in self._events:
            if ev.get("sessionId") not in (None, session):
                continue
            method, p = ev.get("method"), ev.get("params", {})
            if method == "Runtime.exceptionThrown":
                d = p.get("exceptionDetails", {})
                desc = d.get("exception", {}).get("description") or d.get("text", "")
                errors.append(f"uncaught exception: {desc}")
            elif method == "Runtime.consoleAPICalled":
                text = " ".join(str(a.get("value", a.get("description", "")))
                                for a in p.get("args", []))
                if p.get("type") in ("error", "assert"):
                    errors.append(f"console.{p['type']}: {text}")
                elif p.get("type") == "warning":
                    warnings.append(f"console.warn: {text}")
            elif method == "Log.entryAdded":
                e = p.get("entry", {})
                line = f"{e.get('source', 'log')}: {e.get('text', '')} {e.get('url', '')}".strip()
                if e.get("level") == "error":
                    errors.append(line)
                elif e.get("level") == "warning":
                    warnings.append(line)
        return errors, warnings

    # ------------------------------------------------------------- cleanup
    def close(self) -> None:
        """Close the browser (kill its process group if it does not exit) and clean up."""
        proc = getattr(self, "proc", None)
        if proc is not None and proc.poll() is None:
            with contextlib.suppress(Exception):
                os.write(self._w, json.dumps({"id": self._id + 1,
                                              "method": "Browser.close"}).encode() + b"\0")
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(proc.pid, signal.SIGKILL)
                proc.wait(timeout=10)
        if proc is not None:  # children (renderer, GPU) of our own process group
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.killpg(proc.pid, signal.SIGKILL)
        for fd in ("_w", "_r"):
            if hasattr(self, fd):
                with contextlib.suppress(OSError):
                    os.close(getattr(self, fd))
                delattr(self, fd)
        self._stderr.close()
        shutil.rmtree(self._user_data, ignore_errors=True)

    def __enter__(self) -> HeadlessChromium:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def render_html(path: str | os.PathLike, *, size: tuple[int, int] = (800, 600),
                settle: float = 1.5, executable: str | None = None) -> PageRender:
    """Render one page in a fresh headless Chromium (:meth:`HeadlessChromium.render`)."""
    with HeadlessChromium(executable) as browser:
        return browser.render(path, size=size, settle=settle)


@dataclass(frozen=True)
class ImageDiff:
    """Pixel difference of two screenshots (:func:`image_difference`).

    Attributes
    ----------
    mean_abs : float
        Mean absolute difference over pixels and channels (0-255 levels).
    changed_fraction : float
        Fraction of pixels whose largest channel difference exceeds the threshold.
    """

    mean_abs: float
    changed_fraction: float


def image_difference(a: np.ndarray, b: np.ndarray, threshold: int = 32) -> ImageDiff:
    """Compare two RGB images of the same shape (uint8)."""
    a = np.asarray(a)
    b = np.asarray(b)
    if a.shape != b.shape:
        raise ValueError(f"images must have the same shape, got {a.shape} and {b.shape}")
    d = np.abs(a.astype(np.int16) - b.astype(np.int16))
    per_pixel = d.max(axis=-1) if d.ndim == 3 else d
    return ImageDiff(mean_abs=float(d.mean()),
                     changed_fraction=float(np.mean(per_pixel > int(threshold))))
