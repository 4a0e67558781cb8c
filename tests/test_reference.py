"""The quadrature reference against closed forms and against a much finer quadrature."""
from __future__ import annotations

import numpy as np
import pytest

from reference import (camera_rays, camera_tmax, laser_identity, phase_value,
                       spot_intensity, spot_single_scatter)

# sigma_s so small that exp(-sigma_t x) = 1 to 1e-11 here: the integral is then
# sigma_s rho I int ds / d^2, which has the atan closed form.
THIN = np.full(3, 1e-12)
ZERO = np.zeros(3)
POWER = np.array([1.0, 2.0, 3.0])


def _thin(camera, dirs, tmax, light_dir, cone, bounds=None) -> np.ndarray:
    out = spot_single_scatter(camera, dirs, tmax, ZERO, light_dir, cone, POWER, THIN, ZERO,
                              "isotropic", bounds)
    return out / THIN


@pytest.mark.parametrize("h, alpha", [(2.0, 0.4), (0.01, 1.2), (5.0, 0.05)])
def test_ray_across_a_spot_cone_matches_atan_form(h: float, alpha: float) -> None:
    # spot at the origin along +y; a ray along +x at height h is inside for |x| <= h tan a:
    # int dx / (h^2 + x^2) over that chord = 2 atan(tan a) / h = 2 a / h
    got = _thin([-50.0, h, 0.0], [[1.0, 0.0, 0.0]], [np.inf], [0, 1, 0], alpha)
    want = spot_intensity(POWER, alpha) / (4 * np.pi) * 2 * alpha / h
    np.testing.assert_allclose(got[0], want, rtol=1e-9)


def test_ray_starting_inside_the_cone() -> None:
    h, alpha, x0 = 1.5, 0.6, -0.4
    got = _thin([x0, h, 0.0], [[1.0, 0.0, 0.0]], [np.inf], [0, 1, 0], alpha)
    want = spot_intensity(POWER, alpha) / (4 * np.pi) * (alpha - np.arctan(x0 / h)) / h
    np.testing.assert_allclose(got[0], want, rtol=1e-9)


@pytest.mark.parametrize("alpha", [0.3, 1.2, 2.0, 2.9])
def test_ray_along_the_axis_sees_one_nappe(alpha: float) -> None:
    # A ray parallel to the axis at offset rho enters the cone at y = rho / tan(a) and
    # stays in: int dy / (rho^2 + y^2) from there = a / rho, for a below and above pi/2.
    # Counting the backward nappe as well would double it (for a < pi/2).
    rho = 0.25
    got = _thin([rho, -40.0, 0.0], [[0.0, 1.0, 0.0]], [np.inf], [0, 1, 0], alpha)
    want = spot_intensity(POWER, alpha) / (4 * np.pi) * alpha / rho
    np.testing.assert_allclose(got[0], want, rtol=1e-9)


@pytest.mark.parametrize("tmax", [2.0, 7.5, np.inf])
def test_point_light_segment_matches_atan_form(tmax: float) -> None:
    cam = np.array([-3.0, 1.0, 0.5])
    a = np.array([1.0, 0.2, 0.1]) / np.linalg.norm([1.0, 0.2, 0.1])
    got = _thin(cam, [a], [tmax], [0, 1, 0], np.pi)
    t_peak = -cam @ a
    d0 = np.linalg.norm(cam + t_peak * a)
    want = (POWER / (4 * np.pi) / (4 * np.pi)
            * (np.arctan((tmax - t_peak) / d0) - np.arctan(-t_peak / d0)) / d0)
    np.testing.assert_allclose(got[0], want, rtol=1e-9)


def test_medium_box_limits_the_integral() -> None:
    # point light at the origin, ray along +x at height 1; the box keeps x in [-0.5, 2]
    bounds = ([-0.5, -1.0, -1.0], [2.0, 2.0, 1.0])
    got = _thin([-10.0, 1.0, 0.0], [[1.0, 0.0, 0.0]], [np.inf], [0, 1, 0], np.pi, bounds)
    want = POWER / (16 * np.pi ** 2) * (np.arctan(2.0) - np.arctan(-0.5))
    np.testing.assert_allclose(got[0], want, rtol=1e-9)
    missed = _thin([-10.0, 3.0, 0.0], [[1.0, 0.0, 0.0]], [np.inf], [0, 1, 0], np.pi, bounds)
    assert np.all(missed == 0.0)


