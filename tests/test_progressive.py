"""Progressive renders for interactive edits (docs/serve.md, "The first image"):
``render_progressive`` gives an estimate from every n-th beam, then the whole image, which
must be the one-step render's; the live page's plan picks the first image so that it
meets its time budget."""
from __future__ import annotations

import dataclasses
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import beamsl
from beamsl.base.diagnostics import BeamslError
from beamsl.io.serve import PREVIEW_DIVISOR, Session
from beamsl.renderer.beams import CurvedBeams
from beamsl.renderer.render import progressive_parts, render_progressive

ROOT = Path(__file__).resolve().parent.parent

NOISY = beamsl.compile("""
shader noisy(float gain = 1 [[ interactive ]]) {
    ft = gain * color(0.5 + noise(float(beamID) * 0.37 + v));
    fb = color(1); fe = color(1); ff = color(1);
}""")


def spot_beams(n: int = 3000) -> beamsl.Beams:
    rng = np.random.default_rng(4)
    d = np.array([0.1, -1.0, -0.2]) + 0.3 * rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    return beamsl.Beams(start=np.tile([0.0, 2.0, -4.0], (n, 1)) + 0.05 * rng.normal(size=(n, 3)),
                        direction=d, length=rng.uniform(2, 5, n), radius=0.05,
                        power=rng.uniform(0.5, 1, (n, 3)) * (40 / n))


def curved(n: int = 400) -> CurvedBeams:
    rng = np.random.default_rng(5)
    t = np.linspace(0, 1, 6)
    base = rng.uniform((-2, -1, -6), (2, 1, -3), (n, 1, 3))
    verts = base + np.stack([np.sin(3 * t), t, 0 * t], axis=1)[None]
    return CurvedBeams(vertices=verts.reshape(-1, 3), offsets=np.arange(n + 1) * 6,
                       radius=np.full(n * 6, 0.04), power=np.full((n * 6, 3), 0.02))


CAM = beamsl.Camera(position=(0.0, 0.0, 0.0), look_at=(0.0, 0.0, -1.0), fov=60,
                    width=96, height=64)
MEDIUM = beamsl.Medium(sigma_s=0.3, sigma_a=0.05)


def rel_l2(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.linalg.norm(np.asarray(a, np.float64) - b) / np.linalg.norm(b))


