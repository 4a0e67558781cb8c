"""Occluding surfaces (beamsl/generation/occluders.py): exact analytic hits, meshes against
the analytic sphere within the tessellation's bound, rays from inside and from on a
surface, nearest hit and tmax, far-from-origin precision, mesh files and their refusals,
and clipping a spot light's beams."""
from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import trimesh

import beamsl.generation.occluders as occluders
from beamsl.base.diagnostics import BeamslError
from beamsl.base.inputs import OUTSIDE, FileAccess
from beamsl.generation.occluders import EPS_REL, Occluders, clip_beams
from beamsl.generation.spot import spot_light_beams
from beamsl.renderer.beams import Beams, CurvedBeams

SUBDIV = 4  # 5120 triangles


@pytest.fixture(scope="module")
def ico() -> trimesh.Trimesh:
    return trimesh.creation.icosphere(subdivisions=SUBDIV)


def inner_radius(mesh: trimesh.Trimesh) -> float:
    """The distance from the centre to the nearest face plane: an icosphere (vertices on
    the unit sphere) holds the ball of this radius and lies within the unit ball."""
    tri = mesh.vertices[mesh.faces]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    return float(np.abs(np.einsum("ij,ij->i", tri[:, 0], n)).min())


def sphere_t(o: np.ndarray, d: np.ndarray, c: np.ndarray, r: float) -> np.ndarray:
    """Entry distance of unit rays from outside into a sphere (nan: miss), textbook form."""
    f = o - c
    b = np.einsum("ij,ij->i", f, d)
    disc = b * b - (np.einsum("ij,ij->i", f, f) - r * r)
    with np.errstate(invalid="ignore"):
        return -b - np.sqrt(disc)


def unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def rays_at_ball(n: int, seed: int, centre=(0.0, 0.0, 0.0), reach: float = 0.95,
                 dist: float = 4.0) -> tuple[np.ndarray, np.ndarray]:
    """Rays from ``dist`` away aimed at points within ``reach`` of ``centre``."""
    rng = np.random.default_rng(seed)
    d = unit(rng.normal(size=(n, 3)))
    aim = unit(rng.normal(size=(n, 3))) * reach * rng.random((n, 1)) ** (1 / 3)
    return np.asarray(centre) + aim - dist * d, d


def facing(hits, d: np.ndarray) -> None:
    hit = hits.surface >= 0
    np.testing.assert_allclose(np.linalg.norm(hits.normal[hit], axis=1), 1.0, atol=1e-12)
    assert (np.einsum("ij,ij->i", hits.normal[hit], d[hit]) <= 0.0).all()
    assert (hits.normal[~hit] == 0.0).all() and (hits.albedo[~hit] == 0.0).all()
    assert np.isinf(hits.t[~hit]).all() and (hits.surface[~hit] == -1).all()


# ------------------------------------------------------------------ analytic, exact

def test_box_and_plane_hits_are_exact() -> None:
    occ = Occluders()
    occ.add_box([-1.0, -2.0, -4.0], [1.0, 2.0, 4.0])
    o = np.array([[-8.0, 0.5, 0.25], [0.5, 9.0, -1.5], [0.25, 0.5, -6.0], [0.5, 0.5, 0.5],
                  [3.0, 0.0, 0.0], [-8.0, 2.0, 4.0]])
    d = np.array([[1.0, 0, 0], [0, -1.0, 0], [0, 0, 1.0], [0, 0, -1.0], [0, 1.0, 0],
                  [1.0, 0, 0]])
    h = occ.intersect(o, d)
    assert h.t.tolist() == [7.0, 7.0, 2.0, 4.5, np.inf, 7.0]  # the last runs along an edge
    assert h.normal[:4].tolist() == [[-1, 0, 0], [0, 1, 0], [0, 0, -1], [0, 0, 1]]  # inside: up
    assert h.surface.tolist() == [0, 0, 0, 0, -1, 0]
    # an oblique ray: (3, 4, 0) / 5 from (-6, -8, 0) enters the x = -1 wall at t = 25 / 3
    h = occ.intersect([[-6.0, -8.0, 0.0]], [[3.0, 4.0, 0.0]])
    assert h.t[0] == 5.0 / 0.6 and h.normal[0].tolist() == [-1, 0, 0]

    occ = Occluders()
    occ.add_plane([7.0, 1.0, 3.0], [0.0, 0.0, 2.0])  # z = 3, normal not unit
    o = np.array([[0.0, 0, 0], [0.0, 0, 0], [1.0, 2, 5], [1.0, 2, 5], [0.0, 0, 3], [4, 4, 4]])
    d = np.array([[0, 0, 1.0], [0, 0, -1.0], [0, 0, -1.0], [1.0, 0, 0], [0.0, 1, 0],
                  [0, 0.6, -0.8]])
    h = occ.intersect(o, d)
    assert h.t.tolist() == [3.0, np.inf, 2.0, np.inf, np.inf, 1.0 / 0.8]
    assert h.normal[[0, 2, 5]].tolist() == [[0, 0, -1], [0, 0, 1], [0, 0, 1]]
    facing(h, unit(d))


