"""Run checked shaders on chosen samples, through the reference interpreter and through
generated OpenCL, so the two can be compared value by value.

The OpenCL side compiles the shader body with ``beamsl.compiler.codegen.CodeGen`` (the same
generator the renderer uses) and wraps it in a small evaluation kernel that reads every
global from buffers instead of intersecting beams: each work-item shades ``BSL_LANES``
consecutive samples, and samples come in groups of ``GROUP`` that share one beam, so
per-beam values are uniform (scalar) in the kernel exactly as in the render kernel.
"""
from __future__ import annotations

import copy
import re
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Any, Mapping, Sequence

import numpy as np
import pyopencl as cl

from cl_util import cl_context, cl_queue
import beamsl
from beamsl.compiler.analysis import value_rates
from beamsl.compiler.codegen import CodeGen, read_runtime
from beamsl.compiler.opencl_kernel import RENDER_GLOBALS
from beamsl.compiler.optimise import PASSES, Specialisation
from beamsl.compiler.shader import Shader
from beamsl.lang import ast as A
from beamsl.lang.interp import Interpreter
from beamsl.lang.shader_kinds import SHADER_KINDS
from beamsl.lang.types import Type
from beamsl.renderer.bind import BoundTexture, RenderOptions, resolve_params, scene_globals
from beamsl.renderer.medium import Medium
from beamsl.renderer.texture import TextureSet

GROUP = 16  # samples per beam
OUTPUTS = ("ft", "fb", "fe", "ff", "radiance")
SAMPLE_ROWS = ("u", "v", "z", "theta", "cos_theta", "sin_theta", "inv_sin_theta", "chord",
               "medium_entry", "P.x", "P.y", "P.z", "I.x", "I.y", "I.z")
BEAM_ROWS = ("beam_start.x", "beam_start.y", "beam_start.z", "beam_dir.x", "beam_dir.y",
             "beam_dir.z", "radius", "length", "power.r", "power.g", "power.b")


def _c_names() -> dict[str, str]:
    """The C variable the generator reads for each row (asked of CodeGen, so the harness
    follows the render kernel's naming)."""
    gen = CodeGen(A.Block([]), A.ShaderDecl("shader", "t", [], A.Block([])),
                  SHADER_KINDS["shader"], {}, RENDER_GLOBALS)
    out: dict[str, str] = {}
    for key in SAMPLE_ROWS + BEAM_ROWS:
        name, _, comp = key.partition(".")
        g = next(g for g in gen.kind.globals if g.name == name)
        v = gen.global_value(name, g.type)
        c = v.comps["xyz".index(comp) if comp in "xyz" and comp else "rgb".index(comp)
                    if comp else 0]
        out[key] = re.match(r"\(?([A-Za-z_][A-Za-z0-9_.]*)", c).group(1)
    return out


_C_NAMES = _c_names()


def f32(x: Any) -> np.ndarray:
    """``x`` rounded to float32 and held as float64, so both backends see the same input."""
    return np.asarray(x, dtype=np.float32).astype(np.float64)


