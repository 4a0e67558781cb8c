"""Scene files: one schema for every value, refusals naming the scene file and the key,
memory estimated before allocating (issue 9), and docs/scene-file.md kept to the schema."""
from __future__ import annotations

import copy
import json
import math
import os
import re
import shutil
import sys
from pathlib import Path
from typing import Any, Callable

import numpy as np
import pytest

import beamsl
from beamsl.base.diagnostics import BeamslError, CompileError
from beamsl.base.inputs import FileAccess
from beamsl.io.scene import load_scene, scene_from_dict, validate_scene
from beamsl.io.scene_schema import SCENE_SCHEMA, schema_keys
from beamsl.renderer import budget
from beamsl.renderer.bind import RenderOptions, resolve_params

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tests"))
import gen_scene_doc  # noqa: E402

SPOT = ROOT / "examples" / "spot_fog"
BASE: dict[str, Any] = json.loads((SPOT / "scene.json").read_text())
BASE["beams"]["count"] = 50
BASE["camera"].update(width=32, height=18)
GiB = 1 << 30


@pytest.fixture()
def scene_dir(tmp_path: Path) -> Path:
    shutil.copy(SPOT / "physical.bsl", tmp_path / "physical.bsl")
    (tmp_path / "knobs.bsl").write_text(
        "shader knobs(float gain = 1, color tint = 1, int steps = 2, string ramp = \"r\")\n"
        "{\n    ft *= gain * tint * steps;\n}\n")
    return tmp_path


def _set(path: str, value: Any) -> Callable[[dict], None]:
    """A mutation setting dotted ``path`` (created as needed) to ``value``."""
    def mutate(d: dict) -> None:
        *parents, last = path.split(".")
        for p in parents:
            d = d.setdefault(p, {})
        d[last] = value
    return mutate


def _drop(path: str) -> Callable[[dict], None]:
    def mutate(d: dict) -> None:
        *parents, last = path.split(".")
        for p in parents:
            d = d[p]
        del d[last]
    return mutate


def _write(scene_dir: Path, data: dict | None = None, text: str | None = None) -> Path:
    p = scene_dir / "scene.json"
    p.write_text(text if text is not None else json.dumps(data))
    return p


def _refusal(path: Path, overrides: dict | None = None, **kw: Any) -> BeamslError:
    with pytest.raises(BeamslError) as info:
        load_scene(path, overrides, **kw)
    return info.value


class Raw:
    """A change to BASE's JSON text, for what json.dumps cannot write: duplicate keys, NaN
    literals, over-long numbers, deep nesting."""

    def __init__(self, old: str, new: str) -> None:
        self.old, self.new = old, new

    def apply(self, text: str) -> str:
        assert text.count(self.old) == 1
        return text.replace(self.old, self.new)


