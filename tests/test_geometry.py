"""The per-pair beam x ray sample: float64 reference against independent formulas, hand
values and the exact tube integral, and the float32 OpenCL version against the reference
(lanes 1 and 16, both kernels)."""
from __future__ import annotations

import math
import re

import numpy as np
import pytest

from beamsl.base.diagnostics import BeamslError
from beamsl.base.paths import RUNTIME_DIR
from beamsl.renderer.geometry import CHORD_FUNCTIONS, beam_samples, chord_series, tube_chord_moments
from cl_util import build_kernel, run_kernel
from numerics_cases import tube_moments, tube_ray

KERNELS = ("epanechnikov", "box")
SCALAR_FIELDS = ("u", "v", "z", "theta", "cos_theta", "sin_theta", "inv_sin_theta", "chord")


def unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def sample1(a, tmax, w, d, length, radius, kernel: str = "epanechnikov") -> dict[str, float]:
    out = beam_samples(np.asarray(a, float), tmax, np.asarray(w, float), unit(np.asarray(d, float)),
                       length, radius, kernel=kernel)
    return {k: v.item() if v.ndim == 0 else v for k, v in out.items()}


def k1d(kernel: str, u: np.ndarray, r: np.ndarray) -> np.ndarray:
    """The 1D beam kernel of docs/geometry.md."""
    if kernel == "box":
        return 0.5 / r + 0.0 * u
    return 0.75 / r * (1.0 - (u / r) ** 2)


def chord_antiderivative(kernel: str, x: float) -> float:
    """pi sin_t / k(u*) times the tube integral from the chord's middle to x = tau sin_t / a
    (the issue's closed forms, used where they do not cancel)."""
    if kernel == "box":
        return math.asin(x)
    return x * math.sqrt(1.0 - x * x) + math.asin(x)


def chord_moment_antiderivatives(kernel: str, x: float) -> tuple[float, float, float]:
    """Antiderivatives of g(x), x g(x), x^2 g(x), g the tube density across the chord
    (box 1 / sqrt(1 - x^2), Epanechnikov 2 sqrt(1 - x^2)): for intervals where their
    differences do not cancel."""
    c = math.sqrt(1.0 - x * x)
    if kernel == "box":
        return math.asin(x), -c, 0.5 * (math.asin(x) - x * c)
    return (x * c + math.asin(x), -2.0 / 3.0 * c ** 3,
            0.25 * (math.asin(x) - x * c * (1 - 2 * x * x)))


GL_X, GL_W = np.polynomial.legendre.leggauss(24)


def density_moments(kernel: str, x0: float, x1: float) -> tuple[float, float]:
    """(centroid - x0, variance) of g over [x0, x1] by Gauss-Legendre in phi = asin x, where
    the integrands are trigonometric polynomials; x - x0 = 2 cos((phi + phi0) / 2)
    sin((phi - phi0) / 2) keeps short intervals exact."""
    p0, p1 = math.asin(x0), math.asin(x1)
    phi = 0.5 * (p0 + p1) + 0.5 * (p1 - p0) * GL_X
    w = GL_W * (1.0 if kernel == "box" else 2.0 * np.cos(phi) ** 2)
    y = 2.0 * np.cos(0.5 * (phi + p0)) * np.sin(0.5 * (phi - p0))
    mean = float(w @ y / w.sum())
    return mean, float(w @ (y - mean) ** 2 / w.sum())


# ------------------------------------------------------------------ float64 reference

def test_perpendicular_crossing_by_hand() -> None:
    for kernel in KERNELS:
        s = sample1((0, 0, -1), np.inf, (-5, 0.3, -10), (1, 0, 0), 10.0, 1.0, kernel)
        assert s["hit"]
        assert s["z"] == 10.0 and s["v"] == 5.0 and s["inv_sin_theta"] == 1.0
        assert s["chord"] == 0.0
        assert math.isclose(s["u"], 0.3, rel_tol=1e-15)
        assert s["theta"] == math.pi / 2 and s["cos_theta"] == 0.0 and s["sin_theta"] == 1.0
        np.testing.assert_allclose(s["p"], [0, 0, -10])


@pytest.mark.parametrize("kernel", KERNELS)
def test_ray_end_clips_the_tube_chord(kernel: str) -> None:
    # u* = 0.3, r = 1: the tube chord is 10 -+ a, a = sqrt(1 - 0.09); the ray ends at 9.5
    a = math.sqrt(1.0 - 0.09)
    s = sample1((0, 0, -1), 9.5, (-5, 0.3, -10), (1, 0, 0), 10.0, 1.0, kernel)
    assert s["hit"]
    assert math.isclose(s["u"], 0.3, rel_tol=1e-15)
    x1 = (9.5 - 10.0) / a
    expected = (chord_antiderivative(kernel, x1) - chord_antiderivative(kernel, -1.0)) / math.pi
    assert math.isclose(s["inv_sin_theta"], expected, rel_tol=1e-14)
    # z and chord: the density's centroid on [10 - a, 9.5] and sqrt(3) times its deviation
    g0, g1, g2 = (p - q for p, q in zip(chord_moment_antiderivatives(kernel, x1),
                                        chord_moment_antiderivatives(kernel, -1.0)))
    mean, var = g1 / g0, g2 / g0 - (g1 / g0) ** 2
    assert math.isclose(s["z"], 10.0 + a * mean, rel_tol=1e-14)
    assert math.isclose(s["chord"], a * math.sqrt(3.0 * var), rel_tol=1e-13)
    assert math.isclose(s["v"], 5.0, rel_tol=1e-15)
    np.testing.assert_allclose(s["p"], [0, 0, -s["z"]], rtol=1e-15)
    # the box density peaks at the tube's wall, the Epanechnikov one on the axis
    mid = 0.5 * (10.0 - a + 9.5)
    assert (s["z"] < mid) if kernel == "box" else (s["z"] > mid)
    # the tube chord, not the slab 10 -+ r, decides the hit
    assert not sample1((0, 0, -1), 10.0 - a - 1e-9, (-5, 0.3, -10), (1, 0, 0), 10.0, 1.0,
                       kernel)["hit"]
    assert sample1((0, 0, -1), 10.0 - a + 1e-9, (-5, 0.3, -10), (1, 0, 0), 10.0, 1.0,
                   kernel)["hit"]


def test_camera_on_the_axis_looking_along_the_beam() -> None:
    # parallel: inv_sin_theta = f(0) L / k(0), f the tube density
    for kernel, expected in (("epanechnikov", 2.0 * 8.0 / (math.pi * 0.5)),
                             ("box", 8.0 / (math.pi * 0.5))):
        s = sample1((0, 0, -1), np.inf, (0, 0, 0), (0, 0, -1), 8.0, 0.5, kernel)
        assert s["hit"] and s["u"] == 0.0
        assert s["z"] == 4.0 and s["v"] == 4.0 and s["chord"] == 4.0
        assert math.isclose(s["inv_sin_theta"], expected, rel_tol=1e-15)
        assert s["theta"] == math.pi and s["sin_theta"] == 0.0


