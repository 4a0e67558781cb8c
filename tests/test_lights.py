"""Physically based lights (Mitsuba 3 conventions): exact power against closed forms and
independent quadrature, photons distributed as each light emits, the split of a photon
count across lights, the samplers, and the refusals of bad input."""
from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
from scipy import integrate, special
from scipy.spatial import ConvexHull

from beamsl.base.diagnostics import BeamslError
from beamsl.generation.lights import (DirectionalLight, DiskLight, Photons, PointLight,
                                      RectLight, SpotLight, emit_photons, split_count)
from beamsl.generation.sampling import SAMPLERS, unit_samples

TILT = np.array([0.3, -1.0, 0.2]) / np.linalg.norm([0.3, -1.0, 0.2])
BOX = ([-1.0, -0.5, 0.0], [2.0, 1.5, 4.0])
QUAD = dict(epsabs=0.0, epsrel=1e-13, limit=200)


def _frame(axis: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Any two unit vectors completing ``axis`` (independent of the module's frame)."""
    helper = np.array([1.0, 0.0, 0.0]) if abs(axis[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = np.cross(axis, helper)
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(axis, e1)


def _mitsuba_falloff(theta: float, cutoff_deg: float, beam_deg: float) -> float:
    """Mitsuba 3 spot.cpp falloff_curve, written out for one angle."""
    a, b = math.radians(cutoff_deg), math.radians(beam_deg)
    if not math.cos(theta) > math.cos(a):
        return 0.0
    return 1.0 if math.cos(theta) >= math.cos(b) else (a - theta) / (a - b)


def _spot_quad(cutoff: float, beam: float, lo: float = 0.0, hi: float | None = None) -> float:
    """int_lo^hi f(theta) sin(theta) dtheta by adaptive quadrature, split at the kink."""
    a, b = math.radians(cutoff), math.radians(beam)
    hi = a if hi is None else min(hi, a)
    total = 0.0
    if lo < min(b, hi):
        total += integrate.quad(math.sin, lo, min(b, hi), **QUAD)[0]
    if max(lo, b) < hi:
        total += integrate.quad(lambda t: (a - t) / (a - b) * math.sin(t), max(lo, b), hi,
                                **QUAD)[0]
    return total


def _chi2(observed: np.ndarray, expected_fraction: np.ndarray) -> float:
    expected = expected_fraction * observed.sum()
    return float(((observed - expected) ** 2 / expected).sum())


# --- samplers ------------------------------------------------------------------------

def test_unit_samples_shape_range_determinism() -> None:
    for sampler in SAMPLERS:
        a = unit_samples(1000, 4, 7, sampler)
        assert a.shape == (1000, 4) and a.dtype == np.float64
        assert a.min() >= 0.0 and a.max() < 1.0
        np.testing.assert_array_equal(a, unit_samples(1000, 4, 7, sampler))
        assert not np.array_equal(a, unit_samples(1000, 4, 8, sampler))
    assert unit_samples(0, 3, 0).shape == (0, 3)


def test_sobol_is_one_balanced_sequence_for_any_n() -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no balance warning for n not a power of two
        five = unit_samples(5, 4, 3)
    full = unit_samples(1024, 4, 3)
    np.testing.assert_array_equal(five, full[:5])
    # a power-of-two set has one point in each of n equal slices of every axis
    for k in range(4):
        assert np.array_equal(np.sort(np.floor(full[:, k] * 1024)), np.arange(1024))


@pytest.mark.parametrize("args, field", [
    ((-1, 2, 0), "'n'"), ((True, 2, 0), "'n'"), ((4, 0, 0), "'dims'"),
    ((4, 2, -1), "'seed'"), ((4, 2, 1.5), "'seed'"), ((2 ** 30 + 1, 1, 0), "'n'"),
])
def test_unit_samples_refuses_bad_arguments(args: tuple, field: str) -> None:
    with pytest.raises(BeamslError, match=field):
        unit_samples(*args)
    with pytest.raises(BeamslError, match="'sampler'"):
        unit_samples(4, 2, 0, "halton")


# --- point and spot: power -----------------------------------------------------------

def test_point_light_power_and_intensity() -> None:
    light = PointLight([1.0, 2.0, 3.0], [2.0, 1.0, 0.5])
    np.testing.assert_allclose(light.power(), 4 * math.pi * np.array([2.0, 1.0, 0.5]),
                               rtol=1e-15)

    def intensity(phi: float, theta: float) -> float:
        d = np.array([[math.sin(theta) * math.cos(phi), math.sin(theta) * math.sin(phi),
                       math.cos(theta)]])
        return float(light.radiant_intensity(d)[0, 0]) * math.sin(theta)

    numeric = integrate.dblquad(intensity, 0.0, math.pi, 0.0, 2 * math.pi, epsabs=0,
                                epsrel=1e-12)[0]
    assert numeric == pytest.approx(light.power()[0], rel=1e-12)


def test_spot_falloff_is_mitsubas_linear_ramp_in_angle() -> None:
    light = SpotLight([0, 0, 0], TILT, 3.0, cutoff_angle=40.0, beam_width=10.0)
    e1, _ = _frame(TILT)
    for deg in [0.0, 5.0, 9.99, 10.0, 12.5, 25.0, 39.0, 39.999, 40.0, 41.0, 120.0, 180.0]:
        t = math.radians(deg)
        d = math.cos(t) * TILT + math.sin(t) * e1
        got = float(light.falloff(d[None, :])[0])
        assert got == pytest.approx(_mitsuba_falloff(t, 40.0, 10.0), abs=1e-12), deg
    d = np.array([math.cos(math.radians(25.0)) * TILT + math.sin(math.radians(25.0)) * e1])
    np.testing.assert_allclose(light.radiant_intensity(d)[0], 3.0 * 0.5, rtol=1e-12)
    assert SpotLight([0, 0, 0], TILT, 1.0).beam_width == 15.0  # Mitsuba: 3/4 of 20


@pytest.mark.parametrize("cutoff, beam", [
    (20.0, None), (20.0, 20.0), (20.0, 0.0), (60.0, 45.0), (90.0, 30.0), (150.0, 120.0),
    (180.0, 180.0), (180.0, 0.0), (179.9, 1.0), (1e-3, 5e-4), (30.0, 30.0 - 1e-9),
])
def test_spot_power_closed_form_and_quadrature(cutoff: float, beam: float | None) -> None:
    light = SpotLight([0, 0, 0], TILT, [1.0, 2.0, 0.5], cutoff, beam)
    b = cutoff * 0.75 if beam is None else beam
    p = light.power()
    np.testing.assert_allclose(p / p[0], [1.0, 2.0, 0.5], rtol=1e-15)
    numeric = 2 * math.pi * _spot_quad(cutoff, b)
    assert p[0] == pytest.approx(numeric, rel=1e-12)
    a, bw = math.radians(cutoff), math.radians(b)
    # the textbook closed form cancels when alpha - beta is tiny: compare it where it holds
    naive = 2 * math.pi * ((1 - math.cos(a)) if a == bw else
                           1 - (math.sin(a) - math.sin(bw)) / (a - bw))
    if a - bw > 1e-3 or a == bw:
        assert p[0] == pytest.approx(naive, rel=1e-12)


def test_full_sphere_spot_is_a_point_light() -> None:
    spot = SpotLight([0, 0, 0], TILT, 2.0, 180.0, 180.0)
    np.testing.assert_allclose(spot.power(), PointLight([0, 0, 0], 2.0).power(), rtol=1e-15)


# --- point and spot: photons ---------------------------------------------------------

def test_point_photons_are_uniform_on_the_sphere() -> None:
    light = PointLight([1.0, 2.0, 3.0], 1.0)
    o, d = light.emit(unit_samples(1 << 14, 4, 1))
    np.testing.assert_array_equal(o, np.broadcast_to([1.0, 2.0, 3.0], o.shape))
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), 1.0, atol=1e-14)
    for k in range(3):  # each coordinate of a uniform direction is uniform on [-1, 1]
        counts = np.histogram(d[:, k], bins=16, range=(-1, 1))[0]
        assert _chi2(counts, np.full(16, 1 / 16)) < 5.0


@pytest.mark.parametrize("cutoff, beam", [(40.0, 10.0), (20.0, None), (120.0, 60.0),
                                          (30.0, 0.0), (25.0, 25.0), (180.0, 90.0)])
@pytest.mark.parametrize("sampler", SAMPLERS)
def test_spot_photons_follow_the_intensity(cutoff: float, beam: float | None,
                                           sampler: str) -> None:
    light = SpotLight([0.5, 0, 0], TILT, 1.0, cutoff, beam)
    b = light.beam_width
    n = 1 << 16
    o, d = light.emit(unit_samples(n, 4, 11, sampler))
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), 1.0, atol=1e-14)
    theta = np.arccos(np.clip(d @ TILT, -1, 1))
    a = math.radians(cutoff)
    assert theta.max() <= a * (1 + 1e-12)  # never outside the cutoff
    # per-bin power fractions of theta, from quadrature of Mitsuba's falloff
    edges = np.linspace(0.0, a, 25)
    total = _spot_quad(cutoff, b)
    fractions = np.array([_spot_quad(cutoff, b, lo, hi) for lo, hi in zip(edges, edges[1:])])
    fractions /= total
    keep = fractions > 0
    counts = np.histogram(theta, bins=edges)[0]
    assert counts[~keep].sum() == 0
    chi2 = _chi2(counts[keep], fractions[keep])
    dof = int(keep.sum()) - 1
    assert chi2 < dof + 6 * math.sqrt(2 * dof), (sampler, chi2, dof)
    if sampler == "sobol":  # stratified: far below the independent samples' ~dof
        assert chi2 < 0.2 * dof, chi2
    # inside the beam width: the inner cone's power fraction, uniform in solid angle
    bw = math.radians(b)
    inner = theta < bw
    inner_fraction = (1 - math.cos(bw)) / total
    sigma = math.sqrt(max(inner_fraction * (1 - inner_fraction), 0.0) / n)  # binomial
    assert abs(inner.mean() - inner_fraction) <= (2e-4 if sampler == "sobol" else
                                                  5 * sigma + 1e-12)
    if inner.sum() > 1000:
        c = np.cos(theta[inner])
        counts = np.histogram(c, bins=10, range=(math.cos(bw), 1.0))[0]
        assert _chi2(counts, np.full(10, 0.1)) < 9 + 6 * math.sqrt(18)
        e1, e2 = _frame(TILT)
        phi = np.arctan2(d[inner] @ e2, d[inner] @ e1)
        counts = np.histogram(phi, bins=12, range=(-math.pi, math.pi))[0]
        assert _chi2(counts, np.full(12, 1 / 12)) < 11 + 6 * math.sqrt(22)


