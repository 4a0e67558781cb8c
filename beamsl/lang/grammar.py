"""The grammar ``grammar/beamsl.lark`` as a quick-to-run LALR table, and the tree builder
its reductions call.

lark builds the table (cached on disk); beamsl feeds it its own tokens, so the lark lexer
is a placeholder, and runs the automaton itself (``parse.RecoveringParser``), calling an
:class:`AstBuilder` at each reduction: no parse tree is built and nothing recurses on the
input's nesting.  Constructs that parse but are not in the language (unbounded loops,
assigning to a value, shader parameters without defaults, literals out of range) are
reported by the builder.
"""
from __future__ import annotations

from typing import Any, Callable, Iterable, Sequence

from lark import Lark, Tree
from lark.lexer import Lexer
from lark.parse_tree_builder import ParseTreeBuilder
from lark.parsers.lalr_analysis import Shift

from ..base.diagnostics import DiagnosticSink, Span, show
from ..base.paths import GRAMMAR_DIR, cache_subdir
from . import ast
from .lex import Tok, tok_span
from .preprocess import Pos
from .shader_kinds import SHADER_KINDS
from .types import TYPE_NAMES


class _TokenListLexer(Lexer):
    """Lark needs a lexer class; beamsl drives the LALR tables with its own tokens."""

    def __init__(self, lexer_conf: Any) -> None:
        pass

    def lex(self, lexer_state: Any, parser_state: Any) -> Iterable[Any]:
        return iter(())


class LalrTables:
    """lark's LALR table in a form that is quick to run: states are list indices; per state,
    a terminal or rule name maps to a next state (an int: shift or goto) or a reduction
    (size, rule name, index of its callback in :meth:`callbacks`, or None for rules that
    only pass their one child up)."""

    def __init__(self, lark: Lark) -> None:
        conf = lark.parse_interactive(None).parser_state.parse_conf
        ids = {state: k for k, state in enumerate(conf.states)}
        self.rules = list(lark.rules)
        rule_ids = {rule: k for k, rule in enumerate(self.rules)}
        # lark's own wrapping of the callbacks: optional parts as None, _rules inlined, ?rules
        self._wrapping = ParseTreeBuilder(self.rules, Tree,
                                          maybe_placeholders=lark.options.maybe_placeholders)
        self.start = ids[conf.start_state]
        self.end = ids[conf.end_state]
        self.actions: list[dict[str, Any]] = []
        for row in conf.states.values():
            out: dict[str, Any] = {}
            for sym, (action, arg) in row.items():
                if action is Shift:
                    out[sym] = ids[arg]
                else:
                    passthrough = (arg.options.expand1 and arg.alias is None
                                   and len(arg.expansion) == 1 and not arg.options.empty_indices
                                   and not arg.expansion[0].is_term)
                    out[sym] = (len(arg.expansion), arg.origin.name,
                                None if passthrough else rule_ids[arg])
            self.actions.append(out)

    def callbacks(self, builder: AstBuilder) -> list[Callable[[list], Any]]:
        """The reductions' callbacks for one parse, calling ``builder``'s methods (a rule
        with no method of its own makes a lark Tree, which its parent inlines)."""
        made = self._wrapping.create_callback(builder)
        return [made[rule] for rule in self.rules]

    def accepted(self, stack: list, types: Sequence[str]) -> int:
        """How many of ``types`` the automaton in configuration ``stack`` accepts in a row."""
        actions = self.actions
        stack = list(stack)
        for n, t in enumerate(types):
            while True:
                act = actions[stack[-1]].get(t)
                if act is None:
                    return n
                if act.__class__ is int:
                    if t == "$END":
                        return n + 1
                    stack.append(act)
                    break
                size = act[0]
                if size:
                    del stack[-size:]
                stack.append(actions[stack[-1]][act[1]])
                if t == "$END" and stack[-1] == self.end:
                    return n + 1
        return len(types)


_TABLES: LalrTables | None = None


def _cache_file() -> str | None:
    # lark checks the grammar's and its own version's hash on load and rebuilds on any
    # mismatch or unreadable (say half-written) file
    folder = cache_subdir()
    return str(folder / "grammar-lalr.cache") if folder is not None else None


def lalr_tables() -> LalrTables:
    """The LALR table of ``grammar/beamsl.lark``, built on first use (cached on disk)."""
    global _TABLES
    if _TABLES is None:
        path = str(GRAMMAR_DIR / "beamsl.lark")
        options: dict[str, Any] = dict(parser="lalr", lexer=_TokenListLexer, strict=True)
        cache = _cache_file()
        try:
            lark = Lark.open(path, cache=cache if cache else False, **options)
        except OSError:
            lark = Lark.open(path, **options)
        _TABLES = LalrTables(lark)
    return _TABLES


