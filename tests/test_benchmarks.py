"""The benchmark harness: a --quick run of the cheap parts, the record layout, the README table.

The harness runs as the user runs it (``python -m benchmarks.run``, from the
repository) on tiny sizes; digging is left out (minutes). The README's Benchmarks block
must be the renderer's output of the committed ``results/benchmarks.json``.
"""

from __future__ import annotations

import copy
import importlib.util
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from benchmarks.harness import record, validate  # noqa: E402
from benchmarks.report import render  # noqa: E402

CHEAP = ("fig3", "authors", "gmr", "rollouts")
KEYS = {"fig3": {"fig3.wall_1proc", "fig3.wall_1proc_vs_numpy", "fig3.wall_parallel",
                 "fig3.floor_numpy_vs_c"},
        "authors": {"authors.nshape_per_run"}, "gmr": {"gmr.batch", "gmr.single"},
        "rollouts": {"rollouts.numpy_vs_drake"}}
HAVE_GMR = importlib.util.find_spec("gmr") is not None


def _run(out: Path, *args: str) -> subprocess.CompletedProcess:
    res = subprocess.run([sys.executable, "-m", "benchmarks.run", "--quick", "--out", str(out),
                          *args], cwd=ROOT, capture_output=True, text=True, timeout=900)
    assert res.returncode == 0, res.stderr[-3000:]
    return res


@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    out = tmp_path_factory.mktemp("bench") / "benchmarks.json"
    res = _run(out, "--only", ",".join(CHEAP))
    return out, json.loads(out.read_text()), res.stdout


def test_quick_run_writes_every_record_of_the_cheap_parts(quick):
    _, data, stdout = quick
    validate(data)
    by_part = {}
    for r in data["records"]:
        by_part.setdefault(r["part"], set()).add(r["key"])
    assert by_part == KEYS
    for r in data["records"]:
        assert r["quick"] is True
        assert r["command"] == f"python -m benchmarks.run --only {r['part']} --quick"
        m = r["machine"]
        assert m["cpu_count"] == (os.cpu_count() or 1)
        assert all(v >= 0 for v in m["loadavg_before"] + m["loadavg_after"])
        assert m["versions"]["numpy"] and m["versions"]["drake"]
        assert r["value"] is not None and r["value"] > 0, r["key"]
    # the printed table is the renderer's
    assert render(data) in stdout


def test_quick_fig3_floor_is_the_same_computation(quick):
    _, data, _ = quick
    rec = {r["key"]: r for r in data["records"]}
    one = rec["fig3.wall_1proc"]
    ext = one["extras"]
    assert ext["bit_identical_across_processes"] is True
    assert [c["cell"] for c in ext["cells_1proc"]] == [c["cell"] for c in ext["cells_2proc"]]
    fl = ext["floor"]
    # runs x updates x (10 + 1 noiseless) x steps, both update rules, both shapes
    assert fl["evaluations"] == 2 * 2 * 2 * 11 * (600 + 800)
    for errs in fl["check"].values():
        assert max(errs.values()) <= 1e-9
    if fl["c_s"] is None:  # no compiler: skipped with the reason in the note
        assert "C floor skipped" in one["note"] and one["ratio"] is None
    else:
        assert one["ratio"] == pytest.approx(one["value"] / fl["c_s"])
        assert rec["fig3.wall_parallel"]["reference"]["value"] == pytest.approx(fl["c_s"] / 2)
    auth = rec["authors.nshape_per_run"]
    assert auth["reference"] == {"name": auth["reference"]["name"], "value": 31.9, "unit": "s",
                                 "source": "quoted"}
    assert "Octave 7.3" in auth["reference"]["name"]


def test_quick_gmr_compares_with_the_peer_when_installed(quick):
    _, data, _ = quick
    for key in ("gmr.batch", "gmr.single"):
        r = next(r for r in data["records"] if r["key"] == key)
        assert r["ratio_of"] == "reference/value"
        if HAVE_GMR:
            assert r["reference"]["value"] > 0 and r["ratio"] > 0
        else:  # the bench extra is missing: measured alone, said so
            assert r["ratio"] is None and "not installed" in r["note"]
    batch = next(r for r in data["records"] if r["key"] == "gmr.batch")
    if HAVE_GMR:
        assert batch["extras"]["max_abs_diff"] <= 1e-9


def test_a_part_run_alone_replaces_only_its_records(quick, tmp_path):
    src, data, _ = quick
    out = tmp_path / "b.json"
    out.write_text(src.read_text())
    _run(out, "--only", "authors")
    new = json.loads(out.read_text())
    validate(new)
    old = {r["key"]: r for r in data["records"]}
    got = {r["key"]: r for r in new["records"]}
    assert got.keys() == old.keys()
    assert got["authors.nshape_per_run"]["date"] >= old["authors.nshape_per_run"]["date"]
    for k in got.keys() - {"authors.nshape_per_run"}:
        assert got[k] == old[k]


def test_validate_names_what_is_wrong(quick):
    _, data, _ = quick
    bad = copy.deepcopy(data)
    bad["records"][0]["ratio"] *= 2
    with pytest.raises(ValueError, match="ratio"):
        validate(bad)
    bad = copy.deepcopy(data)
    del bad["records"][1]["machine"]["loadavg_after"]
    with pytest.raises(ValueError, match="machine"):
        validate(bad)
    bad = copy.deepcopy(data)
    bad["records"].append(copy.deepcopy(bad["records"][0]))
    with pytest.raises(ValueError, match="duplicate"):
        validate(bad)
    r = record("x.y", "x", 2.0, "s", reference={"name": "r", "value": 4.0, "unit": "s",
                                                "source": "measured"},
               ratio_of="reference/value")
    assert r["ratio"] == 2.0
    assert record("x.z", "x", None, "s", reference={"name": "r", "value": 4.0, "unit": "s",
                                                    "source": "quoted"})["ratio"] is None


def test_readme_shows_the_committed_benchmarks():
    """README's Benchmarks block is the renderer's output of the committed full run."""
    from benchmarks.report import readme_block

    data = json.loads((ROOT / "results" / "benchmarks.json").read_text())
    validate(data)
    assert not [r["key"] for r in data["records"] if r["quick"]]       # full sizes only
    parts = {r["part"] for r in data["records"]}
    assert {"fig3", "authors", "gmr", "rollouts", "digging"} <= parts
    block = readme_block((ROOT / "README.md").read_text())
    assert block is not None, "README has no <!-- bench:start --> ... <!-- bench:end --> block"
    assert block == render(data), "README benchmark block: paste python -m benchmarks.report"


def test_digging_step_equivalence_smoke(tmp_path):
    """The step-size equivalence study runs on the smoke scene: beds re-settled per step,
    the TOST of the stored per-bed pairs, the larger step faster per episode."""
    import numpy as np

    from benchmarks import digging_step

    res = digging_step.main(["--smoke", "--workers", "1", "--stiffness", "250",
                             "--out", str(tmp_path / "step.json")])
    assert json.loads((tmp_path / "step.json").read_text())["margins"] == \
        {"payload": 0.3, "total": 0.15}
    ref, cand = res["runs"]
    assert (ref["dt"], cand["dt"]) == (0.005, 0.01) and ref["beds"] != cand["beds"]
    t = res["tests"]["10ms"]["250"]
    for q in ("payload", "total"):
        d = np.subtract(cand["s"]["250"][q], ref["s"]["250"][q])
        assert t[q]["mean"] == pytest.approx(d.mean(), abs=1e-12)
        assert t[q]["margin"] == digging_step.MARGINS[q]
    assert t["rtf_ratio"] > 1.2                   # half the steps per episode
