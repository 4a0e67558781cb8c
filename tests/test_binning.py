"""Screen-space binning: conservative against the float64 and the OpenCL samples, culls what
it should, and refines long diagonal footprints."""
from __future__ import annotations

import numpy as np
import pytest

from beamsl.base.diagnostics import BeamslError
from beamsl.renderer.beams import Beams, CurvedBeams
from beamsl.renderer.binning import beam_wedges, bin_segments
from beamsl.renderer.camera import Camera
from beamsl.renderer.geometry import beam_samples
from cl_util import build_kernel, run_kernel

HIT_KERNEL = r"""
__kernel void hits(__global const float *cam, __global const float *depth,
                   __global const float *seg, __global int *out)
{
    int pix = get_global_id(0), s = get_global_id(1);
    int width = (int)cam[11], npix = get_global_size(0);
    BslDir a = bsl_camera_ray(cam[0], cam[1], cam[2], cam[3], cam[4], cam[5], cam[6], cam[7],
                              cam[8], cam[9], cam[10], cam[11], cam[12],
                              (float)(pix % width), (float)(pix / width));
    float tmax = bsl_camera_tmax(a, cam[0], cam[1], cam[2], depth[pix]);
    __global const float *b = seg + 8 * s;
    BslSample x = bsl_beam_sample(a.x, a.y, a.z, tmax, b[0], b[1], b[2], b[3], b[4], b[5],
                                  b[6], b[7]);
    out[s * npix + pix] = x.hit != 0;
}
"""


def unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def scene(rng: np.random.Generator, cam: Camera) -> Beams:
    """Beams in front, crossing the camera plane, behind, around and through the eye."""
    c = cam.position
    f, r, t = cam.basis()
    starts, dirs, lengths, radii = [], [], [], []

    def add(start, direction, length, radius):
        starts.append(start)
        dirs.append(direction)
        lengths.append(length)
        radii.append(radius)

    for _ in range(120):  # in front, any orientation
        add(c + f * rng.uniform(1, 30) + (r * rng.normal() + t * rng.normal()) * 6,
            rng.normal(size=3), rng.uniform(0, 15), 10 ** rng.uniform(-3, 0.5))
    for _ in range(60):   # crossing the camera plane, beside and above the eye
        side = (r * rng.normal() + t * rng.normal()) * rng.uniform(0.05, 5)
        add(c - f * rng.uniform(0.5, 10) + side, f + rng.normal(size=3) * 0.7,
            rng.uniform(2, 30), 10 ** rng.uniform(-2, 0))
    for _ in range(30):   # wholly behind
        add(c - f * rng.uniform(3, 20) + rng.normal(size=3), rng.normal(size=3),
            rng.uniform(0, 2), 0.5)
    for _ in range(20):   # the eye inside, or nearly on the surface
        radius = rng.uniform(0.1, 2)
        d = unit(rng.normal(size=3))
        off = unit(np.cross(d, rng.normal(size=3))) * radius * rng.uniform(0.5, 1.05)
        add(c + off - d * rng.uniform(0, 3), d, rng.uniform(1, 6), radius)
    for _ in range(20):   # long and far
        add(c + f * rng.uniform(20, 200) + rng.normal(size=3) * 50, rng.normal(size=3),
            rng.uniform(100, 1000), rng.uniform(0.1, 3))
    counts = rng.integers(2, 7, 15)
    verts = (c + f * 8 + np.cumsum(rng.normal(size=(counts.sum(), 3)) * 2, axis=0)
             - np.repeat(np.cumsum(rng.normal(size=(15, 3)), axis=0), counts, axis=0))
    curves = CurvedBeams(verts, np.concatenate([[0], np.cumsum(counts)]),
                         rng.uniform(0.05, 0.8, counts.sum()))
    return Beams(np.array(starts), np.array(dirs), np.array(lengths), np.array(radii), 1.0,
                 curves=curves)


