"""Splines: hand-computed values per basis, monotone no-overshoot, NumPy vs OpenCL."""
from __future__ import annotations

import re

import numpy as np
import pytest

from beamsl.base.diagnostics import BeamslError
from beamsl.base.paths import RUNTIME_DIR
from beamsl.lang.spline import BASES, min_knots, spline
from cl_util import run_map, to_device

KNOTS = [0.0, 1.0, 4.0, 2.0, 3.0, 10.0]  # 3 segments; t = 0, 1/3, 2/3, 1 at knots 1..4
T = [0.0, 1 / 6, 1 / 3, 0.5, 2 / 3, 5 / 6, 1.0]  # segment starts and midpoints

# Worked by hand.  Catmull-Rom midpoint: (-p0 + 9 p1 + 9 p2 - p3) / 16.  B-spline: segment
# start (p0 + 4 p1 + p2) / 6, midpoint (p0 + 23 p1 + 23 p2 + p3) / 48, end (p1 + 4 p2 + p3) / 6.
# Monotone midpoint: (p1 + p2) / 2 + (m1 - m2) / 8 with tangents m = 2 d0 d1 / (d0 + d1), or 0
# across a sign change (segment 0: m1 = 1.5, m2 = 0; segment 1: 0, 0; segment 2: 0, 1.75).
HAND = {
    "catmull-rom": [1.0, 43 / 16, 4.0, 50 / 16, 2.0, 31 / 16, 3.0],
    "linear": [1.0, 2.5, 4.0, 3.0, 2.0, 2.5, 3.0],
    "constant": [1.0, 1.0, 4.0, 4.0, 2.0, 2.0, 2.0],
    "bspline": [8 / 6, 117 / 48, 19 / 6, 142 / 48, 15 / 6, 129 / 48, 4.0],
    "monotone-cubic": [1.0, 2.6875, 4.0, 3.0, 2.0, 2.28125, 3.0],
}


def test_codes_match_runtime_and_counts() -> None:
    src = (RUNTIME_DIR / "spline.cl").read_text()
    for name, code in BASES.items():
        macro = name.upper().replace("-", "_")
        assert re.search(rf"#define BSL_SPLINE_{macro} {code}\b", src), name
        assert min_knots(name) == 4
    with pytest.raises(BeamslError, match="needs at least 4 knots, got 3"):
        spline("linear", 0.5, [0.0, 1.0, 2.0])
    with pytest.raises(BeamslError, match="unknown spline basis 'hermite'"):
        spline("hermite", 0.5, KNOTS)
    with pytest.raises(BeamslError, match="flat sequence"):
        spline("linear", 0.5, np.zeros((4, 3)))


@pytest.mark.parametrize("basis", list(BASES))
def test_hand_values(basis: str) -> None:
    np.testing.assert_allclose(spline(basis, np.array(T), KNOTS), HAND[basis], atol=1e-12)
    ends = spline(basis, np.array([-1.0, 2.0, np.nan]), KNOTS)  # clamped; NaN reads as 0
    np.testing.assert_allclose(ends, [HAND[basis][0], HAND[basis][-1], HAND[basis][0]])
    assert spline(basis, np.zeros((2, 3)), KNOTS).shape == (2, 3)


def test_four_knots_is_one_segment() -> None:
    k = [5.0, 1.0, 3.0, -7.0]
    t = np.array([0.0, 0.5, 1.0])
    np.testing.assert_allclose(spline("catmull-rom", t, k), [1.0, (-5 + 9 + 27 + 7) / 16, 3.0])
    np.testing.assert_allclose(spline("linear", t, k), [1.0, 2.0, 3.0])
    np.testing.assert_allclose(spline("constant", t, k), [1.0, 1.0, 1.0])


def test_monotone_cubic_never_overshoots() -> None:
    rng = np.random.default_rng(6)
    t = np.linspace(0.0, 1.0, 20001)
    overshoot_seen = False
    for _ in range(50):
        steps = rng.choice([0.0, 0.01, 1.0, 30.0], size=11) * rng.random(11)
        knots = np.cumsum(steps)
        mono = spline("monotone-cubic", t, knots)
        assert np.all(np.diff(mono) >= -1e-12)
        assert knots[1] - 1e-12 <= mono.min() and mono.max() <= knots[-2] + 1e-12
        cr = spline("catmull-rom", t, knots)
        overshoot_seen |= bool(np.any(np.diff(cr) < -1e-9))
        # on arbitrary knots every segment stays between its own two knots
        wild = rng.normal(size=9)
        w = spline("monotone-cubic", t, wild)
        seg = np.minimum(np.floor(t * 6), 5).astype(int)
        lo = np.minimum(wild[seg + 1], wild[seg + 2])
        hi = np.maximum(wild[seg + 1], wild[seg + 2])
        assert np.all((w >= lo - 1e-12) & (w <= hi + 1e-12))
    assert overshoot_seen  # the data are hard enough to make Catmull-Rom overshoot


def _literal(knots: np.ndarray) -> str:
    return ", ".join(f"{float(v)!r}f" for v in knots)


@pytest.mark.parametrize("lanes,form", [(1, "v"), (1, "s"), (16, "v"), (16, "s")])
@pytest.mark.parametrize("count", [4, 9])
def test_opencl_matches_numpy(lanes: int, form: str, count: int) -> None:
    rng = np.random.default_rng(count)
    knots = rng.uniform(-2.0, 2.0, count).astype(np.float32)
    t = np.concatenate([rng.uniform(-0.2, 1.2, 20000), np.array(T),
                        [0.0, 1.0, np.nan, np.inf, -np.inf]]).astype(np.float32)
    calls = []
    for name, code in BASES.items():
        o = name.replace("-", "_")
        calls += [f"p_{o} = bsl_spline_$sfx({code}, t, kn, {count});",
                  f"c_{o} = bsl_spline_c_$sfx({code}, t, kc, {count});",
                  f"g_{o} = bsl_spline_g_$sfx({code}, t, kg, {count});"]
    body = f"const float kn[] = {{{_literal(knots)}}}; " + " ".join(calls)
    outs = [f"{a}_{n.replace('-', '_')}" for n in BASES for a in "pcg"]
    buf = to_device(knots)
    got = run_map(["spline.cl"], body, {"t": t}, outs, lanes=lanes, form=form,
                  params="__constant const float* kc, __global const float* kg",
                  param_values=(buf, buf))
    for name in BASES:
        ref = spline(name, t.astype(np.float64), knots.astype(np.float64))
        for a in "pcg":
            err = np.abs(got[f"{a}_{name.replace('-', '_')}"] - ref).max()
            assert err <= 1e-5, (name, a, err)


def test_opencl_rejects_short_knots_with_nan() -> None:
    body = "const float kn[] = {1.0f, 2.0f, 3.0f}; o = bsl_spline_$sfx(2, t, kn, 3);"
    got = run_map(["spline.cl"], body, {"t": np.array([0.5], np.float32)}, ["o"],
                  lanes=1, form="s")
    assert np.isnan(got["o"][0])
