"""Digging learning runs (``scenario.type: digging``) and the Fig. 16-17 protocol, smoke scene.

The smoke scene has 10 pebbles and 1 s episodes; its beds are settled here (< 1 s each).
"""

import json
from pathlib import Path

import numpy as np
import pytest
from test_experiments import EXP, load

from dsrl_drake.core.config import ConfigError, load_yaml
from dsrl_drake.runs import (
    build_problem,
    digging_config,
    evaluate_on_beds,
    load_config,
    load_thetas,
    rollout_seeds,
    run_learning,
    train,
)
from dsrl_drake.scenarios import digging as S


@pytest.fixture(scope="module")
def bed_paths(tmp_path_factory):
    d = tmp_path_factory.mktemp("beds")
    cfg = S.load_digging_config(S.SMOKE_CONFIG_PATH)
    return [str(S.settle_bed(cfg, seed).save(d / f"bed_{seed}.npz")) for seed in (0, 1)]


def smoke_run_config(bed_paths, **over):
    cfg = load_yaml(EXP / "configs" / "fig16_17_digging.yaml")
    scene = load_yaml(S.SMOKE_CONFIG_PATH)
    scene["beds"] = list(bed_paths)
    cfg["scenario"]["digging"] = scene
    cfg.update(parallel="none", n_updates=2)
    cfg["pi2"]["n_rollouts"] = 3
    cfg.update(over)
    return cfg


def test_shipped_run_config_is_rey_sec6():
    cfg = load_config(EXP / "configs" / "fig16_17_digging.yaml")
    assert cfg.scenario.type == "digging" and cfg.n_updates == 10
    assert cfg.pi2.n_rollouts == 8 and cfg.pi2.include_nominal is True
    assert cfg.policy.n_components == 4 and cfg.policy.n_in == 2
    assert cfg.exploration.type == "homogeneous"
    assert set(cfg.exploration.block_scales) == {"omega", "stiffness"}
    dcfg = digging_config(cfg)
    assert len(dcfg.beds) >= 5 and dcfg.episode.duration == 15.0


@pytest.mark.parametrize("over, match", [
    ({"backend": "numpy"}, "runs in Drake only"),
    ({"scenario": {"type": "digging", "starts": [[0.0, 0.0]]}}, "scenario.starts"),
    ({"scenario": {"type": "digging", "digging": "no/such/scene.yaml"}},
     "digging config not found"),
    ({"scenario": {"type": "digging", "bed_mode": "every"}}, "bed_mode"),
])
def test_bad_digging_run_config(bed_paths, over, match):
    cfg = smoke_run_config(bed_paths)
    if "scenario" in over:
        over = {"scenario": {**over["scenario"],
                             **({} if "digging" in over["scenario"]
                                else {"digging": cfg["scenario"]["digging"]})}}
    cfg.update(over)
    with pytest.raises((ConfigError, FileNotFoundError), match=match):
        build_problem(load_config(cfg))


def test_policy_and_task_of_a_digging_run(bed_paths):
    problem = build_problem(load_config(smoke_run_config(bed_paths)))
    p = problem.policy
    assert p.n_in == 2 and dict(p.blocks) == {"velocity": 2, "omega": 1, "stiffness": 1}
    np.testing.assert_allclose(p(np.zeros((1, 2)))[0, 3], 150.0, rtol=1e-9)  # uniform s0
    names = [t.name for t in problem.task.terms]
    assert {"gravel", "goal", "force", "stiffness", "acceleration"} <= set(names)
    assert problem.pi2.R == pytest.approx(1e-12)                   # Rey Eq. (35)


class _Counting:
    def __init__(self, inner):
        self.inner, self.n_params, self.calls = inner, inner.n_params, []

    def run(self, thetas, seeds=None, situations=None):
        self.calls.append(np.asarray(thetas).shape[0])
        return self.inner.run(thetas, seeds, situations)

    def close(self):
        self.inner.close()


