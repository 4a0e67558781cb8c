"""Occluding surfaces for beam generation: a beam (or a photon path) ends at the first
surface it hits (docs/occluders.md).

Surfaces are triangle meshes (read with trimesh, traced by Embree through embreex) and
analytic planes, boxes and spheres (traced in float64 NumPy).  ``Occluders.intersect``
returns the nearest hit over all of them for many rays at once.

Precision: Embree works in float32, so every mesh is traced in a frame centred on the
bounding box of all mesh triangles, rays that start outside that box first move to where
they enter it (in float64), and each triangle Embree finds is then intersected in float64
from the true origin: that gives the distance; where the float64 ray misses it (float32
found it just across an edge), the triangles sharing a vertex with it are tried, and where
no hit counts (the surface the ray starts on) the ray is cast again from just off that
surface.  Analytic surfaces are exact up to float64 rounding.

Self-hits: a hit at distance ``t <= tmax`` counts only when ``t * |cos| > eps``, i.e.
``t > eps / |cos|`` with ``cos`` the cosine between the ray and the surface normal there:
the origin must lie farther than ``eps`` from the surface's tangent plane at the hit, where
``eps = EPS_REL * max(|origin|_inf, M)`` and ``M`` is the largest coordinate magnitude of
the surface (for meshes: of all mesh vertices).  A point on a surface is off it by float64
rounding only (~1e-16 of those magnitudes) whatever the ray's angle, so a ray leaving a
surface point it starts on does not find that point again, at any grazing angle and any
distance from the world origin; a ray that only touches a surface (cos = 0) misses it.
"""
from __future__ import annotations

import io
import math
import os
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from ..base.diagnostics import BeamslError
from ..base.inputs import UNCONFINED, FileAccess, GiB, read_limited, shown_path
from ..base.values import shown, vec3
from ..renderer.beams import Beams, CurvedBeams
from ..renderer.camera import Camera
from ..renderer.texture import SurfaceTexture

_F32_MAX = float(np.finfo(np.float32).max)

# A ray's origin must lie farther than EPS_REL times the coordinate scale from a surface to
# hit it (module docstring): 1e4 times float64 rounding, while a wall 1e-7 beside a ray's
# start in a room at 1e5 from the origin is still hit.
EPS_REL = 1e-12
MAX_MESH_FILE_BYTES = 1 * GiB      # one mesh file plus the buffers it references (glTF)
MAX_TRIANGLES = 2 ** 31 - 1        # Embree primitive ids are 32-bit
MAX_COORD = 1e30                   # |coordinate| of surfaces and rays (float32-safe centred)
MESH_FORMATS = ("obj", "ply", "gltf", "glb", "stl")
KINDS = ("mesh", "plane", "box", "sphere")

_CHUNK = 1 << 18                   # rays per pass: bounds the temporaries (~100 MiB)
_F32_FAR = 1e37                    # Embree's "no limit" distance
_OFFSET = 2.0 ** -22               # first offset off a self-hit, relative to the mesh size
_OFFSET_ROUNDS = 4                 # offsets of x8 each; rays still self-hitting then miss
_BARY_TOL = 2.0 ** -30             # barycentric slack of the float64 triangle test
_PAIRS = 1 << 20                   # (ray, triangle) pairs per batch of the float64 search


@dataclass
class Hits:
    """The nearest hit of each of n rays.  ``t`` is the distance along the unit direction
    (np.inf: no hit within tmax); ``normal`` the unit geometric normal facing against the
    ray (``dot(normal, d) <= 0``); ``albedo`` the diffuse albedo of the surface hit;
    ``surface`` its index in ``Occluders.surfaces`` (-1: no hit; normal and albedo 0).
    ``albedo`` includes the surface's texture at the hit."""

    t: np.ndarray
    normal: np.ndarray
    albedo: np.ndarray
    surface: np.ndarray

    def __len__(self) -> int:
        return len(self.t)

    @property
    def hit(self) -> np.ndarray:
        """(n,) bool: whether each ray hit a surface."""
        return self.surface >= 0


@dataclass(frozen=True, eq=False)
class PlaneGeometry:
    """The infinite two-sided plane ``dot(x, normal) = offset``; ``point`` is its point
    nearest the world origin."""

    point: np.ndarray
    normal: np.ndarray
    offset: float

    @property
    def scale(self) -> float:
        return abs(self.offset)


@dataclass(frozen=True, eq=False)
class BoxGeometry:
    """The surface of the axis-aligned box [lo, hi]."""

    lo: np.ndarray
    hi: np.ndarray

    @property
    def scale(self) -> float:
        return float(max(np.abs(self.lo).max(), np.abs(self.hi).max()))


@dataclass(frozen=True, eq=False)
class SphereGeometry:
    """The sphere of ``radius`` about ``center``."""

    center: np.ndarray
    radius: float

    @property
    def scale(self) -> float:
        return float(np.abs(self.center).max() + self.radius)


@dataclass(frozen=True, eq=False)
class MeshGeometry:
    """A triangle mesh in world space: ``vertices`` (V, 3) float64, ``faces`` (F, 3) int32,
    and its texture coordinates ``uv`` (V, 2) float64 where the file has them."""

    vertices: np.ndarray
    faces: np.ndarray
    uv: np.ndarray | None = None

    @property
    def scale(self) -> float:
        return float(np.abs(self.vertices).max())


@dataclass(eq=False)
class Surface:
    """One occluding surface: its ``name``, ``kind`` (one of KINDS), diffuse ``albedo`` (3,)
    in [0, 1], ``group`` (a free label for the scene, e.g. light linking), ``geometry``, and
    an optional ``texture`` multiplying the albedo (meshes: at their texture coordinates;
    planes: repeating every ``texture_scale`` along the plane's two tangents)."""

    name: str
    kind: str
    albedo: np.ndarray
    group: str
    geometry: PlaneGeometry | BoxGeometry | SphereGeometry | MeshGeometry
    texture: SurfaceTexture | None = None
    texture_scale: float = 1.0


# ------------------------------------------------------------------ input checks

def _real(value: object, field: str, where: str | None) -> float:
    if isinstance(value, (bool, np.bool_)) or not isinstance(
            value, (int, float, np.integer, np.floating)):
        raise BeamslError(f"'{field}' must be a number, got {shown(value)}", where)
    return float(value)


