"""Signals and atomic outputs: SIGTERM, SIGINT and SIGKILL while rendering or writing leave
the previous file intact and no temporary behind (or one the next write removes), and the
process exits promptly with 143 / 130."""
from __future__ import annotations

import json
import os
import signal
import stat
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from beamsl.base import atomic
from beamsl.base.atomic import atomic_output, atomic_write_text, remove_stale_temps, temp_path
from beamsl.base.diagnostics import BeamslError
from beamsl.base.images import read_image, write_image

ROOT = Path(__file__).resolve().parent.parent

# Runs in a child: OpenImageIO's writer wrapped to announce each strip on stdout (and to
# take PAUSE seconds more per strip), and the renderer wrapped to announce the render.
PRELUDE = r"""
import sys, time
import OpenImageIO as oiio
import beamsl.renderer.interpreted as ri
from beamsl import cli

PAUSE = float(sys.argv.pop(1))

class Announced:
    def __init__(self, out):
        self.out = out
    def __getattr__(self, name):
        return getattr(self.out, name)
    def write_scanlines(self, *args):
        print("strip", args[0], flush=True)
        time.sleep(PAUSE)
        return self.out.write_scanlines(*args)

_create = oiio.ImageOutput.create
oiio.ImageOutput = type("ImageOutput", (),
                        {"create": staticmethod(lambda p: Announced(_create(p)))})
_render = ri.render_interp
def render_interp(*args, **kw):
    print("render", flush=True)
    return _render(*args, **kw)
ri.render_interp = render_interp
"""
CLI = PRELUDE + "sys.exit(cli.main())\n"
WRITE = PRELUDE + r"""
import numpy as np
from beamsl.base.atomic import install_signal_handlers
from beamsl.base.images import write_image
install_signal_handlers()
h, w = (int(x) for x in sys.argv[2:4])
write_image(sys.argv[1], np.random.default_rng(0).random((h, w, 3), dtype=np.float32),
            dtype="float")
print("done", flush=True)
"""


def _child(code: str, *args: object) -> subprocess.Popen:
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    # a child of a background job inherits SIGINT ignored; a terminal's Ctrl-C does not
    return subprocess.Popen([sys.executable, "-c", code, *map(str, args)], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))


def _wait_for(p: subprocess.Popen, word: str) -> list[str]:
    seen = []
    while True:
        line = p.stdout.readline()
        assert line, f"child ended before '{word}': {seen} {p.stderr.read()[-2000:]}"
        seen.append(line.strip())
        if line.startswith(word):
            return seen


def _finish(p: subprocess.Popen, sig: int) -> tuple[int, float, list[str], str]:
    t = time.perf_counter()
    p.send_signal(sig)
    try:
        out, err = p.communicate(timeout=20)
    except subprocess.TimeoutExpired:
        p.kill()
        raise AssertionError(f"the child ignored signal {sig}") from None
    return p.returncode, time.perf_counter() - t, out.split(), err


def _temps(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if atomic.TEMP_MARK in p.name)


def _scene(tmp_path: Path, size: int, count: int) -> Path:
    (tmp_path / "s.bsl").write_text("shader s() { fb = 0.5; }\n")
    scene = {"shader": "s.bsl",
             "camera": {"position": [0, 0, 5], "look_at": [0, 0, 0], "fov": 40,
                        "width": size, "height": size},
             "medium": {"sigma_s": [0.1, 0.1, 0.1], "sigma_a": [0, 0, 0]},
             "beams": {"generator": "spot", "position": [0, 1, 0], "direction": [0, -1, 0],
                       "cone_angle": 30, "power": [1, 1, 1], "count": count,
                       "radius": 0.05, "bounds": [[-3, -3, -3], [3, 3, 3]]}}
    path = tmp_path / "scene.json"
    path.write_text(json.dumps(scene))
    return path


@pytest.mark.parametrize("sig, status", [(signal.SIGTERM, 143), (signal.SIGINT, 130)])
def test_signal_while_the_cli_writes_keeps_the_old_file(tmp_path: Path, sig: int,
                                                        status: int) -> None:
    out = tmp_path / "out.exr"
    write_image(out, np.full((8, 8, 3), 0.25, np.float32))
    before = out.read_bytes()
    p = _child(CLI, 30, "render", _scene(tmp_path, 16, 20), "-o", out, "--backend", "interp")
    _wait_for(p, "strip")
    rc, latency, _, err = _finish(p, sig)
    assert rc == status, err
    assert latency < 5 and "Traceback" not in err
    assert ("interrupted" in err) == (sig == signal.SIGINT)
    assert out.read_bytes() == before and _temps(tmp_path) == []