def test_nominal_is_one_of_the_rollouts_no_extra_rollout(bed_paths):
    """Rey Sec. 6: the nominal is one of the N_r rollouts and the update's evaluation."""
    problem = build_problem(load_config(smoke_run_config(bed_paths)))
    problem.backend = _Counting(problem.backend)
    learner = problem.make_learner(0)
    theta0 = learner.theta.copy()
    (hist,) = train(problem, [learner], 1)
    assert problem.backend.calls == [3]                            # not 3 + 1
    tb, comp = evaluate_on_beds(problem, theta0[None])
    # the record's noiseless cost is the nominal rollout's, on the bed its seed selects
    seed0 = rollout_seeds(problem.make_learner(0), 1)            # rollout 0 = the nominal
    bed = int(problem.backend.inner.bed_indices(1, seed0)[0, 0])
    total = sum(v for k, v in comp.items() if k != "payload")[0, bed]
    assert hist[0]["total/noiseless"] == pytest.approx(total, rel=1e-9)


def test_bed_evaluation_is_per_bed_in_every_bed_mode(bed_paths):
    """evaluate_on_beds gives bed b's own cost in column b, with bed_mode "seed" or "all"."""
    by_mode = {}
    for mode in ("seed", "all"):
        cfg = smoke_run_config(bed_paths)
        cfg["scenario"]["bed_mode"] = mode
        problem = build_problem(load_config(cfg))
        tb, comp = evaluate_on_beds(problem, problem.policy.theta[None])
        assert tb.x.shape[:2] == (2, 1)
        np.testing.assert_array_equal(tb.extras["bed"][:, 0], [0, 1])
        by_mode[mode] = comp
    for k, v in by_mode["seed"].items():
        assert v.shape == (1, 2)
        np.testing.assert_array_equal(by_mode["all"][k], v)


def test_run_dir_resume_and_bed_evaluation(tmp_path, bed_paths):
    cfg = smoke_run_config(bed_paths)
    a = run_learning(cfg, out=tmp_path / "a")
    b = run_learning(cfg, out=tmp_path / "b", stop_after=1)
    assert not (b / "summary.json").is_file()
    run_learning(resume=b)
    np.testing.assert_array_equal(load_thetas(a), load_thetas(b))   # resumed == uninterrupted
    s = json.loads((a / "summary.json").read_text())
    assert s["n_beds"] == 2 and len(s["final"]["per_bed"]) == 2
    ev = np.load(a / "evaluation.npz", allow_pickle=False)
    assert ev["total"].shape == (2, 2) and ev["payload"].shape == (2, 2)
    np.testing.assert_allclose(ev["total"].mean(1), [s["initial"]["total"], s["final"]["total"]])
    # the initial policy's stiffness is s0 on every step
    np.testing.assert_allclose(ev["stiffness"][0], 150.0, rtol=1e-6)
    assert np.all(ev["payload"] >= 0)


