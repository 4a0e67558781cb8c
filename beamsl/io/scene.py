"""Scenes: everything one render needs, built in Python or loaded from a JSON scene file.
Both ways give the same ``Scene`` object.

A scene file is checked against one JSON Schema (``beamsl.io.scene_schema``, tabled in
docs/scene-file.md) before anything is built, and memory is estimated before anything
big is allocated: every refusal is a BeamslError whose ``where`` is the scene file and
whose message begins with the key at fault (``camera.width: must be ...``)."""
from __future__ import annotations

import difflib
import json
import re
import time
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Collection, Iterator, Mapping

import numpy as np

from ..base.diagnostics import BeamslError
from ..base.inputs import MAX_SCENE_BYTES, UNCONFINED, FileAccess, read_limited, shown_path
from ..compiler.shader import Shader, compile
from ..generation.lights import LIGHT_TYPES, Light, emit_photons
from ..generation.occluders import Occluders, clip_beams, stop_camera_rays, with_ray_ends
from ..generation.photons import SurfacePhotons, trace_photon_paths
from ..renderer.beams import Beams, load_beams
from ..renderer.bind import RenderOptions, RenderResult, resolve_params
from ..renderer.budget import BYTES_PER_BEAM, BYTES_PER_PIXEL, check_allocation
from ..renderer.camera import Camera, check_image_size
from ..renderer.deduce import TargetError, deduce
from ..renderer.medium import Medium
from ..renderer.radius import auto_radius
from ..renderer.render import render
from ..renderer.texture import load_surface_texture, load_texture
from ..shading.photon_map import PhotonMap
from ..shading.surfaces import BeamLight, shade_surfaces
from .scene_schema import (LIGHT, LIGHTS_GENERATOR, MAX_LIST, OCCLUDER, SCENE_SCHEMA,
                           SHADER_GENERATOR,
                           SPOT_GENERATOR, describe, validator)

MAX_NESTING = 32       # levels of objects and lists; the schema needs at most 4
MAX_ENTRIES = MAX_LIST  # keys of one object, entries of one list
MAX_VALUES = 20_000    # values in a whole scene (a scene has tens)
_LONG_INT_DIGITS = 40  # longer integer literals are refused without being converted
OVERRIDE_KEYS = ("shader", "defines", "params", "render", "size", "origin")
_PROPS = SCENE_SCHEMA["properties"]
_KEYS: dict[str, Collection[str]] = {
    "camera": _PROPS["camera"]["properties"],
    "medium": _PROPS["medium"]["properties"],
    "medium.target": _PROPS["medium"]["properties"]["target"]["properties"],
    "medium.colors": _PROPS["medium"]["properties"]["colors"]["properties"],
    "render": _PROPS["render"]["properties"],
    "beams": {**SPOT_GENERATOR["properties"], **LIGHTS_GENERATOR["properties"],
              **SHADER_GENERATOR["properties"]},
    "lights": {k for b in LIGHT["allOf"] for k in b["then"]["properties"]},
    "occluders": {k for b in OCCLUDER["allOf"] for k in b["then"]["properties"]},
    "surfaces.photons": _PROPS["surfaces"]["properties"]["photons"]["properties"],
}


# the compositing layers a render can write beside the beauty (docs/layers.md): the beams'
# fog, the lit surfaces (direct from the lights + indirect from the beams), camera-space depth to the nearest surface (inf: none), the
# medium's transmittance along each camera ray (beauty + plate * transmittance composites),
# and "groups": one layer per light group, its beams' fog and its lights' surface light
LAYERS = ("beams", "surfaces", "direct", "indirect", "Z", "transmittance", "groups")
_F32_MAX = float(np.finfo(np.float32).max)


