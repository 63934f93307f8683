"""The typed config loader: exponent floats, key paths, the scenario tagged union."""

from __future__ import annotations

import numpy as np
import pytest
import yaml

from dsrl_drake.core.config import ConfigError, load_yaml, parse_yaml
from dsrl_drake.learning.pi2 import Pi2Config
from dsrl_drake.plants.point_mass import PointMassConfig, Situation
from dsrl_drake.resources import config_path
from dsrl_drake.runs import build_problem, load_config


def base_config(**over) -> dict:
    cfg = {"name": "c", "n_updates": 2, "seed": 4,
           "policy": {"demos": {"lasa": "NShape", "demos": [0, 1, 2], "n_samples": 100},
                      "n_components": 3},
           "scenario": {"dt": 0.05, "n_steps": 40},
           "pi2": {"n_rollouts": 4},
           "task": {"R": 0.0005, "terms": [{"type": "goal", "goal": [0.0, 0.0]}]}}
    cfg.update(over)
    return cfg


def test_yaml_exponent_numbers_are_floats(tmp_path):
    data = parse_yaml("a: 1e-3\nb: 1e9\nc: -2E+5\nd: 1.5e-2\ne: 10\nf: e5\ng: 1.0\n")
    assert data == {"a": 0.001, "b": 1e9, "c": -2e5, "d": 0.015, "e": 10, "f": "e5", "g": 1.0}
    assert isinstance(data["b"], float) and isinstance(data["e"], int)
    cfg = base_config()
    cfg["exploration"] = {"mu_v": "MU"}
    path = tmp_path / "c.yaml"
    path.write_text(yaml.safe_dump(cfg).replace("MU", "1e-3").replace("'", ""))
    assert "mu_v: 1e-3" in path.read_text()
    assert load_yaml(path)["exploration"]["mu_v"] == 0.001
    assert load_config(path).exploration.mu_v == 0.001


def test_pi2_is_typed_with_the_run_seed_and_the_task_R():
    cfg = load_config(base_config())
    assert isinstance(cfg.pi2, Pi2Config)
    assert (cfg.pi2.n_rollouts, cfg.pi2.seed, cfg.pi2.R) == (4, 4, 0.0005)
    assert load_config(base_config(pi2={"R": 0.25})).pi2.R == 0.25
    with pytest.raises(ConfigError, match=r"^config\.pi2\.seed: set the run's root seed"):
        load_config(base_config(pi2={"seed": 1}))
    with pytest.raises(ConfigError, match=r"^config\.pi2\.h: "):
        load_config(base_config(pi2={"h": -1.0}))


def test_scenario_is_a_tagged_union_with_key_paths():
    cfg = base_config(scenario={"type": "point_mass", "starts": [[-45.1, -44.4]],
                                "point_mass": {"mass": 0.2}, "situations": [{"name": "a"}]})
    cfg["policy"]["default_stiffness"] = 20.0
    sc = load_config(cfg).scenario
    assert type(sc).__name__ == "PointMassScenario"
    assert isinstance(sc.point_mass, PointMassConfig)
    assert (sc.point_mass.mass, sc.point_mass.dt, sc.point_mass.n_steps) == (0.2, 0.01, 500)
    assert sc.situations == [Situation(name="a")]
    bad = dict(cfg, scenario={"type": "point_mass", "point_mass": {"mass": "heavy"}})
    with pytest.raises(ConfigError, match=r"^config\.scenario\.point_mass\.mass: expected a "
                                          r"number, got str 'heavy'"):
        load_config(bad)
    bad = dict(cfg, scenario={"type": "point_mass", "point_mass": {"dt": 0.1}})
    with pytest.raises(ConfigError, match=r"config\.scenario\.point_mass\.dt: set it as "
                                          r"config\.scenario\.dt"):
        load_config(bad)
    bad = dict(cfg, scenario={"type": "point_mass", "obstacle": []})
    with pytest.raises(ConfigError, match=r"^config\.scenario\.obstacle: not a key of type "
                                          r"'point_mass'"):
        load_config(bad)
    bad = dict(cfg, scenario={"type": "point_mass", "situations": [{"scale": 1}]})
    with pytest.raises(ConfigError, match=r"config\.scenario\.situations\[0\]: unknown key"):
        load_config(bad)
    with pytest.raises(ConfigError, match=r"^config\.scenario\.type: unknown scenario type "
                                          r"'pointmass'; known: \[.*'point_mass'"):
        load_config(dict(cfg, scenario={"type": "pointmass"}))
    sc = load_config(base_config(scenario={"n_steps": 7})).scenario  # default type
    assert (sc.type, sc.n_steps, sc.dt) == ("reference", 7, 0.01)


def test_ridge_on_the_initial_reference_is_placed_at_build_time():
    data = load_yaml(config_path("fig9_11_divergent_field"))
    data["scenario"]["point_mass"]["field"] = {"gain": 10.0, "path": "initial_reference",
                                               "every": 50}
    data["scenario"]["n_steps"] = 100
    cfg = load_config(data)
    assert cfg.scenario.ridge.every == 50 and cfg.scenario.ridge.start is None
    problem = build_problem(cfg)
    inner = problem.backend.inner
    path = np.asarray(inner.cfg.field.path)
    assert path.shape == (4, 2) and inner.cfg.field.gain == 10.0  # steps 0, 50, 100 + last
    from dsrl_drake.policies.gmr import rollout

    start = np.asarray(cfg.scenario.starts[0]) - problem.policy.goal
    ref = rollout(problem.policy, start, cfg.scenario.dt, cfg.scenario.n_steps)
    np.testing.assert_array_equal(path, np.vstack([ref[::50, :2], ref[-1:, :2]]))


def test_config_copy_round_trips(tmp_path):
    from dsrl_drake.core.config import dump_yaml

    cfg = load_config(config_path("fig12_14_random_disturbance"))
    dump_yaml(cfg.to_data(), tmp_path / "config.yaml")
    again = load_config(tmp_path / "config.yaml")
    assert again == cfg
    assert again.base == tmp_path and cfg.base == config_path("fig2_nshape").parent
    assert load_config("fig2_nshape") == load_config(config_path("fig2_nshape"))


def test_relative_paths_resolve_against_the_config_folder(tmp_path, monkeypatch):
    from dsrl_drake.demos.demonstrations import load_lasa

    folder = tmp_path / "cfgs"
    folder.mkdir()
    load_lasa("NShape", demos=[0, 1], n_samples=50).save(folder / "my_demos.npz")
    cfg = base_config()
    cfg["policy"]["demos"] = {"file": "my_demos.npz"}
    (folder / "c.yaml").write_text(yaml.safe_dump(cfg))
    monkeypatch.chdir(tmp_path)  # not the config's folder
    problem = build_problem(load_config(folder / "c.yaml"))
    assert problem.demos.positions.shape == (2, 50, 2)
    with pytest.raises(FileNotFoundError):
        build_problem(load_config(cfg))  # a mapping has no folder: cwd, then the resources