def test_beam_through_the_camera_looking_against_it() -> None:
    # the beam runs from z=-5 to z=+5 through the eye; only the part in front counts
    a = math.sqrt(0.25 - 0.01)
    for kernel, g in (("epanechnikov", 2.0), ("box", 1.0)):
        s = sample1((0, 0, -1), np.inf, (0, 0.1, -5), (0, 0, 1), 10.0, 0.5, kernel)
        assert s["hit"]
        assert math.isclose(s["z"], 2.5) and math.isclose(s["v"], 2.5)
        assert math.isclose(s["chord"], 2.5) and s["theta"] == 0.0
        assert math.isclose(s["inv_sin_theta"], g * 5.0 / (math.pi * a), rel_tol=1e-14)
        assert math.isclose(s["u"], 0.1, rel_tol=1e-15)


def test_beam_behind_the_camera_gives_zeros() -> None:
    s = sample1((0, 0, -1), np.inf, (-5, 0, 10), (1, 0, 0), 10.0, 1.0)
    assert not s["hit"]
    assert all(s[k] == 0.0 for k in SCALAR_FIELDS) and np.all(s["p"] == 0.0)


def test_unknown_kernel_is_an_error() -> None:
    with pytest.raises(BeamslError, match="unknown beam kernel 'gauss'"):
        beam_samples(np.array([0.0, 0, -1]), np.inf, np.zeros(3), np.array([1.0, 0, 0]),
                     1.0, 1.0, kernel="gauss")


