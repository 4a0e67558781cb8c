"""Compositing layers: a multi-layer EXR whose channels Nuke and oiiotool read by name, and
whose beauty is the sum of its light layers; Z and the transmittance check out."""
from __future__ import annotations

import json
import subprocess
from pathlib import Path

import numpy as np
import OpenImageIO as oiio
import pytest

from beamsl.cli import main

ROOT = Path(__file__).resolve().parent.parent


def _channels(path: Path) -> dict[str, np.ndarray]:
    buf = oiio.ImageBuf(str(path))
    px = buf.get_pixels(oiio.FLOAT)
    return {name: px[:, :, i] for i, name in enumerate(buf.spec().channelnames)}


def _rgb(ch: dict[str, np.ndarray], layer: str) -> np.ndarray:
    names = ("R", "G", "B") if layer == "" else tuple(f"{layer}.{c}" for c in "RGB")
    return np.stack([ch[n] for n in names], axis=-1)


def test_layers_sum_to_the_beauty(tmp_path: Path) -> None:
    out = tmp_path / "shot.exr"
    assert main(["render", str(ROOT / "examples" / "sphere_shadow" / "scene.json"), "--size",
                 "96x54", "--layers", "all", "--float", "--quiet", "-o", str(out)]) == 0
    ch = _channels(out)
    assert {"R", "G", "B", "Z", "beams.R", "surfaces.B", "transmittance.G"} <= set(ch)
    beauty, beams, surfaces = _rgb(ch, ""), _rgb(ch, "beams"), _rgb(ch, "surfaces")
    assert np.allclose(beauty, beams + surfaces, rtol=1e-6, atol=1e-7)
    assert surfaces.max() > 0.01 and beams.max() > 0.01
    # Z: camera-space depth of the floor and sphere, inf above the horizon
    z = ch["Z"]
    assert np.isinf(z[0]).all() and np.isfinite(z[-1]).all()
    assert 0 < np.nanmin(z[np.isfinite(z)]) < 10
    # transmittance: 1 where a ray never enters the fog's box, < 1 through it
    t = _rgb(ch, "transmittance")
    assert t.max() <= 1.0 and t[-1].max() < 0.999
    # the bottom row's middle pixel, by hand: the ray enters the box at its z = 6 face and
    # ends on the floor, Z / cos(angle to the view axis) from the eye
    scene = json.loads((ROOT / "examples" / "sphere_shadow" / "scene.json").read_text())
    import beamsl
    cam = beamsl.Camera(**{**scene["camera"], "width": 96, "height": 54})
    d = cam.ray_directions()[-1, 48]
    f = cam.basis()[0]
    t_end = z[-1, 48] / (d @ f)
    t_in = (scene["camera"]["position"][2] - 6.0) / -d[2]
    sigma_t = scene["medium"]["sigma_s"] + scene["medium"]["sigma_a"]
    assert t[-1, 48, 0] == pytest.approx(np.exp(-sigma_t * (t_end - t_in)), rel=1e-5)
    # oiiotool reads the layers by name, as Nuke does
    info = subprocess.run([str(ROOT / ".venv" / "bin" / "oiiotool"), "--info", "-v", str(out)],
                          capture_output=True, text=True)
    if info.returncode == 0:
        assert "beams.R" in info.stdout and "surfaces.R" in info.stdout


def test_png_gets_the_beauty_only(tmp_path: Path) -> None:
    out = tmp_path / "shot.png"
    assert main(["render", str(ROOT / "examples" / "sphere_shadow" / "scene.json"), "--size",
                 "48x27", "--layers", "beams,Z", "--quiet", "-o", str(out)]) == 0
    assert oiio.ImageBuf(str(out)).spec().nchannels == 3


def test_a_bad_layer_name_is_a_usage_error(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as err:
        main(["render", "x.json", "--layers", "beams,fog", "-o", "x.exr"])
    assert err.value.code == 2
    assert "unknown layer 'fog'" in capsys.readouterr().err


def test_group_layers_sum_to_the_beauty(tmp_path: Path) -> None:
    """One layer per light group (fog of the beams its lights traced, surface light of its
    lights); together they are the beauty."""
    (tmp_path / "p.bsl").write_text("shader physical() { }")
    scene = {"shader": "p.bsl",
             "camera": {"position": [0, 1.5, 6], "look_at": [0, 0.8, 0], "fov": 50,
                        "width": 48, "height": 27},
             "medium": {"sigma_s": 0.1, "sigma_a": 0.02, "bounds": [[-4, -1, -4], [4, 4, 4]]},
             "lights": [{"type": "spot", "position": [-1, 3, 0], "direction": [0, -1, 0],
                         "intensity": [10, 5, 2], "group": "key"},
                        {"type": "spot", "position": [1, 3, 0], "direction": [0, -1, 0],
                         "intensity": [2, 5, 10], "group": "rim light"},
                        {"type": "point", "position": [0, 2, 2], "intensity": 0.5}],
             "occluders": [{"type": "plane", "point": [0, 0, 0], "normal": [0, 1, 0]}],
             "beams": {"generator": "lights", "count": 20000, "radius": 0.05, "max_depth": 3}}
    (tmp_path / "s.json").write_text(json.dumps(scene))
    out = tmp_path / "g.exr"
    assert main(["render", str(tmp_path / "s.json"), "--layers", "groups", "--float",
                 "--quiet", "-o", str(out)]) == 0
    ch = _channels(out)
    groups = [_rgb(ch, g) for g in ("group_key", "group_rim_light", "group_default")]
    beauty = _rgb(ch, "")
    assert np.allclose(sum(groups), beauty, rtol=1e-5, atol=1e-6)
    # the key light is warm, the rim light cool
    key, rim = (g.reshape(-1, 3).sum(axis=0) for g in groups[:2])
    assert key[0] > 2 * key[2] and rim[2] > 2 * rim[0]