# (id, change to BASE, overrides, the message's start, a phrase in it)
BAD: list[tuple[str, Any, dict | None, str, str]] = [
    # the tracebacks, one by one
    ("bounds-5", _set("beams.bounds", 5), None, "beams.bounds:", "got 5"),
    ("bounds-[[1]]", _set("beams.bounds", [[1]]), None, "beams.bounds:", "got [[1]]"),
    ("bounds-str", _set("beams.bounds", "x"), None, "beams.bounds:", 'got "x"'),
    ("count-null", _set("beams.count", None), None, "beams.count:", "got null"),
    ("count-list", _set("beams.count", [10]), None, "beams.count:", "got [10]"),
    ("count-nan", Raw('"count": 50', '"count": NaN'), None, "beams.count:", "got NaN"),
    ("count-inf", Raw('"count": 50', '"count": Infinity'), None, "beams.count:",
     "got Infinity"),
    ("count-1e10", _set("beams.count", 1e10), None, "beams.count:", "1..2147483647"),
    ("count-2^31", _set("beams.count", 2 ** 31), None, "beams.count:", "got 2147483648"),
    ("radius-str", _set("beams.radius", "wide"), None, "beams.radius:", "must be a number"),
    ("cone-angle-list", _set("beams.cone_angle", [18]), None, "beams.cone_angle:",
     "must be a number in (0, 180)"),
    ("seed-str", _set("beams.seed", "lucky"), None, "beams.seed:", "must be an integer"),
    ("seed-negative", _set("beams.seed", -1), None, "beams.seed:", "got -1"),
    ("width-2^31", _set("camera.width", 2 ** 31), None, "camera.width:",
     "must be an integer in 1..65536, got 2147483648"),
    ("width-1e39", _set("camera.width", 1e39), None, "camera.width:",
     "must be an integer in 1..65536, got 1e+39"),
    ("g-str", _set("medium.g", "x"), None, "medium.g:", "must be a number in (-1, 1)"),
    ("phase-list", _set("medium.phase", ["hg"]), None, "medium.phase:", "one of 'isotropic'"),
    ("target-z-str", lambda d: d.__setitem__("medium", {"target": {
        "c1": 1, "c2": 0.5, "power": 1, "z": "x"}}), None, "medium.target.z:",
     "must be a number"),
    ("output-5", _set("output", 5), None, "output:", "an image file name ending in .exr"),
    ("param-400-digits", Raw('"output"', '"params": {"gain": ' + "9" * 400 + '}, "output"'),
     None, "params.gain:", "got a 400-digit number"),
    ("tile-1e9", _set("render.tile", 1e9), None, "render.tile:", "one of 4, 8, 16"),
    ("tile-2^20", _set("render.tile", 2 ** 20), None, "render.tile:", "got 1048576"),
    ("size-100000", None, {"size": (100000, 100000)}, "camera.width:",
     "1..65536, got 100000 (from the overrides)"),
    # more of the same kinds
    ("width-bool", _set("camera.width", True), None, "camera.width:", "got true"),
    ("radius-bool", _set("beams.radius", True), None, "beams.radius:", "got true"),
    ("fov-nan", Raw('"fov": 45', '"fov": NaN'), None, "camera.fov:", "got NaN"),
    ("position-inf", _set("camera.position", [0, 1e39, 7]), None, "camera.position[1]:",
     "float32 range"),
    ("sigma-negative", _set("medium.sigma_s", [0.1, -1, 0.1]), None, "medium.sigma_s[1]:",
     "got -1"),
    ("seed-fraction", _set("beams.seed", 1.5), None, "beams.seed:", "got 1.5"),
    ("output-bmp", _set("output", "out.bmp"), None, "output:", 'got "out.bmp"'),
    ("output-newline", _set("output", "a\nb.exr"), None, "output:", r'got "a\nb.exr"'),
    ("unknown-generator", _set("beams.generator", "spto"), None, "beams.generator:",
     "(did you mean 'spot'?)"),
    ("missing-count", _drop("beams.count"), None, "beams.count:", "missing"),
    ("missing-shader", _drop("shader"), None, "shader:", "missing"),
    ("target-with-sigma", _set("medium.target", {"c1": 1, "c2": 0.5, "power": 1}), None,
     "medium.sigma_s:", "not allowed with 'target'"),
    ("bad-define-name", _set("defines", {"1x": "2"}), None, 'defines."1x":',
     "not a valid name"),
    ("wrap-typo", _set("textures", {"r": {"file": "r.png", "wrap": "clmap"}}), None,
     "textures.r.wrap:", "(did you mean 'clamp'?)"),
    ("beam-list-entry", lambda d: d.__setitem__("beams", [d["beams"], {"generator": "spot"}]),
     None, "beams[1].position:", "missing"),
    ("lanes-override", None, {"render": {"lanes": 3}}, "render.lanes:",
     "one of 1, 4, 8, 16, got 3 (from the overrides)"),
    ("duplicate-key", Raw('"output"', '"shader": "physical.bsl", "output"'), None,
     "shader:", "given twice"),
    ("deep-params", Raw('"output"', '"params": {"gain": ' + "[" * 40 + "]" * 40 +
                        '}, "output"'), None, "params.gain", "nested more than 32 levels deep"),
    # sizes that would keep the schema busy for minutes (2M list entries took 78 s)
    ("long-list", _set("camera.position", [0] * 5000), None, "camera.position:",
     "5000 entries; the limit is 1024"),
    ("many-values", lambda d: d.__setitem__("beams", [d["beams"]] * 1000), None, "beams[",
     "the scene holds more than 20000 values"),
    # checks across keys, after the schema: still the scene file and the key
    ("tile-not-multiple", _set("render", {"lanes": 16, "tile": 8}), None, "render.tile:",
     "must be a multiple of 'lanes' (16), got 8"),
    ("look-at-is-position", _set("camera.look_at", [0, 1.0, 7]), None, "camera.look_at:",
     "must differ from 'position'"),
    ("light-outside-bounds", _set("beams.position", [100, 3.2, 0]), None,
     "beams.position[0]:", "must lie within 'bounds'"),
    ("target-c2-above-c1", lambda d: d.__setitem__("medium", {"target": {
        "c1": 0.5, "c2": 1, "power": 1}}), None, "medium.target:", "C2 < C1"),
    ("unknown-param", _set("params", {"gian": 1}), None, "params.gian:",
     "no parameter 'gian'"),
    ("missing-shader-file", _set("shader", "nope.bsl"), None, "shader:",
     "file 'nope.bsl' not found"),
    ("missing-beam-file", _set("beams", "nope.npz"), None, "beams:", "not found"),
    ("count-past-memory", _set("beams.count", 2 ** 30), None, "beams.count:",
     "1073741824 beams needs ~512 GiB of memory; the machine has"),
]


