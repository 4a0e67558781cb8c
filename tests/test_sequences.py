"""Frame sequences (beamslc render --frames, beamsl.io.sequence): range and pattern parsing,
per-frame time and metadata, moving beams, determinism, --resume, an error at one frame,
and SIGINT / SIGTERM in the middle of a sequence."""
from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import OpenImageIO as oiio
import pytest

from beamsl.base import atomic
from beamsl.base.diagnostics import BeamslError
from beamsl.base.images import read_image, write_image
from beamsl.cli import main
from beamsl.io.sequence import (MAX_FRAME, FrameResult, check_pattern, format_frames,
                                frame_is_complete, frame_path, parse_frames, render_sequence)

ROOT = Path(__file__).resolve().parent.parent
W, H, FOV = 32, 24, 40.0
MOVER = ("generator mover() { start = P + vector(time, 0, 0); dir = vector(0, 1, 0); "
         "length = 1; radius = %s; power = color(1); }\n")


def _scene(folder: Path, radius: str = "0.1", **extra: object) -> Path:
    (folder / "mover.bsl").write_text(MOVER % radius)
    (folder / "r.bsl").write_text("shader r() { }\n")
    scene = {"shader": "r.bsl",
             "camera": {"position": [0, 0, 4], "look_at": [0, 0, 0], "fov": FOV,
                        "width": W, "height": H},
             "medium": {"sigma_s": 0.5, "sigma_a": 0.0},
             "beams": {"generator": "shader", "shader": "mover.bsl",
                       "emitter": {"type": "points", "points": [[0, 0, 0]]}}, **extra}
    path = folder / "scene.json"
    path.write_text(json.dumps(scene))
    return path


def _render(scene: Path, *args: str) -> int:
    return main(["render", str(scene), "--quiet", *args])


def _attrs(path: Path) -> dict:
    inp = oiio.ImageInput.open(str(path))
    assert inp is not None, oiio.geterror()
    spec = inp.spec()
    out = {a.name: a.value for a in spec.extra_attribs if a.name.startswith("beamsl:")}
    inp.close()
    return out


def _temps(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if atomic.TEMP_MARK in p.name)


def _frames_on_disk(folder: Path, prefix: str = "out.") -> list[int]:
    return sorted(int(p.name.split(".")[1]) for p in folder.glob(prefix + "*.exr"))


# -- frame ranges --------------------------------------------------------------------------

@pytest.mark.parametrize("text, frames", [
    ("10", [10]),
    ("1-5", [1, 2, 3, 4, 5]),
    ("1-10x3", [1, 4, 7, 10]),
    ("1-11x3", [1, 4, 7, 10]),          # the step need not land on the last frame
    ("1-240x2", list(range(1, 241, 2))),
    ("1-10,20,30-40x5", [*range(1, 11), 20, 30, 35, 40]),
    ("-5--1", [-5, -4, -3, -2, -1]),
    ("-2-2", [-2, -1, 0, 1, 2]),
    ("-7", [-7]),
    ("5-5", [5]),
    ("3x1", None),                      # a step needs a range
    ("5,1-3,2", [1, 2, 3, 5]),          # ascending, each frame once
    (" 1 - 4 x 2 , 9 ", [1, 3, 9]),     # spaces around the parts
    ("0", [0]),
])
def test_parse_frames(text: str, frames: list[int] | None) -> None:
    if frames is None:
        with pytest.raises(BeamslError, match="is not a frame or a range"):
            parse_frames(text)
    else:
        assert parse_frames(text) == frames


