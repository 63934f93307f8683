"""Smoke run of experiments/optimizers.py (issue 15, item 3): results, resume, summary."""

from __future__ import annotations

import json

import numpy as np
from support.experiments import load_experiment


def test_optimizers_smoke_resumes_and_summarises(tmp_path):
    opt = load_experiment("optimizers", keep_path=True)
    plan = opt.load_plan(smoke=True)
    summary = opt.main(["--smoke", "--out", str(tmp_path)])
    runs = sorted((tmp_path / "runs").glob("*/*/seed_*.json"))
    # nshape: all 6 methods; constrained (stable sampling): the 4 episodic ones; 2 seeds
    assert len(runs) == (6 + 4) * 2
    assert set(summary["tasks"]) == {"nshape", "constrained"}
    assert set(summary["tasks"]["constrained"]["methods"]) == {"pibb", "pibb-cma", "cma-es",
                                                               "cem"}
    r = json.loads(opt.result_path(tmp_path, "nshape", "cma-es", 1).read_text())
    assert r["pi2"]["update"] == "cma-es" and r["n_rollouts_per_update"] == 10
    assert len(r["curve"]) == 3 + 1 and np.isfinite(r["curve"]).all()
    assert r["target"] == 0.9 * r["initial_cost"]
    # the same rollouts per update for every method of a task
    for task in summary["tasks"].values():
        assert len({m["n_rollouts_per_update"] for m in task["methods"].values()}) == 1
    s = summary["tasks"]["nshape"]["methods"]["pibb-cma"]
    assert s["n_seeds"] == 2 and s["mwu_p_holm"] is not None and 0 <= s["mwu_p_holm"] <= 1
    assert (tmp_path / "table.md").read_text().count("\n") == 2 + 10
    assert (tmp_path / "curves_nshape.png").is_file()
    # resume: present results are skipped (not recomputed), a missing one is redone
    stamp = {p: p.stat().st_mtime_ns for p in runs}
    runs[0].unlink()
    written = opt.run_all(plan, tmp_path, log=lambda *_: None)
    assert written == [runs[0]]
    assert all(p.stat().st_mtime_ns == stamp[p] for p in runs[1:])


def test_holm_by_hand():
    opt = load_experiment("optimizers", keep_path=True)
    adj = opt.holm({"a": 0.01, "b": 0.04, "c": 0.03})
    # sorted 0.01, 0.03, 0.04 -> 3 x 0.01, max(0.03, 2 x 0.03), max(0.06, 1 x 0.04)
    assert adj == {"a": 0.03, "c": 0.06, "b": 0.06}
