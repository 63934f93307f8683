"""The digging study's report on a synthetic study directory (no simulation).

Pins what the statistics say for planted results: the Holm family, the failure rule,
the intersection-union test and its binding constant, the block attribution labels.
"""

import json

import numpy as np
import pytest

from dsrl_drake.runs.digging_study import DiggingStudy, attribution_change, study_report

SEEDS = list(range(8))
EVAL = [2, 3, 4, 5]


def _registration():
    return {
        "version": 1, "alpha": 0.05,
        "beds": {"training": [0], "selection": [1], "evaluation": EVAL},
        "sweep": {"stiffness": [100, 200, 300]},
        "learning": {"s0": [100, 300], "seeds": SEEDS, "evaluate": "evaluation"},
        "confidence_intervals": {"level": 0.95, "n_boot": 500, "seed": 0},
        "tests": {
            "family": [
                {"id": "final_lt_initial_100", "s0": 100, "reference": "initial"},
                {"id": "final_lt_initial_300", "s0": 300, "reference": "initial"},
                {"id": "learned_lt_best_constant_100", "s0": 100,
                 "reference": "best_constant"},
                {"id": "learned_lt_best_constant_300", "s0": 300,
                 "reference": "best_constant"}],
            "intersection_union": [{"id": "learned_lt_every_constant_100", "s0": 100}],
            "descriptive": [{"id": "stiffness_rises_100", "s0": 100,
                             "quantity": "mean_stiffness", "direction": "greater"}]}}


def _study(tmp_path, sweep_totals, finals, fail=None):
    """A study directory with planted sweep (s -> per-bed totals over beds 0..5) and
    final per-eval-bed totals per (s0, seed)."""
    beds = []
    for i in range(6):
        p = tmp_path / f"bed_{i}.npz"
        p.write_bytes(bytes([i]))
        beds.append(str(p))
    study = DiggingStudy(_registration(), "sha", tmp_path / "study", {"n_updates": 1},
                         {"beds": beds}, say=lambda m: None)
    out = study.out
    for s, tot in sweep_totals.items():
        p = out / "sweep" / f"s_{s:g}.json"
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(json.dumps({"s": s, "total": tot, "registration": "sha"}))
    for (s0, seed), fin in finals.items():
        fin = list(fin)
        if fail and (s0, seed) == fail:
            fin[:3] = [float("nan")] * 3
        ini = [sweep_totals[s0][b] for b in EVAL]
        row = lambda per_bed, stiff: {"per_bed": per_bed, "payload": 1.0,  # noqa: E731
                                      "mean_stiffness": stiff, "components": {"force": 0.1}}
        rd = study.run_dir(s0, seed)
        rd.mkdir(parents=True)
        (rd / "summary.json").write_text(json.dumps({
            "eval_beds": EVAL, "initial": row(ini, s0), "final": row(fin, s0 + 1 + seed)}))
    return study


def _planted():
    # constants: 300 is best on the selection bed (1) and on the evaluation beds
    sweep = {100: [5.0] * 6, 200: [3.0] * 6, 300: [2.0, 2.0, 2.0, 2.1, 1.9, 2.0]}
    finals = {}
    for seed in SEEDS:
        for s0 in (100, 300):
            finals[s0, seed] = [1.5 - 0.01 * seed + 0.02 * b for b in range(len(EVAL))]
    return sweep, finals


