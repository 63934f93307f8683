"""The scenario registry: a toy scenario written here learns in process and through a pool.

The toy is a 1-D point mass tracking the GMR reference with a fixed stiffness: its
own config dataclass, backend class (``run(thetas, seeds=None, situations=None)``,
``worker_spec()``) and :class:`ScenarioRecord` -- one module plus one registration,
as ``docs/adding_a_scenario.md`` describes.
"""

from __future__ import annotations

import json
from dataclasses import dataclass

import numpy as np
import pytest

from dsrl_drake.core.config import ConfigError
from dsrl_drake.demos.demonstrations import Demonstrations
from dsrl_drake.learning.costs import TERM_TYPES, CostTerm, TrajectoryBatch
from dsrl_drake.policies.gmr import GmrPolicy, rollout
from dsrl_drake.rollouts import BackendSpec, check_thetas
from dsrl_drake.runs import (
    BuildContext,
    RunDir,
    ScenarioRecord,
    build_problem,
    get_scenario,
    load_config,
    register_scenario,
    run_learning,
    scenario_names,
)


# ------------------------------------------------------------------ the toy scenario
@dataclass
class ToyScenario:
    """``scenario:`` of a toy run (``type`` is a str: the qualified name works too)."""

    type: str = "toy_point_mass"
    start: float = -40.0  # world frame
    dt: float = 0.05
    n_steps: int = 60
    stiffness: float = 40.0
    mass: float = 1.0


class ToyPointMassBackend:
    """x'' = (k (r - x) - 2 sqrt(k m) x') / m, semi-implicit Euler; r = the GMR reference."""

    def __init__(self, policy: GmrPolicy, start: float, dt: float, n_steps: int,
                 stiffness: float, mass: float) -> None:
        self.policy = policy
        self.n_params = policy.n_params
        self.args = dict(start=float(start), dt=float(dt), n_steps=int(n_steps),
                         stiffness=float(stiffness), mass=float(mass))

    def run(self, thetas, seeds=None, situations=None) -> TrajectoryBatch:
        a = self.args
        thetas = check_thetas(thetas, self.n_params)
        x0 = np.array([[a["start"]]]) - self.policy.goal  # (S=1, 1), goal-centred
        ref = rollout(self.policy, x0[None], a["dt"], a["n_steps"], thetas=thetas[:, None, :])
        k, m = a["stiffness"], a["mass"]
        c = 2.0 * np.sqrt(k * m)
        x = np.empty_like(ref)
        x[..., 0, :] = ref[..., 0, :]
        v = np.zeros_like(ref[..., 0, :])
        for t in range(a["n_steps"]):
            v = v + a["dt"] * (k * (ref[..., t, :] - x[..., t, :]) - c * v) / m
            x[..., t + 1, :] = x[..., t, :] + a["dt"] * v
        failed = ~np.all(np.isfinite(x), axis=(1, 2, 3))
        return TrajectoryBatch(x=x, dt=a["dt"], policy_states=ref[..., :-1, :], failed=failed)

    def worker_spec(self) -> BackendSpec:
        return BackendSpec(build_toy_backend, {"policy": self.policy.to_arrays(), **self.args},
                           n_params=self.n_params, name="toy_point_mass")

    def close(self) -> None:
        pass


def build_toy_backend(policy: dict, **kw) -> ToyPointMassBackend:
    """Factory a pool worker imports by name (this module) and calls once."""
    return ToyPointMassBackend(GmrPolicy.from_arrays(policy), **kw)


@dataclass
class FinalSpeedCost(CostTerm):
    """weight * x'(T)^2: the toy's own cost-term type, registered through its record."""

    weight: float = 1.0
    name: str = "final_speed"
    kind: str = "terminal"

    def __call__(self, traj: TrajectoryBatch) -> np.ndarray:
        v = (traj.x[..., -1, 0] - traj.x[..., -2, 0]) / traj.dt
        return self.weight * v * v


def _toy_backend(ctx: BuildContext) -> ToyPointMassBackend:
    sc = ctx.scenario
    return ToyPointMassBackend(ctx.policy, sc.start, sc.dt, sc.n_steps, sc.stiffness, sc.mass)


TOY = register_scenario(ScenarioRecord(
    name="toy_point_mass", config=ToyScenario, backend=_toy_backend, world_frame=True,
    cost_terms={"toy_final_speed": f"{__name__}:FinalSpeedCost"}))


# ------------------------------------------------------------------------- configs
@pytest.fixture(scope="module")
def demo_file(tmp_path_factory):
    """Three 1-D demonstrations x(t) = x0 exp(-t) to the goal 0, as a .npz."""
    t = np.linspace(0.0, 5.0, 60)
    x0 = np.array([-38.0, -40.0, -42.0])
    pos = (x0[:, None] * np.exp(-t))[..., None]
    vel = (-x0[:, None] * np.exp(-t))[..., None]
    path = tmp_path_factory.mktemp("toy") / "demos_1d.npz"
    Demonstrations(pos, vel, np.tile(t, (3, 1)), units="mm", name="toy").save(path)
    return path


