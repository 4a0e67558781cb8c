"""The beamlight kind: what each beam sample sends to surfaces is programmable, with the
physically-based stdlib default (shading/pbgi.py, stdlib/beamlight.bsl)."""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

import beamsl
from beamsl.base.diagnostics import BeamslError
from beamsl.io.scene import load_scene
from beamsl.renderer.medium import Medium
from beamsl.shading.pbgi import beam_samples

ROOT = Path(__file__).resolve().parents[1]
FIG7 = ROOT / "examples" / "figure7"


def _beams(n: int = 300, seed: int = 3) -> beamsl.Beams:
    rng = np.random.default_rng(seed)
    return beamsl.Beams(start=rng.random((n, 3)), direction=rng.normal(size=(n, 3)),
                        length=0.2 + 3 * rng.random(n), radius=0.05,
                        power=rng.random((n, 3)), attributes={"w": rng.random(n)})


MEDIUM = Medium(sigma_s=np.array([0.3, 0.2, 0.1]), sigma_a=np.array([0.05, 0.1, 0.0]))


def test_physical_default_is_the_exact_scattered_power() -> None:
    b = _beams()
    st = MEDIUM.sigma_s + MEDIUM.sigma_a
    exact = (MEDIUM.sigma_s * b.power * -np.expm1(-st * b.length[:, None]) / st).sum(axis=0)
    for spacing in (0.013, 0.1, 1.0):
        got = beam_samples(b, MEDIUM, spacing).total_power
        assert np.abs(got / exact - 1).max() < 1e-12, spacing
    # per sample: the interval's integral, also where sigma_t is 0 in a channel
    thin = Medium(sigma_s=np.array([0.0, 1e-9, 0.5]), sigma_a=np.zeros(3))
    pts = beam_samples(b, thin, 0.05)
    st = thin.sigma_s
    with np.errstate(divide="ignore", invalid="ignore"):
        whole = np.where(st > 0, thin.sigma_s * b.power * -np.expm1(-st * b.length[:, None])
                         / np.where(st > 0, st, 1), 0.0).sum(axis=0)
    np.testing.assert_allclose(pts.total_power, whole, rtol=1e-12, atol=0)


def test_shader_scales_reads_attributes_and_params() -> None:
    b = _beams()
    phys = beam_samples(b, MEDIUM, 0.05)
    tint = beamsl.compile("beamlight tint(color k = color(2, 1, 0.5), attribute float w = 0)"
                          "{ emit = light_emit() * k * w; }")
    got = beam_samples(b, MEDIUM, 0.05, shader=tint)
    seg_w = np.repeat(b.attributes["w"], np.ceil(b.length / 0.05).astype(int))
    np.testing.assert_allclose(got.power, phys.power * [2, 1, 0.5] * seg_w[:, None],
                               rtol=1e-14)
    got2 = beam_samples(b, MEDIUM, 0.05, shader=tint, params={"k": [1, 1, 1]})
    np.testing.assert_allclose(got2.power, phys.power * seg_w[:, None], rtol=1e-14)
    np.testing.assert_array_equal(got.position, phys.position)


def test_emit_along_the_beam_and_time() -> None:
    b = _beams(50)
    ramp = beamsl.compile("beamlight ramp() { emit = color(v + 0.5 * dv + time); }")
    pts = beam_samples(b, MEDIUM, 0.1, shader=ramp, time=2.0)
    # P is the interval's midpoint: its distance from the start is v + dv / 2
    seg = np.repeat(np.arange(50), np.ceil(b.length / 0.1).astype(int))
    along = np.einsum("ij,ij->i", pts.position - b.start[seg], b.direction[seg])
    np.testing.assert_allclose(pts.power[:, 1], along + 2.0, rtol=1e-12)


