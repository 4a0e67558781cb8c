"""1D colour textures: loading, linear-filtered lookup with wrap modes, device packing;
and the 2D surface textures of occluders (``SurfaceTexture``).

A texture is one row of RGB texels.  Coordinate ``s`` runs over [0, 1] across the
texture; texel ``i`` of ``W`` is centred at ``(i + 0.5) / W`` and lookups filter linearly
between the two nearest texel centres.  Wrap modes use OpenImageIO's names: ``periodic``
(default; repeats), ``clamp`` (edge texels extend), ``black`` (outside is black, so the
outer half-texels fade to half), ``mirror`` (texels repeat reflected: 0..W-1, W-1..0, ...).

``Texture.lookup`` is the float64 reference of ``bsl_tex_s``/``bsl_tex_v`` in
runtime/texture.cl.  Both first clamp ``s`` to [-2**20, 2**20] (NaN reads as -2**20, +inf
as 2**20), then subtract the nearest multiple of the period (periodic 1, mirror 2; exact in
float32) or clamp it to [-1, 2] (clamp, black), so every coordinate, however large, gives
a defined texel pair.  The device splits ``x = s W - 0.5`` into integer and fraction with
an fma residual, so for float32 ``s`` the two agree to ~1e-7 times the texel contrast at
any width (float32 ``s`` itself resolves ``|s| * 6e-8``: ``s = 1000.3`` is only good to 6e-5).
"""
from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np
from numpy.typing import ArrayLike

from ..base.diagnostics import BeamslError
from ..base.images import read_image
from ..base.inputs import UNCONFINED, FileAccess

WRAP_PERIODIC = 0
WRAP_CLAMP = 1
WRAP_BLACK = 2
WRAP_MIRROR = 3
WRAP_MODES: dict[str, int] = {
    "periodic": WRAP_PERIODIC,
    "clamp": WRAP_CLAMP,
    "black": WRAP_BLACK,
    "mirror": WRAP_MIRROR,
}
COORD_LIMIT = 2.0 ** 20


def wrap_code(wrap: str | int) -> int:
    """The device code (0..3) of a wrap mode name or code; BeamslError if unknown."""
    if isinstance(wrap, (int, np.integer)) and int(wrap) in WRAP_MODES.values():
        return int(wrap)
    if isinstance(wrap, str) and wrap in WRAP_MODES:
        return WRAP_MODES[wrap]
    raise BeamslError(f"unknown texture wrap mode {wrap!r}; use one of {', '.join(WRAP_MODES)}")


def _reduce(s: np.ndarray, wrap: int) -> np.ndarray:
    s = np.fmin(np.fmax(s, -COORD_LIMIT), COORD_LIMIT)
    if wrap == WRAP_PERIODIC:
        return s - np.rint(s)
    if wrap == WRAP_MIRROR:
        return s - 2.0 * np.rint(0.5 * s)
    return np.clip(s, -1.0, 2.0)


def _index(i: np.ndarray, width: int, wrap: int) -> tuple[np.ndarray, np.ndarray]:
    """Texel index in [0, W) and a 0/1 weight (0 for black outside) for each raw index."""
    ones = np.ones(i.shape)
    if wrap == WRAP_PERIODIC:
        return np.where(i < 0, i + width, np.where(i >= width, i - width, i)), ones
    if wrap == WRAP_MIRROR:
        m = np.where(i < 0, i + 2 * width, np.where(i >= 2 * width, i - 2 * width, i))
        return np.where(m >= width, 2 * width - 1 - m, m), ones
    inside = (i >= 0) & (i < width)
    k = ones if wrap == WRAP_CLAMP else inside.astype(np.float64)
    return np.clip(i, 0, width - 1), k


def lookup_texels(texels: np.ndarray, s: ArrayLike, wrap: str | int = "periodic") -> np.ndarray:
    """Linear-filtered lookup in a (W, 3) texel array at coordinates ``s``: shape s.shape + (3,)."""
    code = wrap_code(wrap)
    width = texels.shape[0]
    s = _reduce(np.asarray(s, dtype=np.float64), code)
    x = s * width - 0.5
    fl = np.floor(x)
    t = (x - fl)[..., None]
    i0 = fl.astype(np.int64)
    j0, k0 = _index(i0, width, code)
    j1, k1 = _index(i0 + 1, width, code)
    tex = texels.astype(np.float64)
    a = tex[j0] * k0[..., None]
    b = tex[j1] * k1[..., None]
    return a + t * (b - a)


