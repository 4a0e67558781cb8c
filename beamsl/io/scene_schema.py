"""The scene file's JSON Schema (Draft 2020-12): every key, type and bound in one place.

``beamsl.io.scene`` validates with it; ``describe`` words a subschema for error messages and
for the key table of docs/scene-file.md (``tests/gen_scene_doc.py`` writes the table,
``tests/test_scene_schema.py`` checks that it is up to date).  ``title`` overrides the
derived wording of what a value must be; ``description`` says what a key means.
"""
from __future__ import annotations

import functools
import json
import math
import numbers
from typing import Any, Iterator

from ..base.images import FORMATS
from ..compiler.opencl_kernel import BLOCKS
from ..lang.shader_kinds import KERNEL_MODELS, PHASE_MODELS
from ..renderer.bind import TILE_SIZES
from ..renderer.camera import MAX_IMAGE_SIDE
from ..renderer.film import FILTERS, MAX_SAMPLES
from ..renderer.texture import WRAP_MODES

F32_MAX = 3.4028234663852886e38
F32_TINY = 1.1754943508222875e-38
MAX_BEAMS = 2 ** 31 - 1      # beam indices and ids are int32 on the device
MAX_SEED = 2 ** 63 - 1
MAX_PATH = 4096
MAX_TEXT = 4096
MAX_LIST = 1024              # entries of 'beams' and 'include'
IDENT = "^[A-Za-z_][A-Za-z0-9_]{0,127}$"


def _number(lo: float = -F32_MAX, hi: float = F32_MAX, *, xlo: bool = False,
            xhi: bool = False, description: str = "", **extra: Any) -> dict[str, Any]:
    s: dict[str, Any] = {"type": "number", "exclusiveMinimum" if xlo else "minimum": lo,
                         "exclusiveMaximum" if xhi else "maximum": hi}
    if description:
        s["description"] = description
    return {**s, **extra}


def _integer(lo: int, hi: int, description: str = "", **extra: Any) -> dict[str, Any]:
    return {"type": "integer", "minimum": lo, "maximum": hi, "description": description,
            **extra}


def _list(item: dict[str, Any], n: int, description: str = "", **extra: Any) -> dict[str, Any]:
    return {"type": "array", "items": item, "minItems": n, "maxItems": n,
            "description": description, **extra}


def _path(description: str, **extra: Any) -> dict[str, Any]:
    return {"type": "string", "format": "path", "description": description, **extra}


def _rgb(item: dict[str, Any], description: str, **extra: Any) -> dict[str, Any]:
    return {"anyOf": [item, _list(item, 3)], "description": description, **extra}


FINITE = _number()
VEC3 = _list(FINITE, 3, title="3 numbers [x, y, z]")
NONNEG = _number(0.0)
POSITIVE = _number(0.0, xlo=True)
COLOR_WORDS = "a number (grey) or a list of 3 numbers [r, g, b]"

SPOT_GENERATOR: dict[str, Any] = {
    "type": "object",
    "required": ["generator", "position", "direction", "cone_angle", "power", "count"],
    "additionalProperties": False,
    "properties": {
        "generator": {"enum": ["spot"]},
        "position": {**VEC3, "description": "the light's position"},
        "direction": {**VEC3, "description": "the cone's axis (need not be unit length)"},
        "cone_angle": _number(0.0, 180.0, xlo=True, xhi=True,
                              description="the cone's half angle in degrees"),
        "power": _list(NONNEG, 3, "RGB power of the light, split evenly over its beams"),
        "count": _integer(1, MAX_BEAMS, "number of beams (memory is checked before they "
                          "are made)"),
        "radius": _number(F32_TINY, description="radius of every beam (default: automatic, "
                          "from the pixel footprint and the beams' density, docs/accuracy.md)"),
        "bounds": _list(VEC3, 2, "the medium box `[[min x, y, z], [max x, y, z]]` where "
                        "beams end; the light must lie inside it",
                        title="2 points [[min x, y, z], [max x, y, z]]"),
        "max_length": _number(0.0, xlo=True, description="beam length (the nearer end wins "
                              "with `bounds`); without either, beams end where the medium's "
                              "transmittance falls to 1e-9"),
        "seed": _integer(0, MAX_SEED, "seed of the randomised direction set", default=0),
    },
}
MATRIX = _list(_list(FINITE, 4), 4, title="a 4x4 list of numbers")
ALBEDO = _rgb(_number(0.0, 1.0), "diffuse albedo, one number or RGB", default=0.5)
GROUP = {"type": "string", "format": "text", "maxLength": MAX_TEXT, "default": "",
         "description": "the light's group (for per-group layers)"}


