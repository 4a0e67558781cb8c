"""The OpenCL host side: device choice, program cache, buffers, launches."""
from __future__ import annotations

import hashlib
import os
import threading
import time
from collections import OrderedDict
from dataclasses import dataclass, field
from typing import Any, Iterator, Mapping, Sequence

import numpy as np

from ..base.diagnostics import BeamslError, RenderCancelled
from ..base.paths import cache_subdir
from ..compiler.opencl_kernel import BEAM_ROWS, FAST_BIT, KernelSource
from . import pocl_cache
from .beams import Beams
from .bind import Binding, RenderOptions, RenderResult
from .budget import format_bytes
from .binning import _POS_PAD, _PIXEL_PAD, _REL_PAD, _grid, beam_wedges, bin_segments
from .camera import Camera
from .progress import Progress
from .texture import TextureSet

_CONTEXTS: dict[str, Any] = {}
# built programs by source and device, least recently used first: an editing session or a
# farm worker builds a new one for every shader edit, so the cache keeps only the latest
_PROGRAMS: "OrderedDict[str, Any]" = OrderedDict()
MAX_PROGRAMS = 32
BUILD_OPTIONS: list[str] = []
SLICE_S = 0.5  # seconds of rendering per kernel launch (the longest wait for Ctrl-C)
SLICE_CANCEL_S = 0.03  # a cancellable (interactive) render's: a newer edit waits at most this


_POCL_CACHE_SET_UP = False


def _setup_pocl_cache() -> None:
    """Before PoCL starts: point it at ``cache_dir()/pocl`` (unless $POCL_CACHE_DIR names a
    cache of the user's own, left alone) and tidy that (beamsl.renderer.pocl_cache), once."""
    global _POCL_CACHE_SET_UP
    if _POCL_CACHE_SET_UP:
        return
    _POCL_CACHE_SET_UP = True
    if "POCL_CACHE_DIR" in os.environ:
        return
    folder = cache_subdir("pocl")
    if folder is not None:
        os.environ["POCL_CACHE_DIR"] = str(folder)
        pocl_cache.tidy(folder)
        pocl_cache.remove_markers_at_exit(folder)


def get_context(device: str | None = None) -> Any:
    """An OpenCL context.  ``device`` (or $BEAMSL_DEVICE) is ``P`` or ``P:D`` (indices) or
    a substring of the platform/device name; default: the first device found."""
    _setup_pocl_cache()
    import pyopencl as cl
    spec = device if device is not None else os.environ.get("BEAMSL_DEVICE")
    key = spec or ""
    if key in _CONTEXTS:
        return _CONTEXTS[key]
    try:
        platforms = cl.get_platforms()
    except cl.Error as exc:
        raise BeamslError(f"no OpenCL platform available ({exc}); install pyopencl[pocl]") from None
    devices = [(pi, di, p, d) for pi, p in enumerate(platforms)
               for di, d in enumerate(p.get_devices())]
    if not devices:
        raise BeamslError("no OpenCL device found")
    chosen = devices[0]
    if spec:
        parts = spec.split(":")
        if all(x.isdigit() for x in parts) and len(parts) <= 2:
            pi, di = int(parts[0]), int(parts[1]) if len(parts) == 2 else 0
            match = [x for x in devices if x[0] == pi and x[1] == di]
        else:
            s = spec.lower()
            match = [x for x in devices if s in x[2].name.lower() or s in x[3].name.lower()]
        if not match:
            listing = "; ".join(f"{pi}:{di} {p.name} / {d.name}" for pi, di, p, d in devices)
            raise BeamslError(f"no OpenCL device matches '{spec}' (have: {listing})")
        chosen = match[0]
    ctx = cl.Context([chosen[3]])
    _CONTEXTS[key] = ctx
    return ctx


def device_traits(device: str | None = None) -> tuple[bool, int]:
    """Whether the device ``get_context(device)`` picks is a CPU, and its local memory
    per work-group in bytes (the render kernel's layout follows them:
    bind.kernel_layout)."""
    dev = get_context(device).devices[0]
    return _is_cpu(dev), int(dev.local_mem_size)


def _is_cpu(dev: Any) -> bool:
    import pyopencl as cl
    return bool(dev.type & cl.device_type.CPU)


def build_options(ctx: Any) -> list[str]:
    """BUILD_OPTIONS, plus BSL_INLINE_BUILTINS on PoCL: its builtin library is not inlined,
    so the runtime spells the hot builtins inline itself (runtime/prelude.cl), which needs
    the device's native vector width."""
    opts = list(BUILD_OPTIONS)
    dev = ctx.devices[0]
    if "Portable Computing Language" in dev.platform.name:
        opts += ["-DBSL_INLINE_BUILTINS",
                 f"-DBSL_NATIVE_FLOATS={int(dev.native_vector_width_float)}"]
    return opts


