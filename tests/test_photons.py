"""Multiple scattering by photon tracing: exact phase sampling, energy per depth against
closed forms, free flight and its RGB weights, the long-beam estimator's energy balance,
bounds and occluders, max_depth, determinism, refusals, and an end-to-end render."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from scipy import integrate, optimize, stats

import beamsl
from beamsl.base.diagnostics import BeamslError
from beamsl.generation.lights import Photons, PointLight, SpotLight, emit_photons
from beamsl.generation.occluders import Occluders
from beamsl.generation.photons import phase_cos_theta, sample_phase, trace_photons
from beamsl.renderer.medium import Medium

ROOT = Path(__file__).resolve().parent.parent

# stdlib/phase.bsl's densities over the sphere, as functions of cos(theta)
DENSITY = {
    "isotropic": lambda c, g: 1.0 / (4.0 * math.pi),
    "hg": lambda c, g: (1 - g * g) / (4 * math.pi * (1 + g * g - 2 * g * c) ** 1.5),
    "schlick": lambda c, g: (1 - g * g) / (4 * math.pi * (1 - g * c) ** 2),
    "rayleigh": lambda c, g: 3.0 / (16.0 * math.pi) * (1 + c * c),
}


def mean_cosine(phase: str, g: float) -> float:
    """Closed forms of E[cos theta]."""
    if phase == "hg":
        return g
    if phase == "schlick" and g != 0.0:
        return 1.0 / g - (1 - g * g) / (2 * g * g) * math.log((1 + g) / (1 - g))
    return 0.0


def photons(n: int, position=(0.0, 0.0, 0.0), intensity=1.0, seed: int = 0) -> Photons:
    """A point light's photons, each its own 'light' so that beams can be summed per photon."""
    p = emit_photons([PointLight(list(position), intensity)], n, seed=seed)
    return Photons(p.origin, p.direction, p.power, np.arange(n))


def per_photon(beams: beamsl.Beams, n: int, values: np.ndarray, mask=None
               ) -> tuple[np.ndarray, np.ndarray]:
    """Sum over beams of ``values`` (N, 3) and its standard error, from the per-photon sums
    (photons are independent)."""
    mask = np.ones(len(values), bool) if mask is None else mask
    x = np.zeros((n, 3))
    np.add.at(x, beams.attributes["light"][mask].astype(np.int64), values[mask])
    return x.sum(axis=0), math.sqrt(n) * x.std(axis=0)


def check_close(got: np.ndarray, want: np.ndarray, se: np.ndarray, label: str) -> None:
    tol = 4.0 * se + 1e-9 * np.abs(want)
    assert np.all(np.abs(got - want) <= tol), f"{label}: {got} vs {want} (se {se})"


# ------------------------------------------------------------------ phase sampling

PHASES = [("isotropic", 0.0), ("hg", -0.7), ("hg", 0.0), ("hg", 0.3), ("hg", 0.9),
          ("schlick", -0.5), ("schlick", 0.6), ("schlick", 0.95), ("rayleigh", 0.0)]


@pytest.mark.parametrize("phase,g", PHASES)
def test_phase_sampling_follows_the_renderers_density(phase: str, g: float) -> None:
    f = lambda c: 2.0 * math.pi * DENSITY[phase](c, g)  # noqa: E731  density of cos theta
    cdf = lambda c: integrate.quad(f, -1.0, c, epsabs=1e-13, epsrel=1e-12)[0]  # noqa: E731
    assert cdf(1.0) == pytest.approx(1.0, abs=1e-9)  # normalised over the sphere
    # 40 bins of equal probability under the exact density, found independently of the
    # sampler's inverse
    bins = 40
    edges = [-1.0] + [optimize.brentq(lambda c: cdf(c) - i / bins, -1.0, 1.0, xtol=1e-14)
                      for i in range(1, bins)] + [1.0]
    n = 200_000
    rng = np.random.default_rng(7)
    incoming = rng.normal(size=(n, 3))
    incoming /= np.linalg.norm(incoming, axis=1, keepdims=True)
    out = sample_phase(phase, g, incoming, rng.random((n, 2)))
    np.testing.assert_allclose(np.linalg.norm(out, axis=1), 1.0, atol=1e-12)
    cos = np.einsum("ij,ij->i", out, incoming)
    counts = np.histogram(cos, bins=edges)[0]
    chi2 = float(((counts - n / bins) ** 2 / (n / bins)).sum())
    p_value = stats.chi2.sf(chi2, bins - 1)
    assert p_value > 1e-4, (chi2, p_value)
    se = cos.std() / math.sqrt(n)
    assert abs(cos.mean() - mean_cosine(phase, g)) < 4 * se, (cos.mean(), mean_cosine(phase, g))
    # the azimuth is uniform: the part across the incoming direction averages out
    across = out - cos[:, None] * incoming
    assert np.linalg.norm(across.mean(axis=0)) < 4 * math.sqrt(2.0 / (3 * n))