def _typed(kinds: dict[str, dict[str, Any]], what: str) -> dict[str, Any]:
    """An object whose ``type`` picks one of ``kinds`` (Mitsuba's plugin names)."""
    branches = []
    for name, props in kinds.items():
        required = ["type", *props.pop("required", [])]
        branches.append({"if": {"properties": {"type": {"const": name}}, "required": ["type"]},
                         "then": {"type": "object", "required": required,
                                  "additionalProperties": False,
                                  "properties": {"type": {"const": name}, **props}}})
    return {"type": "object", "required": ["type"], "title": f"{what} object",
            "properties": {"type": {"enum": list(kinds), "description": f"the {what}'s "
                                    "type: " + ", ".join(f"`{k}`" for k in kinds)}},
            "allOf": branches}


SHAPE_FRAME = {
    "to_world": {**MATRIX, "description": "4x4 object-to-world matrix (Mitsuba's "
                 "`to_world`; the shape spans [-1, 1]^2 or the unit disk in z = 0, "
                 "emitting towards +z)"},
    "origin": {**VEC3, "description": "with `target` and `up`, instead of `to_world`: the "
               "centre"},
    "target": {**VEC3, "description": "a point the light faces"},
    "up": {**VEC3, "default": [0, 1, 0], "description": "the up direction"},
}
LIGHT: dict[str, Any] = _typed({
    "point": {"required": ["position"],
              "position": {**VEC3, "description": "the light's position"},
              "intensity": _rgb(NONNEG, "radiant intensity in W/sr", default=1.0),
              "group": GROUP},
    "spot": {"required": ["position", "direction"],
             "position": {**VEC3, "description": "the light's position"},
             "direction": {**VEC3, "description": "the cone's axis"},
             "intensity": _rgb(NONNEG, "on-axis radiant intensity in W/sr", default=1.0),
             "cutoff_angle": _number(0.0, 180.0, xlo=True, default=20.0, description="half "
                                     "angle in degrees where the light ends"),
             "beam_width": _number(0.0, 180.0, description="half angle in degrees of full "
                                   "intensity (default 3/4 of `cutoff_angle`); the falloff "
                                   "is linear in angle between the two"),
             "group": GROUP},
    "directional": {"required": ["direction"],
                    "direction": {**VEC3, "description": "the direction light travels"},
                    "irradiance": _rgb(NONNEG, "irradiance in W/m^2 on a plane facing the "
                                       "light", default=1.0),
                    "group": GROUP},
    "rectangle": {**SHAPE_FRAME,
                  "width": _number(0.0, xlo=True, default=2.0, description="with `origin`: "
                                   "the width"),
                  "height": _number(0.0, xlo=True, default=2.0, description="with "
                                    "`origin`: the height"),
                  "radiance": _rgb(NONNEG, "emitted radiance in W/(m^2 sr)", default=1.0),
                  "group": GROUP},
    "disk": {**SHAPE_FRAME,
             "radius": _number(0.0, xlo=True, default=1.0, description="with `origin`: the "
                               "radius"),
             "radiance": _rgb(NONNEG, "emitted radiance in W/(m^2 sr)", default=1.0),
             "group": GROUP},
}, "light")
OCCLUDER: dict[str, Any] = _typed({
    "mesh": {"required": ["file"],
             "file": _path("a triangle mesh: OBJ, PLY, glTF/GLB or STL (read by trimesh)"),
             "to_world": {**MATRIX, "description": "4x4 object-to-world matrix"},
             "albedo": ALBEDO,
             "texture": _path("an image multiplying the albedo at the mesh's texture "
                              "coordinates (OBJ `vt`; (0, 0) the image's bottom left)")},
    "plane": {"required": ["point", "normal"],
              "point": {**VEC3, "description": "a point on the plane"},
              "normal": {**VEC3, "description": "its normal (two-sided)"},
              "albedo": ALBEDO,
              "texture": _path("an image multiplying the albedo, repeating along the plane "
                               "(docs/surfaces.md)"),
              "texture_scale": _number(0.0, xlo=True, default=1.0, description="the "
                                       "length one repeat of `texture` covers")},
    "box": {"required": ["min", "max"],
            "min": {**VEC3, "description": "the box's low corner"},
            "max": {**VEC3, "description": "the box's high corner"},
            "albedo": ALBEDO},
    "sphere": {"required": ["center", "radius"],
               "center": {**VEC3, "description": "the centre"},
               "radius": _number(0.0, xlo=True, description="the radius"),
               "albedo": ALBEDO},
}, "occluder")
LIGHTS_GENERATOR: dict[str, Any] = {
    "type": "object",
    "required": ["generator", "count"],
    "additionalProperties": False,
    "properties": {
        "generator": {"enum": ["lights"]},
        "count": _integer(1, MAX_BEAMS, "photons emitted by the scene's `lights` (split by "
                          "power); each path piece becomes a beam"),
        "radius": _number(F32_TINY, description="radius of every beam (default: automatic, "
                          "from the pixel footprint and the beams' density, docs/accuracy.md)"),
        "max_depth": _integer(-1, 1 << 20, "longest path, as Mitsuba's: -1 unlimited, 2 "
                              "single scattering only (beams straight from the lights)",
                              default=-1),
        "rr_depth": _integer(1, 1 << 20, "depth where Russian roulette starts", default=5),
        "sampler": {"enum": ["sobol", "random"], "default": "sobol",
                    "description": "emission samples: scrambled Sobol or plain random"},
        "seed": _integer(0, MAX_SEED, "seed of emission and tracing", default=0),
    },
}
PARAMS: dict[str, Any] = {
    "type": "object", "propertyNames": {"pattern": IDENT},
    "additionalProperties": {
        "anyOf": [FINITE, {"type": "boolean"},
                  {"type": "string", "format": "text", "maxLength": MAX_TEXT},
                  {"type": "array", "items": FINITE, "minItems": 1, "maxItems": 3}],
        "title": "a number, true or false, a string, or a list of 1 to 3 numbers",
        "description": "a shader parameter's value (checked against its type)"},
    "description": "shader parameter values"}