def test_fig16_17_study_smoke_budget_and_resume(tmp_path):
    """The pre-registered study on the smoke scene: a zero budget computes nothing and
    says so; a full call runs every stage; a second call recomputes nothing and gives
    the same report; a changed registration is refused."""
    mod = load("fig16_17_digging")
    out = tmp_path / "p"
    args = ["--smoke", "--parallel", "none", "--out", str(out)]
    s0 = mod.main(args + ["--budget-minutes", "0"])
    assert not (out / "sweep").exists() and s0["complete"] is False
    s1 = mod.main(args)
    for f in ("summary.json", "fig17_sweep.png", "fig16_learning.png", "variance.json",
              "stages.json", "registration.json"):
        assert (out / f).is_file(), f
    assert [r["s"] for r in s1["sweep"]] == [100.0, 400.0]
    assert set(s1["learning"]) == {"150", "400"}
    assert s1["best_constant"]["s"] in (100.0, 400.0)
    d = s1["learning"]["150"]
    assert d["n_seeds"] == 2 and len(d["final_per_seed"]) == 2
    # the run's initial policy on the evaluation bed is the sweep's point s = s0
    assert s1["learning"]["400"]["initial_matches_sweep"] == 0.0
    assert "initial_matches_sweep" not in d               # 150 is not a smoke sweep point
    t = s1["tests"]
    assert set(t) >= {"final_lt_initial_150", "learned_lt_best_constant_400",
                      "learned_lt_every_constant_150"}
    # 2 seeds: the smallest one-sided sign-flip p is 1/4; Holm over 4 claims caps at 1
    assert t["final_lt_initial_150"]["p"] >= 0.25
    assert t["final_lt_initial_150"]["verdict"] in ("no", "undecided")
    v = s1["variance_reduction"]
    assert 0.0 <= v["weights_eta2_bed_seed_mode"] <= 1.0
    assert v["update_mode"]["rms_error"] >= 0 and v["seed_mode"]["rms_error"] >= 0
    att = json.loads((out / "attribution" / "s0_150_seed0.json").read_text())
    tot = att["total"]
    # the reset thetas: 'initial' reproduces the run's initial policy on that bed
    run = json.loads((out / "runs" / "s0_150_seed0" / "summary.json").read_text())
    assert tot["initial"][0] == pytest.approx(run["initial"]["per_bed"][0], rel=1e-12)
    assert tot["final"][0] == pytest.approx(run["final"]["per_bed"][0], rel=1e-12)
    ch = att["change"]
    assert ch["total"] == pytest.approx(tot["final"][0] - tot["initial"][0], abs=1e-12)
    assert ch["shapley_stiffness"] + ch["shapley_trajectory"] == pytest.approx(ch["total"],
                                                                            abs=1e-12)
    # item 4: the stiffness profile, from the run's evaluation (no new simulation)
    assert (out / "fig16_stiffness_profile.png").is_file()
    prof = json.loads((out / "profile" / "s0_150_seed0.json").read_text())
    # the binned curve (equal bins) averages to the run's own mean stiffness
    for w in ("initial", "final"):
        assert np.mean(prof[w]["curves"]["stiffness"]) == pytest.approx(
            run[w]["mean_stiffness"], rel=1e-9)
    assert s1["stiffness_profile"]["150"]["n_seeds"] == 2
    hist = json.loads((out / "runs" / "s0_150_seed0" / "history.json").read_text())
    assert {"payload", "mean_stiffness", "situations"} <= set(hist[0])
    assert hist[0]["situations"][0] in (0, 1)          # a training bed
    mtimes = {p: p.stat().st_mtime_ns for p in (out / "sweep").iterdir()}
    s2 = mod.main(args)
    assert {p: p.stat().st_mtime_ns for p in (out / "sweep").iterdir()} == mtimes
    assert s2["tests"] == s1["tests"] and s2["sweep"] == s1["sweep"]
    reg = json.loads((out / "registration.json").read_text())
    reg["sha256"] = "0" * 64
    (out / "registration.json").write_text(json.dumps(reg))
    with pytest.raises(SystemExit) as e:
        mod.main(args)
    assert e.value.code == 2


@pytest.mark.parametrize("scenario, match", [
    ({"beds_per_update": 2}, "needs bed_mode: update"),
    ({"bed_mode": "update", "beds_per_update": 3}, "more than the 2 beds to learn on"),
    ({"bed_mode": "update", "beds_per_update": 0}, "integer >= 1"),
])
def test_bad_common_bed_config(bed_paths, scenario, match):
    cfg = smoke_run_config(bed_paths)
    cfg["scenario"].update(scenario)
    with pytest.raises(ConfigError, match=match):
        load_config(cfg)


class _Recording(_Counting):
    def run(self, thetas, seeds=None, situations=None):
        self.calls.append(None if situations is None else np.asarray(situations).copy())
        return self.inner.run(thetas, seeds, situations)


def test_common_random_numbers_put_an_update_on_its_scheduled_bed(bed_paths):
    """bed_mode: update -- every rollout of an update (the nominal one included) on the
    bed the run's schedule draws for that update; the record's noiseless cost is the
    initial policy's own cost on that bed."""
    cfg = smoke_run_config(bed_paths, seed=3)
    cfg["scenario"]["bed_mode"] = "update"
    problem = build_problem(load_config(cfg))
    assert problem.schedule.n_situations == 2 and problem.schedule.per_update == 1
    problem.backend = _Recording(problem.backend)
    learner = problem.make_learner(3)
    theta0 = learner.theta.copy()
    (hist,) = train(problem, [learner], 2)
    beds = [problem.schedule.indices(3, u) for u in (0, 1)]
    assert sorted(int(b[0]) for b in beds) == [0, 1]      # balanced: both beds, one each
    for u, situ in enumerate(problem.backend.calls):
        assert situ.shape == (3, 1)
        np.testing.assert_array_equal(situ[:, 0], beds[u][0])
        assert hist[u]["situations"] == [int(beds[u][0])]
    _, comp = evaluate_on_beds(problem, theta0[None])
    total = sum(v for k, v in comp.items() if k != "payload")[0, int(beds[0][0])]
    assert hist[0]["total/noiseless"] == pytest.approx(total, rel=1e-9)


