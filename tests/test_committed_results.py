"""The README's results rows (Rey Figs 2-14, Buchli) quote the committed summaries.

Every number a row of the README table ``| claim (Rey) | our numbers | reproduces? |``
quotes is looked up in ``results/<script stem>/summary.json`` (the script's default
settings, see ``CHECKS``), formatted at the precision the README prints it, and the
snippet must appear verbatim in that row: README and results cannot drift apart.

A check is ``(row, stem, snippet, values)``: ``row`` a text that occurs in exactly one
row of the table (its claim cell), ``stem`` the results directory, ``snippet`` the
README text with ``{}`` for each number, ``values`` one ``(key path, format spec)`` per
``{}``. A key path is dot-separated: mapping keys (a key may itself contain a dot),
list indices (``-1`` = last) and reducers ``@name`` applied to the value reached so far
(:data:`REDUCERS`).
"""

from __future__ import annotations

import json
import math
import re
from pathlib import Path
from typing import Any

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
RESULTS = ROOT / "results"
HEADER = "| claim (Rey) | our numbers | reproduces? |"

#: ``@name`` steps of a key path.
REDUCERS = {
    "min": min,
    "max": max,
    "len": len,
    "mean": lambda v: sum(v) / len(v),
    "n_true": lambda v: sum(bool(x) for x in v),
    "n_false": lambda v: sum(not x for x in v),
    "mm": lambda v: 1000.0 * v,
    # per-run rise of a maximum above the initial value, in %: needs the mapping
    # ``{"initial": {"per_run"}, "max": {"per_run"}}`` of a two-phase statistic
    "rise_pct": lambda d: [100.0 * (m / i - 1.0) for m, i in
                           zip(d["max"]["per_run"], d["initial"]["per_run"], strict=True)],
}

#: (row, results stem, README snippet, [(JSON key path, format spec), ...]).
CHECKS: list[tuple[str, str, str, list[tuple[str, str]]]] = [
    # Rey Fig. 2: experiments/fig2_viapoints.py
    ("(Fig. 2)", "fig2_viapoints", "N: via {} → {} (update 10) → {}",
     [("nshape.via.initial", ".0f"), ("nshape.via.update_10_median", ".0f"),
      ("nshape.via.final_median", ".0f")]),
    ("(Fig. 2)", "fig2_viapoints", "P: {} → {} → {}",
     [("pshape.via.initial", ".0f"), ("pshape.via.update_10_median", ".1f"),
      ("pshape.via.final_median", ".2f")]),
    ("(Fig. 2)", "fig2_viapoints", "(median of {} runs)", [("nshape.n_runs", "d")]),
    ("(Fig. 2)", "fig2_viapoints", "(median of {} runs)", [("pshape.n_runs", "d")]),
    # Rey Fig. 3: experiments/fig3_pi2_vs_pibb.py
    ("(Fig. 3,", "fig3_pi2_vs_pibb", "(Fig. 3, {} runs)",
     [("range.nshape.pibb.values.@len", "d")]),
    ("(Fig. 3,", "fig3_pi2_vs_pibb", "N {} vs {}, P {} vs {} (range rule)",
     [("range.nshape.pibb.median", ".0f"), ("range.nshape.pi2.median", ".0f"),
      ("range.pshape.pibb.median", ".1f"), ("range.pshape.pi2.median", ".1f")]),
    ("(Fig. 3,", "fig3_pi2_vs_pibb", "N {} vs {}, P {} vs {} (median rule)",
     [("median.nshape.pibb.median", ".0f"), ("median.nshape.pi2.median", ".0f"),
      ("median.pshape.pibb.median", ".1f"), ("median.pshape.pi2.median", ".1f")]),
    # Rey Fig. 4: experiments/fig4_two_starts.py
    ("(Fig. 4)", "fig4_two_starts", "distance {} → {} mm",
     [("initial.asymmetry_mm", ".2f"), ("claims.median_final_asymmetry_mm", ".1f")]),
    # Rey Fig. 5: experiments/fig5_noise_maps.py
    ("(Fig. 5)", "fig5_noise_maps", "tuned {}-{} (floor {} mm)",
     [("tuned.along_trajectory_min", ".2f"), ("tuned.along_trajectory_max", ".2f"),
      ("floor_mm", ".0f")]),
    ("(Fig. 5)", "fig5_noise_maps", "uniform {}-{}, corr. with distance {}",
     [("uniform.along_trajectory_min", ".1f"), ("uniform.along_trajectory_max", ".1f"),
      ("uniform.grid_corr_norm_vs_distance", ".2f")]),
    # Rey Fig. 8: experiments/fig6_8_constrained_reaching.py (the median curves of Fig. 8)
    ("(Fig. 8,", "fig6_8_constrained_reaching", "(Fig. 8, {} runs)", [("runs", "d")]),
    ("(Fig. 8,", "fig6_8_constrained_reaching", "median total {} → {} (stable) vs {} "
     "(unconstrained)",
     [("claims.median_total_curve_stable.0", ".2f"),
      ("claims.median_total_curve_stable.-1", ".3f"),
      ("claims.median_total_curve_unconstrained.-1", ".3f")]),
    # Rey Fig. 11: experiments/fig9_11_divergent_field.py
    ("(Fig. 11)", "fig9_11_divergent_field", "stiffness {} → {}, via {} → {} ({} runs, {})",
     [("claims.stiffness_cost_initial", ".2f"), ("claims.stiffness_cost_final_mean", ".2f"),
      ("claims.via_cost_initial", ".2f"), ("claims.via_cost_final_mean", ".2f"),
      ("n_runs", "d"), ("claims.stiffness_cost_runs_lower", "s")]),
    ("(Fig. 11)", "fig9_11_divergent_field", "({} runs, {})",
     [("n_runs", "d"), ("claims.via_cost_runs_lower", "s")]),
    # Rey Fig. 13, 14b: experiments/fig12_14_random_disturbance.py
    ("(Fig. 13)", "fig12_14_random_disturbance", "x2 inside {} → {} N/m ({}), outside {} → {}",
     [("claims.x2_stiffness_inside_half_plane_initial", ".0f"),
      ("claims.x2_stiffness_inside_half_plane_final_mean", ".1f"),
      ("claims.x2_runs_rose_inside", "s"),
      ("claims.x2_stiffness_outside_half_plane_initial", ".0f"),
      ("claims.x2_stiffness_outside_half_plane_final_mean", ".1f")]),
    ("(Fig. 14b)", "fig12_14_random_disturbance", "median {} vs {}, p = {}",
     [("claims.final_cost_diagonal_median", ".2f"),
      ("claims.final_cost_isotropic_median", ".2f"),
      ("claims.mann_whitney_p_diagonal_lower", ".2f")]),
]

