"""The ``dsrl`` CLI: defaults in every --help, fit from your own files, plot and evaluate."""

from __future__ import annotations

import json

import numpy as np
import pytest
from test_runs import small_config

from dsrl_drake.cli.main import build_parser, main
from dsrl_drake.demos import load_lasa, save_demonstrations_csv
from dsrl_drake.policies.gmr import GmrPolicy
from dsrl_drake.runs import run_learning


def _subparsers():
    ap = build_parser()
    sub = next(a for a in ap._actions if a.__class__.__name__ == "_SubParsersAction")
    return sub.choices


@pytest.mark.parametrize("name", ["fit", "plot", "evaluate", "learn", "demo", "replay", "dig",
                                  "inspect"])
def test_every_option_with_a_default_shows_it_in_help(name):
    parser = _subparsers()[name]
    text = parser.format_help()
    for action in parser._actions:
        if action.option_strings and action.help and action.default not in (None, False) \
                and action.dest != "help":
            assert f"(default: {action.default})" in " ".join(text.split()), \
                (name, action.dest)
        if action.option_strings and action.dest != "help":
            assert action.help, f"dsrl {name} {action.option_strings[0]} has no help text"


def test_fit_from_your_own_csv_equals_fitting_the_same_arrays(tmp_path, capsys):
    demos = load_lasa("NShape", demos=[0, 1, 2], n_samples=120)
    csv = save_demonstrations_csv(demos, tmp_path / "mine.csv")
    assert csv.read_text().splitlines()[0] == "demo,t,x1,x2,v1,v2"
    out = tmp_path / "p.npz"
    assert main(["fit", "--demos-file", str(csv), "--units", "mm", "--components", "3",
                 "--out", str(out)]) == 0
    got = GmrPolicy.load(out)
    want = GmrPolicy.fit(demos, 3, seed=0)
    np.testing.assert_allclose(got.means, want.means, rtol=0, atol=1e-9)
    meta = json.loads((tmp_path / "p.json").read_text())
    assert meta["demos_file"] == str(csv) and meta["units"] == "mm"
    capsys.readouterr()
    assert main(["fit", "--shape", "NShape", "--demos-file", str(csv), "--out", str(out)]) == 2
    assert "exactly one of --shape" in capsys.readouterr().err


def test_a_csv_without_velocities_gets_finite_differences(tmp_path):
    from dsrl_drake.demos import load_demonstrations

    path = tmp_path / "d.csv"
    # demo 1 listed first and longer: demos are sorted by index, resampled to 3 samples
    path.write_text("# my two demos\ndemo,t,x1\n1,0,0\n1,0.5,1\n1,1.0,2\n1,1.5,3\n"
                    "0,0,10\n0,1,12\n0,2,16\n")
    d = load_demonstrations(path)
    assert (d.n_demos, d.n_samples, d.dim, d.units) == (2, 3, 1, "m")
    np.testing.assert_allclose(d.positions[0, :, 0], [10, 12, 16])
    np.testing.assert_allclose(d.velocities[0, :, 0], [2, 3, 4])  # numpy.gradient
    np.testing.assert_allclose(d.times[1], [0, 0.75, 1.5])
    np.testing.assert_allclose(d.positions[1, :, 0], [0, 1.5, 3])
    path.write_text("demo,t,x1\n0,0,1\n0,0.1,oops\n")
    with pytest.raises(ValueError, match=r"line 3, column 'x1': not a number: 'oops'"):
        load_demonstrations(path)
    path.write_text("demo,t,x2\n0,0,1\n0,1,2\n")
    with pytest.raises(ValueError, match=r"columns \['x1'\] are missing"):
        load_demonstrations(path)


def test_plot_and_evaluate_a_run_directory(tmp_path, capsys):
    run = run_learning(small_config(n_updates=2), out=tmp_path / "run")
    assert main(["plot", str(run)]) == 0
    assert (run / "policy_final_field.png").stat().st_size > 10_000
    capsys.readouterr()
    js = tmp_path / "ev.json"
    assert main(["evaluate", str(run), "--json", str(js)]) == 0
    res = json.loads(js.read_text())
    summary = json.loads((run / "summary.json").read_text())
    assert res["mean"]["total"] == pytest.approx(summary["final_total"], rel=1e-12)
    assert res["mean"]["goal"] == pytest.approx(summary["final"]["goal"], rel=1e-12)
    assert main(["evaluate", str(run), "--which", "initial"]) == 0
    assert f"{summary['initial_total']:.6g}" in capsys.readouterr().out
    assert main(["evaluate", str(run / "policy_final.npz")]) == 2
    assert "needs --config" in capsys.readouterr().err


def test_progress_starts_before_the_first_update_and_ends_with_the_summary_cost(tmp_path):
    calls = []
    run = run_learning(small_config(n_updates=3), out=tmp_path / "r",
                       progress=lambda d, t, rec: calls.append((d, t, dict(rec))))
    summary = json.loads((run / "summary.json").read_text())
    assert [(d, t) for d, t, _ in calls] == [(0, 3), (1, 3), (2, 3), (3, 3), (3, 3)]
    assert calls[0][2] == {} and [c[2]["update"] for c in calls[1:4]] == [0, 1, 2]
    assert calls[-1][2] == {"final_total": summary["final_total"]}


def test_the_learn_bar_shows_the_final_cost_of_the_summary(tmp_path, capsys):
    import yaml

    path = tmp_path / "c.yaml"
    path.write_text(yaml.safe_dump(small_config(n_updates=2)))
    assert main(["learn", str(path), "--out", str(tmp_path / "r")]) == 0
    summary = json.loads((tmp_path / "r" / "summary.json").read_text())
    err = capsys.readouterr().err
    assert f"final cost {summary['final_total']:.6g}" in err


def test_rollout_bar_counts_each_backend_call_from_zero(capsys):
    from dsrl_drake.cli.main import _rollout_bar

    cb = _rollout_bar("rollouts")
    for done, total in ((2, 8), (8, 8), (4, 20), (20, 20)):
        cb(done, total)
    err = capsys.readouterr().err
    assert "8/8" in err and "20/20" in err and "4/20" in err