@pytest.mark.parametrize("text, message", [
    ("", "no frames given"),
    ("   ", "no frames given"),
    ("10-1", "the range '10-1' is reversed .*write 1-10"),
    ("-1--5", "the range '-1--5' is reversed"),
    ("1-10x0", "the step of '1-10x0' must be a whole number >= 1"),
    ("1-10x-2", "the step of '1-10x-2' must be"),
    ("1.5", "'1.5' is not a frame or a range"),
    ("1-2.5", "'1-2.5' is not a frame or a range"),
    ("a-b", "'a-b' is not a frame or a range"),
    ("1e3", "'1e3' is not a frame or a range"),
    ("1-", "'1-' is not a frame or a range"),
    ("1-10:2", "'1-10:2' is not a frame or a range"),
    ("1,,2", "the a entry between commas is empty"),
    (",1", "the first entry between commas is empty"),
    ("1,", "the last entry between commas is empty"),
    ("0-1000000", "lists more than 1,000,000 frames"),
    ("1-600000,1-600000", "lists more than 1,000,000 frames"),
    (f"{MAX_FRAME + 1}", f"frame {MAX_FRAME + 1} is out of range"),
    ("1-99999999999999999999", "is out of range"),
])
def test_parse_frames_refusals_name_the_flag_and_the_text(text: str, message: str) -> None:
    with pytest.raises(BeamslError, match=message) as e:
        parse_frames(text)
    assert e.value.message.startswith(f"--frames '{text}'")
    assert e.value.where is None


def test_parse_frames_limits_are_inclusive() -> None:
    assert len(parse_frames("1-1000000")) == 1_000_000
    assert parse_frames(f"-{MAX_FRAME},{MAX_FRAME}") == [-MAX_FRAME, MAX_FRAME]


@pytest.mark.parametrize("frames, text", [
    ([1, 3, 5], "1-5x2"),
    ([1, 2], "1-2"),
    ([1, 3], "1,3"),
    ([7], "7"),
    ([*range(1, 11), 20, 30, 35, 40], "1-10,20,30-40x5"),
    ([-5, -4, -3], "-5--3"),
])
def test_format_frames_reads_back(frames: list[int], text: str) -> None:
    assert format_frames(frames) == text
    assert parse_frames(text) == frames


# -- output patterns -----------------------------------------------------------------------

@pytest.mark.parametrize("pattern, frame, path", [
    ("out.####.exr", 1, "out.0001.exr"),
    ("out.####.exr", 12345, "out.12345.exr"),
    ("out.####.exr", -1, "out.-001.exr"),
    ("out.####.exr", -12, "out.-012.exr"),
    ("out.#.exr", 7, "out.7.exr"),
    ("out.#.exr", 123, "out.123.exr"),
    ("out.%04d.exr", 42, "out.0042.exr"),
    ("out.%d.exr", 42, "out.42.exr"),
    ("out.%06d.exr", -3, "out.-00003.exr"),
    ("out.$F4.exr", 9, "out.0009.exr"),
    ("out.$F.exr", 9, "out.9.exr"),
    ("out_${F3}_beauty.exr", 5, "out_005_beauty.exr"),
    ("shot/f####/beauty.exr", 2, "shot/f0002/beauty.exr"),
    ("100%%.####.png", 3, "100%.0003.png"),
])
def test_frame_path(pattern: str, frame: int, path: str) -> None:
    assert frame_path(pattern, frame) == path


@pytest.mark.parametrize("pattern, message", [
    ("out.exr", "needs one frame number in its name"),
    ("out.$FPS.exr", "needs one frame number"),      # another Houdini variable, not $F
    ("out.%%04d.exr", "needs one frame number"),      # %% is a literal %
    ("s##.####.exr", r"2 frame numbers \('##', '####'\)"),
    ("out.%04d.$F4.exr", "2 frame numbers"),
    ("out.%4d.exr", "'%4d' pads with spaces; write %04d"),
    ("out." + "#" * 33 + ".exr", "pads to 33 digits"),
    ("out.%0999999999d.exr", "pads to 999999999 digits"),
])
def test_bad_patterns(pattern: str, message: str) -> None:
    with pytest.raises(BeamslError, match=message):
        frame_path(pattern, 1)
    with pytest.raises(BeamslError, match=message) as e:
        check_pattern(pattern, what="-o")
    assert e.value.message.startswith("-o '")


