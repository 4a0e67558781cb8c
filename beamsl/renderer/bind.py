"""Binding a compiled shader to a scene: the render options, parameter values (validated
and coerced), textures, what to bake into the kernel (specialisation, scene globals, the
render passes) and per-segment attributes.  Both backends (``opencl``, the OpenCL
kernel; ``interpreted``, the float64 interpreter) render a ``Binding``; ``render.render``
makes one and picks the backend."""
from __future__ import annotations

import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from ..base.diagnostics import BeamslError
from ..base.inputs import UNCONFINED, FileAccess
from ..compiler.opencl_kernel import BLOCKS, LAYOUTS, KernelSource, spans_local_bytes
from ..compiler.optimise import PASSES, RENDER_PASSES, Specialisation
from ..compiler.shader import Shader
from ..lang.fold import FoldError, fold
from ..lang.shader_kinds import KERNEL_MODELS
from ..lang.types import Type
from .film import check_filter
from .medium import Medium
from .texture import Texture, load_texture


_F32_MAX = float(np.finfo(np.float32).max)
LANE_COUNTS = tuple(BLOCKS)  # pixels a work-item shades: 1, 4, 8, 16
# pixels per tile side: a tile is one work-group of tile^2 / lanes items, at most 256^2 / 16
# = 4096 (PoCL's limit; GPUs allow fewer, which the OpenCL backend reports)
TILE_SIZES = (4, 8, 16, 32, 64, 128, 256)


def _is_int(v: Any) -> bool:
    return isinstance(v, (int, np.integer)) and not isinstance(v, (bool, np.bool_))


@dataclass
class RenderOptions:
    """How to render.  ``specialise``/``binning`` off give the unoptimised baseline;
    ``binning`` is all screen-space culling: per-tile beam lists and the kernel's
    per-block wedge test."""

    kernel: str = "epanechnikov"
    lanes: int = 16
    tile: int = 32
    binning: bool = True
    specialise: bool = True
    time: float = 0.0
    frame: float = 0.0
    debug_nan: bool = False
    device: str | None = None
    progress: bool = False
    cull_tolerance: float = 0.0
    # the render kernel's optimiser passes (beamsl.compiler.optimise.RENDER_PASSES names); None:
    # all of them, or PASSES when ``specialise`` is off
    passes: tuple[str, ...] | None = None
    # the film's reconstruction filter (beamsl.renderer.film): "point" (one ray through each
    # pixel centre), "box" or "gaussian" (Mitsuba 3's), with ``samples`` x ``samples``
    # sub-pixel samples per pixel (None: film.DEFAULT_SAMPLES for the filter)
    filter: str = "point"
    filter_stddev: float = 0.5
    samples: int | None = None
    # pairs binning proves unclipped take the kernel's closed-form Equation 3 sample
    # (docs/kernel.md); off: every pair takes the exact clipped-chord sample
    fast_path: bool = False  # docs/kernel.md: its binning test costs what it saves
    # the render kernel's layout (opencl_kernel.LAYOUTS, docs/kernel.md): "auto" takes
    # "spans" on a CPU device and "blocks" elsewhere; the unbinned baseline and
    # ``debug_nan`` always take "blocks"
    layout: str = "auto"
    # something with ``is_set()`` (a threading.Event): once set, the render stops between
    # kernel launches with RenderCancelled, and it launches in short slices to notice soon
    cancel: Any = field(default=None, repr=False, compare=False)

    def __post_init__(self) -> None:
        check_filter(self.filter, self.filter_stddev, self.samples)
        if not isinstance(self.kernel, str) or self.kernel not in KERNEL_MODELS:
            raise BeamslError(f"unknown beam kernel {self.kernel!r} (choose from "
                              f"{', '.join(KERNEL_MODELS)})")
        if not _is_int(self.lanes) or self.lanes not in LANE_COUNTS:
            raise BeamslError(f"'lanes' must be 1, 4, 8 or 16, got {self.lanes!r}")
        if not _is_int(self.tile) or self.tile not in TILE_SIZES:
            raise BeamslError(f"'tile' must be one of {', '.join(map(str, TILE_SIZES))}, "
                              f"got {self.tile!r}")
        self.lanes, self.tile = int(self.lanes), int(self.tile)
        if self.layout not in ("auto",) + LAYOUTS:
            raise BeamslError(f"'layout' must be one of auto, {', '.join(LAYOUTS)}, got "
                              f"{self.layout!r}")
        if self.tile % self.lanes:
            raise BeamslError(f"'tile' must be a multiple of 'lanes' ({self.lanes}), "
                              f"got {self.tile}")
        if self.cancel is not None and not callable(getattr(self.cancel, "is_set", None)):
            raise BeamslError(f"'cancel' must have is_set() (a threading.Event), got "
                              f"{type(self.cancel).__name__}")
        for flag in ("binning", "specialise", "fast_path"):
            if not isinstance(getattr(self, flag), (bool, np.bool_)):
                raise BeamslError(f"'{flag}' must be true or false, got "
                                  f"{getattr(self, flag)!r}")
        c = self.cull_tolerance
        if not (isinstance(c, (int, float, np.integer, np.floating)) and not isinstance(c, bool)
                and 0 <= float(c) <= _F32_MAX):
            raise BeamslError(f"'cull_tolerance' must be a finite number >= 0, got {c!r}")
        if self.passes is not None:
            unknown = sorted(set(self.passes) - set(RENDER_PASSES))
            if unknown:
                raise BeamslError(f"unknown optimiser pass '{unknown[0]}' (choose from "
                                  f"{', '.join(RENDER_PASSES)})")
            self.passes = tuple(self.passes)
        for name in ("time", "frame"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float, np.integer, np.floating))
                    and abs(float(value)) <= _F32_MAX):
                raise BeamslError(f"'{name}' must be a finite number, got {value!r}")

    @property
    def sub_samples(self) -> int:
        """Sub-pixel samples per pixel side that ``filter`` is estimated with."""
        return check_filter(self.filter, self.filter_stddev, self.samples)[2]


