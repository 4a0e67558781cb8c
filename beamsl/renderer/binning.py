"""Screen-space binning of beam segments into pixel tiles (conservative, vectorised).

Every (pixel, segment) pair that docs/geometry.md reports as a hit has its sample point
inside the segment's capsule (radius r) at ray parameter t in [0, tmax], so a tile must list
every segment whose capsule meets the tile's pixel-centre rays in front of the eye. Per
segment, with the capsule slightly padded for float32 rounding:

1. the capsule's extent in the XZ and YZ camera planes is a 2D capsule; the angles under
   which the eye sees it (tangent lines to its end circles) give the range of slopes X/Z
   (Y/Z) it covers in front of the eye, which clips at the camera plane exactly and culls
   what lies wholly behind; slopes map to pixel columns (rows) and so to a tile box;
2. box tiles are refined, one tile row at a time, by the plane through the eye and the
   segment axis (an interval of tile columns per row, so the cost follows the rows a
   segment spans and the pairs it keeps, not its box): a capsule point Q has |m.Q| <= r
   and |Q| >= dmin (its distance from the eye), so a tile whose corner rays all lie at
   |m.q|/|q| > r/dmin on one side of that plane cannot be hit;
3. with per-pixel ray ends, a tile drops segments whose nearest point is beyond the
   farthest ray end in the tile.

A capsule that contains the eye, or nearly touches it, covers every tile.
"""
from __future__ import annotations

import math
import os
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..base.diagnostics import BeamslError
from .beams import Segments
from .camera import Camera

_CHUNK = 1 << 15          # segments per vectorised step (and per thread); a chunk's pairs
                          # hold their segment's index in the chunk as a uint16
_MAX_THREADS = 8          # chunks binned at once (threads past the cores only contend)
_COUNTS = ("culled_behind", "culled_frustum", "culled_depth", "covers_all", "candidate_pairs",
           "culled_refine", "culled_depth_pairs")
_MAX_ROWS = 1 << 16       # (segment, tile row) pairs per step: small enough that malloc
                          # reuses its buffers (fresh ones page-fault: 2x slower at 1e5)
_REL_PAD = 1e-4           # radius padding, relative
_POS_PAD = 2e-6           # radius padding per unit of distance from the eye (float32 rounding)
_PIXEL_PAD = 1e-3         # pixel-coordinate padding


@dataclass(eq=False)
class Bins:
    """Per-tile segment lists in CSR form: tile ``ty * tiles_x + tx`` holds
    ``tile_items[tile_offsets[i]:tile_offsets[i+1]]`` (segment indices, ascending)."""

    tile_offsets: np.ndarray
    tile_items: np.ndarray
    tiles_x: int
    tiles_y: int
    tile: int
    width: int
    height: int
    stats: dict[str, int] = field(default_factory=dict)
    # per item (with ``fast``): True where no pixel-centre ray of the tile can have its
    # chord clipped by the segment's end planes, the eye or a near-parallel view
    # (``_unclipped``), so the kernel may take Equation 3 as it stands
    tile_fast: np.ndarray | None = None
    # per item (with ``blocks``): bit by * (tile // bw) + bx set for each bw x bh block of
    # the tile that the segment's capsule may meet (``_block_masks``); uint64
    tile_masks: np.ndarray | None = None

    @property
    def ntiles(self) -> int:
        return self.tiles_x * self.tiles_y

    def items(self, tx: int, ty: int) -> np.ndarray:
        """Segment indices of tile (tx, ty)."""
        i = ty * self.tiles_x + tx
        return self.tile_items[self.tile_offsets[i]:self.tile_offsets[i + 1]]