@dataclass
class Scene:
    """A shader, its parameter values, beams, camera, medium, textures and options.
    ``access`` and ``base_dir`` say where texture files may be read and where names the
    shader uses, but ``textures`` does not list, are found."""

    shader: Shader
    beams: Beams
    camera: Camera
    medium: Medium = field(default_factory=Medium)
    params: dict[str, Any] = field(default_factory=dict)
    textures: dict[str, Any] = field(default_factory=dict)
    options: RenderOptions = field(default_factory=RenderOptions)
    output: str | None = None
    path: str | None = None
    access: FileAccess = field(default=UNCONFINED, repr=False)
    base_dir: str | None = None
    # surfaces that end beams and camera rays (the fog behind them is hidden), lit by the
    # lights (docs/surfaces.md)
    occluders: Occluders | None = field(default=None, repr=False)
    lights: list[Light] = field(default_factory=list, repr=False)
    surface_samples: int = 16
    beam_light: BeamLight | None = None  # the beams light the surfaces too
    # the surface photons of the 'lights' generators, and how they light surfaces
    surface_photons: SurfacePhotons | None = None
    photon_map: PhotonMap | None = None

    def render_camera(self) -> Camera:
        """The camera whose rays the render traces: ending at the occluders' surfaces and
        at the camera's depth image, whichever is nearer."""
        return stop_camera_rays(self.camera, self.occluders)

    def render(self, backend: str = "opencl", layers: Collection[str] = (),
               **overrides: Any) -> RenderResult:
        """Render this scene; ``overrides`` replace RenderOptions fields; ``layers`` (of
        LAYERS) are returned in the result's ``layers`` as well as summed in its image."""
        unknown = [x for x in layers if x not in LAYERS]
        if unknown:
            raise BeamslError(f"unknown layer {unknown[0]!r} (layers: {', '.join(LAYERS)})",
                              self.path)
        opts = self.options
        if overrides:
            opts = RenderOptions(**{**vars(self.options), **overrides})
        if backend in BYTES_PER_PIXEL:  # the interpreter needs ~5x the kernel's memory
            check_image_size(self.camera.width, self.camera.height, backend,
                             self.camera.depth is not None, self.path,
                             "camera.width x camera.height")
        camera, surf = self.camera, None
        if self.occluders is not None and len(self.occluders):
            t0 = time.perf_counter()
            surf = shade_surfaces(self.camera, self.occluders, self.lights, self.medium,
                                  samples=self.surface_samples, beams=self.beams,
                                  beam_light=self.beam_light, time=opts.time,
                                  frame=opts.frame, textures=self.textures,
                                  access=self.access, base_dir=self.base_dir,
                                  photons=self.surface_photons, photon_map=self.photon_map)
            t_surf = time.perf_counter() - t0
            camera = with_ray_ends(self.camera, surf.t)  # = render_camera(), traced once
        res = render(self.shader, self.beams, camera, self.medium, self.params,
                     self.textures, opts, backend, access=self.access, base_dir=self.base_dir)
        image, stats = res.image, res.stats
        surfaces = direct = indirect = np.zeros(image.shape)
        if surf is not None:
            surfaces, direct, indirect = surf.radiance, surf.direct, surf.indirect
            image = (image + surfaces).astype(image.dtype)
            stats = {**stats, "surface_pixels": int(surf.hit.sum()), "surfaces_s": t_surf}
        out: dict[str, np.ndarray] = {}
        for name in LAYERS:
            if name not in layers:
                continue
            if name == "beams":
                out[name] = res.image
            elif name in ("surfaces", "direct", "indirect"):
                out[name] = {"surfaces": surfaces, "direct": direct,
                             "indirect": indirect}[name].astype(np.float32)
            elif name == "Z":
                z = np.asarray(camera.depth, dtype=np.float64) if camera.depth is not None \
                    else np.full((camera.height, camera.width), np.inf)
                out[name] = np.where(z >= _F32_MAX, np.inf, z).astype(np.float32)
            elif name == "transmittance":  # along each camera ray to where it ends
                dirs = camera.ray_directions().reshape(-1, 3)
                eye = np.broadcast_to(np.asarray(camera.position, np.float64), dirs.shape)
                t = self.medium.transmittance(eye, dirs, camera.ray_tmax().reshape(-1))
                out[name] = t.reshape(camera.height, camera.width, 3).astype(np.float32)
            else:
                out.update(self._group_layers(camera, opts, backend))
        return RenderResult(image, stats, out)

    def output_channels(self, layers: Collection[str] = ()) -> int:
        """The channels of an EXR of this scene's render with ``layers``: the beauty's
        three, one for Z, three for every other layer (``groups``: per light group)."""
        per = {"Z": 1, "groups": 3 * len(self._group_names())}
        return 3 + sum(per.get(name, 3) for name in set(layers))

    def _group_names(self) -> dict[str, str]:
        """Layer name to light group, for ``groups`` (the unnamed group: ``group_default``)."""
        names: dict[str, str] = {}
        for g in sorted({light.group for light in self.lights} | {""}):
            layer = "group_" + (re.sub(r"\W", "_", g, flags=re.ASCII) if g else "default")
            if layer in names:
                raise BeamslError(f"light groups {names[layer]!r} and {g!r} both make layer "
                                  f"'{layer}': rename one", self.path)
            names[layer] = g
        return names

    def _group_layers(self, camera: Camera, opts: RenderOptions, backend: str
                      ) -> dict[str, np.ndarray]:
        """``group_NAME`` for each light group: the fog of the beams its lights traced and
        the surface light of its lights (``group_default``: the unnamed group, which also
        holds beams no light traced)."""
        names = self._group_names()
        source = self._beam_lights()
        out: dict[str, np.ndarray] = {}
        for layer, g in names.items():
            mine = [i for i, light in enumerate(self.lights) if light.group == g]
            keep = np.isin(source, mine) | ((source < 0) if g == "" else False)
            fog = render(self.shader, self.beams.subset(np.flatnonzero(keep)), camera,
                         self.medium, self.params, self.textures, opts, backend,
                         access=self.access, base_dir=self.base_dir).image.astype(np.float64)
            if self.occluders is not None and len(self.occluders):
                photons = self.surface_photons
                if photons is not None:
                    photons = photons.subset(np.isin(photons.light, mine))
                fog = fog + shade_surfaces(
                    self.camera, self.occluders, [self.lights[i] for i in mine], self.medium,
                    samples=self.surface_samples, photons=photons,
                    photon_map=self.photon_map).radiance
            out[layer] = fog.astype(np.float32)
        return out

    def _beam_lights(self) -> np.ndarray:
        """Each beam's light (index into ``lights``; -1: no light traced it), straight beams
        then curves."""
        b = self.beams
        parts = [b.attributes.get("light", np.full(b.n_straight, -1.0))]
        if b.curves is not None:
            parts.append(b.curves.attributes.get("light", np.full(len(b.curves), -1.0)))
        return np.concatenate(parts).astype(np.int64)


# -- reading and plain data ----------------------------------------------------------------