def test_spot_inverse_cdf_is_exact() -> None:
    """theta(u0) lands where the exact CDF of theta equals u0."""
    cutoff, beam = 50.0, 15.0
    light = SpotLight([0, 0, 0], [0, 0, 1], 1.0, cutoff, beam)
    u = np.zeros((41, 4))
    u[:, 0] = np.linspace(0.0, 1.0, 41) ** 0.5
    u[-1, 0] = 1.0 - 1e-12
    _, d = light.emit(u)
    theta = np.arccos(np.clip(d[:, 2], -1, 1))
    total = _spot_quad(cutoff, beam)
    cdf = np.array([_spot_quad(cutoff, beam, 0.0, t) for t in theta]) / total
    np.testing.assert_allclose(cdf, u[:, 0], atol=1e-12)


# --- area lights ---------------------------------------------------------------------

def _to_world() -> np.ndarray:
    """A rotation, a non-uniform scale, a shear and a translation."""
    c, s = math.cos(0.7), math.sin(0.7)
    rot = np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]]) @ np.array(
        [[1, 0, 0], [0, math.cos(-0.4), -math.sin(-0.4)], [0, math.sin(-0.4), math.cos(-0.4)]])
    lin = rot @ np.diag([1.5, 0.4, 2.0]) @ np.array([[1, 0.3, 0], [0, 1, 0], [0, 0, 1]])
    m = np.eye(4)
    m[:3, :3], m[:3, 3] = lin, [0.5, 2.0, -1.0]
    return m