# ---------------------------------------------------------------- the tree builder

def _first(x: Any) -> Pos | None:
    if isinstance(x, Tok):
        return x.pos
    if isinstance(x, ast.Node):
        s = x.span
        return (s.file, s.line, s.col, s.end_line, s.end_col)
    if isinstance(x, list):
        for y in x:
            p = _first(y)
            if p is not None:
                return p
    return None


def _last(x: Any) -> Pos | None:
    if isinstance(x, (Tok, ast.Node)):
        return _first(x)
    if isinstance(x, list):
        for y in reversed(x):
            p = _last(y)
            if p is not None:
                return p
    return None


def _span(children: list) -> Span:
    """The span from the first to the last child (tokens, nodes or lists of them)."""
    a, b = children[0], children[-1]
    if a.__class__ is Tok:
        af, al, ac, ael, aec = a.pos
    elif isinstance(a, ast.Node):
        sa = a.span
        af, al, ac, ael, aec = sa.file, sa.line, sa.col, sa.end_line, sa.end_col
    else:
        pa = _first(children)
        if pa is None:
            return ast.NO_SPAN
        af, al, ac, ael, aec = pa
    if b.__class__ is Tok:
        bf, _, _, bl, bc = b.pos
    elif isinstance(b, ast.Node):
        sb = b.span
        bf, bl, bc = sb.file, sb.end_line, sb.end_col
    else:
        pb = _last(children)
        assert pb is not None
        bf, _, _, bl, bc = pb
    if af == bf and (bl > al or (bl == al and bc > ac)):
        return Span(af, al, ac, bl, bc)
    return Span(af, al, ac, ael, aec)


def _nodes(children: list) -> list:
    return [c for c in children if isinstance(c, (ast.Node, list))]


def _toks(children: list, *types: str) -> list[Tok]:
    return [c for c in children if isinstance(c, Tok) and c.type in types]


class Decls(list):
    """The VarDecls of one declaration statement (``float a = 1, b;``)."""


INT_MAX = 2 ** 31 - 1
_F32_OVERFLOW = 2.0 ** 128 - 2.0 ** 103  # from here on, rounding to float32 gives infinity
_F32_ZERO = 2.0 ** -150  # up to here, rounding to float32 gives zero (ties go to even)


def _as_stmt(x: Any) -> ast.Stmt:
    if isinstance(x, Decls):
        return ast.Block(list(x), span=_span(list(x)))
    return x


_FOR_FORM = "for (int i = A; i < B; i += C)"


