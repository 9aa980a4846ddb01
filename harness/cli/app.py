"""The ``lienewton`` command line: the entry point :func:`main` and the parser.

Each subcommand is one function decorated with
:func:`lienewton.harness.cli.common.command` in its own module (``problems``, ``solve``,
``compare``: :mod:`~lienewton.harness.cli.solve`; ``validate``:
:mod:`~lienewton.harness.cli.validate`; the others one module each); the decorator records
its name, help text and arguments, and the function receives the parsed
:class:`argparse.Namespace` and returns an exit code.

Start-up: a command's module, and what it imports (numpy, scipy, numba, MuJoCo, pandas),
is imported only when that command runs.  The top-level parser knows every command from
:data:`COMMAND_MODULES` (name → module, one-line help), so ``lienewton --help`` and
``--version`` import none of them (tests/test_cli.py checks that the table matches what
the modules register).

Errors derived from :class:`lienewton.models.errors.LieNewtonError` are user
mistakes: they are printed as one line ``lienewton: error: <message>`` on
stderr with exit code 2.  With ``--debug`` they are re-raised instead, with
the full traceback.  :class:`lienewton.solvers.SolverError` (bad solver arguments) is
treated the same way.

Exit codes: 0 success, 1 a solve (or refinement) that ended without converging (its
result is still printed) or a ``validate`` verdict FAIL, 2 a user error.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from collections.abc import Sequence

from lienewton import __version__
from lienewton.harness.cli.common import COMMANDS, ERROR_EXIT, INTERRUPTED_EXIT, PROG

# Every command: (its module under lienewton.harness.cli, its one-line help), in the order
# ``--help`` lists them.
COMMAND_MODULES: dict[str, tuple[str, str]] = {
    "problems": ("solve", "list the bundled problems: model, joints, spline, final time"),
    "solve": ("solve", "optimise one problem with one solver and print the result"),
    "compare": ("solve",
                "run several solvers on one problem and print a table like the paper's Table I"),
    "validate": ("validate", "check a plan in MuJoCo: replay, inverse dynamics, J on a finer "
                             "quadrature, and a verdict"),
    "bench": ("bench",
              "benchmark against CasADi+IPOPT, Pinocchio and finite differences; scaling curves"),
    "bench-history": ("bench", "the stored pytest-benchmark ratios run by run; exit 1 if the "
                               "latest run's worsened"),
    "info": ("info", "describe a model file (joints, actuators, equalities, what lienewton "
                     "cannot use), or list the bundled models"),
    "report": ("report", "solve problems with several solvers, validate in MuJoCo, and write a "
                         "report folder"),
    "paper": ("paper", "run the paper's case studies with every solver and write a report folder"),
    "sweep": ("sweep",
              "run a grid of problems x solvers x splines x seeds: CSVs, recording, profiles"),
    "sweep-report": ("sweep_report", "performance and data profiles, summary.md and plots of a "
                                     "sweep's results CSV"),
    "solvers": ("solvers", "list every solver method: origin package, options, what it "
                           "supports, load errors"),
}  # fmt: skip

# Commands that run the compiled kernels: main() compiles them (or loads them from numba's
# cache) before the command starts, so no budget or timing ever includes a compilation.
# ``solve``, ``compare`` and ``validate`` warm up only what their one problem calls: its
# ``build`` does (dynamics.warmup.kernels_for_structure), before any clock starts.
KERNEL_COMMANDS = frozenset({"report", "paper", "sweep", "bench"})
# Commands that never touch MuJoCo: they skip its import (and its warning handler, which
# every other command routes to stderr instead of MUJOCO_LOG.TXT: cli.mujoco_messages).
MUJOCO_FREE = frozenset({"solvers", "bench-history"})


def load_command(name: str):
    """Import the module of command ``name`` (it registers itself) and return its
    :class:`~lienewton.harness.cli.common.Command`."""
    importlib.import_module(f"lienewton.harness.cli.{COMMAND_MODULES[name][0]}")
    return next(c for c in COMMANDS if c.name == name)


def build_parser(loaded: Sequence[str] | None = None) -> argparse.ArgumentParser:
    """The parser: global options plus every command, with the arguments of the commands in
    ``loaded`` (None: all, which imports every command module)."""
    parser = argparse.ArgumentParser(
        prog=PROG,
        description="Newton-type algorithms for dynamics-based robot movement "
        "optimization (Lee et al. 2005).",
    )
    parser.add_argument("--version", action="version", version=f"{PROG} {__version__}")
    parser.add_argument(
        "--debug", action="store_true", help="re-raise errors with a full traceback"
    )
    # Lets --debug also follow the subcommand; SUPPRESS keeps a value given before it.
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument(
        "--debug",
        action="store_true",
        default=argparse.SUPPRESS,
        help="re-raise errors with a full traceback",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    wanted = set(COMMAND_MODULES if loaded is None else loaded)
    for name, (_, text) in COMMAND_MODULES.items():
        p = sub.add_parser(name, help=text, description=text, parents=[common])
        if name in wanted:
            cmd = load_command(name)
            for a in cmd.args:
                p.add_argument(*a.flags, **a.kwargs)
            p.set_defaults(handler=cmd.handler)
    return parser


def _command_of(argv: Sequence[str]) -> str | None:
    """The command named on the command line: the first argument that is not an option
    (the global options take no values)."""
    for a in argv:
        if not a.startswith("-"):
            return a if a in COMMAND_MODULES else None
    return None


def _one_line(exc: BaseException) -> str:
    text = "; ".join(line.strip() for line in str(exc).splitlines() if line.strip())
    return text or type(exc).__name__


# 128 + SIGPIPE, the status a shell gives a command its reader stopped listening to
BROKEN_PIPE_EXIT = 141


def _silence_stdout() -> None:
    """Point file descriptor 1 at the null device, so that the interpreter's final flush
    of a closed pipe raises nothing more (the Python docs' recipe for SIGPIPE)."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError, AttributeError):  # stdout is not a real file
        pass


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the process exit code."""
    argv = list(sys.argv[1:] if argv is None else argv)
    name = _command_of(argv)
    parser = build_parser([] if name is None else [name])
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help, --version, usage errors
        code = exc.code
        return code if isinstance(code, int) else (0 if code is None else ERROR_EXIT)
    # imported here: the command's own imports have been paid for by now
    from lienewton.harness.cli import mujoco_messages
    from lienewton.models.errors import LieNewtonError
    from lienewton.solvers.errors import SolverError

    with mujoco_messages.routed(args.command not in MUJOCO_FREE):
        try:
            if args.command in KERNEL_COMMANDS:
                from lienewton.dynamics import warmup

                warmup.warm_up()
            code = int(args.handler(args))
        except KeyboardInterrupt:  # Ctrl-C (sweep catches its own, keeping its rows)
            mujoco_messages.drop()
            if args.debug:
                raise
            print(f"{PROG}: interrupted", file=sys.stderr)
            return INTERRUPTED_EXIT
        except BrokenPipeError:  # the reader closed stdout (``| head``): stop quietly
            mujoco_messages.drop()
            _silence_stdout()
            return BROKEN_PIPE_EXIT
        except (LieNewtonError, SolverError) as exc:
            mujoco_messages.drop()
            if args.debug:
                raise
            print(f"{PROG}: error: {_one_line(exc)}", file=sys.stderr)
            return ERROR_EXIT
        mujoco_messages.flush()
        return code


if __name__ == "__main__":
    raise SystemExit(main())
