"""Render the gallery (the paper's Figures 4, 5 and 9) into one labelled contact sheet.

    .venv/bin/python examples/gallery/contact_sheet.py -o docs/images/gallery.png
    .venv/bin/python examples/gallery/contact_sheet.py -o sheet.png --tile 96x54

``gallery.json`` lists the rows: each tile is a scene (and optionally a shader that
replaces the scene's) with a label.  Every row is shown at the exposure of its first,
physically-based tile, so the variants compare with it directly.  Labels are drawn with
OpenImageIO's render_text in the font that ships with the OpenImageIO wheel.
"""
from __future__ import annotations

import argparse
import json
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import OpenImageIO as oiio

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent.parent))

from beamsl.base.diagnostics import BeamslError  # noqa: E402
from beamsl.base.images import write_image  # noqa: E402
from beamsl.io.scene import load_scene  # noqa: E402

MANIFEST = HERE / "gallery.json"
GAP = 6            # pixels between tiles and around the sheet
TITLE_H = 20       # a row's title strip
LABEL_H = 16       # a tile's label strip
BACKGROUND = 0.02  # linear grey behind everything
WHITE_POINT = 0.8  # where the physically-based tile's 99.5th percentile lands


@dataclass(frozen=True)
class Layout:
    """Where the tiles of ``rows`` (tile counts per row) of ``tile`` (w, h) go."""

    tile: tuple[int, int]
    rows: tuple[int, ...]

    @property
    def size(self) -> tuple[int, int]:
        w, h = self.tile
        cols = max(self.rows)
        return (GAP + cols * (w + GAP), GAP + len(self.rows) * (TITLE_H + h + LABEL_H + GAP))

    def origin(self, row: int, col: int) -> tuple[int, int]:
        w, h = self.tile
        return GAP + col * (w + GAP), GAP + row * (TITLE_H + h + LABEL_H + GAP) + TITLE_H


def load_manifest(path: Path = MANIFEST) -> list[dict[str, Any]]:
    return json.loads(path.read_text(encoding="utf-8"))["rows"]


def tile_scene(tile: dict[str, Any], size: tuple[int, int], base: Path = HERE) -> Any:
    overrides: dict[str, Any] = {"size": size}
    if "shader" in tile:  # the override is relative to the working folder: make it absolute
        overrides["shader"] = str(base / tile["shader"])
    return load_scene(base / tile["scene"], overrides)


def render_tile(tile: dict[str, Any], size: tuple[int, int], base: Path = HERE,
                backend: str = "opencl") -> np.ndarray:
    scene = tile_scene(tile, size, base)
    return scene.render(backend, progress=False).image.astype(np.float64)


def _font() -> str:
    """The OpenImageIO wheel's own font (a fresh machine may have no system fonts)."""
    bundled = Path(oiio.__file__).parent / "share" / "fonts" / "OpenImageIO" / "DroidSans.ttf"
    return str(bundled) if bundled.is_file() else ""


def _text(buf: oiio.ImageBuf, x: int, y: int, text: str, size: int) -> None:
    if not oiio.ImageBufAlgo.render_text(buf, x, y, text, size, _font(), (0.9, 0.9, 0.9)):
        raise BeamslError(f"cannot draw the label {text!r}: {buf.geterror() or 'no font'}")


def contact_sheet(rows: Sequence[dict[str, Any]], tile: tuple[int, int],
                  base: Path = HERE, backend: str = "opencl") -> np.ndarray:
    """The labelled sheet, (H, W, 3) linear, every row exposed by its first tile."""
    layout = Layout(tile, tuple(len(r["tiles"]) for r in rows))
    width, height = layout.size
    buf = oiio.ImageBuf(oiio.ImageSpec(width, height, 3, oiio.FLOAT))
    oiio.ImageBufAlgo.fill(buf, (BACKGROUND,) * 3)
    w, h = tile
    for r, row in enumerate(rows):
        images = [render_tile(t, tile, base, backend) for t in row["tiles"]]
        reference = float(np.percentile(images[0], 99.5))
        exposure = WHITE_POINT / reference if reference > 0 else 1.0
        for c, (entry, image) in enumerate(zip(row["tiles"], images)):
            x, y = layout.origin(r, c)
            pixels = np.clip(image * exposure, 0.0, 1.0).astype(np.float32)
            buf.set_pixels(oiio.ROI(x, x + w, y, y + h, 0, 1, 0, 3), pixels)
            _text(buf, x + 2, y + h + LABEL_H - 4, entry["label"], LABEL_H - 5)
        _text(buf, GAP, layout.origin(r, 0)[1] - 6, row["title"], TITLE_H - 7)
    return np.asarray(buf.get_pixels(oiio.FLOAT)).reshape(height, width, 3)


def _size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(x) for x in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"needs WxH, got '{text}'") from None
    if not (8 <= w <= 1920 and 8 <= h <= 1080):
        raise argparse.ArgumentTypeError(f"tiles are 8x8 to 1920x1080, got '{text}'")
    return w, h


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-o", dest="output", required=True, metavar="SHEET.png",
                    help="the contact sheet (.png, .jpg, .tif: sRGB; .exr: linear)")
    ap.add_argument("--tile", type=_size, default=(192, 108), metavar="WxH",
                    help="size of each render (default 192x108)")
    ap.add_argument("--backend", default="opencl", choices=["opencl", "interp"],
                    help="the OpenCL kernels (default) or the float64 interpreter (no "
                         "kernel builds: quicker for tiny tiles)")
    args = ap.parse_args(argv)
    try:
        sheet = contact_sheet(load_manifest(), args.tile, backend=args.backend)
        write_image(args.output, sheet)
    except BeamslError as exc:
        print(f"{exc.where + ': ' if exc.where else ''}error: {exc.message}", file=sys.stderr)
        return 1
    print(f"wrote {args.output} ({sheet.shape[1]}x{sheet.shape[0]})", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
