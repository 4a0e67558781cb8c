"""Beam data: validation, segments, concat/subset and the .npz beam file."""
from __future__ import annotations

import os
import re
import zipfile
from pathlib import Path

import numpy as np
import pytest

from beamsl.base.diagnostics import BeamslError
from beamsl.renderer.beams import FORMAT, Beams, CurvedBeams, load_beams, save_beams

DOCS = Path(__file__).resolve().parent.parent / "docs" / "beam-file.md"


def straight(n: int = 5, seed: int = 0) -> Beams:
    rng = np.random.default_rng(seed)
    return Beams(rng.normal(size=(n, 3)) * 10, rng.normal(size=(n, 3)), rng.uniform(0, 5, n),
                 rng.uniform(0.1, 1, n), rng.uniform(0, 2, (n, 3)),
                 attributes={"age": rng.uniform(0, 9, n)})


def curved() -> CurvedBeams:
    verts = np.array([[0, 0, 0], [3, 0, 0], [3, 4, 0],          # curve 0: lengths 3, 4
                      [1, 1, 1], [1, 1, 1], [1, 1, 3]], float)  # curve 1: 0 (dropped), 2
    return CurvedBeams(verts, [0, 3, 6], radius=[1.0, 2.0, 3.0, 0.5, 0.5, 1.5],
                       power=np.arange(18.0).reshape(6, 3), attributes={"age": [7.0, 8.0]})


def test_construction_normalises_and_broadcasts() -> None:
    b = Beams([[0, 0, 0], [1, 2, 3]], [[0, 0, 2], [3, 0, 4]], [1, 2], 0.5, [1, 2])
    np.testing.assert_allclose(b.direction, [[0, 0, 1], [0.6, 0, 0.8]])
    np.testing.assert_array_equal(b.radius, [0.5, 0.5])
    np.testing.assert_array_equal(b.power, [[1, 1, 1], [2, 2, 2]])
    np.testing.assert_array_equal(b.beam_id, [0, 1])
    assert b.beam_id.dtype == np.int32 and len(b) == 2
    both = Beams([[0, 0, 0]], [[1, 0, 0]], [1], 1, [1], attributes={"age": [1]},
                 curves=curved())
    np.testing.assert_array_equal(both.curves.beam_id, [1, 2])
    assert len(both) == 3


@pytest.mark.parametrize("change, message", [
    (dict(start=[[0, 0, 0], [np.nan, 0, 0], [0, 0, 0]]), r"beam 1: 'start' is not finite \(nan\)"),
    (dict(direction=[[1, 0, 0], [1, 0, 0], [0, 0, 0]]), r"beam 2: 'direction' has zero length"),
    (dict(direction=[[1, 0, 0], [np.inf, 0, 0], [1, 0, 0]]), r"beam 1: 'direction' is not finite \(inf\)"),
    (dict(length=[1, -1, 1]), r"beam 1: 'length' must be >= 0 \(-1.0\)"),
    (dict(radius=[1, 1, 0]), r"beam 2: 'radius' must be > 0 \(0.0\)"),
    (dict(power=[[1, 1, 1], [1, -0.5, 1], [1, 1, 1]]), r"beam 1: 'power' must be >= 0 \(-0.5\)"),
    (dict(power=[[1, 1], [1, 1], [1, 1]]), r"'power' must have shape \(N, 3\) with N = 3"),
    (dict(length=[1, 1]), r"'length' must have shape \(N,\) with N = 3"),
    (dict(beam_id=[0, 1.5, 2]), r"beam 1: 'beam_id' must be a whole number"),
    (dict(beam_id=[0, 1, 2**40]), r"beam 2: 'beam_id' must be a whole number in the int32"),
    (dict(attributes={"age": [1, np.nan, 2]}), r"beam 1: 'attr_age' is not finite"),
    (dict(attributes={"not a name": [1, 2, 3]}), r"not an identifier"),
    (dict(start=[["a", "b", "c"]] * 3), r"'start' must hold numbers"),
])
def test_validation_names_field_and_index(change: dict, message: str) -> None:
    args = dict(start=np.zeros((3, 3)), direction=[[1, 0, 0]] * 3, length=[1, 1, 1],
                radius=[1, 1, 1], power=[1, 1, 1])
    args.update(change)
    with pytest.raises(BeamslError, match=message):
        Beams(**args)