@dataclass
class Samples:
    """Inputs for ``n`` samples (a multiple of GROUP): per-sample rows, per-beam rows,
    beam ids and attributes (per beam, (nbeams,) or (nbeams, 3))."""

    sample: dict[str, np.ndarray]
    beam: dict[str, np.ndarray]
    beam_id: np.ndarray
    attributes: dict[str, np.ndarray] = field(default_factory=dict)

    @property
    def n(self) -> int:
        return int(self.sample["u"].shape[0])

    @property
    def nbeams(self) -> int:
        return int(self.beam_id.shape[0])

    def env(self) -> dict[str, Any]:
        """Per-sample values of every sample and beam global, as the interpreter takes them."""
        rep = lambda a: np.repeat(a, GROUP, axis=-1)  # noqa: E731
        s, b = self.sample, self.beam
        env: dict[str, Any] = {k: s[k] for k in SAMPLE_ROWS if "." not in k}
        env["P"] = np.stack([s["P.x"], s["P.y"], s["P.z"]])
        env["I"] = np.stack([s["I.x"], s["I.y"], s["I.z"]])
        env["beam_start"] = rep(np.stack([b[f"beam_start.{c}"] for c in "xyz"]))
        env["beam_dir"] = rep(np.stack([b[f"beam_dir.{c}"] for c in "xyz"]))
        env["power"] = rep(np.stack([b[f"power.{c}"] for c in "rgb"]))
        env["radius"] = rep(b["radius"])
        env["length"] = rep(b["length"])
        env["beamID"] = rep(self.beam_id.astype(np.int64))
        for name, a in self.attributes.items():
            env[name] = rep(a.T if a.ndim == 2 else a)
        return env


def make_samples(nbeams: int = 4, seed: int = 0,
                 attributes: Mapping[str, Any] | None = None) -> Samples:
    """``nbeams * GROUP`` samples with plausible, float32-exact values of every global."""
    rng = np.random.default_rng(seed)
    n = nbeams * GROUP
    theta = rng.uniform(0.05, np.pi - 0.05, n)
    d = rng.normal(size=(3, n))
    d /= np.linalg.norm(d, axis=0)
    bd = rng.normal(size=(3, nbeams))
    bd /= np.linalg.norm(bd, axis=0)
    sample = {"u": rng.uniform(0.0, 1.0, n), "v": rng.uniform(0.0, 3.0, n),
              "z": rng.uniform(1.0, 6.0, n), "theta": theta, "cos_theta": np.cos(theta),
              "sin_theta": np.sin(theta), "inv_sin_theta": 1.0 / np.sin(theta),
              "chord": np.where(rng.uniform(size=n) < 0.5, 0.0, rng.uniform(0.0, 2.0, n)),
              "P.x": rng.uniform(-2, 2, n), "P.y": rng.uniform(-2, 2, n),
              "P.z": rng.uniform(-2, 2, n), "I.x": d[0], "I.y": d[1], "I.z": d[2]}
    beam = {"beam_start.x": rng.uniform(-1, 1, nbeams), "beam_start.y": rng.uniform(-1, 1, nbeams),
            "beam_start.z": rng.uniform(-1, 1, nbeams), "beam_dir.x": bd[0],
            "beam_dir.y": bd[1], "beam_dir.z": bd[2], "radius": rng.uniform(0.5, 1.5, nbeams),
            "length": rng.uniform(1.0, 4.0, nbeams), "power.r": rng.uniform(0.5, 2, nbeams),
            "power.g": rng.uniform(0.5, 2, nbeams), "power.b": rng.uniform(0.5, 2, nbeams)}
    # drawn last, so the other values are those of before it existed; below z (>= 1)
    sample["medium_entry"] = np.where(rng.uniform(size=n) < 0.5, 0.0, rng.uniform(0.0, 0.9, n))
    attrs = {k: f32(np.asarray(v, dtype=np.float64)) for k, v in (attributes or {}).items()}
    return Samples({k: f32(v) for k, v in sample.items()}, {k: f32(v) for k, v in beam.items()},
                   np.arange(nbeams, dtype=np.int32), attrs)


DEFAULT_MEDIUM = Medium(sigma_s=[0.2, 0.3, 0.4], sigma_a=[0.05, 0.05, 0.1], phase="hg", g=0.3)


def scene_values(medium: Medium = DEFAULT_MEDIUM, options: RenderOptions | None = None
                 ) -> dict[str, Any]:
    """The scene-rate globals (float32-exact) for ``medium`` and render ``options``."""
    sc = scene_globals(medium, options or RenderOptions())
    return {k: (f32(v) if isinstance(v, (float, np.ndarray)) else v) for k, v in sc.items()}


