"""Section 5 (issue 14): the medium and beam power deduced from two target colours.

The colour C(v) of the paper is Equation 4's sigma_s Phi exp(-sigma_t z) exp(-sigma_t v): the
radiance of a beam seen side-on from distance z, without the phase function (constant in
that view) and without the kernel across the beam.  The round trips measure exactly that
from the renderer: a one-pixel-wide column of pixels straddles the beam at v, its radiance
is integrated across the beam's width (the kernel integrates to 1) and divided by the
phase function at 90 degrees."""
from __future__ import annotations

import copy
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import beamsl
from beamsl.base.diagnostics import BeamslError
from beamsl.cli import main
from beamsl.io.scene import scene_from_dict
from beamsl.renderer.deduce import TargetError, deduce

C1 = [1.0, 0.8, 0.6]
C2 = [0.4, 0.2, 0.1]
RADIUS = 0.02
ISOTROPIC = 1.0 / (4.0 * math.pi)
PHYSICAL = "shader physical() { }"


def column_camera(v: float, z: float) -> beamsl.Camera:
    """1 x 301 pixels looking side-on at the point v of a beam along +x from the origin,
    from distance z; the column spans the beam's width 1.5 times."""
    fov = 2.0 * math.degrees(math.atan(1.5 * RADIUS / z))
    return beamsl.Camera(position=(v, 0.0, z), look_at=(v, 0.0, 0.0), fov=fov, width=1,
                         height=301)


def width_integral(image: np.ndarray, camera: beamsl.Camera) -> np.ndarray:
    """The column's radiance integrated over u, the rays' distance from the beam axis
    (the camera's rays have no x component, so u = z * dir.y)."""
    u = camera.position[2] * camera.ray_directions()[:, 0, 1]
    col = image[:, 0, :].astype(np.float64)
    order = np.argsort(u)
    return np.trapezoid(col[order], u[order], axis=0)


def measured(power: np.ndarray, medium: beamsl.Medium, v: float, z: float,
             kernel: str = "epanechnikov", length: float = 20.0) -> np.ndarray:
    """The colour the renderer gives a beam of ``power`` at ``v``, seen side-on from z."""
    beams = beamsl.Beams(start=[[0.0, 0.0, 0.0]], direction=[[1.0, 0.0, 0.0]],
                         length=[length], radius=[RADIUS], power=[power])
    cam = column_camera(v, z)
    image = beamsl.render(beamsl.compile(PHYSICAL), beams, cam, medium,
                          options=beamsl.RenderOptions(kernel=kernel)).image
    assert np.count_nonzero(image[:, 0, 0]) > 100  # the column straddles the beam
    return width_integral(image, cam) / ISOTROPIC


@pytest.mark.parametrize("kernel", ["epanechnikov", "box"])
def test_equation_6_round_trip_through_the_renderer(kernel: str) -> None:
    d, z = 2.5, 4.0
    found = deduce(C1, C2, d, power=20.0, eye_distance=z)
    assert found.equation == 6 and not found.changed
    np.testing.assert_allclose(found.power, 20.0)
    assert np.all(found.sigma_s <= found.sigma_t)
    med = found.medium()
    got1 = measured(found.power, med, 0.0, z, kernel)
    got2 = measured(found.power, med, d, z, kernel)
    np.testing.assert_allclose(got1, C1, rtol=0.01)
    np.testing.assert_allclose(got2, C2, rtol=0.01)


