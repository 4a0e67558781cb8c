"""Noise, cell noise and hashes: hand-computed values, ranges, and NumPy vs OpenCL agreement."""
from __future__ import annotations

import numpy as np
import pytest

from beamsl.lang import noise as nz
from cl_util import run_map, to_device

M32 = 0xFFFFFFFF

# Ken Perlin's improved-noise gradient table, indexed by 4 hash bits.
PERLIN_GRADS = [(1, 1, 0), (-1, 1, 0), (1, -1, 0), (-1, -1, 0), (1, 0, 1), (-1, 0, 1),
                (1, 0, -1), (-1, 0, -1), (0, 1, 1), (0, -1, 1), (0, 1, -1), (0, -1, -1),
                (1, 1, 0), (0, -1, 1), (-1, 1, 0), (0, -1, -1)]


def lowbias_py(x: int) -> int:
    x &= M32
    x ^= x >> 16
    x = (x * 0x7FEB352D) & M32
    x ^= x >> 15
    x = (x * 0x846CA68B) & M32
    x ^= x >> 16
    return x


def unit_py(h: int) -> float:
    return (h >> 8) / 16777216.0


def grad1_py(k: int) -> int:
    b = lowbias_py(k + nz.SEED_NOISE1) >> 28
    g = 1 + (b & 7)
    return -g if b & 8 else g


def corner_hash3_py(ix: int, iy: int, iz: int) -> int:
    return lowbias_py(ix + lowbias_py(iy + lowbias_py(iz + nz.SEED_NOISE3)))


def test_lowbias32_matches_python_integers() -> None:
    rng = np.random.default_rng(11)
    xs = [0, 1, 2, 0x7FFFFFFF, 0x80000000, M32] + [int(v) for v in rng.integers(0, 2**32, 500)]
    got = nz.lowbias32(np.array(xs, dtype=np.uint32))
    assert [int(v) for v in got] == [lowbias_py(x) for x in xs]


def test_hashes_by_hand() -> None:
    ids = [0, 1, 7, -1, -123456, 2**31 - 1, -2**31]
    for i in ids:
        assert nz.hash1(i) == unit_py(lowbias_py(i + nz.SEED_HASH1))
        for j in (0, 1, -5):
            want = unit_py(lowbias_py(i + lowbias_py(j + nz.SEED_HASH2)))
            assert nz.hash2(i, j) == want
            for k in (0, 3, -9):
                want3 = unit_py(lowbias_py(i + lowbias_py(j + lowbias_py(k + nz.SEED_HASH3))))
                assert nz.hash3(i, j, k) == want3
    # ints wrap modulo 2**32, like uint arithmetic on the device
    assert nz.hash1(2**32 + 5) == nz.hash1(5)
    h = nz.hash1(np.arange(100000))
    assert 0.0 <= h.min() and h.max() < 1.0
    assert abs(h.mean() - 0.5) < 0.005
    assert abs(np.corrcoef(h, nz.hash2(np.arange(100000), 1))[0, 1]) < 0.01


def test_cellnoise_by_hand_and_constant_on_cells() -> None:
    for k in (-3, -1, 0, 2, 9999):
        want1 = unit_py(lowbias_py(k + nz.SEED_CELL1))
        for frac in (0.0, 0.25, 0.999):
            assert nz.cellnoise1(k + frac) == want1
    for (i, j, k) in [(0, 0, 0), (-1, 2, 5), (7, -8, -9)]:
        want3 = unit_py(lowbias_py(i + lowbias_py(j + lowbias_py(k + nz.SEED_CELL3))))
        assert nz.cellnoise3(i + 0.5, j + 0.1, k + 0.9) == want3
        assert nz.cellnoise3(i, j, k) == want3
    c = nz.cellnoise1(np.arange(200000) + 0.5)
    assert 0.0 <= c.min() and c.max() < 1.0
    assert abs(c.mean() - 0.5) < 0.005