def test_phase_inverse_cdf_is_exact_and_monotone() -> None:
    xi = np.linspace(0.0, 1.0, 10001)
    for phase, g in PHASES + [("hg", 1e-9), ("hg", -0.999), ("schlick", 1e-12)]:
        mu = phase_cos_theta(phase, g, xi)
        assert mu[0] == pytest.approx(-1.0, abs=1e-12) and mu[-1] == pytest.approx(1.0, abs=1e-12)
        assert np.all(np.diff(mu) >= 0.0)
        # the CDF at the sampled cosine is xi itself
        f = lambda c: 2.0 * math.pi * DENSITY[phase](c, g)  # noqa: E731
        for x, m in zip(xi[1:-1:1000], mu[1:-1:1000]):
            assert integrate.quad(f, -1.0, m, epsabs=1e-13)[0] == pytest.approx(x, abs=1e-9)


def test_sample_phase_frame_handles_every_direction() -> None:
    # directions along the axes (the frame's special cases) and the phase's cosine kept
    incoming = np.array([[0, 0, 1], [0, 0, -1], [1, 0, 0], [0, -1, 0], [1e-200, 0, -1]], float)
    u = np.array([[0.3, 0.1], [0.8, 0.6], [0.5, 0.25], [0.01, 0.99], [0.7, 0.4]])
    out = sample_phase("hg", 0.5, incoming * 3.0, u)
    np.testing.assert_allclose(np.linalg.norm(out, axis=1), 1.0, atol=1e-12)
    unit = incoming / np.linalg.norm(incoming, axis=1, keepdims=True)
    np.testing.assert_allclose(np.einsum("ij,ij->i", out, unit),
                               phase_cos_theta("hg", 0.5, u[:, 0]), atol=1e-12)


# ------------------------------------------------------------------ energy per depth

def test_white_box_keeps_the_emitted_power_at_every_depth() -> None:
    # a non-absorbing medium filling a closed white box: every event keeps the power, so
    # the beams of each depth carry the emitted power (in expectation, once RR plays)
    n = 10_000
    lo, hi = np.array([-1.0, -1.0, -1.0]), np.array([2.0, 1.5, 1.0])
    occ = Occluders()
    occ.add_box(lo, hi, albedo=1.0)
    ph = photons(n, (0.2, 0.1, 0.3), 2.0, seed=1)
    emitted = ph.power.sum(axis=0)
    b = trace_photons(ph, Medium(sigma_s=0.7, sigma_a=0.0), bounds=(lo, hi), occluders=occ,
                      rr_depth=1, seed=3)
    depth = b.attributes["depth"]
    print("\nwhite box, rr_depth=1: depth, sum of beam power / emitted, std error")
    for k in range(6):
        got, se = per_photon(b, n, b.power, depth == k)
        print(f"  {k}  {got[0] / emitted[0]:.5f}  {se[0] / emitted[0]:.5f}")
        check_close(got, emitted, se, f"depth {k}")
    assert depth.max() > 30  # RR at 0.95 lets long paths through


