"""The edit loop: a render that changes only interactive parameters reuses the last render's
kernel, segments, tile lists and device buffers (renderer/opencl.py ``prepare``), and gives
the image a render from nothing gives, bit for bit; anything else it depends on is noticed."""
from __future__ import annotations

import numpy as np
import pytest

import beamsl
from beamsl.renderer import opencl

# an interactive value the per-beam pre-pass hoists (it reads only beam globals), so a
# reused render must restore the records the pre-pass wrote into
SHADER = beamsl.compile("""
shader edit(float k = 1 [[ interactive ]], float gain = 1 [[ interactive ]])
{
    fb *= exp(-k * hash(beamID)) * gain;
}
""")
MEDIUM = beamsl.Medium(sigma_s=0.3, sigma_a=0.05, phase="hg", g=0.3)
CAM = beamsl.Camera(position=(0, 0.5, 5), look_at=(0, 0, 0), fov=40, width=96, height=54)


def _beams(seed: int = 1, n: int = 300) -> beamsl.Beams:
    rng = np.random.default_rng(seed)
    return beamsl.Beams(start=rng.normal(size=(n, 3)) * 0.5, direction=rng.normal(size=(n, 3)),
                        length=1 + rng.random(n), radius=0.05, power=rng.random((n, 3)))


def _fresh(*args: object, **kw: object) -> beamsl.RenderResult:
    opencl.forget_prepared()
    return beamsl.render(*args, **kw)


def test_interactive_edits_reuse_and_match_a_fresh_render() -> None:
    beams = _beams()
    first = _fresh(SHADER, beams, CAM, MEDIUM, params={"k": 1.0})
    assert first.stats["reused"] is False
    for k, gain in ((2.0, 1.0), (0.5, 3.0), (1.0, 1.0)):
        again = beamsl.render(SHADER, beams, CAM, MEDIUM, params={"k": k, "gain": gain})
        assert again.stats["reused"] is True and again.stats["bin_s"] == 0.0
        ref = _fresh(SHADER, beams, CAM, MEDIUM, params={"k": k, "gain": gain})
        np.testing.assert_array_equal(again.image, ref.image)
        beamsl.render(SHADER, beams, CAM, MEDIUM, params={"k": 1.0})  # back in the cache
    np.testing.assert_array_equal(
        beamsl.render(SHADER, beams, CAM, MEDIUM, params={"k": 1.0}).image, first.image)


def test_what_a_prepared_render_depends_on_is_noticed() -> None:
    beams = _beams()
    base = _fresh(SHADER, beams, CAM, MEDIUM).image
    beams.power[:10] *= 5.0  # changed in place: the content, not the object, is the key
    brighter = beamsl.render(SHADER, beams, CAM, MEDIUM)
    assert brighter.stats["reused"] is False and brighter.image.sum() > base.sum()
    moved = beamsl.Camera(position=(0.1, 0.5, 5), look_at=(0, 0, 0), fov=40, width=96,
                          height=54)
    assert beamsl.render(SHADER, beams, moved, MEDIUM).stats["reused"] is False
    thicker = beamsl.Medium(sigma_s=0.4, sigma_a=0.05, phase="hg", g=0.3)
    assert beamsl.render(SHADER, beams, CAM, thicker).stats["reused"] is False
    # a non-interactive parameter is baked into the kernel: a new kernel, not a reuse
    baked = beamsl.compile("shader b(float k = 1) { fb *= k; }")
    beamsl.render(baked, beams, CAM, MEDIUM, params={"k": 1.0})
    assert beamsl.render(baked, beams, CAM, MEDIUM, params={"k": 2.0}).stats["reused"] is False


def test_the_cache_is_bounded() -> None:
    opencl.forget_prepared()
    for seed in range(opencl.MAX_PREPARED + 3):
        beamsl.render(SHADER, _beams(seed, 50), CAM, MEDIUM)
    assert len(opencl._PREPARED) == opencl.MAX_PREPARED
    assert sum(p.nbytes for p in opencl._PREPARED.values()) <= opencl.MAX_PREPARED_BYTES


def test_a_cancelled_render_stops_soon_and_leaves_the_next_render_right() -> None:
    import threading
    import time

    from beamsl.base.diagnostics import BeamslError, RenderCancelled
    rng = np.random.default_rng(3)
    n = 20000
    beams = beamsl.Beams(start=rng.normal(size=(n, 3)), direction=rng.normal(size=(n, 3)),
                         length=2 + rng.random(n), radius=0.08, power=rng.random((n, 3)))
    cam = beamsl.Camera(position=(0, 0.5, 6), look_at=(0, 0, 0), fov=50, width=480,
                        height=270)
    opencl.forget_prepared()
    t0 = time.perf_counter()
    whole = beamsl.render(SHADER, beams, cam, MEDIUM)
    full_s = whole.stats["render_s"]
    stop = threading.Event()
    stop.set()
    with pytest.raises(RenderCancelled):
        beamsl.render(SHADER, beams, cam, MEDIUM, options=beamsl.RenderOptions(cancel=stop))
    later = threading.Event()
    timer = threading.Timer(0.25 * full_s, later.set)
    timer.start()
    t0 = time.perf_counter()
    try:
        beamsl.render(SHADER, beams, cam, MEDIUM, params={"k": 2.0},
                      options=beamsl.RenderOptions(cancel=later))
        finished = True
    except RenderCancelled:
        finished = False
    waited = time.perf_counter() - t0
    timer.join()
    print(f"a {full_s:.2f} s render, cancelled at a quarter: it stopped after {waited:.2f} s")
    assert not finished and waited < 0.25 * full_s + 0.2
    # the next render reuses the prepared state the cancelled one used, and is right
    again = beamsl.render(SHADER, beams, cam, MEDIUM)
    assert again.stats["reused"] is True
    np.testing.assert_array_equal(again.image, whole.image)
    with pytest.raises(BeamslError, match="'cancel' must have is_set"):
        beamsl.RenderOptions(cancel=True)
