"""Albedo textures on surfaces: a plane's repeating texture and a mesh's OBJ texture
coordinates, against the untextured render times the texture's analytic value at each hit
(a ramp, which bilinear filtering reproduces exactly between texel centres)."""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

import beamsl
from beamsl.base.diagnostics import BeamslError
from beamsl.base.images import write_image
from beamsl.generation.lights import PointLight
from beamsl.generation.occluders import Occluders
from beamsl.io.scene import load_scene
from beamsl.renderer.texture import load_surface_texture
from beamsl.shading.surfaces import shade_surfaces

W, H = 16, 8
CAM = beamsl.Camera(position=(0.3, 2.0, 3.0), look_at=(0.4, 0, 0.2), fov=50, width=48,
                    height=36)
LIGHT = [PointLight(position=[0.5, 2.0, 0.5], intensity=3.0)]
MEDIUM = beamsl.Medium(sigma_s=np.array([0.05, 0.05, 0.05]), sigma_a=np.zeros(3))


def ramp(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """The texture's value at (u, v) in [0.5/W, 1 - 0.5/W] x [0.5/H, 1 - 0.5/H]: red grows
    with u, blue with v, green constant."""
    return np.stack([0.1 + 0.8 * u, np.full_like(u, 0.5), 0.2 + 0.6 * v], axis=-1)


@pytest.fixture(scope="module")
def texture_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    i = (np.arange(W) + 0.5) / W
    j = 1.0 - (np.arange(H) + 0.5) / H  # row 0 is the image's top: v = 1
    texels = ramp(i[None, :].repeat(H, 0), j[:, None].repeat(W, 1)).astype(np.float32)
    path = tmp_path_factory.mktemp("tex") / "ramp.exr"
    write_image(path, texels, dtype="float")
    return path


def _hits_on_floor() -> tuple[np.ndarray, np.ndarray]:
    dirs = CAM.ray_directions().reshape(-1, 3)
    eye = np.asarray(CAM.position, dtype=np.float64)
    t = -eye[1] / dirs[:, 1]
    return eye + t[:, None] * dirs, dirs[:, 1] < 0


def _interior(u: np.ndarray, v: np.ndarray, margin: float = 0.02) -> np.ndarray:
    fu, fv = u - np.floor(u), v - np.floor(v)
    return ((fu > 0.5 / W + margin) & (fu < 1 - 0.5 / W - margin) &
            (fv > 0.5 / H + margin) & (fv < 1 - 0.5 / H - margin))


def test_plane_texture_repeats_along_its_tangents(texture_file: Path) -> None:
    tex = load_surface_texture(texture_file)
    scale = 0.7
    plain, textured = Occluders(), Occluders()
    plain.add_plane([0, 0, 0], [0, 1, 0], albedo=1.0)
    textured.add_plane([0, 0, 0], [0, 1, 0], albedo=1.0, texture=tex, texture_scale=scale)
    ref = shade_surfaces(CAM, plain, LIGHT, MEDIUM).direct.reshape(-1, 3)
    got = shade_surfaces(CAM, textured, LIGHT, MEDIUM).direct.reshape(-1, 3)
    x, floor = _hits_on_floor()
    # a floor (normal +y): u along +x, v along -z (Mitsuba's coordinate_system)
    u, v = x[:, 0] / scale, -x[:, 2] / scale
    keep = floor & _interior(u, v) & (ref.max(axis=1) > 0)
    assert keep.sum() > 300 and len(np.unique(np.floor(u[keep]))) >= 3  # several repeats
    want = ref[keep] * ramp(u[keep] - np.floor(u[keep]), v[keep] - np.floor(v[keep]))
    err = np.abs(got[keep] - want).max() / want.max()
    print(f"plane texture: max error {err:.2e} over {keep.sum()} pixels")
    assert err < 1e-6  # float32 texels


def test_mesh_texture_at_obj_texture_coordinates(tmp_path: Path, texture_file: Path) -> None:
    lx, lz = 1.5, 1.2  # a quad on the floor whose (u, v) is (x / lx, -z / lz)
    obj = tmp_path / "quad.obj"
    obj.write_text(f"v 0 0 0\nv {lx} 0 0\nv {lx} 0 {-lz}\nv 0 0 {-lz}\n"
                   "vt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\nf 1/1 2/2 3/3\nf 1/1 3/3 4/4\n")
    plain, textured = Occluders(), Occluders()
    plain.add_mesh(obj, albedo=0.9)
    textured.add_mesh(obj, albedo=0.9, texture=load_surface_texture(texture_file))
    cam = beamsl.Camera(position=(0.75, 2.0, 1.0), look_at=(0.75, 0, -0.6), fov=55,
                        width=48, height=36)
    ref = shade_surfaces(cam, plain, LIGHT, MEDIUM).direct.reshape(-1, 3)
    got = shade_surfaces(cam, textured, LIGHT, MEDIUM).direct.reshape(-1, 3)
    dirs = cam.ray_directions().reshape(-1, 3)
    eye = np.asarray(cam.position, dtype=np.float64)
    x = eye + (-eye[1] / dirs[:, 1])[:, None] * dirs
    u, v = x[:, 0] / lx, -x[:, 2] / lz
    keep = (u > 0) & (u < 1) & (v > 0) & (v < 1) & _interior(u, v) & (ref.max(axis=1) > 0)
    assert keep.sum() > 150
    want = ref[keep] * ramp(u[keep], v[keep])
    err = np.abs(got[keep] - want).max() / want.max()
    print(f"mesh texture: max error {err:.2e} over {keep.sum()} pixels")
    assert err < 1e-6


def _scene(tmp_path: Path, texture_file: Path, **plane: object) -> Path:
    data = {"shader": "s.bsl", "beams": "dim.npz",
            "camera": {"position": [0.3, 2.0, 3.0], "look_at": [0.4, 0, 0.2], "fov": 50,
                       "width": 32, "height": 24},
            "medium": {"sigma_s": 0.05, "sigma_a": 0.0},
            "lights": [{"type": "point", "position": [0.5, 2.0, 0.5], "intensity": 3.0}],
            "occluders": [{"type": "plane", "point": [0, 0, 0], "normal": [0, 1, 0],
                           "albedo": 1.0, **plane}]}
    (tmp_path / "s.bsl").write_text("shader s() { }\n")
    beamsl.save_beams(beamsl.Beams(start=[[0, 1, 0]], direction=[[1, 0, 0]], length=[0.01],
                                   radius=0.001, power=[1e-6]), tmp_path / "dim.npz")
    (tmp_path / "ramp.exr").write_bytes(texture_file.read_bytes())
    p = tmp_path / "scene.json"
    p.write_text(json.dumps(data))
    return p


def test_scene_file_texture_key(tmp_path: Path, texture_file: Path) -> None:
    plain = load_scene(_scene(tmp_path, texture_file)).render(layers=("direct",))
    tex = load_scene(_scene(tmp_path, texture_file, texture="ramp.exr", texture_scale=0.7)
                     ).render(layers=("direct",))
    a, b = plain.layers["direct"].astype(np.float64), tex.layers["direct"].astype(np.float64)
    lit = a.max(axis=2) > 1e-3
    ratio = b[lit] / a[lit]
    assert ratio[:, 1] == pytest.approx(0.5, rel=1e-3)  # green is 0.5 everywhere
    assert ratio[:, 0].min() < 0.3 and ratio[:, 0].max() > 0.7  # red ramps along u


def test_texture_errors(tmp_path: Path, texture_file: Path) -> None:
    with pytest.raises(BeamslError, match=r"occluders\[0\]\.texture: file 'missing.png' not"):
        load_scene(_scene(tmp_path, texture_file, texture="missing.png"))
    (tmp_path / "junk.png").write_bytes(b"not a png")
    with pytest.raises(BeamslError, match=r"occluders\[0\]\.texture: texture 'junk.png': "):
        load_scene(_scene(tmp_path, texture_file, texture="junk.png"))
    with pytest.raises(BeamslError, match="occluders.0..texture_scale"):
        load_scene(_scene(tmp_path, texture_file, texture="ramp.exr", texture_scale=-1))
    hot = tmp_path / "hot.exr"
    write_image(hot, np.full((2, 2, 3), 1.5, np.float32), dtype="float")
    with pytest.raises(BeamslError, match=r"texel \(0, 0\) channel R is 1.5: an albedo"):
        load_surface_texture(hot)
    bare = tmp_path / "bare.obj"
    bare.write_text("v 0 0 0\nv 1 0 0\nv 0 0 1\nf 1 2 3\n")
    with pytest.raises(BeamslError, match="needs texture coordinates"):
        Occluders().add_mesh(bare, texture=load_surface_texture(texture_file))
