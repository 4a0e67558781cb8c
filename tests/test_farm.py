"""Frames and tiles on a Dask cluster (beamsl.io.farm, beamslc render --cluster / --tiles):
camera crops, tile layout, a 2-worker LocalCluster rendering a sequence and tiled frames
bit-identical to single-process renders, a worker killed mid-run, --resume, a failing
frame, and bad --cluster values."""
from __future__ import annotations

import json
import os
import shutil
from dataclasses import replace
from pathlib import Path
from typing import Any, Iterator

import numpy as np
import OpenImageIO as oiio
import pytest

from beamsl import render_frames
from beamsl.base import atomic
from beamsl.base.diagnostics import BeamslError
from beamsl.cli import main
from beamsl.io import farm
from beamsl.io.farm import FarmError, open_client, parse_cluster, parse_tiles, tile_rects
from beamsl.io.scene import load_scene
from beamsl.io.sequence import render_sequence
from beamsl.renderer.camera import Camera

ROOT = Path(__file__).resolve().parent.parent
MOVER = ("generator mover() { start = P + vector(time, 0, 0); dir = vector(0, 1, 0); "
         "length = 2; radius = %s; power = color(4); }\n")
SEQ_SIZE = (96, 54)
FPS = 2.0


def _mover_scene(folder: Path, radius: str = "0.15") -> Path:
    """Beams that move with time, in front of a sphere and a floor lit by a spot light."""
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "mover.bsl").write_text(MOVER % radius)
    (folder / "r.bsl").write_text("shader r() { }\n")
    scene = {"shader": "r.bsl",
             "camera": {"position": [0, 1, 5], "look_at": [0, 0.5, 0], "fov": 50,
                        "width": 64, "height": 48},
             "medium": {"sigma_s": 0.4, "sigma_a": 0.05},
             "lights": [{"type": "spot", "position": [0, 4, 0], "direction": [0, -1, 0],
                         "intensity": [40, 40, 40], "cutoff_angle": 40, "beam_width": 30}],
             "occluders": [{"type": "sphere", "center": [0.8, 0.5, -1], "radius": 0.6,
                            "albedo": 0.6},
                           {"type": "plane", "point": [0, -0.5, 0], "normal": [0, 1, 0],
                            "albedo": 0.4}],
             "beams": {"generator": "shader", "shader": "mover.bsl",
                       "emitter": {"type": "points",
                                   "points": [[-1.5, -0.5, 0], [-1, -0.5, 0.5],
                                              [-0.5, -0.5, -0.5]]}}}
    path = folder / "scene.json"
    path.write_text(json.dumps(scene))
    return path


def _pixels(path: Path) -> np.ndarray:
    """Every channel of every layer, as OpenImageIO reads the file."""
    buf = oiio.ImageBuf(str(path))
    px = buf.get_pixels(oiio.FLOAT)
    assert px is not None and not buf.has_error, buf.geterror()
    return px


def _assert_same_files(got: Path, want: Path) -> None:
    a, b = _pixels(got), _pixels(want)
    assert a.shape == b.shape
    assert np.array_equal(a, b, equal_nan=True), float(np.nanmax(np.abs(a - b)))


def _temps(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if atomic.TEMP_MARK in p.name)


@pytest.fixture(scope="module")
def client() -> Iterator[Any]:
    with open_client("local:2") as c:
        c.wait_for_workers(2, timeout=120)
        yield c


