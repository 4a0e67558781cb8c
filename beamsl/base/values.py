"""Checking the values a generator is given (from a scene file or from Python): each
refusal is a BeamslError naming the field, and ``where`` the file or light it came from."""
from __future__ import annotations

import math

import numpy as np

from ..base.diagnostics import BeamslError


def shown(value: object) -> str:
    """``value`` as a message shows it: its repr, cut to 60 characters."""
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def is_real(value: object) -> bool:
    """A Python or NumPy int or float, not a bool."""
    return isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(
        value, (bool, np.bool_))


def vec3(value: object, field: str, where: str | None, limit: float | None = None
         ) -> np.ndarray:
    """3 finite numbers as (3,) float64, each of magnitude at most ``limit`` if given."""
    try:
        if np.asarray(value).dtype.kind in "bUSVMmO":  # bools, strings, dates, objects
            raise TypeError
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError, OverflowError):
        raise BeamslError(f"'{field}' must be 3 numbers, got {shown(value)}", where) from None
    if arr.shape != (3,):
        raise BeamslError(f"'{field}' must be 3 numbers, got shape {arr.shape}", where)
    for k in range(3):
        if not math.isfinite(arr[k]):
            raise BeamslError(f"'{field}[{k}]' is not finite ({arr[k]})", where)
        if limit is not None and abs(arr[k]) > limit:
            raise BeamslError(f"'{field}[{k}]' ({arr[k]}) is beyond the coordinate limit "
                              f"{limit:g}", where)
    return arr


def _real(value: object, field: str, where: str | None) -> float:
    try:
        if not is_real(value):
            raise TypeError
        return float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError, OverflowError):
        raise BeamslError(f"'{field}' must be a number, got {shown(value)}", where) from None


def number(value: object, field: str, where: str | None) -> float:
    """A finite number."""
    x = _real(value, field, where)
    if not math.isfinite(x):
        raise BeamslError(f"'{field}' is not finite ({x})", where)
    return x


def positive(value: object, field: str, where: str | None) -> float:
    """A finite number > 0."""
    x = _real(value, field, where)
    if not math.isfinite(x) or x <= 0.0:
        raise BeamslError(f"'{field}' must be finite and > 0, got {x}", where)
    return x


def check_bounds(bounds: object, where: str | None) -> tuple[np.ndarray, np.ndarray]:
    """``bounds`` (min, max) as two (3,) arrays with min < max on every axis."""
    try:
        lo_raw, hi_raw = bounds  # type: ignore[misc]
    except (TypeError, ValueError):
        raise BeamslError(f"'bounds' must be (min, max), two points, got {shown(bounds)}",
                          where) from None
    lo = vec3(lo_raw, "bounds min", where)
    hi = vec3(hi_raw, "bounds max", where)
    for k in range(3):
        if not lo[k] < hi[k]:
            raise BeamslError(f"'bounds' min[{k}] ({lo[k]}) must be < max[{k}] ({hi[k]})",
                              where)
    return lo, hi
