"""The medium's box: camera rays attenuate only inside it (``medium_entry``), in the
kernel and the interpreter alike, against an independent float64 slab test."""
from __future__ import annotations

import numpy as np
import pytest

import beamsl
from beamsl import RenderOptions

PHYSICAL = beamsl.compile("shader physical() { }")
BOX = ((-1.5, -1.0, -1.5), (1.5, 1.5, 1.5))


def _beams() -> beamsl.Beams:
    rng = np.random.default_rng(5)
    n = 40
    start = rng.uniform(-1.2, 1.2, (n, 3)) * [1, 0.5, 1]
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    return beamsl.Beams(start=start, direction=d, length=np.full(n, 0.8),
                        radius=np.full(n, 0.08), power=np.full((n, 3), 2.0))


def _entry(camera: beamsl.Camera) -> np.ndarray:
    """Where each pixel's ray enters BOX: per axis, the slab's near plane (a loop over
    axes and pixels, written apart from the renderers' vectorised ones)."""
    dirs = camera.ray_directions()
    out = np.zeros(dirs.shape[:2])
    eye = np.asarray(camera.position, float)
    for y in range(dirs.shape[0]):
        for x in range(dirs.shape[1]):
            t = 0.0
            for k in range(3):
                if dirs[y, x, k] != 0.0:
                    a = (BOX[0][k] - eye[k]) / dirs[y, x, k]
                    b = (BOX[1][k] - eye[k]) / dirs[y, x, k]
                    t = max(t, min(a, b))
            out[y, x] = t
    return out


@pytest.mark.parametrize("position", [(0.2, 0.4, 6.0), (0.0, 0.3, 1.0)])
def test_camera_rays_attenuate_only_inside_the_box(position: tuple) -> None:
    cam = beamsl.Camera(position=position, look_at=(0, 0, 0), fov=50, width=40, height=30)
    sigma = np.array([0.3, 0.5, 0.8])
    everywhere = beamsl.Medium(sigma_s=sigma * 0.8, sigma_a=sigma * 0.2)
    boxed = beamsl.Medium(sigma_s=sigma * 0.8, sigma_a=sigma * 0.2, bounds=BOX)
    beams = _beams()
    ref_all = beamsl.render(PHYSICAL, beams, cam, everywhere, backend="interp").image
    ref_box = beamsl.render(PHYSICAL, beams, cam, boxed, backend="interp").image
    # the box only takes away the attenuation before the camera ray enters it: per pixel
    # exp(sigma_t * entry) exactly, whatever the beams
    lit = ref_all.sum(axis=2) > 1e-6 * ref_all.max()
    ratio = ref_box[lit] / ref_all[lit]
    want = np.exp(sigma[None, :] * _entry(cam)[lit][:, None])
    assert np.max(np.abs(ratio / want - 1)) < 1e-9
    if position[2] < 1.5:  # the eye inside the box: nothing changes
        assert np.array_equal(ref_box, ref_all)
    else:
        assert want.min() > 1.5
    for spec in (True, False):
        img = beamsl.render(PHYSICAL, beams, cam, boxed,
                            options=RenderOptions(specialise=spec)).image
        err = float(np.linalg.norm(img - ref_box) / np.linalg.norm(ref_box))
        print(f"eye at {position}, specialise={spec}: kernel vs interpreter {err:.2e}")
        assert err < 1e-5


def test_a_custom_shader_reads_medium_entry() -> None:
    sh = beamsl.compile("shader s() { radiance = color(medium_entry) * power; }")
    cam = beamsl.Camera(position=(0, 0, 6), look_at=(0, 0, 0), fov=40, width=16, height=12)
    beams = beamsl.Beams(start=[[-1, 0, 0]], direction=[[1, 0, 0]], length=[2.0],
                         radius=[0.3], power=[[1, 1, 1]])
    med = beamsl.Medium(bounds=BOX)
    a = beamsl.render(sh, beams, cam, med).image
    b = beamsl.render(sh, beams, cam, med, backend="interp").image
    assert b.max() > 0 and np.allclose(a, b, rtol=1e-5, atol=1e-7)
    # one beam, radiance overriding the factors: each pixel it covers shows its entry
    hit = b[..., 0] > 0
    assert hit.sum() > 4
    want = _entry(cam)[hit]
    assert want.min() > 4.4  # the front face is 4.5 ahead
    assert np.max(np.abs(b[..., 0][hit] - want)) < 1e-9
    assert np.max(np.abs(a[..., 0][hit] / want - 1)) < 1e-5


def test_bad_bounds_are_refused() -> None:
    with pytest.raises(beamsl.BeamslError, match="min"):
        beamsl.Medium(bounds=((0, 0, 0), (1, -1, 1)))
