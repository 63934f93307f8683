"""Rey Fig. 16-17: does learned variable stiffness beat every constant stiffness? (digging)

The pre-registered study of ``experiments/preregistration/fig16_17_digging.yaml``
(:mod:`dsrl_drake.runs.digging_study`): 24 settled beds split into training /
selection / evaluation sets; the variance-reduction measurement (update 0 of a run on
every training bed), the Fig. 17 sweep of uniform stiffness on every bed, 8 + 8
learning runs (s0 = 150, 400 N/m; 10 updates x 8 rollouts, all rollouts of an update on
one common bed of the training set), each final policy on the evaluation beds, the
block attribution, and the report (exact sign-flip tests over seeds, Holm,
intersection-union over the sweep, crossed bootstrap CIs, verdicts).

Resumable: every unit is written atomically and skipped when found; learning runs
resume from their checkpoints. ``--budget-minutes M`` stops cleanly before a unit that
would not fit. ``--smoke`` runs the whole study on the smoke scene (10 pebbles, 1 s
episodes, 4 beds, 2 seeds, 2 updates x 2 rollouts) in a couple of minutes.

    python experiments/fig16_17_digging.py --budget-minutes 60          # a sitting
    python experiments/fig16_17_digging.py --stages report              # the summary
"""

from __future__ import annotations

import argparse
import copy
import hashlib
import json
import sys
from pathlib import Path

from _cli import CONFIGS

from dsrl_drake.core.config import ConfigError, load_yaml
from dsrl_drake.runs.digging_study import STAGES, Budget, DiggingStudy, load_preregistration
from dsrl_drake.runs.rundir import RunLockedError

EXPERIMENTS = Path(__file__).resolve().parent
REGISTRATION = EXPERIMENTS / "preregistration" / "fig16_17_digging.yaml"
ROOT = EXPERIMENTS.parent


def _smoke(reg: dict, out: Path) -> tuple[dict, str, dict, dict]:
    """The smoke study: the registration scaled down, on 4 smoke beds settled here."""
    from dsrl_drake.scenarios.digging import SMOKE_CONFIG_PATH, load_digging_config, settle_bed

    reg = copy.deepcopy(reg)
    reg["beds"] = {"training": [0, 1], "selection": [2], "evaluation": [3]}
    reg["sweep"]["stiffness"] = [100, 400]
    reg["learning"]["seeds"] = [0, 1]
    reg["attribution"]["beds"] = [3]
    reg["variance"]["n_assignments"] = 50
    reg["confidence_intervals"]["n_boot"] = 200
    cfg = load_digging_config(SMOKE_CONFIG_PATH)
    paths = []
    for seed in range(4):
        p = out / "smoke_beds" / f"bed_{seed}.npz"
        if not p.is_file():
            settle_bed(cfg, seed).save(p)
        paths.append(str(p.resolve()))
    scene = load_yaml(SMOKE_CONFIG_PATH)
    scene["beds"] = paths
    sha = hashlib.sha256(json.dumps(reg, sort_keys=True).encode()).hexdigest()
    return reg, sha, scene, {"n_updates": 2, "pi2.n_rollouts": 2}


def _write_readme(summary: dict) -> None:
    """The claims table of ``summary`` into README.md (atomically) and on stdout."""
    from dsrl_drake.core.io import write_text
    from dsrl_drake.runs.digging_claims import claims_markdown, replace_block

    block = claims_markdown(summary)
    readme = ROOT / "README.md"
    write_text(readme, replace_block(readme.read_text(), block))
    print(block, end="")


def main(argv: list[str] | None = None) -> dict | None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default=None,
                    help="study directory (default: results/fig16_17_digging; with --smoke "
                         "runs/fig16_17_digging_smoke)")
    ap.add_argument("--registration", default=str(REGISTRATION),
                    help="pre-registration YAML (default: the committed one)")
    ap.add_argument("--stages", default=",".join(STAGES),
                    help=f"comma-separated stages (default: all: {','.join(STAGES)})")
    ap.add_argument("--budget-minutes", type=float, default=None,
                    help="stop cleanly before a unit that would not fit (default: none)")
    ap.add_argument("--parallel", default="pool", choices=("none", "pool", "ray"),
                    help="rollout execution (default: pool; results do not depend on it)")
    ap.add_argument("--workers", type=int, default=None, help="pool workers (default: cores)")
    ap.add_argument("--ray-address", default=None, help="Ray cluster (default: local)")
    ap.add_argument("--smoke", action="store_true",
                    help="the study scaled down to the smoke scene (tests)")
    ap.add_argument("--readme", action="store_true",
                    help="run the report stage (from the results there, no simulation) "
                         "and write its claims table into the README (between its digging "
                         "markers)")
    ap.add_argument("--force", action="store_true",
                    help="take over a study lock left by a process on another host "
                         "(default: refuse)")
    args = ap.parse_args(argv)
    try:
        reg, sha = load_preregistration(args.registration)
        out = Path(args.out) if args.out else Path("runs/fig16_17_digging_smoke") \
            if args.smoke else ROOT / "results" / "fig16_17_digging"
        out.mkdir(parents=True, exist_ok=True)
        run_cfg = load_yaml(ROOT / reg["learning"]["config"]) if not args.smoke else \
            load_yaml(CONFIGS / "fig16_17_digging.yaml")
        overrides = {}
        if args.smoke:
            reg, sha, scene, overrides = _smoke(reg, out)
        else:
            from dsrl_drake.scenarios.digging import DEFAULT_CONFIG_PATH

            scene = load_yaml(DEFAULT_CONFIG_PATH)
            n = 1 + max(b for k in ("training", "selection", "evaluation")
                        for b in reg["beds"][k])
            scene["beds"] = [f"data/digging/beds/bed_{i}.npz" for i in range(n)]
        stages = tuple(s for s in args.stages.split(",") if s.strip())
        study = DiggingStudy(reg, sha, out, run_cfg, scene,
                             execution={"parallel": args.parallel, "workers": args.workers,
                                        "ray_address": args.ray_address},
                             budget=Budget(None if args.budget_minutes is None
                                           else 60.0 * args.budget_minutes),
                             overrides=overrides)
        summary = study.run(("report",) if args.readme else stages, force=args.force)
        if args.readme:
            _write_readme(summary)
            return summary
    except (ConfigError, ValueError, FileNotFoundError, RunLockedError) as e:
        print(f"fig16_17_digging: {e}", file=sys.stderr)
        raise SystemExit(2) from None
    if summary is not None:
        _print(summary)
    return summary


def _print(s: dict) -> None:
    best = s.get("best_constant")
    if best:
        print(f"best constant (selection beds): s = {best['s']:g} N/m, "
              f"{best['mean_evaluation']:.3f} on the evaluation beds")
    for s0, d in s.get("learning", {}).items():
        print(f"s0 = {s0}: {d['n_seeds']}/{d['n_registered']} seeds, total "
              f"{d['initial_mean']:.3f} -> {d['final_mean']:.3f} "
              f"[{d['final_ci'][0]:.3f}, {d['final_ci'][1]:.3f}]")
    for k, t in s.get("tests", {}).items():
        p = t.get("p_holm", t.get("p"))
        print(f"  {k}: {t.get('verdict')}" + ("" if p is None else f" (p = {p:.4f})"))
    print(f"complete: {s['complete']}; {s['note']}")


if __name__ == "__main__":
    main()
