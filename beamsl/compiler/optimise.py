"""The optimiser: named passes over a copy of the checked AST, run once the scene is
known (OSL's runtime-optimiser model).

- ``fuse`` (render kernels only, where just the product ft*fb*fe*ff is seen): outputs
  that keep their stdlib defaults and are never otherwise read or written take one fused
  stdlib function for their product (``ShaderKind.fused_defaults``: fb*fe is one
  transmittance, three exps instead of six).
- ``inline``: every user-function call becomes straight-line code (returns become a
  flag), so later passes see one body and fold across function boundaries.
- ``specialise``: parameters not marked ``interactive`` and the scene's medium values
  become constants.
- ``fold``: constant folding with the interpreter's semantics; ``if`` on a constant
  keeps one branch.
- ``dce``: locals never read, and their assignments, are removed.
- ``hoist`` (render kernels only; applied by opencl_kernel.py): per-beam declarations that call
  builtins run once per beam in a pre-pass kernel (``hoist_per_beam``), not once per
  block of pixels.

Each pass returns the body it produced, so ``beamslc compile --emit opt-ir`` can print
the result of any prefix of the pipeline.
"""
from __future__ import annotations

import copy
import itertools
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping

import numpy as np

from ..base.diagnostics import CompileError, Diagnostic
from ..lang import ast as A
from ..lang.shader_kinds import ShaderKind
from ..lang.types import Rate, Type
from .analysis import constant_literal

PASSES = ("inline", "specialise", "fold", "dce")
RENDER_PASSES = ("fuse",) + PASSES + ("hoist",)


@dataclass
class Specialisation:
    """Values to bake in: parameters by name and scene globals by name."""

    params: dict[str, Any] = field(default_factory=dict)
    scene: dict[str, Any] = field(default_factory=dict)
    interactive: set[str] = field(default_factory=set)


def optimise(program: A.Program, spec: Specialisation | None,
             passes: tuple[str, ...] = PASSES, kind: ShaderKind | None = None) -> A.Block:
    """Run ``passes`` on a copy of the shader body and return the new body.

    Raises ``CompileError`` (E204) for a program whose inlined body nests deeper than
    Python can walk (deep expressions around calls, repeated down a chain of calls).
    """
    try:
        return _optimise(program, spec, passes, kind)
    except RecursionError:
        sh = program.shader
        raise CompileError([Diagnostic(
            "error", "E204", "the shader nests calls and expressions too deeply to inline; "
            "split deep expressions into local variables", sh.span if sh else None)]) from None


def _optimise(program: A.Program, spec: Specialisation | None,
              passes: tuple[str, ...], kind: ShaderKind | None) -> A.Block:
    sh = program.shader
    assert sh is not None
    memo: dict[int, Any] = {id(f): f for f in program.functions}
    # parameters keep their symbols, so the copy still names the shader's own parameters
    memo.update({id(p.symbol): p.symbol for p in sh.params if p.symbol is not None})
    body: A.Block = copy.deepcopy(sh.body, memo)
    if "fuse" in passes and kind is not None:
        fuse_defaults(body, kind, {f.name: f for f in program.functions})
    if "inline" in passes:
        body = lower_shader_returns(Inliner().block(body))
    if "specialise" in passes and spec is not None:
        specialise(body, sh, spec)
    for _ in range(4):  # folding exposes constants, propagation exposes folds
        if "fold" in passes:
            body = fold_block(body)
            if not propagate_constants(body):
                break
        else:
            break
    if "dce" in passes:
        body = dead_code(body)
    return body