def test_equation_7_round_trip_through_a_scene_file(tmp_path: Path) -> None:
    """Albedo fixed: the scene sets every beam's power to the deduced one."""
    d, z, albedo = 5.0, 3.0, [0.7, 0.8, 0.9]
    beams = beamsl.Beams(start=[[0.0, 0.0, 0.0]], direction=[[1.0, 0.0, 0.0]],
                         length=[20.0], radius=[RADIUS], power=[[1.0, 1.0, 1.0]])
    beamsl.save_beams(beams, tmp_path / "beam.npz")
    (tmp_path / "physical.bsl").write_text(PHYSICAL)
    scene: dict[str, Any] = {
        "shader": "physical.bsl", "beams": "beam.npz",
        "medium": {"colors": {"start": C1, "end": C2, "distance": d, "eye_distance": z,
                              "albedo": albedo}}}
    found = deduce(C1, C2, d, albedo=albedo, eye_distance=z)
    got = []
    for v in (0.0, d):
        cam = column_camera(v, z)
        scene["camera"] = {"position": list(cam.position), "look_at": [v, 0.0, 0.0],
                           "fov": cam.fov, "width": 1, "height": 301}
        sc = scene_from_dict(copy.deepcopy(scene), tmp_path, "scene.json")
        np.testing.assert_allclose(sc.beams.power[0], found.power, rtol=1e-6)
        np.testing.assert_allclose(sc.medium.sigma_s / sc.medium.sigma_t, albedo, rtol=1e-6)
        got.append(width_integral(sc.render().image, sc.camera) / ISOTROPIC)
    np.testing.assert_allclose(got[0], C1, rtol=0.01)
    np.testing.assert_allclose(got[1], C2, rtol=0.01)


def test_nearest_answer_renders_the_colours_it_reports() -> None:
    d, z = 1.0, 2.0
    found = deduce(C1, [0.4, 0.9, 0.1], d, power=1.0, eye_distance=z, nearest=True)
    assert found.changed and all(found.notes)
    med = found.medium()
    np.testing.assert_allclose(measured(found.power, med, 0.0, z), found.c1, rtol=0.01)
    np.testing.assert_allclose(measured(found.power, med, d, z), found.c2, rtol=0.01)


def test_the_equations_as_printed_at_distance_1() -> None:
    c1, c2, phi, z, alpha = np.array(C1), np.array(C2), 3.0, 0.5, 0.6
    six = deduce(c1, c2, power=phi, eye_distance=z, nearest=False)
    np.testing.assert_allclose(six.sigma_t, -np.log(c2 / c1), rtol=1e-12)
    np.testing.assert_allclose(six.sigma_s, c1 / phi * (c1 / c2) ** z, rtol=1e-12)
    seven = deduce(c1, c2, albedo=alpha, eye_distance=z)
    np.testing.assert_allclose(seven.sigma_s, -alpha * np.log(c2 / c1), rtol=1e-12)
    np.testing.assert_allclose(seven.power, c1 / seven.sigma_s * (c1 / c2) ** z, rtol=1e-12)
    # footnote 1: another canonical distance scales sigma uniformly
    far = deduce(c1, c2, 4.0, albedo=alpha)
    np.testing.assert_allclose(far.sigma_t, deduce(c1, c2, albedo=alpha).sigma_t / 4.0)
    # a grey number is all three channels
    np.testing.assert_allclose(deduce(0.5, 0.25, power=1).sigma_t, [math.log(2)] * 3)
    np.testing.assert_allclose(seven.medium().sigma_s, seven.sigma_s)


@pytest.mark.parametrize("c1, c2, kw, target, channel, phrase", [
    ([1, 0.8, 0.6], [0.4, 0.9, 0.1], {"power": 10}, "c2", 1,
     "channel g: C2 = 0.9 is not below C1 = 0.8"),
    ([1, 0.8, 0.6], [0.4, 0.8, 0.1], {"albedo": 0.5}, "c2", 1, "needs C2 < C1"),
    ([1, 0.0, 0.6], [0.4, 0.2, 0.1], {"power": 10}, "c1", 1, "channel g: C1 = 0 must be > 0"),
    ([1, 0.8, 0.6], [0.4, 0.2, -0.1], {"power": 10}, "c2", 2,
     "channel b: C2 = -0.1 must be > 0"),
    ([1, 0.8, math.nan], C2, {"power": 10}, "c1", 2, "channel b: C1 = nan is not a finite"),
    (C1, C2, {"power": [10, 0, 10]}, "power", 1, "channel g: power = 0 must be > 0"),
    (C1, C2, {"albedo": [0.5, 0.5, 1.5]}, "albedo", 2, "channel b: albedo = 1.5 is above 1"),
    (C1, C2, {"power": 1, "distance": 1}, None, 0,
     "channel r: with power 1 these colours need sigma_s = 1 > sigma_t = 0.916291"),
    (C1, C2, {"power": 1, "distance": 0}, "distance", None, "distance must be a finite "
     "number > 0, got 0"),
    (C1, C2, {"power": 1, "distance": -2.0}, "distance", None, "got -2.0"),
    (C1, C2, {"power": 1, "eye_distance": -1}, "eye_distance", None, "eye distance must"),
    (C1, C2, {}, None, None, "give exactly one of power"),
    (C1, C2, {"power": 1, "albedo": 0.5}, None, None, "give exactly one of power"),
    ("red", C2, {"power": 1}, "c1", None, "C1 must be a number or 3 numbers"),
    ([1, 2], C2, {"power": 1}, "c1", None, "C1 must be a number or 3 numbers"),
])
def test_invalid_targets_name_the_channel_and_value(c1: Any, c2: Any, kw: dict, target: Any,
                                                    channel: Any, phrase: str) -> None:
    with pytest.raises(TargetError) as info:
        deduce(c1, c2, **kw)
    assert phrase in info.value.message, info.value.message
    assert (info.value.target, info.value.channel) == (target, channel)
    assert isinstance(info.value, BeamslError)


