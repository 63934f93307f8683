"""Learning runs: typed YAML config -> policy + task + backend + learner -> run directory.

A run directory is self-describing: ``config.yaml`` (the validated config),
``checkpoint.npz`` (learner state, written atomically after every update),
``history.json`` / ``history.csv`` (one record per update), ``policy_initial.npz``,
``policy_final.npz``, ``summary.json`` and figures.  Running on an existing run
directory resumes it, and a resumed run ends with exactly the theta of an
uninterrupted one (the noise of update u, rollout r is drawn from
``SeedSequence(seed, spawn_key=(u, r))``, independent of how the run was split).

Several independent runs of one problem can be trained in lockstep
(:func:`train`): their rollouts of an update go to the backend as one batch,
which is how the vectorized numpy backend runs 20 runs x 10 rollouts at once.
"""

from __future__ import annotations

import csv
import json
import math
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from dsrl_drake.resources import config_path
from dsrl_drake.resources import package_root
from dsrl_drake.core.config import ConfigError, dump_yaml, from_dict, load_yaml, to_dict
from dsrl_drake.demos.demonstrations import Demonstrations, load_lasa
from dsrl_drake.learning.exploration import DiagonalNoise, StableNoise, homogeneous_variances
from dsrl_drake.learning.pi2 import Pi2Config, Pi2Learner, RolloutResult
from dsrl_drake.policies.gmr import GmrPolicy
from dsrl_drake.learning.tasks import BoxObstacle, BoxWalls, Task, TrajectoryBatch


# ----------------------------------------------------------------- config schema
@dataclass
class DemoSpec:
    """Where the demonstrations come from."""

    lasa: str | None = None
    file: str | None = None
    demos: list[int] | None = None
    n_samples: int | None = None
    scale: float = 1.0
    mirror: bool = False  # add the demos mirrored about x1 = 0 (Rey App. A.2)

    def __post_init__(self):
        if (self.lasa is None) == (self.file is None):
            raise ConfigError("policy.demos: give exactly one of 'lasa' (a LASA shape) or "
                              "'file' (a demonstrations .npz)")


@dataclass
class PolicySpec:
    """How the initial policy is obtained (Rey Sec. 3.1 / SEDS)."""

    demos: DemoSpec | None = None
    file: str | None = None  # a saved GmrPolicy .npz instead of fitting
    n_components: int = 4
    parameterization: Literal["delta", "absolute"] = "delta"
    init: Literal["em", "seds"] = "em"
    seds_objective: Literal["mse", "likelihood"] = "mse"
    fit_seed: int = 0
    reg_covar: float = 1e-6
    # uniform s0 when the demos carry no stiffness (Rey Sec. 5.3): a number gives an
    # isotropic stiffness (one output), a list a diagonal one (one per dimension)
    default_stiffness: float | list[float] | None = None
    # inputs = the first n_in demo dimensions (default all); the rest are extra
    # integrated outputs named by extra_names (the digging pitch: n_in 2, [omega])
    n_in: int | None = None
    extra_names: list[str] | None = None

    def __post_init__(self):
        if (self.demos is None) == (self.file is None):
            raise ConfigError("policy: give exactly one of 'demos' or 'file'")


@dataclass
class WallSpec:
    lower: list[float]
    upper: list[float]


@dataclass
class ScenarioSpec:
    """Where rollouts happen.

    ``type: reference``: the kinematic reference of Rey Sec. 3-4 (the cost sees
    the integrated reference).  ``type: point_mass``: the impedance-controlled
    point mass of Rey Sec. 5 (the cost sees the measured trajectory and the
    applied stiffness); ``point_mass`` holds :class:`~dsrl_drake.plants.point_mass.PointMassConfig`
    fields (``dt``/``n_steps`` come from here), where ``field.path: initial_reference``
    places the ridge of the divergent field on the initial policy's reference, and
    ``situations`` lists the situations every rollout is evaluated in (their costs
    combine as the task's ``situation_reduce`` says).
    """

    type: Literal["reference", "point_mass", "digging"] = "reference"
    starts: list[list[float]] | None = None  # default: the mean demo start
    dt: float = 0.01
    n_steps: int = 500
    obstacle: list[WallSpec] | None = None  # walls that stop the motion (Rey Sec. 4.3)
    point_mass: dict = field(default_factory=dict)
    situations: list[dict] | None = None
    # type digging: the scenario config (a YAML path, repository-relative or absolute,
    # or a mapping; default diagrams/digging_scenario.yaml), which fixes dt, the
    # episode, the start, the beds and -- with an empty ``task`` -- the Eq. (35) cost;
    # bed_mode "seed": each rollout on bed (seed mod n_beds), "all": on every bed
    digging: str | dict | None = None
    bed_mode: Literal["seed", "all"] = "seed"


