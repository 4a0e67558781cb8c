"""Per (tile, segment) block masks (docs/kernel.md): binning marks the 4x4 blocks of each
tile whose pixels a segment may hit, and the kernel shades only those.  The masks must be
conservative (every float64 hit's block marked) and tight (few unhit blocks marked)."""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

import beamsl
from beamsl.renderer.beams import Segments
from beamsl.renderer.binning import bin_segments
from beamsl.renderer.geometry import beam_samples

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
from benchmarks import scenes  # noqa: E402


def mask_coverage(seg: Segments, cam: beamsl.Camera, tile: int = 32,
                  block: tuple[int, int] = (4, 4)) -> tuple[int, int, int, int]:
    """Over every pair of ``seg``'s binning: hit (pixel, segment) samples in float64, those
    whose block the pair's mask leaves out, blocks marked and blocks holding a hit."""
    bins = bin_segments(seg, cam, tile=tile, blocks=block)
    assert bins.tile_masks is not None and bins.tile_masks.dtype == np.uint64
    assert len(bins.tile_masks) == len(bins.tile_items)
    plain = bin_segments(seg, cam, tile=tile)   # the masks leave the lists as they were
    assert np.array_equal(plain.tile_items, bins.tile_items)
    rays = cam.ray_directions()
    tmax = cam.ray_tmax()
    bw, bh = block
    nbx = tile // bw
    tiles = np.repeat(np.arange(bins.ntiles), np.diff(bins.tile_offsets))
    shift = np.asarray(seg.camera_position, np.float64) - cam.position
    yy, xx = np.mgrid[0:tile, 0:tile]
    bit = ((yy // bh) * nbx + xx // bw).astype(np.uint64)
    hits = missed = marked = needed = 0
    for k in range(len(bins.tile_items)):
        ty, tx = divmod(int(tiles[k]), bins.tiles_x)
        i = bins.tile_items[k]
        a = rays[ty * tile:(ty + 1) * tile, tx * tile:(tx + 1) * tile]
        h, w = a.shape[:2]
        s = beam_samples(a, tmax[ty * tile:ty * tile + h, tx * tile:tx * tile + w],
                         seg.start[i].astype(np.float64) + shift,
                         seg.direction[i].astype(np.float64), seg.length[i], seg.radius[i])
        m = bins.tile_masks[k]
        on = ((m >> bit[:h, :w]) & np.uint64(1)).astype(bool)
        hit = s["hit"]
        hits += int(hit.sum())
        missed += int((hit & ~on).sum())
        marked += bin(int(m)).count("1")
        needed += len(np.unique(bit[:h, :w][hit]))
    return hits, missed, marked, needed


def test_masks_hold_every_hit_and_few_more_blocks() -> None:
    cam = scenes.camera(320, 180)
    spot = scenes.SpotFog()
    seg = spot.beams(600, spot.radius(600)).segments(cam.position)
    hits, missed, marked, needed = mask_coverage(seg, cam)
    assert hits > 5000 and missed == 0, (hits, missed)
    assert marked < 1.2 * needed, (marked, needed)
    dense = scenes.DenseThin()
    seg = dense.beams(1500, 0.01).segments(cam.position)
    hits, missed, marked, needed = mask_coverage(seg, cam)
    assert hits > 2000 and missed == 0, (hits, missed)
    assert marked < 1.3 * needed, (marked, needed)


def test_masks_hold_every_hit_for_awkward_segments() -> None:
    """Random segments near, behind, across and end-on to the eye, in a crop, with other
    block shapes: every hit's block is marked."""
    rng = np.random.default_rng(7)
    n = 250
    start = rng.uniform((-3, -3, -8), (3, 3, 1.5), (n, 3))
    d = rng.normal(size=(n, 3))
    d[:30] = [0, 0, -1] + 0.01 * rng.normal(size=(30, 3))   # seen end-on
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    start[30:40] = d[30:40] * -0.5 + rng.normal(scale=0.05, size=(10, 3))  # through the eye
    seg = beamsl.Beams(start=start, direction=d, length=rng.uniform(0.05, 6, n),
                       radius=rng.uniform(0.005, 0.4, n),
                       power=np.ones((n, 3))).segments((0.0, 0.0, 0.0))
    for cam, tile, block in [
            (beamsl.Camera(position=(0, 0, 0), look_at=(0, 0, -1), fov=70, width=100, height=72),
             32, (4, 4)),
            (beamsl.Camera(position=(0, 0, 0), look_at=(0, 0, -1), fov=50, width=48, height=32,
                           window=(16, 16, 96, 64)), 16, (4, 2))]:
        hits, missed, _, _ = mask_coverage(seg, cam, tile, block)
        assert hits > 3000 and missed == 0, (hits, missed)


def test_masked_kernel_gives_the_wedge_kernels_image(monkeypatch: pytest.MonkeyPatch) -> None:
    """With block masks, binning's or the kernel's own, the kernel shades exactly the
    (block, beam) samples that hit, in the same order, so the image is bit for bit the
    wedge-tested kernel's (a whole frame and a crop of it)."""
    import beamsl.compiler.opencl_kernel as kernel
    spot = scenes.SpotFog()
    beams = spot.beams(3000, spot.radius(3000))
    cam = scenes.camera(320, 180)
    crop = beamsl.Camera(position=cam.position, look_at=(0.0, 0.0, 0.0), fov=cam.fov,
                         width=128, height=84, window=(160, 96, 320, 180))
    images = []
    for mode in ("off", "host", "device"):
        monkeypatch.setattr(kernel, "BLOCK_MASKS", mode)
        shader = beamsl.compile(spot.shader_source)   # a fresh kernel cache
        images.append([beamsl.render(shader, beams, c, spot.medium) for c in (cam, crop)])
    for plain, host, device in zip(*images):
        assert plain.image.max() > 0 and plain.stats["pairs"] > 10_000
        for masked in (host, device):
            assert masked.stats["pairs"] == plain.stats["pairs"]
            assert np.array_equal(plain.image, masked.image)
