"""The float64 beam x ray sample of docs/geometry.md (reference for runtime/beam_geometry.cl)."""
from __future__ import annotations

import math
from fractions import Fraction

import numpy as np

from ..base.diagnostics import BeamslError
from ..lang.shader_kinds import KERNEL_MODELS

SIN_EPS = 1e-12
COS_EPS = 1e-12
# below this, atan(y)/y is 1 - y^2/3 to float64 rounding
_ATANC_SERIES = 1e-4
_TINY = 1e-300

SAMPLE_FIELDS = ("u", "v", "z", "theta", "cos_theta", "sin_theta", "inv_sin_theta", "chord",
                 "p", "hit")


def _parts(x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    return x[..., 0], x[..., 1], x[..., 2]


# The moments of the tube density over a clipped chord need five functions of the
# half-angle h in [0, pi/2] whose closed forms cancel to O(h^3 .. h^7) for small h; each is
# evaluated as f(h) / h^n by its Taylor series in h^2, which converges to rounding on the
# whole range (docs/geometry.md). f = sum of coef * h^p * (sin or cos)(k h), and n:
CHORD_FUNCTIONS: dict[str, tuple[tuple[tuple[Fraction, int, str, int], ...], int]] = {
    # sin h - h cos h
    "a": (((Fraction(1), 0, "sin", 1), (Fraction(-1), 1, "cos", 1)), 3),
    # h - sin(2h) / 2
    "b": (((Fraction(1), 1, "cos", 0), (Fraction(-1, 2), 0, "sin", 2)), 3),
    # 2h + h cos(2h) - 3/2 sin(2h)
    "d": (((Fraction(2), 1, "cos", 0), (Fraction(1), 1, "cos", 2),
           (Fraction(-3, 2), 0, "sin", 2)), 5),
    # 3 (sin h - h cos h) - sin^3 h
    "f": (((Fraction(9, 4), 0, "sin", 1), (Fraction(-3), 1, "cos", 1),
           (Fraction(1, 4), 0, "sin", 3)), 5),
    # 3h/2 + h cos(2h) - 7/6 sin(2h) - 1/24 sin(4h)
    "q": (((Fraction(3, 2), 1, "cos", 0), (Fraction(1), 1, "cos", 2),
           (Fraction(-7, 6), 0, "sin", 2), (Fraction(-1, 24), 0, "sin", 4)), 7),
}
# terms that reach float64 rounding at h = pi/2
_SERIES_TERMS = {"a": 10, "b": 13, "d": 12, "f": 14, "q": 16}


def chord_series(name: str, terms: int) -> list[Fraction]:
    """The first ``terms`` Taylor coefficients, in powers of h^2, of CHORD_FUNCTIONS[name]
    divided by its power of h (exact rationals)."""
    parts, power = CHORD_FUNCTIONS[name]
    order = power + 2 * terms
    coef = [Fraction(0)] * order
    for c, p, trig, k in parts:
        for m in range(1 if trig == "sin" else 0, order - p, 2):
            coef[m + p] += c * (-1) ** (m // 2) * Fraction(k) ** m / math.factorial(m)
    if any(coef[:power]) or any(coef[power + 1::2]):
        raise ValueError(f"chord function '{name}' is not O(h^{power}) and odd/even")
    return coef[power::2]


_SERIES = {name: np.array([float(c) for c in chord_series(name, n)])
           for name, n in _SERIES_TERMS.items()}


def _series(name: str, h2: np.ndarray) -> np.ndarray:
    coef = _SERIES[name]
    out = np.full_like(h2, coef[-1])
    for c in coef[-2::-1]:
        out = out * h2 + c
    return out


def _chord_angle(x0: np.ndarray, x1: np.ndarray, dx: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray]:
    """(dphi / dx, c0 + c1 floored) for the interval [x0, x1] of width dx, phi = asin x."""
    c0 = np.sqrt(np.maximum((1.0 - x0) * (1.0 + x0), 0.0))
    c1 = np.sqrt(np.maximum((1.0 - x1) * (1.0 + x1), 0.0))
    csum = c0 + c1
    # the smallest c0 + c1 any interval of width dx inside [-1, 1] has: keeps the box
    # density's wall singularity integrable where rounding put both ends on the wall
    floor = np.sqrt(dx * (2.0 - np.minimum(dx, 2.0)))
    den = np.maximum(np.maximum(csum, floor), _TINY)
    ratio = 0.5 * csum + (x0 + x1) ** 2 / (2.0 * den)          # sin(dphi) / dx
    opc = np.maximum(1.0 + c0 * c1 + x0 * x1, 0.0)             # 1 + cos(dphi)
    sd = ratio * dx                                            # sin(dphi)
    acute = opc > sd                                           # dphi < pi / 2
    z = np.minimum(sd, opc) / np.maximum(np.maximum(sd, opc), _TINY)
    at = np.arctan(z)
    atanc = np.where(z < _ATANC_SERIES, 1.0 - z * z / 3.0, at / np.where(z > 0.0, z, 1.0))
    slope = np.where(acute, 2.0 * ratio / np.where(acute, opc, 1.0) * atanc,
                     (np.pi - 2.0 * at) / np.maximum(dx, _TINY))
    return slope, den


def tube_chord_moments(x0: np.ndarray, x1: np.ndarray, dx: np.ndarray, box: bool
                       ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The tube density across the chord over [x0, x1]: (mean, offset, half).

    ``x = (t - t*) sin_t / a`` runs over [-1, 1] along the full tube chord, where the density
    is ``g(x) = 1 / sqrt(1 - x^2)`` (box) or ``2 sqrt(1 - x^2)`` (Epanechnikov), each
    normalised so that its mean over the full chord is ``pi / 2``. ``mean`` is its mean over
    [x0, x1]; ``offset`` the distance of its centroid from the interval's middle and
    ``half`` sqrt(3) times its standard deviation, both in units of ``dx`` (0 and 1/2 for a
    constant density, so ``half * dx`` is the half-length of the uniform interval with the
    same variance). ``dx = x1 - x0 >= 0`` is passed separately, computed from the
    interval's length: x0 and x1 themselves may carry absolute errors far larger than dx
    (t* is far away for near-parallel pairs), so nothing here subtracts them. With
    ``phi = asin(x)``, ``h = (phi1 - phi0) / 2`` comes from ``sin(dphi) / dx`` and
    ``1 + cos(dphi)`` (cancellation-free) as ``dphi = 2 atan2(sin dphi, 1 + cos dphi)``,
    and ``tan(phi_m) = (x0 + x1) / (c0 + c1)`` at the interval's middle angle; the moments
    about the middle are then closed forms in h and tan(phi_m) (docs/geometry.md).
    """
    slope, den = _chord_angle(x0, x1, dx)
    h = 0.5 * slope * dx
    sh, ch = np.sin(h), np.maximum(np.cos(h), 0.0)
    sinc = np.where(h > 0.0, sh / np.where(h > 0.0, h, 1.0), 1.0)
    h2 = h * h
    # tau = h tan(phi_m), |tau| <= h cot(h): the interval lies inside [-pi/2, pi/2]
    lim = ch / sinc
    tan_m = (x0 + x1) / den
    tau = np.clip(tan_m * h, -lim, lim)
    d = _series("d", h2)
    if box:
        offset = tau * _series("a", h2) / (2.0 * sinc)
        spread = (h2 + 3.0 * tau * tau) * d / (2.0 * sinc * sinc)
        mean = slope
    else:
        big = h2 + tau * tau                                   # h^2 / cos^2(phi_m)
        m0 = big * _series("b", h2) + 2.0 * sinc * ch          # M0 / (2 h cos^2(phi_m))
        offset = tau * (big * _series("f", h2) - 2.0 * sinc ** 3) / (6.0 * sinc * m0)
        spread = big * (1.5 * big * _series("q", h2) - d) / (sinc * sinc * m0)
        tan_c = np.minimum(np.abs(tan_m), 1e150)
        cos2 = np.maximum(1.0 / (1.0 + tan_c * tan_c), sh * sh)      # cos^2(phi_m)
        mean = slope * (h2 * _series("b", h2) + 2.0 * cos2 * sinc * ch)
    # 12 variance / dx^2 = 1 + (12 <y^2> / dx^2 - 1) - 12 offset^2, y from the middle
    half = 0.5 * np.sqrt(np.maximum(1.0 + spread - 12.0 * offset * offset, 0.0))
    return mean, offset, half


def kernel_code(kernel: str) -> int:
    """The KERNEL_MODELS code of ``kernel`` ("box" or "epanechnikov")."""
    if kernel not in KERNEL_MODELS:
        raise BeamslError(f"unknown beam kernel '{kernel}' (choose from "
                          f"{', '.join(sorted(KERNEL_MODELS))})")
    return KERNEL_MODELS[kernel]


def _axis_approach(a: np.ndarray, w: np.ndarray, d: np.ndarray) -> tuple[np.ndarray, ...]:
    """Where rays ``a`` pass the beam axes (start ``w``, direction ``d``) closest:
    (cos a.d, sin, whether sin is above SIN_EPS, 1/sin (0 where not), the ray parameter
    t* of the closest approach, the distance u* there)."""
    ax, ay, az = _parts(a)
    wx, wy, wz = _parts(w)
    dx, dy, dz = _parts(d)
    cos_ad = ax * dx + ay * dy + az * dz
    # cross(a, d) == cross(a - s d, d); a - s d is small and exact for (anti)parallel pairs.
    sgn = np.where(cos_ad < 0.0, -1.0, 1.0)
    ex, ey, ez = ax - sgn * dx, ay - sgn * dy, az - sgn * dz
    cx, cy, cz = ey * dz - ez * dy, ez * dx - ex * dz, ex * dy - ey * dx
    sin2 = cx * cx + cy * cy + cz * cz
    sin_t = np.sqrt(sin2)
    has_k = sin2 > SIN_EPS * SIN_EPS
    inv_s = np.where(has_k, 1.0 / np.where(has_k, sin_t, 1.0), 0.0)
    # m = cross(w, d), the beam line's moment about the eye: |m| is the distance of the
    # line from the eye, and the closest approach is t* = m.c / sin^2 (no division by
    # cos) at distance |a.m| / sin = |e.m| / sin (e.m has no cancellation when a ~ d)
    mx, my, mz = wy * dz - wz * dy, wz * dx - wx * dz, wx * dy - wy * dx
    tstar = np.where(has_k, (mx * cx + my * cy + mz * cz) * inv_s * inv_s, 0.0)
    u = np.where(has_k, np.abs(ex * mx + ey * my + ez * mz) * inv_s,
                 np.sqrt(mx * mx + my * my + mz * mz))
    return cos_ad, sin_t, has_k, inv_s, tstar, u


def _tube_interval(u: np.ndarray, radius: np.ndarray, tstar: np.ndarray, inv_s: np.ndarray,
                   has_k: np.ndarray) -> tuple[np.ndarray, ...]:
    """The ray interval [k0, k1] inside the infinite tube of ``radius``: (whether the ray
    enters it, the half-chord sqrt(r^2 - u*^2) across the tube, k0, k1)."""
    q = u / radius
    a_n2 = (1.0 - q) * (1.0 + q)
    in_tube = a_n2 > 0.0
    a_r = radius * np.sqrt(np.maximum(a_n2, 0.0))
    h = a_r * inv_s
    k0 = np.where(has_k, tstar - h, -np.inf)
    k1 = np.where(has_k, tstar + h, np.inf)
    return in_tube, a_r, k0, k1


def _end_planes(w: np.ndarray, d: np.ndarray, cos_ad: np.ndarray, length: np.ndarray
                ) -> tuple[np.ndarray, ...]:
    """The ray interval [a0, a1] between the segments' end planes: (d.w, whether the ray
    crosses them (|cos| above COS_EPS), 1/cos (1 where not), a0, a1)."""
    wx, wy, wz = _parts(w)
    dx, dy, dz = _parts(d)
    dw = dx * wx + dy * wy + dz * wz
    has_a = np.abs(cos_ad) > COS_EPS
    inv_c = 1.0 / np.where(has_a, cos_ad, 1.0)
    ta = dw * inv_c
    tb = (length + dw) * inv_c
    # a zero-length segment has no extent, even for a ray lying in its end plane
    inside = (-dw >= 0.0) & (-dw <= length) & (length > 0.0)
    a0 = np.where(has_a, np.minimum(ta, tb), np.where(inside, -np.inf, np.inf))
    a1 = np.where(has_a, np.maximum(ta, tb), np.where(inside, np.inf, -np.inf))
    return dw, has_a, inv_c, a0, a1


def beam_samples(a: np.ndarray, tmax: np.ndarray, w: np.ndarray, d: np.ndarray,
                 length: np.ndarray, radius: np.ndarray,
                 kernel: str = "epanechnikov") -> dict[str, np.ndarray]:
    """The per-pair sample of docs/geometry.md, broadcasting over leading dimensions.

    ``a``: (...,3) unit ray directions from the camera at the origin; ``tmax``: (...) ray
    ends; ``w``: (...,3) segment start minus camera; ``d``: (...,3) unit segment
    directions; ``length``, ``radius``: (...); ``kernel``: the 1D beam kernel whose tube
    ``inv_sin_theta`` integrates ("epanechnikov" or "box"). Returns float64 arrays ``u, v,
    z, theta, cos_theta, sin_theta, inv_sin_theta, chord`` (...), ``p`` (...,3)
    camera-relative sample position, and bool ``hit`` (...). Every output is finite; where
    ``hit`` is False all outputs are zero. ``v`` excludes a curved segment's ``v0``.
    """
    box = kernel_code(kernel) == KERNEL_MODELS["box"]
    a = np.asarray(a, dtype=np.float64)
    w = np.asarray(w, dtype=np.float64)
    d = np.asarray(d, dtype=np.float64)
    tmax = np.asarray(tmax, dtype=np.float64)
    length = np.asarray(length, dtype=np.float64)
    radius = np.asarray(radius, dtype=np.float64)
    shape = np.broadcast_shapes(a.shape[:-1], w.shape[:-1], d.shape[:-1], tmax.shape,
                                length.shape, radius.shape)
    ax, ay, az = _parts(a)
    with np.errstate(all="ignore"):
        cos_ad, sin_t, has_k, inv_s, tstar, u = _axis_approach(a, w, d)
        in_tube, a_r, k0, k1 = _tube_interval(u, radius, tstar, inv_s, has_k)
        dw, has_a, inv_c, a0, a1 = _end_planes(w, d, cos_ad, length)

        t0 = np.maximum(np.maximum(k0, a0), 0.0)
        t1 = np.minimum(np.minimum(k1, a1), tmax)
        valid = (t1 > t0) & np.isfinite(t0) & np.isfinite(t1) & in_tube
        unclipped = valid & (t0 == k0) & (t1 == k1)
        # both ends on the end planes: the interval is L / |cos| (t1 - t0 would cancel
        # digits for a beam much shorter than its distance from the eye)
        extent_only = valid & has_a & (t0 == a0) & (t1 == a1)
        t0 = np.where(valid, t0, 0.0)
        t1 = np.where(valid, t1, 0.0)
        span = np.where(extent_only, length * np.abs(inv_c), t1 - t0)

        inv_a = 1.0 / np.where(valid, a_r, 1.0)
        xs = np.where(has_k, sin_t * inv_a, 0.0)
        # an end on the tube wall is x = -+1 exactly: sqrt(1 - x^2) would turn its rounding
        # error e into sqrt(2 e) there
        x0 = np.where(t0 == k0, -1.0, np.clip((t0 - tstar) * xs, -1.0, 1.0))
        x1 = np.where(t1 == k1, 1.0, np.clip((t1 - tstar) * xs, -1.0, 1.0))
        mean, offset, half = tube_chord_moments(x0, x1, span * xs, box)
        inv_sin = np.where(unclipped, inv_s, span * inv_a * mean / np.pi)
        # clipped: the density's centroid and sqrt(3 variance) along the chord
        tc = np.where(unclipped, tstar, 0.5 * (t0 + t1) + offset * span)
        chord = np.where(unclipped, 0.0, half * span)

        px, py, pz = tc * ax, tc * ay, tc * az
        s = tc * cos_ad - dw
        hit = valid & np.isfinite(u) & np.isfinite(inv_sin)
        v = np.clip(s, 0.0, length)
        theta = np.arctan2(sin_t, -cos_ad)

    def out(x: np.ndarray) -> np.ndarray:
        return np.where(hit, np.broadcast_to(x, shape), 0.0)

    p = np.stack([out(px), out(py), out(pz)], axis=-1)
    return {
        "u": out(u), "v": out(v), "z": out(tc), "theta": out(theta),
        "cos_theta": out(-cos_ad), "sin_theta": out(sin_t), "inv_sin_theta": out(inv_sin),
        "chord": out(chord), "p": p, "hit": np.broadcast_to(hit, shape).copy(),
    }
