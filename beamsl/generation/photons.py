"""Multiple scattering by photon tracing (the paper's Section 6 "physically-based
generation"): photon paths through a homogeneous RGB medium and off diffuse occluders,
each straight piece of path turned into a photon beam (docs/multiple-scattering.md).

The beams are *long* beams (Jarosz et al. 2011): a beam starts at a path vertex (or where
the path enters the medium box) with the path's throughput there, and runs on to the
first occluder or the box wall, because the renderer's physical shader attenuates by
exp(-sigma_t v) along the beam itself (Equation 3).  The path's next vertex is a
free-flight collision sampled along that beam; ending the beam there as well would apply
the transmittance twice (once as the chance of getting that far, once in the shader).

Distances are sampled with one hero channel's sigma_t per path and weighted by spectral
MIS over the whole path (the balance heuristic over the three channels' path pdfs), which
keeps every channel's weight bounded however different the channels' sigma_t are.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from ..base.diagnostics import BeamslError
from ..base.values import is_real, shown
from ..lang.shader_kinds import PHASE_MODELS
from ..renderer.beams import Beams
from ..renderer.budget import BYTES_PER_BEAM, physical_memory
from ..renderer.medium import Medium, box_span
from .spot import MAX_COUNT, MIN_TRANSMITTANCE

if TYPE_CHECKING:
    from .lights import Photons
    from .occluders import Occluders

_WHERE = "trace_photons"
RR_MAX_SURVIVAL = 0.95  # as Mitsuba's volpath: every path can end, even a white one
# Surface vertices move this far (relative to the scene's scale) along the normal, past
# the error of a float32 ray-triangle hit, so the next ray does not hit the same point.
_OFFSET = 1e-6
# Once max_beams is passed the tracer counts on, storing nothing, for at most this many
# more beams, to say how many would have been needed.
_MAX_EXTRA_COUNT = 1 << 25


def _int(value: object, name: str, lo: int, where: str) -> int:
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)) \
            or value < lo:
        raise BeamslError(f"'{name}' must be an integer >= {lo}, got {shown(value)}", where)
    return int(value)


def _array(value: Any, name: str, shape: tuple[int, ...], where: str) -> np.ndarray:
    try:
        if np.asarray(value).dtype.kind in "bUSVMmO":  # bools, strings, dates, objects
            raise TypeError
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError, OverflowError):
        raise BeamslError(f"'{name}' must hold numbers", where) from None
    if arr.shape != shape:
        want = "(" + ", ".join("N" if i == 0 else str(s) for i, s in enumerate(shape)) + \
            ("," if len(shape) == 1 else "") + ")"
        raise BeamslError(f"'{name}' must have shape {want} with N = {shape[0]}, got "
                          f"{arr.shape}", where)
    bad = ~np.isfinite(arr.reshape(len(arr), -1)).all(axis=1) if arr.size else np.zeros(0, bool)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise BeamslError(f"'{name}' of photon {i} is not finite ({arr[i].tolist()})", where)
    return arr


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def _frame(w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors (n, 3) completing each unit row of ``w`` to a right-handed frame
    (Duff et al. 2017, branch-free and continuous away from z = -1)."""
    x, y, z = w[:, 0], w[:, 1], w[:, 2]
    sign = np.where(z >= 0.0, 1.0, -1.0)
    a = -1.0 / (sign + z)
    b = x * y * a
    b1 = np.stack([1.0 + sign * x * x * a, sign * b, -sign * x], axis=1)
    b2 = np.stack([b, sign + y * y * a, -y], axis=1)
    return b1, b2


def _around(w: np.ndarray, cos_t: np.ndarray, phi: np.ndarray) -> np.ndarray:
    """Unit directions at angle acos(cos_t) from the unit rows of ``w``, azimuth ``phi``."""
    b1, b2 = _frame(w)
    sin_t = np.sqrt(np.maximum(0.0, 1.0 - cos_t * cos_t))
    d = ((sin_t * np.cos(phi))[:, None] * b1 + (sin_t * np.sin(phi))[:, None] * b2
         + cos_t[:, None] * w)
    return _unit(d)


