"""Reading and writing images with OpenImageIO: linear EXR out, sRGB 8-bit PNG/JPEG/TIFF.

Pixels in memory are always linear Rec.709 float32 ``(H, W, C)``.  EXR files hold them as
they are (half or float); PNG, JPEG and TIFF files are 8-bit and sRGB-encoded by OIIO's
own colour conversion (``lin_rec709_scene`` -> ``srgb_rec709_scene``, the names this OIIO
3.x built-in OCIO config uses).  Reading undoes the encoding a file is tagged with, so
``read_image(write_image(x))`` gives back linear values.  Every failure is a BeamslError
whose ``where`` is the path.
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np
import OpenImageIO as oiio

from .atomic import atomic_output
from .diagnostics import BeamslError
from .inputs import MAX_IMAGE_FILE_BYTES, MAX_IMAGE_PIXEL_BYTES, check_file, size_text

LINEAR_SPACE = "lin_rec709_scene"
SRGB_SPACE = "srgb_rec709_scene"
HALF_MAX = 65504.0

FORMATS: dict[str, str] = {
    ".exr": "exr",
    ".png": "png",
    ".jpg": "jpeg",
    ".jpeg": "jpeg",
    ".tif": "tiff",
    ".tiff": "tiff",
}
EXR_DTYPES = ("half", "float")
METADATA_PREFIX = "beamsl:"
WRITE_ROWS = 64  # scanlines per write call: a multiple of EXR's 16- and 32-line blocks


def image_format(path: str | os.PathLike[str]) -> str:
    """``"exr"``, ``"png"``, ``"jpeg"`` or ``"tiff"`` from the extension; else BeamslError."""
    ext = Path(path).suffix.lower()
    fmt = FORMATS.get(ext)
    if fmt is None:
        known = ", ".join(sorted(FORMATS))
        raise BeamslError(f"unknown image extension {ext or '(none)'!r}; use one of {known}",
                          str(path))
    return fmt


def _as_pixels(rgb: np.ndarray, where: str) -> np.ndarray:
    try:
        a = np.asarray(rgb, dtype=np.float32)
    except (TypeError, ValueError) as e:
        raise BeamslError(f"image data is not numeric: {e}", where) from None
    if a.ndim == 2:
        a = a[:, :, None]
    if a.ndim != 3 or a.shape[2] not in (1, 3) or a.shape[0] == 0 or a.shape[1] == 0:
        raise BeamslError(f"image data must be (H, W, 3) or (H, W, 1) with H, W >= 1, "
                          f"got shape {tuple(np.shape(rgb))}", where)
    return np.ascontiguousarray(a)


def _first_bad(mask: np.ndarray) -> str:
    row, col, ch = (int(i) for i in np.argwhere(mask)[0])
    return f"pixel (row {row}, column {col}), channel {ch}"


def _check_finite(a: np.ndarray, where: str) -> None:
    bad = ~np.isfinite(a)
    if bad.any():
        raise BeamslError(f"{int(bad.sum())} non-finite pixel value(s), first at {_first_bad(bad)}"
                          f" = {a[tuple(np.argwhere(bad)[0])]}; to find the shader line and "
                          f"beam that make it: beamslc render --debugnan (from Python: "
                          f"allow_nonfinite=True writes them anyway)", where)


def _spec(width: int, height: int, channels: int, fmt: str,
          metadata: Mapping[str, str | int | float] | None, where: str) -> oiio.ImageSpec:
    spec = oiio.ImageSpec(width, height, channels, fmt)
    spec.channelnames = ("R", "G", "B") if channels == 3 else ("Y",)
    for key, value in (metadata or {}).items():
        if not isinstance(key, str) or not key:
            raise BeamslError(f"metadata key {key!r} must be a non-empty string", where)
        if isinstance(value, bool):
            value = int(value)
        if not isinstance(value, (str, int, float)):
            raise BeamslError(f"metadata {key!r} has unsupported type {type(value).__name__} "
                              f"(use str, int or float)", where)
        if isinstance(value, int) and not -2**31 <= value < 2**31:
            raise BeamslError(f"metadata {key!r} = {value} does not fit a 32-bit int", where)
        if fmt == "uint8":
            value = str(value)
        spec.attribute(METADATA_PREFIX + key, value)
    return spec


def encode_srgb(a: np.ndarray, allow_nonfinite: bool, where: str) -> np.ndarray:
    """Linear pixels clamped to [0, 1] and encoded as sRGB (float32); with
    ``allow_nonfinite``, NaN is black and +inf white."""
    if allow_nonfinite:
        a = np.nan_to_num(a, nan=0.0, posinf=1.0, neginf=0.0)
    a = np.clip(a, 0.0, 1.0)
    out = oiio.ImageBufAlgo.colorconvert(oiio.ImageBuf(a), LINEAR_SPACE, SRGB_SPACE)
    if out.has_error:
        raise BeamslError(f"cannot write image: sRGB conversion failed: {out.geterror()}",
                          where)
    return np.asarray(out.get_pixels(oiio.FLOAT), dtype=np.float32).reshape(a.shape)


def png_bytes(rgb: np.ndarray, where: str = "image") -> bytes:
    """Linear (H, W, 3) pixels as an 8-bit sRGB PNG in memory, as ``write_image`` writes a
    ``.png`` (clamped to [0, 1]; NaN black, +inf white); encoded by pillow."""
    import io

    from PIL import Image
    a = encode_srgb(np.ascontiguousarray(rgb, dtype=np.float32), True, where)
    buf = io.BytesIO()
    Image.fromarray(np.clip(a * 255.0 + 0.5, 0, 255).astype(np.uint8), "RGB").save(
        buf, "PNG", compress_level=3)
    return buf.getvalue()


def layer_channels(name: str, n: int) -> list[str]:
    """A layer's EXR channel names as Nuke and oiiotool read them: ``name.R/G/B`` for
    three channels, the name alone for one (``Z``)."""
    return [f"{name}.{c}" for c in "RGB"] if n == 3 else [name]


def write_image(path: str | os.PathLike[str], rgb: np.ndarray,
                metadata: Mapping[str, str | int | float] | None = None,
                dtype: str = "half", allow_nonfinite: bool = False,
                layers: Mapping[str, np.ndarray] | None = None) -> None:
    """Write linear ``rgb`` (H, W, 3), or one channel (H, W[, 1]), atomically to ``path``.

    ``layers`` (EXR only; other formats get the beauty alone): more (H, W, 3) or (H, W)
    images by name, written after the beauty's channels as ``name.R``, ``name.G``,
    ``name.B`` (or ``name``); a layer named ``Z`` may hold +inf (no surface).

    ``.exr``: linear, ``dtype`` "half" (values beyond +-65504 are an error) or "float";
    metadata become attributes ``beamsl:<key>`` of their own type.  ``.png``, ``.jpg``,
    ``.tif``: clamped to [0, 1], sRGB-encoded by OIIO, 8-bit; ``dtype`` is ignored and
    metadata are written as strings (PNG keeps them as text chunks, JPEG/TIFF drop them).
    Non-finite pixels are an error naming the first one unless ``allow_nonfinite`` (8-bit:
    NaN and -inf write 0, +inf writes 1).  The data go to a temporary file in the same
    folder that is renamed over ``path``; on failure it is removed and ``path`` untouched.
    """
    where = str(path)
    fmt = image_format(path)
    if dtype not in EXR_DTYPES:
        raise BeamslError(f"dtype must be 'half' or 'float', got {dtype!r}", where)
    a = _as_pixels(rgb, where)
    if not allow_nonfinite:
        _check_finite(a, where)
    if fmt == "exr":
        pixel_type = dtype
        if dtype == "half" and not allow_nonfinite:
            big = np.abs(a) > HALF_MAX
            if big.any():
                raise BeamslError(f"value {a[tuple(np.argwhere(big)[0])]} at {_first_bad(big)} "
                                  f"overflows half precision (max {HALF_MAX:g}); write "
                                  f"32-bit floats: beamslc render --float, or dtype='float' "
                                  f"from Python", where)
    else:
        pixel_type = "uint8"
    names: list[str] = []
    if fmt == "exr" and layers:
        extra = []
        for name, img in layers.items():
            if not isinstance(name, str) or not name.replace("_", "a").isalnum():
                raise BeamslError(f"layer name {name!r} must be letters, digits and _", where)
            la = _as_pixels(img, f"{where} (layer {name})")
            if la.shape[:2] != a.shape[:2]:
                raise BeamslError(f"layer {name!r} is {la.shape[1]}x{la.shape[0]}, the image "
                                  f"{a.shape[1]}x{a.shape[0]}", where)
            check = np.where(la == np.inf, 0.0, la) if name == "Z" else la
            if not allow_nonfinite:
                _check_finite(check, f"{where} (layer {name})")
            if dtype == "half" and (np.abs(check) > HALF_MAX).any():
                raise BeamslError(f"layer {name!r} overflows half precision (max "
                                  f"{HALF_MAX:g}); write 32-bit floats (--float)", where)
            extra.append(la)
            names += layer_channels(name, la.shape[2])
        a = np.ascontiguousarray(np.concatenate([a, *extra], axis=2))
    h, w, c = a.shape
    spec = _spec(w, h, c, pixel_type, metadata, where)
    if names:
        spec.channelnames = (("R", "G", "B") if c - len(names) == 3 else ("Y",)) + tuple(names)
    if fmt != "exr":
        a = encode_srgb(a, allow_nonfinite, where)
        spec.attribute("oiio:ColorSpace", SRGB_SPACE)
    with atomic_output(path, "image") as tmp:
        _write_pixels(tmp, spec, a, where)


def _write_pixels(tmp: Path, spec: oiio.ImageSpec, a: np.ndarray, where: str) -> None:
    out = oiio.ImageOutput.create(str(tmp))
    if out is None:
        raise BeamslError(f"cannot write image: {oiio.geterror() or 'no writer'}", where)
    ok = out.open(str(tmp), spec)
    try:
        # strip by strip: Python runs signal handlers only between C calls, so one call
        # for the whole image would hold off Ctrl-C or SIGTERM until a long write ends
        for y in range(0, a.shape[0] if ok else 0, WRITE_ROWS):
            if not out.write_scanlines(y, min(y + WRITE_ROWS, a.shape[0]), 0,
                                       a[y:y + WRITE_ROWS]):
                ok = False
                break
        error = "" if ok else out.geterror()
    finally:
        if not out.close() and ok:
            ok, error = False, out.geterror()
    if not ok:
        reason = error.replace(str(tmp), where) or "the image writer failed"
        raise BeamslError(f"cannot write image: {reason}", where)


def _open(path: str | os.PathLike[str]) -> tuple[oiio.ImageInput, oiio.ImageSpec]:
    where = str(path)
    p = Path(path)
    check_file(p, MAX_IMAGE_FILE_BYTES, "image file")  # OIIO's open would block on a FIFO
    inp = oiio.ImageInput.open(str(p))
    if inp is None:
        err = oiio.geterror() or "not a readable image"
        raise BeamslError(f"cannot read image: {err}", where)
    spec = inp.spec()
    if spec.width <= 0 or spec.height <= 0 or spec.nchannels <= 0:
        inp.close()
        raise BeamslError(f"image is empty ({spec.width} x {spec.height}, "
                          f"{spec.nchannels} channels)", where)
    # judged from the header, before any pixel is decoded
    if spec.depth > 1:
        inp.close()
        raise BeamslError(f"image is a volume ({spec.width} x {spec.height} x {spec.depth}); "
                          "a 2D image is needed", where)
    if spec.width * spec.height * spec.nchannels * 4 > MAX_IMAGE_PIXEL_BYTES:
        inp.close()
        raise BeamslError(f"image is too large: {spec.width} x {spec.height}, "
                          f"{spec.nchannels} channels take more than "
                          f"{size_text(MAX_IMAGE_PIXEL_BYTES)} as float32", where)
    return inp, spec


def _read_all(inp: oiio.ImageInput, spec: oiio.ImageSpec, where: str) -> np.ndarray:
    try:
        data = inp.read_image(oiio.FLOAT)
        err = inp.geterror() if data is None else ""
    finally:
        inp.close()
    if data is None:
        raise BeamslError(f"cannot read pixels: {err or 'corrupt image data'}", where)
    return np.asarray(data, dtype=np.float32).reshape(spec.height, spec.width, spec.nchannels)


def _linearise(a: np.ndarray, space: str, where: str) -> np.ndarray:
    cfg = oiio.ColorConfig()
    if not space or cfg.equivalent(space, LINEAR_SPACE) or cfg.equivalent(space, "Raw"):
        return a
    colour = a[:, :, :3] if a.shape[2] >= 3 else a[:, :, :1]
    out = oiio.ImageBufAlgo.colorconvert(oiio.ImageBuf(np.ascontiguousarray(colour)),
                                         space, LINEAR_SPACE, False)
    if out.has_error:
        raise BeamslError(f"cannot convert colour space {space!r} to linear: "
                          f"{out.geterror()}", where)
    lin = np.asarray(out.get_pixels(oiio.FLOAT), dtype=np.float32).reshape(colour.shape)
    a = a.copy()
    a[:, :, :colour.shape[2]] = lin
    return a


def read_image(path: str | os.PathLike[str],
               channels: Sequence[str | int] | None = None) -> np.ndarray:
    """Pixels of ``path`` as linear float32 (H, W, C).

    Files tagged with a colour space (PNG/JPEG: sRGB) are converted to linear Rec.709;
    untagged files (most EXRs) are returned as stored.  ``channels`` picks channels by
    name (``"R"``, ``"Z"``) or index, in the order given; None keeps all.
    """
    where = str(path)
    inp, spec = _open(path)
    names = list(spec.channelnames)
    space = str(spec.getattribute("oiio:ColorSpace") or "")
    a = _linearise(_read_all(inp, spec, where), space, where)
    if channels is None:
        return a
    picks = []
    for ch in channels:
        if isinstance(ch, str):
            if ch not in names:
                raise BeamslError(f"no channel {ch!r} (channels: {', '.join(names)})", where)
            picks.append(names.index(ch))
        elif isinstance(ch, (int, np.integer)) and 0 <= int(ch) < len(names):
            picks.append(int(ch))
        else:
            raise BeamslError(f"channel index {ch!r} out of range 0..{len(names) - 1}", where)
    return np.ascontiguousarray(a[:, :, picks])


def read_depth(path: str | os.PathLike[str]) -> np.ndarray:
    """A depth image as float32 (H, W): channel ``Z`` (or ``depth``) if present, else the first.

    Values are camera-space Z as stored (no colour conversion); +inf means no surface.
    NaN or negative depth is an error naming the first such pixel.
    """
    where = str(path)
    inp, spec = _open(path)
    names = [n.lower() for n in spec.channelnames]
    idx = next((names.index(n) for n in ("z", "depth") if n in names), 0)
    d = _read_all(inp, spec, where)[:, :, idx]
    bad = np.isnan(d) | (d < 0)
    if bad.any():
        row, col = (int(i) for i in np.argwhere(bad)[0])
        raise BeamslError(f"depth channel {spec.channelnames[idx]!r} has {int(bad.sum())} NaN or "
                          f"negative value(s), first at pixel (row {row}, column {col}) = "
                          f"{d[row, col]}", where)
    return np.ascontiguousarray(d)