def test_grey_walls_without_medium_give_albedo_to_the_k() -> None:
    n, a = 10_000, 0.6
    lo, hi = np.array([-1.0, -1.0, -1.0]), np.array([1.0, 1.0, 1.0])
    occ = Occluders()
    occ.add_box(lo, hi, albedo=a)
    ph = photons(n, (0.3, -0.2, 0.1), 1.0, seed=2)
    emitted = ph.power.sum(axis=0)
    for rr in (20, 2):  # without RR: exact; with RR from depth 2: within the noise
        b = trace_photons(ph, Medium(sigma_s=0.0, sigma_a=0.0), bounds=(lo, hi),
                          occluders=occ, rr_depth=rr, seed=4)
        for k in range(6):
            got, se = per_photon(b, n, b.power, b.attributes["depth"] == k)
            check_close(got, a ** k * emitted, se, f"rr_depth {rr}, depth {k}")


def test_infinite_coloured_medium_gives_albedo_to_the_k_per_channel() -> None:
    # (sigma_s/sigma_t)^k P per channel, exactly in expectation; the red channel's sigma_t
    # is below half the mean, where a single mean-sigma free flight has infinite variance
    n = 20_000
    med = Medium(sigma_s=[0.05, 0.6, 1.5], sigma_a=[0.03, 0.3, 0.2])
    ph = photons(n, intensity=[1.0, 2.0, 0.5], seed=3)
    emitted = ph.power.sum(axis=0)
    b = trace_photons(ph, med, rr_depth=3, seed=5)
    albedo = med.sigma_s / med.sigma_t
    print("\ninfinite medium, albedo", albedo.round(4), ": depth, per-channel ratio to "
          "(sigma_s/sigma_t)^k P, relative std error")
    for k in range(6):
        got, se = per_photon(b, n, b.power, b.attributes["depth"] == k)
        want = albedo ** k * emitted
        print(f"  {k}  {np.round(got / want, 4)}  {np.round(se / want, 4)}")
        check_close(got, albedo ** k * emitted, se, f"depth {k}")


def test_long_beams_balance_absorption_against_emission() -> None:
    # the renderer's estimator integrates power * exp(-sigma_t v) along each beam; the
    # power absorbed, sigma_a times that integral over all beams, must be what was emitted
    # (in an infinite medium everything is absorbed at last).  Beams ending at their
    # collisions would fall short by the transmittance counted twice.
    n = 20_000
    for med in (Medium(sigma_s=0.8, sigma_a=0.2), Medium(sigma_s=[0.05, 0.6, 1.5],
                                                         sigma_a=[0.03, 0.3, 0.2])):
        ph = photons(n, seed=4)
        emitted = ph.power.sum(axis=0)
        b = trace_photons(ph, med, rr_depth=2, seed=6)
        st = med.sigma_t
        absorbed = b.power * med.sigma_a * (1 - np.exp(-st * b.length[:, None])) / st
        got, se = per_photon(b, n, absorbed)
        print(f"\nabsorbed / emitted, sigma_t {st}: {got / emitted} (se {se / emitted})")
        check_close(got, emitted, se, "absorption balance")


def test_closed_room_balances_medium_and_wall_absorption() -> None:
    # coloured medium and walls: what the medium absorbs along the beams plus what the
    # walls absorb where the beams end is the emitted power
    n = 10_000
    lo, hi = np.array([-1.5, -1.0, -1.0]), np.array([1.5, 1.0, 2.0])
    albedo = np.array([0.9, 0.6, 0.3])
    occ = Occluders()
    occ.add_box(lo, hi, albedo=albedo)
    med = Medium(sigma_s=[0.5, 0.3, 0.8], sigma_a=[0.1, 0.4, 0.05], phase="hg", g=0.5)
    ph = photons(n, (0.4, 0.2, -0.3), 1.0, seed=5)
    emitted = ph.power.sum(axis=0)
    b = trace_photons(ph, med, bounds=(lo, hi), occluders=occ, rr_depth=3, seed=7)
    st = med.sigma_t
    tr = np.exp(-st * b.length[:, None])
    absorbed = b.power * (med.sigma_a * (1 - tr) / st + (1 - albedo) * tr)
    got, se = per_photon(b, n, absorbed)
    print(f"\nroom: absorbed / emitted {got / emitted} (se {se / emitted})")
    check_close(got, emitted, se, "room balance")


