"""The type checker: resolves names and overloads, annotates types and rates, proves
loop bounds, and lowers the shader's outputs (inserting physically-based defaults).

Errors use codes E100-E199 and warnings W001-W099 (see ``CHECK_CODES``).
"""
from __future__ import annotations

import difflib
from dataclasses import dataclass, field
from typing import Any, Iterator

from ..base.diagnostics import DiagnosticSink, Note, Span
from . import ast as A
from . import builtins as bi
from . import ops
from .fold import FoldError, fold, python_value
from .shader_kinds import BUILTIN_CONSTANTS, SHADER_KINDS, ShaderKind
from .types import COMPONENTS, TYPE_NAMES, Rate, Type, arithmetic_result, can_promote

MAX_TRIP_COUNT = 65536  # per loop, and for the product of nested loops
MAX_CALL_DEPTH = 32  # functions calling functions; inlining and the interpreter recurse

CHECK_CODES: dict[str, str] = {
    "E100": "unknown name",
    "E101": "unknown function",
    "E102": "no overload matches the arguments",
    "E103": "ambiguous overload",
    "E104": "type mismatch",
    "E105": "invalid operands to a binary operator",
    "E106": "invalid operand to a unary operator",
    "E107": "condition is not bool, int or float",
    "E108": "cannot assign to this",
    "E109": "redefinition",
    "E110": "wrong number of arguments",
    "E111": "unknown component",
    "E112": "loop bounds are not compile-time constants",
    "E113": "loop runs too many iterations",
    "E114": "loop variable modified in the loop body",
    "E115": "recursive call",
    "E116": "missing or mistyped return",
    "E117": "return where none is allowed",
    "E118": "no shader, or more than one",
    "E119": "bad parameter default",
    "E120": "bad metadata",
    "E121": "strings are names only",
    "E122": "bad resource argument (texture name, spline basis or knots)",
    "E123": "output argument is not assignable",
    "E125": "void value used",
    "E126": "component index out of range or not constant",
    "E127": "call with output arguments inside ?:, && or ||",
    "E128": "function calls nest too deeply",
    "E129": "one variable passed to two output arguments",
    "W001": "unused local variable",
    "W002": "unused shader parameter",
    "W004": "declaration shadows a global or parameter",
    "W007": "the override output (radiance) is written, so the factors (ft, fb, ...) do nothing",
    "W008": "unreachable code after return",
}


@dataclass
class Scope:
    names: dict[str, A.Symbol] = field(default_factory=dict)
    parent: "Scope | None" = None

    def find(self, name: str) -> A.Symbol | None:
        s: Scope | None = self
        while s is not None:
            if name in s.names:
                return s.names[name]
            s = s.parent
        return None

    def all_names(self) -> Iterator[str]:
        s: Scope | None = self
        while s is not None:
            yield from s.names
            s = s.parent


@dataclass
class FuncCtx:
    decl: A.FunctionDecl | None  # None: the shader body
    loop_vars: list[A.Symbol] = field(default_factory=list)
    calls: set[str] = field(default_factory=set)
    # what this body uses; a program's totals count only the functions it calls
    globals: set[str] = field(default_factory=set)
    builtins: set[str] = field(default_factory=set)
    textures: list[str] = field(default_factory=list)


@dataclass
class CheckResult:
    """What the checker learnt, beyond the annotations it wrote into the AST."""

    kind: ShaderKind
    textures: list[str] = field(default_factory=list)
    builtins_used: list[str] = field(default_factory=list)
    functions_used: list[str] = field(default_factory=list)
    globals_used: list[str] = field(default_factory=list)
    writes_override: bool = False  # the body writes the kind's override output


def _type_of(name: str) -> Type | None:
    return TYPE_NAMES.get(name)