def reference_hits(seg, cam: Camera, tmax: np.ndarray) -> np.ndarray:
    """(npix, nseg) float64 hits on the float32 segment data the device would see."""
    shift = seg.camera_position - cam.position
    w = seg.start.astype(np.float64) + shift
    d = seg.direction.astype(np.float64)
    a = cam.ray_directions().reshape(-1, 1, 3)
    return beam_samples(a, tmax.reshape(-1, 1), w[None], d[None],
                        seg.length.astype(np.float64)[None],
                        seg.radius.astype(np.float64)[None])["hit"]


def opencl_hits(seg, cam: Camera, depth: np.ndarray | None) -> np.ndarray:
    kernel = build_kernel(HIT_KERNEL, "hits", 1, ["camera.cl", "beam_geometry.cl"])
    f, r, t = cam.basis()
    params = np.concatenate([f, r, t, [cam.tan_half_fov, cam.aspect, cam.width, cam.height]])
    shift = seg.camera_position - cam.position
    data = np.concatenate([seg.start.astype(np.float64) + shift, seg.direction,
                           seg.length[:, None], seg.radius[:, None]], axis=1)
    npix = cam.width * cam.height
    depth = np.full(npix, np.inf) if depth is None else depth.ravel()
    out = np.zeros(len(seg) * npix, np.int32)
    run_kernel(kernel, (npix, len(seg)), [params.astype(np.float32), depth.astype(np.float32),
                                          data.astype(np.float32)], [out])
    return out.reshape(len(seg), npix).T != 0


