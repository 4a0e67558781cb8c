"""Single scattering from a Mitsuba spot and a point light in a fog box: the quadrature of
tests/reference.py (``light_single_scatter``) against closed forms, scipy's adaptive
quadrature and the hard-edged ``spot_single_scatter``; then beams from ``emit_photons`` +
``trace_photons(max_depth=2)`` rendered with the physical shader converge to it.

benchmarks/lights.py runs the same scenes to 1e6 photons (benchmarks/README.md)."""
from __future__ import annotations

import numpy as np
import pytest
from scipy import integrate, special

import beamsl
from benchmarks.lights import SCENES, SHADER
from reference import (camera_rays, light_profile, light_single_scatter, phase_value,
                       spot_falloff, spot_single_scatter)

THIN = np.full(3, 1e-12)  # exp(-sigma_t x) = 1 to ~1e-11 here: the attenuation drops out
ZERO = np.zeros(3)
I0 = np.array([3.0, 2.0, 1.0])
SIGMA_S = np.array([0.15, 0.12, 0.1])
SIGMA_A = np.array([0.02, 0.05, 0.0])
BOX = ((-3.0, -2.5, -3.0), (3.0, 3.0, 3.0))


def _box_interval(eye: np.ndarray, a: np.ndarray, bounds) -> tuple[float, float]:
    lo, hi = (np.asarray(b, float) for b in bounds)
    with np.errstate(divide="ignore"):
        ta, tb = (lo - eye) / a, (hi - eye) / a
    return max(float(np.minimum(ta, tb).max()), 0.0), float(np.maximum(ta, tb).min())


# --- the quadrature ------------------------------------------------------------------

@pytest.mark.parametrize("eye", [(0.4, -0.5, 2.0), (0.4, -0.5, 8.0)], ids=["inside", "outside"])
def test_hard_spot_matches_spot_single_scatter(eye) -> None:
    # beam_width = cutoff: a hard cone of intensity I0, i.e. power 2 pi I0 (1 - cos alpha).
    # spot_single_scatter attenuates camera rays from the eye, light_single_scatter from the
    # box entry: outside the box they differ by exp(sigma_t t_entry) per ray, exactly.
    eye = np.asarray(eye, float)
    light = {"position": (0.2, 2.6, -0.3), "direction": (0.15, -1.0, 0.1), "intensity": I0,
             "cutoff_angle": 25.0, "beam_width": 25.0}
    dirs = camera_rays(eye, (0.0, -0.75, 0.0), fov=50.0, width=24, height=14).reshape(-1, 3)
    got = light_single_scatter(eye, dirs, np.inf, light, SIGMA_S, SIGMA_A, ("hg", 0.3), BOX)
    power = I0 * 2.0 * np.pi * (1.0 - np.cos(np.radians(25.0)))
    hard = spot_single_scatter(eye, dirs, np.full(len(dirs), np.inf), light["position"],
                               light["direction"], np.radians(25.0), power, SIGMA_S, SIGMA_A,
                               ("hg", 0.3), BOX)
    t_in = np.array([_box_interval(eye, a, BOX)[0] for a in dirs])
    want = hard * np.exp(t_in[:, None] * (SIGMA_S + SIGMA_A))
    err = np.abs(got - want).max() / np.abs(want).max()
    print(f"\nhard spot, camera {'inside' if t_in.max() == 0 else 'outside'}: max diff {err:.1e}"
          " of the peak")
    assert want.max() > 0 and err < 1e-8