SHADER_GENERATOR: dict[str, Any] = {
    "type": "object",
    "required": ["generator", "shader", "emitter"],
    "additionalProperties": False,
    "properties": {
        "generator": {"enum": ["shader"]},
        "shader": _path("the generator shader's `.bsl` file (`generator NAME(...) { }`)"),
        "emitter": {"type": "object", "title": "an emitter object",
                    "description": "where particles start: `{\"type\": \"points\" | "
                    "\"curves\" | \"mesh\", ...}` with inline data or a `file` (OBJ, USD, "
                    "JSON, CSV; docs/generators.md)"},
        "count": _integer(0, MAX_BEAMS, "particles (default: one per point of a points "
                          "emitter; with `along_curves`, one per curve and not given)"),
        "vertices": _integer(1, 65536, "vertices per particle: above 1, each particle is a "
                             "chain that becomes a curved beam", default=1),
        "along_curves": {"type": "boolean", "default": False,
                         "description": "with a curves emitter: one chain per curve, its "
                         "`vertices` spread evenly along it by arc length"},
        "seed": _integer(0, 2 ** 31 - 1, "the generator's `seed` (its `rand`) and "
                         "the emitter's sampling", default=0),
        "sampler": {"enum": ["sobol", "random"], "default": "sobol",
                    "description": "the emitter's samples on curves and meshes"},
        "params": PARAMS,
        "occluded": {"type": "boolean", "default": True,
                     "description": "beams end at the scene's `occluders` (a curved beam at "
                     "the first surface its polyline meets)"},
    },
}
BEAM_SOURCE: dict[str, Any] = {
    "type": ["string", "object"],
    "title": "a beam file name or a generator object",
    "allOf": [{"if": {"type": "string"}, "then": _path("")},
              {"if": {"type": "object"}, "then": {
                  "type": "object", "required": ["generator"],
                  "properties": {"generator": {
                      "enum": ["spot", "lights", "shader"], "description": "which "
                      "generator: `spot`, a hard-edged spot light's beams, uniform in solid "
                      "angle within its cone; `lights`, photons from the scene's `lights` "
                      "traced through the medium and off its `occluders`; `shader`, a "
                      "generator shader run on an emitter's particles"}},
                  "allOf": [{"if": {"properties": {"generator": {"const": "spot"}},
                                    "required": ["generator"]},
                             "then": SPOT_GENERATOR},
                            {"if": {"properties": {"generator": {"const": "lights"}},
                                    "required": ["generator"]},
                             "then": LIGHTS_GENERATOR},
                            {"if": {"properties": {"generator": {"const": "shader"}},
                                    "required": ["generator"]},
                             "then": SHADER_GENERATOR}]}}],
}
TEXTURE: dict[str, Any] = {
    "type": ["string", "object"],
    "title": "an image file name or an object {file, wrap}",
    "description": "a 1D texture the shader looks up by this name",
    "allOf": [{"if": {"type": "string"}, "then": _path("")},
              {"if": {"type": "object"}, "then": {
                  "type": "object", "required": ["file"], "additionalProperties": False,
                  "properties": {
                      "file": _path("the image; its top row is the 1D texture"),
                      "wrap": {"enum": list(WRAP_MODES), "default": "periodic",
                               "description": "lookups outside [0, 1]"}}}}],
}

