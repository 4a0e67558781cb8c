"""Emitters: where a procedural beam generator's particles come from.  Each emitter gives
``Particles`` (position, unit direction, curve parameter, source element, and the file's
width and colour there) for a generator shader, deterministically in (count, seed,
sampler):

- ``PointEmitter``: the points of a point set, particle i on point i mod M;
- ``CurveEmitter``: stratified by arc length over polylines (``vertex_particles``: one a
  vertex);
- ``MeshEmitter``: uniform by area over a triangle mesh, stratified by the area CDF.

``emitter_from_spec`` builds one from a scene file's description, inline or from a file
(beamsl.generation.curve_files for points and curves, occluders.load_mesh_file for meshes).
"""
from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path
import re
from typing import Any

import numpy as np

from ..base.diagnostics import BeamslError
from ..base.inputs import UNCONFINED, FileAccess, shown_path
from ..base.values import shown
from ..renderer.budget import check_allocation
from .curve_files import (CURVE_FORMATS, CurveData, PointData, WrongContent, curves_from_lists,
                          load_curves, load_points, numbers_array, points_from_lists)
from .occluders import MAX_COORD, MESH_FORMATS, _mesh_arrays, load_mesh_file
from .sampling import check_int, check_seed_sampler, unit_samples

EMITTER_TYPES = ("points", "curves", "mesh")
MAX_PARTICLES = 2 ** 31 - 1   # particle and element ids are int32 on the device
MAX_ELEMENTS = 2 ** 31 - 1
# P, N, Cd (72), s, width (16), element (4), three unit samples (24) and temporaries
BYTES_PER_PARTICLE = 256

_SPEC_KEYS = {
    "points": ("type", "points", "normals", "widths", "colors", "file"),
    "curves": ("type", "curves", "widths", "colors", "file"),
    "mesh": ("type", "vertices", "faces", "file"),
}
_INLINE = {"points": ("points",), "curves": ("curves",), "mesh": ("vertices", "faces")}


@dataclass(eq=False)
class Particles:
    """What an emitter gives a generator shader, one row per particle (all float64 unless
    noted).  ``P`` (n, 3) position; ``N`` (n, 3) unit vector: a mesh face's geometric
    normal, a curve's unit tangent at P, or a point's normal ((0, 0, 1) where none is
    given); ``s`` (n,) the arc-length fraction of P along its curve in [0, 1], for meshes
    and points particle index / max(n - 1, 1); ``element`` (n,) int32 the curve, triangle
    or point it came from; ``width`` (n,) the file's width there (0 where none);
    ``Cd`` (n, 3) the file's colour there (1 where none)."""

    P: np.ndarray
    N: np.ndarray
    s: np.ndarray
    element: np.ndarray
    width: np.ndarray
    Cd: np.ndarray

    def __len__(self) -> int:
        return len(self.P)


# ------------------------------------------------------------------ checks

def _count(count: object, where: str) -> int:
    count = check_int(count, "count", 0, MAX_PARTICLES, where)
    check_allocation(float(BYTES_PER_PARTICLE) * count, f"'count': {count} particles", where)
    return count


def _rows(value: Any, label: str, where: str, tail: tuple[int, ...], n: int | None = None,
          per: str = "point") -> np.ndarray:
    """``value`` as a finite float64 (n, *tail) array (NumPy arrays or nested lists)."""
    if isinstance(value, np.ndarray) and value.dtype.kind in "iuf":
        arr = value.astype(np.float64)
        if arr.shape[1:] != tail or arr.ndim != 1 + len(tail):
            want = ", ".join(["n"] + [str(t) for t in tail])
            raise BeamslError(f"'{label}' must have shape ({want}{',' * (not tail)}), got "
                              f"{arr.shape}", where)
        ok = np.isfinite(arr.reshape(len(arr), -1)).all(axis=1)
        if not ok.all():
            i = int(np.flatnonzero(~ok)[0])
            raise BeamslError(f"'{label}[{i}]' is not finite ({arr[i].tolist()})", where)
    else:
        arr = numbers_array(value, label, where, tail)
    if n is not None and len(arr) != n:
        raise BeamslError(f"'{label}' must hold {n} values (one a {per}), got {len(arr)}",
                          where)
    return arr


def _coords(arr: np.ndarray, label: str, where: str) -> None:
    big = np.abs(arr) > MAX_COORD
    if big.any():
        i = int(np.flatnonzero(big.any(axis=1))[0])
        raise BeamslError(f"'{label}[{i}]' {arr[i].tolist()} is beyond the coordinate limit "
                          f"{MAX_COORD:g}", where)


