"""The render kernel's "spans" layout (docs/kernel.md, "Layouts"): one work-item per tile
queues, per beam, each pixel row's wedge interval and shades full vectors of those pixels.
It must shade every pixel a beam hits (the same hits as the "blocks" layout, whose
block tests are checked against float64 geometry in test_block_masks.py), sum them to the
same image, and be what a CPU device renders with by default."""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

import beamsl
from beamsl.base.diagnostics import BeamslError
from beamsl.renderer.geometry import beam_samples
from beamsl.renderer.texture import texture_from_array

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
from benchmarks import scenes  # noqa: E402

# every hit adds one: the image counts each pixel's hits, exactly in float32
COUNT = beamsl.compile("shader count() { ft = color(1); fb = color(1); fe = color(1); "
                       "ff = color(1); }")


def rel_l2(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.linalg.norm(np.asarray(a, np.float64) - b) / np.linalg.norm(b))


def render(shader: beamsl.Shader, beams: beamsl.Beams, cam: beamsl.Camera, layout: str,
           medium: beamsl.Medium | None = None, **kw: object) -> beamsl.RenderResult:
    opts = beamsl.RenderOptions(layout=layout, **kw)  # type: ignore[arg-type]
    res = beamsl.render(shader, beams, cam, medium or beamsl.Medium(sigma_s=0.2), options=opts)
    assert res.stats["layout"] == layout
    return res


def awkward_beams(n: int = 250, seed: int = 7) -> beamsl.Beams:
    """Segments near, behind, across and end-on to an eye at the origin looking down -Z."""
    rng = np.random.default_rng(seed)
    start = rng.uniform((-3, -3, -8), (3, 3, 1.5), (n, 3))
    d = rng.normal(size=(n, 3))
    d[:30] = [0, 0, -1] + 0.01 * rng.normal(size=(30, 3))      # seen end-on
    d[30:45] = [1, 0, 0] + 0.002 * rng.normal(size=(15, 3))    # level on screen
    d[45:60] = [0, 1, 0] + 0.002 * rng.normal(size=(15, 3))    # upright on screen
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    start[60:70] = d[60:70] * -0.5 + rng.normal(scale=0.05, size=(10, 3))  # through the eye
    return beamsl.Beams(start=start, direction=d, length=rng.uniform(0.05, 6, n),
                        radius=rng.uniform(0.002, 0.4, n), power=np.ones((n, 3)))


def float64_hits(beams: beamsl.Beams, cam: beamsl.Camera) -> np.ndarray:
    """Per pixel, the (pixel, segment) hits of docs/geometry.md in float64."""
    seg = beams.segments(cam.position)
    rays = cam.ray_directions()
    shift = np.asarray(seg.camera_position, np.float64) - cam.position
    count = np.zeros(rays.shape[:2])
    for i in range(len(seg.radius)):
        s = beam_samples(rays, cam.ray_tmax(), seg.start[i].astype(np.float64) + shift,
                         seg.direction[i].astype(np.float64), seg.length[i], seg.radius[i])
        count += s["hit"]
    return count


EYE = dict(position=(0.0, 0.0, 0.0), look_at=(0.0, 0.0, -1.0))


@pytest.mark.parametrize("lanes,tile", [(16, 32), (8, 16), (4, 8), (4, 4), (1, 8), (16, 64)])
def test_spans_shade_every_hit(lanes: int, tile: int) -> None:
    """Hit counts per pixel: the same as the blocks layout's, and as float64 geometry's
    but for rounding at the tube's edge; image sizes that are not whole tiles."""
    beams = awkward_beams()
    cam = beamsl.Camera(fov=70, width=100, height=72, **EYE)
    spans = render(COUNT, beams, cam, "spans", lanes=lanes, tile=tile).image[..., 0]
    blocks = render(COUNT, beams, cam, "blocks", lanes=lanes, tile=tile).image[..., 0]
    ref = float64_hits(beams, cam)
    assert ref.sum() > 20_000
    assert np.array_equal(spans, blocks)
    # float32 and float64 disagree only on samples at the tube's very edge
    assert np.abs(spans - ref).sum() <= 2e-4 * ref.sum()


