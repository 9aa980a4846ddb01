"""Packaging metadata, bundled-file lookup, and README / CI consistency."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import tomllib
import zipfile
from pathlib import Path

import pytest

from lienewton import models
from lienewton.models.errors import ModelError

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("dynamics", "models", "solvers", "harness")


@pytest.fixture(scope="module")
def pyproject() -> dict:
    with open(ROOT / "pyproject.toml", "rb") as f:
        return tomllib.load(f)


def test_project_metadata(pyproject):
    project = pyproject["project"]
    assert project["name"] == "lienewton"
    assert project["requires-python"] == ">=3.11"
    deps = project["dependencies"]
    assert "mujoco>=4.0.1" in deps
    assert {"numpy", "scipy", "numba", "pandas", "matplotlib", "tqdm", "dask[distributed]"} <= set(
        deps
    )
    assert "rerun-sdk>=0.41,<0.42" in deps
    assert set(project["optional-dependencies"]["test"]) == {
        "pytest",
        "pytest-benchmark",
        "hypothesis",
        "psutil",  # tests/reliability: worker RSS, processes and open files
        "pin",
        "ruff",
        "rerun-sdk[catalog]>=0.41,<0.42",  # RrdReader, to read recordings back in tests
        "casadi>=3.6",  # the CasADi + IPOPT peer of `lienewton bench`, checked in tests
        # third-party robots loaded as shipped (tests/test_robots.py, models/robots/)
        "robosuite-models",
        "gymnasium",
        "dm-control",
        "example-robot-data",
    }
    assert set(project["optional-dependencies"]["bench"]) == {"casadi>=3.6", "pin"}
    assert set(project["optional-dependencies"]["robots"]) == {
        "robosuite-models", "gymnasium", "dm-control", "example-robot-data",
    }  # fmt: skip
    assert pyproject["build-system"]["build-backend"] == "setuptools.build_meta"
    assert not (ROOT / "setup.py").exists()


def test_console_script_declared(pyproject):
    assert pyproject["project"]["scripts"] == {"lienewton": "lienewton.harness.cli:main"}


def test_package_data_includes_models_xml_and_toml(pyproject):
    patterns = pyproject["tool"]["setuptools"]["package-data"]["lienewton.models"]
    assert "*.xml" in patterns
    assert "*.toml" in patterns
    assert "**/*.xml" in patterns
    assert "**/*.toml" in patterns


def test_one_import_name_over_the_top_level_folders(pyproject):
    """Only ``lienewton`` is installed; its layers are the repository's top-level folders."""
    tool = pyproject["tool"]["setuptools"]
    assert tool["packages"] == ["lienewton", *(f"lienewton.{pkg}" for pkg in PACKAGES)]
    assert tool["package-dir"] == {"lienewton": "lienewton"} | {
        f"lienewton.{pkg}": pkg for pkg in PACKAGES
    }
    for pkg in PACKAGES:
        assert (ROOT / pkg / "__init__.py").is_file(), pkg
    assert (ROOT / "lienewton" / "__main__.py").is_file()


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("wheel")
    # build from a copy: setuptools writes build/ into the source tree it builds
    src = tmp_path_factory.mktemp("src") / "lienewton"
    shutil.copytree(ROOT, src, ignore=shutil.ignore_patterns(
        ".*", "build", "dist", "reports", "docs", "*.egg-info", "__pycache__"))  # fmt: skip
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--quiet", "--no-deps",
                    "--disable-pip-version-check", "-w", str(out), str(src)],
                   check=True, capture_output=True, timeout=600)  # fmt: skip
    (whl,) = out.glob("lienewton-*.whl")
    return whl


def test_the_wheel_installs_only_lienewton(wheel):
    with zipfile.ZipFile(wheel) as z:
        names = z.namelist()
        (top,) = [n for n in names if n.endswith(".dist-info/top_level.txt")]
        assert z.read(top).decode().split() == ["lienewton"]
    assert {n.split("/")[0] for n in names if not n.split("/")[0].endswith(".dist-info")} == {
        "lienewton"
    }
    for pkg in PACKAGES:
        assert f"lienewton/{pkg}/__init__.py" in names
    assert "lienewton/models/two_link.xml" in names
    assert "lienewton/models/robots/arx5.toml" in names


