"""Frame sequences: frame ranges, output patterns, and the per-frame render loop behind
``beamslc render --frames`` (docs/sequences.md).

Each frame reloads the scene with ``render.time = frame / fps`` and ``render.frame =
frame``, so generator shaders that read ``time`` and ``frame`` move their beams; the same
frame gives the same image.  Every image is written atomically (beamsl.base.atomic), so a
failed or interrupted sequence leaves the frames finished before it, complete, and no
partial file or temporary.
"""
from __future__ import annotations

import json
import math
import operator
import os
import re
import stat
import sys
import time
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any, Callable, Iterable, Mapping

from ..base.diagnostics import BeamslError, CompileError, show
from ..base.images import image_format, write_image
from ..base.inputs import MAX_IMAGE_FILE_BYTES, UNCONFINED, FileAccess

MAX_FRAMES = 1_000_000   # frames one --frames text may list (a frame listed twice counts twice)
MAX_FRAME = 2 ** 24      # |frame| at most this: the 'frame' global is a float32, exact up to it
MAX_PADDING = 32         # digits of zero padding a frame token may ask for
DEFAULT_FPS = 24.0
CHANNELS = 3             # the renderer's images are RGB

_EXAMPLES = "e.g. 1-240, 1-240x2, 10, 1-10,20,30-40x5, -5--1"
_RANGE = re.compile(r"(-?\d+)(?:\s*-\s*(-?\d+)(?:\s*x\s*(-?\d+))?)?")
# a frame token: a run of '#', printf %d / %0Nd (and %Nd, refused), Houdini $F / $FN /
# ${F} / ${FN} (not $F followed by more of a variable name, such as $FPS), or %% (a '%')
_TOKEN = re.compile(r"#+|%%|%(0?)(\d*)d|\$\{F(\d?)\}|\$F(\d?)(?![A-Za-z0-9_])")


# -- frame ranges --------------------------------------------------------------------------

def _number(digits: str, text: str, what: str) -> int:
    if len(digits.lstrip("-")) > len(str(MAX_FRAME)):
        raise BeamslError(f"{what} {show(text, 60)}: frame {show(digits)} is out of range "
                          f"(frames are whole numbers from -{MAX_FRAME} to {MAX_FRAME})")
    n = int(digits)
    if abs(n) > MAX_FRAME:
        raise BeamslError(f"{what} {show(text, 60)}: frame {n} is out of range (frames are "
                          f"whole numbers from -{MAX_FRAME} to {MAX_FRAME})")
    return n


def parse_frames(text: str, *, what: str = "--frames") -> list[int]:
    """The frames a range text lists, ascending, each once.

    Comma-separated entries, each ``N`` (one frame), ``FIRST-LAST`` (both included) or
    ``FIRST-LASTxSTEP`` (every STEP-th frame from FIRST, ending at or before LAST), with
    whole, possibly negative, numbers: ``1-240``, ``1-240x2``, ``1-10,20,30-40x5``,
    ``-5--1``.  Spaces around the parts are allowed.  An empty text or entry, a reversed
    range (``10-1``), a step below 1, a frame beyond +-MAX_FRAME, more than MAX_FRAMES
    frames listed, or anything else is a BeamslError naming ``what`` and the text.
    """
    if not isinstance(text, str):
        raise BeamslError(f"{what}: needs a text such as '1-240x2', got {type(text).__name__}")
    shown = show(text, 60)
    if not text.strip():
        raise BeamslError(f"{what} {shown}: no frames given ({_EXAMPLES})")
    frames: set[int] = set()
    listed = 0
    for n, entry in enumerate(text.split(",")):
        item = entry.strip()
        if not item:
            where = "first" if n == 0 else "last" if n == text.count(",") else "a"
            raise BeamslError(f"{what} {shown}: the {where} entry between commas is empty")
        m = _RANGE.fullmatch(item)
        if m is None:
            raise BeamslError(f"{what} {shown}: {show(item, 40)} is not a frame or a range "
                              f"(N, FIRST-LAST or FIRST-LASTxSTEP, whole numbers; "
                              f"{_EXAMPLES})")
        first = _number(m[1], text, what)
        last = first if m[2] is None else _number(m[2], text, what)
        step = 1
        if m[3] is not None:
            step = int(m[3]) if len(m[3].lstrip("-")) <= 12 else 0
            if step < 1:
                raise BeamslError(f"{what} {shown}: the step of {show(item, 40)} must be a "
                                  f"whole number >= 1")
        if last < first:
            raise BeamslError(f"{what} {shown}: the range {show(item, 40)} is reversed (its "
                              f"first frame comes after its last; write {last}-{first})")
        listed += (last - first) // step + 1
        if listed > MAX_FRAMES:
            raise BeamslError(f"{what} {shown}: lists more than {MAX_FRAMES:,} frames")
        frames.update(range(first, last + 1, step))
    return sorted(frames)


