"""The ``dsrl replay`` and ``dsrl dig`` subcommands (Meshcat); registered by :mod:`dsrl_drake.cli`.

``dsrl replay RUN_DIR [--update U] [--out FILE] [--recompute] [--situation S]``
    writes a self-contained HTML animation of the nominal rollout of update U
    (default: the latest) into the run directory (:func:`dsrl_drake.replay.replay_run`).
``dsrl dig --meshcat [--duration T] [--port P] [--scene auto|hold|digging]``
    shows the digging scene live in Meshcat (bound to localhost; the URL is printed)
    and simulates it: with ``--scene digging`` (or ``auto`` when the scenario's config,
    demonstrations and beds are present) the demonstrated policy's rollout on bed 0 of
    :mod:`dsrl_drake.scenarios.digging`; otherwise (``hold``) the iiwa + shovel + gravel
    box + a few pebbles, the arm held at its nominal posture
    (:func:`dsrl_drake.viz.build_iiwa_scene`). ``--html FILE`` also writes the
    recording as a static page.

Wire-up (in ``cli.build_parser``): ``from . import cli_viz; cli_viz.register(sub)``.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

__all__ = ["cmd_dig", "cmd_replay", "register"]


def cmd_replay(args: argparse.Namespace) -> int:
    """``dsrl replay``: write ``replay_update_<u>.html`` for a run directory."""
    from .replay import replay_run

    t0 = time.perf_counter()
    path = replay_run(args.run_dir, update=args.update, out=args.out,
                      recompute=args.recompute, situation=args.situation, fps=args.fps)
    size = path.stat().st_size / 1e6
    print(f"wrote {path} ({size:.1f} MB, {time.perf_counter() - t0:.1f} s); open it in a "
          "browser (self-contained, works offline)")
    return 0


def _digging_available() -> tuple[bool, str]:
    """Whether the digging scenario can run here (its module, config, demos and beds)."""
    try:
        from .scenarios import digging as dg
    except ImportError as exc:
        return False, f"dsrl_drake.scenarios.digging does not import ({exc})"
    path = getattr(dg, "DEFAULT_CONFIG_PATH", None)
    if path is None or not Path(path).is_file():
        return False, f"no digging scenario config at {path}"
    try:
        cfg = dg.load_digging_config(path)
    except (ValueError, TypeError, FileNotFoundError) as exc:
        return False, f"the digging config does not load ({exc})"
    if not cfg.beds or not cfg.resolve(cfg.beds[0]).is_file():
        return False, "no settled gravel bed file"
    if not cfg.resolve(cfg.demos).is_file():
        return False, f"no demonstrations at {cfg.resolve(cfg.demos)}"
    return True, str(path)


def _build_digging(meshcat: Any):  # pragma: no cover - needs the digging data
    """The digging Diagram with the demonstrated policy (4 Gaussians, uniform s0) and bed 0."""
    from .digging import load_digging_demos
    from .policy import GmrPolicy
    from .scenarios import digging as dg

    cfg = dg.load_digging_config(dg.DEFAULT_CONFIG_PATH)
    demos = load_digging_demos(cfg.resolve(cfg.demos)).demos
    policy = GmrPolicy.fit(demos, 4, seed=0, n_in=2, extra_names=("omega",),
                           default_stiffness=cfg.episode.default_stiffness)
    handle = dg.build_digging_diagram(policy, cfg, meshcat=meshcat)
    bed = dg.load_beds([cfg.beds[0]], cfg)[0]
    return handle, bed


def cmd_dig(args: argparse.Namespace) -> int:
    """``dsrl dig``: simulate the digging scene, live in Meshcat with ``--meshcat``."""
    from . import viz

    if args.duration <= 0:
        raise ValueError(f"--duration must be positive, got {args.duration}")
    if not args.meshcat and args.html is None:
        raise SystemExit("dsrl dig: give --meshcat (live view on localhost) and/or --html FILE")
    scene = args.scene
    if scene == "auto":
        ok, why = _digging_available()
        scene = "digging" if ok else "hold"
        if not ok:
            print(f"dsrl dig: digging scenario not available ({why}); showing the iiwa + "
                  "shovel + gravel box scene holding its posture")
    meshcat = None
    try:
        meshcat = viz.start_meshcat(args.port) if args.meshcat else viz.start_meshcat(0)
    except viz.MeshcatPortError as exc:
        raise SystemExit(f"dsrl dig: error: {exc}") from None
    if args.meshcat:
        print(f"Meshcat (localhost only): {meshcat.web_url()}", flush=True)
    rate = args.realtime_rate if args.meshcat else 0.0  # pace only a live view
    if scene == "digging":
        handle, bed = _build_digging(meshcat)

        def simulate(h):
            h.simulator.set_target_realtime_rate(rate)
            return h.simulate(bed, None, duration=args.duration)
    else:
        handle = viz.build_iiwa_scene(meshcat, n_pebbles=args.pebbles)

        def simulate(h):
            return h.simulate(args.duration, realtime_rate=rate)
    viz.set_perspective_view(meshcat)
    if args.meshcat and args.wait_for_browser:
        print("waiting for a browser to connect ...", flush=True)
        while meshcat.GetNumActiveConnections() == 0:
            time.sleep(0.1)
    result: dict = {}
    if args.html is not None:
        path = viz.record_html(handle, lambda h: result.update(simulate(h)), args.html,
                               meshcat=meshcat, view=viz.set_perspective_view)
        print(f"wrote {path}")
    else:
        result.update(simulate(handle))
    wall = float(result.get("wall_time", float("nan")))
    print(f"simulated {args.duration:g} s of the {scene} scene in {wall:.2f} s wall "
          f"(real-time factor {args.duration / wall:.2f})" if wall == wall else
          f"simulated {args.duration:g} s of the {scene} scene")
    if args.meshcat:
        linger = args.linger
        if linger < 0 and not sys.stdin.isatty():
            linger = 0.0
        if linger < 0:
            print("serving the scene; Ctrl-C to quit", flush=True)
            try:
                while True:
                    time.sleep(1.0)
            except KeyboardInterrupt:
                pass
        elif linger > 0:
            print(f"serving the scene for {linger:g} s", flush=True)
            time.sleep(linger)
    return 0


def register(subparsers: Any) -> None:
    """Add the ``replay`` and ``dig`` subcommands to ``subparsers`` (from ``add_subparsers``)."""
    r = subparsers.add_parser(
        "replay", help="write an HTML animation of a run's nominal rollout (Meshcat)",
        description="Rebuild a run's scenario with a Meshcat visualizer, simulate the "
                    "nominal rollout of one update and write a self-contained HTML page "
                    "(default RUN_DIR/replay_update_<U>.html).")
    r.add_argument("run_dir", metavar="RUN_DIR", help="a run directory (dsrl learn)")
    r.add_argument("--update", type=int, default=None, metavar="U",
                   help="theta after U updates (0 = initial; negative from the end; "
                        "default: the latest)")
    r.add_argument("--out", default=None, metavar="FILE", help="HTML file to write")
    r.add_argument("--recompute", action="store_true",
                   help="re-run the learning in memory if the run does not store update U")
    r.add_argument("--situation", type=int, default=0, metavar="S",
                   help="start/situation index of the run to show (default 0)")
    r.add_argument("--fps", type=float, default=32.0, help="animation frames per second")
    r.set_defaults(func=cmd_replay)

    d = subparsers.add_parser(
        "dig", help="the iiwa digging scene, live in Meshcat on localhost",
        description="Simulate the digging scene and show it live in Meshcat (bound to "
                    "localhost; the URL is printed).")
    d.add_argument("--meshcat", action="store_true",
                   help="serve the scene live in Meshcat on localhost")
    d.add_argument("--port", type=int, default=None,
                   help="Meshcat port (default: the first free one from 7000)")
    d.add_argument("--duration", type=float, default=2.0, help="simulated seconds (default 2)")
    d.add_argument("--scene", choices=("auto", "hold", "digging"), default="auto",
                   help="digging: the scenario's demonstrated scoop; hold: the robot "
                        "holding its posture over the gravel; auto: digging if available")
    d.add_argument("--pebbles", type=int, default=12, help="pebbles of the hold scene")
    d.add_argument("--realtime-rate", type=float, default=1.0,
                   help="pace the simulation (1 = real time, 0 = as fast as possible)")
    d.add_argument("--html", default=None, metavar="FILE",
                   help="also write the recording as a self-contained HTML page")
    d.add_argument("--wait-for-browser", action="store_true",
                   help="start simulating once a browser has connected")
    d.add_argument("--linger", type=float, default=-1.0, metavar="S",
                   help="keep serving S seconds after the simulation (default: until "
                        "Ctrl-C when run in a terminal, else 0)")
    d.set_defaults(func=cmd_dig)
