"""Physically based light sources with Mitsuba 3's conventions, their exact emitted power,
and photons emitted from them by stratified, seeded sampling (docs/lights.md).

Every light maps unit samples ``u`` (n, 4) to photons distributed exactly as it emits, so
each photon of a light carries the same power (Mitsuba's spot instead samples its cone
uniformly and weights by the falloff: the same expectation, more variance).  Units are
Mitsuba's: intensity W/sr, irradiance W/m^2, radiance W/(m^2 sr), RGB; angles in degrees.
"""
from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from typing import Any, Sequence, Union

import numpy as np

from ..base.diagnostics import BeamslError
from ..base.values import check_bounds, number, shown, vec3
from ..renderer.budget import check_allocation
from .sampling import SOBOL_MAX_POINTS, check_seed_sampler, unit_samples
from .spot import orthonormal_frame

MAX_PHOTONS = 2 ** 31 - 1  # photon and beam ids are int32 on the device
SAMPLE_DIMS = 4  # every light's emission uses 4 unit numbers a photon
# origin, direction, power (float64), light (int64), the samples, and temporaries
BYTES_PER_PHOTON = 9 * 8 + 8 + SAMPLE_DIMS * 8 + 64
_SERIES_BELOW = 0.5  # p(v), q(v) below: Taylor series, free of cancellation

Bounds = tuple[Sequence[float], Sequence[float]]


# --- validation ----------------------------------------------------------------------

def _rgb(value: object, name: str, where: str) -> np.ndarray:
    """A number or 3 numbers, finite and >= 0, as (3,) float64."""
    try:
        if isinstance(value, (str, bytes)) or np.asarray(value).dtype.kind in "bUSVMmO":
            raise TypeError
        arr = np.asarray(value, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError, OverflowError):
        raise BeamslError(f"'{name}' must be a number or 3 numbers (RGB), got "
                          f"{shown(value)}", where) from None
    if arr.size == 1:
        arr = np.repeat(arr, 3)
    if arr.size != 3:
        raise BeamslError(f"'{name}' must be a number or 3 numbers (RGB), got {arr.size} "
                          "numbers", where)
    bad = np.flatnonzero(~np.isfinite(arr))
    if bad.size:
        raise BeamslError(f"'{name}[{bad[0]}]' is not finite ({arr[bad[0]]})", where)
    if float(arr.min()) < 0.0:
        raise BeamslError(f"'{name}' must be >= 0, got {arr.tolist()}", where)
    return arr


def _unit(value: object, name: str, where: str) -> np.ndarray:
    v = vec3(value, name, where)
    scale = float(np.abs(v).max())  # pre-scaling keeps 1e-200 or 1e200 components exact
    if scale == 0.0:
        raise BeamslError(f"'{name}' must not be the zero vector", where)
    v = v / scale
    return v / np.linalg.norm(v)



def _positive(value: object, name: str, where: str) -> float:
    x = number(value, name, where)
    if x <= 0.0:
        raise BeamslError(f"'{name}' must be > 0, got {x}", where)
    return x


def _group(value: object, where: str) -> str:
    if not isinstance(value, str):
        raise BeamslError(f"'group' must be a string, got {shown(value)}", where)
    return value




def _samples(u: object, where: str) -> np.ndarray:
    arr = np.asarray(u)
    if arr.dtype.kind not in "iuf" or arr.ndim != 2 or arr.shape[1] != SAMPLE_DIMS:
        raise BeamslError(f"'u' must be an (n, {SAMPLE_DIMS}) array of numbers, got shape "
                          f"{arr.shape} ({arr.dtype})", where)
    arr = arr.astype(np.float64, copy=False)
    bad = ~((arr >= 0.0) & (arr <= 1.0))  # NaN fails both
    if bad.any():
        i, j = np.argwhere(bad)[0]
        raise BeamslError(f"'u[{i}, {j}]' must be in [0, 1], got {arr[i, j]}", where)
    return arr


def _finite_power(factor: float, rgb: np.ndarray, where: str) -> np.ndarray:
    """``factor * rgb`` (W), refused where it overflows."""
    with np.errstate(over="ignore", invalid="ignore"):
        p = factor * rgb
    if not np.all(np.isfinite(p)):
        raise BeamslError(f"the emitted power overflows ({p.tolist()} W)", where)
    return p