def test_spans_shade_every_hit_in_a_crop_and_behind_a_depth_image() -> None:
    beams = awkward_beams(seed=11)
    depth = np.full((72, 100), 6.0)
    depth[:, :50] = 2.5
    for cam in (beamsl.Camera(fov=50, width=48, height=32, window=(16, 16, 96, 64), **EYE),
                beamsl.Camera(fov=70, width=100, height=72, depth=depth, **EYE)):
        spans = render(COUNT, beams, cam, "spans", tile=16).image
        blocks = render(COUNT, beams, cam, "blocks", tile=16).image
        assert blocks.sum() > 2_000 and np.array_equal(spans, blocks)


def test_spans_image_matches_blocks_and_the_interpreter() -> None:
    """The physical shader through a bounded medium (each ray's entry into the box), with
    the fast path on and off: the layouts sum the same samples, in float32 orders that
    differ by rounding only."""
    spot = scenes.SpotFog()
    beams = spot.beams(3000, spot.radius(3000))
    cam = scenes.camera(160, 90)
    shader = beamsl.compile(spot.shader_source)
    ref = beamsl.render(shader, beams.subset(np.arange(300)), cam, spot.medium,
                        backend="interp").image
    for fast in (False, True):
        spans = render(shader, beams, cam, "spans", spot.medium, fast_path=fast).image
        blocks = render(shader, beams, cam, "blocks", spot.medium, fast_path=fast).image
        assert spans.max() > 0
        assert rel_l2(spans, blocks) <= 1e-6
        lit = blocks > 1e-3 * blocks.max()
        assert np.max(np.abs(spans - blocks)[lit] / blocks[lit]) <= 1e-5
    few = render(shader, beams.subset(np.arange(300)), cam, "spans", spot.medium).image
    assert rel_l2(few, ref) <= 1e-5


def test_spans_read_attributes_pre_pass_values_and_textures() -> None:
    """A shader with a per-beam attribute, a value the pre-pass hoists, an interactive
    parameter and a texture: the same image in both layouts."""
    sh = beamsl.compile(
        'shader t(float gain = 1 [[ interactive ]], attribute float tint = 1, '
        'string map = "ramp") { float k = gain * tint * tint + beamID % 3; '
        'ft = power * k * beam_kernel(u, radius); fb = tex(map, v / length); }')
    rng = np.random.default_rng(3)
    beams = awkward_beams(120, seed=5)
    beams = beamsl.Beams(start=beams.start, direction=beams.direction, length=beams.length,
                         radius=beams.radius, power=beams.power,
                         attributes={"tint": rng.uniform(0.5, 2.0, 120)})
    cam = beamsl.Camera(fov=70, width=96, height=64, **EYE)
    tex = {"ramp": texture_from_array([0.2, 1.0, 0.4])}
    med = beamsl.Medium(sigma_s=0.3, sigma_a=0.1)
    images = [beamsl.render(sh, beams, cam, med, {"gain": 2.5}, tex,
                            beamsl.RenderOptions(layout=lay)).image
              for lay in ("spans", "blocks")]
    assert images[1].max() > 0 and rel_l2(*images) <= 1e-6
    ref = beamsl.render(sh, beams, cam, med, {"gain": 2.5}, tex, backend="interp").image
    assert rel_l2(images[0], ref) <= 1e-4


