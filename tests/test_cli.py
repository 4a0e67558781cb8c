"""beamslc end to end: commands, flags, exit codes, error messages, atomic outputs."""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from beamsl.base.images import read_image
from beamsl.cli import main
from beamsl.renderer.bind import opencl_source

ROOT = Path(__file__).resolve().parent.parent
SPOT = ROOT / "examples" / "spot_fog"


def run(args: list[str], cwd: Path | None = None) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.run([sys.executable, "-m", "beamsl.cli", *args], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=300)


@pytest.fixture()
def scene_dir(tmp_path: Path) -> Path:
    for f in SPOT.iterdir():
        shutil.copy(f, tmp_path / f.name)
    data = json.loads((tmp_path / "scene.json").read_text())
    data["camera"].update(width=64, height=36)
    data["beams"]["count"] = 500
    (tmp_path / "scene.json").write_text(json.dumps(data))
    return tmp_path


def test_render_png_and_exr_with_metadata(scene_dir: Path, capsys) -> None:
    exr, png = scene_dir / "out.exr", scene_dir / "out.png"
    assert main(["render", str(scene_dir / "scene.json"), "-o", str(exr), "--float", "--quiet"]) == 0
    assert main(["render", str(scene_dir / "scene.json"), "-o", str(png), "--quiet"]) == 0
    img = read_image(exr)
    assert img.shape == (36, 64, 3) and np.isfinite(img).all() and img.max() > 0
    import OpenImageIO as oiio
    spec = oiio.ImageInput.open(str(exr)).spec()
    assert spec.get_string_attribute("beamsl:shader") == "physical"
    assert spec.get_int_attribute("beamsl:beams") == 500
    lin = read_image(png)
    assert lin.shape[:2] == (36, 64) and lin.max() > 0


def test_param_size_and_backend_flags(scene_dir: Path) -> None:
    out = scene_dir / "a.exr"
    assert main(["render", str(scene_dir / "scene.json"), "-o", str(out), "--size", "20x10",
                 "--backend", "interp", "--quiet", "--float"]) == 0
    b = scene_dir / "b.exr"
    assert main(["render", str(scene_dir / "scene.json"), "-o", str(b), "--size", "20x10",
                 "--quiet", "--float"]) == 0
    x, y = read_image(out), read_image(b)
    assert x.shape == (10, 20, 3)
    assert np.linalg.norm(x - y) / np.linalg.norm(x) < 1e-5


def test_errors_name_the_place_and_exit_nonzero(scene_dir: Path) -> None:
    bad = scene_dir / "bad.json"
    bad.write_text('{\n  "shader": "physical.bsl",\n  "camera": {,}\n}\n')
    r = run(["render", str(bad), "-o", str(scene_dir / "x.exr")])
    assert r.returncode == 1 and "Traceback" not in r.stderr
    assert f"{bad}:3:" in r.stderr and "error: invalid JSON" in r.stderr
    data = json.loads((scene_dir / "scene.json").read_text())
    data["camera"]["fvo"] = 3
    bad.write_text(json.dumps(data))
    r = run(["render", str(bad), "-o", str(scene_dir / "x.exr")])
    assert r.returncode == 1 and "unknown key 'camera.fvo'" in r.stderr and "did you mean 'fov'" in r.stderr
    r = run(["render", str(scene_dir / "scene.json"), "-o", str(scene_dir / "x.exr"),
             "--param", "nope=1"])
    assert r.returncode == 1 and "no parameter 'nope'" in r.stderr and "Traceback" not in r.stderr


def test_failed_render_keeps_existing_output(scene_dir: Path) -> None:
    out = scene_dir / "keep.exr"
    out.write_bytes(b"precious")
    r = run(["render", str(scene_dir / "scene.json"), "-o", str(out), "--size", "0x5"])
    assert r.returncode == 2 and out.read_bytes() == b"precious"  # bad usage, as argparse
    assert "--size: needs positive integers, got '0x5'" in r.stderr
    assert not [p for p in scene_dir.iterdir() if p.name.startswith(".keep")]


