"""Mitsuba 3's volumetric path tracer (``volpath``, single scattering: ``max_depth`` 2) on a
spot light over a floor in a box of fog: the independent physically-based renderer that
beamsl's fog and lit floor are compared with (tests/test_mitsuba.py, docs/surfaces.md).

The scene is written with Mitsuba's own parameters (spot ``intensity``, ``cutoff_angle``,
``beam_width``; homogeneous ``sigma_t`` and ``albedo``; ``hg`` phase), the ones beamsl's
scene files take.  Mitsuba's film is box-filtered; beamsl samples each pixel's centre.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class SpotInFog:
    box: tuple[tuple[float, ...], tuple[float, ...]] = ((-4.0, -1.0, -4.0), (4.0, 4.0, 4.0))
    sigma_s: tuple[float, ...] = (0.1, 0.08, 0.06)
    sigma_a: float = 0.02
    g: float = 0.3
    light: tuple[float, ...] = (0.0, 3.5, 0.0)
    intensity: tuple[float, ...] = (20.0, 18.0, 16.0)
    cutoff_angle: float = 25.0
    beam_width: float = 18.0
    albedo: float = 0.5
    eye: tuple[float, ...] = (0.0, 1.5, 6.0)
    look_at: tuple[float, ...] = (0.0, 0.8, 0.0)
    fov: float = 40.0
    width: int = 64
    height: int = 36


def mitsuba_render(s: SpotInFog, spp: int, seed: int, floor_albedo: float | None = None
                   ) -> np.ndarray:
    """(H, W, 3) float64 radiance from Mitsuba's scalar_rgb volpath."""
    import mitsuba as mi
    mi.set_variant("scalar_rgb")
    T = mi.ScalarTransform4f
    sigma_t = np.asarray(s.sigma_s) + s.sigma_a
    lo, hi = np.asarray(s.box[0]), np.asarray(s.box[1])
    fog = {"type": "ref", "id": "fog"}
    half = 0.5 * (hi - lo)
    albedo = s.albedo if floor_albedo is None else floor_albedo
    scene = mi.load_dict({
        "type": "scene",
        "integrator": {"type": "volpath", "max_depth": 2},
        "sensor": {"type": "perspective", "fov": s.fov, "fov_axis": "y",
                   "to_world": T().look_at(origin=list(s.eye), target=list(s.look_at),
                                           up=[0, 1, 0]),
                   "film": {"type": "hdrfilm", "width": s.width, "height": s.height,
                            "rfilter": {"type": "box"}, "pixel_format": "rgb"},
                   "sampler": {"type": "independent", "sample_count": spp}},
        "fog": {"type": "homogeneous", "sigma_t": {"type": "rgb", "value": sigma_t.tolist()},
                "albedo": {"type": "rgb", "value": (np.asarray(s.sigma_s) / sigma_t).tolist()},
                "phase": {"type": "hg", "g": s.g}},
        "box": {"type": "cube", "to_world": T().translate((0.5 * (lo + hi)).tolist()
                                                          ).scale(half.tolist()),
                "bsdf": {"type": "null"}, "interior": fog},
        # the floor y = 0 across the box, in the fog on both sides
        "floor": {"type": "rectangle",
                  "to_world": T().rotate([1, 0, 0], -90).scale([half[0], half[2], 1]),
                  "bsdf": {"type": "diffuse", "reflectance": {"type": "rgb", "value": albedo}},
                  "interior": fog, "exterior": fog},
        "light": {"type": "spot", "to_world": T().look_at(
                      origin=list(s.light), target=[s.light[0], 0.0, s.light[2]], up=[0, 0, 1]),
                  "intensity": {"type": "rgb", "value": list(s.intensity)},
                  "cutoff_angle": s.cutoff_angle, "beam_width": s.beam_width},
    })
    return np.array(mi.render(scene, seed=seed), dtype=np.float64)
