"""Compile + render end to end: OpenCL float32 against the float64 interpreter on
identical beams, the example scenes, and physically-based convergence to the quadrature
of the single-scattering integral."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import beamsl
from beamsl.renderer.beams import CurvedBeams
from beamsl.renderer.bind import RenderOptions
from reference import camera_rays, spot_single_scatter

ROOT = Path(__file__).resolve().parent.parent
EXAMPLES = ROOT / "examples"
PHYSICAL = beamsl.compile("shader physical() { }")


def rel_l2(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.linalg.norm(np.asarray(a, float) - b) / np.linalg.norm(b))


def random_beams(n: int, seed: int, curves: int = 0) -> beamsl.Beams:
    rng = np.random.default_rng(seed)
    c = None
    if curves:
        verts = 12
        t = np.linspace(0, 1, verts)
        pts = [np.stack([np.cos(3 * t + k), t * 2 - 1, np.sin(3 * t + k)], -1) * 1.2
               for k in range(curves)]
        c = CurvedBeams(np.concatenate(pts), np.arange(0, curves * verts + 1, verts),
                        rng.uniform(0.05, 0.15, curves * verts), rng.uniform(0.2, 1, (curves * verts, 3)))
    return beamsl.Beams(start=rng.uniform(-1, 1, (n, 3)), direction=rng.normal(size=(n, 3)),
                        length=rng.uniform(0.5, 3, n), radius=rng.uniform(0.05, 0.2, n),
                        power=rng.uniform(0.5, 2, (n, 3)), curves=c)


CAMERA = beamsl.Camera(position=(0.3, 0.2, 5), look_at=(0, 0, 0), fov=40, width=40, height=32)


@pytest.mark.parametrize("phase,g,kernel", [("isotropic", 0.0, "epanechnikov"),
                                            ("hg", 0.6, "epanechnikov"),
                                            ("schlick", -0.3, "epanechnikov"),
                                            ("rayleigh", 0.0, "epanechnikov"),
                                            ("hg", 0.3, "box")])
def test_physical_opencl_matches_interpreter(phase: str, g: float, kernel: str) -> None:
    beams = random_beams(30, 1, curves=4)
    med = beamsl.Medium(sigma_s=[0.2, 0.3, 0.4], sigma_a=[0.05, 0.05, 0.1], phase=phase, g=g)
    opts = RenderOptions(kernel=kernel)
    a = beamsl.render(PHYSICAL, beams, CAMERA, med, options=opts).image
    b = beamsl.render(PHYSICAL, beams, CAMERA, med, options=opts, backend="interp").image
    assert np.all(np.isfinite(a))
    # the box kernel agrees as well as the smooth one (2.2e-6 against 3.3e-6 here)
    assert rel_l2(a, b) <= 1e-5, rel_l2(a, b)


def test_lanes_and_optimisation_levels_agree() -> None:
    beams = random_beams(25, 2)
    med = beamsl.Medium(sigma_s=0.3, sigma_a=0.1, phase="hg", g=0.2)
    ref = beamsl.render(PHYSICAL, beams, CAMERA, med, backend="interp").image
    for opts in (RenderOptions(lanes=1), RenderOptions(lanes=4), RenderOptions(lanes=8, tile=8),
                 RenderOptions(specialise=False), RenderOptions(binning=False, specialise=False),
                 RenderOptions(tile=16), RenderOptions(passes=("inline",)),
                 RenderOptions(passes=("fuse", "inline", "fold"))):
        img = beamsl.render(PHYSICAL, beams, CAMERA, med, options=opts).image
        assert rel_l2(img, ref) <= 1e-5, opts
    with pytest.raises(beamsl.BeamslError, match="unknown optimiser pass 'fusion'"):
        RenderOptions(passes=("fusion",))
    with pytest.raises(beamsl.BeamslError, match="needs work-groups of 16384"):
        beamsl.render(PHYSICAL, beams, CAMERA, med, options=RenderOptions(lanes=1, tile=128))


def _small(scene: beamsl.Scene, beams: int) -> beamsl.Scene:
    scene.camera = scene.camera.with_size(48, 27)
    if scene.beams.n_straight > beams:
        scene.beams = scene.beams.subset(np.arange(0, scene.beams.n_straight,
                                                   scene.beams.n_straight // beams))
    if scene.beams.curves is not None and len(scene.beams.curves) > 30:
        scene.beams = scene.beams.subset(np.arange(30))
    return scene


@pytest.mark.parametrize("name", ["spot_fog", "figure4", "figure5", "revival", "door_crack",
                                  "torch", "figure1", "figure7"])
def test_example_scenes_opencl_matches_interpreter(name: str) -> None:
    scene = _small(beamsl.load_scene(EXAMPLES / name / "scene.json"), 200)
    a = scene.render().image
    b = scene.render(backend="interp").image
    assert np.all(np.isfinite(a)) and float(np.abs(b).max()) > 0
    err = rel_l2(a, b)
    assert err <= (1e-5 if name == "spot_fog" else 1e-4), err


SPOT = dict(position=np.array([0.0, 2.0, 0.0]), direction=np.array([0.0, -1.0, 0.2]),
            cone=np.radians(20.0), power=np.array([30.0, 25.0, 20.0]))
BOUNDS = (np.array([-4.0, -1.0, -4.0]), np.array([4.0, 4.0, 4.0]))


def spot_error(count: int, radius: float, medium: beamsl.Medium, cam: beamsl.Camera,
               ref: np.ndarray) -> float:
    from beamsl.generation.spot import spot_light_beams
    beams = spot_light_beams(SPOT["position"], SPOT["direction"], SPOT["cone"], SPOT["power"],
                             count, radius, sigma_t=medium.sigma_t, bounds=BOUNDS)
    img = beamsl.render(PHYSICAL, beams, cam, medium).image
    return rel_l2(img.reshape(-1, 3), ref)


def test_spot_light_converges_to_single_scattering_quadrature() -> None:
    # the light itself is out of view: its 1/d^2 peak would dominate any L2 norm
    cam = beamsl.Camera(position=(0, 0.3, 5), look_at=(0, 0.3, 0), fov=30, width=32, height=24)
    med = beamsl.Medium(sigma_s=[0.1, 0.12, 0.14], sigma_a=[0.02, 0.02, 0.02])
    ref = spot_single_scatter(cam.position, cam.ray_directions().reshape(-1, 3),
                              cam.ray_tmax().reshape(-1), SPOT["position"], SPOT["direction"],
                              SPOT["cone"], SPOT["power"], med.sigma_s, med.sigma_a,
                              medium_bounds=BOUNDS)
    counts = [1000, 10000, 100000]
    # the kernel's blur (bias ~ r) dominates the stratified directions' noise: shrink r fast
    errors = [spot_error(n, 0.3 * (1000 / n) ** 0.5, med, cam, ref) for n in counts]
    print("spot convergence (beams, rel L2):", list(zip(counts, errors)))
    assert errors[0] > errors[1] > errors[2]
    assert errors[-1] < 0.03


def test_contribution_culling_stays_within_its_reported_bound() -> None:
    from beamsl.generation.spot import spot_light_beams
    med = beamsl.Medium(sigma_s=0.3, sigma_a=0.2)
    beams = spot_light_beams(SPOT["position"], SPOT["direction"], SPOT["cone"],
                             SPOT["power"] * 0.05, 3000, 0.05, sigma_t=med.sigma_t, bounds=BOUNDS)
    far = beamsl.Beams(start=[[0, 0, -40.0], [0.01, 0.3, 4.9], [0.3, 0.5, 3.0]],
                       direction=[[1, 0, 0], [0, 0, -1], [0.01, 0, -1]], length=[3.0, 6.0, 4.0],
                       radius=[0.05, 0.08, 0.05], power=[[0.01] * 3, [2e-5] * 3, [4e-5] * 3])
    beams = beamsl.Beams.concat([beams, far])
    cam = beamsl.Camera(position=(0, 0.3, 5), look_at=(0, 0.3, 0), fov=60, width=32, height=24)
    full = beamsl.render(PHYSICAL, beams, cam, med)
    culled = beamsl.render(PHYSICAL, beams, cam, med, options=RenderOptions(cull_tolerance=3e-5))
    st = culled.stats
    assert 0 < st["culled"] < full.stats["segments"] and full.stats["culled"] == 0
    diff = float(np.abs(full.image.astype(float) - culled.image).max())
    print(f"culled {st['culled']} of {full.stats['segments']} segments; max pixel "
          f"change {diff:.3g} <= bound {st['cull_error_bound']:.3g}")
    assert diff <= st["cull_error_bound"] * (1 + 1e-5) + 1e-7
    assert st["cull_error_bound"] <= 3e-5
    loose = beamsl.render(PHYSICAL, beams, cam, med, options=RenderOptions(cull_tolerance=1e-2))
    assert loose.stats["cull_error_bound"] <= 1e-2 and loose.image.max() > 0.5 * full.image.max()
    assert float(np.abs(full.image.astype(float) - loose.image).max()) <= 1e-2 * (1 + 1e-5)
    art = beamsl.compile("shader a() { fe = 1; }")
    assert beamsl.render(art, beams, cam, med,
                         options=RenderOptions(cull_tolerance=1.0)).stats["culled"] == 0


def test_depth_image_ends_camera_rays() -> None:
    beams = random_beams(30, 5)
    med = beamsl.Medium(sigma_s=0.3, sigma_a=0.1)
    depth = np.full((CAMERA.height, CAMERA.width), 5.0)
    depth[:, : CAMERA.width // 2] = 4.6  # a wall just behind the origin on the left half
    cam = beamsl.Camera(position=CAMERA.position, look_at=(0, 0, 0), fov=CAMERA.fov,
                        width=CAMERA.width, height=CAMERA.height, depth=depth)
    a = beamsl.render(PHYSICAL, beams, cam, med).image
    b = beamsl.render(PHYSICAL, beams, cam, med, backend="interp").image
    free = beamsl.render(PHYSICAL, beams, CAMERA, med).image
    assert rel_l2(a, b) <= 1e-5
    left, right = slice(0, CAMERA.width // 2), slice(CAMERA.width // 2, None)
    assert a[:, left].sum() < 0.9 * free[:, left].sum()  # the wall hides beams behind it
    assert a[:, right].sum() <= free[:, right].sum() * (1 + 1e-6)


def test_string_parameters_are_bound_at_every_optimisation_level(tmp_path) -> None:
    from beamsl.renderer.texture import texture_from_array
    sh = beamsl.compile('shader t(string map = "a" [[ interactive ]]) '
                        '{ fb = tex(map, v / length); }')
    textures = {"a": texture_from_array([0.2, 1.0]), "b": texture_from_array([1.0, 0.1])}
    beams = random_beams(10, 9)
    med = beamsl.Medium(sigma_s=0.3)
    for spec in (True, False):
        opts = RenderOptions(specialise=spec)
        for name in ("a", "b"):
            a = beamsl.render(sh, beams, CAMERA, med, {"map": name}, textures, opts).image
            b = beamsl.render(sh, beams, CAMERA, med, {"map": name}, textures, opts,
                              backend="interp").image
            assert rel_l2(a, b) <= 1e-4
