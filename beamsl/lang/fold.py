"""The evaluator core, and constant evaluation of checked expressions with it.

``Evaluator`` is the one walk of an expression: operators take their meaning from the
``ops`` table, calls and names are asked of the user (the constant folder on NumPy
scalars, the interpreter on float64 arrays of samples), so a folded constant can never
disagree with an interpreted one.

``fold(expr)`` evaluates an expression whose leaves are all constants (literals, consts,
and, given ``env``, symbols with known values such as specialised parameters).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

from . import ast as A
from . import semantics as sem
from .builtins import Overload
from .ops import BINARY, UNARY
from .types import Type


class FoldError(Exception):
    """The expression is not a compile-time constant."""


@dataclass(frozen=True)
class Evaluator:
    """Evaluates expression nodes: ``name(node)`` gives a name's value, ``call(node,
    args)`` a call's from its evaluated arguments.  ``lazy`` evaluates only the operand
    that decides (the taken side of ``?:``, the left of a deciding ``&&``/``||``): the
    folder needs it, since the other side need not be constant; the interpreter
    evaluates both and selects per lane."""

    name: Callable[[A.Name], Any]
    call: Callable[[A.Call, list[Any]], Any]
    lazy: bool = False

    def __call__(self, e: A.Expr) -> Any:
        if isinstance(e, A.Literal):
            return literal_value(e)
        if isinstance(e, A.Name):
            return self.name(e)
        if isinstance(e, A.Unary):
            return UNARY[e.op].meaning(e.operand.type, self(e.operand))
        if isinstance(e, A.Binary):
            op = BINARY[e.op]
            left = self(e.left)
            if self.lazy and op.short_circuit is not None and \
                    bool(np.all(left)) == op.short_circuit:
                return np.bool_(op.short_circuit)
            return op.meaning(e.left.type, left, self(e.right))
        if isinstance(e, A.Ternary):
            if self.lazy:
                return self(e.then) if bool(np.all(self(e.cond) != 0)) else self(e.other)
            c = np.asarray(self(e.cond)) != 0
            return np.where(c, self(e.then), self(e.other))
        if isinstance(e, A.Construct):
            return construct(e.target, [a.type for a in e.args], [self(a) for a in e.args])
        if isinstance(e, A.Member):
            return np.asarray(self(e.obj))[e.index]
        if isinstance(e, A.Call):
            return self.call(e, [self(a) for a in e.args])
        raise FoldError(type(e).__name__)  # not a value (an index, say): nothing to fold


def python_value(v: Any) -> Any:
    """A folded value as plain Python: a vector or colour a list of floats, else a bool,
    int, float or str (for metadata, defaults and anything shown to a user)."""
    if isinstance(v, str):
        return str(v)
    a = np.asarray(v)
    if a.size > 1:
        return [float(x) for x in a.reshape(-1)]
    x = a.reshape(-1)[0]
    if a.dtype == bool:
        return bool(x)
    return int(x) if a.dtype.kind in "iu" else float(x)


def literal_value(e: A.Literal) -> Any:
    """A literal as a NumPy scalar (a (3, 1) array for a triple; a string as it is)."""
    v = e.value
    if isinstance(v, tuple):
        return np.asarray(v, dtype=np.float64).reshape(3, 1)
    if e.type == Type.FLOAT:
        return np.float64(v)
    if e.type == Type.INT:
        return np.int64(v)
    if e.type == Type.BOOL:
        return np.bool_(v)
    return v


def fold(e: A.Expr, env: Callable[[A.Symbol], Any] | None = None) -> Any:
    """Value of a constant expression (a NumPy scalar, or a (3,1) array for triples)."""
    def name(n: A.Name) -> Any:
        sym = n.ref
        if sym is not None and sym.kind == "const" and sym.value is not None:
            return _as_value(sym.value, sym.type)
        if sym is not None and env is not None:
            v = env(sym)
            if v is not None:
                return v
        raise FoldError(n.id)

    with np.errstate(all="ignore"):  # inf and NaN follow IEEE rules, as when interpreted
        return Evaluator(name, _call_constant, lazy=True)(e)


def _call_constant(e: A.Call, args: list[Any]) -> Any:
    ov = e.ref
    if not isinstance(ov, Overload) or ov.resource is not None:
        raise FoldError(e.name)
    return ov.impl(*args)


def construct(target: Type, arg_types: list[Type], vals: list[Any]) -> Any:
    """``target(args...)``: conversions and the 3-component colour/vector constructor."""
    if target.is_triple and len(vals) == 3:
        parts = np.broadcast_arrays(*[np.asarray(v, dtype=np.float64) for v in vals])
        return np.stack(parts) if parts[0].ndim else np.asarray(parts).reshape(3, 1)
    return sem.promote(vals[0], arg_types[0], target)


def _as_value(v: Any, t: Type) -> Any:
    if t.is_triple:
        return np.asarray(v, dtype=np.float64).reshape(3, -1)
    if t == Type.FLOAT:
        return np.float64(v)
    if t == Type.INT:
        return np.int64(v)
    if t == Type.BOOL:
        return np.bool_(v)
    return v