@pytest.mark.parametrize("sig, status", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_signal_during_a_long_render_ends_it_promptly(tmp_path: Path, sig: int,
                                                      status: int) -> None:
    out = tmp_path / "out.exr"
    # minutes of float64 reference rendering; stopped a moment after it starts
    p = _child(CLI, 0, "render", _scene(tmp_path, 400, 3000), "-o", out, "--backend", "interp")
    _wait_for(p, "render")
    time.sleep(0.5)
    rc, latency, _, err = _finish(p, sig)
    assert rc == status, err
    assert latency < 5, latency
    assert not out.exists() and _temps(tmp_path) == []


def test_sigterm_is_handled_between_strips_of_a_long_write(tmp_path: Path) -> None:
    # one C++ call for the whole image would keep Python from running its handler until
    # the write ended: the signal must stop the write after a few of its 48 strips
    out = tmp_path / "big.exr"
    p = _child(WRITE, 0, out, 48 * 64, 2000)
    _wait_for(p, "strip")
    rc, _, lines, err = _finish(p, signal.SIGTERM)
    assert rc == 143, err
    assert "done" not in lines and lines.count("strip") < 40, lines
    assert not out.exists() and _temps(tmp_path) == []


def test_a_temp_left_by_sigkill_is_removed_by_the_next_write(tmp_path: Path) -> None:
    out = tmp_path / "k.exr"
    p = _child(WRITE, 30, out, 4, 4)
    _wait_for(p, "strip")
    p.kill()
    p.communicate(timeout=20)
    left = _temps(tmp_path)
    assert len(left) == 1 and left[0].startswith(f".k.exr.{p.pid}.") and not out.exists()
    (tmp_path / ".k.exr.12.notours.tmp.exr").write_bytes(b"x")  # not of our form: kept
    a = np.full((3, 5, 3), 0.75, np.float32)
    write_image(out, a)
    np.testing.assert_array_equal(read_image(out), a)
    assert _temps(tmp_path) == [".k.exr.12.notours.tmp.exr"]


def test_temp_names_and_what_counts_as_stale(tmp_path: Path) -> None:
    target = tmp_path / "x.cl"
    tmp = temp_path(target)
    assert tmp.parent == tmp_path and tmp.suffix == ".cl"
    assert tmp.name.startswith(f".x.cl.{os.getpid()}.") and atomic.TEMP_MARK in tmp.name
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True).stdout.strip()
    stale = tmp_path / f".x.cl.{dead}.0123456789ab.tmp.cl"
    live = tmp_path / f".x.cl.{os.getppid()}.0123456789ab.tmp.cl"  # a live process's
    other = tmp_path / f".y.cl.{dead}.0123456789ab.tmp.cl"  # another destination's
    for p in (stale, live, other):
        p.write_text("partial")
    assert remove_stale_temps(target) == [stale]
    assert live.exists() and other.exists()
    old = time.time() - 8 * 24 * 3600  # a week-old temp of a live pid: that pid was reused
    os.utime(live, (old, old))
    assert remove_stale_temps(target) == [live]


def test_atomic_output_success_failure_and_permissions(tmp_path: Path) -> None:
    target = tmp_path / "t.txt"
    atomic_write_text(target, "one")
    assert target.read_text() == "one"
    umask = os.umask(0o022)
    os.umask(umask)
    assert stat.S_IMODE(target.stat().st_mode) == 0o666 & ~umask  # not mkstemp's 0600
    with pytest.raises(KeyboardInterrupt):
        with atomic_output(target) as tmp:
            tmp.write_text("two, half written")
            raise KeyboardInterrupt
    with pytest.raises(BeamslError, match="cannot write beam file: disk full") as e:
        with atomic_output(target, "beam file") as tmp:
            raise OSError(28, "disk full")
    assert e.value.where == str(target)
    assert target.read_text() == "one" and _temps(tmp_path) == []
    with pytest.raises(BeamslError, match="cannot write file: No such file") as e:
        atomic_write_text(tmp_path / "missing" / "t.txt", "x")
    assert e.value.where == str(tmp_path / "missing" / "t.txt")
