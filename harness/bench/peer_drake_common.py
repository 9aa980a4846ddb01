"""What both Drake peer scripts share (``peer_drake_script.py``, ``peer_drake_swingup_script.py``).

The scripts run as plain ``python <script> < spec.json`` in the peers' environment, which has
no lienewton: they import this module as ``peer_drake_common`` from their own directory
(``sys.path[0]``). It imports only the standard library and numpy.
"""

import json
import re
import sys
from collections.abc import Callable
from importlib import metadata

import numpy as np


def versions() -> dict:
    """The peer's library versions, {distribution: version}."""
    out = {}
    for dist in ("drake", "numpy"):
        try:
            out[dist] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            out[dist] = "not installed"
    return out


def interp(t_src, values, t):
    """Columns of ``values`` (T, k) at times ``t``, linear in time."""
    values = np.asarray(values, float)
    return np.column_stack([np.interp(t, t_src, values[:, j]) for j in range(values.shape[1])])


def ipopt_iterations(path: str) -> int | None:
    """IPOPT's iteration count from its output file, None if it cannot be read."""
    try:
        text = open(path).read()
    except OSError:
        return None
    found = re.findall(r"Number of Iterations\.+:\s*(\d+)", text)
    return int(found[-1]) if found else None


def collocation(plant, ctx, spec: dict, perm):
    """(DirectCollocation, its program, our (q, v) → the plant's state order) for
    ``spec``'s N equal intervals of t_f, with the start and end states fixed."""
    from pydrake.planning import DirectCollocation

    n = plant.num_velocities()
    N, t_f = int(spec["N"]), float(spec["t_f"])
    h = t_f / N
    dc = DirectCollocation(plant, ctx, num_time_samples=N + 1, minimum_time_step=h,
                           maximum_time_step=h,
                           input_port_index=plant.get_actuation_input_port().get_index())
    dc.AddEqualTimeIntervalsConstraints()
    prog = dc.prog()

    def to_plant(z):
        z = np.asarray(z, float)
        out = np.zeros(2 * n)
        out[perm], out[n + perm] = z[:n], z[n:]
        return out

    x0, xf = to_plant(spec["x0"]), to_plant(spec["xf"])
    prog.AddBoundingBoxConstraint(x0, x0, dc.initial_state())
    prog.AddBoundingBoxConstraint(xf, xf, dc.final_state())
    return dc, prog, to_plant


def initial_guess(dc, spec: dict, to_plant, inputs: Callable[[np.ndarray], np.ndarray]):
    """Set ``spec["initial"]``'s states (linear in time at the N + 1 samples) and
    ``inputs(t)`` ((k, N + 1), the plant's input order) as the initial trajectory; returns
    the sample times."""
    from pydrake.trajectories import PiecewisePolynomial

    N, t_f = int(spec["N"]), float(spec["t_f"])
    init = spec["initial"]
    t = np.linspace(0.0, t_f, N + 1)
    qi, vi = interp(init["t"], init["q"], t), interp(init["t"], init["v"], t)
    X = np.array([to_plant(np.r_[qi[k], vi[k]]) for k in range(N + 1)]).T
    dc.SetInitialTrajectory(PiecewisePolynomial.FirstOrderHold(t, inputs(t)),
                            PiecewisePolynomial.FirstOrderHold(t, X))
    return t


def solve_ipopt(prog, spec: dict):
    """(result, solve seconds, IPOPT's iteration count) of Drake's IpoptSolver with
    ``spec``'s tol and max_iter, its output read back from a temporary file."""
    import os
    import tempfile
    import time

    from pydrake.solvers import IpoptSolver, SolverOptions

    options = SolverOptions()
    fd, log = tempfile.mkstemp(suffix=".ipopt.txt")
    os.close(fd)
    ipopt = IpoptSolver().solver_id()
    for key, value in (("tol", float(spec["tol"])), ("max_iter", int(spec["max_iter"])),
                       ("print_level", 0), ("output_file", log), ("file_print_level", 3)):
        options.SetOption(ipopt, key, value)
    solver = IpoptSolver()
    t0 = time.perf_counter()
    result = solver.Solve(prog, None, options)
    solve_s = time.perf_counter() - t0
    iterations = ipopt_iterations(log)
    os.unlink(log)
    return result, solve_s, iterations


def status(result) -> str:
    """"converged", or Drake's own word for the solver's end."""
    if result.is_success():
        return "converged"
    return result.get_solver_details().ConvertStatusToString()


def run(check: Callable[[dict], dict], solve: Callable[[dict], dict]) -> None:
    """The scripts' main: the spec from stdin, the answer (with ``versions``) to stdout."""
    spec = json.load(sys.stdin)
    out = check(spec) if spec["mode"] == "check" else solve(spec)
    out["versions"] = versions()
    json.dump(out, sys.stdout)
