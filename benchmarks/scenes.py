"""The benchmark's standard scenes, their cameras and their error references.

- ``SpotFog``: a physical spot light in a bounded fog box, beams from
  ``beamsl.generation.spot.spot_light_beams``; its reference is tests/reference.py's float64
  quadrature of the single-scattered radiance (cached on disk).
- ``CurvedArt``: art-directed curved beams (a twisting tube of polylines filled with a
  low-discrepancy set of curves) through a shader using ``spline`` and ``noise``; its
  reference is a render of the same scene with many more curves.
- ``DenseThin``: 10^5 - 10^6 short thin beams (rain / sparks) through the physical shader;
  timed and its memory measured, no error.

Errors are relative L2 over a regular pixel subsample (every ``stride``-th row and column,
so every resolution is compared on at most ~320x180 pixels): ``stride_for(width)``.
"""
from __future__ import annotations

import hashlib
import json
import math
import os
import sys
from dataclasses import dataclass
from typing import Any
from pathlib import Path

import numpy as np

import beamsl
from beamsl.base import paths
from beamsl.generation.spot import spot_light_beams
from beamsl.renderer.beams import CurvedBeams

from .peers import Medium as PeerMedium
from .peers import SpotLight

REPO = Path(__file__).resolve().parent.parent
ERROR_COLUMNS = 320
_GOLDEN = (math.sqrt(5.0) - 1.0) / 2.0


def stride_for(width: int) -> int:
    """Pixel stride of the error subsample for an image ``width`` pixels wide."""
    return max(1, round(width / ERROR_COLUMNS))