class _LongInt:
    """An integer literal too long to be a value anywhere in a scene: no JSON Schema type
    matches it, so the schema refuses it with its key (converting it could take seconds)."""

    def __init__(self, digits: str) -> None:
        self.digits = len(digits.lstrip("-"))

    def __repr__(self) -> str:
        return f"a {self.digits}-digit number"


class _Object(dict):
    """A JSON object that remembers a key given twice (json keeps the last silently)."""

    duplicate: str | None = None


def _parse_int(text: str) -> int | _LongInt:
    return _LongInt(text) if len(text) > _LONG_INT_DIGITS else int(text)


def _object(pairs: list[tuple[str, Any]]) -> _Object:
    obj = _Object()
    for k, v in pairs:
        if k in obj and obj.duplicate is None:
            obj.duplicate = k
        obj[k] = v
    return obj


def parse_scene_text(text: str, where: str) -> Any:
    """Parsed JSON; syntax errors name ``where:line:col``.  NaN and Infinity literals and
    over-long integers parse (so the schema can refuse them with their key)."""
    try:
        return json.loads(text, parse_int=_parse_int, object_pairs_hook=_object)
    except json.JSONDecodeError as exc:
        raise BeamslError(f"invalid JSON: {exc.msg}", f"{where}:{exc.lineno}:{exc.colno}") \
            from None
    except RecursionError:
        line, col = _too_deep(text)
        raise BeamslError(f"invalid JSON: nested more than {MAX_NESTING} levels deep",
                          f"{where}:{line}:{col}") from None


_TOKENS = re.compile(r'"(?:[^"\\]|\\.)*"|[\[\]{}]')


def _too_deep(text: str) -> tuple[int, int]:
    """Line and column of the first bracket nested past MAX_NESTING (strings skipped)."""
    depth = 0
    for m in _TOKENS.finditer(text):
        c = m.group()
        if c in "[{":
            depth += 1
            if depth > MAX_NESTING:
                start = m.start()
                line = text.count("\n", 0, start) + 1
                return line, start - (text.rfind("\n", 0, start) + 1) + 1
        elif c in "]}":
            depth -= 1
    return 1, 1


def _key(name: str) -> str:
    """A key for a message: as is when it is a name, else JSON-quoted (and escaped when
    it holds control or format characters, which could forge further output)."""
    if name.isidentifier():
        return name
    text = json.dumps(name, ensure_ascii=not name.isprintable())
    return text if len(text) <= 40 else text[:37] + '..."'


def _join(path: str, name: str | int) -> str:
    if isinstance(name, int):
        return f"{path}[{name}]"
    return f"{path}.{_key(name)}" if path else _key(name)


def _json_data(value: Any, path: str, where: str) -> Any:
    """``value`` as JSON-like data (tuples and arrays as lists, NumPy scalars as Python
    ones), refusing keys given twice, nesting deeper than MAX_NESTING, objects and lists of
    more than MAX_ENTRIES entries and more than MAX_VALUES values in all (which keep the
    schema's checks to about a second)."""
    left = [MAX_VALUES]

    def plain(value: Any, path: str, depth: int) -> Any:
        left[0] -= 1
        if left[0] < 0:
            raise BeamslError(f"{path or 'the scene'}: the scene holds more than "
                              f"{MAX_VALUES} values", where)
        if depth > MAX_NESTING:
            raise BeamslError(f"{path}: nested more than {MAX_NESTING} levels deep", where)
        n = value.size if isinstance(value, np.ndarray) else len(value) \
            if isinstance(value, (Mapping, list, tuple)) else 0
        if n > MAX_ENTRIES:
            raise BeamslError(f"{path or 'the scene'}: {n} entries; the limit is "
                              f"{MAX_ENTRIES}", where)
        if isinstance(value, Mapping):
            dup = getattr(value, "duplicate", None)
            if dup is not None:
                raise BeamslError(f"{_join(path, dup)}: given twice", where)
            out: dict[str, Any] = {}
            for k, v in value.items():
                if not isinstance(k, str):
                    raise BeamslError(f"{path or 'the scene'}: keys must be strings, got "
                                      f"{k!r}", where)
                out[k] = plain(v, _join(path, k), depth + 1)
            return out
        if isinstance(value, np.ndarray):
            value = value.tolist()
        if isinstance(value, (list, tuple)):
            return [plain(v, _join(path, i), depth + 1) for i, v in enumerate(value)]
        if isinstance(value, np.generic):
            value = value.item()
        if isinstance(value, int) and not isinstance(value, bool) and \
                abs(value) >= 10 ** _LONG_INT_DIGITS:
            return _LongInt(str(value))
        return value

    return plain(value, path, 0)


# -- schema errors -------------------------------------------------------------------------

def _shown(value: Any) -> str:
    if isinstance(value, _LongInt):
        return repr(value)
    try:
        text = json.dumps(value, allow_nan=True, default=repr)
    except (TypeError, ValueError, RecursionError):
        text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _path_text(parts: Any) -> str:
    path = ""
    for p in parts:
        path = _join(path, p)
    return path


def _did_you_mean(word: Any, choices: Collection[Any]) -> str:
    if not isinstance(word, str):
        return ""
    close = difflib.get_close_matches(word, [c for c in choices if isinstance(c, str)], n=1)
    return f" (did you mean '{close[0]}'?)" if close else ""