def test_planted_improvement_is_yes_and_the_binding_constant_is_the_closest(tmp_path):
    s = study_report(_study(tmp_path, *_planted()))
    assert s["best_constant"]["s"] == 300.0 and s["best_constant"]["chosen_on"] == \
        "selection beds"
    t = s["tests"]
    for k in ("final_lt_initial_100", "final_lt_initial_300", "learned_lt_best_constant_100",
              "learned_lt_best_constant_300"):
        assert t[k]["p"] == pytest.approx(1 / 256)           # all 8 seeds better
        assert t[k]["p_holm"] == pytest.approx(4 / 256)
        assert t[k]["verdict"] == "yes" and t[k]["ci_excludes_zero"]
    iut = t["learned_lt_every_constant_100"]
    assert iut["p"] == pytest.approx(1 / 256) and iut["verdict"] == "yes"
    # every component p ties at 1/256: binding is the smallest margin, the constant 300
    assert iut["binding_constant"] == 300.0
    assert iut["verdict_gated"] == "yes"
    d = s["descriptive"]["stiffness_rises_100"]
    assert d["holds_on_mean"] and d["p_unadjusted"] == pytest.approx(1 / 256)
    assert s["complete"] is True


def test_a_seed_with_too_many_failed_beds_makes_its_claim_undecided_only(tmp_path):
    sweep, finals = _planted()
    s = study_report(_study(tmp_path, sweep, finals, fail=(100, 3)))
    t = s["tests"]
    assert t["final_lt_initial_100"]["verdict"] == "undecided"
    assert t["final_lt_initial_100"]["n_failed_beds"][3] == 3
    assert t["learned_lt_best_constant_100"]["verdict"] == "undecided"   # same runs
    # the s0 = 300 claims are still Holm-adjusted over the family of 4, the two failed
    # ones entering at p = 1: sorted (q, q, 1, 1) -> 4q, max(4q, 3q) = 4q
    for k in ("final_lt_initial_300", "learned_lt_best_constant_300"):
        assert t[k]["p_holm"] == pytest.approx(4 / 256)
        assert t[k]["verdict"] == "yes"


def test_interim_reports_say_pending(tmp_path):
    sweep, finals = _planted()
    finals = {k: v for k, v in finals.items() if k[1] < 5}             # 5 of 8 seeds
    s = study_report(_study(tmp_path, sweep, finals))
    assert {v["verdict"] for v in s["tests"].values()} == {"pending"}
    assert s["tests"]["final_lt_initial_100"]["provisional"] in ("no", "undecided")
    assert s["complete"] is False


def test_attribution_labels():
    # only the stiffness matters: learning it alone gives the whole change
    tot = {"initial": [3.0, 3.0], "final": [2.0, 2.0], "trajectory_reset": [2.0, 2.0],
           "stiffness_reset": [3.0, 3.0]}
    a = attribution_change(tot)
    assert a["only_stiffness"] == -1.0 and a["only_trajectory"] == 0.0
    assert a["shapley_stiffness"] == -1.0 and a["shapley_trajectory"] == 0.0
    assert a["interaction"] == 0.0 and a["share_stiffness"] == 1.0
    # both needed together: all of it is interaction, split equally by Shapley
    tot = {"initial": [3.0], "final": [1.0], "trajectory_reset": [3.0],
           "stiffness_reset": [3.0]}
    a = attribution_change(tot)
    assert a["interaction"] == -2.0
    assert a["shapley_stiffness"] == a["shapley_trajectory"] == -1.0
    assert np.isclose(a["shapley_stiffness"] + a["shapley_trajectory"], a["total"])


def test_changed_inputs_are_refused(tmp_path):
    sweep, finals = _planted()
    study = _study(tmp_path, sweep, finals)
    from dsrl_drake.core.config import ConfigError

    (tmp_path / "bed_0.npz").write_bytes(b"changed")
    with pytest.raises(ConfigError, match="inputs changed"):
        DiggingStudy(_registration(), "sha", study.out, {"n_updates": 1},
                     {"beds": [str(tmp_path / f"bed_{i}.npz") for i in range(6)]})
    with pytest.raises(ConfigError, match="use a new --out"):
        DiggingStudy(_registration(), "other", study.out, {"n_updates": 1},
                     {"beds": [str(tmp_path / f"bed_{i}.npz") for i in range(6)]})


