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
from dataclasses import dataclass, field
from typing import Any, Mapping, Sequence

import numpy as np

from ..base.diagnostics import BeamslError
from ..base.inputs import UNCONFINED, FileAccess
from ..generation.lights import Light
from ..generation.occluders import Occluders
from ..generation.photons import SurfacePhotons
from ..generation.sampling import unit_samples
from ..renderer.beams import Beams
from ..renderer.camera import Camera
from ..renderer.medium import Medium

DELTA_LIGHTS = ("PointLight", "SpotLight", "DirectionalLight")
MAX_SAMPLES = 4096


@dataclass
class SurfaceImage:
    """The surface terms (H, W, 3) float64: ``direct`` from the lights, ``indirect`` from
    the beams (zero unless asked for); which pixels see a surface, and its distance along
    each camera ray (inf where none)."""

    direct: np.ndarray
    indirect: np.ndarray
    hit: np.ndarray
    t: np.ndarray

    @property
    def radiance(self) -> np.ndarray:
        return self.direct + self.indirect


@dataclass
class BeamLight:
    """How beams light surfaces (docs/pbgi.md): sample spacing along the beams, the
    cluster tree's opening angle, shadow rays to the clusters, a gain, and the beamlight
    shader (a compiled ``Shader``; None: physically based) with its parameters that says
    what each beam sample sends."""

    spacing: float = 0.05
    theta: float = 0.3
    shadows: bool = True
    gain: float = 1.0
    shader: Any = None
    params: dict[str, Any] = field(default_factory=dict)


def shade_surfaces(camera: Camera, occluders: Occluders | None, lights: Sequence[Light],
                   medium: Medium, *, samples: int = 16, seed: int = 0,
                   beams: Beams | None = None, beam_light: BeamLight | None = None,
                   time: float = 0.0, frame: float = 0.0,
                   textures: Mapping[str, Any] | None = None,
                   access: FileAccess = UNCONFINED, base_dir: str | None = None,
                   photons: SurfacePhotons | None = None, photon_map: Any = None
                   ) -> SurfaceImage:
    """The radiance the surfaces seen by ``camera`` send it, through ``medium``: lit by
    ``lights``, with ``beam_light`` by ``beams`` too (its shader at ``time`` and
    ``frame``, with the scene's ``textures`` read under ``access`` from ``base_dir``), and
    with ``photon_map`` (a photon_map.PhotonMap) by the surface ``photons``."""
    if isinstance(samples, bool) or not isinstance(samples, int) or \
            not 1 <= samples <= MAX_SAMPLES:
        raise BeamslError(f"'samples' must be an integer in 1..{MAX_SAMPLES}, got "
                          f"{samples!r}", "surfaces")
    h, w = camera.height, camera.width
    dirs = camera.ray_directions().reshape(-1, 3)
    tmax = camera.ray_tmax().reshape(-1)
    direct = np.zeros((h * w, 3))
    indirect = np.zeros((h * w, 3))
    t_hit = np.full(h * w, np.inf)
    hit = np.zeros(h * w, bool)
    if occluders is None or not len(occluders):
        return SurfaceImage(direct.reshape(h, w, 3), indirect.reshape(h, w, 3),
                            hit.reshape(h, w), t_hit.reshape(h, w))
    eye = np.asarray(camera.position, dtype=np.float64)
    origin = np.broadcast_to(eye, dirs.shape)
    hits = occluders.intersect(origin, dirs, tmax)
    seen = np.flatnonzero(hits.surface >= 0)
    t_hit[seen] = hits.t[seen]
    hit[seen] = True
    if len(seen):
        d = dirs[seen]
        x = eye + hits.t[seen, None] * d
        n = hits.normal[seen]
        n = np.where((np.einsum("ij,ij->i", n, d) > 0.0)[:, None], -n, n)  # face the eye
        # what leaves the surface towards the eye, per unit irradiance
        to_eye = medium.transmittance(origin[seen], d, hits.t[seen]) * hits.albedo[seen] \
            / math.pi
        if lights:
            pixels = camera.pixel_ids().reshape(-1)[seen]
            direct[seen] = to_eye * _irradiance(x, n, lights, medium, occluders, samples, seed,
                                                pixels)
        if beam_light is not None and beams is not None and len(beams):
            from .pbgi import beam_samples, indirect_irradiance
            points = beam_samples(beams, medium, beam_light.spacing, seed=seed,
                                  shader=beam_light.shader, params=beam_light.params,
                                  textures=textures, time=time, frame=frame,
                                  access=access, base_dir=base_dir)
            e = indirect_irradiance(x, n, points, medium, theta=beam_light.theta,
                                    occluders=occluders, shadow=beam_light.shadows)
            indirect[seen] = to_eye * beam_light.gain * e
        if photon_map is not None and photons is not None and len(photons):
            from .photon_map import photon_irradiance
            indirect[seen] += to_eye * photon_irradiance(x, n, photons, photon_map)
    return SurfaceImage(direct.reshape(h, w, 3), indirect.reshape(h, w, 3),
                        hit.reshape(h, w), t_hit.reshape(h, w))


def _pixel_shifts(pixels: np.ndarray, seed: int) -> np.ndarray:
    """(m, 2) uniform numbers in [0, 1) for frame pixels ``pixels`` (ids, Camera.pixel_ids):
    SplitMix64 of the id, so a pixel's are the same whichever pixels are shaded with it (an
    image tile's, the whole frame's)."""
    key = np.uint64((int(seed) * 0xD1B54A32D192ED03 + 1) % 2 ** 64)
    z = np.asarray(pixels, np.uint64)[:, None] * np.uint64(2) + np.arange(2, dtype=np.uint64)
    z = (z + key) * np.uint64(0x9E3779B97F4A7C15)  # uint64 arrays wrap, as SplitMix64 does
    z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    z = z ^ (z >> np.uint64(31))
    return (z >> np.uint64(11)).astype(np.float64) * 2.0 ** -53


def _irradiance(x: np.ndarray, n: np.ndarray, lights: Sequence[Light], medium: Medium,
                occluders: Occluders, samples: int, seed: int,
                pixels: np.ndarray) -> np.ndarray:
    """E (m, 3) at surface points ``x`` with normals ``n`` from ``lights``: cosine,
    shadows and transmittance included; ``pixels``: the frame pixel of each point."""
    total = np.zeros((len(x), 3))
    for k, light in enumerate(lights):
        count = 1 if type(light).__name__ in DELTA_LIGHTS else samples
        # each pixel's points: one stratified (Sobol') set, shifted by a random offset a
        # pixel (Cranley-Patterson), so neighbouring pixels' errors do not line up
        points = unit_samples(count, 2, seed + 7919 * k)
        shift = _pixel_shifts(pixels, seed + 7919 * k + 1)
        for s in range(count):
            w_l, dist, e = light.illuminate(x, (points[s] + shift) % 1.0)
            cos = np.einsum("ij,ij->i", n, w_l)
            live = np.flatnonzero((cos > 0.0) & (e.max(axis=1) > 0.0))
            if not len(live):
                continue
            shadow = occluders.intersect(x[live], w_l[live], dist[live])
            lit = live[shadow.surface < 0]
            trans = medium.transmittance(x[lit], w_l[lit], dist[lit])
            total[lit] += e[lit] * cos[lit, None] * trans / count
    return total


__all__ = ["BeamLight", "SurfaceImage", "shade_surfaces"]