def _schema_message(err: Any) -> tuple[str, str]:
    """(key path, message) for one jsonschema error."""
    path = _path_text(err.absolute_path)
    kind = err.validator
    if "propertyNames" in err.relative_schema_path:
        name = _join(path, str(err.instance))
        return name, (f"{name}: not a valid name (letters, digits and _, not starting with "
                      f"a digit)" if kind == "pattern" else f"{name}: not a valid name")
    if kind == "additionalProperties":
        known = list(err.schema.get("properties", {}))
        extra = next(k for k in err.instance if k not in known)
        full = _join(path, extra)
        return full, f"unknown key '{full}'{_did_you_mean(extra, known)}"
    if kind == "required":
        missing = next(k for k in err.validator_value if k not in err.instance)
        full = _join(path, missing)
        return full, f"{full}: missing (a required key)"
    if kind == "not":
        return path, f"{path}: {err.schema.get('title', 'not allowed here')}"
    hint = _did_you_mean(err.instance, err.validator_value) if kind == "enum" else ""
    return path, f"{path}: must be {describe(err.schema)}, got {_shown(err.instance)}{hint}"


def _from_override(path: str, overridden: Mapping[str, str]) -> str:
    """`` (from --param)``-style words when ``path`` was set by an override."""
    for o, label in overridden.items():
        if path == o or path.startswith((o + ".", o + "[")):
            return f" (from {label})"
    return ""


def validate_scene(data: Any, where: str = "<scene>") -> None:
    """Check scene data (as parsed from JSON, or built in Python) against the schema
    without building anything; a BeamslError names ``where`` and the key at fault."""
    if not isinstance(data, Mapping):
        raise BeamslError("a scene is one JSON object", where)
    _validate(_json_data(data, "", where), where)


def _validate(data: Any, where: str, overridden: Mapping[str, str] = {}) -> None:
    """Check plain scene data against the schema; the most relevant error is raised."""
    from jsonschema.exceptions import best_match
    err = best_match(validator().iter_errors(data))
    if err is not None:
        path, message = _schema_message(err)
        raise BeamslError(message + _from_override(path, overridden), where)


@contextmanager
def _at(section: str, where: str, overridden: Mapping[str, str] = {},
        components: Collection[str] = ("camera",)) -> Iterator[None]:
    """Give a component's BeamslError (Camera, Medium, the generators, RenderOptions)
    the scene file as ``where`` and the key path at the start of its message: a message
    that begins with one of the section's keys in quotes (``'look_at' must ...``) names
    that key, any other names the section.  ``components`` are the ``where``s the
    components give of their own (any other names a file the scene names)."""
    try:
        yield
    except BeamslError as exc:
        if exc.where not in (None, where, *components):  # from a file the scene names
            raise
        msg = exc.message
        keys = _KEYS.get(re.sub(r"\[\d+\]$", "", section), ())
        m = re.match(r"'([A-Za-z_]\w*)((?:\[\d+\])*)':?\s*(.*)", msg, re.S)
        path = section
        if m and m[1] in keys:
            path = f"{section}.{m[1]}{m[2]}"
            msg = m[3]
        raise BeamslError(f"{path}: {msg}{_from_override(path, overridden)}", where) from None


# -- overrides -----------------------------------------------------------------------------

def _apply_overrides(data: dict[str, Any], overrides: Mapping[str, Any] | None,
                     where: str) -> tuple[dict[str, Any], dict[str, str], Any]:
    """``data`` with ``overrides`` merged in, the key paths they set (with the words that
    say where each came from), and the shader given by an override (a path relative to the
    working folder) or None.  ``overrides["origin"]`` names the source of an override, by
    section (``"params": "--param"``) or key (``"render.lanes": "--lanes"``)."""
    ov = dict(overrides or {})
    unknown = sorted(set(ov) - set(OVERRIDE_KEYS))
    if unknown:
        raise BeamslError(f"unknown override '{unknown[0]}' (known: "
                          f"{', '.join(OVERRIDE_KEYS)})", where)
    origin = ov.get("origin") or {}
    if not isinstance(origin, Mapping):
        raise BeamslError("the 'origin' override must map sections to words", where)

    def label(*names: str) -> str:
        return str(next((origin[n] for n in names if n in origin), "the overrides"))

    data = dict(data)
    overridden: dict[str, str] = {}
    for section in ("defines", "params", "render"):
        values = ov.get(section) or {}
        if not isinstance(values, Mapping):
            raise BeamslError(f"the '{section}' override must be a mapping", where)
        if values and isinstance(data.get(section, {}), Mapping):
            data[section] = {**data.get(section, {}), **_json_data(values, section, where)}
            overridden |= {_join(section, k): label(f"{section}.{k}", section)
                           for k in values}
    if ov.get("size") is not None:
        size = _json_data(ov["size"], "size", where)
        if not (isinstance(size, list) and len(size) == 2):
            raise BeamslError(f"the 'size' override must be (width, height), got "
                              f"{_shown(size)}", where)
        if isinstance(data.get("camera"), Mapping):
            data["camera"] = {**data["camera"], "width": size[0], "height": size[1]}
            overridden |= {"camera.width": label("size"), "camera.height": label("size")}
    shader = ov.get("shader") or None
    if shader is not None:
        if not isinstance(shader, (str, Path)):
            raise BeamslError(f"the 'shader' override must be a path, got {_shown(shader)}",
                              where)
        data["shader"] = str(shader)
        overridden["shader"] = label("shader")
    return data, overridden, shader