def build_program(ctx: Any, source: str, defines: Sequence[str] = ()) -> Any:
    """Build (or fetch from the in-process cache) the program for ``source``, with
    ``defines`` (``-DNAME=VALUE``) added to the build options."""
    import pyopencl as cl
    options = build_options(ctx) + list(defines)
    key = hashlib.sha256((source + repr(options) + repr(ctx.devices[0].name)).encode()
                         ).hexdigest()
    prg = _PROGRAMS.get(key)
    if prg is not None:
        _PROGRAMS.move_to_end(key)
    else:
        try:
            prg = cl.Program(ctx, source).build(options=options)
        except cl.RuntimeError as exc:
            raise BeamslError(f"OpenCL build failed (a beamsl bug; please report it):\n{exc}") \
                from None
        _PROGRAMS[key] = prg
        while len(_PROGRAMS) > MAX_PROGRAMS:
            _PROGRAMS.popitem(last=False)
    return prg


_PACK_CHUNK = 1 << 16  # beams set up together in float64 (bounds the temporaries)


def pack_beams(seg: Any, ks: KernelSource) -> tuple[np.ndarray, np.ndarray]:
    """Float32 beam records of ``ks.beam_stride`` floats (kernel.BEAM_ROWS, then
    attributes) and int32 ids."""
    n = len(seg.radius)
    buf = np.zeros((max(n, 1), ks.beam_stride), dtype=np.float32)
    for lo in range(0, n, _PACK_CHUNK):
        _pack_chunk(seg, ks, buf, lo, min(n, lo + _PACK_CHUNK))
    return buf, beam_ids(seg)


def beam_ids(seg: Any) -> np.ndarray:
    """The segments' beam ids as the kernel reads them (int32, one zero when empty)."""
    return np.asarray(seg.beam_id, dtype=np.int32) if len(seg.radius) else np.zeros(1, np.int32)


def _pack_chunk(seg: Any, ks: KernelSource, buf: np.ndarray, lo: int, hi: int) -> None:
    part = slice(lo, hi)
    normal, sin_bound = beam_wedges(seg.start[part], seg.direction[part], seg.length[part],
                                    seg.radius[part])
    # the segment's set-up, once per beam in float64 (runtime bsl_beam_record)
    w = np.asarray(seg.start[part], dtype=np.float64)
    d32 = np.asarray(seg.direction[part], dtype=np.float32)
    d = d32.astype(np.float64)
    m = np.cross(w, d)
    r32 = np.asarray(seg.radius[part], dtype=np.float32)
    with np.errstate(divide="ignore"):
        inv_r = np.float32(1.0) / r32
    power, start = seg.power[part], seg.beam_start[part]
    cols = {"nx": normal[:, 0], "ny": normal[:, 1], "nz": normal[:, 2], "nsin": sin_bound,
            "dx": d32[:, 0], "dy": d32[:, 1], "dz": d32[:, 2], "len": seg.length[part],
            "mx": m[:, 0], "my": m[:, 1], "mz": m[:, 2],
            "dw": np.einsum("ij,ij->i", d, w), "r": r32, "ir": inv_r,
            "ml": np.linalg.norm(m, axis=1),
            "pr": power[:, 0], "pg": power[:, 1], "pb": power[:, 2],
            "v0": seg.v0[part], "total": seg.total_length[part], "bx": start[:, 0],
            "by": start[:, 1], "bz": start[:, 2]}
    rows = buf[part]
    for i, name in enumerate(BEAM_ROWS):
        rows[:, i] = cols[name]
    for r, vals in _attribute_columns(seg, ks, part):
        rows[:, r] = vals


def _attribute_columns(seg: Any, ks: KernelSource, part: slice
                       ) -> Iterator[tuple[int, np.ndarray]]:
    """Each attribute row of the records and its float32 values for the segments ``part``
    (NaN for an attribute the segments lack; a scalar attribute fills every component)."""
    n = len(seg.radius[part])
    for name, rws in ks.attribute_rows.items():
        vals = seg.attributes.get(name)
        vals = (np.full((n, 1), np.nan, np.float32) if vals is None else
                np.asarray(vals[part], dtype=np.float32).reshape(n, -1))
        for j, r in enumerate(rws):
            yield r, vals[:, min(j, vals.shape[1] - 1)]