def test_inside_a_closed_box_room_every_ray_hits_a_wall_exactly() -> None:
    lo, hi = np.array([-1.0, -2.0, -3.0]), np.array([2.0, 1.0, 0.5])
    occ = Occluders()
    occ.add_box(lo, hi, albedo=(0.25, 0.5, 0.75))
    rng = np.random.default_rng(3)
    n = 20000
    o = lo + (hi - lo) * rng.random((n, 3))
    d = unit(rng.normal(size=(n, 3)))
    d[:50, 1:] = 0.0  # along the axes too
    d[:50, 0] = np.sign(rng.normal(size=50))
    h = occ.intersect(o, d)
    assert (h.surface == 0).all()
    with np.errstate(divide="ignore"):
        per_axis = np.where(d > 0, (hi - o) / d, np.where(d < 0, (lo - o) / d, np.inf))
    expect = per_axis.min(axis=1)
    assert np.array_equal(h.t, expect)
    p = o + h.t[:, None] * d
    axis = np.argmax(np.abs(h.normal), axis=1)
    wall = np.where(d[np.arange(n), axis] > 0, hi[axis], lo[axis])
    assert np.abs(p[np.arange(n), axis] - wall).max() < 1e-14 * 8
    assert ((p >= lo - 1e-12) & (p <= hi + 1e-12)).all()
    facing(h, d)
    assert (h.albedo == [0.25, 0.5, 0.75]).all()


def test_sphere_from_inside_outside_grazing_and_on_the_surface() -> None:
    c, r = np.array([1.0, -2.0, 0.5]), 1.5
    occ = Occluders()
    occ.add_sphere(c, r)
    rng = np.random.default_rng(4)
    n = 20000
    d = unit(rng.normal(size=(n, 3)))
    inside = c + unit(rng.normal(size=(n, 3))) * r * rng.random((n, 1)) ** (1 / 3)
    h = occ.intersect(inside, d)
    assert (h.surface == 0).all()
    p = inside + h.t[:, None] * d
    assert np.abs(np.linalg.norm(p - c, axis=1) - r).max() < 1e-14 * 8
    np.testing.assert_allclose(h.normal, -(p - c) / r, atol=1e-13)  # the inside faces in
    facing(h, d)
    o, d2 = rays_at_ball(n, 5, c, 0.99 * r, 5.0)
    h = occ.intersect(o, d2)
    np.testing.assert_allclose(h.t, sphere_t(o, d2, c, r), rtol=1e-13)
    facing(h, d2)
    # grazing: just inside the rim hits near t = 5; touching (cos = 0) or outside misses
    h = occ.intersect(c + [[-5.0, r, 0.0], [-5.0, r * (1 + 1e-12), 0], [-5.0, r * (1 - 1e-12), 0]],
                      [[1.0, 0, 0]] * 3)
    assert h.surface.tolist() == [-1, -1, 0] and abs(h.t[2] - 5.0) < 1e-5
    assert -1e-5 < np.dot(h.normal[2], [1, 0, 0]) < 0.0
    # from a point on the sphere: inward rays reach the far side (t = -2 r u.d), outward miss
    u = unit(rng.normal(size=(n, 3)))
    on = c + r * u
    h = occ.intersect(on, d)
    into = np.einsum("ij,ij->i", u, d) < 0
    # (u is unit only to rounding: short chords near the tangent carry ~1e-12 of it)
    np.testing.assert_allclose(h.t[into], -2 * r * np.einsum("ij,ij->i", u, d)[into],
                               rtol=1e-12, atol=1e-10)
    assert (h.surface[~into] == -1).all()


def test_rays_leaving_box_and_plane_surfaces_do_not_hit_their_start() -> None:
    lo, hi = np.array([-1.0, -1.0, -1.0]), np.array([1.0, 3.0, 2.0])
    occ = Occluders()
    occ.add_box(lo, hi)
    rng = np.random.default_rng(6)
    n = 5000
    o = lo + (hi - lo) * rng.random((n, 3))
    o[:, 0] = lo[0]  # on the x = lo wall
    d = unit(rng.normal(size=(n, 3)))
    h = occ.intersect(o, d)
    inward = d[:, 0] > 0
    assert (h.surface[~inward] == -1).all() and (h.surface[inward] == 0).all()
    with np.errstate(divide="ignore"):
        per_axis = np.where(d > 0, (hi - o) / d, np.where(d < 0, (lo - o) / d, np.inf))
    assert np.array_equal(h.t[inward], per_axis[inward].min(axis=1))  # another wall
    assert (h.normal[inward, 0] != 1.0).all()  # never the x = lo wall it starts on
    occ = Occluders()
    occ.add_plane([0.0, 0.0, 0.1], [0.3, -0.2, 1.0])
    p = np.c_[rng.normal(size=(n, 2)), np.zeros(n)]
    nrm = unit(np.array([0.3, -0.2, 1.0]))
    p -= ((p - [0, 0, 0.1]) @ nrm)[:, None] * nrm  # onto the plane (within rounding)
    assert (occ.intersect(p, d).surface == -1).all()