def _polygon_area(points: np.ndarray) -> float:
    """Area of a planar polygon in 3D (vector shoelace)."""
    return 0.5 * float(np.linalg.norm(np.cross(points, np.roll(points, -1, axis=0)).sum(0)))


def test_area_light_areas_are_exact() -> None:
    m = _to_world()
    corners = np.array([[-1, -1, 0, 1], [1, -1, 0, 1], [1, 1, 0, 1], [-1, 1, 0, 1.0]]) @ m.T
    rect = RectLight(m, 2.0)
    assert rect.area == pytest.approx(_polygon_area(corners[:, :3]), rel=1e-14)
    k = 200_000
    t = np.linspace(0, 2 * math.pi, k, endpoint=False)
    ring = np.stack([np.cos(t), np.sin(t), np.zeros(k), np.ones(k)], 1) @ m.T
    disk = DiskLight(m, 2.0)
    # the inscribed polygon's area falls short by (2 pi / k)^2 / 6, relative
    polygon = _polygon_area(ring[:, :3]) / (1 - (2 * math.pi / k) ** 2 / 6)
    assert disk.area == pytest.approx(polygon, rel=1e-11)
    assert RectLight.look_at([0, 0, 0], [0, 0, 1], [0, 1, 0], 3.0, 0.5).area == \
        pytest.approx(1.5, rel=1e-15)
    assert DiskLight.look_at([1, 2, 3], [3, 2, 1], [0, 1, 0], 0.7).area == \
        pytest.approx(math.pi * 0.49, rel=1e-15)


