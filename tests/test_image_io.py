"""Image files: EXR round trips and metadata, sRGB 8-bit encoding, atomic writes, bad files."""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import OpenImageIO as oiio
import pytest

from beamsl.base import images
from beamsl.base.diagnostics import BeamslError
from beamsl.base.images import read_depth, read_image, write_image


def _pixels(h: int = 12, w: int = 17, scale: float = 10.0) -> np.ndarray:
    return (np.random.default_rng(1).normal(size=(h, w, 3)) * scale).astype(np.float32)


def _srgb_encode(v: np.ndarray) -> np.ndarray:
    v = np.clip(v, 0.0, 1.0)
    return np.where(v <= 0.0031308, 12.92 * v, 1.055 * v ** (1 / 2.4) - 0.055)


def _srgb_decode(v: np.ndarray) -> np.ndarray:
    return np.where(v <= 0.04045, v / 12.92, ((v + 0.055) / 1.055) ** 2.4)


def _raw(path: Path) -> tuple[np.ndarray, oiio.ImageSpec]:
    inp = oiio.ImageInput.open(str(path))
    assert inp is not None, oiio.geterror()
    spec = inp.spec()
    data = inp.read_image(spec.format)
    inp.close()
    return data, spec


def _leftovers(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if ".tmp" in p.name)


def test_exr_float_round_trip_is_exact(tmp_path: Path) -> None:
    a = _pixels()
    a[0, 0] = [1e-30, -3e30, 65505.0]
    write_image(tmp_path / "f.exr", a, dtype="float")
    b = read_image(tmp_path / "f.exr")
    assert b.dtype == np.float32 and b.shape == a.shape
    np.testing.assert_array_equal(b, a)
    raw, spec = _raw(tmp_path / "f.exr")
    assert spec.format == oiio.FLOAT and list(spec.channelnames) == ["R", "G", "B"]


def test_exr_half_round_trip(tmp_path: Path) -> None:
    a = _pixels(scale=100.0)
    write_image(tmp_path / "h.exr", a)
    b = read_image(tmp_path / "h.exr")
    np.testing.assert_array_equal(b, a.astype(np.float16).astype(np.float32))
    assert np.all(np.abs(b - a) <= np.abs(a) * 2.0**-11 + 2.0**-25)
    assert _raw(tmp_path / "h.exr")[1].format == oiio.HALF
    with pytest.raises(BeamslError, match="overflows half precision"):
        write_image(tmp_path / "big.exr", np.full((1, 1, 3), 70000.0, np.float32))
    assert not (tmp_path / "big.exr").exists()


def test_metadata_read_back(tmp_path: Path) -> None:
    meta = {"frame": 12, "exposure": 0.5, "shader": "smoke.bsl", "flag": True}
    write_image(tmp_path / "m.exr", _pixels(), metadata=meta)
    spec = _raw(tmp_path / "m.exr")[1]
    assert spec.getattribute("beamsl:frame") == 12
    assert spec.getattribute("beamsl:exposure") == 0.5
    assert spec.getattribute("beamsl:shader") == "smoke.bsl"
    assert spec.getattribute("beamsl:flag") == 1
    write_image(tmp_path / "m.png", _pixels(), metadata={"frame": 12})
    assert _raw(tmp_path / "m.png")[1].getattribute("beamsl:frame") == "12"
    with pytest.raises(BeamslError, match="'bad' has unsupported type list"):
        write_image(tmp_path / "x.exr", _pixels(), metadata={"bad": [1, 2]})


def test_png_is_srgb_encoded_and_clamped(tmp_path: Path) -> None:
    lin = np.array([[[0.5, 0.0, 1.0], [2.0, -1.0, 0.2159], [0.001, 0.05, 0.9]]], np.float32)
    write_image(tmp_path / "s.png", lin)
    codes, spec = _raw(tmp_path / "s.png")
    assert spec.format == oiio.UINT8 and codes.shape == (1, 3, 3)
    assert codes[0, 0, 0] == 188  # linear 0.5 -> sRGB 0.7354 -> 187.5 -> 188
    np.testing.assert_array_equal(codes[0, :2], [[188, 0, 255], [255, 0, 128]])
    want = np.round(_srgb_encode(lin.astype(np.float64)) * 255)
    assert np.abs(codes.astype(int) - want).max() <= 1
    back = read_image(tmp_path / "s.png")  # decoded to linear again
    # OCIO's decode is within 2.4e-5 of the formula, far below one 8-bit step
    np.testing.assert_allclose(back, _srgb_decode(codes / 255.0), atol=5e-5)