# ------------------------------------------------------------------ free flight

def test_free_flights_are_exponential_with_the_extinction_rate() -> None:
    n, sigma_t = 20_000, 0.8
    med = Medium(sigma_s=0.6, sigma_a=0.2)
    b = trace_photons(photons(n, seed=6), med, max_depth=3, seed=8)
    depth = b.attributes["depth"]
    assert set(np.unique(depth)) == {0.0, 1.0}
    first = np.linalg.norm(b.start[depth == 1], axis=1)  # the light is at the origin
    assert len(first) == n  # an infinite medium: every photon collides
    assert stats.kstest(first, stats.expon(scale=1 / sigma_t).cdf).pvalue > 1e-3
    assert abs(first.mean() - 1 / sigma_t) < 4 / sigma_t / math.sqrt(n)
    # a beam runs on past its collision to where exp(-sigma_t v) is 1e-9
    np.testing.assert_allclose(b.length, -math.log(1e-9) / sigma_t, rtol=1e-12)
    np.testing.assert_allclose(b.power[depth == 1].sum(axis=0), 0.75 * 4 * math.pi, rtol=1e-12)


def test_no_medium_photons_fly_to_the_walls() -> None:
    occ = Occluders()
    occ.add_sphere([0.0, 0.0, 0.0], 2.0, albedo=0.5)
    b = trace_photons(photons(500, seed=7), Medium(sigma_s=0.0, sigma_a=0.0), occluders=occ,
                      max_depth=4, seed=1)
    depth = b.attributes["depth"]
    np.testing.assert_allclose(b.length[depth == 0], 2.0, rtol=1e-12)
    ends = b.start + b.length[:, None] * b.direction
    np.testing.assert_allclose(np.linalg.norm(ends, axis=1), 2.0, rtol=1e-12)
    assert np.bincount(depth.astype(int)).tolist() == [500, 500, 500]


# ------------------------------------------------------------------ bounds and occluders

def test_beams_stay_in_the_medium_box_and_end_on_occluders() -> None:
    # a room of grey walls; the medium box inside it holds a sphere; the light is in the
    # room but outside the medium, so light beams start where they enter the box, and
    # photons that leave the box bounce off the walls and come back
    room = Occluders()
    room.add_box([-3, -3, -3], [3, 3, 3], albedo=0.8)
    centre, radius = np.array([0.5, 0.0, 0.2]), 0.5
    room.add_sphere(centre, radius, albedo=0.7)
    lo, hi = np.array([-1.5, -1.5, -1.5]), np.array([1.5, 1.5, 1.2])
    ph = photons(4000, (-2.5, 0.3, 0.0), 1.0, seed=8)
    b = trace_photons(ph, Medium(sigma_s=0.3, sigma_a=0.05), bounds=(lo, hi), occluders=room,
                      seed=2)
    ends = b.start + b.length[:, None] * b.direction
    tol = 1e-12 * 4
    for pts in (b.start, ends):
        assert np.all((pts >= lo - tol) & (pts <= hi + tol))
    on_box = np.minimum(np.abs(ends - lo), np.abs(ends - hi)).min(axis=1) <= tol
    on_sphere = np.abs(np.linalg.norm(ends - centre, axis=1) - radius) <= 1e-12
    assert np.all(on_box | on_sphere)  # every beam ends on a wall of its medium or a surface
    assert on_sphere.sum() > 100
    depth = b.attributes["depth"]
    starts_on_box = np.minimum(np.abs(b.start - lo), np.abs(b.start - hi)).min(axis=1) <= tol
    assert np.all(starts_on_box[depth == 0])  # the light is outside the medium
    assert (starts_on_box & (depth > 0)).sum() > 100  # back in after a bounce off the room
    # a surface bounce starts the next beam just off the sphere, outside it
    off = np.linalg.norm(b.start - centre, axis=1) - radius
    assert off.min() > 0.0 and np.sort(off)[:10].max() < 1e-5