@dataclass
class ExplorationSpec:
    """Exploration noise (Rey Sec. 4)."""

    type: Literal["homogeneous", "diagonal", "stable"] = "homogeneous"
    mu_v: float = 0.1  # desired mean velocity-noise norm (homogeneous)
    mode: Literal["absolute", "relative"] = "relative"
    floor: float = 1.0  # floor on |mu_d^k| in input units
    variance: float = 1.0  # uniform variance (diagonal)
    margin: float = 1e-6  # stable: negative-definiteness margin
    base: Literal["homogeneous", "diagonal"] = "homogeneous"  # stable: variances from
    # scales of the non-velocity blocks (own units), e.g. {stiffness: {mu: 2.0,
    # mode: absolute}}: see dsrl_drake.learning.exploration.homogeneous_variances
    block_scales: dict = field(default_factory=dict)


@dataclass
class RunConfig:
    """A learning job."""

    name: str
    policy: PolicySpec
    task: dict
    scenario: ScenarioSpec = field(default_factory=ScenarioSpec)
    exploration: ExplorationSpec = field(default_factory=ExplorationSpec)
    pi2: dict = field(default_factory=dict)
    backend: Literal["numpy", "drake"] = "numpy"
    # where rollouts run: in this process, a local process pool (workers build the
    # scenario once), or Ray actors (a local instance, or ray_address of a cluster)
    parallel: Literal["none", "pool", "ray"] = "none"
    workers: int | None = None
    ray_address: str | None = None
    n_updates: int = 50
    seed: int = 0
    out: str | None = None
    units: str = "mm"

    def __post_init__(self):
        if self.n_updates < 1:
            raise ConfigError(f"config.n_updates must be >= 1, got {self.n_updates}")
        if "seed" in self.pi2:
            raise ConfigError("config.pi2.seed: set the run's root seed with the top-level "
                              "'seed' key")
        try:
            Pi2Config.from_dict(self.pi2)
            if self.task or self.scenario.type != "digging":  # digging: {} = Eq. (35)
                Task.from_config(self.task)
        except (TypeError, ValueError) as exc:
            raise ConfigError(f"config: {exc}") from None


def load_config(source: str | os.PathLike | dict) -> RunConfig:
    """A validated :class:`RunConfig` from a YAML path or a dict."""
    data = source if isinstance(source, dict) else load_yaml(source)
    return from_dict(RunConfig, data, "config")


# ------------------------------------------------------------------- the problem
@dataclass
class Problem:
    """Everything a learner needs, built once from a config."""

    config: RunConfig
    demos: Demonstrations | None
    policy: GmrPolicy
    task: Task
    backend: Any
    sampler: Any
    pi2: Pi2Config

    def make_learner(self, seed: int) -> Pi2Learner:
        cfg = Pi2Config.from_dict({**self.pi2.to_dict(), "seed": int(seed)})
        return Pi2Learner.from_policy(self.policy, self.sampler, cfg)


def _load_demos(spec: DemoSpec, base: Path | None) -> Demonstrations:
    if spec.lasa is not None:
        d = load_lasa(spec.lasa, demos=spec.demos, n_samples=spec.n_samples, scale=spec.scale)
    else:
        d = Demonstrations.load(_resolve(spec.file, base))
        if spec.demos is not None:
            d = d.subset(spec.demos)
    if spec.mirror:
        m = np.ones(d.dim)
        m[0] = -1.0
        d = Demonstrations(np.concatenate([d.positions, d.positions * m]),
                           np.concatenate([d.velocities, d.velocities * m]),
                           np.concatenate([d.times, d.times]), units=d.units,
                           name=d.name + "+mirror")
    return d


def _resolve(file: str, base: Path | None) -> Path:
    """A config's file path: as given, else relative to the config, else to the shipped resources."""
    path = Path(file)
    if path.is_absolute() or path.exists():
        return path
    for root in (base, package_root()):
        if root is not None and (root / path).exists():
            return root / path
    return path


