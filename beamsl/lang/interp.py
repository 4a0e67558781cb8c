"""The reference interpreter: evaluates a checked shader in float64 NumPy, vectorised
over N samples (pixel x beam pairs).  It is the executable definition of the
language; the OpenCL kernels are tested against it.

Values are NumPy arrays: scalars broadcast to (N,), triples have a leading axis of 3.
Control flow is predicated: both sides of an ``if`` run, each under its lane mask, the
way the lane-vectorised kernels run it.
"""
from __future__ import annotations

import functools
import operator
from dataclasses import dataclass, field
from typing import Any, Mapping

import numpy as np

from ..base.diagnostics import BeamslError
from . import ast as A
from . import semantics as sem
from .fold import Evaluator, fold
from .ops import BINARY
from .shader_kinds import SHADER_KINDS, OutputVar
from .types import Type


class InterpError(BeamslError):
    """A resource the shader needs (a texture) was not supplied, or the program nests
    too deeply to evaluate."""


@dataclass
class Frame:
    values: dict[int, Any] = field(default_factory=dict)
    returned: Any = False  # lanes that have executed a return
    result: Any = None
    ret_type: Type | None = None


def _zero(t: Type) -> Any:
    if t.is_triple:
        return np.zeros((3, 1))
    if t == Type.INT:
        return np.int64(0)
    if t == Type.BOOL:
        return np.bool_(False)
    return np.float64(0.0)


def _select(mask: Any, new: Any, old: Any) -> Any:
    if mask is True:
        return new
    return np.where(mask, new, old)


