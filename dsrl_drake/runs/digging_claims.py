"""The digging study's claims as a README table, rendered from its ``summary.json``.

:func:`claims_markdown` turns the summary of :func:`dsrl_drake.runs.digging_study.
study_report` into the markdown block the README shows between ``<!-- digging:begin -->``
and ``<!-- digging:end -->`` (``python experiments/fig16_17_digging.py --readme`` prints
it; a test holds the README equal to the committed summary), so the numbers a reader
sees are the numbers of the committed results, with their verdicts, whatever they are.
"""

from __future__ import annotations

from typing import Any

from dsrl_drake.core.io import marked_span

__all__ = ["BEGIN", "END", "claims_markdown", "readme_block", "replace_block"]

BEGIN = "<!-- digging:begin -->"
END = "<!-- digging:end -->"

_CLAIMS = {
    "final_lt_initial": "from s0 = {s0} N/m the final policy costs less than the initial one",
    "learned_lt_best_constant": "the policy learned from s0 = {s0} N/m beats the best constant "
                                "stiffness (chosen on the selection beds)",
    "learned_lt_every_constant": "the policy learned from s0 = {s0} N/m beats every constant "
                                 "stiffness of the sweep",
}


def _g(v: Any, digits: int = 3) -> str:
    if v is None:
        return "—"
    v = float(v)
    return f"{v:.{digits}g}" if abs(v) < 1e4 else f"{v:.0f}"


def _ci(ci: Any, n: int = 2) -> str:
    """`` [lo, hi]``; nothing for a missing CI or one from fewer than 2 seeds (a
    bootstrap over one seed has zero width: no evidence)."""
    return "" if not ci or ci[0] is None or n < 2 else f" [{_g(ci[0])}, {_g(ci[1])}]"


def _mean(v: list) -> str:
    v = [x for x in v if x is not None]
    return _g(sum(v) / len(v)) if v else "—"


def _change(ph: dict, n: int) -> str:
    if all(c is None for c in ph["per_seed_change"]):
        return ""
    return f" (change {_mean(ph['per_seed_change'])}{_ci(ph['change_ci'], n)})"


def _claim_name(test_id: str) -> str:
    head, _, s0 = test_id.rpartition("_")
    return _CLAIMS.get(head, test_id).format(s0=s0)


def _n_seeds(summary: dict, test_id: str) -> int:
    d = (summary.get("learning") or {}).get(test_id.rpartition("_")[2])
    return 0 if d is None else int(d["n_seeds"])


def _seeds(summary: dict, test_id: str) -> str:
    n_reg = summary.get("n_registered_seeds")
    return f"{_n_seeds(summary, test_id)} of {'?' if n_reg is None else n_reg}"


def _verdict(t: dict, n_seeds: int, gated: bool = False) -> str:
    v = t.get("verdict_gated" if gated else "verdict", "pending")
    if v == "pending" and t.get("provisional") and n_seeds >= 2:
        return f"pending (CI alone: {t['provisional']})"
    if v == "undecided" and t.get("reason"):
        return f"undecided ({t['reason']})"
    return v


