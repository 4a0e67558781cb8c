"""The pinhole camera of docs/geometry.md: basis, per-pixel ray directions and ray ends,
of a whole frame or of a crop window in it (a farm's image tile, docs/farm.md)."""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from ..base.diagnostics import BeamslError
from .budget import BYTES_PER_PIXEL, DEPTH_BYTES_PER_PIXEL, check_allocation

_WHERE = "camera"
_F32_MAX = float(np.finfo(np.float32).max)
MAX_IMAGE_SIDE = 65536  # pixels; the kernel indexes pixels with int32 (65536^2 / 2 fits)


def _vec3(value: Any, name: str) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise BeamslError(f"'{name}' must be 3 numbers, got {value!r}", _WHERE) from None
    if arr.shape != (3,):
        raise BeamslError(f"'{name}' must be 3 numbers, got shape {arr.shape}", _WHERE)
    if not np.all(np.isfinite(arr)):
        raise BeamslError(f"'{name}' is not finite ({arr.tolist()})", _WHERE)
    return arr


def _size(value: Any, name: str) -> int:
    bad = BeamslError(f"'{name}' must be a whole number in 1..{MAX_IMAGE_SIDE}, got "
                      f"{_shown(value)}", _WHERE)
    if isinstance(value, (bool, np.bool_)):
        raise bad
    if isinstance(value, (int, np.integer)):
        number = float(min(max(int(value), -1), MAX_IMAGE_SIDE + 1))
    else:
        try:
            number = float(value)
        except (TypeError, ValueError, OverflowError):
            raise bad from None
    if not (math.isfinite(number) and number == int(number) and 1 <= number <= MAX_IMAGE_SIDE):
        raise bad
    return int(number)


def _shown(value: Any) -> str:
    if isinstance(value, (int, np.integer)) and abs(int(value)) >= 10 ** 20:
        return f"a {len(str(abs(int(value))))}-digit number"
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def image_bytes(width: int, height: int, backend: str = "opencl", depth: bool = False) -> int:
    """Peak memory a render of a ``width`` x ``height`` image needs (beamsl.renderer.budget)."""
    return width * height * (BYTES_PER_PIXEL[backend] + (DEPTH_BYTES_PER_PIXEL if depth else 0))


def check_image_size(width: int, height: int, backend: str = "opencl", depth: bool = False,
                     where: str | None = _WHERE, key: str = "'width' x 'height'") -> None:
    """A clear BeamslError, before anything is allocated, when rendering a ``width`` x
    ``height`` image needs more memory than the machine has; ``key`` begins the message."""
    check_allocation(image_bytes(width, height, backend, depth),
                     f"{key}: rendering a {width} x {height} image"
                     f"{' with a depth image' if depth else ''}", where)


def _normalize(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v)