def test_parallel_rays_and_rays_in_the_plane_miss_without_nan() -> None:
    occ = Occluders()
    occ.add_plane([0.0, 0.0, 0.0], [0.0, 1.0, 0.0])
    occ.add_box([2.0, 2.0, 2.0], [3.0, 3.0, 3.0])
    with np.errstate(all="raise"):
        h = occ.intersect([[0.0, 0.0, 0.0], [0.0, 1.0, 0.0], [2.0, 2.5, 0.0]],
                          [[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, 0.0, 1.0]])
    assert h.surface.tolist() == [-1, -1, 1] and h.t[2] == 2.0


def test_nearest_of_several_surfaces_albedo_and_tmax() -> None:
    occ = Occluders()
    occ.add_plane([0.0, 0.0, 12.0], [0.0, 0.0, 1.0], albedo=0.1, name="floor")
    occ.add_box([-1.0, -1.0, 8.0], [1.0, 1.0, 9.0], albedo=(0.2, 0.3, 0.4))
    occ.add_sphere([0.0, 0.0, 5.0], 1.0, albedo=(1.0, 0.0, 0.5))
    assert [s.kind for s in occ.surfaces] == ["plane", "box", "sphere"] and len(occ) == 3
    assert [s.name for s in occ.surfaces] == ["floor", "box1", "sphere2"]
    o = np.array([[0.0, 0, 0], [0.6, 0, 0], [0.99, 0.99, 0], [1.5, 0, 0]])
    d = np.tile([0.0, 0.0, 1.0], (4, 1))
    h = occ.intersect(o, d)
    assert h.surface.tolist() == [2, 2, 1, 0]
    assert h.t.tolist() == [4.0, pytest.approx(5.0 - 0.8, rel=1e-15), 8.0, 12.0]
    assert h.albedo.tolist() == [[1, 0, 0.5], [1, 0, 0.5], [0.2, 0.3, 0.4], [0.1] * 3]
    # t in (eps, tmax]: a hit exactly at tmax counts, one just beyond does not
    assert occ.intersect(o, d, tmax=h.t).surface.tolist() == [2, 2, 1, 0]
    assert (occ.intersect(o, d, tmax=np.nextafter(h.t, 0)).surface == -1).all()
    assert occ.intersect(o, d, tmax=8.5).surface.tolist() == [2, 2, 1, -1]
    assert (occ.intersect(o, d, tmax=0.0).surface == -1).all()
    facing(h, d)


# ------------------------------------------------------------------ meshes

def test_icosphere_mesh_agrees_with_the_sphere_within_the_tessellation(ico) -> None:
    r_in = inner_radius(ico)
    assert 1 - r_in < 1.2e-3  # 5120 faces
    occ = Occluders()
    occ.add_mesh(ico, albedo=0.7)
    n = 50000
    o, d = rays_at_ball(n, 7, reach=0.999)
    h = occ.intersect(o, d)
    t_out, t_in = sphere_t(o, d, np.zeros(3), 1.0), sphere_t(o, d, np.zeros(3), r_in)
    assert (h.surface == 0).all()  # every ray aims inside the unit ball's r_in core...
    core = np.isfinite(t_in)
    # ... the mesh lies between the ball of r_in and the unit ball, so
    assert (h.t >= t_out - 1e-12).all() and (h.t[core] <= t_in[core] + 1e-12).all()
    p = o + h.t[:, None] * d
    radius = np.linalg.norm(p, axis=1)
    assert radius.min() >= r_in - 1e-12 and radius.max() <= 1 + 1e-12
    assert np.abs(h.t - t_out).max() < 0.05  # grazing rays near the rim stretch the gap
    assert np.abs(h.t[core] - t_out[core]).max() <= (t_in - t_out)[core].max()
    # the facet normal is within the facet's cone of the radial direction
    assert (np.einsum("ij,ij->i", h.normal, p / radius[:, None]) >= r_in - 1e-12).all()
    facing(h, d)
    assert (h.albedo == 0.7).all()
    # from the centre: every ray hits at a distance in [r_in, 1]
    h = occ.intersect(np.zeros((n, 3)), d)
    assert (h.surface == 0).all() and h.t.min() >= r_in - 1e-12 and h.t.max() <= 1 + 1e-12
    facing(h, d)