def beam_wedges(start: np.ndarray, direction: np.ndarray, length: np.ndarray,
                radius: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per segment (start relative to the eye, unit direction, length, radius), the unit
    normal n (N, 3) of the plane through the eye and its axis and a bound s (N,) such that
    every unit ray a from the eye with |n.a| > s misses its capsule (float32 rounding
    included); s = 2 where no plane separates (the eye on or near the axis, or inside)."""
    w = np.asarray(start, dtype=np.float64).reshape(-1, 3)
    d = np.asarray(direction, dtype=np.float64).reshape(-1, 3)
    length = np.asarray(length, dtype=np.float64).reshape(-1)
    radius = np.asarray(radius, dtype=np.float64).reshape(-1)
    m = np.cross(w, d)
    m_len = np.linalg.norm(m, axis=1)
    far = np.maximum(np.linalg.norm(w, axis=1), np.linalg.norm(w + d * length[:, None], axis=1))
    rp = radius * (1 + _REL_PAD) + _POS_PAD * far
    s = np.clip(-np.einsum("ij,ij->i", w, d), 0.0, length)
    dmin = np.linalg.norm(w + d * s[:, None], axis=1) - rp
    ok = (dmin > 0) & (m_len > 1e-9 * np.maximum(far, 1e-300))
    with np.errstate(divide="ignore", invalid="ignore"):
        bound = np.where(ok, rp / np.where(ok, dmin, 1.0) * (1 + 1e-4) + 1e-6, 2.0)
        normal = m / np.where(m_len > 0, m_len, 1.0)[:, None]
    return normal, np.minimum(bound, 2.0)


def _slope_range(x0: np.ndarray, z0: np.ndarray, x1: np.ndarray, z1: np.ndarray,
                 r: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Range [lo, hi] of slopes x/z over the 2D capsule (x0,z0)-(x1,z1) radius r with z > 0,
    and a mask of capsules that lie wholly behind (z <= 0).  Where both end circles lie
    in front (z > 2r), the slopes of their tangents from the eye in closed form; elsewhere
    by the tangents' angles (``_slope_range_angles``)."""
    front = (z0 > 2.0 * r) & (z1 > 2.0 * r)
    if not front.all():
        lo, hi, behind = (np.empty(len(r)), np.empty(len(r)), np.zeros(len(r), bool))
        rest = ~front
        lo[rest], hi[rest], behind[rest] = _slope_range_angles(x0[rest], z0[rest], x1[rest],
                                                              z1[rest], r[rest])
        if front.any():
            lo[front], hi[front] = _tangent_slopes(x0[front], z0[front], x1[front], z1[front],
                                                   r[front])
        return lo, hi, behind
    return (*_tangent_slopes(x0, z0, x1, z1, r), np.zeros(len(r), bool))


def _tangent_slopes(x0: np.ndarray, z0: np.ndarray, x1: np.ndarray, z1: np.ndarray,
                    r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Slopes x/z of the tangents from the eye to the circles (x, z) radius r, z > 2r:
    (z^2 - r^2) k^2 - 2 x z k + x^2 - r^2 = 0; the capsule's range is their union (the
    slope grows with the angle), padded by float64 rounding."""
    out = []
    for x, z in ((x0, z0), (x1, z1)):
        den = z * z - r * r
        root = r * np.sqrt(x * x + den)
        out.append(((x * z - root) / den, (x * z + root) / den))
    lo = np.minimum(out[0][0], out[1][0])
    hi = np.maximum(out[0][1], out[1][1])
    pad = 1e-12 * (1.0 + np.abs(lo) + np.abs(hi))
    return lo - pad, hi + pad


def _slope_range_angles(x0: np.ndarray, z0: np.ndarray, x1: np.ndarray, z1: np.ndarray,
                        r: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    ex, ez = x1 - x0, z1 - z0
    e2 = ex * ex + ez * ez
    s = np.clip(-(x0 * ex + z0 * ez) / np.where(e2 > 0, e2, 1.0), 0.0, 1.0)
    full = np.hypot(x0 + s * ex, z0 + s * ez) <= r * (1 + 1e-9)
    d0, d1 = np.hypot(x0, z0), np.hypot(x1, z1)
    a0 = np.arcsin(np.minimum(r / np.where(d0 > 0, d0, 1.0), 1.0))
    a1 = np.arcsin(np.minimum(r / np.where(d1 > 0, d1, 1.0), 1.0))
    phi0 = np.arctan2(x0, z0)
    delta = np.arctan2(z0 * x1 - x0 * z1, x0 * x1 + z0 * z1)
    lo = phi0 + np.minimum(-a0, delta - a1)
    hi = phi0 + np.maximum(a0, delta + a1)
    turns = np.round(0.5 * (lo + hi) / (2 * math.pi)) * (2 * math.pi)
    lo, hi = lo - turns, hi - turns
    full |= hi - lo >= math.pi
    half = 0.5 * math.pi
    behind = ~full & ((hi <= -half) | (lo >= half))
    slope_lo = np.where(full | (lo <= -half), -np.inf, np.tan(np.maximum(lo, -half)))
    slope_hi = np.where(full | (hi >= half), np.inf, np.tan(np.minimum(hi, half)))
    return slope_lo, slope_hi, behind


def _pixel_span(lo: np.ndarray, hi: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Integer pixel index range [first, last] whose centres lie in [lo, hi] (pixel units)."""
    first = np.ceil(np.clip(lo - _PIXEL_PAD, -1.0, n)).astype(np.int64)
    last = np.floor(np.clip(hi + _PIXEL_PAD, -1.0, n)).astype(np.int64)
    return np.maximum(first, 0), np.minimum(last, n - 1)


def _tile_tmax(depth_tmax: np.ndarray, tile: int, tiles_x: int, tiles_y: int) -> np.ndarray:
    h, w = depth_tmax.shape
    padded = np.full((tiles_y * tile, tiles_x * tile), -np.inf)
    padded[:h, :w] = depth_tmax
    return padded.reshape(tiles_y, tile, tiles_x, tile).max(axis=(1, 3)).ravel()


@dataclass
class _Footprints:
    px: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]   # pixel box col0, col1, row0, row1
    c0: np.ndarray
    c1: np.ndarray
    r0: np.ndarray
    r1: np.ndarray
    live: np.ndarray
    refine: np.ndarray
    wedge: np.ndarray     # where the wedge |m.q| <= ratio |q| holds the capsule's rays
    m: np.ndarray
    ratio: np.ndarray
    dmin: np.ndarray
    p0: np.ndarray
    d: np.ndarray
    length: np.ndarray
    rp: np.ndarray
    behind: int
    frustum: int
    depth: int
    everywhere: int
    fast: _FastSetUp | None = None