@dataclass(frozen=True, eq=False)
class Texture:
    """A 1D RGB texture: ``texels`` is a read-only float32 (W, 3) array, W >= 1."""

    texels: np.ndarray
    path: str = "<memory>"

    @property
    def width(self) -> int:
        return int(self.texels.shape[0])

    def lookup(self, s: ArrayLike, wrap: str | int = "periodic") -> np.ndarray:
        """RGB at coordinates ``s`` (any shape) as float64 of shape s.shape + (3,)."""
        return lookup_texels(self.texels, s, wrap)


def texture_from_array(texels: ArrayLike, path: str = "<memory>") -> Texture:
    """A Texture from W grey values, (W, 1) grey, or (W, 3) RGB texels (all finite)."""
    try:
        a = np.array(texels, dtype=np.float32)
    except (TypeError, ValueError) as e:
        raise BeamslError(f"texels are not numeric: {e}", path) from None
    if a.ndim == 1:
        a = a[:, None]
    if a.ndim != 2 or a.shape[0] == 0 or a.shape[1] not in (1, 3):
        raise BeamslError(f"texels must be (W,), (W, 1) or (W, 3) with W >= 1, "
                          f"got shape {a.shape}", path)
    if a.shape[1] == 1:
        a = np.repeat(a, 3, axis=1)
    bad = ~np.isfinite(a)
    if bad.any():
        i, c = (int(v) for v in np.argwhere(bad)[0])
        raise BeamslError(f"texel {i} channel {'RGB'[c]} is not finite ({a[i, c]})", path)
    a.setflags(write=False)
    return Texture(a, path)


_CACHE: dict[tuple[str, int, int], Texture] = {}


def load_texture(path: str | os.PathLike[str], *, access: FileAccess = UNCONFINED) -> Texture:
    """Load a 1D texture from row 0 (the top row) of an image file, cached.

    A 1D texture is normally a W x 1 image; taller images contribute only row 0.  Colours
    are linear (sRGB-tagged files such as PNG are decoded by OIIO); one- and two-channel
    images are grey broadcast to RGB; otherwise the first three channels (R, G, B in
    OIIO's order) are used and alpha is dropped.  The cache key is (resolved path, mtime, size), so
    an edited file is reloaded.  Missing, unreadable, empty, oversized or non-finite files, and
    in confined mode (``access``) files outside its folders, raise BeamslError naming the path
    (and the texel at fault).
    """
    def build(pixels: np.ndarray) -> Texture:
        row = pixels[0]
        return texture_from_array(row[:, :3] if row.shape[1] >= 3 else row[:, :1], str(path))

    return _cached(path, access, str(path), _CACHE, build)


def _cached(path: str | os.PathLike[str], access: FileAccess, where: str,
            cache: dict[tuple[str, int, int], Any], build: Callable[[np.ndarray], Any]) -> Any:
    """``build(pixels)`` of the image at ``path`` (read through ``access``), cached by
    (resolved path, mtime, size) so an edited file is read again; errors name ``where``."""
    p = access.check(path, "texture", where)
    try:
        resolved = p.resolve()
        st = resolved.stat()
    except (OSError, RuntimeError, ValueError):
        raise BeamslError("texture file not found", where) from None
    key = (str(resolved), st.st_mtime_ns, st.st_size)
    cached = cache.get(key)
    if cached is not None:
        return cached
    try:
        pixels = read_image(resolved)
    except BeamslError as e:  # named as written: /proc/self/mem, not /proc/<pid>/mem
        raise BeamslError(e.message.replace(str(resolved), str(path)), where) from None
    value = build(pixels)
    for stale in [k for k in cache if k[0] == key[0]]:
        del cache[stale]
    cache[key] = value
    return value


