"""Surface photons (the paper's Section 4) by photon-map density estimation: the floor under
a spot in fog, straight from the light against its exact shadow-ray irradiance, and after
one scattering in the medium against the point-based estimate from the light's beams (two
independent estimators of the same light); and the scene key."""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

import beamsl
from beamsl.base.diagnostics import BeamslError
from beamsl.generation.lights import SpotLight, emit_photons
from beamsl.generation.occluders import Occluders
from beamsl.generation.photons import trace_photon_paths, trace_photons
from beamsl.io.scene import load_scene
from beamsl.shading.photon_map import PhotonMap, photon_irradiance
from beamsl.shading.surfaces import BeamLight, shade_surfaces

BOX = ((-4.0, -1.0, -4.0), (4.0, 4.0, 4.0))
MED = beamsl.Medium(sigma_s=np.array([0.1, 0.08, 0.06]), sigma_a=0.02, phase="hg", g=0.3,
                    bounds=BOX)
SPOT = SpotLight([0, 3.5, 0], [0, -1, 0], intensity=[20, 18, 16], cutoff_angle=25,
                 beam_width=18)
CAM = beamsl.Camera(position=(0, 3, 4), look_at=(0, 0, 0), fov=40, width=48, height=36)
COUNT = 300_000


def _floor() -> Occluders:
    occ = Occluders()
    occ.add_plane([0, 0, 0], [0, 1, 0], albedo=0.5)
    return occ


@pytest.fixture(scope="module")
def traced() -> object:
    return trace_photon_paths(emit_photons([SPOT], COUNT, seed=3, bounds=BOX), MED,
                              bounds=BOX, occluders=_floor(), max_depth=3, seed=3)


def _radiance(photons: object, k: int, min_depth: int) -> np.ndarray:
    return shade_surfaces(CAM, _floor(), [], MED, photons=photons,
                          photon_map=PhotonMap(k=k, min_depth=min_depth)).indirect


def _rel(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.linalg.norm(a - b) / np.linalg.norm(b))


def test_tracing_keeps_its_beams(traced: object) -> None:
    beams = trace_photons(emit_photons([SPOT], COUNT, seed=3, bounds=BOX), MED, bounds=BOX,
                          occluders=_floor(), max_depth=3, seed=3)
    np.testing.assert_array_equal(beams.start, traced.beams.start)
    np.testing.assert_array_equal(beams.power, traced.beams.power)
    sp = traced.surface
    assert set(np.unique(sp.depth)) == {0.0, 1.0}  # max_depth 3: direct and one event
    np.testing.assert_allclose(sp.position[:, 1], 0.0, atol=1e-12)  # on the floor
    np.testing.assert_allclose(sp.normal, np.tile([0, 1, 0], (len(sp), 1)))


def test_direct_photons_converge_to_the_exact_irradiance(traced: object) -> None:
    exact = shade_surfaces(CAM, _floor(), [SPOT], MED).direct
    direct = traced.surface.subset(traced.surface.depth == 0)
    errs = {k: _rel(_radiance(direct, k, 0), exact) for k in (64, 256)}
    total = _radiance(direct, 256, 0).sum() / exact.sum() - 1
    print(f"photon map, direct light, {COUNT} photons: rel L2 {errs[64]:.2%} at k = 64, "
          f"{errs[256]:.2%} at k = 256; total {total:+.2%}")
    assert errs[64] < 0.11 and errs[256] < 0.07 and abs(total) < 0.03
    # variance: the error halves as k grows 4x (the bias of a wider kernel still small)
    assert 1.4 < errs[64] / errs[256] < 2.6


def test_scattered_photons_match_point_based_light_from_the_beams(traced: object) -> None:
    """Light scattered once in the fog onto the floor: depth-1 surface photons (photon
    map) against the light the depth-0 beams scatter (pbgi.py's samples, summed exactly,
    no shadows: nothing shadows the floor)."""
    b = traced.beams
    first = np.flatnonzero(b.attributes["depth"] == 0)
    pick = first[:16384]  # a prefix of the lights' Sobol' points (a stride would alias)
    sub = b.subset(pick)
    sub.power = sub.power * (len(first) / len(pick))
    pbgi = shade_surfaces(CAM, _floor(), [], MED, beams=sub,
                          beam_light=BeamLight(spacing=0.2, theta=0.2, shadows=False)).indirect
    photons = _radiance(traced.surface, 256, 1)
    total = photons.sum() / pbgi.sum() - 1
    err = _rel(photons, pbgi)
    print(f"photon map vs PBGI, once-scattered light on the floor: total {total:+.2%}, "
          f"rel L2 {err:.2%} (k = 256, {int((traced.surface.depth == 1).sum())} photons)")
    assert abs(total) < 0.02 and err < 0.2  # the error per pixel is the photons' noise


