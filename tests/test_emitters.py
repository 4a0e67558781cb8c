"""Emitters for procedural beam generators (beamsl/generation/emitters.py) and the curve
and point files they read (beamsl/generation/curve_files.py): area and arc-length
stratification, exact positions, tangents, normals and interpolated widths, determinism,
OBJ/USD/JSON/CSV readers with their error locations, confinement, and scene specs."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from beamsl.base.diagnostics import BeamslError
from beamsl.base.inputs import OUTSIDE, UNCONFINED, FileAccess
from beamsl.generation.curve_files import CUBIC_SAMPLES, load_curves, load_points
from beamsl.generation.emitters import (CurveEmitter, MeshEmitter, Particles, PointEmitter,
                                        emitter_from_spec)

N = 4096

# two triangles, areas 1 and 3, far apart
TWO_V = [[0, 0, 0], [2, 0, 0], [0, 1, 0], [10, 0, 0], [13, 0, 0], [10, 2, 0]]
TWO_F = [[0, 1, 2], [3, 4, 5]]
SQUARE_V = [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]]
SQUARE_F = [[0, 1, 2], [0, 2, 3]]
# an L: a leg of length 1 along x, then one of length 3 along y
L_VERTS = [[0, 0, 0], [1, 0, 0], [1, 3, 0]]


def barycentric(p: np.ndarray, tri: np.ndarray) -> np.ndarray:
    """(n, 3) barycentric coordinates of points p (n, 3) in triangles tri (n, 3, 3)."""
    a, b, c = tri[:, 0], tri[:, 1], tri[:, 2]
    e1, e2, d = b - a, c - a, p - a
    d11, d12, d22 = (e1 * e1).sum(1), (e1 * e2).sum(1), (e2 * e2).sum(1)
    d1, d2 = (d * e1).sum(1), (d * e2).sum(1)
    den = d11 * d22 - d12 * d12
    v = (d22 * d1 - d12 * d2) / den
    w = (d11 * d2 - d12 * d1) / den
    return np.stack([1 - v - w, v, w], axis=1)


def assert_same(a: Particles, b: Particles) -> None:
    for f in ("P", "N", "s", "element", "width", "Cd"):
        np.testing.assert_array_equal(getattr(a, f), getattr(b, f), err_msg=f)


def write(path: Path, text: str) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)
    return path


# ------------------------------------------------------------------ meshes

def test_mesh_area_fractions_stratified() -> None:
    m = MeshEmitter(TWO_V, TWO_F)
    assert m.total_area == pytest.approx(4.0)
    sob = m.emit(N, seed=3)
    frac = np.bincount(sob.element, minlength=2) / N
    assert abs(frac[0] - 0.25) <= 1.0 / N + 1e-12  # stratified: off by one particle at most
    assert abs(frac[1] - 0.75) <= 1.0 / N + 1e-12
    rnd = m.emit(N, seed=3, sampler="random")
    frac_r = np.bincount(rnd.element, minlength=2) / N
    assert abs(frac_r[0] - 0.25) < 0.03  # ~4 sigma for independent samples
    assert sob.element.dtype == np.int32 and sob.P.shape == (N, 3)


def test_mesh_points_inside_their_triangle() -> None:
    v = np.array(TWO_V, dtype=float)
    p = MeshEmitter(TWO_V, TWO_F).emit(N, seed=1)
    tri = v[np.array(TWO_F)[p.element]]
    bary = barycentric(p.P, tri)
    assert bary.min() >= -1e-12
    np.testing.assert_allclose(bary.sum(axis=1), 1.0, atol=1e-12)
    np.testing.assert_array_equal(p.P[:, 2], 0.0)
    # sqrt warp: uniform within a triangle, so barycentric means are 1/3 each
    np.testing.assert_allclose(bary[p.element == 1].mean(axis=0), 1 / 3, atol=2e-3)


def test_mesh_normals_right_hand_rule() -> None:
    v = [[0, 0, 0], [0, 1, 0], [0, 0, 1]]  # y then z: +x
    p = MeshEmitter(v, [[0, 1, 2], [0, 2, 1]]).emit(64)
    want = np.where((p.element == 0)[:, None], [1.0, 0, 0], [-1.0, 0, 0])
    np.testing.assert_allclose(p.N, want, atol=0)
    assert set(np.unique(p.element)) == {0, 1}
    np.testing.assert_array_equal(p.width, 0.0)
    np.testing.assert_array_equal(p.Cd, 1.0)
    np.testing.assert_allclose(p.s, np.arange(64) / 63)


def test_mesh_uniform_on_square() -> None:
    p = MeshEmitter(SQUARE_V, SQUARE_F).emit(N, seed=5)
    np.testing.assert_allclose(p.P[:, :2].mean(axis=0), [0.5, 0.5], atol=1e-3)
    quad = (p.P[:, 0] > 0.5).astype(int) * 2 + (p.P[:, 1] > 0.5)
    np.testing.assert_allclose(np.bincount(quad, minlength=4) / N, 0.25, atol=0.01)
    np.testing.assert_allclose(p.N, np.tile([0.0, 0.0, 1.0], (N, 1)))


def test_mesh_degenerate_triangles_never_chosen() -> None:
    v = SQUARE_V + [[5, 5, 5]]
    f = [[0, 1, 1], [0, 1, 2], [4, 4, 4], [0, 2, 3], [2, 2, 0]]  # 0, 2 and 4 have no area
    p = MeshEmitter(v, f).emit(N, seed=2)
    assert set(np.unique(p.element)) == {1, 3}
    with pytest.raises(BeamslError, match="zero area"):
        MeshEmitter(v, [[0, 1, 1], [4, 4, 4]])


def test_mesh_from_file(tmp_path: Path) -> None:
    obj = write(tmp_path / "m.obj", "v 0 0 0\nv 2 0 0\nv 0 2 0\nf 1 2 3\n")
    m = MeshEmitter.from_file(obj)
    assert m.total_area == pytest.approx(2.0)
    with pytest.raises(BeamslError) as err:
        MeshEmitter.from_file(tmp_path / "missing.obj")
    assert "missing.obj" in str(err.value)


# ------------------------------------------------------------------ curves

def test_curve_arc_length_stratified() -> None:
    c = CurveEmitter(L_VERTS, [0, 3], width=[0.0, 1.0, 3.0])
    assert c.total_length == pytest.approx(4.0)
    p = c.emit(N, seed=7)
    leg2 = p.P[:, 1] > 0
    assert leg2.sum() in (3 * N // 4, 3 * N // 4 + 1)  # exactly stratified
    assert np.all(np.diff(p.s) > 0)  # sorted by i: ordered along the curve
    # on the segments
    np.testing.assert_array_equal(p.P[~leg2, 1], 0.0)
    assert np.all((p.P[~leg2, 0] >= 0) & (p.P[~leg2, 0] <= 1))
    np.testing.assert_array_equal(p.P[leg2, 0], 1.0)
    assert np.all(p.P[leg2, 1] <= 3)
    np.testing.assert_array_equal(p.N[~leg2], np.tile([1.0, 0, 0], ((~leg2).sum(), 1)))
    np.testing.assert_array_equal(p.N[leg2], np.tile([0.0, 1, 0], (leg2.sum(), 1)))
    # s is the arc-length fraction; width interpolates 0 -> 1 -> 3
    arc = np.where(leg2, 1.0 + p.P[:, 1], p.P[:, 0])
    np.testing.assert_allclose(p.s, arc / 4.0, atol=1e-15)
    np.testing.assert_allclose(p.width, np.where(leg2, 1.0 + 2.0 * p.P[:, 1] / 3.0,
                                                 p.P[:, 0]), atol=1e-14)
    np.testing.assert_array_equal(p.element, 0)
    np.testing.assert_array_equal(p.Cd, 1.0)


def test_curve_width_value_and_two_curves() -> None:
    # curve 0: length 1 along x; curve 1: length 3 along z, colour red -> blue
    v = [[0, 0, 0], [1, 0, 0], [5, 0, 0], [5, 0, 3]]
    c = CurveEmitter(v, [0, 2, 4], width=[2.0, 4.0, 0.0, 6.0],
                     color=[[1, 1, 1], [1, 1, 1], [1, 0, 0], [0, 0, 1]])
    p = c.emit(8, seed=0)
    assert list(p.element) == [0, 0, 1, 1, 1, 1, 1, 1]
    one = p.element == 1
    np.testing.assert_allclose(p.s[one], p.P[one, 2] / 3.0, atol=1e-15)
    np.testing.assert_allclose(p.width[one], 2.0 * p.P[one, 2], atol=1e-14)
    np.testing.assert_allclose(p.Cd[one, 2], p.P[one, 2] / 3.0, atol=1e-15)
    np.testing.assert_allclose(p.width[~one], 2.0 + 2.0 * p.P[~one, 0], atol=1e-15)
    # an explicit value: the particle at x = 0.25 of curve 0 has width 2.5
    single = CurveEmitter([[0, 0, 0], [1, 0, 0]], [0, 2], width=[2.0, 4.0])
    q = single.emit(1, seed=0)
    assert q.width[0] == pytest.approx(2.0 + 2.0 * q.P[0, 0])


def test_curve_vertex_particles() -> None:
    c = CurveEmitter(L_VERTS, [0, 3], width=[0.0, 1.0, 3.0])
    p = c.vertex_particles()
    np.testing.assert_array_equal(p.P, L_VERTS)
    r = 1 / np.sqrt(2.0)
    np.testing.assert_allclose(p.N, [[1, 0, 0], [r, r, 0], [0, 1, 0]], atol=1e-15)
    np.testing.assert_allclose(p.s, [0.0, 0.25, 1.0])
    np.testing.assert_array_equal(p.width, [0.0, 1.0, 3.0])
    # a doubled vertex: the zero-length segment does not spoil the tangents
    d = CurveEmitter([[0, 0, 0], [1, 0, 0], [1, 0, 0], [1, 2, 0]], [0, 4]).vertex_particles()
    assert np.isfinite(d.N).all()
    np.testing.assert_allclose(np.linalg.norm(d.N, axis=1), 1.0)
    np.testing.assert_allclose(d.N[0], [1, 0, 0])
    np.testing.assert_allclose(d.N[3], [0, 1, 0])
    e = CurveEmitter([[0, 0, 0], [1, 0, 0], [1, 0, 0], [1, 2, 0]], [0, 4]).emit(64)
    assert np.isfinite(e.N).all()


def test_curve_refusals() -> None:
    with pytest.raises(BeamslError, match="curve 1 has 1 vertices"):
        CurveEmitter([[0, 0, 0], [1, 0, 0], [2, 2, 2]], [0, 2, 3])
    with pytest.raises(BeamslError, match="curve 1 has zero length"):
        CurveEmitter([[0, 0, 0], [1, 0, 0], [2, 2, 2], [2, 2, 2]], [0, 2, 4])
    with pytest.raises(BeamslError, match=r"curve 1, vertex 1 is not finite"):
        CurveEmitter([[0, 0, 0], [1, 0, 0], [2, 2, 2], [np.nan, 0, 0]], [0, 2, 4])
    with pytest.raises(BeamslError, match="offsets"):
        CurveEmitter(L_VERTS, [0, 2])
    with pytest.raises(BeamslError, match="width"):
        CurveEmitter(L_VERTS, [0, 3], width=[1.0, 2.0])


# ------------------------------------------------------------------ points, determinism

def test_points_cycle_and_normals() -> None:
    e = PointEmitter([[0, 0, 0], [1, 0, 0], [2, 0, 0]], normals=[[0, 0, 2], [3, 0, 0],
                                                                 [0, -1e-300, 0]],
                     width=[0.1, 0.2, 0.3])
    assert len(e) == 3
    p = e.emit(7)
    np.testing.assert_array_equal(p.element, [0, 1, 2, 0, 1, 2, 0])
    np.testing.assert_array_equal(p.P[:, 0], [0, 1, 2, 0, 1, 2, 0])
    np.testing.assert_array_equal(p.N[:3], [[0, 0, 1], [1, 0, 0], [0, -1, 0]])
    np.testing.assert_array_equal(p.width, [0.1, 0.2, 0.3, 0.1, 0.2, 0.3, 0.1])
    np.testing.assert_allclose(p.s, np.arange(7) / 6)
    d = PointEmitter([[1, 2, 3]]).emit(2)
    np.testing.assert_array_equal(d.N, [[0, 0, 1], [0, 0, 1]])
    np.testing.assert_array_equal(d.Cd, 1.0)
    with pytest.raises(BeamslError, match=r"normals\[1\]' is the zero vector"):
        PointEmitter([[0, 0, 0], [1, 0, 0]], normals=[[0, 0, 1], [0, 0, 0]])


@pytest.mark.parametrize("make", [
    lambda: MeshEmitter(TWO_V, TWO_F),
    lambda: CurveEmitter(L_VERTS, [0, 3]),
])
def test_determinism(make) -> None:  # type: ignore[no-untyped-def]
    a, b = make(), make()
    for sampler in ("sobol", "random"):
        assert_same(a.emit(1000, seed=4, sampler=sampler), b.emit(1000, seed=4,
                                                                  sampler=sampler))
        assert not np.array_equal(a.emit(1000, seed=4, sampler=sampler).P,
                                  a.emit(1000, seed=5, sampler=sampler).P)
    assert not np.array_equal(a.emit(1000, seed=4).P, a.emit(1000, seed=4,
                                                             sampler="random").P)


@pytest.mark.parametrize("bad", [True, -1, 2.0, "8", None])
def test_count_refused(bad: object) -> None:
    for e in (MeshEmitter(TWO_V, TWO_F), CurveEmitter(L_VERTS, [0, 3]),
              PointEmitter([[0, 0, 0]])):
        with pytest.raises(BeamslError, match="'count'"):
            e.emit(bad)  # type: ignore[arg-type]


def test_zero_count_and_bad_sampler() -> None:
    p = CurveEmitter(L_VERTS, [0, 3]).emit(0)
    assert len(p) == 0 and p.P.shape == (0, 3) and p.element.dtype == np.int32
    with pytest.raises(BeamslError, match="sampler"):
        MeshEmitter(TWO_V, TWO_F).emit(4, sampler="halton")
    with pytest.raises(BeamslError, match="seed"):
        PointEmitter([[0, 0, 0]]).emit(4, seed=-1)


# ------------------------------------------------------------------ OBJ

HOUDINI = """# Houdini Geometry
o curve_object1
g curve1
v 0 0 0
v 1 0 0
v 1 1 0
v 2 1 1
l 1 2 3 4
"""
BLENDER = """# Blender v3.6 OBJ File: ''
mtllib untitled.mtl
o BezierCurve
v 0.000000 0.000000 0.000000
v 1.000000 0.000000 0.000000
v 1.000000 1.000000 0.000000
v 2.000000 1.000000 1.000000
l 1 2
l 2 3
l 3 4
"""


def test_obj_houdini_and_blender_same_polyline(tmp_path: Path) -> None:
    h = load_curves(write(tmp_path / "h.obj", HOUDINI))
    b = load_curves(write(tmp_path / "b.obj", BLENDER))
    want = [[0, 0, 0], [1, 0, 0], [1, 1, 0], [2, 1, 1]]
    for d in (h, b):
        np.testing.assert_array_equal(d.vertices, want)
        np.testing.assert_array_equal(d.offsets, [0, 4])
        assert d.width is None and d.color is None


def test_obj_negative_pairs_continuations_and_two_curves(tmp_path: Path) -> None:
    text = ("v 0 0 0\nv 1 0 0\nv 2 0 0 1.0\nl -3 -2 -1\n"  # negative: relative to the end
            "v 5 5 5\nv 6 5 5\nl 4/1 \\\n 5/2 # a comment\n")
    d = load_curves(write(tmp_path / "n.obj", text))
    np.testing.assert_array_equal(d.vertices, [[0, 0, 0], [1, 0, 0], [2, 0, 0], [5, 5, 5],
                                               [6, 5, 5]])
    np.testing.assert_array_equal(d.offsets, [0, 3, 5])


def test_obj_errors_name_line(tmp_path: Path) -> None:
    bad = write(tmp_path / "file.obj", "v 0 0 0\nv 1 0 0\n# note\n\nl 1 2\nl 2 9\n")
    with pytest.raises(BeamslError) as err:
        load_curves(bad)
    assert err.value.where == f"{bad}:6" and "9" in err.value.message
    with pytest.raises(BeamslError) as err:
        load_curves(write(tmp_path / "neg.obj", "v 0 0 0\nl -1 -2\n"))
    assert err.value.where.endswith("neg.obj:2")
    with pytest.raises(BeamslError) as err:
        load_curves(write(tmp_path / "num.obj", "v 0 0 0\nv 1 zero 0\n"))
    assert err.value.where.endswith("num.obj:2") and "zero" in err.value.message
    with pytest.raises(BeamslError) as err:
        load_curves(write(tmp_path / "nan.obj", "v 0 0 nan\n"))
    assert err.value.where.endswith("nan.obj:1")
    with pytest.raises(BeamslError, match="holds no curves"):
        load_curves(write(tmp_path / "mesh.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n"))


def test_obj_points(tmp_path: Path) -> None:
    d = load_points(write(tmp_path / "p.obj", "v 0 0 0 1 0 0\nv 1 2 3 0 1 0\np 2 1\n"))
    np.testing.assert_array_equal(d.points, [[1, 2, 3], [0, 0, 0]])
    np.testing.assert_array_equal(d.color, [[0, 1, 0], [1, 0, 0]])
    with pytest.raises(BeamslError, match="not points"):
        load_points(write(tmp_path / "c.obj", HOUDINI))


# ------------------------------------------------------------------ USD

LINEAR_USDA = """#usda 1.0
def Xform "World" {
    double3 xformOp:translate = (10, 0, 0)
    uniform token[] xformOpOrder = ["xformOp:translate"]
    def BasisCurves "hair" {
        uniform token type = "linear"
        int[] curveVertexCounts = [3, 2]
        point3f[] points = [(0, 0, 0), (1, 0, 0), (1, 2, 0), (0, 0, 5), (0, 0, 6)]
        float[] widths = [0.1, 0.2, 0.3, 0.4, 0.5] (interpolation = "vertex")
        color3f[] primvars:displayColor = [(1, 0, 0), (0, 0, 1)] (
            interpolation = "uniform"
        )
    }
}
"""


def test_usd_linear_curves_world_space(tmp_path: Path) -> None:
    d = load_curves(write(tmp_path / "c.usda", LINEAR_USDA))
    np.testing.assert_array_equal(d.offsets, [0, 3, 5])
    np.testing.assert_array_equal(d.vertices, [[10, 0, 0], [11, 0, 0], [11, 2, 0],
                                               [10, 0, 5], [10, 0, 6]])
    np.testing.assert_allclose(d.width, [0.1, 0.2, 0.3, 0.4, 0.5], rtol=1e-7)
    np.testing.assert_array_equal(d.color, [[1, 0, 0]] * 3 + [[0, 0, 1]] * 2)
    e = CurveEmitter.from_data(d).emit(N)
    assert abs((e.element == 0).mean() - 3 / 4) <= 1 / N  # lengths 3 and 1
    np.testing.assert_array_equal(e.Cd[e.element == 1], np.tile([0, 0, 1.0], (N // 4, 1)))


def cubic_usda(basis: str, wrap: str, points: str, counts: str, extra: str = "") -> str:
    return f"""#usda 1.0
