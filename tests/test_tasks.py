import numpy as np
import pytest

from dsrl_drake.learning.costs import (
    AccelerationCost,
    BoxObstacle,
    GoalCost,
    PathLengthCost,
    StiffnessCost,
    Task,
    TrajectoryBatch,
    ViaPointCost,
    ViaPointSetsCost,
    make_term,
)


def _batch():
    # two rollouts, one situation, 3 steps in 2-D, dt = 0.5
    x = np.array([[[[0, 0], [1, 0], [2, 0], [2, 2]]],
                  [[[0, 0], [0, 1], [0, 2], [0, 3]]]], float)
    return TrajectoryBatch(x=x, dt=0.5)


def test_goal_and_via_by_hand():
    tb = _batch()
    g = GoalCost(goal=[2, 2], weight=3.0)(tb)
    np.testing.assert_allclose(g, [[0.0], [3.0 * (4 + 1)]])
    v = ViaPointCost(points=[[1, 1], [0, 3]])(tb)
    # rollout 0: min dist^2 to (1,1) is 1 (at (1,0)), to (0,3) min over points = 5 ((2,2))
    # rollout 1: to (1,1): 1 (at (0,1)), to (0,3): 0
    np.testing.assert_allclose(v, [[1 + 5], [1 + 0]])


def test_via_point_sets_takes_min():
    tb = _batch()
    c = ViaPointSetsCost(sets=[[[2, 0]], [[0, 3]]])(tb)
    np.testing.assert_allclose(c, [[0.0], [0.0]])
    c = ViaPointSetsCost(sets=[[[2, 0], [0, 3]], [[0, 3]]])(tb)
    np.testing.assert_allclose(c, [[min(0 + 5, 5)], [min(4 + 0, 0)]])


def test_acceleration_unsquared_and_squared():
    tb = _batch()
    # rollout 0 velocities: (2,0), (2,0), (0,4) -> |dv| = 0, sqrt(4+16)
    a = AccelerationCost(weight=1.0)(tb)
    np.testing.assert_allclose(a[0, 0], [0, 0, np.sqrt(20)])
    a2 = AccelerationCost(weight=2.0, squared=True)(tb)
    np.testing.assert_allclose(a2[0, 0], [0, 0, 40])


def test_path_length():
    tb = _batch()
    c = PathLengthCost(weight=1.0, min_length=3.0)(tb)
    np.testing.assert_allclose(c.sum(-1), [[1 + 1 + 2 - 3], [3 - 3]])


def test_stiffness_cost_needs_log():
    tb = _batch()
    with pytest.raises(ValueError, match="logged stiffness"):
        StiffnessCost()(tb)
    tb.stiffness = np.full((2, 1, 3, 2), 3.0)
    np.testing.assert_allclose(StiffnessCost(weight=1.0)(tb), np.sqrt(18))


def test_task_sum_and_mean_over_situations():
    x = np.zeros((1, 2, 3, 2))
    x[0, 1] += 1.0
    tb = TrajectoryBatch(x=x, dt=1.0)
    goal = {"type": "goal", "goal": [0, 0]}
    s = Task.from_config({"terms": [goal]}).cost(tb)
    np.testing.assert_allclose(s.terminal["goal"], [2.0])
    m = Task.from_config({"terms": [goal], "situation_reduce": "mean"}).cost(tb)
    np.testing.assert_allclose(m.terminal["goal"], [1.0])
    assert s.per_step == {}


def test_box_obstacle_hits():
    box = BoxObstacle([0, 0], [1, 1])
    assert box.contains(np.array([0.5, 0.5]))
    assert not box.contains(np.array([1.5, 0.5]))
    # a segment that jumps over a thin box is caught by the intermediate checks
    assert box.segment_hits(np.array([-1.0, 0.5]), np.array([2.0, 0.5]))


def test_config_errors_are_clear():
    with pytest.raises(ValueError, match="unknown cost term type 'gaol'"):
        make_term({"type": "gaol"})
    with pytest.raises(ValueError, match=r"unknown key\(s\) \['wieght'\]"):
        make_term({"type": "goal", "goal": [0, 0], "wieght": 1})
    with pytest.raises(ValueError, match="unknown task config key"):
        Task.from_config({"terms": [], "reduce": "sum"})
    with pytest.raises(ValueError, match="needs 2-D positions"):
        GoalCost(goal=[0, 0])(TrajectoryBatch(x=np.zeros((1, 1, 2, 1)), dt=1.0))


def test_min_path_length_around_a_wall():
    from dsrl_drake.learning.costs import min_path_length

    # free space: straight line
    assert min_path_length([0, 0], [3, 4], []) == pytest.approx(5.0)
    # a thin wall between them: go around its top corners
    wall = ([0.9, -1.0], [1.1, 1.0])
    d = min_path_length([0, 0], [2, 0], [wall])
    expected = np.hypot(0.9, 1.0) + 0.2 + np.hypot(0.9, 1.0)
    assert d == pytest.approx(expected, rel=1e-9)


def test_unknown_term_type_is_a_clear_error_without_pydrake():
    """make_term needs no plugin import: with pydrake blocked, an unknown type is a
    ValueError naming the known types (every term of the package is registered)."""
    import subprocess
    import sys

    code = (
        "import sys\n"
        "sys.modules['pydrake'] = None\n"
        "from dsrl_drake.learning.costs import make_term\n"
        "try:\n"
        "    make_term({'type': 'no_such_term'})\n"
        "except ValueError as exc:\n"
        "    print(exc)\n"
        "print(sorted(m for m in sys.modules if m.startswith('pydrake') and sys.modules[m]))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, timeout=120).stdout.splitlines()
    assert out[0].startswith("unknown cost term type 'no_such_term' (known: ")
    known = out[0][out[0].index("(known: ") + 8:-1].split(", ")
    assert known == sorted(known)
    for t in ("goal", "via_points", "via_point_sets", "acceleration", "path_length",
              "stiffness", "dmp_gain", "timed_via", "ee_acceleration", "switch_flipped",
              "door_opening", "payload", "interaction_force"):
        assert t in known
    assert out[1] == "[]"


def test_costs_package_exports_every_module_name():
    import importlib

    import dsrl_drake.learning.costs as costs

    for name in ("base", "generic", "geometry", "dmp", "fixtures", "digging"):
        mod = importlib.import_module(f"dsrl_drake.learning.costs.{name}")
        missing = set(mod.__all__) - set(costs.__all__)
        assert not missing, (name, missing)
        for n in mod.__all__:
            assert getattr(costs, n) is getattr(mod, n)


def test_register_term_refuses_a_different_class_under_a_taken_name(monkeypatch):
    from dataclasses import dataclass

    from dsrl_drake.learning.costs import base, register_term

    monkeypatch.setattr(base, "TERM_TYPES", dict(base.TERM_TYPES))  # restored afterwards

    @dataclass
    class OtherGoal(GoalCost):
        pass

    register_term("goal", GoalCost)  # the same class again: a no-op
    assert base.TERM_TYPES["goal"] is GoalCost
    with pytest.raises(ValueError, match=r"'goal' is already registered .*GoalCost.*replace"):
        register_term("goal", OtherGoal)
    assert base.TERM_TYPES["goal"] is GoalCost
    register_term("goal", OtherGoal, replace=True)
    assert isinstance(make_term({"type": "goal", "goal": [0.0, 0.0]}), OtherGoal)