def phase_cos_theta(phase: str, g: float, xi: np.ndarray) -> np.ndarray:
    """cos(theta) by the exact inverse of the phase function's CDF in cos(theta), for
    uniform ``xi`` in [0, 1).  The densities are stdlib/phase.bsl's: HG, Schlick with
    k = g as (1 - k^2) / (4 pi (1 - k cos)^2), Rayleigh 3/(16 pi) (1 + cos^2)."""
    eta = 2.0 * np.asarray(xi, dtype=np.float64) - 1.0  # uniform in [-1, 1)
    model = PHASE_MODELS[phase]
    if model == PHASE_MODELS["hg"]:
        # (1 + g^2 - s^2) / 2g with s = (1 - g^2) / (1 + g eta), expanded so that g -> 0
        # has no cancellation (it tends to eta, the isotropic answer).
        num = eta + g * (eta * eta + 3.0) / 2.0 + g * g * eta + g ** 3 * (eta * eta - 1.0) / 2.0
        mu = num / (1.0 + g * eta) ** 2
    elif model == PHASE_MODELS["schlick"]:
        mu = (eta + g) / (1.0 + g * eta)
    elif model == PHASE_MODELS["rayleigh"]:
        # the one real root of mu^3 + 3 mu = 2 (4 xi - 2), by Cardano: 2 sinh(asinh(c) / 3)
        mu = 2.0 * np.sinh(np.arcsinh(2.0 * eta) / 3.0)
    else:
        mu = eta
    return np.clip(mu, -1.0, 1.0)


def _check_phase(phase: object, g: object, where: str) -> tuple[str, float]:
    if not isinstance(phase, str) or phase not in PHASE_MODELS:
        raise BeamslError(f"unknown phase function {shown(phase)} (choose from "
                          f"{', '.join(sorted(PHASE_MODELS))})", where)
    x = float(g) if is_real(g) else math.nan  # type: ignore[arg-type]
    if not (-1.0 < x < 1.0):
        raise BeamslError(f"phase asymmetry g must be in (-1, 1), got {shown(g)}", where)
    return phase, x