SCENE_SCHEMA: dict[str, Any] = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "title": "a beamsl scene",
    "type": "object",
    "required": ["shader", "camera", "beams"],
    "additionalProperties": False,
    "properties": {
        "shader": _path("the `.bsl` file"),
        "defines": {
            "type": "object", "propertyNames": {"pattern": IDENT},
            "additionalProperties": {
                "type": ["string", "number"], "format": "text", "maxLength": MAX_TEXT,
                "title": "a string or a number", "description": "preprocessor macro"},
            "description": "preprocessor macros, as `#define NAME VALUE`"},
        "include": {
            "type": ["string", "array"], "title": "a folder or a list of folders",
            "allOf": [{"if": {"type": "string"}, "then": _path("")},
                      {"if": {"type": "array"},
                       "then": {"items": _path(""), "maxItems": MAX_LIST}}],
            "description": "folders searched by `#include`"},
        "params": PARAMS,
        "camera": {
            "type": "object", "additionalProperties": False,
            "description": "the pinhole camera",
            "properties": {
                "position": {**VEC3, "default": [0, 0, 0], "description": "the eye"},
                "look_at": {**VEC3, "default": [0, 0, -1], "description": "a point it looks "
                            "at"},
                "up": {**VEC3, "default": [0, 1, 0], "description": "the up direction"},
                "fov": _number(0.0, 180.0, xlo=True, xhi=True, default=45,
                               description="vertical field of view in degrees"),
                "width": _integer(1, MAX_IMAGE_SIDE, "image width in pixels", default=640),
                "height": _integer(1, MAX_IMAGE_SIDE, "image height in pixels", default=480),
                "matrix": _list(_list(FINITE, 4), 4, "4x4 camera-to-world matrix (OpenGL "
                                "style: columns right, up, back, position); replaces "
                                "position, look_at and up", title="a 4x4 list of numbers"),
                "depth": _path("camera-space Z-depth image (EXR), width x height, at which "
                               "camera rays stop"),
            },
        },
        "medium": {
            "type": "object", "additionalProperties": False,
            "description": "the homogeneous participating medium",
            "dependentSchemas": {
                "target": {"properties": {
                    "sigma_s": {"not": {}, "title": "not allowed with 'target', whose "
                                                   "colours give sigma"},
                    "sigma_a": {"not": {}, "title": "not allowed with 'target', whose "
                                                   "colours give sigma"}}},
                "colors": {"properties": {
                    "sigma_s": {"not": {}, "title": "not allowed with 'colors', whose "
                                                   "colours give sigma"},
                    "sigma_a": {"not": {}, "title": "not allowed with 'colors', whose "
                                                   "colours give sigma"},
                    "target": {"not": {}, "title": "not allowed with 'colors' (both give "
                                                  "sigma from colours)"}}}},
            "properties": {
                "sigma_s": _rgb(NONNEG, "scattering coefficient, one number or RGB",
                                default=0.1),
                "sigma_a": _rgb(NONNEG, "absorption coefficient, one number or RGB",
                                default=0.0),
                "phase": {"enum": list(PHASE_MODELS), "default": "isotropic",
                          "description": "phase function"},
                "g": _number(-1.0, 1.0, xlo=True, xhi=True, default=0.0,
                             description="phase asymmetry (Schlick's k)"),
                "bounds": _list(VEC3, 2, "the box the medium fills, `[[min x, y, z], [max x, "
                                "y, z]]` (default: everywhere): camera rays attenuate only "
                                "inside it, and generated beams end at its walls",
                                title="2 points [[min x, y, z], [max x, y, z]]"),
                "target": {
                    "type": "object", "required": ["c1", "c2"], "additionalProperties": False,
                    "description": "the older form of `colors`: `c1`, `c2` one unit "
                                   "apart, seen from `z`; give `power` or `albedo`",
                    "properties": {
                        "c1": _rgb(POSITIVE, "colour at a beam's start"),
                        "c2": _rgb(POSITIVE, "colour one unit along it (below c1)"),
                        "power": _rgb(POSITIVE, "the beams' power (Eq. 6); give this or "
                                      "`albedo`"),
                        "albedo": _rgb(_number(0.0, 1.0, xlo=True), "albedo (Eq. 7); sets "
                                       "the beams' power"),
                        "z": _number(0.0, default=0.0, description="viewing distance"),
                    },
                },
                "colors": {
                    "type": "object", "required": ["start", "end"],
                    "additionalProperties": False,
                    "description": "the medium that gives a beam the colour `start` at its "
                                   "start and `end` at `distance` along it (the paper's "
                                   "Section 5, docs/art-direction.md); give `power` "
                                   "(Eq. 6) or `albedo` (Eq. 7)",
                    "properties": {
                        "start": _rgb(FINITE, "C1, the beam's colour at its start "
                                      "(required, > 0)", title=COLOR_WORDS),
                        "end": _rgb(FINITE, "C2, its colour at `distance` (required, "
                                    "> 0 and below `start`)", title=COLOR_WORDS),
                        "distance": _number(0.0, xlo=True, default=1.0,
                                            description="the canonical distance d along "
                                            "the beam where it has colour `end`"),
                        "eye_distance": _number(0.0, default=0.0, description="the "
                                                "distance z from the eye at which the beam "
                                                "has these colours, seen side-on"),
                        "power": _rgb(POSITIVE, "the beams' power (Eq. 6): the scene's "
                                      "beams should carry it; give this or `albedo`"),
                        "albedo": _rgb(POSITIVE, "sigma_s / sigma_t, at most 1 (Eq. 7): "
                                       "every beam's power is set to the deduced one"),
                        "nearest": {"type": "boolean", "default": False,
                                    "description": "for colours no physical medium gives, "
                                    "the nearest that one does (`beamslc deduce --nearest` "
                                    "says what changes) instead of an error"},
                    },
                },
            },
        },
        "beams": {
            "type": ["string", "object", "array"],
            "title": "a beam file name, a generator object, or a list of them",
            "description": "a beam file (docs/beam-file.md), a generator, or a list of them",
            "allOf": [{"if": {"type": ["string", "object"]}, "then": BEAM_SOURCE},
                      {"if": {"type": "array"},
                       "then": {"items": BEAM_SOURCE, "minItems": 1, "maxItems": MAX_LIST}}],
        },
        "lights": {"type": "array", "items": LIGHT, "minItems": 1, "maxItems": MAX_LIST,
                   "description": "light sources, with Mitsuba 3's parameters "
                   "(docs/lights.md); the `lights` beam generator emits from them"},
        "occluders": {"type": "array", "items": OCCLUDER, "minItems": 1,
                      "maxItems": MAX_LIST, "description": "surfaces where beams end and "
                      "photons bounce (docs/occluders.md)"},
        "surfaces": {
            "type": "object", "additionalProperties": False,
            "description": "how the `occluders` a camera sees are shaded (docs/surfaces.md)",
            "properties": {
                "samples": _integer(1, 4096, "points a pixel on each area light",
                                    default=16),
                "photons": {
                    "type": "object", "additionalProperties": False,
                    "description": "the surface photons of the `lights` beam generator light "
                                   "the surfaces by photon mapping (docs/surfaces.md)",
                    "properties": {
                        "k": _integer(1, 4096, "photons per density estimate (the nearest)",
                                      default=64),
                        "max_radius": _number(0.0, xlo=True, description="no photon "
                                              "farther than this counts (default: no limit)"),
                        "min_depth": _integer(0, 1 << 20, "photons of fewer events before "
                                              "they arrive are left out; 1: indirect only, "
                                              "the lights' direct light is exact", default=1),
                        "gain": _number(0.0, description="scales the photons' light",
                                        default=1.0)}},
                "beam_light": {
                    "type": "object", "additionalProperties": False,
                    "description": "the beams light the surfaces too (point-based, "
                                   "docs/pbgi.md)",
                    "properties": {
                        "spacing": _number(1e-4, description="distance between the points "
                                           "each beam is sampled at", default=0.05),
                        "theta": _number(0.0, 2.0, default=0.3, description="the cluster "
                                         "tree's opening angle (0: every point exactly)"),
                        "shadows": {"type": "boolean", "default": True,
                                    "description": "shadow rays to the clusters"},
                        "gain": _number(0.0, description="scales the beams' light on "
                                        "surfaces (1: physically based)", default=1.0),
                        "shader": _path("a beamlight shader's `.bsl` file (`beamlight "
                                        "NAME(...) { emit = ...; }`): the light each beam "
                                        "sample sends (default: physically based)"),
                        "params": PARAMS}}}},
        "textures": {
            "type": "object",
            "propertyNames": {"minLength": 1, "maxLength": MAX_TEXT, "format": "text"},
            "additionalProperties": TEXTURE,
            "description": "texture name to image file, or `{file, wrap}`"},
        "render": {
            "type": "object", "additionalProperties": False, "description": "render options",
            "properties": {
                "kernel": {"enum": list(KERNEL_MODELS), "default": "epanechnikov",
                           "description": "beam kernel"},
                "lanes": {"enum": list(BLOCKS), "default": 16,
                          "description": "pixels per work-item (SIMD lanes)"},
                "tile": {"enum": list(TILE_SIZES), "default": 32,
                         "description": "pixels per tile side, a multiple of `lanes`"},
                "binning": {"type": "boolean", "default": True,
                            "description": "screen-space culling: tile lists, wedge test"},
                "specialise": {"type": "boolean", "default": True,
                               "description": "bake parameter values into the kernel"},
                "time": _number(default=0, description="the `time` global (seconds)"),
                "frame": _number(default=0, description="the `frame` global"),
                "cull_tolerance": _number(0.0, default=0, description="skip beams that "
                                          "provably add less than this to any pixel "
                                          "(physically-based shaders only)"),
                "filter": {
                    "type": "object", "additionalProperties": False, "required": ["type"],
                    "description": "the film's reconstruction filter, part of the estimate "
                                   "(docs/accuracy.md); default `gaussian` when a beam "
                                   "generator's `radius` is automatic, else `point`",
                    "properties": {
                        "type": {"enum": list(FILTERS), "description": "`point`: one ray "
                                 "through each pixel centre; `box`, `gaussian`: Mitsuba 3's "
                                 "filters, from sub-pixel samples"},
                        "stddev": _number(0.05, 8.0, default=0.5, description="the "
                                          "Gaussian's standard deviation in pixels (its "
                                          "radius is 4 of them)"),
                        "samples": _integer(1, MAX_SAMPLES, "sub-pixel samples per pixel "
                                            "side (default: 2 for `gaussian`, 4 for `box`)"),
                    },
                },
            },
        },
        "output": {"type": "string", "format": "image-path",
                   "description": "default image path for `beamslc render`"},
    },
}


