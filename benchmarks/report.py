"""The README's Benchmarks table, rendered from ``results/benchmarks.json``.

The block between ``<!-- bench:start -->`` and ``<!-- bench:end -->`` in README.md
is exactly :func:`render` of the committed results file
(``tests/test_benchmarks.py`` checks it). Print it, or check the README:

    python -m benchmarks.report [--json results/benchmarks.json] [--check README.md]
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

if __package__ in (None, ""):  # run as a script: the repository on sys.path
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.harness import ROOT, validate  # noqa: E402
from dsrl_drake.core.io import marked_span  # noqa: E402

__all__ = ["END", "PART_ORDER", "START", "readme_block", "render"]

START = "<!-- bench:start -->"
END = "<!-- bench:end -->"
#: The order of the parts in the table.
PART_ORDER = ("fig3", "authors", "gmr", "rollouts", "digging", "learning")


def fmt(v: float | None) -> str:
    """Three significant digits, no exponent for everyday sizes; '-' for None."""
    if v is None:
        return "-"
    a = abs(v)
    if a >= 1e6 or (0 < a < 1e-3):
        return f"{v:.3g}"
    if a >= 100:
        return f"{v:.0f}"
    if a >= 10:
        return f"{v:.1f}"
    if a >= 1:
        return f"{v:.2f}"
    return f"{v:.3g}"


def _qty(v: float | None, unit: str) -> str:
    if v is None:
        return "-"
    if unit == "x real time":
        return f"{fmt(v)}x real time"
    return f"{fmt(v)} {unit}"


def _before(b: Mapping | None, unit: str) -> str:
    if not b:
        return ""
    parts = []
    if b.get("value") is not None:
        parts.append(_qty(b["value"], unit))
    if b.get("ratio") is not None:
        parts.append(f"{fmt(b['ratio'])}x" if not parts else f"({fmt(b['ratio'])}x)")
    return " ".join(parts)


def _load(m: Mapping) -> str:
    return f"{m['loadavg_before'][0]:.2f} -> {m['loadavg_after'][0]:.2f}"


def _cell(s: str) -> str:
    return s.replace("|", "\\|").replace("\n", " ")


def _ordered(records: Sequence[Mapping]) -> list[Mapping]:
    rank = {p: i for i, p in enumerate(PART_ORDER)}
    order = sorted(range(len(records)),
                   key=lambda i: (rank.get(records[i]["part"], len(rank)), i))
    return [records[i] for i in order]


def render(data: Mapping[str, Any]) -> str:
    """The README block (markers included) of a results file."""
    validate(data)
    recs = _ordered(list(data["records"]))
    lines = [START]
    if not recs:
        lines += ["No benchmark results yet: run `make bench`.", END]
        return "\n".join(lines)
    m = recs[0]["machine"]
    v = m["versions"]
    dates = sorted(r["date"][:10] for r in recs)
    when = dates[0] if dates[0] == dates[-1] else f"{dates[0]} to {dates[-1]}"
    quick = any(r["quick"] for r in recs)
    lines.append(
        f"`make bench` ({'--quick, tiny sizes: not comparable; ' if quick else ''}"
        f"`results/benchmarks.json`), {when}, {m['cpu_model']} ({m['cpu_count']} cores), "
        f"Python {v.get('python')}, numpy {v.get('numpy')}, drake {v.get('drake')}, "
        f"commit {v.get('commit')}{' + local changes' if v.get('tree_modified') else ''}. "
        "Ratios are against references measured in the same run, except those marked "
        "quoted (a real-time factor is against real time); load = 1-min load average "
        "before -> after the part.")
    lines.append("")
    lines.append("| benchmark | ours | reference | ratio | aim | before | load |")
    lines.append("|---|---|---|---|---|---|---|")
    for r in recs:
        ref = r["reference"]
        if ref["source"] == "defined":
            ref_text = ref["name"]
        else:
            src = " (quoted)" if ref["source"] == "quoted" else ""
            ref_text = f"{ref['name']}{src}: {_qty(ref['value'], ref['unit'])}"
        ratio = "-" if r["ratio"] is None else f"{fmt(r['ratio'])} ({r['ratio_label']})"
        aim = (r.get("aim") or {}).get("text", "")
        row = [r["name"] + (" [quick]" if r["quick"] else ""), _qty(r["value"], r["unit"]),
               ref_text, ratio, aim,
               _before(r.get("before"), r["unit"]), _load(r["machine"])]
        lines.append("| " + " | ".join(_cell(c) for c in row) + " |")
    lines.append(END)
    return "\n".join(lines)


def readme_block(text: str) -> str | None:
    """The block of ``text`` from START to END (markers included), or None."""
    span = marked_span(text, START, END)
    return None if span is None else text[span[0]:span[1]]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", default=str(ROOT / "results" / "benchmarks.json"))
    ap.add_argument("--check", default=None, metavar="README",
                    help="exit 1 unless this file's block equals the rendered one")
    args = ap.parse_args(argv)
    block = render(json.loads(Path(args.json).read_text()))
    if args.check:
        have = readme_block(Path(args.check).read_text())
        if have != block:
            print(f"{args.check}: the benchmark block differs from {args.json}; paste:",
                  file=sys.stderr)
            print(block)
            return 1
        return 0
    print(block)
    return 0


if __name__ == "__main__":
    sys.exit(main())