def fuse_defaults(body: A.Block, kind: ShaderKind,
                  functions: Mapping[str, A.FunctionDecl]) -> None:
    """Apply ``kind.fused_defaults`` to ``body``: where each output of a group is assigned
    its default once, at the top of the body (the checker's lowering), and no other
    statement names it, the first takes the fused function and the others 1."""
    for names, fn_name in kind.fused_defaults:
        fn = functions.get(fn_name)
        inits: dict[str, A.Assign] = {}
        for st in body.body:
            if not (isinstance(st, A.Assign) and st.op == "=" and isinstance(st.target, A.Name)
                    and isinstance(st.value, A.Call)):
                break
            out = kind.output_named(st.target.id)
            if out is None or out.default_fn != st.value.name:
                break
            inits.setdefault(st.target.id, st)
        if fn is None or any(n not in inits for n in names):
            continue
        syms = {id(inits[n].target.ref) for n in names}
        own = {id(inits[n]) for n in names}
        if any(isinstance(node, A.Name) and id(node.ref) in syms
               for st in body.body if id(st) not in own for node in A.walk(st)):
            continue
        first = inits[names[0]]
        first.value = A.Call(fn_name, [], ref=fn, type=fn.ret_type, rate=Rate.SAMPLE,
                             span=first.value.span)
        for n in names[1:]:
            st = inits[n]
            st.value = A.Construct(st.target.type, [_one()], type=st.target.type,
                                   rate=Rate.CONSTANT, span=st.value.span)


def _one() -> A.Literal:
    return A.Literal(1.0, type=Type.FLOAT, rate=Rate.CONSTANT)


def propagate_constants(body: A.Block) -> bool:
    """Flow-sensitive constant propagation of locals through straight-line code: a local
    assigned a literal is replaced by it where it is read until the next assignment that
    may change it; an ``if`` whose condition becomes constant keeps one branch (this
    removes the flags that lowered ``return`` statements leave behind).  Returns whether
    anything changed."""
    prop = _Propagator()
    body.body = prop.stmts(body.body, {})
    return prop.changed


class _Propagator:
    def __init__(self) -> None:
        self.changed = False

    def expr(self, e: A.Expr, env: dict[int, A.Literal]) -> A.Expr:
        if isinstance(e, A.Name):
            lit = env.get(id(e.ref)) if e.ref is not None else None
            if lit is None:
                return e
            self.changed = True
            return A.Literal(lit.value, type=lit.type, rate=Rate.CONSTANT, span=e.span)
        A.replace_children(e, lambda x: self.expr(x, env))
        return fold_expr(e)

    def stmts(self, body: list[A.Stmt], env: dict[int, A.Literal]) -> list[A.Stmt]:
        out: list[A.Stmt] = []
        for st in body:
            out.extend(self.stmt(st, env))
        return out

    def stmt(self, st: A.Stmt, env: dict[int, A.Literal]) -> list[A.Stmt]:
        if isinstance(st, A.VarDecl):
            if st.init is not None:
                st.init = self.expr(st.init, env)
            _track(env, st.symbol, st.init)
            return [st]
        if isinstance(st, A.Assign):
            st.value = self.expr(st.value, env)
            root = _root_symbol(st.target)
            whole = isinstance(st.target, A.Name) and st.op == "="
            _track(env, root, st.value if whole else None)
            return [st]
        if isinstance(st, A.ExprStmt):
            st.expr = self.expr(st.expr, env)
            return [st]
        if isinstance(st, A.Return):
            if st.value is not None:
                st.value = self.expr(st.value, env)
            return [st]
        if isinstance(st, A.Block):
            st.body = self.stmts(st.body, env)
            return [st] if st.body else []
        if isinstance(st, A.If):
            st.cond = self.expr(st.cond, env)
            if isinstance(st.cond, A.Literal):
                self.changed = True
                taken = st.then if st.cond.value else st.other
                return self.stmt(_blk(taken), env) if taken is not None else []
            branches = [b for b in (st.then, st.other) if b is not None]
            st.then = _blk(st.then)
            st.then.body = self.stmts(st.then.body, dict(env))
            if st.other is not None:
                st.other = _blk(st.other)
                st.other.body = self.stmts(st.other.body, dict(env))
            for b in branches:
                _forget_assigned(env, b)
            return [st]
        if isinstance(st, A.For):
            _forget_assigned(env, st.body)
            env.pop(id(st.init.symbol), None)
            st.body = _blk(st.body)
            st.body.body = self.stmts(st.body.body, dict(env))
            _forget_assigned(env, st.body)
            return [st]
        raise TypeError(type(st).__name__)