# -- types and formats: JSON numbers are finite and bools are not numbers -------------------

def _is_number(_: Any, x: Any) -> bool:
    if isinstance(x, bool) or not isinstance(x, numbers.Real):
        return False
    return isinstance(x, numbers.Integral) or math.isfinite(x)


def _is_integer(checker: Any, x: Any) -> bool:
    if isinstance(x, bool) or not _is_number(checker, x):
        return False
    return isinstance(x, numbers.Integral) or float(x).is_integer()


_BAD_CHARS = {*range(0x20), 0x7F, *range(0xD800, 0xE000)}


def _is_text(x: object) -> bool:
    return not isinstance(x, str) or not any(ord(c) in _BAD_CHARS for c in x)


def _is_path(x: object) -> bool:
    return not isinstance(x, str) or (0 < len(x) <= MAX_PATH and _is_text(x))


def _is_image_path(x: object) -> bool:
    if not isinstance(x, str):
        return True
    dot = x.rfind(".")
    return _is_path(x) and dot > 0 and x[dot:].lower() in FORMATS and "/" not in x[dot:]


_FORMAT_CHECKS = {"text": _is_text, "path": _is_path, "image-path": _is_image_path}
FORMAT_WORDS = {
    "text": "text without control characters",
    "path": f"a file name (1 to {MAX_PATH} characters, no control characters)",
    "image-path": "an image file name ending in " + ", ".join(sorted(FORMATS)),
}


