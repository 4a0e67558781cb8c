"""Independent float64 references for the renderers' tests (numpy only, no beamsl code).

``spot_single_scatter`` integrates the single-scattering radiance of a spot light in a
homogeneous medium along camera rays by adaptive-panel Gauss-Legendre quadrature:

    L = int sigma_s rho(cos) exp(-sigma_t t) I / d^2 exp(-sigma_t d) [inside cone] dt

over ``t`` in ``[0, tmax]`` and inside the medium box, where ``d`` is the distance from
the light to the ray point, ``I = power / (2 pi (1 - cos(cone_angle)))`` and the phase
angle lies between the light's propagation direction (point - light) and the direction to
the eye (``-ray``).  Transmittance uses whole distances, as Equation 3 does: the box only
limits where light scatters (the light and camera are meant to be inside it).

Each ray is cut into intervals where it is inside the cone (roots of the cone quadric,
the plane through the apex and the point closest to the light are the only places where
inside/outside can change), each interval is split at the point closest to the light
(where ``1/d^2`` peaks), and panels grow geometrically away from that point, capped at
one mean free path, so a 16-node rule per panel is accurate far below 1e-6 relative.
"""
from __future__ import annotations

from functools import lru_cache
from typing import Sequence, Union

import numpy as np

Phase = Union[str, tuple]
ArrayLike = Union[Sequence[float], np.ndarray]

# Beyond this many closest-approach distances the 1/s^2 tail is below 1e-15 relative.
_TAIL_SPAN = 1e15
# exp(-60) ~ 1e-26: where an infinite ray can stop once the medium extinguishes.
_EXTINCTION_CUTOFF = 60.0


def camera_rays(position: ArrayLike, look_at: ArrayLike, up: ArrayLike = (0.0, 1.0, 0.0),
                fov: float = 45.0, width: int = 64, height: int = 64) -> np.ndarray:
    """Unit ray directions (H, W, 3) of the docs/geometry.md pinhole camera (row 0 on top)."""
    pos = np.asarray(position, float)
    f = np.asarray(look_at, float) - pos
    f /= np.linalg.norm(f)
    r = np.cross(f, np.asarray(up, float))
    r /= np.linalg.norm(r)
    t = np.cross(r, f)
    k = np.tan(np.radians(fov) / 2.0)
    aspect = width / height
    x = (2.0 * (np.arange(width) + 0.5) / width - 1.0) * k * aspect
    y = (1.0 - 2.0 * (np.arange(height) + 0.5) / height) * k
    d = f[None, None, :] + x[None, :, None] * r + y[:, None, None] * t
    return d / np.linalg.norm(d, axis=-1, keepdims=True)


def camera_tmax(ray_dirs: np.ndarray, position: ArrayLike, look_at: ArrayLike,
                depth: np.ndarray | None = None) -> np.ndarray:
    """Ray ends (H, W): ``depth / dot(dir, forward)`` for a Z-depth image, else +inf."""
    if depth is None:
        return np.full(ray_dirs.shape[:-1], np.inf)
    f = np.asarray(look_at, float) - np.asarray(position, float)
    f /= np.linalg.norm(f)
    return np.asarray(depth, float) / (ray_dirs @ f)


def phase_value(phase: Phase, cos_theta: np.ndarray) -> np.ndarray:
    """Phase function (normalised over the sphere) of ``"isotropic"``, ``"rayleigh"``,
    ``("hg", g)`` or ``("schlick", k)`` at ``cos_theta``."""
    c = np.asarray(cos_theta, float)
    if phase == "isotropic":
        return np.full_like(c, 1.0 / (4.0 * np.pi))
    if phase == "rayleigh":
        return 3.0 * (1.0 + c * c) / (16.0 * np.pi)
    name, g = phase
    if name == "hg":
        return (1.0 - g * g) / (4.0 * np.pi * (1.0 + g * g - 2.0 * g * c) ** 1.5)
    if name == "schlick":
        return (1.0 - g * g) / (4.0 * np.pi * (1.0 - g * c) ** 2)
    raise ValueError(f"unknown phase {phase!r}")