_POLICY_CACHE: dict = {}


def build_policy(spec: PolicySpec, base: Path | None = None):
    """The initial policy (and its demos) from a :class:`PolicySpec`.

    Fits are deterministic (seeded) and policies immutable, so identical specs share
    one fit within a process (a protocol comparing methods fits once).
    """
    key = (json.dumps(to_dict(spec), sort_keys=True), str(base))
    if key not in _POLICY_CACHE:
        if len(_POLICY_CACHE) > 32:
            _POLICY_CACHE.clear()
        _POLICY_CACHE[key] = _build_policy(spec, base)
    return _POLICY_CACHE[key]


def _build_policy(spec: PolicySpec, base: Path | None):
    if spec.file is not None:
        return GmrPolicy.load(_resolve(spec.file, base)), None
    demos = _load_demos(spec.demos, base)
    if spec.init == "seds":
        from dsrl_drake.policies.seds import fit_seds_demos

        policy = fit_seds_demos(demos, spec.n_components, seed=spec.fit_seed,
                                objective=spec.seds_objective)
        if spec.parameterization != policy.parameterization:
            policy = policy.with_parameterization(spec.parameterization)
        if spec.default_stiffness is not None:
            raise ConfigError("policy.default_stiffness is not supported with init: seds")
    else:
        extra = {} if spec.n_in is None else {"n_in": spec.n_in}
        if spec.extra_names is not None:
            extra["extra_names"] = tuple(spec.extra_names)
        try:
            policy = GmrPolicy.fit(demos, spec.n_components, seed=spec.fit_seed,
                                   reg_covar=spec.reg_covar,
                                   parameterization=spec.parameterization,
                                   default_stiffness=spec.default_stiffness, **extra)
        except (TypeError, ValueError) as exc:
            raise ConfigError(f"policy: {exc}") from None
    return policy, demos


def build_sampler(spec: ExplorationSpec, policy: GmrPolicy):
    """The exploration noise sampler of a config (Rey Sec. 4.1 / 4.2)."""
    if spec.type == "diagonal" or (spec.type == "stable" and spec.base == "diagonal"):
        variances = np.full(policy.n_params, spec.variance)
    else:
        variances = homogeneous_variances(policy, spec.mu_v, mode=spec.mode, floor=spec.floor,
                                          block_scales=spec.block_scales)
    if spec.type == "stable":
        return StableNoise(policy, variances, margin=spec.margin)
    return DiagonalNoise(variances)


def point_mass_config(cfg: RunConfig, policy: GmrPolicy, starts: np.ndarray):
    """The :class:`~dsrl_drake.plants.point_mass.PointMassConfig` and situations of a config."""
    from dsrl_drake.plants.point_mass import PointMassConfig, Situation
    from dsrl_drake.policies.gmr import rollout

    sc = cfg.scenario
    pm = json_copy(sc.point_mass)
    for k in ("dt", "n_steps"):
        if k in pm:
            raise ConfigError(f"scenario.point_mass.{k}: set it as scenario.{k}")
    pm.update(dt=sc.dt, n_steps=sc.n_steps)
    fld = pm.get("field")
    if isinstance(fld, dict) and fld.get("path") == "initial_reference":
        # the ridge: the initial policy's reference from field.start (world frame;
        # default: the first start), sampled every field.every steps
        st = fld.pop("start", None)
        every = int(fld.pop("every", 5))
        x0 = starts[0] if st is None else np.asarray(st, float) - policy.goal
        ref = rollout(policy, x0, sc.dt, sc.n_steps)
        fld["path"] = ref[::every, :2].tolist() + [ref[-1, :2].tolist()]
    pmc = from_dict(PointMassConfig, pm, "config.scenario.point_mass")
    situations = None
    if sc.situations is not None:
        situations = [from_dict(Situation, d, f"config.scenario.situations[{i}]")
                      for i, d in enumerate(sc.situations)]
    return pmc, situations


def _point_mass_backend(cfg: RunConfig, policy: GmrPolicy, starts, obstacle):
    from dsrl_drake.scenarios.point_mass import DrakePointMassBackend, NumpyPointMassBackend

    if obstacle is not None:
        raise ConfigError("scenario.obstacle is not modelled in the point_mass scenario")
    pmc, situations = point_mass_config(cfg, policy, starts)
    cls = NumpyPointMassBackend if cfg.backend == "numpy" else DrakePointMassBackend
    return cls(policy, pmc, starts, situations)


