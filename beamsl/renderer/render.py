"""Rendering: bind a shader to beams, camera and medium (``bind``), then run the OpenCL
kernel (``backend="opencl"``, ``opencl``) or the float64 reference interpreter
(``backend="interp"``, ``interpreted``)."""
from __future__ import annotations

import os
from typing import Any, Mapping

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


def _backend(binding: Binding, beams: Beams, camera: Camera, backend: str) -> RenderResult:
    # looked up at each call, so that a test may wrap a backend
    if backend == "interp":
        return interpreted.render_interp(binding, beams, camera)
    return opencl.render_opencl(binding, beams, camera)
