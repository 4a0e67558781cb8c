"""beamsl's cache folder: where it is, PoCL's kernel cache kept tidy and bounded, and two
processes building the same kernel at once."""
from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from beamsl.base.paths import cache_dir, cache_subdir
from beamsl.renderer import pocl_cache

ROOT = Path(__file__).resolve().parent.parent


def test_cache_dir_honours_the_override_and_xdg(tmp_path: Path,
                                                monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    monkeypatch.delenv("BEAMSL_CACHE_DIR", raising=False)
    monkeypatch.delenv("XDG_CACHE_HOME", raising=False)
    assert cache_dir() == tmp_path / "home" / ".cache" / "beamsl"
    monkeypatch.setenv("XDG_CACHE_HOME", "relative/ignored")  # the XDG spec: ignore it
    assert cache_dir() == tmp_path / "home" / ".cache" / "beamsl"
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert cache_dir() == tmp_path / "xdg" / "beamsl"
    monkeypatch.setenv("BEAMSL_CACHE_DIR", str(tmp_path / "mine"))
    assert cache_dir() == tmp_path / "mine"
    mine = tmp_path / "mine" / "pocl"
    assert cache_subdir("pocl") == mine and mine.is_dir()
    (tmp_path / "file").write_text("")
    monkeypatch.setenv("BEAMSL_CACHE_DIR", str(tmp_path / "file"))
    assert cache_subdir("pocl") is None  # no cache rather than a failed render


def _file(path: Path, size: int, mtime: float) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(b"x" * size)
    os.utime(path, (mtime, mtime))
    return path


def _program(root: Path, name: str, size: int, used: float) -> Path:
    prog = root / name[:2] / name[2:]
    _file(prog / "program.bc", size, used)
    _file(prog / "bsl_render" / "64-1-1-goffs0-smallgrid" / "bsl_render.so", size, used)
    _file(prog / "last_accessed", 0, used)
    return prog


def test_tidy_removes_stale_temporaries_and_evicts_the_least_recently_used(
        tmp_path: Path) -> None:
    now = time.time()
    hour = 3600.0
    root = tmp_path / "pocl"
    old_marker = _file(root / "tempfile_Ab12Cd", 0, now - 120)
    new_marker = _file(root / "tempfile_Ef34Gh", 0, now - 5)  # a live process's
    old_build = _file(root / "tempfile_Ij56Kl.preproc.cl", 10, now - 2 * hour)
    new_build = _file(root / "tempfile_Mn78Op.bc", 10, now - 120)  # a long build's, kept
    half_written = _file(root / "AB" / ("C" * 38) / "program.bc_Qr90St.temp", 5,
                         now - 2 * hour)
    stranger = _file(root / "notes.txt", 0, now - 10 * hour)  # not PoCL's: never touched
    kib = 1024
    oldest = _program(root, "AB" + "C" * 38, 100 * kib, now - 5 * hour)
    older = _program(root, "AD" + "E" * 38, 100 * kib, now - 4 * hour)
    recent = _program(root, "PP" + "A" * 38, 100 * kib, now - 60)  # in use: spared
    report = pocl_cache.tidy(root, max_bytes=250 * kib, now=now, force_walk=True)
    assert not old_marker.exists() and not old_build.exists() and not half_written.exists()
    assert new_marker.exists() and new_build.exists() and stranger.exists()
    assert report.temps_removed == 3
    assert report.bytes_before == 600 * kib and report.bytes_after == 200 * kib
    assert report.programs_evicted == 2 and not oldest.exists() and not older.exists()
    assert recent.exists() and (recent / "program.bc").stat().st_size == 100 * kib
    assert [p.name for p in root.iterdir() if p.name.startswith("beamsl-evicted")] == []
    # the size walk runs at most every SWEEP_EVERY_S; the top-level sweep every time
    _file(root / "tempfile_Uv12Wx", 0, now - 120)
    again = pocl_cache.tidy(root, max_bytes=0, now=now + 1)
    assert again.bytes_before is None and again.temps_removed == 1 and recent.exists()


# Each child makes its context (so beamsl sets up and tidies the cache), says "ready",
# waits for the go file, then builds and runs one small program: both build at once.
BUILD = r"""
import os, sys, time
import numpy as np
import pyopencl as cl
from beamsl.renderer.opencl import build_program, get_context
ctx = get_context()
print("ready", flush=True)
while not os.path.exists(sys.argv[1]):
    time.sleep(0.002)
prg = build_program(ctx, "__kernel void k(__global float *a) "
                         "{ a[get_global_id(0)] = sqrt((float)get_global_id(0)); }")
q = cl.CommandQueue(ctx)
a = np.zeros(256, np.float32)
buf = cl.Buffer(ctx, cl.mem_flags.WRITE_ONLY, a.nbytes)
prg.k(q, a.shape, (64,), buf)
cl.enqueue_copy(q, a, buf)
q.finish()
print("sum", float(a.astype(np.float64).sum()), flush=True)
"""


def test_two_processes_build_the_same_kernel_into_a_fresh_cache(tmp_path: Path) -> None:
    cache, go = tmp_path / "cache", tmp_path / "go"
    env = {k: v for k, v in os.environ.items() if k != "POCL_CACHE_DIR"}
    env.update(BEAMSL_CACHE_DIR=str(cache), PYTHONPATH=str(ROOT))
    procs = [subprocess.Popen([sys.executable, "-c", BUILD, str(go)], env=env, text=True,
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE)
             for _ in range(2)]
    for p in procs:
        assert p.stdout.readline().strip() == "ready", p.stderr.read()
    go.touch()
    expected = float(np.sqrt(np.arange(256, dtype=np.float32)).astype(np.float64).sum())
    for p in procs:
        out, err = p.communicate(timeout=300)
        assert p.returncode == 0, err
        assert float(out.split()[-1]) == pytest.approx(expected, rel=1e-6)
    pocl = cache / "pocl"
    programs = [p for top in pocl.iterdir() if top.is_dir() for p in top.iterdir()]
    assert len(programs) == 1 and (programs[0] / "program.bc").stat().st_size > 0
    assert len(list(programs[0].glob("k/*/k.so"))) == 1
    # each process removed its empty LLVM marker at exit; PoCL left no other temporary
    assert [p.name for p in pocl.iterdir() if p.name.startswith("temp")] == []