def json_copy(d):
    """A deep copy of plain config data."""
    return json.loads(json.dumps(d))


def digging_config(cfg: RunConfig, base: Path | None = None):
    """The :class:`~dsrl_drake.scenarios.digging.DiggingConfig` of a ``type: digging`` run."""
    from dsrl_drake.scenarios.digging import DEFAULT_CONFIG_PATH, load_digging_config

    src = cfg.scenario.digging
    if src is None:
        src = DEFAULT_CONFIG_PATH
    elif isinstance(src, str):
        src = _resolve(src, base)
    return load_digging_config(src)


def _digging_problem(cfg: RunConfig, base: Path | None) -> Problem:
    from dsrl_drake.scenarios.digging import DiggingBackend, digging_backend_spec

    sc = cfg.scenario
    for k in ("starts", "obstacle", "situations"):
        if getattr(sc, k):
            raise ConfigError(f"scenario.{k}: not used by the digging scenario (its start, "
                              "beds and episode are in scenario.digging)")
    if sc.point_mass:
        raise ConfigError("scenario.point_mass: not used by the digging scenario")
    dcfg = digging_config(cfg, base)
    policy, demos = build_policy(cfg.policy, base)
    if cfg.backend != "drake":
        raise ConfigError("backend: the digging scenario runs in Drake only (backend: drake)")
    if cfg.parallel == "none":
        backend = DiggingBackend(policy, dcfg, bed_mode=sc.bed_mode)
    else:
        spec = digging_backend_spec(policy, dcfg, bed_mode=sc.bed_mode)
        if cfg.parallel == "pool":
            from dsrl_drake.rollouts.parallel import ProcessPoolBackend

            backend = ProcessPoolBackend(spec, n_workers=cfg.workers)
        else:
            from dsrl_drake.rollouts.ray_backend import RayBackend

            backend = RayBackend(spec, address=cfg.ray_address, n_workers=cfg.workers)
    # the empty-shovel reading travels with each rollout (extras['empty_weight'])
    task = Task.from_config(cfg.task) if cfg.task else dcfg.task()
    pi2 = Pi2Config.from_dict({"R": task.R, **cfg.pi2, "seed": cfg.seed})
    sampler = build_sampler(cfg.exploration, policy)
    return Problem(cfg, demos, policy, task, backend, sampler, pi2)


def build_problem(cfg: RunConfig, base: Path | None = None) -> Problem:
    """Policy, task, backend, sampler and PI² options of a config."""
    if cfg.scenario.type == "digging":
        return _digging_problem(cfg, base)
    policy, demos = build_policy(cfg.policy, base)
    task = Task.from_config(cfg.task)
    sc = cfg.scenario
    goal = policy.goal
    if sc.starts is None:
        if demos is None:
            raise ConfigError("scenario.starts is required when the policy comes from a file")
        starts_w = demos.positions[:, 0].mean(0)[None]
    else:
        starts_w = np.asarray(sc.starts, float)
        if starts_w.ndim != 2 or starts_w.shape[1] != policy.n_integrated:
            raise ConfigError(f"scenario.starts must be a list of {policy.n_integrated}-D "
                              f"points, got shape {starts_w.shape}")
    starts = starts_w - np.r_[goal, np.zeros(policy.n_integrated - policy.n_in)]
    obstacle = None
    if sc.obstacle:
        walls = [BoxObstacle(np.asarray(w.lower) - goal, np.asarray(w.upper) - goal)
                 for w in sc.obstacle]
        obstacle = BoxWalls(walls)
    if sc.type == "point_mass":
        backend = _point_mass_backend(cfg, policy, starts, obstacle)
    elif cfg.backend == "numpy":
        from dsrl_drake.rollouts.numpy_backend import NumpyReferenceBackend

        backend = NumpyReferenceBackend(policy, starts, sc.dt, sc.n_steps, obstacle=obstacle)
    else:
        from dsrl_drake.scenarios.reference_backend import DrakeReferenceBackend

        if obstacle is not None:
            raise ConfigError("backend 'drake' does not model the box obstacle; use 'numpy'")
        backend = DrakeReferenceBackend(policy, starts, sc.dt, sc.n_steps)
    backend = WorldFrame(_parallelize(cfg, backend), goal)
    pi2 = Pi2Config.from_dict({"R": task.R, **cfg.pi2, "seed": cfg.seed})
    sampler = build_sampler(cfg.exploration, policy)
    return Problem(cfg, demos, policy, task, backend, sampler, pi2)


