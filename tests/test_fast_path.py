"""The render kernel's fast path (docs/kernel.md): binning flags the (tile, segment) pairs
whose chords no pixel-centre ray of the tile can have clipped, and the kernel takes the
closed-form Equation 3 sample for them.  The flags must be conservative (checked against
the float64 geometry), common where beams are long, and the image must not depend on them."""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

import beamsl
from beamsl.base.diagnostics import BeamslError
from beamsl.renderer.beams import Segments
from beamsl.renderer.binning import bin_segments
from beamsl.renderer.geometry import _axis_approach, _end_planes, _tube_interval

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
from benchmarks import scenes  # noqa: E402

FAST = beamsl.RenderOptions(fast_path=True)
EXACT = beamsl.RenderOptions(fast_path=False)


def rel_l2(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.linalg.norm(np.asarray(a, np.float64) - b) / np.linalg.norm(b))


def unclipped_margin(seg: Segments, cam: beamsl.Camera, tile: int,
                     depth: np.ndarray | None = None) -> tuple[int, int, float]:
    """Over the fast pairs of ``seg``'s binning: their count, the hit (pixel, segment)
    samples among them, and the least gap (relative to t*) by which a hit's tube chord
    [k0, k1] clears the end planes and the eye in float64 (> 0: unclipped)."""
    bins = bin_segments(seg, cam, tile=tile, depth_tmax=depth, fast=True)
    assert bins.tile_fast is not None and len(bins.tile_fast) == len(bins.tile_items)
    rays = cam.ray_directions()
    tiles = np.repeat(np.arange(bins.ntiles), np.diff(bins.tile_offsets))
    shift = np.asarray(seg.camera_position, np.float64) - cam.position
    hits, worst = 0, np.inf
    for k in np.flatnonzero(bins.tile_fast):
        ty, tx = divmod(int(tiles[k]), bins.tiles_x)
        i = bins.tile_items[k]
        a = rays[ty * tile:(ty + 1) * tile, tx * tile:(tx + 1) * tile].reshape(-1, 3)
        w = (seg.start[i].astype(np.float64) + shift)[None]
        d = seg.direction[i].astype(np.float64)[None]
        cos_ad, _, has_k, inv_s, tstar, u = _axis_approach(a, w, d)
        in_tube, _, k0, k1 = _tube_interval(u, float(seg.radius[i]), tstar, inv_s, has_k)
        _, _, _, a0, a1 = _end_planes(w, d, cos_ad, float(seg.length[i]))
        hit = in_tube & (k1 > k0)
        if hit.any():
            hits += int(hit.sum())
            gap = np.minimum.reduce([k0 - a0, a1 - k1, k0])[hit] / np.abs(tstar[hit])
            worst = min(worst, float(gap.min()))
    return int(bins.tile_fast.sum()), hits, worst


def test_fast_pairs_are_unclipped_and_common() -> None:
    cam = scenes.camera(320, 180)
    spot = scenes.SpotFog()
    seg = spot.beams(1500, spot.radius(1500)).segments(cam.position)
    n, hits, gap = unclipped_margin(seg, cam, 32)
    pairs = len(bin_segments(seg, cam).tile_items)
    assert n > 0.9 * pairs and hits > 10_000 and gap > 0, (n, pairs, hits, gap)
    dense = scenes.DenseThin()
    seg = dense.beams(4000, 0.003).segments(cam.position)
    n, hits, gap = unclipped_margin(seg, cam, 16)
    assert n > 1000 and hits > 500 and gap > 0, (n, hits, gap)


def test_fast_pairs_stay_clear_of_ends_the_eye_and_parallel_views() -> None:
    rng = np.random.default_rng(4)
    cam = beamsl.Camera(position=(0, 0, 0), look_at=(0, 0, -1), fov=70, width=96, height=80)
    n = 300
    start = rng.uniform((-3, -3, -8), (3, 3, 1), (n, 3))
    d = rng.normal(size=(n, 3))
    d[:40] = [0, 0, -1] + 0.01 * rng.normal(size=(40, 3))   # seen end-on
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    length = rng.uniform(0.1, 6, n)
    radius = rng.uniform(0.01, 0.4, n)
    beams = beamsl.Beams(start, d, length, radius, 1.0)
    depth = np.full((80, 96), 5.0)
    for dep in (None, depth):
        count, hits, gap = unclipped_margin(beams.segments(cam.position), cam, 8, dep)
        assert count > 30 and hits > 300 and gap > 0, (count, hits, gap)


def _cases() -> list[tuple[str, beamsl.Shader, beamsl.Beams, beamsl.Camera, beamsl.Medium,
                          int]]:
    spot, dense, curved = scenes.SpotFog(), scenes.DenseThin(), scenes.CurvedArt()
    cam = scenes.camera(96, 54)
    return [("spot", beamsl.compile(spot.shader_source), spot.beams(400, spot.radius(400)),
             cam, spot.medium, 32),
            ("dense", beamsl.compile(dense.shader_source), dense.beams(1500, 0.01),
             scenes.camera(192, 108), dense.medium, 16),
            ("curved", beamsl.compile(curved.shader_source), curved.beams(30, 0.02),
             scenes.camera(192, 108), curved.medium, 16)]


@pytest.mark.parametrize("case", range(3))
def test_fast_path_matches_exact_path_and_interpreter(case: int) -> None:
    name, shader, beams, cam, medium, tile = _cases()[case]
    fast = beamsl.render(shader, beams, cam, medium,
                         options=beamsl.RenderOptions(tile=tile, fast_path=True))
    exact = beamsl.render(shader, beams, cam, medium,
                          options=beamsl.RenderOptions(tile=tile, fast_path=False))
    interp = beamsl.render(shader, beams, cam, medium, backend="interp")
    # curved scenes' short joints leave few pairs unclipped
    share = {"spot": 0.3, "dense": 0.05, "curved": 0.0}[name]
    assert fast.stats["fast_pairs"] > share * fast.stats["pairs"], fast.stats
    assert exact.stats["fast_pairs"] == 0
    # both paths share the tube's arithmetic (runtime bsl_beam_tube): the same bits here
    assert rel_l2(fast.image, exact.image) <= 1e-5
    assert np.array_equal(fast.image, exact.image), name
    assert rel_l2(fast.image, interp.image) <= 1e-4, (name, rel_l2(fast.image, interp.image))


def test_depth_clipped_pairs_leave_the_fast_path() -> None:
    spot = scenes.SpotFog()
    shader = beamsl.compile(spot.shader_source)
    beams = spot.beams(300, spot.radius(300))
    depth = np.full((54, 96), 6.3)   # cuts through the cone, in front of the axis of view
    depth[:, :48] = 100.0
    cam = beamsl.Camera(position=(0.0, 0.0, 6.0), look_at=(0, 0, 0), fov=40, width=96,
                        height=54, depth=depth)
    fast = beamsl.render(shader, beams, cam, spot.medium, options=FAST)
    exact = beamsl.render(shader, beams, cam, spot.medium, options=EXACT)
    interp = beamsl.render(shader, beams, cam, spot.medium, backend="interp")
    plain = beamsl.render(shader, beams, scenes.camera(96, 54), spot.medium)
    assert fast.stats["fast_pairs"] > 0
    assert np.array_equal(fast.image, exact.image)
    assert rel_l2(fast.image, interp.image) <= 1e-5
    assert rel_l2(fast.image, plain.image) > 1e-2   # the depth does clip


def test_fast_path_option_is_checked() -> None:
    with pytest.raises(BeamslError, match="'fast_path'"):
        beamsl.RenderOptions(fast_path="yes")