def test_area_light_power_is_pi_l_a() -> None:
    # int over the hemisphere of cos(theta) d omega, numerically
    cosine = 2 * math.pi * integrate.quad(lambda t: math.cos(t) * math.sin(t), 0, math.pi / 2,
                                          **QUAD)[0]
    assert cosine == pytest.approx(math.pi, rel=1e-14)
    for light in (RectLight(_to_world(), [1.0, 0.5, 2.0]), DiskLight(_to_world(), 3.0)):
        np.testing.assert_allclose(light.power(), cosine * light.area * light.radiance,
                                   rtol=1e-13)


def test_look_at_matches_mitsuba() -> None:
    rect = RectLight.look_at([1, 2, 3], [1, 2, 10], [0, 1, 0], 4.0, 2.0)
    # Mitsuba: left = normalize(cross(up, dir)), new_up = cross(dir, left), columns
    # (left, new_up, dir, origin), then scale(width / 2, height / 2, 1)
    np.testing.assert_allclose(rect.to_world, [[2, 0, 0, 1], [0, 1, 0, 2], [0, 0, 1, 3],
                                               [0, 0, 0, 1]], atol=1e-15)
    np.testing.assert_allclose(rect.normal, [0, 0, 1], atol=1e-15)
    disk = DiskLight.look_at([0, 0, 0], -TILT, [0, 0, 1], 0.5)
    np.testing.assert_allclose(disk.normal, -TILT, atol=1e-15)