@pytest.mark.parametrize("name", ["j.jpg", "t.tif", "t.tiff", "j.JPEG"])
def test_other_8bit_formats(tmp_path: Path, name: str) -> None:
    lin = np.full((8, 8, 3), 0.5, np.float32)
    write_image(tmp_path / name, lin)
    codes, spec = _raw(tmp_path / name)
    assert spec.format == oiio.UINT8
    assert abs(int(codes[4, 4, 0]) - 188) <= 1
    np.testing.assert_allclose(read_image(tmp_path / name), 0.5, atol=5e-3)


def test_single_channel_and_channel_selection(tmp_path: Path) -> None:
    depth = np.arange(12, dtype=np.float32).reshape(3, 4)
    write_image(tmp_path / "d.exr", depth, dtype="float")
    assert read_image(tmp_path / "d.exr").shape == (3, 4, 1)
    np.testing.assert_array_equal(read_depth(tmp_path / "d.exr"), depth)
    a = _pixels()
    write_image(tmp_path / "c.exr", a, dtype="float")
    np.testing.assert_array_equal(read_image(tmp_path / "c.exr", ["B", 0]), a[:, :, [2, 0]])
    with pytest.raises(BeamslError, match="no channel 'Z'"):
        read_image(tmp_path / "c.exr", ["Z"])
    with pytest.raises(BeamslError, match="out of range"):
        read_image(tmp_path / "c.exr", [3])


def test_read_depth_prefers_z_and_checks_values(tmp_path: Path) -> None:
    rgbz = np.zeros((2, 3, 4), np.float32)
    rgbz[..., 3] = [[1, 2, 3], [4, np.inf, 6]]
    spec = oiio.ImageSpec(3, 2, 4, "float")
    spec.channelnames = ("R", "G", "B", "Z")
    out = oiio.ImageOutput.create(str(tmp_path / "z.exr"))
    assert out.open(str(tmp_path / "z.exr"), spec) and out.write_image(rgbz)
    out.close()
    np.testing.assert_array_equal(read_depth(tmp_path / "z.exr"), rgbz[..., 3])
    bad = np.ones((2, 3), np.float32)
    bad[1, 2] = -1.0
    write_image(tmp_path / "neg.exr", bad, dtype="float")
    with pytest.raises(BeamslError, match=r"row 1, column 2\) = -1") as e:
        read_depth(tmp_path / "neg.exr")
    assert e.value.where == str(tmp_path / "neg.exr")


def test_nonfinite_pixels(tmp_path: Path) -> None:
    a = _pixels()
    a[3, 5, 1] = np.nan
    a[4, 0, 0] = np.inf
    with pytest.raises(BeamslError, match=r"2 non-finite .*\(row 3, column 5\), channel 1") as e:
        write_image(tmp_path / "n.exr", a)
    assert e.value.where == str(tmp_path / "n.exr")
    assert not (tmp_path / "n.exr").exists()
    write_image(tmp_path / "n.exr", a, dtype="float", allow_nonfinite=True)
    b = read_image(tmp_path / "n.exr")
    assert np.isnan(b[3, 5, 1]) and b[4, 0, 0] == np.inf
    write_image(tmp_path / "n.png", a, allow_nonfinite=True)
    codes = _raw(tmp_path / "n.png")[0]
    assert codes[3, 5, 1] == 0 and codes[4, 0, 0] == 255


def test_bad_arguments(tmp_path: Path) -> None:
    with pytest.raises(BeamslError, match="unknown image extension '.bmpx'"):
        write_image(tmp_path / "a.bmpx", _pixels())
    with pytest.raises(BeamslError, match="unknown image extension"):
        write_image(tmp_path / "noext", _pixels())
    with pytest.raises(BeamslError, match="dtype must be 'half' or 'float'"):
        write_image(tmp_path / "a.exr", _pixels(), dtype="double")
    with pytest.raises(BeamslError, match=r"got shape \(4, 4, 2\)"):
        write_image(tmp_path / "a.exr", np.zeros((4, 4, 2)))
    assert list(tmp_path.iterdir()) == []


