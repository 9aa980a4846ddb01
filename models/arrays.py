"""Arrays given through the Python API, read without coercion: one check of "real
numbers" for the plan x (the objective, ``validate``) and ``multistart``'s scale, so that a
string, a bool, an object or a scalar is refused the same way everywhere."""

from __future__ import annotations

from typing import Any

import numpy as np


def real_array(value: Any, where: str, expected: str, error: type[Exception]) -> np.ndarray:
    """``value`` (an array, list or tuple of ints or floats) as a float array of its own
    shape; anything else raises ``error(f"{where}: got {what}, expected {expected}")``
    (bools, strings and objects included: nothing is converted). Callers check the shape.
    """
    a = np.asarray(value) if isinstance(value, np.ndarray | list | tuple) else None
    if a is None or a.dtype.kind not in "fiu":
        got = type(value).__name__ if a is None else f"an array of dtype {a.dtype}"
        raise error(f"{where}: got {got}, expected {expected}")
    return a.astype(float)