# -- building ------------------------------------------------------------------------------

def _file(ref: str, key: str, base: Path, access: FileAccess, where: str,
          folder: bool = False) -> Path:
    """The path ``ref`` names (relative to ``base``), allowed by ``access`` and present."""
    p = access.resolve(ref, base, key, where)
    try:
        ok = p.is_dir() if folder else p.exists()
    except (OSError, ValueError):
        ok = False
    if not ok:
        kind = "folder" if folder else "file"
        rel = "" if Path(ref).is_absolute() else f" (relative to {shown_path(base)})"
        raise BeamslError(f"{key}: {kind} {shown_path(ref)} not found{rel}", where)
    return p


def load_scene(path: str | Path, overrides: Mapping[str, Any] | None = None, *,
               access: FileAccess = UNCONFINED) -> Scene:
    """Read and validate a scene file (at most MAX_SCENE_BYTES).  Errors name the file,
    line/column for JSON syntax, and the key at fault.  ``overrides`` (``shader``,
    ``defines``, ``params``, ``render``, ``size``; ``origin`` words their source in
    errors) replace the file's values; ``access`` says which files the scene may name
    (beamsl.base.inputs)."""
    p = Path(path)
    where = str(p)
    access.check(p, "scene file", where)
    raw = read_limited(p, MAX_SCENE_BYTES, "scene file")
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise BeamslError(f"the scene file is not UTF-8 text (byte {exc.start} is not)",
                          where) from None
    data = parse_scene_text(text, where)
    if not isinstance(data, dict):
        raise BeamslError("a scene file holds one JSON object", where)
    return scene_from_dict(data, p.parent, where, overrides, access=access)


def scene_from_dict(data: Mapping[str, Any], base: str | Path, where: str = "<scene>",
                    overrides: Mapping[str, Any] | None = None, *,
                    access: FileAccess = UNCONFINED) -> Scene:
    """Build a Scene from parsed scene-file data; relative paths resolve against ``base``
    and every path the scene names must be allowed by ``access``."""
    base = Path(base)
    if not isinstance(data, Mapping):
        raise BeamslError("a scene is one JSON object", where)
    original = _json_data(data, "", where)
    d, overridden, shader_override = _apply_overrides(original, overrides, where)
    _validate(d, where, overridden)

    if shader_override is not None:
        shader_path = access.check(Path(shader_override), "shader", where)
    else:
        shader_path = _file(d["shader"], "shader", base, access, where)
    inc = d.get("include", [])
    include = [_file(i, _join("include", n) if isinstance(inc, list) else "include", base,
                     access, where, folder=True)
               for n, i in enumerate(inc if isinstance(inc, list) else [inc])]
    defines = {k: str(v) for k, v in d.get("defines", {}).items()}
    shader = compile(shader_path, defines=defines, include=include, access=access)
    kind = shader.result.kind
    if kind.runner != "render":
        raise BeamslError(f"shader: '{shader.name}' ({shown_path(shader_path)}) is a "
                          f"{kind.name}, which {kind.role}; the scene's 'shader' renders "
                          f"beams ('shader NAME(...) {{ ... }}'); a {kind.name} goes in "
                          f"{kind.scene_key}", where)
    params = dict(d.get("params", {}))
    try:
        resolve_params(shader, params)
    except BeamslError as exc:
        msg = exc.message if exc.message.startswith("params.") else f"params: {exc.message}"
        path = msg.split(":", 1)[0]
        raise BeamslError(msg + _from_override(path, overridden), where) from None

    camera = _camera(d["camera"], original.get("camera", {}), base, access, where, overridden)
    medium, power_scale = _medium(d.get("medium", {}), where)
    bounds = d.get("medium", {}).get("bounds")
    render_keys = d.get("render", {})
    world = _World(medium, bounds, _lights(d.get("lights", []), bounds, where),
                   _occluders(d.get("occluders", []), base, access, where),
                   float(render_keys.get("time", 0.0)), render_keys.get("frame"), camera)
    _check_beam_memory(d["beams"], where)
    beams = _beams(d["beams"], "beams", base, access, where, world)
    if power_scale is not None:
        beams.power = np.broadcast_to(power_scale, beams.power.shape).copy()
    with _at("render", where, overridden):
        options = RenderOptions(**_render_options(d.get("render", {}), world.auto_radius))
    textures: dict[str, Any] = {}
    for name, entry in d.get("textures", {}).items():
        key = _join("textures", name)
        ref, file_key = (entry, key) if isinstance(entry, str) else \
            (entry["file"], _join(key, "file"))
        file = str(_file(ref, file_key, base, access, where))
        try:  # read now, so a bad file is refused with its key before any render
            load_texture(file, access=access)
        except BeamslError as exc:
            raise BeamslError(f"{file_key}: texture {shown_path(ref)}: {exc.message}",
                              where) from None
        textures[name] = file if isinstance(entry, str) else \
            {"file": file, "wrap": entry.get("wrap", "periodic")}
    output = d.get("output")
    if output is not None:
        # like -o: relative to the working folder, so rendering a scene from a library or a
        # read-only share does not write beside it; a confined scene (someone else's)
        # does not choose where anything is written
        output = None if access.confined else str(Path.cwd() / output)
    surf = d.get("surfaces", {})
    beam_light = _beam_light(surf["beam_light"], base, access, where, medium) \
        if "beam_light" in surf else None
    photon_map = None
    if "photons" in surf:
        if "beam_light" in surf:
            raise BeamslError("surfaces: 'photons' and 'beam_light' both light the surfaces "
                              "with what the fog scatters (photons that scattered, and the "
                              "beams' point samples): choose one", where)
        if not world.surface_photons:
            raise BeamslError("surfaces.photons: surface photons come from the 'lights' beam "
                              "generator with occluders, and this scene has none", where)
        spec = {k: int(v) if k in ("k", "min_depth") else v
                for k, v in surf["photons"].items()}  # the schema's integers may be 64.0
        with _at("surfaces.photons", where, components=("surfaces.photons",)):
            photon_map = PhotonMap(**spec)
    return Scene(shader, beams, camera, medium, params, textures, options, output, where,
                 access=access, base_dir=str(base), occluders=world.occluders,
                 lights=world.lights, surface_samples=int(surf.get("samples", 16)),
                 beam_light=beam_light, photon_map=photon_map,
                 surface_photons=SurfacePhotons.concatenate(world.surface_photons)
                 if photon_map is not None else None)


