"""The tutorials of ``examples/`` run, on quick settings, from an empty directory.

Each tutorial runs as a script in a subprocess (``DSRL_TUTORIAL_QUICK=1``,
``MPLBACKEND=Agg``, working directory a fresh ``tmp_path``), must exit 0, write the
files it says it writes (under ``runs/tutorials/<name>/`` of the working directory)
and print key numbers (``name = value`` lines) that make sense. Every
``examples/NN_*.py`` is run: a new tutorial needs an entry in ``CHECKS``.
"""

from __future__ import annotations

import json
import math
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"
TUTORIALS = sorted(p.name for p in EXAMPLES.glob("[0-9][0-9]_*.py"))
#: Generous: the quick settings take 5-10 s each on an idle 2-core machine.
TIMEOUT = 300
_NUMBER = re.compile(r"^(\w+) = ([-+0-9.eE]+|nan|inf)$", re.MULTILINE)


def run_tutorial(name: str, cwd: Path) -> tuple[dict[str, float], Path, str]:
    """Run ``examples/<name>`` quick in ``cwd``; its printed numbers, output folder, stdout."""
    env = dict(os.environ, DSRL_TUTORIAL_QUICK="1", MPLBACKEND="Agg")
    env.pop("DSRL_TUTORIAL_OUT", None)
    before = sorted(p.name for p in EXAMPLES.iterdir())
    proc = subprocess.run([sys.executable, str(EXAMPLES / name)], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=TIMEOUT)
    assert proc.returncode == 0, (f"{name} exited {proc.returncode}\n--- stdout\n"
                                  f"{proc.stdout[-4000:]}\n--- stderr\n{proc.stderr[-4000:]}")
    assert sorted(p.name for p in EXAMPLES.iterdir()) == before, "wrote into examples/"
    numbers = {k: float(v) for k, v in _NUMBER.findall(proc.stdout)}
    return numbers, cwd / "runs" / "tutorials" / Path(name).stem, proc.stdout


def _files(out: Path, *names: str) -> None:
    missing = [n for n in names if not (out / n).is_file() or (out / n).stat().st_size == 0]
    assert not missing, f"missing or empty in {out}: {missing}"


def check_01(n: dict, out: Path) -> None:
    from dsrl_drake import GmrPolicy
    from dsrl_drake.demos import load_demonstrations

    _files(out, "my_demos.csv", "my_demos.npz", "policy.npz", "policy.png")
    assert n["n_demos"] == 3
    assert n["final_distance_mm"] < 5.0          # the reference ends near the goal
    assert n["reload_difference"] == 0.0          # save/load is exact
    demos = load_demonstrations(out / "my_demos.csv", units="mm")
    assert demos.n_demos == 3 and demos.dim == 2
    policy = GmrPolicy.load(out / "policy.npz")
    assert policy.n_components == 4 and not policy.theta.any()


def check_02(n: dict, out: Path) -> None:
    _files(out, "diagram_rollouts.png")
    assert n["n_logged"] == n["n_steps"] + 1      # a logger samples t = 0 .. N dt
    assert n["numpy_difference"] < 1e-9          # the hand-built Diagram = the numpy loop
    assert n["stiffness_demonstrated"] == pytest.approx(20.0, abs=1e-9)
    assert n["stiffness_stiffer"] == pytest.approx(50.0, abs=1e-9)  # theta through the Context
    assert n["max_error_stiffer"] < 0.7 * n["max_error_demonstrated"]
    assert n["final_distance_mm"] < 5.0


def check_03(n: dict, out: Path) -> None:
    from dsrl_drake import GmrPolicy

    _files(out, "learning_curve.png", "policy_learned.npz")
    assert math.isfinite(n["initial_cost"]) and n["initial_cost"] > 100.0
    assert n["final_cost"] < 0.2 * n["initial_cost"]      # PI^BB learned
    assert n["via_distance_before_mm"] > 10.0
    assert n["via_distance_after_mm"] < n["via_distance_before_mm"] / 3
    assert np.abs(GmrPolicy.load(out / "policy_learned.npz").theta).max() > 0


def check_04(n: dict, out: Path) -> None:
    _files(out, "tracking.png")
    assert 0 < n["max_position_error_mm"] < 5.0         # tracks the GMR reference
    assert n["max_pitch_error_deg"] < 1.0
    assert n["final_goal_distance_mm"] < 10.0


def check_05(n: dict, out: Path) -> None:
    from dsrl_drake.viz import static_html_summary

    _files(out, "digging_episode.html", "digging_episode.json")
    assert n["target_payload_N"] == pytest.approx(3.48, abs=0.01)
    assert 0.0 <= n["payload_N"] <= 2 * n["target_payload_N"]
    assert math.isfinite(n["total_cost"]) and n["total_cost"] > 0
    assert n["n_frames"] >= 30                            # 1 s at 32 fps
    page = static_html_summary((out / "digging_episode.html").read_text())
    assert page["has_animation"]
    assert {"/tutorial/reference", "/tutorial/measured"} <= set(page["objects"])
    summary = json.loads((out / "digging_episode.json").read_text())
    assert summary["payload_N"] == pytest.approx(n["payload_N"], rel=1e-5)
    assert summary["total"] == pytest.approx(n["total_cost"], rel=1e-5)
    # the shipped learned policy: its own episode on the same bed
    _files(out, "stiffness_field.png", "digging_episode_learned.html")
    learned_page = static_html_summary((out / "digging_episode_learned.html").read_text())
    assert learned_page["has_animation"] and learned_page["n_frames"] == page["n_frames"]
    assert math.isfinite(n["learned_total_cost"]) and n["learned_total_cost"] > 0
    assert n["learned_total_cost"] != pytest.approx(n["total_cost"], rel=1e-3)
    # its stiffness output, not the smoke policy's s0 = 250 N/m, nor the demonstrated 150
    assert 100.0 < n["learned_mean_stiffness"] < 400.0
    assert n["learned_mean_stiffness"] != pytest.approx(150.0, abs=1.0)


CHECKS = {
    "01_fit_your_demonstrations.py": check_01,
    "02_build_a_diagram.py": check_02,
    "03_learn_with_your_own_cost.py": check_03,
    "04_bring_your_own_robot.py": check_04,
    "05_digging_scene.py": check_05,
}


def test_every_tutorial_is_checked_and_listed():
    assert TUTORIALS == sorted(CHECKS), "examples/ and CHECKS disagree"
    readme = (EXAMPLES / "README.md").read_text()
    assert all(name in readme for name in TUTORIALS)


@pytest.mark.parametrize("name", TUTORIALS)
def test_tutorial_is_a_jupytext_percent_script(name):
    text = (EXAMPLES / name).read_text()
    assert "format_name: percent" in text.split("# ---", 2)[1]
    assert text.count("\n# %% [markdown]") >= 3
    assert re.search(r"^# %%$", text, re.MULTILINE)
    assert re.search(r"^QUICK = ", text, re.MULTILINE)


@pytest.mark.parametrize("name", TUTORIALS)
def test_tutorial_runs_quick(name, tmp_path):
    numbers, out, stdout = run_tutorial(name, tmp_path)
    assert numbers, f"{name} printed no key numbers:\n{stdout[-2000:]}"
    CHECKS[name](numbers, out)
