"""Procedural generation (the paper's Section 7): a generator shader, or a Python callable,
run once per emitted particle (and per chain vertex), its outputs turned into beams
(docs/generators.md).

A generator shader runs in the OpenCL generator kernel (compiler/generator_kernel.py) or in
the float64 interpreter, its reference; both see the same particles and the same
counter-based random numbers, so they agree to float32 rounding.  With ``vertices`` > 1
each particle is a chain: the shader runs for its vertices 0..vertices-1 and the chain
becomes one curved beam through the vertices' ``start`` (with their radius and power),
ending before the first vertex that sets ``drop``.
"""
from __future__ import annotations

import functools
import os
from typing import Any, Callable, Mapping, Union

import numpy as np

from ..base.diagnostics import BeamslError
from ..base.inputs import UNCONFINED, FileAccess
from ..base.values import shown
from ..compiler.generator_kernel import ITEM_ROWS, PARTICLE_ROWS, PARTICLE_STRIDE
from ..compiler.shader import Shader, compile
from ..lang.interp import Interpreter
from ..renderer.beams import Beams, CurvedBeams
from ..renderer.bind import RenderOptions, bind, scene_globals, specialisation
from ..renderer.budget import BYTES_PER_BEAM, check_allocation
from ..renderer.medium import Medium
from .emitters import Particles
from .sampling import check_int

BACKENDS = ("opencl", "interp")
F32_MAX = float(np.finfo(np.float32).max)
MAX_ITEMS = 2 ** 31 - 1  # the kernel's item index is an int
SLICE_ITEMS = 1 << 20  # items per launch: Ctrl-C is acted on between launches
OUTPUTS = ("start", "dir", "length", "radius", "power", "drop")
# Python callables may name the beam's direction as Beams does
ALIASES = {"direction": "dir"}
Generator = Union[Shader, str, "os.PathLike[str]", Callable[..., Any]]


def particle_env(particles: Particles, vertices: int, per_vertex: bool = False
                 ) -> dict[str, Any]:
    """The per-item globals of a generator, items in particle-major order; ``per_vertex``:
    ``particles`` has a row per item (each chain vertex its own emitter values)."""
    rep = (functools.partial(np.repeat, repeats=vertices, axis=0) if not per_vertex
           else lambda a: a)
    n = len(particles) // vertices if per_vertex else len(particles)
    return {"particle": np.repeat(np.arange(n, dtype=np.int64), vertices),
            "vertex": np.tile(np.arange(vertices, dtype=np.int64), n),
            "P": rep(particles.P).T, "N": rep(particles.N).T, "s": rep(particles.s),
            "element": rep(np.asarray(particles.element, dtype=np.int64)),
            "width": rep(particles.width), "Cd": rep(particles.Cd).T}


def _scene(medium: Medium, options: RenderOptions, count: int, vertices: int,
           seed: int) -> dict[str, Any]:
    return {**scene_globals(medium, options), "count": count, "vertices": vertices,
            "seed": seed}


