"""Command-line harness: the ``lienewton`` console script and ``python -m lienewton``."""

from lienewton import __version__

__all__ = ["__version__"]
