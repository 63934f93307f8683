"""The pre-registered digging study (Rey Sec. 6, Fig. 16-17): stages, budget, statistics.

A study is fixed by its pre-registration (``experiments/preregistration/
fig16_17_digging.yaml``: beds split into training / selection / evaluation sets, the
sweep, the learning runs, the tests). :class:`DiggingStudy` runs it in resumable
stages, each unit written atomically and skipped when found:

1. ``variance`` -- the 8 rollouts of update 0 (seed, s0 of the registration) on every
   training bed: the factorial cost matrix (rollout x bed), from which the PI^BB update
   of every bed draw is computed exactly (the learner's own ``tell``): one bed per
   rollout (``bed_mode: seed``) against one common bed (``bed_mode: update``), measured
   against the update on the bed-averaged cost (the update's expectation over beds);
   and the share of the weights' variance the bed explains (eta^2);
2. ``sweep`` -- the demonstrated policy with uniform stiffness s on every bed (Fig. 17);
3. ``learning`` -- one run directory per (s0, seed), common-bed schedule over the
   training beds, the final policy evaluated on the evaluation beds (run in the order
   seed-major, so a partial study holds both s0 for the first seeds);
4. ``attribution`` -- each final theta with its stiffness block, then its trajectory
   block, reset to the initial value, on the attribution beds;
5. ``profile`` -- item 4's "why the stiffness goes where it goes": from each run's
   evaluation (initial and final policy on every evaluation bed), the applied
   stiffness along the scoop against where the blade (the deepest point of its
   bottom face) is below the bed's initial surface
   (:mod:`dsrl_drake.evaluation.digging`); no simulation (exploratory: not a
   registered test);
6. ``report`` -- ``summary.json`` (claims, tests, CIs, verdicts; "pending" until every
   registered unit exists) and the figures.

Every stage result records the sha256 of the registration; a result computed under
another registration is an error, not a silent mix. ``stages.json`` accumulates each
stage's wall time over sittings. One process owns the study directory at a time
(``lock.json``, :meth:`~dsrl_drake.runs.rundir.RunDir.lock`). A budget (``budget_s``)
is checked before each unit starts, from the measured cost of the units before it, so
a sitting ends cleanly.
"""

from __future__ import annotations

import copy
import hashlib
import json
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from dsrl_drake.core.config import ConfigError, load_yaml
from dsrl_drake.core.io import load_npz, write_json, write_npz
from dsrl_drake.evaluation.stats import (
    crossed_bootstrap_ci,
    holm,
    intersection_union,
    sign_flip_test,
    smallest_sign_flip_p,
    verdict,
)
from dsrl_drake.learning.pi2 import RolloutResult
from dsrl_drake.learning.pi2.update import cost_weights
from dsrl_drake.runs.config import load_config
from dsrl_drake.runs.digging_runs import evaluate_on_beds
from dsrl_drake.runs.learning import run_learning
from dsrl_drake.runs.problem import build_problem

__all__ = ["STAGES", "Budget", "DiggingStudy", "load_preregistration"]

STAGES = ("variance", "sweep", "learning", "attribution", "profile", "report")
COMPONENTS = ("gravel", "goal", "force", "stiffness", "acceleration", "control")
_BED_SETS = ("training", "selection", "evaluation")


def load_preregistration(path: str | Path) -> tuple[dict, str]:
    """The registration (a mapping) and the sha256 of its file's bytes."""
    p = Path(path)
    raw = p.read_bytes()
    reg = load_yaml(p)
    for key in ("version", "alpha", "beds", "sweep", "learning", "tests"):
        if key not in reg:
            raise ConfigError(f"{p}: the pre-registration has no '{key}'")
    beds = reg["beds"]
    for k in _BED_SETS:
        if not beds.get(k):
            raise ConfigError(f"{p}: beds.{k} is empty")
    flat = [b for k in _BED_SETS for b in beds[k]]
    if len(set(flat)) != len(flat):
        raise ConfigError(f"{p}: the bed sets overlap: {beds}")
    return reg, hashlib.sha256(raw).hexdigest()


@dataclass
class Budget:
    """Wall-clock budget of a sitting: ``allows(estimate_s)`` before a unit starts."""

    seconds: float | None = None
    start: float = field(default_factory=time.monotonic)

    def left(self) -> float:
        """Seconds left (inf without a budget)."""
        return float("inf") if self.seconds is None else \
            self.seconds - (time.monotonic() - self.start)

    def allows(self, estimate_s: float) -> bool:
        """Whether a unit estimated to take ``estimate_s`` fits in what is left."""
        return estimate_s <= self.left()


class _OutOfBudget(Exception):
    pass