@functools.lru_cache(maxsize=1)
def validator() -> Any:
    """A validator of SCENE_SCHEMA with beamsl's number and format rules (jsonschema is
    imported here: a render that reads no scene file does not pay its import)."""
    import jsonschema
    from jsonschema import Draft202012Validator
    types = Draft202012Validator.TYPE_CHECKER.redefine_many(
        {"number": _is_number, "integer": _is_integer})
    formats = jsonschema.FormatChecker(())
    for name, check in _FORMAT_CHECKS.items():
        formats.checks(name)(check)
    scene_validator = jsonschema.validators.extend(Draft202012Validator, type_checker=types)
    return scene_validator(SCENE_SCHEMA, format_checker=formats)


# -- words -------------------------------------------------------------------------------

def _num(x: float) -> str:
    if x == F32_MAX:
        return "3.4e38"
    if x == -F32_MAX:
        return "-3.4e38"
    if x == F32_TINY:
        return "1.2e-38"
    return f"{x:g}" if isinstance(x, float) else str(x)


def _bounds(s: dict[str, Any]) -> str:
    lo = s.get("minimum", s.get("exclusiveMinimum"))
    hi = s.get("maximum", s.get("exclusiveMaximum"))
    if lo == -F32_MAX and hi == F32_MAX:
        return " (|x| <= 3.4e38, the float32 range)"
    if lo is not None and hi is not None:
        if "minimum" in s and "maximum" in s:
            return f" in {_num(lo)}..{_num(hi)}"
        left = "[" if "minimum" in s else "("
        right = "]" if "maximum" in s else ")"
        return f" in {left}{_num(lo)}, {_num(hi)}{right}"
    if lo is not None:
        return f" {'>=' if 'minimum' in s else '>'} {_num(lo)}"
    if hi is not None:
        return f" {'<=' if 'maximum' in s else '<'} {_num(hi)}"
    return ""