@pytest.mark.parametrize("change, overrides, start, phrase", [b[1:] for b in BAD],
                         ids=[b[0] for b in BAD])
def test_bad_values_name_the_scene_file_and_the_key(scene_dir: Path, change: Any,
                                                    overrides: dict | None, start: str,
                                                    phrase: str) -> None:
    if isinstance(change, Raw):
        path = _write(scene_dir, text=change.apply(json.dumps(BASE)))
    else:
        data = copy.deepcopy(BASE)
        if change is not None:
            change(data)
        path = _write(scene_dir, data)
    err = _refusal(path, overrides)
    assert err.where == str(path)
    assert err.message.startswith(start), err.message
    assert phrase in err.message, err.message


def test_unknown_keys_keep_the_did_you_mean(scene_dir: Path) -> None:
    err = _refusal(_write(scene_dir, {**BASE, "camera": {**BASE["camera"], "fvo": 3}}))
    assert err.where == str(scene_dir / "scene.json")
    assert err.message == "unknown key 'camera.fvo' (did you mean 'fov'?)"
    err = _refusal(_write(scene_dir, {**BASE, "rendr": {}}))
    assert err.message == "unknown key 'rendr' (did you mean 'render'?)"


def test_json_nested_100k_deep_is_refused_without_recursion_error(scene_dir: Path) -> None:
    err = _refusal(_write(scene_dir, text='{"a": "[[[[",\n  "b": ' + "[" * 100_000))
    assert err.where == f"{scene_dir / 'scene.json'}:2:39"  # level 33: the object, 32 lists
    assert err.message == "invalid JSON: nested more than 32 levels deep"


def test_syntax_errors_and_non_objects(scene_dir: Path) -> None:
    err = _refusal(_write(scene_dir, text='{\n  "shader": ,\n}'))
    assert err.where == f"{scene_dir / 'scene.json'}:2:13" and "invalid JSON" in err.message
    err = _refusal(_write(scene_dir, text="[1, 2]"))
    assert err.message == "a scene file holds one JSON object"
    (scene_dir / "scene.json").write_bytes(b'{"shader": "\xff"}')
    assert "not UTF-8" in _refusal(scene_dir / "scene.json").message


def test_size_beyond_memory_is_refused_before_allocating(scene_dir: Path,
                                                        monkeypatch) -> None:
    """--size 30000x30000 passes the bounds but needs ~47 GiB: refused on a 24 GiB
    machine (pinned here, so the test means the same on a bigger one)."""
    monkeypatch.setattr(budget, "physical_memory", lambda: 24 * GiB)
    path = _write(scene_dir, BASE)
    err = _refusal(path, {"size": (30000, 30000)})
    assert err.where == str(path)
    assert err.message == ("camera.width x camera.height: rendering a 30000 x 30000 image "
                           "needs ~46.9 GiB of memory; the machine has 24 GiB (from the "
                           "overrides)")
    scene = load_scene(path, {"size": (3000, 3000)})
    assert (scene.camera.width, scene.camera.height) == (3000, 3000)
    # the interpreter needs ~288 bytes a pixel: 3000^2 of them pass for the kernel only
    monkeypatch.setattr(budget, "physical_memory", lambda: 1 * GiB)
    with pytest.raises(BeamslError) as info:
        scene.render("interp")
    assert info.value.where == str(path)
    assert info.value.message == ("camera.width x camera.height: rendering a 3000 x 3000 "
                                  "image needs ~2.41 GiB of memory; the machine has 1 GiB")


