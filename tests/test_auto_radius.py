"""The automatic beam radius (beamsl.renderer.radius): the default render of the spot in
fog against the Gaussian-filtered float64 quadrature of tests/reference.py, at three beam
counts and against hand-picked radii; an explicit radius wins; scene files use it where
a light generator gives no radius.  benchmarks/accuracy.py runs the 128x128 sweep to 1e6."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

import beamsl
from beamsl.base.diagnostics import BeamslError
from beamsl.generation.spot import spot_light_beams
from beamsl.renderer import film, radius
from benchmarks import scenes
from reference import spot_single_scatter

SIZE = 40
REF_SAMPLES = 4  # per pixel side: the reference's filter quadrature is good to ~3e-4 here
SCENE = scenes.SpotFog()
SHADER = beamsl.compile(SCENE.shader_source)
GAUSS = beamsl.RenderOptions(filter="gaussian")


def spot_beams(count: int, r: float | None) -> beamsl.Beams:
    lt = SCENE.light
    return spot_light_beams(lt.position, lt.direction, lt.cone_angle, lt.power, count, r,
                            bounds=SCENE.bounds, seed=1, camera=scenes.camera(SIZE, SIZE))


@pytest.fixture(scope="module")
def reference() -> np.ndarray:
    cam = scenes.camera(SIZE * REF_SAMPLES, SIZE * REF_SAMPLES)
    dirs = cam.ray_directions().reshape(-1, 3)
    lt = SCENE.light
    sub = spot_single_scatter(cam.position, dirs, np.full(len(dirs), np.inf), lt.position,
                              lt.direction, lt.cone_angle, lt.power, SCENE.sigma_s,
                              SCENE.sigma_a, ("hg", SCENE.g), SCENE.bounds)
    sub = sub.reshape(cam.height, cam.width, 3)
    return film.develop(sub, SIZE, SIZE, "gaussian", 0.5, REF_SAMPLES)


def error(beams: beamsl.Beams, ref: np.ndarray) -> float:
    img = beamsl.render(SHADER, beams, scenes.camera(SIZE, SIZE), SCENE.medium,
                        options=GAUSS).image
    return scenes.rel_l2(img, ref)


# measured at 40x40: 1.05 / 0.267 / 0.0997 % (hand-swept best of 5: 0.82 / 0.207 / 0.104 %)
LIMITS = {1_000: 0.014, 10_000: 0.0036, 100_000: 0.0014}


@pytest.mark.parametrize("count", sorted(LIMITS))
def test_automatic_radius_error_against_filtered_reference(count, reference) -> None:
    auto = error(spot_beams(count, None), reference)
    fp = float(radius.pixel_footprint(scenes.camera(SIZE, SIZE), 6.0))
    swept = {c: error(spot_beams(count, c * fp), reference) for c in (0.2, 0.35, 0.6, 1.0, 1.7)}
    best = min(swept.values())
    print(f"\n{count} beams: automatic {auto:.4%}, best hand radius {best:.4%} "
          f"({auto / best:.2f}x); swept {', '.join(f'{c}: {e:.3%}' for c, e in swept.items())}")
    assert auto < LIMITS[count]
    assert auto < 1.5 * best


def test_explicit_radius_wins_and_radius_follows_the_footprint() -> None:
    cam = scenes.camera(SIZE, SIZE)
    given = spot_beams(2000, 0.037)
    assert np.all(given.radius == 0.037)
    auto = spot_beams(2000, None)
    assert np.all(auto.radius > 0) and np.ptp(auto.radius) > 0
    # one factor for the set, times each beam's footprint: the ratio to it is constant
    seg = auto.segments(cam.position, np.float64)
    parts = radius._visible_parts(cam, seg.start, seg.direction, seg.length)
    seen = parts["seen"]
    depth = 2.0 / (parts["iz0"][seen] + parts["iz1"][seen])
    c = auto.radius[seen] / radius.pixel_footprint(cam, depth)
    np.testing.assert_allclose(c, c[0], rtol=1e-9)
    # four times the beams: half the spacing, so the factor falls by 2 (sparse) or
    # sqrt(2) (dense)
    more = spot_beams(8000, None)
    ratio = float(np.median(auto.radius) / np.median(more.radius))
    assert 2 ** 0.5 * 0.95 < ratio < 2.0 * 1.05
    with pytest.raises(BeamslError, match="'radius' is automatic"):
        lt = SCENE.light
        spot_light_beams(lt.position, lt.direction, lt.cone_angle, lt.power, 10, None,
                         bounds=SCENE.bounds)


def _scene(tmp_path: Path, generator: dict, render: dict | None = None) -> beamsl.Scene:
    (tmp_path / "p.bsl").write_text("shader physical() { }")
    lt = SCENE.light
    data = {"shader": "p.bsl", "camera": {"position": [0, 0, 6], "look_at": [0, 0, 0],
                                          "fov": 40, "width": 24, "height": 16},
            "medium": {"sigma_s": list(SCENE.sigma_s), "sigma_a": list(SCENE.sigma_a),
                       "phase": "hg", "g": SCENE.g, "bounds": [list(b) for b in SCENE.bounds]},
            "lights": [{"type": "spot", "position": list(lt.position),
                        "direction": list(lt.direction), "intensity": 5.0}],
            "beams": generator}
    if render is not None:
        data["render"] = render
    path = tmp_path / "s.json"
    path.write_text(json.dumps(data))
    return beamsl.load_scene(path)


SPOT = {"generator": "spot", "position": list(SCENE.light.position),
        "direction": list(SCENE.light.direction), "cone_angle": 25.0,
        "power": list(SCENE.light.power), "count": 500,
        "bounds": [list(b) for b in SCENE.bounds]}


@pytest.mark.parametrize("generator", [SPOT, {"generator": "lights", "count": 500,
                                              "max_depth": 2}], ids=["spot", "lights"])
def test_scene_generators_use_the_automatic_radius_unless_given(tmp_path, generator) -> None:
    auto = _scene(tmp_path, generator)
    assert auto.options.filter == "gaussian" and auto.options.sub_samples == 2
    cam = auto.camera
    want = radius.auto_radius(auto.beams, cam).radius
    np.testing.assert_allclose(auto.beams.radius, want, rtol=1e-12)
    given = _scene(tmp_path, {**generator, "radius": 0.02})
    assert np.all(given.beams.radius == 0.02) and given.options.filter == "point"
    boxed = _scene(tmp_path, generator, {"filter": {"type": "box", "samples": 3}})
    assert boxed.options.filter == "box" and boxed.options.sub_samples == 3
    img = auto.render().image
    assert img.shape == (16, 24, 3) and np.all(np.isfinite(img)) and img.max() > 0


def test_scene_filter_key_is_checked(tmp_path) -> None:
    with pytest.raises(BeamslError, match=r"render\.filter"):
        _scene(tmp_path, SPOT, {"filter": {"type": "mitchell"}})
    with pytest.raises(BeamslError, match=r"render\.filter"):
        _scene(tmp_path, SPOT, {"filter": {"type": "gaussian", "stddev": 0.0}})
