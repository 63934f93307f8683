"""The ``dsrl`` command line: fit, plot, evaluate, learn, demo, replay, dig.

This module (with ``experiments/``) is the only place that parses arguments or
draws progress bars; the library functions it calls take plain arguments.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def _parse_demos(text: str | None):
    if text is None or text == "all":
        return None
    try:
        return [int(t) for t in text.split(",") if t.strip()]
    except ValueError:
        raise SystemExit(f"dsrl: --demos must be comma-separated integers, got {text!r}") \
            from None


def cmd_fit(args) -> int:
    from dsrl_drake.core.io import write_json
    from dsrl_drake.demos import load_demonstrations, load_lasa
    from dsrl_drake.policies.gmr import GmrPolicy

    if (args.shape is None) == (args.demos_file is None):
        raise ValueError("give exactly one of --shape (a LASA shape) or --demos-file "
                         "(your own demonstrations, .csv or .npz)")
    if args.shape is not None:
        which = "0,1,2" if args.demos is None else args.demos
        demos = load_lasa(args.shape, demos=_parse_demos(which), n_samples=args.n_samples,
                          scale=args.scale)
        source = {"shape": args.shape, "demos": _parse_demos(which)}
    else:
        path = Path(args.demos_file)
        opts = {"units": args.units, "n_samples": args.n_samples} \
            if path.suffix.lower() == ".csv" else {}
        demos = load_demonstrations(path, **opts)
        if args.demos not in (None, "all"):
            demos = demos.subset(_parse_demos(args.demos))
        source = {"demos_file": str(path), "demos": _parse_demos(args.demos)}
    extra = {} if args.stiffness is None else {"default_stiffness": args.stiffness}
    policy = GmrPolicy.fit(demos, args.components, seed=args.seed, **extra)
    out = Path(args.out)
    policy.save(out)
    demos.save(out.with_name(out.stem + "_demos.npz"))
    meta = dict(**source, components=args.components, seed=args.seed, units=demos.units,
                scale=args.scale, n_samples=args.n_samples)
    write_json(out.with_name(out.stem + ".json"), meta, indent=2, newline=False)
    print(f"wrote {out} ({policy})")
    return 0


def cmd_plot(args) -> int:
    from dsrl_drake.demos.demonstrations import Demonstrations
    from dsrl_drake.policies.gmr import GmrPolicy
    from dsrl_drake.runs.rundir import RunDir
    from dsrl_drake.viz.plots import plot_policy

    path = Path(args.policy)
    if path.is_dir():  # a run directory: its learned (else initial) policy and its demos
        rd = RunDir.open(path)
        kind = rd.latest_policy_kind(args.which)
        policy, demos = rd.policy(kind), rd.demos()
        out = Path(args.out) if args.out else path / f"policy_{kind}_field.png"
        title = f"{path.name}: {kind} policy"
    else:
        policy = GmrPolicy.load(path)
        demos_path = path.with_name(path.stem + "_demos.npz")
        demos = Demonstrations.load(demos_path) if demos_path.is_file() else None
        out = Path(args.out) if args.out else path.with_suffix(".png")
        title = path.stem
    plot_policy(policy, demos, path=out, title=title,
                units=demos.units if demos is not None else "mm")
    print(f"wrote {out}")
    return 0


def cmd_evaluate(args) -> int:
    import json

    from dsrl_drake.core.io import write_json
    from dsrl_drake.runs.evaluation import evaluate_policy

    res = evaluate_policy(args.source, args.config, which=args.which)
    print(f"{args.source} on {res['scenario']} ({res['n_situations']} situation(s), "
          "noiseless):")
    for k, v in res["mean"].items():
        print(f"  {k:<24}{v:>14.6g}")
    if args.json:
        write_json(args.json, res, indent=1)
        print(f"wrote {args.json}")
    elif args.verbose:
        print(json.dumps(res["per_situation"]))
    return 0


def _progress_bar(desc: str):
    """A ``progress(done, total, record)`` callback drawing a tqdm bar.

    The bar appears at the first call (before the first update), shows the noiseless
    cost of the theta each update started from, and ends with the summary's final cost
    (the cost of the learned theta, which ``summary.json`` reports).
    """
    from tqdm import tqdm

    bar = None

    def progress(done: int, total: int, record: dict) -> None:
        nonlocal bar
        if bar is None:
            bar = tqdm(total=total, initial=done if not record else done - 1, desc=desc,
                       unit="upd", dynamic_ncols=True)
            if not record:
                bar.refresh()
                return
        if "final_total" in record:
            final = record["final_total"]
            bar.set_postfix_str(f"final cost {final:.6g}" if final is not None else "final")
            bar.close()
            return
        bar.update(1)
        cost = record.get("total/noiseless", float("nan"))
        bar.set_postfix_str(f"cost(theta_{done - 1}) {cost:.4g}" if cost is not None
                            else "cost nan")

    return progress


def _rollout_bar(desc: str = "rollouts"):
    """A ``rollout_progress(done, total)`` callback: a second bar with rate and ETA over
    the rollouts of each backend call (an update, the final evaluation)."""
    from tqdm import tqdm

    bar = None
    last = 0

    def progress(done: int, total: int) -> None:
        nonlocal bar, last
        if bar is None:
            bar = tqdm(total=total, desc=desc, unit="rollout", position=1, leave=False,
                       dynamic_ncols=True)
        elif done <= last or bar.total != total:
            bar.reset(total=total)
        bar.update(done - bar.n)  # through update(), so the rate and ETA are right
        bar.refresh()
        last = done

    return progress


def cmd_learn(args) -> int:
    from dsrl_drake.runs import run_learning

    progress = _progress_bar("updates")
    if args.resume:
        if args.config or args.out:
            raise ValueError("--resume RUN_DIR takes no CONFIG or --out: the run directory "
                             "holds its config")
        run_dir = run_learning(resume=args.resume, progress=progress, force=args.force,
                               rollout_progress=_rollout_bar(),
                               allow_config_change=args.allow_config_change)
    else:
        if not args.config:
            raise SystemExit("dsrl learn: give CONFIG.yaml (or a shipped config's name, e.g. "
                             "fig2_nshape) or --resume RUN_DIR")
        if args.allow_config_change:
            raise ValueError("--allow-config-change applies to --resume only")
        run_dir = run_learning(config=args.config, out=args.out, progress=progress,
                               rollout_progress=_rollout_bar(),
                               force=args.force)
    print(f"run directory: {run_dir}")
    return 0


def cmd_demo(args) -> int:
    from dsrl_drake.demos.demonstrations import load_lasa
    from dsrl_drake.policies.gmr import GmrPolicy
    from dsrl_drake.viz.plots import plot_policy

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for shape in ("NShape", "PShape"):
        demos = load_lasa(shape, demos=[0, 1, 2])
        policy = GmrPolicy.fit(demos, 4, seed=args.seed)
        policy.save(out / f"{shape.lower()}_policy.npz")
        demos.save(out / f"{shape.lower()}_policy_demos.npz")
        written.append(plot_policy(policy, demos, path=out / f"fig1_{shape.lower()}.png",
                                   title=f"{shape}: GMR from 3 demos, 4 Gaussians"))
    from dsrl_drake.runs.learning import demo_learning

    written += demo_learning(out, seed=args.seed, progress=_progress_bar("N-shape via-points"))
    from dsrl_drake.runs.stiffness_report import demo_divergent_field

    written += demo_divergent_field(out, seed=args.seed)
    if not args.no_digging:
        import time

        from tqdm import tqdm

        from dsrl_drake.runs.digging_demo import DEMO_ROLLOUTS, DEMO_UPDATES, demo_digging

        t0 = time.perf_counter()
        # the bar shows from the start: an update of the shipped scene takes about a minute
        with tqdm(total=DEMO_UPDATES, desc="digging updates", unit="upd") as bar:
            def progress(done, total, record):
                if "update" not in record:  # the start / final calls of run_learning
                    return
                bar.update(1)
                cost = record.get("total/noiseless")
                bar.set_postfix(cost=f"{cost:.4g}" if cost is not None else "nan")

            written += demo_digging(out, seed=args.seed, n_updates=DEMO_UPDATES,
                                    n_rollouts=DEMO_ROLLOUTS, workers=args.workers,
                                    progress=progress, log=bar.write)
        print(f"digging step: {time.perf_counter() - t0:.0f} s")
    print("dsrl demo wrote:")
    for w in written:
        print(f"  {w}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    fmt = argparse.ArgumentDefaultsHelpFormatter
    ap = argparse.ArgumentParser(prog="dsrl", description=__doc__.splitlines()[0],
                                 formatter_class=fmt)
    ap.add_argument("--debug", action="store_true",
                    help="show the traceback of an error instead of one line")
    sub = ap.add_subparsers(dest="command", required=True)

    f = sub.add_parser(
        "fit", formatter_class=fmt, help="fit a GMR policy to demonstrations (Rey Sec. 3.1)",
        description="Fit a GMR policy (EM, Rey Eq. (1)-(3)) to LASA demonstrations or to "
                    "your own (.csv: columns demo,t,x1..xd[,v1..vd][,s1..sk], see "
                    "dsrl_drake.demos.files; or a Demonstrations .npz). Writes the policy "
                    ".npz, <stem>_demos.npz and <stem>.json.")
    f.add_argument("--shape", default=None, help="LASA shape, e.g. NShape")
    f.add_argument("--demos-file", default=None, metavar="FILE",
                   help="your demonstrations: .csv or .npz")
    f.add_argument("--demos", default=None,
                   help="comma-separated demo indices or 'all' (LASA default 0,1,2; a file: "
                        "all)")
    f.add_argument("--components", type=int, default=4, help="Gaussians K")
    f.add_argument("--n-samples", type=int, default=None,
                   help="samples per demo (LASA: subsample; CSV: resample)")
    f.add_argument("--scale", type=float, default=1.0, help="LASA position scale (1 = mm)")
    f.add_argument("--units", default="m", help="length unit of a CSV file's positions")
    f.add_argument("--stiffness", type=float, default=None,
                   help="uniform stiffness output s0 (Rey Sec. 5.3) for demos without one")
    f.add_argument("--seed", type=int, default=0, help="EM seed")
    f.add_argument("--out", required=True, help="policy .npz to write")
    f.set_defaults(func=cmd_fit)

    p = sub.add_parser("plot", formatter_class=fmt,
                       help="draw a policy or a run's policy (Rey Fig. 1 style)")
    p.add_argument("policy", help="policy .npz, or a run directory")
    p.add_argument("--which", choices=("initial", "final"), default="final",
                   help="a run directory's policy (final falls back to initial)")
    p.add_argument("--out", default=None, help="PNG path (default: next to the policy)")
    p.set_defaults(func=cmd_plot)

    ev = sub.add_parser("evaluate", formatter_class=fmt,
                        help="cost components of a policy on a scenario, without learning")
    ev.add_argument("source", help="policy .npz (with --config) or a run directory")
    ev.add_argument("--config", default=None,
                    help="run config naming the scenario and task (default: the run "
                         "directory's)")
    ev.add_argument("--which", choices=("initial", "final"), default="final",
                    help="a run directory's policy")
    ev.add_argument("--json", default=None, help="also write the numbers to this JSON file")
    ev.add_argument("--verbose", action="store_true", help="print the per-situation costs")
    ev.set_defaults(func=cmd_evaluate)

    learn = sub.add_parser("learn", formatter_class=fmt,
                           help="run a PI² learning job from a YAML config")
    learn.add_argument("config", nargs="?",
                       help="CONFIG.yaml, or the name of a shipped config (e.g. fig2_nshape; "
                            "see experiments/configs)")
    learn.add_argument("--out", default=None, help="run directory (default: from the config)")
    learn.add_argument("--resume", default=None, metavar="RUN_DIR", help="resume a run")
    learn.add_argument("--force", action="store_true",
                       help="take over the run directory's stale lock (left by a killed run)")
    learn.add_argument("--allow-config-change", nargs="+", default=[], metavar="KEY",
                       help="with --resume: keys of the run's config.yaml that may have "
                            "changed (n_updates, to extend a run; '*' for any, recorded)")
    learn.set_defaults(func=cmd_learn)

    d = sub.add_parser(
        "demo", formatter_class=fmt,
        help="the shipped examples in miniature (what `make demo` runs)",
        description="Fit and plot the N and P shapes, refine the N shape through via-points, "
                    "a short divergent-field run, and (unless --no-digging) 2 updates x 4 "
                    "rollouts of the iiwa digging task with the HTML replay of its final "
                    "rollout (a few minutes on 2 cores).")
    d.add_argument("--out", default="runs/demo", help="folder for everything it writes")
    d.add_argument("--seed", type=int, default=0, help="root seed of fits and learning")
    d.add_argument("--no-digging", action="store_true",
                   help="skip the digging step (the rest takes seconds)")
    d.add_argument("--workers", type=int, default=2,
                   help="worker processes of the digging step (default 2)")
    d.set_defaults(func=cmd_demo)

    from dsrl_drake.cli import viz_commands as cli_viz

    cli_viz.register(sub)
    return ap


#: what reaches the user as one line (exit 2) instead of a traceback: bad input, files,
#: limits (``--debug`` shows the traceback)
USER_ERRORS = (ValueError, TypeError, KeyError, OSError, MemoryError, OverflowError,
               ImportError)


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except USER_ERRORS as exc:
        if getattr(args, "debug", False):
            raise
        msg = str(exc) or type(exc).__name__
        if isinstance(exc, MemoryError):
            msg = f"out of memory ({msg}); reduce the run's size (rollouts, steps, beds)"
        print(f"dsrl {args.command}: error: {msg}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