def BasisCurves "c" {{
    uniform token type = "cubic"
    uniform token basis = "{basis}"
    uniform token wrap = "{wrap}"
    int[] curveVertexCounts = [{counts}]
    point3f[] points = [{points}]
    {extra}
}}
"""


def test_usd_cubic_bezier(tmp_path: Path) -> None:
    pts = "(0, 0, 0), (1, 2, 0), (3, 2, 1), (4, 0, 0), (5, -2, 0), (7, -2, 0), (8, 0, 2)"
    d = load_curves(write(tmp_path / "b.usda", cubic_usda(
        "bezier", "nonperiodic", pts, "7",
        'float[] widths = [1, 2, 4] (interpolation = "varying")')))
    v = d.vertices
    assert len(v) == 2 * CUBIC_SAMPLES + 1
    np.testing.assert_array_equal(v[0], [0, 0, 0])
    np.testing.assert_array_equal(v[CUBIC_SAMPLES], [4, 0, 0])  # the joint
    np.testing.assert_array_equal(v[-1], [8, 0, 2])
    p0, p1, p2, p3 = np.array([[0, 0, 0], [1, 2, 0], [3, 2, 1], [4, 0, 0]], dtype=float)
    t = 0.5
    mid = (1 - t) ** 3 * p0 + 3 * t * (1 - t) ** 2 * p1 + 3 * t * t * (1 - t) * p2 + t ** 3 * p3
    np.testing.assert_allclose(v[CUBIC_SAMPLES // 2], mid, atol=1e-12)  # (2, 1.5, 0.375)
    # varying widths: linear per segment, 1 -> 2 then 2 -> 4
    np.testing.assert_allclose(d.width[[0, CUBIC_SAMPLES // 2, CUBIC_SAMPLES, -1]],
                               [1.0, 1.5, 2.0, 4.0])


def test_usd_cubic_catmull_rom_and_pinned(tmp_path: Path) -> None:
    pts = "(0, 0, 0), (1, 0, 0), (2, 1, 0), (3, 1, 0)"
    d = load_curves(write(tmp_path / "cr.usda", cubic_usda("catmullRom", "nonperiodic",
                                                           pts, "4")))
    assert len(d.vertices) == CUBIC_SAMPLES + 1  # one segment, from P1 to P2
    np.testing.assert_allclose(d.vertices[[0, -1]], [[1, 0, 0], [2, 1, 0]], atol=1e-15)
    pin = load_curves(write(tmp_path / "pin.usda", cubic_usda("bspline", "pinned", pts,
                                                              "4")))
    assert len(pin.vertices) == 3 * CUBIC_SAMPLES + 1
    np.testing.assert_allclose(pin.vertices[[0, -1]], [[0, 0, 0], [3, 1, 0]], atol=1e-15)
    per = load_curves(write(tmp_path / "per.usda", cubic_usda("bspline", "periodic", pts,
                                                              "4")))
    np.testing.assert_allclose(per.vertices[0], per.vertices[-1], atol=1e-15)  # closed
    with pytest.raises(BeamslError, match="curve 0 has 4 vertices") as err:
        load_curves(write(tmp_path / "bad.usda", cubic_usda("bezier", "periodic", pts, "4")))
    assert err.value.where.endswith("bad.usda:/c")


def test_usd_points_prim(tmp_path: Path) -> None:
    text = """#usda 1.0