_TYPE_WORDS = {"string": "a string", "object": "an object", "array": "a list",
               "boolean": "true or false", "number": "a number", "integer": "an integer",
               "null": "null"}


def describe(s: dict[str, Any], plural: bool = False) -> str:
    """What a value under subschema ``s`` must be, in words: "an integer in 1..65536"."""
    if "title" in s:
        return s["title"]
    if "enum" in s:
        vals = [json.dumps(v).replace('"', "'") for v in s["enum"]]
        return vals[0] if len(vals) == 1 else "one of " + ", ".join(vals)
    if "const" in s:
        return json.dumps(s["const"]).replace('"', "'")
    if "anyOf" in s:
        return " or ".join(describe(b) for b in s["anyOf"])
    if "format" in s and s["format"] in FORMAT_WORDS:
        return FORMAT_WORDS[s["format"]]
    t = s.get("type")
    if t == "array" and "items" in s:
        n, m = s.get("minItems"), s.get("maxItems")
        count = str(n) if n == m and n is not None else f"{n or 0} to {m}" if m else "any"
        return f"a list of {count} " + describe(s["items"], plural=True)
    if t in ("number", "integer"):
        word = {"number": "numbers", "integer": "integers"}[t] if plural else _TYPE_WORDS[t]
        return word + _bounds(s)
    if isinstance(t, list):
        return " or ".join(_TYPE_WORDS[x] for x in t)
    if isinstance(t, str):
        return _TYPE_WORDS[t]
    return "a value"


