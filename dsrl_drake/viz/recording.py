"""Recordings: one simulation as a self-contained HTML page, and what such a page holds.

:func:`record_html` builds (or takes) a Diagram wired to a Meshcat visualizer, records
one simulation with ``Meshcat.StartRecording`` / ``StopRecording`` /
``PublishRecording`` and writes ``Meshcat.StaticHtml()`` atomically
(:func:`write_html`): one page with three.js, the scene and the animation inlined (no
server, no network). :func:`static_html_summary` decodes what a page holds (objects,
animated paths, frames).
"""

from __future__ import annotations

import base64
import os
import re
from collections.abc import Callable
from pathlib import Path
from typing import Any

from pydrake.geometry import Meshcat

from dsrl_drake.core.checks import check_positive
from dsrl_drake.core.io import atomic_open
from dsrl_drake.viz.drawing import DEFAULT_FPS
from dsrl_drake.viz.server import start_meshcat

__all__ = ["record_html", "static_html_summary", "write_html"]


def write_html(path: str | os.PathLike, html: str) -> Path:
    """Write a page atomically (:func:`dsrl_drake.core.io.atomic_open`), readable by all.

    Parent directories are created; the file gets mode ``0o644`` (a page to open in
    any browser, e.g. served by another user's web server).
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_open(path, "w", encoding="utf-8") as fh:
        os.fchmod(fh.fileno(), 0o644)
        fh.write(html)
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
    return write_html(path, mc.StaticHtml())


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