def test_python_api_gets_the_same_memory_errors() -> None:
    # 65536^2 pixels need ~224 GiB: beyond this machine (and the 128 GiB ones), whatever
    # it has, so nothing is ever allocated here
    with pytest.raises(BeamslError, match=r"rendering a 65536 x 65536 image needs ~224 GiB "
                                          r"of memory; the machine has"):
        beamsl.Camera(width=65536, height=65536)
    cam = beamsl.Camera(width=8, height=8)
    cam.width = cam.height = 65536  # changed in place: render() checks again
    beams = beamsl.Beams(start=np.zeros((1, 3)), direction=[[1, 0, 0]], length=[1.0],
                         radius=[0.1], power=[[1, 1, 1]])
    with pytest.raises(BeamslError, match="needs ~224 GiB"):
        beamsl.render(beamsl.compile("shader physical() { }"), beams, cam)
    with pytest.raises(BeamslError, match="'width' must be a whole number in 1..65536"):
        beamsl.Camera(width=10 ** 400)


def test_check_allocation() -> None:
    total = budget.physical_memory()
    assert total is not None and total > 256 * (1 << 20)
    budget.check_allocation(1 << 20, "a small buffer")
    with pytest.raises(BeamslError) as info:
        budget.check_allocation(total * 2, "x: a big buffer", "here")
    assert info.value.where == "here"
    assert info.value.message.startswith("x: a big buffer needs ~")
    assert info.value.message.endswith(f"of memory; the machine has "
                                       f"{budget.format_bytes(total)}")


def test_every_example_scene_validates_and_loads() -> None:
    scenes = sorted((ROOT / "examples").glob("*/scene.json"))
    assert len(scenes) >= 4
    for path in scenes:
        data = json.loads(path.read_text())
        validate_scene(data, str(path))
        scene = load_scene(path)
        assert scene.camera.width == data["camera"]["width"] and len(scene.beams) > 0
        assert scene.output == str(Path.cwd() / data["output"])  # like -o
        assert load_scene(path, access=FileAccess.confined_to(path.parent)).output is None


def test_the_doc_table_is_the_schema_table() -> None:
    text = gen_scene_doc.DOC.read_text(encoding="utf-8")
    assert gen_scene_doc.regenerated(text) == text, "run python tests/gen_scene_doc.py"
    table = gen_scene_doc.current_table(text)
    documented = re.findall(r"^\| `([^`]+)` \|", table, re.M)
    assert documented == [path for path, _ in schema_keys()]
    for required in SCENE_SCHEMA["required"]:
        assert f"| `{required}` |" in table


def test_the_doc_example_is_a_valid_scene() -> None:
    text = gen_scene_doc.DOC.read_text(encoding="utf-8")
    example = re.search(r"```json\n(.*?)```", text, re.S).group(1)
    validate_scene(json.loads(example), "docs/scene-file.md")


def test_schema_defaults_are_the_python_defaults() -> None:
    keys = dict(schema_keys())
    cam, med, opts = beamsl.Camera(), beamsl.Medium(), RenderOptions()
    for name in ("position", "look_at", "up"):
        assert list(getattr(cam, name)) == keys[f"camera.{name}"]["default"]
    for name in ("fov", "width", "height"):
        assert getattr(cam, name) == keys[f"camera.{name}"]["default"]
    assert list(med.sigma_s) == [keys["medium.sigma_s"]["default"]] * 3
    assert list(med.sigma_a) == [keys["medium.sigma_a"]["default"]] * 3
    assert med.phase == keys["medium.phase"]["default"] and med.g == keys["medium.g"]["default"]
    for name in ("kernel", "lanes", "tile", "binning", "specialise", "time", "frame",
                 "cull_tolerance"):
        assert getattr(opts, name) == keys[f"render.{name}"]["default"], name


