"""Hostile input to the solvers area (the audit's findings), each refused with one line of
ours or kept, never a traceback, a stray file or another program's printing:

1. integers beyond the float range as option values (``--option beta=1`` and 400 zeros):
   refused by their size, in every numeric rule, the plugins' too;
2. IPOPT's options: those that read or write a file refused, a stray ./ipopt.opt not
   read, unknown names and bad values refused by us before IPOPT prints anything;
3. scipy's warnings kept as notes of the result, not printed;
4. the augmented Lagrangian's options on a problem without constraints: unused, and the
   result says so;
5. a plugin that fails to load is named as one, not as an unknown solver.
"""

from __future__ import annotations

import importlib.metadata
import warnings

import numpy as np
import pytest
import scipy.sparse

from lienewton import solvers
from lienewton.dynamics.build import build
from lienewton.harness.cli import app as cli
from lienewton.models.problem import load_problem
from lienewton.solvers import Result, SolverError, Status, method_options, minimize, registry
from lienewton.solvers.options_check import digits, shown
from lienewton.solvers.plugins import ipopt_options, scipy_methods

HUGE = 10**400
SIZE = "an integer of 401 digits (beyond the float range)"
BUILTINS = ("steepest_descent", "newton", "bfgs", "fd_newton", "fd_newton_f", "fd_bfgs")
COUNTS = {"max_backtracks", "max_wolfe_evals", "max_outer"}  # ≥ 1, no upper end
WHY = ("lienewton reports IPOPT's iterations itself (the result's history) and writes files "
       "only under an output folder")  # fmt: skip


@pytest.fixture(scope="module")
def two_link():
    return build(load_problem("two_link")).objective


@pytest.fixture(scope="module")
def cartpole():
    return build(load_problem("cartpole")).objective


def refusal(problem, method: str, **options) -> str:
    with pytest.raises(SolverError) as err:
        minimize(problem, method=method, max_iter=2, **options)
    message = str(err.value)
    assert "\n" not in message
    return message


# ------------------------------------------------------------------ 1. huge integers


def test_digits_without_str():
    for k in range(1, 60):
        assert digits(10**k) == k + 1 and digits(10**k - 1) == k and digits(-(10**k)) == k + 1
    assert digits(0) == 1 and digits(10**5000) == 5001  # str() refuses > 4300 digits
    assert shown(HUGE) == SIZE and shown(-HUGE) == "a negative " + SIZE[3:]
    assert shown(10**25) == "an integer of 26 digits" and shown(12) == "12"


def test_the_audits_huge_beta_and_rho0(two_link):
    assert refusal(two_link, "newton", beta=HUGE) == (
        f"method 'newton': beta must be a real number in (0, 1), got {SIZE}")
    assert refusal(two_link, "newton", rho0=HUGE) == (
        f"method 'newton': rho0 must be a real number in (0, rho_max], or None, got {SIZE}")
    assert refusal(two_link, "bfgs", c2=HUGE) == (
        f"method 'bfgs': c2 must be a real number in (c1, 1), got {SIZE}")


@pytest.mark.parametrize("method", BUILTINS)
def test_every_option_of_every_builtin_takes_a_huge_integer_without_a_traceback(two_link,
                                                                               method):
    for option in sorted(method_options(method)):
        for value in (HUGE, -HUGE):
            if option in COUNTS and value > 0:  # a count ≥ 1 indeed: it runs
                r = minimize(two_link, method=method, max_iter=2, **{option: value})
                assert isinstance(r, Result)
                continue
            message = refusal(two_link, method, **{option: value})
            assert message.startswith(f"method '{method}': {option} must be "), message
            assert message.endswith(f"got {shown(value)}") and "401 digits" in message


