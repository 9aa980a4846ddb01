"""Cold start: compilation is never charged to a budget, threads default to one, imports stay lazy.

The first test empties numba's cache (a fresh ``NUMBA_CACHE_DIR``) and runs ``lienewton paper
--quick`` in a subprocess: it must pass the checks tests/test_paper.py makes of the same run
on a warm cache (tests/paperchecks.py).  Before the warm-up existed, the cold run's modified
Newton on the closed chain ended ``budget_exhausted`` after 0 iterations, its budget spent
compiling.

No outcome here depends on a wall-clock budget: the paper runs get a budget none reaches
(``--budget 1e6``; the iteration caps end them), since at load 5-9 the rower's Newton run
hit the 5 s of ``--quick`` after 13 iterations.  That compilation is never charged to a
budget is shown directly instead: after the warm-up, numba compiles nothing while the paper
problems are solved (numba's own compile events, counted in
:func:`test_one_specialisation_per_kernel_and_no_parallel_variant`), so the budgeted part of
a run never contains a compilation.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from paperchecks import check_results

from lienewton.dynamics import compiled
from lienewton.models.errors import InputError

ROOT = Path(__file__).resolve().parents[1]


def _env(cache: Path, **extra: str) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k != compiled.THREADS_ENV}
    env.update(NUMBA_CACHE_DIR=str(cache), **extra)
    return env


def _paper(out: Path, cache: Path) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "lienewton", "paper", "--quick", "--budget", "1e6", "--out",
         str(out)],
        cwd=ROOT, env=_env(cache), capture_output=True, text=True, timeout=1800,
    )  # fmt: skip


@pytest.fixture(scope="module")
def cold(tmp_path_factory):
    """(cold report folder, its stderr, cache folder)."""
    tmp = tmp_path_factory.mktemp("cold")
    cache = tmp / "numba-cache"
    cache.mkdir()
    run = _paper(tmp / "cold", cache)
    assert run.returncode == 0, run.stdout + run.stderr
    return tmp / "cold", run.stderr, cache


@pytest.mark.slow
@pytest.mark.timeout(1800)
def test_cold_cache_paper_reaches_the_warm_statuses(cold):
    """The cold run passes the checks tests/test_paper.py makes of the same run on a warm
    cache (tests/paperchecks.py: statuses, J, Newton's iterations); the next process on this
    cache says nothing of compiling (test_one_specialisation_per_kernel_and_no_parallel_variant)."""
    folder, err, _ = cold
    assert compiled.MESSAGE in err  # said once, the first time
    assert err.count(compiled.MESSAGE) == 1
    check_results(folder)
    runs = pd.read_csv(folder / "results.csv")
    assert (runs.iterations > 0).all(), runs  # no budget spent compiling


@pytest.mark.slow
@pytest.mark.timeout(1800)
def test_one_specialisation_per_kernel_and_no_parallel_variant(cold):
    """After the warm-up, solving every paper problem compiles nothing more, on one thread."""
    cache = cold[2]
    script = """
import lienewton.dynamics.assembly as a
import lienewton.dynamics.fast_kernel as f
import lienewton.dynamics.loop_kernel as lk
from lienewton.dynamics import warmup
from lienewton.dynamics.build import build
from lienewton.models import problem as problems
from lienewton import solvers
import numba.core.event
warmup.warm_up()
with numba.core.event.install_recorder("numba:compile") as compiles:
    for name in ("two_link", "closed_chain", "rower"):
        obj = build(problems.load_problem(name)).objective
        obj.fun(obj.x0); obj.grad(obj.x0); obj.hess(obj.x0)
        for method in ("newton", "bfgs", "steepest_descent"):
            solvers.minimize(obj, method=method, max_iter=2)
print("compiles_after_warm_up", len(compiles.buffer))
for d in (f.tau_serial, f.first_serial, f.second_serial, lk._newton_samples, lk._zero_order,
          lk._taylor, a.assemble, f.tau_parallel, f.first_parallel, f.second_parallel,
          lk._taylor_chunks):
    print(d.__name__, len(d.signatures))
"""
    run = subprocess.run([sys.executable, "-c", script], cwd=ROOT, env=_env(cache),
                         capture_output=True, text=True, timeout=900)  # fmt: skip
    assert run.returncode == 0, run.stderr
    counts = dict(line.split() for line in run.stdout.split("\n") if line.strip())
    assert compiled.MESSAGE not in run.stderr  # the cold paper run cached everything
    # nothing is compiled (or loaded from the cache) once warm_up() has run: no budgeted
    # solve can contain a compilation, whatever the machine's speed or load
    assert counts.pop("compiles_after_warm_up") == "0", run.stdout
    for name in ("tau_serial", "first_serial", "second_serial", "_newton_samples", "_zero_order",
                 "_taylor", "assemble"):
        assert counts[name] == "1", counts
    for name in ("tau_parallel", "first_parallel", "second_parallel", "_taylor_chunks"):
        assert counts[name] == "0", counts


@pytest.mark.slow
@pytest.mark.timeout(1800)
def test_a_tree_warms_up_without_the_loop_kernels_and_then_compiles_nothing(cold):
    """``solve``/``validate`` of a tree warm up ``kernels_for(built)``: no loop kernel is
    compiled (or loaded), and the solves, derivatives and validation after it, a solve with
    hard torque limits included, compile nothing, as after the full warm-up."""
    script = """
import lienewton.dynamics.loop_kernel as lk
import lienewton.solvers.gram_kernel as gram_kernel
from lienewton.dynamics import warmup
from lienewton.dynamics.build import build
from lienewton.harness.validation.validate import validate
from lienewton.models import problem as problems
from lienewton import solvers
import numba.core.event
built = build(problems.load_problem("two_link"))
print("groups", ",".join(warmup.kernels_for(built)))
warmup.warm_up(kernels=warmup.kernels_for(built))
with numba.core.event.install_recorder("numba:compile") as compiles:
    obj = built.objective
    obj.fun(obj.x0); obj.grad(obj.x0); obj.hess(obj.x0)
    for method in ("newton", "bfgs", "steepest_descent"):
        r = solvers.minimize(obj, method=method, max_iter=3)
    validate(built, solvers.minimize(obj, method="newton").x)
    # hard torque limits: the augmented Lagrangian's Gram kernel is in the assembly group
    limited = build(problems.load_problem("two_link").replace(
        force_limits={"shoulder": (-9.7, 9.7), "elbow": (-9.7, 9.7)}))
    assert solvers.minimize(limited.objective, method="newton").status.name == "CONVERGED"
print("compiles_after_warm_up", len(compiles.buffer))
print("gram_signatures", len(gram_kernel.gram_band.signatures))
print("loop_signatures", sum(len(d.signatures) for d in (lk._newton_samples, lk._zero_order,
                                                         lk._taylor)))
"""
    run = subprocess.run([sys.executable, "-c", script], cwd=ROOT, env=_env(cold[2]),
                         capture_output=True, text=True, timeout=900)  # fmt: skip
    assert run.returncode == 0, run.stderr
    counts = dict(line.split() for line in run.stdout.split("\n") if line.strip())
    assert counts["groups"] == "tau,first,second,assembly"
    assert counts["compiles_after_warm_up"] == "0", run.stdout
    assert counts["gram_signatures"] == "1", run.stdout
    assert counts["loop_signatures"] == "0", run.stdout


# Imports lienewton's kernels and a numba function of the user's own (in a file of its own),
# then prints, as JSON: whether os.environ changed, numba's CACHE_DIR, the cache folders of
# every kernel of the four kernel modules and of the user's function.
_CACHE_SCRIPT = """
import json, os, sys
before = dict(os.environ)
import numba
import lienewton.dynamics
from lienewton.dynamics import assembly, fast_kernel, loop_kernel
from lienewton.solvers import gram_kernel
sys.path.insert(0, sys.argv[1])
import users_module
kernels = [d for m in (fast_kernel, loop_kernel, assembly, gram_kernel) for d in vars(m).values()
           if isinstance(d, numba.core.registry.CPUDispatcher)]
print(json.dumps(dict(
    environ_unchanged=dict(os.environ) == before,
    numba_cache_dir=numba.config.CACHE_DIR,
    ours=sorted({d._cache.cache_path for d in kernels}),
    users=users_module.twice._cache.cache_path,
)))
"""


def _cache_folders(tmp_path: Path, env: dict[str, str]) -> dict:
    import json

    user = tmp_path / "user_code"
    user.mkdir(exist_ok=True)
    (user / "users_module.py").write_text(
        "import numba\n\n@numba.njit(cache=True)\ndef twice(x):\n    return 2 * x\n"
    )
    run = subprocess.run([sys.executable, "-c", _CACHE_SCRIPT, str(user)], cwd=ROOT, env=env,
                         capture_output=True, text=True, timeout=300, check=True)  # fmt: skip
    return json.loads(run.stdout.strip().splitlines()[-1])


def test_cache_folder_defaults_per_user_and_respects_the_user(tmp_path):
    """Our kernels cache in a per-user folder without touching the environment or numba's
    settings; the user's own numba functions keep numba's default (``__pycache__`` next to
    their file); a ``NUMBA_CACHE_DIR`` the user sets holds both."""
    env = {k: v for k, v in os.environ.items() if k not in ("NUMBA_CACHE_DIR",
                                                            "NUMBA_CACHE_LOCATOR_CLASSES")}
    env["XDG_CACHE_HOME"] = str(tmp_path / "xdg")
    got = _cache_folders(tmp_path, env)
    assert got["environ_unchanged"], got
    assert got["numba_cache_dir"] == "", got
    assert len(got["ours"]) == 2, got  # dynamics/ and solvers/: a cache sub-folder each
    if sys.platform.startswith("linux"):
        for path in got["ours"]:
            folder = Path(path).parent
            assert folder.parent == tmp_path / "xdg" / "lienewton", got
            assert folder.name.startswith("numba-"), got
    assert Path(got["users"]) == tmp_path / "user_code" / "__pycache__", got
    env["NUMBA_CACHE_DIR"] = str(tmp_path / "mine")
    got = _cache_folders(tmp_path, env)
    assert got["environ_unchanged"], got
    for path in (*got["ours"], got["users"]):
        assert Path(path).parent == tmp_path / "mine", got


_STALE_SCRIPT = """
import sys
sys.path.insert(0, sys.argv[1])
import kernel_copy
from lienewton.dynamics import warmup
d, sig = kernel_copy.warm_signatures()[0]
print(warmup._is_cached(d, sig), d._cache.cache_path)
d.compile(sig)
print(d.stats.cache_hits[sig], d.stats.cache_misses[sig])
"""


@pytest.mark.slow
@pytest.mark.timeout(600)
def test_an_edited_kernel_file_is_compiled_again(tmp_path):
    """Our cache locator keeps numba's freshness check: a kernel file's cached entries are
    loaded while the file is unchanged and never once it is edited (a copy of
    dynamics/assembly.py in a folder of its own, cached in a fresh per-user folder)."""
    folder = tmp_path / "kernels"
    folder.mkdir()
    source = (ROOT / "dynamics" / "assembly.py").read_text()
    (folder / "kernel_copy.py").write_text(source)
    env = {k: v for k, v in os.environ.items() if k not in ("NUMBA_CACHE_DIR",
                                                            "NUMBA_CACHE_LOCATOR_CLASSES")}
    env["XDG_CACHE_HOME"] = str(tmp_path / "xdg")

    def run():
        out = subprocess.run([sys.executable, "-c", _STALE_SCRIPT, str(folder)], cwd=ROOT,
                             env=env, capture_output=True, text=True, timeout=600, check=True)
        (cached, path), (hits, misses) = (line.split() for line in out.stdout.split("\n")[:2])
        if sys.platform.startswith("linux"):
            assert Path(path).is_relative_to(tmp_path / "xdg" / "lienewton"), path
        return cached, hits, misses

    assert run() == ("False", "0", "1")  # a fresh folder: compiled and saved
    assert run() == ("True", "1", "0")  # unchanged: loaded
    (folder / "kernel_copy.py").write_text(source + "\n# edited\n")
    assert run() == ("False", "0", "1")  # edited: the saved entry is stale, compiled again


@pytest.mark.slow
@pytest.mark.timeout(600)
def test_inverse_dynamics_alone_compiles_only_the_forward_kernel(tmp_path):
    """The tree kernels are split by derivative level: τ alone compiles neither derivative
    pass, and first derivatives do not compile the contraction."""
    script = """
import numpy as np
from lienewton import dynamics, models
from lienewton.dynamics import fast_kernel as f
from lienewton.models.chains import chain_xml
model = models.load_mjcf(chain_xml(3, passive=True))
x = np.zeros((2, 3))
dynamics.inverse_dynamics(model, x, x, x)
print(*(len(d.signatures) for d in (f.tau_serial, f.first_serial, f._first, f.second_serial,
                                    f._second)))
dynamics.inverse_dynamics_derivatives(model, x, x, x)
print(*(len(d.signatures) for d in (f.first_serial, f._first, f.second_serial, f._second)))
"""
    env = _env(tmp_path / "empty-cache")
    run = subprocess.run([sys.executable, "-c", script], cwd=ROOT, env=env, capture_output=True,
                         text=True, timeout=600, check=True)  # fmt: skip
    tau_only, first = run.stdout.split("\n")[:2]
    assert tau_only.split() == ["1", "0", "0", "0", "0"]
    assert first.split() == ["1", "1", "0", "0"]


def test_warm_up_refuses_an_unknown_kernel_group():
    from lienewton.dynamics import warmup

    with pytest.raises(InputError, match="'trees'"):
        warmup.warm_up(kernels=["tau", "trees"])


def test_help_imports_no_numba():
    script = ("import sys; from lienewton.harness.cli import app as cli; "
              "code = cli.main(['--help']); "
              "print(code, 'numba' in sys.modules, 'lienewton.dynamics.fast' in sys.modules)")
    run = subprocess.run([sys.executable, "-c", script], cwd=ROOT, capture_output=True,
                         text=True, timeout=300, check=True)  # fmt: skip
    assert run.stdout.split()[-3:] == ["0", "False", "False"]


def test_threads_default_to_one_and_follow_the_environment(monkeypatch):
    from lienewton.dynamics import fast

    monkeypatch.delenv(compiled.THREADS_ENV, raising=False)
    assert compiled.default_threads() == 1
    assert fast._chunks(4096, None) == 1  # many samples, still the serial kernel
    assert compiled.resolve_threads(3) == 3
    monkeypatch.setenv(compiled.THREADS_ENV, "2")
    assert compiled.default_threads() == 2
    assert fast._chunks(4096, None) == min(2, fast.nb.config.NUMBA_NUM_THREADS)
    assert fast._chunks(4096, 1) == 1  # an explicit threads= wins over the environment
    monkeypatch.setenv(compiled.THREADS_ENV, "auto")
    assert compiled.default_threads() == fast.nb.get_num_threads()
    for bad in ("0", "-1", "many"):
        monkeypatch.setenv(compiled.THREADS_ENV, bad)
        with pytest.raises(InputError, match=compiled.THREADS_ENV):
            compiled.default_threads()
    with pytest.raises(InputError):
        compiled.resolve_threads(0)


def test_small_lu_solve_matches_numpy():
    from lienewton.dynamics.loop_kernel import _lu_solve

    rng = np.random.default_rng(7)
    for r in (1, 2, 3, 5):
        for _ in range(50):
            A = rng.standard_normal((r, r)) + 3 * np.eye(r)  # well conditioned
            b = rng.standard_normal(r)
            x = np.empty(r)
            det = _lu_solve(A, b, np.empty((r, r)), x)
            np.testing.assert_allclose(x, np.linalg.solve(A, b), rtol=1e-12, atol=1e-14)
            assert det == pytest.approx(abs(np.linalg.det(A)), rel=1e-12)
    assert _lu_solve(np.zeros((2, 2)), np.ones(2), np.empty((2, 2)), np.empty(2)) == 0.0


def test_a_plain_solve_imports_no_plugin_interpolation_or_optimisation_package():
    """`solve two_link` (no constraints, newton) imports neither scipy.interpolate (our own
    B-spline basis, checked against scipy's in test_bspline) nor scipy.optimize (only the
    plugins and a constrained run's multiplier estimate need it) nor any other plugin: 1.1 s
    of a warm solve's ~2 s of imports before (python -X importtime)."""
    script = ("import sys, io, contextlib; from lienewton.harness.cli import app as cli\n"
              "with contextlib.redirect_stdout(io.StringIO()):\n"
              "    code = cli.main(['solve', 'two_link'])\n"
              "print(code, *(m in sys.modules for m in ('scipy.interpolate', 'scipy.optimize', "
              "'cyipopt', 'lienewton.solvers.plugins.scipy_methods')))")
    run = subprocess.run([sys.executable, "-c", script], cwd=ROOT, capture_output=True,
                         text=True, timeout=600, check=True)  # fmt: skip
    assert run.stdout.split()[-5:] == ["0", "False", "False", "False", "False"], run.stdout


@pytest.mark.parametrize("value", ["0", "3", "two", " "])
def test_compile_jobs_refuses_other_values(monkeypatch, value):
    from lienewton.dynamics import warmup

    monkeypatch.setenv(warmup.JOBS_ENV, value)
    with pytest.raises(InputError, match=r"LIENEWTON_COMPILE_JOBS: got .*, expected 1 or 2"):
        warmup.compile_jobs()


def test_compile_jobs_follows_the_environment_and_the_cores(monkeypatch):
    from lienewton.dynamics import warmup

    for value in ("1", "2"):
        monkeypatch.setenv(warmup.JOBS_ENV, value)
        assert warmup.compile_jobs() == int(value)
    monkeypatch.delenv(warmup.JOBS_ENV)
    assert warmup.compile_jobs() == (2 if len(os.sched_getaffinity(0)) >= 2 else 1)


# A fresh cache: warm_up() with a child for the loop kernels (or, with FAIL, a child that
# exits at once, so that this process must compile them itself), then every kernel of every
# group is loaded here and a second process finds them all in the cache.
_CHILD_SCRIPT = """
import sys, subprocess
from lienewton.dynamics import warmup
if sys.argv[1] == "FAIL":
    warmup._start_child = lambda parallel, groups: subprocess.Popen([sys.executable, "-c",
                                                                   "raise SystemExit(1)"])
warmup.warm_up()
jobs = warmup._jobs(False, warmup.KERNEL_GROUPS)
print("loaded", all(sig in d.overloads for d, sig in jobs))
"""
_CACHED_SCRIPT = """
from lienewton.dynamics import warmup
jobs = warmup._jobs(False, warmup.KERNEL_GROUPS)
print("cached", all(warmup._is_cached(d, sig) for d, sig in jobs))
"""


@pytest.mark.slow
@pytest.mark.timeout(1800)
@pytest.mark.parametrize("child", ["OK", "FAIL"])
def test_the_loop_kernels_child_fills_the_cache_or_is_done_without(tmp_path, child):
    cache = tmp_path / "cache"
    cache.mkdir()
    env = _env(cache, LIENEWTON_COMPILE_JOBS="2")
    run = subprocess.run([sys.executable, "-c", _CHILD_SCRIPT, child], cwd=ROOT, env=env,
                         capture_output=True, text=True, timeout=1200)  # fmt: skip
    assert run.returncode == 0, run.stderr
    assert run.stdout.split() == ["loaded", "True"]
    assert compiled.MESSAGE in run.stderr
    again = subprocess.run([sys.executable, "-c", _CACHED_SCRIPT], cwd=ROOT, env=env,
                           capture_output=True, text=True, timeout=600)  # fmt: skip
    assert again.returncode == 0, again.stderr
    assert again.stdout.split() == ["cached", "True"]


_NOTICE_SCRIPT = """
import sys
import numba.core.event as ev
from lienewton.dynamics.build import build
from lienewton.dynamics.compiled import MESSAGE
from lienewton.models import problem as problems
log = []
class Compiles(ev.Listener):
    def on_start(self, event):
        log.append("compile")
    def on_end(self, event):
        pass
class Err:
    def write(self, s):
        log.append(s)
    def flush(self):
        pass
err, sys.stderr = sys.stderr, Err()
with ev.install_listener("numba:compile", Compiles()):
    build(problems.load_problem("two_link"))
sys.stderr = err
first = log.index("compile")
notice = next(i for i, e in enumerate(log) if e != "compile" and MESSAGE in e)
print("notice_first", notice < first, "compiles", log.count("compile"))
"""


@pytest.mark.slow
def test_a_cold_build_says_it_compiles_before_it_compiles(tmp_path):
    """With an empty cache, build's first evaluation (J at the guess) would compile the
    forward kernel: the one-line notice comes before any compile, not after seconds of
    silence."""
    run = subprocess.run([sys.executable, "-c", _NOTICE_SCRIPT], cwd=ROOT,
                         env=_env(tmp_path / "empty-cache"), capture_output=True, text=True,
                         timeout=900)  # fmt: skip
    assert run.returncode == 0, run.stderr
    words = run.stdout.split()
    assert words[:2] == ["notice_first", "True"] and int(words[3]) > 0, run.stdout
