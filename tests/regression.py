"""Regression pins: numbers our own code produced, in one table, each with its source.

A pin proves nothing by itself: the tests' evidence is what they compare with something we
did not write (MuJoCo, Pinocchio, scipy, CasADi, central differences) and the relations they
check (solvers agree, KKT holds, the refinement converges).  A pin shows a change at once,
as scipy's test_optimize pins its evaluation counts ("don't allow them to increase"): a
count is an upper bound, J a value to a stated relative tolerance.  Re-pin only with a
reason, and record it beside the number.

Source of every pin: the command that measured it, and the BLAS kernels it was measured on.
Counts of the quasi-Newton and modified-Newton methods move with the kernel numpy's OpenBLAS
runs (the summation order of its products), which OpenBLAS picks by CPU: "Haswell" (AVX2, an
AMD EPYC's, or an Intel's under ``OPENBLAS_CORETYPE=Haswell``) or "SkylakeX" (AVX-512, an
Intel Xeon's); :func:`blas_kernel` (threadpoolctl, as ``numpy.show_runtime()``) tells which
one runs.  Where the kernels (or the CPUs of one kernel) disagree, the pin is the largest
count measured and ``kernels`` gives each.  J agrees across kernels to 1e-10 relative.

The README and the docs pages quote some of these numbers; ``tests/test_readme*.py`` check
the pages against the same entries.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

# The commands below, in full (run from the repository root with the test venv's python):
SOLVE = ("build(load_problem(NAME)).objective, then solvers.minimize(obj, METHOD) at the "
         "defaults (tol 1e-2, absolute criterion)")  # fmt: skip
ROSENBROCK = "solvers.minimize(Rosenbrock(10), METHOD, tol=1e-8) (lienewton.solvers.problems)"


@dataclass(frozen=True)
class Pin:
    """One pinned number.

    Attributes:
        value: the number (a count is an upper bound; J a value, compared at the tolerance
            the test states), or a tuple of them.
        command: how it was measured.
        kernels: the BLAS kernels (numpy's OpenBLAS architecture) and CPUs it was measured
            on, with the value on each where they differ.
    """

    value: Any
    command: str
    kernels: str

    def explain(self, got: Any) -> str:
        """An assertion message: what ran, on which kernel, against the pin and its source."""
        return (f"got {got!r} on BLAS kernel {blas_kernel()}; pinned {self.value!r}, "
                f"measured by {self.command} on {self.kernels}")  # fmt: skip


def blas_kernel() -> str:
    """The kernel numpy's OpenBLAS runs here ("Haswell", "SkylakeX", ...), or "unknown"."""
    try:
        import numpy  # noqa: F401  (loads the OpenBLAS threadpoolctl inspects)
        from threadpoolctl import threadpool_info
    except ImportError:
        return "unknown"
    found = {i.get("architecture") for i in threadpool_info() if i.get("user_api") == "blas"}
    return ", ".join(sorted(str(a) for a in found)) or "unknown"


# measured the same on SkylakeX (an Intel Xeon, issues 13-14) and on Haswell (an AMD EPYC,
# issue 23)
BOTH = "SkylakeX (Intel Xeon) and Haswell (AMD EPYC), the same"

# --- the bundled problems at the defaults ----------------------------------------------------

# Newton's optimum J (to 1e-9 relative), Newton's iterations and factorisations, BFGS's
# iterations (issue 13; before it: two_link 9, 55, 67; closed_chain 9, 66, 49; rower 29,
# 339, 349; rower_ranges 27, 130, 347).
BUNDLED = {
    "two_link": Pin((62.52228788981478, 10, 49, 32), SOLVE, BOTH),
    "closed_chain": Pin((92.42733224860616, 9, 43, 39), SOLVE, BOTH),
    "rower": Pin((7626.791751720554, 30, 91, 133), SOLVE,
                 "Newton (nit, nfact): Haswell 28, 89 (an Intel Xeon under OPENBLAS_CORETYPE, and "
                 "an AMD EPYC in issue 23), 30, 91 (another AMD EPYC); SkylakeX 29, 90 (an "
                 "Intel Xeon); BFGS 133 on both kernels"),
    "rower_ranges": Pin((12529.083661240235, 30, 82, 108), SOLVE,
                        "BFGS: Haswell 101 (an AMD Zen, issue 13) and 105 (an AMD EPYC, "
                        "issue 23), SkylakeX 108 (an Intel Xeon); Newton the same on both"),
}  # fmt: skip
TWO_LINK_J = Pin(BUNDLED["two_link"].value[0], SOLVE + " with NAME two_link, METHOD newton",
                 BOTH)  # fmt: skip
TWO_LINK_NEWTON_NIT = Pin(BUNDLED["two_link"].value[1], TWO_LINK_J.command, BOTH)

# The two-link's continuous optimum J* (the Richardson estimate of the refinement by knot
# insertion, docs/results.md), compared at 0.01 absolute (the estimate at rtol 1e-3 or 1e-4).
TWO_LINK_J_STAR = Pin(60.79876482, "lienewton solve two_link --solver newton --refine 1e-6",
                      "SkylakeX (Intel Xeon; docs/results.md) and Haswell (AMD EPYC, issue 23: "
                      "60.7988 at rtol 1e-4)")  # fmt: skip

# The closed chain's second, lower minimum, which BFGS reaches from the bundled x0 (its
# N&W eq. 3.60 first trial), and BFGS's iterations with unit first trials, which reach
# Newton's (tests/test_solvers_hygiene.py).
CLOSED_CHAIN_BFGS_J = Pin(80.1203516, SOLVE + " with NAME closed_chain, METHOD bfgs", BOTH)
CLOSED_CHAIN_BFGS_NIT = Pin(39, CLOSED_CHAIN_BFGS_J.command, BOTH)
CLOSED_CHAIN_UNIT_BFGS_NIT = Pin(21, CLOSED_CHAIN_BFGS_J.command + ', initial_step="unit"',
                                 BOTH)  # fmt: skip

# The two-link with bounds that cut through its optimum (tests/test_two_link.py): every
# method's J to 1e-9.
TWO_LINK_BOUNDED_J = Pin(160.977496372599,
                         "solvers.minimize(obj, METHOD, tol=1e-6, max_iter=20000) on "
                         "load_problem('two_link').replace(bounds={'shoulder': (-100.0, 10.0), "
                         "'elbow': (-10.0, 95.0)})", BOTH)  # fmt: skip

# --- problems the docs pages walk through (tests/test_readme.py) -----------------------------

# docs/problem_format.md's four-bar: Newton's J (to 1e-6) and iterations.
FOURBAR = Pin((1.3041428, 3), "the page's fourbar.xml and fourbar.toml, minimize(obj, "
              "'newton') at the defaults", BOTH)  # fmt: skip
# The ARX5 (models/robots/arx5.toml; README tour, docs/robots.md): `lienewton solve` prints
# these iterations and J (its 10 significant digits).
# (at relative 1e-6, solve's default for any file but the paper's problems)
ARX5 = Pin((14, "61.22235583"), "lienewton solve models/robots/arx5.toml", BOTH)

# --- validation: the drifting arms (tests/test_tracking.py) ---------------------------------

# The open-loop replay's drift (rad, at 2 ms) of Newton's plan (tol 1e-6 relative) for the arms
# whose optimum is unstable, with a longer t_f so that the motion has time to diverge; the
# windowed replay decides their verdict.  The divergence amplifies the plan's last bits: on
# one AMD EPYC, its default Haswell kernel and SkylakeX and Sandybridge (OPENBLAS_CORETYPE)
# differ by up to 1.9e-5 relative (panda_urdf), so the test compares at 1e-3 (it was 5 %
# against 2-3 figures).  docs/validation.md quotes them rounded (1.1, 7.42 rad).
DRIFT = ("V.validate(build(load_problem('models/robots/NAME.toml').replace(t_f=T_F)), x) of "
         "Newton's x (tol 1e-6, relative): .replay.error")  # fmt: skip
DRIFTING = {  # name: (t_f, drift), measured on Haswell; SkylakeX and Sandybridge as given
    "arx5": Pin((3.0, 1.0971454205879563), DRIFT,
                "Haswell; SkylakeX 1.0971450063, Sandybridge 1.0971458543"),
    "panda_urdf": Pin((4.0, 3.954940709809481), DRIFT,
                      "Haswell; SkylakeX 3.9548727371, Sandybridge 3.9548948894"),
    "ur5_urdf": Pin((4.0, 7.4152067882406625), DRIFT,
                    "Haswell; SkylakeX 7.4152074850, Sandybridge 7.4152092821"),
}
# robosuite 1.5.2's own arms (tests/test_tracking.py's motions of them): the same drift,
# kernels differing by up to 5.6e-7 relative
DRIFTING_ROBOSUITE = {
    "iiwa": Pin(4.568631127957848, DRIFT.replace("models/robots/NAME.toml", "rs_iiwa.toml"),
                "Haswell; SkylakeX 4.5686295685, Sandybridge 4.5686278478"),
    "ur5e": Pin(4.652916721152154, DRIFT.replace("models/robots/NAME.toml", "rs_ur5e.toml"),
                "Haswell; SkylakeX 4.6529172994, Sandybridge 4.6529146788"),
}

# --- the extended Rosenbrock function, N = 10, from the standard start -----------------------

# method: (nit, nfev, ngev, nhev), each an upper bound (tests/test_solvers.py, which gives
# the history of each re-pin).
ROSENBROCK_COUNTS = {
    "steepest_descent": Pin((500, 510, 501, 0), ROSENBROCK,
                            "stops at max_iter; nfev 510 SkylakeX, 509 Haswell"),
    "newton": Pin((25, 33, 0, 26), ROSENBROCK, BOTH),
    "bfgs": Pin((75, 0, 94, 0), ROSENBROCK, "Haswell (75, 0, 91, 0); SkylakeX (75, 0, 94, 0)"),
    "fd_newton": Pin((25, 33, 546, 26), ROSENBROCK, BOTH),
    "fd_newton_f": Pin((26, 2086, 0, 27), ROSENBROCK, BOTH),
    "fd_bfgs": Pin((122, 5440, 259, 0), ROSENBROCK,
                   "Haswell (120, 3087, 147, 0); SkylakeX (122, 5440, 259, 0)"),
}  # fmt: skip
# The same with numpy's OpenBLAS held to its AVX2 kernel (OPENBLAS_CORETYPE=Haswell): exact
# on any x86 machine.
ROSENBROCK_COUNTS_HASWELL = {
    "bfgs": Pin((75, 0, 91, 0), ROSENBROCK + " under OPENBLAS_CORETYPE=Haswell",
                "Haswell on an AMD EPYC and on an Intel Xeon"),
    "fd_bfgs": Pin((120, 3087, 147, 0), ROSENBROCK + " under OPENBLAS_CORETYPE=Haswell",
                   "Haswell on an AMD EPYC and on an Intel Xeon"),
}  # fmt: skip
# BFGS on the chained Rosenbrock, N = 30, at its default max_iter (200·N): above 200, so the
# default is what lets it converge.
ROSENBROCK_CHAINED_30_BFGS_NIT = Pin(
    227, "solvers.minimize(Rosenbrock(30, chained=True), 'bfgs', tol=1e-8)", BOTH)
