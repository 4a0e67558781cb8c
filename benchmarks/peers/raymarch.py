"""Host side of the classic ray-marching peer (raymarch.cl) for a spot light, in PyOpenCL.

No beams: every pixel marches ``steps`` jittered stratified samples along its ray and
evaluates the light analytically, so its error falls as the step count grows.
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pyopencl as cl

from beamsl.base.paths import RUNTIME_DIR
from beamsl.renderer.opencl import build_options

from . import Medium, PeerResult, SpotLight, as_camera_rays

KERNEL_SOURCE = Path(__file__).with_name("raymarch.cl")
MIN_TRANSMITTANCE = 1e-9

_context: cl.Context | None = None
_queue: cl.CommandQueue | None = None
_kernels: dict[int, cl.Kernel] = {}


def _cl() -> tuple[cl.Context, cl.CommandQueue]:
    global _context, _queue
    if _context is None:
        _context = cl.create_some_context(interactive=False)
        _queue = cl.CommandQueue(
            _context, properties=cl.command_queue_properties.PROFILING_ENABLE)
    assert _queue is not None
    return _context, _queue


def kernel(lanes: int) -> cl.Kernel:
    """The ray marcher built for ``lanes`` pixels per work-item (1, 4, 8 or 16)."""
    if lanes not in (1, 4, 8, 16):
        raise ValueError(f"lanes must be 1, 4, 8 or 16, got {lanes}")
    if lanes not in _kernels:
        ctx, _ = _cl()
        src = (f"#define BSL_LANES {lanes}\n" + (RUNTIME_DIR / "prelude.cl").read_text()
               + "\n" + KERNEL_SOURCE.read_text())
        # beamsl's options: on PoCL its 16-wide builtins crash on 8-wide (AVX2) devices
        program = cl.Program(ctx, src).build(options=build_options(ctx))
        _kernels[lanes] = cl.Kernel(program, "raymarch_spot")
    return _kernels[lanes]


def _march_limit(tmax: np.ndarray, medium: Medium, t_far: float | None) -> float:
    if t_far is not None:
        return float(t_far)
    if medium.bounds is not None or np.all(np.isfinite(tmax)):
        return math.inf
    st_min = float(medium.sigma_t.min())
    if st_min <= 0.0:
        raise ValueError("rays never end: give the medium bounds, a depth, or t_far")
    return -math.log(MIN_TRANSMITTANCE) / st_min


def render_raymarch(camera: Any, light: SpotLight, medium: Medium, steps: int,
                    seed: int = 0, lanes: int = 16, t_far: float | None = None) -> PeerResult:
    """Ray-marched single scattering (H,W,3) float32 and the kernel's time in seconds.

    ``camera``: CameraRays or beamsl Camera.  Rays stop at tmax, the medium box and
    ``t_far`` (default: unbounded when the box or depth ends them, else where the
    least-extinguished channel's transmittance reaches 1e-9).
    """
    if steps < 1:
        raise ValueError(f"steps must be >= 1, got {steps}")
    if medium.phase_code not in (0, 1):
        raise ValueError(f"unsupported phase {medium.phase!r}")
    cam = as_camera_rays(camera)
    height, width = cam.shape
    n = height * width
    padded = -(-n // lanes) * lanes
    rays = np.zeros((4, padded), np.float32)
    rays[2] = 1.0
    rays[:3, :n] = cam.directions.reshape(-1, 3).T
    rays[3, :n] = cam.tmax.reshape(-1)
    limit = _march_limit(cam.tmax, medium, t_far)
    light_rel = np.asarray(light.position, float) - cam.position
    axis = light.axis
    cos_cone = -1.0 if light.cone_angle >= math.pi else math.cos(light.cone_angle)
    if medium.bounds is not None:
        box = [1, *(np.asarray(medium.bounds[0], float) - cam.position),
               *(np.asarray(medium.bounds[1], float) - cam.position)]
    else:
        box = [0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]

    ctx, queue = _cl()
    knl = kernel(lanes)
    mf = cl.mem_flags
    inputs = [cl.Buffer(ctx, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=np.ascontiguousarray(r))
              for r in rays]
    outputs = [cl.Buffer(ctx, mf.WRITE_ONLY, padded * 4) for _ in range(3)]
    f32, i32 = np.float32, np.int32
    args = [*inputs, *map(f32, light_rel), *map(f32, axis), f32(cos_cone),
            *map(f32, light.intensity), *map(f32, medium.sigma_s), *map(f32, medium.sigma_t),
            i32(medium.phase_code), f32(medium.g), i32(box[0]), *map(f32, box[1:]),
            f32(limit), i32(steps), np.uint32(seed & 0xFFFFFFFF), *outputs]
    knl.set_args(*args)
    event = cl.enqueue_nd_range_kernel(queue, knl, (padded // lanes,), None)
    event.wait()
    seconds = (event.profile.end - event.profile.start) * 1e-9
    planes = np.empty((3, padded), np.float32)
    for k in range(3):
        cl.enqueue_copy(queue, planes[k], outputs[k])
    queue.finish()
    image = planes[:, :n].T.reshape(height, width, 3)
    return PeerResult(np.ascontiguousarray(image), seconds)