@dataclass
class _FastSetUp:
    """Per segment, what ``_unclipped`` needs besides the tile: whether it can be fast at
    all, sin and cos of rho, d.p0, |p0|^2 and the axial margin per unit of (1 + cot)."""

    ok: np.ndarray
    sin_r: np.ndarray
    cos_r: np.ndarray
    wd: np.ndarray
    w2: np.ndarray
    reach: np.ndarray
    p0: list[np.ndarray]   # components, contiguous (per-pair gathers are 1D)
    d: list[np.ndarray]


def _fast_set_up(p0: np.ndarray, p1: np.ndarray, d: np.ndarray, length: np.ndarray,
                 rp: np.ndarray) -> _FastSetUp:
    mlen = np.linalg.norm(np.cross(p0, d), axis=1)
    far = np.maximum(np.linalg.norm(p0, axis=1), np.linalg.norm(p1, axis=1))
    with np.errstate(divide="ignore", invalid="ignore"):
        q = rp / mlen
        ok = (length > 0) & (q < 0.05) & (np.minimum(p0[:, 2], p1[:, 2]) > 2 * rp + 1e-5 * far)
    sin_r = np.where(ok, q * (1 + 1e-9), 0.0)
    return _FastSetUp(ok, sin_r, np.sqrt(1 - sin_r * sin_r), np.einsum("ij,ij->i", p0, d),
                      np.einsum("ij,ij->i", p0, p0), rp * (1 + 1e-3) + _FAST_REL * far,
                      [np.ascontiguousarray(p0[:, i]) for i in range(3)],
                      [np.ascontiguousarray(d[:, i]) for i in range(3)])


