"""Hypothesis profiles: "ci" (deterministic, smaller, no database) when $CI is set, else "dev".

.ci/run exports ``CI=1``, and CI services set ``CI=true``; an empty, ``0`` or ``false``
value counts as unset, so ``CI=0 pytest`` runs the "dev" profile.
"""

import pytest
from ci_require import ci, require  # noqa: F401  (the helpers of tests/ci_require.py)
from hypothesis import settings

# database=None: no .hypothesis/ folder in the checkout (derandomized runs replay nothing)
settings.register_profile("ci", deadline=None, max_examples=25, derandomize=True, print_blob=True,
                          database=None)
# derandomize stated: Hypothesis loads its own "ci" settings (derandomized) as the default
# when $CI is in the environment at all, even empty, and "dev" would inherit them
settings.register_profile("dev", deadline=None, max_examples=50, derandomize=False)


settings.load_profile("ci" if ci() else "dev")
if ci():
    # Hypothesis also caches the source's constants and unicode tables under its home
    # folder (.hypothesis/ in the current folder, the checkout), database or not: in CI a
    # temporary folder of this process, removed at exit
    import atexit
    import shutil
    import tempfile

    from hypothesis.configuration import set_hypothesis_home_dir

    _home = tempfile.mkdtemp(prefix="lienewton-hypothesis-")
    set_hypothesis_home_dir(_home)
    atexit.register(shutil.rmtree, _home, ignore_errors=True)


@pytest.fixture(autouse=True, scope="session")
def _mujoco_warnings_in_memory():
    """MuJoCo's default warning handler appends to MUJOCO_LOG.TXT in the current folder,
    the checkout in CI: a test process keeps them in a list instead.  ``lienewton``'s
    command line installs its own handler for a command and puts this one back
    (harness/cli/mujoco_messages.py, tests/test_cli_messages.py)."""
    import mujoco

    kept: list[str] = []
    before = mujoco.get_mju_user_warning()
    mujoco.set_mju_user_warning(kept.append)
    yield kept
    mujoco.set_mju_user_warning(before)
