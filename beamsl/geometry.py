"""The float64 beam x ray sample of docs/geometry.md (the reference for runtime/beam_geometry.cl)."""
from __future__ import annotations

import numpy as np

from .diagnostics import BeamslError
from .shader_kinds import KERNEL_MODELS

SIN_EPS = 1e-12
COS_EPS = 1e-12
# below this, atan(y)/y is 1 - y^2/3 to float64 rounding
_ATANC_SERIES = 1e-4
_TINY = 1e-300

SAMPLE_FIELDS = ("u", "v", "z", "theta", "cos_theta", "sin_theta", "inv_sin_theta", "chord",
                 "p", "hit")


def _parts(x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    return x[..., 0], x[..., 1], x[..., 2]


def tube_chord_mean(x0: np.ndarray, x1: np.ndarray, dx: np.ndarray, box: bool) -> np.ndarray:
    """Mean over [x0, x1] of the tube density across the chord, in chord units.

    ``x = (t - t*) sin_t / a`` runs over [-1, 1] along the full tube chord, where the density
    is ``g(x) = 1 / sqrt(1 - x^2)`` (box) or ``2 sqrt(1 - x^2)`` (Epanechnikov), each
    normalised so that its mean over the full chord is ``pi / 2``. ``dx = x1 - x0 >= 0`` is
    passed separately, computed from the interval's length: x0 and x1 themselves may carry
    absolute errors far larger than dx (t* is far away for near-parallel pairs), so nothing
    here subtracts them. With ``phi = asin(x)`` and ``dphi = phi1 - phi0``,
    ``sin(dphi) / dx`` and ``1 + cos(dphi)`` have cancellation-free forms, and
    ``dphi = 2 atan2(sin dphi, 1 + cos dphi)`` takes one arctangent of a ratio in [0, 1];
    the Epanechnikov term ``x sqrt(1 - x^2)`` is ``sin(2 phi) / 2``, whose difference is
    ``cos(phi1 + phi0) sin(dphi)``.
    """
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
    dphi = np.where(acute, 2.0 * ratio / np.where(acute, opc, 1.0) * atanc,
                    (np.pi - 2.0 * at) / np.maximum(dx, _TINY))
    if box:
        return dphi
    return (c0 * c1 - x0 * x1) * ratio + dphi


def kernel_code(kernel: str) -> int:
    """The KERNEL_MODELS code of ``kernel`` ("box" or "epanechnikov")."""
    if kernel not in KERNEL_MODELS:
        raise BeamslError(f"unknown beam kernel '{kernel}' (choose from "
                          f"{', '.join(sorted(KERNEL_MODELS))})")
    return KERNEL_MODELS[kernel]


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
    wx, wy, wz = _parts(w)
    dx, dy, dz = _parts(d)
    with np.errstate(all="ignore"):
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
        q = u / radius
        a_n2 = (1.0 - q) * (1.0 + q)
        in_tube = a_n2 > 0.0
        a_r = radius * np.sqrt(np.maximum(a_n2, 0.0))    # sqrt(r^2 - u*^2)
        h = a_r * inv_s
        k0 = np.where(has_k, tstar - h, -np.inf)
        k1 = np.where(has_k, tstar + h, np.inf)

        dw = dx * wx + dy * wy + dz * wz
        has_a = np.abs(cos_ad) > COS_EPS
        inv_c = 1.0 / np.where(has_a, cos_ad, 1.0)
        ta = dw * inv_c
        tb = (length + dw) * inv_c
        # a zero-length segment has no extent, even for a ray lying in its end plane
        inside = (-dw >= 0.0) & (-dw <= length) & (length > 0.0)
        a0 = np.where(has_a, np.minimum(ta, tb), np.where(inside, -np.inf, np.inf))
        a1 = np.where(has_a, np.maximum(ta, tb), np.where(inside, np.inf, -np.inf))

        t0 = np.maximum(np.maximum(k0, a0), 0.0)
        t1 = np.minimum(np.minimum(k1, a1), tmax)
        valid = (t1 > t0) & np.isfinite(t0) & np.isfinite(t1) & in_tube
        unclipped = valid & (t0 == k0) & (t1 == k1)
        # both ends on the end planes: the interval is L / |cos| (t1 - t0 would cancel
        # digits for a beam much shorter than its distance from the eye)
        extent_only = valid & has_a & (t0 == a0) & (t1 == a1)
        t0 = np.where(valid, t0, 0.0)
        t1 = np.where(valid, t1, 0.0)
        tc = np.where(unclipped, tstar, 0.5 * (t0 + t1))
        span = np.where(extent_only, length * np.abs(inv_c), t1 - t0)

        inv_a = 1.0 / np.where(valid, a_r, 1.0)
        xs = np.where(has_k, sin_t * inv_a, 0.0)
        # an end on the tube wall is x = -+1 exactly: sqrt(1 - x^2) would turn its rounding
        # error e into sqrt(2 e) there
        x0 = np.where(t0 == k0, -1.0, np.clip((t0 - tstar) * xs, -1.0, 1.0))
        x1 = np.where(t1 == k1, 1.0, np.clip((t1 - tstar) * xs, -1.0, 1.0))
        mean = tube_chord_mean(x0, x1, span * xs, box)
        inv_sin = np.where(unclipped, inv_s, span * inv_a * mean / np.pi)
        chord = np.where(unclipped, 0.0, 0.5 * span)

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