def _camera(cam: dict[str, Any], original: Mapping[str, Any], base: Path,
            access: FileAccess, where: str, overridden: Mapping[str, str]) -> Camera:
    kw = {k: cam[k] for k in ("position", "look_at", "up", "fov", "width", "height",
                              "matrix") if k in cam}
    size = (kw.get("width", Camera.width), kw.get("height", Camera.height))
    suffix = _from_override("camera.width", overridden)
    try:
        check_image_size(*size, depth="depth" in cam, where=where,
                         key="camera.width x camera.height")
    except BeamslError as exc:
        raise BeamslError(exc.message + suffix, where) from None
    if "depth" in cam:
        from ..base.images import read_depth
        kw["depth"] = read_depth(_file(cam["depth"], "camera.depth", base, access, where))
        if suffix:  # the depth image matches the file's size: resample it to the override
            kw["width"] = original.get("width", Camera.width)
            kw["height"] = original.get("height", Camera.height)
    with _at("camera", where, overridden):
        camera = Camera(**kw)
        if (camera.width, camera.height) != size:
            camera = camera.with_size(*size)
    return camera


# deduce()'s inputs as `medium.colors` names them (`medium.target`, the older form, is
# named by its section: c1, c2, power, albedo, z at distance 1)
_COLOR_KEYS = {"c1": "start", "c2": "end", "power": "power", "albedo": "albedo",
               "distance": "distance", "eye_distance": "eye_distance"}


def _medium(m: dict[str, Any], where: str) -> tuple[Medium, np.ndarray | None]:
    """The medium and, where Equation 7 deduced it, the power every beam gets."""
    phase = m.get("phase", "isotropic")
    g = m.get("g", 0.0)
    bounds = m.get("bounds")
    if "colors" not in m and "target" not in m:
        with _at("medium", where):
            return Medium(m.get("sigma_s", 0.1), m.get("sigma_a", 0.0), phase, g,
                          bounds), None
    section = "medium.colors" if "colors" in m else "medium.target"
    t = m["colors"] if "colors" in m else m["target"]
    try:
        if "colors" in m:
            found = deduce(t["start"], t["end"], t.get("distance", 1.0), power=t.get("power"),
                           albedo=t.get("albedo"), eye_distance=t.get("eye_distance", 0.0),
                           nearest=bool(t.get("nearest", False)))
        else:
            found = deduce(t["c1"], t["c2"], 1.0, power=t.get("power"),
                           albedo=t.get("albedo"), eye_distance=t.get("z", 0.0))
    except TargetError as exc:
        key = section
        if section == "medium.colors" and exc.target is not None:
            key = _join(section, _COLOR_KEYS[exc.target])
            if exc.channel is not None and isinstance(t.get(_COLOR_KEYS[exc.target]), list):
                key = _join(key, exc.channel)
        raise BeamslError(f"{key}: {exc.message}", where) from None
    with _at("medium", where):
        med = found.medium(phase, g, bounds)
    return med, (found.power if found.equation == 7 else None)


def _check_beam_memory(spec: Any, where: str) -> None:
    """All generators' beams together must fit (each is checked alone as it runs too)."""
    parts = spec if isinstance(spec, list) else [spec]
    total = sum(int(s.get("count", 0)) for s in parts if isinstance(s, dict))
    if len(parts) > 1:
        check_allocation(total * BYTES_PER_BEAM, f"beams: {total} generated beams in all",
                         where)


@dataclass
class _World:
    """What generators read besides their own keys: the medium, its box, the lights and
    the occluders."""

    medium: Medium
    bounds: Any
    lights: list[Light]
    occluders: Occluders | None
    time: float = 0.0
    frame: float | None = None  # as the scene gives it (USD files are read at that frame)
    camera: Camera | None = None  # the automatic beam radius follows its pixel footprint
    auto_radius: bool = False  # set when a generator's radius was automatic
    surface_photons: list[SurfacePhotons] = field(default_factory=list)  # 'lights' makes them


_LIGHT_KEYS = {"point": ("position", "intensity", "group"),
               "spot": ("position", "direction", "intensity", "cutoff_angle", "beam_width",
                        "group"),
               "directional": ("direction", "irradiance", "group")}


