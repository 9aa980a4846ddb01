"""What a `lienewton paper --quick` report's results must show, for tests/test_paper.py (the
run in-process, on a warm compile cache) and tests/test_cold_start.py (the same run in a
subprocess on an empty one): the same checks hold for both."""

from __future__ import annotations

import math
from pathlib import Path

import pandas as pd
from regression import TWO_LINK_J, TWO_LINK_NEWTON_NIT

from lienewton.harness.cli import paper as paper_cmd

NEWTON_J = TWO_LINK_J.value  # the two-link optimum (tests/regression.py)


def check_results(out: Path) -> None:
    """Every problem solved by Newton to its optimum, BFGS where it converges at a minimum no
    higher, steepest descent stopped by a limit without claiming convergence; out: the
    report folder."""
    df = pd.read_csv(out / "results.csv")
    assert list(df.problem.unique()) == list(paper_cmd.PAPER_PROBLEMS)
    tl = df[df.problem == "two_link"].set_index("solver")
    assert list(tl.index) == list(paper_cmd.QUICK_SOLVERS)
    assert tl.loc["newton", "status"] == "converged" and tl.loc["newton", "converged"]
    assert math.isclose(tl.loc["newton", "cost"], NEWTON_J, rel_tol=1e-6)
    # 10 iterations to ‖g‖ < 1e-2 (9 before the scale-relative Cholesky shift)
    pin = TWO_LINK_NEWTON_NIT
    assert tl.loc["newton", "iterations"] == pin.value, pin.explain(tl.loc["newton", "iterations"])
    assert math.isclose(tl.loc["bfgs", "cost"], NEWTON_J, rel_tol=1e-6)
    assert tl.loc["newton", "grad_norm"] < 1e-2 and tl.loc["bfgs", "grad_norm"] < 1e-2
    # steepest descent stops at its iteration limit, never "converged": its 1000 iterations
    # (MAX_ITER) stay above the optimum with |g| above the test (J = 64.377, 3.0 % above,
    # measured after the shared Armijo search); a budget stop earlier
    sd = tl.loc["steepest_descent"]
    assert sd.status in ("max_iter", "budget_exhausted") and not sd.converged
    assert sd.cost > NEWTON_J * (1 + 1e-3) and sd.grad_norm >= 1e-2
    for name in ("closed_chain", "rower"):
        rows = df[df.problem == name].set_index("solver")
        assert list(rows.index) == list(paper_cmd.QUICK_SOLVERS)
        assert rows.loc["newton", "status"] == "converged"
        assert rows.loc["newton", "grad_norm"] < 1e-2
        # steepest descent never claims a convergence it did not reach
        assert rows.loc["steepest_descent", "converged"] == (
            rows.loc["steepest_descent", "grad_norm"] < 1e-2
        )
        if rows.loc["bfgs", "converged"] and name == "rower":
            assert math.isclose(rows.loc["bfgs", "cost"], rows.loc["newton", "cost"],
                                rel_tol=1e-5)  # fmt: skip
        elif rows.loc["bfgs", "converged"]:
            # closed_chain has two local minima: BFGS reaches the lower one, J = 80.12, and
            # Newton the other, 92.43 (tests/test_solvers_hygiene.py checks both)
            assert rows.loc["bfgs", "cost"] <= rows.loc["newton", "cost"] * (1 + 1e-9)
    it = pd.read_csv(out / "iterations.csv")
    assert len(it[(it.problem == "two_link") & (it.solver == "newton")]) == 11