@pytest.mark.parametrize("given, phrase", [
    ({"gain": 10 ** 400}, "params.gain: float parameter 'gain' is outside the float32 range "
                          "of the renderer (a 401-digit number)"),
    ({"gain": "9" * 400}, "params.gain: float parameter 'gain' is outside the float32 range"),
    ({"gain": math.nan}, "params.gain: float parameter 'gain' is not finite (nan)"),
    ({"gain": "nan"}, "params.gain: float parameter 'gain' is not finite"),
    ({"gain": True}, "params.gain: float parameter 'gain' needs a number, got True"),
    ({"gain": [1, 2]}, "params.gain: float parameter 'gain' needs one number, got 2"),
    ({"tint": [[1, 2, 3]]}, "params.tint: color parameter 'tint' got [1, 2, 3], not a number"),
    ({"tint": [1, 2]}, "params.tint: color parameter 'tint' needs 1 or 3 numbers, got 2"),
    ({"tint": {"r": 1}}, "params.tint: color parameter 'tint' got {'r': 1}, not a number"),
    ({"steps": 2 ** 40}, "params.steps: int parameter 'steps' is outside the int32 range"),
    ({"steps": 1.5}, "params.steps: int parameter 'steps' is an int, got 1.5"),
    ({"ramp": 5}, "params.ramp: string parameter 'ramp' is a string, got 5"),
])
def test_parameter_values_are_checked_against_their_types(scene_dir: Path, given: dict,
                                                          phrase: str) -> None:
    shader = beamsl.compile(scene_dir / "knobs.bsl")
    with pytest.raises(BeamslError) as info:
        resolve_params(shader, given)
    assert info.value.message.startswith(phrase), info.value.message


def test_parameters_are_checked_when_the_scene_loads(scene_dir: Path) -> None:
    data = {**BASE, "shader": "knobs.bsl", "params": {"tint": [1, 0.5, 0.25], "steps": 3}}
    path = _write(scene_dir, data)
    scene = load_scene(path)
    assert scene.params == {"tint": [1, 0.5, 0.25], "steps": 3}
    err = _refusal(path, {"params": {"gain": 10 ** 400}})  # as --param gain=999...9 gives
    assert err.where == str(path)
    assert err.message == ("params.gain: must be a number, true or false, a string, or a "
                           "list of 1 to 3 numbers, got a 401-digit number (from the "
                           "overrides)")
    err = _refusal(path, {"params": {"steps": 2 ** 40}})
    assert err.message.startswith("params.steps: int parameter 'steps' is outside the int32")
    assert err.message.endswith("(from the overrides)")
    err = _refusal(_write(scene_dir, {**data, "params": {"tint": [1, 2]}}))
    assert err.message.startswith("params.tint: color parameter 'tint' needs 1 or 3 numbers")


@pytest.mark.parametrize("kwargs, phrase", [
    (dict(tile=10 ** 9), "'tile' must be one of 4, 8, 16, 32, 64, 128, 256"),
    (dict(tile="32"), "'tile' must be one of"),
    (dict(lanes=True), "'lanes' must be 1, 4, 8 or 16, got True"),
    (dict(lanes=16, tile=8), "'tile' must be a multiple of 'lanes' (16), got 8"),
    (dict(binning="yes"), "'binning' must be true or false"),
    (dict(cull_tolerance="x"), "'cull_tolerance' must be a finite number >= 0"),
    (dict(cull_tolerance=math.inf), "'cull_tolerance' must be a finite number >= 0"),
    (dict(kernel=["box"]), "unknown beam kernel ['box']"),
])
def test_render_options_refuse_bad_values(kwargs: dict, phrase: str) -> None:
    with pytest.raises(BeamslError) as info:
        RenderOptions(**kwargs)
    assert info.value.message.startswith(phrase), info.value.message


def test_python_data_and_overrides(scene_dir: Path) -> None:
    """scene_from_dict takes tuples and NumPy values as JSON would give lists and numbers."""
    data = copy.deepcopy(BASE)
    data["camera"]["position"] = np.array([0.0, 1.0, 7.0])
    data["camera"]["width"] = np.int64(40)
    data["beams"]["power"] = (60, 55, 45)
    scene = scene_from_dict(data, scene_dir, "mine", {"render": {"lanes": 8},
                                                      "size": (24, 16)})
    assert (scene.camera.width, scene.camera.height, scene.options.lanes) == (24, 16, 8)
    origin = {"params": "--param", "render.lanes": "--lanes", "size": "--size"}
    for ov, start, end in [({"params": {"gain": "x"}}, "params.gain: shader 'physical' has "
                            "no parameter 'gain'", " (from --param)"),
                           ({"render": {"lanes": 5}}, "render.lanes:", " (from --lanes)"),
                           ({"render": {"tile": 5}}, "render.tile:", " (from the overrides)"),
                           ({"size": (0, 10)}, "camera.width:", " (from --size)")]:
        with pytest.raises(BeamslError) as info:
            scene_from_dict(data, scene_dir, "mine", {**ov, "origin": origin})
        assert info.value.message.startswith(start) and info.value.message.endswith(end), \
            info.value.message
    with pytest.raises(BeamslError, match="unknown override 'sizes'"):
        scene_from_dict(data, scene_dir, "mine", {"sizes": (1, 1)})
    data["camera"]["fov"] = np.float64(np.nan)
    with pytest.raises(BeamslError) as info:
        scene_from_dict(data, scene_dir, "mine")
    assert info.value.where == "mine" and info.value.message.startswith("camera.fov:")