def test_closest_approach_against_independent_formula() -> None:
    rng = np.random.default_rng(7)
    n = 20000
    d = unit(rng.normal(size=(n, 3)))
    w = rng.normal(size=(n, 3)) * 10
    length = rng.uniform(0, 40, n)
    radius = rng.uniform(0.05, 2, n)
    a = unit(w + rng.uniform(0.2, 0.8, (n, 1)) * length[:, None] * d
             + rng.normal(size=(n, 3)) * radius[:, None] * 0.5)
    tmax = rng.uniform(0, 60, n)
    c = np.einsum("ij,ij->i", a, d)
    aw, dw = np.einsum("ij,ij->i", a, w), np.einsum("ij,ij->i", d, w)
    t = (aw - c * dw) / (1 - c * c)
    s = (c * aw - dw) / (1 - c * c)
    dist = np.linalg.norm(t[:, None] * a - w - s[:, None] * d, axis=1)
    h = radius / np.sqrt(1 - c * c)
    s_lo, s_hi = np.minimum((t - h) * c - dw, (t + h) * c - dw), np.maximum((t - h) * c - dw,
                                                                           (t + h) * c - dw)
    margin = 1e-6
    inside = ((t - h > margin) & (t + h < tmax - margin) & (s_lo > margin)
              & (s_hi < length - margin) & (dist < radius * (1 - margin)))
    assert inside.sum() > 2000
    for kernel in KERNELS:
        out = beam_samples(a, tmax, w, d, length, radius, kernel=kernel)
        assert np.all(out["hit"][inside])
        np.testing.assert_allclose(out["z"][inside], t[inside], rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(out["u"][inside], dist[inside], rtol=1e-7, atol=1e-9)
        np.testing.assert_allclose(out["v"][inside], s[inside], rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(out["theta"][inside], np.arccos(-c[inside]), atol=1e-7)
        np.testing.assert_allclose(out["inv_sin_theta"][inside],
                                   1 / np.sqrt(1 - c[inside] ** 2), rtol=1e-9)
        np.testing.assert_allclose(out["p"][inside], t[inside, None] * a[inside], rtol=1e-9,
                                   atol=1e-9)
        # the tube chord inside the beam and in front of the eye: exactly Equation 3
        assert np.all(out["inv_sin_theta"][inside] == 1.0 / out["sin_theta"][inside])
        assert np.all(out["chord"][inside] == 0.0)
        # every hit lies inside the finite cylinder in front of the camera
        hit = out["hit"]
        p = out["p"][hit]
        axial = np.einsum("ij,ij->i", p - w[hit], d[hit])
        assert np.all(axial >= -1e-9) and np.all(axial <= length[hit] + 1e-9)
        assert np.all(np.linalg.norm(p, axis=1) <= tmax[hit] + 1e-9)
        off_axis = p - w[hit] - axial[:, None] * d[hit]
        assert np.all(np.linalg.norm(off_axis, axis=1) <= radius[hit] * (1 + 1e-9))
        assert np.all(out["u"][~hit] == 0.0) and np.all(out["z"][~hit] == 0.0)


def tricky_pairs(rng: np.random.Generator, n: int) -> list[tuple]:
    """(kind, a, tmax, w, d, length, radius): the eye inside the beam, near-parallel rays
    (tilts 1e-9 .. 0.3 rad, forward and backward, inside and outside the radius), beams
    ending near the eye, and oblique crossings; a quarter of the rays end early."""
    pairs = []
    for i in range(n):
        kind = ("inside", "parallel", "ends", "oblique")[i % 4]
        r = 10 ** rng.uniform(-1, 0.5)
        d = unit(rng.normal(size=3))
        length = rng.uniform(0.5, 20)
        side = unit(np.cross(d, rng.normal(size=3)))
        if kind == "inside":
            w = -rng.uniform(0, length) * d + side * r * rng.uniform(0, 1)
            a = unit(rng.normal(size=3))
        elif kind == "parallel":
            w = rng.uniform(-length, 2) * d + side * r * rng.uniform(0, 1.2)
            tilt = unit(np.cross(d, rng.normal(size=3)))
            ang = 10 ** rng.uniform(-9, -0.5)
            a = rng.choice([-1.0, 1.0]) * unit(math.cos(ang) * d + math.sin(ang) * tilt)
        elif kind == "ends":
            w = -rng.uniform(-0.5, 0.5) * r * d + side * r * rng.uniform(0, 1.5)
            a = unit(rng.normal(size=3))
        else:
            w = rng.normal(size=3) * 5
            a = unit(w + rng.uniform(-0.2, 1.2) * length * d + rng.normal(size=3) * r)
        tmax = np.inf if rng.random() < 0.75 else rng.uniform(0, 20)
        pairs.append((kind, a, tmax, w, d, length, r))
    return pairs


@pytest.mark.parametrize("kernel", KERNELS)
def test_sample_is_the_tube_integral_and_its_moments(kernel: str) -> None:
    # without extinction k(u) inv_sin_theta is exactly the line integral through the tube
    # whose side projection is k, clipped or not; hit is "the ray meets the finite tube";
    # on a clipped chord z is the density's centroid along the ray and chord sqrt(3) times
    # its standard deviation
    worst: dict[str, float] = {}
    moments: dict[str, float] = {}
    hits = clipped = 0
    for kind, a, tmax, w, d, length, r in tricky_pairs(np.random.default_rng(11), 1200):
        s = beam_samples(a, tmax, w, d, length, r, kernel=kernel)
        mass, mean, var = tube_moments(a, w, d, length, r, tmax, kernel)
        assert bool(s["hit"]) == (mass > 0.0), (kind, mass)
        if not s["hit"]:
            continue
        hits += 1
        est = float(k1d(kernel, s["u"], r) * s["inv_sin_theta"])
        worst[kind] = max(worst.get(kind, 0.0), abs(est / mass - 1.0))
        if s["chord"] > 0.0:
            clipped += 1
            scale = float(np.linalg.norm(w) + r + s["z"])
            err = max(abs(s["z"] - mean), abs(s["chord"] - math.sqrt(3.0 * var))) / scale
            moments[kind] = max(moments.get(kind, 0.0), err)
    assert hits > 600 and clipped > 400
    # the reference loses ~1e-7 for tilts near 1e-9 (t* ~ 1e9 cancels in t* + c sin(phi))
    assert worst["parallel"] < 5e-7 and moments["parallel"] < 5e-8, (worst, moments)
    for kind in ("inside", "ends", "oblique"):
        assert worst[kind] < 1e-10 and moments[kind] < 1e-14, (worst, moments)


@pytest.mark.parametrize("kernel", KERNELS)
def test_parallel_limit_is_continuous(kernel: str) -> None:
    # a ray from inside a beam, 0.6 r off the axis, tilting by 0 .. 1e-5 rad: across the
    # sin_t = 1e-12 switch k(u) inv_sin_theta stays f(D) * (length in the beam)
    r, length = 0.5, 12.0
    d = np.array([0.0, 0.0, -1.0])
    w = np.array([0.0, 0.6 * r, 2.0])
    tilts = np.array([0.0, 1e-15, 1e-13, 0.999e-12, 1.001e-12, 1e-11, 1e-9, 1e-7, 1e-5])
    a = np.stack([np.zeros_like(tilts), np.sin(tilts), -np.cos(tilts)], axis=1)
    out = beam_samples(a, np.inf, w, d, length, r, kernel=kernel)
    assert np.all(out["hit"])
    rho = 0.6 * r
    f = (1 / (2 * np.pi * r * math.sqrt(r * r - rho * rho)) if kernel == "box"
         else 3 / (2 * np.pi * r ** 3) * math.sqrt(r * r - rho * rho))
    weight = k1d(kernel, out["u"], r) * out["inv_sin_theta"]
    np.testing.assert_allclose(weight[:6], f * (length - 2.0), rtol=1e-9)
    # larger tilts move the ray measurably (1e-7 rad: 1e-6 r over the chord)
    exact = [tube_ray(a[i], w, d, length, r, np.inf, np.zeros(1), kernel)[0] for i in (6, 7, 8)]
    np.testing.assert_allclose(weight[6:], exact, rtol=1e-7)
    # the density is constant along a parallel ray: z and chord are the clipped chord's
    # middle and half-length, exactly so below the switch (tilting by 1e-11 moves the
    # centroid by ~1e-10, the density's slope along the ray times chord^2 / 3)
    assert np.all(out["z"][:4] == 5.0) and np.all(out["chord"][:4] == 5.0)
    np.testing.assert_allclose(out["z"][:6], 5.0, rtol=1e-10)
    np.testing.assert_allclose(out["chord"][:6], 5.0, rtol=1e-15)
    for i in (7, 8):   # (the reference's t* + c sin(phi) loses 3e-8 at 1e-9 rad)
        _, mean, var = tube_moments(a[i], w, d, length, r, np.inf, kernel)
        assert out["z"][i] == pytest.approx(mean, rel=1e-10)
        assert out["chord"][i] == pytest.approx(math.sqrt(3 * var), rel=1e-9)
    assert out["u"][0] == pytest.approx(rho, rel=1e-15)


@pytest.mark.parametrize("kernel", KERNELS)
def test_near_parallel_is_bounded_and_continuous(kernel: str) -> None:
    # camera on the axis of a beam of radius 1 and length 20 (starting 2 behind the eye),
    # the ray tilting away from the axis: t* = 0 and u* = 0, the chord is [0, t1] with
    # t1 = min(18 / cos, 1 / sin); inv_sin_theta = G(sin t1) / (pi sin), finite at 0
    angles = np.concatenate([[0.0], np.geomspace(1e-15, 1e-3, 50), np.linspace(1e-3, 0.2, 400)])
    a = np.stack([np.sin(angles), np.zeros_like(angles), -np.cos(angles)], axis=1)
    out = beam_samples(a, np.inf, np.array([0.0, 0.0, 2.0]), np.array([0.0, 0.0, -1.0]), 20.0,
                       1.0, kernel=kernel)
    assert np.all(out["hit"])
    np.testing.assert_allclose(out["sin_theta"], np.sin(angles), rtol=1e-12)
    s = np.sin(angles[1:])
    assert np.all(out["u"] == 0.0)
    x1 = np.where(18.0 / np.cos(angles[1:]) < 1.0 / s, 18.0 * np.tan(angles[1:]), 1.0)
    # x = t sin runs over [0, x1]: z and chord from the density's moments there
    mom = np.array([density_moments(kernel, 0.0, x) for x in x1])
    np.testing.assert_allclose(out["z"][1:], mom[:, 0] / s, rtol=1e-12)
    np.testing.assert_allclose(out["chord"][1:], np.sqrt(3 * mom[:, 1]) / s, rtol=1e-12)
    assert out["chord"][0] == 9.0
    g = np.array([chord_antiderivative(kernel, x) for x in x1])
    np.testing.assert_allclose(out["inv_sin_theta"][1:], g / (np.pi * s), rtol=1e-12)
    limit = (2.0 if kernel == "epanechnikov" else 1.0) * 18.0 / np.pi
    assert out["z"][0] == 9.0 and out["inv_sin_theta"][0] == pytest.approx(limit, rel=1e-15)
    # bounded by Equation 3's 1/sin and, where the density peaks on the axis
    # (Epanechnikov; the box tube's peaks at its wall), by the parallel limit
    assert np.all(out["inv_sin_theta"][1:] <= 1.0 / s * (1 + 1e-12))
    if kernel == "epanechnikov":
        assert np.all(out["inv_sin_theta"] <= limit * (1 + 1e-12))


@pytest.mark.parametrize("box", [False, True])
def test_tube_chord_mean_against_the_antiderivative(box: bool) -> None:
    rng = np.random.default_rng(3)
    x0 = rng.uniform(-1, 1, 20000)
    x1 = rng.uniform(-1, 1, 20000)
    x0, x1 = np.minimum(x0, x1), np.maximum(x0, x1)
    x0[:10], x1[:10] = -1.0, 1.0                 # the full chord: mean pi / 2
    x1[10:20] = 1.0                              # one end on the wall
    keep = x1 - x0 > 1e-3                        # where the difference quotient is accurate
    g = np.vectorize(lambda x: chord_antiderivative("box" if box else "epanechnikov", x))
    mean = tube_chord_moments(x0, x1, x1 - x0, box)[0]
    quotient = (g(x1) - g(x0)) / (x1 - x0)
    np.testing.assert_allclose(mean[keep], quotient[keep], rtol=1e-11)
    np.testing.assert_allclose(mean[:10], np.pi / 2, rtol=1e-15)
    # tiny intervals: the density itself, however far x0 is from 0
    x = rng.uniform(-0.99, 0.99, 1000)
    dens = 1 / np.sqrt(1 - x * x) if box else 2 * np.sqrt(1 - x * x)
    np.testing.assert_allclose(tube_chord_moments(x, x, np.zeros_like(x), box)[0], dens,
                               rtol=1e-14)
    # a shifted x0 (the error of a far-away t*) barely moves the mean of a tiny interval
    np.testing.assert_allclose(
        tube_chord_moments(x + 1e-9, x + 1e-9, np.full_like(x, 1e-12), box)[0], dens, rtol=1e-6)
    # short intervals at the wall: the mean is the quotient of the antiderivative's
    # difference, summed from the wall without cancellation
    eps = 1.0 - (1.0 - np.geomspace(1e-14, 1e-2, 40))  # exactly the interval's width
    phi0 = 2.0 * np.arcsin(np.sqrt(eps / 2.0))         # pi/2 - asin(1 - eps)
    y = 2.0 * phi0                                     # phi0 - sin(phi0) cos(phi0) = j(y) / 2
    j = y ** 3 / 6 * (1 - y * y / 20 * (1 - y * y / 42 * (1 - y * y / 72 * (1 - y * y / 110))))
    exact = phi0 / eps if box else 0.5 * j / eps
    np.testing.assert_allclose(tube_chord_moments(1.0 - eps, np.ones(40), eps, box)[0], exact,
                               rtol=1e-9 if box else 1e-8)


@pytest.mark.parametrize("kernel", KERNELS)
def test_tube_chord_moments_against_quadrature(kernel: str) -> None:
    box = kernel == "box"
    rng = np.random.default_rng(5)
    mid, width = rng.uniform(-1, 1, 3000), 10 ** rng.uniform(-6, 0.3, 3000)
    x0, x1 = np.clip(mid - width / 2, -1, 1), np.clip(mid + width / 2, -1, 1)
    x0[:300] = -1.0                              # an end on the wall
    x1[300:600] = 1.0
    dx = x1 - x0
    _, offset, half = tube_chord_moments(x0, x1, dx, box)
    ref = np.array([density_moments(kernel, a, b) for a, b in zip(x0, x1)])
    np.testing.assert_allclose(offset, ref[:, 0] / dx - 0.5, rtol=0, atol=1e-10)
    np.testing.assert_allclose(half, np.sqrt(3 * ref[:, 1]) / dx, rtol=1e-10)
    # hand values: a constant density (dx = 0), the whole chord (arcsine and semicircle
    # laws: variance 1/2 and 1/4), and an interval at the wall, where the density grows
    # like (1 - x)^(-1/2) or (1 - x)^(1/2): centroids 1/3 and 3/5 of the way from the
    # wall, variances 4/45 and 12/175
    zero = tube_chord_moments(x0[:50], x0[:50], np.zeros(50), box)
    assert np.all(zero[1] == 0.0) and np.all(zero[2] == 0.5)
    whole = tube_chord_moments(np.array([-1.0]), np.array([1.0]), np.array([2.0]), box)
    assert whole[1][0] == 0.0
    assert whole[2][0] == pytest.approx(math.sqrt(3 / 8 if box else 3 / 16), rel=1e-15)
    eps = 1.0 - (1.0 - np.array([1e-13, 1e-10]))
    wall = tube_chord_moments(1.0 - eps, np.ones(2), eps, box)
    np.testing.assert_allclose(wall[1], 1 / 6 if box else -1 / 10, rtol=1e-6)
    np.testing.assert_allclose(wall[2], math.sqrt(12 / 45 if box else 36 / 175), rtol=1e-6)
    lower = tube_chord_moments(-np.ones(2), eps - 1.0, eps, box)
    np.testing.assert_allclose(lower[1], -wall[1], rtol=1e-12)
    # short intervals inside: offset = g'(x) / g(x) dx / 12, +- x / (1 - x^2) dx / 12
    x = rng.uniform(-0.95, 0.95, 200)
    small = tube_chord_moments(x - 5e-7, x + 5e-7, np.full(200, 1e-6), box)
    slope = (1.0 if box else -1.0) * x / (1 - x * x) / 12 * 1e-6
    np.testing.assert_allclose(small[1], slope, rtol=1e-5, atol=1e-16)
    np.testing.assert_allclose(small[2], 0.5, rtol=1e-10)


def test_chord_series_match_their_closed_forms() -> None:
    h = np.linspace(0.4, math.pi / 2, 50)
    for name, (parts, power) in CHORD_FUNCTIONS.items():
        closed = sum(float(c) * h ** p * (np.sin(k * h) if trig == "sin" else np.cos(k * h))
                     for c, p, trig, k in parts) / h ** power
        coef = [float(c) for c in chord_series(name, 20)]
        series = sum(c * h ** (2 * i) for i, c in enumerate(coef))
        np.testing.assert_allclose(series, closed, rtol=1e-12, err_msg=name)


@pytest.mark.parametrize("lanes", [1, 16])
def test_inline_atan_and_sincos_against_float64(lanes: int) -> None:
    x = np.concatenate([np.linspace(0.0, 1.0, 40001), [1e-30, 1e-8, 0.414213562, 0.41421357]])
    h = np.concatenate([np.linspace(0.0, math.pi / 2 + 1e-6, 40001), [1e-30, 0.785398163]])
    n = max(len(x), len(h))
    x = np.resize(x, n).astype(np.float32)
    h = np.resize(h, n).astype(np.float32)
    src = """__kernel void k(__global const float *x, __global const float *h,
                       __global float *at, __global float *sn, __global float *cs) {
        int i = get_global_id(0) * BSL_LANES;
        vfloat c, s = bsl_sincos_half_pi(BSL_VLOAD(h + i), &c);
        BSL_VSTORE(bsl_atan01(BSL_VLOAD(x + i)), at + i);
        BSL_VSTORE(s, sn + i); BSL_VSTORE(c, cs + i);
    }"""
    pad = -n % 16
    x, h = np.pad(x, (0, pad)), np.pad(h, (0, pad))
    outs = [np.empty(len(x), np.float32) for _ in range(3)]
    run_kernel(build_kernel(src, "k", lanes, ["beam_geometry.cl"]), len(x) // lanes, [x, h], outs)
    at, sn, cs = (o.astype(np.float64) for o in outs)
    x64, h64 = x.astype(np.float64), h.astype(np.float64)
    u = 2.0 ** -24  # float32 rounding, relative

    def rel(got: np.ndarray, want: np.ndarray) -> float:
        return float(np.max(np.abs(got - want) / np.maximum(np.abs(want), 1e-30)) / u)

    assert rel(at, np.arctan(x64)) < 4      # PoCL's atan: 1.1
    assert rel(sn, np.sin(h64)) < 3         # PoCL's sin: 1.9
    assert np.max(np.abs(cs - np.cos(h64))) / u < 2  # absolute: h itself is rounded
    away = np.cos(h64) > 0.01
    assert rel(cs[away], np.cos(h64)[away]) < 4


def test_opencl_chord_coefficients_are_the_series() -> None:
    # the float32 tables of runtime/beam_geometry.cl: the first n coefficients, rounded,
    # with n enough that the next term is below float32 rounding at h = pi/2
    text = (RUNTIME_DIR / "beam_geometry.cl").read_text()
    tables = dict(re.findall(r"__constant float BSL_CHORD_(\w)\[\d+\] = \{([^}]*)\}", text))
    assert sorted(tables) == sorted(name.upper() for name in CHORD_FUNCTIONS)
    for name in CHORD_FUNCTIONS:
        values = [np.float32(v.strip().rstrip("f")) for v in tables[name.upper()].split(",")]
        exact = chord_series(name, len(values) + 1)
        assert values == [np.float32(float(c)) for c in exact[:-1]], name
        h2 = (math.pi / 2) ** 2
        total = sum(float(c) * h2 ** i for i, c in enumerate(exact))
        assert abs(float(exact[-1]) * h2 ** len(values)) < 2.0 ** -24 * abs(total), name


def sinhc(x: np.ndarray) -> np.ndarray:
    """sinh(x) / x (1 at 0)."""
    x = np.asarray(x, float)
    small = np.abs(x) < 1e-4
    return np.where(small, 1.0 + x * x / 6.0, np.sinh(x) / np.where(small, 1.0, x))


def chord_averaged_weight(s: dict, kernel: str, r: float, sigma_t: float) -> float:
    """k(u) inv_sin_theta exp(-sigma_t (z + v)) sinhc(sigma_t (1 - cos_theta) chord): the
    physical product's geometry with the transmittance averaged over the clipped chord."""
    x = sigma_t * (1.0 - s["cos_theta"]) * s["chord"]
    return float(k1d(kernel, s["u"], r) * s["inv_sin_theta"]
                 * np.exp(-sigma_t * (s["z"] + s["v"])) * sinhc(x))


@pytest.mark.parametrize("kernel", KERNELS)
def test_chord_transmittance_is_exact_along_the_beam(kernel: str) -> None:
    # along a (anti)parallel ray the tube density is constant, so averaging
    # exp(-sigma_t (z + v)) over the chord is the exact tube integral in any fog
    r = 0.5
    for sign in (1.0, -1.0):
        for offset in (0.0, 0.2, 0.45):
            for sigma_t in (0.0, 0.3, 2.0):
                d = sign * np.array([0.0, 0.0, -1.0])
                w = np.array([0.0, offset, 1.5]) if sign > 0 else np.array([0.0, offset, -9.0])
                a = np.array([0.0, 0.0, -1.0])
                s = sample1(a, np.inf, w, d, 8.0, r, kernel)
                exact = float(tube_ray(a, w, d, 8.0, r, np.inf, np.array([sigma_t]), kernel)[0])
                assert s["hit"] and s["chord"] > 0.0
                assert chord_averaged_weight(s, kernel, r, sigma_t) == pytest.approx(
                    exact, rel=1e-12)


# the largest skewness mu3 / var^1.5 of the tube density on a clipped interval: an
# interval at the wall, where it grows like (1 - x)^(-1/2) (box) or (1 - x)^(1/2)
SKEWNESS = {"box": (16 / 945) / (4 / 45) ** 1.5, "epanechnikov": (16 / 2625) / (12 / 175) ** 1.5}


@pytest.mark.parametrize("kernel", KERNELS)
def test_chord_transmittance_is_third_order(kernel: str) -> None:
    # in fog, the centroid and sqrt(3 var) chord match the density's mean and variance, so
    # sinhc averages the eye transmittance exactly to second order in k = sigma_t (1 -
    # cos_theta) 2 chord: the rest is the skewness term, k^3 |skew| / (6 12^1.5)
    worst, hits = 0.0, 0
    for kind, a, tmax, w, d, length, r in tricky_pairs(np.random.default_rng(12), 400):
        s = sample1(a, tmax, w, d, length, r, kernel)
        if not s["hit"] or s["chord"] == 0.0:
            continue
        for sigma_t in (0.01, 0.1, 0.5):
            k = sigma_t * (1.0 - s["cos_theta"]) * 2.0 * s["chord"]
            if k > 4.0:
                continue
            hits += 1
            exact = float(tube_ray(a, w, d, length, r, tmax, np.array([sigma_t]), kernel)[0])
            rel = abs(chord_averaged_weight(s, kernel, r, sigma_t) / exact - 1.0)
            # (the reference carries ~1e-7 for near-parallel pairs)
            bound = 5e-7 + k ** 3 * SKEWNESS[kernel] / (6 * 12 ** 1.5)
            worst = max(worst, rel / bound)
    assert hits > 300 and worst < 1.0, (hits, worst)


# ------------------------------------------------------------------ OpenCL float32

SAMPLE_KERNEL = r"""
__kernel void sample(__global const float *ax, __global const float *ay, __global const float *az,
                     __global const float *tm, __global const float *beam,
                     __global float *out, __global int *hit)
{
    int g = get_global_id(0);
    int n = get_global_size(0) * BSL_LANES;
    int o = g * BSL_LANES;
    __global const float *b = beam + 8 * g;
    BslSample s = SAMPLE_CALL;
    BSL_VSTORE(s.u, out + 0 * n + o);
    BSL_VSTORE(s.v, out + 1 * n + o);
    BSL_VSTORE(s.z, out + 2 * n + o);
    BSL_VSTORE(s.theta, out + 3 * n + o);
    BSL_VSTORE(s.cos_theta, out + 4 * n + o);
    BSL_VSTORE(s.sin_theta, out + 5 * n + o);
    BSL_VSTORE(s.inv_sin_theta, out + 6 * n + o);
    BSL_VSTORE(s.chord, out + 7 * n + o);
    BSL_VSTORE(s.px, out + 8 * n + o);
    BSL_VSTORE(s.py, out + 9 * n + o);
    BSL_VSTORE(s.pz, out + 10 * n + o);
    BSL_VSTORE(s.hit, hit + o);
}
"""
CALLS = {
    "box": "bsl_beam_sample_k(BSL_VLOAD(ax + o), BSL_VLOAD(ay + o), BSL_VLOAD(az + o), "
           "BSL_VLOAD(tm + o), b[0], b[1], b[2], b[3], b[4], b[5], b[6], b[7], 0)",
    "epanechnikov": "bsl_beam_sample_k(BSL_VLOAD(ax + o), BSL_VLOAD(ay + o), BSL_VLOAD(az + o), "
                    "BSL_VLOAD(tm + o), b[0], b[1], b[2], b[3], b[4], b[5], b[6], b[7], 1)",
    # the 12-argument form kernels built before the kernel argument still call
    "legacy": "bsl_beam_sample(BSL_VLOAD(ax + o), BSL_VLOAD(ay + o), BSL_VLOAD(az + o), "
              "BSL_VLOAD(tm + o), b[0], b[1], b[2], b[3], b[4], b[5], b[6], b[7])",
    "prepared": "bsl_beam_sample_prepared_k(BSL_VLOAD(ax + o), BSL_VLOAD(ay + o), "
                "BSL_VLOAD(az + o), BSL_VLOAD(tm + o), bsl_beam_prepare(b[0], b[1], b[2], "
                "b[3], b[4], b[5], b[6], b[7]), 0)",
}
RAYS_PER_BEAM = 16


def run_cl(lanes: int, a: np.ndarray, tmax: np.ndarray, beams: np.ndarray,
           call: str = "epanechnikov") -> tuple[dict, np.ndarray]:
    """a: (B,16,3) rays, tmax (B,16), beams (B,8) = w, d, length, radius; ``call`` names
    the entry point of CALLS."""
    src = SAMPLE_KERNEL.replace("SAMPLE_CALL", CALLS[call])
    kernel = build_kernel(src, "sample", lanes, ["beam_geometry.cl"])
    nb = beams.shape[0]
    n = nb * RAYS_PER_BEAM
    per_item = np.repeat(beams, RAYS_PER_BEAM // lanes, axis=0).astype(np.float32)
    out = np.zeros((11, n), np.float32)
    hit = np.zeros(n, np.int32)
    comps = [np.ascontiguousarray(a[..., i].ravel(), dtype=np.float32) for i in range(3)]
    run_kernel(kernel, n // lanes, comps + [tmax.astype(np.float32).ravel(), per_item],
               [out, hit])
    res = {name: out[i].reshape(nb, RAYS_PER_BEAM).astype(np.float64)
           for i, name in enumerate(SCALAR_FIELDS)}
    res["p"] = np.moveaxis(out[8:11], 0, -1).reshape(nb, RAYS_PER_BEAM, 3).astype(np.float64)
    return res, hit.reshape(nb, RAYS_PER_BEAM)


def aimed_rays(rng: np.random.Generator, w: np.ndarray, d: np.ndarray, length: np.ndarray,
               radius: np.ndarray) -> np.ndarray:
    """Rays from the origin towards points near each beam (within 1.5 radii of its axis)."""
    nb = w.shape[0]
    s = rng.uniform(-0.1, 1.1, (nb, RAYS_PER_BEAM)) * length[:, None]
    off = rng.normal(size=(nb, RAYS_PER_BEAM, 3))
    off -= np.einsum("brc,bc->br", off, d)[..., None] * d[:, None]
    off = unit(off) * (rng.uniform(0, 1.5, (nb, RAYS_PER_BEAM)) * radius[:, None])[..., None]
    target = w[:, None] + s[..., None] * d[:, None] + off
    a = unit(target)
    # some rays in random directions (beams behind, crossing the camera plane)
    wild = rng.random((nb, RAYS_PER_BEAM)) < 0.2
    a[wild] = unit(rng.normal(size=(int(wild.sum()), 3)))
    bad = ~np.all(np.isfinite(a), axis=-1)
    a[bad] = np.array([0.0, 0.0, -1.0])
    return a


def hard_cases(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(a, tmax, beams) for the cases docs/geometry.md is built to survive."""
    beams, rays = [], []

    def add(w, d, length, radius, a=None):
        w, d = np.asarray(w, float), unit(np.asarray(d, float))
        if a is None:
            a = aimed_rays(rng, w[None], d[None], np.array([length]), np.array([radius]))[0]
        beams.append(np.concatenate([w, d, [length, radius]]))
        rays.append(np.broadcast_to(a, (RAYS_PER_BEAM, 3)))

    for _ in range(12):
        phi = rng.uniform(0, 2 * np.pi, RAYS_PER_BEAM)
        a90 = np.stack([np.zeros_like(phi), np.sin(phi), -np.cos(phi)], axis=1)
        add(rng.normal(size=3) * 3 + [0, 0, -10], (1, 0, 0), 20.0, 1.0, a90)  # theta == 90 deg
        add((0, 0, 0), (1, 0, 0), 5.0, 0.5, a90)  # camera at the start, rays in its end plane
    for radius in (1e-6, 1e-3, 1.0, 1e3):
        for length in (0.0, 1e-6, 1.0, 1e6):
            d = unit(rng.normal(size=3))
            add(rng.normal(size=3) * 10, d, length, radius)
            add(-0.3 * length * d, d, length, radius)                       # camera on the axis
            side = unit(np.cross(d, rng.normal(size=3))) * 0.5 * radius
            add(-0.5 * length * d + side, d, length, radius)                # inside the radius
            add(np.zeros(3), d, length, radius)                             # at the start
            add(rng.normal(size=3) * 10 + [0, 0, 20], d, length, radius)    # behind the camera
            for sign in (1.0, -1.0):                                        # (anti)parallel
                tilt = unit(np.cross(d, rng.normal(size=3)))
                ang = rng.uniform(0, 1e-7, RAYS_PER_BEAM)
                a = sign * (np.cos(ang)[:, None] * d + np.sin(ang)[:, None] * tilt)
                add(-0.2 * length * d + side * rng.uniform(0, 3), d, length, radius, a)
    # far from the world origin: the host subtracts the camera in float64 first
    cam = np.array([1e4, -1e4, 1e4])
    for _ in range(16):
        start = cam + rng.normal(size=3) * 30
        add(start - cam, rng.normal(size=3), rng.uniform(0, 50), rng.uniform(0.01, 3))
    a = np.stack(rays)
    tmax = np.where(rng.random(a.shape[:2]) < 0.25, rng.uniform(0, 30, a.shape[:2]), np.inf)
    return a, tmax, np.stack(beams)


def random_cases(rng: np.random.Generator, nb: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    w = rng.normal(size=(nb, 3)) * 8
    d = unit(rng.normal(size=(nb, 3)))
    length = rng.uniform(0, 20, nb)
    radius = rng.uniform(0.05, 3, nb)
    a = aimed_rays(rng, w, d, length, radius)
    tmax = np.where(rng.random(a.shape[:2]) < 0.3, rng.uniform(0, 40, a.shape[:2]), np.inf)
    return a, tmax, np.concatenate([w, d, length[:, None], radius[:, None]], axis=1)


def reference(a: np.ndarray, tmax: np.ndarray, beams: np.ndarray, kernel: str) -> dict:
    b = beams[:, None, :]
    return beam_samples(a, tmax, b[..., 0:3], b[..., 3:6], b[..., 6], b[..., 7], kernel=kernel)


LENGTHS = ("u", "v", "z", "chord")
ANGLES = ("theta", "cos_theta", "sin_theta")
RELATIVE = ("weight",)


def measures(out: dict, radius: np.ndarray, kernel: str) -> dict[str, np.ndarray]:
    """The compared quantities; ``weight`` is k(u) inv_sin_theta r, the dimensionless
    geometry of the contribution."""
    m = {name: out[name] for name in LENGTHS + ANGLES}
    m["weight"] = k1d(kernel, out["u"], radius) * out["inv_sin_theta"] * radius
    m["p"] = out["p"]
    return m


def _diff(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    return np.linalg.norm(x - y, axis=-1) if x.ndim == 3 else np.abs(x - y)


def perturbed(a: np.ndarray, tmax: np.ndarray, beams: np.ndarray, rng: np.random.Generator,
              base: dict, kernel: str) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """How the float64 result moves under input perturbations of float32 size (2e-7).

    Returns the pairs whose hit flips and, per quantity, the largest change where both hit
    (relative for ``weight``): the conditioning of each pair, against which float32
    rounding is judged.
    """
    scale = np.linalg.norm(beams[:, None, 0:3], axis=-1) + beams[:, None, 7]
    radius = np.broadcast_to(beams[:, None, 7], a.shape[:2])
    ref = measures(base, radius, kernel)
    flips = np.zeros(a.shape[:2], bool)
    spread = {k: np.zeros(a.shape[:2]) for k in ref}
    for _ in range(4):
        eps = 2e-7
        a2 = unit(a + eps * rng.normal(size=a.shape))
        b2 = np.broadcast_to(beams[:, None, :], a.shape[:2] + (8,)).copy()
        b2[..., 0:3] += eps * scale[..., None] * rng.normal(size=a.shape)
        b2[..., 3:6] = unit(b2[..., 3:6] + eps * rng.normal(size=a.shape))
        b2[..., 6] *= 1 + eps * rng.normal(size=a.shape[:2])
        b2[..., 7] *= 1 + eps * rng.normal(size=a.shape[:2])
        t2 = tmax * (1 + eps * rng.normal(size=tmax.shape))
        out = beam_samples(a2, t2, b2[..., 0:3], b2[..., 3:6], b2[..., 6], b2[..., 7],
                           kernel=kernel)
        flips |= out["hit"] != base["hit"]
        both = out["hit"] & base["hit"]
        for name, value in measures(out, b2[..., 7], kernel).items():
            diff = _diff(value, ref[name])
            if name in RELATIVE:
                diff = diff / np.maximum(np.abs(ref[name]), 1e-30)
            spread[name] = np.maximum(spread[name], np.where(both, diff, 0.0))
    return flips, spread


def compare(a: np.ndarray, tmax: np.ndarray, beams: np.ndarray, lanes: int, seed: int,
            kernel: str = "epanechnikov", call: str | None = None) -> dict:
    """CL-vs-float64 errors on float32-rounded inputs.

    ``raw_*``: worst error (lengths over the pair's scale |w| + z + r, angles absolute,
    ``weight`` relative); ``excess_*``: worst error beyond twice the pair's conditioning
    (``perturbed``), which is what float32 arithmetic can be held to on ill-conditioned
    pairs.  Values are compared where both hit and the hit is stable under perturbation.
    """
    a32 = a.astype(np.float32).astype(np.float64)
    beams32 = beams.astype(np.float32).astype(np.float64)
    tmax32 = tmax.astype(np.float32).astype(np.float64)
    ref = reference(a32, tmax32, beams32, kernel)
    cl_out, cl_hit = run_cl(lanes, a32, tmax32, beams32, call or kernel)
    assert set(np.unique(cl_hit)) <= {0, 1 if lanes == 1 else -1}
    for v in cl_out.values():
        assert np.all(np.isfinite(v))
    radius = np.broadcast_to(beams32[:, None, 7], a.shape[:2])
    scale = np.linalg.norm(beams32[:, None, 0:3], axis=-1) + radius + ref["z"]
    flips, spread = perturbed(a32, tmax32, beams32, np.random.default_rng(seed), ref, kernel)
    hit_cl = cl_hit != 0
    disagree = hit_cl != ref["hit"]
    # a chord, or a radius, below what float32 resolves at this distance decides nothing
    unresolved = ((ref["hit"] & (ref["chord"] > 0) & (ref["chord"] < 1e-6 * scale))
                  | (radius < 1e-6 * scale))
    both = hit_cl & ref["hit"] & ~flips
    mine, theirs = measures(cl_out, radius, kernel), measures(ref, radius, kernel)
    err: dict[str, float] = {}
    for name in LENGTHS + ("p",) + ANGLES + RELATIVE:
        diff = _diff(mine[name], theirs[name])
        norm = (1.0 if name in ANGLES else
                np.maximum(np.abs(theirs[name]), 1e-30) if name in RELATIVE else scale)
        err["raw_" + name] = float(np.max((diff / norm)[both], initial=0.0))
        excess = (diff / norm - 2 * spread[name] if name in RELATIVE
                  else (diff - 2 * spread[name]) / norm)
        err["excess_" + name] = float(np.max(np.maximum(excess, 0)[both], initial=0.0))
    # Equation 3 where the tube chord is unclipped in both: exactly 1/sin and chord 0
    eq3 = both & (ref["chord"] == 0) & (cl_out["chord"] == 0)
    err["eq3_inv_sin_rel"] = float(np.max(np.abs(cl_out["inv_sin_theta"] * cl_out["sin_theta"]
                                                 - 1.0)[eq3], initial=0.0))
    err["eq3_pairs"] = int(eq3.sum())
    err["clipped_pairs"] = int((both & (ref["chord"] > 0)).sum())
    err["chord_zero_mismatch"] = int((both & ((ref["chord"] == 0) != (cl_out["chord"] == 0))
                                      & (spread["chord"] == 0)).sum())
    small = both & (ref["sin_theta"] < 1e-3)
    err["sin_rel_near_parallel"] = float(np.max(
        np.abs(cl_out["sin_theta"] - ref["sin_theta"])[small]
        / ref["sin_theta"][small].clip(1e-30), initial=0.0))
    err["hits"] = int(both.sum())
    err["disagreements"] = int(disagree.sum())
    err["unexplained_disagreements"] = int((disagree & ~flips & ~unresolved).sum())
    return err


@pytest.mark.parametrize("kernel", KERNELS)
@pytest.mark.parametrize("lanes", [1, 16])
def test_opencl_matches_float64_on_random_pairs(lanes: int, kernel: str) -> None:
    rng = np.random.default_rng(100 + lanes)
    err = compare(*random_cases(rng, 2000), lanes=lanes, seed=lanes, kernel=kernel)
    assert err["hits"] > 10000 and err["clipped_pairs"] > 1000
    assert err["unexplained_disagreements"] == 0, err
    assert err["disagreements"] <= 10, err
    assert err["raw_u"] < 2e-6, err
    # the centroid (z, v, P) and chord move with where a clipped interval lies in the
    # tube chord, which rounding of the inputs moves by up to 1e-4 of the scale on
    # grazing pairs: judged against that conditioning
    for name in LENGTHS + ("p",):
        assert err["excess_" + name] < 5e-7, err
    for name in ANGLES:
        assert err["raw_" + name] < 5e-7, err
    assert err["excess_weight"] < 2e-6, err
    assert err["eq3_inv_sin_rel"] < 1e-6, err


@pytest.mark.parametrize("kernel", KERNELS)
@pytest.mark.parametrize("lanes", [1, 16])
def test_opencl_matches_float64_on_hard_cases(lanes: int, kernel: str) -> None:
    rng = np.random.default_rng(200 + lanes)
    err = compare(*hard_cases(rng), lanes=lanes, seed=lanes, kernel=kernel)
    assert err["hits"] > 800 and err["clipped_pairs"] > 400
    assert err["unexplained_disagreements"] == 0, err
    for name in LENGTHS + ("p",):
        assert err["excess_" + name] < 5e-7, err
    for name in ANGLES:
        assert err["raw_" + name] < 5e-7, err
    assert err["excess_weight"] < 2e-6, err
    assert err["sin_rel_near_parallel"] < 1e-6, err


@pytest.mark.parametrize("lanes", [1, 16])
def test_legacy_and_prepared_entry_points(lanes: int) -> None:
    # bsl_beam_sample (12 arguments) is the Epanechnikov form; the prepared form with
    # kernel_model 0 is the box form
    rng = np.random.default_rng(300 + lanes)
    a, tmax, beams = hard_cases(rng)
    for call, kernel in (("legacy", "epanechnikov"), ("prepared", "box")):
        mine, hit = run_cl(lanes, a, tmax, beams, call)
        theirs, hit2 = run_cl(lanes, a, tmax, beams, kernel)
        assert np.array_equal(hit, hit2)
        for name in SCALAR_FIELDS + ("p",):
            assert np.array_equal(mine[name], theirs[name]), name


@pytest.mark.parametrize("lanes", [1, 16])
def test_opencl_chord_inside_the_beam_gives_exact_inverse_sine(lanes: int) -> None:
    thetas = np.linspace(0.2, 3.0, 4 * RAYS_PER_BEAM).reshape(4, RAYS_PER_BEAM)
    d = np.stack([np.sin(thetas), np.zeros_like(thetas), np.cos(thetas)], axis=-1)
    beams = np.zeros((4 * RAYS_PER_BEAM, 8))
    beams[:, 0:3] = np.array([0.0, 0.1, -20.0]) - 5.0 * d.reshape(-1, 3)
    beams[:, 3:6] = d.reshape(-1, 3)
    beams[:, 6], beams[:, 7] = 10.0, 0.5
    rays = np.broadcast_to(np.array([0.0, 0.0, -1.0]), (4 * RAYS_PER_BEAM, RAYS_PER_BEAM, 3))
    for kernel in KERNELS:
        out, hit = run_cl(lanes, rays, np.full(rays.shape[:2], np.inf), beams, kernel)
        assert np.all(hit != 0)
        assert np.all(out["chord"] == 0.0)
        rel = np.abs(out["inv_sin_theta"] * out["sin_theta"] - 1.0)
        assert np.max(rel) < 1e-6
        np.testing.assert_allclose(out["sin_theta"][:, 0], np.sin(thetas.ravel()), rtol=1e-6)
        np.testing.assert_allclose(out["u"], 0.1, rtol=1e-5)


def eye_in_beam_cases(rng: np.random.Generator, per_kind: int
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(a, tmax, beams): beams with the eye on the axis, off it (0.2 to 0.95 r), at the
    start, and rays tilted 1e-7 to 0.3 rad from a beam (either way, the eye within 1.2 r
    of the axis); a quarter of the rays end early."""
    rays, beams = [], []
    for kind in ("axis", "radius", "start", "parallel"):
        for _ in range(per_kind):
            r = 10 ** rng.uniform(-1, 0.5)
            d = unit(rng.normal(size=3))
            length = rng.uniform(0.5, 20)
            side = unit(np.cross(d, rng.normal(size=3)))
            a = unit(rng.normal(size=(RAYS_PER_BEAM, 3)))
            if kind == "axis":
                w = -rng.uniform(0.05, 0.95) * length * d
            elif kind == "radius":
                w = -rng.uniform(0.05, 0.95) * length * d + side * r * rng.uniform(0.2, 0.95)
            elif kind == "start":
                w = side * r * rng.uniform(0, 0.5)
                a *= np.sign(a @ d)[:, None]
            else:
                w = -rng.uniform(-0.2, 0.8) * length * d + side * r * rng.uniform(0, 1.2)
                tilt = unit(np.cross(d, rng.normal(size=(RAYS_PER_BEAM, 3))))
                ang = np.geomspace(1e-7, 0.3, RAYS_PER_BEAM)[:, None]
                a = rng.choice([-1.0, 1.0], (RAYS_PER_BEAM, 1)) * unit(np.cos(ang) * d
                                                                      + np.sin(ang) * tilt)
            rays.append(a)
            beams.append(np.concatenate([w, d, [length, r]]))
    a = np.stack(rays)
    tmax = np.where(rng.random(a.shape[:2]) < 0.25, rng.uniform(0, 20, a.shape[:2]), np.inf)
    return a, tmax, np.stack(beams)


@pytest.mark.parametrize("lanes", [1, 16])
def test_opencl_camera_inside_matches_the_tube_integral(lanes: int) -> None:
    # float32 k(u) inv_sin_theta against the exact tube integral where the chord is clipped
    a, tmax, beams = eye_in_beam_cases(np.random.default_rng(400 + lanes), 6)
    a32 = a.astype(np.float32).astype(np.float64)
    b32 = beams.astype(np.float32).astype(np.float64)
    t32 = tmax.astype(np.float32).astype(np.float64)
    for kernel in KERNELS:
        out, hit = run_cl(lanes, a32, t32, b32, kernel)
        worst = moments = 0.0
        n = 0
        for i, b in enumerate(b32):
            for j in range(RAYS_PER_BEAM):
                mass, mean, var = tube_moments(a32[i, j], b[0:3], b[3:6], b[6], b[7],
                                               t32[i, j], kernel)
                assert (hit[i, j] != 0) == (mass > 0), (kernel, i, j)
                if mass == 0:
                    continue
                n += 1
                est = k1d(kernel, out["u"][i, j], b[7]) * out["inv_sin_theta"][i, j]
                worst = max(worst, abs(est / mass - 1.0))
                if out["chord"][i, j] > 0:
                    scale = np.linalg.norm(b[0:3]) + b[7] + mean
                    moments = max(moments, abs(out["z"][i, j] - mean) / scale,
                                  abs(out["chord"][i, j] - math.sqrt(3 * var)) / scale)
        # z and chord within 3e-6 of the scale (measured 2.1e-6: grazing rays, where float32
        # rounding moves the clipped interval within the tube chord)
        assert n > 300 and worst < 5e-5 and moments < 3e-6, (kernel, n, worst, moments)