def test_rays_leaving_a_mesh_point_do_not_hit_it_again(ico) -> None:
    occ = Occluders()
    occ.add_mesh(ico)
    o, d = rays_at_ball(20000, 8, reach=0.9)
    h = occ.intersect(o, d)
    p = o + h.t[:, None] * d
    through = occ.intersect(p, d)  # on into the sphere: the far side, not t ~ 0
    assert (through.surface == 0).all() and through.t.min() > 0.1
    chord = -2 * np.einsum("ij,ij->i", p, d)  # the unit sphere's chord from p
    assert np.abs(through.t - chord).max() < 0.01
    bounce = d - 2 * np.einsum("ij,ij->i", d, h.normal)[:, None] * h.normal
    assert (occ.intersect(p, bounce).surface == -1).all()  # out of a convex mesh: nothing
    # offset a little along the normal, as the photon tracer does: the same
    assert (occ.intersect(p + 1e-9 * h.normal, bounce).surface == -1).all()


def test_several_meshes_map_hits_to_their_surfaces_and_rebuild(ico) -> None:
    occ = Occluders()
    a = occ.add_mesh(ico, to_world=np.eye(4), name="a")
    occ.add_sphere([0.0, 0.0, -50.0], 1.0)
    o = np.array([[0.0, 0.0, -5.0], [6.0, 0.0, -5.0], [0.0, 0.0, 60.0]])
    d = np.array([[0.0, 0.0, 1.0], [0.0, 0.0, 1.0], [0.0, 0.0, -1.0]])
    assert occ.intersect(o, d).surface.tolist() == [a, -1, a]
    shift = np.eye(4)
    shift[:3, 3] = [6.0, 0.0, 0.0]
    b = occ.add_mesh(ico, to_world=shift, albedo=(0.0, 1.0, 0.0))
    occ.add_mesh((ico.vertices * 2 + [0, 0, 40.0], ico.faces), name="c")
    h = occ.intersect(o, d)
    assert h.surface.tolist() == [a, b, 3]
    assert abs(h.t[2] - 18.0) < 2 * (1 - inner_radius(ico)) + 1e-12
    assert h.albedo[1].tolist() == [0.0, 1.0, 0.0]


def test_to_world_scales_and_moves_the_mesh(ico) -> None:
    m = np.diag([2.0, 2.0, 2.0, 1.0])
    m[:3, 3] = [10.0, -3.0, 1.0]
    occ = Occluders()
    occ.add_mesh(ico, to_world=m)
    c = np.array([10.0, -3.0, 1.0])
    o, d = rays_at_ball(5000, 9, c, 2 * 0.9, 9.0)
    h = occ.intersect(o, d)
    r = np.linalg.norm(o + h.t[:, None] * d - c, axis=1)
    assert r.min() >= 2 * inner_radius(ico) - 1e-12 and r.max() <= 2 + 1e-12


def test_far_from_the_origin_the_scene_is_as_precise_as_at_the_origin(ico) -> None:
    def scene(offset: np.ndarray) -> Occluders:
        occ = Occluders()
        m = np.eye(4)
        m[:3, 3] = offset
        occ.add_mesh(ico, to_world=m)
        occ.add_sphere(offset + [3.0, 0.0, 0.0], 1.0)
        occ.add_box(offset - 6.0, offset + 6.0)
        occ.add_plane(offset + [0.0, 0.0, -0.5], [0.1, 0.0, 1.0])
        return occ

    rng = np.random.default_rng(10)
    n = 10000
    o_mesh, d_mesh = rays_at_ball(n, 13, reach=0.999, dist=2.5)
    o = np.concatenate([rng.uniform(-5, 5, (n, 3)), o_mesh])
    d = np.concatenate([unit(rng.normal(size=(n, 3))), d_mesh])
    offset = np.array([1e5, -1e5, 1e5])
    near, far = scene(np.zeros(3)).intersect(o, d), scene(offset).intersect(o + offset, d)
    assert np.array_equal(near.surface, far.surface)
    mesh = near.surface == 0
    assert mesh.sum() > n / 2 and (~mesh).sum() > n / 2
    err = np.abs(far.t - near.t)
    # coordinates near 1e5 carry 1.5e-11 of float64 rounding; float32 would give ~1e-2
    assert err[mesh].max() < 1e-8 and err[~mesh].max() < 1e-8
    np.testing.assert_allclose(far.normal, near.normal, atol=1e-9)
    # rays from far away (1e5) at a scene near the origin: precise as well
    o2, d2 = rays_at_ball(5000, 11, reach=0.9, dist=1e5)
    occ = Occluders()
    occ.add_mesh(ico)
    h = occ.intersect(o2, d2)
    step = 1e5 - 4.0
    close = occ.intersect(o2 + step * d2, d2)  # the same rays started 4 away
    assert (h.surface == 0).all() and (close.surface == 0).all()
    assert np.abs((h.t - step) - close.t).max() < 1e-9


