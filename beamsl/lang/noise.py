"""Gradient noise, cell noise and integer hashes: the float64 reference of runtime/noise.cl.

Every function is vectorised (NumPy broadcasting) and bit-for-bit deterministic in its
integer part: lattice points and ints are hashed with Wellons' *lowbias32* in wrapping
uint32 arithmetic, exactly as the OpenCL twin does, so cell values and hashes agree
exactly and the float parts agree to float32 rounding (about 1e-6).

Lattice coordinates are ``floor(x)`` after clamping ``x`` to [-2**30, 2**30] (NaN reads as
-2**30, as IEEE fmin/fmax do); gradient noise of a non-finite coordinate is NaN.  The
OpenCL side sees float32 coordinates, so the two agree to 1e-5 for float32-representable
inputs of any size up to 2**24 (beyond that every float32 is an integer and snoise is 0).
A float64 input that float32 rounds moves by up to ulp/2 (4.9e-4 at |x| = 1e4); the value
moves by at most that times the slope (<= 2.7 for snoise1), about 1.3e-3 at 1e4.
"""
from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

LATTICE_LIMIT = 2.0 ** 30

# Seeds keep the streams (1D/3D noise, 1D/3D cells, hash1, hash2) independent.
SEED_NOISE1 = 0x3C6EF372
SEED_NOISE3 = 0xA54FF53A
SEED_CELL1 = 0x510E527F
SEED_CELL3 = 0x9B05688C
SEED_HASH1 = 0x9E3779B9
SEED_HASH2 = 0x1F83D9AB
SEED_HASH3 = 0x5BE0CD19

# |snoise| bounds before scaling: 1D gradients are +-1..+-8 (max 4 at a cell centre);
# 3D improved-Perlin gradients give sup 1.0363538112 at f ~ (0.3553, 0.4815, 0.5).
# The scales leave a 1e-4 margin so float32 rounding can never leave [-1, 1].
NOISE1_SCALE = 0.9999 / 4.0
NOISE3_SUP = 1.0363538112
NOISE3_SCALE = 0.9999 / NOISE3_SUP

_INV_2_24 = 1.0 / 16777216.0


def _u32(x: ArrayLike) -> np.ndarray:
    """An int array as wrapping uint32 (two's complement bits of the low 32 bits)."""
    a = np.asarray(x)
    if a.dtype.kind == "f":
        a = np.trunc(a)
    return a.astype(np.int64).astype(np.uint32)


def lowbias32(x: ArrayLike) -> np.ndarray:
    """Chris Wellons' lowbias32 integer hash, uint32 in and out (wrapping)."""
    h = np.array(x, dtype=np.uint32, copy=True)
    with np.errstate(over="ignore"):
        h ^= h >> np.uint32(16)
        h *= np.uint32(0x7FEB352D)
        h ^= h >> np.uint32(15)
        h *= np.uint32(0x846CA68B)
        h ^= h >> np.uint32(16)
    return h


def _add(a: np.ndarray, b: int | np.ndarray) -> np.ndarray:
    with np.errstate(over="ignore"):
        return (a + np.uint32(b) if isinstance(b, int) else a + b).astype(np.uint32)


def _unit(h: np.ndarray) -> np.ndarray:
    """Top 24 bits of a hash as a float64 in [0, 1) (exact in float32 too)."""
    return (h >> np.uint32(8)).astype(np.float64) * _INV_2_24


def _lattice(x: np.ndarray) -> np.ndarray:
    return _u32(np.floor(np.fmin(np.fmax(x, -LATTICE_LIMIT), LATTICE_LIMIT)))


def _fade(t: np.ndarray) -> np.ndarray:
    return t * t * t * (t * (t * 6.0 - 15.0) + 10.0)


def _lerp(a: np.ndarray, b: np.ndarray, t: np.ndarray) -> np.ndarray:
    return a + t * (b - a)


def _grad1(h: np.ndarray, d: np.ndarray) -> np.ndarray:
    b = (h >> np.uint32(28)).astype(np.int64)
    g = 1.0 + (b & 7)
    return np.where((b & 8) != 0, -g, g) * d


def _grad3(h: np.ndarray, dx: np.ndarray, dy: np.ndarray, dz: np.ndarray) -> np.ndarray:
    """Ken Perlin's improved-noise gradients (the 12 cube edges) from a hash's top 4 bits."""
    b = (h >> np.uint32(28)).astype(np.int64)
    u = np.where(b < 8, dx, dy)
    v = np.where(b < 4, dy, np.where((b == 12) | (b == 14), dx, dz))
    return np.where((b & 1) != 0, -u, u) + np.where((b & 2) != 0, -v, v)