@dataclass
class RenderResult:
    """What a backend returns: the (H, W, 3) image of linear radiance (float32 from the
    kernel, float64 from the interpreter) and the render's statistics."""

    image: np.ndarray
    stats: dict[str, Any] = field(default_factory=dict)
    # compositing layers by name (beamsl.io.scene.LAYERS), when asked for
    layers: dict[str, np.ndarray] = field(default_factory=dict)


class BoundTexture:
    """A texture with its wrap mode, as the interpreter looks it up."""

    def __init__(self, texture: Texture, wrap: str | int) -> None:
        self.texture, self.wrap = texture, wrap

    def lookup(self, s: np.ndarray) -> np.ndarray:
        return self.texture.lookup(s, self.wrap)


# scene globals that change every frame of a sequence: kernel arguments, never baked in, so
# a sequence builds its kernels once
PER_FRAME = ("time", "frame")


def scene_globals(medium: Medium, options: RenderOptions) -> dict[str, Any]:
    """Values of the scene-rate globals for this render."""
    return {"sigma_s": medium.sigma_s, "sigma_a": medium.sigma_a, "sigma_t": medium.sigma_t,
            "phase_model": medium.phase_model, "phase_g": medium.g,
            "kernel_model": KERNEL_MODELS[options.kernel], "time": float(options.time),
            "frame": float(options.frame)}


def resolve_params(shader: Shader, given: Mapping[str, Any] | None) -> dict[str, Any]:
    """Every non-attribute parameter's value: given ones validated, the rest from defaults
    (which may use earlier parameters)."""
    given = dict(given or {})
    known = {p.name for p in shader.decl.params if not p.is_attribute}
    for name in given:
        if name not in known:
            import difflib
            close = difflib.get_close_matches(name, sorted(known), n=1)
            hint = f" (did you mean '{close[0]}'?)" if close else ""
            raise BeamslError(f"params.{name}: shader '{shader.name}' has no parameter "
                              f"'{name}'{hint}")
    values: dict[int, Any] = {}
    out: dict[str, Any] = {}
    for p in shader.decl.params:
        if p.is_attribute or p.symbol is None:
            continue
        t = p.symbol.type
        if p.name in given:
            v = coerce_param(given[p.name], t, p.name)
        else:
            try:
                v = fold(p.default, lambda s: values.get(id(s)))
            except FoldError:
                raise BeamslError(f"cannot evaluate the default of '{p.name}'") from None
        values[id(p.symbol)] = v
        out[p.name] = v
    return out