# Buchli rows (Drake rollouts): experiments/buchli_*.py; the switch with --runs 6 and the
# door with --runs 3 (the scripts' default is 1 run), the via-point ones at their default 3.
CHECKS += [
    ("via task learned", "buchli_viapoint_jointspace",
     "Phantom: via {} → {}, late gains {} → {} (min {})",
     [("costs.via.0.mean", ".0f"), ("costs.via.100.mean", ".1f"),
      ("gains_after_1.6s.0.@mean", ".0f"), ("gains_after_1.6s.100.@mean", ".1f"),
      ("gains_after_1.6s.k_min.@min", ".0f")]),
    ("via task learned", "buchli_viapoint_taskspace", "iiwa: flange miss {} m → {} mm ({} runs",
     [("via_distance.0.mean.0", ".3f"), ("via_distance.100.mean.0.@mm", ".1f"),
      ("n_runs", "d")]),
    ("via task learned", "buchli_viapoint_jointspace", "({} runs", [("n_runs", "d")]),
    # per-run peaks: of the gain sum before the last via time (two_phase_report)
    ("gains first rise, then fall", "buchli_viapoint_taskspace", "per-run peaks +{}-{} %",
     [("two_phases.gain_sum_before_via.@rise_pct.@min", ".0f"),
      ("two_phases.gain_sum_before_via.@rise_pct.@max", ".0f")]),
    ("gains first rise, then fall", "buchli_viapoint_jointspace", "Phantom +{}-{} %",
     [("two_phases.gain_sum_before_via.@rise_pct.@min", ".1f"),
      ("two_phases.gain_sum_before_via.@rise_pct.@max", ".1f")]),
    ("switch flips only after learning", "buchli_switch",
     "not flipped at initial gains {}/{}; flipped after learning {}/{}; gain cost {} → {} → {}",
     [("flipped_at_initial_gains.@n_false", "d"), ("flipped_at_initial_gains.@len", "d"),
      ("flipped_after_learning.@n_true", "d"), ("flipped_after_learning.@len", "d"),
      ("gain_sum.initial.mean", ".0f"), ("gain_sum.max.mean", ".2f"),
      ("gain_sum.final.mean", ".2f")]),
    ("switch flips only after learning", "buchli_switch", "| yes ({}/{}) |",
     [("flipped_after_learning.@n_true", "d"), ("flipped_after_learning.@len", "d")]),
    ("door opens only after learning", "buchli_door",
     "door {} → {}-{} rad (psi_max {}) {}/{}; final gain sum {}-{} x initial",
     [("psi_N.0.mean", ".3f"), ("psi_N.100.per_run.@min", ".2f"),
      ("psi_N.100.per_run.@max", ".2f"), ("config.task.terms.1.psi_max", ".1f"),
      ("opened_fully_after_learning.@n_true", "d"), ("opened_fully_after_learning.@len", "d"),
      ("gain_sum.final_over_initial.@min", ".2f"),
      ("gain_sum.final_over_initial.@max", ".2f")]),
]