class DiggingStudy:
    """The registered study in directory ``out`` (see the module docstring).

    Parameters
    ----------
    registration : mapping
        :func:`load_preregistration`'s mapping.
    sha : str
        Its sha256 (recorded in, and checked against, every result).
    out : path
    run_config : mapping
        The learning run config (``registration.learning.config`` loaded), before the
        study's overrides.
    scene : mapping
        The digging scene config; its ``beds`` list must hold every registered bed
        index (the study's bed i is ``scene["beds"][i]``).
    execution : mapping
        ``parallel``, ``workers``, ``ray_address`` (results do not depend on them).
    budget : Budget, optional
    say : callable(str), optional
        Progress lines (default ``print``).
    overrides : mapping, optional
        Run-config keys set on every run (e.g. ``n_updates``, ``pi2.n_rollouts`` for a
        smoke study); recorded in the results.
    """

    def __init__(self, registration: dict, sha: str, out: str | Path, run_config: dict,
                 scene: dict, execution: dict | None = None, budget: Budget | None = None,
                 say: Callable[[str], None] | None = None,
                 overrides: dict | None = None) -> None:
        self.reg, self.sha = registration, sha
        self.out = Path(out)
        self.run_config, self.scene = run_config, scene
        self.execution = dict(execution or {})
        self.budget = budget or Budget()
        self.say = say or print
        self.overrides = dict(overrides or {})
        n = len(scene["beds"])
        beds = self.reg["beds"]
        for k in _BED_SETS:
            bad = [b for b in beds[k] if not 0 <= int(b) < n]
            if bad:
                raise ConfigError(f"beds.{k}: indices {bad} out of range (the scene lists "
                                  f"{n} beds)")
        self.all_beds = sorted(b for k in _BED_SETS for b in beds[k])
        self.out.mkdir(parents=True, exist_ok=True)
        self._check_registration()

    # ---------------------------------------------------------------- bookkeeping
    def inputs(self) -> dict:
        """Fingerprints of everything besides the registration a result depends on: the
        learning config, the scene, every bed and demonstration file, the overrides."""
        from dsrl_drake.resources import resolve_path

        def digest(obj) -> str:
            return hashlib.sha256(json.dumps(obj, sort_keys=True, default=str).encode()
                                  ).hexdigest()

        def file_digest(p) -> str:
            return hashlib.sha256(resolve_path(p).read_bytes()).hexdigest()

        files = {str(b): file_digest(b) for b in self.scene["beds"]}
        demos = self.scene.get("demos")
        if demos:
            files[str(demos)] = file_digest(demos)
        return {"run_config": digest(self.run_config), "scene": digest(
            {k: v for k, v in self.scene.items() if k != "beds"}), "files": files,
            "overrides": self.overrides}

    def _check_registration(self) -> None:
        path = self.out / "registration.json"
        inputs = self.inputs()
        if path.is_file():
            old = json.loads(path.read_text())
            if old["sha256"] != self.sha:
                raise ConfigError(f"{self.out} holds a study registered as {old['sha256'][:12]}"
                                  f"; this registration is {self.sha[:12]}: use a new --out")
            if "inputs" not in old:  # a study begun before inputs were fingerprinted
                old["inputs"] = inputs
                write_json(path, old)
            elif old["inputs"] != inputs:
                changed = sorted(k for k in inputs if old["inputs"].get(k) != inputs[k])
                raise ConfigError(f"{self.out}: the study's inputs changed since it began "
                                  f"({', '.join(changed)}): results would mix; restore them "
                                  f"or use a new --out")
        else:
            write_json(path, {"sha256": self.sha, "registration": self.reg,
                              "overrides": self.overrides, "inputs": inputs})

    def _stage_time(self, stage: str, seconds: float, done_units: int) -> None:
        path = self.out / "stages.json"
        st = json.loads(path.read_text()) if path.is_file() else {}
        row = st.setdefault(stage, {"wall_s": 0.0, "units": 0, "sittings": []})
        row["wall_s"] += seconds
        row["units"] += done_units
        write_json(path, st)

    def _unit(self, stage: str, path: Path, estimate_s: float, compute: Callable[[], dict]
              ) -> dict | None:
        """A unit's result: loaded if ``path`` exists, else computed (if the budget allows),
        stamped with the registration and written atomically."""
        if path.is_file():
            res = json.loads(path.read_text())
            if res.get("registration") != self.sha:
                raise ConfigError(f"{path} was computed under another registration")
            return res
        if not self.budget.allows(estimate_s):
            raise _OutOfBudget(stage)
        t0 = time.perf_counter()
        res = compute()
        res.update(registration=self.sha, wall_s=time.perf_counter() - t0)
        path.parent.mkdir(parents=True, exist_ok=True)
        write_json(path, res)
        self._stage_time(stage, res["wall_s"], 1)
        return res

    def _estimate(self, stage: str, default: float) -> float:
        path = self.out / "stages.json"
        st = json.loads(path.read_text()) if path.is_file() else {}
        row = st.get(stage)
        return default if not row or not row["units"] else row["wall_s"] / row["units"]

    # ---------------------------------------------------------------- configs
    def run_config_for(self, s0: float, seed: int, *, learn: bool) -> dict:
        """The run config of a learning run (``learn``) or of the sweep point s = ``s0``."""
        cfg = copy.deepcopy(self.run_config)
        cfg["policy"]["default_stiffness"] = float(s0)
        cfg.update(seed=int(seed), name=f"digging_s0_{s0:g}_seed{seed}", **self.execution)
        scen = {"type": "digging", "digging": copy.deepcopy(self.scene)}
        if learn:
            ov = self.reg["learning"].get("overrides", {})
            scen.update(ov.get("scenario", {"bed_mode": "update"}))
            scen["learn_beds"] = [int(b) for b in self.reg["beds"][ov.get("beds", "training")]]
            scen["eval_beds"] = [int(b) for b in self.reg["beds"][self.reg["learning"].get(
                "evaluate", "evaluation")]]
        else:
            scen["eval_beds"] = list(self.all_beds)
        cfg["scenario"] = scen
        for key, v in self.overrides.items():
            d = cfg
            *head, last = key.split(".")
            for h in head:
                d = d[h]
            d[last] = v
        return cfg

    # ---------------------------------------------------------------- stages
    def run(self, stages: tuple[str, ...] = STAGES, *, force: bool = False) -> dict | None:
        """Run the stages in order; returns the report (when ``"report"`` is asked).

        The study directory is locked meanwhile (``force``: take over a lock left by a
        process on another host, :meth:`~dsrl_drake.runs.rundir.RunDir.lock`).
        """
        bad = set(stages) - set(STAGES)
        if bad:
            raise ValueError(f"unknown stages {sorted(bad)}; known: {STAGES}")
        from dsrl_drake.runs.rundir import RunDir

        # one study process per directory (the stage files are read-modify-written);
        # a second one gets RunLockedError naming the owner
        with RunDir(self.out).lock(force=force):
            try:
                for st in STAGES[:-1]:
                    if st in stages:
                        getattr(self, f"stage_{st}")()
            except _OutOfBudget as e:
                self.say(f"budget: stopping before the next '{e}' unit "
                         f"({max(self.budget.left(), 0) / 60:.1f} min left)")
            return self.report() if "report" in stages else None

    def stage_variance(self) -> dict | None:
        """Item 1: the factorial (rollout x training bed) cost matrix of update 0."""
        v = self.reg.get("variance")
        if not v:
            return None
        path = self.out / "variance.json"
        beds = [int(b) for b in self.reg["beds"]["training"]]
        cache = self.out / "cache"
        cache.mkdir(parents=True, exist_ok=True)
        cfg = self.run_config_for(float(v["s0"]), int(v["seed"]), learn=True)
        problem = None
        try:
            for b in beds:
                f = cache / f"variance_bed_{b}.npz"
                if f.is_file():
                    continue
                if path.is_file():
                    break
                if not self.budget.allows(self._estimate("variance", 600.0)):
                    raise _OutOfBudget("variance")
                if problem is None:
                    problem = build_problem(load_config(cfg))
                t0 = time.perf_counter()
                learner = problem.make_learner(int(v["seed"]))
                thetas, eps = learner.ask()
                tb = problem.backend.run(thetas, situations=np.full(thetas.shape[0], b))
                c = problem.task.cost(tb)
                arrays = {f"step_{k}": np.asarray(a, float) for k, a in c.per_step.items()}
                arrays.update({f"term_{k}": np.asarray(a, float) for k, a in c.terminal.items()})
                write_npz(f, states=tb.policy_states, failed=np.asarray(
                    tb.failed if tb.failed is not None else np.zeros(len(thetas), bool)),
                    thetas=thetas, eps=eps, **arrays)
                self._stage_time("variance", time.perf_counter() - t0, 1)
                self.say(f"variance: bed {b} done ({time.perf_counter() - t0:.0f} s)")
            if problem is None and not path.is_file():
                problem = build_problem(load_config(cfg), check_memory=False)
            return self._unit("variance", path, 60.0,
                              lambda: variance_analysis(problem, cache, beds, v, self.reg))
        finally:
            if problem is not None:
                problem.backend.close()

    def stage_sweep(self) -> list[dict]:
        """Fig. 17: the demonstrated policy, uniform stiffness s, on every bed."""
        rows = []
        for s in self.reg["sweep"]["stiffness"]:
            path = self.out / "sweep" / f"s_{float(s):g}.json"
            rows.append(self._unit("sweep", path, self._estimate("sweep", 900.0),
                                   lambda s=s: self._sweep_point(float(s))))
            self.say(f"sweep: s = {float(s):g} N/m, mean total {rows[-1]['mean']:.3f}")
        return rows

    def _sweep_point(self, s: float) -> dict:
        problem = build_problem(load_config(self.run_config_for(s, 0, learn=False)))
        try:
            tb, comp = evaluate_on_beds(problem, problem.policy.theta[None])
        finally:
            problem.backend.close()
        payload = comp.pop("payload")[0]
        total = sum(comp.values())[0]
        stiff = np.nanmean(tb.stiffness[..., 0].reshape(len(self.all_beds), -1), axis=1)
        return {"s": s, "beds": self.all_beds, "total": total.tolist(),
                "mean": float(np.nanmean(total)), "std": float(np.nanstd(total)),
                "payload": payload.tolist(), "mean_stiffness": stiff.tolist(),
                "components": {k: v[0].tolist() for k, v in comp.items()},
                "failed": np.asarray(tb.failed, bool).tolist() if tb.failed is not None
                else [False] * len(self.all_beds)}

    def learning_jobs(self) -> list[tuple[float, int]]:
        """(s0, seed) in the order they run: seed-major."""
        L = self.reg["learning"]
        return [(float(s0), int(seed)) for seed in L["seeds"] for s0 in L["s0"]]

    def run_dir(self, s0: float, seed: int) -> Path:
        return self.out / "runs" / f"s0_{s0:g}_seed{seed}"

    def stage_learning(self) -> None:
        """Every registered (s0, seed) run, resumed from its checkpoint, in budget."""
        from tqdm import tqdm

        n_up = int(self.run_config_for(150.0, 0, learn=True)["n_updates"])
        for s0, seed in self.learning_jobs():
            rd = self.run_dir(s0, seed)
            if (rd / "summary.json").is_file():
                self._check_run(rd)
                continue
            while not (rd / "summary.json").is_file():  # sittings of a run, in budget
                per_update = self._estimate("learning_update", 300.0)
                finalize = self._estimate("learning_finalize", 600.0)
                done = _updates_done(rd)
                left = n_up - done
                room = self.budget.left() - finalize
                fit = left if room == float("inf") else int(room // per_update) if left else 0
                if left and fit < 1:
                    raise _OutOfBudget("learning")
                if not left and not self.budget.allows(finalize):
                    raise _OutOfBudget("learning")
                stop = None if fit >= left else fit
                bar = tqdm(total=n_up, initial=done, desc=f"learn s0={s0:g} seed {seed}",
                           unit="upd", leave=False)
                marks = {"t": time.perf_counter(), "updates": 0}

                def progress(d, total, rec, bar=bar, marks=marks):
                    if "update" in rec:
                        now = time.perf_counter()
                        self._stage_time("learning_update", now - marks["t"], 1)
                        marks["t"] = now
                        bar.n = d
                        bar.set_postfix(cost=f"{rec.get('total/noiseless', float('nan')):.3f}")
                        bar.refresh()
                    elif "final_total" in rec:
                        self._stage_time("learning_finalize", time.perf_counter() - marks["t"], 1)

                rbar = tqdm(total=0, desc="  rollouts", unit="rollout", leave=False, position=1)

                def rollouts(d, total, rbar=rbar):
                    if d <= rbar.n or rbar.total != total:
                        rbar.reset(total=total)
                    rbar.update(d - rbar.n)

                if (rd / "checkpoint.npz").is_file() or (rd / "config.yaml").is_file():
                    run_learning(resume=rd, progress=progress, rollout_progress=rollouts,
                                 stop_after=stop)
                else:
                    run_learning(self.run_config_for(s0, seed, learn=True), out=rd,
                                 progress=progress, rollout_progress=rollouts, stop_after=stop)
                rbar.close()
                bar.close()
            s = json.loads((rd / "summary.json").read_text())
            self.say(f"learning: s0 = {s0:g}, seed {seed}: total {s['initial']['total']:.3f} "
                     f"-> {s['final']['total']:.3f} on the evaluation beds")

    def _check_run(self, rd: Path) -> None:
        s = json.loads((rd / "summary.json").read_text())
        want = [int(b) for b in self.reg["beds"][self.reg["learning"].get("evaluate",
                                                                        "evaluation")]]
        if s.get("eval_beds") != want:
            raise ConfigError(f"{rd}: evaluated on beds {s.get('eval_beds')}, the registration "
                              f"says {want}")

    def stage_attribution(self) -> None:
        """Item 4: final theta with one block reset to its initial value."""
        a = self.reg.get("attribution")
        if not a:
            return
        for s0, seed in self.learning_jobs():
            rd = self.run_dir(s0, seed)
            if not (rd / "summary.json").is_file():
                continue
            path = self.out / "attribution" / f"s0_{s0:g}_seed{seed}.json"
            self._unit("attribution", path, self._estimate("attribution", 400.0),
                       lambda rd=rd, s0=s0, seed=seed: self._attribute(rd, s0, seed, a))

    def _attribute(self, rd: Path, s0: float, seed: int, a: dict) -> dict:
        from dsrl_drake.runs.rundir import RunDir

        run = RunDir.open(rd)
        final = run.policy("final")
        initial = run.policy("initial")
        blocks = np.asarray(final.param_layout().block)
        th_f, th_0 = final.theta, initial.theta
        stiff = blocks == "stiffness"
        thetas = {"final": th_f, "initial": th_0,
                  "stiffness_reset": np.where(stiff, th_0, th_f),
                  "trajectory_reset": np.where(stiff, th_f, th_0)}
        beds = [int(b) for b in a["beds"]]
        summary = json.loads((rd / "summary.json").read_text())
        col = {b: j for j, b in enumerate(summary["eval_beds"])}
        if any(b not in col for b in beds):
            raise ConfigError(f"attribution beds {beds} are not all evaluation beds of {rd}")
        cfg = self.run_config_for(s0, seed, learn=True)
        cfg["scenario"]["eval_beds"] = beds
        problem = build_problem(load_config(cfg), policy=initial, demos=run.demos())
        try:  # only the two mixed thetas: final and initial are in the run's summary
            _, comp = evaluate_on_beds(problem, np.stack([thetas["stiffness_reset"],
                                                          thetas["trajectory_reset"]]))
        finally:
            problem.backend.close()
        comp.pop("payload")
        mixed = sum(comp.values())
        out = {"final": [summary["final"]["per_bed"][col[b]] for b in beds],
               "initial": [summary["initial"]["per_bed"][col[b]] for b in beds],
               "stiffness_reset": mixed[0].tolist(), "trajectory_reset": mixed[1].tolist()}
        return {"s0": s0, "seed": seed, "beds": beds, "total": out,
                "n_params": {"stiffness": int(stiff.sum()), "trajectory": int((~stiff).sum())},
                "change": attribution_change(out)}

    def stage_profile(self) -> None:
        """Item 4: the stiffness along the scoop against the blade's depth in the gravel."""
        from dsrl_drake.runs.rundir import RunDir

        for s0, seed in self.learning_jobs():
            rd = self.run_dir(s0, seed)
            path = self.out / "profile" / f"s0_{s0:g}_seed{seed}.json"
            if not (rd / "summary.json").is_file() or path.is_file():
                continue
            if not RunDir(rd).file(RunDir.EVALUATION).is_file():  # not committed (large)
                self.say(f"profile: {rd.name} has no evaluation.npz here (it is not "
                         f"committed); skipped")
                continue
            self._unit("profile", path, self._estimate("profile", 5.0),
                       lambda rd=rd, s0=s0, seed=seed: self._profile(rd, s0, seed))

    def _surfaces(self, beds: list[int]) -> dict[int, dict]:
        from dsrl_drake.resources import resolve_path
        from dsrl_drake.scenarios.digging import Bed, bed_surface_profile, load_digging_config

        cfg = load_digging_config(copy.deepcopy(self.scene))
        return {b: bed_surface_profile(Bed.load(resolve_path(self.scene["beds"][b])), cfg)
                for b in beds}

    def _profile(self, rd: Path, s0: float, seed: int) -> dict:
        from dsrl_drake.runs.rundir import RunDir
        from dsrl_drake.scenarios.digging import load_digging_config
        from dsrl_drake.scenarios.models import SHOVEL_BLADE_BOTTOM

        cfg = load_digging_config(copy.deepcopy(self.scene))
        summary = json.loads((rd / "summary.json").read_text())
        ev = RunDir(rd).load_evaluation()
        beds = [int(b) for b in summary["eval_beds"]]
        return stiffness_profile(ev["x"], ev["stiffness"], self._surfaces(beds), beds,
                                 goal=np.asarray(cfg.episode.goal, float), dt=cfg.dt,
                                 s0=s0, seed=seed, blade=np.asarray(SHOVEL_BLADE_BOTTOM))

    # ---------------------------------------------------------------- report
    def report(self) -> dict:
        """Claims, tests, CIs and verdicts from what exists; figures."""
        summary = study_report(self)
        write_json(self.out / "summary.json", summary)
        try:
            from dsrl_drake.viz.digging_study import draw_study_figures

            draw_study_figures(summary, self.out)
        except ImportError:  # pragma: no cover - matplotlib is a dependency
            pass
        return summary


def attribution_change(total: dict) -> dict:
    """The cost change of learning split over the stiffness and trajectory blocks.

    ``total``: per-bed totals of ``final`` (both blocks learned), ``initial`` (neither),
    ``stiffness_reset`` (stiffness back to initial: only the trajectory learned) and
    ``trajectory_reset`` (only the stiffness learned). ``only_stiffness`` /
    ``only_trajectory``: the change with one block learned; ``interaction``: what the two
    do together beyond their sum; ``shapley_*``: the order-free split (the mean of the
    block's effect added first and added last), which sums to ``total``.
    """
    T0, T1 = np.asarray(total["final"], float), np.asarray(total["initial"], float)
    Ts = np.asarray(total["trajectory_reset"], float)   # stiffness learned only
    Tt = np.asarray(total["stiffness_reset"], float)    # trajectory learned only
    d = float(np.nanmean(T0 - T1))
    only_s, only_t = float(np.nanmean(Ts - T1)), float(np.nanmean(Tt - T1))
    sh_s = 0.5 * (only_s + float(np.nanmean(T0 - Tt)))
    sh_t = 0.5 * (only_t + float(np.nanmean(T0 - Ts)))
    return {"total": d, "only_stiffness": only_s, "only_trajectory": only_t,
            "interaction": d - only_s - only_t, "shapley_stiffness": sh_s,
            "shapley_trajectory": sh_t,
            "share_stiffness": sh_s / d if d != 0 else float("nan")}


PROFILE_BIN_S = 0.1  #: s: the time bins of the stored stiffness / depth curves


def stiffness_profile(x: np.ndarray, stiffness: np.ndarray, surfaces: dict[int, dict],
                      beds: list[int], *, goal: np.ndarray, dt: float, s0: float, seed: int,
                      blade: np.ndarray, bin_s: float = PROFILE_BIN_S) -> dict:
    """One run's stiffness along the scoop against the blade's depth in the gravel.

    Parameters
    ----------
    x : array (2, B, n + 1, 3)
        Measured tool pose ``[x1, x2, phi] - goal`` of the initial (0) and final (1)
        policy on the B evaluation beds (the run's ``evaluation.npz``).
    stiffness : array (2, B, n)
        Applied stiffness (N/m) at steps 0..n-1 (paired with the poses 0..n-1).
    surfaces : dict bed -> ``bed_surface_profile`` mapping
    beds : list of int
        The bed of each column.
    goal : array (3,)
    dt : float
    blade : array (m, 2)
        Points of the blade in the tool frame whose deepest one is "the blade"
        (:data:`~dsrl_drake.scenarios.models.SHOVEL_BLADE_BOTTOM`).

    Returns
    -------
    dict
        Per policy (``"initial"``, ``"final"``): per-bed phase means of the stiffness
        (:func:`~dsrl_drake.evaluation.digging.phase_means`), entry / exit times (s), the
        share of the episode in the gravel, the largest depth, and curves over time
        bins (over the beds: mean stiffness, mean depth, share of beds with the blade in
        the gravel, failed rollouts left out); ``"t"`` the bin centres.
    """
    from dsrl_drake.evaluation.digging import PHASES, blade_points, deepest, phase_means, time_bins

    x = np.asarray(x, float)
    K = np.asarray(stiffness, float)
    n = K.shape[-1]
    if x.shape[:2] != K.shape[:2] or x.shape[2] != n + 1 or len(beds) != K.shape[1]:
        raise ValueError(f"x {x.shape}, stiffness {K.shape} and {len(beds)} beds disagree")
    pose = x[:, :, :n] + np.asarray(goal, float)
    pts = blade_points(pose, blade)                              # (2, B, n, m, 2)
    depth = np.stack([np.stack([deepest(pts[w, j], surfaces[b]["edges"],
                                        surfaces[b]["heights"] - surfaces[b]["floor_z"],
                                        floor_z=surfaces[b]["floor_z"])
                                for j, b in enumerate(beds)]) for w in range(2)])
    res: dict[str, Any] = {"s0": s0, "seed": seed, "beds": beds, "dt": dt, "bin_s": bin_s,
                           "depth_threshold": 0.0,
                           "blade_points": np.asarray(blade, float).tolist()}
    for w, name in enumerate(("initial", "final")):
        ok = np.isfinite(K[w]).all(axis=1) & np.isfinite(depth[w]).all(axis=1)
        ph = phase_means(K[w], depth[w])
        inside = np.where(ok[:, None], depth[w] > 0, np.nan)
        curves = {}
        for key, v in (("stiffness", K[w]), ("depth", depth[w]), ("in_gravel", inside)):
            t, curves[key] = time_bins(_finite_mean_rows(v[ok]), dt, bin_s)
        res["t"] = t.tolist()
        res[name] = {"phases": {p: ph[p].tolist() for p in PHASES},
                     "entry_s": [float(i * dt) if i >= 0 else None for i in ph["entry"]],
                     "exit_s": [float(i * dt) if i >= 0 else None for i in ph["exit"]],
                     "fraction_in": ph["fraction_in"].tolist(),
                     "max_depth": [float(np.max(d)) if g else None
                                   for d, g in zip(depth[w], ok)],
                     "n_failed": int((~ok).sum()),
                     "curves": {k: v.tolist() for k, v in curves.items()}}
    return res


def _finite_mean_rows(v: np.ndarray) -> np.ndarray:
    """Mean over axis 0 of (R, T), NaN columns when R = 0."""
    return np.mean(v, axis=0) if v.shape[0] else np.full(v.shape[1:], np.nan)


def profile_summary(profiles: list[dict], n_boot: int, level: float, seed: int) -> dict:
    """Across the seeds of one s0: the stiffness per phase, initial and final, and the
    per-seed change (final - initial on the same beds, then the mean over them) with its
    bootstrap CI over seeds."""
    from dsrl_drake.evaluation.digging import PHASES

    out: dict[str, Any] = {"n_seeds": len(profiles), "seeds": [p["seed"] for p in profiles],
                           "note": "exploratory (item 4): not a registered test",
                           "phases": {}}

    def per_bed(p, w, ph):
        return np.asarray(p[w]["phases"][ph], float)

    for ph in PHASES:
        ini = np.array([_finite_mean(per_bed(p, "initial", ph)) for p in profiles])
        fin = np.array([_finite_mean(per_bed(p, "final", ph)) for p in profiles])
        ch = np.array([_finite_mean(per_bed(p, "final", ph) - per_bed(p, "initial", ph))
                       for p in profiles])               # paired: beds where both exist
        ok = np.isfinite(ch)
        out["phases"][ph] = {"initial": _finite_mean(ini), "final": _finite_mean(fin),
                             "per_seed_change": ch.tolist(),
                             "n_seeds_with_both": int(ok.sum()),
                             "change_ci": list(_ci1(ch[ok], n_boot, level, seed))}
    for w in ("initial", "final"):
        ent = [e for p in profiles for e in p[w]["entry_s"] if e is not None]
        ext = [e for p in profiles for e in p[w]["exit_s"] if e is not None]
        out[w] = {"entry_s": float(np.mean(ent)) if ent else None,
                  "exit_s": float(np.mean(ext)) if ext else None,
                  "fraction_in": _finite_mean([_finite_mean(p[w]["fraction_in"])
                                               for p in profiles]),
                  "max_depth": _finite_mean([_finite_mean(p[w]["max_depth"])
                                             for p in profiles])}
    inside = out["phases"]["in_gravel"]["per_seed_change"]
    outside = out["phases"]["approach"]["per_seed_change"]
    d = np.asarray(inside, float) - np.asarray(outside, float)
    ok = np.isfinite(d)
    out["in_minus_approach_change"] = {"per_seed": d.tolist(), "mean": float(np.mean(d[ok]))
                                       if ok.any() else None,
                                       "ci": list(_ci1(d[ok], n_boot, level, seed))}
    return out


def _finite_mean(v: Any) -> float:
    """Mean of the finite entries (None / NaN skipped); NaN when there are none."""
    v = np.asarray(v, dtype=float)
    ok = np.isfinite(v)
    return float(np.mean(v[ok])) if ok.any() else float("nan")


def _updates_done(rd: Path) -> int:
    h = rd / "history.json"
    return len(json.loads(h.read_text())) if h.is_file() else 0


# ====================================================================== analysis
def variance_analysis(problem: Any, cache: Path, beds: list[int], v: dict, reg: dict) -> dict:
    """PI^BB update of update 0 under every bed draw, from the factorial cost matrix."""
    data = [load_npz(cache / f"variance_bed_{b}.npz") for b in beds]
    seed = int(v["seed"])
    base = problem.make_learner(seed)
    thetas, eps = base.ask()
    for d in data:
        if not np.array_equal(d["thetas"], thetas):
            raise RuntimeError("the cached rollouts of the variance stage are not this "
                               "learner's update 0 (config changed?)")
    state0 = problem.make_learner(seed).state()
    step_keys = sorted(k[5:] for k in data[0] if k.startswith("step_"))
    term_keys = sorted(k[5:] for k in data[0] if k.startswith("term_"))
    n_r, n_b = thetas.shape[0], len(beds)

    def result(bed_of_rollout: np.ndarray) -> RolloutResult:
        r = np.arange(n_r)
        costs = {k: np.stack([data[b][f"step_{k}"][i] for i, b in zip(r, bed_of_rollout)])
                 for k in step_keys}
        term = {k: np.array([data[b][f"term_{k}"][i] for i, b in zip(r, bed_of_rollout)])
                for k in term_keys}
        states = np.stack([data[b]["states"][i] for i, b in zip(r, bed_of_rollout)])
        failed = np.array([data[b]["failed"][i] for i, b in zip(r, bed_of_rollout)])
        for k in term:
            term[k][failed] = np.inf
        return RolloutResult(costs=costs, terminal=term, states=states)

    def delta(bed_of_rollout) -> np.ndarray:
        lr = problem.learner_from_state(state0)
        lr.ask()
        lr.tell(result(np.asarray(bed_of_rollout)))
        return lr.theta - base.theta

    totals = np.array([[sum(d[f"step_{k}"][i].sum() for k in step_keys) +
                        sum(d[f"term_{k}"][i] for k in term_keys) for d in data]
                       for i in range(n_r)])                       # (rollouts, beds)
    # expectation over beds: each rollout's cost averaged over the training beds
    lr = problem.learner_from_state(state0)
    lr.ask()
    mean_res = RolloutResult(
        costs={k: np.mean([d[f"step_{k}"] for d in data], axis=0) for k in step_keys},
        terminal={k: np.mean([d[f"term_{k}"] for d in data], axis=0) for k in term_keys},
        states=data[0]["states"])
    lr.tell(mean_res)
    d_ideal = lr.theta - base.theta
    rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(2**23,)))
    n_a = int(v.get("n_assignments", 2000))
    assign = rng.integers(0, n_b, size=(n_a, n_r))
    d_seed = np.array([delta(a) for a in assign])
    d_crn = np.array([delta(np.full(n_r, b)) for b in range(n_b)])
    var = getattr(problem.sampler, "variances", None)
    var = np.var(eps, axis=0) if var is None else np.asarray(var, float)
    sigma = np.sqrt(np.maximum(var, 0.0))
    scale = np.where(sigma > 0, sigma, 1.0)  # theta entries in exploration-std units

    def err(ds):
        e = (ds - d_ideal) / scale
        return {"rms_error": float(np.sqrt(np.mean(np.sum(e**2, axis=1)))),
                "rms_spread": float(np.sqrt(np.mean(np.sum(((ds - ds.mean(0)) / scale)**2,
                                                            axis=1)))),
                "mean_cosine_to_ideal": float(np.mean(
                    (ds @ d_ideal) / (np.linalg.norm(ds, axis=1) * np.linalg.norm(d_ideal)
                                      + 1e-300)))}

    rule = base.config.temperature
    h = base.config.h
    w_seed, _, _ = cost_weights(totals[np.arange(n_r), assign], rule, h)   # (n_a, n_r)
    eta_bed = _eta_squared(w_seed.ravel(), assign.ravel(), n_b)
    eta_rollout = _eta_squared(w_seed.ravel(), np.tile(np.arange(n_r), n_a), n_r)
    # the cost matrix's two-way split, over the rollouts that ran on every bed
    fin = np.all(np.isfinite(totals), axis=1)
    tf = totals[fin]
    cost_var_bed = _eta_squared(tf.ravel(), np.tile(np.arange(n_b), tf.shape[0]), n_b)
    failed = [int(r) for r in np.flatnonzero(~np.all(np.isfinite(totals), axis=1))]
    return {"s0": float(v["s0"]), "seed": seed, "beds": beds, "n_rollouts": n_r,
            "n_assignments": n_a, "totals": totals.tolist(),
            "failed_rollouts": failed,
            "cost_eta2_bed": cost_var_bed,
            "cost_eta2_rollout": _eta_squared(tf.ravel(), np.repeat(np.arange(tf.shape[0]),
                                                                    n_b), tf.shape[0]),
            "weights_eta2_bed_seed_mode": eta_bed,
            "weights_eta2_rollout_seed_mode": eta_rollout,
            "ideal_delta_norm": float(np.linalg.norm(d_ideal / scale)),
            "seed_mode": err(d_seed), "update_mode": err(d_crn),
            "definitions": {
                "ideal": "the update on each rollout's cost averaged over the training beds",
                "rms_error": "sqrt(mean ||(dtheta - dtheta_ideal) / sigma||^2) over bed draws, "
                             "sigma the exploration std of each theta entry",
                "seed_mode": f"{n_a} draws of one uniform random training bed per rollout",
                "update_mode": "every training bed as the update's common bed",
                "eta2": "one-way ANOVA share of variance (between groups / total)"}}