@pytest.mark.parametrize("change, message", [
    (dict(offsets=[0, 1, 6]), r"curve 0: has 1 vertices; a curve needs at least 2"),
    (dict(offsets=[0, 3, 5]), r"end at the vertex count 6"),
    (dict(radius=[1, 1, 1, 1, -1, 1]), r"curve 1 vertex 4: 'curve_radius' must be > 0"),
    (dict(power=[1, 1, np.nan, 1, 1, 1]), r"curve 0 vertex 2: 'curve_power' is not finite"),
    (dict(vertices=np.where(np.arange(18).reshape(6, 3) == 16, np.inf, 1.0)),
     r"curve 1 vertex 5: 'curve_vertices' is not finite \(inf\)"),
    (dict(attributes={"age": [1.0]}), r"'curve_attr_age' must have shape \(N,\) with N = 2"),
])
def test_curve_validation(change: dict, message: str) -> None:
    args = dict(vertices=np.ones((6, 3)), offsets=[0, 3, 6], radius=1.0)
    args.update(change)
    with pytest.raises(BeamslError, match=message):
        CurvedBeams(**args)


def test_attribute_names_must_agree_between_straight_and_curved() -> None:
    with pytest.raises(BeamslError, match=r"attribute 'age' is given for the curved beams"):
        Beams([[0, 0, 0]], [[1, 0, 0]], [1], 1, [1], curves=curved())


def test_segments_of_straight_and_curved_beams() -> None:
    cam = np.array([1e4, -2e4, 3e4])
    b = Beams(cam + [[0.25, 0.5, 0.125]], [[0, 2, 0]], [4.0], [0.375], [[1, 2, 3]], [77],
              {"age": [5.0]}, curves=CurvedBeams(curved().vertices + cam, [0, 3, 6],
                                                 curved().radius, curved().power,
                                                 attributes={"age": [7.0, 8.0]}))
    s = b.segments(cam)
    assert len(s) == 4  # the straight beam, two segments of curve 0, one of curve 1
    for arr in (s.start, s.direction, s.length, s.radius, s.power, s.v0, s.total_length,
                s.beam_start, s.attributes["age"]):
        assert arr.dtype == np.float32
    assert s.beam_id.dtype == np.int32 and s.parent.dtype == np.int32
    # camera-relative positions are exact although the world values are large
    np.testing.assert_array_equal(s.start[0], [0.25, 0.5, 0.125])
    np.testing.assert_array_equal(s.start[1:], [[0, 0, 0], [3, 0, 0], [1, 1, 1]])
    np.testing.assert_array_equal(s.direction, [[0, 1, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]])
    np.testing.assert_array_equal(s.length, [4, 3, 4, 2])
    np.testing.assert_array_equal(s.v0, [0, 0, 3, 0])
    np.testing.assert_array_equal(s.total_length, [4, 7, 7, 2])
    np.testing.assert_array_equal(s.radius, [0.375, 1.5, 2.5, 1.0])
    np.testing.assert_array_equal(s.power[1:], [[1.5, 2.5, 3.5], [4.5, 5.5, 6.5], [13.5, 14.5, 15.5]])
    np.testing.assert_array_equal(s.beam_id, [77, 1, 1, 2])
    np.testing.assert_array_equal(s.parent, [0, 1, 1, 2])
    np.testing.assert_array_equal(s.attributes["age"], [5, 7, 7, 8])
    np.testing.assert_array_equal(s.beam_start[1:], [[0, 0, 0], [0, 0, 0], [1, 1, 1]])
    np.testing.assert_array_equal(s.camera_position, cam)


