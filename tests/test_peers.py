"""The benchmark peers against each other and against the quadrature reference."""
from __future__ import annotations

import shutil

import numpy as np
import pytest

from benchmarks.peers import BeamArrays, CameraRays, Medium, SpotLight
from benchmarks.peers.numpy_eq3 import render_numpy
from reference import camera_rays, camera_tmax, laser_identity, phase_value, spot_single_scatter

needs_gcc = pytest.mark.skipif(shutil.which("gcc") is None, reason="the C peer needs gcc")


def _rel_l2(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.linalg.norm(a - b) / np.linalg.norm(b))


def _random_beams(count: int, seed: int) -> BeamArrays:
    rng = np.random.default_rng(seed)
    d = rng.normal(size=(count, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    return BeamArrays(rng.uniform(-1.0, 1.0, (count, 3)), d, rng.uniform(0.5, 3.0, count),
                      rng.uniform(0.02, 0.1, count), rng.uniform(0.0, 1.0, (count, 3)))


def _awkward_beams(cam: CameraRays) -> BeamArrays:
    """Beams that meet the hard cases: along a pixel's ray, through the camera, ending
    behind it, and perpendicular to the view."""
    a = cam.directions[7, 11]
    p = cam.position
    start = np.array([p + 0.3 * a + [0.004, 0.0, 0.0], p - 1.0 * a, p + [0.05, 0.02, -0.5],
                      [0.0, -1.0, 0.0]])
    d = np.array([a, a, [0.0, 0.0, 1.0], [0.0, 1.0, 0.0]])
    return BeamArrays(start, d, np.array([4.0, 3.0, 2.0, 2.0]), np.array([0.01, 0.05, 0.1, 0.08]),
                      np.array([[1.0, 1.0, 1.0], [0.5, 0.2, 0.1], [0.3, 0.3, 0.3], [1, 0.5, 0.2]]))


def _concat(*bs: BeamArrays) -> BeamArrays:
    return BeamArrays(*(np.concatenate([getattr(b, f) for b in bs]) for f in
                        ("start", "direction", "length", "radius", "power")))


def _camera(width: int, height: int, depth: float | None = None) -> CameraRays:
    pos, look = np.array([0.5, 0.3, 4.0]), np.zeros(3)
    dirs = camera_rays(pos, look, fov=40.0, width=width, height=height)
    depth_img = None if depth is None else np.full((height, width), depth)
    return CameraRays(pos, dirs, camera_tmax(dirs, pos, look, depth_img))


MEDIA = [Medium([0.3, 0.2, 0.1], [0.1, 0.05, 0.0]),
         Medium([0.3, 0.2, 0.1], [0.1, 0.05, 0.0], "hg", 0.6, "box"),
         Medium([0.5, 0.5, 0.5], [0.0, 0.2, 0.4], "hg", -0.4, "epanechnikov")]


@needs_gcc
@pytest.mark.parametrize("medium", MEDIA)
def test_hand_c_agrees_with_the_interpreter(medium: Medium) -> None:
    """The C peer (its own binning by row intervals, AVX2 lanes, the exact clipped-chord
    sample at beam ends) against beamsl's float64 interpreter, awkward beams included (the
    NumPy peer is Equation 3 alone, without the clipped chords); the C peer renders whole
    frames with rays to infinity (no depth image)."""
    import beamsl
    from benchmarks.peers.hand_c import render_hand_c
    bcam = beamsl.Camera(position=(0.5, 0.3, 4.0), look_at=(0, 0, 0), fov=40.0, width=48,
                         height=40)
    cam = CameraRays(bcam.position, bcam.ray_directions(), np.full((40, 48), np.inf))
    b = _concat(_random_beams(300, seed=0), _awkward_beams(cam))
    beams = beamsl.Beams(start=b.start, direction=b.direction, length=b.length,
                         radius=b.radius, power=b.power)
    med = beamsl.Medium(sigma_s=np.asarray(medium.sigma_s), sigma_a=np.asarray(medium.sigma_a),
                        phase=medium.phase, g=medium.g)
    want = beamsl.render(beamsl.compile("shader physical() { }"), beams, bcam, med,
                         options=beamsl.RenderOptions(kernel=medium.kernel),
                         backend="interp").image
    got = render_hand_c(b, bcam, medium)
    assert got.image.shape == want.shape and got.seconds > 0.0 and got.exact_lanes > 0
    assert (want.sum(axis=-1) > 0).mean() > 0.5
    assert _rel_l2(got.image, want) < 2e-4, _rel_l2(got.image, want)


def test_numpy_integral_across_a_beam_is_the_laser_identity() -> None:
    # One pixel, many copies of a beam offset along the common perpendicular of ray and
    # beam: their sum times the offset step is the integral of L across the footprint.
    cam = _camera(1, 1)
    a = cam.directions[0, 0]
    d = np.array([0.3, 1.0, -0.2]) / np.linalg.norm([0.3, 1.0, -0.2])
    perp = np.cross(a, d) / np.linalg.norm(np.cross(a, d))
    r, n = 0.05, 2001
    offsets = np.linspace(-r, r, n)
    t_hit, v_hit = 3.0, 1.5
    start = cam.position + t_hit * a - v_hit * d + offsets[:, None] * perp
    power = np.array([2.0, 1.0, 0.5])
    beams = BeamArrays(start, np.broadcast_to(d, (n, 3)), np.full(n, 4.0), np.full(n, r),
                       np.broadcast_to(power, (n, 3)))
    medium = Medium([0.2, 0.1, 0.3], [0.05, 0.1, 0.0], "hg", 0.5)
    total = render_numpy(beams, cam, medium)[0, 0] * (offsets[1] - offsets[0])
    cos_theta = -float(a @ d)
    st = medium.sigma_t
    want = laser_identity(medium.sigma_s, phase_value(("hg", 0.5), cos_theta), power,
                          np.exp(-st * v_hit), np.exp(-st * t_hit), np.sqrt(1 - cos_theta ** 2))
    np.testing.assert_allclose(total, want, rtol=1e-5)


SPOT = SpotLight([0.0, 3.0, 0.0], [0.1, -1.0, 0.0], 0.45, [10.0, 8.0, 6.0])
SPOT_BOUNDS = ([-4.0, -3.0, -4.0], [4.0, 3.5, 7.0])
SPOT_MEDIUM = Medium([0.3, 0.2, 0.1], [0.1, 0.05, 0.0], "hg", 0.4, bounds=SPOT_BOUNDS)


def _spot_scene(width: int, height: int) -> tuple[CameraRays, np.ndarray]:
    pos = np.array([0.0, 0.0, 6.0])
    dirs = camera_rays(pos, [0.0, 0.0, 0.0], fov=40.0, width=width, height=height)
    cam = CameraRays(pos, dirs, np.full((height, width), np.inf))
    ref = spot_single_scatter(pos, dirs.reshape(-1, 3), cam.tmax.reshape(-1), SPOT.position,
                              SPOT.direction, SPOT.cone_angle, SPOT.power,
                              SPOT_MEDIUM.sigma_s, SPOT_MEDIUM.sigma_a,
                              SPOT_MEDIUM.reference_phase, SPOT_BOUNDS)
    return cam, ref.reshape(height, width, 3)


def test_raymarch_converges_to_the_reference() -> None:
    from benchmarks.peers.raymarch import render_raymarch
    cam, ref = _spot_scene(20, 16)
    assert (ref.sum(axis=-1) > 0).mean() > 0.4
    errors = [_rel_l2(render_raymarch(cam, SPOT, SPOT_MEDIUM, steps).image, ref)
              for steps in (16, 64, 256, 1024)]
    assert all(e1 < 0.7 * e0 for e0, e1 in zip(errors, errors[1:])), errors
    assert errors[-1] < 0.01, errors


def test_raymarch_lanes_agree() -> None:
    from benchmarks.peers.raymarch import render_raymarch
    cam, _ = _spot_scene(13, 7)  # 91 pixels: padding in the last work-item
    one = render_raymarch(cam, SPOT, SPOT_MEDIUM, 64, lanes=1).image
    for lanes in (4, 16):
        wide = render_raymarch(cam, SPOT, SPOT_MEDIUM, 64, lanes=lanes).image
        assert _rel_l2(wide, one) < 1e-5


def test_raymarch_at_hd_with_16_lanes() -> None:
    # built without beamsl's options, PoCL's 16-wide builtins segfaulted on an 8-wide (AVX2)
    # device once there were enough work-groups for several threads (the benchmark's HD row)
    from benchmarks.peers.raymarch import render_raymarch
    from benchmarks.scenes import SpotFog, camera
    scene = SpotFog()
    cam = camera(1280, 720)
    wide = render_raymarch(cam, scene.light, scene.peer_medium, 4, lanes=16).image
    one = render_raymarch(cam, scene.light, scene.peer_medium, 4, lanes=1).image
    assert np.isfinite(wide).all() and wide.max() > 0 and _rel_l2(wide, one) < 1e-5


def test_numpy_on_many_spot_beams_approaches_the_reference() -> None:
    from beamsl.generation.spot import spot_light_beams
    cam, ref = _spot_scene(20, 16)
    beams = spot_light_beams(SPOT.position, SPOT.direction, SPOT.cone_angle, SPOT.power,
                             20000, 0.05, bounds=SPOT_BOUNDS, seed=2)
    image = render_numpy(beams, cam, SPOT_MEDIUM)
    assert _rel_l2(image, ref) < 0.05


def test_numpy_in_float32_stays_close() -> None:
    cam = _camera(24, 20)
    beams = _random_beams(200, seed=4)
    full = render_numpy(beams, cam, MEDIA[0])
    single = render_numpy(beams, cam, MEDIA[0], dtype=np.float32)
    assert single.dtype == np.float32
    assert _rel_l2(single, full) < 1e-4


def test_peers_take_beamsl_objects() -> None:
    import beamsl
    from beamsl.generation.spot import spot_light_beams
    pos, look = [0.5, 0.3, 4.0], [0.0, 0.2, 0.0]
    camera = beamsl.Camera(position=pos, look_at=look, fov=40.0, width=12, height=9)
    rays = CameraRays(np.asarray(pos), camera_rays(pos, look, fov=40.0, width=12, height=9),
                      np.full((9, 12), np.inf))
    beams = spot_light_beams(SPOT.position, SPOT.direction, SPOT.cone_angle, SPOT.power, 500,
                             0.1, bounds=SPOT_BOUNDS)
    medium = Medium.from_beamsl(beamsl.Medium([0.3, 0.2, 0.1], [0.1, 0.05, 0.0],
                                              "henyey-greenstein", 0.4))
    assert medium.phase == "hg" and medium.g == 0.4
    want = render_numpy(BeamArrays(beams.start, beams.direction, beams.length, beams.radius,
                                   beams.power), rays, medium)
    got = render_numpy(beams, camera, medium)
    assert want.max() > 0.0
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-15)