def test_confined_scenes_name_only_files_inside(scene_dir: Path, tmp_path_factory) -> None:
    outside = tmp_path_factory.mktemp("outside")
    (outside / "secret.bsl").write_text("float secret() { return 1; }\n")
    access = FileAccess.confined_to(scene_dir)
    path = _write(scene_dir, BASE)
    assert load_scene(path, access=access).output is None  # the caller says where to write
    cases = [("shader", str(outside / "secret.bsl"), "shader", "absolute paths are refused"),
             ("shader", "../" + outside.name + "/secret.bsl", "shader", "outside the folders"),
             ("beams", "../beams.npz", "beams", "outside the folders"),
             ("camera", {**BASE["camera"], "depth": "/tmp/d.exr"}, "camera.depth",
              "absolute paths are refused"),
             ("textures", {"r": "../r.png"}, "textures.r", "outside the folders"),
             ("include", ["/usr/include"], "include[0]", "absolute paths are refused")]
    for key, value, start, phrase in cases:
        err = _refusal(_write(scene_dir, {**BASE, key: value}), access=access)
        assert err.where == str(path), key
        assert err.message.startswith(start) and phrase in err.message, err.message
    # the confined access reaches the compiler: an #include outside is refused too
    (scene_dir / "physical.bsl").write_text(f'#include "{outside / "secret.bsl"}"\n'
                                            "shader physical() { }\n")
    with pytest.raises(CompileError) as info:
        load_scene(_write(scene_dir, BASE), access=access)
    assert [d.code for d in info.value.diagnostics] == ["E044"]
    assert load_scene(path).shader.name == "physical"  # unconfined, the include is read


def test_depth_images_follow_a_size_override(scene_dir: Path) -> None:
    from beamsl.base.images import write_image
    write_image(scene_dir / "depth.exr", np.full((18, 32, 3), 5.0, np.float32), dtype="float")
    data = {**BASE, "camera": {**BASE["camera"], "depth": "depth.exr"}}
    path = _write(scene_dir, data)
    assert load_scene(path).camera.depth.shape == (18, 32)
    scene = load_scene(path, {"size": (16, 9)})
    assert scene.camera.depth.shape == (9, 16) and np.all(scene.camera.depth == 5.0)
    err = _refusal(_write(scene_dir, {**data, "camera": {**data["camera"], "width": 8}}))
    assert err.where == str(path)
    assert err.message == ("camera.depth: must have shape (height, width) = (18, 8), "
                           "got (18, 32)")


@pytest.mark.parametrize("key, value, start", [
    ("beams", "scene.json", "beams: beam file 'scene.json': not a beamsl beam file"),
    ("beams", "junk.npz", "beams: beam file 'junk.npz': not a beamsl beam file"),
    ("textures", {"ramp": "junk.png"}, "textures.ramp: texture 'junk.png': cannot read image"),
    ("textures", {"ramp": {"file": "/proc/self/mem"}},
     "textures.ramp.file: texture '/proc/self/mem': cannot read image"),
])
def test_a_bad_file_the_scene_names_is_refused_with_its_key(scene_dir: Path, key: str,
                                                            value: Any, start: str) -> None:
    # the refusal named only the file (for /proc/self/mem, as /proc/<pid>/mem), not the
    # scene or its key (found by the long fuzz run)
    (scene_dir / "junk.npz").write_bytes(b"hello")
    (scene_dir / "junk.png").write_bytes(b"\x89PNG not really")
    path = _write(scene_dir, {**BASE, key: value})
    err = _refusal(path)
    assert err.where == str(path)
    assert err.message.startswith(start), err.message
    assert f"/proc/{os.getpid()}/" not in err.message