def test_bad_emit_and_wrong_kinds() -> None:
    b = _beams(20)
    neg = beamsl.compile("beamlight neg() { emit = -light_emit(); }")
    with pytest.raises(BeamslError, match=r"emit is .* must be finite and >= 0"):
        beam_samples(b, MEDIUM, 0.1, shader=neg)
    render = beamsl.compile("shader s() { }")
    with pytest.raises(BeamslError, match="is a shader, which renders beams: lighting "
                       "surfaces from beams takes 'beamlight"):
        beam_samples(b, MEDIUM, 0.1, shader=render)
    bl = beamsl.compile("beamlight b() { }")
    with pytest.raises(BeamslError, match="is a beamlight, which lights surfaces from beams: "
                       "rendering needs a render shader"):
        beamsl.render(bl, b, beamsl.Camera(width=8, height=8))


def _scene(tmp_path: Path, beam_light: dict, size: tuple[int, int] = (64, 36)) -> Path:
    data = json.loads((FIG7 / "scene.json").read_text())
    for name in ("glow.bsl", "swirl.bsl", "teapot.obj"):
        (tmp_path / name).write_text((FIG7 / name).read_text())
    data["camera"]["width"], data["camera"]["height"] = size
    data["beams"]["count"], data["beams"]["vertices"] = 12, 16
    data["surfaces"]["beam_light"] = {**data["surfaces"]["beam_light"], **beam_light}
    data.pop("output", None)
    p = tmp_path / "scene.json"
    p.write_text(json.dumps(data))
    return p


def test_scene_beamlight_shader_end_to_end(tmp_path: Path) -> None:
    (tmp_path / "hue.bsl").write_text(
        "beamlight hue_light(float warm = 1 [[ float min = 0, float max = 4 ]],\n"
        "                    attribute float hue = 0.5)\n"
        "{\n    emit = light_emit() * mix(color(warm, 1, 1), color(1, 1, 3), hue);\n}\n")
    # theta 0: every sample its own light, so each channel is linear in its emit (the
    # tree's clusters are placed by power, which would move them a little)
    exact = {"theta": 0.0}
    phys = load_scene(_scene(tmp_path, exact)).render(layers=("indirect", "beams"))
    flat = load_scene(_scene(tmp_path, {**exact, "shader": "hue.bsl", "params": {"warm": 1}})
                      ).render(layers=("indirect", "beams"))
    hot = load_scene(_scene(tmp_path, {**exact, "shader": "hue.bsl", "params": {"warm": 3}})
                     ).render(layers=("indirect", "beams"))
    # the beams' own fog is the render shader's: unchanged
    np.testing.assert_array_equal(phys.layers["beams"], hot.layers["beams"])
    ind = [r.layers["indirect"].astype(np.float64).sum(axis=(0, 1)) for r in (phys, flat, hot)]
    assert ind[0].min() > 0
    # red grows with warm, green does not change; blue is boosted by the hue mix
    assert ind[2][0] > 1.5 * ind[1][0]
    np.testing.assert_allclose(ind[2][1], ind[1][1], rtol=1e-6)
    np.testing.assert_allclose(ind[1][1], ind[0][1], rtol=1e-6)
    assert ind[1][2] > 1.5 * ind[0][2]


@pytest.mark.parametrize("beam_light, match", [
    ({"shader": "glow.bsl"}, r"surfaces.beam_light.shader: 'glow' is a shader, which renders"),
    ({"params": {"k": 1}}, r"surfaces.beam_light.params: parameters need a 'shader'"),
    ({"shader": "b.bsl", "params": {"nope": 1}}, r"surfaces.beam_light.params"),
    ({"shader": "../outside.bsl"}, r"surfaces.beam_light.shader"),
])
def test_scene_beamlight_errors(tmp_path: Path, beam_light: dict, match: str) -> None:
    (tmp_path / "b.bsl").write_text("beamlight b() { }\n")
    with pytest.raises(BeamslError, match=match):
        load_scene(_scene(tmp_path, beam_light), access=beamsl.FileAccess.confined_to(
            tmp_path) if "outside" in str(beam_light) else beamsl.FileAccess())