def sample_phase(phase: str, g: float, incoming: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Directions (n, 3) scattered from the propagation directions ``incoming`` (n, 3),
    drawn exactly from the renderer's phase function ``phase`` (isotropic, hg, schlick,
    rayleigh; ``g`` > 0 forward) with the uniform numbers ``u`` (n, 2) in [0, 1):
    ``u[:, 0]`` picks cos(theta) by the inverse CDF, ``u[:, 1]`` the azimuth."""
    where = "sample_phase"
    phase, g = _check_phase(phase, g, where)
    w = _array(incoming, "incoming", (np.shape(incoming)[0] if np.ndim(incoming) else 0, 3),
               where)
    n = len(w)
    uu = _array(u, "u", (n, 2), where)
    if np.any((uu < 0.0) | (uu > 1.0)):
        raise BeamslError("'u' must lie in [0, 1]", where)
    norm = np.linalg.norm(w, axis=1)
    if np.any(~(norm > 0.0)):
        raise BeamslError(f"'incoming' {int(np.flatnonzero(~(norm > 0.0))[0])} has zero length",
                          where)
    return _around(w / norm[:, None], phase_cos_theta(phase, g, uu[:, 0]),
                   2.0 * math.pi * uu[:, 1])


def _box(bounds: object) -> tuple[np.ndarray, np.ndarray] | None:
    if bounds is None:
        return None
    try:
        lo_raw, hi_raw = bounds  # type: ignore[misc]
        lo = np.asarray(lo_raw, dtype=np.float64)
        hi = np.asarray(hi_raw, dtype=np.float64)
    except (TypeError, ValueError):
        raise BeamslError("'bounds' must be (min, max), two points", _WHERE) from None
    if lo.shape != (3,) or hi.shape != (3,):
        raise BeamslError("'bounds' must be (min, max), two points of 3 numbers", _WHERE)
    for k in range(3):
        if not (math.isfinite(lo[k]) and math.isfinite(hi[k]) and lo[k] < hi[k]):
            raise BeamslError(f"'bounds' min[{k}] ({lo[k]}) must be finite and < max[{k}] "
                              f"({hi[k]})", _WHERE)
    return lo, hi


def _photon_arrays(photons: Any) -> tuple[np.ndarray, ...]:
    try:
        origin, direction = photons.origin, photons.direction
        power, light = photons.power, photons.light
    except AttributeError:
        raise BeamslError("'photons' must be a Photons (origin, direction, power, light), "
                          f"got {type(photons).__name__}", _WHERE) from None
    n = len(np.asarray(origin)) if np.ndim(origin) >= 1 else -1
    if n < 0:
        raise BeamslError("'origin' must have shape (N, 3)", _WHERE)
    o = _array(origin, "origin", (n, 3), _WHERE)
    d = _array(direction, "direction", (n, 3), _WHERE)
    p = _array(power, "power", (n, 3), _WHERE)
    li = _array(light, "light", (n,), _WHERE)
    norm = np.linalg.norm(d, axis=1)
    if np.any(~(norm > 0.0)):
        raise BeamslError(f"'direction' of photon {int(np.flatnonzero(~(norm > 0.0))[0])} "
                          "has zero length", _WHERE)
    if np.any(p < 0.0):
        i = int(np.flatnonzero((p < 0.0).any(axis=1))[0])
        raise BeamslError(f"'power' of photon {i} has a negative channel ({p[i].tolist()})",
                          _WHERE)
    if np.any((li != np.round(li)) | (li < 0) | (li >= 2 ** 24)):
        i = int(np.flatnonzero((li != np.round(li)) | (li < 0) | (li >= 2 ** 24))[0])
        raise BeamslError(f"'light' of photon {i} must be a whole number in 0..2^24 "
                          f"({li[i]})", _WHERE)
    return o, d / norm[:, None], p, li


def _radius(radius: Any, n: int) -> np.ndarray:
    """One radius per photon, from one number or an (N,) array."""
    if is_real(radius):
        r = np.full(n, float(radius))
        if not (math.isfinite(float(radius)) and float(radius) > 0.0):
            raise BeamslError(f"'radius' must be finite and > 0, got {shown(radius)}", _WHERE)
        return r
    r = _array(radius, "radius", (n,), _WHERE)
    if np.any(~(r > 0.0)):
        i = int(np.flatnonzero(~(r > 0.0))[0])
        raise BeamslError(f"'radius' of photon {i} must be > 0 ({r[i]})", _WHERE)
    return r


def _free_flight(sigma_s: np.ndarray, sigma_t: np.ndarray, hero: np.ndarray, d: np.ndarray,
                 u: np.ndarray, f: np.ndarray, r: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray]:
    """One free flight of each photon over the medium length ``d`` (m,), sampled with its
    hero channel's sigma_t (spectral MIS over the whole path, docs/multiple-scattering.md).

    ``f`` (m, 3) is the path's per-channel contribution over its pdf with the hero's
    coefficients, ``r`` (m, 3) the path's pdf with each channel's coefficients over the
    hero's; both are updated in place and rescaled to max(r) = 1, so the throughput
    f / mean(r) is unchanged by the scale and stays below 3 (sigma_s/sigma_t)^k.
    Returns (collided (m,), t (m,): the collision distance, inf where none)."""
    rate = sigma_t[hero]
    with np.errstate(divide="ignore"):
        t = np.where(rate > 0.0, -np.log1p(-u) / rate, np.inf)
    collided = t < d
    s = np.where(collided, t, d)[:, None]
    # each channel's factor over the hero's, exp(-(sigma_t - sigma_hero) s), is below about
    # 1 / (the chance of the flight sampled), so it cannot overflow
    with np.errstate(invalid="ignore", over="ignore"):  # s = inf: escaped, row unused
        rel = np.exp(-(sigma_t[None, :] - rate[:, None]) * s)
    c = np.flatnonzero(collided)
    scatter = rel[c] / rate[c, None]
    f[c] *= sigma_s * scatter
    r[c] *= sigma_t * scatter
    p = np.flatnonzero(~collided & np.isfinite(d))
    f[p] *= rel[p]
    r[p] *= rel[p]
    scale = r.max(axis=1, keepdims=True)
    ok = scale[:, 0] > 0.0
    f[ok] /= scale[ok]
    r[ok] /= scale[ok]
    return collided, np.where(collided, t, np.inf)


class _Store:
    """Beam pieces appended per bounce, joined at the end; counts on past ``cap``."""

    def __init__(self, cap: int) -> None:
        self.cap = cap
        self.count = 0
        self.parts: list[tuple[np.ndarray, ...]] = []

    def add(self, *arrays: np.ndarray) -> None:
        self.count += len(arrays[0])
        if self.count <= self.cap:
            self.parts.append(arrays)

    @property
    def over(self) -> bool:
        return self.count > self.cap


@dataclass(eq=False)
class SurfacePhotons:
    """Where photon paths meet surfaces (the paper's Section 4 surface photons): the hit
    ``position`` (n, 3), the unit ``direction`` (n, 3) the photon arrived along, the unit
    ``normal`` (n, 3) of the side it arrived at, its ``power`` (n, 3) RGB watts arriving
    (before the surface's albedo), its ``depth`` (n,) (events before the arriving piece of
    path, as the beams': 0 straight from a light), the ``surface`` (n,) index hit and the
    ``light`` (n,) index it came from."""

    position: np.ndarray
    direction: np.ndarray
    normal: np.ndarray
    power: np.ndarray
    depth: np.ndarray
    surface: np.ndarray
    light: np.ndarray

    def __len__(self) -> int:
        return len(self.position)

    @classmethod
    def empty(cls) -> "SurfacePhotons":
        return cls(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros((0, 3)), np.zeros((0, 3)),
                   np.zeros(0), np.zeros(0, dtype=np.int32), np.zeros(0))

    @classmethod
    def concatenate(cls, parts: list["SurfacePhotons"]) -> "SurfacePhotons":
        if not parts:
            return cls.empty()
        return cls(*(np.concatenate([getattr(p, k) for p in parts]) for k in FIELDS))

    def subset(self, keep: np.ndarray) -> "SurfacePhotons":
        """The photons where the mask or indices ``keep`` select."""
        return SurfacePhotons(*(getattr(self, k)[keep] for k in FIELDS))


FIELDS = ("position", "direction", "normal", "power", "depth", "surface", "light")


@dataclass(eq=False)
class PhotonPaths:
    """What tracing photons makes: the beams, and the surface photons."""

    beams: Beams
    surface: SurfacePhotons


def trace_photons(photons: "Photons", medium: Medium, **options: Any) -> Beams:
    """The beams of ``trace_photon_paths(photons, medium, **options)``."""
    return trace_photon_paths(photons, medium, **options).beams


def trace_photon_paths(photons: "Photons", medium: Medium, *,
                       bounds: tuple[Any, Any] | None = None,
                       occluders: "Occluders | None" = None, max_depth: int = -1,
                       rr_depth: int = 5, radius: float | np.ndarray = 0.05, seed: int = 0,
                       max_beams: int | None = None) -> PhotonPaths:
    """Trace ``photons`` through ``medium`` (inside the box ``bounds`` = (min, max), or
    everywhere when None) and off ``occluders``; every straight piece of each path inside
    the medium becomes a beam, and every arrival at a surface a surface photon (with the
    depth of the piece that arrives; kept under the same ``max_depth`` rule as beams).

    A beam starts at a path vertex (the light, a scattering event, a surface bounce) or
    where the path enters the box, carries the path throughput there (RGB watts, not
    attenuated: the shader's exp(-sigma_t v) does that), and runs to the first occluder or
    the box wall, or to where exp(-sigma_t v) falls to 1e-9 in every channel with
    sigma_t > 0.  Attributes: ``depth`` (scattering and bounce events before the beam: 0
    for beams from the light) and ``light`` (the photon's light index); ``beam_id`` counts
    up from 0.  ``radius`` is one number or one per photon.

    Occluders outside the box still bounce photons (there is no medium there, so no beam).
    Surfaces are Lambertian with their albedo.  ``rr_depth``: Russian roulette before
    every beam of depth >= rr_depth.  ``max_depth`` as Mitsuba's volpath (-1 unlimited):
    a depth-k beam makes rendered paths of k + 2 segments, so beams keep k <= max_depth-2
    (max_depth=2: single scattering, depth-0 beams only; 0 or 1: no beams).
    ``max_beams`` (default: what memory holds, at most 2^31 - 1) is refused with the
    count needed.  The same inputs and ``seed`` give the same beams.
    """
    o, d, p0, light = _photon_arrays(photons)
    n = len(o)
    if not isinstance(medium, Medium):
        raise BeamslError(f"'medium' must be a Medium, got {type(medium).__name__}", _WHERE)
    box = _box(bounds)
    if occluders is not None and not callable(getattr(occluders, "intersect", None)):
        raise BeamslError(f"'occluders' must be an Occluders, got {type(occluders).__name__}",
                          _WHERE)
    max_depth = _int(max_depth, "max_depth", -1, _WHERE)
    rr_depth = _int(rr_depth, "rr_depth", 1, _WHERE)
    seed = _int(seed, "seed", 0, _WHERE)
    radii = _radius(radius, n)
    if max_beams is None:
        mem = physical_memory()
        cap = MAX_COUNT if mem is None else min(MAX_COUNT, mem // BYTES_PER_BEAM)
    else:
        cap = _int(max_beams, "max_beams", 1, _WHERE)
        if cap > MAX_COUNT:
            raise BeamslError(f"'max_beams' must be at most {MAX_COUNT} (beam ids are int32), "
                              f"got {cap}", _WHERE)
    k_max = math.inf if max_depth < 0 else max_depth - 2
    sigma_s = np.asarray(medium.sigma_s, dtype=np.float64)
    sigma_t = np.asarray(medium.sigma_t, dtype=np.float64)
    positive = sigma_t[sigma_t > 0.0]
    cap_length = -math.log(MIN_TRANSMITTANCE) / positive.min() if positive.size else math.inf
    rng = np.random.default_rng(seed)

    # live photon state: f / mean(r) is the throughput relative to the emitted power
    idx = np.flatnonzero(p0.max(axis=1) > 0.0)
    pos, dirs = o[idx], d[idx]
    f, r = np.ones((len(idx), 3)), np.ones((len(idx), 3))
    hero = np.minimum((rng.random(len(idx)) * 3.0).astype(np.int64), 2)
    depth = 0
    complete = True
    store = _Store(cap)
    surface_parts: list[SurfacePhotons] = []
    while len(idx) and depth <= k_max:
        u = rng.random((len(idx), 4))
        beta = f / r.mean(axis=1, keepdims=True)
        if depth >= rr_depth:
            q = np.minimum((p0[idx] * beta).max(axis=1) / p0[idx].max(axis=1), RR_MAX_SURVIVAL)
            live = u[:, 3] < q
            f = f[live] / q[live, None]
            beta = beta[live] / q[live, None]
            idx, pos, dirs, u, r, hero = (idx[live], pos[live], dirs[live], u[live], r[live],
                                          hero[live])
        m = len(idx)
        if m == 0:
            break
        if occluders is not None:
            hits = occluders.intersect(pos, dirs, np.inf)
            t_hit = np.asarray(hits.t, dtype=np.float64)
        else:
            hits, t_hit = None, np.full(m, np.inf)
        if box is None:
            t0, t1 = np.zeros(m), t_hit
        else:
            t0, t1 = box_span(pos, dirs, *box)
            t1 = np.minimum(t1, t_hit)
        seg = np.where(t0 < t1, t1 - t0, 0.0)  # the path's length inside the medium
        length = np.minimum(seg, cap_length)
        j = np.flatnonzero((length > 0.0) & np.isfinite(length))
        if j.size:
            store.add(pos[j] + t0[j, None] * dirs[j], dirs[j], length[j], radii[idx[j]],
                      p0[idx[j]] * beta[j], np.full(j.size, float(depth)), light[idx[j]])
            if store.count > cap + min(_MAX_EXTRA_COUNT, 2 * cap):
                complete = False
                break
        collided, t = _free_flight(sigma_s, sigma_t, hero, seg, u[:, 0], f, r)
        arrived = np.flatnonzero(~collided & np.isfinite(t_hit))
        if arrived.size:  # the photon's weight where it meets the surface, before its albedo
            a_dir = dirs[arrived]
            surface_parts.append(SurfacePhotons(
                pos[arrived] + t_hit[arrived, None] * a_dir, a_dir.copy(),
                _unit(np.asarray(hits.normal, dtype=np.float64)[arrived]),  # type: ignore[union-attr]
                p0[idx[arrived]] * (f[arrived] / r[arrived].mean(axis=1, keepdims=True)),
                np.full(arrived.size, float(depth)),
                np.asarray(hits.surface, dtype=np.int32)[arrived],  # type: ignore[union-attr]
                light[idx[arrived]].astype(np.float64)))
        if depth + 1 > k_max:
            break
        new_pos, new_dir = np.empty_like(pos), np.empty_like(dirs)
        # scattered in the medium: the next vertex is the collision
        c = np.flatnonzero(collided)
        new_pos[c] = pos[c] + (t0[c] + t[c])[:, None] * dirs[c]
        new_dir[c] = _around(dirs[c], phase_cos_theta(medium.phase, medium.g, u[c, 1]),
                             2.0 * math.pi * u[c, 2])
        # no collision: on to the occluder (inside or beyond the box), else gone
        bounced = ~collided & np.isfinite(t_hit)
        b = np.flatnonzero(bounced)
        if b.size:
            normal = _unit(np.asarray(hits.normal, dtype=np.float64)[b])  # type: ignore[union-attr]
            at = pos[b] + t_hit[b, None] * dirs[b]
            scale = np.maximum(1.0, np.abs(at).max(axis=1, keepdims=True))
            new_pos[b] = at + _OFFSET * scale * normal
            new_dir[b] = _around(normal, np.sqrt(u[b, 1]), 2.0 * math.pi * u[b, 2])
            f[b] *= np.asarray(hits.albedo, dtype=np.float64)[b]  # type: ignore[union-attr]
        alive = (collided | bounced) & ((p0[idx] * f).max(axis=1) > 0.0) & (r.max(axis=1) > 0.0)
        pos, dirs, idx = new_pos[alive], new_dir[alive], idx[alive]
        f, r, hero = f[alive], r[alive], hero[alive]
        depth += 1

    if store.over:
        more = "" if complete else "at least "
        raise BeamslError(f"tracing {n} photons makes {more}{store.count} beams, over "
                          f"'max_beams' {cap}: trace fewer photons, lower max_depth or "
                          "rr_depth, or raise max_beams", _WHERE)
    names = ("start", "direction", "length", "radius", "power", "depth", "light")
    if store.parts:
        cols = [np.concatenate(c) for c in zip(*store.parts)]
    else:
        cols = [np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0), np.zeros(0), np.zeros((0, 3)),
                np.zeros(0), np.zeros(0)]
    got = dict(zip(names, cols))
    beams = Beams(start=got["start"], direction=got["direction"], length=got["length"],
                  radius=got["radius"], power=got["power"],
                  beam_id=np.arange(len(got["length"]), dtype=np.int64),
                  attributes={"depth": got["depth"], "light": got["light"]})
    return PhotonPaths(beams, SurfacePhotons.concatenate(surface_parts))