def spot_intensity(power: ArrayLike, cone_angle: float) -> np.ndarray:
    """Radiant intensity of a spot light spreading ``power`` uniformly over its cone."""
    return np.asarray(power, float) / (2.0 * np.pi * (1.0 - np.cos(cone_angle)))


@lru_cache(maxsize=8)
def _gauss_legendre(n: int) -> tuple[np.ndarray, np.ndarray]:
    x, w = np.polynomial.legendre.leggauss(n)
    return x, w


def _box_interval(o: np.ndarray, a: np.ndarray, lo: float, hi: float,
                  bounds: tuple[np.ndarray, np.ndarray] | None) -> tuple[float, float]:
    if bounds is None:
        return lo, hi
    bmin, bmax = bounds
    for k in range(3):
        if a[k] == 0.0:
            if not (bmin[k] <= o[k] <= bmax[k]):
                return 0.0, 0.0
            continue
        t0 = (bmin[k] - o[k]) / a[k]
        t1 = (bmax[k] - o[k]) / a[k]
        lo = max(lo, min(t0, t1))
        hi = min(hi, max(t0, t1))
    return lo, hi


def _inside_cone(p: np.ndarray, axis: np.ndarray, cos_cone: float) -> bool:
    return float(p @ axis) >= cos_cone * float(np.linalg.norm(p))


def _cone_intervals(o: np.ndarray, a: np.ndarray, axis: np.ndarray, cos_cone: float,
                    lo: float, hi: float) -> list[tuple[float, float]]:
    """Parts of ``[lo, hi]`` where ``o + t a`` (relative to the apex) is inside the cone."""
    if cos_cone <= -1.0:
        return [(lo, hi)]
    od, ad, oa = float(o @ axis), float(a @ axis), float(o @ a)
    c2 = cos_cone * cos_cone
    qa = ad * ad - c2
    qb = od * ad - c2 * oa
    qc = od * od - c2 * float(o @ o)
    cuts = [-oa]  # the point closest to the apex (the apex itself when the ray hits it)
    if ad != 0.0:
        cuts.append(-od / ad)  # the plane through the apex, between the two nappes
    if abs(qa) > 1e-300:
        disc = qb * qb - qa * qc
        if disc >= 0.0:
            q = -(qb + np.copysign(np.sqrt(disc), qb))
            if q != 0.0:
                cuts += [q / qa, qc / q]
            else:
                cuts.append(0.0)
    elif qb != 0.0:
        cuts.append(-qc / (2.0 * qb))
    finite_hi = hi if np.isfinite(hi) else max(lo, *cuts) + 1.0
    edges = sorted({lo, finite_hi, *[c for c in cuts if lo < c < finite_hi]})
    out: list[tuple[float, float]] = []
    for t0, t1 in zip(edges[:-1], edges[1:]):
        if t1 <= t0 or not _inside_cone(o + 0.5 * (t0 + t1) * a, axis, cos_cone):
            continue
        end = hi if t1 == finite_hi else t1
        if out and out[-1][1] == t0:
            out[-1] = (out[-1][0], end)
        else:
            out.append((t0, end))
    return out


def _panels_one_side(s_near: float, s_far: float, base: float, grading: float,
                     h_max: float) -> np.ndarray:
    """Panel edges in distance from the peak, geometric from ``base``, none wider than h_max."""
    edges = [s_near]
    g = base
    while g <= s_near:
        g *= grading
    while g < s_far:
        edges.append(g)
        g *= grading
    edges.append(s_far)
    out = [edges[0]]
    for e0, e1 in zip(edges[:-1], edges[1:]):
        pieces = max(1, int(np.ceil((e1 - e0) / h_max))) if np.isfinite(h_max) else 1
        out += list(e0 + (e1 - e0) * np.arange(1, pieces + 1) / pieces)
    return np.asarray(out)


