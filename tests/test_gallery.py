"""The gallery of the paper's Figures 4, 5 and 9 (examples/gallery, issue 14): every scene
renders, every variant differs from its physically-based row head, and the contact sheet
has the size its layout says.  Tiny renders with the float64 interpreter: no kernel builds
(17 of them took ~70 s cold on 2 cores)."""
from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path
from types import ModuleType

import numpy as np
import pytest

from beamsl.base.images import read_image

ROOT = Path(__file__).resolve().parent.parent
GALLERY = ROOT / "examples" / "gallery"
TINY = (48, 27)


def _sheet_module() -> ModuleType:
    spec = importlib.util.spec_from_file_location("contact_sheet", GALLERY / "contact_sheet.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules["contact_sheet"] = module
    spec.loader.exec_module(module)
    return module


SHEET = _sheet_module()
ROWS = SHEET.load_manifest()


def test_the_manifest_names_every_gallery_file() -> None:
    named = {GALLERY / "physical.bsl"}
    for row in ROWS:
        for tile in row["tiles"]:
            named.add(GALLERY / tile["scene"])
            shader = json.loads((GALLERY / tile["scene"]).read_text())["shader"]
            named.add((GALLERY / tile["scene"]).parent.joinpath(shader).resolve())
            if "shader" in tile:
                named.add(GALLERY / tile["shader"])
    on_disk = {p for p in GALLERY.rglob("*") if p.suffix in (".json", ".bsl")} - {
        GALLERY / "gallery.json"}
    assert on_disk == named
    assert [len(r["tiles"]) for r in ROWS] == [5, 7, 5]  # Figure 4, 5 and 9
    assert all(r["tiles"][0]["label"] == "physically-based" for r in ROWS)


@pytest.mark.parametrize("row", ROWS, ids=[r["title"].split(":")[0] for r in ROWS])
def test_every_tile_renders_and_every_variant_differs(row: dict) -> None:
    images = []
    for tile in row["tiles"]:
        scene = SHEET.tile_scene(tile, TINY)
        assert (scene.camera.width, scene.camera.height) == TINY
        image = scene.render("interp", progress=False).image.astype(np.float64)
        assert image.shape == (TINY[1], TINY[0], 3)
        assert np.all(np.isfinite(image)) and image.min() >= 0.0, tile["label"]
        images.append(image)
    reference = images[0]
    assert reference.max() > 0.0 and reference.sum() > 0.0
    for tile, image in zip(row["tiles"][1:], images[1:]):
        # per channel: the ff.red edits change red alone
        change = (np.abs(image - reference).sum(axis=(0, 1)) / reference.sum(axis=(0, 1))).max()
        assert change > 0.05, (tile["label"], change)


def test_contact_sheet_has_the_layout_size(tmp_path: Path) -> None:
    out = tmp_path / "sheet.png"
    assert SHEET.main(["-o", str(out), "--tile", f"{TINY[0]}x{TINY[1]}", "--backend",
                       "interp"]) == 0
    sheet = read_image(out)
    width, height = SHEET.Layout(TINY, (5, 7, 5)).size
    assert sheet.shape[:2] == (height, width)
    assert width == 6 + 7 * (48 + 6) and height == 6 + 3 * (20 + 27 + 16 + 6)
    # the labels are drawn: the strip under the first tile is not all background
    x, y = SHEET.Layout(TINY, (5, 7, 5)).origin(0, 0)
    strip = sheet[y + TINY[1]:y + TINY[1] + 16, x:x + TINY[0]]
    assert strip.max() > 0.5