def test_a_cpu_device_renders_spans_by_default() -> None:
    beams = awkward_beams(80)
    cam = beamsl.Camera(fov=70, width=32, height=32, **EYE)
    med = beamsl.Medium(sigma_s=0.2)
    assert beamsl.render(COUNT, beams, cam, med).stats["layout"] == "spans"
    # the unbinned baseline and the NaN report keep blocks
    for opts in (beamsl.RenderOptions(binning=False), beamsl.RenderOptions(debug_nan=True)):
        assert beamsl.render(COUNT, beams, cam, med, options=opts).stats["layout"] == "blocks"
    with pytest.raises(BeamslError, match="'layout' must be one of auto, blocks, spans"):
        beamsl.RenderOptions(layout="rows")


def test_a_tile_too_big_for_local_memory_is_refused_or_takes_blocks() -> None:
    beams = awkward_beams(80)
    cam = beamsl.Camera(fov=70, width=32, height=32, **EYE)
    med = beamsl.Medium(sigma_s=0.2)
    # 128 x 128: 11 planes of 16384 floats, more than PoCL's 512 KiB a work-group
    with pytest.raises(BeamslError, match="'spans' layout needs 705 KiB of local memory"):
        beamsl.render(COUNT, beams, cam, med, options=beamsl.RenderOptions(tile=128,
                                                                           layout="spans"))
    res = beamsl.render(COUNT, beams, cam, med, options=beamsl.RenderOptions(tile=128))
    assert res.stats["layout"] == "blocks"


def test_evaluated_lanes_count_the_kernels_work() -> None:
    """stats["evaluated_lanes"]: the lanes each layout's kernel shades, at least one per hit
    (a count shader's image sums to the hits); on thin beams the spans layout fills most of
    its lanes and the blocks layout far fewer."""
    dense = scenes.DenseThin()
    beams = dense.beams(4000, dense.radius(4000))
    cam = scenes.camera(640, 360)   # beams 0.5 pixel wide
    spans = render(COUNT, beams, cam, "spans")
    blocks = render(COUNT, beams, cam, "blocks")
    hits = float(spans.image[..., 0].sum())
    assert hits > 10_000 and float(blocks.image[..., 0].sum()) == hits
    s, b = spans.stats["evaluated_lanes"], blocks.stats["evaluated_lanes"]
    assert s % 16 == 0 and b % 16 == 0
    assert hits <= s <= 3 * hits, (hits, s)   # 40 % of the spans' lanes hit
    assert b >= 4 * s, (b, s)                  # 7 % of the blocks'
    crop = beamsl.Camera(position=cam.position, look_at=(0.0, 0.0, 0.0), fov=cam.fov,
                         width=96, height=64, window=(64, 32, 640, 360))
    assert 0 < render(COUNT, beams, crop, "spans").stats["evaluated_lanes"] < s


def test_the_device_proof_of_unclipped_chords_changes_no_bit(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """Where the spans kernel shows a queue's hit lanes unclipped it takes the fast sample;
    the image is the exact sample's bit for bit: spot beams through a box, awkward segments
    near and through the eye, behind a depth image."""
    import beamsl.compiler.opencl_kernel as kernel
    spot = scenes.SpotFog()
    depth = np.full((72, 100), 6.0)
    depth[:, :50] = 2.5
    cases = [(spot.beams(3000, spot.radius(3000)), scenes.camera(160, 90), spot.medium),
             (awkward_beams(), beamsl.Camera(fov=70, width=100, height=72, **EYE),
              beamsl.Medium(sigma_s=0.3, sigma_a=0.1)),
             (awkward_beams(seed=11), beamsl.Camera(fov=70, width=100, height=72,
                                                    depth=depth, **EYE),
              beamsl.Medium(sigma_s=0.3))]
    images = []
    for proof in (True, False):
        monkeypatch.setattr(kernel, "SPAN_PROOF", proof)
        shader = beamsl.compile("shader physical() { }")   # a fresh kernel cache
        images.append([render(shader, b, c, "spans", m).image for b, c, m in cases])
    for proved, exact in zip(*images):
        assert exact.max() > 0 and np.array_equal(proved, exact)
