"""Camera: validation, basis, ray directions and ray ends, and the OpenCL ray function."""
from __future__ import annotations

import math

import numpy as np
import pytest

from beamsl.base.diagnostics import BeamslError
from beamsl.renderer.camera import Camera
from cl_util import build_kernel, run_kernel

RAY_KERNEL = r"""
__kernel void rays(__global const float *px, __global const float *py, __global const float *dep,
                   __global const float *cam, __global float *out)
{
    int g = get_global_id(0);
    int n = get_global_size(0) * BSL_LANES;
    int o = g * BSL_LANES;
    BslDir a = bsl_camera_ray(cam[0], cam[1], cam[2], cam[3], cam[4], cam[5], cam[6], cam[7],
                              cam[8], cam[9], cam[10], cam[11], cam[12],
                              BSL_VLOAD(px + o), BSL_VLOAD(py + o));
    BSL_VSTORE(a.x, out + o);
    BSL_VSTORE(a.y, out + n + o);
    BSL_VSTORE(a.z, out + 2 * n + o);
    BSL_VSTORE(bsl_camera_tmax(a, cam[0], cam[1], cam[2], BSL_VLOAD(dep + o)), out + 3 * n + o);
}
"""


def test_look_down_minus_z_matches_the_contract_by_hand() -> None:
    cam = Camera(position=(1, 2, 3), look_at=(1, 2, 2), fov=90.0, width=4, height=2)
    f, r, t = cam.basis()
    np.testing.assert_allclose(f, [0, 0, -1])
    np.testing.assert_allclose(r, [1, 0, 0], atol=1e-15)
    np.testing.assert_allclose(t, [0, 1, 0], atol=1e-15)
    dirs = cam.ray_directions()
    assert dirs.shape == (2, 4, 3)
    # k = 1, aspect 2: top-left pixel centre is at x = (2*0.5/4 - 1)*2 = -1.5, y = 0.5.
    expected = np.array([-1.5, 0.5, -1.0]) / math.sqrt(1.5**2 + 0.25 + 1)
    np.testing.assert_allclose(dirs[0, 0], expected, rtol=1e-14)
    # bottom-right pixel: x = 1.5, y = -0.5
    expected = np.array([1.5, -0.5, -1.0]) / math.sqrt(1.5**2 + 0.25 + 1)
    np.testing.assert_allclose(dirs[1, 3], expected, rtol=1e-14)
    np.testing.assert_allclose(np.linalg.norm(dirs, axis=-1), 1.0, rtol=1e-15)


def test_fov_spans_the_vertical_extent() -> None:
    cam = Camera(position=(0, 0, 0), look_at=(0, 0, 5), fov=60.0, width=3, height=1000)
    dirs = cam.ray_directions()
    f = cam.basis()[0]
    # the top edge ray (half a pixel above the first centre) sits at fov/2 from forward
    angle_top = math.degrees(math.acos(dirs[0, 1] @ f))
    pixel_angle = 60.0 / 1000
    assert abs(angle_top - 30.0) < pixel_angle
    assert dirs[0, 1] @ cam.basis()[2] > 0.0  # row 0 is the top


def test_matrix_camera_equals_look_at_camera() -> None:
    pos = np.array([3.0, -1.0, 7.0])
    target = np.array([0.5, 2.0, -4.0])
    up = np.array([0.2, 1.0, 0.1])
    ref = Camera(position=pos, look_at=target, up=up, fov=35.0, width=7, height=5)
    f, r, t = ref.basis()
    m = np.eye(4)
    m[:3, 0], m[:3, 1], m[:3, 2], m[:3, 3] = r, t, -f, pos
    cam = Camera(matrix=m, fov=35.0, width=7, height=5)
    np.testing.assert_allclose(cam.position, pos)
    np.testing.assert_allclose(cam.ray_directions(), ref.ray_directions(), atol=1e-14)


def test_ray_tmax_is_depth_over_cosine() -> None:
    rng = np.random.default_rng(3)
    depth = rng.uniform(0.0, 50.0, size=(6, 9))
    cam = Camera(position=(0, 1, 0), look_at=(2, 1, -3), fov=70.0, width=9, height=6, depth=depth)
    tmax = cam.ray_tmax()
    f = cam.basis()[0]
    dirs = cam.ray_directions()
    # the ray end lies on the plane at distance `depth` along forward
    np.testing.assert_allclose(np.einsum("hwc,c->hw", dirs * tmax[..., None], f), depth,
                               rtol=1e-13, atol=1e-13)
    assert np.all(np.isinf(Camera(width=3, height=2).ray_tmax()))