def test_gradient_noise_by_hand() -> None:
    ks = np.arange(-20, 21)
    assert np.all(nz.snoise1(ks.astype(float)) == 0.0)
    for k in ks:
        # At a cell centre fade = 1/2: the mean of g0 * 0.5 and g1 * -0.5.
        want = nz.NOISE1_SCALE * (grad1_py(k) - grad1_py(k + 1)) / 4.0
        assert nz.snoise1(k + 0.5) == pytest.approx(want, abs=1e-15)
        # The slope at a lattice point is the scaled gradient (fade'(0) = 0).
        h = 1e-6
        slope = (nz.snoise1(k + h) - nz.snoise1(k - h)) / (2 * h)
        assert slope == pytest.approx(nz.NOISE1_SCALE * grad1_py(k), abs=1e-5)
    lattice = np.array([[0, 0, 0], [-3, 4, 5], [100, -7, 2]], dtype=float)
    assert np.all(nz.snoise3(*lattice.T) == 0.0)
    for ix, iy, iz in [(0, 0, 0), (-3, 4, 5), (100, -7, 2)]:
        total = 0.0
        for a in (0, 1):
            for b in (0, 1):
                for c in (0, 1):
                    g = PERLIN_GRADS[corner_hash3_py(ix + a, iy + b, iz + c) >> 28]
                    d = (0.5 - a, 0.5 - b, 0.5 - c)
                    total += sum(gi * di for gi, di in zip(g, d)) / 8.0
        got = nz.snoise3(ix + 0.5, iy + 0.5, iz + 0.5)
        assert got == pytest.approx(nz.NOISE3_SCALE * total, abs=1e-15)


def test_1d_extremes_are_reached_exactly() -> None:
    ks = np.arange(0, 20000)
    g0 = np.array([grad1_py(int(k)) for k in ks])
    g1 = np.roll(g0, -1)
    top = ks[:-1][(g0[:-1] == 8) & (g1[:-1] == -8)][0]
    bottom = ks[:-1][(g0[:-1] == -8) & (g1[:-1] == 8)][0]
    assert nz.noise1(top + 0.5) == pytest.approx(0.99995, abs=1e-12)
    assert nz.noise1(bottom + 0.5) == pytest.approx(0.00005, abs=1e-12)


def test_ranges_over_a_million_samples() -> None:
    rng = np.random.default_rng(5)
    n1 = nz.noise1(rng.uniform(-1e4, 1e4, 10**6))
    assert 0.0 <= n1.min() < 0.001 and 0.999 < n1.max() <= 1.0
    n3 = nz.noise3(*rng.uniform(-100, 100, (3, 10**6)))
    assert 0.0 <= n3.min() < 0.06 and 0.92 < n3.max() <= 1.0
    assert abs(n3.mean() - 0.5) < 0.005 and 0.1 < n3.std() < 0.2


def test_3d_supremum_constant() -> None:
    """Sup over the cell of the best-gradient bound: sum of the two largest |d| per corner."""
    def bound(f: np.ndarray) -> np.ndarray:
        u = f * f * f * (f * (f * 6 - 15) + 10)
        total = np.zeros(f.shape[:-1])
        for corner in np.ndindex(2, 2, 2):
            c = np.array(corner)
            d = np.sort(np.abs(f - c), axis=-1)
            w = np.prod(np.where(c == 1, u, 1 - u), axis=-1)
            total += w * (d[..., 1] + d[..., 2])
        return total
    g = np.linspace(0.3, 0.7, 81)
    grid = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1)
    assert bound(grid).max() <= nz.NOISE3_SUP + 1e-9
    assert bound(np.array([0.35525669, 0.48149221, 0.5])) == pytest.approx(nz.NOISE3_SUP, abs=1e-9)


NOISE_BODY = ("n1 = bsl_noise1_$sfx(x); s1 = bsl_snoise1_$sfx(x); n3 = bsl_noise3_$sfx(x, y, z); "
              "s3 = bsl_snoise3_$sfx(x, y, z); c1 = bsl_cellnoise1_$sfx(x); "
              "c3 = bsl_cellnoise3_$sfx(x, y, z); h1 = bsl_hash1_$sfx(i); "
              "h2 = bsl_hash2_$sfx(i, j); h3 = bsl_hash3_$sfx(j, i, j + 7);")
NOISE_OUTS = ["n1", "s1", "n3", "s3", "c1", "c3", "h1", "h2", "h3"]


