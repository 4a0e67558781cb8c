"""Point-based global illumination from beams (paper Section 8.1, beamsl/shading/pbgi.py,
docs/pbgi.md): the sampled power against the closed form, one point light against its
closed-form irradiance, the cluster tree against the brute-force sum, forward scattering,
shadows.  Run with -s to see the error and timing tables."""
from __future__ import annotations

import math
import time

import numpy as np
import pytest

from beamsl.base.diagnostics import BeamslError
from beamsl.generation.occluders import Occluders
from beamsl.renderer.beams import Beams, CurvedBeams
from beamsl.renderer.medium import Medium
from beamsl.shading.pbgi import (BeamPoints, beam_samples, brute_force_irradiance,
                                 build_tree, indirect_irradiance, indirect_radiance,
                                 phase_function, phase_legendre, real_sh)

SIGMA_S = np.array([0.2, 0.3, 0.4])
SIGMA_A = np.array([0.05, 0.05, 0.05])
SIGMA_T = SIGMA_S + SIGMA_A


def _rel_l2(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.linalg.norm(a - b) / np.linalg.norm(b))


def _random_beams(n: int, lo: np.ndarray, hi: np.ndarray, seed: int) -> Beams:
    """n beams with both ends uniform in the box [lo, hi] (so wholly inside it)."""
    rng = np.random.default_rng(seed)
    a = lo + (hi - lo) * rng.random((n, 3))
    b = lo + (hi - lo) * rng.random((n, 3))
    d = b - a
    length = np.linalg.norm(d, axis=1)
    return Beams(a, d / length[:, None], length, 0.01, 0.5 + rng.random((n, 3)))


# ------------------------------------------------------------------ sampling

def _closed_form(phi0: np.ndarray, length: float) -> np.ndarray:
    return phi0 * SIGMA_S * (1.0 - np.exp(-SIGMA_T * length)) / SIGMA_T


@pytest.mark.parametrize("spacing", [0.001, 0.37])
def test_straight_beam_power(spacing: float) -> None:
    med = Medium(SIGMA_S, SIGMA_A)
    phi0 = np.array([2.0, 1.0, 0.5])
    beams = Beams([[0.3, -1.0, 2.0]], [[1.0, 2.0, -0.5]], [4.3], 0.1, [phi0])
    pts = beam_samples(beams, med, spacing)
    assert len(pts) == math.ceil(4.3 / spacing)
    want = _closed_form(phi0, 4.3)
    got = pts.total_power
    print(f"\nstraight beam, spacing {spacing}: {len(pts)} points, rel error "
          f"{np.abs(got / want - 1).max():.2e}")
    assert np.allclose(got, want, rtol=1e-12)  # exact interval integrals: any spacing
    # points on the axis, midpoints of equal intervals
    d = np.array([1.0, 2.0, -0.5]) / np.linalg.norm([1.0, 2.0, -0.5])
    t = (pts.position - [0.3, -1.0, 2.0]) @ d
    dv = 4.3 / len(pts)
    assert np.allclose(t, (np.arange(len(pts)) + 0.5) * dv, atol=1e-12)
    assert np.allclose(pts.direction, d)
    # each point: sigma_s Phi(v_mid) dv to midpoint-quadrature accuracy
    mid = SIGMA_S * phi0 * np.exp(-SIGMA_T * t[:, None]) * dv
    assert np.abs(pts.power / mid - 1).max() < (SIGMA_T.max() * dv) ** 2 / 20