def records_on_device(ctx: Any, queue: Any, seg: Any, ks: KernelSource) -> Any:
    """``pack_beams``'s records (bit for bit), made on the device (runtime/records.cl)
    into a device buffer of max(N, 1) records."""
    import pyopencl as cl
    n = len(seg.radius)
    out = cl.Buffer(ctx, cl.mem_flags.READ_WRITE, max(n, 1) * ks.beam_stride * 4)
    if n == 0:
        return out
    columns = list(_attribute_columns(seg, ks, slice(0, n)))
    extra = (np.stack([v for _, v in columns], axis=1) if columns else np.zeros((1, 1), np.float32))
    rows = np.array([r for r, _ in columns] or [0], np.int32)
    # held until the kernel is done: a kernel argument does not keep its buffer alive
    args = [*[_upload(ctx, np.asarray(a, np.float32)) for a in (
        seg.start, seg.direction, seg.length, seg.radius, seg.power, seg.v0,
        seg.total_length, seg.beam_start)], np.int32(n), np.int32(ks.beam_stride),
        _upload(ctx, extra), np.int32(len(columns)), _upload(ctx, rows), out]
    with _SETUP_LOCK:
        kern = _setup_kernels(ctx)[2]
        kern.set_args(*args)
        cl.enqueue_nd_range_kernel(queue, kern, (-(-n // 64) * 64,), (64,))
        queue.finish()  # before the inputs' host memory (a CPU device's buffers) is let go
    return out


@dataclass(eq=False)
class Prepared:
    """What a render keeps between renders that change only interactive parameters: the
    built kernel, the segments and their tile lists, and the device buffers (the beam
    records as packed, before the pre-pass writes its per-beam values into a copy)."""

    ctx: Any
    queue: Any
    prg: Any
    kern: Any
    seg: Any
    culled: int
    cull_bound: float
    offsets: np.ndarray
    launch: list[range]
    pairs: int
    fast_pairs: int
    bin_s: float
    build_s: float
    nbytes: int
    buffers: dict[str, Any] = field(default_factory=dict)
    lock: threading.Lock = field(default_factory=threading.Lock)  # one render at a time


# prepared renders by scene content, least recently used first: an editing session keeps
# its preview's and its full image's, a sequence moves on.  MAX_PREPARED_BYTES bounds them,
# and a new render first lets them go down to half of it, so a render of something else
# (the next frame) holds at most that much more memory than it would without them
_PREPARED: "OrderedDict[str, Prepared]" = OrderedDict()
MAX_PREPARED = 4
MAX_PREPARED_BYTES = 256 << 20


def forget_prepared() -> None:
    """Drop every prepared render, so the next render bins and uploads from nothing (the
    benchmark times whole renders)."""
    _PREPARED.clear()


def _digest(h: Any, a: Any) -> None:
    if a is None:
        h.update(b"-")
        return
    arr = np.ascontiguousarray(a)
    h.update(f"{arr.dtype.str}{arr.shape}".encode())
    if arr.size:
        h.update(memoryview(arr).cast("B"))


def _prepared_key(binding: Binding, beams: Beams, camera: Camera, ks: KernelSource) -> str:
    """What a prepared render depends on: the kernel's source and device, the shader (its
    attribute defaults fill the segments), the options binning reads, the medium (culling),
    every beam array and the camera."""
    h = hashlib.sha256()  # twice blake2b's speed where the CPU has SHA instructions
    o = binding.options
    m = binding.medium
    h.update(repr((ks.source, binding.shader.source_hash, o.device, o.tile, o.lanes,
                   o.binning, o.fast_path, o.cull_tolerance, o.kernel, m.sigma_s.tolist(),
                   m.sigma_a.tolist(), m.phase, m.g, repr(m.bounds))).encode())
    for name in ("start", "direction", "length", "radius", "power", "beam_id"):
        _digest(h, getattr(beams, name))
    for k in sorted(beams.attributes):
        h.update(k.encode())
        _digest(h, beams.attributes[k])
    c = beams.curves
    if c is not None:
        for name in ("vertices", "offsets", "radius", "power", "beam_id"):
            _digest(h, getattr(c, name, None))
        for k in sorted(c.attributes):
            h.update(k.encode())
            _digest(h, c.attributes[k])
    h.update(repr((camera.position.tolist(), camera.look_at.tolist(), camera.up.tolist(),
                   camera.fov, camera.width, camera.height, camera.window)).encode())
    _digest(h, camera.depth)
    return h.hexdigest()


def prepare(binding: Binding, beams: Beams, camera: Camera) -> tuple[Prepared, bool]:
    """The built kernel, segments, tile lists and device buffers of this render, and
    whether they were reused from one of the last renders of the same scene content (only
    values that are kernel arguments, interactive parameters, may differ)."""
    import pyopencl as cl

    options = binding.options
    ks = binding.kernel(device_traits(options.device))
    key = _prepared_key(binding, beams, camera, ks)
    p = _PREPARED.get(key)
    if p is not None:
        _PREPARED.move_to_end(key)
        return p, True
    while _PREPARED and sum(q.nbytes for q in _PREPARED.values()) > MAX_PREPARED_BYTES // 2:
        _PREPARED.popitem(last=False)
    ctx = get_context(options.device)
    t_c = time.perf_counter()
    prg = build_program(ctx, ks.source)
    build_s = time.perf_counter() - t_c
    kern = cl.Kernel(prg, "bsl_render")
    _check_work_group(ctx, kern, ks, options)
    queue = cl.CommandQueue(ctx)
    seg, culled, cull_bound = _segments(binding, beams, camera)
    W, H = camera.width, camera.height
    tmax = camera.ray_tmax() if camera.depth is not None else None
    t_b = time.perf_counter()
    if device_binning(ctx, options, ks, seg):
        offsets, items_buf, pairs = bin_on_device(ctx, queue, seg, camera, options.tile,
                                                  tmax)
        masks, fast_pairs, items_bytes = np.zeros(1, np.uint64), 0, 4 * pairs
    else:
        offsets, items, masks, pairs, fast_pairs = _tile_lists(
            seg, camera, options, tmax, ks.block if ks.block_masks else None)
        items_buf, items_bytes = _upload(ctx, items), items.nbytes
    bin_s = time.perf_counter() - t_b
    # the kernel works in frame pixels (a crop's rays are its frame's): it runs the crop's
    # tiles of the frame's tile grid, into buffers spanning the frame's rows down to the crop's
    (ox, oy), (FW, FH) = camera.origin, camera.frame_size
    offsets, launch = _frame_tiles(camera, options.tile, offsets)
    if device_setup(ctx, seg):
        ids = beam_ids(seg)
        packed = records_on_device(ctx, queue, seg, ks)
    else:
        beam_buf, ids = pack_beams(seg, ks)
        packed = _upload(ctx, beam_buf)
    record_bytes = max(len(seg.radius), 1) * ks.beam_stride * 4
    mf = cl.mem_flags
    tmax32 = np.zeros(1, np.float32)
    if tmax is not None:
        with np.errstate(over="ignore"):  # ray ends past float32's range: unbounded (inf)
            tmax32 = np.asarray(tmax, dtype=np.float32)
        if camera.window is not None:
            tmax32 = np.pad(tmax32, ((oy, 0), (ox, FW - ox - W)))
    # a CPU device writes each render's image into its own host array (_frame_buffer)
    frame_bytes = 0 if _is_cpu(ctx.devices[0]) else (oy + H) * FW * 3 * 4
    bufs = {"out": cl.Buffer(ctx, mf.WRITE_ONLY, max(frame_bytes, 4)),
            "depth": _upload(ctx, tmax32.reshape(-1)),
            "packed": packed,
            "ids": _upload(ctx, ids), "offsets": _upload(ctx, offsets),
            "items": items_buf,
            "masks": _upload(ctx, masks),
            "lanes": cl.Buffer(ctx, mf.READ_WRITE, (len(offsets) - 1) * ks.items_per_tile * 4)}
    # the pre-pass writes its per-beam values into a working copy of the records; a kernel
    # without one reads them as packed
    bufs["beams"] = (cl.Buffer(ctx, mf.READ_WRITE, record_bytes) if ks.prepass
                     else bufs["packed"])
    nbytes = ((1 + ks.prepass) * record_bytes + ids.nbytes + items_bytes + masks.nbytes
              + frame_bytes)
    p = Prepared(ctx, queue, prg, kern, seg, culled, cull_bound, offsets, launch, pairs,
                 fast_pairs, bin_s, build_s, nbytes, bufs)
    if nbytes <= MAX_PREPARED_BYTES:
        _PREPARED[key] = p
        while len(_PREPARED) > MAX_PREPARED or \
                sum(q.nbytes for q in _PREPARED.values()) > MAX_PREPARED_BYTES:
            _PREPARED.popitem(last=False)
    return p, False


def render_opencl(binding: Binding, beams: Beams, camera: Camera) -> RenderResult:
    """Render ``beams`` seen by ``camera`` with the binding's kernel: build it, list each
    tile's segments (both kept for the next render of the same scene: ``prepare``), run
    the per-beam pre-pass with this render's parameter values, then launch the tiles in
    timed slices."""
    import pyopencl as cl

    t0 = time.perf_counter()
    options = binding.options
    p, reused = prepare(binding, beams, camera)
    with p.lock:
        return _render_prepared(p, reused, binding, camera, t0)


def _render_prepared(p: Prepared, reused: bool, binding: Binding, camera: Camera,
                     t0: float) -> RenderResult:
    import pyopencl as cl

    options = binding.options
    # this binding's kernel interface: the same source may take other textures by name
    ks = binding.kernel(device_traits(options.device))
    ctx, queue, kern, seg, bufs = p.ctx, p.queue, p.kern, p.seg, p.buffers
    W, H = camera.width, camera.height
    (ox, oy), (FW, FH) = camera.origin, camera.frame_size
    tiles_x = -(-FW // options.tile)
    has_depth = camera.depth is not None
    out_buf, frame = _frame_buffer(ctx, bufs["out"], oy + H, FW)
    f, r, u = camera.basis()
    nbeam_bytes = int(bufs["packed"].size)
    if len(seg.radius) and ks.prepass:
        cl.enqueue_copy(queue, bufs["beams"], bufs["packed"], byte_count=nbeam_bytes)
    cam_pos = [np.float32(x) for x in camera.position]
    extra = shader_args(ctx, ks, binding)
    queue_prepass(p.prg, queue, ks, bufs["beams"], bufs["ids"], len(seg.radius), cam_pos,
                  extra)
    args: list[Any] = [out_buf, np.int32(FW), np.int32(FH), np.int32(tiles_x),
                       np.int32(0), bufs["offsets"], bufs["items"], bufs["masks"], bufs["beams"],
                       bufs["ids"], np.int32(len(seg.radius)), bufs["depth"],
                       np.int32(has_depth), *cam_pos,
                       *[np.float32(x) for x in f], *[np.float32(x) for x in r],
                       *[np.float32(x) for x in u],
                       np.float32(np.tan(np.radians(camera.fov) / 2)), np.float32(FW / FH),
                       *_box_args(binding.medium, camera), bufs["lanes"], *extra]
    nan_buf = None
    if options.debug_nan:
        nan_report = np.array([-1, -1], dtype=np.int32)
        nan_buf = cl.Buffer(ctx, cl.mem_flags.READ_WRITE | cl.mem_flags.COPY_HOST_PTR,
                            hostbuf=nan_report)
        args.append(nan_buf)
    kern.set_args(*args)
    t_r = time.perf_counter()
    lane_counts = np.zeros((len(p.offsets) - 1) * ks.items_per_tile, np.int32)
    cl.enqueue_fill_buffer(queue, bufs["lanes"], np.int32(0), 0, lane_counts.nbytes)
    _launch_in_slices(ctx, queue, kern, p.offsets, ks.items_per_tile, options.progress,
                      p.launch, options.cancel)
    cl.enqueue_copy(queue, lane_counts, bufs["lanes"])
    out = _read_frame(queue, out_buf, frame, oy, H, FW)
    if FW != W:
        out = np.ascontiguousarray(out[:, ox:ox + W])
    t_render = time.perf_counter() - t_r
    stats: dict[str, Any] = {"backend": "opencl", "device": ctx.devices[0].name,
                             "segments": len(seg.radius), "pairs": p.pairs,
                             "tiles": -(-W // options.tile) * -(-H // options.tile),
                             "build_s": 0.0 if reused else p.build_s,
                             "bin_s": 0.0 if reused else p.bin_s,
                             "render_s": t_render, "total_s": time.perf_counter() - t0,
                             "fast_pairs": p.fast_pairs, "reused": reused,
                             "lanes": options.lanes, "layout": ks.layout,
                             "evaluated_lanes": int(lane_counts.sum(dtype=np.int64)),
                             "culled": p.culled,
                             "cull_error_bound": p.cull_bound}
    if nan_buf is not None:
        stats.update(_nan_report(queue, nan_buf, FW, (ox, oy)))
    return RenderResult(out, stats)


def _frame_buffer(ctx: Any, device_out: Any, rows: int, width: int
                  ) -> tuple[Any, np.ndarray | None]:
    """The kernel's output buffer for ``rows`` x ``width`` frame pixels and, on a CPU
    device, the host array it is made on (a fresh one per render, the image returned:
    no copy); elsewhere the prepared device buffer and None."""
    import pyopencl as cl
    if not _is_cpu(ctx.devices[0]):
        return device_out, None
    frame = np.zeros((rows, width, 3), np.float32)
    mf = cl.mem_flags
    return cl.Buffer(ctx, mf.WRITE_ONLY | mf.USE_HOST_PTR, hostbuf=frame), frame


def _read_frame(queue: Any, out_buf: Any, frame: np.ndarray | None, oy: int, h: int,
                width: int) -> np.ndarray:
    """Rows oy .. oy + h of the kernel's output (all queued work done first)."""
    import pyopencl as cl
    if frame is None:
        out = np.empty((h, width, 3), np.float32)
        cl.enqueue_copy(queue, out, out_buf, src_offset=oy * width * 3 * 4)
        queue.finish()
        return out
    mapped, _ = cl.enqueue_map_buffer(queue, out_buf, cl.map_flags.READ, 0, frame.shape,
                                      frame.dtype, is_blocking=True)
    try:
        # the map of a host-pointer buffer is that memory on the CPU devices seen so far;
        # where it is not, the mapped copy holds the image
        same = mapped.__array_interface__["data"][0] == frame.__array_interface__["data"][0]
        rows = frame[oy:] if same else np.array(mapped[oy:])
    finally:
        mapped.base.release(queue)
    queue.finish()
    return np.ascontiguousarray(rows) if oy else rows


def _frame_tiles(camera: Camera, tile: int, offsets: np.ndarray
                 ) -> tuple[np.ndarray, list[range]]:
    """A crop's per-tile list offsets (its own tile grid's) placed in its frame's tile grid,
    empty outside it, and the runs of frame tiles to launch (one per tile row); a whole
    frame's offsets as they are, and all its tiles.
    A crop must be whole tiles of the frame's grid (bar the frame's last row and column),
    so that each of its tiles is the frame's, with the same beams summed in order."""
    (ox, oy), (fw, fh) = camera.origin, camera.frame_size
    w, h = camera.width, camera.height
    if camera.window is None:
        return offsets, [range(len(offsets) - 1)]
    if ox % tile or oy % tile or (w % tile and ox + w != fw) or (h % tile and oy + h != fh):
        raise BeamslError(f"a {w} x {h} crop at ({ox}, {oy}) is not whole {tile} x {tile} "
                          f"render tiles of its {fw} x {fh} frame", "camera")
    tx, ty = -(-fw // tile), -(-fh // tile)
    lx, ly = -(-w // tile), -(-h // tile)
    counts = np.zeros((ty, tx), np.int64)
    counts[oy // tile:oy // tile + ly, ox // tile:ox // tile + lx] = \
        np.diff(offsets.astype(np.int64)).reshape(ly, lx)
    full = np.zeros(tx * ty + 1, np.int32)
    np.cumsum(counts.reshape(-1), out=full[1:])
    first = (oy // tile) * tx + ox // tile
    return full, [range(first + row * tx, first + row * tx + lx) for row in range(ly)]


def _box_args(medium: Any, camera: Camera) -> list[Any]:
    """The medium's box relative to the camera (in float64, then float32), for the
    kernel's medium_entry; (0, zeros) for a medium everywhere."""
    if medium.bounds is None:
        return [np.int32(0), *[np.float32(0.0)] * 6]
    cam = np.asarray(camera.position, dtype=np.float64)
    lo, hi = (np.asarray(b, dtype=np.float64) - cam for b in medium.bounds)
    return [np.int32(1), *[np.float32(x) for x in (*lo, *hi)]]


def _check_work_group(ctx: Any, kern: Any, ks: KernelSource, options: RenderOptions) -> None:
    """One tile is one work-group (the kernel shares each batch of the tile's beams across
    the group, PoCL balances tiles over its threads, and one binary serves every launch
    size): refuse a tile the device cannot run as one group."""
    import pyopencl as cl
    dev = ctx.devices[0]
    limit = min(dev.max_work_group_size, kern.get_work_group_info(
        cl.kernel_work_group_info.WORK_GROUP_SIZE, dev))
    if ks.items_per_tile > limit:
        raise BeamslError(f"a {options.tile}x{options.tile} tile at {options.lanes} lanes "
                          f"needs work-groups of {ks.items_per_tile}; {dev.name} allows "
                          f"{limit}: use a smaller tile or more lanes", "render")


def _segments(binding: Binding, beams: Beams, camera: Camera) -> tuple[Any, int, float]:
    """The camera-relative segments to render, with every declared attribute filled in,
    less those culled within ``cull_tolerance``; how many were culled, and the error bound."""
    seg = beams.segments(camera.position)
    seg.attributes.update(binding.attributes(seg))
    options = binding.options
    if options.cull_tolerance > 0 and not binding.shader.decl.outputs_written:
        from .culling import cull
        keep, bound = cull(seg, binding.medium, options.kernel, options.cull_tolerance)
        return _subset(seg, keep), len(seg.radius) - len(keep), bound
    return seg, 0, 0.0


def _tile_lists(seg: Any, camera: Camera, options: RenderOptions,
                depth_tmax: np.ndarray | None, block: tuple[int, int] | None = None
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray, int, int]:
    """Per-tile segment lists (CSR offsets and items, int32, FAST_BIT set on the pairs
    binning proved unclipped, with ``options.fast_path``), per item the uint64 mask of
    the tile's ``block``-sized blocks its segment may meet (for a kernel that takes them,
    ``KernelSource.block_masks``; else one zero), the pair count and the fast pairs'
    count; with binning off, empty lists (the kernel then pairs every segment with every
    tile, on the exact path)."""
    T = options.tile
    ntiles = -(-camera.width // T) * -(-camera.height // T)
    no_masks = np.zeros(1, dtype=np.uint64)
    if options.binning:
        bins = bin_segments(seg, camera, tile=T, depth_tmax=depth_tmax,
                            fast=options.fast_path, blocks=block)
        offsets = np.asarray(bins.tile_offsets, dtype=np.int32)
        items = np.asarray(bins.tile_items, dtype=np.int32)
        fast = 0
        if bins.tile_fast is not None:
            items = items | np.where(bins.tile_fast, np.int32(-FAST_BIT), np.int32(0))
            fast = int(bins.stats["fast_pairs"])
        masks = bins.tile_masks if bins.tile_masks is not None else no_masks
        return offsets, items, masks, int(offsets[-1]), fast
    return (np.zeros(ntiles + 1, dtype=np.int32), np.zeros(1, dtype=np.int32), no_masks,
            len(seg.radius) * ntiles, 0)


# work-items of device binning: enough for the device's cores to share the segments, few
# enough that their per-tile counts (work-items x tiles) stay small; (segments per item at
# least, items per compute unit at most) on a CPU, and on a GPU (many threads a unit)
_BIN_SHARE = {True: (64, 32), False: (8, 2048)}
_BIN_COUNT_CELLS = 1 << 24


def device_setup(ctx: Any, seg: Any) -> bool:
    """Whether the device makes the beam records and may bin (runtime/records.cl,
    binning.cl): float32 segments and float64 on the device (cl_khr_fp64: the host's set-up
    and bounds are in float64)."""
    return (all(getattr(seg, k).dtype == np.float32 for k in ("start", "direction", "length",
                                                             "radius"))
            and "cl_khr_fp64" in ctx.devices[0].extensions)


def device_binning(ctx: Any, options: RenderOptions, ks: KernelSource, seg: Any) -> bool:
    """Whether this render bins on the device (runtime/binning.cl): ``device_setup``, and
    the tile lists alone (binning on; no fast flags or block masks, only the host's)."""
    return (options.binning and not options.fast_path and not ks.block_masks
            and device_setup(ctx, seg))


_SETUP_KERNELS: dict[Any, tuple[Any, Any, Any]] = {}
# one set-up at a time: renders in other threads share these kernel objects (their
# arguments are the kernel's state)
_SETUP_LOCK = threading.Lock()


def _setup_kernels(ctx: Any) -> tuple[Any, Any, Any]:
    """The set-up kernels for ``ctx`` (runtime/binning.cl's two, runtime/records.cl's),
    built once (a kernel object also keeps pyopencl's generated argument setter)."""
    import pyopencl as cl
    from ..compiler.codegen import read_runtime
    if ctx not in _SETUP_KERNELS:
        defines = [f"-DBIN_REL_PAD={_REL_PAD!r}", f"-DBIN_POS_PAD={_POS_PAD!r}",
                   f"-DBIN_PIXEL_PAD={_PIXEL_PAD!r}", f"-DREC_ROWS={len(BEAM_ROWS)}",
                   *[f"-DREC_{name}={i}" for i, name in enumerate(BEAM_ROWS)]]
        prg = build_program(ctx, read_runtime("binning.cl") + read_runtime("records.cl"),
                            defines)
        _SETUP_KERNELS[ctx] = tuple(cl.Kernel(prg, name) for name in (  # type: ignore[assignment]
            "bsl_bin_count", "bsl_bin_fill", "bsl_pack_records"))
    return _SETUP_KERNELS[ctx]


def max_buffer_bytes(dev: Any) -> int:
    """The largest buffer ``dev`` allocates."""
    return int(dev.max_mem_alloc_size)


def bin_on_device(ctx: Any, queue: Any, seg: Any, camera: Camera, tile: int,
                  depth_tmax: np.ndarray | None) -> tuple[np.ndarray, Any, int]:
    """``binning.bin_segments``'s tile lists, computed on the device: the CSR offsets
    (int32, on the host: launches are sliced by them), a device buffer of the items and
    the pair count.  The lists equal the host's (tests/test_device_binning.py)."""
    import pyopencl as cl
    grid = _grid(camera, tile, depth_tmax)
    n = len(seg.radius)
    ntiles = grid.tiles_x * grid.tiles_y
    dev = ctx.devices[0]
    units = max(1, int(dev.max_compute_units))
    cpu = _is_cpu(dev)
    per_item, per_unit = _BIN_SHARE[cpu]
    groups = max(1, min(-(-n // per_item), per_unit * units, max(1, _BIN_COUNT_CELLS // ntiles)))
    # a CPU runs each item as its own task; a GPU groups them as it likes
    local = (1,) if cpu else None
    per = max(1, -(-n // groups))
    groups = max(1, -(-n // per))
    count, fill, _ = _setup_kernels(ctx)
    f, r, t = camera.basis()
    shift = np.asarray(seg.camera_position, dtype=np.float64) - camera.position
    k = camera.tan_half_fov
    (ox, oy), (fw, fh) = camera.origin, camera.frame_size
    has_far = grid.tile_far is not None
    mf = cl.mem_flags
    args: list[Any] = [
        _upload(ctx, np.asarray(seg.start, np.float32)),
        _upload(ctx, np.asarray(seg.direction, np.float32)),
        _upload(ctx, np.asarray(seg.length, np.float32)),
        _upload(ctx, np.asarray(seg.radius, np.float32)), np.int32(n), np.int32(per),
        *[np.float64(x) for x in (*shift, *r, *t, *f)], np.float64(k * camera.aspect),
        np.float64(k), np.float64(fw / 2), np.float64(fh / 2), np.float64(ox), np.float64(oy),
        np.int32(camera.width), np.int32(camera.height), np.int32(tile),
        np.int32(grid.tiles_x), np.int32(grid.tiles_y), np.float64(grid.far),
        *[_upload(ctx, np.asarray(a, np.float64)) for a in (grid.tx_a, grid.tx_b, grid.ty_a,
                                                           grid.ty_b)],
        np.int32(has_far),
        _upload(ctx, np.asarray(grid.tile_far if has_far else np.zeros(1), np.float64))]
    counts = np.empty((groups, ntiles), np.int32)
    counts_buf = cl.Buffer(ctx, mf.READ_WRITE, counts.nbytes)
    with _SETUP_LOCK:
        count.set_args(*args, counts_buf)
        cl.enqueue_nd_range_kernel(queue, count, (groups,), local)
        cl.enqueue_copy(queue, counts, counts_buf)
        queue.finish()
        per_tile = counts.sum(axis=0, dtype=np.int64)
        offsets = np.zeros(ntiles + 1, np.int64)
        np.cumsum(per_tile, out=offsets[1:])
        total = int(offsets[-1])
        if total > np.iinfo(np.int32).max:
            raise BeamslError(f"{total} beam-tile pairs exceed the int32 limit; use larger "
                              f"tiles or fewer beams", "binning")
        if 4 * total > max_buffer_bytes(dev):
            raise BeamslError(f"{total} beam-tile pairs need {format_bytes(4 * total)} in one "
                              f"buffer; {dev.name} allows "
                              f"{format_bytes(max_buffer_bytes(dev))}: use larger tiles or "
                              f"fewer beams", "binning")
        cursor = np.cumsum(counts, axis=0, dtype=np.int64)
        cursor -= counts
        cursor += offsets[None, :-1]
        cl.enqueue_copy(queue, counts_buf, cursor.astype(np.int32))
        items = cl.Buffer(ctx, mf.READ_WRITE, max(total, 1) * 4)
        fill.set_args(*args, counts_buf, items)
        cl.enqueue_nd_range_kernel(queue, fill, (groups,), local)
        queue.finish()
    return offsets.astype(np.int32), items, total


def _upload(ctx: Any, a: np.ndarray) -> Any:
    """A read-only device buffer of ``a`` (one element when ``a`` is empty).  On a CPU
    device it is ``a``'s own memory (the buffer keeps ``a`` alive), so the tile lists and
    beam records are not held twice; elsewhere a copy."""
    import pyopencl as cl
    a = np.ascontiguousarray(a)
    if a.size == 0:
        a = np.zeros(1, dtype=a.dtype)
    mf = cl.mem_flags
    share = mf.USE_HOST_PTR if _is_cpu(ctx.devices[0]) else mf.COPY_HOST_PTR
    return cl.Buffer(ctx, mf.READ_ONLY | share, hostbuf=a)


def shader_args(ctx: Any, ks: Any, binding: Binding,
                scene: Mapping[str, Any] | None = None) -> list[Any]:
    """The kernel arguments the shader itself needs, shared by the render kernel, the
    pre-pass and the generator kernel (``ks``: its KernelSource or GeneratorSource): its
    textures' texels and table, then its scalar (interactive) values, the scene's taken
    from ``scene`` (default: the binding's)."""
    extra: list[Any] = []
    if ks.iface.textures:
        tset = TextureSet()
        for name in ks.iface.textures:
            bt = binding.textures[name]
            tset.add(bt.texture, bt.wrap)
        table = tset.table
        extra += [_upload(ctx, tset.texels.astype(np.float32)), _upload(ctx, table[:, 0].copy()),
                  _upload(ctx, table[:, 1].copy()), _upload(ctx, table[:, 2].copy())]
    scene = binding.scene if scene is None else scene
    for ct, name, key in ks.iface.scalar_args:
        extra.append(_scalar(key, binding.values, scene, ct))
    return extra


def _launch_in_slices(ctx: Any, queue: Any, kern: Any, offsets: np.ndarray, per_tile: int,
                      progress: bool, spans: Sequence[range] | None = None,
                      cancel: Any = None) -> None:
    """Run ``kern`` over every tile, one work-group of ``per_tile`` items per tile, in
    slices of about SLICE_S seconds, so that the progress bar moves and a signal (Ctrl-C,
    SIGTERM) is acted on promptly: Python runs its handlers only between launches.  A tile
    costs its beam count plus one; the rate is measured as the render goes, not on the
    first slice, which also builds the kernel for its work-group size.  ``spans``: the
    runs of tiles to launch (default: all of them).  ``cancel`` (``is_set()``): checked
    before each slice, slices of SLICE_CANCEL_S, RenderCancelled once it is set."""
    import pyopencl as cl
    spans = [range(len(offsets) - 1)] if spans is None else spans
    cost = np.cumsum(np.diff(offsets).astype(np.float64) + 1.0)
    min_tiles = 4 * max(1, int(ctx.devices[0].max_compute_units))
    slice_s = SLICE_S if cancel is None else SLICE_CANCEL_S
    rate = 0.0
    launched = 0
    with Progress(sum(len(s) for s in spans), progress) as bar:
        for span in spans:
            done = span.start
            while done < span.stop:
                if cancel is not None and cancel.is_set():
                    queue.finish()
                    raise RenderCancelled()
                before = cost[done - 1] if done else 0.0
                end = int(np.searchsorted(cost, before + rate * slice_s, side="right"))
                end = min(span.stop, max(end, done + (min_tiles if rate else
                                                      max(min_tiles, 64))))
                kern.set_arg(4, np.int32(done))
                t_s = time.perf_counter()
                cl.enqueue_nd_range_kernel(queue, kern, ((end - done) * per_tile,),
                                           (per_tile,))
                queue.finish()
                if launched:
                    rate = (cost[end - 1] - before) / max(time.perf_counter() - t_s, 1e-4)
                launched += end - done
                done = end
                bar.update(launched)


def _nan_report(queue: Any, nan_buf: Any, width: int,
                origin: tuple[int, int] = (0, 0)) -> dict[str, Any]:
    """The first non-finite pixel (of the image: a crop's own, the kernel recording frame
    pixels ``width`` wide) and its segment, as the debug_nan kernel recorded them."""
    import pyopencl as cl
    rep = np.empty(2, dtype=np.int32)
    cl.enqueue_copy(queue, rep, nan_buf)
    queue.finish()
    if rep[0] < 0:
        return {}
    return {"nan_pixel": (int(rep[0] % width) - origin[0], int(rep[0] // width) - origin[1]),
            "nan_segment": int(rep[1])}


def queue_prepass(prg: Any, queue: Any, ks: KernelSource, beams_dev: Any, ids_dev: Any,
                  nbeams: int, cam_pos: list[Any], extra: list[Any]) -> None:
    """Enqueue ``bsl_beam_prepass`` (when the kernel has one) over every beam: it fills
    the beam records' per-beam shader values before ``bsl_render`` reads them."""
    import pyopencl as cl
    if not ks.prepass or nbeams == 0:
        return
    kern = cl.Kernel(prg, "bsl_beam_prepass")
    kern.set_args(beams_dev, ids_dev, np.int32(nbeams), *cam_pos, *extra)
    cl.enqueue_nd_range_kernel(queue, kern, (-(-nbeams // 64) * 64,), None)


def _subset(seg: Any, keep: np.ndarray) -> Any:
    import dataclasses
    fields = {f.name: getattr(seg, f.name) for f in dataclasses.fields(seg)}
    for k, v in fields.items():
        if isinstance(v, np.ndarray) and v.ndim >= 1 and len(v) == len(seg.radius) \
                and k != "camera_position":
            fields[k] = v[keep]
    fields["attributes"] = {k: v[keep] for k, v in seg.attributes.items()}
    return type(seg)(**fields)


def _scalar(key: str, values: Mapping[str, Any], scene: Mapping[str, Any], ct: str) -> Any:
    kind, _, name = key.partition(":")
    idx = None
    if name.endswith("]"):
        name, _, i = name[:-1].partition("[")
        idx = int(i)
    src = values if kind == "param" else scene
    v = np.asarray(src[name], dtype=np.float64).reshape(-1)
    x = v[idx if idx is not None else 0]
    return np.int32(x) if ct == "int" else np.float32(x)