class Checker:
    def __init__(self, program: A.Program, sink: DiagnosticSink) -> None:
        self.program = program
        self.sink = sink
        self.functions: dict[str, A.FunctionDecl] = {}
        self.root = Scope()
        self.scope = self.root
        self.ctx = FuncCtx(None)
        self.kind: ShaderKind = SHADER_KINDS["shader"]
        self.used_symbols: set[int] = set()
        self.bodies: dict[str, FuncCtx] = {"<params>": self.ctx}
        self.call_graph: dict[str, set[str]] = {}
        self.cond_depth = 0  # inside ?:, && or ||
        self.shader: A.ShaderDecl | None = None

    # ------------------------------------------------------------ entry point
    def run(self) -> CheckResult | None:
        shaders = [it for it in self.program.items if isinstance(it, A.ShaderDecl)]
        if not shaders:
            self.sink.error("E118", "no shader found: a file must define "
                            "'shader NAME(...) { ... }'",
                            Span(self.program.main_file, 1, 1, 1, 1))
            return None
        for extra in shaders[1:]:
            self.sink.error("E118", f"more than one shader: '{extra.name}'", extra.span,
                            [Note(f"first shader '{shaders[0].name}' is here", shaders[0].span)])
        self.shader = shaders[0]
        kind = SHADER_KINDS.get(self.shader.kind)
        if kind is None:
            self.sink.error("E118", f"unknown shader kind '{self.shader.kind}'", self.shader.span)
            return None
        self.kind = kind
        self._declare_builtins()
        for it in self.program.items:
            if isinstance(it, A.ConstDecl):
                self._const(it)
            elif isinstance(it, A.FunctionDecl):
                self._declare_function(it)
        shader_scope = self._shader_params(self.shader)
        for fn in self.program.functions:
            self._function_body(fn, shader_scope)
        self._check_recursion()
        self._shader_body(self.shader, shader_scope)
        self._mark_used_functions()
        used = [self.bodies[n] for n in ("<params>", "<shader>", *(
            f.name for f in self.program.functions if f.used)) if n in self.bodies]
        return CheckResult(
            kind=kind, textures=list(dict.fromkeys(t for c in used for t in c.textures)),
            builtins_used=sorted(set().union(*(c.builtins for c in used))),
            functions_used=[f.name for f in self.program.functions if f.used],
            globals_used=sorted(set().union(*(c.globals for c in used))),
            writes_override=kind.overridden(self.shader.outputs_written))

    # ------------------------------------------------------------ declarations
    def _declare_builtins(self) -> None:
        for name, (t, value) in BUILTIN_CONSTANTS.items():
            self.root.names[name] = A.Symbol(name, t, "const", Rate.CONSTANT, value=value)

    def _declare(self, sym: A.Symbol, scope: Scope | None = None) -> None:
        scope = scope or self.scope
        prev = scope.names.get(sym.name)
        if prev is not None:
            notes = [Note("previously declared here", prev.span)] if prev.span.line else []
            self.sink.error("E109", f"redefinition of '{sym.name}'", sym.span, notes)
            return
        if scope is not self.root:
            outer = self.root.find(sym.name) if scope.parent is not None else None
            if outer is None and scope.parent is not None:
                outer = scope.parent.find(sym.name)
            if outer is not None and outer.kind in ("global", "param", "attribute", "output"):
                self.sink.warning("W004", f"'{sym.name}' shadows the {outer.kind} of that name",
                                  sym.span)
        scope.names[sym.name] = sym

    def _const(self, c: A.ConstDecl) -> None:
        t = self._resolve_type(c.type_name, c.span)
        self._expr(c.value_expr)
        self._coerce(c.value_expr, t, "constant initialiser")
        value = self._fold(c.value_expr, "E119", f"'{c.name}' must be a compile-time constant")
        sym = A.Symbol(c.name, t or Type.FLOAT, "const", Rate.CONSTANT, c.span, c, value)
        c.symbol = sym
        self._declare(sym, self.root)

    def _declare_function(self, fn: A.FunctionDecl) -> None:
        fn.ret_type = self._resolve_type(fn.ret_type_name, fn.span, allow_void=True)
        # parameters first: a function rejected below still has its body checked
        for p in fn.params:
            t = self._resolve_type(p.type_name, p.span)
            p.symbol = A.Symbol(p.name, t or Type.FLOAT, "local", Rate.SAMPLE, p.span, p)
            if p.is_output:
                p.symbol.kind = "outparam"
        if bi.lookup(fn.name):
            self.sink.error("E109", f"function '{fn.name}' redefines a builtin", fn.span)
            return
        if fn.name in self.functions:
            self.sink.error("E109", f"redefinition of function '{fn.name}'", fn.span,
                            [Note("previously defined here", self.functions[fn.name].span)])
            return
        if self.root.find(fn.name) is not None:
            self.sink.error("E109", f"'{fn.name}' is already a constant", fn.span)
            return
        self.functions[fn.name] = fn

    def _resolve_type(self, name: str, span: Span, allow_void: bool = False) -> Type | None:
        t = _type_of(name)
        if t is None or (t == Type.VOID and not allow_void):
            self.sink.error("E104", f"unknown type '{name}'", span)
            return None
        return t

    def _shader_params(self, sh: A.ShaderDecl) -> Scope:
        gscope = Scope(parent=self.root)
        for g in self.kind.globals:
            gscope.names[g.name] = A.Symbol(g.name, g.type, "global", g.rate)
        for o in self.kind.outputs:
            gscope.names[o.name] = A.Symbol(o.name, o.type, "output", Rate.SAMPLE)
        pscope = Scope(parent=gscope)
        self.scope = pscope
        for p in sh.params:
            t = self._resolve_type(p.type_name, p.span) or Type.FLOAT
            if p.is_attribute and t not in (Type.FLOAT, Type.INT, Type.COLOR, Type.VECTOR):
                self.sink.error("E119", f"attribute '{p.name}' must be int, float, color or "
                                "vector", p.span)
            self._expr(p.default)
            self._coerce(p.default, t, f"default of '{p.name}'")
            if p.default.rate > Rate.SCENE and not p.is_attribute:
                self.sink.error("E119", f"the default of '{p.name}' may use only constants and "
                                "earlier parameters", p.default.span)
            elif p.is_attribute and p.default.rate > Rate.CONSTANT:
                self.sink.error("E119", f"the default of attribute '{p.name}' must be a "
                                "constant", p.default.span)
            self._metadata(p, t)
            kind = "attribute" if p.is_attribute else "param"
            rate = Rate.BEAM if p.is_attribute else Rate.SCENE
            if p.is_attribute and self.kind.attributes == "write":
                # the shader computes it per beam, as it does its outputs
                kind, rate = "output", Rate.SAMPLE
                clash = gscope.names.get(p.name)
                if clash is not None:
                    self.sink.error("E109", f"attribute '{p.name}' has the name of the "
                                    f"{self.kind.name}'s {clash.kind} '{p.name}'", p.span)
                    continue
            p.symbol = A.Symbol(p.name, t, kind, rate, p.span, p)
            self._declare(p.symbol, pscope)
        self.scope = self.root
        return pscope

    def _metadata(self, p: A.ShaderParam, t: Type) -> None:
        for m in p.metadata:
            if m.value_expr is None:
                m.value = True
                continue
            mt = _type_of(m.type_name) if m.type_name else None
            errors = self.sink.error_count
            self._expr(m.value_expr)
            if mt is not None:
                self._coerce(m.value_expr, mt, f"metadata '{m.name}'")
            if self.sink.error_count > errors:
                m.value = None  # already reported; folding an ill-typed value means nothing
                continue
            value = self._fold(m.value_expr, "E120",
                               f"metadata '{m.name}' must be a compile-time constant")
            m.value = None if value is None else python_value(value)
        for key in ("min", "max"):
            v = p.meta(key)
            if v is not None and not isinstance(v, (int, float)):
                self.sink.error("E120", f"metadata '{key}' of '{p.name}' must be a number",
                                p.span)

    # ------------------------------------------------------------ bodies
    def _function_body(self, fn: A.FunctionDecl, shader_scope: Scope) -> None:
        globals_scope = shader_scope.parent  # globals visible, shader params not
        self.scope = Scope(parent=Scope(names={k: v for k, v in globals_scope.names.items()
                                               if v.kind == "global"}, parent=self.root))
        self.ctx = FuncCtx(fn)
        for p in fn.params:
            if p.symbol is not None:
                self._declare(p.symbol)
                self.used_symbols.add(id(p.symbol))
        self._block(fn.body, new_scope=False)
        self._unused_locals(self.scope)
        if fn.ret_type not in (None, Type.VOID) and not _always_returns(fn.body):
            self.sink.error("E116", f"function '{fn.name}' can finish without returning a "
                            f"{fn.ret_type}", fn.span)
        self.call_graph[fn.name] = set(self.ctx.calls)
        self.bodies.setdefault(fn.name, self.ctx)
        self.scope = self.root

    def _shader_body(self, sh: A.ShaderDecl, scope: Scope) -> None:
        self.scope = Scope(parent=scope)
        self.ctx = FuncCtx(None)
        self._block(sh.body, new_scope=False)
        self._unused_locals(self.scope)
        self.call_graph["<shader>"] = set(self.ctx.calls)
        self.bodies["<shader>"] = self.ctx
        for p in sh.params:
            if p.symbol is not None and id(p.symbol) not in self.used_symbols \
                    and p.symbol.kind != "output":  # a generator's attribute: an output
                self.sink.warning("W002", f"shader parameter '{p.name}' is never used", p.span)
        if self.kind.overridden(sh.outputs_written):
            others = sorted(sh.outputs_written & set(self.kind.factors))
            if others:
                self.sink.warning("W007", f"{self.kind.override} is written, so the product "
                                  f"{'*'.join(self.kind.factors)} is not used "
                                  f"({', '.join(others)} assigned)", sh.span)
        self._lower_outputs(sh, scope)
        self.scope = self.root

    def _lower_outputs(self, sh: A.ShaderDecl, scope: Scope) -> None:
        """Give each output its physically-based value unless the body defines it first."""
        inits: list[A.Stmt] = []
        if self.kind.attributes == "write":
            for p in sh.params:
                if p.is_attribute and p.symbol is not None and p.symbol.kind == "output":
                    inits.append(self._init_stmt(p.name, p.default, scope))
        for o in self.kind.outputs:
            if o.default_fn is None:
                if o.name in sh.outputs_written:
                    inits.append(self._init_stmt(o.name, A.Literal(0.0, type=Type.FLOAT,
                                                                   rate=Rate.CONSTANT), scope))
                continue
            if self.kind.overridden(sh.outputs_written):
                continue
            if _defined_before_read(sh.body.body, o.name):
                continue
            fn = self.functions.get(o.default_fn)
            if fn is None:
                self.sink.error("E101", f"stdlib function '{o.default_fn}' (default of output "
                                f"'{o.name}') is missing", sh.span)
                continue
            call = A.Call(o.default_fn, [], ref=fn, type=fn.ret_type, rate=Rate.SAMPLE,
                          span=sh.span)
            fn.used = True
            self.call_graph["<shader>"].add(fn.name)
            inits.append(self._init_stmt(o.name, call, scope))
        sh.body.body[:0] = inits

    def _init_stmt(self, name: str, value: A.Expr, scope: Scope) -> A.Assign:
        sym = scope.find(name)
        target = A.Name(name, ref=sym, type=sym.type if sym else Type.COLOR, rate=Rate.SAMPLE)
        if value.type != target.type:
            value = A.Construct(target.type, [value], type=target.type, rate=value.rate,
                                span=value.span)
        return A.Assign(target, "=", value, span=value.span)

    def _block(self, blk: A.Block, new_scope: bool = True) -> None:
        if new_scope:
            self.scope = Scope(parent=self.scope)
        returned = False
        for st in blk.body:
            if returned:
                self.sink.warning("W008", "unreachable code after return", st.span)
                returned = False
            self._stmt(st)
            if isinstance(st, A.Return):
                returned = True
        if new_scope:
            self._unused_locals(self.scope)
            self.scope = self.scope.parent or self.root

    def _unused_locals(self, scope: Scope) -> None:
        for sym in scope.names.values():
            if sym.kind == "local" and id(sym) not in self.used_symbols:
                self.sink.warning("W001", f"local variable '{sym.name}' is never used", sym.span)

    def _stmt(self, st: A.Stmt) -> None:
        if isinstance(st, A.VarDecl):
            self._vardecl(st)
        elif isinstance(st, A.Assign):
            self._assign(st)
        elif isinstance(st, A.ExprStmt):
            self._expr(st.expr, allow_void=True)
        elif isinstance(st, A.Block):
            self._block(st)
        elif isinstance(st, A.If):
            self._expr(st.cond)
            self._condition(st.cond)
            self._scoped(st.then)
            if st.other is not None:
                self._scoped(st.other)
        elif isinstance(st, A.For):
            self._for(st)
        elif isinstance(st, A.Return):
            self._return(st)
        else:  # pragma: no cover - the parser builds only the nodes above
            raise TypeError(type(st).__name__)

    def _scoped(self, st: A.Stmt) -> None:
        if isinstance(st, A.Block):
            self._block(st)
        else:
            self.scope = Scope(parent=self.scope)
            self._stmt(st)
            self._unused_locals(self.scope)
            self.scope = self.scope.parent or self.root

    def _vardecl(self, st: A.VarDecl) -> None:
        t = self._resolve_type(st.type_name, st.span) or Type.FLOAT
        if t == Type.STRING:
            self.sink.error("E121", "local string variables are not supported: strings are "
                            "names of textures and spline bases", st.span)
        if st.init is not None:
            self._expr(st.init)
            self._coerce(st.init, t, f"initialiser of '{st.name}'")
        st.symbol = A.Symbol(st.name, t, "local", Rate.SAMPLE, st.span, st)
        self._declare(st.symbol)

    def _assign(self, st: A.Assign) -> None:
        self._expr(st.value)
        t = self._lvalue(st.target)
        if t is None:
            return
        if st.value.type is None:  # the value's error is already reported
            return
        if st.op != "=":
            res = arithmetic_result(t, st.value.type)
            if res is None or res != t:
                self.sink.error("E105", f"cannot apply '{st.op}' to {t} and {st.value.type}",
                                st.span)
                return
            if st.value.type != t:
                st.value = self._wrap(st.value, t)
        else:
            self._coerce(st.value, t, "assignment")

    def _lvalue(self, target: A.Expr) -> Type | None:
        root = target
        while isinstance(root, (A.Member, A.Index)):
            root = root.obj
        if not isinstance(root, A.Name):
            self.sink.error("E108", "cannot assign to this expression", target.span)
            return None
        self._expr(target)
        sym = root.ref
        if sym is None:
            return None
        if sym.kind in ("param", "attribute", "global", "const"):
            self.sink.error("E108", f"cannot assign to {sym.kind} '{sym.name}'", target.span,
                            [Note("declared here", sym.span)] if sym.span.line else [])
            return None
        if sym in self.ctx.loop_vars:
            self.sink.error("E114", f"loop variable '{sym.name}' is modified in the loop body",
                            target.span)
            return None
        if sym.kind == "output" and self.shader is not None:
            if self.ctx.decl is not None:
                self.sink.error("E108", f"output '{sym.name}' can be assigned only in the "
                                "shader body", target.span)
                return None
            self.shader.outputs_written.add(sym.name)
        return target.type

    def _for(self, st: A.For) -> None:
        self.scope = Scope(parent=self.scope)
        self._vardecl(st.init)
        sym = st.init.symbol
        self.used_symbols.add(id(sym))
        self._expr(st.cond)
        if isinstance(st.step.target, A.Name) and st.step.target.id == st.init.name:
            self._expr(st.step.value)
            st.step.target.ref = sym
            st.step.target.type = Type.INT
        trip = self._trip_count(st)
        outer = 1
        for lv in self.ctx.loop_vars:
            outer *= max(1, getattr(lv, "trip", 1))
        if trip is not None:
            st.trip_count = trip
            if trip * outer > MAX_TRIP_COUNT:
                self.sink.error("E113", f"loop runs {trip * outer} iterations (nested total); "
                                f"the limit is {MAX_TRIP_COUNT}", st.span)
        if sym is not None:
            sym.trip = trip or 1  # type: ignore[attr-defined]
            self.ctx.loop_vars.append(sym)
        self._scoped(st.body)
        if sym is not None:
            self.ctx.loop_vars.pop()
        self.scope = self.scope.parent or self.root

    def _trip_count(self, st: A.For) -> int | None:
        msg = ("loop bounds must be compile-time constants: "
               "for (int i = A; i < B; i += C) with A, B, C constant")
        if st.init.symbol is None or st.init.symbol.type != Type.INT or st.init.init is None:
            self.sink.error("E112", "the loop variable must be an int with an initial value",
                            st.init.span)
            return None
        c = st.cond
        if (isinstance(c, A.Binary) and isinstance(c.left, A.Construct) and c.left.args
                and isinstance(c.left.args[0], A.Name) and c.left.args[0].id == st.init.name
                and _folds(c.right)):
            # the int counter was converted to compare with a constant float bound
            self.sink.error("E112", f"the loop bound must be an int, not {c.right.type} "
                            "(write int(...) to truncate)", c.right.span)
            return None
        if not (isinstance(c, A.Binary) and c.op in ("<", "<=", ">", ">=", "!=")
                and isinstance(c.left, A.Name) and c.left.id == st.init.name):
            self.sink.error("E112", msg, c.span)
            return None
        step = st.step
        if not (isinstance(step.target, A.Name) and step.target.id == st.init.name
                and step.op in ("+=", "-=")):
            self.sink.error("E112", "the loop step must be 'i += C', 'i -= C', 'i++' or 'i--'",
                            step.span)
            return None
        if step.value.type not in (Type.INT, None):
            self.sink.error("E112", f"the loop step must be an int, not {step.value.type}",
                            step.value.span)
            return None
        bounds: list[int] = []
        for part in (st.init.init, c.right, step.value):
            try:
                bounds.append(int(fold(part)))
            except (FoldError, TypeError, ValueError):
                self.sink.error("E112", msg, part.span)  # point at the bound that varies
                return None
        start, stop, inc = bounds
        if step.op == "-=":
            inc = -inc
        if inc == 0:
            self.sink.error("E113", "the loop step is zero: the loop would never end", step.span)
            return None
        op = c.op
        # The counter takes the values start + k * inc (exact: the kernel forms them in
        # uint) for k below the count; every one of them passes the int comparison, so
        # lies between start and an int bound: no value the body sees, nor the step
        # that ends the loop, wraps around.
        # closed form for the ordered comparisons; != must land exactly on the bound
        if op in ("<", "<="):
            lim = stop if op == "<" else stop + 1
            count = max(0, -(-(lim - start) // inc)) if inc > 0 else (0 if start >= lim else -1)
        elif op in (">", ">="):
            lim = stop if op == ">" else stop - 1
            count = max(0, -(-(start - lim) // -inc)) if inc < 0 else (0 if start <= lim else -1)
        else:
            if (stop - start) % inc != 0 or (stop - start) // inc < 0:
                count = -1
            else:
                count = (stop - start) // inc
        if count < 0:
            self.sink.error("E113", f"the loop never ends: starting at {start}, '{op} {stop}' "
                            f"stays true with step {inc}", st.span)
            return None
        return count

    def _return(self, st: A.Return) -> None:
        fn = self.ctx.decl
        if fn is None:
            if st.value is not None:
                names = [o.name for o in self.kind.outputs]
                outputs = ", ".join(names[:-1]) + " or " * (len(names) > 1) + names[-1]
                self.sink.error("E117", f"a shader body returns no value (assign to {outputs} "
                                "instead)", st.span)
            return
        if st.value is None:
            if fn.ret_type not in (Type.VOID, None):
                self.sink.error("E116", f"'{fn.name}' must return a {fn.ret_type}", st.span)
            return
        self._expr(st.value)
        if fn.ret_type == Type.VOID:
            self.sink.error("E116", f"void function '{fn.name}' returns a value", st.span)
            return
        if fn.ret_type is not None:
            self._coerce(st.value, fn.ret_type, f"return value of '{fn.name}'")

    # ------------------------------------------------------------ expressions
    def _expr(self, e: A.Expr, allow_void: bool = False) -> None:
        method = getattr(self, "_e_" + type(e).__name__)
        method(e)
        if e.type == Type.VOID and not allow_void:
            self.sink.error("E125", "a void function call has no value", e.span)
            e.type = None

    def _e_Literal(self, e: A.Literal) -> None:
        if e.type is None:
            v = e.value
            e.type = (Type.BOOL if isinstance(v, bool) else Type.INT if isinstance(v, int)
                      else Type.FLOAT if isinstance(v, float) else Type.STRING)
        e.rate = Rate.CONSTANT

    def _e_Name(self, e: A.Name) -> None:
        sym = self.scope.find(e.id)
        if sym is None:
            candidates = list(dict.fromkeys(self.scope.all_names()))
            close = difflib.get_close_matches(e.id, candidates, n=1)
            notes = [Note(f"did you mean '{close[0]}'?")] if close else []
            if e.id in self.functions or bi.lookup(e.id):
                notes = [Note(f"'{e.id}' is a function: call it as {e.id}(...)")]
            elif self.ctx.decl is not None and self.kind.output_named(e.id) is not None:
                notes = [Note("outputs exist only in the shader body: return the value, or "
                              "pass the output as an 'output' argument")]
            elif self.ctx.decl is not None and self.shader is not None and any(
                    p.name == e.id for p in self.shader.params):
                notes = [Note(f"shader parameters are visible only in the shader body: pass "
                              f"'{e.id}' as an argument")]
            self.sink.error("E100", f"unknown name '{e.id}'", e.span, notes)
            return
        e.ref = sym
        e.type = sym.type
        e.rate = sym.rate
        self.used_symbols.add(id(sym))
        if sym.kind == "global":
            self.ctx.globals.add(sym.name)

    def _e_Unary(self, e: A.Unary) -> None:
        self._expr(e.operand)
        t = e.operand.type
        if t is None:
            return
        e.rate = e.operand.rate
        typing = self._typing(ops.UNARY[e.op].type_rule(e.op, t), e)
        if typing is not None:
            e.type = typing.result

    def _e_Binary(self, e: A.Binary) -> None:
        op = ops.BINARY[e.op]
        logical = op.kind == ops.LOGICAL
        if logical:
            self.cond_depth += 1
        self._expr(e.left)
        self._expr(e.right)
        if logical:
            self.cond_depth -= 1
        lt, rt = e.left.type, e.right.type
        if lt is None or rt is None:
            return
        e.rate = max(e.left.rate, e.right.rate)
        typing = self._typing(op.type_rule(e.op, lt, rt), e)
        if typing is None:
            return
        if logical:
            for side in (e.left, e.right):
                self._condition(side)
        want_left, want_right = typing.operands
        if want_left is not None:
            e.left = self._wrap(e.left, want_left)
        if want_right is not None:
            e.right = self._wrap(e.right, want_right)
        e.type = typing.result

    def _typing(self, verdict: ops.Typing | ops.Rejection, e: A.Expr) -> ops.Typing | None:
        """A type rule's verdict on ``e``: its Typing, or None once the refusal is reported."""
        if isinstance(verdict, ops.Rejection):
            self.sink.error(verdict.code, verdict.message, e.span)
            return None
        return verdict

    def _e_Ternary(self, e: A.Ternary) -> None:
        self._expr(e.cond)
        self._condition(e.cond)
        self.cond_depth += 1
        self._expr(e.then)
        self._expr(e.other)
        self.cond_depth -= 1
        a, b = e.then.type, e.other.type
        if a is None or b is None:
            return
        if a == b:
            t = a
        elif can_promote(a, b):
            t = b
        elif can_promote(b, a):
            t = a
        else:
            self.sink.error("E104", f"the branches of '?:' have different types: {a} and {b}",
                            e.span)
            return
        e.then = self._wrap(e.then, t)
        e.other = self._wrap(e.other, t)
        e.type = t
        e.rate = max(e.cond.rate, e.then.rate, e.other.rate)

    def _e_Construct(self, e: A.Construct) -> None:
        for a in e.args:
            self._expr(a)
        if any(a.type is None for a in e.args):
            return
        t = e.target
        n = len(e.args)
        e.type = t
        e.rate = max((a.rate for a in e.args), default=Rate.CONSTANT)
        if t.is_triple:
            if n == 3:
                for i, a in enumerate(e.args):
                    if a.type not in (Type.INT, Type.FLOAT, Type.BOOL):
                        self.sink.error("E104", f"{t}(x, y, z) takes numbers, not {a.type}",
                                        a.span)
                        return
                    e.args[i] = self._wrap(a, Type.FLOAT)
                return
            if n == 1 and e.args[0].type in (Type.INT, Type.FLOAT, Type.BOOL, Type.COLOR,
                                             Type.VECTOR):
                if e.args[0].type in (Type.INT, Type.BOOL):
                    e.args[0] = self._wrap(e.args[0], Type.FLOAT)
                return
            self.sink.error("E110", f"{t}() takes 1 or 3 numbers, not {n} argument(s)", e.span)
            e.type = None
            return
        if t in (Type.FLOAT, Type.INT, Type.BOOL):
            if n == 1 and e.args[0].type in (Type.INT, Type.FLOAT, Type.BOOL):
                return
            self.sink.error("E110", f"{t}() takes one number", e.span)
            e.type = None
            return
        self.sink.error("E104", f"cannot construct a {t}", e.span)
        e.type = None

    def _e_Member(self, e: A.Member) -> None:
        self._expr(e.obj)
        t = e.obj.type
        if t is None:
            return
        e.rate = e.obj.rate
        comps = COMPONENTS.get(t)
        if comps is None:
            self.sink.error("E111", f"a {t} has no components", e.span)
            return
        names = {"r": 0, "g": 1, "b": 2} if t == Type.COLOR else {"x": 0, "y": 1, "z": 2}
        if e.field not in names:
            self.sink.error("E111", f"a {t} has no component '{e.field}'", e.span,
                            [Note(f"components of a {t}: {', '.join(comps)}")])
            return
        e.index = names[e.field]
        e.type = Type.FLOAT

    def _e_Index(self, e: A.Index) -> None:
        self._expr(e.obj)
        self._expr(e.index_expr)
        t = e.obj.type
        if t is None or e.index_expr.type is None:
            return
        if not t.is_triple:
            self.sink.error("E126", f"a {t} cannot be indexed", e.span)
            return
        try:
            i = int(fold(e.index_expr))
        except (FoldError, TypeError, ValueError):
            self.sink.error("E126", "component index must be a constant 0, 1 or 2",
                            e.index_expr.span)
            return
        if not 0 <= i <= 2:
            self.sink.error("E126", f"component index {i} is out of range 0..2", e.index_expr.span)
            return
        repl = A.Member(e.obj, COMPONENTS[t][i], index=i, type=Type.FLOAT, rate=e.obj.rate,
                        span=e.span)
        e.__class__ = A.Member  # rewritten in place: later passes see only Member
        e.__dict__.clear()
        e.__dict__.update(repl.__dict__)

    def _e_Call(self, e: A.Call) -> None:
        fn = self.functions.get(e.name)
        if fn is not None:
            self._user_call(e, fn)
            return
        overloads = bi.lookup(e.name)
        if not overloads:
            for a in e.args:
                self._expr(a)
            close = difflib.get_close_matches(
                e.name, list(bi.BUILTINS) + list(self.functions), n=1)
            notes = [Note(f"did you mean '{close[0]}'?")] if close else []
            if _type_of(e.name) is not None:
                notes = []
            self.sink.error("E101", f"unknown function '{e.name}'", e.span, notes)
            return
        for a in e.args:
            self._expr(a)
        if any(a.type is None for a in e.args):
            return
        ov = self._resolve(e, overloads)
        if ov is None:
            return
        e.ref = ov
        e.type = ov.ret
        self.ctx.builtins.add(e.name)
        nfixed = len(ov.args)
        for i, a in enumerate(e.args):
            want = ov.args[i] if i < nfixed else ov.variadic
            if want is not None:
                e.args[i] = self._wrap(a, want)
        e.rate = max((a.rate for a in e.args), default=Rate.CONSTANT)
        if ov.resource == "texture":
            self._resource_string(e.args[0], "texture name")
            name = _string_value(e.args[0])
            if name is not None and name not in self.ctx.textures:
                self.ctx.textures.append(name)
            e.rate = max(e.args[1].rate, Rate.SCENE)
        elif ov.resource == "spline basis":
            self._spline_args(e, ov)

    def _resource_string(self, arg: A.Expr, what: str) -> None:
        ok = isinstance(arg, A.Literal) and isinstance(arg.value, str) or (
            isinstance(arg, A.Name) and arg.ref is not None and arg.ref.kind in ("param", "const")
            and arg.ref.type == Type.STRING)
        if not ok:
            self.sink.error("E122", f"the {what} must be a string literal or a string parameter",
                            arg.span)

    def _spline_args(self, e: A.Call, ov: bi.Overload) -> None:
        from .spline import BASES, min_knots
        self._resource_string(e.args[0], "spline basis")
        basis = _string_value(e.args[0])
        if basis is not None and basis not in BASES:
            close = difflib.get_close_matches(basis, list(BASES), n=1)
            self.sink.error("E122", f"unknown spline basis '{basis}'", e.args[0].span,
                            [Note(f"did you mean '{close[0]}'?")] if close else
                            [Note("bases: " + ", ".join(sorted(BASES)))])
            return
        nk = len(e.args) - 2
        if basis is not None and nk < min_knots(basis):
            self.sink.error("E122", f"spline basis '{basis}' needs at least {min_knots(basis)} "
                            f"knots, got {nk}", e.span)

    def _resolve(self, e: A.Call, overloads: list[bi.Overload]) -> bi.Overload | None:
        types = [a.type for a in e.args]
        scored: list[tuple[int, bi.Overload]] = []
        for ov in overloads:
            n = len(ov.args)
            if len(types) < n or (len(types) > n and ov.variadic is None):
                continue
            cost = 0
            ok = True
            for i, t in enumerate(types):
                want = ov.args[i] if i < n else ov.variadic
                if t == want:
                    continue
                if want is None or not can_promote(t, want):
                    ok = False
                    break
                cost += 1 + (want.is_triple and not t.is_triple)
            if ok:
                scored.append((cost, ov))
        if not scored:
            arg_s = ", ".join(str(t) for t in types)
            notes = [Note(f"candidate: {ov.signature()}") for ov in overloads[:8]]
            counts = {len(ov.args) for ov in overloads if ov.variadic is None}
            code = "E110" if counts and len(types) not in counts and all(
                ov.variadic is None for ov in overloads) else "E102"
            self.sink.error(code, f"no overload of '{e.name}' takes ({arg_s})", e.span, notes)
            return None
        scored.sort(key=lambda x: x[0])
        best = [ov for c, ov in scored if c == scored[0][0]]
        if len(best) > 1:
            self.sink.error("E103", f"call of '{e.name}' is ambiguous", e.span,
                            [Note(f"candidate: {ov.signature()}") for ov in best])
            return None
        return best[0]

    def _user_call(self, e: A.Call, fn: A.FunctionDecl) -> None:
        for a in e.args:
            self._expr(a)
        fn.used = True
        self.ctx.calls.add(fn.name)
        e.ref = fn
        e.type = fn.ret_type
        e.rate = Rate.SAMPLE
        if len(e.args) != len(fn.params):
            self.sink.error("E110", f"'{fn.name}' takes {len(fn.params)} argument(s), "
                            f"got {len(e.args)}", e.span, [Note("defined here", fn.span)])
            return
        outputs: list[tuple[A.Symbol, tuple[int, ...], int]] = []
        for i, (a, p) in enumerate(zip(e.args, fn.params)):
            if a.type is None or p.symbol is None:
                continue
            if p.is_output:
                path = _lvalue_path(a)
                if path is not None:
                    # outputs are written back one by one, so two names for one value
                    # would make the result depend on the order
                    for sym, other, j in outputs:
                        if sym is path[0] and (other[:len(path[1])] == path[1]
                                               or path[1][:len(other)] == other):
                            self.sink.error("E129", f"arguments {j + 1} and {i + 1} of "
                                            f"'{fn.name}' are outputs naming the same "
                                            "variable", a.span)
                    outputs.append((path[0], path[1], i))
                if self.cond_depth:
                    self.sink.error("E127", f"'{fn.name}' has output parameters, so it cannot be "
                                    "called inside ?:, && or ||", e.span)
                root = a
                while isinstance(root, (A.Member, A.Index)):
                    root = root.obj
                if not isinstance(root, A.Name):
                    self.sink.error("E123", f"argument {i + 1} of '{fn.name}' is an output: "
                                    "pass a variable", a.span)
                    continue
                if self._lvalue(a) is None:  # _lvalue said why (a parameter, a global...)
                    continue
                if a.type != p.symbol.type:
                    self.sink.error("E104", f"output argument {i + 1} of '{fn.name}' must be a "
                                    f"{p.symbol.type}, not {a.type}", a.span)
            else:
                e.args[i] = self._coerce(a, p.symbol.type, f"argument {i + 1} of '{fn.name}'")

    # ------------------------------------------------------------ helpers
    def _condition(self, e: A.Expr) -> None:
        if e.type is not None and e.type not in (Type.BOOL, Type.INT, Type.FLOAT):
            self.sink.error("E107", f"a condition must be bool, int or float, not {e.type}",
                            e.span)

    def _coerce(self, e: A.Expr, t: Type | None, what: str) -> A.Expr:
        """Check that ``e`` converts implicitly to ``t``; insert the conversion in place."""
        if t is None or e.type is None or e.type == t:
            return e
        if not can_promote(e.type, t):
            hint = ""
            if e.type == Type.FLOAT and t == Type.INT:
                hint = " (write int(...) to truncate)"
            elif e.type.is_triple and t == Type.FLOAT:
                hint = " (take a component, e.g. .r, or luminance())"
            self.sink.error("E104", f"{what}: cannot convert {e.type} to {t}{hint}", e.span)
            return e
        inner = A.Expr.__new__(type(e))
        inner.__dict__.update(e.__dict__)
        wrapped = A.Construct(t, [inner], type=t, rate=e.rate, span=e.span)
        e.__class__ = A.Construct
        e.__dict__.clear()
        e.__dict__.update(wrapped.__dict__)
        return e

    def _wrap(self, e: A.Expr, t: Type) -> A.Expr:
        if e.type == t or e.type is None:
            return e
        return A.Construct(t, [e], type=t, rate=e.rate, span=e.span)

    def _fold(self, e: A.Expr, code: str, msg: str) -> Any:
        try:
            return fold(e)
        except FoldError:
            self.sink.error(code, msg, e.span)
            return None

    def _check_recursion(self) -> None:
        """Reject call cycles, then call chains deeper than MAX_CALL_DEPTH (both found
        without recursing in Python, so a long chain cannot exhaust the stack here)."""
        state: dict[str, int] = {}  # 1: on the current path, 2: finished
        depth: dict[str, int] = {}
        cyclic = False
        for root in sorted(self.call_graph):
            if root in state:
                continue
            state[root] = 1
            path = [root]
            stack = [iter(sorted(self.call_graph.get(root, ())))]
            while stack:
                callee = next(stack[-1], None)
                if callee is None:
                    stack.pop()
                    done = path.pop()
                    state[done] = 2
                    depth[done] = 1 + max((depth.get(c, 0) for c in self.call_graph.get(done, ())),
                                          default=0)
                elif state.get(callee) == 1:
                    cyc = path[path.index(callee):] + [callee]
                    self.sink.error("E115", "recursion is not allowed: " + " -> ".join(cyc),
                                    self.functions[callee].span)
                    cyclic = True
                elif callee not in state:
                    state[callee] = 1
                    path.append(callee)
                    stack.append(iter(sorted(self.call_graph.get(callee, ()))))
        if cyclic:
            return
        for fn in self.program.functions:
            if depth.get(fn.name, 0) > MAX_CALL_DEPTH:
                self.sink.error("E128", f"calls through '{fn.name}' nest {depth[fn.name]} "
                                f"functions deep; the limit is {MAX_CALL_DEPTH}", fn.span)
                return

    def _mark_used_functions(self) -> None:
        seen: set[str] = set()
        todo = list(self.call_graph.get("<shader>", ()))
        while todo:
            n = todo.pop()
            if n in seen:
                continue
            seen.add(n)
            todo.extend(self.call_graph.get(n, ()))
        for fn in self.program.functions:
            fn.used = fn.name in seen


def _lvalue_path(e: A.Expr) -> tuple[A.Symbol, tuple[int, ...]] | None:
    """The variable an lvalue names and the component indices leading to it."""
    comps: list[int] = []
    while isinstance(e, A.Member):
        comps.append(e.index)
        e = e.obj
    if isinstance(e, A.Name) and e.ref is not None:
        return e.ref, tuple(reversed(comps))
    return None


def _string_value(e: A.Expr) -> str | None:
    if isinstance(e, A.Literal) and isinstance(e.value, str):
        return e.value
    if isinstance(e, A.Name) and e.ref is not None and e.ref.kind == "const":
        return e.ref.value if isinstance(e.ref.value, str) else None
    return None


def _always_returns(st: A.Stmt) -> bool:
    if isinstance(st, A.Return):
        return True
    if isinstance(st, A.Block):
        return any(_always_returns(s) for s in st.body)
    if isinstance(st, A.If):
        return st.other is not None and _always_returns(st.then) and _always_returns(st.other)
    return False


def _mentions(node: Any, name: str) -> bool:
    return any(isinstance(n, A.Name) and n.id == name for n in A.walk(node))


def _defined_before_read(body: list[A.Stmt], name: str) -> bool:
    """True if the first top-level statement touching ``name`` is ``name = expr`` with
    ``expr`` not reading it: then the default value would be dead."""
    for st in body:
        if not _mentions(st, name):
            continue
        return (isinstance(st, A.Assign) and st.op == "=" and isinstance(st.target, A.Name)
                and st.target.id == name and not _mentions(st.value, name))
    return False


def check(program: A.Program, sink: DiagnosticSink) -> CheckResult | None:
    """Type-check ``program`` in place; returns None if it has no usable shader."""
    return Checker(program, sink).run()


def _folds(e: A.Expr) -> bool:
    """Whether ``e`` is a compile-time constant."""
    try:
        fold(e)
    except FoldError:
        return False
    return True