def _root_symbol(target: A.Expr) -> A.Symbol | None:
    while isinstance(target, A.Member):
        target = target.obj
    return target.ref if isinstance(target, A.Name) else None


def _track(env: dict[int, A.Literal], sym: A.Symbol | None, value: A.Expr | None) -> None:
    if sym is None:
        return
    if sym.kind == "local" and isinstance(value, A.Literal) and not isinstance(value.value, str):
        env[id(sym)] = value
    else:
        env.pop(id(sym), None)


def _forget_assigned(env: dict[int, A.Literal], st: A.Stmt) -> None:
    for n in A.walk(st):
        if isinstance(n, A.Assign):
            sym = _root_symbol(n.target)
            if sym is not None:
                env.pop(id(sym), None)
        elif isinstance(n, A.VarDecl) and n.symbol is not None:
            env.pop(id(n.symbol), None)


# ------------------------------------------------------------------ inlining

class Inliner:
    def __init__(self) -> None:
        self.counter = itertools.count(1)

    def block(self, blk: A.Block) -> A.Block:
        out: list[A.Stmt] = []
        for st in blk.body:
            out.extend(self.stmt(st))
        return A.Block(out, span=blk.span)

    def stmt(self, st: A.Stmt) -> list[A.Stmt]:
        pre: list[A.Stmt] = []
        if isinstance(st, A.VarDecl):
            if st.init is not None:
                st.init = self.expr(st.init, pre)
            return pre + [st]
        if isinstance(st, A.Assign):
            st.value = self.expr(st.value, pre)
            return pre + [st]
        if isinstance(st, A.ExprStmt):
            e = self.expr(st.expr, pre)
            return pre + ([] if isinstance(e, (A.Name, A.Literal)) or e is None else
                          [A.ExprStmt(e, span=st.span)])
        if isinstance(st, A.Block):
            return [self.block(st)]
        if isinstance(st, A.If):
            st.cond = self.expr(st.cond, pre)
            st.then = self._as_block(st.then)
            st.other = self._as_block(st.other) if st.other is not None else None
            return pre + [st]
        if isinstance(st, A.For):
            st.body = self._as_block(st.body)
            return [st]
        if isinstance(st, A.Return):
            if st.value is not None:
                st.value = self.expr(st.value, pre)
            return pre + [st]
        raise TypeError(type(st).__name__)

    def _as_block(self, st: A.Stmt) -> A.Block:
        return self.block(st if isinstance(st, A.Block) else A.Block([st], span=st.span))

    def expr(self, e: A.Expr, pre: list[A.Stmt]) -> A.Expr:
        A.replace_children(e, lambda x: self.expr(x, pre))
        if isinstance(e, A.Call) and isinstance(e.ref, A.FunctionDecl):
            return self.inline_call(e, e.ref, pre)
        return e

    def inline_call(self, call: A.Call, fn: A.FunctionDecl, pre: list[A.Stmt]) -> A.Expr:
        n = next(self.counter)
        params, body = copy.deepcopy((fn.params, fn.body), {})
        aliases: dict[int, A.Expr] = {}
        for p, arg in zip(params, call.args):
            if p.is_output:
                aliases[id(p.symbol)] = arg
            else:
                sym = p.symbol
                sym.name = f"{fn.name}_{p.name}"
                pre.append(A.VarDecl(p.type_name, sym.name, arg, symbol=sym, span=call.span))
        if aliases:
            _substitute(body, aliases)
        ret_sym = None
        if fn.ret_type not in (None, Type.VOID):
            ret_sym = A.Symbol(f"{fn.name}_ret{n}", fn.ret_type, "local", Rate.SAMPLE, call.span)
            pre.append(A.VarDecl(fn.ret_type_name, ret_sym.name, None, symbol=ret_sym,
                                 span=call.span))
        done_sym = A.Symbol(f"{fn.name}_done{n}", Type.BOOL, "local", Rate.SAMPLE, call.span)
        lowered, needs_flag = _lower_returns(body.body, ret_sym, done_sym, top=True)
        if needs_flag:
            pre.append(A.VarDecl("bool", done_sym.name,
                                 A.Literal(False, type=Type.BOOL, rate=Rate.CONSTANT),
                                 symbol=done_sym, span=call.span))
        inner = self.block(A.Block(lowered, span=body.span))
        pre.extend(inner.body)
        if ret_sym is None:
            return A.Literal(0, type=Type.INT, rate=Rate.CONSTANT)
        return A.Name(ret_sym.name, ref=ret_sym, type=ret_sym.type, rate=Rate.SAMPLE,
                      span=call.span)


