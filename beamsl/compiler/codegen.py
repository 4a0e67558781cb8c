"""OpenCL C code generation from the optimised shader body.

The kernel shades a block of ``BSL_LANES`` pixels (4x4 at 16 lanes) per work-item.  Every
value is either *uniform* (per scene or per beam: a scalar) or *varying* (per pixel: a
``vfloat``/``vint`` of lanes).  Colours and vectors are split into three components.
An ``if`` on a varying condition runs both branches under lane masks, like the
interpreter, and is skipped when no lane takes it.
"""
from __future__ import annotations

import numpy as np
from dataclasses import dataclass, field
from typing import Any, Mapping

from ..base.diagnostics import CompileError, Diagnostic, Span
from ..base.paths import RUNTIME_DIR
from ..lang import ast as A
from ..lang import builtins as bi
from ..lang import ops
from ..lang.semantics import LUMA
from ..lang.shader_kinds import ShaderKind
from ..lang.types import Rate, Type
from .analysis import constant_literal
from .c_text import c_comment_text


@dataclass
class V:
    """A generated value: one C expression per component, and whether it has lanes."""

    comps: list[str]
    vec: bool
    type: Type


@dataclass
class KernelInterface:
    """What the host must pass: names of scalar arguments in order, with their source."""

    scalar_args: list[tuple[str, str, str]] = field(default_factory=list)  # (c type, c name, key)
    attributes: list[str] = field(default_factory=list)
    textures: list[str] = field(default_factory=list)
    runtime_files: list[str] = field(default_factory=list)
    globals_read: list[str] = field(default_factory=list)


def flit(x: float) -> str:
    """A float32 literal that round-trips; beyond the float32 range, +-INFINITY."""
    with np.errstate(over="ignore"):
        f = float(np.float32(x))
    if f != f:
        return "NAN"
    if f in (float("inf"), float("-inf")):
        return "INFINITY" if f > 0 else "(-INFINITY)"
    s = str(np.float32(f))
    if "e" not in s and "." not in s:
        s += ".0"
    return f"{s}f" if not s.startswith("-") else f"({s}f)"


# a global's C expression per component, and whether it varies per lane
GlobalC = tuple[tuple[str, ...], bool]


def output_c_names(name: str, t: Type) -> list[str]:
    """The kernel's variables holding output ``name``, one per component."""
    return [f"o_{name}_{c}" for c in "rgb"] if t.is_triple else [f"o_{name}"]