def toy_config(demo_file, **over) -> dict:
    cfg = {"name": "toy", "seed": 5, "n_updates": 3,
           "policy": {"demos": {"file": str(demo_file)}, "n_components": 2},
           "scenario": {"type": "toy_point_mass"},
           "exploration": {"type": "homogeneous", "mu_v": 0.3},
           "pi2": {"n_rollouts": 6},
           "task": {"R": 1e-4, "terms": [{"type": "goal", "goal": [0.0]},
                                         {"type": "via_points", "points": [[-30.0]]},
                                         {"type": "acceleration", "weight": 1e-3},
                                         {"type": "toy_final_speed", "weight": 0.1}]}}
    cfg.update(over)
    return cfg


def test_builtin_scenarios_are_registered_once():
    assert {"reference", "point_mass", "digging"} <= set(scenario_names())
    assert get_scenario("point_mass") is get_scenario("point_mass")
    assert get_scenario("digging").finalize is not None
    with pytest.raises(ValueError, match="already registered"):
        register_scenario(ScenarioRecord(name="reference", config=ToyScenario,
                                         backend=_toy_backend))
    assert register_scenario(TOY) is TOY  # the same record again: a no-op
    with pytest.raises(ValueError, match=r"unknown scenario type 'nope'.*point_mass"):
        get_scenario("nope")


def test_qualified_name_imports_the_record():
    assert get_scenario(f"{__name__}:TOY") is TOY
    with pytest.raises(ValueError, match="not a ScenarioRecord"):
        get_scenario(f"{__name__}:ToyScenario")


def test_toy_config_is_typed(demo_file):
    TERM_TYPES.pop("toy_final_speed", None)  # registered by loading a toy config
    problem = build_problem(load_config(toy_config(demo_file)))
    assert TERM_TYPES["toy_final_speed"] is FinalSpeedCost
    assert [t.name for t in problem.task.terms][-1] == "final_speed"
    cfg = load_config(toy_config(demo_file, scenario={"type": "toy_point_mass",
                                                      "stiffness": 1e2}))
    assert isinstance(cfg.scenario, ToyScenario) and cfg.scenario.stiffness == 100.0
    with pytest.raises(ConfigError, match=r"config\.scenario\.stifness: not a key of type "
                                          r"'toy_point_mass'"):
        load_config(toy_config(demo_file, scenario={"type": "toy_point_mass",
                                                    "stifness": 10.0}))
    with pytest.raises(ConfigError, match=r"config\.scenario\.type: unknown scenario type"):
        load_config(toy_config(demo_file, scenario={"type": "toy_pointmass"}))


def test_toy_scenario_learns_through_the_process_pool(tmp_path, demo_file):
    """Registered in this test module, run by spawned pool workers: the same thetas."""
    cfg = toy_config(demo_file)
    problem = build_problem(load_config(cfg))
    tb = problem.backend.run(problem.policy.theta[None])
    assert tb.x.shape == (1, 1, 61, 1)
    assert tb.x[0, 0, 0, 0] == pytest.approx(-40.0)      # world frame: goal added back
    a = RunDir(run_learning(cfg, out=tmp_path / "inproc"))
    b = RunDir(run_learning(dict(cfg, parallel="pool", workers=2), out=tmp_path / "pool"))
    np.testing.assert_array_equal(a.load_thetas(), b.load_thetas())
    assert a.load_thetas().shape == (4, problem.policy.n_params)
    assert all(r["n_backend_failed"] == 0 for r in b.load_history())
    s = a.load_summary()
    assert s["final_total"] < s["initial_total"]
    # the qualified name runs too (no registration needed in the workers)
    c = RunDir(run_learning(dict(cfg, scenario={"type": f"{__name__}:TOY"}, parallel="pool",
                                 workers=2), out=tmp_path / "qualified"))
    np.testing.assert_array_equal(a.load_thetas(), c.load_thetas())
    assert json.loads((tmp_path / "pool" / "summary.json").read_text())["final_total"] == \
        s["final_total"]


def test_builtin_records_name_importable_replayers():
    for name in ("reference", "point_mass", "digging"):
        fn = get_scenario(name).load_replayer()
        assert callable(fn) and fn.__name__ == f"replay_{name}"
    assert TOY.load_replayer() is None


def test_a_failing_builtins_import_is_not_hidden(monkeypatch):
    import sys

    import dsrl_drake.runs.registry as registry

    scenario_names()
    monkeypatch.setattr(registry, "_REGISTRY", {})
    monkeypatch.setattr(registry, "_BUILTINS_LOADED", False)
    monkeypatch.setitem(sys.modules, "dsrl_drake.runs.builtin_scenarios", None)  # import fails
    for _ in range(2):  # raised again on the next look-up, not "unknown scenario type"
        with pytest.raises(ImportError, match="builtin_scenarios"):
            get_scenario("point_mass")
    assert registry._BUILTINS_LOADED is False and registry._REGISTRY == {}