def test_a_regular_install_runs(wheel, tmp_path):
    """The wheel unpacked on its own (not the editable checkout) imports, finds its bundled
    files and runs ``python -m lienewton``, from a folder outside the repository."""
    target = tmp_path / "site"
    subprocess.run([sys.executable, "-m", "pip", "install", "--quiet", "--no-deps",
                    "--disable-pip-version-check", "--target", str(target), str(wheel)],
                   check=True, capture_output=True, timeout=600)  # fmt: skip
    env = {**os.environ, "PYTHONPATH": str(target)}
    script = ("import lienewton.models as m; print(m.__file__); "
              "print(m.bundled_path('two_link').is_file())")
    run = subprocess.run([sys.executable, "-c", script], cwd=tmp_path, env=env,
                         capture_output=True, text=True, timeout=300, check=True)  # fmt: skip
    path, found = run.stdout.split()
    assert Path(path).is_relative_to(target) and found == "True"
    run = subprocess.run([sys.executable, "-m", "lienewton", "--version"], cwd=tmp_path,
                         env=env, capture_output=True, text=True, timeout=300,
                         check=True)  # fmt: skip
    assert run.stdout.startswith("lienewton ")


def test_bundled_path_unknown_name_lists_available(monkeypatch, tmp_path):
    for name in ("two_link.xml", "five_bar.xml"):
        (tmp_path / name).write_text("<mujoco/>\n")
    (tmp_path / "problem.toml").write_text("")
    monkeypatch.setattr(models.bundled, "bundled_dir", lambda: tmp_path)
    with pytest.raises(ModelError, match=r"available: five_bar, two_link$") as info:
        models.bundled_path("no_such_robot")
    assert "'no_such_robot'" in str(info.value)
    assert "problem" not in str(info.value)


def test_bundled_path_with_and_without_extension(monkeypatch, tmp_path):
    (tmp_path / "two_link.xml").write_text("<mujoco/>\n")
    monkeypatch.setattr(models.bundled, "bundled_dir", lambda: tmp_path)
    assert models.bundled_path("two_link") == tmp_path / "two_link.xml"
    assert models.bundled_path("two_link.xml") == tmp_path / "two_link.xml"


def test_bundled_path_on_installed_package():
    """Against the real package directory: every listed model resolves, others do not."""
    pkg_dir = models.bundled.bundled_dir()
    assert (pkg_dir / "__init__.py").is_file()
    assert (pkg_dir / "bundled.py").is_file()
    names = models.bundled_names()
    for name in names:
        assert models.bundled_path(name).name == f"{name}.xml"
    with pytest.raises(ModelError) as info:
        models.bundled_path("definitely_not_bundled")
    assert str(info.value).endswith("available: " + (", ".join(names) or "none"))


def test_ci_runs_the_readme_test_command():
    readme = (ROOT / "README.md").read_text()
    # the README starts with the two set-up commands (later ones, such as the peers'
    # environment under Benchmarks, are optional extras)
    commands = re.findall(r"^python3 -m venv .*$", readme, flags=re.MULTILINE)[:2]
    assert readme.index(commands[1]) < readme.index("\n## ")
    assert commands == [
        "python3 -m venv .venv && .venv/bin/pip install -e . && .venv/bin/lienewton paper",
        "python3 -m venv .venv-test && .venv-test/bin/pip install -e '.[test]' && "
        ".venv-test/bin/python -m pytest -q --benchmark-disable",
    ]
    ci = (ROOT / ".ci" / "run").read_text()
    assert "set -euo pipefail" in ci
    assert "-e '.[test]'" in ci
    assert 'ruff" check .' in ci
    assert '"$venv/bin/python" -m pytest -q --benchmark-disable' in ci
    assert '"$status" -eq 5' in ci


def test_gitignore_ignores_generated_reports():
    lines = (ROOT / ".gitignore").read_text().splitlines()
    for entry in ("reports/*/", "__pycache__/", "*.egg-info/", ".hypothesis/", ".benchmarks/"):
        assert entry in lines
    assert (ROOT / "reports" / "README.md").is_file()