def test_check_info_compile(tmp_path: Path) -> None:
    src = tmp_path / "s.bsl"
    src.write_text('shader s(float k = 2 [[ string help = "gain", float min = 0 ]],\n'
                   '         attribute float spread = 1)\n{\n    fb = exp(-k * sigma_t * v) * spread;\n}\n')
    r = run(["check", str(src)])
    assert r.returncode == 0, r.stderr
    r = run(["info", str(src), "--json"])
    info = json.loads(r.stdout)
    assert info["parameters"][0]["name"] == "k" and info["parameters"][0]["metadata"]["min"] == 0
    assert info["attributes"][0]["name"] == "spread"
    assert "exp" in info["builtins"] and info["outputs_physical"] == ["fe", "ff", "ft"]
    out = tmp_path / "s.cl"
    r = run(["compile", str(src), "-o", str(out), "--param", "k=3"])
    assert r.returncode == 0, r.stderr
    cl = out.read_text()
    assert "__kernel void bsl_render" in cl and "/* s.bsl:4 */" in cl  # marks in the body macro
    r = run(["compile", str(src), "-E", "opt-ir", "--param", "k=3"])
    assert "-3.0" in r.stdout or "(-3.0" in r.stdout, r.stdout


def test_check_reports_errors_with_position(tmp_path: Path) -> None:
    src = tmp_path / "e.bsl"
    src.write_text("shader e()\n{\n    fb = exp(-sigma_tt * v);\n    ft = 1 + \"x\";\n}\n")
    r = run(["check", str(src)])
    assert r.returncode == 1 and "Traceback" not in r.stderr
    assert f"{src}:3:15: error[E100]: unknown name 'sigma_tt'" in r.stderr
    assert "did you mean 'sigma_t'" in r.stderr
    assert f"{src}:4:" in r.stderr
    r = run(["check", "--json", str(src)])
    diags = json.loads(r.stdout)
    assert len(diags) == 2 and diags[0]["code"] == "E100" and diags[0]["span"]["line"] == 3


def test_help_and_usage() -> None:
    assert run(["--help"]).returncode == 0
    r = run(["render", "--help"])
    assert r.returncode == 0 and "--param" in r.stdout
    assert run([]).returncode == 2


def test_time_flag_animates_a_shader(tmp_path: Path, scene_dir: Path) -> None:
    (scene_dir / "anim.bsl").write_text("shader anim() { fb *= 1 + sin(time); }\n")
    outs = []
    for t in ("0", "1.5707963"):
        out = scene_dir / f"t{t[:1]}.exr"
        assert main(["render", str(scene_dir / "scene.json"), "--shader", str(scene_dir / "anim.bsl"),
                     "--time", t, "-o", str(out), "--quiet", "--float"]) == 0
        outs.append(read_image(out))
    assert np.allclose(outs[1], 2 * outs[0], rtol=1e-4, atol=1e-7)


def test_python_api_gives_the_opencl_source() -> None:
    import beamsl
    sh = beamsl.compile("shader s(float k = 2 [[ interactive ]], float j = 3) { fb = k * j; }")
    src = opencl_source(sh, {"j": 5.0})
    assert "p_k" in src and "p_j" not in src and "5.0f" in src


def test_outputs_are_checked_before_the_render(scene_dir: Path, capsys) -> None:
    scene = str(scene_dir / "scene.json")
    for out, said in ((scene_dir / "x.bmp", "unknown image extension '.bmp'"),
                      (scene_dir / "missing" / "x.exr", "does not exist")):
        assert main(["render", scene, "-o", str(out)]) == 1
        err = capsys.readouterr().err
        assert said in err and f"{out}: error:" in err and "rendering" not in err


