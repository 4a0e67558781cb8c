"""Peer renderers that beamsl is measured against, and the plain data they share.

Every peer takes the same three things: beams (``BeamArrays``) or a light
(``SpotLight``), camera rays (``CameraRays``) and a ``Medium``.  beamsl's own
``Beams`` and ``Camera`` objects are accepted too and converted here.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, NamedTuple, Sequence

import numpy as np

PHASES = {"isotropic": 0, "hg": 1}
KERNELS = {"box": 0, "epanechnikov": 1}


@dataclass(frozen=True)
class Medium:
    """Homogeneous medium: RGB coefficients, phase function (``"isotropic"`` or ``"hg"``
    with asymmetry ``g``), the beams' 1D kernel, and the medium box (None: infinite)."""

    sigma_s: Sequence[float]
    sigma_a: Sequence[float]
    phase: str = "isotropic"
    g: float = 0.0
    kernel: str = "epanechnikov"
    bounds: tuple[Sequence[float], Sequence[float]] | None = None

    @classmethod
    def from_beamsl(cls, medium: Any, kernel: str = "epanechnikov",
                    bounds: tuple[Sequence[float], Sequence[float]] | None = None) -> "Medium":
        """The peers' Medium for a ``beamsl.Medium`` (isotropic or Henyey-Greenstein)."""
        phase = "hg" if medium.phase in ("hg", "henyey-greenstein") else medium.phase
        return cls(np.asarray(medium.sigma_s, float), np.asarray(medium.sigma_a, float),
                   phase, float(medium.g), kernel, bounds)

    @property
    def sigma_t(self) -> np.ndarray:
        return np.asarray(self.sigma_s, float) + np.asarray(self.sigma_a, float)

    @property
    def phase_code(self) -> int:
        if self.phase not in PHASES:
            raise ValueError(f"peers support phase {sorted(PHASES)}, got {self.phase!r}")
        return PHASES[self.phase]

    @property
    def kernel_code(self) -> int:
        if self.kernel not in KERNELS:
            raise ValueError(f"peers support kernel {sorted(KERNELS)}, got {self.kernel!r}")
        return KERNELS[self.kernel]

    @property
    def reference_phase(self) -> str | tuple[str, float]:
        """The phase in tests/reference.py's spelling."""
        return "isotropic" if self.phase == "isotropic" else ("hg", float(self.g))


@dataclass(frozen=True)
class SpotLight:
    """A spot light: apex, axis, half angle (radians) and total RGB power in the cone."""

    position: Sequence[float]
    direction: Sequence[float]
    cone_angle: float
    power: Sequence[float]

    @property
    def intensity(self) -> np.ndarray:
        return np.asarray(self.power, float) / (2.0 * np.pi * (1.0 - np.cos(self.cone_angle)))

    @property
    def axis(self) -> np.ndarray:
        d = np.asarray(self.direction, float)
        return d / np.linalg.norm(d)


@dataclass(frozen=True)
class BeamArrays:
    """Straight beams as float64 SoA arrays: start (M,3), unit direction (M,3), length
    (M,), radius (M,), power (M,3)."""

    start: np.ndarray
    direction: np.ndarray
    length: np.ndarray
    radius: np.ndarray
    power: np.ndarray

    @property
    def count(self) -> int:
        return int(self.length.shape[0])


@dataclass(frozen=True)
class CameraRays:
    """Camera position (3,), unit ray directions (H,W,3) and ray ends tmax (H,W)."""

    position: np.ndarray
    directions: np.ndarray
    tmax: np.ndarray

    @property
    def shape(self) -> tuple[int, int]:
        return int(self.directions.shape[0]), int(self.directions.shape[1])


class PeerResult(NamedTuple):
    """An image (H,W,3) and the time its kernel took, in seconds."""

    image: np.ndarray
    seconds: float


def as_beam_arrays(beams: Any) -> BeamArrays:
    """BeamArrays from BeamArrays or any object with start/direction/length/radius/power."""
    if isinstance(beams, BeamArrays):
        return beams
    count = np.asarray(beams.length).shape[0]
    radius = np.broadcast_to(np.asarray(beams.radius, float), (count,))
    d = np.asarray(beams.direction, float)
    return BeamArrays(np.asarray(beams.start, float),
                      d / np.linalg.norm(d, axis=1, keepdims=True),
                      np.asarray(beams.length, float), np.ascontiguousarray(radius),
                      np.broadcast_to(np.asarray(beams.power, float), (count, 3)))


def as_camera_rays(camera: Any) -> CameraRays:
    """CameraRays from CameraRays or a beamsl Camera (position, ray_directions(), ray_tmax())."""
    if isinstance(camera, CameraRays):
        return camera
    dirs = np.asarray(camera.ray_directions(), float)
    tmax = np.broadcast_to(np.asarray(camera.ray_tmax(), float), dirs.shape[:2])
    return CameraRays(np.asarray(camera.position, float), dirs, np.ascontiguousarray(tmax))