def _eta_squared(y: np.ndarray, groups: np.ndarray, n_groups: int) -> float:
    y = np.asarray(y, float)
    tot = np.sum((y - y.mean()) ** 2)
    if tot == 0:
        return 0.0
    between = 0.0
    for g in range(n_groups):
        m = groups == g
        if m.any():
            between += m.sum() * (y[m].mean() - y.mean()) ** 2
    return float(between / tot)


def study_report(study: DiggingStudy) -> dict:
    """The summary of what exists (see the pre-registration for the tests)."""
    reg, out = study.reg, study.out
    alpha = float(reg["alpha"])
    ci_cfg = reg.get("confidence_intervals", {})
    n_boot, ci_seed = int(ci_cfg.get("n_boot", 10000)), int(ci_cfg.get("seed", 0))
    level = float(ci_cfg.get("level", 0.95))
    idx = {b: i for i, b in enumerate(study.all_beds)}
    sel = [idx[b] for b in reg["beds"]["selection"]]
    ev_beds = [int(b) for b in reg["beds"][reg["learning"].get("evaluate", "evaluation")]]
    ev = [idx[b] for b in ev_beds]
    sweep = {}
    for s in reg["sweep"]["stiffness"]:
        p = out / "sweep" / f"s_{float(s):g}.json"
        if p.is_file():
            sweep[float(s)] = _stamped(p, study.sha)
    svals = sorted(sweep)
    summary: dict[str, Any] = {"registration": study.sha, "alpha": alpha, "ci_level": level,
                               "n_registered_seeds": len(reg["learning"]["seeds"]),
                               "complete": False, "stages": _read(out / "stages.json")}
    if (out / "variance.json").is_file():
        v = _stamped(out / "variance.json", study.sha)
        summary["variance_reduction"] = {k: v[k] for k in (
            "cost_eta2_bed", "cost_eta2_rollout", "weights_eta2_bed_seed_mode",
            "weights_eta2_rollout_seed_mode", "ideal_delta_norm", "seed_mode", "update_mode",
            "definitions", "n_assignments", "beds", "s0", "seed") if k in v}
        summary["variance_reduction"]["failed_rollouts"] = v.get("failed_rollouts")
    # ------------------------------------------------------------ sweep (Fig. 17)
    rows = []
    for s in svals:
        t = np.asarray(sweep[s]["total"], float)
        ok = np.isfinite(t)
        rows.append({"s": s, "mean_all": float(np.mean(t[ok])),
                     "ci_all": list(_ci1(t[ok], n_boot, level, ci_seed)),
                     "mean_selection": float(np.nanmean(t[sel])),
                     "mean_evaluation": float(np.nanmean(t[ev])),
                     "ci_evaluation": list(_ci1(t[ev][np.isfinite(t[ev])], n_boot, level,
                                               ci_seed)),
                     "n_failed": int((~ok).sum())})
    summary["sweep"] = rows
    best = None
    if len(svals) == len(reg["sweep"]["stiffness"]):
        i = int(np.argmin([r["mean_selection"] for r in rows]))
        best = rows[i]["s"]
        summary["best_constant"] = {"s": best, "chosen_on": "selection beds",
                                    "mean_selection": rows[i]["mean_selection"],
                                    "mean_evaluation": rows[i]["mean_evaluation"],
                                    "interior": bool(0 < i < len(rows) - 1),
                                    "best_on_all_beds": rows[int(np.argmin(
                                        [r["mean_all"] for r in rows]))]["s"]}
    # ------------------------------------------------------------ learning runs
    runs: dict[float, list[dict]] = {float(s0): [] for s0 in reg["learning"]["s0"]}
    for s0, seed in study.learning_jobs():
        p = study.run_dir(s0, seed) / "summary.json"
        if p.is_file():
            s = json.loads(p.read_text())
            s["seed"] = seed
            att = out / "attribution" / f"s0_{s0:g}_seed{seed}.json"
            if att.is_file():  # recomputed from the stored totals (one definition)
                s["attribution"] = attribution_change(_stamped(att, study.sha)["total"])
            runs[s0].append(s)
    n_reg = len(reg["learning"]["seeds"])
    learning = {}
    for s0, rs in runs.items():
        if not rs:
            continue
        fin = np.array([r["final"]["per_bed"] for r in rs], float)       # (seeds, ev beds)
        ini = np.array([r["initial"]["per_bed"] for r in rs], float)
        d = {"n_seeds": len(rs), "n_registered": n_reg, "seeds": [r["seed"] for r in rs],
             "final_mean": float(np.nanmean(fin)), "initial_mean": float(np.nanmean(ini)),
             "final_per_seed": np.nanmean(fin, 1).tolist(),
             "final_ci": list(_ci2(fin, n_boot, level, ci_seed)),
             "payload": {"initial": float(np.mean([r["initial"]["payload"] for r in rs])),
                         "final": float(np.mean([r["final"]["payload"] for r in rs]))},
             "mean_stiffness": {"initial": float(np.mean([r["initial"]["mean_stiffness"]
                                                          for r in rs])),
                                "final": float(np.mean([r["final"]["mean_stiffness"]
                                                        for r in rs]))},
             "force": {"initial": float(np.mean([r["initial"]["components"]["force"]
                                                 for r in rs])),
                       "final": float(np.mean([r["final"]["components"]["force"]
                                               for r in rs]))}}
        if s0 in sweep:  # the initial policy is the sweep point s = s0 (deterministic)
            sw = np.asarray(sweep[s0]["total"], float)[ev]
            d["initial_matches_sweep"] = float(np.nanmax(np.abs(ini - sw[None])))
        if any("attribution" in r for r in rs):
            keys = ("total", "only_stiffness", "only_trajectory", "interaction",
                    "shapley_stiffness", "shapley_trajectory")
            att = [r["attribution"] for r in rs if "attribution" in r]
            d["attribution"] = {k: float(np.mean([a[k] for a in att])) for k in keys}
            d["attribution"]["per_seed_shapley_stiffness"] = [a["shapley_stiffness"]
                                                              for a in att]
            d["attribution"]["n_seeds"] = len(att)
        learning[f"{s0:g}"] = d
        d["_fin"], d["_ini"] = fin, ini
        d["_per_seed"] = {
            "payload": [r["final"]["payload"] - r["initial"]["payload"] for r in rs],
            "mean_stiffness": [r["final"]["mean_stiffness"] - r["initial"]["mean_stiffness"]
                               for r in rs],
            "force": [r["final"]["components"]["force"] - r["initial"]["components"]["force"]
                      for r in rs]}
    # ------------------------------------------------------------ tests
    scope = (f"sign-flip p: the {len(ev)} evaluation beds as given (seeds random); CI: "
             f"crossed bootstrap, seeds and beds both random (new beds)")
    tests, fam = {}, []
    for t in reg["tests"].get("family", []):
        s0 = float(t["s0"])
        d = learning.get(f"{s0:g}")
        ref = None
        if d is not None and t["reference"] == "initial":
            ref = d["_ini"]
        elif d is not None and best is not None:
            ref = np.asarray(sweep[best]["total"], float)[ev][None]
        tests[t["id"]] = _paired(d, ref, n_reg, n_boot, level, ci_seed,
                                 reference=t["reference"] if t["reference"] == "initial"
                                 else f"best constant s = {best}")
        fam.append(t["id"])
    # Holm runs once every family claim has all its registered seeds; a claim with a
    # seed of more than 2 failed beds enters with p = 1 and is "undecided" (registered).
    present = bool(fam) and all(tests[k].get("all_seeds") for k in fam)
    if present:
        adj = holm([tests[k]["p"] if not tests[k]["too_many_failures"] else 1.0
                    for k in fam])
        for k, a in zip(fam, adj):
            tests[k]["p_holm"] = float(a)
    for k in fam:
        t = tests[k]
        t["scope"] = scope
        if not present:  # interim: no final-sounding verdict before Holm has run
            t["verdict"] = "pending"
            if t.get("p") is not None:
                t["provisional"] = verdict(None, t["ci"], alpha=alpha)
        elif t["too_many_failures"]:
            t["verdict"] = "undecided"
            t["reason"] = "a seed has more than 2 failed evaluation beds"
        else:
            t["verdict"] = verdict(t["p_holm"], t["ci"], alpha=alpha)
    for t in reg["tests"].get("intersection_union", []):
        s0 = float(t["s0"])
        d = learning.get(f"{s0:g}")
        comps = {}
        if d is not None and len(svals) == len(reg["sweep"]["stiffness"]):
            for s in svals:
                comps[f"{s:g}"] = _paired(d, np.asarray(sweep[s]["total"], float)[ev][None],
                                          n_reg, n_boot, level, ci_seed,
                                          reference=f"constant s = {s:g}")
        res = {"components": {k: {"p": c.get("p"), "mean_difference":
                                  c.get("mean_difference"), "ci": c.get("ci")}
                              for k, c in comps.items()},
               "scope": scope,
               "note": "registered outside the Holm family (an IUT needs no multiplicity "
                       "correction); it implies the best-constant claim of the same s0, so "
                       "read it with that claim's Holm-adjusted verdict ('gated')"}
        all_seeds = bool(comps) and all(c.get("all_seeds") for c in comps.values())
        if comps and all(c.get("p") is not None for c in comps.values()):
            res["p"] = intersection_union([c["p"] for c in comps.values()])
            # binding: the largest p, ties broken by the smallest margin
            worst = max(comps, key=lambda k: (comps[k]["p"], comps[k]["mean_difference"]))
            res["binding_constant"] = float(worst)
            res["ci_binding"] = comps[worst]["ci"]
            failures = any(c["too_many_failures"] for c in comps.values())
            if not all_seeds:
                res["verdict"] = "pending"
            elif failures:
                res["verdict"] = "undecided"
            elif res["p"] <= alpha:
                res["verdict"] = "yes"
            elif comps[worst]["ci"][0] >= 0:  # the binding comparison's CI excludes "<"
                res["verdict"] = "no"
            else:
                res["verdict"] = "undecided"
            gate = tests.get(f"learned_lt_best_constant_{s0:g}", {}).get("verdict")
            res["verdict_gated"] = res["verdict"] if res["verdict"] != "yes" or \
                gate == "yes" else "undecided (gated: the best-constant claim is not yes)"
        else:
            res["verdict"] = "pending"
        tests[t["id"]] = res
    desc = {}
    for t in reg["tests"].get("descriptive", []):
        d = learning.get(f"{float(t['s0']):g}")
        if d is None:
            continue
        key = t["quantity"]
        q = d[key]
        per_seed = np.asarray(d["_per_seed"][key], float)        # final - initial per seed
        desc[t["id"]] = {**q, "direction": t["direction"], "quantity": _QUANTITY.get(key, key),
                         "holds_on_mean": bool(q["final"] > q["initial"]) if
                         t["direction"] == "greater" else bool(q["final"] < q["initial"]),
                         "per_seed_change": per_seed.tolist(),
                         "ci_change": list(_ci1(per_seed, n_boot, level, ci_seed)),
                         "p_unadjusted": sign_flip_test(per_seed, t["direction"]),
                         "n_seeds": d["n_seeds"], "note": "descriptive: no Holm"}
    for d in learning.values():
        for k in ("_fin", "_ini", "_per_seed"):
            d.pop(k)
    profiles: dict[str, list[dict]] = {}
    for s0, seed in study.learning_jobs():
        p = out / "profile" / f"s0_{s0:g}_seed{seed}.json"
        if p.is_file():
            profiles.setdefault(f"{s0:g}", []).append(_stamped(p, study.sha))
    summary["stiffness_profile"] = {k: profile_summary(v, n_boot, level, ci_seed)
                                    for k, v in profiles.items()}
    summary.update(learning=learning, tests=tests, descriptive=desc,
                   smallest_p=smallest_sign_flip_p(n_reg),
                   note=f"exact one-sided sign-flip tests over {n_reg} seeds: p >= "
                        f"{smallest_sign_flip_p(n_reg):.4f}; Holm over {len(fam)} claims: "
                        f"adjusted p >= {min(1, len(fam) * smallest_sign_flip_p(n_reg)):.4f}")
    summary["complete"] = all(tests[k].get("verdict") != "pending" for k in tests) and \
        bool(tests)
    return summary