def test_stiffness_profile_of_a_planted_scoop():
    """A blade point that goes down through a flat surface and back up; the learned
    stiffness 300 N/m below the surface, 50 N/m above it; initial 100 N/m throughout.
    Bed 9's surface is 5 cm lower than bed 7's; a third bed's final rollout failed."""
    from dsrl_drake.runs.digging_study import profile_summary, stiffness_profile

    n, dt = 100, 0.01
    goal = np.array([0.5, 0.2, 0.0])
    s = np.linspace(0, 1, n + 1)
    x2 = 0.2 - 0.2 * np.sin(np.pi * s)            # world height: 0.2 -> 0.0 -> 0.2
    x1 = 0.2 + 0.6 * s
    x = np.stack([x1, x2, np.zeros(n + 1)], axis=-1) - goal
    x = np.broadcast_to(x, (2, 3, n + 1, 3)).copy()
    x[1, 2] = np.nan                               # bed 11: the final rollout failed
    flat = {h: {"edges": np.array([0.0, 0.5, 1.0]), "heights": np.array([h, h]),
                "floor_z": 0.0} for h in (0.1, 0.05)}
    surfaces = {7: flat[0.1], 9: flat[0.05], 11: flat[0.1]}
    inside7, inside9 = x2[:n] < 0.1, x2[:n] < 0.05
    K = np.empty((2, 3, n))
    K[0] = 100.0
    K[1, 0] = np.where(inside7, 300.0, 50.0)
    K[1, 1] = np.where(inside9, 300.0, 50.0)
    K[1, 2] = np.nan
    prof = stiffness_profile(x, K, surfaces, [7, 9, 11], goal=goal, dt=dt, s0=100, seed=3,
                             blade=np.zeros((1, 2)))
    assert prof["beds"] == [7, 9, 11] and prof["seed"] == 3
    fin = prof["final"]
    assert fin["phases"]["in_gravel"][:2] == [300.0, 300.0]
    assert fin["phases"]["approach"][:2] == [50.0, 50.0]
    assert fin["phases"]["after"][:2] == [50.0, 50.0]
    assert np.isnan(fin["phases"]["in_gravel"][2]) and fin["n_failed"] == 1
    first7, first9 = int(np.argmax(inside7)), int(np.argmax(inside9))
    assert first9 > first7                          # the lower surface is met later
    assert fin["entry_s"] == [first7 * dt, first9 * dt, None]
    ini = prof["initial"]
    assert ini["fraction_in"] == pytest.approx([inside7.mean(), inside9.mean(),
                                                inside7.mean()])
    # deepest: surface minus the lowest height (0 at mid-scoop)
    assert ini["max_depth"] == pytest.approx([0.1, 0.05, 0.1], abs=1e-3)
    # curves over the beds: the failed final rollout is left out, not counted "out"
    mid = n // 2 // 10
    assert ini["curves"]["in_gravel"][mid] == 1.0 and fin["curves"]["in_gravel"][mid] == 1.0
    assert len(prof["t"]) == 10 and prof["t"][0] == pytest.approx(0.045)
    summ = profile_summary([prof, prof], n_boot=200, level=0.95, seed=0)
    # paired per bed: beds 7 and 9 (bed 11 has no final), +200 in the gravel
    assert summ["phases"]["in_gravel"]["per_seed_change"] == [200.0, 200.0]
    assert summ["phases"]["approach"]["per_seed_change"] == [-50.0, -50.0]
    assert summ["in_minus_approach_change"]["mean"] == 250.0
    with pytest.raises(ValueError, match="disagree"):
        stiffness_profile(x, K[:, :1], {7: flat[0.1]}, [7], goal=goal, dt=dt, s0=100,
                          seed=0, blade=np.zeros((1, 2)))
    # the README row of it
    from dsrl_drake.runs.digging_claims import claims_markdown

    md = claims_markdown({"n_registered_seeds": 8, "stiffness_profile": {"100": summ}})
    row = md.splitlines()[-1]
    assert row.startswith("| exploratory: stiffness along the scoop from s0 = 100 N/m")
    assert "| 2 of 8 |" in row and "in the gravel 100 -> 300 (change 200 [200, 200])" in row