def test_curved_beam_power_and_jitter() -> None:
    med = Medium(SIGMA_S, SIGMA_A)
    s = np.linspace(0.0, 4.0 * math.pi, 200)
    helix = np.stack([np.cos(s), np.sin(s), 0.3 * s], axis=1)
    curves = CurvedBeams(helix, [0, len(helix)], 0.05, np.tile([1.5, 1.0, 0.7], (200, 1)))
    beams = Beams(curves=curves)
    length = float(curves.path_length()[0])
    want = _closed_form(np.array([1.5, 1.0, 0.7]), length)
    for spacing in (0.005, 0.2):
        got = beam_samples(beams, med, spacing).total_power
        err = np.abs(got / want - 1).max()
        print(f"\ncurve of length {length:.4f}, spacing {spacing}: rel error {err:.2e}")
        assert err < 1e-12
    # attenuation runs on from the curve's start: power per unit length falls as
    # exp(-sigma_t v) along the whole curve, not per segment
    pts = beam_samples(beams, med, 0.01)
    seg = beams.segments(np.zeros(3), np.float64)
    dv_first = seg.length[0] / math.ceil(seg.length[0] / 0.01)
    dv_last = seg.length[-1] / math.ceil(seg.length[-1] / 0.01)
    v_first = 0.5 * dv_first                               # the first point's arc length
    v_last = seg.v0[-1] + seg.length[-1] - 0.5 * dv_last   # the last point's
    assert abs(v_last - (length - 0.5 * dv_last)) < 1e-9
    ratio = (pts.power[-1] / dv_last) / (pts.power[0] / dv_first)
    assert np.allclose(ratio, np.exp(-SIGMA_T * (v_last - v_first)), rtol=1e-5)
    # jittered: same total, points inside their intervals, reproducible by seed
    j1 = beam_samples(beams, med, 0.05, seed=3, jitter=True)
    j2 = beam_samples(beams, med, 0.05, seed=3, jitter=True)
    j3 = beam_samples(beams, med, 0.05, seed=4, jitter=True)
    assert np.allclose(j1.total_power, want, rtol=1e-12)
    assert np.array_equal(j1.position, j2.position)
    assert not np.array_equal(j1.position, j3.position)
    r = np.hypot(j1.position[:, 0], j1.position[:, 1])  # on the helix's polyline
    assert np.all((r > 0.99) & (r <= 1.0 + 1e-12))


def test_sampling_errors() -> None:
    med = Medium(SIGMA_S, SIGMA_A)
    beams = Beams([[0.0, 0.0, 0.0]], [[1.0, 0.0, 0.0]], [1.0], 0.1, 1.0)
    for bad in (0.0, -1.0, math.nan, math.inf, "x", True):
        with pytest.raises(BeamslError, match="spacing"):
            beam_samples(beams, med, bad)  # type: ignore[arg-type]
    with pytest.raises(BeamslError, match="limit"):
        beam_samples(beams, med, 1e-9)
    assert len(beam_samples(Beams(), med, 0.1)) == 0


# ------------------------------------------------------------------ phase functions

def test_phase_functions() -> None:
    mu, w = np.polynomial.legendre.leggauss(400)
    for phase, g in (("isotropic", 0.0), ("hg", 0.4), ("hg", -0.7), ("schlick", 0.6),
                     ("rayleigh", 0.0)):
        med = Medium(0.1, 0.0, phase, g)
        total = 2 * math.pi * np.sum(w * phase_function(med, mu))
        assert abs(total - 1.0) < 1e-8, (phase, total)  # normalised over the sphere
        gl = phase_legendre(med, 3)
        assert abs(gl[0] - 1.0) < 1e-8
        mean_cos = 2 * math.pi * np.sum(w * mu * phase_function(med, mu))
        assert abs(gl[1] - mean_cos) < 1e-8
    hg = Medium(0.1, 0.0, "hg", 0.4)
    c = np.array([-1.0, 0.0, 0.5, 1.0])
    want = (1 - 0.16) / (4 * math.pi * (1 + 0.16 - 0.8 * c) ** 1.5)  # stdlib/phase.bsl
    assert np.allclose(phase_function(hg, c), want, rtol=1e-14)
    assert np.allclose(phase_legendre(hg, 4), 0.4 ** np.arange(5))