def snoise1(x: ArrayLike) -> np.ndarray:
    """Signed 1D gradient noise (quintic fade), in [-1, 1].

    The exact extremes are +-0.9999, taken at cell centres whose end gradients are +-8;
    0 at every integer.  NaN/inf in give NaN out.
    """
    x = np.asarray(x, dtype=np.float64)
    i = _lattice(x)
    with np.errstate(invalid="ignore"):
        f = x - np.floor(x)
    h0 = lowbias32(_add(i, SEED_NOISE1))
    h1 = lowbias32(_add(_add(i, 1), SEED_NOISE1))
    return NOISE1_SCALE * _lerp(_grad1(h0, f), _grad1(h1, f - 1.0), _fade(f))


def noise1(x: ArrayLike) -> np.ndarray:
    """OSL-style 1D noise ``0.5 + 0.5 * snoise1(x)``, in [0, 1].

    The extremes 0.00005 and 0.99995 are both reached (at cell centres).
    """
    return 0.5 + 0.5 * snoise1(x)


def snoise3(x: ArrayLike, y: ArrayLike, z: ArrayLike) -> np.ndarray:
    """Signed 3D improved Perlin noise (quintic fade), in [-1, 1].

    |snoise3| <= 0.9999: the supremum over all gradient choices of improved gradient
    noise is 1.0363538 (at f ~ (0.3553, 0.4815, 0.5) and its mirror images), scaled by
    0.9999/1.0363538; 0 at every lattice point.  NaN/inf in give NaN out.
    """
    x, y, z = np.broadcast_arrays(*(np.asarray(c, dtype=np.float64) for c in (x, y, z)))
    ix, iy, iz = _lattice(x), _lattice(y), _lattice(z)
    with np.errstate(invalid="ignore"):
        fx, fy, fz = x - np.floor(x), y - np.floor(y), z - np.floor(z)
    hz = [lowbias32(_add(_add(iz, c), SEED_NOISE3)) for c in (0, 1)]
    hyz = [[lowbias32(_add(_add(iy, b), hz[c])) for c in (0, 1)] for b in (0, 1)]
    corner = {}
    for a in (0, 1):
        for b in (0, 1):
            for c in (0, 1):
                h = lowbias32(_add(_add(ix, a), hyz[b][c]))
                corner[a, b, c] = _grad3(h, fx - a, fy - b, fz - c)
    u, v, w = _fade(fx), _fade(fy), _fade(fz)
    x00 = _lerp(corner[0, 0, 0], corner[1, 0, 0], u)
    x10 = _lerp(corner[0, 1, 0], corner[1, 1, 0], u)
    x01 = _lerp(corner[0, 0, 1], corner[1, 0, 1], u)
    x11 = _lerp(corner[0, 1, 1], corner[1, 1, 1], u)
    return NOISE3_SCALE * _lerp(_lerp(x00, x10, v), _lerp(x01, x11, v), w)


def noise3(x: ArrayLike, y: ArrayLike, z: ArrayLike) -> np.ndarray:
    """OSL-style 3D noise ``0.5 + 0.5 * snoise3(x, y, z)``, within [0.00005, 0.99995]."""
    return 0.5 + 0.5 * snoise3(x, y, z)


def cellnoise1(x: ArrayLike) -> np.ndarray:
    """A value in [0, 1) constant on each unit cell [k, k+1), from a hash of floor(x)."""
    x = np.asarray(x, dtype=np.float64)
    return _unit(lowbias32(_add(_lattice(x), SEED_CELL1)))


def cellnoise3(x: ArrayLike, y: ArrayLike, z: ArrayLike) -> np.ndarray:
    """A value in [0, 1) constant on each unit cube, from a hash of the floor of (x, y, z)."""
    x, y, z = np.broadcast_arrays(*(np.asarray(c, dtype=np.float64) for c in (x, y, z)))
    h = lowbias32(_add(_lattice(z), SEED_CELL3))
    h = lowbias32(_add(_lattice(y), h))
    return _unit(lowbias32(_add(_lattice(x), h)))


def hash1(i: ArrayLike) -> np.ndarray:
    """A float in [0, 1) from an int (e.g. a beamID): 24 bits of lowbias32(i + seed).

    Ints are taken modulo 2**32 (float arrays are truncated first); the map from the low
    32 bits of i to the 24-bit result is a fixed bijection followed by a shift.
    """
    return _unit(lowbias32(_add(_u32(i), SEED_HASH1)))


def hash2(i: ArrayLike, j: ArrayLike) -> np.ndarray:
    """A float in [0, 1) from two ints: a second, independent stream per ``j``."""
    i, j = np.broadcast_arrays(_u32(i), _u32(j))
    return _unit(lowbias32(_add(i, lowbias32(_add(j, SEED_HASH2)))))


def hash3(i: ArrayLike, j: ArrayLike, k: ArrayLike) -> np.ndarray:
    """A float in [0, 1) from three ints (a generator's stream, particle and seed)."""
    i, j, k = np.broadcast_arrays(_u32(i), _u32(j), _u32(k))
    return _unit(lowbias32(_add(i, lowbias32(_add(j, lowbias32(_add(k, SEED_HASH3)))))))
