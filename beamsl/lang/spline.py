"""``spline(basis, t, knots)``: RSL/OSL-style 1D splines (float64 reference of runtime/spline.cl).

Every basis takes at least 4 knots (the RSL rule, also for linear and constant) and splits
t in [0, 1] (clamped; NaN reads as 0) into ``n - 3`` equal segments; segment ``k`` reads
knots ``k .. k+3``:

- ``catmull-rom``: interpolates knots[1] .. knots[n-2]; knots[0] and knots[n-1] only
  shape the end tangents.
- ``linear``: straight lines through knots[1] .. knots[n-2] (ends unused).
- ``constant``: segment k holds knots[k+1] (as OSL does), so t = 1 gives knots[n-3].
- ``monotone-cubic``: Hermite through knots[1] .. knots[n-2] with Fritsch-Carlson
  monotone tangents in their local harmonic-mean form (Fritsch & Butland; the PCHIP rule):
  a knot's tangent is 0 where the neighbouring secants differ in sign, else
  ``2 d0 d1 / (d0 + d1)``.  Each segment stays between its two knots: no overshoot.
- ``bspline``: uniform cubic B-spline over all knots, approximating (not interpolating).

Colour splines are evaluated per component by the caller.
"""
from __future__ import annotations

from typing import Sequence

import numpy as np
from numpy.typing import ArrayLike

from ..base.diagnostics import BeamslError

CATMULL_ROM = 0
BSPLINE = 1
LINEAR = 2
CONSTANT = 3
MONOTONE_CUBIC = 4
BASES: dict[str, int] = {
    "catmull-rom": CATMULL_ROM,
    "bspline": BSPLINE,
    "linear": LINEAR,
    "constant": CONSTANT,
    "monotone-cubic": MONOTONE_CUBIC,
}
_MIN_KNOTS = 4


def basis_code(basis: str) -> int:
    """The device code of a basis name; BeamslError if unknown."""
    code = BASES.get(basis)
    if code is None:
        raise BeamslError(f"unknown spline basis {basis!r}; use one of {', '.join(BASES)}")
    return code


def min_knots(basis: str) -> int:
    """Fewest knots ``basis`` accepts (4 for every basis: one segment needs 4)."""
    basis_code(basis)
    return _MIN_KNOTS


def _knots(basis: str, knots: Sequence[float] | np.ndarray) -> np.ndarray:
    try:
        k = np.asarray(knots, dtype=np.float64)
    except (TypeError, ValueError) as e:
        raise BeamslError(f"spline knots must be numbers: {e}") from None
    if k.ndim != 1:
        raise BeamslError(f"spline knots must be a flat sequence, got shape {k.shape}")
    need = min_knots(basis)
    if k.size < need:
        raise BeamslError(f"spline basis {basis!r} needs at least {need} knots, got {k.size}")
    return k


def _harmonic(d0: np.ndarray, d1: np.ndarray) -> np.ndarray:
    same = d0 * d1 > 0.0
    with np.errstate(divide="ignore", invalid="ignore"):
        m = 2.0 * d0 * d1 / (d0 + d1)
    return np.where(same, m, 0.0)


def spline(basis: str, t: ArrayLike, knots: Sequence[float] | np.ndarray) -> np.ndarray:
    """Evaluate the ``basis`` spline through ``knots`` at parameters ``t`` (any shape), float64."""
    code = basis_code(basis)
    k = _knots(basis, knots)
    nseg = k.size - 3
    t = np.asarray(t, dtype=np.float64)
    x = np.fmin(np.fmax(t, 0.0), 1.0) * nseg
    seg = np.minimum(np.floor(x), nseg - 1).astype(np.int64)
    u = x - seg
    p0, p1, p2, p3 = k[seg], k[seg + 1], k[seg + 2], k[seg + 3]
    if code == CONSTANT:
        return p1 * np.ones_like(u)
    if code == LINEAR:
        return p1 + u * (p2 - p1)
    if code == CATMULL_ROM:
        c3 = 0.5 * (-p0 + 3.0 * p1 - 3.0 * p2 + p3)
        c2 = 0.5 * (2.0 * p0 - 5.0 * p1 + 4.0 * p2 - p3)
        c1 = 0.5 * (p2 - p0)
        return ((c3 * u + c2) * u + c1) * u + p1
    if code == BSPLINE:
        c3 = (-p0 + 3.0 * p1 - 3.0 * p2 + p3) / 6.0
        c2 = (3.0 * p0 - 6.0 * p1 + 3.0 * p2) / 6.0
        c1 = (p2 - p0) * 0.5
        c0 = (p0 + 4.0 * p1 + p2) / 6.0
        return ((c3 * u + c2) * u + c1) * u + c0
    d0, d1, d2 = p1 - p0, p2 - p1, p3 - p2
    m1, m2 = _harmonic(d0, d1), _harmonic(d1, d2)
    c2 = 3.0 * d1 - 2.0 * m1 - m2
    c3 = m1 + m2 - 2.0 * d1
    return p1 + u * (m1 + u * (c2 + u * c3))
