"""Scene files with lights, occluders and the `lights` beam generator (photon tracing)."""
from __future__ import annotations

import copy
import json
import math
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import beamsl
from beamsl.base.diagnostics import BeamslError
from beamsl.generation.lights import SpotLight
from beamsl.io.scene import load_scene

ROOT = Path(__file__).resolve().parent.parent
SHADOW = json.loads((ROOT / "examples" / "sphere_shadow" / "scene.json").read_text())
SHADOW["camera"].update(width=48, height=27)
SHADOW["beams"]["count"] = 3000


def _scene(tmp_path: Path, data: dict[str, Any]) -> Path:
    shutil.copy(ROOT / "examples" / "sphere_shadow" / "physical.bsl", tmp_path)
    path = tmp_path / "scene.json"
    path.write_text(json.dumps(data))
    return path


def test_spot_light_beams_carry_its_exact_power_and_end_on_the_sphere(tmp_path: Path) -> None:
    scene = load_scene(_scene(tmp_path, SHADOW))
    beams = scene.beams
    light = SHADOW["lights"][0]
    spot = SpotLight(light["position"], light["direction"], light["intensity"],
                     light["cutoff_angle"], light["beam_width"])
    assert np.allclose(beams.power.sum(axis=0), spot.power(), rtol=1e-9)
    assert np.all(beams.attributes["depth"] == 0)  # max_depth 2: single scattering
    end = beams.start + beams.direction * beams.length[:, None]
    sphere = SHADOW["occluders"][0]
    on_sphere = np.abs(np.linalg.norm(end - sphere["center"], axis=1) - sphere["radius"]) < 1e-6
    lo, hi = (np.array(b) for b in SHADOW["medium"]["bounds"])
    on_box = (np.isclose(end, lo, atol=1e-6) | np.isclose(end, hi, atol=1e-6)).any(axis=1)
    assert np.all(on_sphere | on_box)
    # the fraction of power stopped by the sphere is the light's intensity over the
    # sphere's cap of directions (the sphere is inside the full-intensity cone)
    cap = math.asin(sphere["radius"] / np.linalg.norm(np.subtract(sphere["center"],
                                                                   light["position"])))
    assert cap < math.radians(light["beam_width"])
    want = 2 * math.pi * (1 - math.cos(cap)) * light["intensity"][0] / spot.power()[0]
    got = beams.power[on_sphere, 0].sum() / beams.power[:, 0].sum()
    assert abs(got - want) < 0.01 * want, (got, want)


def test_the_sphere_casts_a_volumetric_shadow(tmp_path: Path) -> None:
    data = copy.deepcopy(SHADOW)
    data["camera"].update(width=64, height=36)
    sc = load_scene(_scene(tmp_path, data))
    # the beams' fog alone (the render adds the lit floor and sphere)
    image = beamsl.render(sc.shader, sc.beams, sc.render_camera(), sc.medium).image
    assert np.isfinite(image).all() and np.isfinite(sc.render().image).all()
    open_data = copy.deepcopy(data)
    del open_data["occluders"]
    (tmp_path / "open").mkdir()
    unshadowed = load_scene(_scene(tmp_path / "open", open_data)).render().image
    # pixels whose rays pass just below the sphere (through its shadow, on the axis of the
    # light's cone) against the same pixels without the sphere
    cam = load_scene(_scene(tmp_path / "open", open_data)).camera
    to = np.subtract([0.3, 1.2, 0.0], cam.position)
    cos = cam.ray_directions() @ (to / np.linalg.norm(to))
    near = cos > np.cos(np.radians(2.0))
    assert near.sum() >= 4
    below = image[near].sum() / unshadowed[near].sum()
    print(f"fog below the sphere: {below:.3f} of the unshadowed render")
    assert below < 0.7
    assert image.sum() < unshadowed.sum()


def test_multiple_scattering_adds_light(tmp_path: Path) -> None:
    data = copy.deepcopy(SHADOW)
    data["beams"].update(max_depth=-1, count=1500)
    multi = load_scene(_scene(tmp_path, data))
    assert multi.beams.attributes["depth"].max() >= 2
    data["beams"]["max_depth"] = 2
    (tmp_path / "single").mkdir()
    single = load_scene(_scene(tmp_path / "single", data))
    m, s = multi.render().image.sum(), single.render().image.sum()
    print(f"multiple / single scattering: {m / s:.3f}")
    assert m > 1.05 * s


def test_spot_generator_beams_stop_at_occluders(tmp_path: Path) -> None:
    data = json.loads((ROOT / "examples" / "spot_fog" / "scene.json").read_text())
    data["beams"]["count"] = 500
    data["occluders"] = [{"type": "plane", "point": [0, 1.0, 0], "normal": [0, 1, 0]}]
    beams = load_scene(_scene(tmp_path, data)).beams
    end = beams.start + beams.direction * beams.length[:, None]
    assert np.all(end[:, 1] >= 1.0 - 1e-9)
    assert np.isclose(end[:, 1], 1.0, atol=1e-9).mean() > 0.9


@pytest.mark.parametrize("change, start", [
    (lambda d: d.pop("lights"), "beams.generator: 'lights' emits from the scene's lights"),
    (lambda d: d["lights"][0].update(position=[0, 1, "x"]), "lights[0].position"),
    (lambda d: d["lights"][0].update(type="sun"), "lights[0].type"),
    (lambda d: d["lights"].append({"type": "directional", "direction": [0, -1, 0]})
     or d["medium"].pop("bounds"), "lights[1]: a directional light lights the medium's box"),
    (lambda d: d["lights"][0].update(beam_width=40), "lights[0].beam_width"),
    (lambda d: d["occluders"].append({"type": "mesh", "file": "nothere.obj"}),
     "occluders[2].file: file 'nothere.obj' not found"),
    (lambda d: d["occluders"][0].update(radius=-1), "occluders[0].radius"),
    (lambda d: d["beams"].update(sampler="halton"), "beams.sampler"),
])
def test_bad_lights_and_occluders_name_their_key(tmp_path: Path, change: Any,
                                                 start: str) -> None:
    data = copy.deepcopy(SHADOW)
    change(data)
    path = _scene(tmp_path, data)
    with pytest.raises(BeamslError) as info:
        load_scene(path)
    assert info.value.where == str(path)
    assert info.value.message.startswith(start), info.value.message


def test_a_bad_mesh_file_names_the_key(tmp_path: Path) -> None:
    data = copy.deepcopy(SHADOW)
    (tmp_path / "broken.obj").write_text("v 0 0 0\nv 1 0 0\n")  # no faces
    data["occluders"].append({"type": "mesh", "file": "broken.obj"})
    with pytest.raises(BeamslError) as info:
        load_scene(_scene(tmp_path, data))
    assert info.value.message.startswith("occluders[2].file: mesh 'broken.obj': "), \
        info.value.message


def test_lights_that_emit_nothing_are_refused_naming_the_scene(tmp_path: Path) -> None:
    # found by the scene+lights fuzz kind: the refusal named only emit_photons
    data = copy.deepcopy(SHADOW)
    data["lights"][0]["intensity"] = 0
    path = _scene(tmp_path, data)
    with pytest.raises(BeamslError) as info:
        load_scene(path)
    assert info.value.where == str(path)
    assert info.value.message.startswith("beams: the lights emit no power"), info.value.message
