"""1D textures: hand-computed lookups per wrap mode, NumPy vs OpenCL, loading and packing."""
from __future__ import annotations

import os
import re
from pathlib import Path

import numpy as np
import OpenImageIO as oiio
import pytest

from beamsl.base.diagnostics import BeamslError
from beamsl.base.paths import RUNTIME_DIR
from beamsl.renderer.texture import (WRAP_MODES, TextureSet, load_texture, texture_from_array,
                            wrap_code)
from cl_util import run_map, to_device

# Texels 1, 2, 3, 4 (red); green = 10 * red; blue = 5 - red.
FOUR = texture_from_array(np.array([[v, 10 * v, 5 - v] for v in (1.0, 2.0, 3.0, 4.0)]))

# s -> expected red per wrap mode, worked out from x = 4 s - 0.5 by hand.
HAND = {
    0.125: {"periodic": 1.0, "clamp": 1.0, "black": 1.0, "mirror": 1.0},  # texel 0 centre
    0.25: {"periodic": 1.5, "clamp": 1.5, "black": 1.5, "mirror": 1.5},
    0.375: {"periodic": 2.0, "clamp": 2.0, "black": 2.0, "mirror": 2.0},
    0.8: {"periodic": 3.7, "clamp": 3.7, "black": 3.7, "mirror": 3.7},
    0.0: {"periodic": 2.5, "clamp": 1.0, "black": 0.5, "mirror": 1.0},
    1.0: {"periodic": 2.5, "clamp": 4.0, "black": 2.0, "mirror": 4.0},
    -0.125: {"periodic": 4.0, "clamp": 1.0, "black": 0.0, "mirror": 1.0},
    1.25: {"periodic": 1.5, "clamp": 4.0, "black": 0.0, "mirror": 3.5},
    1.5: {"periodic": 2.5, "clamp": 4.0, "black": 0.0, "mirror": 2.5},
    -0.375: {"periodic": 3.0, "clamp": 1.0, "black": 0.0, "mirror": 2.0},
    2.125: {"periodic": 1.0, "clamp": 4.0, "black": 0.0, "mirror": 1.0},
    -1.875: {"periodic": 1.0, "clamp": 1.0, "black": 0.0, "mirror": 1.0},
    -1.125: {"periodic": 4.0, "clamp": 1.0, "black": 0.0, "mirror": 4.0},
    -0.625: {"periodic": 2.0, "clamp": 1.0, "black": 0.0, "mirror": 3.0},
}


def test_wrap_codes_match_runtime() -> None:
    src = (RUNTIME_DIR / "texture.cl").read_text()
    for name, code in WRAP_MODES.items():
        assert re.search(rf"#define BSL_WRAP_{name.upper()} {code}\b", src)
    assert wrap_code("mirror") == 3 and wrap_code(1) == 1
    with pytest.raises(BeamslError, match="wrap mode 'repeat'"):
        wrap_code("repeat")


@pytest.mark.parametrize("wrap", list(WRAP_MODES))
def test_hand_values(wrap: str) -> None:
    s = np.array(list(HAND))
    red = np.array([HAND[v][wrap] for v in HAND])
    got = FOUR.lookup(s, wrap)
    np.testing.assert_allclose(got[:, 0], red, atol=1e-12)
    np.testing.assert_allclose(got[:, 1], 10 * red, atol=1e-12)
    if wrap != "black":
        np.testing.assert_allclose(got[:, 2], 5 - red, atol=1e-12)


def test_one_texel_texture() -> None:
    one = texture_from_array([0.25])
    s = np.array([-3.0, 0.0, 0.3, 0.5, 1.0, 7.7])
    for wrap in ("periodic", "clamp", "mirror"):
        np.testing.assert_allclose(one.lookup(s, wrap), 0.25, atol=1e-15)
    np.testing.assert_allclose(one.lookup(np.array([0.0, 0.5, 0.75, 1.0, 2.0]), "black")[:, 1],
                               [0.125, 0.25, 0.1875, 0.125, 0.0], atol=1e-15)


def test_large_and_nonfinite_coordinates() -> None:
    # periodic: s and s + k agree; mirror: s and s + 2k agree
    s = np.array([0.1, 0.3, 0.77])
    np.testing.assert_allclose(FOUR.lookup(s + 1000, "periodic"), FOUR.lookup(s), atol=1e-9)
    np.testing.assert_allclose(FOUR.lookup(s - 1000, "mirror"), FOUR.lookup(s, "mirror"),
                               atol=1e-9)
    np.testing.assert_allclose(FOUR.lookup(2 - s, "mirror"), FOUR.lookup(s, "mirror"), atol=1e-9)
    nan = FOUR.lookup(np.array([np.nan, np.inf, -np.inf]), "clamp")[:, 0]
    np.testing.assert_array_equal(nan, [1.0, 4.0, 1.0])
    assert np.all(np.isfinite(FOUR.lookup(np.array([np.nan, np.inf]), "periodic")))


WIDTHS = (1, 4, 7, 64, 1000, 1024)


def _random_set() -> TextureSet:
    rng = np.random.default_rng(3)
    ts = TextureSet()
    for width in WIDTHS:
        tex = texture_from_array(rng.random((width, 3)))
        for wrap in WRAP_MODES:
            ts.add(tex, wrap)
    return ts