def subsample(image: np.ndarray, stride: int) -> np.ndarray:
    """The pixels of ``image`` (H, W, 3) that errors are measured on."""
    return image[stride // 2::stride, stride // 2::stride]


def rel_l2(image: np.ndarray, reference: np.ndarray) -> float:
    """Relative L2 error of ``image`` against ``reference`` (same shape)."""
    ref = np.asarray(reference, np.float64)
    return float(np.linalg.norm(np.asarray(image, np.float64) - ref) / np.linalg.norm(ref))


def camera(width: int, height: int) -> beamsl.Camera:
    """The camera every scene is seen through: 40 degrees vertical, looking down -Z."""
    return beamsl.Camera(position=(0.0, 0.0, 6.0), look_at=(0.0, 0.0, 0.0), fov=40.0,
                         width=width, height=height)


def cache_dir() -> Path:
    """Where references are kept: $BEAMSL_BENCH_CACHE, else beamsl's cache folder/bench."""
    env = os.environ.get("BEAMSL_BENCH_CACHE")
    path = Path(env) if env else paths.cache_dir() / "bench"
    path.mkdir(parents=True, exist_ok=True)
    return path


@dataclass(frozen=True)
class SpotFog:
    """A spot light shining down into a fog box (the scene of tests/test_peers.py)."""

    name: str = "spot"
    light: SpotLight = SpotLight([0.0, 3.0, 0.0], [0.1, -1.0, 0.0], 0.45, [10.0, 8.0, 6.0])
    bounds: tuple[tuple[float, ...], tuple[float, ...]] = ((-4.0, -3.0, -4.0),
                                                            (4.0, 3.5, 7.0))
    sigma_s: tuple[float, float, float] = (0.3, 0.2, 0.1)
    sigma_a: tuple[float, float, float] = (0.1, 0.05, 0.0)
    g: float = 0.4
    # radius at 10^4 beams (the best of 0.0125 / 0.025 / 0.05 / 0.1) and how it shrinks:
    # the best radii measured at 320x180 were 0.054, 0.025, 0.008, 0.003 at 10^3 .. 10^6
    # beams (the Fibonacci directions' spacing falls as count^(-1/2), the noise less fast)
    radius_at_1e4: float = 0.025
    radius_exponent: float = -0.42
    shader_source: str = "shader physical() { }"

    @property
    def medium(self) -> beamsl.Medium:
        return beamsl.Medium(sigma_s=self.sigma_s, sigma_a=self.sigma_a, phase="hg", g=self.g)

    @property
    def peer_medium(self) -> PeerMedium:
        """The same medium for the peers (with the box the ray marcher clips to)."""
        return PeerMedium.from_beamsl(self.medium, bounds=self.bounds)

    def radius(self, count: int, scale: float = 1.0) -> float:
        """Beam radius for ``count`` beams: shrinks as count^radius_exponent."""
        return scale * self.radius_at_1e4 * (count / 1e4) ** self.radius_exponent

    def beams(self, count: int, radius: float, seed: int = 1) -> beamsl.Beams:
        """``count`` beams of the spot light, ending at the fog box."""
        return spot_light_beams(self.light.position, self.light.direction,
                                self.light.cone_angle, self.light.power, count, radius,
                                bounds=self.bounds, seed=seed)

    def reference(self, width: int, height: int, stride: int) -> np.ndarray:
        """Quadrature radiance on the error subsample of a width x height image (cached)."""
        cam = camera(width, height)
        return self.quadrature(cam, subsample(cam.ray_directions(), stride),
                               ["subsample", width, height, stride])

    def quadrature(self, cam: beamsl.Camera, dirs: np.ndarray, key: list[Any]) -> np.ndarray:
        """tests/reference.py's float64 single-scattering quadrature along the rays ``dirs``
        (any shape, ending in 3) from ``cam``; cached on disk under ``key`` (which names the
        rays) with the scene and the reference's source."""
        text = json.dumps([self.light.position, self.light.direction, self.light.cone_angle,
                           self.light.power, self.bounds, self.sigma_s, self.sigma_a, self.g,
                           *key, (REPO / "tests" / "reference.py").read_text()])
        path = cache_dir() / f"spot-{hashlib.sha256(text.encode()).hexdigest()[:20]}.npy"
        if path.exists():
            return np.load(path)
        sys.path.insert(0, str(REPO / "tests"))
        try:
            from reference import spot_single_scatter
        finally:
            sys.path.remove(str(REPO / "tests"))
        flat = dirs.reshape(-1, 3)
        out = spot_single_scatter(cam.position, flat, np.full(len(flat), np.inf),
                                  self.light.position, self.light.direction,
                                  self.light.cone_angle, self.light.power, self.sigma_s,
                                  self.sigma_a, ("hg", self.g), self.bounds)
        ref = out.reshape(dirs.shape)
        tmp = path.with_suffix(f".{os.getpid()}.npy")
        np.save(tmp, ref)
        os.replace(tmp, path)
        return ref


ART_SHADER = """\
// Art-directed light tendrils: a spline cross-section profile, noise flicker in space,
// a warm tint fading along the path and a spline forward-scattering lobe.
shader tendrils(float flicker = 2.5, color warm = color(1.0, 0.55, 0.2))
{
    ft = power * spline("catmull-rom", u / radius, 1.2, 1.0, 0.85, 0.45, 0.0, 0.0) / radius;
    fb = warm * (0.4 + 0.6 * noise(P * flicker)) * exp(-0.25 * v);
    fe = exp(-0.08 * z);
    ff = inv_sin_theta * spline("monotone-cubic", 0.5 + 0.5 * cos_theta,
                                0.3, 0.3, 0.5, 1.0, 1.6, 1.6);
}
"""


@dataclass(frozen=True)
class CurvedArt:
    """A twisting, widening tube of polyline beams along an S-shaped path."""

    name: str = "curved"
    vertices_per_curve: int = 16
    radius_at_1e4: float = 0.02
    shader_source: str = ART_SHADER
    reference_factor: int = 8  # the reference render has this many times more curves

    @property
    def medium(self) -> beamsl.Medium:
        return beamsl.Medium(sigma_s=(0.2, 0.2, 0.2), sigma_a=(0.02, 0.02, 0.02))

    def radius(self, count: int, scale: float = 1.0) -> float:
        return scale * self.radius_at_1e4 * (count / 1e4) ** (-1.0 / 3.0)

    def beams(self, count: int, radius: float) -> beamsl.Beams:
        """``count`` curves; their cross-section points are a Fibonacci set in the disk,
        so the set fills the tube evenly at every count."""
        k = np.arange(count, dtype=float)
        rho = np.sqrt((k + 0.5) / count)
        phi = 2.0 * math.pi * np.mod(k * _GOLDEN, 1.0)
        s = np.linspace(0.0, 1.0, self.vertices_per_curve)
        centre = np.stack([2.0 * np.sin(3.0 * s - 1.3), -2.0 + 4.0 * s,
                           np.cos(3.0 * s) - 1.0], axis=1)
        width = 0.3 + 0.6 * s
        twist = 3.0 * math.pi * s
        ang = phi[:, None] + twist[None, :]
        offset_x = (rho[:, None] * width[None, :]) * np.cos(ang)
        offset_z = (rho[:, None] * width[None, :]) * np.sin(ang)
        verts = np.repeat(centre[None], count, axis=0)
        verts[:, :, 0] += offset_x
        verts[:, :, 2] += offset_z
        nv = self.vertices_per_curve
        colour = np.stack([1.0 - 0.5 * s, 0.6 + 0.2 * s, 0.3 + 0.7 * s], axis=1)
        power = np.broadcast_to(colour * (40.0 / count), (count, nv, 3)).reshape(-1, 3)
        radii = np.broadcast_to(radius * (0.6 + 0.8 * s), (count, nv)).reshape(-1)
        curves = CurvedBeams(vertices=verts.reshape(-1, 3),
                              offsets=np.arange(count + 1) * nv,
                              radius=radii, power=power)
        return beamsl.Beams(curves=curves)


@dataclass(frozen=True)
class DenseThin:
    """Short thin beams falling through the view (rain / sparks), physical shader."""

    name: str = "dense"
    radius_value: float = 0.003
    shader_source: str = "shader physical() { }"

    @property
    def medium(self) -> beamsl.Medium:
        return beamsl.Medium(sigma_s=(0.3, 0.25, 0.2), sigma_a=(0.05, 0.05, 0.05))

    @property
    def peer_medium(self) -> PeerMedium:
        return PeerMedium.from_beamsl(self.medium)

    def radius(self, count: int, scale: float = 1.0) -> float:
        return scale * self.radius_value

    def beams(self, count: int, radius: float, seed: int = 3) -> beamsl.Beams:
        rng = np.random.default_rng(seed)
        start = rng.uniform((-3.0, -1.5, -3.0), (3.0, 2.5, 2.0), (count, 3))
        d = np.array([0.15, -1.0, 0.05]) + 0.25 * rng.normal(size=(count, 3))
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        power = rng.uniform(0.3, 1.0, (count, 3)) * (2e3 / count)
        return beamsl.Beams(start=start, direction=d, length=rng.uniform(0.3, 1.2, count),
                            radius=np.full(count, radius), power=power)