def test_common_beds_per_update_average_the_cost_over_them(bed_paths):
    cfg = smoke_run_config(bed_paths, n_updates=1)
    cfg["scenario"].update(bed_mode="update", beds_per_update=2)
    cfg["pi2"]["n_rollouts"] = 2
    problem = build_problem(load_config(cfg))
    problem.backend = _Recording(problem.backend)
    learner = problem.make_learner(0)
    theta0 = learner.theta.copy()
    (hist,) = train(problem, [learner], 1)
    (situ,) = problem.backend.calls
    assert situ.shape == (2, 2) and sorted(situ[0].tolist()) == [0, 1]
    _, comp = evaluate_on_beds(problem, theta0[None])
    total = sum(v for k, v in comp.items() if k != "payload")[0]
    assert hist[0]["total/noiseless"] == pytest.approx(total.mean(), rel=1e-9)


def test_learn_on_some_beds_evaluate_on_others(bed_paths):
    """learn_beds / eval_beds: the schedule draws only learning beds; the evaluation
    (and the run summary) uses only the evaluation beds, column j for eval bed j."""
    cfg = smoke_run_config(bed_paths, n_updates=2)
    cfg["scenario"].update(bed_mode="update", learn_beds=[1], eval_beds=[0])
    problem = build_problem(load_config(cfg))
    assert [int(problem.schedule.indices(0, u)[0]) for u in range(2)] == [1, 1]
    _, comp = evaluate_on_beds(problem, problem.policy.theta[None])
    cfg_all = smoke_run_config(bed_paths)
    _, comp_all = evaluate_on_beds(build_problem(load_config(cfg_all)),
                                   problem.policy.theta[None])
    for k in comp:
        assert comp[k].shape == (1, 1)
        np.testing.assert_array_equal(comp[k][:, 0], comp_all[k][:, 0])
    for bad, match in (({"learn_beds": [2]}, "0..1"), ({"eval_beds": [0, 0]}, "distinct"),
                       ({"bed_mode": "seed", "learn_beds": [0]}, "needs bed_mode: update")):
        c = smoke_run_config(bed_paths)
        c["scenario"].update({"bed_mode": "update", **bad})
        with pytest.raises(ConfigError, match=match):
            load_config(c)


def test_shipped_learned_policy_is_the_committed_run():
    """``data/digging/learned_s0_150_seed0.npz`` (package data, tutorial 5) is the final
    policy of the committed study run, and its provenance numbers are that run's."""
    import hashlib

    from dsrl_drake.policies import GmrPolicy
    from dsrl_drake.resources import resource_path

    shipped = resource_path("data", "digging", "learned_s0_150_seed0.npz")
    meta = json.loads(shipped.with_suffix(".json").read_text())
    assert meta["sha256"] == hashlib.sha256(shipped.read_bytes()).hexdigest()
    repo = Path(__file__).resolve().parent.parent
    run = repo / "results" / "fig16_17_digging" / "runs" / "s0_150_seed0"
    assert (run / "policy_final.npz").read_bytes() == shipped.read_bytes()
    summary = json.loads((run / "summary.json").read_text())
    assert meta["total_cost"] == {"initial": summary["initial"]["total"],
                                  "final": summary["final"]["total"]}
    assert meta["evaluation_beds"] == summary["eval_beds"]
    learned = GmrPolicy.load(shipped)
    initial = GmrPolicy.load(run / "policy_initial.npz")
    assert learned.n_params == initial.n_params and np.any(learned.theta != 0)
    x = np.array([[-0.2, -0.1], [0.0, 0.0]])
    np.testing.assert_allclose(initial.predict(x)["stiffness"], 150.0, rtol=1e-12)
    assert not np.allclose(learned.predict(x)["stiffness"], 150.0)