def test_huge_common_settings(two_link):
    for method in ("newton", "ipopt", "scipy_lbfgsb"):
        assert refusal(two_link, method, tol=HUGE) == (
            f"tol must be a positive finite real number, got {SIZE}")
    # a huge max_iter is a limit never reached: IPOPT gets its C int's largest
    assert minimize(two_link, "ipopt", max_iter=HUGE).status is Status.CONVERGED


def test_huge_plugin_options(two_link, cartpole):
    assert refusal(two_link, "ipopt", ctol=HUGE) == (
        f"method 'ipopt': ctol must be a positive finite real number, got {SIZE}")
    assert refusal(two_link, "ipopt", ipopt_tol=HUGE) == (
        f"method 'ipopt': IPOPT option ipopt_tol must be a real number with 0 < ipopt_tol, "
        f"got {SIZE}")
    assert refusal(two_link, "ipopt", acceptable_iter=HUGE) == (
        "method 'ipopt': IPOPT option acceptable_iter must be an integer with 0 <= "
        f"acceptable_iter, got {SIZE}")
    assert refusal(cartpole, "scipy_trust_constr", ctol=HUGE) == (
        f"method 'scipy_trust_constr': ctol must be a positive finite real number, got {SIZE}")
    assert refusal(two_link, "scipy_lbfgsb", maxcor=HUGE) == (
        f"method 'scipy_lbfgsb': maxcor must be an integer in [1, 2147483647], got {SIZE}")
    assert refusal(two_link, "scipy_lbfgsb", gtol="abc") == (
        "method 'scipy_lbfgsb': gtol must be a finite real number in [0, inf), got 'abc'")
    assert refusal(two_link, "scipy_newton_cg", c1=0.95) == (
        "method 'scipy_newton_cg': c1 must be a real number in (0, c2 = 0.9), got 0.95")


def test_every_scipy_option_has_a_rule():
    for adapter in scipy_methods.ADAPTERS.values():
        assert adapter.options <= set(scipy_methods.RULES), adapter.name


def test_huge_beta_on_the_command_line(capsys):
    code = cli.main(["solve", "two_link", "--option", f"beta={HUGE}"])
    err = capsys.readouterr().err
    assert code == 2 and "Traceback" not in err
    assert f"method 'newton': beta must be a real number in (0, 1), got {SIZE}" in err


# ------------------------------------------------------------------ 2. IPOPT's options


def test_ipopt_options_that_read_or_write_files_are_refused(two_link, tmp_path, capfd):
    log = tmp_path / "ipopt.log"
    cases = {
        "output_file": (str(log), "IPOPT would write its log to that file"),
        "option_file_name": (str(tmp_path / "x.opt"), "IPOPT would read options from that file"),
        "file_print_level": (5, "it is the level of output_file's log"),
        "hsllib": (str(tmp_path / "libhsl.so"), "IPOPT would load that library file"),
        "pardisolib": (str(tmp_path / "libp.so"), "IPOPT would load that library file"),
    }
    for name, (value, why) in cases.items():
        assert refusal(two_link, "ipopt", **{name: value}) == (
            f"method 'ipopt': option {name} is refused ({why}): {WHY}")
    assert refusal(two_link, "ipopt", linear_solver="ma77") == (
        "method 'ipopt': linear_solver=ma77 is refused (HSL_MA77 works out of core, writing "
        f"temporary files): {WHY}")
    assert list(tmp_path.iterdir()) == [] and capfd.readouterr().out == ""


def test_every_ipopt_option_naming_a_file_or_library_is_refused():
    table = ipopt_options.option_table()
    assert len(table) > 200 and {"tol", "mu_strategy", "print_level", "sb"} <= set(table)
    for name in table:
        if "file" in name or name.endswith("lib"):
            assert ipopt_options.refusal(name, table) is not None, name
    assert ipopt_options.refusal("mu_strategy", table) is None