@pytest.mark.parametrize("eye", [(-2.0, 0.3, 1.0), (-6.0, 0.3, 9.0)], ids=["inside", "outside"])
def test_point_light_thin_medium_matches_atan_form(eye) -> None:
    # L = sigma_s rho I int dt / (d0^2 + (t - t_peak)^2) over the ray's part in the box
    eye = np.asarray(eye, float)
    lpos = np.array([0.5, 1.0, -0.4])
    rng = np.random.default_rng(4)
    dirs = (lpos - eye) + rng.normal(scale=0.8, size=(20, 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    got = light_single_scatter(eye, dirs, np.inf, {"position": lpos, "intensity": I0}, THIN,
                               ZERO, "isotropic", BOX) / THIN
    for a, g in zip(dirs, got):
        t0, t1 = _box_interval(eye, a, BOX)
        tp = float((lpos - eye) @ a)
        d0 = float(np.linalg.norm(eye + tp * a - lpos))
        want = I0 / (4 * np.pi) * (np.arctan((t1 - tp) / d0) - np.arctan((t0 - tp) / d0)) / d0
        np.testing.assert_allclose(g, want, rtol=1e-9)


@pytest.mark.parametrize("cutoff, width", [(25.0, 18.0), (40.0, None), (10.0, 0.0),
                                           (120.0, 60.0)])
def test_spot_falloff_across_the_cone_matches_closed_form(cutoff, width) -> None:
    # a ray perpendicular to the axis at distance h from the light, in a plane holding the
    # axis: the angle from the axis is phi = atan(x / h) and dt / d^2 = dphi / h, so
    # int f dt / d^2 = (1/h) int f(|phi|) dphi = (alpha + beta) / h (f linear in the angle)
    h = 1.7
    light = {"position": (0.0, 0.0, 0.0), "direction": (0.0, -1.0, 0.0), "intensity": I0,
             "cutoff_angle": cutoff, "beam_width": width}
    alpha = np.radians(cutoff)
    beta = np.radians(0.75 * cutoff if width is None else width)
    got = light_single_scatter((-40.0, -h, 0.0), [[1.0, 0.0, 0.0]], np.inf, light, THIN, ZERO,
                               "isotropic", None)[0] / THIN
    if alpha <= np.pi / 2:
        want = I0 / (4 * np.pi) * (alpha + beta) / h
    else:  # all the ray lies in the cone, from phi = atan(-40 / h) (the eye) to pi/2
        def mass(x: float) -> float:  # int_0^x f, for beta < x < pi/2 < alpha
            return beta + ((alpha - beta) ** 2 - (alpha - x) ** 2) / (2 * (alpha - beta))
        want = I0 / (4 * np.pi) * (mass(np.pi / 2) + mass(np.arctan(40.0 / h))) / h
    np.testing.assert_allclose(got, want, rtol=1e-9)


@pytest.mark.parametrize("theta_deg", [0.0, 10.0, 21.0, 24.0, 30.0])
def test_eye_at_a_light_outside_the_box_matches_e1_form(theta_deg) -> None:
    # The eye at the spot, the spot outside the box: along the ray d = t, cos = -1, the
    # angle is constant, and both segments are in the box from t_in on, so
    # L = sigma_s rho(-1) I0 f(theta) e^{c t_in} [F(t_out) - F(t_in)], c = 2 sigma_t,
    # F(t) = -e^{-ct} / t + c E1(c t).
    pos = np.array([0.0, 5.0, 0.0])
    axis = np.array([0.0, -1.0, 0.0])
    light = {"position": pos, "direction": axis, "intensity": I0, "cutoff_angle": 25.0,
             "beam_width": 18.0}
    th = np.radians(theta_deg)
    a = np.array([np.sin(th), -np.cos(th), 0.0])
    g = 0.3
    got = light_single_scatter(pos, [a], np.inf, light, SIGMA_S, SIGMA_A, ("hg", g), BOX)[0]
    t0, t1 = _box_interval(pos, a, BOX)
    c = 2.0 * (SIGMA_S + SIGMA_A)
    F = lambda t: -np.exp(-c * t) / t + c * special.exp1(c * t)  # noqa: E731
    f = spot_falloff(th, np.radians(25.0), np.radians(18.0))
    want = SIGMA_S * phase_value(("hg", g), -1.0) * I0 * f * np.exp(c * t0) * (F(t1) - F(t0))
    np.testing.assert_allclose(got, want, rtol=1e-10, atol=1e-300)


@pytest.mark.parametrize("name", ["spot", "point"])
def test_quadrature_matches_scipy_quad_and_a_finer_rule(name) -> None:
    scene = SCENES[name]
    lp = light_profile(scene.light)
    cam = scene.camera(40, 24)
    dirs = cam.ray_directions().reshape(-1, 3)
    eye = np.asarray(cam.position, float)
    args = (eye, dirs, np.inf, scene.light, scene.sigma_s, scene.sigma_a, ("hg", scene.g),
            scene.bounds)
    coarse = light_single_scatter(*args)
    fine = light_single_scatter(*args, nodes=24, grading=1.5)
    res = np.abs(coarse - fine).max() / np.abs(fine).max()
    s_s = np.asarray(scene.sigma_s)
    s_t = s_s + np.asarray(scene.sigma_a)
    worst = 0.0
    for k in np.random.default_rng(7).choice(len(dirs), 12, replace=False):
        a = dirs[k]
        t0, t1 = _box_interval(eye, a, scene.bounds)

        def f(t: float, ch: int) -> float:
            p = eye + t * a - lp["position"]
            d = np.linalg.norm(p)
            fo = 1.0
            if lp["kind"] == "spot":
                fo = float(spot_falloff(np.arccos(np.clip(p @ lp["axis"] / d, -1, 1)),
                                        lp["alpha"], lp["beta"]))
            rho = float(phase_value(("hg", scene.g), -(p @ a) / d))
            return s_s[ch] * rho * lp["intensity"][ch] * fo / d**2 * np.exp(-s_t[ch] * (d + t - t0))

        for ch in range(3):
            want = integrate.quad(f, t0, t1, args=(ch,), epsabs=0.0, epsrel=1e-12,
                                  limit=1000)[0] if t1 > t0 else 0.0
            worst = max(worst, abs(coarse[k, ch] - want) / np.abs(fine).max())
    print(f"\n{name}: 16 nodes x2 vs 24 nodes x1.5: {res:.1e} of the peak; vs scipy quad on "
          f"12 rays: {worst:.1e}")
    assert res < 1e-10 and worst < 1e-9


# --- the renderer converges to it ----------------------------------------------------

@pytest.fixture(scope="module")
def shader():
    return beamsl.compile(SHADER)


# rel L2 at 64x36 measured 1.64 / 0.47 % (spot), 3.59 / 0.99 % (point) at 1e4 / 1e5 photons
# (Sobol' photons, seeded: deterministic); benchmarks/lights.py goes on to 1e6
LIMIT_1E5 = {"spot": 0.007, "point": 0.02}


@pytest.mark.parametrize("name", ["spot", "point"])
def test_rendered_beams_converge_to_the_quadrature(name, shader) -> None:
    scene = SCENES[name]
    w, h = 64, 36
    cam = scene.camera(w, h)
    ref = light_single_scatter(cam.position, cam.ray_directions(), np.inf, scene.light,
                               scene.sigma_s, scene.sigma_a, ("hg", scene.g), scene.bounds)
    errors = {}
    for n in (10_000, 100_000):
        beams, _ = scene.beams(n, scene.radius(n))
        image = beamsl.render(shader, beams, cam, scene.medium).image
        assert image.shape == (h, w, 3) and np.all(np.isfinite(image))
        errors[n] = float(np.linalg.norm(image - ref) / np.linalg.norm(ref))
    print(f"\n{name}: rel L2 {errors[10_000]:.4f} at 1e4 photons (r {scene.radius(10_000):.4f}),"
          f" {errors[100_000]:.4f} at 1e5 (r {scene.radius(100_000):.4f}): "
          f"{errors[10_000] / errors[100_000]:.2f}x lower")
    assert errors[100_000] < LIMIT_1E5[name]
    assert errors[10_000] >= 1.8 * errors[100_000]