def format_frames(frames: Iterable[int]) -> str:
    """A short range text for ``frames`` (sorted, each once) that parse_frames reads back:
    ``[1, 3, 5, 6, 10]`` -> ``'1-5x2,6,10'``."""
    fs = sorted(set(int(f) for f in frames))
    out: list[str] = []
    i = 0
    while i < len(fs):
        j = i + 1
        if j < len(fs):
            step = fs[j] - fs[i]
            while j + 1 < len(fs) and fs[j + 1] - fs[j] == step:
                j += 1
            if j - i >= 2 or step == 1:
                out.append(f"{fs[i]}-{fs[j]}" + (f"x{step}" if step > 1 else ""))
                i = j + 1
                continue
        out.append(str(fs[i]))
        i += 1
    return ",".join(out)


def _check_frames(frames: Iterable[int]) -> list[int]:
    out: set[int] = set()
    for f in frames:
        try:
            if isinstance(f, bool):
                raise TypeError
            f = operator.index(f)
        except TypeError:
            raise BeamslError(f"frames: {f!r} is not a whole number") from None
        if abs(f) > MAX_FRAME:
            raise BeamslError(f"frames: frame {f} is out of range (frames are whole numbers "
                              f"from -{MAX_FRAME} to {MAX_FRAME})")
        out.add(f)
        if len(out) > MAX_FRAMES:
            raise BeamslError(f"frames: more than {MAX_FRAMES:,} frames")
    if not out:
        raise BeamslError("frames: no frames given")
    return sorted(out)


# -- output patterns -----------------------------------------------------------------------

@lru_cache(maxsize=64)
def _pattern(pattern: str) -> tuple[str, int, str]:
    """(text before the frame number, its padding width, text after it); '%%' undone."""
    tokens = [m for m in _TOKEN.finditer(pattern) if m[0] != "%%"]
    shown = show(pattern, 80)
    if not tokens:
        raise BeamslError(f"{shown}: a sequence's output needs one frame number in its "
                          f"name: #### (zero-padded to 4 digits), %04d or $F4, as in "
                          f"out.####.exr")
    if len(tokens) > 1:
        found = ", ".join(show(m[0]) for m in tokens)
        raise BeamslError(f"{shown}: {len(tokens)} frame numbers ({found}); a sequence's "
                          f"output needs exactly one")
    m = tokens[0]
    tok = m[0]
    if tok.startswith("#"):
        width = len(tok)
    elif tok.startswith("%"):
        if m[2] and not m[1]:
            raise BeamslError(f"{shown}: {show(tok)} pads with spaces; write %0{m[2]}d for "
                              f"zeros")
        width = int(m[2] or 1)
    else:
        digits = m[3] if tok.startswith("${") else m[4]
        width = int(digits or 1)
    if width > MAX_PADDING:
        raise BeamslError(f"{shown}: {show(tok)} pads to {width} digits (at most "
                          f"{MAX_PADDING})")
    if width < 1:
        raise BeamslError(f"{shown}: {show(tok)} pads to 0 digits (use %d for none)")

    def literal(s: str) -> str:
        return s.replace("%%", "%")
    return literal(pattern[:m.start()]), width, literal(pattern[m.end():])


def check_pattern(pattern: str, *, what: str = "output pattern") -> None:
    """Refuse an output pattern without exactly one frame token (``#``-run, ``%d`` /
    ``%0Nd``, ``$F`` / ``$FN`` / ``${FN}``), or whose images have no known extension;
    the BeamslError names ``what``."""
    if not isinstance(pattern, (str, os.PathLike)):
        raise BeamslError(f"{what}: needs a path such as 'out.####.exr', got "
                          f"{type(pattern).__name__}")
    try:
        image_format(frame_path(os.fspath(pattern), 1))
    except BeamslError as exc:
        raise BeamslError(f"{what} {exc.message}" if exc.where is None
                          else f"{what} {show(os.fspath(pattern), 80)}: {exc.message}") \
            from None