def Xform "X" {
    double3 xformOp:scale = (2, 2, 2)
    uniform token[] xformOpOrder = ["xformOp:scale"]
    def Points "pts" {
        point3f[] points = [(1, 0, 0), (0, 1, 0)]
        normal3f[] normals = [(0, 0, 3), (1, 0, 0)] (interpolation = "vertex")
        float[] widths = [0.5, 0.25] (interpolation = "vertex")
        color3f[] primvars:displayColor = [(0.2, 0.4, 0.6)] (interpolation = "constant")
    }
}
"""
    d = load_points(write(tmp_path / "p.usda", text))
    np.testing.assert_array_equal(d.points, [[2, 0, 0], [0, 2, 0]])
    np.testing.assert_allclose(d.width, [1.0, 0.5])  # widths scale with the transform
    np.testing.assert_allclose(d.color, [[0.2, 0.4, 0.6]] * 2, rtol=1e-7)
    p = PointEmitter.from_data(d).emit(2)
    np.testing.assert_allclose(p.N, [[0, 0, 1], [1, 0, 0]])
    with pytest.raises(BeamslError, match="no visible BasisCurves"):
        load_curves(tmp_path / "p.usda")


def test_usd_time_samples(tmp_path: Path) -> None:
    text = """#usda 1.0
