"""The film's reconstruction filters (beamsl.renderer.film): Mitsuba 3's weights, weights
that sum to one, a constant stays constant, the filter is part of the estimate (a filtered
render is the filtered sub-pixel render, on both backends), and the options' errors."""
from __future__ import annotations

import numpy as np
import pytest

import beamsl
from beamsl.base.diagnostics import BeamslError
from beamsl.renderer import film
from beamsl.renderer.bind import RenderOptions

PHYSICAL = beamsl.compile("shader physical() { }")
FLAT = beamsl.compile("shader flat() { radiance = color(0.25, 0.5, 2.0); }")
CAMERA = beamsl.Camera(position=(0.3, 0.2, 5), look_at=(0, 0, 0), fov=40, width=20, height=14)


def rel_l2(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.linalg.norm(np.asarray(a, float) - b) / np.linalg.norm(b))


def beams(n: int = 25, seed: int = 2) -> beamsl.Beams:
    rng = np.random.default_rng(seed)
    return beamsl.Beams(start=rng.uniform(-1, 1, (n, 3)), direction=rng.normal(size=(n, 3)),
                        length=rng.uniform(0.5, 3, n), radius=rng.uniform(0.03, 0.1, n),
                        power=rng.uniform(0.5, 2, (n, 3)))


def test_weights_are_mitsubas() -> None:
    mi = pytest.importorskip("mitsuba")
    mi.set_variant("scalar_rgb")
    x = np.linspace(-2.5, 2.5, 101) + 1e-3  # off the box's edges, where float32 decides
    for kind, stddev in (("box", 0.5), ("gaussian", 0.5), ("gaussian", 0.8)):
        ref = mi.load_dict({"type": kind, **({"stddev": stddev} if kind == "gaussian" else {})})
        want = np.array([ref.eval(float(v)) for v in x])
        # Mitsuba evaluates its exp in single precision, approximately: 8e-4 at most here
        np.testing.assert_allclose(film.filter_eval(kind, x, stddev), want, atol=1e-3)
        assert film.filter_radius(kind, stddev) == pytest.approx(ref.radius())


@pytest.mark.parametrize("kind,stddev,samples", [("box", 0.5, 1), ("box", 0.5, 4),
                                                 ("gaussian", 0.5, 2), ("gaussian", 0.5, 3),
                                                 ("gaussian", 1.3, 4)])
def test_weights_sum_to_one_and_a_constant_stays_constant(kind, stddev, samples) -> None:
    m = film.pixel_weights(kind, stddev, samples, 15)
    np.testing.assert_allclose(m.sum(axis=1), 1.0, rtol=1e-14)
    assert np.all(m >= 0)
    # the centre row is the filter sampled at the sub-pixel centres, normalised
    taps, w = film.sub_taps(kind, stddev, samples)
    np.testing.assert_allclose(m[7, 7 * samples + taps], w / w.sum(), rtol=1e-12)
    const = np.broadcast_to(np.array([0.3, 1.0, 7.0]), (5 * samples, 6 * samples, 3))
    out = film.develop(const, 6, 5, kind, stddev, samples)  # borders included
    np.testing.assert_allclose(out, np.broadcast_to([0.3, 1.0, 7.0], (5, 6, 3)), rtol=1e-13)
    # develop is Wy @ L @ Wx^T
    rng = np.random.default_rng(1)
    sub = rng.uniform(size=(5 * samples, 6 * samples, 3))
    wy = film.pixel_weights(kind, stddev, samples, 5)
    wx = film.pixel_weights(kind, stddev, samples, 6)
    np.testing.assert_allclose(film.develop(sub, 6, 5, kind, stddev, samples),
                               np.einsum("ij,jkc,lk->ilc", wy, sub, wx), rtol=1e-12)


def test_filtered_render_of_a_constant_image_is_that_constant() -> None:
    # one beam wider than the view crossing it: every ray (sub-pixel ones too) meets it once
    wide = beamsl.Beams(start=[[-500.0, 0.0, 0.0]], direction=[[1.0, 0.0, 0.0]],
                        length=[1000.0], radius=[50.0], power=[[1.0, 1.0, 1.0]])
    for kind in ("point", "box", "gaussian"):
        img = beamsl.render(FLAT, wide, CAMERA, options=RenderOptions(filter=kind)).image
        assert img.shape == (14, 20, 3)
        np.testing.assert_allclose(img, np.broadcast_to([0.25, 0.5, 2.0], img.shape),
                                   rtol=1e-6)


@pytest.mark.parametrize("kind,samples", [("gaussian", None), ("box", 3)])
def test_filter_is_the_weighted_sub_pixel_render_on_both_backends(kind, samples) -> None:
    b = beams()
    opts = RenderOptions(filter=kind, samples=samples)
    s = opts.sub_samples
    med = beamsl.Medium(sigma_s=[0.2, 0.3, 0.4], sigma_a=[0.05, 0.05, 0.1], phase="hg", g=0.3)
    res = beamsl.render(PHYSICAL, b, CAMERA, med, options=opts)
    assert res.image.shape == (14, 20, 3) and res.image.dtype == np.float32
    assert res.stats["filter"] == kind and res.stats["samples"] == s
    sub = beamsl.render(PHYSICAL, b, CAMERA.with_size(20 * s, 14 * s), med).image
    want = film.develop(sub, 20, 14, kind, 0.5, s)
    assert rel_l2(res.image, want) < 1e-6
    point = beamsl.render(PHYSICAL, b, CAMERA, med).image
    assert rel_l2(res.image, point) > 0.05  # the filter does something
    interp = beamsl.render(PHYSICAL, b, CAMERA, med, options=opts, backend="interp").image
    assert rel_l2(res.image, interp) <= 1e-5, rel_l2(res.image, interp)


def test_default_is_one_ray_per_pixel_centre() -> None:
    b = beams()
    assert RenderOptions().filter == "point" and RenderOptions().sub_samples == 1
    a = beamsl.render(PHYSICAL, b, CAMERA).image
    c = beamsl.render(PHYSICAL, b, CAMERA, options=RenderOptions(filter="point")).image
    assert np.array_equal(a, c)


@pytest.mark.parametrize("kw,msg", [({"filter": "mitchell"}, "'filter' must be one of"),
                                    ({"filter": "gaussian", "filter_stddev": 0.0},
                                     "'filter_stddev'"),
                                    ({"filter": "box", "samples": 0}, "'samples'"),
                                    ({"filter": "box", "samples": 2.5}, "'samples'"),
                                    ({"samples": 4}, "filter 'point' traces one ray")])
def test_bad_filter_options_are_refused(kw, msg) -> None:
    with pytest.raises(BeamslError, match=msg):
        RenderOptions(**kw)
