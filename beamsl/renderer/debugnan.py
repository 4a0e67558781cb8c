"""Explain a NaN or Inf in a render: the pixel, the beam and the first shader line.

``explain_nan`` renders with ``RenderOptions(debug_nan=True)``: the kernel reports the
first pixel x segment pair whose contribution was NaN or Inf. That one pair is then
evaluated again by the reference interpreter with a statement-level trace. The trace
rounds every float value to float32 after each operation, as the kernel computes, so a
product that overflows float32 (``exp(88) * exp(88)``) becomes Inf here too, where plain
float64 evaluation would carry it on; the first statement that leaves a NaN or Inf in a
variable, an output or a return value is named by file and line.
"""
from __future__ import annotations

import os
from dataclasses import dataclass, field, replace
from typing import Any, Mapping

import numpy as np

from ..lang import ast as A
from .beams import Beams, Segments
from .camera import Camera
from ..compiler.shader import Shader
from .geometry import beam_samples
from ..base.inputs import UNCONFINED, FileAccess
from ..lang.interp import Frame, Interpreter
from .medium import Medium
from .bind import (RenderOptions, RenderResult, resolve_params, resolve_textures,
                   scene_globals, segment_attributes)
from ..lang.types import Type
from .interpreted import SAMPLE_NAMES, sample_env
from .render import render

_FLOATS = (Type.FLOAT, Type.COLOR, Type.VECTOR)


@dataclass
class NanReport:
    """Where a render first went non-finite.

    ``pixel`` is (x, y) with y = 0 the top row; ``segment`` indexes the device segment
    list, ``beam_index`` the ``Beams`` (straight beams first, then curves) and ``beam_id``
    is the beam's beamID. ``file``/``line``/``statement`` name the first shader statement
    whose value became NaN or Inf (None when every statement stayed finite and only the
    product of the result's outputs overflowed, ``stage == "contribution"``, or when the
    float64 geometry does not hit this pair, ``stage == "geometry"``). ``trace`` lists
    every statement that produced a non-finite value, in execution order; ``product`` names
    the outputs whose product is the result (``ft*fb*fe*ff``).
    """

    pixel: tuple[int, int]
    segment: int
    beam_index: int
    beam_id: int
    file: str | None
    line: int | None
    statement: str | None
    value: float | None
    stage: str
    trace: list[str] = field(default_factory=list)
    product: str = ""

    def __str__(self) -> str:
        where = (f"{self.file}:{self.line}: {self.statement}" if self.line is not None else
                 f"the product {self.product} overflowed float32" if self.stage == "contribution"
                 else "no shader statement (the float64 geometry does not hit this pair)")
        return (f"NaN/Inf at pixel {self.pixel}, beam {self.beam_index} (beamID "
                f"{self.beam_id}, segment {self.segment}): {where}")


def _round32(v: Any) -> Any:
    with np.errstate(over="ignore", invalid="ignore"):
        return np.asarray(v, dtype=np.float64).astype(np.float32).astype(np.float64)


def _first_nonfinite(v: Any) -> float | None:
    if isinstance(v, str) or v is None:
        return None
    a = np.asarray(v)
    if a.dtype.kind != "f":
        return None
    bad = ~np.isfinite(a)
    return float(a[bad].ravel()[0]) if bad.any() else None


class TraceInterpreter(Interpreter):
    """The reference interpreter in float32 arithmetic, recording each statement after
    which a value of its frame (a variable, an output, the return value) became NaN/Inf."""

    def __init__(self, program: A.Program, params: Mapping[str, Any] | None = None,
                 textures: Mapping[str, Any] | None = None) -> None:
        super().__init__(program, params, textures)
        self.events: list[tuple[A.Stmt, float | None]] = []

    def _eval(self, e: A.Expr, f: Frame, mask: Any) -> Any:
        v = super()._eval(e, f, mask)
        return _round32(v) if e.type in _FLOATS else v

    def _exec(self, st: A.Stmt, f: Frame, mask: Any) -> None:
        simple = isinstance(st, (A.VarDecl, A.Assign, A.ExprStmt, A.Return))
        before = self._bad_keys(f) if simple else set()
        super()._exec(st, f, mask)
        if simple:
            for key in self._bad_keys(f) - before:
                value = f.result if key == "<return>" else f.values[key]
                self.events.append((st, _first_nonfinite(value)))
                break

    @staticmethod
    def _bad_keys(f: Frame) -> set[Any]:
        keys = {k for k, v in f.values.items() if _first_nonfinite(v) is not None}
        if _first_nonfinite(f.result) is not None:
            keys.add("<return>")
        return keys


