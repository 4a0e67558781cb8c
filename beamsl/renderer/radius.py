"""The automatic beam radius: each beam's radius from the pixel footprint at its distance
and the beams' spacing (docs/accuracy.md).

    r_i = c * footprint(z_i),   c = max(C_MIN, A * d)          for d >= SPACING_KNEE
                                    max(C_MIN, A * sqrt(SPACING_KNEE * d))   below

``footprint(z) = z * 2 tan(fov / 2) / height`` is a pixel's width at camera depth ``z``
(the middle of the beam's visible part) and ``d`` the mean distance between neighbouring
beams in footprints (``beam_spacing``, from their projected length and depth range on a
coarse screen grid): as the beam count N grows, d falls as N^-1/2 and c as N^-1/4 for
dense beams, progressive photon beams' ``r ~ N^-alpha`` (Jarosz et al. 2011) with the
constant taken from what the camera sees.  One ``c`` serves the whole set: radii varying
with the local density measured twice the error of one.  A and SPACING_KNEE were fitted to
the best hand-swept radii of the spot in fog (benchmarks/accuracy.py) against the
Gaussian-filtered reference; C_MIN keeps beams from falling between sub-pixel samples.
"""
from __future__ import annotations

import numpy as np

from .beams import Beams
from .camera import Camera

# the best radius is ~ the beams' spacing while they are apart on the screen, and falls
# as its square root once several overlap each pixel (where the filter averages them)
A = 0.92
SPACING_KNEE = 0.6  # pixel footprints
C_MIN = 0.1        # pixels
MAX_CELLS = 32     # density cells per image side, at most
MIN_CELL = 4       # pixels per cell side, at least
_SAMPLES = 16      # points along each projected beam where its density is gathered
_NEAR = 1e-6       # relative to the beams' depth range: where beams are clipped in front