@pytest.mark.parametrize("parts", [2, 4, 7])
def test_progressive_ends_at_the_one_step_render(parts: int) -> None:
    beams = spot_beams()
    beams = beamsl.Beams(start=beams.start, direction=beams.direction, length=beams.length,
                         radius=beams.radius, power=beams.power, curves=curved())
    full = beamsl.render(NOISY, beams, CAM, MEDIUM).image
    steps = list(render_progressive(NOISY, beams, CAM, MEDIUM, parts=parts))
    assert [r.stats["estimate"] for r in steps] == [True, False]
    estimate, final = steps[0].image, steps[1].image
    first, rest = progressive_parts(beams, parts)
    assert len(first) + len(rest) == len(beams) and len(first) == -(-len(beams) // parts)
    # the estimate is its beams' render, scaled to the whole count
    alone = beamsl.render(NOISY, first, CAM, MEDIUM).image
    assert np.allclose(estimate, alone * (len(beams) / len(first)), rtol=1e-6, atol=0)
    # the whole image, but for the order of float32 sums (beamIDs kept: noise by beamID)
    assert full.sum() > 0 and rel_l2(final, full) < 1e-6
    assert np.abs(final - full).max() <= 1e-5 * np.abs(full).max()
    # the estimate is near: a quarter of these beams are much like them all
    assert rel_l2(estimate, full) < 0.6
    assert steps[1].stats["beams_used"] == len(beams)


def test_progressive_parts_are_checked() -> None:
    for bad in (1, 0, 2.5, True):
        with pytest.raises(BeamslError, match="'parts'"):
            progressive_parts(spot_beams(10), bad)  # type: ignore[arg-type]


def test_an_edit_reuses_both_parts() -> None:
    beams = spot_beams()
    list(render_progressive(NOISY, beams, CAM, MEDIUM, params={"gain": 1.0}))
    steps = list(render_progressive(NOISY, beams, CAM, MEDIUM, params={"gain": 2.0}))
    assert all(r.stats["reused"] for r in steps)


@pytest.fixture()
def spot_scene(tmp_path: Path) -> Path:
    d = tmp_path / "spot"
    shutil.copytree(ROOT / "examples" / "spot_fog", d)
    text = (d / "scene.json").read_text()
    (d / "scene.json").write_text(text.replace('"width": 640, "height": 360',
                                               '"width": 128, "height": 72')
                                  .replace('"count": 20000', '"count": 2000'))
    return d / "scene.json"


def test_the_plan_meets_the_budget(spot_scene: Path) -> None:
    session = Session(spot_scene, preview_budget_s=0.05)
    scene = session.scene
    assert len(scene.beams) == 2000
    # before a full image is timed: the fixed preview
    assert session.plan(scene) == [("preview", PREVIEW_DIVISOR), ("full", 1)]
    session.full_s = 0.03
    assert session.plan(scene) == [("full", 1)]
    session.full_s = 0.114     # every fourth beam: ~29 ms, within 3/4 of the budget
    assert session.plan(scene) == [("estimate", 4), ("full", 1)]
    session.full_s = 5.0
    assert session.plan(scene) == [("estimate", 16), ("full", 1)]
    few = dataclasses.replace(scene, beams=scene.beams.subset(np.arange(500)))
    session.full_s = 0.114     # half size: a quarter of the time
    assert session.plan(few) == [("preview", 2), ("full", 1)]
    session.full_s = 0.5
    assert session.plan(few) == [("preview", 4), ("full", 1)]
    session.full_s = 50.0
    assert session.plan(few) == [("preview", 8), ("full", 1)]
    assert Session(spot_scene, preview_budget_s=None).plan(scene)[0] == ("preview",
                                                                        PREVIEW_DIVISOR)


def test_the_estimate_and_full_images_of_the_page(spot_scene: Path, tmp_path: Path) -> None:
    from beamsl.base.images import read_image
    session = Session(spot_scene)
    scene = session.snapshot()
    whole = session.render(scene, "full")
    assert session.full_s is not None and session.full_s > 0
    estimate = session.render(scene, "estimate", n=4)
    full = session.render(scene, "full")
    assert (estimate.width, estimate.height, full.width, full.height) == (128, 72, 128, 72)

    def decode(png: bytes) -> np.ndarray:
        f = tmp_path / f"{len(png)}-{id(png)}.png"
        f.write_bytes(png)
        return read_image(f)

    a, b, c = decode(whole.png), decode(estimate.png), decode(full.png)
    assert a.mean() > 0.003
    # the full image after an estimate is the one-step one (8-bit: a step at most)
    assert np.abs(c - a).max() <= 1.5 / 255 + 1e-6
    assert 0.7 < b.mean() / a.mean() < 1.3
    # an estimate of another scene is not added to this one's full image
    other = dataclasses.replace(scene, params={**scene.params})
    session.render(scene, "estimate", n=4)
    again = decode(session.render(other, "full").png)
    assert np.abs(again - a).max() <= 1.5 / 255 + 1e-6


def test_the_page_sends_the_plan(spot_scene: Path) -> None:
    """Over the websocket: the first edit's fixed preview, then, the full image timed as
    slower than the budget, an estimate then the full image; as faster, the full alone."""
    from test_serve import images, serve
    session = Session(spot_scene, preview_budget_s=0.05)

    async def body(client: Any) -> None:
        ws = await client.ws_connect("/ws")
        await ws.send_json({"type": "render"})
        (h0, _), (h1, _) = await images(ws, ("preview", "full"))
        assert (h0["width"], h1["width"]) == (128 // PREVIEW_DIVISOR, 128)
        session.preview_budget_s = session.full_s / 3.5  # as if four times too slow
        await ws.send_json({"type": "params", "values": {"gain": 2.0}})
        (h2, _), (h3, _) = await images(ws, ("estimate", "full"))
        assert (h2["width"], h3["width"]) == (128, 128)
        session.preview_budget_s = 60.0
        await ws.send_json({"type": "params", "values": {"gain": 3.0}})
        await images(ws, ("full",))
        await ws.close()

    session.scene = dataclasses.replace(session.scene, shader=beamsl.compile(
        "shader g(float gain = 1 [[ interactive ]]) { ft = gain * ft; }"), params={})
    session.params = {}
    serve(session, body)