STEMS = sorted({stem for _, stem, _, _ in CHECKS})


def results_rows() -> list[str]:
    """The rows of the README's results table (Rey Figs 2-14, Buchli)."""
    lines = README.read_text(encoding="utf-8").splitlines()
    start = lines.index(HEADER)
    rows = []
    for line in lines[start + 2:]:
        if not line.startswith("|"):
            break
        rows.append(line)
    return rows


def lookup(data: Any, path: str) -> Any:
    """The value at a dot-separated key path (keys, list indices, ``@reducers``)."""
    value = data
    steps = path.split(".")
    while steps:
        step = steps.pop(0)
        if step.startswith("@"):
            value = REDUCERS[step[1:]](value)
        elif isinstance(value, list):
            value = value[int(step)]
        else:
            while step not in value and steps:  # a key with a dot ("gains_after_1.6s")
                step += "." + steps.pop(0)
            value = value[step]
    return value


def load_summary(stem: str) -> dict:
    return json.loads((RESULTS / stem / "summary.json").read_text(encoding="utf-8"))


def test_results_table_exists():
    assert len(results_rows()) >= 8


@pytest.mark.parametrize("stem", STEMS)
def test_summary_committed_and_parses(stem):
    path = RESULTS / stem / "summary.json"
    assert path.is_file(), f"{path.relative_to(ROOT)} is not committed"
    data = load_summary(stem)
    assert isinstance(data, dict) and data


@pytest.mark.parametrize("stem", STEMS)
def test_results_directory_holds_small_files_only(stem):
    for f in (RESULTS / stem).rglob("*"):
        assert f.is_file(), f"{f.relative_to(ROOT)}: no run directories in results/"
        assert f.suffix in {".json", ".png", ".csv", ".md"}, f.relative_to(ROOT)
        assert f.stat().st_size < 400_000, f"{f.relative_to(ROOT)}: {f.stat().st_size} B"


@pytest.mark.parametrize(("row", "stem", "snippet", "values"), CHECKS,
                         ids=[f"{stem}:{snippet[:40]}" for _, stem, snippet, _ in CHECKS])
def test_readme_row_quotes_summary(row, stem, snippet, values):
    matches = [r for r in results_rows() if row in r.split("|")[1]]
    assert len(matches) == 1, f"{row!r} names {len(matches)} rows of the results table"
    data = load_summary(stem)
    numbers = []
    for path, spec in values:
        v = lookup(data, path)
        assert not (isinstance(v, float) and not math.isfinite(v)), (stem, path, v)
        numbers.append(format(v, spec))
    text = snippet.format(*numbers)
    assert text in matches[0], (f"README row {row!r} should read {text!r} "
                                f"(results/{stem}/summary.json)\n{matches[0]}")


def test_every_results_row_is_checked():
    """Each row from Fig. 2 to the Buchli rows has at least one check."""
    rows = [r for r in results_rows()
            if re.search(r"\(Fig\. (2|3|4|5|8|11|13|14b)\b", r.split("|")[1])
            or r.split("|")[1].strip().startswith("Buchli")]
    checked = {row for row, _, _, _ in CHECKS}
    for r in rows:
        assert any(c in r.split("|")[1] for c in checked), f"unchecked row: {r[:60]}"