def claims_markdown(summary: dict[str, Any]) -> str:
    """The claims table (registered tests, then descriptive and exploratory rows).

    Parameters
    ----------
    summary : dict
        The study's ``summary.json``.

    Returns
    -------
    str
        Markdown, ending with a newline; numbers are total costs (Rey Eq. (35)) unless
        a row says otherwise; "final - X" is a seed's mean over the evaluation beds.
    """
    level = summary.get("ci_level", 0.95)
    rows = [f"| Rey Sec. 6 claim | seeds | our numbers: mean [{100 * level:g} % CI] | "
            f"p | verdict |", "|---|---|---|---|---|"]
    sweep = summary.get("sweep") or []
    best = summary.get("best_constant")
    if sweep and best:
        by_s = {r["s"]: r for r in sweep}
        b = by_s[best["s"]]
        rows.append(
            f"| Fig. 17: the constant-stiffness sweep has an interior optimum | — | best on the "
            f"selection beds s = {_g(best['s'])} N/m ({_g(best['mean_selection'])}); on the "
            f"evaluation beds {_g(b['mean_evaluation'])}{_ci(b.get('ci_evaluation'))}; all "
            f"beds {_g(b['mean_all'])}{_ci(b.get('ci_all'))} | — | "
            f"{'yes' if best['interior'] else 'no'} on the mean |")
        rows.append("| Fig. 17: the sweep, mean over all beds (s in N/m: total cost) | — | "
                    + ", ".join(f"{_g(r['s'])}: {_g(r['mean_all'])}" for r in sweep)
                    + " | — | — |")
    tests = summary.get("tests") or {}
    for tid, t in tests.items():
        if "components" in t:                                   # intersection-union
            nums = "—"
            n = _n_seeds(summary, tid)
            if t.get("binding_constant") is not None:
                comp = t["components"][f"{t['binding_constant']:g}"]
                nums = (f"binding constant s = {_g(t['binding_constant'])} N/m: final - "
                        f"constant {_g(comp['mean_difference'])}{_ci(comp['ci'], n)}")
            p = "—" if t.get("p") is None else f"p = {_g(t['p'])} (IUT, no adjustment)"
            rows.append(f"| {_claim_name(tid)} | {_seeds(summary, tid)} | {nums} | {p} | "
                        f"{_verdict(t, n, gated=True)} |")
            continue
        if not t.get("n_seeds"):
            rows.append(f"| {_claim_name(tid)} | {_seeds(summary, tid)} | — | — | pending |")
            continue
        ref = "initial" if t["reference"] == "initial" else \
            f"best constant ({_g((summary.get('best_constant') or {}).get('s'))} N/m)"
        n = int(t["n_seeds"])
        nums = f"final - {ref}: {_g(t['mean_difference'])}{_ci(t.get('ci'), n)}"
        p = f"p = {_g(t.get('p'))}"
        p += f", Holm {_g(t['p_holm'])}" if t.get("p_holm") is not None else \
            " (Holm when every claim has all its seeds)"
        rows.append(f"| {_claim_name(tid)} | {_seeds(summary, tid)} | {nums} | {p} | "
                    f"{_verdict(t, n)} |")
    for tid, d in (summary.get("descriptive") or {}).items():
        word = "rises" if d["direction"] == "greater" else "falls"
        s0 = tid.rpartition("_")[2]
        n = int(d["n_seeds"])
        rows.append(
            f"| descriptive, from s0 = {s0} N/m: {d['quantity']} {word} | "
            f"{n} of {summary.get('n_registered_seeds', '?')} | {_g(d['initial'])} -> "
            f"{_g(d['final'])}; change {_mean(d['per_seed_change'])}"
            f"{_ci(d.get('ci_change'), n)} | p = {_g(d.get('p_unadjusted'))} (not adjusted) | "
            f"{'yes' if d['holds_on_mean'] else 'no'} on the mean |")
    for s0, d in (summary.get("learning") or {}).items():
        a = d.get("attribution")
        if a:
            rows.append(
                f"| exploratory: share of the cost change due to the stiffness block "
                f"(from s0 = {s0} N/m, attribution beds) | {a['n_seeds']} of "
                f"{summary.get('n_registered_seeds', '?')} | total change "
                f"{_g(a['total'])} = stiffness {_g(a['shapley_stiffness'])} + trajectory "
                f"{_g(a['shapley_trajectory'])} (Shapley) | — | — |")
    for s0, d in (summary.get("stiffness_profile") or {}).items():
        ph, n = d["phases"], int(d["n_seeds"])
        parts = "; ".join(
            f"{name} {_g(ph[key]['initial'])} -> {_g(ph[key]['final'])}{_change(ph[key], n)}"
            for key, name in (("approach", "approach"), ("in_gravel", "in the gravel"),
                              ("after", "after")))
        fin = d["final"]
        rows.append(
            f"| exploratory: stiffness along the scoop from s0 = {s0} N/m (N/m; the blade in "
            f"the gravel from {_g(fin['entry_s'])} s to {_g(fin['exit_s'])} s) | "
            f"{d['n_seeds']} of {summary.get('n_registered_seeds', '?')} | {parts} | — | — |")
    return "\n".join(rows) + "\n"


def replace_block(text: str, block: str) -> str:
    """``text`` with the part between :data:`BEGIN` and :data:`END` replaced by ``block``
    (``ValueError`` if the markers are missing)."""
    i, j = _span(text)
    return text[:i] + BEGIN + "\n" + block + END + text[j:]


def readme_block(text: str) -> str:
    """The part of ``text`` between :data:`BEGIN` and :data:`END` (without the newline
    after :data:`BEGIN`)."""
    i, j = _span(text)
    return text[i + len(BEGIN):j - len(END)].lstrip("\r\n")


def _span(text: str) -> tuple[int, int]:
    span = marked_span(text, BEGIN, END)
    if span is None:
        raise ValueError(f"the README has no {BEGIN} ... {END} block")
    return span
