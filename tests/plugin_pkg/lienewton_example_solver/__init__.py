"""scipy's Powell search as a lienewton method (the recipe of docs/own_solver.md)."""

import numpy as np
from scipy.optimize import Bounds, minimize

from lienewton.solvers import MethodSpec, SolverError, Status, Tracker


def check(options):  # the values, before any run: a sweep calls it when its file is read
    xtol = options.get("xtol", 1e-4)
    if isinstance(xtol, bool) or not isinstance(xtol, int | float) or not 0 < xtol < 1:
        raise SolverError(f"method 'example_powell': xtol must be in (0, 1), got {xtol!r}")


def powell(problem, x0=None, *, tol=1e-2, max_iter=1000, criterion="absolute",
           max_time=None, callback=None, output=None, xtol=1e-4):
    """Powell's search on J (scipy); our gradient only for the stopping test."""
    check({"xtol": xtol})
    t = Tracker(problem, x0, method="example_powell", tol=tol, max_iter=max_iter,
                criterion=criterion, max_time=max_time, callback=callback, output=output)
    last = {}

    def record(x):  # book one iterate; stop scipy when the Tracker says so
        f, g = t.grad(x)
        status = t.record(x, f, g, float(np.linalg.norm(x - last.get("x", x))))
        last.update(x=x.copy(), f=f, g=g, status=status)
        if status is not None:
            raise StopIteration

    def loop():
        try:
            record(t.x0)
            res = minimize(t.fun, t.x0, method="Powell", bounds=Bounds(t.box.lower, t.box.upper),
                           callback=lambda intermediate_result: record(intermediate_result.x),
                           options={"xtol": xtol, "maxiter": max_iter})
            status = Status.CONVERGED if res.success else Status.MAX_ITER  # Powell's own end
        except StopIteration:  # at x0
            status = None
        return t.finish(last["x"], last["f"], last["g"], last["status"] or status)

    return t.run(loop)


SPEC = MethodSpec("example_powell", powell, options={"xtol"},
                  supports={"bounds", "banded_hessian", "dense_hessian", "gradient"},
                  needs={"fun", "grad"}, check_options=check)
