"""The render progress bar: drawn on a terminal only, never into a log or a pipe."""
from __future__ import annotations

import fcntl
import io
import json
import os
import pty
import struct
import subprocess
import sys
import termios
from pathlib import Path

from beamsl.renderer.progress import Progress

ROOT = Path(__file__).resolve().parent.parent


class _Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def _drive(file: io.StringIO, enabled: bool = True) -> str:
    with Progress(5, enabled, delay=0, file=file) as bar:
        for done in range(1, 6):
            bar.update(done)
    return file.getvalue()


def test_progress_draws_on_a_terminal_only(tmp_path: Path) -> None:
    shown = _drive(_Terminal())
    assert "rendering" in shown and "5/5" in shown
    assert _drive(io.StringIO()) == ""
    assert _drive(_Terminal(), enabled=False) == ""
    master, slave = pty.openpty()  # a real terminal, 100 columns wide
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 100, 0, 0))
    with os.fdopen(slave, "w") as term, open(tmp_path / "log.txt", "w") as log:
        for f in (term, log):
            with Progress(5, True, delay=0, file=f) as bar:
                bar.update(5)
    seen = os.read(master, 65536)
    os.close(master)
    assert b"rendering" in seen and b"100%" in seen
    assert (tmp_path / "log.txt").read_text() == ""


def test_a_render_logs_no_progress_lines(tmp_path: Path) -> None:
    # a float64 reference render of about two seconds: past the bar's one-second delay
    (tmp_path / "s.bsl").write_text("shader s() { fb = 0.5; }\n")
    scene = {"shader": "s.bsl",
             "camera": {"position": [0, 0, 5], "look_at": [0, 0, 0], "fov": 40,
                        "width": 96, "height": 96},
             "medium": {"sigma_s": [0.1, 0.1, 0.1], "sigma_a": [0, 0, 0]},
             "beams": {"generator": "spot", "position": [0, 1, 0], "direction": [0, -1, 0],
                       "cone_angle": 30, "power": [1, 1, 1], "count": 300, "radius": 0.05,
                       "bounds": [[-3, -3, -3], [3, 3, 3]]}}
    (tmp_path / "scene.json").write_text(json.dumps(scene))
    log = tmp_path / "log.txt"
    with open(log, "w") as f:
        r = subprocess.run([sys.executable, "-m", "beamsl.cli", "render",
                            str(tmp_path / "scene.json"), "-o", str(tmp_path / "o.exr"),
                            "--backend", "interp"], env=dict(os.environ, PYTHONPATH=str(ROOT)),
                           stderr=f, timeout=120)
    text = log.read_text()
    assert r.returncode == 0, text
    assert "wrote" in text and "rendering" not in text and "\r" not in text
