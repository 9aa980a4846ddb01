"""Input checks shared by the public dynamics functions."""

from __future__ import annotations

import numpy as np

from lienewton.models.errors import InputError
from lienewton.models.model import Model


def check_state(model: Model, **arrays: np.ndarray | None) -> tuple[list[np.ndarray], bool]:
    """Validate named (T, n) or (n,) arrays and return them as (T, n) float arrays.

    Args:
        model: the model, for n.
        **arrays: name -> array; ``None`` entries are returned as ``None``.
    Returns:
        The arrays as C-contiguous float64 (T, n), and whether the inputs
        were single samples of shape (n,).
    Raises:
        InputError: naming the argument, on wrong shape, mismatched T,
            non-numeric or non-finite values.
    """
    n = model.n
    out, ndim, T = [], None, None
    for name, a in arrays.items():
        if a is None:
            out.append(None)
            continue
        try:
            arr = np.asarray(a, dtype=float)
        except (TypeError, ValueError):
            raise InputError(f"{name}: expected a numeric array, got {type(a).__name__}") from None
        if arr.ndim not in (1, 2) or arr.shape[-1] != n:
            raise InputError(
                f"{name}: shape {arr.shape}, expected (T, {n}) or ({n},) for model "
                f"{model.name!r} with {n} joints"
            )
        if ndim is None:
            ndim = arr.ndim
        elif arr.ndim != ndim:
            raise InputError(f"{name}: has {arr.ndim} dimensions, the other arguments have {ndim}")
        arr = np.ascontiguousarray(arr.reshape(-1, n))
        if T is None:
            T = arr.shape[0]
        elif arr.shape[0] != T:
            raise InputError(f"{name}: {arr.shape[0]} samples, the other arguments have {T}")
        bad = ~np.isfinite(arr)
        if bad.any():
            t, k = np.argwhere(bad)[0]
            raise InputError(
                f"{name}: non-finite value {arr[t, k]} at sample {t}, joint "
                f"{model.joint_names[k]!r}; expected finite numbers"
            )
        out.append(arr)
    return out, ndim == 1