def _parallelize(cfg: RunConfig, backend):
    """Wrap an in-process backend into a process pool or Ray backend (same results)."""
    if cfg.parallel == "none":
        return backend
    from dsrl_drake.rollouts.parallel import ProcessPoolBackend, spec_for

    spec = spec_for(backend)
    backend.close()
    if cfg.parallel == "pool":
        return ProcessPoolBackend(spec, n_workers=cfg.workers)
    from dsrl_drake.rollouts.ray_backend import RayBackend

    return RayBackend(spec, address=cfg.ray_address, n_workers=cfg.workers)


class WorldFrame:
    """Wraps a backend so trajectories come out in the world frame (x + goal).

    Costs are configured in world coordinates; the policy (and so G) works on
    goal-centred states, which stay in ``policy_states``.
    """

    def __init__(self, backend, goal):
        self.inner = backend
        self.goal = np.asarray(goal, float)
        self.n_params = backend.n_params

    def run(self, thetas, seeds=None) -> TrajectoryBatch:
        tb = self.inner.run(thetas, seeds)
        off = np.zeros(tb.x.shape[-1])
        off[: self.goal.shape[0]] = self.goal
        ps = tb.policy_states
        tb.x = tb.x + off
        tb.policy_states = ps
        return tb

    @property
    def last_stats(self):
        return getattr(self.inner, "last_stats", None)

    def close(self):
        self.inner.close()


# ---------------------------------------------------------------------- training
def evaluate(problem: Problem, thetas: np.ndarray) -> tuple[TrajectoryBatch, dict]:
    """Noiseless rollouts of ``thetas (n, P)``: trajectories and cost totals by component."""
    tb = problem.backend.run(np.atleast_2d(thetas))
    costs = problem.task.cost(tb)
    return tb, costs.totals()


def _result(costs, tb: TrajectoryBatch, rows) -> RolloutResult:
    per_step = {k: v[rows] for k, v in costs.per_step.items()}
    terminal = {k: v[rows].copy() for k, v in costs.terminal.items()}
    if tb.failed is not None and np.any(tb.failed[rows]):
        bad = tb.failed[rows]
        for k in terminal:
            terminal[k][bad] = np.inf  # failed rollouts: worst cost, never into theta
    return RolloutResult(costs=per_step, terminal=terminal, states=tb.policy_states[rows])


def train(problem: Problem, learners: Sequence[Pi2Learner], n_updates: int, *,
          on_update: Callable[[int, list[dict]], None] | None = None) -> list[list[dict]]:
    """Run ``n_updates`` PI² updates of every learner in lockstep.

    Per update, the rollouts of all learners and the noiseless rollouts of
    their current thetas go to the backend as one batch.  ``on_update(u,
    records)`` is called after each update (for checkpoints and progress).
    Learners resume from their own update counter.
    """
    histories: list[list[dict]] = [[] for _ in learners]
    start = learners[0].update_index
    if any(lr.update_index != start for lr in learners):
        raise ValueError("learners trained together must be at the same update")
    # learners whose nominal is one of their rollouts (include_nominal, Rey Sec. 6)
    # need no separate noiseless rollout
    separate = not all(lr.config.include_nominal for lr in learners)
    for u in range(start, n_updates):
        asks = [lr.ask() for lr in learners]
        sizes = [a[0].shape[0] for a in asks]
        nominal = np.stack([lr.theta for lr in learners])
        thetas = np.concatenate([a[0] for a in asks] + ([nominal] if separate else []))
        seeds = np.concatenate([rollout_seeds(lr, n) for lr, n in zip(learners, sizes)]
                               + ([[nominal_seed(lr) for lr in learners]] if separate
                                  else []))
        tb = problem.backend.run(thetas, seeds)
        costs = problem.task.cost(tb)
        offs = np.cumsum([0] + sizes)
        n_tot = offs[-1]
        records = []
        stats = getattr(problem.backend, "last_stats", None)
        for i, lr in enumerate(learners):
            res = _result(costs, tb, slice(offs[i], offs[i + 1]))
            nom = None
            if separate and not lr.config.include_nominal:
                nom = _result(costs, tb, slice(n_tot + i, n_tot + i + 1))
            rec = lr.tell(res, noiseless=nom)
            if tb.failed is not None:
                rec["n_backend_failed"] = int(np.sum(tb.failed[offs[i]:offs[i + 1]]))
            if stats is not None and len(learners) == 1:
                rec["n_retried"] = int(getattr(stats, "retried", 0))
            histories[i].append(rec)
            records.append(rec)
        if on_update is not None:
            on_update(u, records)
    return histories