def test_mesh_files_obj_ply_stl_glb_and_gltf(tmp_path: Path, ico) -> None:
    o, d = rays_at_ball(3000, 12, reach=0.9)
    ref = Occluders()
    ref.add_mesh(ico)
    want = ref.intersect(o, d)
    for ext, tol in (("ply", 1e-6), ("stl", 1e-6), ("obj", 1e-6), ("glb", 1e-6)):
        path = tmp_path / f"ico.{ext}"
        ico.export(path)
        occ = Occluders()
        occ.add_mesh(path)
        occ.add_mesh(path, to_world=trimesh.transformations.translation_matrix([100, 0, 0]))
        assert [s.name for s in occ.surfaces] == [path.name, path.name + "#1"]
        got = occ.intersect(o, d)
        assert (got.surface == 0).all() and np.abs(got.t - want.t).max() < tol, ext
    # a scene of two geometries, one moved by the scene graph: both are there
    scene = trimesh.Scene()
    scene.add_geometry(ico)
    box = trimesh.creation.box(extents=(1.0, 1.0, 1.0))
    scene.add_geometry(box, transform=trimesh.transformations.translation_matrix([5, 0, 0]))
    for name in ("two.glb", "two.gltf"):
        if name.endswith(".gltf"):
            for key, data in scene.export(file_type="gltf").items():
                (tmp_path / (name if key == "model.gltf" else key)).write_bytes(data)
        else:
            scene.export(tmp_path / name)
        occ = Occluders()
        occ.add_mesh(tmp_path / name)
        h = occ.intersect([[0.0, 0.0, -5.0], [5.0, 0.25, -5.0]], [[0.0, 0.0, 1.0]] * 2)
        assert h.surface.tolist() == [0, 0]
        assert abs(h.t[1] - 4.5) < 1e-6 and 4.0 <= h.t[0] <= 4.0 + 1e-3


def _refused(call, *words: str) -> BeamslError:
    with pytest.raises(BeamslError) as info:
        call()
    text = str(info.value)
    for w in words:
        assert w in text, text
    return info.value


def test_mesh_refusals_name_the_file(tmp_path: Path, monkeypatch) -> None:
    occ = Occluders()
    missing = tmp_path / "nope.obj"
    err = _refused(lambda: occ.add_mesh(missing), "file not found")
    assert err.where == str(missing)
    empty = tmp_path / "empty.obj"
    empty.write_text("# nothing\nv 0 0 0\nv 1 0 0\n")
    assert _refused(lambda: occ.add_mesh(empty), "no triangles").where == str(empty)
    nan = tmp_path / "nan.obj"
    nan.write_text("v 0 0 0\nv 1 0 0\nv nan 1 0\nf 1 2 3\n")
    assert _refused(lambda: occ.add_mesh(nan), "vertex 2", "not finite").where == str(nan)
    bad = tmp_path / "bad.ply"
    bad.write_bytes(b"not a ply\x00\x01")
    assert _refused(lambda: occ.add_mesh(bad), "cannot read mesh file").where == str(bad)
    other = tmp_path / "mesh.fbx"
    other.write_text("x")
    _refused(lambda: occ.add_mesh(other), "unknown format '.fbx'", ".obj, .ply")
    folder = tmp_path / "dir.obj"
    folder.mkdir()
    _refused(lambda: occ.add_mesh(folder), "a directory")
    big = tmp_path / "big.stl"
    trimesh.creation.icosphere(subdivisions=2).export(big)
    monkeypatch.setattr(occluders, "MAX_MESH_FILE_BYTES", 1000)
    _refused(lambda: occ.add_mesh(big), "too large", "1000 bytes")
    monkeypatch.undo()
    v = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0]])
    _refused(lambda: occ.add_mesh((v, np.zeros((0, 3), int))), "no triangles")
    _refused(lambda: occ.add_mesh((v * np.nan, [[0, 1, 2]])), "vertex 0", "not finite")
    _refused(lambda: occ.add_mesh((v, [[0, 1, 3]])), "face 0 names vertex 3")
    _refused(lambda: occ.add_mesh((v, [[0.0, 1.0, 2.0]])), "integers")
    _refused(lambda: occ.add_mesh((v, [[0, 1, 2]]), to_world=np.ones((4, 4))), "affine")
    _refused(lambda: occ.add_mesh((v, [[0, 1, 2]]), to_world=np.diag([0.0, 1, 1, 1])),
             "singular")
    _refused(lambda: occ.add_mesh((v, [[0, 1, 2]]), albedo=1.5), "albedo[0]", "[0, 1]")
    _refused(lambda: occ.add_mesh(42), "a mesh must be")
    assert len(occ) == 0