def test_real_sh_addition_theorem() -> None:
    rng = np.random.default_rng(0)
    a = rng.normal(size=(50, 3))
    b = rng.normal(size=(50, 3))
    a /= np.linalg.norm(a, axis=1)[:, None]
    b /= np.linalg.norm(b, axis=1)[:, None]
    ya, yb = real_sh(a, 6), real_sh(b, 6)
    cos = np.sum(a * b, axis=1)
    for l in range(7):
        s = np.sum(ya[:, l * l:(l + 1) ** 2] * yb[:, l * l:(l + 1) ** 2], axis=1)
        p_l = np.polynomial.legendre.legval(cos, np.eye(1, l + 1, l)[0])
        assert np.allclose(s, (2 * l + 1) / (4 * math.pi) * p_l, atol=1e-13)


# ------------------------------------------------------------------ one point light

def _box_length(o: np.ndarray, d: np.ndarray, t: float, lo: np.ndarray,
                hi: np.ndarray) -> float:
    """Length of o + s d, s in [0, t], inside [lo, hi], axis by axis."""
    s0, s1 = 0.0, t
    for k in range(3):
        if d[k] == 0.0:
            if not lo[k] <= o[k] <= hi[k]:
                return 0.0
            continue
        a, b = (lo[k] - o[k]) / d[k], (hi[k] - o[k]) / d[k]
        s0, s1 = max(s0, min(a, b)), min(s1, max(a, b))
    return max(s1 - s0, 0.0)


@pytest.mark.parametrize("bounded", [False, True])
def test_single_isotropic_point(bounded: bool) -> None:
    lo, hi = np.array([-5.0, -5.0, 0.5]), np.array([5.0, 5.0, 5.0])
    med = Medium(SIGMA_S, SIGMA_A, bounds=(lo, hi) if bounded else None)
    phi0 = np.array([3.0, 2.0, 1.0])
    y0, b = np.array([0.2, -0.1, 2.0]), np.array([0.0, 0.6, 0.8])
    tiny = 1e-6
    beams = Beams([y0], [b], [tiny], 0.01, [phi0])
    pts = beam_samples(beams, med, 1.0)
    assert len(pts) == 1
    y = y0 + 0.5 * tiny * b
    p = phi0 * SIGMA_S * -np.expm1(-SIGMA_T * tiny) / SIGMA_T
    assert np.allclose(pts.power[0], p, rtol=1e-14)
    x = np.array([[1.0, 0.5, 0.0], [-2.0, 1.0, 0.0], [0.5, 3.0, 0.3], [0.2, -0.1, -1.0]])
    n = np.array([[0.0, 0.0, 1.0], [0.3, 0.0, 1.0], [0.0, -1.0, 0.2], [0.0, 0.0, 1.0]])
    want = np.zeros((len(x), 3))
    for i in range(len(x)):
        v = x[i] - y
        d = np.linalg.norm(v)
        w = v / d
        cos = max(0.0, -np.dot(n[i] / np.linalg.norm(n[i]), w))
        length = _box_length(y, w, d, lo, hi) if bounded else d
        want[i] = p / (4 * math.pi * d * d) * cos * np.exp(-SIGMA_T * length)
    for got in (brute_force_irradiance(x, n, pts, med),
                indirect_irradiance(x, n, pts, med),
                indirect_irradiance(x, n, pts, med, theta=0.0)):
        assert np.allclose(got, want, rtol=1e-9, atol=0)
    assert want[0].min() > 0 and want[1].min() > 0
    albedo = np.array([0.8, 0.5, 0.2])
    assert np.allclose(indirect_radiance(x, n, albedo, pts, med), albedo / math.pi * want,
                       rtol=1e-9)


