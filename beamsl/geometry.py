"""The float64 beam x ray sample of docs/geometry.md (the reference for runtime/beam_geometry.cl)."""
from __future__ import annotations

import numpy as np

SIN_EPS = 1e-12
COS_EPS = 1e-12

SAMPLE_FIELDS = ("u", "v", "z", "theta", "cos_theta", "sin_theta", "inv_sin_theta", "p", "hit")


def _parts(x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    return x[..., 0], x[..., 1], x[..., 2]


def beam_samples(a: np.ndarray, tmax: np.ndarray, w: np.ndarray, d: np.ndarray,
                 length: np.ndarray, radius: np.ndarray) -> dict[str, np.ndarray]:
    """The per-pair sample of docs/geometry.md, broadcasting over leading dimensions.

    ``a``: (...,3) unit ray directions from the camera at the origin; ``tmax``: (...) ray
    ends; ``w``: (...,3) segment start minus camera; ``d``: (...,3) unit segment
    directions; ``length``, ``radius``: (...). Returns float64 arrays ``u, v, z, theta,
    cos_theta, sin_theta, inv_sin_theta`` (...), ``p`` (...,3) camera-relative sample
    position, and bool ``hit`` (...). Every output is finite; where ``hit`` is False all
    outputs are zero. ``v`` excludes a curved segment's ``v0``.
    """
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
        has_k = sin_t > SIN_EPS
        inv_s = np.where(has_k, 1.0 / np.where(has_k, sin_t, 1.0), 0.0)
        # cross(w, d) . c / sin^2: the closest approach without dividing by cos.
        num = (wy * dz - wz * dy) * cx + (wz * dx - wx * dz) * cy + (wx * dy - wy * dx) * cz
        tstar = num * inv_s * inv_s
        h = radius * inv_s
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
        valid = (t1 > t0) & np.isfinite(t0) & np.isfinite(t1)
        kernel_inside = valid & (t0 == k0) & (t1 == k1)
        # both ends on the end planes: the chord is L / |cos| (t1 - t0 would cancel digits
        # for a beam much shorter than its distance from the eye)
        extent_only = valid & has_a & (t0 == a0) & (t1 == a1)
        t0 = np.where(valid, t0, 0.0)
        t1 = np.where(valid, t1, 0.0)
        tc = np.where(kernel_inside, tstar, 0.5 * (t0 + t1))
        chord = np.where(extent_only, length * np.abs(inv_c), t1 - t0)
        inv_sin = np.where(kernel_inside, inv_s, chord / (2.0 * radius))

        px, py, pz = tc * ax, tc * ay, tc * az
        s = tc * cos_ad - dw
        qx, qy, qz = px - wx - s * dx, py - wy - s * dy, pz - wz - s * dz
        u = np.sqrt(qx * qx + qy * qy + qz * qz)
        hit = valid & (u < radius) & np.isfinite(u) & np.isfinite(inv_sin)
        v = np.clip(s, 0.0, length)
        theta = np.arctan2(sin_t, -cos_ad)

    def out(x: np.ndarray) -> np.ndarray:
        return np.where(hit, np.broadcast_to(x, shape), 0.0)

    p = np.stack([out(px), out(py), out(pz)], axis=-1)
    return {
        "u": out(u), "v": out(v), "z": out(tc), "theta": out(theta),
        "cos_theta": out(-cos_ad), "sin_theta": out(sin_t), "inv_sin_theta": out(inv_sin),
        "p": p, "hit": np.broadcast_to(hit, shape).copy(),
    }
