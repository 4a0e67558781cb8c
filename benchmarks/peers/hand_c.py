"""Build and call the hand-written OpenMP C peer (beams_omp.c) through ctypes.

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
from pathlib import Path
from typing import Any

import numpy as np

from beamsl.renderer.binning import beam_wedges

from . import Medium, PeerResult, as_beam_arrays, as_camera_rays

SOURCE = Path(__file__).with_name("beams_omp.c")
# 512-bit vectors where the CPU has them (gcc's -march=native stops at 256 by default):
# 1.4x on the pixel loop on AVX-512 Xeons.
_WIDE = ("-mprefer-vector-width=512",) if platform.machine() in ("x86_64", "AMD64") else ()
FLAGS = ("-O3", "-march=native", *_WIDE, "-fopenmp", "-fno-math-errno", "-shared", "-fPIC")
MAX_TILE = 64
BLOCK = 4  # beams_omp.c's pixel blocks

_lib: ctypes.CDLL | None = None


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


def _library() -> ctypes.CDLL:
    global _lib
    if _lib is None:
        lib = ctypes.CDLL(str(library_path()))
        f32 = np.ctypeslib.ndpointer(np.float32, flags="C_CONTIGUOUS")
        lib.beams_render.restype = ctypes.c_int
        lib.beams_render.argtypes = [
            ctypes.c_int, ctypes.c_int, ctypes.c_int, ctypes.c_int,
            f32, f32, ctypes.c_int64, ctypes.c_void_p, ctypes.c_void_p,
            f32, ctypes.c_int, ctypes.c_int, f32, ctypes.POINTER(ctypes.c_double)]
        _lib = lib
    return _lib


def render_hand_c(beams: Any, camera: Any, medium: Medium, tile_size: int = 16,
                  tile_offsets: np.ndarray | None = None,
                  tile_items: np.ndarray | None = None, threads: int = 0) -> PeerResult:
    """Equation 3 image (H,W,3) float32 from the C peer, and its kernel time in seconds.

    Tiles are ``tile_size`` square, row-major; ``tile_offsets`` (n_tiles+1) and
    ``tile_items`` (beam indices) are their CSR beam lists, or None for all beams in
    every tile.  ``threads`` 0 lets OpenMP choose.
    """
    b = as_beam_arrays(beams)
    cam = as_camera_rays(camera)
    height, width = cam.shape
    if not BLOCK <= tile_size <= MAX_TILE or tile_size % BLOCK:
        raise ValueError(f"tile_size must be a multiple of {BLOCK} in {BLOCK}..{MAX_TILE}, "
                         f"got {tile_size}")
    n_tiles = -(-width // tile_size) * -(-height // tile_size)
    rays = np.empty((4, height * width), np.float32)
    rays[:3] = cam.directions.reshape(-1, 3).T
    rays[3] = cam.tmax.reshape(-1)
    packed = np.empty((15, b.count), np.float32)
    rel = b.start - cam.position[None, :]  # camera-relative in float64 first
    packed[0:3] = rel.T
    packed[3:6] = b.direction.T
    packed[6] = b.length
    packed[7] = b.radius
    packed[8:11] = np.asarray(b.power, float).T
    normal, bound = beam_wedges(rel, b.direction, b.length, b.radius)
    packed[11:14] = normal.T
    packed[14] = bound
    med = np.concatenate([np.asarray(medium.sigma_s, float), medium.sigma_t,
                          [medium.g]]).astype(np.float32)
    offsets_ptr = items_ptr = None
    if (tile_offsets is None) != (tile_items is None):
        raise ValueError("give both tile_offsets and tile_items, or neither")
    if tile_offsets is not None:
        offsets = np.ascontiguousarray(tile_offsets, np.int64)
        items = np.ascontiguousarray(tile_items, np.int32)
        if offsets.shape != (n_tiles + 1,):
            raise ValueError(f"tile_offsets needs {n_tiles + 1} entries, got {offsets.shape}")
        if offsets[0] != 0 or offsets[-1] != items.shape[0] or np.any(np.diff(offsets) < 0):
            raise ValueError("tile_offsets must rise from 0 to len(tile_items)")
        if items.size and (items.min() < 0 or items.max() >= b.count):
            raise ValueError(f"tile_items must index the {b.count} beams")
        offsets_ptr, items_ptr = offsets.ctypes.data, items.ctypes.data
    out = np.zeros((height, width, 3), np.float32)
    seconds = ctypes.c_double(0.0)
    rc = _library().beams_render(width, height, tile_size, threads, rays, packed, b.count,
                                 offsets_ptr, items_ptr, med, medium.phase_code,
                                 medium.kernel_code, out, ctypes.byref(seconds))
    if rc != 0:
        raise RuntimeError(f"beams_render failed with code {rc}")
    return PeerResult(out, seconds.value)