def test_texture_set_packing() -> None:
    ts = _random_set()
    assert len(ts) == 4 * len(WIDTHS)
    table = ts.table
    assert table.dtype == np.int32 and table.shape == (len(ts), 3)
    np.testing.assert_array_equal(table[:, 1], np.repeat(WIDTHS, 4))
    np.testing.assert_array_equal(table[:, 2], np.tile([0, 1, 2, 3], len(WIDTHS)))
    np.testing.assert_array_equal(table[:, 0], np.cumsum(np.r_[0, table[:-1, 1]]))
    assert ts.texels.dtype == np.float32 and ts.texels.size == 3 * table[:, 1].sum()
    for k in range(len(ts)):
        tex, code = ts.entry(k)
        off, width, _ = table[k]
        np.testing.assert_array_equal(ts.texels[3 * off:3 * (off + width)], tex.texels.ravel())
        assert ts.add(tex, code) == k
    assert TextureSet().texels.shape == (3,)
    with pytest.raises(BeamslError, match="texture index 24"):
        ts.entry(24)


@pytest.mark.parametrize("lanes,form", [(1, "v"), (1, "s"), (16, "v"), (16, "s")])
def test_opencl_matches_numpy(lanes: int, form: str) -> None:
    ts = _random_set()
    rng = np.random.default_rng(9)
    hand = np.array(list(HAND))
    s = np.concatenate([rng.uniform(-3, 4, 4000), rng.uniform(-1e4, 1e4, 500), hand,
                        [np.nan, np.inf, -np.inf, 0.0, -0.0, 1.0]]).astype(np.float32)
    buf = to_device(ts.texels)
    params = "__global const float* tex, int off, int wid, int wrap"
    body = "bsl_tex_$sfx(tex, off, wid, wrap, s, &r, &g, &b);"
    for k in range(len(ts)):
        off, wid, wrap = (np.int32(v) for v in ts.table[k])
        got = run_map(["texture.cl"], body, {"s": s}, ["r", "g", "b"], lanes=lanes, form=form,
                      params=params, param_values=(buf, off, wid, wrap))
        rgb = np.stack([got["r"], got["g"], got["b"]], axis=-1)
        assert np.abs(rgb - ts.lookup(k, s.astype(np.float64))).max() <= 1e-5, (k, wid, wrap)


def _write_oiio(path: Path, pixels: np.ndarray, fmt: str, colorspace: str | None = None) -> None:
    h, w, c = pixels.shape
    spec = oiio.ImageSpec(w, h, c, fmt)
    if colorspace:
        spec.attribute("oiio:ColorSpace", colorspace)
    out = oiio.ImageOutput.create(str(path))
    assert out.open(str(path), spec) and out.write_image(np.ascontiguousarray(pixels))
    out.close()


def _srgb_decode(v: np.ndarray) -> np.ndarray:
    return np.where(v <= 0.04045, v / 12.92, ((v + 0.055) / 1.055) ** 2.4)


def test_load_exr_and_png(tmp_path: Path) -> None:
    rng = np.random.default_rng(2)
    rgba = rng.random((3, 5, 4)).astype(np.float32)  # 3 rows: only row 0 is the texture
    _write_oiio(tmp_path / "ramp.exr", rgba, "float")
    tex = load_texture(tmp_path / "ramp.exr")
    np.testing.assert_array_equal(tex.texels, rgba[0, :, :3])
    assert tex.width == 5 and str(tmp_path / "ramp.exr") == tex.path

    codes = np.array([[[0, 64, 128], [188, 230, 255]]], dtype=np.uint8)
    _write_oiio(tmp_path / "ramp.png", codes, "uint8", "srgb_rec709_scene")
    tex = load_texture(tmp_path / "ramp.png")
    # OIIO's (OCIO's) sRGB decode is approximate to ~2.4e-5, far below one 8-bit step
    np.testing.assert_allclose(tex.texels, _srgb_decode(codes[0] / 255.0), atol=5e-5)

    grey = np.array([[[0.25], [0.5], [1.0]]], dtype=np.float32)
    _write_oiio(tmp_path / "grey.exr", grey, "half")
    tex = load_texture(tmp_path / "grey.exr")
    np.testing.assert_array_equal(tex.texels, np.repeat(grey[0], 3, axis=1))
    np.testing.assert_allclose(tex.lookup(0.5)[0], 0.5)


def test_cache_by_path_mtime_size(tmp_path: Path) -> None:
    p = tmp_path / "t.exr"
    _write_oiio(p, np.full((1, 2, 3), 0.5, np.float32), "float")
    a = load_texture(p)
    assert load_texture(str(p)) is a
    assert load_texture(tmp_path / "." / "t.exr") is a
    _write_oiio(p, np.full((1, 3, 3), 0.75, np.float32), "float")
    st = p.stat()
    os.utime(p, ns=(st.st_atime_ns, st.st_mtime_ns + 10**9))
    b = load_texture(p)
    assert b is not a and b.width == 3 and np.all(b.texels == 0.75)


def test_load_errors(tmp_path: Path) -> None:
    missing = tmp_path / "none.exr"
    with pytest.raises(BeamslError, match="not found") as e:
        load_texture(missing)
    assert e.value.where == str(missing)
    junk = tmp_path / "junk.png"
    junk.write_bytes(b"this is not a png")
    with pytest.raises(BeamslError) as e:
        load_texture(junk)
    assert e.value.where == str(junk)
    empty = tmp_path / "empty.exr"
    empty.write_bytes(b"")
    with pytest.raises(BeamslError) as e:
        load_texture(empty)
    assert e.value.where == str(empty)
    bad = np.ones((1, 4, 3), np.float32)
    bad[0, 2, 1] = np.nan
    _write_oiio(tmp_path / "nan.exr", bad, "float")
    with pytest.raises(BeamslError, match="texel 2 channel G is not finite") as e:
        load_texture(tmp_path / "nan.exr")
    assert "nan.exr" in str(e.value)
    with pytest.raises(BeamslError, match=r"\(W,\), \(W, 1\) or \(W, 3\)"):
        texture_from_array(np.zeros((0, 3)))