def test_confined_access_refuses_meshes_and_buffers_outside(tmp_path: Path) -> None:
    proj, outside = tmp_path / "proj", tmp_path / "outside"
    proj.mkdir()
    outside.mkdir()
    mesh = trimesh.creation.icosphere(subdivisions=1)
    mesh.export(proj / "ok.ply")
    mesh.export(outside / "secret.ply")
    access = FileAccess.confined_to(proj)
    occ = Occluders()
    occ.add_mesh(proj / "ok.ply", access=access)
    _refused(lambda: occ.add_mesh(outside / "secret.ply", access=access), OUTSIDE)
    _refused(lambda: occ.add_mesh(proj / ".." / "outside" / "secret.ply", access=access),
             OUTSIDE)
    (proj / "link.ply").symlink_to(outside / "secret.ply")
    _refused(lambda: occ.add_mesh(proj / "link.ply", access=access), OUTSIDE)
    # a glTF inside whose buffer lies outside: the buffer is refused
    files = trimesh.Scene([mesh]).export(file_type="gltf")
    tree = json.loads(files["model.gltf"])
    for i, buf in enumerate(tree["buffers"]):
        (outside / buf["uri"]).write_bytes(files[buf["uri"]])
        buf["uri"] = "../outside/" + buf["uri"]
    (proj / "model.gltf").write_text(json.dumps(tree))
    err = _refused(lambda: occ.add_mesh(proj / "model.gltf", access=access), OUTSIDE)
    assert err.where == str(proj / "model.gltf")
    occ.add_mesh(proj / "model.gltf")  # unconfined, it reads
    assert len(occ) == 2


def test_bad_surfaces_and_rays_are_refused() -> None:
    occ = Occluders()
    _refused(lambda: occ.add_plane([0, 0, 0], [0, 0, 0]), "zero vector")
    _refused(lambda: occ.add_plane([0, np.nan, 0], [0, 0, 1]), "'point[1]'", "not finite")
    _refused(lambda: occ.add_box([0, 0, 0], [1, 0, 1]), "lo[1]")
    _refused(lambda: occ.add_sphere([0, 0, 0], -1.0), "'radius'")
    _refused(lambda: occ.add_sphere([0, 0, 0], np.inf), "'radius'")
    _refused(lambda: occ.add_sphere([0, 0, 0], 1.0, albedo=(0.5, np.nan, 0.5)), "albedo[1]")
    _refused(lambda: occ.add_sphere([0, 0, 0], "1"), "'radius' must be a number")
    occ.add_sphere([0, 0, 0], 1.0, name="ball")
    _refused(lambda: occ.add_box([0, 0, 0], [1, 1, 1], name="ball"), "already", "'ball'")
    _refused(lambda: occ.intersect([[0, 0, np.nan]], [[0, 0, 1]]), "ray 0", "'origins'")
    _refused(lambda: occ.intersect([[0, 0, 0], [0, 0, 0]], [[0, 0, 1], [0, 0, 0]]),
             "ray 1", "zero length")
    _refused(lambda: occ.intersect([[0, 0, 0]], [[0, 0, 1]], tmax=-1.0), "'tmax'")
    _refused(lambda: occ.intersect([[0, 0, 0]], [[0, 0, 1]], tmax=np.nan), "'tmax'")
    _refused(lambda: occ.intersect([[0, 0]], [[0, 0]]), "(n, 3)")
    h = occ.intersect(np.zeros((0, 3)), np.zeros((0, 3)))
    assert h.t.shape == (0,) and h.normal.shape == (0, 3)
    # directions need not be unit: t is the distance along the normalised direction
    assert Occluders().intersect([[0, 0, 0]], [[0, 0, 1]]).surface.tolist() == [-1]
    assert occ.intersect([[0, 0, -3.0]], [[0, 0, 1e-200]]).t.tolist() == [2.0]


def test_eps_is_relative_to_the_coordinates() -> None:
    for scale in (1e-6, 1.0, 1e6):
        occ = Occluders()
        occ.add_sphere([0.0, 0.0, 0.0], scale)
        # a hit farther than eps counts, even tiny at a tiny scale ...
        o = np.array([[0.0, 0.0, -scale * (1 + 1e-8)]])
        assert occ.intersect(o, [[0.0, 0.0, 1.0]]).t[0] == pytest.approx(scale * 1e-8,
                                                                          rel=1e-6)
        # ... one at t <= eps (the point the ray starts on) does not
        o = np.array([[0.0, 0.0, -scale * (1 + EPS_REL / 4)]])
        assert occ.intersect(o, [[0.0, 0.0, 1.0]]).t[0] == pytest.approx(2 * scale)


# ------------------------------------------------------------------ clipping beams