@pytest.mark.parametrize("kind", ["rect", "disk", "rect-mirrored"])
def test_area_photons_lie_on_the_shape_and_are_cosine_weighted(kind: str) -> None:
    m = _to_world()
    if kind == "rect-mirrored":
        m = m @ np.diag([-1.0, 1.0, 1.0, 1.0])
    light = DiskLight(m, 1.0) if kind == "disk" else RectLight(m, 1.0)
    n = 1 << 15
    o, d = light.emit(unit_samples(n, 4, 5))
    local = (o - m[:3, 3]) @ np.linalg.inv(m[:3, :3]).T
    assert np.abs(local[:, 2]).max() < 1e-12
    if kind == "disk":
        r2 = (local[:, :2] ** 2).sum(1)
        assert r2.max() <= 1 + 1e-12
        counts = np.histogram(r2, bins=16, range=(0, 1))[0]  # uniform area: r^2 uniform
        assert _chi2(counts, np.full(16, 1 / 16)) < 2.0
    else:
        assert np.abs(local[:, :2]).max() <= 1 + 1e-12
        for k in range(2):
            counts = np.histogram(local[:, k], bins=16, range=(-1, 1))[0]
            assert _chi2(counts, np.full(16, 1 / 16)) < 2.0
    # front side: M^-T e_z; for the mirror that is -cross(M e_x, M e_y)
    want = np.linalg.inv(m[:3, :3]).T @ [0, 0, 1]
    np.testing.assert_allclose(light.normal, want / np.linalg.norm(want), atol=1e-14)
    cos_t = d @ light.normal
    assert cos_t.min() >= 0.0
    assert cos_t.mean() == pytest.approx(2 / 3, abs=1e-4)  # E[cos] under cos-weighting
    counts = np.histogram(cos_t ** 2, bins=16, range=(0, 1))[0]  # cos^2 is uniform
    assert _chi2(counts, np.full(16, 1 / 16)) < 2.0


# --- directional ---------------------------------------------------------------------

def test_directional_silhouette_area_is_exact() -> None:
    lo, hi = np.array(BOX[0]), np.array(BOX[1])
    ext = hi - lo
    assert DirectionalLight([0, 0, -3], 1.0).projected_area(BOX) == pytest.approx(
        ext[0] * ext[1], rel=1e-15)
    assert DirectionalLight([1, 0, 0], 1.0).projected_area(BOX) == pytest.approx(
        ext[1] * ext[2], rel=1e-15)
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1])
                        for z in (lo[2], hi[2])])
    rng = np.random.default_rng(0)
    for d in [TILT, np.array([1.0, 1.0, 1.0]), np.array([0.0, 1.0, -2.0]),
              *rng.normal(size=(5, 3))]:
        d = d / np.linalg.norm(d)
        e1, e2 = _frame(d)
        hull = ConvexHull(np.stack([corners @ e1, corners @ e2], 1))  # 2D: volume is area
        light = DirectionalLight(d, [2.0, 1.0, 3.0])
        assert light.projected_area(BOX) == pytest.approx(hull.volume, rel=1e-13)
        np.testing.assert_allclose(light.power(BOX), [2.0, 1.0, 3.0] * np.array(hull.volume),
                                   rtol=1e-13)


@pytest.mark.parametrize("direction", [TILT, [0.0, 0.0, -1.0], [1.0, 2.0, 0.0]])
def test_directional_photons_are_uniform_in_projected_area(direction) -> None:
    light = DirectionalLight(direction, 1.0)
    d = light.direction
    lo, hi = np.array(BOX[0]), np.array(BOX[1])
    n = 1 << 16
    o, dirs = light.emit(unit_samples(n, 4, 2), BOX)
    np.testing.assert_array_equal(dirs, np.broadcast_to(d, dirs.shape))
    # on the entry faces: on the box's surface, and stepping along d goes inside
    on_lo, on_hi = np.isclose(o, lo, rtol=0, atol=1e-12), np.isclose(o, hi, rtol=0, atol=1e-12)
    assert np.all((on_lo | on_hi).any(axis=1))
    assert np.all((o >= lo - 1e-12) & (o <= hi + 1e-12))
    assert not np.any(on_lo & (d <= 0)) and not np.any(on_hi & (d >= 0))
    # uniform in projected area: a ball inside the box casts a disk-shaped shadow of area
    # pi r^2, so that fraction of the photons hits it
    area = light.projected_area(BOX)
    for centre, r in [([0.5, 0.5, 2.0], 0.5), ([-0.4, 1.0, 0.7], 0.3), ([1.4, 0.0, 3.2], 0.4)]:
        rel = np.asarray(centre) - o
        along = rel @ d
        miss2 = (rel ** 2).sum(1) - along ** 2
        hits = float(np.mean(miss2 < r * r))
        assert hits == pytest.approx(math.pi * r * r / area, rel=0.01, abs=1e-4), centre