# -- the key table of docs/scene-file.md -----------------------------------------------------

def _branches(s: dict[str, Any]) -> Iterator[dict[str, Any]]:
    """``s`` and the subschemas its if/then branches apply."""
    yield s
    for part in s.get("allOf", []):
        if "then" in part:
            yield from _branches(part["then"])


def schema_keys(s: dict[str, Any] = SCENE_SCHEMA, prefix: str = "") -> list[tuple[str, dict]]:
    """Every documented key as (dotted path, subschema), in schema order; ``NAME`` stands
    for a user-chosen key (a parameter, macro or texture name)."""
    out: list[tuple[str, dict]] = []
    seen: set[str] = set()
    if s.get("type") == "array" and isinstance(s.get("items"), dict):
        s = s["items"]
        prefix = prefix[:-1] + "[]." if prefix else prefix
    for branch in _branches(s):
        for name, sub in branch.get("properties", {}).items():
            path = prefix + name
            if path in seen or sub.get("not") == {}:
                continue
            seen.add(path)
            out.append((path, sub))
            out += schema_keys(sub, path + ".")
        extra = branch.get("additionalProperties")
        if isinstance(extra, dict):
            out.append((prefix + "NAME", extra))
            out += schema_keys(extra, prefix + "NAME.")
    return out


def key_table() -> str:
    """The Markdown table of every key: path, what it must be, default, meaning."""
    rows = ["| key | value | default | meaning |", "|---|---|---|---|"]
    for path, sub in schema_keys():
        must = describe(sub)
        if path in SCENE_SCHEMA["required"]:
            must += " (required)"
        elif path.startswith("beams.") and path[6:] in SPOT_GENERATOR["required"]:
            must += " (required)"
        default = f"`{json.dumps(sub['default'])}`" if "default" in sub else ""
        meaning = sub.get("description", "")
        rows.append(f"| `{path}` | {must.replace('|', '&#124;')} | {default} | {meaning} |")
    return "\n".join(rows)
