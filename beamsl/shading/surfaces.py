"""Surfaces lit by the scene's lights (paper Section 8's surfaces, the physically-based
part): the occluders a camera ray sees, shaded as Lambertian with their albedo by every
light, with shadow rays through Embree and the medium's transmittance on the way from the
light and on the way to the eye (docs/surfaces.md).

    L(pixel) = T(eye, x) * albedo / pi * sum over lights of  E(x, w) max(0, n . w) V(x, y) T(x, y)

``E`` is what ``Light.illuminate`` sends (exact for point, spot and directional lights;
area lights are sampled, ``samples`` stratified points a pixel), ``V`` whether the way to
the light is clear, ``T`` the medium's transmittance (``Medium.transmittance``, inside its
box only). In-scattered light along the camera ray is the beams' part of the image; a
pixel's surface term adds to it.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from ..base.diagnostics import BeamslError
from ..generation.lights import Light
from ..generation.occluders import Occluders
from ..generation.sampling import unit_samples
from ..renderer.camera import Camera
from ..renderer.medium import Medium

DELTA_LIGHTS = ("PointLight", "SpotLight", "DirectionalLight")
MAX_SAMPLES = 4096


@dataclass
class SurfaceImage:
    """The surface term (H, W, 3) float64, which pixels see a surface, and its depth
    along each camera ray (inf where none)."""

    radiance: np.ndarray
    hit: np.ndarray
    t: np.ndarray


def shade_surfaces(camera: Camera, occluders: Occluders | None, lights: Sequence[Light],
                   medium: Medium, *, samples: int = 16, seed: int = 0) -> SurfaceImage:
    """The radiance the surfaces seen by ``camera`` send it, through ``medium``."""
    if isinstance(samples, bool) or not isinstance(samples, int) or \
            not 1 <= samples <= MAX_SAMPLES:
        raise BeamslError(f"'samples' must be an integer in 1..{MAX_SAMPLES}, got "
                          f"{samples!r}", "surfaces")
    h, w = camera.height, camera.width
    dirs = camera.ray_directions().reshape(-1, 3)
    tmax = camera.ray_tmax().reshape(-1)
    out = np.zeros((h * w, 3))
    t_hit = np.full(h * w, np.inf)
    if occluders is None or not len(occluders):
        return SurfaceImage(out.reshape(h, w, 3), np.zeros((h, w), bool), t_hit.reshape(h, w))
    eye = np.asarray(camera.position, dtype=np.float64)
    origin = np.broadcast_to(eye, dirs.shape)
    hits = occluders.intersect(origin, dirs, tmax)
    seen = np.flatnonzero(hits.surface >= 0)
    t_hit[seen] = hits.t[seen]
    if len(seen) and lights:
        d = dirs[seen]
        x = eye + hits.t[seen, None] * d
        n = hits.normal[seen]
        n = np.where((np.einsum("ij,ij->i", n, d) > 0.0)[:, None], -n, n)  # face the eye
        direct = np.zeros((len(seen), 3))
        for k, light in enumerate(lights):
            count = 1 if type(light).__name__ in DELTA_LIGHTS else samples
            # each pixel's points: one stratified (Sobol') set, shifted by a random offset a
            # pixel (Cranley-Patterson), so neighbouring pixels' errors do not line up
            points = unit_samples(count, 2, seed + 7919 * k)
            shift = unit_samples(len(seen), 2, seed + 7919 * k + 1, "random")
            for s in range(count):
                w_l, dist, e = light.illuminate(x, (points[s] + shift) % 1.0)
                cos = np.einsum("ij,ij->i", n, w_l)
                live = np.flatnonzero((cos > 0.0) & (e.max(axis=1) > 0.0))
                if not len(live):
                    continue
                shadow = occluders.intersect(x[live], w_l[live], dist[live])
                lit = live[shadow.surface < 0]
                trans = medium.transmittance(x[lit], w_l[lit], dist[lit])
                direct[lit] += e[lit] * cos[lit, None] * trans / count
        eye_t = medium.transmittance(origin[seen], d, hits.t[seen])
        out[seen] = eye_t * hits.albedo[seen] / math.pi * direct
    hit = np.zeros(h * w, bool)
    hit[seen] = True
    return SurfaceImage(out.reshape(h, w, 3), hit.reshape(h, w), t_hit.reshape(h, w))


__all__ = ["SurfaceImage", "shade_surfaces"]