@dataclass(frozen=True, eq=False)
class SurfaceTexture:
    """A 2D RGB texture of a surface's albedo: ``texels`` (H, W, 3) float32, linear, row 0
    the image's top.  Coordinates (u, v) follow OBJ, USD and Mitsuba: (0, 0) is the image's
    bottom-left corner, (1, 1) its top-right; texel centres at ((i + 0.5) / W,
    1 - (j + 0.5) / H), bilinear between the four nearest, repeating (periodic) both ways."""

    texels: np.ndarray
    path: str = "<memory>"

    def lookup(self, uv: ArrayLike) -> np.ndarray:
        """(n, 3) float64 RGB at the (n, 2) coordinates ``uv`` (non-finite reads as 0)."""
        a = np.asarray(uv, dtype=np.float64).reshape(-1, 2)
        a = np.where(np.isfinite(a), a, 0.0)
        h, w = self.texels.shape[:2]
        x = (a[:, 0] - np.floor(a[:, 0])) * w - 0.5
        y = (np.ceil(a[:, 1]) - a[:, 1]) * h - 0.5  # distance down from the top edge
        x0, y0 = np.floor(x), np.floor(y)
        fx, fy = (x - x0)[:, None], (y - y0)[:, None]
        i0, j0 = x0.astype(np.int64) % w, y0.astype(np.int64) % h
        i1, j1 = (i0 + 1) % w, (j0 + 1) % h
        t = self.texels
        top = t[j0, i0] * (1.0 - fx) + t[j0, i1] * fx
        bottom = t[j1, i0] * (1.0 - fx) + t[j1, i1] * fx
        return top * (1.0 - fy) + bottom * fy


_SURFACE_CACHE: dict[tuple[str, int, int], SurfaceTexture] = {}


def load_surface_texture(path: str | os.PathLike[str], *, access: FileAccess = UNCONFINED,
                         where: str | None = None) -> SurfaceTexture:
    """A surface texture from an image file (linear colour, as ``load_texture``; grey
    broadcast to RGB, alpha dropped; texels must be finite and in [0, 1], being albedos),
    cached by (resolved path, mtime, size).  Bad files raise BeamslError naming ``where``."""
    where = where if where is not None else str(path)

    def build(pixels: np.ndarray) -> SurfaceTexture:
        a = pixels[..., :3] if pixels.shape[2] >= 3 else np.repeat(pixels[..., :1], 3, axis=2)
        a = np.ascontiguousarray(a, dtype=np.float32)
        bad = ~np.isfinite(a) | (a < 0.0) | (a > 1.0)
        if bad.any():
            j, i, c = (int(v) for v in np.argwhere(bad)[0])
            raise BeamslError(f"texel ({i}, {j}) channel {'RGB'[c]} is {a[j, i, c]}: an "
                              "albedo texture holds values in [0, 1]", where)
        a.setflags(write=False)
        return SurfaceTexture(a, str(path))

    return _cached(path, access, where, _SURFACE_CACHE, build)


@dataclass
class TextureSet:
    """Several textures packed into one float32 buffer for the device, addressed by index.

    ``texels`` is flat RGB: texel ``i`` of entry ``k`` is at
    ``texels[3 * (offset_k + i) + c]``.  ``table`` is int32 (n, 3) rows of
    (offset in texels, width, wrap code), the arguments of ``bsl_tex_*``.  Adding the same
    texture with the same wrap again returns the existing index.
    """

    _entries: list[tuple[Texture, int]] = field(default_factory=list)

    def add(self, texture: Texture, wrap: str | int = "periodic") -> int:
        """Append ``texture`` with a wrap mode; returns its index."""
        code = wrap_code(wrap)
        for k, (t, w) in enumerate(self._entries):
            if t is texture and w == code:
                return k
        self._entries.append((texture, code))
        return len(self._entries) - 1

    def __len__(self) -> int:
        return len(self._entries)

    def entry(self, index: int) -> tuple[Texture, int]:
        """(texture, wrap code) of entry ``index``."""
        if not 0 <= index < len(self._entries):
            raise BeamslError(f"texture index {index} out of range (have {len(self._entries)})")
        return self._entries[index]

    @property
    def table(self) -> np.ndarray:
        rows = []
        offset = 0
        for tex, code in self._entries:
            rows.append((offset, tex.width, code))
            offset += tex.width
        return np.array(rows, dtype=np.int32).reshape(len(rows), 3)

    @property
    def texels(self) -> np.ndarray:
        """All texels, flat float32; one black texel when the set is empty (no empty buffers)."""
        if not self._entries:
            return np.zeros(3, dtype=np.float32)
        return np.concatenate([t.texels.reshape(-1) for t, _ in self._entries])

    def lookup(self, index: int, s: ArrayLike) -> np.ndarray:
        """Reference lookup of entry ``index`` with its wrap mode."""
        tex, code = self.entry(index)
        return tex.lookup(s, code)