def test_forward_scattering() -> None:
    g = 0.8
    med = Medium(SIGMA_S, SIGMA_A, "hg", g)
    # a point-like beam travelling along +x: the receiver ahead of it (x = +2) against
    # the one behind (x = -2), both facing it at the same distance
    beams = Beams([[0.0, 0.0, 0.0]], [[1.0, 0.0, 0.0]], [1e-6], 0.01, 1.0)
    x = np.array([[2.0, 0.0, 0.0], [-2.0, 0.0, 0.0]])
    n = np.array([[-1.0, 0.0, 0.0], [1.0, 0.0, 0.0]])
    pts = beam_samples(beams, med, 1.0)
    e = brute_force_irradiance(x, n, pts, med)
    ratio = e[0] / e[1]
    print(f"\nHG g = {g}: ahead / behind = {ratio[0]:.3f} (rho(1) / rho(-1) = "
          f"{((1 + g) / (1 - g)) ** 3:.3f})")
    d_ahead, d_behind = 2.0 - 0.5e-6, 2.0 + 0.5e-6  # the point is mid-beam, at x = 0.5e-6
    want = ((1 + g) / (1 - g)) ** 3 * (d_behind / d_ahead) ** 2 * np.exp(
        -SIGMA_T * (d_ahead - d_behind))
    assert np.allclose(ratio, want, rtol=1e-12)
    # a whole beam, through the tree
    beams = Beams([[-0.5, 0.0, 0.0]], [[1.0, 0.0, 0.0]], [1.0], 0.01, 1.0)
    x = np.array([[2.5, 0.0, 0.0], [-2.5, 0.0, 0.0]])
    pts = beam_samples(beams, med, 0.01)
    e = indirect_irradiance(x, n, pts, med, theta=0.3)
    ref = brute_force_irradiance(x, n, pts, med)
    assert np.all(e[0] > 50 * e[1])
    # end-on is the monopole's worst case: the beam's extent all along the line of sight,
    # where 1 / d^2 varies most (second order in size / distance)
    assert np.all(np.abs(e / ref - 1) < 0.03)
    iso = indirect_irradiance(x, n, pts, Medium(SIGMA_S, SIGMA_A))  # isotropic: the one
    assert np.all(iso[1] > iso[0])  # behind is nearer the brighter start (attenuation)


# ------------------------------------------------------------------ the tree

def test_tree_aggregates() -> None:
    med = Medium(SIGMA_S, SIGMA_A, "hg", 0.4)
    beams = _random_beams(40, np.array([-1.0, -1.0, 1.0]), np.array([1.0, 1.0, 2.0]), 5)
    pts = beam_samples(beams, med, 0.05)
    tree = build_tree(pts, med, leaf_size=5)
    w = pts.power.sum(axis=1)
    assert np.allclose(tree.power[0], pts.total_power, rtol=1e-12)
    assert np.allclose(tree.centroid[0], (w[:, None] * pts.position).sum(0) / w.sum())
    assert np.allclose(tree.mean_dir[0], (w[:, None] * pts.direction).sum(0) / w.sum())
    assert np.allclose(tree.lo[0], pts.position.min(0)) and np.allclose(
        tree.hi[0], pts.position.max(0))
    leaf_counts = np.diff(tree.start)
    assert leaf_counts.max() <= 5 and leaf_counts.sum() == len(pts)
    # every node is the sum of its children
    inner = np.arange(tree.first_leaf)
    assert np.allclose(tree.power[inner], tree.power[2 * inner + 1] + tree.power[2 * inner + 2])
    # the leaves' boxes hold their points
    for j in range(0, len(leaf_counts), 7):
        s, e = tree.start[j], tree.start[j + 1]
        k = tree.first_leaf + j
        assert np.all(tree.position[s:e] >= tree.lo[k] - 1e-12)
        assert np.all(tree.position[s:e] <= tree.hi[k] + 1e-12)
    with pytest.raises(BeamslError, match="leaf_size"):
        build_tree(pts, med, leaf_size=0)
    with pytest.raises(BeamslError, match="another phase"):
        indirect_irradiance(np.zeros((1, 3)), [[0, 0, 1.0]], pts, Medium(SIGMA_S, SIGMA_A),
                            tree=tree)