def test_too_little_power_names_the_power_that_suffices() -> None:
    with pytest.raises(TargetError, match=r"give power >= 1\.09136") as info:
        deduce(C1, C2, power=1.0)
    assert info.value.channel == 0
    ok = deduce(C1, C2, power=[1.0914, 1.0, 1.0])  # just above the bound for red
    assert ok.albedo[0] == pytest.approx(1.0, abs=1e-3)


def _log_distance(found: Any, c1: np.ndarray, c2: np.ndarray) -> np.ndarray:
    return np.hypot(np.log(found.c1 / c1), np.log(found.c2 / c2))


def test_nearest_with_power_is_the_nearest_physical_medium() -> None:
    """Against a brute-force search over media with 0 < sigma_s <= sigma_t: no sampled
    medium gives colours nearer the targets (in log space) than the nearest answer."""
    c1, c2 = np.array([1.0, 0.8, 0.6]), np.array([0.4, 0.9, 0.1])
    phi, d, z = 1.0, 1.5, 2.0
    found = deduce(c1, c2, d, power=phi, eye_distance=z, nearest=True)
    assert np.all(found.sigma_s <= found.sigma_t * (1 + 1e-9))
    np.testing.assert_allclose(found.color(0.0), found.c1, rtol=1e-12)
    np.testing.assert_allclose(found.color(d), found.c2, rtol=1e-12)
    best = _log_distance(found, c1, c2)
    rng = np.random.default_rng(5)
    st = np.exp(rng.uniform(-8, 4, 200_000))
    ss = st * rng.uniform(0, 1, st.size) ** 4
    for k in range(3):
        x = np.log(ss * phi) - st * z
        y = x - st * d
        dist = np.hypot(x - np.log(c1[k]), y - np.log(c2[k]))
        assert dist.min() >= best[k] - 1e-6, (k, dist.min(), best[k])
    assert "C1 1 -> " in found.notes[0] and "sigma_s <= sigma_t" in found.notes[0]


def test_nearest_fixes_and_explains_each_channel() -> None:
    found = deduce([1.0, 0.8, 0.0], [0.4, 0.9, -1.0], albedo=[1.2, 0.5, 0.5], nearest=True)
    r, g, b = found.notes
    assert r == "albedo 1.2 lowered to 1"
    assert found.albedo[0] == pytest.approx(1.0)
    np.testing.assert_allclose([found.c1[0], found.c2[0]], [1.0, 0.4])
    assert g.startswith("C1 0.8 -> 0.852803, C2 0.9 -> 0.844275")
    assert found.c2[1] == pytest.approx(0.99 * found.c1[1])
    assert math.sqrt(found.c1[1] * found.c2[1]) == pytest.approx(math.sqrt(0.8 * 0.9))
    assert b.startswith("C1 = 0 is not positive: a black channel")
    assert found.sigma_s[2] == found.sigma_a[2] == found.power[2] == 0.0
    np.testing.assert_allclose(found.color(1.0), found.c2, rtol=1e-12)
    zero = deduce(0.5, [0.25, 0.0, 0.25], power=10, nearest=True)
    assert zero.notes[1].startswith("C2 = 0 raised to 5e-07")
    assert zero.notes[0] == zero.notes[2] == ""
    assert zero.sigma_t[1] == pytest.approx(math.log(1e6))
    with pytest.raises(TargetError, match="not a finite"):
        deduce([1, math.nan, 1], C2, power=1, nearest=True)