def test_a_stray_ipopt_opt_is_not_read(two_link, tmp_path, monkeypatch, capfd):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "ipopt.opt").write_text(f"print_level 5\noutput_file {tmp_path / 'o.txt'}\n")
    r = minimize(two_link, "ipopt", mu_strategy="adaptive")
    assert r.status is Status.CONVERGED
    assert capfd.readouterr().out == "" and sorted(p.name for p in tmp_path.iterdir()) == [
        "ipopt.opt"]


def test_bad_ipopt_options_are_ours_and_ipopt_prints_nothing(two_link, capfd):
    assert refusal(two_link, "ipopt", nosuch_option=1) == (
        "method 'ipopt': nosuch_option is not an option of the installed IPOPT (its options "
        "reference lists them)")
    assert refusal(two_link, "ipopt", mu_strateg="adaptive") == (
        "method 'ipopt': mu_strateg is not an option of the installed IPOPT (its options "
        "reference lists them); did you mean mu_strategy?")
    assert refusal(two_link, "ipopt", mu_strategy="bogus") == (
        "method 'ipopt': IPOPT option mu_strategy must be one of monotone, adaptive, got "
        "'bogus'")
    assert refusal(two_link, "ipopt", print_level=99) == (
        "method 'ipopt': IPOPT option print_level must be an integer with 0 <= print_level "
        "<= 12, got 99")
    assert refusal(two_link, "ipopt", acceptable_iter=3.0) == (
        "method 'ipopt': IPOPT option acceptable_iter must be an integer with 0 <= "
        "acceptable_iter, got 3.0")
    assert refusal(two_link, "ipopt", max_cpu_time="abc") == (
        "method 'ipopt': IPOPT option max_cpu_time must be a real number with 0 < "
        "max_cpu_time, got 'abc'")
    assert capfd.readouterr().out == ""


def test_an_integer_for_a_real_ipopt_option_is_a_float(two_link):
    # IPOPT itself refuses tol=1 ("of type Number, not of type Integer")
    r = minimize(two_link, "ipopt", tol=1e-14, ipopt_tol=1, dual_inf_tol=10)
    assert r.status is Status.CONVERGED
    assert r.stopped_by.startswith("IPOPT's own convergence test (tol 1, dual_inf_tol 10,")


def test_ipopt_log_goes_to_stdout_only_when_asked(two_link, capfd):
    quiet = minimize(two_link, "ipopt")
    assert capfd.readouterr().out == ""
    loud = minimize(two_link, "ipopt", print_level=5)
    out = capfd.readouterr().out
    assert "iter" in out and "objective" in out  # IPOPT's own table, in text mode
    assert loud.nit == quiet.nit and np.array_equal(loud.x, quiet.x)


# ------------------------------------------------------------------ 3. scipy's warnings


class _Rows:
    """Two copies of x0 + x1 = 1: a singular Jacobian, on which trust-constr warns."""

    m = 2
    lower = np.array([1.0, 1.0])
    upper = np.array([1.0, 1.0])

    def values(self, x):
        return np.array([x[0] + x[1]] * 2)

    def jacobian(self, x):
        return self.values(x), scipy.sparse.csr_array(np.ones((2, 2)))

    def hessian(self, x, mult):
        return np.zeros((2, 2))

    def label(self, i):
        return f"copy {i}"


class _Twice:
    """min (x0 − 1)² + (x1 − 2)² on the rows of :class:`_Rows`; ``warn`` makes its f
    issue a warning of ours."""

    n, bandwidth = 2, None

    def __init__(self, warn: bool = False):
        self.x0 = np.zeros(2)
        self.lower, self.upper = np.full(2, -np.inf), np.full(2, np.inf)
        self.constraints = _Rows()
        self.warn = warn

    def fun(self, x):
        if self.warn:
            warnings.warn("ours, from the objective", RuntimeWarning, stacklevel=2)
        return float((x[0] - 1) ** 2 + (x[1] - 2) ** 2)

    def grad(self, x):
        return self.fun(x), np.array([2 * (x[0] - 1), 2 * (x[1] - 2)])

    def hess(self, x, gauss_newton=False):
        return (*self.grad(x), 2.0 * np.eye(2))