def _spot(count: int = 20000) -> Beams:
    return spot_light_beams([0.0, 0.0, 0.0], [0.0, 0.0, 1.0], 0.5, [1.0, 2.0, 3.0], count,
                            0.01, max_length=10.0, seed=2)


def _blocked_fraction(radius: float, dist: float, cone: float) -> float:
    """The share of a cone's solid angle that a sphere inside it covers."""
    return (1 - math.sqrt(1 - (radius / dist) ** 2)) / (1 - math.cos(cone))


def test_clip_beams_through_an_analytic_sphere() -> None:
    beams = _spot()
    beams = replace(beams, attributes={"k": np.arange(len(beams), dtype=float)})
    c = np.array([0.3, -0.2, 4.0])
    occ = Occluders()
    occ.add_sphere(c, 1.0)
    clipped = clip_beams(beams, occ)
    blocked = clipped.length < 10.0
    assert np.array_equal(clipped.length[~blocked], beams.length[~blocked])
    end = clipped.start + clipped.length[:, None] * clipped.direction
    assert np.abs(np.linalg.norm(end[blocked] - c, axis=1) - 1.0).max() < 1e-12
    p = _blocked_fraction(1.0, float(np.linalg.norm(c)), 0.5)
    sigma = math.sqrt(p * (1 - p) / len(beams))
    assert abs(blocked.mean() - p) < 4 * sigma
    for key in ("start", "direction", "radius", "power", "beam_id"):
        assert np.array_equal(getattr(clipped, key), getattr(beams, key)), key
    assert np.array_equal(clipped.attributes["k"], beams.attributes["k"])
    assert clip_beams(beams, Occluders()) is beams


def test_clip_beams_through_a_sphere_mesh(ico) -> None:
    beams = _spot()
    c = np.array([0.3, -0.2, 4.0])
    m = np.eye(4)
    m[:3, 3] = c
    occ = Occluders()
    occ.add_mesh(ico, to_world=m)
    clipped = clip_beams(beams, occ)
    blocked = clipped.length < 10.0
    end = clipped.start + clipped.length[:, None] * clipped.direction
    r = np.linalg.norm(end[blocked] - c, axis=1)
    r_in = inner_radius(ico)
    assert r.min() >= r_in - 1e-12 and r.max() <= 1 + 1e-12
    dist = float(np.linalg.norm(c))
    lo, hi = _blocked_fraction(r_in, dist, 0.5), _blocked_fraction(1.0, dist, 0.5)
    sigma = math.sqrt(hi * (1 - hi) / len(beams))
    assert lo - 4 * sigma < blocked.mean() < hi + 4 * sigma


def test_clip_beams_cuts_curved_beams_at_their_first_hit() -> None:
    """A polyline ends where it first meets a surface, radius and power interpolated."""
    verts = [[0, 0, 0], [0, 0, 1.0], [0, 1.0, 2.0], [0, 1.0, 4.0],   # crosses z = 1.5
             [1, 0, 0], [1, 0, 1.0],                                  # stays below it
             [2, 0, 1.5], [2, 0, 3.0]]                                # starts on it
    curves = CurvedBeams(verts, [0, 4, 6, 8], [0.1, 0.2, 0.3, 0.4, 0.1, 0.1, 0.1, 0.1],
                         np.arange(8.0)[:, None] * [1, 1, 1], beam_id=[7, 8, 9],
                         attributes={"age": [1.0, 2.0, 3.0]})
    occ = Occluders()
    occ.add_plane([0, 0, 1.5], [0, 0, 1.0])
    out = clip_beams(Beams(curves=curves), occ).curves
    assert out is not None
    assert list(out.beam_id) == [7, 8, 9] and list(out.attributes["age"]) == [1, 2, 3]
    assert list(out.offsets) == [0, 3, 5, 7]
    assert np.allclose(out.vertices[:3], [[0, 0, 0], [0, 0, 1], [0, 0.5, 1.5]])
    assert np.allclose(out.radius[:3], [0.1, 0.2, 0.25])
    assert np.allclose(out.power[2], [1.5, 1.5, 1.5])
    assert np.allclose(out.vertices[3:5], [[1, 0, 0], [1, 0, 1]])
    # starting on the plane it is not hit there (the self-hit rule), so it runs on
    assert np.allclose(out.vertices[5:7], [[2, 0, 1.5], [2, 0, 3.0]])