def spot_single_scatter(camera_pos: ArrayLike, ray_dirs: ArrayLike, tmax: ArrayLike,
                        light_pos: ArrayLike, light_dir: ArrayLike, cone_angle: float,
                        power: ArrayLike, sigma_s: ArrayLike, sigma_a: ArrayLike,
                        phase: Phase = "isotropic",
                        medium_bounds: tuple[ArrayLike, ArrayLike] | None = None,
                        nodes: int = 16, grading: float = 2.0) -> np.ndarray:
    """Single-scattered radiance (N, 3) of a spot light along N camera rays.

    ``ray_dirs`` (N, 3) need not be unit; ``tmax`` (N,) may hold +inf; ``cone_angle`` is
    the half angle in radians, in (0, pi] (pi: an isotropic point light);
    ``medium_bounds`` is ``(min, max)`` of the medium box or None for an infinite medium.
    ``nodes`` (per panel) and ``grading`` (panel growth ratio) set the accuracy.
    """
    cam = np.asarray(camera_pos, float)
    dirs = np.atleast_2d(np.asarray(ray_dirs, float))
    dirs = dirs / np.linalg.norm(dirs, axis=1, keepdims=True)
    tmax = np.broadcast_to(np.asarray(tmax, float), dirs.shape[:1])
    lpos = np.asarray(light_pos, float)
    axis = np.asarray(light_dir, float)
    axis = axis / np.linalg.norm(axis)
    s_s = np.asarray(sigma_s, float)
    s_t = s_s + np.asarray(sigma_a, float)
    intensity = spot_intensity(power, cone_angle)
    cos_cone = -1.0 if cone_angle >= np.pi else float(np.cos(cone_angle))
    bounds = None if medium_bounds is None else (
        np.asarray(medium_bounds[0], float), np.asarray(medium_bounds[1], float))
    # the box test works on coordinates relative to the light, like everything else
    rel_bounds = None if bounds is None else (bounds[0] - lpos, bounds[1] - lpos)
    st_min, st_max = float(s_t.min()), float(s_t.max())
    h_max = 1.0 / st_max if st_max > 0.0 else np.inf
    gx, gw = _gauss_legendre(nodes)
    o = cam - lpos
    out = np.zeros((dirs.shape[0], 3))
    for i, a in enumerate(dirs):
        lo, hi = _box_interval(o, a, 0.0, float(tmax[i]), rel_bounds)
        if not hi > lo:
            continue
        t_peak = -float(o @ a)
        d0 = float(np.linalg.norm(o + t_peak * a))
        base = max(d0, 1e-12 * max(1.0, abs(t_peak)))
        ts, ws = [], []
        for t0, t1 in _cone_intervals(o, a, axis, cos_cone, lo, hi):
            for u0, u1 in ((t0, min(t1, t_peak)), (max(t0, t_peak), t1)):
                if not u1 > u0:
                    continue
                if u0 >= t_peak:
                    s_near, s_far, sign = u0 - t_peak, u1 - t_peak, 1.0
                else:
                    s_near, s_far, sign = t_peak - u1, t_peak - u0, -1.0
                if not np.isfinite(s_far):
                    s_far = s_near + base * _TAIL_SPAN
                    if st_min > 0.0:
                        s_far = min(s_far, s_near + _EXTINCTION_CUTOFF / st_min)
                edges = t_peak + sign * _panels_one_side(s_near, s_far, base, grading, h_max)
                e0, e1 = edges[:-1], edges[1:]
                half = 0.5 * (e1 - e0)
                ts.append((0.5 * (e0 + e1))[:, None] + half[:, None] * gx[None, :])
                ws.append(np.abs(half)[:, None] * gw[None, :])
        if not ts:
            continue
        t = np.concatenate([x.ravel() for x in ts])
        w = np.concatenate([x.ravel() for x in ws])
        p = o[None, :] + t[:, None] * a[None, :]
        d = np.linalg.norm(p, axis=1)
        cos_theta = -(p @ a) / d
        rho = phase_value(phase, cos_theta)
        atten = np.exp(-(t + d)[:, None] * s_t[None, :])
        f = (w * rho / (d * d))[:, None] * atten
        out[i] = s_s * intensity * f.sum(axis=0)
    return out