def _albedo(value: object, where: str | None) -> np.ndarray:
    if isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(
            value, (bool, np.bool_)):
        value = (value, value, value)
    try:
        if np.asarray(value).dtype.kind in "bUSVMmO":
            raise TypeError
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError, OverflowError):
        raise BeamslError(f"'albedo' must be 3 numbers (or one), got {shown(value)}",
                          where) from None
    if arr.shape != (3,):
        raise BeamslError(f"'albedo' must be 3 numbers (or one), got shape {arr.shape}", where)
    for k in range(3):
        if not 0.0 <= arr[k] <= 1.0:  # NaN fails too
            raise BeamslError(f"'albedo[{k}]' must be in [0, 1], got {arr[k]}", where)
    return arr


def _transform(value: object, where: str | None) -> np.ndarray:
    try:
        if np.asarray(value).dtype.kind in "bUSVMmO":
            raise TypeError
        m = np.asarray(value, dtype=float)
    except (TypeError, ValueError, OverflowError):
        raise BeamslError(f"'to_world' must be a 4x4 matrix, got {shown(value)}",
                          where) from None
    if m.shape != (4, 4):
        raise BeamslError(f"'to_world' must be a 4x4 matrix, got shape {m.shape}", where)
    if not np.all(np.isfinite(m)):
        raise BeamslError("'to_world' has a non-finite entry", where)
    if not np.array_equal(m[3], [0.0, 0.0, 0.0, 1.0]):
        raise BeamslError(f"'to_world' must be affine (last row 0 0 0 1), got last row "
                          f"{m[3].tolist()}", where)
    if np.linalg.det(m[:3, :3]) == 0.0:
        raise BeamslError("'to_world' is singular: it would flatten the mesh", where)
    return m


def _mesh_arrays(vertices: Any, faces: Any, where: str | None) -> tuple[np.ndarray, np.ndarray]:
    """Checked (V, 3) float64 vertices and (F, 3) int32 faces."""
    try:
        v = np.asarray(vertices)
        if v.dtype.kind not in "iuf":
            raise TypeError
        v = v.astype(np.float64)
    except (TypeError, ValueError):
        raise BeamslError("mesh vertices must be numbers", where) from None
    if v.ndim != 2 or v.shape[1] != 3:
        raise BeamslError(f"mesh vertices must have shape (V, 3), got {v.shape}", where)
    f = np.asarray(faces)
    if f.size == 0:
        raise BeamslError("the mesh holds no triangles", where)
    if f.ndim != 2 or f.shape[1] != 3:
        raise BeamslError(f"mesh faces must be triangles, shape (F, 3), got {f.shape}", where)
    if f.dtype.kind not in "iu":
        raise BeamslError(f"mesh faces must hold vertex indices (integers), got {f.dtype}",
                          where)
    if len(f) > MAX_TRIANGLES:
        raise BeamslError(f"the mesh has {len(f)} triangles; the limit is {MAX_TRIANGLES}",
                          where)
    bad = (f < 0) | (f >= len(v))
    if bad.any():
        i = int(np.flatnonzero(bad.any(axis=1))[0])
        raise BeamslError(f"mesh face {i} names vertex {int(f[i][bad[i]][0])}; the mesh has "
                          f"{len(v)} vertices", where)
    _check_vertices(v, where)
    return v, f.astype(np.int32)


def _check_vertices(v: np.ndarray, where: str | None) -> None:
    finite = np.isfinite(v)
    if not finite.all():
        i = int(np.flatnonzero(~finite.all(axis=1))[0])
        raise BeamslError(f"mesh vertex {i} is not finite ({v[i].tolist()})", where)
    big = np.abs(v) > MAX_COORD
    if big.any():
        i = int(np.flatnonzero(big.any(axis=1))[0])
        raise BeamslError(f"mesh vertex {i} {v[i].tolist()} is beyond the coordinate limit "
                          f"{MAX_COORD:g}", where)


# ------------------------------------------------------------------ reading mesh files

def _trimesh() -> Any:
    try:
        import trimesh
    except ImportError:
        raise BeamslError("reading mesh files needs the 'trimesh' package "
                          "(pip install trimesh)") from None
    return trimesh


def _confined_resolver(trimesh: Any, access: FileAccess, base: Path, where: str,
                       budget: list[int]) -> Any:
    """A trimesh resolver for the files a mesh file names (glTF buffers): each goes through
    ``access`` (relative and inside the allowed folders when confined) and counts against
    the one size cap of the mesh file."""

    class _Resolver(trimesh.resolvers.Resolver):
        def __init__(self, folder: Path) -> None:
            self.folder = folder

        def get(self, key: str) -> bytes:
            path = access.resolve(key, self.folder, "file named by the mesh file", where)
            try:
                data = read_limited(path, max(budget[0], 0), "file named by the mesh file")
            except BeamslError as err:
                raise BeamslError(f"{shown_path(key)}: {err.message}", where) from None
            budget[0] -= len(data)
            return data

        def write(self, name: str, data: Any) -> None:
            raise BeamslError("a mesh file may not write files", where)

        def namespaced(self, namespace: str) -> "_Resolver":
            return _Resolver(access.resolve(namespace, self.folder, "folder named by the mesh "
                                            "file", where))

        def keys(self) -> list[str]:
            return []  # nothing is listed: a mesh file gets only what it names

    return _Resolver(base)