def _sample_env(shader: Shader, seg: Segments, camera: Camera, medium: Medium,
                options: RenderOptions, x: int, y: int, i: int) -> tuple[dict[str, Any], bool]:
    """The globals and attributes of pixel (x, y) x segment i, as float32 values."""
    cam = np.asarray(camera.position, dtype=np.float64)
    a = camera.ray_directions()[y, x]
    tmax = camera.ray_tmax()[y, x]
    smp = beam_samples(a, tmax, seg.start[i], seg.direction[i], seg.length[i], seg.radius[i],
                       kernel=options.kernel)
    at = {k: np.reshape(smp[k], (1,) + np.shape(smp[k])) for k in (*SAMPLE_NAMES, "v", "p")}
    env = sample_env(scene_globals(medium, options), at, a[None], seg, np.array([i]), cam,
                     segment_attributes(shader, seg), medium.bounds)
    for k, v in env.items():
        if not isinstance(v, str) and np.asarray(v).dtype.kind == "f":
            env[k] = _round32(v)
    return env, bool(smp["hit"])


def explain_nan(shader: Shader, beams: Beams, camera: Camera, medium: Medium | None = None,
                params: Mapping[str, Any] | None = None,
                textures: Mapping[str, Any] | None = None,
                options: RenderOptions | None = None,
                result: RenderResult | None = None, *, access: FileAccess = UNCONFINED,
                base_dir: str | os.PathLike[str] | None = None) -> NanReport | None:
    """Render with the OpenCL kernel's NaN report on; None if the image is finite, else
    the pixel, beam and first shader statement that produced the NaN or Inf.

    ``result``: an OpenCL render of these inputs already made with ``debug_nan=True``
    (the CLI's), used instead of rendering again.
    """
    options = replace(options or RenderOptions(), debug_nan=True)
    medium = medium or Medium()
    res = result if result is not None else render(shader, beams, camera, medium, params,
                                                   textures, options, backend="opencl",
                                                   access=access, base_dir=base_dir)
    if "nan_pixel" not in res.stats:
        return None
    x, y = res.stats["nan_pixel"]
    i = int(res.stats["nan_segment"])
    seg = beams.segments(camera.position, dtype=np.float64)
    env, hit = _sample_env(shader, seg, camera, medium, options, x, y, i)
    base = dict(pixel=(int(x), int(y)), segment=i, beam_index=int(seg.parent[i]),
                beam_id=int(seg.beam_id[i]))
    if not hit:  # float32 rounding made this pair a hit; there is no float64 sample of it
        return NanReport(**base, file=None, line=None, statement=None, value=None,
                         stage="geometry")
    values = resolve_params(shader, params)
    tex = resolve_textures(shader, textures, values, access=access, base_dir=base_dir)
    tracer = TraceInterpreter(shader.program, values, tex)
    with np.errstate(all="ignore"):
        out = tracer.run(env, 1)
    trace = [f"{st.span.file}:{st.span.line}" for st, _ in tracer.events]
    if tracer.events:
        st, value = tracer.events[0]
        text = shader.sources.line(st.span.file, st.span.line)
        return NanReport(**base, file=st.span.file, line=st.span.line,
                         statement=text.strip() if text else None, value=value,
                         stage="shader", trace=trace)
    result = shader.result.kind.result_outputs(shader.decl.outputs_written)
    contrib = out[result[0]]
    for name in result[1:]:  # ((ft * fb) * fe) * ff in float32, as the kernel
        contrib = _round32(contrib * out[name])
    return NanReport(**base, file=None, line=None, statement=None,
                     value=_first_nonfinite(contrib), stage="contribution", trace=trace,
                     product="*".join(result))
