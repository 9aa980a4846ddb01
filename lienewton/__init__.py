"""lienewton: Newton-type algorithms for dynamics-based robot movement optimization.

The one import name of the distribution.  Its four layers live in the repository's
top-level folders and are installed under this name (``pyproject.toml``,
``[tool.setuptools.package-dir]``), each importing only those below it:

- :mod:`lienewton.models` (``models/``): the robot description, MJCF/URDF loading,
  problem files and the bundled models; imports none of ours.
- :mod:`lienewton.solvers` (``solvers/``): generic optimisation on an ``Objective``
  protocol, with its banded linear algebra; imports none of ours.
- :mod:`lienewton.dynamics` (``dynamics/``): the Lie-group recursions, loops,
  actuation, the B-spline transcription and the objective; imports models and solvers.
- :mod:`lienewton.harness` (``harness/``): the command line, validation, reports,
  sweeps and benchmarks; on top.
"""

__version__ = "0.1.0"