def _lights(specs: list[dict[str, Any]], bounds: Any, where: str) -> list[Light]:
    out: list[Light] = []
    for i, spec in enumerate(specs):
        kind = spec["type"]
        with _at(f"lights[{i}]", where):
            if kind in _LIGHT_KEYS:
                kw = {k: spec[k] for k in _LIGHT_KEYS[kind] if k in spec}
                light: Light = LIGHT_TYPES[kind](**kw, where=where)
            else:
                cls = LIGHT_TYPES[kind]
                common = {"radiance": spec.get("radiance", 1.0), "group": spec.get("group", "")}
                if "to_world" in spec:
                    light = cls(spec["to_world"], **common, where=where)
                elif "origin" in spec and "target" in spec:
                    size = ((spec.get("width", 2.0), spec.get("height", 2.0))
                            if kind == "rectangle" else (spec.get("radius", 1.0),))
                    light = cls.look_at(spec["origin"], spec["target"], spec.get("up", (0, 1, 0)),
                                        *size, **common, where=where)
                else:
                    raise BeamslError(f"a {kind} light needs 'to_world', or 'origin' and "
                                      "'target'")
            if kind == "directional" and bounds is None:
                raise BeamslError("a directional light lights the medium's box: give "
                                  "medium.bounds")
        out.append(light)
    return out


def _occluders(specs: list[dict[str, Any]], base: Path, access: FileAccess,
               where: str) -> Occluders | None:
    if not specs:
        return None
    occ = Occluders()
    for i, spec in enumerate(specs):
        key = _join("occluders", i)
        kind, albedo = spec["type"], spec.get("albedo", 0.5)
        texture = None
        if "texture" in spec:
            tkey = _join(key, "texture")
            file = _file(spec["texture"], tkey, base, access, where)
            try:
                texture = load_surface_texture(file, access=access, where=where)
            except BeamslError as exc:
                raise BeamslError(f"{tkey}: texture {shown_path(spec['texture'])}: "
                                  f"{exc.message}", where) from None
        if kind == "mesh":
            file = _file(spec["file"], _join(key, "file"), base, access, where)
            try:
                occ.add_mesh(file, albedo=albedo, to_world=spec.get("to_world"),
                             access=access, where=where, texture=texture)
            except BeamslError as exc:
                raise BeamslError(f"{_join(key, 'file')}: mesh {shown_path(spec['file'])}: "
                                  f"{exc.message}", where) from None
            continue
        with _at(key, where):
            if kind == "plane":
                occ.add_plane(spec["point"], spec["normal"], albedo=albedo, where=where,
                              texture=texture, texture_scale=spec.get("texture_scale", 1.0))
            elif kind == "box":
                occ.add_box(spec["min"], spec["max"], albedo=albedo, where=where)
            else:
                occ.add_sphere(spec["center"], spec["radius"], albedo=albedo, where=where)
    return occ


def _beams(spec: Any, key: str, base: Path, access: FileAccess, where: str,
           world: _World) -> Beams:
    if isinstance(spec, list):
        return Beams.concat([_beams(s, _join(key, i), base, access, where, world)
                             for i, s in enumerate(spec)])
    if isinstance(spec, str):
        file = _file(spec, key, base, access, where)
        try:
            return load_beams(file)
        except BeamslError as exc:
            raise BeamslError(f"{key}: beam file {shown_path(spec)}: {exc.message}",
                              where) from None
    if spec["generator"] == "lights":
        return _traced_beams(spec, key, where, world)
    if spec["generator"] == "shader":
        return _shader_beams(spec, key, base, access, where, world)
    from ..generation.spot import spot_light_beams
    bounds = spec.get("bounds")
    with _at(key, where):
        beams = spot_light_beams(spec["position"], spec["direction"],
                                 np.radians(float(spec["cone_angle"])), spec["power"],
                                 int(spec["count"]), float(spec.get("radius", 1.0)),
                                 sigma_t=world.medium.sigma_t,
                                 bounds=(bounds[0], bounds[1]) if bounds else None,
                                 max_length=spec.get("max_length"),
                                 seed=int(spec.get("seed", 0)), where=where)
    beams = beams if world.occluders is None else clip_beams(beams, world.occluders)
    return _radius(spec, beams, world)


def _radius(spec: dict[str, Any], beams: Beams, world: _World) -> Beams:
    """A light generator's beams with the automatic radius unless ``spec`` gives one."""
    if "radius" in spec or world.camera is None:
        return beams
    world.auto_radius = True
    depth = beams.attributes.get("depth")
    if depth is None or beams.curves is not None or len(np.unique(depth)) < 2:
        return auto_radius(beams, world.camera)
    # each scattering order is an estimate of its own, as dense as its own beams
    radius = np.empty(len(beams.length))
    for d in np.unique(depth):
        at = np.flatnonzero(depth == d)
        radius[at] = auto_radius(beams.subset(at), world.camera).radius
    return Beams(beams.start, beams.direction, beams.length, radius, beams.power,
                 beams.beam_id, beams.attributes)


