"""Build and call the hand-written OpenMP C peer (beams_omp.c) through ctypes: the whole
render (camera rays, binning by exact capsule bounds narrowed row by row, 8-lane AVX2
evaluation), timed inside the library.

The library is compiled once per source/flags/compiler into a cache folder
(``$BEAMSL_PEER_CACHE``, else ``<tmp>/beamsl-peers``).  ``-fno-math-errno`` is added to
the usual flags: without it gcc will not vectorise ``sqrtf``; it changes no result.
Check what gcc vectorised with ``vectorization_report()``.
"""
from __future__ import annotations

import ctypes
import hashlib
import os
import platform
import shutil
import subprocess
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from . import Medium, as_beam_arrays

SOURCE = Path(__file__).with_name("beams_omp.c")
FLAGS = ("-O3", "-march=native", "-fopenmp", "-fno-math-errno", "-shared", "-fPIC")


def compiler() -> str:
    """Path of gcc; RuntimeError when there is none."""
    cc = shutil.which(os.environ.get("CC", "gcc")) or shutil.which("gcc")
    if cc is None:
        raise RuntimeError("the hand-written C peer needs gcc on PATH")
    return cc


def cache_dir() -> Path:
    """Where compiled peers are kept."""
    root = os.environ.get("BEAMSL_PEER_CACHE") or os.path.join(tempfile.gettempdir(),
                                                                "beamsl-peers")
    path = Path(root)
    path.mkdir(parents=True, exist_ok=True)
    return path


def _cpu() -> str:
    """What -march=native depends on, so a cached build never runs on another CPU."""
    try:
        with open("/proc/cpuinfo") as f:
            return "".join(line for line in f if line.startswith(("model name", "flags")))
    except OSError:
        return platform.processor()


def library_path() -> Path:
    """Build beams_omp.c (if this source and compiler have not been built yet)."""
    cc = compiler()
    version = subprocess.run([cc, "--version"], capture_output=True, text=True).stdout
    key = hashlib.sha256("\0".join([SOURCE.read_text(), *FLAGS, version, _cpu()]).encode())
    target = cache_dir() / f"beams_omp-{key.hexdigest()[:16]}.so"
    if target.exists():
        return target
    fd, tmp = tempfile.mkstemp(suffix=".so", dir=target.parent)
    os.close(fd)
    proc = subprocess.run([cc, *FLAGS, "-o", tmp, str(SOURCE), "-lm"],
                          capture_output=True, text=True)
    if proc.returncode != 0:
        os.unlink(tmp)
        raise RuntimeError(f"gcc failed on {SOURCE}:\n{proc.stderr}")
    os.replace(tmp, target)
    return target


def vectorization_report() -> list[str]:
    """gcc's ``-fopt-info-vec-optimized`` lines for beams_omp.c (what it vectorised)."""
    with tempfile.TemporaryDirectory() as tmp:
        proc = subprocess.run([compiler(), *FLAGS, "-fopt-info-vec-optimized", "-o",
                               os.path.join(tmp, "probe.so"), str(SOURCE)],
                              capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f"gcc failed on {SOURCE}:\n{proc.stderr}")
    return [line for line in proc.stderr.splitlines() if "vectorized" in line]


_lib: ctypes.CDLL | None = None


def _library() -> ctypes.CDLL:
    global _lib
    if _lib is None:
        lib = ctypes.CDLL(str(library_path()))
        f32 = np.ctypeslib.ndpointer(np.float32, flags="C_CONTIGUOUS")
        f64 = np.ctypeslib.ndpointer(np.float64, flags="C_CONTIGUOUS")
        i64 = np.ctypeslib.ndpointer(np.int64, flags="C_CONTIGUOUS")
        i32 = np.ctypeslib.ndpointer(np.int32, flags="C_CONTIGUOUS")
        lib.beams_render.restype = ctypes.c_int
        lib.beams_render.argtypes = [ctypes.c_int, ctypes.c_int, f64, f32, f32, ctypes.c_int64,
                                     f32, ctypes.c_int, ctypes.c_int, ctypes.c_int, f32, f64,
                                     i64]
        lib.wedge_blocks.restype = ctypes.c_int64
        lib.wedge_blocks.argtypes = [ctypes.c_int, ctypes.c_int, ctypes.c_int, ctypes.c_int,
                                     ctypes.c_int, f64, i64, i32, f32, ctypes.c_int]
        _lib = lib
    return _lib


