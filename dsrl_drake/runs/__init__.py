"""Runs: typed configs, the scenario registry, problem building, the train loop,
run directories, multi-run protocols, replay and reports.

>>> from dsrl_drake.runs import run_learning            # doctest: +SKIP
>>> run_dir = run_learning("fig2_nshape", out="runs/nshape")
"""

from dsrl_drake.runs.config import (
    DemoSpec,
    ExplorationSpec,
    PolicySpec,
    RunConfig,
    WallSpec,
    find_config,
    load_config,
)
from dsrl_drake.runs.digging_runs import digging_config, evaluate_on_beds, finalize_digging_run
from dsrl_drake.runs.learning import demo_learning, finalize_run, run_learning
from dsrl_drake.runs.paths import resolve_path
from dsrl_drake.runs.problem import (
    Problem,
    WorldFrame,
    build_backend,
    build_policy,
    build_problem,
    build_sampler,
    evaluate,
    load_demos,
)
from dsrl_drake.runs.protocols import ProtocolResult, merge, run_protocol
from dsrl_drake.runs.registry import (
    BuildContext,
    ScenarioRecord,
    get_scenario,
    register_scenario,
    scenario_names,
)
from dsrl_drake.runs.rundir import RunDir, load_thetas, package_versions
from dsrl_drake.runs.training import nominal_seed, rollout_seeds, train

__all__ = [
    "BuildContext",
    "DemoSpec",
    "ExplorationSpec",
    "PolicySpec",
    "Problem",
    "ProtocolResult",
    "RunConfig",
    "RunDir",
    "ScenarioRecord",
    "WallSpec",
    "WorldFrame",
    "build_backend",
    "build_policy",
    "build_problem",
    "build_sampler",
    "demo_learning",
    "digging_config",
    "evaluate",
    "evaluate_on_beds",
    "finalize_digging_run",
    "finalize_run",
    "find_config",
    "get_scenario",
    "load_config",
    "load_demos",
    "load_thetas",
    "merge",
    "nominal_seed",
    "package_versions",
    "register_scenario",
    "resolve_path",
    "rollout_seeds",
    "run_learning",
    "run_protocol",
    "scenario_names",
    "train",
]