class AstBuilder:
    """The tree builder of one parse: the LALR driver calls a method of it at each
    reduction (the rule's name, children in, AST node out; see ``LalrTables.callbacks``).

    Constructs that parse but are not in the language are reported to ``sink`` here; a
    shader parameter without a default and 2147483648 wait for what follows them, so
    :meth:`finish` reports the literals still waiting at the end.
    """

    def __init__(self, sink: DiagnosticSink) -> None:
        self.sink = sink
        self.no_default: dict[int, Span] = {}  # id(ShaderParam) -> where its name is
        self.int_min: dict[int, ast.Literal] = {}  # id -> 2147483648 not yet negated

    def finish(self) -> None:
        """Report the 2147483648s that no unary minus took."""
        for lit in self.int_min.values():
            self._int_range_error(lit.span)
        self.int_min.clear()

    def _error(self, code: str, message: str, span: Span) -> None:
        self.sink.error(code, message, span)

    def _int_range_error(self, span: Span) -> None:
        self._error("E008", "integer literal out of range for int (32-bit): ints run from "
                            "-2147483648 to 2147483647", span)

    # ---- expressions
    def name(self, c: list) -> ast.Expr:
        return ast.Name(c[0].value, span=tok_span(c[0]))

    def int_lit(self, c: list) -> ast.Expr:
        value = int(c[0].value)
        lit = ast.Literal(value, span=tok_span(c[0]))
        if value == INT_MAX + 1:  # fine as the operand of unary minus, an error otherwise
            self.int_min[id(lit)] = lit
        elif value > INT_MAX:
            self._int_range_error(lit.span)
            lit.value = 0
        return lit

    def float_lit(self, c: list) -> ast.Expr:
        text = c[0].value
        value = float(text.rstrip("fF"))
        lit = ast.Literal(value, span=tok_span(c[0]))
        if value >= _F32_OVERFLOW:
            self._error("E007", f"float literal {show(text)} is too large for a float: the "
                                "largest float (32-bit) is about 3.4028235e38", lit.span)
            lit.value = 0.0
        elif 0.0 < value <= _F32_ZERO:
            self._error("E009", f"float literal {show(text)} is too small for a float: it "
                                "would round to 0 in 32 bits (the smallest positive float is "
                                "about 1.4e-45); write 0.0 if zero is meant", lit.span)
            lit.value = 0.0
        return lit

    def string_lit(self, c: list) -> ast.Expr:
        return ast.Literal("".join(t.value for t in c), span=_span(c))

    def bool_lit(self, c: list) -> ast.Expr:
        return ast.Literal(c[0].type == "TRUE", span=tok_span(c[0]))

    def paren(self, c: list) -> ast.Expr:
        inner = c[1]
        if self.int_min.pop(id(inner), None) is not None:  # -(2147483648) is not INT_MIN
            self._int_range_error(inner.span)
        inner.span = _span(c)
        return inner

    def call(self, c: list) -> ast.Expr:
        return ast.Call(c[0].value, list(c[2] or []), span=_span(c))

    def construct(self, c: list) -> ast.Expr:
        if c[0].value == "void":
            self._error("E019", "'void' is not a value type: there is no void(...) "
                                "constructor", tok_span(c[0]))
            return ast.Literal(0, span=_span(c))
        return ast.Construct(TYPE_NAMES[c[0].value], list(c[2] or []), span=_span(c))

    def member(self, c: list) -> ast.Expr:
        return ast.Member(c[0], c[2].value, span=_span(c))

    def index(self, c: list) -> ast.Expr:
        return ast.Index(c[0], c[2], span=_span(c))

    def unop(self, c: list) -> ast.Expr:
        operand = c[1]
        if c[0].type == "MINUS" and self.int_min.pop(id(operand), None) is not None:
            return ast.Literal(-(INT_MAX + 1), span=_span(c))
        return ast.Unary(c[0].value, operand, span=_span(c))

    def binop(self, c: list) -> ast.Expr:
        return ast.Binary(c[1].value, c[0], c[2], span=_span(c))

    def ternary(self, c: list) -> ast.Expr:
        return ast.Ternary(c[0], c[2], c[4], span=_span(c))

    def args(self, c: list) -> list:
        return _nodes(c)

    # ---- statements
    def block(self, c: list) -> ast.Stmt:
        body: list[ast.Stmt] = []
        for s in c[1:-1]:
            if isinstance(s, Decls):
                body.extend(s)
            else:
                body.append(s)
        return ast.Block(body, span=_span(c))

    def declarator(self, c: list) -> ast.VarDecl:
        return ast.VarDecl("", c[0].value, c[2] if len(c) > 2 else None, span=_span(c))

    def decl(self, c: list) -> Decls:
        out = Decls(d for d in c[1:] if isinstance(d, ast.VarDecl))
        for d in out:
            d.type_name = c[0].value
        out[0].span = _span([c[0], out[0]])
        return out

    def decl_stmt(self, c: list) -> Decls:
        return c[0]

    def assign(self, c: list) -> ast.Stmt:
        target, op, value = c
        if not isinstance(target, (ast.Name, ast.Member, ast.Index)):
            self._error("E016", "cannot assign to this expression: the target must be a "
                                "variable, a component (c.r) or an element (c[1])", target.span)
            return ast.Block([], span=_span(c))
        return ast.Assign(target, op.value, value, span=_span(c))

    def incdec(self, c: list) -> ast.Stmt:
        op, target = (c[1], c[0]) if isinstance(c[1], Tok) else (c[0], c[1])
        span = _span(c)
        if not isinstance(target, (ast.Name, ast.Member, ast.Index)):
            self._error("E016", f"cannot apply '{op.value}' to this expression: the target "
                                "must be a variable, a component (c.r) or an element (c[1])",
                        target.span)
            return ast.Block([], span=span)
        return ast.Assign(target, "+=" if op.type == "INC" else "-=",
                          ast.Literal(1, span=tok_span(op)), span=span)

    def step_stmt(self, c: list) -> ast.Stmt:
        return c[0]

    def expr_stmt(self, c: list) -> ast.Stmt:
        return ast.ExprStmt(c[0], span=_span(c))

    def return_stmt(self, c: list) -> ast.Stmt:
        return ast.Return(c[1], span=_span(c))

    def empty_stmt(self, c: list) -> ast.Stmt:
        return ast.Block([], span=_span(c))

    def if_stmt(self, c: list) -> ast.Stmt:
        other = _as_stmt(c[6]) if len(c) > 5 else None
        return ast.If(c[2], _as_stmt(c[4]), other, span=_span(c))

    def for_stmt(self, c: list) -> ast.Stmt:
        init, cond, step, body = c[2], c[4], c[6], _as_stmt(c[8])
        span = _span(c)
        problem = None
        if not isinstance(init, Decls):
            problem = "the loop must declare its counter"
        elif len(init) != 1:
            problem = "the loop must declare exactly one counter"
        elif init[0].type_name != "int":
            problem = f"the loop counter must be an int, not {init[0].type_name}"
        elif init[0].init is None:
            problem = "the loop counter needs a start value"
        elif cond is None:
            problem = "the loop needs a condition"
        elif step is None:
            problem = "the loop needs a step"
        if problem is not None:
            self._error("E015", f"malformed for loop: {problem}; write {_FOR_FORM}",
                        tok_span(c[0]))
            return ast.Block([], span=span)
        if not isinstance(step, ast.Assign):
            return ast.Block([], span=span)  # the step's own error was reported
        return ast.For(init[0], cond, step, body, span=span)

    def _unbounded(self, c: list) -> ast.Stmt:
        self._error("E014", f"unbounded loops are not allowed: use {_FOR_FORM} with constant "
                            "bounds", tok_span(c[0]))
        return ast.Block([], span=_span(c))

    while_stmt = _unbounded
    do_stmt = _unbounded

    def jump_stmt(self, c: list) -> ast.Stmt:
        self._error("E014", f"'{c[0].value}' is not allowed: loops always run their whole "
                            f"constant trip count ({_FOR_FORM}); use if inside the body",
                    tok_span(c[0]))
        return ast.Block([], span=_span(c))

    # ---- declarations
    def fparam(self, c: list) -> ast.FuncParam:
        ty, nm = _toks(c, "TYPE")[0], _toks(c, "NAME")[0]
        return ast.FuncParam(ty.value, nm.value, is_output=bool(_toks(c, "OUTPUT")), span=_span(c))

    def function(self, c: list) -> ast.FunctionDecl:
        params = [p for p in c if isinstance(p, ast.FuncParam)]
        return ast.FunctionDecl(c[0].value, c[1].value, params, c[-1], span=_span(c))

    def meta_value(self, c: list) -> ast.Metadata:
        return ast.Metadata(c[0].value, c[1].value, c[3], span=_span(c))

    def meta_flag(self, c: list) -> ast.Metadata:
        span = tok_span(c[0])
        return ast.Metadata("bool", c[0].value, ast.Literal(True, span=span), True, span=span)

    def metadata(self, c: list) -> list:
        return [m for m in c if isinstance(m, ast.Metadata)]

    def sparam(self, c: list) -> ast.ShaderParam:
        ty, nm = _toks(c, "TYPE")[0], _toks(c, "NAME")[0]
        default = next((x for x in c if isinstance(x, ast.Expr)), None)
        meta = next((x for x in c if isinstance(x, list)), [])
        span = _span(c)
        missing = default is None
        if default is None:
            default = ast.Literal(0, span=tok_span(nm))
        param = ast.ShaderParam(ty.value, nm.value, default, meta,
                                is_attribute=bool(_toks(c, "ATTRIBUTE")), span=span)
        if missing:  # reported with the shader, which may turn out not to be one
            self.no_default[id(param)] = tok_span(nm)
        return param

    def shader(self, c: list) -> ast.ShaderDecl:
        kind = c[0].value
        params = [p for p in c if isinstance(p, ast.ShaderParam)]
        no_default = self.no_default
        if kind not in SHADER_KINDS:
            known = ", ".join(sorted(SHADER_KINDS))
            self._error("E018", f"'{kind}' is neither a type nor a shader kind (shader kinds: "
                                f"{known})", tok_span(c[0]))
        else:
            for p in params:
                if id(p) in no_default:
                    self._error("E017", f"shader parameter '{p.name}' needs a default value "
                                        f"({p.type_name} {p.name} = ...)", no_default[id(p)])
        return ast.ShaderDecl(kind, c[1].value, params, c[-1], span=_span(c))

    def const_decl(self, c: list) -> ast.ConstDecl:
        return ast.ConstDecl(c[1].value, c[2].value, c[4], span=_span(c))

    def global_var(self, c: list) -> ast.ConstDecl | None:
        self._error("E020", f"top-level variables must be constants: write 'const "
                            f"{c[0].value} {c[1].value} = ...;'", _span(c[:2]))
        if len(c) > 3:
            return ast.ConstDecl(c[0].value, c[1].value, c[3], span=_span(c))
        return None

    def start(self, c: list) -> list:
        return [x for x in c if x is not None]