def _scene_rays(n: int, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    cam = np.array([0.3, -0.2, 4.0])
    # aim at points around the cone so that most rays cross it
    targets = np.array([0.0, 1.0, 0.0]) + rng.normal(scale=[0.8, 1.2, 0.8], size=(n, 3))
    dirs = targets - cam
    tmax = np.where(rng.random(n) < 0.3, rng.uniform(2.0, 8.0, n), np.inf)
    return cam, dirs, tmax


@pytest.mark.parametrize("phase, bounds", [
    (("hg", 0.8), None),
    ("isotropic", ([-2.0, -3.0, -2.0], [2.0, 2.0, 5.0])),
    (("hg", -0.5), ([-1.0, -1.0, -1.0], [1.0, 3.0, 1.0])),
])
def test_quadrature_converged_against_a_much_finer_one(phase, bounds) -> None:
    cam, dirs, tmax = _scene_rays(120, seed=3)
    args = (cam, dirs, tmax, [0.0, 2.0, 0.0], [0.1, -1.0, 0.2], 0.5, POWER,
            [0.3, 0.5, 0.7], [0.1, 0.0, 0.2], phase, bounds)
    coarse = spot_single_scatter(*args)
    fine = spot_single_scatter(*args, nodes=40, grading=1.25)
    lit = fine > 0.0
    assert lit.any(axis=1).mean() > 0.3
    assert np.array_equal(coarse > 0.0, lit)
    assert np.max(np.abs(coarse - fine)[lit] / fine[lit]) < 1e-9


def test_quadrature_converges_for_a_ray_grazing_the_apex() -> None:
    # 1/d^2 peaks with width d0 = 1e-4 far inside a long interval: graded panels needed
    args = ([-3.0, 1e-4, 0.0], [[1.0, 0.0, 0.0]], [np.inf], ZERO, [1.0, 1.0, 0.0], 1.2,
            POWER, [0.2, 0.2, 0.2], [0.05, 0.0, 0.0], ("hg", 0.6))
    coarse = spot_single_scatter(*args)
    fine = spot_single_scatter(*args, nodes=48, grading=1.2)
    np.testing.assert_allclose(coarse, fine, rtol=1e-9)


@pytest.mark.parametrize("phase", ["isotropic", "rayleigh", ("hg", 0.7), ("hg", -0.3),
                                   ("schlick", 0.5)])
def test_phase_functions_are_normalised(phase) -> None:
    x, w = np.polynomial.legendre.leggauss(400)
    total = 2 * np.pi * np.sum(w * phase_value(phase, x))
    assert abs(total - 1.0) < 1e-10


def test_laser_identity_matches_a_narrow_spot_across_its_footprint() -> None:
    # A spot of tiny cone far away is a collimated beam of flux Phi; integrating the
    # reference over ray offsets along the common perpendicular gives the identity.
    dist, alpha, theta, t_eye = 20.0, 0.002, 1.1, 3.0
    ss, sa = np.array([0.1, 0.2, 0.05]), np.array([0.05, 0.0, 0.1])
    a = np.array([np.sin(theta), 0.0, np.cos(theta)])
    half = 1.05 * dist * np.tan(alpha)
    n = 300
    phi = ((np.arange(n) + 0.5) / n - 0.5) * np.pi
    offsets = half * np.sin(phi)
    weights = half * np.cos(phi) * np.pi / n
    total = np.zeros(3)
    for y, wt in zip(offsets, weights):
        cam = -t_eye * a + np.array([0.0, y, 0.0])
        total += wt * spot_single_scatter(cam, [a], [np.inf], [0, 0, -dist], [0, 0, 1], alpha,
                                          POWER, ss, sa, ("hg", 0.3))[0]
    st = ss + sa
    want = laser_identity(ss, phase_value(("hg", 0.3), -np.cos(theta)), POWER,
                          np.exp(-st * dist), np.exp(-st * t_eye), np.sin(theta))
    np.testing.assert_allclose(total, want, rtol=2e-4)


def test_camera_rays_follow_the_geometry_contract() -> None:
    dirs = camera_rays([0, 0, 5], [0, 0, 0], fov=90.0, width=4, height=2)
    assert dirs.shape == (2, 4, 3)
    np.testing.assert_allclose(np.linalg.norm(dirs, axis=-1), 1.0)
    # k = 1, aspect 2: pixel (0, 0) sits at x = (1/4 - 1) * 2 = -1.5, y = 0.5 (top row)
    np.testing.assert_allclose(dirs[0, 0], np.array([-1.5, 0.5, -1.0]) / np.sqrt(3.5))
    depth = np.full((2, 4), 2.0)
    tmax = camera_tmax(dirs, [0, 0, 5], [0, 0, 0], depth)
    np.testing.assert_allclose(tmax * dirs[..., 2], -2.0)