def test_radius_per_photon_and_the_light_index() -> None:
    lights = [PointLight([0, 0, 0], 1.0), PointLight([0.5, 0, 0], 3.0)]
    ph = emit_photons(lights, 400, seed=1)
    r = np.linspace(0.01, 0.2, len(ph))
    b = trace_photons(ph, Medium(sigma_s=0.5, sigma_a=0.1), radius=r, max_depth=4, seed=3)
    depth, light = b.attributes["depth"], b.attributes["light"]
    np.testing.assert_array_equal(b.radius[depth == 0], r)
    np.testing.assert_array_equal(light[depth == 0], ph.light)
    for i, lt in enumerate(lights):
        np.testing.assert_allclose(b.power[(depth == 0) & (light == i)].sum(axis=0),
                                   lt.power(), rtol=1e-12)
    np.testing.assert_array_equal(b.beam_id, np.arange(len(b)))


# ------------------------------------------------------------------ depth, seeds, limits

def _small(**kw) -> beamsl.Beams:
    occ = Occluders()
    occ.add_box([-1, -1, -1], [1, 1, 1], albedo=0.7)
    return trace_photons(photons(1000, (0.1, 0.2, 0.3), seed=9),
                         Medium(sigma_s=0.9, sigma_a=0.1, phase="schlick", g=0.4),
                         bounds=([-1, -1, -1], [1, 1, 1]), occluders=occ, **kw)


def test_same_seed_same_beams() -> None:
    a, b, c = _small(seed=4), _small(seed=4), _small(seed=5)
    for key in ("start", "direction", "length", "radius", "power", "beam_id"):
        np.testing.assert_array_equal(getattr(a, key), getattr(b, key))
    np.testing.assert_array_equal(a.attributes["depth"], b.attributes["depth"])
    assert len(a) != len(c) or not np.array_equal(a.start, c.start)


def test_max_depth_maps_to_rendered_path_length() -> None:
    full = _small(seed=1)
    single = _small(seed=1, max_depth=2)
    assert np.all(single.attributes["depth"] == 0)
    d0 = full.attributes["depth"] == 0
    np.testing.assert_array_equal(single.start, full.start[d0])
    np.testing.assert_array_equal(single.power, full.power[d0])
    three = _small(seed=1, max_depth=3)
    np.testing.assert_array_equal(np.unique(three.attributes["depth"]), [0.0, 1.0])
    np.testing.assert_array_equal(three.power, full.power[full.attributes["depth"] <= 1])
    for md in (0, 1):
        none = _small(max_depth=md)
        assert len(none) == 0 and none.attribute_names() == ["depth", "light"]


def test_max_beams_is_refused_with_the_count_needed() -> None:
    needed = len(_small(seed=2))
    assert len(_small(seed=2, max_beams=needed)) == needed
    with pytest.raises(BeamslError, match=f"makes {needed} beams, over 'max_beams' {needed - 1}"):
        _small(seed=2, max_beams=needed - 1)
    with pytest.raises(BeamslError, match="makes at least 1000 beams, over 'max_beams' 1"):
        _small(seed=2, max_beams=1)


@pytest.mark.parametrize("kw,message", [
    (dict(medium="fog"), "'medium' must be a Medium"),
    (dict(bounds=([0, 0, 0], [1, -1, 1])), r"'bounds' min\[1\]"),
    (dict(bounds=[1, 2, 3]), "'bounds' must be"),
    (dict(occluders=object()), "'occluders' must be an Occluders"),
    (dict(max_depth=-2), "'max_depth' must be an integer >= -1"),
    (dict(max_depth=2.0), "'max_depth' must be an integer"),
    (dict(rr_depth=0), "'rr_depth' must be an integer >= 1"),
    (dict(radius=0.0), "'radius' must be finite and > 0"),
    (dict(radius=math.nan), "'radius' must be finite and > 0"),
    (dict(radius=np.ones(3)), r"'radius' must have shape \(N,\) with N = 4"),
    (dict(radius=np.array([0.1, 0.1, -1.0, 0.1])), "'radius' of photon 2 must be > 0"),
    (dict(seed=-1), "'seed' must be an integer >= 0"),
    (dict(max_beams=0), "'max_beams' must be an integer >= 1"),
    (dict(max_beams=2 ** 31), "'max_beams' must be at most"),
])
def test_bad_arguments_are_refused(kw: dict, message: str) -> None:
    ph = photons(4)
    medium = kw.pop("medium", Medium())
    with pytest.raises(BeamslError, match=message):
        trace_photons(ph, medium, **kw)