def test_scene_key_adds_the_indirect_term(tmp_path: Path) -> None:
    (tmp_path / "s.bsl").write_text("shader s() { }\n")
    data = {"shader": "s.bsl",
            "camera": {"position": [0, 3, 4], "look_at": [0, 0, 0], "fov": 40, "width": 32,
                       "height": 24},
            "medium": {"sigma_s": [0.1, 0.08, 0.06], "sigma_a": 0.02, "phase": "hg",
                       "g": 0.3, "bounds": [[-4, -1, -4], [4, 4, 4]]},
            "lights": [{"type": "spot", "position": [0, 3.5, 0], "direction": [0, -1, 0],
                        "intensity": [20, 18, 16], "cutoff_angle": 25, "beam_width": 18}],
            "occluders": [{"type": "plane", "point": [0, 0, 0], "normal": [0, 1, 0]}],
            "beams": {"generator": "lights", "count": 20000, "max_depth": 3, "radius": 0.05}}
    path = tmp_path / "scene.json"
    path.write_text(json.dumps(data))
    plain = load_scene(path).render(layers=("direct", "indirect"))
    assert plain.layers["indirect"].max() == 0.0
    data["surfaces"] = {"photons": {"k": 32}}
    path.write_text(json.dumps(data))
    lit = load_scene(path).render(layers=("direct", "indirect", "groups"))
    ind, direct = lit.layers["indirect"].astype(np.float64), lit.layers["direct"]
    assert 0.03 < ind.sum() / direct.sum() < 0.3  # the fog's light on the floor, ~12 %
    np.testing.assert_array_equal(direct, plain.layers["direct"])
    # the light's group holds its photons' light too: the groups still sum to the image
    np.testing.assert_allclose(lit.layers["group_default"], lit.image, rtol=1e-5, atol=1e-7)
    data["beams"] = "none.npz"
    beamsl.save_beams(beamsl.Beams(start=[[0, 1, 0]], direction=[[1, 0, 0]], length=[1.0],
                                   radius=0.01, power=[1.0]), tmp_path / "none.npz")
    path.write_text(json.dumps(data))
    with pytest.raises(BeamslError, match="surfaces.photons: surface photons come from"):
        load_scene(path)
    data["beams"] = {"generator": "lights", "count": 100, "radius": 0.05}
    data["surfaces"] = {"photons": {}, "beam_light": {}}
    path.write_text(json.dumps(data))
    with pytest.raises(BeamslError, match="'photons' and 'beam_light' both light"):
        load_scene(path)
    data["surfaces"] = {"photons": {"k": 0}}
    path.write_text(json.dumps(data))
    with pytest.raises(BeamslError, match=r"surfaces.photons.k") as err:
        load_scene(path)
    assert err.value.where == str(path)
    data["surfaces"] = {"photons": {"k": 16.0, "min_depth": 1.0}}  # JSON's integers
    path.write_text(json.dumps(data))
    assert load_scene(path).photon_map.k == 16


def test_shot_example(tmp_path: Path) -> None:
    """examples/shot at a small size and photon count: the textured floor's tiles show in
    the direct layer, the photons light it indirectly, and the layers add up to the image."""
    root = Path(__file__).resolve().parents[1] / "examples" / "shot"
    data = json.loads((root / "scene.json").read_text())
    data["camera"]["width"], data["camera"]["height"] = 64, 36
    data["beams"]["count"] = 20000
    data.pop("output")
    for f in root.iterdir():
        (tmp_path / f.name).write_bytes(f.read_bytes())
    (tmp_path / "scene.json").write_text(json.dumps(data))
    res = load_scene(tmp_path / "scene.json").render(layers=("beams", "direct", "indirect"))
    lay = {k: v.astype(np.float64) for k, v in res.layers.items()}
    np.testing.assert_allclose(lay["beams"] + lay["direct"] + lay["indirect"], res.image,
                               rtol=1e-5, atol=1e-6)
    assert 0.05 < lay["indirect"].sum() / lay["direct"].sum() < 1.0  # unlit floor sees the fog
    floor = lay["direct"][30:, :, :]  # the floor's rows: the tiles' two colours
    warm = floor[..., 0] / np.maximum(floor[..., 2], 1e-12)
    lit = floor.max(axis=2) > 0.2 * floor.max()
    assert warm[lit].max() > 1.5 * warm[lit].min()
