"""The render's set-up on the OpenCL device (docs/kernel.md, "Set-up on the device"):
runtime/binning.cl's tile lists must be beamsl.renderer.binning's, entry for entry, and
runtime/records.cl's beam records pack_beams', bit for bit, so that a render is the same
image whichever side did the set-up."""
from __future__ import annotations

from typing import Any

import numpy as np
import pytest

import beamsl
from beamsl.renderer import opencl
from beamsl.renderer.bind import bind
from beamsl.renderer.binning import bin_segments

from test_spans import COUNT, EYE, awkward_beams

PHYSICAL = beamsl.compile("shader physical() { }")
ATTRS = beamsl.compile("""
shader attrs(attribute float heat = 0.5, attribute color tint = color(1, 0.5, 0.25),
             attribute float absent = 2) {
    ft = tint * heat; fb = color(1); fe = color(absent); ff = color(1);
}""")


@pytest.fixture(scope="module")
def device() -> tuple[Any, Any]:
    import pyopencl as cl
    ctx = opencl.get_context()
    if "cl_khr_fp64" not in ctx.devices[0].extensions:
        pytest.skip("the OpenCL device has no float64")
    return ctx, cl.CommandQueue(ctx)


def wide_beams(n: int = 3000, seed: int = 11, **attributes: np.ndarray) -> beamsl.Beams:
    """Thin and fat, short and long beams all round an eye at the origin (looking down -Z),
    so that every culling case of binning happens: behind, outside, through the eye,
    spanning many tile rows, end-on."""
    rng = np.random.default_rng(seed)
    start = rng.uniform((-6, -6, -12), (6, 6, 4), (n, 3))
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    radius = np.exp(rng.uniform(np.log(1e-3), np.log(0.8), n))
    return beamsl.Beams(start=start, direction=d, length=rng.uniform(0.01, 10, n),
                        radius=radius, power=rng.uniform(0.1, 1, (n, 3)),
                        attributes=attributes)


