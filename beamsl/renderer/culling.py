"""Contribution culling with a proven bound, for the physically-based product.

For a segment of length L, radius r, power Phi, arc start v0 and nearest distance to the
eye z_min, no pixel can receive more than

    B = sigma_s rho_max Phi G exp(-sigma_t (z_min + v0))

where G bounds k(u) * inv_sin_theta.  That product is the integral of the beam's tube
density along the part of the eye ray inside the beam (docs/geometry.md), so it is at
most k(0) / sin_min, where sin_min is the smallest sin(theta) of any eye ray that reaches
the capsule (seen from a point, the angle between the axis and the direction to a point
on it is monotonic along the axis, so it is reached at an end of the segment, widened by
asin(r / distance)); and for the Epanechnikov tube, whose density peaks at 3/(2 pi r^2),
also at most 3 sqrt(L^2 + 4 r^2) / (2 pi r^2), the longest chord times that peak.  The
box tube's density has no maximum at its wall, so only the first bound holds for it.
Culling changes any pixel by at most the sum of the culled B's that reach it, so the least
contributing segments are culled while the sum of their B's stays within the tolerance:
no pixel changes by more than the tolerance (a per-segment threshold would not say that,
and a loose one culls every beam).  The render reports the sum.  A
shader that defines any output has no such bound, so nothing is culled for it.
"""
from __future__ import annotations

from typing import Any

import numpy as np

from .medium import Medium

KERNEL_PEAK = {"box": 0.5, "epanechnikov": 0.75}  # k(0) * r


def phase_max(medium: Medium) -> float:
    """The largest value of the medium's phase function over all angles."""
    g = abs(medium.g)
    if medium.phase in ("hg", "henyey-greenstein"):
        return (1 - g * g) / (4 * np.pi * (1 - g) ** 3)
    if medium.phase == "schlick":
        return (1 - g * g) / (4 * np.pi * (1 - g) ** 2)
    if medium.phase == "rayleigh":
        return 3 * 2 / (16 * np.pi)
    return 1 / (4 * np.pi)


def contribution_bounds(seg: Any, medium: Medium, kernel: str) -> np.ndarray:
    """Per-segment upper bound (N, 3) of the contribution to any single pixel."""
    start = np.asarray(seg.start, dtype=np.float64)
    d = np.asarray(seg.direction, dtype=np.float64)
    L = np.asarray(seg.length, dtype=np.float64)
    r = np.asarray(seg.radius, dtype=np.float64)
    t = np.clip(-(start * d).sum(1), 0.0, L)  # closest point of the axis to the eye
    zmin = np.maximum(np.linalg.norm(start + t[:, None] * d, axis=1) - r, 0.0)
    sin_min = np.full(len(L), np.inf)
    for q in (start, start + L[:, None] * d):
        dist = np.linalg.norm(q, axis=1)
        with np.errstate(invalid="ignore", divide="ignore"):
            ang = np.arccos(np.clip((q * d).sum(1) / dist, -1.0, 1.0))
            slack = np.arcsin(np.clip(r / dist, 0.0, 1.0))
        lo, hi = np.maximum(ang - slack, 0.0), np.minimum(ang + slack, np.pi)
        sin_min = np.minimum(sin_min, np.minimum(np.sin(lo), np.sin(hi)))
    sin_min = np.where(zmin > 0.0, np.nan_to_num(sin_min, nan=0.0), 0.0)
    k0 = KERNEL_PEAK[kernel] / r
    with np.errstate(divide="ignore"):
        g = k0 / sin_min
    if kernel == "epanechnikov":
        g = np.minimum(g, 3 * np.sqrt(L * L + 4 * r * r) / (2 * np.pi * r * r))
    if medium.bounds is not None:  # no attenuation before the box: drop the eye's share
        zmin = np.zeros_like(zmin)
    att = np.exp(-medium.sigma_t[None, :] * (zmin + np.asarray(seg.v0, np.float64))[:, None])
    return (medium.sigma_s[None, :] * phase_max(medium) * np.asarray(seg.power, np.float64)
            * g[:, None] * att)


def cull(seg: Any, medium: Medium, kernel: str, tolerance: float) -> tuple[np.ndarray, float]:
    """Indices (ascending) of the segments to keep, and the bound (<= ``tolerance``) on
    the error the culled ones add to any pixel."""
    b = contribution_bounds(seg, medium, kernel).max(axis=1)
    order = np.argsort(b, kind="stable")  # NaN and inf bounds sort last: always kept
    total = np.cumsum(b[order])
    n = int(np.searchsorted(total, tolerance, side="right"))
    return np.sort(order[n:]), float(total[n - 1]) if n else 0.0
