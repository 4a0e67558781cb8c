"""Surfaces lit by the lights: the floor under a Mitsuba spot in fog against an independent
float64 evaluation of the same integral (closed form for a delta light: no sampling), the
sphere's shadow on it, and an area light's estimate converging."""
from __future__ import annotations

import math

import numpy as np
import pytest

import beamsl
from beamsl.generation.lights import PointLight, RectLight, SpotLight
from beamsl.generation.occluders import Occluders, stop_camera_rays
from beamsl.shading.surfaces import shade_surfaces

LIGHT = np.array([0.0, 3.0, 0.0])
BOX = (np.array([-4.0, -1.0, -4.0]), np.array([4.0, 4.0, 4.0]))
SIGMA_T = np.array([0.12, 0.1, 0.08])
CENTER, RADIUS = np.array([0.4, 1.5, 0.0]), 0.5
CAM = beamsl.Camera(position=(0, 2.5, 5), look_at=(0, 0, 0), fov=60, width=80, height=60)


def _inside(o: np.ndarray, d: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Length of o + s d, s in [0, t], inside BOX: the interval where each coordinate is
    within the box, axis by axis."""
    lo_s, hi_s = np.zeros(len(o)), t.copy()
    for k in range(3):
        with np.errstate(divide="ignore", invalid="ignore"):
            a = (BOX[0][k] - o[:, k]) / d[:, k]
            b = (BOX[1][k] - o[:, k]) / d[:, k]
        flat = d[:, k] == 0
        inside = (o[:, k] >= BOX[0][k]) & (o[:, k] <= BOX[1][k])
        lo_s = np.maximum(lo_s, np.where(flat, np.where(inside, 0, np.inf), np.minimum(a, b)))
        hi_s = np.minimum(hi_s, np.where(flat, np.where(inside, np.inf, -np.inf),
                                         np.maximum(a, b)))
    return np.maximum(hi_s - lo_s, 0.0)


def _blocked(x: np.ndarray, w: np.ndarray, dist: np.ndarray) -> np.ndarray:
    oc = x - CENTER
    b = np.einsum("ij,ij->i", oc, w)
    c = np.einsum("ij,ij->i", oc, oc) - RADIUS ** 2
    disc = b * b - c
    root = -b - np.sqrt(np.maximum(disc, 0))
    return (disc > 0) & (root > 1e-9) & (root < dist)


def floor_reference(albedo: float, intensity: np.ndarray) -> np.ndarray:
    """The floor y = 0 under the spot (cutoff 30, beam width 20 degrees), by Mitsuba's
    definitions written out here: I(theta) / d^2 cos, shadowed by the sphere, exp(-sigma_t L)
    both ways, albedo / pi."""
    dirs = CAM.ray_directions().reshape(-1, 3)
    eye = np.asarray(CAM.position, dtype=np.float64)
    t = np.where(dirs[:, 1] < 0, -eye[1] / np.minimum(dirs[:, 1], -1e-300), np.inf)
    # the sphere hides the floor behind it
    oc = eye - CENTER
    b = dirs @ oc
    disc = b * b - (oc @ oc - RADIUS ** 2)
    hit_sphere = (disc > 0) & (-b - np.sqrt(np.maximum(disc, 0)) > 0)
    floor = np.isfinite(t) & ~hit_sphere
    out = np.zeros((len(dirs), 3))
    x = eye + t[floor, None] * dirs[floor]
    to_l = LIGHT - x
    dist = np.linalg.norm(to_l, axis=1)
    w = to_l / dist[:, None]
    theta = np.degrees(np.arccos(np.clip(w[:, 1], -1, 1)))  # -w from the axis (0, -1, 0)
    falloff = np.where(theta <= 20, 1.0, np.where(theta < 30, (30 - theta) / 10, 0.0))
    e = intensity * (falloff / dist ** 2)[:, None] * w[:, 1:2]  # cos = n . w, n = +y
    e[_blocked(x, w, dist)] = 0.0
    t_light = np.exp(-SIGMA_T * _inside(x, w, dist)[:, None])
    t_eye = np.exp(-SIGMA_T * _inside(np.broadcast_to(eye, x.shape), dirs[floor],
                                      t[floor])[:, None])
    out[floor] = t_eye * albedo / math.pi * e * t_light
    return out.reshape(CAM.height, CAM.width, 3)


def _scene(occ_floor_albedo: float = 0.5) -> tuple[Occluders, beamsl.Medium]:
    occ = Occluders()
    occ.add_plane([0, 0, 0], [0, 1, 0], albedo=occ_floor_albedo)
    occ.add_sphere(CENTER, RADIUS, albedo=0.7)
    med = beamsl.Medium(sigma_s=SIGMA_T - 0.02, sigma_a=0.02, bounds=BOX)
    return occ, med


def test_floor_under_a_spot_matches_the_closed_form() -> None:
    occ, med = _scene()
    spot = SpotLight(LIGHT, [0, -1, 0], intensity=[10, 9, 8], cutoff_angle=30, beam_width=20)
    got = shade_surfaces(CAM, occ, [spot], med)
    ref = floor_reference(0.5, np.array([10.0, 9.0, 8.0]))
    floor = ref.sum(axis=2) > 0
    err = np.linalg.norm(got.radiance[floor] - ref[floor]) / np.linalg.norm(ref[floor])
    print(f"floor radiance: rel L2 {err:.2e} over {floor.sum()} lit floor pixels")
    assert err < 1e-9
    # the pool of light has a shadow in it, and pixels on the sphere are not the floor's
    shadowed = (ref.sum(axis=2) == 0) & got.hit & ~floor
    assert shadowed.sum() > 50
    assert got.hit.mean() > 0.5


def test_area_light_estimate_converges() -> None:
    """A rectangle light: the stratified estimate's error falls with samples, against a
    dense estimate of the same integral (another seed, 512 points a pixel)."""
    occ, med = _scene()
    rect = RectLight.look_at(LIGHT, [0, 0, 0], [0, 0, 1], 0.8, 0.8, radiance=[5, 5, 5])
    coarse = shade_surfaces(CAM, occ, [rect], med, samples=4).radiance
    fine = shade_surfaces(CAM, occ, [rect], med, samples=64).radiance
    ref = shade_surfaces(CAM, occ, [rect], med, samples=512, seed=99).radiance
    e4 = np.linalg.norm(coarse - ref) / np.linalg.norm(ref)
    e64 = np.linalg.norm(fine - ref) / np.linalg.norm(ref)
    print(f"area light: rel L2 {e4:.3%} at 4 samples, {e64:.3%} at 64")
    assert e64 < 0.25 * e4 and e64 < 0.01


def test_scene_renders_fog_floor_and_shadow(tmp_path) -> None:
    """A scene file with a spot, a floor and a sphere: the image is the beams' fog plus the
    lit floor; without lights the surfaces only hide the fog."""
    import json
    (tmp_path / "p.bsl").write_text("shader physical() { }")
    scene = {"shader": "p.bsl",
             "camera": {"position": [0, 2.5, 5], "look_at": [0, 0, 0], "fov": 60,
                        "width": 80, "height": 60},
             "medium": {"sigma_s": [0.1, 0.08, 0.06], "sigma_a": 0.02,
                        "bounds": [BOX[0].tolist(), BOX[1].tolist()]},
             "lights": [{"type": "spot", "position": LIGHT.tolist(), "direction": [0, -1, 0],
                         "intensity": [10, 9, 8], "cutoff_angle": 30, "beam_width": 20}],
             "occluders": [{"type": "plane", "point": [0, 0, 0], "normal": [0, 1, 0],
                            "albedo": 0.5},
                           {"type": "sphere", "center": CENTER.tolist(), "radius": RADIUS,
                            "albedo": 0.7}],
             "beams": {"generator": "lights", "count": 20000, "radius": 0.05, "max_depth": 2}}
    (tmp_path / "s.json").write_text(json.dumps(scene))
    sc = beamsl.load_scene(tmp_path / "s.json")
    full = sc.render().image
    fog = beamsl.render(sc.shader, sc.beams, sc.render_camera(), sc.medium).image
    ref = floor_reference(0.5, np.array([10.0, 9.0, 8.0]))
    floor = ref.sum(axis=2) > 0
    err = np.linalg.norm((full - fog)[floor] - ref[floor]) / np.linalg.norm(ref[floor])
    assert err < 1e-6, err  # the fog image is float32
    assert fog[floor].sum() > 0  # the fog in front of the floor is there too


def test_spot_over_floor_fog_and_floor_converge_to_the_quadrature() -> None:
    """The whole image of a spot over a floor in fog (beams from 1e6 photons ending on the
    floor, camera rays ending there too, the lit floor added) against the float64
    quadrature of the fog up to the floor (tests/reference.py) plus the floor's closed
    form: < 1 % relative L2."""
    import sys
    from pathlib import Path
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from reference import light_single_scatter
    from beamsl.generation.lights import emit_photons
    from beamsl.generation.photons import trace_photons

    box = ((-4.0, -1.0, -4.0), (4.0, 4.0, 4.0))
    sigma_s, sigma_a = np.array([0.1, 0.08, 0.06]), 0.02
    med = beamsl.Medium(sigma_s=sigma_s, sigma_a=sigma_a, phase="hg", g=0.3, bounds=box)
    spot = SpotLight([0, 3.5, 0], [0, -1, 0], intensity=[20, 18, 16], cutoff_angle=25,
                     beam_width=18)
    occ = Occluders()
    occ.add_plane([0, 0, 0], [0, 1, 0], albedo=0.5)
    # the light is just above the frame (its 1/d^2 peak would dominate the norm)
    cam = beamsl.Camera(position=(0, 1.5, 6), look_at=(0, 0.8, 0), fov=40, width=64,
                        height=36)
    count = 1_000_000
    photons = emit_photons([spot], count, seed=3, bounds=box)
    per_sr = count / float(np.mean(spot.power(box)) / np.mean(spot.intensity))
    radius = 0.045 * (per_sr / 1e4) ** -0.3  # benchmarks/lights.py's rule
    beams = trace_photons(photons, med, bounds=box, occluders=occ, max_depth=2,
                          radius=radius, seed=3)
    stopped = stop_camera_rays(cam, occ)
    fog = beamsl.render(beamsl.compile("shader physical() { }"), beams, stopped, med).image
    image = fog + shade_surfaces(cam, occ, [spot], med).radiance
    # the reference: the quadrature's fog along each ray up to the floor, plus the floor
    dirs = cam.ray_directions()
    eye = np.asarray(cam.position, dtype=np.float64)
    t_floor = np.where(dirs[..., 1] < 0, -eye[1] / np.minimum(dirs[..., 1], -1e-300), np.inf)
    ref_fog = light_single_scatter(eye, dirs, t_floor, spot, sigma_s, np.full(3, sigma_a),
                                   ("hg", 0.3), box)
    flat = dirs.reshape(-1, 3)
    hit = np.isfinite(t_floor.reshape(-1))
    x = eye + t_floor.reshape(-1)[hit, None] * flat[hit]
    to_l = spot.position - x
    dist = np.linalg.norm(to_l, axis=1)
    w = to_l / dist[:, None]
    theta = np.degrees(np.arccos(np.clip(w[:, 1], -1, 1)))
    f = np.where(theta <= 18, 1.0, np.where(theta < 25, (25 - theta) / 7, 0.0))
    sigma_t = sigma_s + sigma_a
    floor = np.zeros((len(flat), 3))
    # the light is inside the box: its path to the floor is all inside; the eye's from z = 4
    t_in = (eye[2] - 4.0) / -flat[hit, 2]
    floor[hit] = (0.5 / math.pi * spot.intensity * (f * w[:, 1] / dist ** 2)[:, None]
                  * np.exp(-sigma_t * dist[:, None])
                  * np.exp(-sigma_t * (t_floor.reshape(-1)[hit] - t_in)[:, None]))
    ref = ref_fog + floor.reshape(ref_fog.shape)
    err = np.linalg.norm(image - ref) / np.linalg.norm(ref)
    err_fog = np.linalg.norm(fog - ref_fog) / np.linalg.norm(ref_fog)
    print(f"spot over a floor, 1e6 photons, r = {radius:.4f}: rel L2 {err:.3%} (fog alone "
          f"{err_fog:.3%}; the floor is {np.linalg.norm(floor) / np.linalg.norm(ref):.0%} "
          "of the image's norm)")
    assert err < 0.01 and err_fog < 0.01