class Interpreter:
    """Evaluate one checked program's shader on batches of samples."""

    def __init__(self, program: A.Program, params: Mapping[str, Any] | None = None,
                 textures: Mapping[str, Any] | None = None) -> None:
        self.program = program
        self.shader = program.shader
        assert self.shader is not None
        self.kind = SHADER_KINDS[self.shader.kind]
        self.textures = dict(textures or {})
        # a generator's attributes, which it computes like outputs
        self.attribute_outputs = [OutputVar(p.name, p.symbol.type, "", None)
                                  for p in self.shader.params
                                  if p.symbol is not None and p.symbol.kind == "output"]
        self.param_values: dict[int, Any] = {}
        given = dict(params or {})
        for p in self.shader.params:
            if p.symbol is None or p.is_attribute:
                continue
            if p.name in given:
                v = given[p.name]
                self.param_values[id(p.symbol)] = _coerce_value(v, p.symbol.type)
            else:
                self.param_values[id(p.symbol)] = self._eval(p.default, Frame(), True)

    def run(self, env: Mapping[str, Any], n: int) -> dict[str, np.ndarray]:
        """Run the shader body for ``n`` samples.

        ``env`` maps global names and attribute names to values (arrays of length n or
        broadcastable; triples as (3, n) or (3, 1)).  Returns every output (and a generator's
        attributes) as a (3, n) array (scalars (n,)), plus ``"contribution"``, the result:
        the product of the kind's ``result_outputs`` (radiance if written, else ft*fb*fe*ff),
        where the kind has one.
        """
        self.env = env
        self.n = n
        frame = Frame()
        sh = self.shader
        outputs = [*self.kind.outputs, *self.attribute_outputs]
        for o in outputs:
            frame.values[("out", o.name)] = _zero(o.type)  # type: ignore[index]
        try:
            with np.errstate(all="ignore"):  # inf and NaN follow IEEE rules, silently
                self._exec_block(sh.body, frame, True)
        except RecursionError:
            raise InterpError(f"shader '{sh.name}' nests calls and expressions too deeply to "
                              "interpret") from None
        out = {o.name: np.broadcast_to(frame.values[("out", o.name)],  # type: ignore[index]
                                       (3, n) if o.type.is_triple else (n,)).astype(np.float64)
               for o in outputs}
        result = self.kind.result_outputs(sh.outputs_written)
        if result:
            out["contribution"] = functools.reduce(operator.mul, (out[o] for o in result))
        return out

    # ------------------------------------------------------------ statements
    def _exec_block(self, blk: A.Block, f: Frame, mask: Any) -> None:
        for st in blk.body:
            self._exec(st, f, mask)

    def _active(self, f: Frame, mask: Any) -> Any:
        if f.returned is False:
            return mask
        live = ~np.asarray(f.returned)
        return live if mask is True else (mask & live)

    def _exec(self, st: A.Stmt, f: Frame, mask: Any) -> None:
        m = self._active(f, mask)
        if m is not True and not np.any(m):
            return
        if isinstance(st, A.VarDecl):
            sym = st.symbol
            val = self._eval(st.init, f, m) if st.init is not None else _zero(sym.type)
            f.values[id(sym)] = val
        elif isinstance(st, A.Assign):
            val = self._eval(st.value, f, m)
            if st.op != "=":
                cur = self._eval(st.target, f, m)
                val = BINARY[st.op[0]].meaning(st.target.type, cur, val)
            self._store(st.target, val, f, m)
        elif isinstance(st, A.ExprStmt):
            self._eval(st.expr, f, m)
        elif isinstance(st, A.Block):
            self._exec_block(st, f, m)
        elif isinstance(st, A.If):
            c = np.asarray(self._eval(st.cond, f, m)) != 0
            if c.ndim == 0:
                if bool(c):
                    self._exec(st.then, f, m)
                elif st.other is not None:
                    self._exec(st.other, f, m)
                return
            self._exec(st.then, f, c if m is True else (m & c))
            if st.other is not None:
                self._exec(st.other, f, ~c if m is True else (m & ~c))
        elif isinstance(st, A.For):
            sym = st.init.symbol
            i = int(np.asarray(self._eval(st.init.init, f, m)))
            step = int(np.asarray(self._eval(st.step.value, f, m)))
            if st.step.op == "-=":
                step = -step
            for _ in range(st.trip_count):
                f.values[id(sym)] = np.int64(i)
                self._exec(st.body, f, m)
                i += step
        elif isinstance(st, A.Return):
            if st.value is not None:
                val = self._eval(st.value, f, m)
                f.result = val if f.result is None else _select(m, val, f.result)
            f.returned = True if m is True else (np.asarray(f.returned) | m)
        else:  # pragma: no cover
            raise TypeError(type(st).__name__)

    def _store(self, target: A.Expr, val: Any, f: Frame, mask: Any) -> None:
        if isinstance(target, A.Name):
            key = self._key(target.ref)
            old = f.values.get(key, _zero(target.type))
            f.values[key] = _select(mask, val, old)
            return
        if isinstance(target, A.Member):
            obj = np.asarray(self._eval(target.obj, f, True), dtype=np.float64)
            rest = np.broadcast_shapes(obj.shape[1:], np.shape(val),
                                       () if mask is True else np.shape(mask))
            whole = np.array(np.broadcast_to(obj, (3,) + rest))
            whole[target.index] = _select(mask, val, whole[target.index])
            self._store(target.obj, whole, f, True)
            return
        raise TypeError(type(target).__name__)

    def _key(self, sym: A.Symbol) -> Any:
        return ("out", sym.name) if sym.kind == "output" else id(sym)

    # ------------------------------------------------------------ expressions
    def _eval(self, e: A.Expr, f: Frame, mask: Any) -> Any:
        return Evaluator(lambda n: self._name(n, f),
                         lambda c, args: self._call(c, args, f, mask))(e)

    def _name(self, e: A.Name, f: Frame) -> Any:
        sym = e.ref
        if sym.kind == "const":
            return fold(e)
        if sym.kind == "param":
            return self.param_values[id(sym)]
        if sym.kind in ("global", "attribute"):
            if sym.name not in self.env:
                raise InterpError(f"no value for {sym.kind} '{sym.name}'")
            v = self.env[sym.name]
            if sym.type.is_triple:
                v = np.asarray(v, dtype=np.float64)
                return v.reshape(3, 1) if v.shape == (3,) else v
            if sym.type == Type.INT:
                # an int attribute's beam data are floats: converted as int(float) does
                return sem.to_int(v) if sym.kind == "attribute" else np.asarray(v, np.int64)
            return np.asarray(v, dtype=np.float64)
        key = self._key(sym)
        if key not in f.values:
            return _zero(sym.type)
        return f.values[key]

    def _call(self, e: A.Call, args: list[Any], f: Frame, mask: Any) -> Any:
        target = e.ref
        if isinstance(target, A.FunctionDecl):
            return self._user_call(e, target, args, f, mask)
        if target.resource == "texture":
            tex = self.textures.get(args[0])
            if tex is None:
                raise InterpError(f"texture '{args[0]}' was not supplied")
            args = [tex, *args[1:]]
        return target.impl(*args)

    def _user_call(self, e: A.Call, fn: A.FunctionDecl, args: list[Any], f: Frame,
                   mask: Any) -> Any:
        callee = Frame(ret_type=fn.ret_type)
        for v, p in zip(args, fn.params):
            callee.values[id(p.symbol)] = v
        self._exec_block(fn.body, callee, mask)
        for a, p in zip(e.args, fn.params):
            if p.is_output:
                self._store(a, callee.values.get(id(p.symbol), _zero(p.symbol.type)), f, mask)
        if fn.ret_type is None or fn.ret_type == Type.VOID:
            return None
        return callee.result if callee.result is not None else _zero(fn.ret_type)


def _coerce_value(v: Any, t: Type) -> Any:
    if t == Type.STRING:
        if not isinstance(v, str):
            raise InterpError(f"expected a string, got {v!r}")
        return v
    if t.is_triple:
        a = np.asarray(v, dtype=np.float64).reshape(-1)
        if a.size == 1:
            a = np.repeat(a, 3)
        return a.reshape(3, 1)
    if t == Type.INT:
        return np.int64(v)
    if t == Type.BOOL:
        return np.bool_(v)
    return np.float64(v)