def test_directional_needs_bounds() -> None:
    light = DirectionalLight([0, 0, -1], 1.0)
    with pytest.raises(BeamslError, match="'bounds'"):
        light.power()
    with pytest.raises(BeamslError, match="'bounds'"):
        light.emit(unit_samples(4, 4, 0))
    with pytest.raises(BeamslError, match=r"'bounds' min\[2\]"):
        light.power(([0, 0, 1], [1, 1, 1]))


# --- many lights ---------------------------------------------------------------------

def _lights() -> list:
    return [SpotLight([0.5, 0.5, 3.9], [0, 0, -1], [40.0, 30.0, 20.0], 30.0, 20.0),
            PointLight([0.0, 0.0, 2.0], [1.0, 1.0, 1.0], group="fill"),
            RectLight.look_at([0.5, 1.4, 2.0], [0.5, 0.0, 2.0], [0, 0, 1], 0.5, 0.5, 8.0),
            DirectionalLight([0.2, 0.1, -1.0], [0.5, 0.6, 0.7]),
            DiskLight.look_at([1.9, 0.5, 2.0], [0.0, 0.5, 2.0], [0, 0, 1], 0.2, 0.0)]


@pytest.mark.parametrize("sampler", SAMPLERS)
def test_photon_power_sums_to_the_lights_power(sampler: str) -> None:
    lights = _lights()
    count = 100_003
    photons = emit_photons(lights, count, seed=4, sampler=sampler, bounds=BOX)
    assert isinstance(photons, Photons) and len(photons) == count
    powers = np.array([light.power(BOX) for light in lights])
    np.testing.assert_allclose(photons.power.sum(0), powers.sum(0), rtol=1e-12)
    means = powers.mean(1)
    for i in range(len(lights)):
        mine = photons.light == i
        np.testing.assert_allclose(photons.power[mine].sum(0), powers[i], rtol=1e-12)
        quota = count * means[i] / means.sum()
        assert abs(int(mine.sum()) - quota) < 1.0  # largest remainders
    assert not np.any(photons.light == 4)  # a light of radiance 0 gets no photon
    np.testing.assert_allclose(np.linalg.norm(photons.direction, axis=1), 1.0, atol=1e-14)
    assert lights[1].group == "fill"


