"""Scenes: everything one render needs, built in Python or loaded from a JSON scene file
(schema in docs/scene-file.md).  Both ways give the same ``Scene`` object."""
from __future__ import annotations

import difflib
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from .beams import Beams, load_beams
from .camera import Camera
from .compiler import Shader, compile
from .diagnostics import BeamslError
from .medium import Medium
from .render import RenderOptions, RenderResult, render


@dataclass
class Scene:
    """A shader, its parameter values, beams, camera, medium, textures and options."""

    shader: Shader
    beams: Beams
    camera: Camera
    medium: Medium = field(default_factory=Medium)
    params: dict[str, Any] = field(default_factory=dict)
    textures: dict[str, Any] = field(default_factory=dict)
    options: RenderOptions = field(default_factory=RenderOptions)
    output: str | None = None
    path: str | None = None

    def render(self, backend: str = "opencl", **overrides: Any) -> RenderResult:
        """Render this scene; ``overrides`` replace RenderOptions fields."""
        opts = self.options
        if overrides:
            opts = RenderOptions(**{**vars(self.options), **overrides})
        return render(self.shader, self.beams, self.camera, self.medium, self.params,
                      self.textures, opts, backend)


SCHEMA: dict[str, Any] = {
    "shader": None, "defines": None, "include": None, "params": None, "camera": {
        "position": None, "look_at": None, "up": None, "fov": None, "width": None,
        "height": None, "matrix": None, "depth": None},
    "medium": {"sigma_s": None, "sigma_a": None, "phase": None, "g": None, "target": {
        "c1": None, "c2": None, "power": None, "albedo": None, "z": None}},
    "beams": None, "textures": None,
    "render": {"kernel": None, "lanes": None, "tile": None, "binning": None,
               "specialise": None, "time": None, "frame": None, "cull_tolerance": None},
    "output": None,
}
GENERATOR_KEYS = {"generator", "position", "direction", "cone_angle", "power", "count",
                  "radius", "bounds", "max_length", "seed"}


def _check_keys(data: Mapping[str, Any], schema: Mapping[str, Any], where: str,
                prefix: str = "") -> None:
    for key, value in data.items():
        path = f"{prefix}{key}"
        if key not in schema:
            close = difflib.get_close_matches(key, list(schema), n=1)
            hint = f" (did you mean '{close[0]}'?)" if close else ""
            raise BeamslError(f"unknown key '{path}'{hint}", where)
        sub = schema[key]
        if isinstance(sub, dict):
            if not isinstance(value, Mapping):
                raise BeamslError(f"'{path}' must be an object", where)
            _check_keys(value, sub, where, path + ".")


def load_scene(path: str | Path, overrides: Mapping[str, Any] | None = None) -> Scene:
    """Read and validate a scene file.  Errors name the file, line/column for JSON
    syntax, and the key at fault."""
    p = Path(path)
    where = str(p)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise BeamslError("scene file not found", where) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise BeamslError(f"cannot read scene file: {exc}", where) from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise BeamslError(f"invalid JSON: {exc.msg}", f"{where}:{exc.lineno}:{exc.colno}") \
            from None
    if not isinstance(data, dict):
        raise BeamslError("a scene file holds one JSON object", where)
    return scene_from_dict(data, p.parent, where, overrides)