def _scene_receivers() -> tuple[np.ndarray, np.ndarray]:
    """A 30 x 30 grid on the floor z = 0 under the beams, and a 15 x 15 grid on a tilted
    wall beside them, facing them."""
    g = np.linspace(-2.0, 2.0, 30)
    fx, fy = np.meshgrid(g, g)
    floor = np.stack([fx.ravel(), fy.ravel(), np.zeros(fx.size)], axis=1)
    n_wall = np.array([-1.0, 0.0, 0.3]) / np.linalg.norm([-1.0, 0.0, 0.3])
    e1 = np.array([0.0, 1.0, 0.0])
    e2 = np.cross(n_wall, e1)
    u, v = np.meshgrid(np.linspace(-1.0, 1.0, 15), np.linspace(-1.0, 1.0, 15))
    wall = np.array([2.3, 0.0, 1.5]) + u.ravel()[:, None] * e1 + v.ravel()[:, None] * e2
    x = np.concatenate([floor, wall])
    n = np.concatenate([np.tile([0.0, 0.0, 1.0], (len(floor), 1)),
                        np.tile(n_wall, (len(wall), 1))])
    return x, n


@pytest.fixture(scope="module")
def scene() -> dict:
    """300 random beams in the box [-1.5, 1.5]^2 x [0.8, 2.5], HG g = 0.4, sampled every
    0.05, and the brute-force irradiance at the floor and wall receivers."""
    med = Medium(SIGMA_S, SIGMA_A, "hg", 0.4)
    beams = _random_beams(300, np.array([-1.5, -1.5, 0.8]), np.array([1.5, 1.5, 2.5]), 1)
    pts = beam_samples(beams, med, 0.05)
    x, n = _scene_receivers()
    t0 = time.perf_counter()
    ref = brute_force_irradiance(x, n, pts, med)
    return {"medium": med, "points": pts, "x": x, "n": n, "ref": ref,
            "brute_s": time.perf_counter() - t0}


def test_tree_against_brute_force(scene: dict) -> None:
    med, pts, x, n, ref = (scene[k] for k in ("medium", "points", "x", "n", "ref"))
    assert ref.min() > 0.0  # every receiver faces some light
    tree = build_tree(pts, med)
    errors = {}
    for theta in (0.0, 0.1, 0.3, 0.5):
        e = indirect_irradiance(x, n, pts, med, theta=theta, tree=tree)
        errors[theta] = _rel_l2(e, ref)
    print(f"\n{len(pts)} points, {len(x)} receivers, HG g = 0.4: relative L2 error "
          + ", ".join(f"theta {t}: {v:.2e}" for t, v in errors.items()))
    assert errors[0.0] < 1e-12
    assert errors[0.3] < 0.02
    assert errors[0.1] < errors[0.3] < errors[0.5] < 0.05
    # the floor and the wall separately
    nf = 900
    e = indirect_irradiance(x, n, pts, med, theta=0.3, tree=tree)
    assert _rel_l2(e[:nf], ref[:nf]) < 0.02 and _rel_l2(e[nf:], ref[nf:]) < 0.02
    # the mean lobe alone (no spherical harmonics, no direction-aware splits or
    # criterion) is much coarser
    plain = build_tree(pts, med, sh_order=0, direction_weight=0.0)
    e0 = indirect_irradiance(x, n, pts, med, theta=0.3, tree=plain, spread=math.inf)
    print(f"theta 0.3, mean lobe only: {_rel_l2(e0, ref):.2e}")
    assert _rel_l2(e0, ref) > 3 * errors[0.3]


def test_timing_table(scene: dict) -> None:
    med, pts, x, n, ref = (scene[k] for k in ("medium", "points", "x", "n", "ref"))
    t0 = time.perf_counter()
    tree = build_tree(pts, med)
    build_s = time.perf_counter() - t0
    rows = []
    for theta in (0.1, 0.3, 0.5):
        stats: dict = {}
        t0 = time.perf_counter()
        e = indirect_irradiance(x, n, pts, med, theta=theta, tree=tree, stats=stats)
        rows.append((theta, time.perf_counter() - t0, stats, _rel_l2(e, ref)))
    print(f"\n{'points':>7} {'receivers':>9} {'theta':>5} {'build s':>8} {'tree s':>7} "
          f"{'brute s':>8} {'far pairs':>10} {'near pairs':>10} {'rel L2':>9}")
    for theta, secs, stats, err in rows:
        print(f"{len(pts):>7} {len(x):>9} {theta:>5} {build_s:>8.3f} {secs:>7.3f} "
              f"{scene['brute_s']:>8.3f} {stats['far_pairs']:>10} {stats['near_pairs']:>10} "
              f"{err:>9.2e}")
    assert rows[0][2]["far_pairs"] + rows[0][2]["near_pairs"] < len(pts) * len(x)


