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
from lienewton.models import bundled  # the submodule itself: lienewton.models loads lazily
from lienewton.models.errors import ModelError

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("dynamics", "models", "solvers", "harness")


@pytest.fixture(scope="module")
def pyproject() -> dict:
    with open(ROOT / "pyproject.toml", "rb") as f:
        return tomllib.load(f)


def test_console_script_resolves_to_the_cli(pyproject):
    """The declared ``lienewton`` script names a callable that runs the command line."""
    from importlib import import_module

    target = pyproject["project"]["scripts"]["lienewton"]
    module, _, attr = target.partition(":")
    assert callable(getattr(import_module(module), attr))


def _layer_packages() -> list[str]:
    """Every folder of the four layers that holds an ``__init__.py``, as a dotted name."""
    out = []
    for pkg in PACKAGES:
        for init in sorted((ROOT / pkg).rglob("__init__.py")):
            rel = init.parent.relative_to(ROOT).parts
            out.append(".".join(("lienewton", *rel)))
    return out


def test_every_layer_folder_is_a_declared_package(pyproject):
    """Only ``lienewton`` is installed; its layers are the repository's top-level folders, and
    no sub-package is left out of the explicit package list (it would be missing from the
    wheel while an editable install still found it)."""
    tool = pyproject["tool"]["setuptools"]
    assert set(tool["packages"]) == {"lienewton", *_layer_packages()}
    for name, folder in tool["package-dir"].items():
        assert name == "lienewton" or name.startswith("lienewton."), name
        assert (ROOT / folder / "__init__.py").is_file(), folder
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
    for pkg in _layer_packages():
        assert pkg.replace(".", "/") + "/__init__.py" in names, pkg
    for pkg in PACKAGES:  # every source file of the layers is in the wheel
        for src in (ROOT / pkg).rglob("*.py"):
            assert f"lienewton/{src.relative_to(ROOT)}" in names, src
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
    monkeypatch.setattr(bundled, "bundled_dir", lambda: tmp_path)
    with pytest.raises(ModelError, match=r"available: five_bar, two_link$") as info:
        models.bundled_path("no_such_robot")
    assert "'no_such_robot'" in str(info.value)
    assert "problem" not in str(info.value)


def test_bundled_path_with_and_without_extension(monkeypatch, tmp_path):
    (tmp_path / "two_link.xml").write_text("<mujoco/>\n")
    monkeypatch.setattr(bundled, "bundled_dir", lambda: tmp_path)
    assert models.bundled_path("two_link") == tmp_path / "two_link.xml"
    assert models.bundled_path("two_link.xml") == tmp_path / "two_link.xml"


def test_bundled_path_on_installed_package():
    """Against the real package directory: every listed model resolves, others do not."""
    pkg_dir = bundled.bundled_dir()
    assert (pkg_dir / "__init__.py").is_file()
    assert (pkg_dir / "bundled.py").is_file()
    names = models.bundled_names()
    for name in names:
        assert models.bundled_path(name).name == f"{name}.xml"
    with pytest.raises(ModelError) as info:
        models.bundled_path("definitely_not_bundled")
    assert str(info.value).endswith("available: " + (", ".join(names) or "none"))


TEST_COMMAND = ".venv-test/bin/python -m pytest -q --benchmark-disable -n 2 --dist loadfile"
# robosuite's arm models for tests/test_tracking.py and tests/test_stiff.py, without the
# dependencies of its simulator (the tests read its MJCFs only)
ROBOSUITE = ".venv-test/bin/pip install --no-deps robosuite==1.5.2"


def test_ci_runs_the_readme_test_command():
    """The README starts with the two set-up commands, the second running the whole suite;
    the fast tier's command stands beside it; .ci/run runs that same command in its two
    tiers, fast first, with CI=1 (the deterministic Hypothesis profile)."""
    readme = (ROOT / "README.md").read_text()
    # the README starts with the two set-up commands (later ones, such as the peers'
    # environment in docs/benchmarks.md, are optional extras)
    commands = re.findall(r"^python3 -m venv .*$", readme, flags=re.MULTILINE)[:2]
    assert readme.index(commands[1]) < readme.index("\n## ")
    assert commands == [
        "python3 -m venv .venv && .venv/bin/pip install -e . && .venv/bin/lienewton paper",
        "python3 -m venv .venv-test && .venv-test/bin/pip install -e '.[test]' "
        "./tests/plugin_pkg && " + ROBOSUITE + " && " + TEST_COMMAND,
    ]
    fast = f'{TEST_COMMAND} -m "not slow"'
    assert re.search(rf"^{re.escape(fast)}$", readme, flags=re.MULTILINE)
    assert readme.index(fast) < readme.index("\n## ")
    ci = (ROOT / ".ci" / "run").read_text()
    assert "set -euo pipefail" in ci
    assert "-e '.[test]' ./tests/plugin_pkg" in ci  # the example solver plugin, installed
    assert "--no-deps robosuite==1.5.2\n" in ci
    assert 'ruff" check .' in ci
    assert "\nexport CI=1\n" in ci
    run = TEST_COMMAND.replace(".venv-test/bin/python", '"$venv/bin/python"')
    assert f'{run} -m "$tier"' in ci
    assert 'for tier in "not slow" "slow"; do' in ci  # both tiers: the whole suite, fast first
    assert '"$rc" -eq 5' in ci


def test_ci_loads_the_deterministic_hypothesis_profile():
    """tests/conftest.py loads the "ci" profile for CI=1 (as .ci/run sets) and CI=true (as
    CI services set), and "dev" for an unset, empty or false $CI."""
    script = "import conftest, hypothesis; print(hypothesis.settings.default.derandomize)"
    for value, derandomized in (("1", "True"), ("true", "True"), ("", "False"),
                                ("0", "False"), ("false", "False")):  # fmt: skip
        env = {**os.environ, "CI": value, "PYTHONPATH": str(ROOT / "tests")}
        run = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True,
                             text=True, timeout=120, check=True)  # fmt: skip
        assert run.stdout.strip() == derandomized, (value, run.stdout, run.stderr)


def test_gitignore_ignores_generated_reports():
    lines = (ROOT / ".gitignore").read_text().splitlines()
    for entry in ("reports/*/", "__pycache__/", "*.egg-info/", ".hypothesis/", ".benchmarks/"):
        assert entry in lines
    assert (ROOT / "reports" / "README.md").is_file()
