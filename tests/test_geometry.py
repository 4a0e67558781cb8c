"""The per-pair beam x ray sample: float64 reference against independent formulas and hand
values, and the float32 OpenCL version against the reference (lanes 1 and 16)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from beamsl.geometry import beam_samples
from cl_util import build_kernel, run_kernel

SAMPLE_KERNEL = r"""
__kernel void sample(__global const float *ax, __global const float *ay, __global const float *az,
                     __global const float *tm, __global const float *beam,
                     __global float *out, __global int *hit)
{
    int g = get_global_id(0);
    int n = get_global_size(0) * BSL_LANES;
    int o = g * BSL_LANES;
    __global const float *b = beam + 8 * g;
    BslSample s = bsl_beam_sample(BSL_VLOAD(ax + o), BSL_VLOAD(ay + o), BSL_VLOAD(az + o),
                                  BSL_VLOAD(tm + o), b[0], b[1], b[2], b[3], b[4], b[5], b[6], b[7]);
    BSL_VSTORE(s.u, out + 0 * n + o);
    BSL_VSTORE(s.v, out + 1 * n + o);
    BSL_VSTORE(s.z, out + 2 * n + o);
    BSL_VSTORE(s.theta, out + 3 * n + o);
    BSL_VSTORE(s.cos_theta, out + 4 * n + o);
    BSL_VSTORE(s.sin_theta, out + 5 * n + o);
    BSL_VSTORE(s.inv_sin_theta, out + 6 * n + o);
    BSL_VSTORE(s.px, out + 7 * n + o);
    BSL_VSTORE(s.py, out + 8 * n + o);
    BSL_VSTORE(s.pz, out + 9 * n + o);
    BSL_VSTORE(s.hit, hit + o);
}
"""
RAYS_PER_BEAM = 16
SCALAR_FIELDS = ("u", "v", "z", "theta", "cos_theta", "sin_theta", "inv_sin_theta")


def unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def sample1(a, tmax, w, d, length, radius) -> dict[str, float]:
    out = beam_samples(np.asarray(a, float), tmax, np.asarray(w, float), unit(np.asarray(d, float)),
                       length, radius)
    return {k: v.item() if v.ndim == 0 else v for k, v in out.items()}


# ------------------------------------------------------------------ float64 reference

def test_perpendicular_crossing_by_hand() -> None:
    s = sample1((0, 0, -1), np.inf, (-5, 0.3, -10), (1, 0, 0), 10.0, 1.0)
    assert s["hit"]
    assert s["z"] == 10.0 and s["v"] == 5.0 and s["inv_sin_theta"] == 1.0
    assert math.isclose(s["u"], 0.3, rel_tol=1e-15)
    assert s["theta"] == math.pi / 2 and s["cos_theta"] == 0.0 and s["sin_theta"] == 1.0
    np.testing.assert_allclose(s["p"], [0, 0, -10])


def test_ray_end_clips_the_kernel_chord() -> None:
    # K = [9, 11]; the ray ends at 9.5, so the chord is [9, 9.5]
    s = sample1((0, 0, -1), 9.5, (-5, 0.3, -10), (1, 0, 0), 10.0, 1.0)
    assert s["hit"]
    assert math.isclose(s["z"], 9.25) and math.isclose(s["inv_sin_theta"], 0.25)
    assert math.isclose(s["u"], math.hypot(0.3, 0.75))
    assert not sample1((0, 0, -1), 8.9, (-5, 0.3, -10), (1, 0, 0), 10.0, 1.0)["hit"]


def test_camera_on_the_axis_looking_along_the_beam() -> None:
    s = sample1((0, 0, -1), np.inf, (0, 0, 0), (0, 0, -1), 8.0, 0.5)
    assert s["hit"] and s["u"] == 0.0
    assert s["z"] == 4.0 and s["v"] == 4.0 and s["inv_sin_theta"] == 8.0
    assert s["theta"] == math.pi and s["sin_theta"] == 0.0


def test_beam_through_the_camera_looking_against_it() -> None:
    # the beam runs from z=-5 to z=+5 through the eye; only the part in front counts
    s = sample1((0, 0, -1), np.inf, (0, 0.1, -5), (0, 0, 1), 10.0, 0.5)
    assert s["hit"]
    assert math.isclose(s["z"], 2.5) and math.isclose(s["v"], 2.5)
    assert math.isclose(s["inv_sin_theta"], 5.0) and s["theta"] == 0.0
    assert math.isclose(s["u"], 0.1)


def test_beam_behind_the_camera_gives_zeros() -> None:
    s = sample1((0, 0, -1), np.inf, (-5, 0, 10), (1, 0, 0), 10.0, 1.0)
    assert not s["hit"]
    assert all(s[k] == 0.0 for k in SCALAR_FIELDS) and np.all(s["p"] == 0.0)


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
    out = beam_samples(a, tmax, w, d, length, radius)
    assert np.all(out["hit"][inside])
    np.testing.assert_allclose(out["z"][inside], t[inside], rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(out["u"][inside], dist[inside], rtol=1e-7, atol=1e-9)
    np.testing.assert_allclose(out["v"][inside], s[inside], rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(out["theta"][inside], np.arccos(-c[inside]), atol=1e-7)
    np.testing.assert_allclose(out["inv_sin_theta"][inside], 1 / np.sqrt(1 - c[inside] ** 2),
                               rtol=1e-9)
    np.testing.assert_allclose(out["p"][inside], t[inside, None] * a[inside], rtol=1e-9, atol=1e-9)
    # inside the beam and in front of the eye, inv_sin_theta is exactly 1/sin_theta
    assert np.all(out["inv_sin_theta"][inside] == 1.0 / out["sin_theta"][inside])
    # every hit lies inside the finite cylinder in front of the camera
    hit = out["hit"]
    p = out["p"][hit]
    axial = np.einsum("ij,ij->i", p - w[hit], d[hit])
    assert np.all(axial >= -1e-9) and np.all(axial <= length[hit] + 1e-9)
    assert np.all(np.linalg.norm(p, axis=1) <= tmax[hit] + 1e-9)
    assert np.all(out["u"][~hit] == 0.0) and np.all(out["z"][~hit] == 0.0)


def test_near_parallel_is_bounded_and_continuous() -> None:
    # camera inside a beam of radius 1 and length 20, the ray tilting away from its axis
    angles = np.concatenate([[0.0], np.geomspace(1e-15, 1e-3, 50), np.linspace(1e-3, 0.2, 400)])
    a = np.stack([np.sin(angles), np.zeros_like(angles), -np.cos(angles)], axis=1)
    out = beam_samples(a, np.inf, np.array([0.0, 0.0, 2.0]), np.array([0.0, 0.0, -1.0]), 20.0, 1.0)
    assert np.all(out["hit"])
    np.testing.assert_allclose(out["sin_theta"], np.sin(angles), rtol=1e-12)
    # the eye is on the axis, so t* = 0: the chord is [0, min(18/cos, 1/sin)] (the beam
    # starts 2 behind the eye) and z and inv_sin_theta are half of it, bounded by L / (2r)
    expected = 0.5 * np.minimum(18.0 / np.cos(angles[1:]), 1.0 / np.sin(angles[1:]))
    np.testing.assert_allclose(out["z"][1:], expected, rtol=1e-12)
    np.testing.assert_allclose(out["inv_sin_theta"][1:], expected, rtol=1e-12)
    assert out["z"][0] == 9.0 and out["inv_sin_theta"][0] == 9.0


def test_broadcasting_and_finiteness_on_degenerate_input() -> None:
    a = unit(np.random.default_rng(1).normal(size=(5, 1, 3)))
    w = np.zeros((1, 4, 3))
    d = np.array([[[1.0, 0.0, 0.0]]])
    length = np.array([0.0, 1e-6, 1.0, 1e6])
    out = beam_samples(a, np.inf, w, d, length, 1e-3)
    assert out["u"].shape == (5, 4) and out["p"].shape == (5, 4, 3) and out["hit"].dtype == bool
    for value in out.values():
        assert np.all(np.isfinite(value))
    # exactly parallel with zero-length beam and an empty kernel chord
    same = beam_samples(np.array([1.0, 0, 0]), np.inf, np.zeros(3), np.array([1.0, 0, 0]), 0.0, 1.0)
    assert not same["hit"] and all(np.isfinite(v).all() for v in same.values())


def test_kernel_integral_across_the_beam_is_one_over_sin() -> None:
    # rays along -z; a beam at angle theta to them is swept across in the direction of
    # cross(a, d): sum k(u) inv_sin_theta du = 1 / sin(theta) (Epanechnikov kernel)
    a = np.array([0.0, 0.0, -1.0])
    r = 0.25
    for theta in (0.3, 1.0, math.pi / 2, 2.5):
        d = np.array([math.sin(theta), 0.0, -math.cos(theta)]) * -1.0
        c_hat = unit(np.cross(a, d))
        offsets = (np.arange(4000) + 0.5) / 4000 * 4 * r - 2 * r
        w = np.array([0.0, 0.0, -30.0]) - 5.0 * d + offsets[:, None] * c_hat
        out = beam_samples(a, np.inf, w, d, 10.0, r)
        k = np.where(out["hit"], 0.75 / r * (1 - (out["u"] / r) ** 2), 0.0)
        total = np.sum(k * out["inv_sin_theta"]) * (4 * r / 4000)
        assert math.isclose(total, 1 / math.sin(theta), rel_tol=1e-5)
        assert np.all(out["inv_sin_theta"][out["hit"]] == 1.0 / out["sin_theta"][out["hit"]])


# ------------------------------------------------------------------ OpenCL float32

def run_cl(lanes: int, a: np.ndarray, tmax: np.ndarray, beams: np.ndarray) -> tuple[dict, np.ndarray]:
    """a: (B,16,3) rays, tmax (B,16), beams (B,8) = w, d, length, radius."""
    kernel = build_kernel(SAMPLE_KERNEL, "sample", lanes, ["beam_geometry.cl"])
    nb = beams.shape[0]
    n = nb * RAYS_PER_BEAM
    per_item = np.repeat(beams, RAYS_PER_BEAM // lanes, axis=0).astype(np.float32)
    out = np.zeros((10, n), np.float32)
    hit = np.zeros(n, np.int32)
    comps = [np.ascontiguousarray(a[..., i].ravel(), dtype=np.float32) for i in range(3)]
    run_kernel(kernel, n // lanes, comps + [tmax.astype(np.float32).ravel(), per_item],
               [out, hit])
    res = {name: out[i].reshape(nb, RAYS_PER_BEAM).astype(np.float64)
           for i, name in enumerate(SCALAR_FIELDS)}
    res["p"] = np.moveaxis(out[7:10], 0, -1).reshape(nb, RAYS_PER_BEAM, 3).astype(np.float64)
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


def reference(a: np.ndarray, tmax: np.ndarray, beams: np.ndarray) -> dict:
    b = beams[:, None, :]
    return beam_samples(a, tmax, b[..., 0:3], b[..., 3:6], b[..., 6], b[..., 7])


LENGTHS = ("u", "v", "z", "chord")
ANGLES = ("theta", "cos_theta", "sin_theta")


def measures(out: dict, radius: np.ndarray) -> dict[str, np.ndarray]:
    """The compared quantities; ``chord`` is the ray length inside the beam, inv_sin * 2r."""
    m = {name: out[name] for name in ("u", "v", "z") + ANGLES}
    m["chord"] = out["inv_sin_theta"] * 2 * radius
    m["p"] = out["p"]
    return m


def perturbed(a: np.ndarray, tmax: np.ndarray, beams: np.ndarray, rng: np.random.Generator,
              base: dict) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """How the float64 result moves under input perturbations of float32 size (2e-7).

    Returns the pairs whose hit flips and, per quantity, the largest change where both hit:
    the conditioning of each pair, against which float32 rounding is judged.
    """
    scale = np.linalg.norm(beams[:, None, 0:3], axis=-1) + beams[:, None, 7]
    radius = np.broadcast_to(beams[:, None, 7], a.shape[:2])
    ref = measures(base, radius)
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
        out = beam_samples(a2, t2, b2[..., 0:3], b2[..., 3:6], b2[..., 6], b2[..., 7])
        flips |= out["hit"] != base["hit"]
        both = out["hit"] & base["hit"]
        for name, value in measures(out, b2[..., 7]).items():
            diff = np.abs(value - ref[name])
            if diff.ndim == 3:
                diff = np.linalg.norm(value - ref[name], axis=-1)
            spread[name] = np.maximum(spread[name], np.where(both, diff, 0.0))
    return flips, spread


def compare(a: np.ndarray, tmax: np.ndarray, beams: np.ndarray, lanes: int, seed: int) -> dict:
    """CL-vs-float64 errors on float32-rounded inputs.

    ``raw_*``: worst error (lengths over the pair's scale |w| + z + r, angles absolute);
    ``excess_*``: worst error beyond twice the pair's conditioning (``perturbed``), which is
    what float32 arithmetic can be held to on ill-conditioned pairs.  Values are compared
    where both hit and the hit is stable under perturbation.
    """
    a32 = a.astype(np.float32).astype(np.float64)
    beams32 = beams.astype(np.float32).astype(np.float64)
    tmax32 = tmax.astype(np.float32).astype(np.float64)
    ref = reference(a32, tmax32, beams32)
    cl_out, cl_hit = run_cl(lanes, a32, tmax32, beams32)
    assert set(np.unique(cl_hit)) <= {0, 1 if lanes == 1 else -1}
    for v in cl_out.values():
        assert np.all(np.isfinite(v))
    radius = np.broadcast_to(beams32[:, None, 7], a.shape[:2])
    scale = np.linalg.norm(beams32[:, None, 0:3], axis=-1) + radius + ref["z"]
    flips, spread = perturbed(a32, tmax32, beams32, np.random.default_rng(seed), ref)
    hit_cl = cl_hit != 0
    disagree = hit_cl != ref["hit"]
    # a chord, or a radius, below what float32 resolves at this distance decides nothing
    unresolved = ((ref["hit"] & (ref["inv_sin_theta"] * 2 * radius < 1e-6 * scale))
                  | (radius < 1e-6 * scale))
    both = hit_cl & ref["hit"] & ~flips
    mine, theirs = measures(cl_out, radius), measures(ref, radius)
    err: dict[str, float] = {}
    for name in LENGTHS + ("p",) + ANGLES:
        diff = np.abs(mine[name] - theirs[name])
        if diff.ndim == 3:
            diff = np.linalg.norm(mine[name] - theirs[name], axis=-1)
        norm = 1.0 if name in ANGLES else scale
        err["raw_" + name] = float(np.max((diff / norm)[both], initial=0.0))
        err["excess_" + name] = float(np.max((np.maximum(diff - 2 * spread[name], 0) / norm)[both],
                                             initial=0.0))
    small = both & (ref["sin_theta"] < 1e-3)
    err["sin_rel_near_parallel"] = float(np.max(
        np.abs(cl_out["sin_theta"] - ref["sin_theta"])[small]
        / ref["sin_theta"][small].clip(1e-30), initial=0.0))
    err["hits"] = int(both.sum())
    err["disagreements"] = int(disagree.sum())
    err["unexplained_disagreements"] = int((disagree & ~flips & ~unresolved).sum())
    return err


@pytest.mark.parametrize("lanes", [1, 16])
def test_opencl_matches_float64_on_random_pairs(lanes: int) -> None:
    rng = np.random.default_rng(100 + lanes)
    err = compare(*random_cases(rng, 2000), lanes=lanes, seed=lanes)
    assert err["hits"] > 10000
    assert err["unexplained_disagreements"] == 0, err
    assert err["disagreements"] <= 10, err
    for name in LENGTHS + ("p",):
        assert err["raw_" + name] < 2e-6, err
    for name in ANGLES:
        assert err["raw_" + name] < 5e-7, err


@pytest.mark.parametrize("lanes", [1, 16])
def test_opencl_matches_float64_on_hard_cases(lanes: int) -> None:
    rng = np.random.default_rng(200 + lanes)
    err = compare(*hard_cases(rng), lanes=lanes, seed=lanes)
    assert err["hits"] > 800
    assert err["unexplained_disagreements"] == 0, err
    for name in LENGTHS + ("p",):
        assert err["excess_" + name] < 2e-6, err
    for name in ANGLES:
        assert err["raw_" + name] < 5e-7, err
    assert err["sin_rel_near_parallel"] < 1e-6, err


@pytest.mark.parametrize("lanes", [1, 16])
def test_opencl_chord_inside_the_beam_gives_exact_inverse_sine(lanes: int) -> None:
    thetas = np.linspace(0.2, 3.0, 4 * RAYS_PER_BEAM).reshape(4, RAYS_PER_BEAM)
    d = np.stack([np.sin(thetas), np.zeros_like(thetas), np.cos(thetas)], axis=-1)
    beams = np.zeros((4 * RAYS_PER_BEAM, 8))
    beams[:, 0:3] = np.array([0.0, 0.1, -20.0]) - 5.0 * d.reshape(-1, 3)
    beams[:, 3:6] = d.reshape(-1, 3)
    beams[:, 6], beams[:, 7] = 10.0, 0.5
    rays = np.broadcast_to(np.array([0.0, 0.0, -1.0]), (4 * RAYS_PER_BEAM, RAYS_PER_BEAM, 3))
    out, hit = run_cl(lanes, rays, np.full(rays.shape[:2], np.inf), beams)
    assert np.all(hit != 0)
    rel = np.abs(out["inv_sin_theta"] * out["sin_theta"] - 1.0)
    assert np.max(rel) < 1e-6
    np.testing.assert_allclose(out["sin_theta"][:, 0], np.sin(thetas.ravel()), rtol=1e-6)