def test_photons_are_deterministic_per_seed() -> None:
    a = emit_photons(_lights(), 5000, seed=9, bounds=BOX)
    b = emit_photons(_lights(), 5000, seed=9, bounds=BOX)
    c = emit_photons(_lights(), 5000, seed=10, bounds=BOX)
    for name in ("origin", "direction", "power", "light"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    assert not np.array_equal(a.direction, c.direction)
    np.testing.assert_array_equal(a.light, c.light)  # the split depends on power only


def test_a_faint_light_still_gets_a_photon() -> None:
    lights = [PointLight([0, 0, 0], 1.0), PointLight([1, 0, 0], 1e-9)]
    photons = emit_photons(lights, 10)
    assert np.bincount(photons.light).tolist() == [9, 1]
    np.testing.assert_allclose(photons.power[photons.light == 1].sum(0),
                               lights[1].power(), rtol=1e-15)
    with pytest.raises(BeamslError, match="'count'"):
        emit_photons(lights, 1)


def test_split_count() -> None:
    assert split_count([1, 1, 1], 10).tolist() in ([4, 3, 3], [3, 4, 3], [3, 3, 4])
    assert split_count([1e6, 1, 1, 0], 5).tolist() == [3, 1, 1, 0]
    assert split_count([3, 1], 4).tolist() == [3, 1]
    n = split_count([0.2, 0.3, 0.5], 1_000_001)
    assert n.sum() == 1_000_001 and np.all(np.abs(n - 1_000_001 * np.array([.2, .3, .5])) < 1)


@pytest.mark.parametrize("kwargs, field", [
    (dict(count=0), "'count'"), (dict(count=2 ** 31), "'count'"), (dict(count=2.0), "'count'"),
    (dict(seed=-1), "'seed'"), (dict(sampler="halton"), "'sampler'"),
    (dict(bounds=([0, 0, 0], [1, 1, np.nan])), "'bounds max"),
])
def test_emit_photons_refuses_bad_arguments(kwargs: dict, field: str) -> None:
    args = dict(count=10, bounds=BOX) | kwargs
    with pytest.raises(BeamslError, match=field):
        emit_photons(_lights(), **args)


def test_emit_photons_refuses_no_power_and_no_lights() -> None:
    with pytest.raises(BeamslError, match="no power"):
        emit_photons([PointLight([0, 0, 0], 0.0)], 10)
    with pytest.raises(BeamslError, match="'lights'"):
        emit_photons([], 10)
    with pytest.raises(BeamslError, match=r"'lights\[1\]'"):
        emit_photons([PointLight([0, 0, 0], 1.0), "spot"], 10)
    with pytest.raises(BeamslError, match="'bounds'"):
        emit_photons([DirectionalLight([0, 0, 1], 1.0)], 10)


# --- Sobol' against independent samples ----------------------------------------------

def _spot_smooth_exact(light: SpotLight, a: np.ndarray) -> float:
    """E[exp(a . d)] over the spot's photons: the azimuthal integral is 2 pi I0."""
    alpha, beta = math.radians(light.cutoff_angle), math.radians(light.beam_width)
    along = float(a @ light.direction)
    across = float(np.linalg.norm(a - along * light.direction))

    def g(t: float) -> float:
        return math.exp(along * math.cos(t)) * special.i0(across * math.sin(t)) * math.sin(t)

    num = integrate.quad(g, 0, beta, **QUAD)[0] + integrate.quad(
        lambda t: (alpha - t) / (alpha - beta) * g(t), beta, alpha, **QUAD)[0]
    return num / _spot_quad(light.cutoff_angle, light.beam_width)


def rms_errors(n: int, seeds: range) -> dict[str, dict[str, float]]:
    """RMS error over ``seeds`` of two smooth estimates from n photons of one light, per
    sampler: E[exp(a . d)] for a spot (2 dims used), and E[exp(x / 2) cos] for a rect
    light (all 4 dims: position and direction)."""
    spot = SpotLight([0, 0, 0], TILT, 1.0, 40.0, 15.0)
    a = 1.5 * TILT + 2.0 * _frame(TILT)[0]
    exact_spot = _spot_smooth_exact(spot, a)
    rect = RectLight(np.eye(4), 1.0)
    exact_rect = math.sinh(0.5) / 0.5 * (2 / 3)
    out: dict[str, dict[str, float]] = {}
    for sampler in SAMPLERS:
        e_spot, e_rect = [], []
        for seed in seeds:
            u = unit_samples(n, 4, seed, sampler)
            _, d = spot.emit(u)
            e_spot.append(np.exp(d @ a).mean() - exact_spot)
            o, d = rect.emit(u)
            e_rect.append((np.exp(o[:, 0] / 2) * d[:, 2]).mean() - exact_rect)
        out[sampler] = {"spot": math.sqrt(np.mean(np.square(e_spot)) / exact_spot ** 2),
                        "rect": math.sqrt(np.mean(np.square(e_rect)) / exact_rect ** 2)}
    return out


def test_sobol_beats_independent_samples() -> None:
    errors = rms_errors(4096, range(8))
    print(f"relative RMS error, 4096 photons, 8 seeds: {errors}")
    for what in ("spot", "rect"):
        assert errors["sobol"][what] < errors["random"][what] / 4, (what, errors)


# --- refusals ------------------------------------------------------------------------

@pytest.mark.parametrize("make, field", [
    (lambda: PointLight([0, math.nan, 0], 1.0), r"'position\[1\]'"),
    (lambda: PointLight([0, 0], 1.0), "'position'"),
    (lambda: PointLight([0, 0, 0], -1.0), "'intensity'"),
    (lambda: PointLight([0, 0, 0], [1, math.inf, 1]), r"'intensity\[1\]'"),
    (lambda: PointLight([0, 0, 0], "bright"), "'intensity'"),
    (lambda: PointLight([0, 0, 0], 1.0, group=3), "'group'"),
    (lambda: SpotLight([0, 0, 0], [0, 0, 0], 1.0), "'direction'"),
    (lambda: SpotLight([0, 0, 0], [0, 0, 1], [1, -1, 1]), "'intensity'"),
    (lambda: SpotLight([0, 0, 0], [0, 0, 1], 1.0, 0.0), "'cutoff_angle'"),
    (lambda: SpotLight([0, 0, 0], [0, 0, 1], 1.0, -5.0), "'cutoff_angle'"),
    (lambda: SpotLight([0, 0, 0], [0, 0, 1], 1.0, 180.5), "'cutoff_angle'"),
    (lambda: SpotLight([0, 0, 0], [0, 0, 1], 1.0, math.nan), "'cutoff_angle'"),
    (lambda: SpotLight([0, 0, 0], [0, 0, 1], 1.0, True), "'cutoff_angle'"),
    (lambda: SpotLight([0, 0, 0], [0, 0, 1], 1.0, 20.0, 25.0), "'beam_width'"),
    (lambda: SpotLight([0, 0, 0], [0, 0, 1], 1.0, 20.0, -1.0), "'beam_width'"),
    (lambda: DirectionalLight([0, 0, 0], 1.0), "'direction'"),
    (lambda: DirectionalLight([0, 0, 1], -2.0), "'irradiance'"),
    (lambda: RectLight(np.diag([1.0, 0.0, 1.0, 1.0]), 1.0), "'to_world' is singular"),
    (lambda: DiskLight(np.diag([1.0, 1.0, 1e-20, 1.0]), 1.0), "'to_world' is singular"),
    (lambda: RectLight(np.eye(3), 1.0), "'to_world'"),
    (lambda: RectLight(np.eye(4) + np.eye(4, k=-3), 1.0), "'to_world' must be affine"),
    (lambda: RectLight(np.full((4, 4), np.nan), 1.0), r"'to_world\[0\]\[0\]'"),
    (lambda: RectLight(np.eye(4), [1.0, -1.0, 0.0]), "'radiance'"),
    (lambda: RectLight.look_at([0, 0, 0], [0, 0, 1], [0, 0, 2], 1.0, 1.0), "'up'"),
    (lambda: RectLight.look_at([0, 0, 0], [0, 0, 0], [0, 1, 0], 1.0, 1.0), "'target'"),
    (lambda: RectLight.look_at([0, 0, 0], [0, 0, 1], [0, 1, 0], 0.0, 1.0), "'width'"),
    (lambda: DiskLight.look_at([0, 0, 0], [0, 0, 1], [0, 1, 0], -1.0), "'radius'"),
])
def test_bad_lights_are_refused_naming_the_field(make, field: str) -> None:
    with pytest.raises(BeamslError, match=field):
        make()


def test_bad_samples_are_refused() -> None:
    light = PointLight([0, 0, 0], 1.0)
    with pytest.raises(BeamslError, match="'u'"):
        light.emit(np.zeros((4, 3)))
    with pytest.raises(BeamslError, match=r"'u\[1, 2\]'"):
        light.emit(np.array([[0.0] * 4, [0, 0, 1.5, 0]]))
    with pytest.raises(BeamslError, match=r"'u\[0, 0\]'"):
        light.emit(np.array([[math.nan, 0, 0, 0]]))


def test_overflowing_power_is_refused() -> None:
    with pytest.raises(BeamslError, match="overflows"):
        PointLight([0, 0, 0], 1e308).power()