def rollout_seeds(learner: Pi2Learner, n: int) -> np.ndarray:
    """Integer seeds of the rollouts of the learner's current update (stochastic scenes).

    Derived from ``SeedSequence(seed, spawn_key=(u, r, 1))``: independent of the noise
    streams, of the worker count and of how the run is split into sittings.
    """
    u = learner.update_index
    return np.array([np.random.SeedSequence(learner.config.seed, spawn_key=(u, r, 1))
                     .generate_state(1)[0] for r in range(n)], dtype=np.int64)


def nominal_seed(learner: Pi2Learner) -> int:
    """Seed of the noiseless evaluation rollout of the current update."""
    u = learner.update_index
    return int(np.random.SeedSequence(learner.config.seed, spawn_key=(u, 2**20, 1))
               .generate_state(1)[0])


# -------------------------------------------------------------------- run dirs
def _atomic_write_text(path: Path, text: str) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def _save_state(path: Path, state: dict) -> None:
    """Learner state -> npz (arrays) + JSON (everything else), atomically, no pickle."""
    arrays = {k: v for k, v in state.items() if isinstance(v, np.ndarray)}
    rest = {k: v for k, v in state.items() if not isinstance(v, np.ndarray)}
    arrays["__json__"] = np.array(json.dumps(jsonable(rest)))
    tmp = path.with_name(path.name + ".tmp.npz")
    np.savez(tmp, **arrays)
    os.replace(tmp, path)


def _load_state(path: Path) -> dict:
    with np.load(path, allow_pickle=False) as z:
        state = {k: z[k] for k in z.files if k != "__json__"}
        state.update(json.loads(str(z["__json__"])))
    return state