def _matrix(value: object, name: str, where: str) -> np.ndarray:
    try:
        if np.asarray(value).dtype.kind in "bUSVMmO":
            raise TypeError
        m = np.array(value, dtype=np.float64)
    except (TypeError, ValueError, OverflowError):
        raise BeamslError(f"'{name}' must be a 4x4 matrix of numbers, got {shown(value)}",
                          where) from None
    if m.shape != (4, 4):
        raise BeamslError(f"'{name}' must be a 4x4 matrix, got shape {m.shape}", where)
    bad = np.argwhere(~np.isfinite(m))
    if bad.size:
        i, j = bad[0]
        raise BeamslError(f"'{name}[{i}][{j}]' is not finite ({m[i, j]})", where)
    if not np.array_equal(m[3], [0.0, 0.0, 0.0, 1.0]):
        raise BeamslError(f"'{name}' must be affine: its last row must be [0, 0, 0, 1], got "
                          f"{m[3].tolist()}", where)
    lin = m[:3, :3]
    with np.errstate(over="ignore", invalid="ignore"):
        sv = np.linalg.svd(lin, compute_uv=False)
    # normals go through the inverse transpose, so a (nearly) flat map has none
    if not (np.all(np.isfinite(sv)) and sv[-1] > 1e-12 * sv[0]):
        raise BeamslError(f"'{name}' is singular (its 3x3 part has no usable inverse: "
                          f"singular values {sv.tolist()}): {lin.tolist()}", where)
    return m


# --- sample warps --------------------------------------------------------------------

def _frame_dirs(axis: np.ndarray, cos_t: np.ndarray, sin_t: np.ndarray,
                phi: np.ndarray) -> np.ndarray:
    """World directions at polar angle (cos_t, sin_t) and azimuth phi about unit ``axis``."""
    b1, b2 = orthonormal_frame(axis)
    d = ((sin_t * np.cos(phi))[:, None] * b1 + (sin_t * np.sin(phi))[:, None] * b2
         + cos_t[:, None] * axis)
    return d / np.linalg.norm(d, axis=1, keepdims=True)


def concentric_disk(u0: np.ndarray, u1: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Shirley and Chiu's area-preserving map of [0, 1]^2 to the unit disk (Mitsuba's
    ``square_to_uniform_disk_concentric``): keeps the samples' stratification."""
    x = 2.0 * u0 - 1.0
    y = 2.0 * u1 - 1.0
    wide = np.abs(x) > np.abs(y)
    with np.errstate(divide="ignore", invalid="ignore"):
        r = np.where(wide, x, y)
        phi = np.where(wide, (math.pi / 4.0) * (y / x), math.pi / 2.0 - (math.pi / 4.0) * (x / y))
    phi = np.where(r == 0.0, 0.0, phi)
    return r * np.cos(phi), r * np.sin(phi)