# ------------------------------------------------------------------ shadows

def test_shadows() -> None:
    med = Medium(SIGMA_S, SIGMA_A, "hg", 0.4)
    # beams in [-1, 1]^2 x [1, 2]; a roof slab over x < 0 at height 0.5..0.55
    beams = _random_beams(60, np.array([-1.0, -1.0, 1.0]), np.array([1.0, 1.0, 2.0]), 7)
    pts = beam_samples(beams, med, 0.05)
    occ = Occluders()
    occ.add_box([-20.0, -20.0, 0.5], [0.0, 20.0, 0.55])
    gy = np.linspace(-1.0, 1.0, 6)
    # x <= -1.2: every ray to a beam meets the roof; x >= 1.5: none does; between: some
    dark = np.array([[xx, yy, 0.0] for xx in np.linspace(-3.0, -1.2, 5) for yy in gy])
    lit = np.array([[xx, yy, 0.0] for xx in np.linspace(1.5, 3.0, 5) for yy in gy])
    part = np.array([[xx, yy, 0.0] for xx in np.linspace(-0.8, 1.2, 5) for yy in gy])
    x = np.concatenate([dark, lit, part])
    n = np.tile([0.0, 0.0, 1.0], (len(x), 1))
    nd, nl = len(dark), len(lit)
    free = indirect_irradiance(x, n, pts, med)
    shadowed = indirect_irradiance(x, n, pts, med, occluders=occ, shadow=True)
    ref = brute_force_irradiance(x, n, pts, med, occluders=occ, shadow=True)
    assert free[:nd].min() > 0.0
    assert np.all(ref[:nd] == 0.0) and np.all(shadowed[:nd] == 0.0)
    assert np.array_equal(shadowed[nd:nd + nl], free[nd:nd + nl])
    lit_err = _rel_l2(shadowed[nd:nd + nl], ref[nd:nd + nl])
    part_err = _rel_l2(shadowed[nd + nl:], ref[nd + nl:])
    print(f"\nshadows: {len(pts)} points; dark receivers 0 (free: up to "
          f"{free[:nd].max():.3g}); lit rel L2 {lit_err:.2e}; penumbra rel L2 {part_err:.2e}")
    assert lit_err < 0.02
    assert part_err < 0.1
    assert np.all(shadowed[nd + nl:].sum(1) < free[nd + nl:].sum(1) + 1e-15)
    with pytest.raises(BeamslError, match="occluders"):
        indirect_irradiance(x, n, pts, med, shadow=True)


def test_empty_and_degenerate() -> None:
    med = Medium(SIGMA_S, SIGMA_A, "hg", 0.4)
    empty = BeamPoints(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros((0, 3)))
    x, n = np.zeros((2, 3)), np.tile([0.0, 0.0, 1.0], (2, 1))
    assert np.all(indirect_irradiance(x, n, empty, med) == 0.0)
    assert np.all(brute_force_irradiance(x, n, empty, med) == 0.0)
    assert indirect_irradiance(np.zeros((0, 3)), np.zeros((0, 3)), empty, med).shape == (0, 3)
    with pytest.raises(BeamslError, match="zero length"):
        indirect_irradiance(x, np.zeros((2, 3)), empty, med)
    with pytest.raises(BeamslError, match="theta"):
        indirect_irradiance(x, n, empty, med, theta=-1.0)