def frame_path(pattern: str, frame: int) -> str:
    """``pattern`` with its one frame token replaced by ``frame``, zero-padded to the
    token's width (``####`` and ``%04d`` and ``$F4``: 4; ``#``, ``%d``, ``$F``: none); a
    negative frame keeps the width, sign included (``-001``).  ``%%`` is a literal ``%``.
    A pattern with no frame token or more than one is a BeamslError."""
    before, width, after = _pattern(os.fspath(pattern))
    return f"{before}{int(frame):0{width}d}{after}"


# -- one frame's image ---------------------------------------------------------------------

def _jsonable(v: Any) -> Any:
    import numpy as np
    a = np.asarray(v)
    if a.dtype.kind in "US":
        return str(v)
    return a.reshape(-1).tolist() if a.size > 1 else a.reshape(-1)[0].item()


def image_metadata(scene: Any, result: Any, backend: str,
                   render_seconds: float) -> dict[str, str | int | float]:
    """The metadata ``beamslc render`` writes with an image (``beamsl:<key>`` in the file):
    the shader, its file, its parameter values (JSON), beams, segments, render time, backend."""
    return {"shader": scene.shader.name, "shader_file": scene.shader.program.main_file,
            "params": json.dumps({k: _jsonable(v) for k, v in scene.params.items()}),
            "beams": len(scene.beams), "segments": result.stats.get("segments", 0),
            "render_time_s": round(render_seconds, 4), "backend": backend}


def frame_is_complete(path: str | os.PathLike[str], frame: int, width: int, height: int,
                      channels: int = CHANNELS) -> bool:
    """Whether ``path`` holds a complete image of ``frame``: a regular file that
    OpenImageIO opens and reads to the last pixel, of ``width`` x ``height`` and
    ``channels``, and, where the format keeps beamsl's metadata (EXR as an int, PNG as
    text), whose ``beamsl:frame`` is ``frame``.  Never raises for a bad file."""
    import OpenImageIO as oiio
    p = os.fspath(path)
    try:
        st = os.stat(p)
        fmt = image_format(p)
    except (OSError, BeamslError):
        return False
    if not stat.S_ISREG(st.st_mode) or st.st_size == 0 or st.st_size > MAX_IMAGE_FILE_BYTES:
        return False
    inp = oiio.ImageInput.open(p)
    if inp is None:
        oiio.geterror()  # clear it: the next OIIO error message must not carry this one
        return False
    try:
        spec = inp.spec()
        if (spec.width, spec.height, spec.nchannels, spec.depth) != (width, height,
                                                                    channels, 1):
            return False
        if fmt in ("exr", "png"):
            tag = spec.getattribute("beamsl:frame")
            want = int(frame) if fmt == "exr" else str(int(frame))
            if tag != want or isinstance(tag, bool):
                return False
        if inp.read_image(oiio.FLOAT) is None:
            inp.geterror()
            return False
        return not inp.has_error
    finally:
        inp.close()


@dataclass(frozen=True)
class FrameResult:
    """One frame of a sequence: ``status`` is ``"written"`` or ``"skipped"`` (with resume,
    a complete image was there); ``seconds`` is the frame's wall time (load, render,
    write, or the check that skipped it)."""

    frame: int
    time: float
    path: str
    status: str
    seconds: float


def frame_list_and_text(frames: str | Iterable[int], frames_text: str | None = None
                        ) -> tuple[list[int], str]:
    """The frames to render (a range text, or whole numbers) and the text naming them
    (``frames_text``, else the range text as given or made from the numbers)."""
    if isinstance(frames, str):
        return (parse_frames(frames, what="frames"),
                frames_text if frames_text is not None else frames.strip())
    frame_list = _check_frames(frames)
    return frame_list, frames_text if frames_text is not None else format_frames(frame_list)


def _finite_fps(fps: Any) -> float:
    if isinstance(fps, bool) or not isinstance(fps, (int, float)) or not math.isfinite(fps) \
            or fps <= 0:
        raise BeamslError(f"fps must be a finite number > 0, got {fps!r}")
    return float(fps)


def _check_folder(path: str) -> None:
    folder = Path(path).parent
    if not folder.is_dir():
        raise BeamslError(f"output folder '{folder}' does not exist", path)
    if not os.access(folder, os.W_OK | os.X_OK):
        raise BeamslError(f"output folder '{folder}' is not writable", path)


def _paths(pattern: str, frames: list[int]) -> dict[int, str]:
    paths = {f: frame_path(pattern, f) for f in frames}
    image_format(paths[frames[0]])
    first_in: dict[str, str] = {}
    for p in paths.values():
        first_in.setdefault(os.path.dirname(p), p)
    for p in first_in.values():
        _check_folder(p)
    return paths