def device_lists(device: tuple[Any, Any], seg: Any, cam: beamsl.Camera, tile: int,
                 depth: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    import pyopencl as cl
    ctx, queue = device
    offsets, buf, total = opencl.bin_on_device(ctx, queue, seg, cam, tile, depth)
    items = np.empty(max(total, 1), np.int32)
    cl.enqueue_copy(queue, items, buf)
    queue.finish()
    assert total == offsets[-1]
    return offsets, items[:total]


CAMERAS = {
    "wide": beamsl.Camera(fov=80, width=160, height=90, **EYE),
    "narrow": beamsl.Camera(fov=20, width=97, height=61, **EYE),
    "crop": beamsl.Camera(fov=70, width=64, height=64, window=(32, 64, 256, 160), **EYE),
    "depth": beamsl.Camera(fov=70, width=120, height=80, **EYE,
                           depth=np.random.default_rng(2).uniform(0.5, 9, (80, 120))),
    "moved": beamsl.Camera(fov=60, width=128, height=72, position=(3.0, -2.0, 6.0),
                           look_at=(0.5, 0.3, -2.0), up=(0.2, 1.0, 0.0)),
}


@pytest.mark.parametrize("name", sorted(CAMERAS))
@pytest.mark.parametrize("tile", [8, 32, 64])
def test_device_tile_lists_are_the_hosts(device: tuple[Any, Any], name: str,
                                         tile: int) -> None:
    cam = CAMERAS[name]
    for beams in (wide_beams(), awkward_beams()):
        seg = beams.segments(cam.position)
        depth = cam.ray_tmax() if cam.depth is not None else None
        host = bin_segments(seg, cam, tile=tile, depth_tmax=depth)
        offsets, items = device_lists(device, seg, cam, tile, depth)
        assert host.stats["pairs"] > 50
        assert np.array_equal(offsets, host.tile_offsets)
        assert np.array_equal(items, host.tile_items)


def test_device_tile_lists_of_no_and_one_beam(device: tuple[Any, Any]) -> None:
    cam = CAMERAS["wide"]
    beams = wide_beams()
    for keep in ([], [5]):
        seg = beams.subset(np.array(keep, int)).segments(cam.position) if keep else \
            beamsl.Beams(start=np.zeros((0, 3)), direction=np.zeros((0, 3)) + [0, 0, 1],
                         length=np.zeros(0), radius=np.zeros(0),
                         power=np.zeros((0, 3))).segments(cam.position)
        host = bin_segments(seg, cam, tile=32)
        offsets, items = device_lists(device, seg, cam, 32, None)
        assert np.array_equal(offsets, host.tile_offsets)
        assert np.array_equal(items, host.tile_items)


@pytest.mark.parametrize("shader", [PHYSICAL, ATTRS], ids=["physical", "attributes"])
def test_device_records_are_pack_beams(device: tuple[Any, Any], shader: beamsl.Shader) -> None:
    import pyopencl as cl
    ctx, queue = device
    n = 2000
    beams = wide_beams(n, heat=np.linspace(0, 2, n),
                       tint=np.random.default_rng(1).uniform(0, 1, (n, 3)))
    cam = CAMERAS["moved"]
    binding = bind(shader, beamsl.Medium(sigma_s=0.2), options=beamsl.RenderOptions())
    ks = binding.kernel(opencl.device_traits(None))
    seg = beams.segments(cam.position)
    seg.attributes.update(binding.attributes(seg))
    host, _ = opencl.pack_beams(seg, ks)
    dev = np.empty_like(host)
    cl.enqueue_copy(queue, dev, opencl.records_on_device(ctx, queue, seg, ks))
    queue.finish()
    assert ks.beam_stride > len(opencl.BEAM_ROWS) or shader is PHYSICAL
    assert np.array_equal(dev.view(np.uint32), host.view(np.uint32))


@pytest.mark.parametrize("cam_name", ["wide", "crop", "depth"])
@pytest.mark.parametrize("layout", ["spans", "blocks"])
def test_render_is_the_same_with_the_set_up_on_either_side(
        monkeypatch: pytest.MonkeyPatch, cam_name: str, layout: str) -> None:
    cam = CAMERAS[cam_name]
    beams = wide_beams(1500)
    medium = beamsl.Medium(sigma_s=0.3, sigma_a=0.05)
    images = []
    for on_device in (True, False):
        if not on_device:
            monkeypatch.setattr(opencl, "device_setup", lambda ctx, seg: False)
        opencl.forget_prepared()
        opts = beamsl.RenderOptions(layout=layout)
        for shader in (PHYSICAL, COUNT):
            res = beamsl.render(shader, beams, cam, medium, options=opts)
            images.append(res.image)
            assert res.stats["pairs"] > 300
    assert np.array_equal(images[0], images[2])
    assert np.array_equal(images[1], images[3])
    assert images[1].sum() > 10_000


def test_device_binning_takes_only_the_plain_lists() -> None:
    """Fast flags and block masks are the host's: with either, the host bins."""
    ctx = opencl.get_context()
    seg = wide_beams(10).segments(np.zeros(3))
    binding = bind(PHYSICAL, beamsl.Medium(sigma_s=0.2), options=beamsl.RenderOptions())
    ks = binding.kernel(opencl.device_traits(None))
    has_fp64 = "cl_khr_fp64" in ctx.devices[0].extensions
    assert opencl.device_binning(ctx, beamsl.RenderOptions(), ks, seg) == has_fp64
    assert not opencl.device_binning(ctx, beamsl.RenderOptions(fast_path=True), ks, seg)
    assert not opencl.device_binning(ctx, beamsl.RenderOptions(binning=False), ks, seg)


def test_device_tile_lists_with_a_gpus_work_split(device: tuple[Any, Any],
                                                  monkeypatch: pytest.MonkeyPatch) -> None:
    """The split a GPU takes (short runs of segments, many work-items, the runtime's
    group size), run here: the same lists."""
    monkeypatch.setattr(opencl, "_is_cpu", lambda dev: False)
    cam = CAMERAS["depth"]
    seg = wide_beams().segments(cam.position)
    host = bin_segments(seg, cam, tile=32, depth_tmax=cam.ray_tmax())
    offsets, items = device_lists(device, seg, cam, 32, cam.ray_tmax())
    assert np.array_equal(offsets, host.tile_offsets)
    assert np.array_equal(items, host.tile_items)


def test_device_tile_lists_beyond_a_buffer_are_refused(device: tuple[Any, Any],
                                                       monkeypatch: pytest.MonkeyPatch) -> None:
    """More pairs than the device holds in one buffer: a clear error, no traceback."""
    from beamsl.base.diagnostics import BeamslError
    ctx, queue = device
    monkeypatch.setattr(opencl, "max_buffer_bytes", lambda dev: 4000)
    cam = CAMERAS["wide"]
    seg = wide_beams().segments(cam.position)
    with pytest.raises(BeamslError, match="pairs need .* in one buffer"):
        opencl.bin_on_device(ctx, queue, seg, cam, 32, None)