def test_check_pattern_wants_an_image_extension() -> None:
    check_pattern("out.####.exr")
    with pytest.raises(BeamslError, match="-o 'out.####.txt': unknown image extension"):
        check_pattern("out.####.txt", what="-o")
    with pytest.raises(BeamslError, match="unknown image extension"):
        check_pattern("out.exr.####", what="-o")


def test_distinct_frames_give_distinct_files() -> None:
    frames = range(-1200, 1200)
    for pattern in ("a.#.exr", "a.####.exr", "a.%03d.exr", "a.$F2.exr"):
        assert len({frame_path(pattern, f) for f in frames}) == len(frames)


# -- rendering sequences -------------------------------------------------------------------

def _beam_x(t: float) -> float:
    """The column position (pixel edges at integers) where the beam at x = t projects."""
    return W / 2 + t / (4 * math.tan(math.radians(FOV / 2))) * (H / 2)


def test_sequence_writes_the_frames_with_their_time_and_metadata(tmp_path: Path) -> None:
    scene = _scene(tmp_path)
    out = tmp_path / "out.####.exr"
    assert _render(scene, "--frames", "1-5x2", "--fps", "4", "-o", str(out), "--float") == 0
    assert _frames_on_disk(tmp_path) == [1, 3, 5]
    assert _temps(tmp_path) == []
    centroids, peaks = [], []
    for f in (1, 3, 5):
        path = tmp_path / f"out.{f:04d}.exr"
        a = _attrs(path)
        assert a["beamsl:frame"] == f and isinstance(a["beamsl:frame"], int)
        assert a["beamsl:time"] == pytest.approx(f / 4, abs=0) and \
            np.float32(a["beamsl:time"]) == np.float32(f / 4)
        assert a["beamsl:fps"] == 4.0 and a["beamsl:frames"] == "1-5x2"
        assert a["beamsl:shader"] == "r" and a["beamsl:beams"] == 1
        img = read_image(path)
        assert img.shape == (H, W, 3) and np.isfinite(img).all()
        cols = img.sum(axis=(0, 2))
        assert cols.max() > 0.1
        centroids.append(float((cols * (np.arange(W) + 0.5)).sum() / cols.sum()))
        peaks.append(int(cols.argmax()))
    # the beam moved right by 0.5 world units every 2 frames: 4.12 pixels
    for f, c in zip((1, 3, 5), centroids):
        assert abs(c - _beam_x(f / 4)) < 0.25, (f, c, _beam_x(f / 4))
    assert peaks[0] < peaks[1] < peaks[2]
    assert all(abs(p + 0.5 - _beam_x(f / 4)) <= 1 for f, p in zip((1, 3, 5), peaks))


def test_default_fps_is_24_and_one_frame_is_a_sequence(tmp_path: Path) -> None:
    scene = _scene(tmp_path)
    assert _render(scene, "--frames", "12", "-o", str(tmp_path / "o.$F3.exr")) == 0
    a = _attrs(tmp_path / "o.012.exr")
    assert a["beamsl:frame"] == 12 and np.float32(a["beamsl:time"]) == np.float32(0.5)
    assert a["beamsl:fps"] == 24.0 and a["beamsl:frames"] == "12"
    assert sorted(p.name for p in tmp_path.glob("o.*")) == ["o.012.exr"]


def test_negative_frames_and_time(tmp_path: Path) -> None:
    scene = _scene(tmp_path)
    # argparse takes '-2--1' for an option unless it is joined to the flag with '='
    assert _render(scene, "--frames=-2--1", "--fps", "4", "-o",
                   str(tmp_path / "n.%04d.exr"), "--float") == 0
    assert _render(scene, "--frames", "-3", "--fps", "4", "-o",
                   str(tmp_path / "m.%04d.exr")) == 0
    assert _attrs(tmp_path / "m.-003.exr")["beamsl:frame"] == -3
    for f in (-2, -1):
        path = tmp_path / f"n.-00{-f}.exr"
        assert _attrs(path)["beamsl:frame"] == f
        assert np.float32(_attrs(path)["beamsl:time"]) == np.float32(f / 4)
        cols = read_image(path).sum(axis=(0, 2))
        c = (cols * (np.arange(W) + 0.5)).sum() / cols.sum()
        assert abs(c - _beam_x(f / 4)) < 0.25  # left of the centre