def scene_from_dict(data: Mapping[str, Any], base: Path, where: str = "<scene>",
                    overrides: Mapping[str, Any] | None = None) -> Scene:
    """Build a Scene from parsed scene-file data; relative paths resolve against ``base``."""
    _check_keys(data, SCHEMA, where)
    for req in ("shader", "camera", "beams"):
        if req not in data:
            raise BeamslError(f"missing required key '{req}'", where)
    ov = dict(overrides or {})
    shader_ref = ov.get("shader") or data["shader"]
    shader_path = Path(shader_ref) if ov.get("shader") else base / str(shader_ref)
    include = [base / str(i) for i in _list(data.get("include", []), "include", where)]
    defines = {str(k): str(v) for k, v in _dict(data.get("defines", {}), "defines", where).items()}
    defines.update(ov.get("defines", {}))
    shader = compile(shader_path, defines=defines, include=include)
    cam = _dict(data["camera"], "camera", where)
    kw: dict[str, Any] = {k: cam[k] for k in ("position", "look_at", "up", "fov", "width",
                                               "height", "matrix") if k in cam}
    if "size" in ov:
        kw["width"], kw["height"] = ov["size"]
    if "depth" in cam:
        from .image_io import read_depth
        kw["depth"] = read_depth(base / str(cam["depth"]))
    try:
        camera = Camera(**kw)
    except TypeError as exc:
        raise BeamslError(f"camera: {exc}", where) from None
    medium = _medium(_dict(data.get("medium", {}), "medium", where), where)
    medium, power_scale = medium
    beams = _beams(data["beams"], base, where, medium)
    if power_scale is not None:
        beams.power = np.broadcast_to(power_scale, beams.power.shape).copy()
    opts = _dict(data.get("render", {}), "render", where)
    opts.update(ov.get("render", {}))
    try:
        options = RenderOptions(**opts)
    except TypeError as exc:
        raise BeamslError(f"render: {exc}", where) from None
    textures = {}
    for name, entry in _dict(data.get("textures", {}), "textures", where).items():
        if isinstance(entry, Mapping):
            if "file" not in entry:
                raise BeamslError(f"textures.{name}: needs a 'file'", where)
            textures[name] = {"file": str(base / str(entry["file"])),
                              "wrap": entry.get("wrap", "periodic")}
        else:
            textures[name] = str(base / str(entry))
    params = dict(_dict(data.get("params", {}), "params", where))
    params.update(ov.get("params", {}))
    output = data.get("output")
    return Scene(shader, beams, camera, medium, params, textures, options,
                 str(base / output) if output else None, where)


def _dict(v: Any, name: str, where: str) -> dict[str, Any]:
    if not isinstance(v, Mapping):
        raise BeamslError(f"'{name}' must be an object", where)
    return dict(v)


def _list(v: Any, name: str, where: str) -> list[Any]:
    if isinstance(v, str):
        return [v]
    if not isinstance(v, list):
        raise BeamslError(f"'{name}' must be a list", where)
    return v


def _medium(m: dict[str, Any], where: str) -> tuple[Medium, np.ndarray | None]:
    phase = m.get("phase", "isotropic")
    g = m.get("g", 0.0)
    try:
        if "target" in m:
            t = m["target"]
            for k in ("c1", "c2"):
                if k not in t:
                    raise BeamslError(f"medium.target needs '{k}'")
            med, power = Medium.from_target_colors(t["c1"], t["c2"], t.get("power"),
                                                   t.get("albedo"), float(t.get("z", 0.0)),
                                                   phase, g)
            return med, (power if t.get("albedo") is not None else None)
        return Medium(m.get("sigma_s", 0.1), m.get("sigma_a", 0.0), phase, g), None
    except BeamslError as exc:
        raise BeamslError(f"medium: {exc.message}", where) from None


def _beams(spec: Any, base: Path, where: str, medium: Medium) -> Beams:
    if isinstance(spec, list):
        parts = [_beams(s, base, where, medium) for s in spec]
        if not parts:
            raise BeamslError("'beams' is an empty list", where)
        return Beams.concat(parts)
    if isinstance(spec, str):
        return load_beams(base / spec)
    if isinstance(spec, Mapping):
        gen = spec.get("generator")
        if gen != "spot":
            raise BeamslError(f"beams.generator: unknown generator {gen!r} (known: 'spot')",
                              where)
        extra = set(spec) - GENERATOR_KEYS
        if extra:
            raise BeamslError(f"beams: unknown key '{sorted(extra)[0]}' for the spot generator",
                              where)
        from .generate import spot_light_beams
        missing = [k for k in ("position", "direction", "cone_angle", "power", "count",
                               "radius") if k not in spec]
        if missing:
            raise BeamslError(f"beams: the spot generator needs '{missing[0]}'", where)
        bounds = spec.get("bounds")
        return spot_light_beams(spec["position"], spec["direction"],
                                np.radians(float(spec["cone_angle"])), spec["power"],
                                int(spec["count"]), float(spec["radius"]),
                                sigma_t=medium.sigma_t,
                                bounds=(bounds[0], bounds[1]) if bounds else None,
                                max_length=spec.get("max_length"), seed=int(spec.get("seed", 0)),
                                where=f"{where}: beams")
    raise BeamslError("'beams' must be a beam file name, a generator object or a list", where)