def test_a_closed_box_room_mesh_from_inside_is_exact_to_rounding() -> None:
    lo, hi = np.array([-1.0, -2.0, -3.0]), np.array([1.0, 2.0, 3.0])
    room = trimesh.creation.box(bounds=[lo, hi])
    flat = np.array([[0.0, 0.0, 0.0], [1.0, 1.0, 1.0], [2.0, 2.0, 2.0]])  # zero area
    occ = Occluders()
    occ.add_mesh((np.concatenate([room.vertices, flat]),
                  np.concatenate([room.faces, [[8, 9, 10]]])))
    rng = np.random.default_rng(14)
    n = 20000
    o = lo + (hi - lo) * rng.random((n, 3))
    d = unit(rng.normal(size=(n, 3)))
    h = occ.intersect(o, d)
    with np.errstate(divide="ignore"):
        per_axis = np.where(d > 0, (hi - o) / d, np.where(d < 0, (lo - o) / d, np.inf))
    assert (h.surface == 0).all()
    np.testing.assert_allclose(h.t, per_axis.min(axis=1), rtol=1e-12, atol=1e-13)
    facing(h, d)
    # on from the hit points, mirrored: another wall, never the one the ray starts on
    p = o + h.t[:, None] * d
    bounce = d - 2 * np.einsum("ij,ij->i", d, h.normal)[:, None] * h.normal
    again = occ.intersect(p, bounce)
    assert (again.surface == 0).all()
    assert (np.einsum("ij,ij->i", again.normal, h.normal) < 0.5).all()


@pytest.mark.parametrize("offset", [0.0, 1e5])
def test_photons_bouncing_in_a_closed_room_never_leak(offset: float) -> None:
    """Diffuse bounces from the hit points themselves (no offset along the normal) in a
    closed room of meshes with two blocks and a torus: every ray hits, inside the room."""
    shift = np.eye(4)
    shift[:3, 3] = offset
    occ = Occluders()
    occ.add_mesh(trimesh.creation.box(bounds=[[-50, 0, -50], [50, 60, 50]]).subdivide(),
                 to_world=shift)
    occ.add_mesh(trimesh.creation.box(bounds=[[-20, 0, -20], [0, 30, 0]]), to_world=shift)
    occ.add_mesh(trimesh.creation.box(bounds=[[5, 0, 5], [25, 15, 25]]), to_world=shift)
    torus = trimesh.creation.torus(major_radius=10, minor_radius=3)
    shift[:3, 3] += [0.0, 45.0, 0.0]
    occ.add_mesh(torus, to_world=shift)
    rng = np.random.default_rng(15)
    n = 20000
    o = np.tile(offset + np.array([0.0, 55.0, 30.0]), (n, 1))
    d = unit(rng.normal(size=(n, 3)))
    for _ in range(5):
        h = occ.intersect(o, d)
        assert (h.surface >= 0).all()
        o = o + h.t[:, None] * d
        q = o - offset
        assert (np.abs(q[:, [0, 2]]) <= 50 + 1e-9).all()
        assert ((q[:, 1] >= -1e-9) & (q[:, 1] <= 60 + 1e-9)).all()
        d = unit(rng.normal(size=(n, 3)))  # uniform over the hemisphere the normal faces
        d = np.where((np.einsum("ij,ij->i", d, h.normal) < 0)[:, None], -d, d)


def test_camera_rays_stop_at_the_nearest_surface() -> None:
    """A wall hides the fog behind it: the render equals one with the wall's depth image,
    and a depth image nearer than the wall still wins."""
    from dataclasses import replace

    import beamsl
    from beamsl.generation.occluders import stop_camera_rays
    rng = np.random.default_rng(4)
    n = 300
    beams = beamsl.Beams(start=rng.uniform(-2, 2, (n, 3)), direction=rng.normal(size=(n, 3)),
                         length=rng.uniform(0.5, 3, n), radius=0.15, power=1.0)
    cam = beamsl.Camera(position=(0, 0, 5), look_at=(0, 0, 0), fov=40, width=40, height=30)
    occ = Occluders()
    occ.add_plane([0, 0, 0.5], [0, 0, 1.0])  # the wall z = 0.5, 4.5 in front of the eye
    stopped = stop_camera_rays(cam, occ)
    assert np.allclose(stopped.depth, 4.5, rtol=1e-12)
    shader = beamsl.compile("shader physical() { }")
    med = beamsl.Medium(sigma_s=0.3, sigma_a=0.05)
    walled = beamsl.render(shader, beams, stopped, med).image
    depth = beamsl.render(shader, beams, replace(cam, depth=np.full((30, 40), 4.5)), med).image
    open_ = beamsl.render(shader, beams, cam, med).image
    assert np.allclose(walled, depth, rtol=1e-6, atol=1e-9)
    assert walled.sum() < 0.8 * open_.sum()
    near = stop_camera_rays(replace(cam, depth=np.full((30, 40), 2.0)), occ)
    assert np.allclose(near.depth, 2.0)
    # a wall seen by part of the image only: rays past its edge stay unbounded
    occ2 = Occluders()
    occ2.add_box([0.0, -5, -1], [5, 5, 0.5])
    half = stop_camera_rays(cam, occ2).depth
    assert np.allclose(half[:, 25:], 4.5) and np.all(half[:, :15] > 1e30)
