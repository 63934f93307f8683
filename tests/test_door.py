"""Door (Buchli Sec. 5.2.2): model, hinge friction, contact opening, cost term, experiment."""

import json

import numpy as np
import pytest
from support.experiments import load_experiment
from support.models import welded_model

from dsrl_drake.learning.costs import DoorOpeningCost, Task, TrajectoryBatch
from dsrl_drake.plants.fixtures import regularized_coulomb
from dsrl_drake.systems.fixtures import HingeFriction


@pytest.fixture(scope="module")
def exp():
    return load_experiment("buchli_door", keep_path=True)


@pytest.fixture(scope="module")
def problem(exp):
    return exp.build(exp.load(exp.CONFIG))


def test_door_model_parses():
    plant, j = welded_model("door.sdf", "door_frame", "hinge")
    assert plant.num_positions() == 1 and plant.num_actuators() == 0
    np.testing.assert_allclose([j.position_lower_limits()[0], j.position_upper_limits()[0]],
                               [0.0, 0.6])
    ctx = plant.CreateDefaultContext()
    M = plant.CalcMassMatrix(ctx)
    np.testing.assert_allclose(M[0, 0], 0.8337, atol=1e-3)


def test_regularized_coulomb_and_system():
    w = np.array([-1.0, -0.01, 0.0, 0.01, 1.0])
    np.testing.assert_allclose(regularized_coulomb(w, 15.0, 0.01),
                               -15.0 * np.tanh(w / 0.01))
    assert regularized_coulomb(1.0, 15.0, 0.01) == pytest.approx(-15.0, rel=1e-9)
    sys_ = HingeFriction(3, 1, 15.0, 0.01)
    ctx = sys_.CreateDefaultContext()
    sys_.get_input_port(0).FixValue(ctx, [0.2, 0.005])
    np.testing.assert_allclose(sys_.get_output_port(0).Eval(ctx),
                               [0.0, -15.0 * np.tanh(0.5), 0.0])


def test_initial_gains_do_not_open_strong_push_does(problem):
    dmp, be = problem.dmp, problem.backend
    th = dmp.theta.copy()
    np.testing.assert_allclose(th[dmp.gain_slice], 20.0)
    strong = th.copy()
    strong[dmp.gain_slice] = 100.0
    strong[dmp.gain_slice.start:dmp.gain_slice.start + dmp.n_gain_basis] = 200.0
    tb = be.run(np.stack([th, strong]))
    assert not tb.failed.any()
    psi_N = tb.extras["door"][:, 0, -1, 0]
    assert psi_N[0] < 0.06                        # creeps a little, far from psi_max
    assert psi_N[1] >= 0.3                        # pushed open past psi_max
    c = problem.task.cost(tb).totals()
    np.testing.assert_allclose(c["door"], [1e4 * (0.3 - psi_N[0]), 0.0])
    np.testing.assert_allclose(c["gain"][0], 140.0, rtol=1e-9)


def test_door_cost_hand_values():
    psi = np.zeros((4, 1, 5, 2))
    psi[:, 0, -1, 0] = [0.0, 0.1, 0.5, np.nan]
    tb = TrajectoryBatch(x=np.zeros((4, 1, 5, 7)), dt=0.1, extras={"door": psi})
    term = Task.from_config({"terms": [{"type": "door_opening"}]}).terms[0]
    assert isinstance(term, DoorOpeningCost) and term.kind == "terminal"
    np.testing.assert_allclose(term(tb)[:, 0], [3000.0, 2000.0, 0.0, 3000.0])


def test_door_experiment_smoke(exp, tmp_path):
    s = exp.main(["--runs", "1", "--updates", "2", "--out", str(tmp_path), "--no-plots"])
    data = json.loads((tmp_path / "summary.json").read_text())
    assert data["n_updates"] == 2 == s["n_updates"]
    assert data["psi_N"]["0"]["mean"] < 0.06
    assert data["config"]["pi2"] == {"n_rollouts": 5, "n_elite": 5, "gamma": 0.99}
    th = np.load(tmp_path / "results.npz")["thetas"]
    assert th.shape == (1, 3, 7 * 10 * 2)
    assert np.all(th[0, :, 70:] >= 5.0 - 1e-12)