def test_with_size_keeps_the_pose_and_resamples_depth() -> None:
    depth = np.arange(12.0).reshape(3, 4)
    cam = Camera(position=(1, 0, 0), look_at=(0, 0, 0), width=4, height=3, depth=depth)
    small = cam.with_size(2, 3)
    assert (small.width, small.height) == (2, 3)
    np.testing.assert_allclose(small.basis()[0], cam.basis()[0])
    np.testing.assert_array_equal(small.depth, depth[:, [1, 3]])
    assert cam.with_size(8, 6).depth[5, 7] == depth[2, 3]


@pytest.mark.parametrize("kwargs, field", [
    (dict(position=(0, float("nan"), 0)), "position"),
    (dict(look_at=(0, 0)), "look_at"),
    (dict(look_at=(0, 0, 0)), "look_at"),
    (dict(up=(0, 0, 2)), "up"),
    (dict(up=(0, 0, 0)), "up"),
    (dict(fov=0.0), "fov"),
    (dict(fov=180.0), "fov"),
    (dict(fov="wide"), "fov"),
    (dict(width=0), "width"),
    (dict(height=2.5), "height"),
    (dict(width=True), "width"),
    (dict(matrix=np.eye(3)), "matrix"),
    (dict(matrix=np.full((4, 4), np.inf)), "matrix"),
    (dict(width=3, height=2, depth=np.ones((3, 2))), "depth"),
    (dict(width=3, height=2, depth=np.array([[1, 2, -1], [0, 0, 0]])), "depth"),
    (dict(width=3, height=2, depth=np.array([[1, 2, 3], [0, np.inf, 0]])), "depth"),
])
def test_invalid_camera_names_the_field(kwargs: dict, field: str) -> None:
    args = dict(position=(0, 0, 0), look_at=(0, 0, -1))
    args.update(kwargs)
    with pytest.raises(BeamslError) as info:
        Camera(**args)
    assert f"'{field}'" in info.value.message
    assert info.value.where == "camera"


def test_bad_depth_reports_the_pixel() -> None:
    depth = np.ones((2, 3))
    depth[1, 2] = np.nan
    with pytest.raises(BeamslError, match=r"x=2, y=1"):
        Camera(width=3, height=2, depth=depth)


@pytest.mark.parametrize("lanes", [1, 16])
def test_opencl_rays_match_float64(lanes: int) -> None:
    kernel = build_kernel(RAY_KERNEL, "rays", lanes, ["camera.cl"])
    rng = np.random.default_rng(lanes)
    worst = 0.0
    for width, height, fov in [(37, 23, 45.0), (16, 16, 150.0), (5, 64, 10.0)]:
        pos = rng.normal(size=3) * 100.0
        cam = Camera(position=pos, look_at=pos + rng.normal(size=3), up=rng.normal(size=3),
                     fov=fov, width=width, height=height,
                     depth=rng.uniform(0.0, 100.0, size=(height, width)))
        f, r, t = cam.basis()
        params = np.concatenate([f, r, t, [cam.tan_half_fov, cam.aspect, width, height]])
        n = width * height
        padded = -(-n // 16) * 16
        py, px = np.divmod(np.arange(padded), width)
        px, py = np.minimum(px, width - 1), np.minimum(py, height - 1)
        depth = cam.depth[py, px]
        out = np.zeros((4, padded), np.float32)
        run_kernel(kernel, padded // lanes,
                   [px.astype(np.float32), py.astype(np.float32), depth.astype(np.float32),
                    params.astype(np.float32)], [out])
        ref_dirs = cam.ray_directions()[py, px]
        ref_tmax = cam.ray_tmax()[py, px]
        err_dir = np.max(np.abs(out[:3].T - ref_dirs))
        err_tmax = np.max(np.abs(out[3] - ref_tmax) / ref_tmax.clip(1e-3))
        worst = max(worst, err_dir, err_tmax)
    assert worst < 1e-6, worst