def render_sequence(scene_path: str | os.PathLike[str], frames: str | Iterable[int],
                    output_pattern: str | os.PathLike[str] | None = None, *,
                    fps: float = DEFAULT_FPS, resume: bool = False,
                    overrides: Mapping[str, Any] | None = None,
                    access: FileAccess = UNCONFINED, backend: str = "opencl",
                    dtype: str = "half", render_options: Mapping[str, Any] | None = None,
                    frames_text: str | None = None, quiet: bool = False,
                    on_scene: Callable[[int, Any], None] | None = None,
                    on_render: Callable[[int, Any, Any], None] | None = None,
                    on_frame: Callable[[FrameResult], None] | None = None,
                    write: Callable[..., None] = write_image) -> list[FrameResult]:
    """Render ``frames`` of the scene file ``scene_path`` to ``output_pattern``.

    ``frames``: a range text (parse_frames) or whole numbers; rendered in ascending order,
    each once.  ``output_pattern``: a path with one frame token (frame_path); None takes
    the scene's ``output``.  Each frame loads the scene with ``overrides`` (as
    load_scene's) plus ``render.time = frame / fps`` and ``render.frame = frame``, renders
    it with ``backend`` and ``render_options`` (Scene.render's, e.g. ``device``) and
    writes it with ``write(path, rgb, metadata, dtype=dtype)`` (atomic write_image),
    metadata being image_metadata's plus ``frame`` (int), ``time``, ``fps`` (floats) and
    ``frames`` (``frames_text``, or the range text of ``frames``).

    ``resume``: a frame whose file is already complete (frame_is_complete, with the
    scene's width and height) is skipped; any other file there is replaced.  Callbacks:
    ``on_scene(frame, scene)`` after each load, ``on_render(frame, scene, result)`` before
    each write (either may raise BeamslError), ``on_frame(FrameResult)`` after each frame.
    Unless ``quiet``, one line per frame and a summary go to stderr.

    A BeamslError during a frame stops the sequence, re-raised as ``frame N: message``
    with its ``where`` (a CompileError is re-raised as it is); an interruption
    (KeyboardInterrupt, SIGTERM's unwinding) propagates.  Frames finished before stay.
    Returns the frames' results, in order.
    """
    scene_path = os.fspath(scene_path)
    where = scene_path
    frame_list, text = frame_list_and_text(frames, frames_text)
    fps = _finite_fps(fps)
    ov = sequence_overrides(overrides, where)
    opts = dict(render_options or {})
    paths: dict[int, str] | None = None
    if output_pattern is not None:
        pattern = os.fspath(output_pattern)
        check_pattern(pattern)
        paths = _paths(pattern, frame_list)

    def load(frame: int) -> Any:
        scene = load_frame(scene_path, ov, frame, fps, access)
        if on_scene is not None:
            on_scene(frame, scene)
        return scene

    results: list[FrameResult] = []
    t_start = time.perf_counter()
    frame = frame_list[0]

    def say(line: str) -> None:
        if not quiet:
            print(line, file=sys.stderr, flush=True)

    try:
        t0 = time.perf_counter()
        first = _in_frame(frame, lambda: load(frame))
        if paths is None:
            if not first.output:
                raise BeamslError("no output pattern: give one (beamslc render -o "
                                  "OUT.####.exr) or 'output' in the scene", where)
            try:
                check_pattern(first.output, what="the scene's 'output'")
            except BeamslError as exc:
                raise BeamslError(exc.message, where) from None
            paths = _paths(first.output, frame_list)
        size = (first.camera.width, first.camera.height)
        channels = first.output_channels(opts.get("layers", ()))
        for i, frame in enumerate(frame_list):
            if i:
                t0 = time.perf_counter()
            path, t = paths[frame], frame / fps
            existed = os.path.lexists(path)
            if resume and existed and frame_is_complete(
                    path, frame, *size, channels=channels):
                res = FrameResult(frame, t, path, "skipped", time.perf_counter() - t0)
                say(f"frame {frame}: exists, skipped")
            else:
                scene = first if first is not None else _in_frame(frame, lambda: load(frame))
                _in_frame(frame, lambda: render_frame(scene, frame, fps, text, path,
                                                      backend, dtype, opts, on_render, write))
                res = FrameResult(frame, t, path, "written", time.perf_counter() - t0)
                note = ", replaced an incomplete file" if resume and existed else ""
                say(f"frame {frame}: wrote {path} ({res.seconds:.2f}s{note})")
            first = None  # let the first frame's scene go
            results.append(res)
            if on_frame is not None:
                on_frame(res)
    except BaseException:
        if results or len(frame_list) > 1:
            say(f"sequence {text}: stopped at frame {frame}: " + _counts(results))
        raise
    say(f"sequence {text}: {len(results)} frame{'s' if len(results) != 1 else ''}, "
        f"{_counts(results)} ({time.perf_counter() - t_start:.2f}s)")
    return results