def coerce_param(v: Any, t: Type, name: str) -> Any:
    """A parameter value from Python/JSON/CLI data, checked against the declared type.
    Messages begin with ``params.NAME``."""
    label = f"params.{name}: {t} parameter '{name}'"
    if t == Type.STRING:
        if not isinstance(v, str):
            raise BeamslError(f"{label} is a string, got {_shown(v)}")
        return v
    if isinstance(v, (bool, np.bool_)):
        if t == Type.BOOL:
            return np.bool_(v)
        raise BeamslError(f"{label} needs a number, got {_shown(v)}")
    if isinstance(v, str):
        parts = v.replace(",", " ").split()
        v = parts if len(parts) != 1 else parts[0]
    items = list(v) if isinstance(v, (list, tuple, np.ndarray)) else [v]
    if isinstance(v, np.ndarray) and v.ndim > 1:
        items = [v]  # refused below as not a number
    a = np.array([_param_number(x, label) for x in items], dtype=np.float64)
    if t.is_triple:
        if a.size == 1:
            a = np.repeat(a, 3)
        if a.size != 3:
            raise BeamslError(f"{label} needs 1 or 3 numbers, got {a.size}")
        return a.reshape(3, 1)
    if a.size != 1:
        raise BeamslError(f"{label} needs one number, got {a.size}")
    if t == Type.INT:
        if a[0] != np.floor(a[0]):
            raise BeamslError(f"{label} is an int, got {a[0]}")
        if not -2.0 ** 31 <= a[0] < 2.0 ** 31:
            raise BeamslError(f"{label} is outside the int32 range, got {a[0]:.0f}")
        return np.int64(a[0])
    if t == Type.BOOL:
        return np.bool_(a[0] != 0)
    return np.float64(a[0])


def _param_number(x: Any, label: str) -> float:
    """One component of a parameter value as a float within the float32 range."""
    if isinstance(x, str):
        try:
            f = float(x)
        except ValueError:
            raise BeamslError(f"{label} got {_shown(x)}, not a number") from None
        if math.isinf(f) and "inf" not in x.lower():  # digits past float64's range
            raise BeamslError(f"{label} is outside the float32 range of the renderer "
                              f"({_shown(x)})")
    elif isinstance(x, (int, float, np.integer, np.floating)) and not isinstance(
            x, (bool, np.bool_)):
        try:
            f = float(x)
        except OverflowError:  # an int past float64's range
            raise BeamslError(f"{label} is outside the float32 range of the renderer "
                              f"({_shown(x)})") from None
    else:
        raise BeamslError(f"{label} got {_shown(x)}, not a number")
    if not math.isfinite(f):
        raise BeamslError(f"{label} is not finite ({_shown(x)})")
    if abs(f) > _F32_MAX:
        raise BeamslError(f"{label} is outside the float32 range of the renderer "
                          f"({_shown(x)})")
    return f


def _shown(v: Any) -> str:
    """A value for a message: long numbers by their digit count, long text cut."""
    if isinstance(v, int) and not isinstance(v, bool) and abs(v) >= 10 ** 20:
        return f"a {len(str(abs(v)))}-digit number"
    if isinstance(v, str) and len(v) > 40 and v.lstrip("+-").isdigit():
        return f"a {len(v.lstrip('+-'))}-digit number"
    text = repr(v)
    return text if len(text) <= 60 else text[:57] + "..."