def _unit_rows(v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rows of ``v`` normalised (pre-scaled: tiny or huge ones neither under- nor overflow)
    and their lengths; zero rows stay zero."""
    scale = np.abs(v).max(axis=1) if len(v) else np.zeros(0)
    safe = np.where(scale > 0.0, scale, 1.0)
    e = v / safe[:, None]
    norm = np.sqrt(np.einsum("ij,ij->i", e, e))
    unit = np.where((scale > 0.0)[:, None], e / np.where(norm > 0.0, norm, 1.0)[:, None], 0.0)
    return unit, norm * scale


def _index_fraction(n: int) -> np.ndarray:
    return np.arange(n, dtype=np.float64) / max(n - 1, 1)


# ------------------------------------------------------------------ points

class PointEmitter:
    """Particles on the points of a point set: particle i is point ``i % M``, so
    ``emit(len(emitter))`` gives each point once."""

    def __init__(self, points: Any, normals: Any = None, width: Any = None,
                 color: Any = None, where: str = "point emitter") -> None:
        self.where = where
        self.points = _rows(points, "points", where, (3,))
        m = len(self.points)
        if m == 0:
            raise BeamslError("the point emitter holds no points", where)
        if m > MAX_ELEMENTS:
            raise BeamslError(f"the point emitter holds {m} points; the limit is "
                              f"{MAX_ELEMENTS}", where)
        _coords(self.points, "points", where)
        if normals is None:
            self.normals = np.broadcast_to(np.array([0.0, 0.0, 1.0]), (m, 3))
        else:
            raw = _rows(normals, "normals", where, (3,), m)
            self.normals, length = _unit_rows(raw)
            zero = np.flatnonzero(length == 0.0)
            if zero.size:
                raise BeamslError(f"'normals[{zero[0]}]' is the zero vector: point "
                                  f"{zero[0]} has no direction", where)
        self.width = np.zeros(m) if width is None else _rows(width, "width", where, (), m)
        if (self.width < 0.0).any():
            i = int(np.flatnonzero(self.width < 0.0)[0])
            raise BeamslError(f"'width[{i}]' must be >= 0, got {self.width[i]}", where)
        self.color = (np.ones((m, 3)) if color is None else _rows(color, "color", where,
                                                                  (3,), m))

    @classmethod
    def from_data(cls, data: PointData, where: str = "point emitter") -> "PointEmitter":
        return cls(data.points, data.normals, data.width, data.color, where)

    @classmethod
    def from_file(cls, path: str | os.PathLike[str], access: FileAccess = UNCONFINED,
                  where: str | None = None, time_code: float | None = None
                  ) -> "PointEmitter":
        name = where if where is not None else str(path)
        return cls.from_data(load_points(path, access, name, time_code), name)

    def __len__(self) -> int:
        return len(self.points)

    def emit(self, count: int, seed: int = 0, sampler: str = "sobol") -> Particles:
        """``count`` particles, particle i on point i % M (seed and sampler are checked but
        change nothing: there is nothing to sample)."""
        n = _count(count, self.where)
        check_seed_sampler(seed, sampler, self.where)
        k = np.arange(n, dtype=np.int64) % len(self.points)
        return Particles(self.points[k], np.array(self.normals[k]), _index_fraction(n),
                         k.astype(np.int32), self.width[k], self.color[k])


# ------------------------------------------------------------------ curves

class CurveEmitter:
    """Particles on polylines in CSR form (like beamsl.renderer.beams.CurvedBeams): curve
    ``k`` has vertices ``offsets[k]:offsets[k+1]``, with optional per-vertex ``width`` and
    ``color``.  ``emit`` stratifies particles by arc length over all curves together."""

    def __init__(self, vertices: Any, offsets: Any, width: Any = None, color: Any = None,
                 where: str = "curve emitter") -> None:
        self.where = where
        v = self._vertices(vertices, where)
        self.offsets = self._offsets(offsets, len(v), where)
        n_curves = len(self.offsets) - 1
        if n_curves > MAX_ELEMENTS:
            raise BeamslError(f"the curve emitter holds {n_curves} curves; the limit is "
                              f"{MAX_ELEMENTS}", where)
        counts = np.diff(self.offsets)
        curve_of = np.repeat(np.arange(n_curves), counts)
        finite = np.isfinite(v).all(axis=1)
        if not finite.all():
            i = int(np.flatnonzero(~finite)[0])
            k = int(curve_of[i])
            raise BeamslError(f"curve {k}, vertex {i - int(self.offsets[k])} is not finite "
                              f"({v[i].tolist()})", where)
        big = (np.abs(v) > MAX_COORD).any(axis=1)
        if big.any():
            i = int(np.flatnonzero(big)[0])
            k = int(curve_of[i])
            raise BeamslError(f"curve {k}, vertex {i - int(self.offsets[k])} {v[i].tolist()} "
                              f"is beyond the coordinate limit {MAX_COORD:g}", where)
        short = np.flatnonzero(counts < 2)
        if short.size:
            raise BeamslError(f"curve {short[0]} has {counts[short[0]]} vertices; a curve "
                              "needs at least 2", where)
        self.vertices = v
        m = len(v)
        self.width = np.zeros(m) if width is None else self._per_vertex(width, "width", (),
                                                                        curve_of)
        if (self.width < 0.0).any():
            i = int(np.flatnonzero(self.width < 0.0)[0])
            k = int(curve_of[i])
            raise BeamslError(f"curve {k}, vertex {i - int(self.offsets[k])}: 'width' must be "
                              f">= 0, got {self.width[i]}", where)
        self.color = (np.ones((m, 3)) if color is None
                      else self._per_vertex(color, "color", (3,), curve_of))
        # segment a joins vertices a and a + 1 of one curve
        inner = np.ones(m, dtype=bool)
        inner[self.offsets[1:] - 1] = False
        self._seg_start = np.flatnonzero(inner)
        self._seg_curve = curve_of[self._seg_start]
        self._seg_dir, self._seg_len = _unit_rows(v[self._seg_start + 1] - v[self._seg_start])
        # arc length at each vertex along its own curve
        arc = np.zeros(m)
        np.add.at(arc, self._seg_start + 1, self._seg_len)
        arc = np.cumsum(arc)
        self._vertex_arc = arc - arc[self.offsets[:-1]][curve_of]
        self.curve_length = self._vertex_arc[self.offsets[1:] - 1]
        flat = np.flatnonzero(~(self.curve_length > 0.0))
        if flat.size:
            raise BeamslError(f"curve {flat[0]} has zero length (all its vertices coincide)",
                              where)
        if not np.isfinite(self.curve_length).all():
            k = int(np.flatnonzero(~np.isfinite(self.curve_length))[0])
            raise BeamslError(f"curve {k} is too long: its length overflows", where)
        # emission chooses among the segments of positive length only
        self._live = np.flatnonzero(self._seg_len > 0.0)
        self._cum = np.concatenate([[0.0], np.cumsum(self._seg_len[self._live])])
        self.total_length = float(self._cum[-1])

    @staticmethod
    def _vertices(vertices: Any, where: str) -> np.ndarray:
        try:
            arr = np.asarray(vertices)
            if arr.dtype.kind not in "iuf":
                raise TypeError
            arr = arr.astype(np.float64)
        except (TypeError, ValueError, OverflowError):
            return numbers_array(vertices, "vertices", where, (3,))
        if arr.ndim != 2 or arr.shape[1] != 3:
            raise BeamslError(f"'vertices' must have shape (M, 3), got {arr.shape}", where)
        return arr

    @staticmethod
    def _offsets(offsets: Any, m: int, where: str) -> np.ndarray:
        arr = np.asarray(offsets)
        if arr.ndim != 1 or len(arr) < 2 or arr.dtype.kind not in "iu":
            raise BeamslError(f"'offsets' must be Nc + 1 (>= 2) whole numbers, got "
                              f"{shown(offsets)}", where)
        arr = arr.astype(np.int64)
        if arr[0] != 0 or arr[-1] != m:
            raise BeamslError(f"'offsets' must start at 0 and end at the vertex count {m}, "
                              f"got {int(arr[0])} .. {int(arr[-1])}", where)
        drop = np.flatnonzero(np.diff(arr) < 0)
        if drop.size:
            raise BeamslError(f"'offsets' must not decrease (offsets[{drop[0] + 1}] = "
                              f"{int(arr[drop[0] + 1])} < {int(arr[drop[0]])})", where)
        return arr

    def _per_vertex(self, value: Any, label: str, tail: tuple[int, ...],
                    curve_of: np.ndarray) -> np.ndarray:
        return _rows(value, label, self.where, tail, len(curve_of), "vertex")

    @classmethod
    def from_data(cls, data: CurveData, where: str = "curve emitter") -> "CurveEmitter":
        return cls(data.vertices, data.offsets, data.width, data.color, where)

    @classmethod
    def from_file(cls, path: str | os.PathLike[str], access: FileAccess = UNCONFINED,
                  where: str | None = None, time_code: float | None = None
                  ) -> "CurveEmitter":
        name = where if where is not None else str(path)
        return cls.from_data(load_curves(path, access, name, time_code), name)

    def __len__(self) -> int:
        return len(self.offsets) - 1

    def emit(self, count: int, seed: int = 0, sampler: str = "sobol") -> Particles:
        """``count`` particles, particle i at arc length (i + xi_i) / count of the total
        over all curves (xi from ``unit_samples(count, 1, seed, sampler)``): stratified,
        and ordered along the curves by i."""
        n = _count(count, self.where)
        check_seed_sampler(seed, sampler, self.where)
        xi = unit_samples(n, 1, int(seed), sampler)[:, 0]
        target = (np.arange(n) + xi) / max(n, 1) * self.total_length
        j = np.clip(np.searchsorted(self._cum, target, side="right") - 1, 0,
                    len(self._live) - 1)
        seg = self._live[j]
        length = self._seg_len[seg]
        u = np.clip((target - self._cum[j]) / length, 0.0, 1.0)
        a = self._seg_start[seg]
        w0, w1 = 1.0 - u, u
        P = self.vertices[a] * w0[:, None] + self.vertices[a + 1] * w1[:, None]
        k = self._seg_curve[seg]
        s = np.clip((self._vertex_arc[a] + u * length) / self.curve_length[k], 0.0, 1.0)
        return Particles(P, self._seg_dir[seg], s, k.astype(np.int32),
                         self.width[a] * w0 + self.width[a + 1] * w1,
                         self.color[a] * w0[:, None] + self.color[a + 1] * w1[:, None])

    def vertex_particles(self) -> Particles:
        """One particle per vertex, in order: N the tangent there (the normalised mean of
        the directions of the segments either side; at an end, its one segment's; a
        zero-length segment takes its neighbour's direction), s the arc-length fraction."""
        m = len(self.vertices)
        check_allocation(float(BYTES_PER_PARTICLE) * m, f"{m} curve vertices", self.where)
        d = self._seg_direction_filled()
        tangent = np.zeros((m, 3))
        np.add.at(tangent, self._seg_start, d)       # the segment leaving each vertex
        np.add.at(tangent, self._seg_start + 1, d)   # the segment arriving
        unit, norm = _unit_rows(tangent)
        # a hairpin (the two directions cancel): the arriving segment's direction
        flat = np.flatnonzero(norm == 0.0)
        if flat.size:
            arriving = np.searchsorted(self._seg_start + 1, flat)
            unit[flat] = d[np.minimum(arriving, len(d) - 1)]
        curve_of = np.repeat(np.arange(len(self)), np.diff(self.offsets))
        s = np.clip(self._vertex_arc / self.curve_length[curve_of], 0.0, 1.0)
        return Particles(self.vertices.copy(), unit, s, curve_of.astype(np.int32),
                         self.width.copy(), self.color.copy())

    def chain_particles(self, vertices: int) -> Particles:
        """``vertices`` particles per curve, curve after curve, at equal arc-length steps
        from its start (s = 0) to its end (s = 1): the rows of a generator that runs one
        chain per curve (``run_generator(..., per_vertex=True)``), N the segment's tangent."""
        k_per = _count(vertices, self.where)
        if k_per < 2:
            raise BeamslError(f"a chain along a curve needs >= 2 vertices, got {k_per}",
                              self.where)
        nc = len(self)
        check_allocation(float(BYTES_PER_PARTICLE) * nc * k_per,
                         f"{nc} curves x {k_per} chain vertices", self.where)
        curve_of = np.repeat(np.arange(nc), np.diff(self.offsets))
        base = np.concatenate([[0.0], np.cumsum(self.curve_length)])
        arc = self._vertex_arc + base[curve_of]  # non-decreasing over all curves
        s = np.tile(np.linspace(0.0, 1.0, k_per), nc)
        c = np.repeat(np.arange(nc), k_per)
        target = base[c] + s * self.curve_length[c]
        a = np.searchsorted(arc, target, side="right") - 1
        a = np.clip(a, self.offsets[c], self.offsets[c + 1] - 2)
        span = arc[a + 1] - arc[a]
        u = np.clip(np.divide(target - arc[a], span, out=np.zeros_like(span),
                              where=span > 0), 0.0, 1.0)
        seg = np.searchsorted(self._seg_start, a)  # the segment leaving vertex a
        w0, w1 = 1.0 - u, u
        P = self.vertices[a] * w0[:, None] + self.vertices[a + 1] * w1[:, None]
        return Particles(P, self._seg_direction_filled()[seg], s, c.astype(np.int32),
                         self.width[a] * w0 + self.width[a + 1] * w1,
                         self.color[a] * w0[:, None] + self.color[a + 1] * w1[:, None])

    def _seg_direction_filled(self) -> np.ndarray:
        """Segment directions where each zero-length segment takes the direction of the
        nearest segment of positive length before it on its curve, else after it."""
        n = len(self._seg_len)
        live = self._seg_len > 0.0
        idx = np.arange(n)
        before = np.maximum.accumulate(np.where(live, idx, -1))
        after = np.minimum.accumulate(np.where(live, idx, n)[::-1])[::-1]
        curve = self._seg_curve
        ok_before = (before >= 0) & (curve[np.maximum(before, 0)] == curve)
        pick = np.where(live, idx, np.where(ok_before, before, after))
        return self._seg_dir[pick]


# ------------------------------------------------------------------ meshes

class MeshEmitter:
    """Particles uniform by area on a triangle mesh: a triangle by the area CDF (the first
    sample dimension, stratified), a point in it by the square-root barycentric warp of the
    other two.  Zero-area triangles are never chosen."""

    def __init__(self, vertices: Any, faces: Any, where: str = "mesh emitter") -> None:
        self.where = where
        self.vertices, self.faces = _mesh_arrays(vertices, faces, where)
        a = self.vertices[self.faces[:, 0]]
        e1 = self.vertices[self.faces[:, 1]] - a
        e2 = self.vertices[self.faces[:, 2]] - a
        self.normals, twice = _unit_rows(np.cross(e1, e2))
        self.areas = 0.5 * twice
        self._live = np.flatnonzero(self.areas > 0.0)
        self._cum = np.concatenate([[0.0], np.cumsum(self.areas[self._live])])
        self.total_area = float(self._cum[-1])
        if not self.total_area > 0.0:
            raise BeamslError(f"the mesh has zero area (all its {len(self.faces)} triangles "
                              "are degenerate)", where)
        if not math.isfinite(self.total_area):
            raise BeamslError("the mesh's area overflows", where)

    @classmethod
    def from_file(cls, path: str | os.PathLike[str], access: FileAccess = UNCONFINED,
                  where: str | None = None) -> "MeshEmitter":
        name = where if where is not None else str(path)
        v, f = load_mesh_file(path, access, name)
        return cls(v, f, name)

    def __len__(self) -> int:
        return len(self.faces)

    def emit(self, count: int, seed: int = 0, sampler: str = "sobol") -> Particles:
        """``count`` particles uniform by area (3-D samples from ``unit_samples``)."""
        n = _count(count, self.where)
        check_seed_sampler(seed, sampler, self.where)
        u = unit_samples(n, 3, int(seed), sampler)
        j = np.clip(np.searchsorted(self._cum, u[:, 0] * self.total_area, side="right") - 1,
                    0, len(self._live) - 1)
        tri = self._live[j]
        root = np.sqrt(u[:, 1])
        b0, b1 = 1.0 - root, u[:, 2] * root
        b2 = root - b1  # = root (1 - u2): b0 + b1 + b2 = 1
        f = self.faces[tri]
        P = (self.vertices[f[:, 0]] * b0[:, None] + self.vertices[f[:, 1]] * b1[:, None]
             + self.vertices[f[:, 2]] * b2[:, None])
        return Particles(P, self.normals[tri], _index_fraction(n), tri.astype(np.int32),
                         np.zeros(n), np.ones((n, 3)))


Emitter = PointEmitter | CurveEmitter | MeshEmitter


# ------------------------------------------------------------------ scene descriptions

def emitter_from_spec(spec: Any, base: Path, access: FileAccess, where: str,
                      time_code: float | None = None) -> Emitter:
    """An emitter from a scene file's description: ``{"type": "points" | "curves" |
    "mesh", ...}`` with inline data or a ``"file"`` relative to ``base``, read through
    ``access`` (USD at ``time_code``).  Errors name ``where`` and the key (``where.file``);
    errors in a file it names give that file (as the spec names it) and line or prim."""
    if not isinstance(spec, dict):
        raise BeamslError(f"an emitter must be an object with 'type', got {shown(spec)}",
                          where)
    kind = spec.get("type")
    if kind not in EMITTER_TYPES:
        raise BeamslError(f"'type' must be one of {', '.join(EMITTER_TYPES)}, got "
                          f"{shown(kind)}", f"{where}.type")
    known = _SPEC_KEYS[kind]
    for key in spec:
        if key not in known:
            raise BeamslError(f"unknown key {shown_path(str(key))} for a {kind} emitter "
                              f"(known: {', '.join(known)})", f"{where}.{key}")
    inline = [k for k in _INLINE[kind] if k in spec]
    if "file" in spec:
        extra = [k for k in spec if k not in ("type", "file")]
        if extra:
            raise BeamslError(f"'file' and {shown_path(extra[0])} exclude each other: the "
                              "file gives the data", f"{where}.{extra[0]}")
        return _from_file(kind, spec["file"], base, access, where, time_code)
    if not inline:
        need = " and ".join(f"'{k}'" for k in _INLINE[kind])
        raise BeamslError(f"a {kind} emitter needs 'file' or {need}", where)
    try:
        return _inline(kind, spec, where)
    except BeamslError as err:
        # the key a message names (in quotes, as the checks write it) joins ``where``
        m = re.search(r"'([a-z]+)[\['\]]", err.message)
        key = _KEY_OF.get(m[1], m[1]) if m else _INLINE[kind][0] if kind != "mesh" else None
        if key in known and err.where == where:
            raise BeamslError(err.message, f"{where}.{key}") from None
        raise


_KEY_OF = {"width": "widths", "color": "colors", "normal": "normals"}


def _inline(kind: str, spec: dict[str, Any], where: str) -> Emitter:
    if kind == "points":
        data = points_from_lists(spec["points"], spec.get("normals"), spec.get("widths"),
                                 spec.get("colors"), where)
        return PointEmitter.from_data(data, where)
    if kind == "curves":
        curves = curves_from_lists(spec["curves"], spec.get("widths"), spec.get("colors"),
                                   where)
        return CurveEmitter.from_data(curves, where)
    for key in ("vertices", "faces"):
        if key not in spec:
            raise BeamslError(f"a mesh emitter with inline data needs '{key}'", where)
    v = numbers_array(spec["vertices"], "vertices", where, (3,))
    f = numbers_array(spec["faces"], "faces", where, (3,))
    whole = f == np.round(f)
    if not whole.all():
        i = int(np.flatnonzero(~whole.all(axis=1))[0])
        raise BeamslError(f"'faces[{i}]' must hold vertex indices (whole numbers), got "
                          f"{f[i].tolist()}", where)
    return MeshEmitter(v, f.astype(np.int64), where)


def _from_file(kind: str, ref: Any, base: Path, access: FileAccess, where: str,
               time_code: float | None) -> Emitter:
    key = f"{where}.file"
    if not isinstance(ref, str) or not ref:
        raise BeamslError(f"'file' must be a file name, got {shown(ref)}", key)
    path = access.resolve(ref, base, "emitter file", key)
    suffix = Path(ref).suffix.lower().lstrip(".")
    if kind == "mesh" and suffix in CURVE_FORMATS and suffix not in MESH_FORMATS:
        raise BeamslError(f"mesh file {shown_path(ref)}: a .{suffix} file holds points or "
                          f"curves, not a mesh (meshes are read from "
                          f"{', '.join('.' + f for f in MESH_FORMATS)}); use type 'points' "
                          "or 'curves'", key)
    try:
        if kind == "points":
            return PointEmitter.from_file(path, access, ref, time_code)
        if kind == "curves":
            return CurveEmitter.from_file(path, access, ref, time_code)
        return MeshEmitter.from_file(path, access, ref)
    except BeamslError as err:
        at = err.where if err.where is not None else shown_path(ref)
        hint = ""
        if isinstance(err, WrongContent) and err.held != kind:
            hint = f"; use type '{err.held}' for this file"
        raise BeamslError(f"{kind} file {at}: {err.message}{hint}", key) from None


__all__ = ["Particles", "PointEmitter", "CurveEmitter", "MeshEmitter", "Emitter",
           "EMITTER_TYPES", "emitter_from_spec", "MAX_PARTICLES", "BYTES_PER_PARTICLE"]
