"""The numerical-stability suite (issue 4, docs/numerics.md).

Every case of ``numerics_cases.CASES`` renders through the OpenCL kernel and the float64
interpreter: every pixel must be finite, the kernel must match the interpreter within the
case's ``kernel_tol`` and, where an exact answer exists, the interpreter must match it
within ``exact_tol`` (the bias of the policy, measured and stated in the doc).
"""
from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import beamsl
import numerics_cases as nc
from beamsl import BeamslError, CompileError
from beamsl.renderer.debugnan import explain_nan

DOC = Path(__file__).resolve().parent.parent / "docs" / "numerics.md"


@pytest.mark.parametrize("case", nc.CASES, ids=lambda c: c.name)
def test_case(case: nc.Case) -> None:
    m = nc.measure(case)
    assert m.finite
    assert m.kernel_interp <= case.kernel_tol
    if case.exact is not None:
        assert case.exact_tol is not None and m.interp_exact is not None
        assert m.interp_exact <= case.exact_tol
        assert m.kernel_exact <= case.exact_tol + case.kernel_tol * (1 + case.exact_tol)
    if case.sample_tol is not None:
        # the float64 sample with the chord-averaged eye transmittance, and without
        # extinction the geometry alone, against the exact tube integral
        assert m.sample_exact is not None and m.geometry_exact is not None
        assert m.sample_exact <= case.sample_tol
        assert m.geometry_exact <= nc.GEOMETRY_TOL


LANES_1 = ("parallel", "anti-tilt-1e-7", "at-start", "crossing-plane", "length-1e-6",
           "offset-1e6", "laser-epa-5", "math-12")


@pytest.mark.parametrize("name", LANES_1)
def test_case_at_one_lane(name: str) -> None:
    case = nc.CASE_BY_NAME[name]
    scene = replace(case.build(), lanes=1)
    m = nc.measure(case, scene)
    assert m.finite and m.kernel_interp <= case.kernel_tol


def test_offset_scene_renders_the_same_float32_image() -> None:
    # camera-relative: the host subtracts in float64, so the kernel sees the same numbers
    base = nc.base_scene().render("opencl")
    for shift in ([1e4, -5e3, 2.5e3], [1e6, -5e5, 2.5e5]):
        moved = nc.offset_scene(nc.base_scene(), shift).render("opencl")
        assert np.max(np.abs(moved - base)) <= 1e-6 * np.max(base)


def test_zero_length_beam_in_its_own_plane_is_dark_but_a_short_one_is_not() -> None:
    assert nc.CASE_BY_NAME["length-0"].build().render("opencl").max() == 0.0
    img = nc.CASE_BY_NAME["length-1e-6-edge-on"].build().render("opencl")
    lit = np.flatnonzero(img[..., 0].max(axis=1) > 0)
    assert lit.tolist() == [8]  # only the centre row, whose rays lie in the start plane


@pytest.mark.parametrize("angle", nc.BIAS_ANGLES)
def test_inverse_sine_is_the_tube_chord_integral(angle: float) -> None:
    row = nc.bias_row(angle)
    # a part of the tube chord integrates to at most the whole: never more than 1/sin
    for inv in (row.inv_sin_epa, row.inv_sin_box):
        assert inv <= row.inv_sin * (1 + 1e-12)
    assert row.kernel_vs_interp <= 1e-5
    # the sample with the transmittance averaged over the chord is the tube integral at
    # every angle up to the transmittance's variation over the chord: on Equation 3's full
    # chord (chord = 0, the transmittance at t*) 1.1e-5 (Epanechnikov) and 2.3e-5 (box) at
    # 0.02 rad; on a clipped chord, where z is the density's centroid and chord sqrt(3)
    # times its deviation, only the skewness term (2e-12 at 0.01 rad, was 7e-7 with the
    # chord's middle and half-length); the render computes the same product
    assert row.epa_over_exact == pytest.approx(1.0, abs=1.5e-5)
    assert row.box_over_exact == pytest.approx(1.0, abs=3e-5)
    half_chord = nc.BIAS_RADIUS * math.sqrt(1 - nc.BIAS_Q ** 2) / max(math.sin(angle), 1e-300)
    if 2 * half_chord > nc.BIAS_LENGTH:   # clipped by the beam's ends
        assert row.epa_over_exact == pytest.approx(1.0, abs=3e-12)
        assert row.box_over_exact == pytest.approx(1.0, abs=3e-12)
    assert row.render_over_exact == pytest.approx(row.epa_over_exact, abs=1e-12)
    if 2 * nc.BIAS_RADIUS / max(math.sin(angle), 1e-300) < 0.5 * nc.BIAS_LENGTH:
        # the tube chord lies inside the beam: Equation 3 (1/sin_t, exactly so in
        # test_geometry; here against sin(angle), which differs from sin_t in the last bit)
        assert row.inv_sin_epa == pytest.approx(1 / math.sin(angle), rel=1e-12)
        assert row.inv_sin_box == row.inv_sin_epa
    if angle <= 1e-5:
        # the parallel limit: f(u) L / k(u), f the tube density (was k(u) L / (2r) before,
        # 0.749 and 1.498 of the exact answer)
        a = nc.BIAS_RADIUS * math.sqrt(1 - nc.BIAS_Q ** 2)
        length = nc.BIAS_LENGTH / math.cos(angle)
        assert row.inv_sin_epa == pytest.approx(2 * length / (math.pi * a), rel=1e-7)
        assert row.inv_sin_box == pytest.approx(length / (math.pi * a), rel=1e-7)
        assert nc.previous_plateau("epanechnikov") == pytest.approx(0.7492, abs=1e-4)
        assert nc.previous_plateau("box") == pytest.approx(1.4984, abs=1e-4)