def laser_identity(sigma_s: ArrayLike, rho: float, power: ArrayLike, t_beam: ArrayLike,
                   t_eye: ArrayLike, sin_theta: float) -> np.ndarray:
    """Radiance of a collimated beam integrated across its footprint on parallel rays
    (over the offset along the common perpendicular): sigma_s rho Phi T_beam T_eye / sin."""
    return (np.asarray(sigma_s, float) * rho * np.asarray(power, float)
            * np.asarray(t_beam, float) * np.asarray(t_eye, float) / sin_theta)


# --- Mitsuba-style point and spot lights in a box medium ------------------------------
#
# ``light_single_scatter`` is the reference of tests/test_light_convergence.py and
# benchmarks/lights.py: the single-scattered radiance of a point light or a Mitsuba 3 spot
# (linear-in-angle falloff between beam_width and cutoff_angle), written here from the
# definitions again and sharing no code with beamsl.generation.  Unlike
# ``spot_single_scatter`` it follows the renderer's bounded medium exactly: camera rays
# attenuate only from where they enter the box, and light only over the part of the
# light-to-point segment inside it.

def light_profile(light: object) -> dict:
    """A light's parameters as plain numbers: ``kind`` ("point" / "spot"), ``position``
    (3,), ``intensity`` (3,) W/sr (on-axis for a spot) and, for a spot, ``axis`` (unit),
    ``alpha`` (cutoff) and ``beta`` (beam width), half angles in radians.

    ``light`` is a mapping or an object with the attributes ``position``, ``intensity``
    and, for a spot, ``direction``, ``cutoff_angle`` and ``beam_width`` (degrees, Mitsuba's
    names; beam_width None: 3/4 of the cutoff, Mitsuba's default).  Only these numbers are
    read, so a beamsl light object can be passed without its methods being used."""
    get = light.get if isinstance(light, dict) else (lambda k, d=None: getattr(light, k, d))
    out = {"position": np.asarray(get("position"), float).reshape(3),
           "intensity": np.broadcast_to(np.asarray(get("intensity", 1.0), float).reshape(-1),
                                        (3,)).copy()}
    direction = get("direction")
    kind = get("kind", get("type", "point" if direction is None else "spot"))
    out["kind"] = kind
    if kind == "spot":
        axis = np.asarray(direction, float).reshape(3)
        out["axis"] = axis / np.linalg.norm(axis)
        cutoff = float(get("cutoff_angle", 20.0))
        width = get("beam_width")
        width = 0.75 * cutoff if width is None else float(width)
        out["alpha"], out["beta"] = np.radians(cutoff), np.radians(width)
    elif kind != "point":
        raise ValueError(f"unknown light kind {kind!r}")
    return out


def spot_falloff(theta: np.ndarray, alpha: float, beta: float) -> np.ndarray:
    """Mitsuba 3's spot falloff at angle ``theta`` from the axis: 1 within ``beta``, then
    (alpha - theta) / (alpha - beta) down to 0 at the cutoff ``alpha``, 0 beyond."""
    th = np.asarray(theta, float)
    if alpha > beta:
        ramp = np.clip((alpha - th) / (alpha - beta), 0.0, 1.0)
    else:
        ramp = np.zeros_like(th)
    return np.where(th <= beta, 1.0, np.where(th < alpha, ramp, 0.0))


