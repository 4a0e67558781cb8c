"""Photon beams shot from light sources (the generator of a spot light's beams).

Directions are a spherical Fibonacci point set over the cone (stratified in cos(theta),
golden-ratio spaced in phi, so low discrepancy in solid angle), randomised by a
Cranley-Patterson rotation drawn from the seed: every seed gives an unbiased,
deterministic set.
"""
from __future__ import annotations

import math
from typing import Sequence

import numpy as np

from ..base.diagnostics import BeamslError
from ..base.values import check_bounds, is_real, positive, shown, vec3
from ..renderer.beams import Beams
from ..renderer.budget import BYTES_PER_BEAM, check_allocation
from ..renderer.camera import Camera
from ..renderer.radius import auto_radius

# SmallUPBP caps a beam where its transmittance falls to 1e-9.
MIN_TRANSMITTANCE = 1e-9
_GOLDEN_FRACTION = (math.sqrt(5.0) - 1.0) / 2.0
MAX_COUNT = 2 ** 31 - 1  # beam ids and indices are int32 on the device


def orthonormal_frame(axis: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors completing unit ``axis`` to a right-handed frame (Duff et al. 2017)."""
    x, y, z = axis
    sign = math.copysign(1.0, z)
    a = -1.0 / (sign + z)
    b = x * y * a
    return (np.array([1.0 + sign * x * x * a, sign * b, -sign * x]),
            np.array([b, sign + y * y * a, -y]))


def cone_directions(axis: np.ndarray, cone_angle: float, count: int,
                    seed: int = 0) -> np.ndarray:
    """``count`` unit directions (count, 3) uniform in solid angle within the cone."""
    rng = np.random.default_rng(seed)
    shift = rng.random(2)
    i = np.arange(count, dtype=float)
    x = (i + shift[0]) / count
    y = np.mod(i * _GOLDEN_FRACTION + shift[1], 1.0)
    cos_t = 1.0 - x * (1.0 - math.cos(cone_angle))
    sin_t = np.sqrt(np.maximum(0.0, 1.0 - cos_t * cos_t))
    phi = 2.0 * math.pi * y
    b1, b2 = orthonormal_frame(axis)
    d = ((sin_t * np.cos(phi))[:, None] * b1 + (sin_t * np.sin(phi))[:, None] * b2
         + cos_t[:, None] * axis)
    return d / np.linalg.norm(d, axis=1, keepdims=True)


def box_exit_distance(origin: np.ndarray, directions: np.ndarray, bmin: np.ndarray,
                      bmax: np.ndarray) -> np.ndarray:
    """Distance (M,) from ``origin`` (inside the box) along each direction to the box wall."""
    with np.errstate(divide="ignore", invalid="ignore"):
        far = np.where(directions > 0.0, bmax, bmin)
        t = np.where(directions != 0.0, (far - origin) / directions, np.inf)
    return np.maximum(t.min(axis=1), 0.0)


def spot_light_beams(position: Sequence[float], direction: Sequence[float],
                     cone_angle: float, power: Sequence[float], count: int,
                     radius: float | None,
                     sigma_t: Sequence[float] | None = None,
                     bounds: tuple[Sequence[float], Sequence[float]] | None = None,
                     max_length: float | None = None, seed: int = 0,
                     where: str = "spot_light_beams", camera: Camera | None = None) -> Beams:
    """Beams of a spot light: ``count`` beams from ``position``, directions uniform in
    solid angle within ``cone_angle`` (half angle, radians) of ``direction``, each
    carrying ``power / count``.

    A beam ends at the medium box when ``bounds`` (min, max) is given, else at
    ``max_length`` (the nearer of the two when both are given), else where
    ``exp(-min(sigma_t) L)`` falls to 1e-9.  ``beam_id`` is ``arange(count)``.
    Deterministic for a given ``seed``.  ``radius`` None: the automatic radius for
    ``camera`` (beamsl.renderer.radius, docs/accuracy.md).  Bad input raises BeamslError
    naming the field (``where`` says which light or file it came from).
    """
    pos = vec3(position, "position", where)
    axis = vec3(direction, "direction", where)
    norm = float(np.linalg.norm(axis))
    if norm == 0.0:
        raise BeamslError("'direction' must not be the zero vector", where)
    axis = axis / norm
    try:
        if not is_real(cone_angle):
            raise TypeError
        angle = float(cone_angle)
    except (TypeError, ValueError, OverflowError):
        raise BeamslError(f"'cone_angle' must be a number, got {shown(cone_angle)}",
                          where) from None
    if not (0.0 < angle < math.pi):
        raise BeamslError(f"'cone_angle' must be in (0, pi) radians, got {angle}", where)
    pw = vec3(power, "power", where)
    if float(pw.min()) < 0.0:
        raise BeamslError(f"'power' {pw.tolist()} has a negative channel", where)
    if isinstance(count, (bool, np.bool_)) or not isinstance(count, (int, np.integer)) \
            or not 1 <= count <= MAX_COUNT:
        raise BeamslError(f"'count' must be an integer in 1..{MAX_COUNT}, got {shown(count)}",
                          where)
    count = int(count)
    if radius is None and camera is None:
        raise BeamslError("'radius' is automatic (None) only for a 'camera': give one of "
                          "them", where)
    r = 1.0 if radius is None else positive(radius, "radius", where)
    if not isinstance(seed, (int, np.integer)) or isinstance(seed, (bool, np.bool_)) \
            or seed < 0:
        raise BeamslError(f"'seed' must be an integer >= 0, got {shown(seed)}", where)
    check_allocation(count * BYTES_PER_BEAM, f"'count': generating and rendering {count} beams", where)

    st = None if sigma_t is None else vec3(sigma_t, "sigma_t", where)
    if st is not None and float(st.min()) < 0.0:
        raise BeamslError(f"'sigma_t' {st.tolist()} has a negative channel", where)
    lengths: np.ndarray | None = None
    dirs = cone_directions(axis, angle, count, int(seed))
    if bounds is not None:
        lo, hi = check_bounds(bounds, where)
        for k in range(3):
            if not lo[k] <= pos[k] <= hi[k]:
                raise BeamslError(f"'position[{k}]' must lie within 'bounds' [{lo[k]}, "
                                  f"{hi[k]}], got {pos[k]}", where)
        lengths = box_exit_distance(pos, dirs, lo, hi)
    if max_length is not None:
        cap = positive(max_length, "max_length", where)
        lengths = np.full(count, cap) if lengths is None else np.minimum(lengths, cap)
    if lengths is None:
        if st is None:
            raise BeamslError("beam length is undefined: give bounds, max_length or sigma_t",
                              where)
        if float(st.min()) == 0.0:
            raise BeamslError(f"'sigma_t' {st.tolist()} has a zero channel, so beams never fade:"
                              " give bounds or max_length", where)
        lengths = np.full(count, -math.log(MIN_TRANSMITTANCE) / float(st.min()))

    beams = Beams(start=np.broadcast_to(pos, (count, 3)).copy(), direction=dirs,
                  length=lengths, radius=np.full(count, r),
                  power=np.broadcast_to(pw / count, (count, 3)).copy(),
                  beam_id=np.arange(count))
    return beams if radius is not None or camera is None else auto_radius(beams, camera)