def test_failed_writes_leave_existing_file_intact(tmp_path: Path,
                                                   monkeypatch: pytest.MonkeyPatch) -> None:
    target = tmp_path / "keep.exr"
    write_image(target, np.full((4, 4, 3), 0.25, np.float32))
    before = target.read_bytes()
    bad = np.full((4, 4, 3), np.nan, np.float32)
    with pytest.raises(BeamslError):
        write_image(target, bad)
    with pytest.raises(BeamslError):
        write_image(target, _pixels(), metadata={"x": object()})

    def broken_replace(src: object, dst: object) -> None:
        raise OSError("disk full (simulated)")
    monkeypatch.setattr(images.os, "replace", broken_replace)
    with pytest.raises(BeamslError, match="disk full") as e:
        write_image(target, _pixels())
    assert e.value.where == str(target)
    monkeypatch.undo()
    assert target.read_bytes() == before
    assert _leftovers(tmp_path) == []
    (tmp_path / "adir.exr").mkdir()
    with pytest.raises(BeamslError, match="cannot write image"):
        write_image(tmp_path / "adir.exr", _pixels())
    assert (tmp_path / "adir.exr").is_dir() and _leftovers(tmp_path) == []


@pytest.mark.skipif(os.geteuid() == 0, reason="root ignores directory permissions")
def test_read_only_directory(tmp_path: Path) -> None:
    target = tmp_path / "keep.png"
    write_image(target, np.full((2, 2, 3), 0.5, np.float32))
    before = target.read_bytes()
    tmp_path.chmod(0o555)
    try:
        with pytest.raises(BeamslError, match="cannot write image"):
            write_image(target, np.zeros((2, 2, 3), np.float32))
    finally:
        tmp_path.chmod(0o755)
    assert target.read_bytes() == before and _leftovers(tmp_path) == []


def test_bad_files_are_errors_naming_the_path(tmp_path: Path) -> None:
    missing = tmp_path / "missing.exr"
    with pytest.raises(BeamslError, match="not found") as e:
        read_image(missing)
    assert e.value.where == str(missing)
    junk = tmp_path / "junk.png"
    junk.write_bytes(b"\x89PNG\r\n\x1a\n" + b"garbage" * 10)
    with pytest.raises(BeamslError, match="cannot read image") as e:
        read_image(junk)
    assert e.value.where == str(junk)
    write_image(tmp_path / "whole.exr", _pixels(64, 64), dtype="float")
    data = (tmp_path / "whole.exr").read_bytes()
    cut = tmp_path / "cut.exr"
    cut.write_bytes(data[: len(data) // 2])
    with pytest.raises(BeamslError) as e:
        read_image(cut)
    assert e.value.where == str(cut)
    with pytest.raises(BeamslError, match="directory"):
        read_depth(tmp_path)


def test_refusals_name_the_cli_flag_and_the_python_argument(tmp_path: Path) -> None:
    with pytest.raises(BeamslError) as e:
        write_image(tmp_path / "big.exr", np.full((2, 2, 3), 7e4, np.float32))
    assert "--float" in e.value.message and "dtype='float'" in e.value.message
    nan = np.zeros((2, 2, 3), np.float32)
    nan[1, 0, 2] = np.nan
    with pytest.raises(BeamslError) as e:
        write_image(tmp_path / "nan.exr", nan)
    assert "--debugnan" in e.value.message and "allow_nonfinite=True" in e.value.message
    assert "pass " not in e.value.message and _leftovers(tmp_path) == []


@pytest.mark.parametrize("name", ["strips.exr", "strips.png", "strips.tif"])
def test_strip_by_strip_writes_match_a_whole_image_write(tmp_path: Path, name: str) -> None:
    # heights that are not a multiple of the strip height, and one shorter than a strip
    for h in (images.WRITE_ROWS * 2 + 5, 3):
        a = _pixels(h, 19, 0.4) + 0.5
        write_image(tmp_path / name, a, dtype="float")
        ref = tmp_path / f"ref{Path(name).suffix}"
        spec = images._spec(19, h, 3, "float" if name.endswith(".exr") else "uint8", None,
                              str(ref))
        pixels = a
        if not name.endswith(".exr"):
            pixels = images.encode_srgb(a, False, str(ref))
            spec.attribute("oiio:ColorSpace", images.SRGB_SPACE)
        out = oiio.ImageOutput.create(str(ref))
        assert out.open(str(ref), spec) and out.write_image(pixels) and out.close()
        np.testing.assert_array_equal(read_image(tmp_path / name), read_image(ref))
    assert _leftovers(tmp_path) == []
