"""All-pairs NumPy renderer of the physically-based Beam x Beam 1D estimate (Equation 3).

A second, independent implementation of the per-pair sample of docs/geometry.md,
vectorised over a chunk of pixels x every beam.  Pairs whose lines pass a radius or more
apart are dropped first (u is never below that gap, so they cannot hit): only candidates
pay for the interval test and the shading.
"""
from __future__ import annotations

import time
from typing import Any

import numpy as np

from . import Medium, PeerResult, as_beam_arrays, as_camera_rays

_PARALLEL_EPS = 1e-12


def _phase(medium: Medium, cos_theta: np.ndarray) -> np.ndarray:
    if medium.phase_code == 0:
        return np.full_like(cos_theta, 1.0 / (4.0 * np.pi))
    g = medium.g
    x = 1.0 + g * g - 2.0 * g * cos_theta
    return (1.0 - g * g) / (4.0 * np.pi * x * np.sqrt(x))


def _kernel(medium: Medium, u: np.ndarray, r: np.ndarray) -> np.ndarray:
    if medium.kernel_code == 0:
        return 0.5 / r
    x = u / r
    return 0.75 / r * (1.0 - x * x)


def _shade_chunk(a: np.ndarray, tmax: np.ndarray, w: np.ndarray, d: np.ndarray,
                 length: np.ndarray, radius: np.ndarray, power: np.ndarray, medium: Medium,
                 dtype: type) -> np.ndarray:
    """Radiance (P,3) of P rays (a: (P,3) unit, tmax: (P,)) from all M beams."""
    ax, ay, az = (a[:, k:k + 1] for k in range(3))
    dx, dy, dz = (d[None, :, k] for k in range(3))
    cos_ad = ax * dx + ay * dy + az * dz
    # cross(a, d) = cross(a -+ d, d): the small difference keeps near-parallel sines exact
    sgn = np.where(cos_ad < 0.0, -1.0, 1.0)
    ex, ey, ez = ax - sgn * dx, ay - sgn * dy, az - sgn * dz
    cx = ey * dz - ez * dy
    cy = ez * dx - ex * dz
    cz = ex * dy - ey * dx
    sin2 = cx * cx + cy * cy + cz * cz
    sin_t = np.sqrt(sin2)
    # u >= the distance between the two lines, |w . c| / sin_t, so pairs whose lines are
    # a radius apart or more cannot hit: drop them before the interval work.
    line_gap = np.abs(w[None, :, 0] * cx + w[None, :, 1] * cy + w[None, :, 2] * cz)
    pi, bi = np.nonzero((line_gap < radius[None, :] * sin_t) | (sin_t <= _PARALLEL_EPS))
    cx, cy, cz = cx[pi, bi], cy[pi, bi], cz[pi, bi]
    sin2, sin_t, ca = sin2[pi, bi], sin_t[pi, bi], cos_ad[pi, bi]
    ap, wb, db = a[pi], w[bi], d[bi]
    r, L = radius[bi], length[bi]
    m = np.cross(wb, db)
    dw = np.einsum("nk,nk->n", db, wb)
    with np.errstate(divide="ignore", invalid="ignore"):
        skew = sin_t > _PARALLEL_EPS
        t_star = (m[:, 0] * cx + m[:, 1] * cy + m[:, 2] * cz) / sin2
        h = r / sin_t
        k0 = np.where(skew, t_star - h, -np.inf)
        k1 = np.where(skew, t_star + h, np.inf)
        oblique = np.abs(ca) > _PARALLEL_EPS
        ta = dw / ca
        tb = (L + dw) / ca
        inside = (0.0 <= -dw) & (-dw <= L)
        a0 = np.where(oblique, np.minimum(ta, tb), np.where(inside, -np.inf, np.inf))
        a1 = np.where(oblique, np.maximum(ta, tb), np.where(inside, np.inf, -np.inf))
    t0 = np.maximum(np.maximum(k0, a0), 0.0)
    t1 = np.minimum(np.minimum(k1, a1), tmax[pi])
    hit = t1 > t0
    t0, t1 = np.where(hit, t0, 0.0), np.where(hit, t1, 0.0)
    tc = 0.5 * (t0 + t1)
    s = tc * ca - dw
    v = np.clip(s, 0.0, L)
    e = tc[:, None] * ap - wb - s[:, None] * db
    u = np.sqrt(np.einsum("nk,nk->n", e, e))
    hit &= u < r
    inv_sin = (t1 - t0) / (2.0 * r)
    weight = np.where(hit, _phase(medium, -ca) * inv_sin * _kernel(medium, u, r), 0.0)
    atten = np.exp(-(v + tc)[:, None] * medium.sigma_t[None, :])
    contrib = weight[:, None] * atten * power[bi]
    out = np.stack([np.bincount(pi, weights=contrib[:, k], minlength=a.shape[0])
                    for k in range(3)], axis=1)
    return (out * np.asarray(medium.sigma_s, float)).astype(dtype)


def render_numpy(beams: Any, camera: Any, medium: Medium, dtype: type = np.float64,
                 chunk_pairs: int = 1 << 16) -> np.ndarray:
    """Equation 3 image (H,W,3) of straight beams seen by camera rays, in ``dtype``.

    ``beams``: BeamArrays or beamsl Beams; ``camera``: CameraRays or beamsl Camera.
    Geometry is made camera-relative in float64 first, as docs/geometry.md requires.
    """
    b = as_beam_arrays(beams)
    cam = as_camera_rays(camera)
    height, width = cam.shape
    a = cam.directions.reshape(-1, 3).astype(dtype)
    tmax = cam.tmax.reshape(-1).astype(dtype)
    w = (b.start - cam.position[None, :]).astype(dtype)
    d, length, radius = b.direction.astype(dtype), b.length.astype(dtype), b.radius.astype(dtype)
    power = np.asarray(b.power, dtype)
    out = np.zeros((a.shape[0], 3), dtype)
    step = max(1, chunk_pairs // max(1, b.count))
    for p0 in range(0, a.shape[0], step):
        sl = slice(p0, p0 + step)
        out[sl] = _shade_chunk(a[sl], tmax[sl], w, d, length, radius, power, medium, dtype)
    return out.reshape(height, width, 3)


def render_numpy_timed(beams: Any, camera: Any, medium: Medium, dtype: type = np.float64,
                       chunk_pairs: int = 1 << 16) -> PeerResult:
    """``render_numpy`` with its wall time."""
    start = time.perf_counter()
    image = render_numpy(beams, camera, medium, dtype, chunk_pairs)
    return PeerResult(image, time.perf_counter() - start)