def run_generator(shader: Shader, particles: Particles, *, vertices: int = 1, seed: int = 0,
                  params: Mapping[str, Any] | None = None,
                  textures: Mapping[str, Any] | None = None, medium: Medium | None = None,
                  time: float = 0.0, frame: float = 0.0, backend: str = "opencl",
                  device: str | None = None, access: FileAccess = UNCONFINED,
                  base_dir: str | os.PathLike[str] | None = None,
                  per_vertex: bool = False) -> dict[str, np.ndarray]:
    """The generator's outputs for every item (``len(particles) * vertices``, particle-major;
    with ``per_vertex``, ``particles`` has a row per item already: ``curve_chains``):
    ``start``, ``dir`` (N, 3), ``length``, ``radius`` (N,), ``power`` (N, 3), ``drop`` (N,)
    bool, and each attribute the shader declares ((N,) or (N, 3)), in float64."""
    where = shader.program.main_file
    if shader.decl.kind != "generator":
        raise BeamslError(f"'{shader.name}' is a {shader.decl.kind}, not a generator: beams "
                          "come from 'generator NAME(...) { ... }'", where)
    if backend not in BACKENDS:
        raise BeamslError(f"unknown generator backend {shown(backend)} (choose from "
                          f"{', '.join(BACKENDS)})", where)
    vertices = check_int(vertices, "vertices", 1, 65536, where)
    seed = check_int(seed, "seed", -2 ** 31, 2 ** 31 - 1, where)
    if per_vertex and len(particles) % vertices:
        raise BeamslError(f"{len(particles)} emitter rows are not whole chains of {vertices} "
                          "vertices", where)
    n = len(particles) // vertices if per_vertex else len(particles)
    items = n * vertices
    if items > MAX_ITEMS:
        raise BeamslError(f"{n} particles x {vertices} vertices is more than the generator's "
                          f"{MAX_ITEMS} items", where)
    check_allocation(items * (BYTES_PER_BEAM + (400 if backend == "interp" else 0)),
                     f"generator '{shader.name}': {items} items", where)
    options = RenderOptions(time=time, frame=frame)
    medium = medium or Medium()
    binding = bind(shader, medium, params, textures, options, access=access,
                   base_dir=base_dir, render_kind=False)
    scene = _scene(medium, options, n, vertices, seed)
    attrs = [(p.name, p.symbol.type.is_triple) for p in shader.decl.params
             if p.is_attribute and p.symbol is not None]
    if items == 0:
        return {**{k: np.zeros((0, 3) if k in ("start", "dir", "power") else 0)
                   for k in OUTPUTS}, "drop": np.zeros(0, bool),
                **{a: np.zeros((0, 3) if tri else 0) for a, tri in attrs}}
    if backend == "interp":
        interp = Interpreter(shader.program, binding.values,
                             {k: v for k, v in binding.textures.items()})
        raw = interp.run({**scene, **particle_env(particles, vertices, per_vertex)}, items)
        out = {k: (raw[k].T if raw[k].ndim == 2 else raw[k]) for k in OUTPUTS}
        out.update({a: (raw[a].T if tri else raw[a]) for a, tri in attrs})
    else:
        out = _run_opencl(shader, binding, particles, vertices, per_vertex, scene, device)
    out["drop"] = np.asarray(out["drop"]) != 0
    return out


def _run_opencl(shader: Shader, binding: Any, particles: Particles, vertices: int,
                per_vertex: bool, scene: Mapping[str, Any], device: str | None
                ) -> dict[str, np.ndarray]:
    import pyopencl as cl

    from ..renderer.opencl import build_program, get_context, shader_args
    spec = specialisation(shader, binding.values, binding.medium, binding.options)
    gs = shader.generator_kernel(spec)
    ctx = get_context(device)
    prg = build_program(ctx, gs.source)
    kern = cl.Kernel(prg, "bsl_generate")
    queue = cl.CommandQueue(ctx)
    n = len(particles)
    items = n if per_vertex else n * vertices
    rec = np.zeros((n, PARTICLE_STRIDE), dtype=np.float32)
    cols = (particles.P, particles.N, particles.s[:, None], particles.width[:, None],
            particles.Cd)
    rec[:, :len(PARTICLE_ROWS)] = np.concatenate(cols, axis=1)
    rec[:, len(PARTICLE_ROWS)] = np.asarray(particles.element, dtype=np.int32).view(np.float32)
    mf = cl.mem_flags
    part_buf = cl.Buffer(ctx, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=rec)
    result = np.empty((items, gs.item_stride), dtype=np.float32)
    out_buf = cl.Buffer(ctx, mf.WRITE_ONLY, result.nbytes)
    kern.set_args(out_buf, part_buf, np.int32(0), np.int32(items), np.int32(vertices),
                  np.int32(per_vertex), *shader_args(ctx, gs, binding, scene))
    for base in range(0, items, SLICE_ITEMS):
        kern.set_arg(2, np.int32(base))
        cl.enqueue_nd_range_kernel(queue, kern, (min(SLICE_ITEMS, items - base),), None)
        queue.finish()
    cl.enqueue_copy(queue, result, out_buf)
    used = len(ITEM_ROWS) + sum(len(r) for r in gs.attribute_rows.values())
    res = result[:, :used].astype(np.float64)  # the padding is never written
    col = {r: i for i, r in enumerate(ITEM_ROWS)}
    out = {"start": res[:, 0:3], "dir": res[:, 3:6], "length": res[:, col["length"]],
           "radius": res[:, col["radius"]], "power": res[:, 8:11], "drop": res[:, col["drop"]]}
    for name, rows in gs.attribute_rows.items():
        out[name] = res[:, rows] if len(rows) == 3 else res[:, rows[0]]
    return out