@lru_cache(maxsize=512)
def compile_cached(src: str) -> Shader:
    """``beamsl.compile`` of source text, memoised (tests share shaders)."""
    return beamsl.compile(src)


def with_body(shader: Shader, body: A.Block) -> A.Program:
    """A copy of the shader's program whose shader body is ``body`` (e.g. an optimised one)."""
    sh = copy.copy(shader.decl)
    sh.body = body
    prog = copy.copy(shader.program)
    prog.items = [sh if it is shader.decl else it for it in shader.program.items]
    return prog


def run_interp(shader: Shader, samples: Samples, params: Mapping[str, Any] | None = None,
               scene: Mapping[str, Any] | None = None,
               textures: Mapping[str, BoundTexture] | None = None,
               body: A.Block | None = None) -> dict[str, np.ndarray]:
    """Every output as (3, n) float64, from the reference interpreter (of ``body`` if given)."""
    program = shader.program if body is None else with_body(shader, body)
    values = resolve_params(shader, params)
    interp = Interpreter(program, values, textures)
    env = samples.env()
    env.update(scene if scene is not None else scene_values())
    return interp.run(env, samples.n)


def specialisation_for(shader: Shader, params: Mapping[str, Any] | None,
                       scene: Mapping[str, Any] | None) -> Specialisation:
    """What the renderer bakes in when specialisation is on."""
    values = resolve_params(shader, params)
    interactive = {p.name for p in shader.decl.params if p.interactive}
    return Specialisation(params={k: v for k, v in values.items() if k not in interactive},
                          scene=dict(scene if scene is not None else scene_values()),
                          interactive=interactive)


@lru_cache(maxsize=256)
def _program(source: str) -> cl.Program:
    return cl.Program(cl_context(), source).build()


@dataclass
class EvalKernel:
    """An evaluation kernel's source and the generator that wrote it (its interface)."""

    source: str
    gen: CodeGen
    lanes: int


def eval_kernel(shader: Shader, spec: Specialisation | None, lanes: int,
                passes: Sequence[str] = PASSES) -> EvalKernel:
    """The OpenCL source of ``shader``'s evaluation kernel under ``spec`` (not yet built)."""
    passes = tuple(passes) + (() if "inline" in passes else ("inline",))
    body = shader.optimised_body(spec, passes)
    gen = CodeGen(body, shader.decl, shader.result.kind, value_rates(body), RENDER_GLOBALS)
    gen.indent = 1
    gen.block(body)
    iface = gen.iface
    attr_types = {p.name: p.symbol.type for p in shader.decl.params if p.is_attribute}
    loads = [f"const float {_C_NAMES[k]} = beams[{i} * nbeams + bi];"
             for i, k in enumerate(BEAM_ROWS)]
    row = len(BEAM_ROWS)
    for name in iface.attributes:
        comps = [f"a_{name}_{c}" for c in "xyz"] if attr_types[name].is_triple else [f"a_{name}"]
        for c in comps:
            loads.append(f"const float {c} = beams[{row} * nbeams + bi];")
            row += 1
    sample_loads = []
    for i, k in enumerate(SAMPLE_ROWS):
        cname = _C_NAMES[k]
        decl = "" if cname.startswith("s.") else "const vfloat "
        sample_loads.append(f"{decl}{cname} = BSL_VLOAD(smp + {i} * n + i0);")
    outs = [f"o_{o}_{c}" for o in OUTPUTS for c in "rgb"]
    tex = ""
    if iface.textures:
        tex = (", __global const float* restrict texels, __constant int* tex_off,"
               " __constant int* tex_width, __constant int* tex_wrap")
    scalars = "".join(f", const {ct} {nm}" for ct, nm, _ in iface.scalar_args)
    runtime = "\n".join(read_runtime(f) for f in ["math.cl", *sorted(gen.runtime)])
    nl = "\n    "
    src = f"""#define BSL_LANES {lanes}
{read_runtime("prelude.cl")}
{runtime}
typedef struct {{ vfloat z, theta, cos_theta, sin_theta, inv_sin_theta, chord, px, py, pz; }} EvalSample;
__kernel void bsl_eval(__global float* restrict out, __global const float* restrict smp,
    __global const float* restrict beams, __global const int* restrict beam_ids,
    const int n, const int nbeams{tex}{scalars})
{{
    const int i0 = get_global_id(0) * BSL_LANES;
    const int bi = i0 / {GROUP};
    const float cam_x = 0.0f, cam_y = 0.0f, cam_z = 0.0f;
    EvalSample s;
    {nl.join(sample_loads)}
    {nl.join(loads)}
    const int b_id = beam_ids[bi];
    {nl.join(f"vfloat {o} = VF(0.0f);" for o in outs)}
    {{
{chr(10).join(gen.lines)}
    }}
    {nl.join(f"BSL_VSTORE({o}, out + {i} * n + i0);" for i, o in enumerate(outs))}
}}
"""
    return EvalKernel(src, gen, lanes)


