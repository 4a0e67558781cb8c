"""The one table of builtin functions: signatures, meaning and OpenCL spelling.

The checker resolves overloads from it, the interpreter and the constant folder call
``Overload.impl`` (float64 NumPy, see ``semantics``), the code generator lowers a call
with the ``CodeGen`` method ``call_<Overload.lowering>`` using ``Overload.cl``, and
``beamslc info`` lists what a shader uses.  Operators have the same kind of table, ``ops``.

``cl`` is the OpenCL function; a name starting with ``bsl_`` is a runtime function that
exists as ``<name>_s`` (scalar) and ``<name>_v`` (lanes).  The usual lowerings:
``componentwise`` applies ``cl`` to each component of colours/vectors (``impl`` acts on
the whole (3, ...) array in NumPy); ``call`` passes every component of every argument to
one ``cl`` call (noise of a vector).  Others (``dot``, ``cross``, ``tex``...) are spelt by
their own method.  A new builtin is one row here, its meaning in ``semantics`` and, for a
``bsl_`` name, its runtime function.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from . import noise as _noise
from . import semantics as sem
from .types import Type

F, I, C, V, B, S = Type.FLOAT, Type.INT, Type.COLOR, Type.VECTOR, Type.BOOL, Type.STRING
GEN = (F, C, V)
RUNTIME_PREFIX = "bsl_"


def is_runtime_function(cl: str) -> bool:
    """Whether an OpenCL spelling names a runtime function (``<cl>_s`` and ``<cl>_v``)."""
    return cl.startswith(RUNTIME_PREFIX) and cl.isidentifier()


@dataclass(frozen=True)
class Overload:
    name: str
    ret: Type
    args: tuple[Type, ...]
    impl: Callable
    cl: str
    lowering: str  # CodeGen method call_<lowering>
    variadic: Type | None = None  # trailing repeated argument type (spline knots)
    runtime: str | None = None  # runtime/*.cl file needed, besides math.cl
    resource: str | None = None  # "texture" or "spline basis": what the first argument names
    help: str = ""

    def signature(self) -> str:
        args = [str(a) for a in self.args]
        if self.variadic is not None:
            args.append(f"{self.variadic}...")
        return f"{self.ret} {self.name}({', '.join(args)})"


BUILTINS: dict[str, list[Overload]] = {}


def _add(name: str, ret: Type, args: tuple[Type, ...], impl: Callable, cl: str,
         lowering: str = "call", **kw) -> None:
    BUILTINS.setdefault(name, []).append(Overload(name, ret, args, impl, cl, lowering, **kw))


def _each(name: str, ret: Type, args: tuple[Type, ...], impl: Callable, cl: str,
          help: str) -> None:
    """A builtin applied to each component of its colour/vector arguments."""
    _add(name, ret, args, impl, cl, "componentwise", help=help)


def _gen1(name: str, impl: Callable, cl: str, help: str, int_too: Callable | None = None,
          int_cl: str = "", int_lowering: str = "componentwise") -> None:
    if int_too is not None:
        _add(name, I, (I,), int_too, int_cl or cl, int_lowering, help=help)
    for t in GEN:
        _each(name, t, (t,), impl, cl, help)


def _gen2(name: str, impl: Callable, cl: str, help: str) -> None:
    for t in GEN:
        _each(name, t, (t, t), impl, cl, help)
    for t in (C, V):
        _each(name, t, (t, F), impl, cl, help)


_gen1("sin", np.sin, "sin", "sine (radians)")
_gen1("cos", np.cos, "cos", "cosine (radians)")
_gen1("tan", np.tan, "tan", "tangent (radians)")
_gen1("asin", sem.asin_, "bsl_asin", "arc sine; argument clamped to [-1, 1]")
_gen1("acos", sem.acos_, "bsl_acos", "arc cosine; argument clamped to [-1, 1]")
_gen1("atan", np.arctan, "atan", "arc tangent")
_gen1("sinh", np.sinh, "sinh", "hyperbolic sine")
_gen1("cosh", np.cosh, "cosh", "hyperbolic cosine")
_gen1("tanh", np.tanh, "tanh", "hyperbolic tangent")
_gen1("exp", sem.exp_, "bsl_exp", "e^x, saturating at e^88")
_gen1("exp2", sem.exp2_, "bsl_exp2", "2^x, saturating at e^88")
_gen1("log", sem.log_, "bsl_log", "natural log of max(x, FLT_MIN)")
_gen1("log2", sem.log2_, "bsl_log2", "base-2 log of max(x, FLT_MIN)")
_gen1("log10", sem.log10_, "bsl_log10", "base-10 log of max(x, FLT_MIN)")
_gen1("sqrt", sem.sqrt_, "bsl_sqrt", "square root; 0 for x < 0")
_gen1("inversesqrt", sem.inversesqrt_, "bsl_inversesqrt", "1/sqrt(x); 0 for x <= 0")
_gen1("abs", np.abs, "fabs", "absolute value", int_too=sem.iabs,
      int_cl="abs", int_lowering="iabs")
_gen1("floor", np.floor, "floor", "round down")
_gen1("ceil", np.ceil, "ceil", "round up")
_gen1("round", sem.round_, "round", "round half away from zero")
_gen1("trunc", np.trunc, "trunc", "round toward zero")
_gen1("fract", sem.fract_, "bsl_fract", "x - floor(x)")
_gen1("sign", sem.sign_, "sign", "-1, 0 or 1")
_gen1("radians", np.radians, "radians", "degrees to radians")
_gen1("degrees", np.degrees, "degrees", "radians to degrees")

_gen2("pow", sem.pow_, "bsl_pow", "x^y with defined edges: pow(0,0)=1, pow(neg, non-integer)=0")
_gen2("atan2", sem.atan2_, "atan2", "arc tangent of y/x in (-pi, pi]; atan2(0,0)=0")
_gen2("fmod", sem.fmod_, "bsl_fmod", "C remainder (sign of x); 0 when y == 0")
_gen2("mod", sem.mod_, "bsl_mod", "x - y*floor(x/y); 0 when y == 0")
_gen2("min", sem.min_, "fmin", "smaller of two (a NaN operand is ignored)")
_gen2("max", sem.max_, "fmax", "larger of two (a NaN operand is ignored)")
_gen2("step", sem.step_, "step", "0 if x < edge else 1 (arguments: edge, x)")
_each("min", I, (I, I), np.minimum, "min", "smaller of two")
_each("max", I, (I, I), np.maximum, "max", "larger of two")

for _t in GEN:
    _each("clamp", _t, (_t, _t, _t), sem.clamp_, "bsl_clamp", "min(max(x, lo), hi)")
    _each("mix", _t, (_t, _t, _t), sem.mix_, "mix", "a + (b - a) * t")
    _each("smoothstep", _t, (_t, _t, _t), sem.smoothstep_, "bsl_smoothstep",
          "Hermite step from e0 to e1 (step where e0 == e1)")
for _t in (C, V):
    _each("clamp", _t, (_t, F, F), sem.clamp_, "bsl_clamp", "min(max(x, lo), hi)")
    _each("mix", _t, (_t, _t, F), sem.mix_, "mix", "a + (b - a) * t")
    _each("smoothstep", _t, (F, F, _t), sem.smoothstep_, "bsl_smoothstep",
          "Hermite step from e0 to e1")
_each("clamp", I, (I, I, I), sem.iclamp, "clamp", "min(max(x, lo), hi)")

# spelt out on the components by their own lowering (normalize divides with its ``cl``)
for _t in (V, C):
    _add("dot", F, (_t, _t), sem.dot_, "", "dot", help="dot product")
    _add("length", F, (_t,), sem.length_, "", "length", help="Euclidean length")
_add("cross", V, (V, V), sem.cross_, "", "cross", help="cross product")
_add("distance", F, (V, V), sem.distance_, "", "distance", help="distance between points")
_add("normalize", V, (V,), sem.normalize_, "bsl_div", "normalize",
     help="unit vector; 0 for 0")
_add("luminance", F, (C,), sem.luminance_, "", "luminance", help="Rec.709 luminance")
_add("isnan", B, (F,), sem.isnan_, "isnan", help="true for NaN")
_add("isinf", B, (F,), sem.isinf_, "isinf", help="true for +-infinity")
_add("isfinite", B, (F,), sem.isfinite_, "isfinite", help="neither NaN nor infinite")


def _of_triple(fn: Callable) -> Callable:
    """A NumPy function of (x, y, z) applied to one (3, ...) vector value."""
    def call(p):
        p = np.asarray(p, dtype=np.float64)
        return fn(p[0], p[1], p[2])
    call.__name__ = fn.__name__
    return call


_add("noise", F, (F,), _noise.noise1, "bsl_noise1", runtime="noise.cl",
     help="gradient noise in [0, 1] (0.5 at integers)")
_add("noise", F, (V,), _of_triple(_noise.noise3), "bsl_noise3", runtime="noise.cl",
     help="3D gradient noise in [0, 1]")
_add("snoise", F, (F,), _noise.snoise1, "bsl_snoise1", runtime="noise.cl",
     help="signed gradient noise in [-1, 1]")
_add("snoise", F, (V,), _of_triple(_noise.snoise3), "bsl_snoise3", runtime="noise.cl",
     help="signed 3D gradient noise in [-1, 1]")
_add("cellnoise", F, (F,), _noise.cellnoise1, "bsl_cellnoise1", runtime="noise.cl",
     help="value in [0, 1) constant on unit cells")
_add("cellnoise", F, (V,), _of_triple(_noise.cellnoise3), "bsl_cellnoise3", runtime="noise.cl",
     help="value in [0, 1) constant on unit cells")
_add("hash", F, (I,), _noise.hash1, "bsl_hash1", runtime="noise.cl",
     help="random number in [0, 1) from an int (e.g. beamID)")
_add("hash", F, (I, I), _noise.hash2, "bsl_hash2", runtime="noise.cl",
     help="random number in [0, 1) from two ints")
_add("hash", F, (I, I, I), _noise.hash3, "bsl_hash3", runtime="noise.cl",
     help="random number in [0, 1) from three ints")

# Lookups whose first argument names a scene resource (``resource``): the interpreter
# passes ``impl`` the texture the name is bound to; the code generator reads the name from
# the AST; the folder leaves them to the kernel.
_add("tex", C, (S, F), sem.tex_, "bsl_tex", "tex", runtime="texture.cl", resource="texture",
     help="1D texture lookup, s in [0,1], linear filtering, the texture's wrap mode")
_add("spline", F, (S, F), sem.spline_, "bsl_spline", "spline", variadic=F, runtime="spline.cl",
     resource="spline basis",
     help="spline(basis, t, knots...): catmull-rom, linear, constant, bspline, monotone-cubic")
_add("spline", C, (S, F), sem.spline_color, "bsl_spline", "spline", variadic=C,
     runtime="spline.cl", resource="spline basis", help="colour spline(basis, t, knots...)")


def lookup(name: str) -> list[Overload]:
    """All overloads of a builtin, or [] if there is no builtin of that name."""
    return BUILTINS.get(name, [])