def _check_items(out: Mapping[str, np.ndarray], live: np.ndarray, vertices: int,
                 who: str, where: str | None, straight: bool) -> None:
    """Refuse, naming the particle (and vertex), the first live item with a bad output."""
    def fail(i: int, key: str, why: str) -> None:
        at = f"particle {i // vertices}" + (f" vertex {i % vertices}" if vertices > 1 else "")
        value = np.ravel(out[key][i])
        raise BeamslError(f"{who}: {at}: '{key}' {why} "
                          f"({', '.join(f'{x:.9g}' for x in value)})", where)

    if not live.any():
        return
    keys = list(out) if straight else [k for k in out if k not in ("dir", "length")]
    for key in keys:
        arr = np.asarray(out[key], dtype=np.float64)
        flat = arr.reshape(len(arr), -1)
        bad = ~np.isfinite(flat).all(axis=1) & live
        if bad.any():
            fail(int(np.flatnonzero(bad)[0]), key, "is not finite")
        bad = (np.abs(flat) > F32_MAX).any(axis=1) & live
        if bad.any():
            fail(int(np.flatnonzero(bad)[0]), key, "is outside the float32 range of the "
                 "renderer")
    for key, test, why in (("radius", lambda a: a <= 0.0, "must be > 0"),
                           ("power", lambda a: (a < 0.0).any(axis=1), "must be >= 0")):
        bad = test(np.asarray(out[key])) & live
        if bad.any():
            fail(int(np.flatnonzero(bad)[0]), key, why)
    if straight:
        bad = (np.linalg.norm(out["dir"], axis=1) == 0.0) & live
        if bad.any():
            fail(int(np.flatnonzero(bad)[0]), "dir", "is zero")


def beams_from_items(out: Mapping[str, np.ndarray], vertices: int, attributes: list[str],
                     who: str, where: str | None = None, beam_id_base: int = 0) -> Beams:
    """Beams from a generator's per-item outputs: straight beams (``vertices`` == 1) from
    the live particles of positive length, or one curved beam per chain of >= 2 live
    vertices.  A beam's id is its particle's index plus ``beam_id_base``."""
    drop = np.asarray(out["drop"], dtype=bool)
    items = len(drop)
    n = items // vertices
    attrs = {a: np.asarray(out[a], dtype=np.float64) for a in attributes}
    if vertices == 1:
        live = ~drop & (np.asarray(out["length"]) > 0.0)
        _check_items(out, live, 1, who, where, straight=True)
        keep = np.flatnonzero(live)
        return Beams(out["start"][keep], out["dir"][keep], out["length"][keep],
                     out["radius"][keep], out["power"][keep],
                     beam_id=keep + beam_id_base,
                     attributes={a: v[keep] for a, v in attrs.items()})
    # a chain ends before its first dropped vertex
    alive = np.cumprod(~drop.reshape(n, vertices), axis=1).astype(bool)
    start = out["start"].reshape(n, vertices, 3)
    # a vertex on top of the one before adds no segment
    same = np.zeros_like(alive)
    same[:, 1:] = np.all(start[:, 1:] == start[:, :-1], axis=2)
    kept = alive & ~same
    _check_items(out, kept.ravel(), vertices, who, where, straight=False)
    counts = kept.sum(axis=1)
    chains = np.flatnonzero(counts >= 2)
    if len(chains) == 0:
        return Beams()
    mask = kept[chains].ravel()
    idx = (chains[:, None] * vertices + np.arange(vertices)).ravel()[mask]
    offsets = np.concatenate([[0], np.cumsum(counts[chains])])
    first = chains * vertices
    curves = CurvedBeams(out["start"][idx], offsets, out["radius"][idx], out["power"][idx],
                         beam_id=chains + beam_id_base,
                         attributes={a: v[first] for a, v in attrs.items()})
    return Beams(curves=curves)