def Points "pts" {
    point3f[] points.timeSamples = {
        1: [(0, 0, 0), (1, 0, 0)],
        3: [(0, 0, 2), (1, 0, 4)],
    }
}
"""
    f = write(tmp_path / "t.usda", text)
    a, b = load_points(f, time_code=1.0), load_points(f, time_code=3.0)
    np.testing.assert_array_equal(a.points, [[0, 0, 0], [1, 0, 0]])
    np.testing.assert_array_equal(b.points, [[0, 0, 2], [1, 0, 4]])
    np.testing.assert_allclose(load_points(f, time_code=2.0).points, [[0, 0, 1], [1, 0, 2]])
    np.testing.assert_array_equal(load_points(f).points, a.points)  # no default: earliest


def test_usd_animated_transform(tmp_path: Path) -> None:
    f = write(tmp_path / "x.usda", """#usda 1.0
def Xform "X" {
    double3 xformOp:translate.timeSamples = { 1: (1, 0, 0), 2: (2, 0, 0) }
    uniform token[] xformOpOrder = ["xformOp:translate"]
    def Points "P" {
        point3f[] points = [(0, 0, 7)]
    }
}
""")
    np.testing.assert_array_equal(load_points(f, time_code=2.0).points, [[2, 0, 7]])
    np.testing.assert_array_equal(load_points(f, time_code=1.5).points, [[1.5, 0, 7]])
    np.testing.assert_array_equal(load_points(f).points, [[1, 0, 7]])  # earliest sample


def test_usd_malformed(tmp_path: Path) -> None:
    bad = write(tmp_path / "bad.usda", '#usda 1.0\ndef BasisCurves "c" {\n  point3f[] '
                                      'points = [(0, 0, 0), (1, 0\n}\n')
    with pytest.raises(BeamslError) as err:
        load_curves(bad)
    assert err.value.where == str(bad)
    counts = write(tmp_path / "counts.usda", LINEAR_USDA.replace("[3, 2]", "[3, 3]"))
    with pytest.raises(BeamslError, match="adds up to 6") as err:
        load_curves(counts)
    assert err.value.where == f"{counts}:/World/hair"


def test_usd_confined_layers(tmp_path: Path) -> None:
    inside = tmp_path / "inside"
    write(tmp_path / "outside.usda", LINEAR_USDA)
    write(inside / "sub.usda", LINEAR_USDA)
    ok = write(inside / "ok.usda", '#usda 1.0\n(\n    subLayers = [@./sub.usda@]\n)\n')
    leak = write(inside / "leak.usda", '#usda 1.0\n(\n    subLayers = [@../outside.usda@]\n)\n')
    access = FileAccess.confined_to(inside)
    assert len(load_curves(ok, access).offsets) == 3
    with pytest.raises(BeamslError, match=OUTSIDE):
        load_curves(leak, access)
    assert len(load_curves(leak).offsets) == 3  # unconfined: read


# ------------------------------------------------------------------ JSON and CSV

def test_json_round_trip(tmp_path: Path) -> None:
    curves = [[[0.125, 1e-3, -7], [1, 2, 3]], [[4, 5, 6], [7, 8, 9.5], [1e6, 0, 0]]]
    widths = [[0.5, 0.25], [1, 2, 3]]
    colors = [[[1, 0, 0], [0, 1, 0]], [[0, 0, 1], [0.5, 0.5, 0.5], [1, 1, 1]]]
    f = write(tmp_path / "c.json", json.dumps({"curves": curves, "widths": widths,
                                               "colors": colors}))
    d = load_curves(f)
    np.testing.assert_array_equal(d.vertices, [p for c in curves for p in c])
    np.testing.assert_array_equal(d.offsets, [0, 2, 5])
    np.testing.assert_array_equal(d.width, [0.5, 0.25, 1, 2, 3])
    np.testing.assert_array_equal(d.color, [p for c in colors for p in c])
    pts = write(tmp_path / "p.json", json.dumps({"points": [[1, 2, 3], [4, 5, 6]],
                                                 "normals": [[0, 1, 0], [1, 0, 0]],
                                                 "widths": [0.1, 0.2]}))
    p = load_points(pts)
    np.testing.assert_array_equal(p.points, [[1, 2, 3], [4, 5, 6]])
    np.testing.assert_array_equal(p.width, [0.1, 0.2])
    assert p.color is None


@pytest.mark.parametrize("doc, message", [
    ('{"curves": [[[0,0,0],[1,1,1]], [[0,0,0],["1",0,0]]]}', r"curves\[1\]\[1\]\[0\]"),
    ('{"curves": [[[0,0,0],[1,1]]]}', r"curves\[0\]\[1\]' must be 3 numbers"),
    ('{"curves": [[[0,0,0],[1,1,true]]]}', r"curves\[0\]\[1\]\[2\]' must be a number"),
    ('{"curves": [[[0,0,NaN],[1,1,1]]]}', "NaN"),
    ('{"curves": [[[0,0,1e999],[1,1,1]]]}', r"curves\[0\]\[0\]\[2\]' is not finite"),
    ('{"curves": [[[0,0,0],[1,1,1]]], "widths": [[1]]}', r"widths\[0\]' must hold 2"),
    ('{"curves": [[[0,0,0],[1,1,1]]], "radius": 1}', "unknown key 'radius'"),
    ('{"points": [[0,0,0]]}', "holds 'points', not 'curves'"),
])
def test_json_errors(tmp_path: Path, doc: str, message: str) -> None:
    f = write(tmp_path / "c.json", doc)
    with pytest.raises(BeamslError, match=message) as err:
        load_curves(f)
    assert str(f) in str(err.value)


def test_json_syntax_error_names_line(tmp_path: Path) -> None:
    f = write(tmp_path / "c.json", '{"curves":\n [[[0, 0, 0],\n [1, 1 1]]]}')
    with pytest.raises(BeamslError) as err:
        load_curves(f)
    assert err.value.where == f"{f}:3:8"  # the second 1 of "[1, 1 1]"


def test_csv_round_trip(tmp_path: Path) -> None:
    f = write(tmp_path / "c.csv", "curve,x,y,z,width,r,g,b\n"
              "7,0,0,0,0.5,1,0,0\n7,1,0.25,0,1.5,0,1,0\n"
              "\n3,5,5,5,2,0,0,1\n3,6,5,5,3,1,1,1\n3,7,5,-5e-3,4,0,0,0\n")
    d = load_curves(f)
    np.testing.assert_array_equal(d.offsets, [0, 2, 5])
    np.testing.assert_array_equal(d.vertices, [[0, 0, 0], [1, 0.25, 0], [5, 5, 5],
                                               [6, 5, 5], [7, 5, -5e-3]])
    np.testing.assert_array_equal(d.width, [0.5, 1.5, 2, 3, 4])
    np.testing.assert_array_equal(d.color[:2], [[1, 0, 0], [0, 1, 0]])
    one = load_curves(write(tmp_path / "one.csv", "x,y,z\n0,0,0\n1,0,0\n1,1,0\n"))
    np.testing.assert_array_equal(one.offsets, [0, 3])
    p = load_points(write(tmp_path / "p.csv", "x,y,z,nx,ny,nz\n1,2,3,0,0,-1\n"))
    np.testing.assert_array_equal(p.points, [[1, 2, 3]])
    np.testing.assert_array_equal(p.normals, [[0, 0, -1]])


@pytest.mark.parametrize("text, line, message", [
    ("x,y,z\n0,0,0\n1,oops,0\n", 3, "column 'y'"),
    ("x,y,z\n0,0,0\n1,0\n", 3, "2 values"),
    ("x,y,z\n0,0,inf\n", 2, "column 'z'"),
    ("curve,x,y,z\n1,0,0,0\n2,0,0,0\n1,1,1,1\n", 4, "curve 1 appears again"),
    ("x,y,w\n0,0,0\n", 1, "unknown column 'w'"),
])
def test_csv_errors(tmp_path: Path, text: str, line: int, message: str) -> None:
    f = write(tmp_path / "c.csv", text)
    with pytest.raises(BeamslError, match=message) as err:
        load_curves(f)
    assert err.value.where == f"{f}:{line}"


# ------------------------------------------------------------------ files in general

def test_bad_files(tmp_path: Path) -> None:
    (tmp_path / "dir.obj").mkdir()
    cases = {
        tmp_path / "missing.obj": "not found",
        tmp_path / "dir.obj": "directory",
        write(tmp_path / "empty.json", "  \n"): "empty",
        write(tmp_path / "c.txt", "x"): "unknown format",
        write(tmp_path / "e.csv", "x,y,z\n"): "no rows",
        write(tmp_path / "e.usda", "#usda 1.0\n"): "no visible BasisCurves",
    }
    for path, message in cases.items():
        with pytest.raises(BeamslError, match=message) as err:
            load_curves(path)
        assert err.value.where == str(path)
    with pytest.raises(BeamslError, match="time_code"):
        load_points(tmp_path / "e.usda", time_code=float("nan"))


def test_confinement(tmp_path: Path) -> None:
    inside = tmp_path / "inside"
    out = write(tmp_path / "outside.json", '{"curves": [[[0,0,0],[1,0,0]]]}')
    write(inside / "in.json", '{"curves": [[[0,0,0],[1,0,0]]]}')
    access = FileAccess.confined_to(inside)
    with pytest.raises(BeamslError, match=OUTSIDE):
        load_curves(out, access)
    with pytest.raises(BeamslError, match=OUTSIDE):
        load_points(out, access)
    with pytest.raises(BeamslError, match=OUTSIDE) as err:
        emitter_from_spec({"type": "curves", "file": "../outside.json"}, inside, access,
                          "beams.generator.emitter")
    assert err.value.where == "beams.generator.emitter.file"
    e = emitter_from_spec({"type": "curves", "file": "in.json"}, inside, access, "em")
    assert isinstance(e, CurveEmitter) and e.total_length == 1.0


# ------------------------------------------------------------------ scene specs

W = "beams.generator.emitter"


def test_spec_inline_each_type() -> None:
    p = emitter_from_spec({"type": "points", "points": [[0, 0, 0], [1, 1, 1]],
                           "normals": [[0, 2, 0], [0, 0, 1]]}, Path("."), UNCONFINED, W)
    assert isinstance(p, PointEmitter)
    np.testing.assert_array_equal(p.emit(2).N, [[0, 1, 0], [0, 0, 1]])
    c = emitter_from_spec({"type": "curves", "curves": [L_VERTS]}, Path("."), UNCONFINED, W)
    assert isinstance(c, CurveEmitter) and c.total_length == 4.0
    m = emitter_from_spec({"type": "mesh", "vertices": SQUARE_V, "faces": SQUARE_F},
                          Path("."), UNCONFINED, W)
    assert isinstance(m, MeshEmitter) and m.total_area == 1.0


def test_spec_files_each_type(tmp_path: Path) -> None:
    write(tmp_path / "c.obj", HOUDINI)
    write(tmp_path / "m.obj", "v 0 0 0\nv 3 0 0\nv 0 1 0\nf 1 2 3\n")
    write(tmp_path / "pts.usda", """#usda 1.0