def _footprints(p0: np.ndarray, p1: np.ndarray, radius: np.ndarray, cam: Camera, tile: int,
                far: float, fast: bool = False) -> _Footprints:
    """Per-segment tile boxes and refinement data; p0, p1 camera-space (X right, Y up, Z fwd)."""
    rp = radius * (1 + _REL_PAD) + _POS_PAD * np.maximum(np.linalg.norm(p0, axis=1),
                                                         np.linalg.norm(p1, axis=1))
    e = p1 - p0
    e2 = np.einsum("ij,ij->i", e, e)
    s = np.clip(-np.einsum("ij,ij->i", p0, e) / np.where(e2 > 0, e2, 1.0), 0.0, 1.0)
    dist = np.linalg.norm(p0 + s[:, None] * e, axis=1)
    dmin = np.maximum(dist - rp, 0.0)
    everywhere = dist <= rp * (1 + 1e-3)

    x_lo, x_hi, behind_x = _slope_range(p0[:, 0], p0[:, 2], p1[:, 0], p1[:, 2], rp)
    y_lo, y_hi, behind_y = _slope_range(p0[:, 1], p0[:, 2], p1[:, 1], p1[:, 2], rp)
    behind = (behind_x | behind_y) & ~everywhere
    k, w, h = cam.tan_half_fov, cam.width, cam.height
    kx = k * cam.aspect
    (ox, oy), (fw, fh) = cam.origin, cam.frame_size  # a crop: its frame's pixel coordinates
    with np.errstate(invalid="ignore"):
        px_lo, px_hi = (x_lo / kx + 1) * (fw / 2) - 0.5 - ox, (x_hi / kx + 1) * (fw / 2) - 0.5 - ox
        py_lo, py_hi = (1 - y_hi / k) * (fh / 2) - 0.5 - oy, (1 - y_lo / k) * (fh / 2) - 0.5 - oy
    col0, col1 = _pixel_span(px_lo, px_hi, w)
    row0, row1 = _pixel_span(py_lo, py_hi, h)
    col0, col1 = np.where(everywhere, 0, col0), np.where(everywhere, w - 1, col1)
    row0, row1 = np.where(everywhere, 0, row0), np.where(everywhere, h - 1, row1)
    outside = ~behind & ((col0 > col1) | (row0 > row1))
    too_far = ~behind & ~outside & (dmin > far * (1 + 1e-5))
    live = ~(behind | outside | too_far)

    m = np.cross(p0, p1)
    m_len = np.linalg.norm(m, axis=1)
    scale = np.linalg.norm(p0, axis=1) * np.linalg.norm(p1, axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(dmin > 0, rp / dmin, np.inf)
    c0, c1, r0, r1 = col0 // tile, col1 // tile, row0 // tile, row1 // tile
    wedge = live & ~everywhere & (m_len > 1e-9 * scale) & (ratio < 1.0)
    refine = wedge & (c1 > c0) & (r1 > r0)
    m = m / np.where(m_len > 0, m_len, 1.0)[:, None]
    length = np.sqrt(e2)
    d = e / np.where(length > 0, length, 1.0)[:, None]
    return _Footprints((col0, col1, row0, row1), c0, c1, r0, r1, live, refine, wedge, m,
                       ratio, dmin, p0, d, length, rp, int(behind.sum()),
                       int(outside.sum()), int(too_far.sum()), int((everywhere & live).sum()),
                       _fast_set_up(p0, p1, d, length, rp) if fast else None)


def _row_spans(fp: _Footprints, idx: np.ndarray, nrows: np.ndarray, tx_a: np.ndarray,
               tx_b: np.ndarray, ty_a: np.ndarray,
               ty_b: np.ndarray) -> tuple[np.ndarray, ...]:
    """Per (segment, tile row) of the segments ``idx``: the tile-column span [cs, ce] whose
    tiles meet the wedge |m.q| <= ratio |q| (step 2). Over a row's band of y the linear
    m.q = mz + mx x + my y takes values in [mx x + a, mx x + b]; a tile is kept when that
    range, over its columns, meets [-c, c], c bounded by the largest |q| in the row."""
    starts = np.cumsum(nrows) - nrows
    sid = np.repeat(idx, nrows)
    row = np.repeat(fp.r0[idx] - starts, nrows) + np.arange(len(sid))
    cs, ce = np.repeat(fp.c0[idx], nrows), np.repeat(fp.c1[idx], nrows)
    refine = fp.refine[idx]
    if not refine.any():
        return sid, row, cs, ce
    ri, rn = idx[refine], nrows[refine]
    at = np.repeat(refine, nrows)
    rr = row[at]
    x2 = np.repeat(1.0 + np.maximum(tx_a[fp.c0[ri]] ** 2, tx_b[fp.c1[ri]] ** 2), rn)
    y2 = np.maximum(ty_a ** 2, ty_b ** 2)[rr]
    c = np.repeat(fp.ratio[ri] * (1 + 1e-9), rn) * np.sqrt(x2 + y2)
    mx, my, mz = (np.repeat(fp.m[ri, i], rn) for i in range(3))
    x_lo, x_hi = _wedge_x(mx, my, mz, c, ty_a[rr], ty_b[rr])
    cs[at] = np.maximum(cs[at], np.searchsorted(tx_b, x_lo, side="left"))
    ce[at] = np.minimum(ce[at], np.searchsorted(tx_a, x_hi, side="right") - 1)
    return sid, row, cs, ce


def _wedge_x(mx: np.ndarray, my: np.ndarray, mz: np.ndarray, c: np.ndarray, ya: np.ndarray,
             yb: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The slopes x (padded outwards) of the rays q = (x, y, 1), y in a band [yb, ya], with
    |m.q| <= c; an empty interval has x_lo > x_hi."""
    ya, yb = my * ya, my * yb
    lo_v = -c - mz - np.maximum(ya, yb)   # mx x in [lo_v, hi_v]
    hi_v = c - mz - np.minimum(ya, yb)
    flat = np.abs(mx) <= 1e-300
    inv = 1.0 / np.where(flat, 1.0, mx)
    x_lo = np.where(mx > 0, lo_v, hi_v) * inv
    x_hi = np.where(mx > 0, hi_v, lo_v) * inv
    x_lo -= 1e-7 * (1.0 + np.abs(x_lo))    # float64 rounding of the division
    x_hi += 1e-7 * (1.0 + np.abs(x_hi))
    if flat.any():
        open_ = (lo_v <= 0.0) & (hi_v >= 0.0)
        x_lo = np.where(flat, np.where(open_, -np.inf, np.inf), x_lo)
        x_hi = np.where(flat, np.where(open_, np.inf, -np.inf), x_hi)
    return x_lo, x_hi


@dataclass
class _Blocks:
    """The bw x bh pixel blocks of the tile grid (the kernel's work-items): their size, per
    tile, per global block row the padded slopes Y/Z of its first and last pixel-centre
    rays (as ``_Grid``'s per tile), and the map from a slope X/Z to a frame pixel column,
    x * px_scale + px_shift (the crop's column, pixel centres at whole numbers)."""

    bw: int
    bh: int
    nbx: int
    nby: int
    by_a: np.ndarray
    by_b: np.ndarray
    px_scale: float
    px_shift: float
    columns: int                 # pixel columns of the tile grid
    lut: np.ndarray | None       # with 8 blocks a row: the row's byte per (first, end)
    small: type = np.int16       # holds any block column


@dataclass
class _Grid:
    """The tiles of one binning: their count, and per tile column (row) the slopes X/Z
    (Y/Z) of its first and last pixel-centre rays, padded outwards; with per-pixel ray
    ends, each tile's farthest one and the farthest overall."""

    tile: int
    tiles_x: int
    tiles_y: int
    tx_a: np.ndarray
    tx_b: np.ndarray
    ty_a: np.ndarray
    ty_b: np.ndarray
    tile_far: np.ndarray | None
    far: float
    # per tile, with ``fast``: a cone around its pixel-centre rays (axis, cos and sin of
    # its half angle)
    cone: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
    blocks: _Blocks | None = None


def _ray_slopes(first: np.ndarray, last: np.ndarray, origin: int, frame: int, k: float,
                sign: float) -> tuple[np.ndarray, np.ndarray]:
    """Slopes of the pixel-centre rays of pixels ``first`` and ``last`` (of a crop at
    ``origin`` in a frame ``frame`` pixels across), padded outwards: X/Z (sign 1) left to
    right, Y/Z (sign -1) top to bottom."""
    pad = _PIXEL_PAD * 2 * k / frame
    a = sign * (2 * (origin + first + 0.5) / frame - 1) * k - sign * pad
    b = sign * (2 * (origin + last + 0.5) / frame - 1) * k + sign * pad
    return a, b


def _blocks(camera: Camera, tile: int, tiles_x: int, tiles_y: int,
            block: tuple[int, int]) -> _Blocks:
    bw, bh = block
    if tile % bw or tile % bh or (tile // bw) * (tile // bh) > 64:
        raise BeamslError(f"{bw}x{bh} blocks do not split a {tile}x{tile} tile into at most "
                          f"64", "binning")
    kx = camera.tan_half_fov * camera.aspect
    (ox, oy), (fw, fh) = camera.origin, camera.frame_size
    rows = np.arange(tiles_y * tile // bh) * bh
    by_a, by_b = _ray_slopes(rows, rows + bh - 1, oy, fh, camera.tan_half_fov, -1.0)
    lut = None
    if tile // bw == 8:
        lo, end = np.meshgrid(np.arange(9), np.arange(9), indexing="ij")
        lut = np.where(end > lo, (1 << end) - (1 << lo), 0).astype(np.uint8).ravel()
    small = np.int16 if tiles_x * tile < 1 << 14 else np.int32
    return _Blocks(bw, bh, tile // bw, tile // bh, by_a, by_b, fw / (2 * kx),
                   fw / 2 - 0.5 - ox, tiles_x * tile, lut, small)


def _grid(camera: Camera, tile: int, depth_tmax: np.ndarray | None,
          fast: bool = False, block: tuple[int, int] | None = None) -> _Grid:
    w, h = camera.width, camera.height
    tiles_x, tiles_y = -(-w // tile), -(-h // tile)
    tile_far = None
    far = math.inf
    if depth_tmax is not None:
        depth_tmax = np.asarray(depth_tmax, dtype=np.float64)
        if depth_tmax.shape != (h, w):
            raise BeamslError(f"'depth_tmax' must have shape ({h}, {w}), got {depth_tmax.shape}",
                              "binning")
        if np.any(np.isnan(depth_tmax)):
            raise BeamslError("'depth_tmax' holds NaN", "binning")
        tile_far = _tile_tmax(depth_tmax, tile, tiles_x, tiles_y) * (1 + 1e-5) + 1e-30
        far = float(depth_tmax.max()) if depth_tmax.size else math.inf
    kx = camera.tan_half_fov * camera.aspect
    (ox, oy), (fw, fh) = camera.origin, camera.frame_size  # a crop: its frame's pixels
    pad_x = _PIXEL_PAD * 2 * kx / fw
    pad_y = _PIXEL_PAD * 2 * camera.tan_half_fov / fh
    first = ox + np.arange(tiles_x) * tile
    last = np.minimum(first + tile, ox + w) - 1
    tx_a = (2 * (first + 0.5) / fw - 1) * kx - pad_x
    tx_b = (2 * (last + 0.5) / fw - 1) * kx + pad_x
    first = oy + np.arange(tiles_y) * tile
    last = np.minimum(first + tile, oy + h) - 1
    ty_a = (1 - 2 * (first + 0.5) / fh) * camera.tan_half_fov + pad_y
    ty_b = (1 - 2 * (last + 0.5) / fh) * camera.tan_half_fov - pad_y
    cone = _tile_cones(tx_a, tx_b, ty_a, ty_b) if fast else None
    blocks = _blocks(camera, tile, tiles_x, tiles_y, block) if block is not None else None
    return _Grid(tile, tiles_x, tiles_y, tx_a, tx_b, ty_a, ty_b, tile_far, far, cone, blocks)


def _tile_cones(tx_a: np.ndarray, tx_b: np.ndarray, ty_a: np.ndarray, ty_b: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per tile (row-major), a cone holding its (padded) corner rays and so, being convex,
    every pixel-centre ray of the tile: unit axis (camera space), cos and sin of its half
    angle."""
    xa, ya = (g.ravel() for g in np.meshgrid(tx_a, ty_a))
    xb, yb = (g.ravel() for g in np.meshgrid(tx_b, ty_b))
    axis = np.stack([0.5 * (xa + xb), 0.5 * (ya + yb), np.ones_like(xa)], axis=1)
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    cos_a = np.ones(len(axis))
    for x in (xa, xb):
        for y in (ya, yb):
            corner = np.stack([x, y, np.ones_like(x)], axis=1)
            cos = np.einsum("ij,ij->i", corner, axis) / np.linalg.norm(corner, axis=1)
            cos_a = np.minimum(cos_a, cos)
    cos_a = np.clip(cos_a * (1 - 1e-12), -1.0, 1.0)
    return axis, cos_a, np.sqrt(1 - cos_a * cos_a)


_FAST_MIN_SIN = 0.02   # the fast path's smallest sine between a tile's rays and an axis
_FAST_REL = 2e-5       # its float32 margin along the axis, per unit of distance from the eye


def _unclipped(fp: _Footprints, sid: np.ndarray, tile_id: np.ndarray,
               cone: tuple[np.ndarray, np.ndarray, np.ndarray]) -> np.ndarray:
    """Per (tile, segment) pair: True where no pixel-centre ray of the tile meets the
    segment's infinite tube (radius rp) outside the open slab between its end planes or
    behind the eye, with margins for the kernel's float32 rounding, so that the kernel's
    clipped chord equals the tube's (chord = 0, docs/geometry.md).

    A ray a of the tile's cone (axis c, half angle alpha) that meets the tube passes within
    rp of the axis point P(s*) nearest to it, so P(s*) lies in the cone of half angle
    beta = alpha + rho, rho = asin(rp / |m|) (|m|: the axis line's distance from the eye);
    the axis points in that cone are the interval where (P.c)^2 >= cos^2 beta |P|^2, a
    quadratic in s.  The chord spans at most rp cot(psi) along the axis either side of
    s*, psi the least angle between the cone's rays and the axis; it must stay inside
    (0, L).  Chord points inside the slab are within rp of the segment, so a segment
    whose ends are in front of the eye by more than 2 rp keeps the chord at t > 0."""
    axis, cos_a, sin_a = cone
    fs = fp.fast
    assert fs is not None
    ok = fs.ok[sid]
    sid, tile_id = sid[ok], tile_id[ok]
    c = [np.take(axis[:, i], tile_id) for i in range(3)]
    sin_r, cos_r = fs.sin_r[sid], fs.cos_r[sid]
    ca, sa = cos_a[tile_id], sin_a[tile_id]
    with np.errstate(divide="ignore", invalid="ignore"):
        cos_b = ca * cos_r - sa * sin_r
        sin_b = sa * cos_r + ca * sin_r
        dc = sum(np.take(fs.d[i], sid) * c[i] for i in range(3))
        adc = np.abs(dc)
        sin_g = np.sqrt(np.maximum(1 - dc * dc, 0.0))
        sin_psi = sin_g * cos_b - adc * sin_b
        cot = (adc * cos_b + sin_g * sin_b) / np.maximum(sin_psi, _FAST_MIN_SIN)
        wc = sum(np.take(fs.p0[i], sid) * c[i] for i in range(3))
        cb2 = cos_b * cos_b
        neg_a = cb2 - dc * dc                     # > 0 where sin_psi > 0
        b = wc * dc - cb2 * fs.wd[sid]
        disc = b * b + neg_a * (wc * wc - cb2 * fs.w2[sid])
        root = np.sqrt(np.maximum(disc, 0.0))
        s_lo = (b - root) / neg_a
        s_hi = (b + root) / neg_a
        reach = fs.reach[sid] * (1 + cot)
        keep = ((sin_psi > _FAST_MIN_SIN) & (disc > 0)
                & (wc + 0.5 * (s_lo + s_hi) * dc > 0)   # the forward nappe
                & (s_lo - reach > 0) & (s_hi + reach < fp.length[sid]))
    ok[ok] = keep
    return ok


def _bin_chunk(seg: Segments, lo: int, camera: Camera, grid: _Grid
               ) -> tuple[list[np.ndarray], list[np.ndarray], list[np.ndarray],
                          dict[str, int], list[np.ndarray]]:
    """Tile ids and segment indices of the (tile, segment) pairs of segments
    [lo, lo + _CHUNK), in steps of about _MAX_ROWS (segment, tile row) pairs, and their
    culling counts."""
    hi = min(lo + _CHUNK, len(seg))
    st = dict.fromkeys(_COUNTS, 0)
    tiles_out: list[np.ndarray] = []
    items_out: list[np.ndarray] = []
    fast_out: list[np.ndarray] = []
    masks_out: list[np.ndarray] = []
    f, r, t = camera.basis()
    basis = np.stack([r, t, f], axis=1)
    shift = np.asarray(seg.camera_position, dtype=np.float64) - camera.position
    start = seg.start[lo:hi].astype(np.float64) + shift
    end = start + seg.direction[lo:hi].astype(np.float64) * seg.length[lo:hi, None]
    fp = _footprints(start @ basis, end @ basis, seg.radius[lo:hi].astype(np.float64),
                     camera, grid.tile, grid.far, grid.cone is not None)
    st["culled_behind"] += fp.behind
    st["culled_frustum"] += fp.frustum
    st["culled_depth"] += fp.depth
    st["covers_all"] += fp.everywhere
    live = np.flatnonzero(fp.live)
    nrows = fp.r1[live] - fp.r0[live] + 1
    st["candidate_pairs"] += int((nrows * (fp.c1[live] - fp.c0[live] + 1)).sum())
    group = (np.cumsum(nrows) - nrows) // _MAX_ROWS
    cuts = np.concatenate([[0], np.flatnonzero(np.diff(group)) + 1, [len(live)]])
    for g0, g1 in zip(cuts[:-1], cuts[1:]):
        tile_id, sid, masks = _tile_pairs(fp, live[g0:g1], nrows[g0:g1], grid, st)
        if masks is not None:
            masks_out.append(masks)
        tiles_out.append(tile_id)
        items_out.append(sid.astype(np.uint16))
        if grid.cone is not None:
            fast_out.append(_unclipped(fp, sid, tile_id, grid.cone))
    return tiles_out, items_out, fast_out, st, masks_out


def _block_masks(fp: _Footprints, sid: np.ndarray, row: np.ndarray, rep: np.ndarray,
                 col: np.ndarray, grid: _Grid) -> np.ndarray:
    """Per pair (``rep``: its (segment, tile row) entry ``sid``, ``row``; ``col``: its tile
    column), the uint64 mask of the tile's blocks the segment's capsule may meet: per block
    row, the block columns of the segment's pixel box that meet its wedge |m.q| <= c
    (step 2, c bounding ratio |q| over the tile row), none in block rows outside the box.
    Over a tile row's block rows (uniform bands of y) the wedge's x interval moves by a
    constant step, so each entry solves it once."""
    b = grid.blocks
    assert b is not None
    col0, col1, row0, row1 = (a[sid] for a in fp.px)
    n = len(sid)
    w_lo, w_hi, w_step = np.full(n, -np.inf), np.full(n, np.inf), np.zeros(n)  # pixels
    ref = np.flatnonzero(fp.wedge[sid])
    if len(ref):
        rs, rr = sid[ref], row[ref]
        x2 = 1.0 + np.maximum(grid.tx_a[fp.c0[rs]] ** 2, grid.tx_b[fp.c1[rs]] ** 2)
        y2 = np.maximum(grid.ty_a ** 2, grid.ty_b ** 2)[rr]
        c = fp.ratio[rs] * (1 + 1e-9) * np.sqrt(x2 + y2)
        mx, my, mz = (fp.m[rs, i] for i in range(3))
        ok = np.abs(mx) > 1e-12 * (np.abs(my) + np.abs(mz) + c)   # else: the box alone
        ref, rr, c, mx, my, mz = ref[ok], rr[ok], c[ok], mx[ok], my[ok], mz[ok]
        g = rr * b.nby
        x_lo, x_hi = _wedge_x(mx, my, mz, c, b.by_a[g], b.by_b[g])
        step = -my * (b.by_a[1] - b.by_a[0]) / mx if b.nby > 1 else np.zeros_like(mx)
        pad = 1e-7 * (1.0 + np.maximum(np.abs(x_lo), np.abs(x_hi)) + b.nby * np.abs(step))
        w_lo[ref] = (x_lo - pad) * b.px_scale + (b.px_shift - _PIXEL_PAD)
        w_hi[ref] = (x_hi + pad) * b.px_scale + (b.px_shift + _PIXEL_PAD)
        w_step[ref] = step * b.px_scale
    k = np.arange(b.nby, dtype=np.float64)[None, :]
    shift = b.bw.bit_length() - 1                          # bw is a power of two
    q = w_lo[:, None] + k * w_step[:, None]
    np.maximum(q, col0[:, None], out=q)
    np.minimum(q, b.columns, out=q)
    lo = np.ceil(q, out=q).astype(b.small) >> shift
    q = w_hi[:, None] + k * w_step[:, None]
    np.minimum(q, col1[:, None], out=q)
    np.maximum(q, -1.0, out=q)
    hi = (np.floor(q, out=q).astype(b.small) >> shift) + 1   # exclusive
    kk = np.arange(b.nby)[None, :]
    rshift = b.bh.bit_length() - 1
    inside = (kk >= ((row0 >> rshift) - row * b.nby)[:, None]) & \
        (kk <= ((row1 >> rshift) - row * b.nby)[:, None])
    np.multiply(hi, inside, out=hi)
    base = (col * b.nbx).astype(b.small)[:, None]
    first = lo[rep]
    first -= base
    np.maximum(first, 0, out=first)
    np.minimum(first, b.nbx, out=first)
    end = hi[rep]
    end -= base
    np.maximum(end, first, out=end)          # an empty row: end == first
    np.minimum(end, b.nbx, out=end)
    if b.lut is not None and b.nby == 8:
        first *= 9
        first += end
        return np.ascontiguousarray(b.lut[first]).view("<u8").ravel()
    one = np.uint64(1)
    bits = np.where(end > first, (np.uint64(2) << np.maximum(end - 1, 0).astype(np.uint64))
                    - (one << first.astype(np.uint64)), np.uint64(0))
    shifts = (np.arange(b.nby, dtype=np.uint64) * np.uint64(b.nbx))[None, :]
    return np.bitwise_or.reduce(bits << shifts, axis=1)


def _tile_pairs(fp: _Footprints, idx: np.ndarray, nrows: np.ndarray, grid: _Grid,
                st: dict[str, int]) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """The (tile id, segment) pairs of the segments ``idx`` (chunk-relative): their row
    spans (step 2) expanded tile by tile, less tiles beyond the depth (step 3); with
    ``grid.blocks``, their block masks (``_block_masks``)."""
    sid, row, cs, ce = _row_spans(fp, idx, nrows, grid.tx_a, grid.tx_b, grid.ty_a, grid.ty_b)
    boxed = int((fp.c1[sid] - fp.c0[sid] + 1).sum())
    cnt = np.maximum(ce - cs + 1, 0)
    st["culled_refine"] += boxed - int(cnt.sum())
    rep = np.repeat(np.arange(len(sid)), cnt)
    col = cs[rep] + np.arange(len(rep)) - np.repeat(np.cumsum(cnt) - cnt, cnt)
    masks = _block_masks(fp, sid, row, rep, col, grid) if grid.blocks is not None else None
    tile_id = (row[rep] * grid.tiles_x + col).astype(
        np.uint16 if grid.tiles_x * grid.tiles_y <= 1 << 16 else np.int32)
    sid = sid[rep]
    if grid.tile_far is not None:
        deep = fp.dmin[sid] > grid.tile_far[tile_id]
        st["culled_depth_pairs"] += int(deep.sum())
        tile_id, sid = tile_id[~deep], sid[~deep]
        masks = masks[~deep] if masks is not None else None
    return tile_id, sid, masks


def bin_segments(seg: Segments, camera: Camera, tile: int = 32,
                 depth_tmax: np.ndarray | None = None, fast: bool = False,
                 blocks: tuple[int, int] | None = None) -> Bins:
    """Bin ``seg`` (positions relative to ``seg.camera_position``) for ``camera``.

    ``depth_tmax``: optional (H, W) per-pixel ray ends (``camera.ray_tmax()``). Returns
    ``Bins`` whose ``stats`` count segments culled behind the eye, outside the frustum and
    beyond the depth, segments covering every tile, candidate and final (segment, tile) pairs.
    ``fast``: also flag each pair whose chords cannot be clipped (``Bins.tile_fast``).
    ``blocks``: (bw, bh), at most 64 blocks a tile: also give each pair the mask of the
    tile's blocks its segment may meet (``Bins.tile_masks``).
    """
    if isinstance(tile, bool) or not isinstance(tile, (int, np.integer)) or tile < 1:
        raise BeamslError(f"'tile' must be a whole number >= 1, got {tile!r}", "binning")
    grid = _grid(camera, int(tile), depth_tmax, fast, blocks)
    chunks = range(0, len(seg), _CHUNK)
    workers = min(len(chunks), os.cpu_count() or 1, _MAX_THREADS)
    if workers > 1:  # NumPy releases the GIL in its array loops
        with ThreadPoolExecutor(workers) as pool:
            done = list(pool.map(lambda lo: _bin_chunk(seg, lo, camera, grid), chunks))
    else:
        done = [_bin_chunk(seg, lo, camera, grid) for lo in chunks]
    tiles_out = [t for d in done for t in d[0]]
    items_out = [i for d in done for i in d[1]]
    bases = [lo for lo, d in zip(chunks, done) for _ in d[1]]
    fast_out = [i for d in done for i in d[2]]
    masks_out = [i for d in done for i in d[4]]
    stats = {"segments": len(seg), **{k: sum(d[3][k] for d in done) for k in _COUNTS}}
    del done  # the pieces are freed one by one below
    ntiles = grid.tiles_x * grid.tiles_y
    total = sum(len(i) for i in items_out)
    if total > np.iinfo(np.int32).max:
        raise BeamslError(f"{total} beam-tile pairs exceed the int32 limit; use larger "
                          f"tiles or fewer beams", "binning")
    counts = np.zeros(ntiles, np.int64)
    for t in tiles_out:
        counts += np.bincount(t, minlength=ntiles)
    offsets = np.zeros(ntiles + 1, np.int64)
    np.cumsum(counts, out=offsets[1:])
    stats["pairs"] = int(total)
    items = np.empty(total, np.int32)
    tile_fast = np.empty(total, bool) if fast else None
    tile_masks = np.empty(total, np.uint64) if blocks is not None else None
    # a counting sort, piece by piece in segment order: each tile's list stays ascending
    # and no array of the pairs' count is sorted whole (memory: docs/kernel.md)
    cursor = offsets[:-1].copy()
    for k, (t, i) in enumerate(zip(tiles_out, items_out)):
        order = np.argsort(t, kind="stable")
        ts = t[order]
        n_t = np.bincount(ts, minlength=ntiles)
        first = np.cumsum(n_t) - n_t
        pos = cursor[ts] + (np.arange(len(ts)) - first[ts])
        items[pos] = i[order].astype(np.int32) + np.int32(bases[k])
        if tile_fast is not None:
            tile_fast[pos] = fast_out[k][order]
        if tile_masks is not None:
            tile_masks[pos] = masks_out[k][order]
        cursor += n_t
        tiles_out[k] = items_out[k] = None  # type: ignore[call-overload]
        if fast_out:
            fast_out[k] = None  # type: ignore[call-overload]
        if masks_out:
            masks_out[k] = None  # type: ignore[call-overload]
    if tile_fast is not None:
        stats["fast_pairs"] = int(tile_fast.sum())
    return Bins(offsets.astype(np.int32), items, grid.tiles_x, grid.tiles_y, grid.tile,
                camera.width, camera.height, stats, tile_fast, tile_masks)