def _project(camera: Camera, p: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pixel coordinates (x right, y down, in pixels) and depth of camera-relative points."""
    f, r, u = camera.basis()
    z = p @ f
    k = camera.tan_half_fov
    x = (p @ r / (z * k * camera.aspect) + 1.0) * 0.5 * camera.width
    y = (1.0 - p @ u / (z * k)) * 0.5 * camera.height
    return x, y, z


def _visible_parts(camera: Camera, start: np.ndarray, direction: np.ndarray,
                   length: np.ndarray) -> dict[str, np.ndarray]:
    """Each segment's projection clipped to the near plane and the image rectangle: its
    end points in pixels, their inverse depths, and whether any of it is seen."""
    f = camera.basis()[0]
    z0 = start @ f
    dz = direction @ f
    z1 = z0 + length * dz
    near = _NEAR * max(float(np.abs(np.concatenate([z0, z1])).max(initial=1.0)), 1e-30)
    t0 = np.zeros(len(length))
    t1 = length.astype(np.float64).copy()
    with np.errstate(divide="ignore", invalid="ignore"):
        tn = (near - z0) / dz
    t0 = np.where((z0 < near) & (dz > 0), np.maximum(t0, tn), t0)
    t1 = np.where((z1 < near) & (dz < 0), np.minimum(t1, tn), t1)
    front = (t1 > t0) & ~((z0 < near) & (z1 < near))
    a = start + t0[:, None] * direction
    b = start + t1[:, None] * direction
    ax, ay, az = _project(camera, a)
    bx, by, bz = _project(camera, b)
    # Liang-Barsky on the 2D segment; 1/z is linear along it
    lo, hi = np.zeros(len(length)), np.ones(len(length))
    dx, dy = bx - ax, by - ay
    with np.errstate(divide="ignore", invalid="ignore"):
        for pd, qd in ((-dx, ax), (dx, camera.width - ax), (-dy, ay), (dy, camera.height - ay)):
            t = qd / pd
            lo = np.where(pd < 0, np.maximum(lo, t), lo)
            hi = np.where(pd > 0, np.minimum(hi, t), hi)
            front &= ~((pd == 0) & (qd < 0))
    seen = front & (hi > lo)
    with np.errstate(divide="ignore", invalid="ignore"):
        iz0, iz1 = 1.0 / az, 1.0 / bz
    return {"x0": ax + lo * dx, "y0": ay + lo * dy, "x1": ax + hi * dx, "y1": ay + hi * dy,
            "iz0": iz0 + lo * (iz1 - iz0), "iz1": iz0 + hi * (iz1 - iz0), "seen": seen,
            "z_mid": 0.5 * (np.abs(z0) + np.abs(z1))}


def pixel_footprint(camera: Camera, depth: np.ndarray) -> np.ndarray:
    """Width of a pixel at camera depth ``depth``."""
    return np.asarray(depth, dtype=np.float64) * 2.0 * camera.tan_half_fov / camera.height


def beam_spacing(camera: Camera, parts: dict[str, np.ndarray]) -> float:
    """The mean distance between neighbouring visible beams, in pixel footprints.  In each
    cell ``c`` of the screen, beams of projected length ``L_c`` (pixels) over area ``A_c``
    spread over the depths ``l_c`` (their samples' depth range) fill the volume with
    beam length ``n = L_c fp_c / (A_c fp_c^2 l_c)`` per unit volume, so neighbours lie
    ``1 / sqrt(n)`` apart; the cells are weighted by ``L_c``."""
    side = max(MIN_CELL, -(-max(camera.width, camera.height) // MAX_CELLS))
    nx, ny = -(-camera.width // side), -(-camera.height // side)
    seen = parts["seen"]
    x, y, w = _samples_along(parts, seen)
    s = (np.arange(_SAMPLES) + 0.5) / _SAMPLES
    iz0, iz1 = parts["iz0"][seen], parts["iz1"][seen]
    z = (1.0 / (iz0[:, None] + s[None, :] * (iz1 - iz0)[:, None])).ravel()
    cell = _cell(x, y, side, nx, ny)
    length = np.bincount(cell, weights=w, minlength=nx * ny)
    zsum = np.bincount(cell, weights=w * z, minlength=nx * ny)
    zmin = np.full(nx * ny, np.inf)
    zmax = np.full(nx * ny, -np.inf)
    np.minimum.at(zmin, cell, z)
    np.maximum.at(zmax, cell, z)
    area = np.full((ny, nx), float(side * side))
    area[-1, :] *= (camera.height - (ny - 1) * side) / side
    area[:, -1] *= (camera.width - (nx - 1) * side) / side
    used = length > 0.0
    fp = pixel_footprint(camera, zsum[used] / length[used])
    depth_range = np.maximum(zmax[used] - zmin[used], fp)
    spacing = np.sqrt(depth_range * area.ravel()[used] / (fp * length[used]))
    return float((spacing * length[used]).sum() / length[used].sum())


def _samples_along(parts: dict[str, np.ndarray], which: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """_SAMPLES points at the middles of equal pieces of each visible projection, and each
    piece's length in pixels; (n * _SAMPLES,) each."""
    s = (np.arange(_SAMPLES) + 0.5) / _SAMPLES
    x0, y0, x1, y1 = (parts[k][which] for k in ("x0", "y0", "x1", "y1"))
    x = x0[:, None] + s[None, :] * (x1 - x0)[:, None]
    y = y0[:, None] + s[None, :] * (y1 - y0)[:, None]
    piece = np.hypot(x1 - x0, y1 - y0) / _SAMPLES
    return x.ravel(), y.ravel(), np.repeat(piece, _SAMPLES)


def _cell(x: np.ndarray, y: np.ndarray, side: int, nx: int, ny: int) -> np.ndarray:
    cx = np.clip((x // side).astype(np.int64), 0, nx - 1)
    cy = np.clip((y // side).astype(np.int64), 0, ny - 1)
    return cy * nx + cx


def segment_radii(camera: Camera, start: np.ndarray, direction: np.ndarray,
                  length: np.ndarray) -> np.ndarray:
    """The automatic radius of each camera-relative segment (float64 arrays)."""
    n = len(length)
    if n == 0:
        return np.zeros(0)
    parts = _visible_parts(camera, start, direction, length)
    seen = parts["seen"]
    depth = parts["z_mid"].copy()
    spacing = 0.0
    if seen.any():
        # one factor for the whole set: radii varying from beam to beam with the local
        # density measured 2x the error of one radius (the set's evenness is lost)
        spacing = beam_spacing(camera, parts)
        k = np.flatnonzero(seen)
        # depth at the middle of the visible part (1/z is linear along the projection)
        depth[k] = 2.0 / (parts["iz0"][k] + parts["iz1"][k])
    return factor(spacing) * pixel_footprint(camera, np.maximum(depth, 1e-30))


def factor(spacing: float) -> float:
    """The radius in pixel footprints for beams ``spacing`` footprints apart."""
    if not spacing > 0.0 or not np.isfinite(spacing):
        return A * SPACING_KNEE
    c = A * spacing if spacing >= SPACING_KNEE else A * np.sqrt(SPACING_KNEE * spacing)
    return max(C_MIN, float(c))


def auto_radius(beams: Beams, camera: Camera) -> Beams:
    """``beams`` with every radius replaced by the automatic one for ``camera``: one per
    straight beam and, for curves, one per vertex (from the segments either side)."""
    seg = beams.segments(camera.position, dtype=np.float64)
    radii = segment_radii(camera, seg.start, seg.direction, seg.length)
    radii = np.maximum(radii, float(np.finfo(np.float32).tiny) * 4)
    n = beams.n_straight
    straight = radii[:n]
    curves = beams.curves
    if curves is not None and len(curves):
        per_vertex = _curve_vertex_radii(beams, seg.parent[n:] - n, radii[n:])
        from dataclasses import replace
        curves = replace(curves, radius=per_vertex)
    return Beams(beams.start, beams.direction, beams.length, straight, beams.power,
                 beams.beam_id, beams.attributes, curves)


def _curve_vertex_radii(beams: Beams, curve_of_seg: np.ndarray,
                        seg_radii: np.ndarray) -> np.ndarray:
    """Per-vertex radii of the curves from their segments' radii: a vertex takes the mean
    of the segments it ends (segments of zero length were dropped: their vertices take
    the curve's mean)."""
    c = beams.curves
    assert c is not None
    cid = c.curve_of_vertex()
    j = np.flatnonzero(cid[:-1] == cid[1:])
    keep = np.linalg.norm(np.diff(c.vertices, axis=0)[j], axis=1) > 0.0
    j = j[keep]
    total = np.zeros(len(c.vertices))
    count = np.zeros(len(c.vertices))
    np.add.at(total, j, seg_radii)
    np.add.at(count, j, 1.0)
    np.add.at(total, j + 1, seg_radii)
    np.add.at(count, j + 1, 1.0)
    per_curve = np.bincount(curve_of_seg, weights=seg_radii, minlength=len(c)) / np.maximum(
        np.bincount(curve_of_seg, minlength=len(c)), 1)
    fallback = np.where(per_curve[cid] > 0, per_curve[cid], float(seg_radii.mean(initial=1.0)))
    return np.where(count > 0, total / np.maximum(count, 1.0), fallback)
