"""The hand-written C peer (benchmarks/peers/beams_omp.c) computes beamsl's estimate: its
image matches beamsl's physical shader, clipped chords at the beam ends included, and its
counters are consistent."""
from __future__ import annotations

import shutil
import warnings

import numpy as np
import pytest

import beamsl
from benchmarks import scenes
from benchmarks.peers.hand_c import render_hand_c, wedge_lanes

pytestmark = pytest.mark.skipif(shutil.which("gcc") is None, reason="the C peer needs gcc")


@pytest.mark.parametrize("name, count, size", [("spot", 2000, (96, 54)),
                                                ("dense", 4000, (128, 72))])
def test_hand_c_matches_beamsl(name: str, count: int, size: tuple[int, int]) -> None:
    warnings.simplefilter("ignore")
    scene = {"spot": scenes.SpotFog(), "dense": scenes.DenseThin()}[name]
    cam = scenes.camera(*size)
    beams = scene.beams(count, scene.radius(count))
    mine = beamsl.render(beamsl.compile(scene.shader_source), beams, cam, scene.medium).image
    c = render_hand_c(beams, cam, scene.peer_medium)
    assert c.image.shape == mine.shape and np.all(np.isfinite(c.image))
    assert np.linalg.norm(mine) > 0
    assert scenes.rel_l2(c.image, mine) < 2e-4
    # beam ends: some lanes took the exact clipped-chord sample, and without it the image
    # would differ (short dense beams end in view)
    assert c.exact_lanes > 0
    assert 0 < c.hits <= c.lanes and c.pairs > 0
    assert c.seconds >= c.bin_s > 0


def test_hand_c_single_thread_is_the_same_image() -> None:
    scene = scenes.DenseThin()
    cam = scenes.camera(80, 45)
    beams = scene.beams(1500, scene.radius(1500))
    one = render_hand_c(beams, cam, scene.peer_medium, threads=1)
    two = render_hand_c(beams, cam, scene.peer_medium, threads=2)
    assert (one.hits, one.lanes, one.pairs) == (two.hits, two.lanes, two.pairs)
    np.testing.assert_allclose(one.image, two.image, rtol=1e-6, atol=1e-9)


def test_wedge_lanes_counts_blocks_passing_the_test() -> None:
    cam = scenes.camera(64, 64)
    # one tile of 4x4 blocks; a wedge with bound 2 passes every block, one with bound -1 none
    offsets = np.array([0, 2, 2, 2, 2])
    items = np.array([0, 1], np.int32)
    wedges = np.array([[0.0, 0.0, 1.0, 2.0], [0.0, 0.0, 1.0, -1.0]], np.float32)
    assert wedge_lanes(cam, 32, (4, 4), offsets, items, wedges) == 32 * 32