def test_segments_of_many_random_polylines_match_a_loop() -> None:
    rng = np.random.default_rng(4)
    counts = rng.integers(2, 9, 300)
    offsets = np.concatenate([[0], np.cumsum(counts)])
    verts = rng.normal(size=(offsets[-1], 3))
    verts[rng.random(len(verts)) < 0.1] = 0.0  # some repeated vertices: zero-length segments
    c = CurvedBeams(verts, offsets, rng.uniform(0.1, 1, len(verts)))
    s = Beams(curves=c).segments(np.zeros(3))
    expected_v0, expected_parent, first = [], [], []
    for k in range(len(counts)):
        arc = 0.0
        for j in range(offsets[k], offsets[k + 1] - 1):
            seg = np.linalg.norm(verts[j + 1] - verts[j])
            if seg > 0:
                expected_v0.append(arc)
                expected_parent.append(k)
                first.append(j)
            arc += seg
    first = np.array(first)
    np.testing.assert_allclose(s.v0, expected_v0, rtol=1e-6, atol=1e-6)
    np.testing.assert_array_equal(s.parent, expected_parent)
    np.testing.assert_allclose(s.start, verts[first], rtol=1e-6, atol=1e-7)
    np.testing.assert_allclose(s.start + s.direction * s.length[:, None], verts[first + 1],
                               rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(s.radius, 0.5 * (c.radius[first] + c.radius[first + 1]), rtol=1e-6)
    np.testing.assert_allclose(s.total_length, c.path_length()[s.parent], rtol=1e-6)
    np.testing.assert_allclose(np.linalg.norm(s.direction, axis=1), 1.0, rtol=1e-6)


def test_concat_and_subset() -> None:
    a = straight(3, seed=1)
    b = Beams(curves=curved())
    both = Beams.concat([a, b, straight(2, seed=2)])
    assert len(both) == 7 and both.n_straight == 5
    np.testing.assert_array_equal(both.start[:3], a.start)
    np.testing.assert_array_equal(both.curves.offsets, [0, 3, 6])
    sub = both.subset([6, 1, 5])
    assert sub.n_straight == 1 and len(sub.curves) == 2
    np.testing.assert_array_equal(sub.start[0], a.start[1])
    np.testing.assert_array_equal(sub.curves.vertices, curved().vertices[[3, 4, 5, 0, 1, 2]])
    np.testing.assert_array_equal(sub.curves.attributes["age"], [8.0, 7.0])
    mask = np.zeros(7, bool)
    mask[[0, 4]] = True
    assert len(both.subset(mask)) == 2
    with pytest.raises(BeamslError, match="out of range"):
        both.subset([7])
    with pytest.raises(BeamslError, match="cannot join"):
        Beams.concat([a, Beams([[0, 0, 0]], [[1, 0, 0]], [1], 1, [1])])


def test_file_round_trip(tmp_path: Path) -> None:
    b = Beams.concat([straight(4), Beams(curves=curved())])
    path = tmp_path / "beams.npz"
    save_beams(b, path)
    assert [p.name for p in tmp_path.iterdir()] == ["beams.npz"]  # no temporary left behind
    back = load_beams(path)
    for key in ("start", "direction", "length", "radius", "power", "beam_id"):
        np.testing.assert_array_equal(getattr(back, key), getattr(b, key))
    np.testing.assert_array_equal(back.attributes["age"], b.attributes["age"])
    for key in ("vertices", "offsets", "radius", "power", "beam_id"):
        np.testing.assert_array_equal(getattr(back.curves, key), getattr(b.curves, key))
    curves_only = tmp_path / "curves.npz"
    save_beams(Beams(curves=curved()), curves_only)
    assert len(load_beams(curves_only)) == 2


def write(path: Path, **arrays: object) -> Path:
    np.savez(path, **{k: np.asarray(v) for k, v in arrays.items()})
    return path


BASE = dict(format=FORMAT, start=[[0, 0, 0], [1, 1, 1]], direction=[[1, 0, 0], [0, 1, 0]],
            length=[1, 2], radius=0.5, power=[1, 2])


@pytest.mark.parametrize("change, message", [
    (dict(format=None), r"missing key 'format'"),
    (dict(format="beamsl-beams-2"), r"key 'format' is .*beamsl-beams-1"),
    (dict(colour=[1, 2]), r"unknown key 'colour'"),
    (dict(direction=None), r"missing key 'direction' \(needed with 'start'\)"),
    (dict(start=[[0, 0, 0], [np.nan, 1, 1]]), r"beam 1: 'start' is not finite \(nan\)"),
    (dict(length=["a", "b"]), r"key 'length' must hold numbers"),
    (dict(curve_radius=[1, 2]), r"key 'curve_radius' is given without 'curve_vertices'"),
    (dict(curve_vertices=np.zeros((2, 3))), r"missing key 'curve_offsets'"),
    (dict(curve_vertices=np.zeros((2, 3)), curve_offsets=[0, 2], radius=[1, 1]),
     r"missing key 'curve_radius'"),
    (dict(start=None, direction=None, length=None, power=None), r"'attr_age' is given without"),
])
def test_bad_files_name_file_and_key(tmp_path: Path, change: dict, message: str) -> None:
    arrays = dict(BASE, attr_age=[1, 2])
    arrays.update(change)
    path = write(tmp_path / "bad.npz", **{k: v for k, v in arrays.items() if v is not None})
    with pytest.raises(BeamslError, match=message) as info:
        load_beams(path)
    assert info.value.where == str(path)


def test_unreadable_files(tmp_path: Path) -> None:
    with pytest.raises(BeamslError, match="cannot read beam file") as info:
        load_beams(tmp_path / "missing.npz")
    assert info.value.where == str(tmp_path / "missing.npz")
    junk = tmp_path / "junk.npz"
    junk.write_bytes(b"this is not a zip archive at all")
    with pytest.raises(BeamslError, match="not a beamsl beam file"):
        load_beams(junk)
    npy = tmp_path / "array.npy"
    np.save(npy, np.zeros(3))
    with pytest.raises(BeamslError, match="expected an .npz archive"):
        load_beams(npy)
    # a damaged member: flip bytes inside the stored 'start' array
    good = write(tmp_path / "good.npz", **BASE)
    raw = bytearray(good.read_bytes())
    with zipfile.ZipFile(good) as z:
        info_start = z.getinfo("start.npy")
    h = info_start.header_offset
    name_len, extra_len = (int.from_bytes(raw[h + i:h + i + 2], "little") for i in (26, 28))
    at = h + 30 + name_len + extra_len + 12  # inside the .npy header of the member
    raw[at:at + 6] = b"XXXXXX"
    (tmp_path / "damaged.npz").write_bytes(bytes(raw))
    with pytest.raises(BeamslError, match=r"key 'start' cannot be read"):
        load_beams(tmp_path / "damaged.npz")


def test_failed_save_leaves_no_temporary(tmp_path: Path) -> None:
    target = tmp_path / "dir_in_the_way"
    target.mkdir()
    with pytest.raises(BeamslError, match="cannot write beam file"):
        save_beams(straight(2), target)
    assert [p.name for p in tmp_path.iterdir()] == ["dir_in_the_way"]
    with pytest.raises(BeamslError, match="cannot write beam file"):
        save_beams(straight(2), tmp_path / "no" / "such" / "folder.npz")


def test_the_documented_numpy_example_loads(tmp_path: Path) -> None:
    text = DOCS.read_text()
    code = re.search(r"## Writing a beam file with NumPy\s+```python\n(.*?)```", text, re.S).group(1)
    cwd = os.getcwd()
    os.chdir(tmp_path)
    try:
        exec(compile(code, str(DOCS), "exec"), {})
    finally:
        os.chdir(cwd)
    b = load_beams(tmp_path / "beams.npz")
    assert b.n_straight == 1000 and len(b.curves) == 2
    np.testing.assert_allclose(b.radius, 0.05)
    s = b.segments(np.zeros(3))
    assert len(s) == 1000 + 2 + 3 and s.attributes["age"].shape == (1005,)