def test_same_frame_twice_is_bit_identical(tmp_path: Path) -> None:
    scene = _scene(tmp_path)
    for name in ("a", "b"):
        assert _render(scene, "--frames", "3", "--fps", "4", "-o",
                       str(tmp_path / f"{name}.####.exr"), "--float") == 0
    a, b = read_image(tmp_path / "a.0003.exr"), read_image(tmp_path / "b.0003.exr")
    assert a.max() > 0.01 and a.tobytes() == b.tobytes()
    # and the single-frame path with the same time and frame gives the same pixels
    assert _render(scene, "--time", "0.75", "--frame", "3", "-o", str(tmp_path / "c.exr"),
                   "--float") == 0
    assert read_image(tmp_path / "c.exr").tobytes() == a.tobytes()
    assert "beamsl:frame" not in _attrs(tmp_path / "c.exr")


def test_resume_skips_complete_frames_and_redoes_the_others(tmp_path: Path,
                                                            capsys) -> None:
    scene = _scene(tmp_path)
    pattern = str(tmp_path / "out.####.exr")
    args = ("--frames", "1-4", "--fps", "4", "-o", pattern, "--float")
    assert _render(scene, *args) == 0
    paths = {f: tmp_path / f"out.{f:04d}.exr" for f in range(1, 5)}
    pixels = {f: read_image(p) for f, p in paths.items()}
    # frame 2 truncated to half its size, frame 3 the wrong size, frame 4 another frame's
    data = paths[2].read_bytes()
    paths[2].write_bytes(data[:len(data) // 2])
    write_image(paths[3], np.zeros((16, 16, 3), np.float32), {"frame": 3}, dtype="float")
    paths[4].write_bytes(paths[1].read_bytes())
    assert not frame_is_complete(paths[2], 2, W, H)
    assert not frame_is_complete(paths[3], 3, W, H)
    assert not frame_is_complete(paths[4], 4, W, H)
    assert frame_is_complete(paths[1], 1, W, H)
    assert not frame_is_complete(paths[1], 1, W, H + 1)
    before = paths[1].stat()
    capsys.readouterr()
    assert main(["render", str(scene), *args, "--resume"]) == 0
    err = capsys.readouterr().err
    assert "frame 1: exists, skipped" in err
    for f in (2, 3, 4):
        assert f"frame {f}: wrote {paths[f]} (" in err and "replaced an incomplete" in err
    assert "sequence 1-4: 4 frames, wrote 3, skipped 1" in err
    after = paths[1].stat()
    assert (after.st_mtime_ns, after.st_ino) == (before.st_mtime_ns, before.st_ino)
    for f in range(1, 5):
        assert frame_is_complete(paths[f], f, W, H)
        assert read_image(paths[f]).tobytes() == pixels[f].tobytes()
    assert _temps(tmp_path) == []
    # without --resume every frame is written again
    assert _render(scene, *args) == 0
    assert paths[1].stat().st_ino != before.st_ino


def test_resume_with_png_frames(tmp_path: Path, capsys) -> None:
    scene = _scene(tmp_path)
    pattern = str(tmp_path / "p.##.png")
    assert _render(scene, "--frames", "1-2", "-o", pattern) == 0
    assert _attrs(tmp_path / "p.02.png")["beamsl:frame"] == "2"  # PNG keeps text
    (tmp_path / "p.01.png").write_bytes((tmp_path / "p.01.png").read_bytes()[:100])
    capsys.readouterr()
    assert main(["render", str(scene), "--frames", "1-2", "-o", pattern, "--resume"]) == 0
    err = capsys.readouterr().err
    assert "frame 1: wrote" in err and "frame 2: exists, skipped" in err
    assert frame_is_complete(tmp_path / "p.01.png", 1, W, H)


def test_an_error_at_one_frame_stops_there_and_keeps_the_frames_before(
        tmp_path: Path) -> None:
    scene = _scene(tmp_path, radius="time > 2.5 ? -1 : 0.1")
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    r = subprocess.run([sys.executable, "-m", "beamsl.cli", "render", str(scene), "--frames",
                        "1-5", "--fps", "1", "-o", str(tmp_path / "out.####.exr")],
                       env=env, capture_output=True, text=True, timeout=300)
    assert r.returncode == 1, r.stderr
    assert "Traceback" not in r.stderr
    assert "error: frame 3: generator 'mover': particle 0: 'radius' must be > 0 (-1)" \
        in r.stderr
    assert "frame 2: wrote" in r.stderr and "stopped at frame 3: wrote 2, skipped 0" \
        in r.stderr
    assert _frames_on_disk(tmp_path) == [1, 2]
    assert all(frame_is_complete(tmp_path / f"out.000{f}.exr", f, W, H) for f in (1, 2))
    assert _temps(tmp_path) == []


def test_flags_that_conflict_or_lack_a_sequence(tmp_path: Path, capsys) -> None:
    scene = _scene(tmp_path)
    out = str(tmp_path / "o.####.exr")
    cases = [
        (["--frames", "1-3", "--time", "2", "-o", out], "beamslc: error: --time cannot be "
         "used with --frames"),
        (["--frames", "1-3", "--frame", "2", "-o", out], "--frame cannot be used with"),
        (["--fps", "30", "-o", str(tmp_path / "x.exr")], "--fps applies to sequences"),
        (["--resume", "-o", str(tmp_path / "x.exr")], "--resume applies to sequences"),
        (["--frames", "3-1", "-o", out], "beamslc: error: --frames '3-1': the range"),
        (["--frames", "1-3", "-o", str(tmp_path / "x.exr")], "error: -o '"),
        (["--frames", "1-3", "-o", str(tmp_path / "missing" / "o.#.exr")],
         "output folder '" + str(tmp_path / "missing") + "' does not exist"),
        (["--frames", "1-3", "--confine"], "give -o OUT.####.exr (with --confine"),
    ]
    for extra, message in cases:
        capsys.readouterr()
        assert main(["render", str(scene), *extra]) == 1, extra
        err = capsys.readouterr().err
        assert message in err, (extra, err)
    assert list(tmp_path.glob("*.exr")) == []
    for bad in ("0", "-24", "nan", "inf", "x"):
        with pytest.raises(SystemExit) as e:
            main(["render", str(scene), "--frames", "1", "--fps", bad, "-o", out])
        assert e.value.code == 2


def test_the_scenes_output_is_the_pattern_without_o(tmp_path: Path, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)
    scene = _scene(tmp_path, output="seq.####.exr")
    assert _render(scene, "--frames", "4-5") == 0
    assert sorted(p.name for p in tmp_path.glob("seq.*")) == ["seq.0004.exr", "seq.0005.exr"]
    plain = _scene(tmp_path, output="plain.exr")
    assert _render(plain, "--frames", "4-5") == 1
    assert not list(tmp_path.glob("plain*"))


def test_python_api(tmp_path: Path) -> None:
    scene = _scene(tmp_path)
    seen: list[FrameResult] = []
    loads: list[int] = []
    res = render_sequence(scene, [5, 1, 3, 1], tmp_path / "py.####.exr", fps=4, quiet=True,
                          dtype="float", on_frame=seen.append,
                          on_scene=lambda f, s: loads.append(f))
    assert [r.frame for r in res] == [1, 3, 5] and seen == res and loads == [1, 3, 5]
    assert [r.status for r in res] == ["written"] * 3
    assert [r.time for r in res] == [0.25, 0.75, 1.25]
    assert res[1].path == str(tmp_path / "py.0003.exr") and res[1].seconds > 0
    assert _attrs(tmp_path / "py.0003.exr")["beamsl:frames"] == "1-5x2"
    again = render_sequence(scene, "1-5x2", tmp_path / "py.####.exr", fps=4, quiet=True,
                            resume=True)
    assert [r.status for r in again] == ["skipped"] * 3
    writes: list[tuple[str, dict]] = []
    render_sequence(scene, "7", tmp_path / "w.#.exr", fps=2, quiet=True,
                    write=lambda p, rgb, meta, dtype: writes.append((p, meta)))
    assert writes[0][0] == str(tmp_path / "w.7.exr") and writes[0][1]["time"] == 3.5
    assert writes[0][1]["frame"] == 7 and not (tmp_path / "w.7.exr").exists()
    with pytest.raises(BeamslError, match="sets render.time"):
        render_sequence(scene, "1", tmp_path / "x.#.exr", overrides={"render": {"time": 1}})
    with pytest.raises(BeamslError, match="fps must be a finite number > 0"):
        render_sequence(scene, "1", tmp_path / "x.#.exr", fps=float("inf"))
    with pytest.raises(BeamslError, match="is not a whole number"):
        render_sequence(scene, [1.5], tmp_path / "x.#.exr")
    with pytest.raises(BeamslError, match="frame 1: boom") as e:
        render_sequence(scene, "1-3", tmp_path / "e.#.exr", quiet=True,
                        on_render=lambda f, s, r: (_ for _ in ()).throw(
                            BeamslError("boom", "here")))
    assert e.value.where == "here" and not list(tmp_path.glob("e.*"))


# -- interruption --------------------------------------------------------------------------

@pytest.mark.parametrize("sig, status", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_a_signal_mid_sequence_leaves_only_complete_frames(tmp_path: Path, sig: int,
                                                           status: int) -> None:
    scene = _scene(tmp_path)
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    # a background job's child inherits SIGINT ignored; a terminal's Ctrl-C does not
    p = subprocess.Popen([sys.executable, "-m", "beamsl.cli", "render", str(scene),
                          "--frames", "1-2000", "-o", str(tmp_path / "out.####.exr")],
                         env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        deadline = time.monotonic() + 240
        while not (tmp_path / "out.0001.exr").exists():
            assert p.poll() is None, p.communicate()[1][-2000:]
            assert time.monotonic() < deadline, "no frame written in 240 s"
            time.sleep(0.02)
        p.send_signal(sig)
        _, err = p.communicate(timeout=60)
    finally:
        if p.poll() is None:
            p.kill()
            p.communicate()
    assert p.returncode == status, err
    assert "Traceback" not in err
    assert ("beamslc: interrupted" in err) == (sig == signal.SIGINT)
    done = _frames_on_disk(tmp_path)
    assert done == list(range(1, len(done) + 1)) and 1 <= len(done) < 2000, done
    for f in done:
        assert frame_is_complete(tmp_path / f"out.{f:04d}.exr", f, W, H)
    assert _temps(tmp_path) == []
    assert f"stopped at frame {len(done) + 1}: wrote {len(done)}, skipped 0" in err \
        or f"stopped at frame {len(done)}: wrote {len(done) - 1}, skipped 0" in err, err


def test_resume_with_layers_skips_layered_frames(tmp_path: Path, capsys) -> None:
    """A layered EXR holds the beauty and its layers' channels: resume counts them all, so
    a complete layered frame is skipped and one written without the layers is not."""
    scene = _scene(tmp_path)
    pattern = str(tmp_path / "l.####.exr")
    args = ("--frames", "1-2", "-o", pattern, "--layers", "beams,Z")
    assert _render(scene, *args) == 0
    plain = tmp_path / "l.0002.exr"
    assert _render(scene, "--frames", "2", "-o", pattern) == 0  # frame 2 without layers
    capsys.readouterr()
    assert main(["render", str(scene), *args, "--resume"]) == 0
    err = capsys.readouterr().err
    assert "frame 1: exists, skipped" in err
    assert "frame 2: wrote" in err and "replaced an incomplete" in err
    assert frame_is_complete(plain, 2, W, H, channels=3 + 3 + 1)