def _cosine_local(u0: np.ndarray, u1: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Cosine-weighted hemisphere about +z (Malley's method, as Mitsuba's
    ``square_to_cosine_hemisphere``)."""
    x, y = concentric_disk(u0, u1)
    return x, y, np.sqrt(np.maximum(0.0, 1.0 - x * x - y * y))


# --- the spot's falloff integrals ----------------------------------------------------

# p(v) = int_0^v t cos t dt = v sin v + cos v - 1,  q(v) = int_0^v t sin t dt = sin v - v cos v
# Below 0.5 their Taylor series (8 terms: the next is below 1e-21 of the first) replace the
# closed forms, which cancel there.
_P_SERIES = [(-1.0) ** (k + 1) * (2 * k - 1) / math.factorial(2 * k) for k in range(1, 9)]
_Q_SERIES = [(-1.0) ** (k + 1) * (2 * k) / math.factorial(2 * k + 1) for k in range(1, 9)]


def _series(v2: np.ndarray, coef: list[float]) -> np.ndarray:
    acc = np.full_like(v2, coef[-1])
    for c in reversed(coef[:-1]):
        acc = acc * v2 + c
    return acc * v2


def _ramp_mass(v: np.ndarray, alpha: float, width: float) -> np.ndarray:
    """G(v) = int_{alpha-v}^{alpha} (alpha - t) / width * sin t dt = (sin(alpha) p(v)
    - cos(alpha) q(v)) / width: the falloff ring's share of int f sin within v of the
    cutoff."""
    v = np.asarray(v, dtype=np.float64)
    p = np.empty_like(v)
    q = np.empty_like(v)
    small = v < _SERIES_BELOW
    vs = v[small]
    v2 = vs * vs
    p[small] = _series(v2, _P_SERIES)
    q[small] = vs * _series(v2, _Q_SERIES)
    vb = v[~small]
    sin_v, cos_v = np.sin(vb), np.cos(vb)
    p[~small] = vb * sin_v + cos_v - 1.0
    q[~small] = sin_v - vb * cos_v
    return (math.sin(alpha) * p - math.cos(alpha) * q) / width


# --- lights --------------------------------------------------------------------------

class Light(ABC):
    """What every light offers: its exact emitted power and its photons."""

    group: str
    where: str | None

    def _where(self) -> str:
        """Where a refusal points: the caller's ``where`` (a scene file and key), else the
        class."""
        where = getattr(self, "where", None)
        return where if isinstance(where, str) and where else type(self).__name__

    @abstractmethod
    def power(self, bounds: Bounds | None = None) -> np.ndarray:
        """Total emitted power (3,) in W (RGB)."""

    @abstractmethod
    def emit(self, u: np.ndarray, bounds: Bounds | None = None
             ) -> tuple[np.ndarray, np.ndarray]:
        """Photon origins (n, 3) and unit directions (n, 3) from unit samples ``u``
        (n, 4), distributed exactly as the light emits its power."""

    @abstractmethod
    def illuminate(self, x: np.ndarray, u: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """What the light sends to the points ``x`` (n, 3): unit directions towards it
        (n, 3), distances (n,) (inf for a directional light), and the irradiance (n, 3) on
        a surface facing that direction, before its cosine, shadowing and the medium; for
        an area light an unbiased one-sample estimate from unit samples ``u`` (n, 2)."""


@dataclass(eq=False)
class PointLight(Light):
    """Mitsuba's ``point``: isotropic ``intensity`` (W/sr) from ``position``."""

    position: Any
    intensity: Any = 1.0
    group: str = ""
    where: str | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        w = self._where()
        self.position = vec3(self.position, "position", w)
        self.intensity = _rgb(self.intensity, "intensity", w)
        self.group = _group(self.group, w)

    def radiant_intensity(self, directions: np.ndarray) -> np.ndarray:
        """Intensity (n, 3) in W/sr towards each direction (n, 3)."""
        return np.broadcast_to(self.intensity, (len(directions), 3)).copy()

    def illuminate(self, x: np.ndarray, u: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return _from_point(self, x)

    def power(self, bounds: Bounds | None = None) -> np.ndarray:
        """4 pi I."""
        return _finite_power(4.0 * math.pi, self.intensity, self._where())

    def emit(self, u: np.ndarray, bounds: Bounds | None = None
             ) -> tuple[np.ndarray, np.ndarray]:
        u = _samples(u, self._where())
        cos_t = 1.0 - 2.0 * u[:, 0]
        sin_t = 2.0 * np.sqrt(u[:, 0] * (1.0 - u[:, 0]))
        dirs = _frame_dirs(np.array([0.0, 0.0, 1.0]), cos_t, sin_t, 2.0 * math.pi * u[:, 1])
        return np.broadcast_to(self.position, (len(u), 3)).copy(), dirs


@dataclass(eq=False)
class SpotLight(Light):
    """Mitsuba 3's ``spot``: on-axis ``intensity`` (W/sr) from ``position`` along
    ``direction``; full inside ``beam_width``, nothing beyond ``cutoff_angle`` (half angles,
    degrees; ``beam_width`` defaults to 3/4 of ``cutoff_angle``), and between them Mitsuba's
    falloff, linear in the angle: ``(cutoff - theta) / (cutoff - beam_width)``."""

    position: Any
    direction: Any
    intensity: Any = 1.0
    cutoff_angle: float = 20.0
    beam_width: float | None = None
    group: str = ""
    where: str | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        w = self._where()
        self.position = vec3(self.position, "position", w)
        self.direction = _unit(self.direction, "direction", w)
        self.intensity = _rgb(self.intensity, "intensity", w)
        cutoff = number(self.cutoff_angle, "cutoff_angle", w)
        if not 0.0 < cutoff <= 180.0:
            raise BeamslError(f"'cutoff_angle' must be in (0, 180] degrees, got {cutoff}", w)
        self.cutoff_angle = cutoff
        if self.beam_width is None:
            self.beam_width = cutoff * 3.0 / 4.0
        width = number(self.beam_width, "beam_width", w)
        if not 0.0 <= width <= cutoff:
            raise BeamslError(f"'beam_width' must be in [0, cutoff_angle = {cutoff}] degrees, "
                              f"got {width}", w)
        self.beam_width = width
        self.group = _group(self.group, w)

    @property
    def _angles(self) -> tuple[float, float, float]:
        """Cutoff alpha, beam width beta and ramp width alpha - beta, in radians."""
        alpha = math.radians(self.cutoff_angle)
        beta = math.radians(self.beam_width)  # type: ignore[arg-type]
        return alpha, beta, alpha - beta

    def _masses(self) -> tuple[float, float]:
        """int_0^pi f(theta) sin(theta) dtheta split: the inner cone's, the ring's."""
        alpha, beta, width = self._angles
        inner = 2.0 * math.sin(beta / 2.0) ** 2  # 1 - cos(beta)
        ring = float(_ramp_mass(np.array(width), alpha, width)) if width > 0.0 else 0.0
        return inner, ring

    def falloff(self, directions: np.ndarray) -> np.ndarray:
        """Mitsuba 3's ``falloff_curve`` (n,) in [0, 1] for world directions (n, 3)."""
        d = np.asarray(directions, dtype=np.float64)
        alpha, beta, width = self._angles
        cos_t = (d @ self.direction) / np.linalg.norm(d, axis=1)
        theta = np.arccos(np.clip(cos_t, -1.0, 1.0))
        with np.errstate(divide="ignore", invalid="ignore"):
            ramp = (alpha - theta) / width if width > 0.0 else np.ones_like(theta)
        f = np.where(cos_t >= math.cos(beta), 1.0, ramp)
        return np.where(cos_t > math.cos(alpha), f, 0.0)

    def radiant_intensity(self, directions: np.ndarray) -> np.ndarray:
        """Intensity (n, 3) in W/sr towards each direction (n, 3)."""
        return self.falloff(directions)[:, None] * self.intensity

    def illuminate(self, x: np.ndarray, u: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return _from_point(self, x)

    def power(self, bounds: Bounds | None = None) -> np.ndarray:
        """2 pi I [1 - (sin(alpha) - sin(beta)) / (alpha - beta)], or 2 pi I (1 - cos(alpha))
        when beta = alpha (evaluated without cancellation)."""
        inner, ring = self._masses()
        return _finite_power(2.0 * math.pi * (inner + ring), self.intensity, self._where())

    def emit(self, u: np.ndarray, bounds: Bounds | None = None
             ) -> tuple[np.ndarray, np.ndarray]:
        """Directions by inverting the exact CDF of theta: u[:, 0] below the inner cone's
        power fraction gives a uniform direction within ``beam_width``, above it a
        direction in the falloff ring; u[:, 1] the azimuth."""
        u = _samples(u, self._where())
        alpha, beta, width = self._angles
        inner, ring = self._masses()
        total = inner + ring
        mass = u[:, 0] * total
        theta = 2.0 * np.arcsin(np.sqrt(np.minimum(mass, inner) / 2.0))  # 1 - cos = mass
        in_ring = mass > inner
        if ring > 0.0 and in_ring.any():
            # mass left beyond the photon's angle, counted from the cutoff (exact there)
            rest = np.clip((1.0 - u[in_ring, 0]) * total, 0.0, ring)
            theta[in_ring] = alpha - self._invert_ring(rest, alpha, width, ring)
        dirs = _frame_dirs(self.direction, np.cos(theta), np.sin(theta),
                           2.0 * math.pi * u[:, 1])
        return np.broadcast_to(self.position, (len(u), 3)).copy(), dirs

    @staticmethod
    def _invert_ring(target: np.ndarray, alpha: float, width: float, ring: float
                     ) -> np.ndarray:
        """v in [0, width] with G(v) = target: Newton's method kept inside a shrinking
        bracket (G increases, G' = v sin(alpha - v) / width vanishes at v = 0)."""
        out = np.empty_like(target)
        idx = np.arange(len(target))
        t = target
        v = width * np.sqrt(t / ring)  # exact if G were quadratic
        lo = np.zeros_like(t)
        hi = np.full_like(t, width)
        for _ in range(200):
            g = _ramp_mass(v, alpha, width) - t
            lo = np.where(g <= 0.0, v, lo)
            hi = np.where(g >= 0.0, v, hi)
            slope = v * np.sin(alpha - v) / width
            with np.errstate(divide="ignore", invalid="ignore"):
                step = v - g / slope
            step = np.where((step >= lo) & (step <= hi) & (slope > 0.0), step, 0.5 * (lo + hi))
            # Newton converges quadratically, so a step this small leaves an error at
            # G's rounding level; tighter, rounding noise can cycle forever
            done = (np.abs(step - v) <= 1e-12 * width) | (hi - lo <= 1e-12 * width)
            v = step
            if done.any():
                out[idx[done]] = v[done]
                keep = ~done
                idx, v, t, lo, hi = idx[keep], v[keep], t[keep], lo[keep], hi[keep]
                if not idx.size:
                    break
        out[idx] = v  # none left unless the loop ran out
        return np.clip(out, 0.0, width)


@dataclass(eq=False)
class DirectionalLight(Light):
    """Mitsuba's ``directional``: ``irradiance`` (W/m^2 on a plane perpendicular to
    ``direction``, the way the light travels).  Emitted onto the medium's box (``bounds``):
    uniform over the box's silhouette, starting on the faces where the light enters."""

    direction: Any
    irradiance: Any = 1.0
    group: str = ""
    where: str | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        w = self._where()
        self.direction = _unit(self.direction, "direction", w)
        self.irradiance = _rgb(self.irradiance, "irradiance", w)
        self.group = _group(self.group, w)

    def _faces(self, bounds: Bounds | None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        if bounds is None:
            raise BeamslError("'bounds' is needed: a directional light's power is what falls "
                              "on the medium's box", self._where())
        lo, hi = check_bounds(bounds, self._where())
        with np.errstate(over="ignore", invalid="ignore"):
            ext = hi - lo
            face_area = np.array([ext[1] * ext[2], ext[0] * ext[2], ext[0] * ext[1]])
            weight = np.abs(self.direction) * face_area
        if not np.all(np.isfinite(weight)):
            raise BeamslError(f"'bounds' {lo.tolist()}, {hi.tolist()} is too large: its "
                              "area overflows", self._where())
        return lo, hi, weight

    def projected_area(self, bounds: Bounds) -> float:
        """Area (m^2) of the box's silhouette seen along the direction: the sum over axes
        of |d_k| times the area of the faces perpendicular to axis k."""
        return float(self._faces(bounds)[2].sum())

    def illuminate(self, x: np.ndarray, u: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        n = len(x)
        return (np.broadcast_to(-self.direction, (n, 3)).copy(), np.full(n, np.inf),
                np.broadcast_to(self.irradiance, (n, 3)).copy())

    def power(self, bounds: Bounds | None = None) -> np.ndarray:
        """E times the box's projected area."""
        return _finite_power(self.projected_area(bounds),  # type: ignore[arg-type]
                             self.irradiance, self._where())

    def emit(self, u: np.ndarray, bounds: Bounds | None = None
             ) -> tuple[np.ndarray, np.ndarray]:
        """Origins on the entry faces, face k chosen with probability |d_k| A_k / sum (its
        share of the silhouette) by u[:, 0], uniform on it by the rest of u[:, 0] and
        u[:, 1]: the projection of a face onto the plane perpendicular to d is affine, so
        this is uniform in projected area."""
        u = _samples(u, self._where())
        lo, hi, weight = self._faces(bounds)
        total = float(weight.sum())
        edges = np.concatenate([[0.0], np.cumsum(weight)])
        pick = u[:, 0] * total
        k = np.clip(np.searchsorted(edges, pick, side="right") - 1, 0, 2)
        k = np.where(weight[k] > 0.0, k, int(np.argmax(weight)))  # rounding past a zero face
        s = np.clip((pick - edges[k]) / weight[k], 0.0, 1.0)
        t = u[:, 1]
        n = len(u)
        origin = np.empty((n, 3))
        ext = hi - lo
        for axis in range(3):
            a, b = (axis + 1) % 3, (axis + 2) % 3
            rows = k == axis
            origin[rows, axis] = lo[axis] if self.direction[axis] > 0.0 else hi[axis]
            origin[rows, a] = lo[a] + ext[a] * s[rows]
            origin[rows, b] = lo[b] + ext[b] * t[rows]
        return origin, np.broadcast_to(self.direction, (n, 3)).copy()


class _AreaLight(Light):
    """A Mitsuba ``area`` emitter on a planar shape in z = 0 (normal +z) placed by the
    affine ``to_world``: uniform ``radiance`` L on the front side, cosine-weighted."""

    to_world: Any
    radiance: Any
    _LOCAL_AREA: float = 0.0

    def _validate(self) -> None:
        w = self._where()
        self.to_world = _matrix(self.to_world, "to_world", w)
        self.radiance = _rgb(self.radiance, "radiance", w)
        self.group = _group(self.group, w)

    def _cross(self) -> np.ndarray:
        m = self.to_world[:3, :3]
        return np.cross(m[:, 0], m[:, 1])

    @property
    def normal(self) -> np.ndarray:
        """World normal of the front side: local +z as a normal, M^-T e_z, normalised
        (= cross(M e_x, M e_y) times the sign of det M)."""
        c = self._cross()
        sign = math.copysign(1.0, float(np.linalg.det(self.to_world[:3, :3])))
        return sign * c / np.linalg.norm(c)

    @property
    def area(self) -> float:
        """World area: the local area times |cross(M e_x, M e_y)|."""
        return self._LOCAL_AREA * float(np.linalg.norm(self._cross()))

    def power(self, bounds: Bounds | None = None) -> np.ndarray:
        """pi L A."""
        return _finite_power(math.pi * self.area, self.radiance, self._where())

    @abstractmethod
    def _local_points(self, u0: np.ndarray, u1: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Points on the shape in its own frame (z = 0) from two unit samples."""

    def illuminate(self, x: np.ndarray, u: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """A point y uniform on the shape (pdf 1 / A): L cos(theta_y) A / |y - x|^2, with
        theta_y the angle at the light between its front normal and the way to x."""
        u = np.asarray(u, dtype=np.float64)
        lx, ly = self._local_points(u[:, 0], u[:, 1])
        m = self.to_world
        y = lx[:, None] * m[:3, 0] + ly[:, None] * m[:3, 1] + m[:3, 3]
        d = y - np.asarray(x, dtype=np.float64)
        dist = np.linalg.norm(d, axis=1)
        with np.errstate(divide="ignore", invalid="ignore"):
            w = d / dist[:, None]
            cos_y = np.maximum(-(w @ self.normal), 0.0)
            e = np.where(dist[:, None] > 0.0,
                         self.radiance * (cos_y * self.area / (dist * dist))[:, None], 0.0)
        return np.nan_to_num(w), dist, e

    def emit(self, u: np.ndarray, bounds: Bounds | None = None
             ) -> tuple[np.ndarray, np.ndarray]:
        """Origins uniform on the shape by u[:, :2], directions cosine-weighted about the
        normal by u[:, 2:]."""
        u = _samples(u, self._where())
        x, y = self._local_points(u[:, 0], u[:, 1])
        m = self.to_world
        origin = x[:, None] * m[:3, 0] + y[:, None] * m[:3, 1] + m[:3, 3]
        lx, ly, lz = _cosine_local(u[:, 2], u[:, 3])
        n = self.normal
        b1, b2 = orthonormal_frame(n)
        d = lx[:, None] * b1 + ly[:, None] * b2 + lz[:, None] * n
        return origin, d / np.linalg.norm(d, axis=1, keepdims=True)


def _from_point(light: "PointLight | SpotLight", x: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A point light's (or spot's) I(-w) / r^2 at ``x``, w the way to the light."""
    d = light.position - np.asarray(x, dtype=np.float64)
    dist = np.linalg.norm(d, axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        w = np.nan_to_num(d / dist[:, None])
        e = light.radiant_intensity(-w) / (dist * dist)[:, None]
    return w, dist, np.where(dist[:, None] > 0.0, e, 0.0)


def _look_at(origin: object, target: object, up: object, sx: float, sy: float,
             where: str) -> np.ndarray:
    """Mitsuba's ``Transform4f.look_at(origin, target, up)`` times ``scale(sx, sy, 1)``."""
    o = vec3(origin, "origin", where)
    t = vec3(target, "target", where)
    if np.array_equal(o, t):
        raise BeamslError("'target' must differ from 'origin'", where)
    d = _unit(t - o, "target - origin", where)
    up_v = _unit(up, "up", where)
    left = np.cross(up_v, d)
    norm = float(np.linalg.norm(left))
    if norm < 1e-9:
        raise BeamslError(f"'up' {up_v.tolist()} is parallel to the view direction "
                          f"{d.tolist()}", where)
    left /= norm
    new_up = np.cross(d, left)
    m = np.eye(4)
    m[:3, 0], m[:3, 1], m[:3, 2], m[:3, 3] = left * sx, new_up * sy, d, o
    return m


@dataclass(eq=False)
class RectLight(_AreaLight):
    """A Mitsuba ``rectangle`` ([-1, 1]^2 in z = 0, normal +z) with an ``area`` emitter."""

    to_world: Any
    radiance: Any = 1.0
    group: str = ""
    where: str | None = field(default=None, repr=False)
    _LOCAL_AREA = 4.0

    def __post_init__(self) -> None:
        self._validate()

    @classmethod
    def look_at(cls, origin: Sequence[float], target: Sequence[float], up: Sequence[float],
                width: float, height: float, radiance: Any = 1.0, group: str = "",
                where: str | None = None) -> RectLight:
        """A ``width`` x ``height`` rectangle centred on ``origin``, facing ``target``."""
        w = where or cls.__name__
        sx = _positive(width, "width", w) / 2.0
        sy = _positive(height, "height", w) / 2.0
        return cls(_look_at(origin, target, up, sx, sy, w), radiance, group, where)

    def _local_points(self, u0: np.ndarray, u1: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return 2.0 * u0 - 1.0, 2.0 * u1 - 1.0


@dataclass(eq=False)
class DiskLight(_AreaLight):
    """A Mitsuba ``disk`` (unit disk in z = 0, normal +z) with an ``area`` emitter; a
    non-uniform scale makes it an ellipse."""

    to_world: Any
    radiance: Any = 1.0
    group: str = ""
    where: str | None = field(default=None, repr=False)
    _LOCAL_AREA = math.pi

    def __post_init__(self) -> None:
        self._validate()

    @classmethod
    def look_at(cls, origin: Sequence[float], target: Sequence[float], up: Sequence[float],
                radius: float, radiance: Any = 1.0, group: str = "",
                where: str | None = None) -> DiskLight:
        """A disk of ``radius`` centred on ``origin``, facing ``target``."""
        w = where or cls.__name__
        r = _positive(radius, "radius", w)
        return cls(_look_at(origin, target, up, r, r, w), radiance, group, where)

    def _local_points(self, u0: np.ndarray, u1: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return concentric_disk(u0, u1)


AnyLight = Union[PointLight, SpotLight, DirectionalLight, RectLight, DiskLight]


# --- photons -------------------------------------------------------------------------

@dataclass(eq=False)
class Photons:
    """Photons as structure-of-arrays: ``origin`` (n, 3), unit ``direction`` (n, 3),
    ``power`` (n, 3) in W, and ``light`` (n,), the index of the light that emitted each."""

    origin: np.ndarray
    direction: np.ndarray
    power: np.ndarray
    light: np.ndarray

    def __post_init__(self) -> None:
        n = len(self.light)
        for name in ("origin", "direction", "power"):
            arr = np.asarray(getattr(self, name), dtype=np.float64)
            if arr.shape != (n, 3):
                raise BeamslError(f"'{name}' must have shape ({n}, 3), got {arr.shape}",
                                  "Photons")
            setattr(self, name, arr)
        self.light = np.asarray(self.light, dtype=np.int64)

    def __len__(self) -> int:
        return len(self.light)


def split_count(weights: Sequence[float], count: int, where: str = "emit_photons"
                ) -> np.ndarray:
    """``count`` split in proportion to ``weights`` (largest remainders), every positive
    weight getting at least 1 and a zero weight none."""
    w = np.asarray(weights, dtype=np.float64)
    positive = w > 0.0
    if int(positive.sum()) > count:
        raise BeamslError(f"'count' ({count}) is below the number of lights that emit "
                          f"({int(positive.sum())}): each needs at least one photon", where)
    quota = count * (w / w.sum())
    n = np.floor(quota).astype(np.int64)
    n[positive & (n == 0)] = 1
    short = count - int(n.sum())
    if short > 0:  # at most one more each, to the largest remainders
        order = np.argsort(-(quota - n) + np.where(positive, 0.0, np.inf), kind="stable")
        n[order[:short]] += 1
    for _ in range(-short):  # the minimum of 1 overdrew: take from the most overpaid
        over = np.where(n > 1, n - quota, -np.inf)
        n[int(np.argmax(over))] -= 1
    return n


def _light_seed(seed: int, index: int) -> int:
    return int(np.random.SeedSequence([seed, index]).generate_state(1, np.uint64)[0])


def emit_photons(lights: Sequence[Light], count: int, *, seed: int = 0,
                 sampler: str = "sobol", bounds: Bounds | None = None) -> Photons:
    """``count`` photons from ``lights``, split in proportion to each light's mean power
    over RGB (each light that emits gets at least one).  Each light's photons come from
    their own sample set (its seed derived from ``seed`` and the light's index) and carry
    its power / its photon count, so the photons' powers sum to the total emitted power.
    ``bounds`` (the medium's box, min and max) is needed by directional lights."""
    where = "emit_photons"
    if isinstance(lights, (Light, str)) or not isinstance(lights, Sequence) or not lights:
        raise BeamslError(f"'lights' must be a non-empty list of lights, got {shown(lights)}",
                          where)
    for i, light in enumerate(lights):
        if not isinstance(light, Light):
            raise BeamslError(f"'lights[{i}]' is not a light, got {shown(light)}", where)
    if isinstance(count, (bool, np.bool_)) or not isinstance(count, (int, np.integer)) \
            or not 1 <= count <= MAX_PHOTONS:
        raise BeamslError(f"'count' must be an integer in 1..{MAX_PHOTONS}, got "
                          f"{shown(count)}", where)
    count = int(count)
    check_seed_sampler(seed, sampler, where)
    if bounds is not None:
        bounds = check_bounds(bounds, where)
    powers = np.array([light.power(bounds) for light in lights])
    weights = powers.mean(axis=1)
    total = float(weights.sum())
    if not math.isfinite(total):
        raise BeamslError(f"the lights' total power overflows ({total} W)", where)
    if total == 0.0:
        raise BeamslError("the lights emit no power (every intensity, irradiance or radiance "
                          "is 0)", where)
    counts = split_count(weights, count, where)
    if sampler == "sobol" and int(counts.max()) > SOBOL_MAX_POINTS:
        raise BeamslError(f"'count': a light's {int(counts.max())} photons exceed the "
                          f"{SOBOL_MAX_POINTS} points of a Sobol' sequence; use sampler "
                          "'random'", where)
    check_allocation(count * BYTES_PER_PHOTON, f"'count': emitting {count} photons", where)
    origin, direction, power, index = [], [], [], []
    for i, (light, n) in enumerate(zip(lights, counts)):
        if n == 0:
            continue
        u = unit_samples(int(n), SAMPLE_DIMS, _light_seed(seed, i), sampler)
        o, d = light.emit(u, bounds)
        origin.append(o)
        direction.append(d)
        power.append(np.broadcast_to(powers[i] / n, (int(n), 3)))
        index.append(np.full(int(n), i, dtype=np.int64))
    return Photons(origin=np.concatenate(origin), direction=np.concatenate(direction),
                   power=np.concatenate(power), light=np.concatenate(index))


# Mitsuba 3's plugin names (scene files' "type")
LIGHT_TYPES: dict[str, type[Light]] = {"point": PointLight, "spot": SpotLight,
                                       "directional": DirectionalLight, "rectangle": RectLight,
                                       "disk": DiskLight}