class CodeGen:
    def __init__(self, body: A.Block, shader: A.ShaderDecl, kind: ShaderKind,
                 rates: Mapping[int, Rate], globals_c: Mapping[str, GlobalC],
                 texture_index: dict[str, tuple[int, int, int]] | None = None) -> None:
        """``rates``: ``analysis.value_rates(body)``, the rate of each local; ``globals_c``:
        how the kernel that runs the shader spells the globals it computes itself (any
        other global is a scene value, passed as an argument)."""
        self.body = body
        self.shader = shader
        self.kind = kind
        self.rates = rates
        self.globals_c = globals_c
        self.lines: list[str] = []
        self.indent = 2
        self.tmp = 0
        self.names: dict[int, list[str]] = {}
        self.used_names: set[str] = set()
        self.iface = KernelInterface()
        self.texture_index = texture_index or {}
        self.mask: str | None = None  # current varying lane mask
        self.runtime: set[str] = set()

    # ------------------------------------------------------------ naming
    def fresh(self, base: str) -> str:
        base = "".join(c if c.isalnum() or c == "_" else "_" for c in base) or "t"
        name = f"{base}"
        i = 1
        while name in self.used_names or name in ("s", "b", "k", "acc"):
            i += 1
            name = f"{base}_{i}"
        self.used_names.add(name)
        return name

    def temp(self) -> str:
        self.tmp += 1
        return f"t{self.tmp}"

    def emit(self, line: str) -> None:
        self.lines.append("    " * self.indent + line)

    def ctype(self, t: Type, vec: bool) -> str:
        if t in (Type.INT, Type.BOOL):
            return "vint" if vec else "int"
        return "vfloat" if vec else "float"

    # ------------------------------------------------------------ values
    def bcast(self, v: V) -> V:
        if v.vec:
            return v
        if v.type in (Type.INT, Type.BOOL):
            if v.type == Type.BOOL:
                return V([f"BSL_MASK({c})" for c in v.comps], True, v.type)
            return V([f"VI({c})" for c in v.comps], True, v.type)
        return V([f"VF({c})" for c in v.comps], True, v.type)

    def bind(self, v: V, hint: str = "") -> V:
        """Store non-trivial component expressions in temporaries."""
        out = []
        for c in v.comps:
            if _trivial(c):
                out.append(c)
            else:
                t = self.temp()
                self.emit(f"const {self.ctype(v.type, v.vec)} {t} = {c};")
                out.append(t)
        return V(out, v.vec, v.type)

    # ------------------------------------------------------------ expressions
    def expr(self, e: A.Expr) -> V:
        return getattr(self, "x_" + type(e).__name__)(e)

    def x_Literal(self, e: A.Literal) -> V:
        t = e.type
        if isinstance(e.value, tuple):
            return V([flit(x) for x in e.value], False, t)
        if t == Type.FLOAT:
            return V([flit(e.value)], False, t)
        if t == Type.INT:
            return V([int_literal(int(e.value), e.span)], False, t)
        if t == Type.BOOL:
            return V(["1" if e.value else "0"], False, t)
        # strings name textures and spline bases, which tex() and spline() resolve here in
        # the generator: no string value ever becomes C
        raise CompileError([Diagnostic("error", "E204", "a string value has no OpenCL form",
                                       e.span)])

    def x_Name(self, e: A.Name) -> V:
        sym = e.ref
        n = 3 if sym.type.is_triple else 1
        if sym.kind == "const":
            lit = constant_literal(e)
            assert lit is not None, "the checker folds every constant"
            return self.x_Literal(lit)
        if sym.kind == "global":
            return self.global_value(sym.name, sym.type)
        if sym.kind == "output":
            return V(output_c_names(sym.name, sym.type), True, sym.type)
        if sym.kind == "param":
            key = f"param:{sym.name}"
            base = f"p_{sym.name}"
            return self.scalar_arg(key, base, sym.type)
        if sym.kind == "attribute":
            if sym.name not in self.iface.attributes:
                self.iface.attributes.append(sym.name)
            comps = [f"a_{sym.name}"] if n == 1 else [f"a_{sym.name}_{c}" for c in "xyz"]
            if sym.type == Type.INT:
                # beam data are floats: truncate and saturate, as int(float) does (a plain
                # C cast of an out-of-range float is undefined)
                comps = [f"bsl_ftoi_s(a_{sym.name})"]
            return V(comps, False, sym.type)
        names = self.local_names(sym)
        return V(names, self.is_vec(sym), sym.type)

    def scalar_arg(self, key: str, base: str, t: Type) -> V:
        n = 3 if t.is_triple else 1
        names = [base] if n == 1 else [f"{base}_{c}" for c in "xyz"]
        ct = "int" if t in (Type.INT, Type.BOOL) else "float"
        for i, nm in enumerate(names):
            k = key if n == 1 else f"{key}[{i}]"
            if all(a[1] != nm for a in self.iface.scalar_args):
                self.iface.scalar_args.append((ct, nm, k))
        return V(names, False, t)

    def global_value(self, name: str, t: Type) -> V:
        if name not in self.iface.globals_read:
            self.iface.globals_read.append(name)
        if name in self.globals_c:
            comps, varying = self.globals_c[name]
            return V(list(comps), varying, t)
        return self.scalar_arg(f"scene:{name}", f"g_{name}", t)

    def local_names(self, sym: A.Symbol) -> list[str]:
        if id(sym) not in self.names:
            # the prefix keeps shader names clear of OpenCL keywords, builtins, macros
            # and the render kernel's own variables
            base = self.fresh(f"l_{sym.name}")
            self.names[id(sym)] = ([base] if not sym.type.is_triple else
                                   [f"{base}_{c}" for c in ("rgb" if sym.type == Type.COLOR
                                                            else "xyz")])
        return self.names[id(sym)]

    def is_vec(self, sym: A.Symbol) -> bool:
        return self.rates.get(id(sym), Rate.SAMPLE) >= Rate.SAMPLE

    def x_Unary(self, e: A.Unary) -> V:
        return self.operator(ops.UNARY[e.op], e.operand.type, e.type, [self.expr(e.operand)])

    def to_mask(self, a: V) -> V:
        """A bool-valued V: 0/1 for scalars, 0/-1 for lanes."""
        if a.type == Type.BOOL:
            return a
        zero = "0" if a.type == Type.INT else "0.0f"
        return V([f"({a.comps[0]} != {zero})"], a.vec, Type.BOOL)

    def x_Binary(self, e: A.Binary) -> V:
        return self.operator(ops.BINARY[e.op], e.left.type, e.type,
                             [self.expr(e.left), self.expr(e.right)])

    # ------------------------------------------------------------ operators (ops table)
    def operator(self, op: ops.Op, t: Type, result: Type, args: list[V]) -> V:
        """``op`` applied to generated values; ``t`` is the operands' type after the
        checker's conversions (the left one's, for && and ||)."""
        return getattr(self, op.codegen_method)(op, t, result, args)

    def spell(self, spelling: str, args: list[V], vec: bool) -> str:
        """One component: a runtime call (``_s``/``_v``) or the format string filled in."""
        if bi.is_runtime_function(spelling):
            return self.call_rt(spelling, args, vec)
        return spelling.format(*(a.comps[0] for a in args))

    def op_arithmetic(self, op: ops.Op, t: Type, result: Type, args: list[V]) -> V:
        """Component by component; a scalar operand of a triple is spread."""
        vec = any(a.vec for a in args)
        by_uniform = len(args) == 2 and args[0].vec and not args[1].vec
        spelling = op.spelling(t, vec, by_uniform)
        n = max(len(a.comps) for a in args)
        comps = [_spread(a.comps, n) for a in args]
        return V([self.spell(spelling, [V([c[i]], a.vec, a.type) for a, c in zip(args, comps)],
                             vec) for i in range(n)], vec, result)

    def op_comparison(self, op: ops.Op, t: Type, result: Type, args: list[V]) -> V:
        """Triples compare component by component, joined by ``op.combine``."""
        a, b = args
        vec = a.vec or b.vec
        if a.type == Type.BOOL and vec:
            a, b = self.bcast(a), self.bcast(b)
        spelling = op.spelling(t, vec)
        parts = [self.spell(spelling, [V([x], a.vec, a.type), V([y], b.vec, b.type)], vec)
                 for x, y in zip(a.comps, _spread(b.comps, len(a.comps)))]
        if len(parts) == 3:
            assert op.combine is not None, f"'{op.symbol}' of triples needs a combine"
            return V(["(" + op.combine.join(parts) + ")"], vec, Type.BOOL)
        return V(parts, vec, Type.BOOL)

    def op_logical(self, op: ops.Op, t: Type, result: Type, args: list[V]) -> V:
        """On masks: 0/1 for scalars, 0/-1 for lanes."""
        masks = [self.to_mask(a) for a in args]
        vec = any(m.vec for m in masks)
        if vec:
            masks = [self.bcast(m) for m in masks]
        return V([self.spell(op.spelling(t, vec), masks, vec)], vec, Type.BOOL)

    def call_rt(self, fn: str, args: list[V], vec: bool) -> str:
        if vec:
            args = [self.bcast(x) for x in args]
        return f"{fn}{'_v' if vec else '_s'}({', '.join(x.comps[0] for x in args)})"

    def x_Ternary(self, e: A.Ternary) -> V:
        c = self.to_mask(self.expr(e.cond))
        a, b = self.expr(e.then), self.expr(e.other)
        vec = c.vec or a.vec or b.vec
        if not vec:
            return V([f"({c.comps[0]} ? {x} : {y})" for x, y in zip(a.comps, b.comps)],
                     False, e.type)
        c, a, b = self.bind(self.bcast(c)), self.bcast(a), self.bcast(b)
        return V([f"select({y}, {x}, {c.comps[0]})" for x, y in zip(a.comps, b.comps)],
                 True, e.type)

    def x_Construct(self, e: A.Construct) -> V:
        args = [self.expr(a) for a in e.args]
        t = e.target
        if t.is_triple:
            if len(args) == 3:
                vec = any(a.vec for a in args)
                if vec:
                    args = [self.bcast(a) for a in args]
                return V([a.comps[0] for a in args], vec, t)
            a = args[0]
            if a.type.is_triple:
                return V(a.comps, a.vec, t)
            a = self.convert(a, Type.FLOAT)
            a = self.bind(a)
            return V(a.comps * 3, a.vec, t)
        a = args[0]
        if a.type.is_triple:
            a = V(a.comps[:1], a.vec, Type.FLOAT)
        return self.convert(a, t)

    def convert(self, a: V, t: Type) -> V:
        src = a.type
        c = a.comps[0]
        if src == t:
            return a
        if t == Type.BOOL:
            return self.to_mask(a)
        if t == Type.INT:
            if src == Type.BOOL:
                return V([f"BSL_MASK_TO_INT({c})" if a.vec else c], a.vec, t)
            return V([f"bsl_ftoi_v({c})" if a.vec else f"bsl_ftoi_s({c})"], a.vec, t)
        if t == Type.FLOAT:
            if src == Type.BOOL:
                c = f"BSL_MASK_TO_INT({c})" if a.vec else c
            return V([f"BSL_CONVERT_VFLOAT({c})" if a.vec else f"((float)({c}))"], a.vec, t)
        raise TypeError(f"{src} -> {t}")

    def x_Member(self, e: A.Member) -> V:
        a = self.expr(e.obj)
        return V([a.comps[e.index]], a.vec, Type.FLOAT)

    # ------------------------------------------------------------ builtins (builtins table)
    def x_Call(self, e: A.Call) -> V:
        ov = e.ref
        # a string argument (texture name, spline basis) is read from the AST, not lowered
        args = [self.expr(a) if a.type != Type.STRING else V([], False, Type.STRING)
                for a in e.args]
        if ov.runtime:
            self.runtime.add(ov.runtime)
        lower = getattr(self, "call_" + ov.lowering, None)
        if lower is None:
            raise CompileError([Diagnostic("error", "E200", f"no OpenCL lowering for "
                                           f"'{e.name}'", e.span)])
        return lower(e, ov, args)

    def lanes_of(self, args: list[V]) -> tuple[bool, list[V]]:
        """Whether any argument has lanes, and the arguments broadcast to match."""
        vec = any(a.vec for a in args)
        return vec, [self.bcast(a) for a in args] if vec else args

    def suffixed(self, ov: bi.Overload, vec: bool) -> str:
        return ov.cl + (("_v" if vec else "_s") if bi.is_runtime_function(ov.cl) else "")

    def call_componentwise(self, e: A.Call, ov: bi.Overload, args: list[V]) -> V:
        vec, args = self.lanes_of(args)
        name = self.suffixed(ov, vec)
        n = 3 if ov.ret.is_triple else 1
        return V([f"{name}({', '.join(_spread(a.comps, n)[i] for a in args)})"
                  for i in range(n)], vec, ov.ret)

    def call_call(self, e: A.Call, ov: bi.Overload, args: list[V]) -> V:
        vec, args = self.lanes_of(args)
        flat = [c for a in args for c in a.comps]
        return V([f"{self.suffixed(ov, vec)}({', '.join(flat)})"], vec, ov.ret)

    def call_iabs(self, e: A.Call, ov: bi.Overload, args: list[V]) -> V:
        # OpenCL's abs(int) is unsigned; reinterpret so abs(INT_MIN) stays INT_MIN
        vec, args = self.lanes_of(args)
        cast = "BSL_AS_VINT" if vec else "as_int"
        return V([f"{cast}({ov.cl}({args[0].comps[0]}))"], vec, Type.INT)

    def bound(self, args: list[V]) -> tuple[bool, list[V]]:
        """``lanes_of``, each component in a temporary: the lowering uses it more than once."""
        vec, args = self.lanes_of(args)
        return vec, [self.bind(a) for a in args]

    def call_dot(self, e: A.Call, ov: bi.Overload, args: list[V]) -> V:
        vec, (a, b) = self.bound(args)
        return V([_dot(a.comps, b.comps)], vec, Type.FLOAT)

    def call_length(self, e: A.Call, ov: bi.Overload, args: list[V]) -> V:
        vec, (a,) = self.bound(args)
        return V([f"sqrt({_dot(a.comps, a.comps)})"], vec, Type.FLOAT)

    def call_distance(self, e: A.Call, ov: bi.Overload, args: list[V]) -> V:
        vec, (a, b) = self.bound(args)
        d = self.bind(V([f"({x} - {y})" for x, y in zip(a.comps, b.comps)], vec, Type.VECTOR))
        return V([f"sqrt({_dot(d.comps, d.comps)})"], vec, Type.FLOAT)

    def call_normalize(self, e: A.Call, ov: bi.Overload, args: list[V]) -> V:
        vec, (a,) = self.bound(args)
        n = self.bind(V([f"sqrt({_dot(a.comps, a.comps)})"], vec, Type.FLOAT))
        return V([self.call_rt(ov.cl, [V([x], vec, Type.FLOAT), n], vec) for x in a.comps],
                 vec, Type.VECTOR)

    def call_cross(self, e: A.Call, ov: bi.Overload, args: list[V]) -> V:
        vec, (a, b) = self.bound(args)
        x, y = a.comps, b.comps
        return V([f"({x[1]} * {y[2]} - {x[2]} * {y[1]})", f"({x[2]} * {y[0]} - {x[0]} * {y[2]})",
                  f"({x[0]} * {y[1]} - {x[1]} * {y[0]})"], vec, Type.VECTOR)

    def call_luminance(self, e: A.Call, ov: bi.Overload, args: list[V]) -> V:
        vec, (c,) = self.bound(args)
        return V(["(" + " + ".join(f"{flit(w)} * {x}" for w, x in zip(LUMA, c.comps)) + ")"],
                 vec, Type.FLOAT)

    def call_tex(self, e: A.Call, ov: bi.Overload, args: list[V]) -> V:
        name_expr = e.args[0]
        name = name_expr.value if isinstance(name_expr, A.Literal) else None
        if name is None:
            raise CompileError([Diagnostic("error", "E201", "texture name must be known when "
                                           "compiling (bind the string parameter)", e.span)])
        if name not in self.iface.textures:
            self.iface.textures.append(name)
        idx = self.iface.textures.index(name)
        s = args[1]
        vec = s.vec
        out = [self.fresh(f"tex{idx}_{c}") for c in "rgb"]
        ct = "vfloat" if vec else "float"
        self.emit(f"{ct} {out[0]}, {out[1]}, {out[2]};")
        off, width, wrap = (f"tex_off[{idx}]", f"tex_width[{idx}]", f"tex_wrap[{idx}]")
        self.emit(f"{ov.cl}{'_v' if vec else '_s'}(texels, {off}, {width}, {wrap}, {s.comps[0]}, "
                  f"&{out[0]}, &{out[1]}, &{out[2]});")
        return V(out, vec, Type.COLOR)

    def call_spline(self, e: A.Call, ov: bi.Overload, args: list[V]) -> V:
        from ..lang.spline import BASES
        basis = e.args[0].value if isinstance(e.args[0], A.Literal) else None
        if basis is None:
            raise CompileError([Diagnostic("error", "E201", "spline basis must be known when "
                                           "compiling", e.span)])
        t = args[1]
        knots = args[2:]
        if any(k.vec for k in knots):
            raise CompileError([Diagnostic("error", "E202", "the OpenCL backend needs spline "
                                           "knots that do not vary per pixel", e.span)])
        ncomp = 3 if e.type.is_triple else 1
        out = []
        for c in range(ncomp):
            arr = self.fresh("knots")
            vals = ", ".join(k.comps[c] for k in knots)
            self.emit(f"const float {arr}[{len(knots)}] = {{{vals}}};")
            out.append(f"{ov.cl}{'_v' if t.vec else '_s'}({BASES[basis]}, {t.comps[0]}, "
                       f"{arr}, {len(knots)})")
        return V(out, t.vec, e.type)

    # ------------------------------------------------------------ statements
    def block(self, blk: A.Block) -> None:
        for st in blk.body:
            self.stmt(st)

    def comment(self, st: A.Stmt) -> None:
        sp = st.span
        if sp.line > 0:
            self.emit(f"// {c_comment_text(sp.file.rsplit('/', 1)[-1])}:{sp.line}")

    def stmt(self, st: A.Stmt) -> None:
        if isinstance(st, A.VarDecl):
            self.comment(st)
            sym = st.symbol
            vec = self.is_vec(sym)
            names = self.local_names(sym)
            ct = self.ctype(sym.type, vec)
            if st.init is not None:
                v = self.expr(st.init)
                v = self.bcast(v) if vec else v
                if self.mask is None or not vec:
                    for nm, c in zip(names, _spread(v.comps, len(names))):
                        self.emit(f"{ct} {nm} = {c};")
                    return
                for nm, c in zip(names, _spread(v.comps, len(names))):
                    self.emit(f"{ct} {nm} = {c};")
            else:
                zero = "0" if sym.type in (Type.INT, Type.BOOL) else "0.0f"
                zero = f"(({ct})({zero}))"
                for nm in names:
                    self.emit(f"{ct} {nm} = {zero};")
        elif isinstance(st, A.Assign):
            self.comment(st)
            self.assign(st)
        elif isinstance(st, A.ExprStmt):
            self.expr(st.expr)
        elif isinstance(st, A.Block):
            self.block(st)
        elif isinstance(st, A.If):
            self.comment(st)
            c = self.to_mask(self.expr(st.cond))
            if not c.vec:
                self.emit(f"if ({c.comps[0]}) {{")
                self.nested(st.then)
                if st.other is not None:
                    self.emit("} else {")
                    self.nested(st.other)
                self.emit("}")
                return
            cm = self.bind(c).comps[0]
            outer = self.mask
            for branch, m in ((st.then, cm), (st.other, f"BSL_NOT({cm})")):
                if branch is None:
                    continue
                mname = self.fresh("mask")
                full = m if outer is None else f"({outer} & {m})"
                self.emit(f"const vint {mname} = {full};")
                self.emit(f"if (BSL_ANY({mname})) {{")
                self.mask = mname
                self.nested(branch)
                self.mask = outer
                self.emit("}")
        elif isinstance(st, A.For):
            self.for_loop(st)
        elif isinstance(st, A.Return):
            raise CompileError([Diagnostic("error", "E203", "return left after inlining",
                                           st.span)])

    def for_loop(self, st: A.For) -> None:
        """The loop runs the checker's trip count (``A.For.trip_count``), as the
        interpreter does; the counter ``i = start + k * step`` is formed in uint, so no
        step, the last one included, can overflow (and hang on) a C int."""
        if st.trip_count < 0:
            raise CompileError([Diagnostic("error", "E205", "loop without a checked trip "
                                           "count", st.span)])
        self.comment(st)
        var = self.local_names(st.init.symbol)[0]
        start = self.expr(st.init.init)
        step = self.expr(st.step.value)
        if start.type != Type.INT or step.type != Type.INT or start.vec or step.vec:
            raise CompileError([Diagnostic("error", "E205", "loop start and step must be "
                                           "uniform ints", st.span)])
        k = self.fresh("trip")
        sign = "+" if st.step.op == "+=" else "-"
        self.emit(f"for (int {k} = 0; {k} < {st.trip_count}; ++{k}) {{")
        self.indent += 1
        self.emit(f"const int {var} = as_int(as_uint({start.comps[0]}) {sign} "
                  f"(uint){k} * as_uint({step.comps[0]}));")
        self.indent -= 1
        self.nested(st.body)
        self.emit("}")

    def nested(self, st: A.Stmt) -> None:
        self.indent += 1
        self.stmt(st) if not isinstance(st, A.Block) else self.block(st)
        self.indent -= 1

    def assign(self, st: A.Assign) -> None:
        target = st.target
        value = self.expr(st.value)
        if st.op != "=":
            value = self.operator(ops.BINARY[st.op[0]], target.type, target.type,
                                  [self.expr(target), value])
        if isinstance(target, A.Member):
            base = self.expr(target.obj)
            names = [base.comps[target.index]]
            vec = base.vec
        else:
            base = self.expr(target)
            names = base.comps
            vec = base.vec
        if vec:
            value = self.bcast(value)
        comps = _spread(value.comps, len(names))
        if self.mask is not None and vec:
            value = self.bind(V(comps, value.vec, value.type))
            for nm, c in zip(names, value.comps):
                self.emit(f"{nm} = select({nm}, {c}, {self.mask});")
        else:
            for nm, c in zip(names, comps):
                self.emit(f"{nm} = {c};")


def int_literal(x: int, span: Span | None = None) -> str:
    """A C expression of type int with value ``x`` (an int32): INT_MIN is spelled
    ``(-2147483647 - 1)``, since ``-2147483648`` is the negation of a long in C."""
    if not -2 ** 31 <= x < 2 ** 31:
        raise CompileError([Diagnostic("error", "E206", f"int constant {x} is outside the "
                                       "32-bit range", span)])
    if x == -2 ** 31:
        return "(-2147483647 - 1)"
    return str(x) if x >= 0 else f"({x})"


def _trivial(c: str) -> bool:
    return c.replace("_", "").replace(".", "").isalnum() or c.endswith("f") and \
        c.lstrip("(-").rstrip(")").replace(".", "").replace("e", "").replace("-", "").replace(
            "+", "").rstrip("f").isdigit()


def _spread(comps: list[str], n: int) -> list[str]:
    return comps * n if len(comps) == 1 and n == 3 else comps


def _dot(a: list[str], b: list[str]) -> str:
    return "(" + " + ".join(f"{x} * {y}" for x, y in zip(a, b)) + ")"


def read_runtime(name: str) -> str:
    return (RUNTIME_DIR / name).read_text()