def test_cull_reports_its_bound_and_says_when_it_cannot_apply(scene_dir: Path, capsys) -> None:
    scene, out = str(scene_dir / "scene.json"), str(scene_dir / "c.exr")
    assert main(["render", scene, "-o", out, "--cull", "1e-4"]) == 0
    err = capsys.readouterr().err
    assert "culled " in err and "(tolerance 0.0001)" in err
    bound = float(err.split("added error <= ")[1].split()[0])
    assert 0 <= bound <= 1e-4
    art = scene_dir / "art.bsl"
    art.write_text("shader art() { fe = 1; }\n")
    assert main(["render", scene, "-o", out, "--cull", "1e-4", "--shader", str(art)]) == 0
    err = capsys.readouterr().err
    assert "warning: --cull has no effect: shader 'art' defines fe" in err


@pytest.mark.parametrize("flags, said", [(["--size", "0x90"], "--size: needs positive"),
                                         (["--size", "12"], "--size: needs WxH"),
                                         (["--cull", "nan"], "--cull: needs a finite"),
                                         (["--cull", "-1"], "--cull: needs a number >= 0"),
                                         (["--time", "inf"], "--time: needs a finite"),
                                         (["-Wfoo"], "unknown warning option '-Wfoo'")])
def test_bad_usage_exits_2(scene_dir: Path, capsys, flags: list[str], said: str) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["render", str(scene_dir / "scene.json"), "-o", str(scene_dir / "x.exr"), *flags])
    assert exc.value.code == 2 and said in capsys.readouterr().err


def test_info_lists_textures_named_by_parameters(capsys) -> None:
    assert main(["info", str(ROOT / "examples" / "figure4" / "textured.bsl")]) == 0
    assert "  textures: parameter ramp\n" in capsys.readouterr().out
    assert main(["info", "--json", str(ROOT / "examples" / "figure4" / "textured.bsl")]) == 0
    assert json.loads(capsys.readouterr().out)["texture_params"] == ["ramp"]


def test_confine_refuses_files_outside_and_the_scenes_output(scene_dir: Path, capsys) -> None:
    shader = scene_dir / "peek.bsl"
    shader.write_text('#include "/etc/passwd"\nshader peek() { }\n')
    assert main(["check", "--confine", str(shader)]) == 1
    err = capsys.readouterr().err
    assert "error[E044]: #include '/etc/passwd': absolute paths are refused" in err
    assert "root:" not in err
    scene = str(scene_dir / "scene.json")
    assert main(["render", "--confine", scene, "--quiet"]) == 1
    assert "with --confine the scene's 'output' is not used" in capsys.readouterr().err
    out = scene_dir / "c.png"
    assert main(["render", "--confine", scene, "-o", str(out), "--quiet"]) == 0
    assert out.is_file()
    assert main(["render", "--confine", scene, "-o", str(out), "--shader", str(shader)]) == 1
    assert "error[E044]: #include '/etc/passwd'" in capsys.readouterr().err
    assert main(["render", scene, "-o", str(out), "--confine", "--shader", "/etc/hostname"]) == 1
    assert "outside the folders that confined mode allows" in capsys.readouterr().err


def test_scene_output_is_relative_to_the_working_folder(scene_dir: Path, tmp_path_factory,
                                                       capsys) -> None:
    work = tmp_path_factory.mktemp("work")
    r = run(["render", str(scene_dir / "scene.json"), "--quiet"], cwd=work)
    assert r.returncode == 0, r.stderr
    assert (work / "spot_fog.exr").is_file() and not (scene_dir / "spot_fog.exr").exists()


def test_compile_param_refusal_names_the_shader(capsys) -> None:
    shader = str(ROOT / "examples" / "figure5" / "stylised.bsl")
    assert main(["compile", shader, "--param", "nope=3"]) == 1
    assert f"{shader}: error: params.nope: shader 'figure5' has no parameter 'nope' (from " \
           f"--param)" in capsys.readouterr().err