def _render_options(keys: Mapping[str, Any], auto: bool) -> dict[str, Any]:
    """RenderOptions fields from the scene's ``render`` section: ``filter`` is an object;
    without one the film is Gaussian where a beam radius is automatic (it was fitted for
    that filter), else one ray per pixel centre, as before filters existed."""
    out = {k: v for k, v in keys.items() if k != "filter"}
    film = keys.get("filter", {"type": "gaussian"} if auto else {"type": "point"})
    out["filter"] = film["type"]
    if "stddev" in film:
        out["filter_stddev"] = film["stddev"]
    if "samples" in film:
        out["samples"] = film["samples"]
    return out


def _beam_light(spec: dict[str, Any], base: Path, access: FileAccess, where: str,
                medium: Medium) -> BeamLight:
    from ..shading.pbgi import check_beamlight
    key = "surfaces.beam_light"
    opts = {k: v for k, v in spec.items() if k not in ("shader", "params")}
    if "shader" not in spec:
        if "params" in spec:
            raise BeamslError(f"{key}.params: parameters need a 'shader'", where)
        return BeamLight(**opts)
    shader = compile(_file(spec["shader"], f"{key}.shader", base, access, where),
                     access=access)
    try:
        check_beamlight(shader, where)
    except BeamslError as exc:
        raise BeamslError(f"{key}.shader: {exc.message}", where) from None
    params = dict(spec.get("params", {}))
    try:
        resolve_params(shader, params)
    except BeamslError as exc:
        raise BeamslError(f"{key}.{exc.message}", where) from None
    return BeamLight(**opts, shader=shader, params=params)


def _shader_beams(spec: dict[str, Any], key: str, base: Path, access: FileAccess, where: str,
                  world: _World) -> Beams:
    from ..generation.emitters import CurveEmitter, PointEmitter, emitter_from_spec
    from ..generation.procedural import generate
    shader = compile(_file(spec["shader"], _join(key, "shader"), base, access, where),
                     access=access)
    if shader.decl.kind != "generator":
        kind = shader.result.kind
        raise BeamslError(f"{_join(key, 'shader')}: '{shader.name}' is a {kind.name}, which "
                          f"{kind.role}, not a generator (generator NAME(...) {{ ... }})",
                          where)
    ekey = _join(key, "emitter")
    try:
        emitter = emitter_from_spec(spec["emitter"], base, access, ekey, time_code=world.frame)
    except BeamslError as exc:
        if exc.where is None or not exc.where.startswith(ekey):
            raise  # from a file the emitter names: that file's line or prim
        msg = re.sub(r"^'[A-Za-z_]\w*' ", "", exc.message) if exc.where != ekey \
            else exc.message
        raise BeamslError(f"{exc.where}: {msg}", where) from None
    vertices, seed = int(spec.get("vertices", 1)), int(spec.get("seed", 0))
    along = bool(spec.get("along_curves", False))
    if along:
        if not isinstance(emitter, CurveEmitter):
            raise BeamslError(f"{_join(key, 'along_curves')}: needs a curves emitter", where)
        if "count" in spec:
            raise BeamslError(f"{_join(key, 'count')}: with along_curves there is one chain "
                              f"per curve ({len(emitter)}); leave 'count' out", where)
        if vertices < 2:
            raise BeamslError(f"{_join(key, 'vertices')}: a chain along a curve needs >= 2 "
                              "vertices", where)
        with _at(ekey, where, components=(ekey,)):
            particles = emitter.chain_particles(vertices)
    else:
        if "count" not in spec and not isinstance(emitter, PointEmitter):
            raise BeamslError(f"{key}: a {spec['emitter']['type']} emitter needs 'count'",
                              where)
        count = int(spec.get("count", len(emitter)))
        check_allocation(count * vertices * BYTES_PER_BEAM,
                         f"{_join(key, 'count')}: {count} x {vertices} generator items", where)
        with _at(ekey, where, components=(ekey,)):
            particles = emitter.emit(count, seed=seed, sampler=spec.get("sampler", "sobol"))
    frame = 0.0 if world.frame is None else float(world.frame)
    try:
        beams = generate(shader, particles, vertices=vertices, seed=seed,
                         params=spec.get("params", {}), medium=world.medium, time=world.time,
                         frame=frame, per_vertex=along, access=access, base_dir=base)
    except BeamslError as exc:
        if exc.message.startswith("params."):
            raise BeamslError(f"{key}.{exc.message}", where) from None
        raise
    if world.occluders is not None and spec.get("occluded", True):
        beams = clip_beams(beams, world.occluders)
    return beams


def _traced_beams(spec: dict[str, Any], key: str, where: str, world: _World) -> Beams:
    if not world.lights:
        raise BeamslError(f"{key}.generator: 'lights' emits from the scene's lights, and "
                          "it has none (add a 'lights' list)", where)
    with _at(key, where, components=("emit_photons", "trace_photons")):
        photons = emit_photons(world.lights, int(spec["count"]), seed=int(spec.get("seed", 0)),
                               sampler=spec.get("sampler", "sobol"), bounds=world.bounds)
        paths = trace_photon_paths(photons, world.medium, bounds=world.bounds,
                                   occluders=world.occluders,
                                   max_depth=int(spec.get("max_depth", -1)),
                                   rr_depth=int(spec.get("rr_depth", 5)),
                                   radius=float(spec.get("radius", 1.0)),
                                   seed=int(spec.get("seed", 0)))
    beams = paths.beams
    if len(paths.surface):
        world.surface_photons.append(paths.surface)
    return _radius(spec, beams, world)


__all__ = ["LAYERS", "Scene", "load_scene", "scene_from_dict", "validate_scene"]