def _scalar_arg(key: str, values: Mapping[str, Any], scene: Mapping[str, Any], ct: str) -> Any:
    kind, _, name = key.partition(":")
    idx = 0
    if name.endswith("]"):
        name, _, i = name[:-1].partition("[")
        idx = int(i)
    v = np.asarray((values if kind == "param" else scene)[name], dtype=np.float64).reshape(-1)
    return np.int32(v[idx]) if ct == "int" else np.float32(v[idx])


def run_cl(shader: Shader, samples: Samples, params: Mapping[str, Any] | None = None,
           scene: Mapping[str, Any] | None = None, lanes: int = 16, specialise: bool = True,
           textures: Mapping[str, BoundTexture] | None = None,
           passes: Sequence[str] = PASSES) -> dict[str, np.ndarray]:
    """Every output as (3, n) float64, from the generated OpenCL."""
    scene = dict(scene if scene is not None else scene_values())
    spec = specialisation_for(shader, params, scene) if specialise else None
    ek = eval_kernel(shader, spec, lanes, passes)
    ctx, queue = cl_context(), cl_queue()
    prg = _program(ek.source)
    mf = cl.mem_flags

    def buf(a: np.ndarray) -> cl.Buffer:
        a = np.ascontiguousarray(a)
        return cl.Buffer(ctx, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=a if a.size else
                         np.zeros(1, a.dtype))

    n = samples.n
    smp = np.stack([samples.sample[k] for k in SAMPLE_ROWS]).astype(np.float32)
    rows = [samples.beam[k] for k in BEAM_ROWS]
    attr_types = {p.name: p.symbol.type for p in shader.decl.params if p.is_attribute}
    for name in ek.gen.iface.attributes:
        a = samples.attributes[name]
        rows += list(a.T) if attr_types[name].is_triple else [a]
    beam = np.stack(rows).astype(np.float32)
    out_buf = cl.Buffer(ctx, mf.WRITE_ONLY, 15 * n * 4)
    args: list[Any] = [out_buf, buf(smp), buf(beam), buf(samples.beam_id.astype(np.int32)),
                       np.int32(n), np.int32(samples.nbeams)]
    if ek.gen.iface.textures:
        tset = TextureSet()
        for name in ek.gen.iface.textures:
            bt = (textures or {})[name]
            tset.add(bt.texture, bt.wrap)
        table = tset.table
        args += [buf(tset.texels.astype(np.float32)), buf(table[:, 0].copy()),
                 buf(table[:, 1].copy()), buf(table[:, 2].copy())]
    values = resolve_params(shader, params)
    args += [_scalar_arg(key, values, scene, ct) for ct, _, key in ek.gen.iface.scalar_args]
    kern = cl.Kernel(prg, "bsl_eval")
    kern(queue, (n // lanes,), None, *args)
    out = np.empty(15 * n, dtype=np.float32)
    cl.enqueue_copy(queue, out, out_buf)
    queue.finish()
    res = {o: out[i * 3 * n:(i + 1) * 3 * n].reshape(3, n).astype(np.float64)
           for i, o in enumerate(OUTPUTS)}
    if "radiance" in shader.decl.outputs_written:
        res["contribution"] = res["radiance"]
    else:
        res["contribution"] = res["ft"] * res["fb"] * res["fe"] * res["ff"]
    return res


def rel_err(got: np.ndarray, want: np.ndarray) -> float:
    """max |got - want| / max(|want|, 1), NaN-aware (a NaN on one side only is infinite)."""
    got, want = np.asarray(got, np.float64), np.asarray(want, np.float64)
    both_nan = np.isnan(got) & np.isnan(want)
    same_inf = np.isinf(got) & (got == want)
    with np.errstate(invalid="ignore"):
        e = np.abs(got - want) / np.maximum(np.abs(want), 1.0)
    e = np.where(both_nan | same_inf, 0.0, e)
    e = np.where(np.isnan(e), np.inf, e)
    return float(e.max()) if e.size else 0.0


def _unwrap(e: A.Expr) -> A.Expr:
    """The checked expression inside conversions the checker inserted (same span)."""
    while isinstance(e, A.Construct) and len(e.args) == 1 and e.args[0].span == e.span:
        e = e.args[0]
    return e


def expr_shader(expr: str, params: str = "") -> Shader:
    """A shader whose only statement is ``radiance = color(expr)``."""
    return compile_cached(f"shader t({params}) {{ radiance = color({expr}); }}")


def checked_expr(shader: Shader) -> A.Expr:
    """The expression of an ``expr_shader`` as the checker typed it."""
    st = shader.decl.body.body[-1]
    assert isinstance(st, A.Assign) and isinstance(st.value, A.Construct)
    return _unwrap(st.value.args[0])


def eval_expr(expr: str, env: Mapping[str, Any] | None = None, n: int = 1,
              textures: Mapping[str, BoundTexture] | None = None) -> tuple[np.ndarray, Type]:
    """Interpret ``expr`` over ``n`` samples whose globals are ``env``; returns the value
    ((3, n) for colours and vectors, (n,) otherwise) and its checked type."""
    sh = expr_shader(expr)
    t = checked_expr(sh).type
    assert t is not None
    out = Interpreter(sh.program, {}, textures).run(dict(env or {}), n)["radiance"]
    return (out if t.is_triple else out[0]), t


SLOTS = OUTPUTS  # a batch writes one expression to each output


def batch_source(exprs: Sequence[str], params: str = "") -> str:
    """One shader evaluating many expressions: expression k goes to output
    ``SLOTS[k % 5]`` of beam ``k // 5`` (``if (beamID == k // 5) { ... }``)."""
    lines = []
    for i in range(0, len(exprs), len(SLOTS)):
        chunk = exprs[i:i + len(SLOTS)]
        body = " ".join(f"{slot} = color({e});" for slot, e in zip(SLOTS, chunk))
        lines.append(f"    if (beamID == {i // len(SLOTS)}) {{ {body} }}")
    return f"shader batch({params})\n{{\n" + "\n".join(lines) + "\n}\n"


def batch_samples(nexprs: int, seed: int = 7) -> Samples:
    """Samples for a ``batch_source`` of ``nexprs`` expressions (GROUP per expression)."""
    return make_samples(-(-nexprs // len(SLOTS)), seed=seed)


def batch_values(outputs: Mapping[str, np.ndarray], k: int) -> np.ndarray:
    """The (3, GROUP) values of expression ``k`` in a batch's outputs."""
    beam, slot = divmod(k, len(SLOTS))
    return outputs[SLOTS[slot]][:, beam * GROUP:(beam + 1) * GROUP]
