"""Constant evaluation of checked expressions, with the interpreter's op semantics.

``fold(expr)`` evaluates an expression whose leaves are all constants (literals, consts,
and, given ``env``, symbols with known values such as specialised parameters).
"""
from __future__ import annotations

from typing import Any, Callable

import numpy as np

from . import ast as A
from . import semantics as sem
from .types import Type


class FoldError(Exception):
    """The expression is not a compile-time constant."""


def fold(e: A.Expr, env: Callable[[A.Symbol], Any] | None = None) -> Any:
    """Value of a constant expression (a NumPy scalar, or a (3,1) array for triples)."""
    with np.errstate(all="ignore"):  # inf and NaN follow IEEE rules, as when interpreted
        return _fold(e, env)


def _fold(e: A.Expr, env: Callable[[A.Symbol], Any] | None) -> Any:
    if isinstance(e, A.Literal):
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
    if isinstance(e, A.Name):
        sym = e.ref
        if sym is not None and sym.kind == "const" and sym.value is not None:
            return _as_value(sym.value, sym.type)
        if sym is not None and env is not None:
            v = env(sym)
            if v is not None:
                return v
        raise FoldError(e.id)
    if isinstance(e, A.Unary):
        return sem.unary_op(e.op, e.operand.type, _fold(e.operand, env))
    if isinstance(e, A.Binary):
        left = _fold(e.left, env)
        if e.op == "&&" and not bool(np.all(left)):
            return np.bool_(False)
        if e.op == "||" and bool(np.all(left)):
            return np.bool_(True)
        return sem.binary_op(e.op, e.left.type, left, _fold(e.right, env))
    if isinstance(e, A.Ternary):
        c = _fold(e.cond, env)
        return _fold(e.then, env) if bool(np.all(c != 0)) else _fold(e.other, env)
    if isinstance(e, A.Construct):
        vals = [_fold(a, env) for a in e.args]
        return construct(e.target, [a.type for a in e.args], vals)
    if isinstance(e, A.Member):
        return np.asarray(_fold(e.obj, env))[e.index]
    if isinstance(e, A.Call):
        ov = e.ref
        if ov is None or not hasattr(ov, "impl") or ov.impl is None or not ov.foldable:
            raise FoldError(e.name)
        return ov.impl(*[_fold(a, env) for a in e.args])
    raise FoldError(type(e).__name__)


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
