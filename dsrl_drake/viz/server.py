"""A Meshcat server on localhost only, and checks of what it serves.

:func:`start_meshcat` binds to ``localhost`` only (Drake's default host is every
interface) on a free port, and raises :class:`MeshcatPortError` with a clear message
when a requested port is taken. :func:`is_loopback_url` and
:func:`non_loopback_addresses` check that a server is not reachable from the network;
:func:`scene_paths_present` asks which scene-tree paths exist (``Meshcat.HasPath``).

Meshcat paths of a ``MeshcatVisualizer`` (default prefix ``visualizer``):
``/drake/visualizer/<model instance>/<body>/...``, e.g. ``/drake/visualizer/iiwa``,
``/drake/visualizer/shovel``, ``/drake/visualizer/gravel/pebble_000``.
``AddDefaultVisualization`` (the point-mass scenario) uses ``/drake/illustration``.
"""

from __future__ import annotations

import fcntl
from collections.abc import Iterable
from urllib.parse import urlparse

from pydrake.geometry import Meshcat, MeshcatParams

from dsrl_drake.core.checks import check_int

__all__ = ["LOCALHOST", "MeshcatPortError", "is_loopback_url", "non_loopback_addresses",
           "scene_paths_present", "start_meshcat"]

#: The only host :func:`start_meshcat` binds to.
LOCALHOST = "localhost"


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
