"""The per-pair beam x ray sample: float64 reference against independent formulas, hand
values and the exact tube integral, and the float32 OpenCL version against the reference
(lanes 1 and 16, both kernels)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from beamsl.diagnostics import BeamslError
from beamsl.geometry import beam_samples, tube_chord_mean
from cl_util import build_kernel, run_kernel
from numerics_cases import tube_ray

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
    assert math.isclose(s["z"], 0.5 * (10.0 - a + 9.5), rel_tol=1e-15)
    assert math.isclose(s["chord"], 0.5 * (9.5 - (10.0 - a)), rel_tol=1e-14)
    x1 = (9.5 - 10.0) / a
    expected = (chord_antiderivative(kernel, x1) - chord_antiderivative(kernel, -1.0)) / math.pi
    assert math.isclose(s["inv_sin_theta"], expected, rel_tol=1e-14)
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
def test_kernel_times_inv_sin_is_the_tube_integral(kernel: str) -> None:
    # without extinction k(u) inv_sin_theta is exactly the line integral through the tube
    # whose side projection is k, clipped or not; hit is "the ray meets the finite tube"
    worst: dict[str, float] = {}
    hits = clipped = 0
    for kind, a, tmax, w, d, length, r in tricky_pairs(np.random.default_rng(11), 1200):
        s = beam_samples(a, tmax, w, d, length, r, kernel=kernel)
        exact = float(tube_ray(a, w, d, length, r, tmax, np.zeros(1), kernel)[0])
        assert bool(s["hit"]) == (exact > 0.0), (kind, exact)
        if not s["hit"]:
            continue
        hits += 1
        clipped += bool(s["chord"] > 0.0)
        est = float(k1d(kernel, s["u"], r) * s["inv_sin_theta"])
        worst[kind] = max(worst.get(kind, 0.0), abs(est / exact - 1.0))
    assert hits > 600 and clipped > 400
    # the reference loses ~1e-7 for tilts near 1e-9 (t* ~ 1e9 cancels in t* + c sin(phi))
    assert worst["parallel"] < 5e-7, worst
    for kind in ("inside", "ends", "oblique"):
        assert worst[kind] < 1e-10, worst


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
    np.testing.assert_allclose(out["chord"], 0.5 * (length - 2.0), rtol=1e-9)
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
    t1 = np.minimum(18.0 / np.cos(angles[1:]), 1.0 / s)
    np.testing.assert_allclose(out["z"][1:], 0.5 * t1, rtol=1e-12)
    np.testing.assert_allclose(out["chord"][1:], 0.5 * t1, rtol=1e-12)
    assert np.all(out["u"] == 0.0)
    x1 = np.where(18.0 / np.cos(angles[1:]) < 1.0 / s, 18.0 * np.tan(angles[1:]), 1.0)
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
    mean = tube_chord_mean(x0, x1, x1 - x0, box)
    quotient = (g(x1) - g(x0)) / (x1 - x0)
    np.testing.assert_allclose(mean[keep], quotient[keep], rtol=1e-11)
    np.testing.assert_allclose(mean[:10], np.pi / 2, rtol=1e-15)
    # tiny intervals: the density itself, however far x0 is from 0
    x = rng.uniform(-0.99, 0.99, 1000)
    dens = 1 / np.sqrt(1 - x * x) if box else 2 * np.sqrt(1 - x * x)
    np.testing.assert_allclose(tube_chord_mean(x, x, np.zeros_like(x), box), dens, rtol=1e-14)
    # a shifted x0 (the error of a far-away t*) barely moves the mean of a tiny interval
    np.testing.assert_allclose(tube_chord_mean(x + 1e-9, x + 1e-9, np.full_like(x, 1e-12), box),
                               dens, rtol=1e-6)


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
    for name in LENGTHS + ("p",):
        assert err["raw_" + name] < 2e-6, err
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
        assert err["excess_" + name] < 2e-6, err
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
        worst, n = 0.0, 0
        for i, b in enumerate(b32):
            for j in range(RAYS_PER_BEAM):
                exact = tube_ray(a32[i, j], b[0:3], b[3:6], b[6], b[7], t32[i, j],
                                 np.zeros(1), kernel)[0]
                assert (hit[i, j] != 0) == (exact > 0), (kernel, i, j)
                if exact == 0:
                    continue
                n += 1
                est = k1d(kernel, out["u"][i, j], b[7]) * out["inv_sin_theta"][i, j]
                worst = max(worst, abs(est / exact - 1.0))
        assert n > 300 and worst < 5e-5, (kernel, n, worst)