def _quadric_roots(o: np.ndarray, a: np.ndarray, axis: np.ndarray,
                   cos_g: float) -> list[float]:
    """Every t where ``o + t a`` makes the angle acos(+-cos_g) with ``axis`` (roots of
    (p.axis)^2 = cos_g^2 |p|^2), by the cancellation-free quadratic formula."""
    od, ad, oa = float(o @ axis), float(a @ axis), float(o @ a)
    c2 = cos_g * cos_g
    qa = ad * ad - c2          # |a| = 1
    qb = od * ad - c2 * oa     # half the linear coefficient
    qc = od * od - c2 * float(o @ o)
    if abs(qa) <= 1e-300:
        return [-qc / (2.0 * qb)] if qb != 0.0 else []
    disc = qb * qb - qa * qc
    if disc < 0.0:
        return []
    q = -(qb + np.copysign(np.sqrt(disc), qb))
    return [q / qa, qc / q] if q != 0.0 else [0.0]


def _slab_near_far(o: np.ndarray, d: np.ndarray, lo: np.ndarray, hi: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray]:
    """Entry and exit distances (n,) of rays o + s d (rows; d need not be unit) with the
    box [lo, hi] (entry > exit: a miss)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        ta = (lo - o) / d
        tb = (hi - o) / d
    inside = (o >= lo) & (o <= hi)
    flat = d == 0.0
    near = np.where(flat, np.where(inside, -np.inf, np.inf), np.minimum(ta, tb))
    far = np.where(flat, np.where(inside, np.inf, -np.inf), np.maximum(ta, tb))
    return near.max(axis=-1), far.min(axis=-1)



def light_single_scatter(eye: ArrayLike, dirs: ArrayLike, tmax: ArrayLike, light: object,
                         sigma_s: ArrayLike, sigma_a: ArrayLike, phase: Phase = "isotropic",
                         bounds: tuple[ArrayLike, ArrayLike] | None = None,
                         nodes: int = 16, grading: float = 2.0,
                         h_max: float | None = None) -> np.ndarray:
    """Single-scattered radiance (..., 3) of a point light or a Mitsuba spot along the
    camera rays ``dirs`` (..., 3; need not be unit) from ``eye``, each ending at ``tmax``
    (broadcast; +inf allowed):

        L = int sigma_s rho(cos) I(omega) / d^2 exp(-sigma_t d_in) exp(-sigma_t (t - t_in)) dt

    over the part of the ray inside the medium box ``bounds`` ((min, max); None: the
    medium fills space).  ``d`` is the light-to-point distance, ``d_in`` the part of that
    segment inside the box (= d for a light inside it), ``t_in`` where the ray enters the
    box (0 from inside), ``I(omega) = I0 f(theta)`` (``light_profile``; f = 1 for a point
    light) and ``cos`` the cosine between the light's propagation direction at the point
    and the direction to the eye (stdlib/phase.bsl's convention).

    Quadrature: each ray is cut where the integrand is not smooth or peaks: where it
    crosses the spot's cutoff and beam-width cones, the plane through the light normal to
    the axis, and the point closest to the light (the peak of 1/d^2); each piece gets
    ``nodes``-point Gauss-Legendre panels growing by ``grading`` away from that point and
    none wider than ``h_max`` (default: one mean free path, at most a tenth of the box
    diagonal).
    """
    lp = light_profile(light)
    eye = np.asarray(eye, float)
    d_all = np.asarray(dirs, float)
    shape = d_all.shape[:-1]
    rays = d_all.reshape(-1, 3)
    rays = rays / np.linalg.norm(rays, axis=1, keepdims=True)
    tmax = np.broadcast_to(np.asarray(tmax, float), shape).reshape(-1)
    s_s = np.broadcast_to(np.asarray(sigma_s, float), (3,))
    s_t = s_s + np.broadcast_to(np.asarray(sigma_a, float), (3,))
    lpos = lp["position"]
    spot = lp["kind"] == "spot"
    if bounds is None:
        lo_b = hi_b = None
    else:
        lo_b = np.asarray(bounds[0], float) - lpos  # everything relative to the light
        hi_b = np.asarray(bounds[1], float) - lpos
    st_max, st_min = float(s_t.max()), float(s_t.min())
    if h_max is None:
        h_max = 1.0 / st_max if st_max > 0.0 else np.inf
        if lo_b is not None:
            h_max = min(h_max, 0.1 * float(np.linalg.norm(hi_b - lo_b)))
    cones = []
    if spot:
        for ang in (lp["alpha"], lp["beta"]):
            if 0.0 < ang < np.pi:
                cones.append(float(np.cos(ang)))
    gx, gw = _gauss_legendre(nodes)
    o = eye - lpos
    out = np.zeros((len(rays), 3))
    for i, a in enumerate(rays):
        lo, hi = 0.0, float(tmax[i])
        if lo_b is not None:
            near, far = _slab_near_far(o, a, lo_b, hi_b)
            lo, hi = max(lo, float(near)), min(hi, float(far))
        t_in = lo
        if not hi > lo:
            continue
        t_peak = -float(o @ a)
        d0 = float(np.linalg.norm(o + t_peak * a))
        base = max(d0, 1e-12 * max(1.0, abs(t_peak)))
        cuts = [t_peak]
        if spot:
            ad = float(a @ lp["axis"])
            if ad != 0.0:
                cuts.append(-float(o @ lp["axis"]) / ad)
            for c in cones:
                cuts += _quadric_roots(o, a, lp["axis"], c)
        if not np.isfinite(hi):  # no box: the tail, to where it no longer counts
            far_end = max(lo, t_peak) + base * _TAIL_SPAN
            if st_min > 0.0:
                far_end = min(far_end, max(lo, t_peak) + _EXTINCTION_CUTOFF / st_min)
            hi = far_end
        edges = sorted({lo, hi, *[c for c in cuts if lo < c < hi]})
        ts, ws = [], []
        for u0, u1 in zip(edges[:-1], edges[1:]):
            if not u1 > u0:
                continue
            if spot:  # wholly outside the cutoff cone: nothing
                mid = o + 0.5 * (u0 + u1) * a
                if float(mid @ lp["axis"]) <= np.cos(lp["alpha"]) * float(np.linalg.norm(mid)):
                    continue
            if u0 >= t_peak:
                s = t_peak + _panels_one_side(u0 - t_peak, u1 - t_peak, base, grading, h_max)
            else:
                s = t_peak - _panels_one_side(t_peak - u1, t_peak - u0, base, grading, h_max)
            e0, e1 = s[:-1], s[1:]
            half = 0.5 * (e1 - e0)
            ts.append((0.5 * (e0 + e1))[:, None] + half[:, None] * gx[None, :])
            ws.append(np.abs(half)[:, None] * gw[None, :])
        if not ts:
            continue
        t = np.concatenate([x.ravel() for x in ts])
        w = np.concatenate([x.ravel() for x in ws])
        p = o[None, :] + t[:, None] * a[None, :]      # relative to the light
        d = np.linalg.norm(p, axis=1)
        cos_theta = -(p @ a) / d                       # propagation (p / d) . to-eye (-a)
        weight = w * phase_value(phase, cos_theta) / (d * d)
        if spot:
            theta = np.arccos(np.clip((p @ lp["axis"]) / d, -1.0, 1.0))
            weight = weight * spot_falloff(theta, lp["alpha"], lp["beta"])
        if lo_b is None:
            d_in = d
        else:  # the point is in the box (convex): the segment is inside from its entry on
            s_entry, _ = _slab_near_far(np.zeros((1, 3)), p, lo_b, hi_b)
            d_in = d * (1.0 - np.clip(s_entry, 0.0, 1.0))
        atten = np.exp(-(d_in + t - t_in)[:, None] * s_t[None, :])
        out[i] = s_s * lp["intensity"] * (weight[:, None] * atten).sum(axis=0)
    return out.reshape(*shape, 3)