def load_mesh_file(path: str | os.PathLike[str], access: FileAccess = UNCONFINED,
                   where: str | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(vertices (V, 3) float64, faces (F, 3) int32) of a mesh file (``read_mesh_file``)."""
    v, f, _ = read_mesh_file(path, access, where)
    return v, f


def read_mesh_file(path: str | os.PathLike[str], access: FileAccess = UNCONFINED,
                   where: str | None = None
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """(vertices (V, 3) float64, faces (F, 3) int32, texture coordinates (V, 2) float64 or
    None) of an OBJ, PLY, glTF, GLB or STL file, every geometry of a scene concatenated
    (with its scene-graph transforms).  The file and the buffers it names are read through
    ``access`` within MAX_MESH_FILE_BYTES in all; materials and their images are not read.
    Bad files raise BeamslError naming ``where`` (default: the path as given)."""
    where = where if where is not None else str(path)
    full = access.check(path, "mesh file", where)
    suffix = Path(path).suffix.lower().lstrip(".")
    if suffix not in MESH_FORMATS:
        raise BeamslError(f"mesh file: unknown format '.{suffix}' (beamsl reads "
                          f"{', '.join('.' + f for f in MESH_FORMATS)})", where)
    try:
        data = read_limited(full, MAX_MESH_FILE_BYTES, "mesh file")
    except BeamslError as err:
        raise BeamslError(err.message, where) from None  # the name as given, not resolved
    trimesh = _trimesh()
    budget = [MAX_MESH_FILE_BYTES - len(data)]
    resolver = _confined_resolver(trimesh, access, full.parent, where, budget)
    try:
        mesh = trimesh.load(io.BytesIO(data), file_type=suffix, resolver=resolver,
                            force="mesh", process=False, skip_materials=True)
    except BeamslError as err:
        raise BeamslError(err.message, where) from None
    except MemoryError:
        raise BeamslError("cannot read mesh file: out of memory", where) from None
    except Exception as err:  # trimesh's parsers raise many kinds on damaged files
        text = str(err).splitlines()[0] if str(err) else type(err).__name__
        raise BeamslError(f"cannot read mesh file ({suffix}): "
                          f"{shown_path(text)}", where) from None
    faces = getattr(mesh, "faces", None)
    if faces is None or len(faces) == 0:
        raise BeamslError("the mesh file holds no triangles", where)
    v, f = _mesh_arrays(mesh.vertices, faces, where)
    uv = getattr(getattr(mesh, "visual", None), "uv", None)
    if uv is not None:
        uv = np.asarray(uv, dtype=np.float64)
        if uv.shape != (len(v), 2) or not np.isfinite(uv).all():
            raise BeamslError("the mesh's texture coordinates are not one finite (u, v) a "
                              "vertex", where)
    return v, f, uv


# ------------------------------------------------------------------ analytic surfaces
# Rows of (n, 3) arrays are handled column by column: NumPy reduces a length-3 axis several
# times slower than it combines three columns.

def _dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise dot products of (n, 3) arrays (b may be one (3,) vector)."""
    if b.ndim == 1:
        return a[:, 0] * b[0] + a[:, 1] * b[1] + a[:, 2] * b[2]
    return a[:, 0] * b[:, 0] + a[:, 1] * b[:, 1] + a[:, 2] * b[:, 2]


def _absmax(a: np.ndarray) -> np.ndarray:
    """Row-wise largest |component| of an (n, 3) array."""
    return np.maximum(np.maximum(np.abs(a[:, 0]), np.abs(a[:, 1])), np.abs(a[:, 2]))


def _slabs(o: np.ndarray, d: np.ndarray, lo: np.ndarray, hi: np.ndarray
           ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Where each ray's line enters and leaves the box [lo, hi] (entry > exit: it misses),
    and the axis of the wall at each."""
    n = len(o)
    t_in, t_out = np.full(n, -np.inf), np.full(n, np.inf)
    a_in, a_out = np.zeros(n, np.int8), np.zeros(n, np.int8)
    for k in range(3):
        ok, dk = o[:, k], d[:, k]
        with np.errstate(divide="ignore", invalid="ignore"):
            t1, t2 = (lo[k] - ok) / dk, (hi[k] - ok) / dk
        # a ray parallel to a slab is inside it everywhere or nowhere
        par = dk == 0.0
        inside = (ok >= lo[k]) & (ok <= hi[k])
        near = np.where(par, np.where(inside, -np.inf, np.inf), np.minimum(t1, t2))
        far = np.where(par, np.where(inside, np.inf, -np.inf), np.maximum(t1, t2))
        m = near > t_in
        t_in = np.where(m, near, t_in)
        a_in[m] = k
        m = far < t_out
        t_out = np.where(m, far, t_out)
        a_out[m] = k
    return t_in, t_out, a_in, a_out


# Each takes origins o (n, 3), unit directions d (n, 3) and eps (n,) and returns the
# nearest t that counts (inf: none) and the unit normal there facing against d.

def _counts(t: np.ndarray, cos: np.ndarray, eps: np.ndarray) -> np.ndarray:
    """Whether hits at ``t`` (cosine ``cos`` to the normal) are not the surface the ray
    starts on: the origin lies farther than ``eps`` from the tangent plane there."""
    with np.errstate(invalid="ignore"):
        return t * np.abs(cos) > eps


def _plane_hits(g: PlaneGeometry, o: np.ndarray, d: np.ndarray,
                eps: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    den = _dot(d, g.normal)
    num = _dot(g.point - o, g.normal)  # p - o is exact for nearby points (Sterbenz)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = num / den
    t = np.where(_counts(t, den, eps), t, np.inf)  # den = 0 never counts: no NaN
    normal = np.where((den > 0.0)[:, None], -g.normal, g.normal)
    return t, normal


def _box_hits(g: BoxGeometry, o: np.ndarray, d: np.ndarray,
              eps: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    t_in, t_out, a_in, a_out = _slabs(o, d, g.lo, g.hi)
    rows = np.arange(len(o))
    ok = t_in <= t_out
    # from outside: the entry wall; from inside (or from a wall, leaving): the exit wall
    enter = ok & _counts(t_in, d[rows, a_in], eps)
    leave = ok & _counts(t_out, d[rows, a_out], eps)
    t = np.where(enter, t_in, np.where(leave, t_out, np.inf))
    axis = np.where(enter, a_in, a_out)
    normal = np.zeros_like(o)
    normal[rows, axis] = np.where(np.isfinite(t), -np.sign(d[rows, axis]), 0.0)
    return t, normal


def _sphere_hits(g: SphereGeometry, o: np.ndarray, d: np.ndarray,
                 eps: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    r = g.radius
    f = o - g.center
    b = _dot(f, d)
    # the discriminant and |f|^2 - r^2 as products of differences (Haines et al., Ray
    # Tracing Gems ch. 7): no cancellation for grazing rays or origins on the sphere
    h = f - b[:, None] * d
    h = np.sqrt(_dot(h, h))
    disc = (r - h) * (r + h)
    fn = np.sqrt(_dot(f, f))
    c = (fn - r) * (fn + r)
    q = -b - np.copysign(np.sqrt(np.maximum(disc, 0.0)), b)  # the root away from -b
    with np.errstate(divide="ignore", invalid="ignore"):
        t_b = np.where(q != 0.0, c / q, 0.0)  # the other root (Vieta)
    t0, t1 = np.minimum(q, t_b), np.maximum(q, t_b)
    ok = disc >= 0.0
    # the cosine to the normal at root t is dot(d, f + t d) / r = (b + t) / r
    t = np.where(ok & _counts(t0, (b + t0) / r, eps), t0,
                 np.where(ok & _counts(t1, (b + t1) / r, eps), t1, np.inf))
    hit = np.isfinite(t)
    p = f + np.where(hit, t, 0.0)[:, None] * d
    n = np.sqrt(_dot(p, p))
    normal = p * np.where(hit & (n > 0.0), 1.0 / np.where(n > 0.0, n, 1.0), 0.0)[:, None]
    return t, np.where((_dot(normal, d) > 0.0)[:, None], -normal, normal)


_ANALYTIC = {"plane": _plane_hits, "box": _box_hits, "sphere": _sphere_hits}


# ------------------------------------------------------------------ meshes (Embree)

def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise cross products of (n, 3) arrays."""
    out = np.empty_like(a)
    out[:, 0] = a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1]
    out[:, 1] = a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2]
    out[:, 2] = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
    return out