@dataclass
class HandCResult:
    """The C peer's image (H, W, 3) float32 and what its render did.  Times are seconds
    measured inside the library: ``seconds`` is the whole render (rays and per-beam set-up,
    binning, evaluation); lanes count 8-wide vector evaluations times 8 (plus one per lane
    of the scalar build), hits the (pixel, beam) pairs with a sample."""

    image: np.ndarray
    seconds: float
    setup_s: float
    bin_s: float
    eval_s: float
    pairs: int
    lanes: int
    hits: int
    exact_lanes: int
    culled: int


def _camera_array(camera: Any) -> np.ndarray:
    if getattr(camera, "depth", None) is not None or getattr(camera, "window", None) is not None:
        raise ValueError("the C peer renders whole frames with rays to infinity (no depth "
                         "image, no crop)")
    f, r, t = camera.basis()
    return np.array([*f, *r, *t, camera.tan_half_fov, camera.aspect], np.float64)


def render_hand_c(beams: Any, camera: Any, medium: Medium, threads: int = 0) -> HandCResult:
    """Equation 3 through the physical shader (beamsl's estimate, clipped chords included)
    for straight ``beams`` seen by a beamsl ``camera``, in a medium filling space.
    ``threads`` 0 lets OpenMP choose."""
    b = as_beam_arrays(beams)
    cam = _camera_array(camera)
    packed = np.empty((b.count, 8), np.float32)
    packed[:, 0:3] = b.start - np.asarray(camera.position, float)[None, :]  # float64 first
    packed[:, 3:6] = b.direction
    packed[:, 6] = b.length
    packed[:, 7] = b.radius
    power = np.ascontiguousarray(b.power, np.float32)
    med = np.concatenate([np.asarray(medium.sigma_s, float), medium.sigma_t,
                          [medium.g]]).astype(np.float32)
    out = np.empty((camera.height, camera.width, 3), np.float32)
    times = np.zeros(4, np.float64)
    counts = np.zeros(5, np.int64)
    rc = _library().beams_render(camera.width, camera.height, cam, packed, power, b.count, med,
                                 medium.phase_code, medium.kernel_code, threads, out, times,
                                 counts)
    if rc != 0:
        raise RuntimeError(f"beams_render failed with code {rc} (out of memory)")
    return HandCResult(out, float(times[3]), float(times[0]), float(times[1]), float(times[2]),
                       *(int(c) for c in counts))


def wedge_lanes(camera: Any, tile: int, block: tuple[int, int], tile_offsets: np.ndarray,
                tile_items: np.ndarray, wedges: np.ndarray, threads: int = 0) -> int:
    """Lanes a kernel shading ``block`` (w, h) pixel blocks evaluates over these tile lists
    when it skips the blocks that fail the wedge test (``wedges`` (M, 4): normal, bound):
    the host-side model of beamsl's work."""
    bw, bh = block
    if tile % bw or tile % bh:
        raise ValueError(f"tile {tile} is not whole {bw}x{bh} blocks")
    offsets = np.ascontiguousarray(tile_offsets, np.int64)
    items = np.ascontiguousarray(tile_items, np.int32)
    blocks = _library().wedge_blocks(camera.width, camera.height, tile, bw, bh,
                                     _camera_array(camera), offsets, items,
                                     np.ascontiguousarray(wedges, np.float32), threads)
    return int(blocks) * bw * bh