_QUANTITY = {"force": "force cost term of Rey Eq. (35) (not the force in N)",
             "mean_stiffness": "mean stiffness along the rollout (N/m)",
             "payload": "payload (N)"}


def _paired(d: dict | None, ref: np.ndarray | None, n_reg: int, n_boot: int, level: float,
            seed: int, reference: str) -> dict:
    """One-sided sign-flip test of mean_beds(final) - mean_beds(reference) < 0 per seed.

    A seed's failed beds are dropped from both sides of its pair; a seed with no bed
    left counts as no evidence (difference 0).
    """
    if d is None or ref is None:
        return {"reference": reference, "all_seeds": False, "n_seeds": 0}
    fin = d["_fin"]
    diff = fin - ref                          # (seeds, beds); ref (1 | seeds, beds)
    ok = np.isfinite(diff)
    bad = (~ok).sum(1)
    per_seed = np.array([np.mean(row[m]) if m.any() else 0.0 for row, m in zip(diff, ok)])
    res = {"reference": reference, "n_seeds": int(len(per_seed)),
           "all_seeds": bool(len(per_seed) == n_reg),
           "too_many_failures": bool(np.any(bad > 2)),
           "mean_difference": float(np.mean(per_seed)),
           "per_seed_difference": per_seed.tolist(), "n_failed_beds": bad.tolist()}
    res["p"] = sign_flip_test(per_seed, "less")
    filled = np.where(ok, diff, np.nanmean(diff) if ok.any() else 0.0)
    res["ci"] = list(crossed_bootstrap_ci(filled, n_boot=n_boot, level=level, seed=seed)) \
        if len(per_seed) > 1 else [float(per_seed[0])] * 2
    res["ci_excludes_zero"] = bool(res["ci"][1] < 0 or res["ci"][0] > 0)
    return res


def _ci1(v: np.ndarray, n_boot: int, level: float, seed: int) -> tuple[float, float]:
    from dsrl_drake.evaluation.stats import bootstrap_ci

    return bootstrap_ci(v, n_boot=n_boot, level=level, seed=seed) if v.size > 1 else \
        (float(v[0]), float(v[0])) if v.size else (float("nan"), float("nan"))


def _ci2(m: np.ndarray, n_boot: int, level: float, seed: int) -> tuple[float, float]:
    m = np.where(np.isfinite(m), m, np.nanmean(m))
    return crossed_bootstrap_ci(m, n_boot=n_boot, level=level, seed=seed)


def _stamped(p: Path, sha: str) -> dict:
    """A unit result, refused unless computed under registration ``sha``."""
    res = json.loads(p.read_text())
    if res.get("registration") != sha:
        raise ConfigError(f"{p} was computed under another registration")
    return res


def _read(p: Path) -> Any:
    return json.loads(p.read_text()) if p.is_file() else None