SINGULAR = ("scipy trust-constr: UserWarning: Singular Jacobian matrix. Using dense SVD "
            "decomposition to perform the factorizations.")  # fmt: skip


def test_scipy_warnings_are_notes_not_printed(capfd):
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # one printed or raised would fail here
        r = minimize(_Twice(), "scipy_trust_constr", tol=1e-8)
    assert len(r.notes) == 1 and r.notes[0].startswith(SINGULAR), r.notes
    assert r.message.endswith(f"(notes: {r.notes[0]})")
    out = capfd.readouterr()
    assert out.out == "" and out.err == ""


def test_a_warning_of_our_objective_is_not_a_scipy_note():
    with pytest.warns(RuntimeWarning, match="ours, from the objective"):
        r = minimize(_Twice(warn=True), "scipy_trust_constr", tol=1e-8)
    assert all(n.startswith("scipy trust-constr: UserWarning") for n in r.notes), r.notes


# ------------------------------------------------------ 4. AL options, no constraints


def test_al_options_without_constraints_are_unused_and_said_so(two_link, cartpole):
    plain = minimize(two_link, "newton", max_iter=5)
    given = minimize(two_link, "newton", max_iter=5, ctol=1e-3, rho0=2.0,
                     multipliers0=[1.0])  # fmt: skip
    note = "options ctol, multipliers0, rho0 unused: the problem has no constraints"
    assert plain.notes == () and given.notes == (note,)
    assert given.message == f"{plain.message} (notes: {note})"
    assert given.nit == plain.nit and np.array_equal(given.x, plain.x)  # no effect
    one = minimize(two_link, "bfgs", max_iter=3, max_outer=3)
    assert one.notes == ("option max_outer unused: the problem has no constraints",)
    # used on a constrained problem: no note
    assert minimize(cartpole, "newton", max_iter=2, max_outer=1, ctol=1e-3).notes == ()
    for method in ("ipopt", "scipy_trust_constr"):
        r = minimize(two_link, method, max_iter=3, ctol=1e-3)
        assert r.notes == ("option ctol unused: the problem has no constraints",), method


# ------------------------------------------------------------ 5. a broken plugin


def test_a_plugin_that_fails_to_load_is_named_as_one(monkeypatch):
    broken = importlib.metadata.EntryPoint("broken", "no_such_module_for_lienewton:method",
                                           registry.GROUP)  # fmt: skip
    reg = registry.Registry([broken])
    line = ("method 'broken' is registered (no_such_module_for_lienewton:method from unknown "
            "origin) but broken: it failed to load, so it cannot be used: ModuleNotFoundError: "
            "No module "
            "named 'no_such_module_for_lienewton'")  # fmt: skip
    assert reg.failure("broken") == line
    assert reg.failure("broken", "solver") == "solver" + line[len("method"):]
    assert reg.failure("nope") is None
    with pytest.raises(SolverError) as err:
        reg.spec("broken")
    assert str(err.value) == line
    with pytest.raises(SolverError, match=r"^unknown method 'nope'; valid methods: "):
        reg.spec("nope")


def test_the_example_broken_plugin(monkeypatch):
    try:
        dist = importlib.metadata.distribution("lienewton-example-solver")
    except importlib.metadata.PackageNotFoundError:
        pytest.fail("tests/plugin_pkg is not installed: pip install ./tests/plugin_pkg")
    solvers.registry.reload()
    assert registry.load_failure("example_broken", "solver") == (
        "solver 'example_broken' is registered (lienewton_example_solver.broken:SPEC from "
        f"lienewton-example-solver {dist.version}) but broken: it failed to load, so it "
        "cannot be used: "
        "ModuleNotFoundError: No module named 'lienewton_example_solver_missing_dependency'")
    assert registry.load_failure("example_powell") is None
    assert registry.load_failure("newton") is None