@dataclass(eq=False)
class Camera:
    """A pinhole camera looking from ``position`` towards ``look_at``.

    ``matrix`` (4x4 camera-to-world, OpenGL style: columns right, up, back, position)
    replaces ``position``/``look_at``/``up`` when given; they are then derived from it.
    ``fov`` is the vertical field of view in degrees. ``depth`` is an optional H x W
    camera-space Z image that ends each ray. Invalid values raise BeamslError naming
    the field.

    ``window`` = ``(x, y, frame_width, frame_height)`` makes this camera a crop: its
    ``width`` x ``height`` pixels are those from pixel ``(x, y)`` of the
    ``frame_width`` x ``frame_height`` frame, whose rays, plane coordinates and aspect
    they keep (``depth`` is the crop's); :meth:`crop` makes one.
    """

    position: Any = (0.0, 0.0, 0.0)
    look_at: Any = (0.0, 0.0, -1.0)
    up: Any = (0.0, 1.0, 0.0)
    fov: float = 45.0
    width: int = 640
    height: int = 480
    matrix: Any = None
    depth: Any = field(default=None, repr=False)
    window: Any = None

    def __post_init__(self) -> None:
        if self.matrix is not None:
            self._from_matrix()
        self.position = _vec3(self.position, "position")
        if np.any(np.abs(self.position) > _F32_MAX):
            raise BeamslError(f"'position' is outside the float32 range of the renderer "
                              f"({self.position.tolist()})", _WHERE)
        self.look_at = _vec3(self.look_at, "look_at")
        self.up = _vec3(self.up, "up")
        try:
            fov = float(self.fov)
        except (TypeError, ValueError):
            raise BeamslError(f"'fov' must be a number of degrees, got {self.fov!r}", _WHERE) from None
        if not (math.isfinite(fov) and 0.0 < fov < 180.0):
            raise BeamslError(f"'fov' must be between 0 and 180 degrees (exclusive), got {self.fov!r}",
                              _WHERE)
        self.fov = fov
        self.width = _size(self.width, "width")
        self.height = _size(self.height, "height")
        check_image_size(self.width, self.height, depth=self.depth is not None)
        if self.window is not None:
            self.window = self._checked_window(self.window)
        forward = self.look_at - self.position
        norm_f = float(np.linalg.norm(forward))
        if not norm_f > 0.0 or not math.isfinite(norm_f):
            raise BeamslError("'look_at' must differ from 'position'", _WHERE)
        norm_u = float(np.linalg.norm(self.up))
        if not norm_u > 0.0:
            raise BeamslError("'up' must not be the zero vector", _WHERE)
        sin_fu = float(np.linalg.norm(np.cross(forward / norm_f, self.up / norm_u)))
        if not sin_fu > 1e-9:
            raise BeamslError("'up' must not be parallel to the view direction", _WHERE)
        if self.depth is not None:
            self.depth = self._checked_depth(self.depth)

    def validate(self) -> None:
        """Check the fields again (after they were changed); raises BeamslError."""
        self.__post_init__()

    def _from_matrix(self) -> None:
        try:
            m = np.asarray(self.matrix, dtype=np.float64)
        except (TypeError, ValueError):
            raise BeamslError("'matrix' must be a 4x4 array of numbers", _WHERE) from None
        if m.shape != (4, 4):
            raise BeamslError(f"'matrix' must be 4x4, got shape {m.shape}", _WHERE)
        if not np.all(np.isfinite(m)):
            raise BeamslError("'matrix' is not finite", _WHERE)
        back = m[:3, 2]
        if not np.linalg.norm(back) > 0.0:
            raise BeamslError("'matrix' column 2 (back) must not be zero", _WHERE)
        self.matrix = m
        self.position = m[:3, 3].copy()
        self.look_at = self.position - _normalize(back)
        self.up = m[:3, 1].copy()

    def _checked_window(self, window: Any) -> tuple[int, int, int, int]:
        try:
            x, y, fw, fh = window
        except (TypeError, ValueError):
            raise BeamslError(f"'window' must be (x, y, frame_width, frame_height), got "
                              f"{_shown(window)}", _WHERE) from None
        fw, fh = _size(fw, "window frame_width"), _size(fh, "window frame_height")
        for name, v, room, side in (("x", x, fw - self.width, "width"),
                                    ("y", y, fh - self.height, "height")):
            if isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, np.integer)) \
                    or not 0 <= v <= room:
                raise BeamslError(f"'window' {name} must be a whole number in 0..{room} (the "
                                  f"crop's {side} must fit in the frame), got {_shown(v)}",
                                  _WHERE)
        return int(x), int(y), fw, fh

    def _checked_depth(self, depth: Any) -> np.ndarray:
        want = (self.height, self.width)
        # the shape first: converting a wrong-sized image to float64 could exhaust memory
        if isinstance(depth, np.ndarray) and depth.shape != want:
            raise BeamslError(f"'depth' must have shape (height, width) = "
                              f"({self.height}, {self.width}), got {depth.shape}", _WHERE)
        try:
            d = np.asarray(depth, dtype=np.float64)
        except (TypeError, ValueError, OverflowError):
            raise BeamslError("'depth' must be an H x W array of numbers", _WHERE) from None
        if d.shape != want:
            raise BeamslError(f"'depth' must have shape (height, width) = "
                              f"({self.height}, {self.width}), got {d.shape}", _WHERE)
        bad = ~np.isfinite(d) | (d < 0.0)
        if np.any(bad):
            y, x = (int(i) for i in np.argwhere(bad)[0])
            raise BeamslError(f"'depth' at pixel (x={x}, y={y}) must be finite and >= 0, "
                              f"got {d[y, x]!r}", _WHERE)
        return d

    @property
    def tan_half_fov(self) -> float:
        """``k = tan(fov / 2)``."""
        return math.tan(math.radians(self.fov) * 0.5)

    @property
    def aspect(self) -> float:
        """``W / H`` of the frame (of the whole frame for a crop)."""
        fw, fh = self.frame_size
        return fw / fh

    @property
    def frame_size(self) -> tuple[int, int]:
        """``(W, H)`` of the frame: this camera's size, or the whole frame's for a crop."""
        return (self.width, self.height) if self.window is None else self.window[2:]

    @property
    def origin(self) -> tuple[int, int]:
        """The frame pixel of this camera's pixel (0, 0): (0, 0) but for a crop."""
        return (0, 0) if self.window is None else self.window[:2]

    def crop(self, x: int, y: int, width: int, height: int) -> "Camera":
        """The ``width`` x ``height`` pixels from pixel ``(x, y)`` of this camera's image,
        as a camera whose every per-pixel quantity equals this one's there."""
        width, height = _size(width, "width"), _size(height, "height")
        for v in (x, y):
            if isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, np.integer)):
                raise BeamslError(f"a crop's corner must be whole numbers, got {_shown(v)}",
                                  _WHERE)
        if x < 0 or y < 0 or x + width > self.width or y + height > self.height:
            raise BeamslError(f"a {width} x {height} crop at ({x}, {y}) does not fit in the "
                              f"{self.width} x {self.height} image", _WHERE)
        x, y = int(x), int(y)
        depth = None if self.depth is None else \
            np.asarray(self.depth)[y:y + height, x:x + width].copy()
        ox, oy = self.origin
        return replace(self, width=width, height=height, depth=depth,
                       window=(ox + x, oy + y, *self.frame_size))

    def pixel_ids(self) -> np.ndarray:
        """(H, W) int64: each pixel's index ``y * W + x`` in the frame (the whole frame's,
        for a crop), which names the pixel wherever it is rendered."""
        (ox, oy), fw = self.origin, self.frame_size[0]
        rows = np.arange(oy, oy + self.height, dtype=np.int64)
        return rows[:, None] * fw + np.arange(ox, ox + self.width, dtype=np.int64)[None, :]

    def basis(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(forward, right, true_up)`` as float64 unit vectors, per docs/geometry.md."""
        f = _normalize(self.look_at - self.position)
        r = _normalize(np.cross(f, self.up))
        t = np.cross(r, f)
        return f, r, t

    def plane_coords(self, px: np.ndarray, py: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Image-plane coordinates ``(x, y)`` (at distance 1 along forward) of this camera's
        pixels (a crop's: of the frame pixels they are)."""
        k = self.tan_half_fov
        (ox, oy), (fw, fh) = self.origin, self.frame_size
        px = np.asarray(px, dtype=np.float64) + ox
        py = np.asarray(py, dtype=np.float64) + oy
        x = (2.0 * (px + 0.5) / fw - 1.0) * k * self.aspect
        y = (1.0 - 2.0 * (py + 0.5) / fh) * k
        return x, y

    def ray_directions(self) -> np.ndarray:
        """(H, W, 3) float64 unit ray directions; row 0 is the top of the image."""
        f, r, t = self.basis()
        x, y = self.plane_coords(np.arange(self.width), np.arange(self.height))
        dirs = f + x[None, :, None] * r + y[:, None, None] * t
        return dirs / np.linalg.norm(dirs, axis=-1, keepdims=True)

    def ray_tmax(self) -> np.ndarray:
        """(H, W) float64 ray ends: +inf without a depth image, else ``depth / dot(dir, f)``."""
        if self.depth is None:
            return np.full((self.height, self.width), np.inf)
        depth = self._checked_depth(self.depth)
        f = self.basis()[0]
        return depth / (self.ray_directions() @ f)

    def with_size(self, width: int, height: int) -> "Camera":
        """The same camera at another resolution (a depth image is resampled nearest)."""
        if self.window is not None:
            raise BeamslError("a crop cannot be resized: resize the frame's camera, then "
                              "crop it", _WHERE)
        width = _size(width, "width")
        height = _size(height, "height")
        depth = None
        if self.depth is not None:
            rows = ((np.arange(height) + 0.5) * self.height / height).astype(np.int64)
            cols = ((np.arange(width) + 0.5) * self.width / width).astype(np.int64)
            depth = np.asarray(self.depth)[np.minimum(rows, self.height - 1)[:, None],
                                           np.minimum(cols, self.width - 1)[None, :]]
        return replace(self, width=width, height=height, depth=depth)