def lower_shader_returns(body: A.Block) -> A.Block:
    """``return;`` in the shader body ends the shader for the lanes taking it: a flag."""
    if not any(isinstance(n, A.Return) for n in A.walk(body)):
        return body
    done = A.Symbol("shader_done", Type.BOOL, "local", Rate.SAMPLE, body.span)
    lowered, needs_flag = _lower_returns(body.body, None, done, top=True)
    if needs_flag:
        lowered.insert(0, A.VarDecl("bool", done.name, A.Literal(False, type=Type.BOOL,
                                                                  rate=Rate.CONSTANT),
                                    symbol=done, span=body.span))
    return A.Block(lowered, span=body.span)


def _substitute(node: Any, aliases: dict[int, A.Expr]) -> None:
    """Replace Names of output parameters by (copies of) the caller's argument lvalues."""
    def swap(x: A.Node) -> A.Node:
        if isinstance(x, A.Name) and x.ref is not None and id(x.ref) in aliases:
            arg = aliases[id(x.ref)]
            return copy.deepcopy(arg, {id(s): s for s in _symbols(arg)})
        return x

    for n in list(A.walk(node)):
        A.replace_children(n, swap)


def _symbols(e: A.Expr) -> list[A.Symbol]:
    return [n.ref for n in A.walk(e) if isinstance(n, A.Name) and n.ref is not None]


def _contains_return(st: A.Stmt) -> bool:
    return any(isinstance(n, A.Return) for n in A.walk(st))


def _lower_returns(stmts: list[A.Stmt], ret: A.Symbol | None, done: A.Symbol,
                   top: bool) -> tuple[list[A.Stmt], bool]:
    """Rewrite ``return e`` as ``ret = e; done = true`` and guard what follows."""
    out: list[A.Stmt] = []
    needs_flag = False
    for i, st in enumerate(stmts):
        rest = stmts[i + 1:]
        if isinstance(st, A.Return):
            if st.value is not None and ret is not None:
                out.append(A.Assign(_name(ret), "=", st.value, span=st.span))
            if not (top and not rest):
                out.append(A.Assign(_name(done), "=", A.Literal(True, type=Type.BOOL,
                                    rate=Rate.CONSTANT), span=st.span))
                needs_flag = True
            return out, needs_flag
        if _contains_return(st):
            st2, _ = _lower_nested(st, ret, done)
            out.append(st2)
            needs_flag = True
            if rest:
                tail, _ = _lower_returns(rest, ret, done, top)
                cond = A.Unary("!", _name(done), type=Type.BOOL, rate=Rate.SAMPLE)
                out.append(A.If(cond, A.Block(tail), None, span=rest[0].span))
            return out, True
        out.append(st)
    return out, needs_flag