def _inputs(n: int) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(21)
    x = rng.uniform(-1e4, 1e4, n)
    x[: n // 4] = rng.uniform(-3, 3, n // 4)
    x[:16] = [0, 1, -1, 0.5, -0.5, 1e4, -1e4, 2.0**24, -(2.0**24), 3e9, -3e9, 1e-30, -1e-30,
              0.999999, -0.999999, 16777215.0]
    return {
        "x": x.astype(np.float32),
        "y": rng.uniform(-1e4, 1e4, n).astype(np.float32),
        "z": rng.uniform(-50, 50, n).astype(np.float32),
        "i": rng.integers(-2**31, 2**31, n, dtype=np.int64).astype(np.int32),
        "j": rng.integers(-4, 4, n).astype(np.int32),
    }


def _reference(a: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    x, y, z, i, j = (a[k].astype(np.float64) if a[k].dtype.kind == "f" else a[k] for k in "xyzij")
    return {"n1": nz.noise1(x), "s1": nz.snoise1(x), "n3": nz.noise3(x, y, z),
            "s3": nz.snoise3(x, y, z), "c1": nz.cellnoise1(x), "c3": nz.cellnoise3(x, y, z),
            "h1": nz.hash1(i), "h2": nz.hash2(i, j), "h3": nz.hash3(j, i, j + 7)}


@pytest.mark.parametrize("lanes,form", [(1, "v"), (1, "s"), (4, "v"), (16, "v"), (16, "s")])
def test_opencl_matches_numpy(lanes: int, form: str) -> None:
    a = _inputs(50000)
    got = run_map(["noise.cl"], NOISE_BODY, a, NOISE_OUTS, lanes=lanes, form=form)
    ref = _reference(a)
    for name in ("n1", "s1", "n3", "s3"):
        assert np.abs(got[name] - ref[name]).max() <= 1e-5, name
    for name in ("c1", "c3", "h1", "h2", "h3"):
        assert np.array_equal(got[name], ref[name]), name


def test_opencl_ranges_and_nonfinite() -> None:
    rng = np.random.default_rng(8)
    n = 10**6
    a = {"x": rng.uniform(-1e4, 1e4, n).astype(np.float32),
         "y": rng.uniform(-100, 100, n).astype(np.float32),
         "z": rng.uniform(-100, 100, n).astype(np.float32)}
    got = run_map(["noise.cl"], "n1 = bsl_noise1_v(x); n3 = bsl_noise3_v(x, y, z);", a,
                  ["n1", "n3"], lanes=16, form="v")
    assert 0.0 <= got["n1"].min() < 0.001 and 0.999 < got["n1"].max() <= 1.0
    assert 0.0 <= got["n3"].min() < 0.06 and 0.92 < got["n3"].max() <= 1.0
    special = np.array([np.nan, np.inf, -np.inf, 0.5], dtype=np.float32)
    b = {"x": special, "y": special[::-1].copy(), "z": np.zeros(4, np.float32),
         "i": np.zeros(4, np.int32), "j": np.zeros(4, np.int32)}
    got = run_map(["noise.cl"], NOISE_BODY, b, NOISE_OUTS, lanes=4, form="v")
    ref = _reference(b)
    assert np.array_equal(np.isnan(got["n1"]), [True, True, True, False])
    assert np.all(np.isnan(got["s3"]))
    for name in NOISE_OUTS:
        np.testing.assert_allclose(got[name], ref[name], atol=1e-6, equal_nan=True)


def test_float64_inputs_at_1e4() -> None:
    """The device sees float32 coordinates: for float64 inputs up to 1e4 (ulp/2 <= 4.9e-4)
    the NumPy value of x and the device value of float32(x) differ by at most
    L * |x - float32(x)| with L = 2.7, the largest slope of snoise1 (10.78 * 0.249975)."""
    rng = np.random.default_rng(4)
    x = rng.uniform(-1e4, 1e4, 20000)
    x32 = x.astype(np.float32)
    got = run_map(["noise.cl"], "s1 = bsl_snoise1_v(x);", {"x": x32}, ["s1"], lanes=16, form="v")
    err = np.abs(got["s1"] - nz.snoise1(x))
    bound = 2.7 * np.abs(x - x32.astype(np.float64)) + 1e-6
    assert np.all(err <= bound)
    assert err.max() <= 1.5e-3


@pytest.mark.parametrize("lanes", [1, 4, 8, 16])
def test_library_files_compile_together(lanes: int) -> None:
    """noise.cl, texture.cl and spline.cl share one program without name clashes."""
    body = ("const float kn[] = {0.0f, 1.0f, 2.0f, 3.0f}; $F r, g, b; "
            "bsl_tex_v(tex, 0, 1, 0, x, &r, &g, &b); "
            "o = r + bsl_spline_v(0, x, kn, 4) + bsl_noise3_v(x, x, x);")
    x = np.linspace(0.0, 1.0, 64, dtype=np.float32)
    got = run_map(["noise.cl", "texture.cl", "spline.cl"], body, {"x": x}, ["o"], lanes=lanes,
                  form="v", params="__global const float* tex",
                  param_values=(to_device(np.array([0.5, 0.5, 0.5], np.float32)),))
    want = 0.5 + (1.0 + x) + nz.noise3(x, x, x)  # grey texel; Catmull-Rom on a line
    assert np.abs(got["o"] - want).max() <= 1e-5