def covered(bins, cam: Camera, nseg: int) -> np.ndarray:
    """(npix, nseg): is the segment in the list of the pixel's tile."""
    per_tile = np.zeros((bins.ntiles, nseg), bool)
    tile_of_item = np.repeat(np.arange(bins.ntiles), np.diff(bins.tile_offsets))
    per_tile[tile_of_item, bins.tile_items] = True
    py, px = np.divmod(np.arange(cam.width * cam.height), cam.width)
    return per_tile[(py // bins.tile) * bins.tiles_x + px // bins.tile]


def check_structure(bins, nseg: int) -> None:
    assert bins.tile_offsets.dtype == np.int32 and bins.tile_items.dtype == np.int32
    assert bins.tile_offsets[0] == 0 and bins.tile_offsets[-1] == len(bins.tile_items)
    assert np.all(np.diff(bins.tile_offsets) >= 0)
    assert np.all((bins.tile_items >= 0) & (bins.tile_items < nseg))
    for i in range(bins.ntiles):
        lst = bins.tile_items[bins.tile_offsets[i]:bins.tile_offsets[i + 1]]
        assert np.all(np.diff(lst) > 0)
    assert bins.stats["pairs"] == len(bins.tile_items)


@pytest.mark.parametrize("seed, tile, fov", [(1, 8, 50.0), (2, 16, 100.0), (3, 5, 20.0)])
def test_binning_is_conservative(seed: int, tile: int, fov: float) -> None:
    rng = np.random.default_rng(seed)
    pos = rng.normal(size=3) * 1e4
    cam = Camera(position=pos, look_at=pos + rng.normal(size=3), up=rng.normal(size=3), fov=fov,
                 width=61, height=37)
    seg = scene(rng, cam).segments(cam.position + rng.normal(size=3))
    bins = bin_segments(seg, cam, tile=tile)
    check_structure(bins, len(seg))
    cover = covered(bins, cam, len(seg))
    hits = reference_hits(seg, cam, cam.ray_tmax()) | opencl_hits(seg, cam, None)
    assert hits.sum() > 5000
    missed = hits & ~cover
    assert not missed.any(), np.unique(np.nonzero(missed)[1])
    stats = bins.stats
    assert stats["culled_behind"] >= 30 and stats["covers_all"] >= 5
    # not much slack: few tiles listed for a segment no pixel of the tile hits
    tile_hit = np.zeros((bins.ntiles, len(seg)), bool)
    py, px = np.divmod(np.arange(cam.width * cam.height), cam.width)
    np.logical_or.at(tile_hit, (py // tile) * bins.tiles_x + px // tile, hits)
    assert stats["pairs"] <= 1.6 * tile_hit.sum() + 50, (stats, int(tile_hit.sum()))


@pytest.mark.parametrize("seed", [4, 5])
def test_wedge_test_keeps_every_hit_and_rejects_most_misses(seed: int) -> None:
    rng = np.random.default_rng(seed)
    pos = rng.normal(size=3) * 1e3
    cam = Camera(position=pos, look_at=pos + rng.normal(size=3), fov=70.0, width=48, height=40)
    seg = scene(rng, cam).segments(cam.position)
    normal, bound = beam_wedges(seg.start, seg.direction, seg.length, seg.radius)
    assert np.all(bound > 0) and np.all(bound <= 2.0)
    assert (bound == 2.0).sum() >= 5  # the eye inside or next to a capsule
    rays = cam.ray_directions().reshape(-1, 3).astype(np.float32).astype(np.float64)
    passes = np.abs(rays @ normal.T) <= bound
    hits = reference_hits(seg, cam, cam.ray_tmax()) | opencl_hits(seg, cam, None)
    assert hits.sum() > 5000
    assert not (hits & ~passes).any()
    # the wedge is the capsule's side bound only: its ends are the binning's job
    assert passes.sum() < 0.5 * passes.size


def test_depth_culling_is_conservative_and_culls() -> None:
    rng = np.random.default_rng(9)
    cam = Camera(position=(0, 0, 0), look_at=(0, 0, -1), fov=60, width=48, height=40)
    depth = np.full((40, 48), 12.0)
    depth[:, :20] = 4.0
    depth[25:, 30:] = rng.uniform(1, 30, (15, 18))
    cam = Camera(position=(0, 0, 0), look_at=(0, 0, -1), fov=60, width=48, height=40, depth=depth)
    seg = scene(rng, cam).segments(cam.position)
    tmax = cam.ray_tmax()
    bins = bin_segments(seg, cam, tile=8, depth_tmax=tmax)
    plain = bin_segments(seg, cam, tile=8)
    check_structure(bins, len(seg))
    hits = reference_hits(seg, cam, tmax) | opencl_hits(seg, cam, depth)
    assert hits.sum() > 1000
    assert not (hits & ~covered(bins, cam, len(seg))).any()
    assert bins.stats["pairs"] < 0.9 * plain.stats["pairs"]
    assert bins.stats["culled_depth"] + bins.stats["culled_depth_pairs"] > 0


def test_wholly_behind_beams_are_culled_and_the_eye_inside_covers_all() -> None:
    cam = Camera(position=(0, 0, 0), look_at=(0, 0, -1), fov=90, width=64, height=64)
    b = Beams([[-5, 0, 3], [-0.5, 0.3, 0], [-1, 0, 0.5], [0, 0, -1], [-1, 0.5002, 0]],
              [[1, 0, 0], [1, 0, 0], [0, 0, 1], [0, 0, -1], [1, 0, 0]], [10, 1, 5, 0, 2],
              [1, 0.31, 0.1, 0.05, 0.5], 1)
    bins = bin_segments(b.segments(cam.position), cam, tile=16)
    assert bins.stats["culled_behind"] == 2  # beams 0 and 2: wholly behind the eye
    for ty in range(4):
        for tx in range(4):
            items = bins.items(tx, ty)
            assert 0 not in items and 2 not in items
    # beam 1's capsule contains the eye, beam 4's nearly touches it: every tile lists them
    assert all(1 in bins.items(tx, ty) and 4 in bins.items(tx, ty)
               for tx in range(4) for ty in range(4))
    assert bins.stats["covers_all"] == 2
    # beam 3 (zero length) is a tiny sphere dead ahead: the centre tiles only
    holding = {(tx, ty) for tx in range(4) for ty in range(4) if 3 in bins.items(tx, ty)}
    assert holding == {(1, 1), (2, 1), (1, 2), (2, 2)}


def test_long_diagonal_beam_does_not_take_its_bounding_box() -> None:
    cam = Camera(position=(0, 0, 0), look_at=(0, 0, -1), fov=60, width=256, height=256)
    b = Beams([[-20, -20, -30]], [[1, 1, 0]], [40 * np.sqrt(2)], [0.05], 1)
    bins = bin_segments(b.segments(cam.position), cam, tile=16)
    n = bins.stats["pairs"]
    assert bins.stats["candidate_pairs"] == 256
    assert 16 <= n <= 3 * 16, n  # the diagonal and its neighbours
    tiles = {(tx, ty) for tx in range(16) for ty in range(16) if len(bins.items(tx, ty))}
    assert all(abs(tx - (15 - ty)) <= 1 for tx, ty in tiles)


def test_beam_crossing_the_camera_plane_beside_the_eye_stays_at_the_edge() -> None:
    cam = Camera(position=(0, 0, 0), look_at=(0, 0, -1), fov=60, width=128, height=128)
    # a thin beam 3 to the right of the eye running from behind it to far in front
    b = Beams([[3, 0, 10]], [[0, 0, -1]], [200], [0.05], 1)
    bins = bin_segments(b.segments(cam.position), cam, tile=16)
    tiles = {(tx, ty) for tx in range(8) for ty in range(8) if len(bins.items(tx, ty))}
    assert tiles and all(ty in (3, 4) and tx >= 4 for tx, ty in tiles)
    rays = cam.ray_directions().reshape(-1, 3)
    hits = beam_samples(rays, np.inf, np.array([3.0, 0, 10]), np.array([0, 0, -1.0]), 200,
                        0.05)["hit"]
    py, px = np.divmod(np.flatnonzero(hits), 128)
    assert {(x // 16, y // 16) for x, y in zip(px, py)} <= tiles


def test_bad_arguments() -> None:
    cam = Camera(width=8, height=8)
    seg = Beams([[0, 0, -5]], [[1, 0, 0]], [1], [1], 1).segments(cam.position)
    with pytest.raises(BeamslError, match="'tile'"):
        bin_segments(seg, cam, tile=0)
    with pytest.raises(BeamslError, match="'depth_tmax' must have shape"):
        bin_segments(seg, cam, depth_tmax=np.ones((4, 4)))
    empty = Beams().segments(cam.position)
    bins = bin_segments(empty, cam, tile=4)
    assert len(bins.tile_items) == 0 and len(bins.tile_offsets) == 5


def test_grouped_steps_give_the_same_lists(monkeypatch: pytest.MonkeyPatch) -> None:
    rng = np.random.default_rng(12)
    cam = Camera(position=(0, 0, 0), look_at=(0, 0, -1), fov=60, width=90, height=70)
    seg = scene(rng, cam).segments(cam.position)
    whole = bin_segments(seg, cam, tile=8)
    monkeypatch.setattr("beamsl.renderer.binning._MAX_ROWS", 7)
    monkeypatch.setattr("beamsl.renderer.binning._CHUNK", 50)
    steps = bin_segments(seg, cam, tile=8)
    assert whole.stats == steps.stats and whole.stats["pairs"] > 1000
    np.testing.assert_array_equal(whole.tile_offsets, steps.tile_offsets)
    np.testing.assert_array_equal(whole.tile_items, steps.tile_items)


def test_closed_form_tangent_slopes_hold_the_angle_ranges() -> None:
    """Capsules wholly in front take their slope range from the tangents' closed form: the
    range the tangents' angles give, to the angles' float64 rounding."""
    from beamsl.renderer.binning import _slope_range, _slope_range_angles
    rng = np.random.default_rng(1)
    n = 20000
    x0, z0, x1, z1 = rng.uniform(-5, 5, (4, n))
    z0, z1 = np.abs(z0) + 0.01, np.abs(z1) + 0.01
    r = rng.uniform(1e-4, 0.5, n)
    lo, hi, behind = _slope_range(x0, z0, x1, z1, r)
    lo2, hi2, behind2 = _slope_range_angles(x0, z0, x1, z1, r)
    front = (z0 > 2 * r) & (z1 > 2 * r)
    assert 0.5 < front.mean() < 1 and np.array_equal(behind, behind2)
    scale = 1 + np.maximum(np.abs(lo2), np.abs(hi2))
    assert np.all(np.abs(lo - lo2)[front] <= 1e-9 * scale[front])
    assert np.all(np.abs(hi - hi2)[front] <= 1e-9 * scale[front])
    assert np.array_equal(lo[~front], lo2[~front]) and np.array_equal(hi[~front], hi2[~front])