def _lower_nested(st: A.Stmt, ret: A.Symbol | None, done: A.Symbol) -> tuple[A.Stmt, bool]:
    if isinstance(st, A.Block):
        body, f = _lower_returns(st.body, ret, done, top=False)
        return A.Block(body, span=st.span), f
    if isinstance(st, A.If):
        then, _ = _lower_nested(st.then, ret, done)
        other = _lower_nested(st.other, ret, done)[0] if st.other is not None else None
        return A.If(st.cond, then, other, span=st.span), True
    if isinstance(st, A.For):
        body, _ = _lower_nested(st.body, ret, done)
        guard = A.If(A.Unary("!", _name(done), type=Type.BOOL, rate=Rate.SAMPLE), body, None)
        st.body = A.Block([guard])
        return st, True
    if isinstance(st, A.Return):
        out, _ = _lower_returns([st], ret, done, top=False)
        return A.Block(out, span=st.span), True
    return st, False


def _name(sym: A.Symbol) -> A.Name:
    return A.Name(sym.name, ref=sym, type=sym.type, rate=sym.rate, span=sym.span)


# ------------------------------------------------------------------ specialisation

def specialise(body: A.Block, sh: A.ShaderDecl, spec: Specialisation) -> None:
    """Turn non-interactive parameters and scene globals into literals, in place."""
    def value_of(sym: A.Symbol) -> Any:
        if sym.kind == "param" and sym.name not in spec.interactive and sym.name in spec.params:
            return spec.params[sym.name]
        if sym.kind == "global" and sym.rate == Rate.SCENE and sym.name in spec.scene:
            return spec.scene[sym.name]
        return None

    _replace_names(body, lambda n: _literal(value_of(n.ref), n) if n.ref is not None and
                   value_of(n.ref) is not None else None)


def _literal(v: Any, like: A.Expr) -> A.Literal:
    t = like.type
    if t is not None and t.is_triple:
        a = np.asarray(v, dtype=np.float64).reshape(-1)
        if a.size == 1:
            a = np.repeat(a, 3)
        val: Any = tuple(float(x) for x in a[:3])
    elif t == Type.INT:
        val = int(np.asarray(v).reshape(-1)[0])
    elif t == Type.BOOL:
        val = bool(np.asarray(v).reshape(-1)[0])
    elif t == Type.STRING:
        val = str(v)
    else:
        val = float(np.asarray(v).reshape(-1)[0])
    return A.Literal(val, type=t, rate=Rate.CONSTANT, span=like.span)


def _replace_names(node: A.Node, fn: Callable[[A.Name], A.Expr | None]) -> None:
    """Replace each Name that is read (not an assignment's whole target) by ``fn(name)``
    where that is not None."""
    def swap(x: A.Node) -> A.Node:
        return (fn(x) or x) if isinstance(x, A.Name) else x

    for n in list(A.walk(node)):
        if isinstance(n, A.Assign):
            n.value = swap(n.value)
        else:
            A.replace_children(n, swap)


# ------------------------------------------------------------------ folding

def fold_expr(e: A.Expr) -> A.Expr:
    """Fold constant subexpressions bottom-up."""
    A.replace_children(e, fold_expr)
    if isinstance(e, A.Literal) or isinstance(e, A.Name) and (e.ref is None or
                                                             e.ref.kind != "const"):
        return e
    lit = constant_literal(e)
    return lit if lit is not None else e


def fold_block(blk: A.Block) -> A.Block:
    out: list[A.Stmt] = []
    for st in blk.body:
        out.extend(_fold_stmt(st))
    return A.Block(out, span=blk.span)


def _fold_stmt(st: A.Stmt) -> list[A.Stmt]:
    if isinstance(st, A.VarDecl):
        if st.init is not None:
            st.init = fold_expr(st.init)
        return [st]
    if isinstance(st, A.Assign):
        st.value = fold_expr(st.value)
        return [st]
    if isinstance(st, A.ExprStmt):
        return [A.ExprStmt(fold_expr(st.expr), span=st.span)]
    if isinstance(st, A.Block):
        return [fold_block(st)]
    if isinstance(st, A.If):
        st.cond = fold_expr(st.cond)
        then = fold_block(_blk(st.then))
        other = fold_block(_blk(st.other)) if st.other is not None else None
        if isinstance(st.cond, A.Literal):
            taken = then if st.cond.value else other
            return [taken] if taken is not None else []
        st.then, st.other = then, other
        return [st]
    if isinstance(st, A.For):
        st.body = fold_block(_blk(st.body))
        return [st] if st.trip_count != 0 else []
    if isinstance(st, A.Return):
        if st.value is not None:
            st.value = fold_expr(st.value)
        return [st]
    raise TypeError(type(st).__name__)