def test_deduced_values_beyond_float32_are_refused() -> None:
    with pytest.raises(TargetError, match=r"channel r: the deduced power \(inf\) is "
                                          r"beyond the renderer's float32 range"):
        deduce([1.0, 1, 1], [1e-30, 0.5, 0.5], 0.01, albedo=1, eye_distance=10)
    with pytest.raises(TargetError, match="> 1\\): the beam would be brighter than any "
                                          "medium makes it; give a darker C1;"):
        deduce([1.0, 1, 1], [1e-30, 0.5, 0.5], 0.01, power=1, eye_distance=10)


# -- beamslc deduce --------------------------------------------------------------------------

def test_cli_prints_the_parameters(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["deduce", "--c1", "1,0.8,0.6", "--c2", "0.4,0.2,0.1", "--distance", "5",
                 "--power", "10"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("Equation 6 (power fixed)")
    assert "  sigma_s           0.1         0.08         0.06" in out
    assert 'scene: "medium": {"sigma_s": [0.1, 0.08, 0.06], "sigma_a": [0.083258146' in out
    assert main(["deduce", "--c1", "0.5", "--c2", "0.25", "--albedo", "0.8", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["equation"] == 7 and data["albedo"] == pytest.approx([0.8] * 3)
    assert data["sigma_t"] == pytest.approx([math.log(2)] * 3)
    assert data["medium"]["sigma_s"] == data["sigma_s"] and data["notes"] == {}


def test_cli_nearest_and_target_errors(capsys: pytest.CaptureFixture[str]) -> None:
    args = ["deduce", "--c1", "1,0.8,0.6", "--c2", "0.4,0.9,0.1", "--power", "10"]
    assert main(args) == 1
    err = capsys.readouterr().err
    assert err.startswith("beamslc: error: --c2: channel g: C2 = 0.9 is not below C1 = 0.8")
    assert "(--nearest)" in err and "Traceback" not in err
    assert main([*args, "--nearest", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["changed"] and list(data["notes"]) == ["g"]
    assert main(["deduce", "--c1", "1", "--c2", "0.4", "--power", "1"]) == 1
    assert "beamslc: error: channel r: with power 1" in capsys.readouterr().err


@pytest.mark.parametrize("args, phrase", [
    (["--c1", "1,0.8", "--c2", "0.4", "--power", "1"], "--c1: needs r,g,b or one number"),
    (["--c1", "1,x,1", "--c2", "0.4", "--power", "1"], "--c1: needs r,g,b or one number"),
    (["--c1", "1,nan,1", "--c2", "0.4", "--power", "1"], "channel g is not a finite number"),
    (["--c1", "1", "--c2", "0.4"], "one of the arguments --power --albedo is required"),
    (["--c1", "1", "--c2", "0.4", "--power", "1", "--albedo", "1"], "not allowed with"),
    (["--c1", "1", "--c2", "0.4", "--power", "1", "--distance", "0"], "needs a number > 0"),
    (["--c1", "1", "--c2", "0.4", "--power", "1", "--eye-distance", "-1"],
     "needs a number >= 0"),
    (["--c2", "0.4", "--power", "1"], "the following arguments are required: --c1"),
])
def test_cli_bad_flags_exit_2(args: list[str], phrase: str,
                              capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as info:
        main(["deduce", *args])
    assert info.value.code == 2
    err = capsys.readouterr().err
    assert phrase in err and "Traceback" not in err


# -- the scene file's medium.colors -----------------------------------------------------------

@pytest.fixture()
def scene_base(tmp_path: Path) -> dict[str, Any]:
    (tmp_path / "physical.bsl").write_text(PHYSICAL)
    return {"shader": "physical.bsl",
            "camera": {"position": [0, 0, 4], "look_at": [0, 0, 0], "width": 8, "height": 4},
            "beams": {"generator": "spot", "position": [0, 0, 0], "direction": [1, 0, 0],
                      "cone_angle": 10, "power": [5, 5, 5], "count": 4, "radius": 0.05}}


def _load(tmp_path: Path, base: dict[str, Any], medium: dict[str, Any]) -> Any:
    return scene_from_dict({**base, "medium": medium}, tmp_path, "scene.json")


def test_scene_colors_give_the_deduced_medium(tmp_path: Path, scene_base: dict) -> None:
    sc = _load(tmp_path, scene_base, {"colors": {"start": C1, "end": C2, "distance": 5,
                                                 "power": 10}, "phase": "hg", "g": 0.3})
    found = deduce(C1, C2, 5, power=10)
    np.testing.assert_allclose(sc.medium.sigma_s, found.sigma_s)
    np.testing.assert_allclose(sc.medium.sigma_a, found.sigma_a)
    assert sc.medium.phase == "hg" and sc.medium.g == 0.3
    np.testing.assert_allclose(sc.beams.power, 5 / 4)  # Eq. 6 leaves the beams' power
    sc = _load(tmp_path, scene_base, {"colors": {"start": 0.5, "end": 0.25, "albedo": 0.5,
                                                 "eye_distance": 2}})
    np.testing.assert_allclose(sc.beams.power, deduce(0.5, 0.25, albedo=0.5,
                                                      eye_distance=2).power[None].repeat(4, 0))
    sc = _load(tmp_path, scene_base, {"colors": {"start": C1, "end": [0.4, 0.9, 0.1],
                                                 "power": 10, "nearest": True}})
    near = deduce(C1, [0.4, 0.9, 0.1], power=10, nearest=True)
    np.testing.assert_allclose(sc.medium.sigma_t, near.sigma_t)


@pytest.mark.parametrize("colors, start, phrase", [
    ({"start": C1, "end": [0.4, 0.9, 0.1], "power": 10}, "medium.colors.end[1]: ",
     "channel g: C2 = 0.9 is not below C1 = 0.8"),
    ({"start": C1, "end": 0.9, "power": 10}, "medium.colors.end: ", "channel g: C2 = 0.9"),
    ({"start": [1, 0, 1], "end": C2, "power": 10}, "medium.colors.start[1]: ",
     "C1 = 0 must be > 0"),
    ({"start": C1, "end": C2, "albedo": [1, 1, 2]}, "medium.colors.albedo[2]: ",
     "albedo = 2 is above 1"),
    ({"start": C1, "end": C2, "power": 1}, "medium.colors: ", "channel r: with power 1"),
    ({"start": C1, "end": C2}, "medium.colors: ", "give exactly one of power"),
    ({"start": C1, "end": C2, "power": 1, "distance": 0}, "medium.colors.distance: ",
     "must be a number in (0,"),
    ({"start": C1, "end": [0.1, "x", 0.1], "power": 1}, "medium.colors.end", "a number"),
    ({"end": C2, "power": 1}, "medium.colors.start: ", "missing"),
    ({"start": C1, "end": C2, "power": 1, "nearst": True}, "unknown key 'medium.colors."
     "nearst'", "did you mean 'nearest'?"),
])
def test_scene_colors_errors_name_the_key(tmp_path: Path, scene_base: dict, colors: dict,
                                          start: str, phrase: str) -> None:
    with pytest.raises(BeamslError) as info:
        _load(tmp_path, scene_base, {"colors": colors})
    assert info.value.where == "scene.json"
    assert info.value.message.startswith(start), info.value.message
    assert phrase in info.value.message, info.value.message


def test_scene_colors_exclude_sigma_and_target(tmp_path: Path, scene_base: dict) -> None:
    colors = {"start": C1, "end": C2, "power": 10}
    for extra, key in (({"sigma_s": 0.1}, "medium.sigma_s"),
                       ({"target": {"c1": 1, "c2": 0.5, "power": 1}}, "medium.target")):
        with pytest.raises(BeamslError, match="not allowed with 'colors'") as info:
            _load(tmp_path, scene_base, {"colors": colors, **extra})
        assert info.value.message.startswith(key + ":")
