"""Analyses of a checked or optimised body, computed once and handed to the stages that
read them: the rate of each local (``value_rates``: what codegen keeps scalar and what the
per-beam pre-pass may hoist) and the literal a constant expression folds to
(``constant_literal``: the optimiser's folding and codegen's constants).
"""
from __future__ import annotations

from typing import Any

import numpy as np

from ..lang import ast as A
from ..lang.builtins import Overload
from ..lang.fold import FoldError, fold
from ..lang.types import Rate, Type


def constant_literal(e: A.Expr) -> A.Literal | None:
    """The literal ``e`` folds to, or None where it is not a constant (or folds to a string
    or to a value of the wrong shape)."""
    try:
        value = fold(e)
    except (FoldError, TypeError, ValueError, IndexError):
        return None
    return _literal_of(value, e)


def _literal_of(value: Any, e: A.Expr) -> A.Literal | None:
    """``value`` as a literal of ``e``'s type (a scalar spread over a triple); None for
    strings and values of the wrong shape."""
    arr = np.asarray(value)
    if e.type is None or e.type == Type.STRING:
        return None
    if e.type.is_triple:
        flat = arr.reshape(-1) if arr.size in (1, 3) else None
        if flat is None:
            return None
        if flat.size == 1:
            flat = np.repeat(flat, 3)
        return A.Literal(tuple(float(x) for x in flat), type=e.type, rate=Rate.CONSTANT,
                         span=e.span)
    if arr.size != 1:
        return None
    x = arr.reshape(-1)[0]
    v: Any = (bool(x) if e.type == Type.BOOL else int(x) if e.type == Type.INT else float(x))
    return A.Literal(v, type=e.type, rate=Rate.CONSTANT, span=e.span)


def value_rates(body: A.Block) -> dict[int, Rate]:
    """Rate of each local after optimisation: the highest rate of any value assigned to
    it, or SAMPLE when assigned under a per-sample condition (fixed point)."""
    rates: dict[int, Rate] = {}

    def expr_rate(e: A.Expr) -> Rate:
        if isinstance(e, A.Literal):
            return Rate.CONSTANT
        if isinstance(e, A.Name):
            s = e.ref
            if s is None:
                return Rate.SAMPLE
            if s.kind in ("local", "outparam"):
                return rates.get(id(s), Rate.CONSTANT)
            if s.kind == "output":
                return Rate.SAMPLE
            return s.rate
        r = Rate.CONSTANT
        for x in A.children(e):
            r = max(r, expr_rate(x))
        if isinstance(e, A.Call) and isinstance(e.ref, Overload) and e.ref.resource == "texture":
            r = max(r, Rate.SCENE)  # texels are scene data
        return r

    def visit(st: A.Stmt, ctl: Rate) -> bool:
        changed = False
        if isinstance(st, A.VarDecl) or isinstance(st, A.Assign):
            if isinstance(st, A.VarDecl):
                sym, val = st.symbol, st.init
            else:
                root = st.target
                while isinstance(root, A.Member):
                    root = root.obj
                sym, val = root.ref, st.value
            if sym is not None and sym.kind == "local":
                r = max(ctl, expr_rate(val) if val is not None else Rate.CONSTANT)
                if isinstance(st, A.Assign) and st.op != "=":
                    r = max(r, rates.get(id(sym), Rate.CONSTANT))
                if r > rates.get(id(sym), Rate.CONSTANT) or id(sym) not in rates:
                    rates[id(sym)] = max(r, rates.get(id(sym), Rate.CONSTANT))
                    changed = True
        elif isinstance(st, A.Block):
            for s in st.body:
                changed |= visit(s, ctl)
        elif isinstance(st, A.If):
            c = max(ctl, expr_rate(st.cond))
            changed |= visit(st.then, c)
            if st.other is not None:
                changed |= visit(st.other, c)
        elif isinstance(st, A.For):
            # the counter runs the same in every lane (constant bounds, never assigned
            # in the body), so it stays a scalar even under a per-sample condition
            rates.setdefault(id(st.init.symbol), Rate.SCENE)
            changed |= visit(st.body, ctl)
        return changed

    for _ in range(64):
        if not visit(body, Rate.CONSTANT):
            break
    for n in A.walk(body):  # locals that are only declared, never assigned
        if isinstance(n, A.VarDecl) and n.symbol is not None:
            rates.setdefault(id(n.symbol), Rate.CONSTANT)
    return rates