@pytest.mark.parametrize("rej", nc.REJECTIONS, ids=lambda r: r.name)
def test_bad_input_is_rejected_before_any_kernel(rej: nc.Rejection,
                                                 monkeypatch: pytest.MonkeyPatch) -> None:
    import beamsl.renderer.opencl as rcl

    def no_kernel(*_a: object, **_k: object) -> None:
        raise AssertionError("a kernel was about to be built")
    monkeypatch.setattr(rcl, "build_program", no_kernel)
    with pytest.raises(BeamslError, match=rej.message):
        rej.make()


# ------------------------------------------------------------------ random configurations

_coord = st.floats(-2.0, 2.0, allow_nan=False)
_unit_box = st.tuples(*[st.floats(-1.0, 1.0, allow_nan=False)] * 3).filter(
    lambda v: math.hypot(*v) > 0.1)
_beam = st.fixed_dictionaries({
    "mid": st.tuples(_coord, _coord, st.floats(-8.0, 1.0)),
    "dir": _unit_box,
    "length": st.floats(0.0, 10.0),
    "radius": st.floats(0.05, 1.0),
    "power": st.tuples(*[st.floats(0.0, 2.0)] * 3),
})
_scene = st.fixed_dictionaries({
    "beams": st.lists(_beam, min_size=1, max_size=4),
    "eye": st.tuples(*[st.floats(-1.0, 1.0)] * 3),
    "look": st.tuples(st.floats(-1.0, 1.0), st.floats(-1.0, 1.0), st.floats(-1.2, -0.2)),
    "fov": st.floats(20.0, 100.0),
    "sigma_s": st.tuples(*[st.floats(0.0, 1.0)] * 3),
    "sigma_a": st.tuples(*[st.floats(0.0, 0.5)] * 3),
    "phase": st.sampled_from(["isotropic", "hg", "schlick", "rayleigh"]),
    "g": st.floats(-0.8, 0.8),
})


@settings(max_examples=100, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])
@given(_scene)
def test_random_configurations(params: dict) -> None:
    scene = nc.random_scene(params)
    k, i = nc.render_both(scene)
    assert np.all(np.isfinite(k)) and np.all(np.isfinite(i))
    assert nc.rel_error(k, i) <= nc.RANDOM_KERNEL_TOL


# ------------------------------------------------------------------ --debugnan

NAN_SHADER = """shader overflow()
{
    float big = exp(80.0 + u / radius);
    float huge = big * big;
    float gone = huge - huge;
    if (beamID == 42)
        ft = power * beam_kernel(u, radius) * gone;
}
"""


def _nan_scene() -> tuple[beamsl.Beams, beamsl.Camera]:
    beams = nc.beams_through([[-0.5, 0.3, -5.0], [0.4, -0.2, -4.0], [0.0, 0.0, -6.0]],
                             [[1, 0, 0], [0, 1, 0.2], [1, 1, 0]], 2.0, 0.4, beam_id=[7, 42, 9])
    return beams, nc.view(16, 16)


