"""Rendering: bind a shader to beams, camera and medium (``bind``), then run the OpenCL
kernel (``backend="opencl"``, ``opencl``) or the float64 reference interpreter
(``backend="interp"``, ``interpreted``)."""
from __future__ import annotations

import dataclasses
import os
import time
from typing import Any, Iterator, Mapping

import numpy as np

from ..base.diagnostics import BeamslError
from ..base.inputs import UNCONFINED, FileAccess
from ..compiler.shader import Shader
from . import interpreted, opencl
from .beams import Beams
from .bind import Binding, RenderOptions, RenderResult, bind
from .budget import BYTES_PER_PIXEL
from .camera import Camera, check_image_size
from .film import develop
from .medium import Medium


def render(shader: Shader, beams: Beams, camera: Camera, medium: Medium | None = None,
           params: Mapping[str, Any] | None = None, textures: Mapping[str, Any] | None = None,
           options: RenderOptions | None = None, backend: str = "opencl", *,
           access: FileAccess = UNCONFINED, base_dir: str | os.PathLike[str] | None = None
           ) -> RenderResult:
    """Render ``beams`` through ``shader`` seen by ``camera``; returns an (H, W, 3)
    float32 image (linear radiance) and statistics.  ``access`` and ``base_dir`` say where
    texture files may be read and where names the shader uses but ``textures`` does not
    list are found (see bind.resolve_textures).  ``options.filter`` other than "point"
    traces ``options.sub_samples``^2 sub-pixel samples per pixel and weights them by the
    film's filter (beamsl.renderer.film)."""
    options = options or RenderOptions()
    medium = medium or Medium()
    # arrays may have been changed in place since construction: check them again
    beams.validate()
    camera.validate()
    if backend in BYTES_PER_PIXEL:  # the interpreter needs ~5x the kernel's memory
        check_image_size(camera.width, camera.height, backend, camera.depth is not None)
    if backend not in ("opencl", "interp"):
        raise BeamslError(f"unknown backend '{backend}' (opencl or interp)")
    binding = bind(shader, medium, params, textures, options, access=access, base_dir=base_dir)
    if options.filter == "point":
        return _backend(binding, beams, camera, backend)
    # the filter is part of the estimate: trace the sub-pixel samples, then weight them
    s = options.sub_samples
    if backend in BYTES_PER_PIXEL:
        check_image_size(camera.width * s, camera.height * s, backend,
                         camera.depth is not None, key=f"filter '{options.filter}' with "
                         f"{s} x {s} samples per pixel")
    sub = camera.with_size(camera.width * s, camera.height * s)
    res = _backend(binding, beams, sub, backend)
    dtype = res.image.dtype
    image = develop(res.image, camera.width, camera.height, options.filter,
                    options.filter_stddev, s).astype(dtype)
    stats = {**res.stats, "filter": options.filter, "samples": s}
    return RenderResult(image, stats, res.layers)


def progressive_parts(beams: Beams, parts: int) -> tuple[Beams, Beams]:
    """``beams`` split for a progressive render: every ``parts``-th beam, and the rest.
    Default curve ids are made explicit first, so each beam keeps its ``beamID``."""
    if isinstance(parts, bool) or not isinstance(parts, (int, np.integer)) or parts < 2:
        raise BeamslError(f"'parts' must be a whole number >= 2, got {parts!r}")
    c = beams.curves
    if c is not None and c.beam_id is None:
        ids = beams.n_straight + np.arange(len(c), dtype=np.int64)
        beams = dataclasses.replace(beams, curves=dataclasses.replace(c, beam_id=ids))
    first = np.zeros(len(beams), bool)
    first[::int(parts)] = True
    return beams.subset(first), beams.subset(~first)


def estimate_image(part: np.ndarray, total: int, used: int) -> np.ndarray:
    """The estimate of all ``total`` beams' image from the image of ``used`` of them."""
    return part * np.asarray(total / max(used, 1), dtype=part.dtype)


def render_progressive(shader: Shader, beams: Beams, camera: Camera,
                       medium: Medium | None = None, params: Mapping[str, Any] | None = None,
                       textures: Mapping[str, Any] | None = None,
                       options: RenderOptions | None = None, backend: str = "opencl", *,
                       parts: int = 4, access: FileAccess = UNCONFINED,
                       base_dir: str | os.PathLike[str] | None = None
                       ) -> Iterator[RenderResult]:
    """``render`` in two steps, for an interactive edit: first an estimate from every
    ``parts``-th beam (``estimate_image``; ``stats["estimate"]`` True), then the
    whole image, that estimate's beams plus the rest's (the render of all beams, but for
    the order of float32 sums).  Each step's prepared render is kept (opencl.prepare), so
    the next edit reuses both."""
    first, rest = progressive_parts(beams, parts)
    kw: dict[str, Any] = dict(medium=medium, params=params, textures=textures,
                              options=options, backend=backend, access=access,
                              base_dir=base_dir)
    t0 = time.perf_counter()
    a = render(shader, first, camera, **kw)
    yield RenderResult(estimate_image(a.image, len(beams), len(first)),
                       {**a.stats, "estimate": True, "parts": int(parts),
                        "beams_used": len(first), "wall_s": time.perf_counter() - t0})
    b = render(shader, rest, camera, **kw)
    yield RenderResult(a.image + b.image,
                       {**b.stats, "estimate": False, "parts": int(parts),
                        "beams_used": len(first) + len(rest),
                        "pairs": a.stats.get("pairs", 0) + b.stats.get("pairs", 0),
                        "render_s": a.stats.get("render_s", 0.0) + b.stats.get("render_s", 0.0),
                        "wall_s": time.perf_counter() - t0})


def _backend(binding: Binding, beams: Beams, camera: Camera, backend: str) -> RenderResult:
    # looked up at each call, so that a test may wrap a backend
    if backend == "interp":
        return interpreted.render_interp(binding, beams, camera)
    return opencl.render_opencl(binding, beams, camera)