def Points "p" {
    point3f[] points.timeSamples = { 0: [(0, 0, 0)], 10: [(0, 0, 10)] }
}
""")
    c = emitter_from_spec({"type": "curves", "file": "c.obj"}, tmp_path, UNCONFINED, W)
    assert isinstance(c, CurveEmitter) and c.total_length == pytest.approx(2 + np.sqrt(2))
    m = emitter_from_spec({"type": "mesh", "file": "m.obj"}, tmp_path, UNCONFINED, W)
    assert isinstance(m, MeshEmitter) and m.total_area == pytest.approx(1.5)
    p = emitter_from_spec({"type": "points", "file": "pts.usda"}, tmp_path, UNCONFINED, W,
                          time_code=5.0)
    assert isinstance(p, PointEmitter)
    np.testing.assert_array_equal(p.points, [[0, 0, 5]])


def test_spec_errors_name_key(tmp_path: Path) -> None:
    write(tmp_path / "pts.json", '{"points": [[0, 0, 0]]}')
    write(tmp_path / "bad.obj", "v 0 0 0\nv 1 0 0\nl 1 3\n")
    cases = [
        ({"type": "curve"}, f"{W}.type", "one of points, curves, mesh"),
        ({"type": "curves", "curves": [L_VERTS], "radius": 2}, f"{W}.radius",
         "known: type, curves, widths, colors, file"),
        ({"type": "curves", "file": "pts.json"}, f"{W}.file", "use type 'points'"),
        ({"type": "curves", "file": "bad.obj"}, f"{W}.file", "bad.obj:3"),
        ({"type": "curves", "file": "nope.json"}, f"{W}.file", "not found"),
        ({"type": "points", "file": "pts.json", "points": [[0, 0, 0]]}, f"{W}.points",
         "exclude each other"),
        ({"type": "mesh"}, W, "needs 'file' or 'vertices' and 'faces'"),
        ({"type": "points", "points": [[0, 0, 0], [1, 1]]}, f"{W}.points", r"points\[1\]"),
        ({"type": "points", "points": [[0, 0, 0]], "normals": [[0, 0, 0]]}, f"{W}.normals",
         "zero vector"),
        ({"type": "curves", "curves": [L_VERTS, [[0, 0, 0]]]}, f"{W}.curves",
         "curve 1 has 1 vertices"),
        ({"type": "curves", "curves": [L_VERTS], "widths": [[1, 2]]}, f"{W}.widths",
         "must hold 3"),
        ({"type": "mesh", "file": "pts.json"}, f"{W}.file", "use type 'points' or 'curves'"),
        ({"type": "mesh", "vertices": SQUARE_V, "faces": [[0, 1, 2.5]]}, f"{W}.faces",
         r"faces\[0\]"),
        ({"type": "mesh", "vertices": SQUARE_V, "faces": [[0, 1, 7]]}, W, "vertex 7"),
        ({"type": "mesh", "vertices": SQUARE_V, "faces": [[0, 1, 1]]}, W, "zero area"),
    ]
    for spec, where, message in cases:
        with pytest.raises(BeamslError, match=message) as err:
            emitter_from_spec(spec, tmp_path, UNCONFINED, W)
        assert err.value.where == where, (spec, err.value)