def test_explain_nan_names_pixel_beam_and_the_overflowing_line() -> None:
    sh = beamsl.compile(NAN_SHADER, filename="overflow.bsl")
    beams, cam = _nan_scene()
    rep = explain_nan(sh, beams, cam, nc.FOG)
    assert rep is not None
    assert (rep.beam_index, rep.beam_id, rep.segment) == (1, 42, 1)
    assert (rep.file, rep.line, rep.stage) == ("overflow.bsl", 4, "shader")
    assert rep.statement == "float huge = big * big;" and rep.value == math.inf
    assert rep.trace[:2] == ["overflow.bsl:4", "overflow.bsl:5"]
    # the reported pixel is one the beam covers and is non-finite in the render
    img = beamsl.render(sh, beams, cam, nc.FOG).image
    x, y = rep.pixel
    assert not np.all(np.isfinite(img[y, x]))
    only = beams.subset([1])
    assert beamsl.render(beamsl.compile("shader p() { }"), only, cam, nc.FOG).image[y, x].max() > 0
    assert "overflow.bsl:4" in str(rep) and "beamID 42" in str(rep)


def test_explain_nan_sqrt_of_inf_minus_inf() -> None:
    src = ("shader s()\n{\n    float h = exp(88.0) * exp(u + 88.0);\n"
           "    ft *= sqrt(h - h) + (h - h);\n}\n")
    sh = beamsl.compile(src, filename="s.bsl")
    beams, cam = _nan_scene()
    rep = explain_nan(sh, beams, cam, nc.FOG)
    assert rep is not None and (rep.line, rep.value) == (3, math.inf)


def test_explain_nan_reports_an_overflowing_product() -> None:
    sh = beamsl.compile("shader p() { ft = power * 1e30 * (1.0 + u); fb = color(1e30); }")
    beams, cam = _nan_scene()
    rep = explain_nan(sh, beams, cam, nc.FOG)
    assert rep is not None and rep.stage == "contribution" and rep.line is None
    assert rep.value == math.inf


def test_float_literal_beyond_float32_is_a_compile_error() -> None:
    # 1e39 would round to infinity in the float32 kernel: the front end refuses it (E007)
    # and names the literal; the same value from Python (a parameter, sigma_s, a power, a
    # position) is refused by the host before any kernel (REJECTIONS, '*-1e39')
    with pytest.raises(CompileError) as info:
        beamsl.compile("shader p()\n{\n    ft *= 1e39 * (1.0 + u);\n}\n", filename="big.bsl")
    (diag,) = info.value.diagnostics
    assert (diag.code, diag.severity) == ("E007", "error")
    assert (diag.span.file, diag.span.line, diag.span.col) == ("big.bsl", 3, 11)
    assert "'1e39'" in diag.message
    assert {"param-float-1e39", "medium-sigma-s-1e39", "beam-power-1e39",
            "camera-position-1e39"} <= {r.name for r in nc.REJECTIONS}
    # the largest float32 is a valid literal, and its product overflows only at run time
    sh = beamsl.compile("shader p()\n{\n    ft *= 3.4028234e38 * (2.0 + u);\n}\n",
                        filename="edge.bsl")
    beams, cam = _nan_scene()
    img = beamsl.render(sh, beams, cam, nc.FOG).image
    lit = beamsl.render(nc.shader("physical"), beams, cam, nc.FOG).image > 0
    assert lit.any() and not np.isfinite(img[lit]).any() and np.all(img[~lit] == 0)
    rep = explain_nan(sh, beams, cam, nc.FOG)
    assert rep is not None and (rep.file, rep.line) == ("edge.bsl", 3)


def test_explain_nan_is_none_for_a_finite_render() -> None:
    beams, cam = _nan_scene()
    assert explain_nan(nc.shader("physical"), beams, cam, nc.FOG) is None


# ------------------------------------------------------------------ the document

def test_doc_table_lists_every_case() -> None:
    import gen_numerics_doc
    text = DOC.read_text()
    assert gen_numerics_doc.case_names(text) == [c.name for c in nc.CASES]
    assert gen_numerics_doc.rejection_names(text) == [r.name for r in nc.REJECTIONS]
    assert gen_numerics_doc.bias_angles(text) == len(nc.BIAS_ANGLES)
