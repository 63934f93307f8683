"""dsrl_drake as an installed package: the package list, package data, a non-editable wheel.

The wheel test builds the wheel, installs it (``--no-deps``) into a fresh venv that
sees this environment's already-installed dependencies (a ``.pth`` line, so only our
wheel is new) and runs ``dsrl demo --no-digging`` and every tutorial of ``examples/``
from an empty folder: models,
diagrams, shipped configs and data must come from the installed package.
"""

from __future__ import annotations

import os
import subprocess
import sys
import sysconfig
import tomllib
import venv
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _pyproject() -> dict:
    return tomllib.loads((ROOT / "pyproject.toml").read_text())


def test_every_package_of_the_tree_is_listed_in_pyproject():
    listed = set(_pyproject()["tool"]["setuptools"]["packages"])
    tree = {".".join(p.parent.relative_to(ROOT).parts)
            for p in (ROOT / "dsrl_drake").rglob("__init__.py")}
    resources = {f"dsrl_drake.resources.{k}" for k in ("models", "diagrams", "experiments",
                                                       "data")}
    assert listed == tree | resources


def test_package_version_matches_pyproject():
    import dsrl_drake

    assert dsrl_drake.__version__ == _pyproject()["project"]["version"]


def test_resource_folders_map_the_top_level_folders():
    pkg_dir = _pyproject()["tool"]["setuptools"]["package-dir"]
    assert pkg_dir == {f"dsrl_drake.resources.{k}": k
                       for k in ("models", "diagrams", "experiments", "data")}
    from dsrl_drake.resources import config_path, resource_dir, resource_path

    assert resource_dir("models").resolve() == (ROOT / "models").resolve()
    assert resource_path("diagrams", "iiwa_shovel.dmd.yaml").is_file()
    assert config_path("fig2_nshape") == resource_dir("experiments") / "configs" / \
        "fig2_nshape.yaml"
    with pytest.raises(FileNotFoundError, match="shipped: .*fig2_nshape"):
        config_path("no_such_config")
    with pytest.raises(ValueError, match="unknown resource kind"):
        resource_dir("nope")


def test_package_data_patterns_cover_every_shipped_file():
    """Each file under a resource folder that the package reads matches a package-data glob."""
    data = _pyproject()["tool"]["setuptools"]["package-data"]
    missing = []
    for kind in ("models", "diagrams", "data"):
        globs = data[f"dsrl_drake.resources.{kind}"]
        for f in (ROOT / kind).rglob("*"):
            if f.is_file() and f.name != "__init__.py" and "__pycache__" not in f.parts:
                rel = f.relative_to(ROOT / kind)
                if not any(rel.match(g) for g in globs):
                    missing.append(f"{kind}/{rel}")
    for f in (ROOT / "experiments" / "configs").glob("*"):
        if not f.match("*.yaml"):
            missing.append(str(f))
    assert not missing, f"not shipped: {missing}"


def test_non_editable_wheel_runs_the_demo_from_an_empty_folder(tmp_path):
    wheel_dir = tmp_path / "wheel"
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--quiet",
                    "-w", str(wheel_dir), str(ROOT)], check=True, capture_output=True,
                   text=True, timeout=300)
    (wheel,) = wheel_dir.glob("dsrl_drake-*.whl")
    env_dir = tmp_path / "venv"
    venv.EnvBuilder(with_pip=False).create(env_dir)
    py = env_dir / "bin" / "python"
    site = subprocess.run([str(py), "-c", "import sysconfig; print(sysconfig.get_paths()"
                           "['purelib'])"], capture_output=True, text=True,
                          check=True).stdout.strip()
    # this environment's dependencies, after the new venv's own site-packages
    (Path(site) / "deps.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    subprocess.run([sys.executable, "-m", "pip", "--python", str(py), "install",
                    "--no-deps", "--quiet", str(wheel)], check=True, capture_output=True,
                   text=True, timeout=300)
    work = tmp_path / "empty"
    work.mkdir()
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH",)}
    where = subprocess.run([str(py), "-c", "import dsrl_drake; print(dsrl_drake.__file__)"],
                           cwd=work, capture_output=True, text=True, env=env, check=True)
    assert Path(where.stdout.strip()).is_relative_to(site), where.stdout
    out = subprocess.run([str(env_dir / "bin" / "dsrl"), "demo", "--no-digging", "--out",
                          "demo"], cwd=work, capture_output=True, text=True, env=env,
                         timeout=600)
    assert out.returncode == 0, out.stderr[-3000:]
    assert (work / "demo" / "nshape_viapoints" / "summary.json").is_file()
    assert not (work / "models").exists()  # nothing copied next to the user
    # every tutorial, copied next to the user, runs against the installed wheel
    for tut in sorted((ROOT / "examples").glob("[0-9][0-9]_*.py")):
        (work / tut.name).write_text(tut.read_text())
        run = subprocess.run([str(py), tut.name], cwd=work, capture_output=True, text=True,
                             env=dict(env, DSRL_TUTORIAL_QUICK="1", MPLBACKEND="Agg"),
                             timeout=600)
        assert run.returncode == 0, f"{tut.name}: {run.stderr[-3000:]}"
        assert (work / "runs" / "tutorials" / tut.stem).is_dir(), tut.name