def _blk(st: A.Stmt) -> A.Block:
    return st if isinstance(st, A.Block) else A.Block([st], span=st.span)


# ------------------------------------------------------------------ dead code

def dead_code(body: A.Block) -> A.Block:
    """Remove locals that are never read (iterating until nothing changes)."""
    while True:
        # every Name is a read but the whole target of a plain assignment (``c.r = x``
        # still needs c's other components; ``c += x`` reads c)
        written = {id(n.target) for n in A.walk(body) if isinstance(n, A.Assign) and n.op == "="}
        read = {id(n.ref) for n in A.walk(body)
                if isinstance(n, A.Name) and n.ref is not None and id(n) not in written}
        changed = False

        def live(st: A.Stmt) -> bool:
            nonlocal changed
            sym = None
            if isinstance(st, A.VarDecl):
                sym = st.symbol
            elif isinstance(st, A.Assign):
                root = st.target
                while isinstance(root, A.Member):
                    root = root.obj
                sym = root.ref if isinstance(root, A.Name) else None
            if sym is not None and sym.kind == "local" and id(sym) not in read:
                changed = True
                return False
            return True

        body = _filter(body, live)
        if not changed:
            return body


def _filter(blk: A.Block, keep: Callable[[A.Stmt], bool]) -> A.Block:
    out: list[A.Stmt] = []
    for st in blk.body:
        if not keep(st):
            continue
        if isinstance(st, A.Block):
            inner = _filter(st, keep)
            if inner.body:
                out.append(inner)
        elif isinstance(st, A.If):
            st.then = _filter(_blk(st.then), keep)
            st.other = _filter(_blk(st.other), keep) if st.other is not None else None
            if st.then.body or (st.other is not None and st.other.body):
                out.append(st)
        elif isinstance(st, A.For):
            st.body = _filter(_blk(st.body), keep)
            if st.body.body:
                out.append(st)
        else:
            out.append(st)
    return A.Block(out, span=blk.span)


def hoist_per_beam(body: A.Block, rates: Mapping[int, Rate]) -> tuple[list[A.VarDecl], A.Block]:
    """Split off the render kernel's per-beam pre-pass: the top-level declarations of
    locals that hold one value per beam (rate <= BEAM), are never assigned again, read
    only per-beam and per-scene values and other hoisted locals, and call a builtin (so
    that loading the value beats recomputing it). ``rates``: ``analysis.value_rates(body)``.
    Returns them, in order, and the rest."""
    assigned = {id(sym) for n in A.walk(body) if isinstance(n, A.Assign)
                and (sym := _root_symbol(n.target)) is not None}
    hoisted: set[int] = set()
    pre: list[A.VarDecl] = []
    rest: list[A.Stmt] = []
    for st in body.body:
        sym = st.symbol if isinstance(st, A.VarDecl) else None
        if (sym is not None and st.init is not None and sym.kind == "local"
                and rates.get(id(sym), Rate.SAMPLE) <= Rate.BEAM and id(sym) not in assigned
                and _per_beam(st.init, hoisted)
                and any(isinstance(n, A.Call) for n in A.walk(st.init))):
            hoisted.add(id(sym))
            pre.append(st)
        else:
            rest.append(st)
    return pre, A.Block(rest, span=body.span)


def _per_beam(e: A.Expr, hoisted: set[int]) -> bool:
    for n in A.walk(e):
        if isinstance(n, A.Name):
            s = n.ref
            if s is None or s.kind == "output":
                return False
            if s.kind in ("local", "outparam"):
                if id(s) not in hoisted:
                    return False
            elif s.kind != "const" and s.rate > Rate.BEAM:
                return False
    return True