def resolve_textures(shader: Shader, textures: Mapping[str, Any] | None,
                     params: Mapping[str, Any], kernel_names: list[str] | None = None, *,
                     access: FileAccess = UNCONFINED, base_dir: str | os.PathLike[str] | None
                     = None) -> dict[str, BoundTexture]:
    """Texture name -> texture, for every name the shader looks up.  ``textures`` maps
    names to paths, Textures, or dicts ``{"file": path, "wrap": mode}``; a name not in it
    is read as a file path relative to ``base_dir`` (default: the working folder).  Under a
    confined ``access`` every file must lie in its folders, and a name not in ``textures``
    must be a relative path."""
    names = list(shader.result.textures)
    names += [str(params[p]) for p in shader.texture_params if p in params]
    names += [n for n in (kernel_names or []) if n not in names]
    out: dict[str, BoundTexture] = {}
    table = dict(textures or {})
    for name in dict.fromkeys(names):
        entry = table.get(name, name)
        wrap: Any = "periodic"
        if isinstance(entry, Mapping):
            wrap = entry.get("wrap", "periodic")
            entry = entry.get("file")
        if isinstance(entry, BoundTexture):
            out[name] = entry
            continue
        if isinstance(entry, Texture):
            tex = entry
        elif name in table:
            tex = load_texture(str(entry), access=access)
        else:
            path = access.resolve(name, Path(base_dir if base_dir is not None else "."),
                                  "texture", shader.program.main_file)
            try:
                tex = load_texture(path, access=access)
            except BeamslError as exc:
                raise BeamslError(f"texture '{name}' (not listed in the scene's textures, "
                                  f"so read from {path}): {exc.message}",
                                  shader.program.main_file) from None
        out[name] = BoundTexture(tex, wrap)
    return out


def specialisation(shader: Shader, values: Mapping[str, Any], medium: Medium | None,
                   options: RenderOptions) -> Specialisation:
    """What to bake into the kernel.  String parameters name textures and spline bases, so
    they are always baked (even when interactive or with specialisation off); everything
    else only when ``options.specialise`` is on and the parameter is not interactive.
    With no ``medium`` (a kernel for any scene) no scene global is baked, and ``time`` and
    ``frame`` never are."""
    strings = {p.name for p in shader.decl.params
               if p.symbol is not None and p.symbol.type == Type.STRING}
    interactive = {p.name for p in shader.decl.params if p.interactive} - strings
    if not options.specialise:
        return Specialisation(params={k: v for k, v in values.items() if k in strings},
                              scene={}, interactive=interactive)
    scene = {k: v for k, v in scene_globals(medium, options).items() if k not in PER_FRAME} \
        if medium is not None else {}
    return Specialisation(params={k: v for k, v in values.items() if k not in interactive},
                          scene=scene, interactive=interactive)


def render_passes(options: RenderOptions) -> tuple[str, ...]:
    """Optimiser passes of the render kernel: ``options.passes`` if given, else with
    ``fuse`` and ``hoist`` unless specialisation is off."""
    if options.passes is not None:
        return options.passes
    return RENDER_PASSES if options.specialise else PASSES


def segment_attributes(shader: Shader, seg: Any) -> dict[str, np.ndarray]:
    """Every attribute the shader declares, per segment: from the beam data, else the
    declared default."""
    out: dict[str, np.ndarray] = {}
    n = len(seg.radius)
    for p in shader.decl.params:
        if not p.is_attribute:
            continue
        if p.name in seg.attributes:
            out[p.name] = np.asarray(seg.attributes[p.name], dtype=np.float64)
        else:
            v = np.asarray(fold(p.default), dtype=np.float64).reshape(-1)
            out[p.name] = np.broadcast_to(v, (n, v.size)) if v.size > 1 else np.full(n, v[0])
    return out