def test_bad_photons_and_phase_arguments_are_refused() -> None:
    ph = photons(4)
    med = Medium()
    bad = Photons(ph.origin.copy(), ph.direction, ph.power, ph.light)
    bad.origin[2, 1] = math.nan
    with pytest.raises(BeamslError, match="'origin' of photon 2 is not finite"):
        trace_photons(bad, med)
    bad = Photons(ph.origin, ph.direction, -ph.power, ph.light)
    with pytest.raises(BeamslError, match="'power' of photon 0 has a negative channel"):
        trace_photons(bad, med)
    bad = Photons(ph.origin, np.zeros((4, 3)), ph.power, ph.light)
    with pytest.raises(BeamslError, match="'direction' of photon 0 has zero length"):
        trace_photons(bad, med)
    with pytest.raises(BeamslError, match="'photons' must be a Photons"):
        trace_photons(np.zeros((4, 3)), med)
    d, u = np.array([[0.0, 0.0, 1.0]]), np.array([[0.5, 0.5]])
    with pytest.raises(BeamslError, match="unknown phase function 'mie'"):
        sample_phase("mie", 0.0, d, u)
    with pytest.raises(BeamslError, match=r"g must be in \(-1, 1\), got 1.0"):
        sample_phase("hg", 1.0, d, u)
    with pytest.raises(BeamslError, match="'u' must lie in"):
        sample_phase("hg", 0.0, d, u + 1.0)
    with pytest.raises(BeamslError, match=r"'u' must have shape \(N, 2\)"):
        sample_phase("hg", 0.0, d, np.zeros((2, 2)))
    with pytest.raises(BeamslError, match="'incoming' 0 has zero length"):
        sample_phase("hg", 0.0, d * 0.0, u)


# ------------------------------------------------------------------ end to end

ONLY_DIRECT = beamsl.compile("""
shader only_direct(attribute float depth = 0.0)
{
    ft = depth < 0.5 ? physical_ft() : color(0.0);
}
""")


def test_render_of_multiple_scattering_outshines_single_scattering() -> None:
    shader = beamsl.compile(str(ROOT / "examples" / "spot_fog" / "physical.bsl"))
    med = Medium(sigma_s=[0.5, 0.45, 0.4], sigma_a=[0.05, 0.08, 0.12], phase="hg", g=0.3)
    box = ([-3.0, -3.0, -3.0], [3.0, 3.0, 3.0])
    ph = emit_photons([SpotLight([0, 2.5, 0], [0.2, -1, 0], intensity=20.0, cutoff_angle=15)],
                      3000, seed=2)
    multi = trace_photons(ph, med, bounds=box, radius=0.08, seed=1)
    single = trace_photons(ph, med, bounds=box, radius=0.08, seed=1, max_depth=2)
    cam = beamsl.Camera(position=(0, 0.5, 9), look_at=(0, 0, 0), fov=45, width=64, height=48)
    img_multi = beamsl.render(shader, multi, cam, med).image
    img_single = beamsl.render(shader, single, cam, med).image
    img_direct = beamsl.render(ONLY_DIRECT, multi, cam, med).image
    assert np.all(np.isfinite(img_multi)) and np.all(np.isfinite(img_single))
    tot_m, tot_s = img_multi.sum(axis=(0, 1)), img_single.sum(axis=(0, 1))
    print(f"\n{len(single)} single, {len(multi)} multiple-scattered beams (depth <= "
          f"{int(multi.attributes['depth'].max())}); image totals single {tot_s}, "
          f"multiple {tot_m}, ratio {tot_m / tot_s}")
    assert np.all(tot_m > 1.5 * tot_s)
    # the depth-0 beams of the full trace are the single-scattering beams: a shader that
    # keeps only depth 0 renders the single-scattered image
    np.testing.assert_allclose(img_direct, img_single, rtol=1e-5, atol=1e-7)