@pytest.fixture(scope="module")
def sequence(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """The moving scene and its single-process renders of frames 1-4."""
    folder = tmp_path_factory.mktemp("farm_seq")
    scene = _mover_scene(folder / "scene")
    ref = folder / "ref"
    ref.mkdir()
    render_sequence(scene, "1-4", ref / "f.####.exr", fps=FPS, overrides={"size": SEQ_SIZE},
                    quiet=True)
    return scene, ref


# -- crops and tiles, in this process ---------------------------------------------------

def test_a_crop_has_its_frames_rays_depth_and_pixel_ids() -> None:
    rng = np.random.default_rng(3)
    cam = Camera(position=(0.3, 1, 4), look_at=(0, 0.2, 0), up=(0.1, 1, 0), fov=55,
                 width=37, height=23, depth=rng.uniform(1, 9, size=(23, 37)))
    crop = cam.crop(5, 7, 20, 11)
    assert (crop.width, crop.height, crop.origin, crop.frame_size) == (20, 11, (5, 7), (37, 23))
    assert crop.aspect == cam.aspect
    assert np.array_equal(crop.ray_directions(), cam.ray_directions()[7:18, 5:25])
    assert np.array_equal(crop.ray_tmax(), cam.ray_tmax()[7:18, 5:25])
    assert np.array_equal(crop.pixel_ids(), cam.pixel_ids()[7:18, 5:25])
    assert crop.pixel_ids()[0, 0] == 7 * 37 + 5
    inner = crop.crop(2, 3, 4, 4)  # a crop of a crop is a crop of the frame
    assert inner.window == (7, 10, 37, 23)
    assert np.array_equal(inner.ray_directions(), cam.ray_directions()[10:14, 7:11])
    with pytest.raises(BeamslError, match=r"a 20 x 11 crop at \(20, 0\) does not fit"):
        cam.crop(20, 0, 20, 11)
    with pytest.raises(BeamslError, match="crop's corner must be whole numbers"):
        cam.crop(1.5, 0, 4, 4)
    with pytest.raises(BeamslError, match="'window' x must be a whole number in 0..17"):
        Camera(width=20, height=10, window=(18, 0, 37, 23))
    with pytest.raises(BeamslError, match="a crop cannot be resized"):
        crop.with_size(10, 10)


def test_a_crop_off_the_render_tile_grid_is_refused(tmp_path: Path) -> None:
    scene = load_scene(_mover_scene(tmp_path), {"size": (96, 64)})
    tiled = replace(scene, camera=scene.camera.crop(16, 0, 32, 32))
    with pytest.raises(BeamslError, match=r"crop at \(16, 0\) is not whole 32 x 32 render "
                                          r"tiles of its 96 x 64 frame"):
        tiled.render(progress=False)


@pytest.mark.parametrize("example, size, layers", [
    ("sphere_shadow", (100, 60), ("beams", "surfaces", "direct", "Z", "transmittance",
                                  "groups")),
    ("lit_box", (72, 40), ()),
])
def test_tiles_rendered_in_one_process_assemble_bit_identical(
        example: str, size: tuple[int, int], layers: tuple[str, ...]) -> None:
    """sphere_shadow: a spot's beams, a sphere's shadow on a floor; lit_box: an area
    light (a random shift a pixel) on a box; both frames have partial render tiles."""
    scene = load_scene(ROOT / "examples" / example / "scene.json", {"size": size})
    whole = scene.render(layers=layers, progress=False)
    assert whole.image.max() > 0 and whole.stats["surface_pixels"] > 0
    image = np.full_like(whole.image, np.nan)
    parts = {k: np.full_like(v, np.nan) for k, v in whole.layers.items()}
    rects = tile_rects(*size, (3, 2), scene.options.tile)
    assert len(rects) == 6 and {r[2] for r in rects} != {rects[0][2]}
    for x, y, w, h in rects:
        res = replace(scene, camera=scene.camera.crop(x, y, w, h)).render(
            layers=layers, progress=False)
        image[y:y + h, x:x + w] = res.image
        for k, v in res.layers.items():
            parts[k][y:y + h, x:x + w] = v
    assert np.array_equal(image, whole.image)
    assert parts.keys() == whole.layers.keys()
    for k, v in parts.items():
        assert np.array_equal(v, whole.layers[k], equal_nan=True), k


def test_tile_layout_and_flags() -> None:
    assert tile_rects(96, 64, 4, 32) == [(0, 0, 64, 32), (64, 0, 32, 32), (0, 32, 64, 32),
                                         (64, 32, 32, 32)]
    assert tile_rects(1920, 1080, 4, 32) == [(0, 0, 960, 544), (960, 0, 960, 544),
                                             (0, 544, 960, 536), (960, 544, 960, 536)]
    assert tile_rects(1920, 1080, 2, 32) == [(0, 0, 960, 1080), (960, 0, 960, 1080)]
    assert tile_rects(40, 20, (8, 8), 32) == [(0, 0, 32, 20), (32, 0, 8, 20)]  # 2 x 1 tiles
    for w, h, t in [(1000, 700, 7), (33, 95, 9), (640, 360, (5, 3))]:
        rects = tile_rects(w, h, t, 16)
        cover = np.zeros((h, w), int)
        for x, y, tw, th in rects:
            assert x % 16 == 0 and y % 16 == 0 and tw > 0 and th > 0
            cover[y:y + th, x:x + tw] += 1
        assert (cover == 1).all()
    assert parse_tiles("4") == 4 and parse_tiles(" 3X2 ") == (3, 2) and parse_tiles(6) == 6
    for bad in ("0", "x2", "2x0", "-1", "four", "1.5"):
        with pytest.raises(BeamslError, match="--tiles"):
            parse_tiles(bad)
    assert parse_cluster("local") == ("local", 2)
    assert parse_cluster("local:3") == ("local", 3)
    assert parse_cluster("tcp://10.0.0.5:8786") == ("tcp", "tcp://10.0.0.5:8786")
    for bad in ("", "local:0", "local:-1", "locale", "tcp://host", "tcp://h:99999",
                "http://h:8786", "8786"):
        with pytest.raises(BeamslError, match="--cluster"):
            parse_cluster(bad)


# -- on the cluster -----------------------------------------------------------------------

def test_a_sequence_on_two_workers_equals_the_single_process_render(
        client: Any, sequence: tuple[Path, Path], tmp_path: Path) -> None:
    scene, ref = sequence
    reports: list[dict[str, Any]] = []
    results = render_frames(scene, "1-4", tmp_path / "f.####.exr", client=client, fps=FPS,
                            overrides={"size": SEQ_SIZE}, quiet=True, reports=reports)
    assert [(r.frame, r.status) for r in results] == [(f, "written") for f in range(1, 5)]
    for f in range(1, 5):
        _assert_same_files(tmp_path / f"f.{f:04d}.exr", ref / f"f.{f:04d}.exr")
    assert not np.array_equal(_pixels(tmp_path / "f.0001.exr"), _pixels(tmp_path / "f.0004.exr"))
    assert _temps(tmp_path) == []
    # a worker process builds the generator's and the shader's programs for its first
    # frame only (one thread a worker: its reports come in the order it ran them)
    built: dict[int, list[int]] = {}
    for rep in reports[1:]:  # [0]: the probe
        built.setdefault(rep["pid"], []).append(rep["built"])
    assert all(n[0] > 0 and not any(n[1:]) for n in built.values()), built
    caches = {v for v in client.run(lambda: os.environ.get("POCL_CACHE_DIR")).values() if v}
    assert len(caches) == 1  # one PoCL cache folder, shared


def test_resume_skips_complete_frames(client: Any, sequence: tuple[Path, Path],
                                      tmp_path: Path) -> None:
    scene, ref = sequence
    for f in (1, 2, 4):
        shutil.copy(ref / f"f.{f:04d}.exr", tmp_path / f"f.{f:04d}.exr")
    (tmp_path / "f.0002.exr").write_bytes(b"truncated")
    results = render_frames(scene, "1-4", tmp_path / "f.####.exr", client=client, fps=FPS,
                            overrides={"size": SEQ_SIZE}, quiet=True, resume=True)
    assert [r.status for r in results] == ["skipped", "written", "written", "skipped"]
    for f in range(1, 5):
        _assert_same_files(tmp_path / f"f.{f:04d}.exr", ref / f"f.{f:04d}.exr")


@pytest.mark.parametrize("example, size, tiles, layers", [
    ("lit_box", (100, 60), "3x2", ()),
    ("sphere_shadow", (96, 64), "4", ("beams", "surfaces", "Z", "groups")),
])
def test_a_tiled_frame_equals_the_single_process_render(
        client: Any, tmp_path: Path, example: str, size: tuple[int, int], tiles: str,
        layers: tuple[str, ...]) -> None:
    scene = ROOT / "examples" / example / "scene.json"
    opts = {"layers": layers}
    render_sequence(scene, [2], tmp_path / "ref.####.exr", overrides={"size": size},
                    quiet=True, render_options=opts)
    reports: list[dict[str, Any]] = []
    render_frames(scene, [2], tmp_path / "out.####.exr", client=client, tiles=tiles,
                  overrides={"size": size}, quiet=True, render_options=opts, reports=reports)
    assert len([r for r in reports if "rect" in r]) == (6 if tiles == "3x2" else 4)
    _assert_same_files(tmp_path / "out.0002.exr", tmp_path / "ref.0002.exr")
    spec = oiio.ImageInput.open(str(tmp_path / "out.0002.exr"))
    assert spec.spec().getattribute("beamsl:frame") == 2
    spec.close()
    assert _temps(tmp_path) == []


def test_a_worker_killed_mid_frame_loses_no_frame(client: Any, sequence: tuple[Path, Path],
                                                  tmp_path: Path) -> None:
    """On each worker a watcher thread waits for a frame task to be running; the first to
    claim the marker file kills its own worker process there and then."""
    scene, ref = sequence
    marker = str(tmp_path / "killed")

    def arm(dask_worker: Any) -> None:
        import threading
        import time as t

        def watch() -> None:
            while not os.path.exists(marker):
                if any(str(ts.key).startswith("beamsl-frame-")
                       for ts in list(dask_worker.state.executing)):
                    try:
                        os.close(os.open(marker, os.O_CREAT | os.O_EXCL | os.O_WRONLY))
                    except FileExistsError:
                        return
                    os._exit(1)
                t.sleep(0.002)
        threading.Thread(target=watch, daemon=True).start()

    client.run(arm)
    out = tmp_path / "out"
    out.mkdir()
    results = render_frames(scene, "1-4", out / "f.####.exr", client=client, fps=FPS,
                            overrides={"size": SEQ_SIZE}, quiet=True)
    assert os.path.exists(marker)
    assert [(r.frame, r.status) for r in results] == [(f, "written") for f in range(1, 5)]
    assert sorted(p.name for p in out.iterdir()) == [f"f.{f:04d}.exr" for f in range(1, 5)]
    for f in range(1, 5):
        _assert_same_files(out / f"f.{f:04d}.exr", ref / f"f.{f:04d}.exr")
    client.wait_for_workers(2, timeout=120)  # the nanny restarted the killed one


def test_a_failing_frame_is_reported_and_the_others_land(client: Any, tmp_path: Path,
                                                         capsys) -> None:
    scene = _mover_scene(tmp_path / "s", radius="time > 1.2 ? -1 : 0.1")
    with pytest.raises(FarmError) as e:
        render_frames(scene, "1-4", tmp_path / "f.####.exr", client=client, fps=FPS,
                      overrides={"size": (32, 24)}, quiet=True)
    assert e.value.message == ("frame 3: generator 'mover': particle 0: 'radius' must be "
                               "> 0 (-1) (and 1 more frame failed: 4)")
    assert list(e.value.failures) == [3, 4]
    assert sorted(p.name for p in tmp_path.glob("f.*")) == ["f.0001.exr", "f.0002.exr"]
    # the same through the CLI, on the cluster's scheduler
    address = client.scheduler.address
    status = main(["render", str(scene), "--frames", "2-3", "--fps", "2", "--size", "32x24",
                   "-o", str(tmp_path / "c.####.exr"), "--cluster", address])
    err = capsys.readouterr().err
    assert status == 1
    assert "Traceback" not in err
    assert "error: frame 3: generator 'mover': particle 0: 'radius' must be > 0 (-1)" in err
    assert "wrote 1, skipped 0, failed 1" in err
    assert sorted(p.name for p in tmp_path.glob("c.*")) == ["c.0002.exr"]


def test_bad_cluster_values_are_clear_cli_errors(tmp_path: Path, capsys,
                                                 monkeypatch: pytest.MonkeyPatch) -> None:
    scene = _mover_scene(tmp_path)
    out = str(tmp_path / "f.####.exr")
    monkeypatch.setattr(farm, "CONNECT_TIMEOUT_S", 0.5)
    cases = [(["--cluster", "lcoal"], "--cluster 'lcoal': not a cluster; give local"),
             (["--cluster", "local:0"], "local workers must be in 1..256"),
             (["--cluster", "tcp://127.0.0.1"], "--cluster 'tcp://127.0.0.1': not a cluster"),
             (["--cluster", "tcp://127.0.0.1:1"], "--cluster tcp://127.0.0.1:1: cannot reach "
                                                  "the scheduler"),
             (["--tiles", "0"], "--tiles '0': needs N"),
             (["--cluster", "local", "--debugnan"], "--debugnan cannot be used with")]
    for flags, message in cases:
        status = main(["render", str(scene), "--frames", "1-2", "-o", out, *flags])
        err = capsys.readouterr().err
        assert status == 1, flags
        assert message in err and "Traceback" not in err, err
    status = main(["render", str(scene), "-o", str(tmp_path / "x.exr"), "--cluster", "local"])
    assert status == 1
    assert "--cluster applies to sequences: give --frames too" in capsys.readouterr().err
    assert list(tmp_path.glob("f.*")) == []