def _callable_outputs(fn: Callable[..., Any], particles: Particles, vertices: int,
                      per_vertex: bool, seed: int, time: float, frame: float, who: str
                      ) -> dict[str, np.ndarray]:
    """A Python generator's outputs: ``fn(particles, vertex=..., seed=..., time=...,
    frame=...)`` returns a mapping with any of OUTPUTS (``direction`` for ``dir``) and
    extra names, its attributes; what it leaves out takes the generator kind's defaults."""
    defaults = run_generator(_defaults_shader(), particles, vertices=vertices, seed=seed,
                             time=time, frame=frame, backend="interp", per_vertex=per_vertex)
    n = len(defaults["drop"])
    vertex = np.tile(np.arange(vertices), n // vertices)
    got = fn(particles if vertices == 1 or per_vertex else _repeated(particles, vertices),
             vertex=vertex, seed=seed, time=time, frame=frame)
    if not isinstance(got, Mapping):
        raise BeamslError(f"{who} must return a mapping of output names to arrays, got "
                          f"{type(got).__name__}")
    out = dict(defaults)
    for key, value in got.items():
        name = ALIASES.get(key, key)
        if not isinstance(name, str) or not name.isidentifier():
            raise BeamslError(f"{who}: output name {shown(key)} is not a name")
        triple = name in ("start", "dir", "power") or (name not in OUTPUTS and np.ndim(value) == 2)
        try:
            arr = np.array(value, dtype=bool if name == "drop" else np.float64)
        except (TypeError, ValueError):
            raise BeamslError(f"{who}: '{key}' must hold numbers") from None
        want = (n, 3) if triple else (n,)
        if arr.shape in ((), (3,) if triple else ()):
            arr = np.broadcast_to(arr, want).copy()
        if arr.shape != want:
            raise BeamslError(f"{who}: '{key}' must have shape {want}, got {arr.shape}")
        out[name] = arr
    return out


def _repeated(particles: Particles, vertices: int) -> Particles:
    rep = functools.partial(np.repeat, repeats=vertices, axis=0)
    return Particles(rep(particles.P), rep(particles.N), rep(particles.s),
                     rep(particles.element), rep(particles.width), rep(particles.Cd))


@functools.lru_cache(maxsize=1)
def _defaults_shader() -> Shader:
    return compile("generator defaults() { }", filename="<generator defaults>")


def generate(generator: Generator, particles: Particles, *, vertices: int = 1, seed: int = 0,
             params: Mapping[str, Any] | None = None, textures: Mapping[str, Any] | None = None,
             medium: Medium | None = None, time: float = 0.0, frame: float = 0.0,
             backend: str = "opencl", device: str | None = None, beam_id_base: int = 0,
             per_vertex: bool = False, access: FileAccess = UNCONFINED,
             base_dir: str | os.PathLike[str] | None = None) -> Beams:
    """Beams from ``generator`` run on ``particles``: a generator Shader, a ``.bsl`` path,
    or a Python callable (see ``_callable_outputs``); ``vertices`` > 1 makes chains
    (``per_vertex``: see ``run_generator``)."""
    if callable(generator) and not isinstance(generator, Shader):
        who = f"generator {getattr(generator, '__name__', 'callable')!s}"
        vertices = check_int(vertices, "vertices", 1, 65536, who)
        out = _callable_outputs(generator, particles, vertices, per_vertex, seed, time, frame,
                                who)
        attributes = [k for k in out if k not in OUTPUTS]
        return beams_from_items(out, vertices, attributes, who, None, beam_id_base)
    shader = generator if isinstance(generator, Shader) else compile(generator, access=access)
    out = run_generator(shader, particles, vertices=vertices, seed=seed, params=params,
                        textures=textures, medium=medium, time=time, frame=frame,
                        backend=backend, device=device, access=access, base_dir=base_dir,
                        per_vertex=per_vertex)
    attributes = [p.name for p in shader.decl.params if p.is_attribute]
    return beams_from_items(out, vertices, attributes, f"generator '{shader.name}'",
                            shader.program.main_file, beam_id_base)


__all__ = ["generate", "run_generator", "beams_from_items", "particle_env", "BACKENDS"]