def _counts(results: list[FrameResult]) -> str:
    written = sum(r.status == "written" for r in results)
    return f"wrote {written}, skipped {len(results) - written}"


def _in_frame(frame: int, fn: Callable[[], Any]) -> Any:
    """``fn()``, its BeamslError re-raised as ``frame N: message`` (CompileErrors pass)."""
    try:
        return fn()
    except CompileError:
        raise
    except BeamslError as exc:
        raise BeamslError(f"frame {frame}: {exc.message}", exc.where) from None


def sequence_overrides(overrides: Mapping[str, Any] | None,
                       where: str | None = None) -> dict[str, Any]:
    """load_scene overrides for a sequence's frames: ``overrides`` (which may not set
    render.time or render.frame, the sequence's own), with their origin for messages."""
    ov = dict(overrides or {})
    given_render = ov.get("render") or {}
    if "time" in given_render or "frame" in given_render:
        raise BeamslError("overrides: a sequence sets render.time (frame / fps) and "
                          "render.frame itself; leave them out", where)
    ov["origin"] = {**(ov.get("origin") or {}), "render.time": "the sequence's frame / fps",
                    "render.frame": "the sequence's frame"}
    return ov


def load_frame(scene_path: str | os.PathLike[str], overrides: Mapping[str, Any], frame: int,
               fps: float, access: FileAccess = UNCONFINED) -> Any:
    """The scene of ``frame``: load_scene with ``overrides`` (sequence_overrides') plus
    ``render.time = frame / fps`` and ``render.frame = frame``."""
    from .scene import load_scene
    o = dict(overrides)
    o["render"] = {**(o.get("render") or {}), "time": frame / fps, "frame": frame}
    return load_scene(scene_path, o, access=access)


def frame_metadata(image_meta: Mapping[str, Any], frame: int, fps: float,
                   frames_text: str) -> dict[str, Any]:
    """A sequence frame's image metadata: ``image_meta`` (image_metadata's) plus ``frame``
    (int), ``time``, ``fps`` (floats) and ``frames`` (the sequence's range text)."""
    return {**image_meta, "frame": int(frame), "time": float(frame / fps), "fps": float(fps),
            "frames": frames_text}


def write_frame(path: str, image: Any, layers: Mapping[str, Any] | None,
                meta: Mapping[str, Any], dtype: str = "half",
                write: Callable[..., None] = write_image) -> None:
    """Write one frame's image (and its EXR layers) with ``write`` (atomic write_image)."""
    if layers:
        write(path, image, dict(meta), dtype=dtype, layers=dict(layers))
    else:
        write(path, image, dict(meta), dtype=dtype)


def render_frame(scene: Any, frame: int, fps: float, text: str, path: str, backend: str,
                 dtype: str, opts: Mapping[str, Any],
                 on_render: Callable[[int, Any, Any], None] | None = None,
                 write: Callable[..., None] = write_image) -> Any:
    """Render the loaded scene of ``frame`` with ``backend`` and ``opts`` (Scene.render's)
    and write it to ``path`` (write_frame, frame_metadata); ``on_render(frame, scene,
    result)`` runs before the write.  Returns the RenderResult."""
    t0 = time.perf_counter()
    res = scene.render(backend, **opts)
    seconds = time.perf_counter() - t0
    if on_render is not None:
        on_render(frame, scene, res)
    meta = frame_metadata(image_metadata(scene, res, backend, seconds), frame, fps, text)
    write_frame(path, res.image, res.layers, meta, dtype, write)
    return res


__all__ = ["DEFAULT_FPS", "FrameResult", "MAX_FRAME", "MAX_FRAMES", "check_pattern",
           "format_frames", "frame_is_complete", "frame_list_and_text", "frame_metadata", "frame_path",
           "image_metadata", "load_frame", "parse_frames", "render_frame", "render_sequence",
           "sequence_overrides", "write_frame"]