def check_renders(shader: Shader) -> None:
    """Refuse a shader whose kind does not render beams (a generator makes them)."""
    kind = shader.result.kind
    if kind.runner != "render":
        raise BeamslError(f"'{shader.name}' is a {kind.name}, which {kind.role}: rendering "
                          f"needs a render shader ('shader NAME(...) {{ ... }}'); a "
                          f"{kind.name} goes in a scene's {kind.scene_key}",
                          f"{shader.decl.span.file}:{shader.decl.span.line}:"
                          f"{shader.decl.span.col}")


# (is a CPU, local memory bytes a work-group) of the device a kernel is generated for when
# none is named (opencl.device_traits): PoCL's CPU device
POCL_CPU = (True, 512 << 10)


def kernel_layout(options: RenderOptions, device: tuple[bool, int] = POCL_CPU) -> str:
    """The layout ``options`` render with on ``device`` (whether it is a CPU, its local
    memory a work-group): "auto" takes "spans" on a CPU where its tile fits."""
    cpu, local_bytes = device
    if not options.binning or options.debug_nan:
        return "blocks"
    need = spans_local_bytes(options.tile, options.lanes)
    if options.layout == "auto":
        return "spans" if cpu and need <= local_bytes else "blocks"
    if options.layout == "spans" and need > local_bytes:
        raise BeamslError(f"a {options.tile}x{options.tile} tile in the 'spans' layout needs "
                          f"{need >> 10} KiB of local memory; the device has "
                          f"{local_bytes >> 10} KiB: use a smaller tile", "render")
    return options.layout


def kernel_source(shader: Shader, values: Mapping[str, Any], medium: Medium,
                  options: RenderOptions, device: tuple[bool, int] = POCL_CPU
                  ) -> KernelSource:
    """The render kernel for these parameter values (``resolve_params``), medium and
    options: the one the OpenCL backend builds on ``device`` (``kernel_layout``)."""
    check_renders(shader)
    return shader.kernel(specialisation(shader, values, medium, options), lanes=options.lanes,
                         tile=options.tile, passes=render_passes(options),
                         all_pairs=not options.binning, debug_nan=options.debug_nan,
                         kernel_model=KERNEL_MODELS[options.kernel],
                         layout=kernel_layout(options, device))


def opencl_source(shader: Shader, params: Mapping[str, Any] | None = None,
                  medium: Medium | None = None, options: RenderOptions | None = None) -> str:
    """The OpenCL C kernel for these parameter values and medium (specialised unless
    ``options.specialise`` is off)."""
    return kernel_source(shader, resolve_params(shader, params), medium or Medium(),
                         options or RenderOptions()).source


@dataclass(frozen=True, eq=False)
class Binding:
    """A shader bound to a scene: all that a backend reads besides the beams and camera."""

    shader: Shader
    values: dict[str, Any]  # every non-attribute parameter (resolve_params)
    textures: dict[str, BoundTexture]
    medium: Medium
    options: RenderOptions

    @property
    def scene(self) -> dict[str, Any]:
        return scene_globals(self.medium, self.options)

    def kernel(self, device: tuple[bool, int] = POCL_CPU) -> KernelSource:
        """The render kernel for ``device`` (``opencl.device_traits``)."""
        return kernel_source(self.shader, self.values, self.medium, self.options, device)

    def attributes(self, seg: Any) -> dict[str, np.ndarray]:
        return segment_attributes(self.shader, seg)


def bind(shader: Shader, medium: Medium | None = None, params: Mapping[str, Any] | None = None,
         textures: Mapping[str, Any] | None = None, options: RenderOptions | None = None, *,
         access: FileAccess = UNCONFINED,
         base_dir: str | os.PathLike[str] | None = None, render_kind: bool = True
         ) -> Binding:
    """Bind ``shader`` to a scene: parameters validated and completed from their defaults,
    textures loaded (``access``/``base_dir``: see resolve_textures); unless
    ``render_kind`` is off (a generator's binding), a shader that does not render is
    refused."""
    options = options or RenderOptions()
    if render_kind:
        check_renders(shader)
    values = resolve_params(shader, params)
    tex = resolve_textures(shader, textures, values, access=access, base_dir=base_dir)
    return Binding(shader, values, tex, medium or Medium(), options)