def jsonable(v):
    if isinstance(v, dict):
        return {str(k): jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [jsonable(x) for x in v]
    if isinstance(v, np.ndarray):
        return jsonable(v.tolist())
    if isinstance(v, (np.floating, float)):
        f = float(v)
        return f if math.isfinite(f) else (None if math.isnan(f) else str(f))
    if isinstance(v, (np.integer,)):
        return int(v)
    if isinstance(v, np.bool_):
        return bool(v)
    return v


def _atomic_savez(path: Path, **arrays) -> None:
    tmp = path.with_name(path.name + ".tmp.npz")
    np.savez(tmp, **arrays)
    os.replace(tmp, path)


def append_theta(run_dir: Path, theta: np.ndarray) -> None:
    """Append the theta after an update to ``thetas.npz`` (row u+1; row 0 = initial)."""
    path = Path(run_dir) / "thetas.npz"
    with np.load(path, allow_pickle=False) as z:
        rows = z["thetas"]
    _atomic_savez(path, thetas=np.vstack([rows, np.asarray(theta, float)[None]]))


def load_thetas(run_dir) -> np.ndarray:
    """``(n_updates_done + 1, P)``: the initial theta and the theta after each update."""
    path = Path(run_dir) / "thetas.npz"
    if not path.is_file():
        raise FileNotFoundError(f"no thetas.npz in run directory {run_dir}")
    with np.load(path, allow_pickle=False) as z:
        return z["thetas"].copy()


def write_history(run_dir: Path, history: list[dict]) -> None:
    """history.json and history.csv (one row per update)."""
    _atomic_write_text(run_dir / "history.json", json.dumps(jsonable(history), indent=1))
    if not history:
        return
    keys = list(history[0])
    for rec in history[1:]:
        keys += [k for k in rec if k not in keys]
    tmp = run_dir / "history.csv.tmp"
    with open(tmp, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=keys)
        w.writeheader()
        for rec in history:
            w.writerow({k: jsonable(rec.get(k, "")) for k in keys})
    os.replace(tmp, run_dir / "history.csv")


def run_learning(config=None, *, out=None, resume=None,
                 progress: Callable[[int, int, dict], None] | None = None,
                 stop_after: int | None = None) -> Path:
    """Run (or resume) one learning job and write its run directory.

    Parameters
    ----------
    config : path or dict, optional
        The job (see :class:`RunConfig`); not needed with ``resume``.
    out : path, optional
        Run directory (default: ``config.out`` or ``runs/<name>``).
    resume : path, optional
        An existing run directory: continue from its last checkpoint.
    progress : callable(done, total, record), optional
        Called after every update.
    stop_after : int, optional
        Stop after this many updates of this call (for tests of resumption).
    """
    if resume is not None:
        run_dir = Path(resume)
        if not (run_dir / "config.yaml").is_file():
            raise FileNotFoundError(f"not a run directory (no config.yaml): {run_dir}")
        cfg = load_config(run_dir / "config.yaml")
    else:
        cfg = load_config(config)
        run_dir = Path(out or cfg.out or Path("runs") / cfg.name)
        if (run_dir / "checkpoint.npz").is_file():
            raise FileExistsError(f"{run_dir} already holds a run; resume it with "
                                  f"`dsrl learn --resume {run_dir}` or choose another --out")
        run_dir.mkdir(parents=True, exist_ok=True)
        dump_yaml(to_dict(cfg), run_dir / "config.yaml")
    base = Path(config).parent if isinstance(config, (str, os.PathLike)) else None
    problem = build_problem(cfg, base)
    ckpt = run_dir / "checkpoint.npz"
    history: list[dict] = []
    if ckpt.is_file():
        learner = Pi2Learner.from_state(_load_state(ckpt), problem.sampler,
                                        control_matrix=_cm(problem.policy),
                                        basis_activation=_ba(problem.policy))
        history = json.loads((run_dir / "history.json").read_text())
        n = learner.update_index
        history = history[:n]  # a kill between checkpoint and history write
        rows = load_thetas(run_dir)[: n + 1]  # ... or between theta append and checkpoint
        if rows.shape[0] < n + 1:
            rows = np.vstack([rows, learner.theta[None]])
        _atomic_savez(run_dir / "thetas.npz", thetas=rows)
    else:
        learner = problem.make_learner(cfg.seed)
        _atomic_savez(run_dir / "thetas.npz", thetas=learner.theta[None])
        problem.policy.save(run_dir / "policy_initial.npz")
        if problem.demos is not None:
            problem.demos.save(run_dir / "demos.npz")
    n_done = [0]

    def on_update(u, records):
        history.append(jsonable(records[0]))
        append_theta(run_dir, learner.theta)
        _save_state(ckpt, learner.state())
        write_history(run_dir, history)
        n_done[0] += 1
        if progress is not None:
            progress(u + 1, cfg.n_updates, records[0])
        if stop_after is not None and n_done[0] >= stop_after:
            raise _Stop

    try:
        train(problem, [learner], cfg.n_updates, on_update=on_update)
    except _Stop:
        return run_dir
    finalize_run(run_dir, problem, learner, history)
    return run_dir


class _Stop(Exception):
    pass


def _cm(policy):
    from dsrl_drake.learning.pi2 import GmrControlModel

    return GmrControlModel(policy)


def _ba(policy):
    from dsrl_drake.learning.pi2 import policy_basis_activation

    return policy_basis_activation(policy)


def finalize_run(run_dir: Path, problem: Problem, learner: Pi2Learner,
                 history: list[dict]) -> dict:
    """Final policy, summary.json and figures of a finished run."""
    final = problem.policy.with_theta(learner.theta)
    final.save(run_dir / "policy_final.npz")
    if problem.config.scenario.type == "digging":
        return finalize_digging_run(run_dir, problem, learner, history)
    tb0, c0 = evaluate(problem, problem.policy.theta[None])
    tb1, c1 = evaluate(problem, learner.theta[None])
    np.savez(run_dir / "trajectories.npz", initial=tb0.x[0], final=tb1.x[0])
    summary = dict(
        name=problem.config.name, n_updates=problem.config.n_updates, seed=problem.config.seed,
        initial={k: float(v[0]) for k, v in c0.items()},
        final={k: float(v[0]) for k, v in c1.items()},
        initial_total=float(sum(v[0] for v in c0.values())),
        final_total=float(sum(v[0] for v in c1.values())),
        n_failed=int(sum(r.get("n_failed", 0) for r in history)),
        units=problem.config.units)
    _atomic_write_text(run_dir / "summary.json", json.dumps(jsonable(summary), indent=1))
    try:
        from dsrl_drake.viz.plots import plot_learning_curves, plot_run_policy

        plot_learning_curves(history, run_dir / "learning_curve.png",
                             title=problem.config.name)
        plot_run_policy(problem, final, tb0.x[0], tb1.x[0], run_dir / "policy_final.png")
    except ImportError:  # matplotlib missing: figures are optional, numbers are not
        pass
    return summary


def evaluate_on_beds(problem: Problem, thetas: np.ndarray) -> tuple[TrajectoryBatch, dict]:
    """Digging: every theta on every bed (rollout seeds 0..n_beds-1 select the beds).

    Returns the batch (``n_thetas * n_beds`` rollouts, theta-major) and the cost
    components ``(n_thetas, n_beds)`` (failed rollouts: NaN).
    """
    thetas = np.atleast_2d(thetas)
    n_beds = len(digging_config(problem.config).beds)
    rep = np.repeat(thetas, n_beds, axis=0)
    seeds = np.tile(np.arange(n_beds), thetas.shape[0])
    tb = problem.backend.run(rep, seeds)
    totals = problem.task.cost(tb).totals()
    out = {}
    for k, v in totals.items():
        v = np.asarray(v, float).copy()
        if tb.failed is not None:
            v[tb.failed] = np.nan
        out[k] = v.reshape(thetas.shape[0], n_beds)
    term = next((t for t in problem.task.terms if hasattr(t, "payload")), None)
    out["payload"] = None if term is None else \
        np.asarray(term.payload(tb), float).reshape(thetas.shape[0], n_beds)
    return tb, out


def finalize_digging_run(run_dir: Path, problem: Problem, learner: Pi2Learner,
                         history: list[dict]) -> dict:
    """Digging: initial and final policy evaluated on every bed; summary and figures."""
    thetas = np.stack([problem.policy.theta, learner.theta])
    tb, comp = evaluate_on_beds(problem, thetas)
    payload = comp.pop("payload")
    total = sum(comp.values())
    n_beds = total.shape[1]
    stiff = tb.stiffness[..., 0].reshape(2, n_beds, -1)
    _atomic_savez(run_dir / "evaluation.npz", thetas=thetas, total=total,
                  payload=np.asarray(payload, float),
                  **{f"cost_{k}": v for k, v in comp.items()},
                  x=tb.x.reshape(2, n_beds, *tb.x.shape[2:]), stiffness=stiff)

    def row(i):
        return {"total": float(np.nanmean(total[i])), "total_std": float(np.nanstd(total[i])),
                "per_bed": total[i].tolist(),
                "components": {k: float(np.nanmean(v[i])) for k, v in comp.items()},
                "payload": float(np.nanmean(payload[i])), "payload_per_bed":
                payload[i].tolist(), "mean_stiffness": float(np.nanmean(stiff[i]))}

    summary = dict(name=problem.config.name, n_updates=problem.config.n_updates,
                   seed=problem.config.seed, n_beds=int(n_beds),
                   initial=row(0), final=row(1),
                   initial_total=row(0)["total"], final_total=row(1)["total"],
                   n_failed=int(sum(r.get("n_failed", 0) for r in history)),
                   n_backend_failed=int(sum(r.get("n_backend_failed", 0) for r in history)),
                   units="m")
    _atomic_write_text(run_dir / "summary.json", json.dumps(jsonable(summary), indent=1))
    try:
        from dsrl_drake.viz.plots import plot_learning_curves

        plot_learning_curves(history, run_dir / "learning_curve.png",
                             title=problem.config.name)
    except ImportError:
        pass
    return summary


def demo_learning(out: Path, seed: int = 0, progress=None) -> list[Path]:
    """The N-shape via-point learning of ``dsrl demo`` (seconds)."""
    cfg_path = config_path("fig2_nshape")
    cfg = load_yaml(cfg_path)
    cfg.update(seed=seed, n_updates=min(int(cfg.get("n_updates", 50)), 50))
    run_dir = Path(out) / "nshape_viapoints"
    if (run_dir / "checkpoint.npz").is_file():
        import shutil

        shutil.rmtree(run_dir)
    run_learning(cfg, out=run_dir, progress=progress)
    return [run_dir / "learning_curve.png", run_dir / "policy_final.png",
            run_dir / "summary.json"]