def test_one_study_process_per_directory(tmp_path):
    from dsrl_drake.runs.rundir import RunDir, RunLockedError

    sweep, finals = _planted()
    study = _study(tmp_path, sweep, finals)
    with RunDir(study.out).lock(), pytest.raises(RunLockedError, match="in use"):
        study.run(("report",))
    assert not (study.out / "summary.json").exists()
    assert study.run(("report",))["sweep"]          # unlocked again: it runs
    assert not (study.out / "lock.json").exists()


def test_claims_table_of_a_planted_study(tmp_path):
    """The README table says what the statistics say: rows per registered test, seeds,
    the Holm-adjusted p and the verdict; an interim study says pending."""
    from dsrl_drake.runs.digging_claims import claims_markdown

    sweep, finals = _planted()
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    md = claims_markdown(study_report(_study(tmp_path / "a", sweep, finals)))
    lines = md.splitlines()
    row = next(r for r in lines if r.startswith("| from s0 = 100 N/m the final policy"))
    cells = [c.strip() for c in row.split("|")[1:-1]]
    # 1/256 = 0.00390625 -> "0.00391"; Holm over 4 claims: 4/256 = 0.015625 -> "0.0156"
    assert cells[1] == "8 of 8" and cells[3] == "p = 0.00391, Holm 0.0156" and \
        cells[4] == "yes"
    assert lines[0].startswith("| Rey Sec. 6 claim | seeds | our numbers: mean [95 % CI]")
    iut = next(r for r in lines if "beats every constant" in r and "100 N/m" in r)
    assert "binding constant s = 300 N/m" in iut and iut.endswith("| yes |")
    assert any(r.startswith("| Fig. 17: the constant-stiffness sweep") and
               "s = 300 N/m" in r for r in lines)
    assert any(r.startswith("| Fig. 17: the sweep, mean over all beds") and
               "100: 5, 200: 3, 300: 2" in r for r in lines)
    interim = {k: v for k, v in finals.items() if k[1] < 5}
    md = claims_markdown(study_report(_study(tmp_path / "b", sweep, interim)))
    row = next(r for r in md.splitlines() if r.startswith("| from s0 = 100 N/m the final"))
    assert "| 5 of 8 |" in row and "| pending (CI alone: " in row
    assert "(Holm when every claim has all its seeds)" in row
    one = {k: v for k, v in finals.items() if k[1] == 0}               # 1 seed: no CI
    (tmp_path / "c").mkdir()
    md = claims_markdown(study_report(_study(tmp_path / "c", sweep, one)))
    row = next(r for r in md.splitlines() if r.startswith("| from s0 = 100 N/m the final"))
    assert "| 1 of 8 |" in row and "[" not in row and row.endswith("| pending |")


def test_readme_shows_the_committed_study():
    """The README's digging block is the committed summary, rendered."""
    from pathlib import Path

    from dsrl_drake.runs.digging_claims import claims_markdown, readme_block

    root = Path(__file__).resolve().parent.parent
    study = root / "results" / "fig16_17_digging"
    summary = json.loads((study / "summary.json").read_text())
    assert readme_block((root / "README.md").read_text()) == claims_markdown(summary), \
        "run `python experiments/fig16_17_digging.py --readme`"
    # and the summary is that of the committed runs (not a stale one)
    done: dict[str, list[int]] = {}
    for rd in sorted((study / "runs").glob("s0_*_seed*")):
        if (rd / "summary.json").is_file():
            s0, seed = rd.name[3:].split("_seed")
            done.setdefault(s0, []).append(int(seed))
    assert {k: sorted(v["seeds"]) for k, v in summary.get("learning", {}).items()} == \
        {k: sorted(v) for k, v in done.items()}, "summary.json is stale: rerun --readme"
    for s0, seeds in done.items():
        for seed in seeds:
            assert (study / "profile" / f"s0_{s0}_seed{seed}.json").is_file()
