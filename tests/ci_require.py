"""Whether this run is CI's, and :func:`require`: an optional package's skip, or CI's failure.

tests/conftest.py loads the Hypothesis profile by :func:`ci` and re-exports both; a test
module imports them from here (``from ci_require import require``): pytest imports each
folder's conftest.py as the module ``conftest``, so tests/bench/conftest.py can take that
name from tests/conftest.py.
"""

from __future__ import annotations

import functools
import importlib
import importlib.metadata
import os
import re
import tomllib
from pathlib import Path
from types import ModuleType

import pytest

PYPROJECT = Path(__file__).resolve().parents[1] / "pyproject.toml"


def ci() -> bool:
    """Whether $CI asks for the deterministic profile (and a missing oracle fails)."""
    return os.environ.get("CI", "").strip().lower() not in ("", "0", "false", "no")


def _normalise(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


# what .ci/run installs besides '.[test]': the example solver plugin and robosuite --no-deps
CI_ALSO = ("lienewton-example-solver", "robosuite")


@functools.cache
def ci_distributions() -> frozenset[str]:
    """The distributions CI installs (pyproject's dependencies and its test extra, and
    :data:`CI_ALSO`), by their normalised names."""
    project = tomllib.loads(PYPROJECT.read_text())["project"]
    reqs = [*project["dependencies"], *project["optional-dependencies"]["test"], *CI_ALSO]
    return frozenset(_normalise(re.match(r"[A-Za-z0-9._-]+", r).group()) for r in reqs)


def require(dist: str, module: str | None = None) -> ModuleType | None:
    """Skip the calling test (or module) when the distribution ``dist`` is not installed,
    unless CI runs and ``dist`` is one it installs (:func:`ci_distributions`): then fail, so
    that a missing oracle never passes as a skip.  With ``module``, import and return it (an
    installed package that fails to import is an error either way): ``require("pin",
    "pinocchio")`` in place of ``pytest.importorskip("pinocchio")``.
    """
    try:
        importlib.metadata.distribution(dist)
    except importlib.metadata.PackageNotFoundError:
        why = f"{dist} is not installed"
        if ci() and _normalise(dist) in ci_distributions():
            pytest.fail(f"{why}, and CI installs it (.ci/run: pip install -e '.[test]' "
                        f"./tests/plugin_pkg, robosuite --no-deps)", pytrace=False)  # fmt: skip
        pytest.skip(why, allow_module_level=True)
    return None if module is None else importlib.import_module(module)