def _ray_triangles(o: np.ndarray, d: np.ndarray, v0: np.ndarray, e1: np.ndarray,
                   e2: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Row by row in float64 (Moller-Trumbore): the distance t to each triangle's plane,
    whether the point there lies in the triangle (barycentric slack _BARY_TOL, so a ray
    through a shared edge hits at least one side), the unit normal facing against d
    (-d for a triangle of zero area) and |cos| between the two."""
    p = _cross(d, e2)
    s = o - v0
    q = _cross(s, e1)
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / _dot(e1, p)
        u = _dot(s, p) * inv
        v = _dot(d, q) * inv
        t = _dot(e2, q) * inv
    inside = (u >= -_BARY_TOL) & (v >= -_BARY_TOL) & (u + v <= 1.0 + _BARY_TOL)
    n = _cross(e1, e2)
    length = np.sqrt(_dot(n, n))
    n = n / np.where(length > 0.0, length, 1.0)[:, None]
    cos = _dot(d, n)
    n = n * np.where(cos > 0.0, -1.0, 1.0)[:, None]
    flat = length == 0.0
    if flat.any():
        n[flat] = -d[flat]
    return t, inside, n, np.abs(cos)


class _MeshScene:
    """Every mesh surface in one Embree scene, one geometry per surface (its geomID), in
    float32 coordinates centred on the bounding box of all their triangles; the triangles
    in float64 world coordinates, with the triangles round each vertex, to confirm and
    refine each hit Embree finds."""

    def __init__(self, meshes: list[tuple[int, MeshGeometry]]) -> None:
        try:
            from embreex import rtcore_scene
            from embreex.mesh_construction import TriangleMesh
        except ImportError:
            raise BeamslError("mesh occluders need the 'embreex' package (Embree ray "
                              "casting; pip install embreex)") from None
        self.surface = np.array([i for i, _ in meshes], dtype=np.int32)  # geomID -> surface
        counts = [len(g.faces) for _, g in meshes]
        self.first = np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.int64)
        self.tri_surface = np.repeat(self.surface, counts)
        base = np.concatenate([[0], np.cumsum([len(g.vertices) for _, g in meshes])[:-1]])
        self.vertices = np.concatenate([g.vertices for _, g in meshes])
        self.faces = np.concatenate([g.faces.astype(np.int64) + b
                                     for (_, g), b in zip(meshes, base)])
        self.uv = np.concatenate([g.uv if g.uv is not None else np.zeros((len(g.vertices), 2))
                                  for _, g in meshes])
        corners = self.faces.ravel()
        self.ring = np.argsort(corners, kind="stable") // 3  # triangles by vertex (CSR)
        self.ring_ptr = np.concatenate([[0], np.cumsum(np.bincount(
            corners, minlength=len(self.vertices)))])
        lo, hi = self.vertices.min(axis=0), self.vertices.max(axis=0)
        self.centre = 0.5 * (lo + hi)
        self.scale = max(g.scale for _, g in meshes)  # world coordinates, for eps
        half = 0.5 * float(np.linalg.norm(hi - lo))
        margin = 2.0 ** -10 * half + EPS_REL * self.scale + 1e-30
        self.local_scale = half + margin  # of centred coordinates, for float32 errors
        self.lo, self.hi = lo - margin, hi + margin
        self.scene = rtcore_scene.EmbreeScene()
        for _, g in meshes:
            TriangleMesh(self.scene, np.ascontiguousarray(g.vertices - self.centre,
                                                          dtype=np.float32),
                         np.ascontiguousarray(g.faces, dtype=np.int32))

    def intersect(self, o: np.ndarray, d: np.ndarray, tmax: np.ndarray, omax: np.ndarray
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(t (n,), normal (n, 3), surface (n,), triangle (n,)) of the nearest mesh hit that
        counts, the triangle an index into ``faces`` (-1: none); ``omax`` is each origin's
        largest |coordinate|."""
        n = len(o)
        t_best = np.full(n, np.inf)
        normal = np.zeros((n, 3))
        surface = np.full(n, -1, dtype=np.int32)
        triangle = np.full(n, -1, dtype=np.int64)
        # rays that miss the (padded) bounding box skip Embree; the others start where they
        # enter it (in float64), so float32 sees coordinates of the mesh's size
        near, far = self._box(o, d)
        live = np.flatnonzero((near <= far) & (far > 0.0) & (near <= tmax))
        t0 = np.maximum(near[live], 0.0)
        off = np.zeros((live.size, 3))  # offsets off the surface a ray starts on (below)
        eps_all = EPS_REL * np.maximum(omax, self.scale)
        for round_ in range(_OFFSET_ROUNDS + 1):
            if live.size == 0:
                break
            ol, dl = o.take(live, axis=0), d.take(live, axis=0)
            o_local = (ol - self.centre) + t0[:, None] * dl + off
            tm = tmax[live]
            dist = np.minimum((tm - t0) * (1.0 + 2.0 ** -16) + 2.0 ** -16 * self.local_scale,
                              _F32_FAR)
            out = self.scene.run(o_local.astype(np.float32), dl.astype(np.float32),
                                 dists=dist.astype(np.float32), output=1)
            hit = np.flatnonzero(out["geomID"] >= 0)
            tri = self.first[out["geomID"][hit]] + out["primID"][hit]
            oh, dh = ol.take(hit, axis=0), dl.take(hit, axis=0)
            eps, tmh = eps_all[live[hit]], tm[hit]
            # Embree's triangle, confirmed in float64 from the true origin
            f = self.faces.take(tri, axis=0)
            v0 = self.vertices.take(f[:, 0], axis=0)
            t, inside, nrm, cos = _ray_triangles(
                oh, dh, v0, self.vertices.take(f[:, 1], axis=0) - v0,
                self.vertices.take(f[:, 2], axis=0) - v0)
            accept = inside & _counts(t, cos, eps)
            tri_hit, nrm_hit = tri, nrm
            # where float64 misses that triangle (float32 found it just across an edge from
            # the one the ray meets): the nearest hit that counts among the triangles round
            doubt = np.flatnonzero(~inside)
            if doubt.size:
                t2, tri2, n2 = self._search(oh[doubt], dh[doubt], tri[doubt], eps[doubt],
                                            tmh[doubt])
                got = np.isfinite(t2)
                sel = doubt[got]
                accept, t = accept.copy(), t.copy()
                tri_hit, nrm_hit = tri.copy(), nrm.copy()
                accept[sel], t[sel], tri_hit[sel], nrm_hit[sel] = True, t2[got], tri2[got], n2[got]
            good = accept & (t <= tmh)
            idx = live[hit[good]]
            t_best[idx] = t[good]
            normal[idx] = nrm_hit[good]
            surface[idx] = self.tri_surface[tri_hit[good]]
            triangle[idx] = tri_hit[good]
            # No hit that counts: the ray starts on the surface Embree found (float32 cannot
            # tell on which side of it the origin lies), or it grazes past.  Cast again from
            # just off it, on the side the ray leaves to, and judge hits from the true
            # origin; offsets add up, so a ray from a concave edge moves off both faces.
            again = np.flatnonzero(~accept)
            step = _OFFSET * 8.0 ** round_ * self.local_scale
            off = off[hit[again]] - step * nrm[again]  # nrm faces against the ray
            live, t0 = live[hit[again]], t0[hit[again]]
        return t_best, normal, surface, triangle

    def uv_at(self, x: np.ndarray, tri: np.ndarray) -> np.ndarray:
        """(n, 2) texture coordinates at points ``x`` on triangles ``tri`` (barycentric)."""
        f = self.faces.take(tri, axis=0)
        v0 = self.vertices.take(f[:, 0], axis=0)
        e1 = self.vertices.take(f[:, 1], axis=0) - v0
        e2 = self.vertices.take(f[:, 2], axis=0) - v0
        p = x - v0
        d11, d12, d22 = _dot(e1, e1), _dot(e1, e2), _dot(e2, e2)
        p1, p2 = _dot(p, e1), _dot(p, e2)
        den = d11 * d22 - d12 * d12
        with np.errstate(divide="ignore", invalid="ignore"):
            b1 = np.where(den > 0, (d22 * p1 - d12 * p2) / den, 0.0)
            b2 = np.where(den > 0, (d11 * p2 - d12 * p1) / den, 0.0)
        uv = self.uv
        return (uv.take(f[:, 0], axis=0) * (1.0 - b1 - b2)[:, None]
                + uv.take(f[:, 1], axis=0) * b1[:, None] + uv.take(f[:, 2], axis=0) * b2[:, None])

    def _box(self, o: np.ndarray, d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Where each ray's line enters and leaves the padded bounding box.  A ray parallel
        to a slab gives +-inf there (outside: a miss), or NaN when it starts on the slab's
        boundary, which fmax/fmin skip (inside: the box is padded, nothing lies there)."""
        near, far = np.full(len(o), -np.inf), np.full(len(o), np.inf)
        with np.errstate(divide="ignore", invalid="ignore"):
            for k in range(3):
                inv = 1.0 / d[:, k]
                t1 = (self.lo[k] - o[:, k]) * inv
                t2 = (self.hi[k] - o[:, k]) * inv
                near = np.fmax(near, np.fmin(t1, t2))
                far = np.fmin(far, np.fmax(t1, t2))
        return near, far

    def _search(self, o: np.ndarray, d: np.ndarray, tri: np.ndarray, eps: np.ndarray,
                tmax: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """For each ray, the nearest hit that counts within tmax among the triangles that
        share a vertex with ``tri``: (t (inf: none), triangle, unit normal facing d)."""
        k = len(o)
        t_out = np.full(k, np.inf)
        tri_out = np.zeros(k, dtype=np.int64)
        n_out = np.zeros((k, 3))
        f = self.faces.take(tri, axis=0)
        starts, sizes = self.ring_ptr[f], self.ring_ptr[f + 1] - self.ring_ptr[f]
        per_ray = sizes.sum(axis=1)
        # batches of at most _PAIRS pairs (a vertex of a big fan has many triangles)
        bounds = np.searchsorted(np.cumsum(per_ray), np.arange(_PAIRS, per_ray.sum(), _PAIRS))
        for rays in np.split(np.arange(k), np.unique(np.maximum(bounds, 1))):
            if rays.size == 0:
                continue
            size = sizes[rays].ravel()
            pair_ray = np.repeat(np.repeat(rays, 3), size)
            first = np.cumsum(size) - size
            cand = self.ring[np.repeat(starts[rays].ravel() - first, size)
                             + np.arange(int(size.sum()))]
            fc = self.faces.take(cand, axis=0)
            v0 = self.vertices.take(fc[:, 0], axis=0)
            t, inside, n, cos = _ray_triangles(
                o.take(pair_ray, axis=0), d.take(pair_ray, axis=0), v0,
                self.vertices.take(fc[:, 1], axis=0) - v0,
                self.vertices.take(fc[:, 2], axis=0) - v0)
            valid = inside & _counts(t, cos, eps[pair_ray]) & (t <= tmax[pair_ray])
            t = np.where(valid, t, np.inf)
            order = np.lexsort((t, pair_ray))  # by ray, nearest first
            lead = order[np.searchsorted(pair_ray[order], rays)]
            t_out[rays] = t[lead]
            tri_out[rays] = cand[lead]
            n_out[rays] = n[lead]
        return t_out, tri_out, n_out


# ------------------------------------------------------------------ the occluder set

def _rays(origins: Any, directions: Any, tmax: Any) -> tuple[np.ndarray, np.ndarray,
                                                              np.ndarray]:
    where = "occluders.intersect"
    try:
        o = np.asarray(origins, dtype=np.float64)
        d = np.asarray(directions, dtype=np.float64)
        tm = np.asarray(tmax, dtype=np.float64)
    except (TypeError, ValueError, OverflowError):
        raise BeamslError("'origins', 'directions' and 'tmax' must hold numbers",
                          where) from None
    if o.ndim != 2 or o.shape[1] != 3:
        raise BeamslError(f"'origins' must have shape (n, 3), got {o.shape}", where)
    if d.shape != o.shape:
        raise BeamslError(f"'directions' must have shape {o.shape}, got {d.shape}", where)
    omax = _absmax(o)
    scale = _absmax(d)
    for arr, m, key in ((o, omax, "origins"), (d, scale, "directions")):
        bad = ~np.isfinite(m)  # inf or NaN in any component makes the row's max non-finite
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise BeamslError(f"ray {i}: '{key}' is not finite ({arr[i].tolist()})", where)
    big = omax > MAX_COORD
    if big.any():
        i = int(np.flatnonzero(big)[0])
        raise BeamslError(f"ray {i}: 'origins' {o[i].tolist()} is beyond the coordinate limit "
                          f"{MAX_COORD:g}", where)
    if (scale == 0.0).any():
        i = int(np.flatnonzero(scale == 0.0)[0])
        raise BeamslError(f"ray {i}: 'directions' has zero length", where)
    # unit directions stay as given (bit for bit); others are normalised, pre-scaled so tiny
    # or huge ones neither under- nor overflow
    off = np.abs(_dot(d, d) - 1.0) > 1e-14
    if off.any():
        e = d[off] / scale[off, None]
        d = d.copy()
        d[off] = e / np.sqrt(_dot(e, e))[:, None]
    if tm.ndim == 0:
        tm = np.full(len(o), float(tm))
    if tm.shape != (len(o),):
        raise BeamslError(f"'tmax' must be one number or shape ({len(o)},), got {tm.shape}",
                          where)
    bad = np.isnan(tm) | (tm < 0.0)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise BeamslError(f"ray {i}: 'tmax' must be >= 0 (inf: no limit), got {tm[i]}", where)
    return o, d, tm


class Occluders:
    """A set of occluding surfaces: meshes, infinite planes, boxes and spheres, each with a
    diffuse albedo.  ``intersect`` finds the nearest hit of each ray over all of them."""

    def __init__(self) -> None:
        self.surfaces: list[Surface] = []
        self._meshes: _MeshScene | None = None
        self._mesh_key: tuple[tuple[int, MeshGeometry], ...] = ()

    def __len__(self) -> int:
        return len(self.surfaces)

    def _add(self, kind: str, geometry: Any, albedo: Any, name: str | None, group: str,
             where: str | None, default: str | None = None,
             texture: SurfaceTexture | None = None, texture_scale: Any = 1.0) -> int:
        if name is None:  # the file name, else <kind><index>; made unique either way
            taken = {s.name for s in self.surfaces}
            name, k = default or f"{kind}{len(self.surfaces)}", len(self.surfaces)
            while name in taken:
                name = f"{default}#{k}" if default else f"{kind}{k}"
                k += 1
        elif not isinstance(name, str) or not name:
            raise BeamslError(f"an occluder's 'name' must be a non-empty string, got "
                              f"{shown(name)}", where)
        if any(s.name == name for s in self.surfaces):
            raise BeamslError(f"there is already an occluder named {shown_path(name)}", where)
        if not isinstance(group, str):
            raise BeamslError(f"'group' must be a string, got {shown(group)}", where)
        if texture is not None and not isinstance(texture, SurfaceTexture):
            raise BeamslError("'texture' must be a SurfaceTexture (renderer.texture."
                              "load_surface_texture)", where)
        scale = _real(texture_scale, "texture_scale", where)
        if not (math.isfinite(scale) and scale > 0.0):
            raise BeamslError(f"'texture_scale' must be a finite number > 0, got {scale}", where)
        self.surfaces.append(Surface(name, kind, _albedo(albedo, where), group, geometry,
                                     texture, scale))
        return len(self.surfaces) - 1

    def add_mesh(self, mesh_or_path: Any, *, albedo: Any = (0.5, 0.5, 0.5),
                 name: str | None = None, to_world: Any = None,
                 access: FileAccess = UNCONFINED, where: str | None = None,
                 group: str = "default", texture: SurfaceTexture | None = None,
                 uv: Any = None) -> int:
        """Add a triangle mesh: a file (OBJ, PLY, glTF, GLB, STL; see ``read_mesh_file``),
        a trimesh.Trimesh (or anything with ``vertices`` and ``faces``) or a
        ``(vertices, faces)`` pair, moved by the affine 4x4 ``to_world`` if given, with an
        optional albedo ``texture`` at its texture coordinates (the file's, or ``uv`` (V, 2)).
        Returns its index in ``surfaces``; bad input raises BeamslError naming the
        file/occluder."""
        coords = None
        if isinstance(mesh_or_path, (str, os.PathLike)):
            where = where if where is not None else str(mesh_or_path)
            v, f, coords = read_mesh_file(mesh_or_path, access, where)
            default = Path(mesh_or_path).name
        else:
            default = None
            where = where if where is not None else f"occluder {shown_path(name or 'mesh')}"
            if hasattr(mesh_or_path, "vertices") and hasattr(mesh_or_path, "faces"):
                v, f = _mesh_arrays(mesh_or_path.vertices, mesh_or_path.faces, where)
            elif isinstance(mesh_or_path, (tuple, list)) and len(mesh_or_path) == 2:
                v, f = _mesh_arrays(mesh_or_path[0], mesh_or_path[1], where)
            else:
                raise BeamslError("a mesh must be a file name, a trimesh.Trimesh or "
                                  f"(vertices, faces), got {type(mesh_or_path).__name__}",
                                  where)
        if to_world is not None:
            m = _transform(to_world, where)
            v = v @ m[:3, :3].T + m[:3, 3]
            _check_vertices(v, where)
        if uv is not None:
            coords = np.asarray(uv, dtype=np.float64)
            if coords.shape != (len(v), 2) or not np.isfinite(coords).all():
                raise BeamslError(f"'uv' must be {len(v)} finite (u, v) pairs, one a vertex",
                                  where)
        if texture is not None and coords is None:
            raise BeamslError("a textured mesh needs texture coordinates (OBJ 'vt', or the "
                              "format's UVs); this mesh has none", where)
        return self._add("mesh", MeshGeometry(v, f, coords), albedo, name, group, where,
                         default, texture)

    def add_plane(self, point: Any, normal: Any, *, albedo: Any = (0.5, 0.5, 0.5),
                  name: str | None = None, where: str | None = None,
                  group: str = "default", texture: SurfaceTexture | None = None,
                  texture_scale: Any = 1.0) -> int:
        """Add the infinite plane through ``point`` perpendicular to ``normal`` (two-sided),
        with an optional albedo ``texture`` repeating every ``texture_scale`` along the
        plane's tangents (``plane_uv``)."""
        p = vec3(point, "point", where, MAX_COORD)
        n = vec3(normal, "normal", where, MAX_COORD)
        big = float(np.abs(n).max())
        if big == 0.0:
            raise BeamslError("'normal' must not be the zero vector", where)
        n = n / big  # pre-scaled: a normal like (1e-300, 0, 0) does not underflow
        n = n / np.linalg.norm(n)
        offset = float(p @ n)
        # kept as the plane's point nearest the world origin: p - o stays well conditioned
        return self._add("plane", PlaneGeometry(offset * n, n, offset), albedo, name, group,
                         where, texture=texture, texture_scale=texture_scale)

    def add_box(self, lo: Any, hi: Any, *, albedo: Any = (0.5, 0.5, 0.5),
                name: str | None = None, where: str | None = None,
                group: str = "default") -> int:
        """Add the surface of the axis-aligned box [lo, hi]: rays from outside hit its
        outside, rays from inside (a closed room) its inside walls."""
        a = vec3(lo, "lo", where, MAX_COORD)
        b = vec3(hi, "hi", where, MAX_COORD)
        for k in range(3):
            if not a[k] < b[k]:
                raise BeamslError(f"box 'lo[{k}]' ({a[k]}) must be < 'hi[{k}]' ({b[k]})", where)
        return self._add("box", BoxGeometry(a, b), albedo, name, group, where)

    def add_sphere(self, center: Any, radius: Any, *, albedo: Any = (0.5, 0.5, 0.5),
                   name: str | None = None, where: str | None = None,
                   group: str = "default") -> int:
        """Add the sphere of ``radius`` about ``center``, hit from outside and inside."""
        c = vec3(center, "center", where, MAX_COORD)
        r = _real(radius, "radius", where)
        if not (math.isfinite(r) and 0.0 < r <= MAX_COORD):
            raise BeamslError(f"'radius' must be finite and in (0, {MAX_COORD:g}], got {r}",
                              where)
        return self._add("sphere", SphereGeometry(c, r), albedo, name, group, where)

    def _mesh_scene(self) -> _MeshScene | None:
        key = tuple((i, s.geometry) for i, s in enumerate(self.surfaces) if s.kind == "mesh")
        same = len(key) == len(self._mesh_key) and all(
            i == j and g is h for (i, g), (j, h) in zip(key, self._mesh_key))
        if not same:
            self._meshes = _MeshScene(list(key)) if key else None  # type: ignore[arg-type]
            self._mesh_key = key  # type: ignore[assignment]
        return self._meshes

    def intersect(self, origins: np.ndarray, directions: np.ndarray,
                  tmax: np.ndarray | float = np.inf) -> Hits:
        """The nearest hit of each ray ``origins + t * directions`` (directions are
        normalised) over all surfaces, with t <= tmax and t * |cos| > eps (module
        docstring)."""
        o, d, tm = _rays(origins, directions, tmax)
        n = len(o)
        hits = Hits(np.full(n, np.inf), np.zeros((n, 3)), np.zeros((n, 3)),
                    np.full(n, -1, dtype=np.int32))
        meshes = self._mesh_scene()
        analytic = [(i, s) for i, s in enumerate(self.surfaces) if s.kind != "mesh"]
        textured = any(s.texture is not None for s in self.surfaces)
        for a in range(0, n, _CHUNK):
            sl = slice(a, min(n, a + _CHUNK))
            oc, dc, tc = o[sl], d[sl], tm[sl]
            omax = _absmax(oc)
            if meshes is not None:
                t, nrm, surf, tri = meshes.intersect(oc, dc, tc, omax)
            else:
                t, nrm, surf = (np.full(len(oc), np.inf), np.zeros((len(oc), 3)),
                                np.full(len(oc), -1, dtype=np.int32))
                tri = np.full(len(oc), -1, dtype=np.int64)
            for i, s in analytic:
                eps = EPS_REL * np.maximum(omax, s.geometry.scale)
                ts, ns = _ANALYTIC[s.kind](s.geometry, oc, dc, eps)
                better = (ts < t) & (ts <= tc)
                t = np.where(better, ts, t)
                nrm[better] = ns[better]
                surf[better] = i
            hits.t[sl] = t
            hits.normal[sl] = nrm
            hits.surface[sl] = surf
            if textured:
                self._texture(hits, sl, oc, dc, tri, meshes)
        if self.surfaces:
            albedo = np.array([s.albedo for s in self.surfaces])
            hit = hits.surface >= 0
            own = albedo[hits.surface[hit]]
            hits.albedo[hit] = own * hits.albedo[hit] if textured else own
        return hits

    def _texture(self, hits: Hits, sl: slice, o: np.ndarray, d: np.ndarray, tri: np.ndarray,
                 meshes: _MeshScene | None) -> None:
        """Set ``hits.albedo[sl]`` to the textures' values at the hits (1 elsewhere), for
        ``intersect`` to multiply by the surfaces' albedos."""
        hits.albedo[sl] = 1.0
        surf, t = hits.surface[sl], hits.t[sl]
        for i, s in enumerate(self.surfaces):
            if s.texture is None:
                continue
            at = np.flatnonzero(surf == i)
            if not at.size:
                continue
            x = o[at] + t[at, None] * d[at]
            if s.kind == "mesh":
                assert meshes is not None
                uv = meshes.uv_at(x, tri[at])
            else:
                uv = plane_uv(s.geometry, x) / s.texture_scale
            hits.albedo[sl][at] = s.texture.lookup(uv)


def plane_uv(g: PlaneGeometry, x: np.ndarray) -> np.ndarray:
    """(n, 2) coordinates of points ``x`` on the plane along its tangents, from its point
    nearest the world origin: Mitsuba's ``coordinate_system(normal)`` (Duff et al. 2017),
    so a floor with normal +y has u along +x and v along -z."""
    n = g.normal
    sign = math.copysign(1.0, n[2])
    a = -1.0 / (sign + n[2])
    b = n[0] * n[1] * a
    s = np.array([1.0 + sign * n[0] * n[0] * a, sign * b, -sign * n[0]])
    t = np.array([b, sign + n[1] * n[1] * a, -n[1]])
    p = x - g.point
    return np.stack([p @ s, p @ t], axis=1)


def stop_camera_rays(camera: Camera, occluders: Occluders | None) -> Camera:
    """``camera`` with its rays ending at the nearest surface of ``occluders`` as well as at
    its own depth image (the nearer wins): the fog behind a surface is hidden. Pixels that
    see no surface and have no depth keep an unbounded ray (depth float32 max)."""
    if occluders is None or not len(occluders):
        return camera
    dirs = camera.ray_directions().reshape(-1, 3)
    tmax = camera.ray_tmax().reshape(-1)
    origin = np.broadcast_to(np.asarray(camera.position, dtype=np.float64), dirs.shape)
    hits = occluders.intersect(origin, dirs, tmax)
    return with_ray_ends(camera, np.where(hits.surface >= 0, hits.t, np.inf))


def with_ray_ends(camera: Camera, t: np.ndarray) -> Camera:
    """``camera`` with each ray ending at distance ``t`` (H, W) or (H * W,) (inf: where it
    ended before) as well, the nearer of the two winning; as a depth image."""
    dirs = camera.ray_directions().reshape(-1, 3)
    t = np.minimum(np.asarray(t, dtype=np.float64).reshape(-1), camera.ray_tmax().reshape(-1))
    depth = t * (dirs @ camera.basis()[0])
    depth = np.where(np.isfinite(depth), depth, _F32_MAX).reshape(camera.height, camera.width)
    return replace(camera, depth=np.minimum(depth, _F32_MAX))


def clip_beams(beams: Beams, occluders: Occluders) -> Beams:
    """``beams`` with each straight beam ending at the first surface it hits (its length
    shortened to the hit distance), and each curved beam at the first surface its polyline
    hits (its vertices up to that segment, then the hit point, with radius and power
    interpolated there; a curve hit at its very start is removed); every other field as
    it was."""
    if not len(occluders) or len(beams) == 0:
        return beams
    out = beams
    if beams.n_straight:
        hits = occluders.intersect(beams.start, beams.direction, beams.length)
        length = np.where(hits.surface >= 0, np.minimum(hits.t, beams.length), beams.length)
        out = replace(beams, length=length)
        out.direction = beams.direction.copy()  # not normalised a second time: bit for bit
    if beams.curves is not None and len(beams.curves):
        out = replace(out, curves=_clip_curves(beams.curves, occluders))
        out.direction = beams.direction.copy()
    return out


def _clip_curves(c: CurvedBeams, occluders: Occluders) -> CurvedBeams | None:
    """Each polyline cut at its first hit (segments in order along the curve): its vertices
    up to the hit segment's start, then the hit point."""
    m = len(c.vertices)
    last = np.zeros(m, dtype=bool)
    last[c.offsets[1:] - 1] = True
    a = np.flatnonzero(~last)  # segment a runs from vertex a to a + 1
    d = c.vertices[a + 1] - c.vertices[a]
    seg_len = np.linalg.norm(d, axis=1)
    ok = seg_len > 0
    hit_t = np.full(len(a), np.inf)
    if ok.any():
        hits = occluders.intersect(c.vertices[a[ok]], d[ok] / seg_len[ok, None], seg_len[ok])
        hit_t[np.flatnonzero(ok)[hits.surface >= 0]] = hits.t[hits.surface >= 0]
    curve_of = c.curve_of_vertex()
    hit_idx = np.flatnonzero(np.isfinite(hit_t))[::-1]  # the last write per curve: its first hit
    first = np.full(len(c), -1)
    first[curve_of[a[hit_idx]]] = hit_idx
    cut = first >= 0
    s_hit = first[cut]
    v0 = a[s_hit]
    u = (hit_t[s_hit] / seg_len[s_hit])[:, None]
    # a curve hit where it starts keeps nothing
    gone = np.zeros(len(c), dtype=bool)
    gone[np.flatnonzero(cut)[(v0 == c.offsets[:-1][cut]) & (hit_t[s_hit] <= 0.0)]] = True
    # the vertices kept: all of an uncut curve's, a cut one's up to its hit segment's start
    end = np.where(cut, 0, c.offsets[1:] - 1)
    end[cut] = v0
    keep = (np.arange(m) <= end[curve_of]) & ~gone[curve_of]
    new = cut & ~gone
    at = np.flatnonzero(new[cut])
    vi, hv = np.flatnonzero(keep), v0[at]
    lerp = lambda x: x[hv] + u[at].reshape((-1,) + (1,) * (x.ndim - 1)) * (x[hv + 1] - x[hv])
    # each hit point goes right after the last vertex its curve keeps
    order = np.argsort(np.concatenate([vi, hv]) + np.concatenate([np.zeros(len(vi)),
                                                                   np.full(len(hv), 0.5)]),
                       kind="stable")
    kept = np.flatnonzero(~gone)
    if not len(kept):
        return None
    counts = np.bincount(curve_of[vi], minlength=len(c))[kept] + new[kept]
    return CurvedBeams(np.concatenate([c.vertices[vi], lerp(c.vertices)])[order],
                       np.concatenate([[0], np.cumsum(counts)]),
                       np.concatenate([c.radius[vi], lerp(c.radius)])[order],
                       np.concatenate([c.power[vi], lerp(c.power)])[order],
                       None if c.beam_id is None else c.beam_id[kept],
                       {n: v[kept] for n, v in c.attributes.items()})


__all__ = ["Hits", "Surface", "Occluders", "clip_beams", "stop_camera_rays", "with_ray_ends", "load_mesh_file", "EPS_REL",
           "MAX_MESH_FILE_BYTES", "MESH_FORMATS", "KINDS", "PlaneGeometry", "BoxGeometry",
           "SphereGeometry", "MeshGeometry"]
