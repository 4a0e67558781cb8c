"""The beamsl front end up to the AST: preprocess, lex, LALR-parse with error recovery.

The grammar lives in ``grammar/beamsl.lark``; lark builds the LALR table (cached on disk)
and the tree-to-AST callbacks are run by the parser as it reduces, so no parse tree is
built and nothing recurses on the input's nesting.  Tokens come from the lexer here,
which works on the preprocessed lines and maps every token straight back to its file.
"""
from __future__ import annotations

import contextvars
import gc
import os
import re
import sys
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

from lark import Lark, Transformer, Tree
from lark.lexer import Lexer
from lark.parsers.lalr_analysis import Shift

from . import ast
from .diagnostics import DiagnosticSink, Note, SourceCache, Span
from .paths import GRAMMAR_DIR
from .preprocess import PREPROCESSOR_CODES, Preprocessed, Segment, decode_source, preprocess, show
from .shader_kinds import SHADER_KINDS
from .types import TYPE_NAMES

ERROR_CODES: dict[str, str] = {
    **PREPROCESSOR_CODES,
    "E003": "unterminated string literal",
    "E004": "a character that cannot start a token",
    "E005": "malformed number",
    "E006": "unknown escape sequence in a string",
    "E007": "float literal out of range",
    "E010": "syntax error",
    "E011": "unexpected end of file",
    "E012": "too many syntax errors: parsing stopped",
    "E013": "nesting too deep (more than 256 levels)",
    "E014": "unbounded loops (while, do, break, continue) are not in the language",
    "E015": "malformed for loop",
    "E016": "assignment to something that is not a variable, component or element",
    "E017": "shader parameter without a default value",
    "E018": "unknown shader kind",
    "E019": "'void' used as a value",
    "E020": "top-level variable that is not const",
    "E099": "internal error in the parser",
}

MAX_NESTING = 256
MAX_SYNTAX_ERRORS = 20
MAX_RECOVERIES = 200
_WINDOW = 3  # tokens a recovery must let the parser accept
_MAX_POP = 600  # parser states a recovery may pop (besides going back to the top level)

# ---------------------------------------------------------------- tokens

_KEYWORDS: dict[str, str] = {
    "if": "IF", "else": "ELSE", "for": "FOR", "return": "RETURN", "const": "CONST",
    "output": "OUTPUT", "attribute": "ATTRIBUTE", "true": "TRUE", "false": "FALSE",
    "while": "WHILE", "do": "DO", "break": "BREAK", "continue": "CONTINUE",
    **{t: "TYPE" for t in TYPE_NAMES},
}
_PUNCT: dict[str, str] = {
    "(": "LPAR", ")": "RPAR", "{": "LBRACE", "}": "RBRACE", "[": "LSQB", "]": "RSQB",
    "[[": "LMETA", "]]": "RMETA", ",": "COMMA", ";": "SEMI", ".": "DOT", "?": "QUESTION",
    ":": "COLON", "+": "PLUS", "-": "MINUS", "*": "STAR", "/": "SLASH", "%": "PERCENT",
    "^": "CARET", "!": "BANG", "||": "OROR", "&&": "ANDAND", "==": "EQEQ", "!=": "NOTEQ",
    "<": "LT", "<=": "LE", ">": "GT", ">=": "GE", "=": "ASSIGN", "+=": "PLUSEQ",
    "-=": "MINUSEQ", "*=": "STAREQ", "/=": "SLASHEQ", "++": "INC", "--": "DEC",
}
_SPELLING: dict[str, str] = {
    **{v: f"'{k}'" for k, v in _PUNCT.items()},
    **{v: f"'{k}'" for k, v in _KEYWORDS.items() if v != "TYPE"},
    "NAME": "a name", "INT": "a number", "FLOAT": "a number", "STRING": "a string",
    "TYPE": "a type", "$END": "end of file", "BAD": "a bad token",
}
_OPENERS = {"LPAR": "RPAR", "LSQB": "RSQB", "LBRACE": "RBRACE", "LMETA": "RMETA"}
_CLOSERS = {v: k for k, v in _OPENERS.items()}
_EXPR_START = {"NAME", "INT", "FLOAT", "STRING", "TRUE", "FALSE", "LPAR", "MINUS", "PLUS", "BANG",
               "TYPE"}
_BINARY_OPS = {"OROR", "ANDAND", "EQEQ", "NOTEQ", "LT", "LE", "GT", "GE", "PLUS", "MINUS", "STAR",
               "SLASH", "PERCENT", "CARET", "QUESTION", "DOT", "LSQB"}
_STMT_START = _EXPR_START | {"IF", "FOR", "RETURN", "WHILE", "DO", "BREAK", "CONTINUE", "LBRACE",
                             "SEMI", "INC", "DEC"}
_ENDS_EXPR = {"NAME", "INT", "FLOAT", "STRING", "TRUE", "FALSE", "RPAR", "RSQB"}
_LIST_ORDER = ["SEMI", "RPAR", "RBRACE", "RSQB", "RMETA", "COMMA", "COLON", "ASSIGN", "LPAR",
               "LBRACE", "TYPE", "NAME", "CONST"]

_LEX = re.compile(r"""
  (?P<ws>\s+)
| (?P<num>\.?\d(?:[eE][+-]|[A-Za-z0-9_.])*)
| (?P<name>[A-Za-z_][A-Za-z0-9_]*)
| (?P<str>"(?:[^"\\]|\\.)*")
| (?P<ustr>".*)
| (?P<p>\[\[|&&|\|\||==|!=|<=|>=|\+=|-=|\*=|/=|\+\+|--|[-+*/%^!<>=?:;,.(){}\[\]])
| (?P<bad>(?:[^\s\w"\[\](){}+\-*/%^!<>=?:;,.&|]|&(?!&)|\|(?!\|))+)
""", re.X | re.ASCII)
_FLOAT = re.compile(r"(?:\d+\.\d*|\.\d+)(?:[eE][+-]?\d+)?[fF]?|\d+[eE][+-]?\d+[fF]?|\d+[fF]")
_INT = re.compile(r"\d+")
_ESCAPES = {"n": "\n", "t": "\t", "r": "\r", "\\": "\\", '"': '"', "'": "'", "0": "\0"}


Pos = tuple[str, int, int, int, int]  # file, line, col, end_line, end_col


class Tok:
    """A token: its grammar terminal, its value and where it is in the original source."""

    __slots__ = ("type", "value", "pos")

    def __init__(self, type: str, value: Any, pos: Pos) -> None:
        self.type = type
        self.value = value
        self.pos = pos

    def __repr__(self) -> str:
        return f"Tok({self.type}, {self.value!r})"


def _decode_string(raw: str) -> tuple[str, int] | tuple[None, int]:
    """The value of a string literal (with quotes), or (None, offset of a bad escape)."""
    if "\\" not in raw:
        return raw[1:-1], 0
    out: list[str] = []
    i = 1
    end = len(raw) - 1
    while i < end:
        c = raw[i]
        if c == "\\":
            e = _ESCAPES.get(raw[i + 1])
            if e is None:
                return None, i
            out.append(e)
            i += 2
        else:
            out.append(c)
            i += 1
    return "".join(out), 0


class _Lexed:
    def __init__(self) -> None:
        self.toks: list[Tok] = []
        self.unclosed: list[Tok] = []
        self.too_deep: Tok | None = None


def _position(segs: tuple[Segment, ...], start: int, end: int) -> Pos:
    if len(segs) == 1 and not segs[0].end_col:
        s = segs[0]
        return (s.file, s.line, s.col + start - s.out_col, s.line, s.col + end - s.out_col)
    a = b = segs[0]
    for s in segs:
        if s.out_col <= start:
            a = s
        if s.out_col <= end - 1:
            b = s
    col = a.col if a.end_col else a.col + start - a.out_col
    if b.file != a.file or b.line != a.line:
        return (a.file, a.line, col, a.line, col + 1)
    end_col = b.end_col if b.end_col else b.col + end - b.out_col
    return (a.file, a.line, col, a.line, max(end_col, col + 1))


def lex(pp: Preprocessed) -> _Lexed:
    """Tokens of the preprocessed lines, ending with $END; bad input becomes BAD tokens."""
    out = _Lexed()
    toks = out.toks
    add = toks.append
    brackets: list[Tok] = []
    keywords = _KEYWORDS
    punct = _PUNCT
    last_pos: Pos = (pp.files[0] if pp.files else "<string>", 1, 1, 1, 1)
    for line, segs in zip(pp.lines, pp.maps):
        simple = len(segs) == 1 and not segs[0].end_col
        s0 = segs[0]
        fname, lno, base = s0.file, s0.line, s0.col
        skip_to = -1
        for m in _LEX.finditer(line):
            kind = m.lastgroup
            if kind == "ws":
                continue
            start, end = m.span()
            if start < skip_to:
                continue
            text = m.group()
            if simple:
                where = (fname, lno, base + start, lno, base + end)
            else:
                where = _position(segs, start, end)
            if kind == "name":
                add(Tok(keywords.get(text, "NAME"), text, where))
            elif kind == "p":
                ty = punct[text]
                if (ty == "RSQB" and brackets and brackets[-1].type == "LMETA"
                        and line[end:end + 1] == "]"):
                    ty, text, skip_to = "RMETA", "]]", end + 1
                    where = (fname, lno, base + start, lno, base + end + 1) if simple else \
                        _position(segs, start, end + 1)
                t = Tok(ty, text, where)
                add(t)
                if ty in _OPENERS:
                    brackets.append(t)
                    if len(brackets) > MAX_NESTING and out.too_deep is None:
                        out.too_deep = t
                elif ty in _CLOSERS:
                    want = _CLOSERS[ty]
                    for k in range(len(brackets) - 1, -1, -1):
                        if brackets[k].type == want:
                            del brackets[k:]
                            break
            else:
                add(_literal_token(kind, text, where, segs, start))
            last_pos = where
    f, _, _, el, ec = last_pos
    add(Tok("$END", "", (f, el, ec, el, ec + 1)))
    out.unclosed = brackets
    return out


def _literal_token(kind: str | None, text: str, where: Pos, segs: tuple[Segment, ...],
                   start: int) -> Tok:
    """The token for a number, a string or bad input (a BAD token carries its error)."""
    if kind == "num":
        if _INT.fullmatch(text):
            return Tok("INT", text, where)
        if _FLOAT.fullmatch(text):
            if float(text.rstrip("fF")) == float("inf"):
                return Tok("BAD", ("E007", f"float literal {show(text)} is too large for a float"),
                           where)
            return Tok("FLOAT", text, where)
        return Tok("BAD", ("E005", f"malformed number {show(text)}: numbers are decimal, like "
                                   "42, 0.5, .5, 1e-3 or 2.5f"), where)
    if kind == "str":
        value, bad = _decode_string(text)
        if value is None:
            return Tok("BAD", ("E006", f"unknown escape sequence {show(text[bad:bad + 2])} in a "
                                       "string"), _position(segs, start + bad, start + bad + 2))
        return Tok("STRING", value, where)
    if kind == "ustr":
        return Tok("BAD", ("E003", "unterminated string: no closing '\"' on this line"),
                   _position(segs, start, start + 1))
    return Tok("BAD", ("E004", f"unexpected character {show(text[:1])}"),
               _position(segs, start, start + 1))


# ---------------------------------------------------------------- tree to AST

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


def _tok_span(t: Tok) -> Span:
    return Span(*t.pos)


def _nodes(children: list) -> list:
    return [c for c in children if isinstance(c, (ast.Node, list))]


def _toks(children: list, *types: str) -> list[Tok]:
    return [c for c in children if isinstance(c, Tok) and c.type in types]


class _Decls(list):
    """The VarDecls of one declaration statement (``float a = 1, b;``)."""


class _Ctx:
    def __init__(self, sink: DiagnosticSink) -> None:
        self.sink = sink
        self.no_default: dict[int, Span] = {}  # id(ShaderParam) -> where its name is


_CTX: contextvars.ContextVar[_Ctx] = contextvars.ContextVar("beamsl_parse_ctx")


def _error(code: str, message: str, span: Span, notes: list[Note] | None = None) -> None:
    _CTX.get().sink.error(code, message, span, notes)


def _as_stmt(x: Any) -> ast.Stmt:
    if isinstance(x, _Decls):
        return ast.Block(list(x), span=_span(list(x)))
    return x


_FOR_FORM = "for (int i = A; i < B; i += C)"


class _Builder(Transformer):
    """Callbacks the LALR parser runs at each reduction: children in, AST node out."""

    # ---- expressions
    def name(self, c: list) -> ast.Expr:
        return ast.Name(c[0].value, span=_tok_span(c[0]))

    def int_lit(self, c: list) -> ast.Expr:
        return ast.Literal(int(c[0].value), span=_tok_span(c[0]))

    def float_lit(self, c: list) -> ast.Expr:
        return ast.Literal(float(c[0].value.rstrip("fF")), span=_tok_span(c[0]))

    def string_lit(self, c: list) -> ast.Expr:
        return ast.Literal("".join(t.value for t in c), span=_span(c))

    def bool_lit(self, c: list) -> ast.Expr:
        return ast.Literal(c[0].type == "TRUE", span=_tok_span(c[0]))

    def paren(self, c: list) -> ast.Expr:
        inner = c[1]
        inner.span = _span(c)
        return inner

    def call(self, c: list) -> ast.Expr:
        return ast.Call(c[0].value, list(c[2] or []), span=_span(c))

    def construct(self, c: list) -> ast.Expr:
        if c[0].value == "void":
            _error("E019", "'void' is not a value type: there is no void(...) constructor",
                   _tok_span(c[0]))
            return ast.Literal(0, span=_span(c))
        return ast.Construct(TYPE_NAMES[c[0].value], list(c[2] or []), span=_span(c))

    def member(self, c: list) -> ast.Expr:
        return ast.Member(c[0], c[2].value, span=_span(c))

    def index(self, c: list) -> ast.Expr:
        return ast.Index(c[0], c[2], span=_span(c))

    def unop(self, c: list) -> ast.Expr:
        return ast.Unary(c[0].value, c[1], span=_span(c))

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
            if isinstance(s, _Decls):
                body.extend(s)
            else:
                body.append(s)
        return ast.Block(body, span=_span(c))

    def declarator(self, c: list) -> ast.VarDecl:
        return ast.VarDecl("", c[0].value, c[2] if len(c) > 2 else None, span=_span(c))

    def decl(self, c: list) -> _Decls:
        out = _Decls(d for d in c[1:] if isinstance(d, ast.VarDecl))
        for d in out:
            d.type_name = c[0].value
        out[0].span = _span([c[0], out[0]])
        return out

    def decl_stmt(self, c: list) -> _Decls:
        return c[0]

    def assign(self, c: list) -> ast.Stmt:
        target, op, value = c
        if not isinstance(target, (ast.Name, ast.Member, ast.Index)):
            _error("E016", "cannot assign to this expression: the target must be a variable, "
                           "a component (c.r) or an element (c[1])", target.span)
            return ast.Block([], span=_span(c))
        return ast.Assign(target, op.value, value, span=_span(c))

    def incdec(self, c: list) -> ast.Stmt:
        op, target = (c[1], c[0]) if isinstance(c[1], Tok) else (c[0], c[1])
        span = _span(c)
        if not isinstance(target, (ast.Name, ast.Member, ast.Index)):
            _error("E016", f"cannot apply '{op.value}' to this expression: the target must be a "
                           "variable, a component (c.r) or an element (c[1])", target.span)
            return ast.Block([], span=span)
        return ast.Assign(target, "+=" if op.type == "INC" else "-=",
                          ast.Literal(1, span=_tok_span(op)), span=span)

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
        if not isinstance(init, _Decls):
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
            _error("E015", f"malformed for loop: {problem}; write {_FOR_FORM}", _tok_span(c[0]))
            return ast.Block([], span=span)
        if not isinstance(step, ast.Assign):
            return ast.Block([], span=span)  # the step's own error was reported
        return ast.For(init[0], cond, step, body, span=span)

    def _unbounded(self, c: list) -> ast.Stmt:
        _error("E014", f"unbounded loops are not allowed: use {_FOR_FORM} with constant bounds",
               _tok_span(c[0]))
        return ast.Block([], span=_span(c))

    while_stmt = _unbounded
    do_stmt = _unbounded

    def jump_stmt(self, c: list) -> ast.Stmt:
        _error("E014", f"'{c[0].value}' is not allowed: loops always run their whole constant "
                       f"trip count ({_FOR_FORM}); use if inside the body", _tok_span(c[0]))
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
        span = _tok_span(c[0])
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
            default = ast.Literal(0, span=_tok_span(nm))
        param = ast.ShaderParam(ty.value, nm.value, default, meta,
                                is_attribute=bool(_toks(c, "ATTRIBUTE")), span=span)
        if missing:  # reported with the shader, which may turn out not to be one
            _CTX.get().no_default[id(param)] = _tok_span(nm)
        return param

    def shader(self, c: list) -> ast.ShaderDecl:
        kind = c[0].value
        params = [p for p in c if isinstance(p, ast.ShaderParam)]
        no_default = _CTX.get().no_default
        if kind not in SHADER_KINDS:
            known = ", ".join(sorted(SHADER_KINDS))
            _error("E018", f"'{kind}' is neither a type nor a shader kind (shader kinds: {known})",
                   _tok_span(c[0]))
        else:
            for p in params:
                if id(p) in no_default:
                    _error("E017", f"shader parameter '{p.name}' needs a default value "
                                   f"({p.type_name} {p.name} = ...)", no_default[id(p)])
        return ast.ShaderDecl(kind, c[1].value, params, c[-1], span=_span(c))

    def const_decl(self, c: list) -> ast.ConstDecl:
        return ast.ConstDecl(c[1].value, c[2].value, c[4], span=_span(c))

    def global_var(self, c: list) -> ast.ConstDecl | None:
        _error("E020", f"top-level variables must be constants: write 'const {c[0].value} "
                       f"{c[1].value} = ...;'", _span(c[:2]))
        if len(c) > 3:
            return ast.ConstDecl(c[0].value, c[1].value, c[3], span=_span(c))
        return None

    def start(self, c: list) -> list:
        return [x for x in c if x is not None]


# ---------------------------------------------------------------- the lark object

class _TokenListLexer(Lexer):
    """Lark needs a lexer class; beamsl drives the LALR tables with its own tokens."""

    def __init__(self, lexer_conf: Any) -> None:
        pass

    def lex(self, lexer_state: Any, parser_state: Any) -> Iterable[Any]:
        return iter(())


class _Tables:
    """lark's LALR table in a form that is quick to run: states are list indices; per state,
    a terminal or rule name maps to a next state (an int: shift or goto) or a reduction
    (size, rule name, callback, or None for rules that only pass their one child up)."""

    def __init__(self, lark: Lark) -> None:
        conf = lark.parse_interactive(None).parser_state.parse_conf
        ids = {state: k for k, state in enumerate(conf.states)}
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
                                None if passthrough else conf.callbacks[arg])
            self.actions.append(out)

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


_LARK: tuple[Lark, _Tables] | None = None


def _cache_file() -> str | None:
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    folder = os.path.join(base, "beamsl")
    try:
        os.makedirs(folder, exist_ok=True)
    except OSError:
        return None
    return os.path.join(folder, "grammar-lalr.cache")


def grammar() -> Lark:
    """The LALR parser for ``grammar/beamsl.lark`` (built once, its table cached on disk)."""
    return _grammar()[0]


def _grammar() -> tuple[Lark, _Tables]:
    global _LARK
    if _LARK is None:
        path = str(GRAMMAR_DIR / "beamsl.lark")
        options: dict[str, Any] = dict(parser="lalr", lexer=_TokenListLexer, strict=True,
                                       transformer=_Builder())
        cache = _cache_file()
        try:
            lark = Lark.open(path, cache=cache if cache else False, **options)
        except OSError:
            lark = Lark.open(path, **options)
        _LARK = (lark, _Tables(lark))
    return _LARK


# ---------------------------------------------------------------- parsing with recovery

def _describe_expected(expected: Iterable[str]) -> str:
    exp = set(expected) - {"BAD"}
    items: list[str] = []
    grouped_stmt = {"IF", "FOR", "RETURN"} <= exp
    grouped_ops = len(exp & _BINARY_OPS) >= 4
    grouped_expr = "INT" in exp and "NAME" in exp
    if {"CONST", "TYPE", "NAME"} <= exp:
        exp -= {"CONST", "TYPE", "NAME"}
        items.append("a function, const or shader declaration")
    if grouped_stmt:
        exp -= _STMT_START
    if grouped_ops:
        exp -= _BINARY_OPS
    if grouped_expr:
        exp -= _EXPR_START
    for t in _LIST_ORDER:
        if t in exp:
            items.append(_SPELLING[t])
            exp.discard(t)
    items += sorted(_SPELLING.get(t, t) for t in exp if t != "$END")
    if grouped_ops:
        items.append("an operator")
    if grouped_stmt:
        items.append("a statement")
    elif grouped_expr:
        items.append("an expression")
    if "$END" in exp:
        items.append("end of file")
    if len(items) > 5:
        items = items[:5] + ["..."]
    if not items:
        return "something else"
    if len(items) == 1:
        return items[0]
    return ", ".join(items[:-1]) + " or " + items[-1]


def _found(t: Tok) -> str:
    if t.type == "$END":
        return "end of file"
    if t.type == "NAME":
        return f"name {show(t.value)}"
    if t.type in ("INT", "FLOAT"):
        return f"number {show(t.value)}"
    if t.type == "STRING":
        return "a string"
    if t.type == "TYPE":
        return f"type '{t.value}'"
    return _SPELLING.get(t.type, t.type)


class _SyntaxError(Exception):
    pass


class _Parser:
    """Runs the LALR automaton over the tokens; reports and recovers from syntax errors."""

    def __init__(self, lexed: _Lexed, sink: DiagnosticSink) -> None:
        self.toks = lexed.toks
        self.lexed = lexed
        self.sink = sink
        self.tables = _grammar()[1]
        self.stack: list[Any] = [self.tables.start]
        self.values: list[Any] = []
        self.reported = 0
        self.recoveries = 0

    def _feed(self, tok: Tok) -> Any:
        """Shift ``tok`` after the reductions it calls for; at $END return the result."""
        stack, values, actions = self.stack, self.values, self.tables.actions
        ty = tok.type
        while True:
            act = actions[stack[-1]].get(ty)
            if act is None:
                raise _SyntaxError()
            if act.__class__ is int:
                stack.append(act)
                values.append(tok)
                return None
            size, origin, callback = act
            if callback is None:
                del stack[-1]
            else:
                if size:
                    children = values[-size:]
                    del stack[-size:]
                    del values[-size:]
                else:
                    children = []
                values.append(callback(children))
            stack.append(actions[stack[-1]][origin])
            if ty == "$END" and stack[-1] == self.tables.end:
                return values[-1]

    def run(self) -> list:
        toks = self.toks
        i = 0
        quiet_until = -1
        feed = self._feed
        while True:
            tok = toks[i]
            try:
                if tok.type == "$END":
                    return feed(tok)
                feed(tok)
                i += 1
            except _SyntaxError:
                expected = {k for k in self.tables.actions[self.stack[-1]] if k.isupper()}
                header = self._unclosed_before_item(i)
                if header is not None:
                    self.reported += 1
                    h = toks[header]
                    what = "shader" if h.type == "NAME" else "declaration"
                    self.sink.error("E010", f"missing '}}' before this {what}: it starts inside "
                                            "the body of the one above", _tok_span(h))
                    i = header
                    quiet_until = i + 3
                    continue
                if tok.type == "BAD" or i >= quiet_until:
                    self._report(i, expected)
                self.recoveries += 1
                if self.reported >= MAX_SYNTAX_ERRORS or self.recoveries > MAX_RECOVERIES:
                    self.sink.error("E012", "too many syntax errors; stopping here", _tok_span(tok))
                    return self._harvest()
                nxt = self._recover(i) if tok.type != "$END" else self._close_at_end()
                if nxt is None:
                    return self._harvest()
                i = nxt
                quiet_until = i + 3

    def _report(self, i: int, expected: set[str]) -> None:
        tok = self.toks[i]
        self.reported += 1
        if tok.type == "BAD":
            code, msg = tok.value
            self.sink.error(code, msg, _tok_span(tok))
            return
        prev = self.toks[i - 1] if i > 0 else None
        if tok.type == "$END":
            if self.lexed.unclosed:
                o = self.lexed.unclosed[-1]
                closer = _SPELLING[_OPENERS[o.type]]
                self.sink.error("E011", f"unexpected end of file: missing {closer}", _tok_span(tok),
                                [Note(f"to close this '{o.value}'", _tok_span(o))])
            else:
                self.sink.error("E011", "unexpected end of file; expected "
                                        + _describe_expected(expected), _tok_span(tok))
            return
        if ("SEMI" in expected and prev is not None and prev.type in _ENDS_EXPR
                and len(expected & _BINARY_OPS) >= 4):
            f, _, _, el, ec = prev.pos
            self.sink.error("E010", f"expected ';' after expression (found {_found(tok)})",
                            Span(f, el, ec, el, ec + 1))
            return
        self.sink.error("E010", f"unexpected {_found(tok)}; expected "
                                + _describe_expected(expected), _tok_span(tok))

    def _synthetic(self, ty: str, i: int) -> Tok:
        ref = self.toks[i - 1] if i > 0 else self.toks[i]
        f, _, _, el, ec = ref.pos
        return Tok(ty, _SPELLING[ty].strip("'"), (f, el, ec, el, ec + 1))

    def _recover(self, i: int) -> int | None:
        """Insert one token, or skip tokens and pop states, so that parsing can go on;
        returns the index of the token to continue with."""
        toks, tables, stack = self.toks, self.tables, self.stack
        actions = tables.actions
        window = [t.type for t in toks[i:i + _WINDOW]]
        if toks[i].type != "BAD":
            for ins in ("SEMI", "RPAR", "RSQB", "RBRACE"):
                if tables.accepted(stack, [ins] + window) == 1 + len(window):
                    self._feed(self._synthetic(ins, i))
                    return i
        lowest = max(1, len(stack) - _MAX_POP)
        depths = [*range(len(stack), lowest - 1, -1), *([1] if lowest > 1 else [])]
        for j in range(i, len(toks)):
            t = toks[j].type
            if t == "BAD":
                continue
            la = [x.type for x in toks[j:j + _WINDOW]]
            for depth in depths:
                if j == i and depth == len(stack):
                    continue
                if t not in actions[stack[depth - 1]]:
                    continue
                if tables.accepted(stack[:depth], la) == len(la):
                    del stack[depth:]
                    del self.values[depth - 1:]
                    return j
        return None

    def _unclosed_before_item(self, i: int) -> int | None:
        """When a function, shader or const starts inside a body (a '}' is missing), close
        the body with synthetic '}'s and return the index of the item's first token."""
        toks, tables = self.toks, self.tables
        for h in (i - 1, i):
            if h < 0 or h + 2 >= len(toks):
                continue
            a, b, c = toks[h].type, toks[h + 1].type, toks[h + 2].type
            if not ((a in ("NAME", "TYPE") and b == "NAME" and c == "LPAR")
                    or (a == "CONST" and b == "TYPE" and c == "NAME")):
                continue
            if a == "NAME" and toks[h].value not in SHADER_KINDS:
                continue
            pop = 0
            if h == i - 1:
                if not self.values or self.values[-1] is not toks[h]:
                    continue
                pop = 1
            stack = self.stack[:len(self.stack) - pop]
            head = [a, b, c]
            for closers in range(1, min(len(stack), 64)):
                if tables.accepted(stack, ["RBRACE"] * closers + head) == closers + 3:
                    if pop:
                        del self.stack[-1]
                        del self.values[-1]
                    for _ in range(closers):
                        self._feed(self._synthetic("RBRACE", h))
                    return h
                if tables.accepted(stack, ["RBRACE"] * closers) < closers:
                    break
        return None

    def _close_at_end(self) -> int | None:
        """At end of file: insert the closing tokens the parser needs, or give up."""
        tables = self.tables
        last = len(self.toks) - 1
        for _ in range(8 * len(self.lexed.unclosed) + 64):
            if tables.accepted(self.stack, ["$END"]):
                return last
            for ins in ("RPAR", "RSQB", "RMETA", "RBRACE", "SEMI", "LBRACE"):
                if tables.accepted(self.stack, [ins]):
                    self._feed(self._synthetic(ins, last))
                    break
            else:
                if len(self.stack) <= 1:
                    return None
                del self.stack[-1]  # drop the unfinished construct on top and try again
                del self.values[-1]
        return None

    def _harvest(self) -> list:
        """The complete top-level items on the parser's stack (when parsing stops early)."""
        out: list = []
        todo = list(reversed(self.values))
        while todo:
            v = todo.pop()
            if isinstance(v, (ast.FunctionDecl, ast.ShaderDecl, ast.ConstDecl)):
                out.append(v)
            elif isinstance(v, Tree):
                todo.extend(reversed(v.children))
            elif isinstance(v, list) and not isinstance(v, _Decls):
                todo.extend(reversed(v))
        return out


# ---------------------------------------------------------------- nesting limit

_CHILDREN: dict[type, tuple[str, ...]] = {
    ast.Unary: ("operand",), ast.Binary: ("left", "right"), ast.Ternary: ("cond", "then", "other"),
    ast.Call: ("args",), ast.Construct: ("args",), ast.Member: ("obj",),
    ast.Index: ("obj", "index_expr"), ast.VarDecl: ("init",), ast.Assign: ("target", "value"),
    ast.ExprStmt: ("expr",), ast.Block: ("body",), ast.If: ("cond", "then", "other"),
    ast.For: ("init", "cond", "step", "body"), ast.Return: ("value",),
    ast.FunctionDecl: ("params", "body"), ast.ShaderDecl: ("params", "body"),
    ast.ShaderParam: ("default", "metadata"), ast.Metadata: ("value_expr",),
    ast.ConstDecl: ("value_expr",), ast.Literal: (), ast.Name: (), ast.FuncParam: (),
}


def _placeholder(node: ast.Node) -> ast.Node:
    if isinstance(node, ast.Expr):
        return ast.Literal(0, span=node.span)
    return ast.Block([], span=node.span)


def _limit_nesting(items: list, sink: DiagnosticSink, reported: bool) -> None:
    """Cut statement/expression nesting beyond MAX_NESTING (one error), without recursion.

    Levels count from the top-level item's own expressions and body statements, so later
    recursive passes see at most MAX_NESTING + 2 levels.
    """
    todo: list[tuple[ast.Node, int]] = [(it, -1) for it in items]
    while todo:
        node, depth = todo.pop()
        fields = _CHILDREN.get(type(node))
        if fields is None:
            fields = tuple(k for k, v in vars(node).items() if isinstance(v, (ast.Node, list))
                           and k not in ("span", "type", "rate", "ref", "symbol", "decl"))
        for f in fields:
            val = getattr(node, f)
            if isinstance(val, list):
                for k, child in enumerate(val):
                    if isinstance(child, ast.Node):
                        if _nest_check(child, depth + 1, sink, reported):
                            reported = True
                            val[k] = _placeholder(child)
                        else:
                            todo.append((child, depth + 1))
            elif isinstance(val, ast.Node):
                d = depth + (0 if isinstance(node, (ast.FunctionDecl, ast.ShaderDecl)) else 1)
                if _nest_check(val, d, sink, reported):
                    reported = True
                    setattr(node, f, _placeholder(val))
                else:
                    todo.append((val, d))


def _nest_check(child: ast.Node, depth: int, sink: DiagnosticSink, reported: bool) -> bool:
    if depth < MAX_NESTING:
        return False
    if not reported:
        sink.error("E013", f"nesting too deep: statements and expressions may nest at most "
                           f"{MAX_NESTING} levels", child.span)
    return True


# ---------------------------------------------------------------- entry points

def parse_source(text: str, filename: str, sink: DiagnosticSink, *,
                 include_dirs: Sequence[Path] = (), defines: Mapping[str, str] | None = None,
                 stdlib_dir: Path | None = None, sources: SourceCache | None = None,
                 prelude: Sequence[str] = ()) -> ast.Program | None:
    """Preprocess and parse beamsl source ``text`` (the contents of ``filename``).

    ``prelude`` names stdlib files read before the text.  Errors go to ``sink`` (codes
    E001-E099); the result holds whatever parsed, or is None when nothing usable did.
    """
    if sys.getrecursionlimit() < 4000:
        sys.setrecursionlimit(4000)  # later passes recurse over up to MAX_NESTING levels
    errors_before = sink.error_count
    gc_was_enabled = gc.isenabled()
    gc.disable()  # the parse allocates many acyclic objects; collections would only cost time
    try:
        pp = preprocess(text, filename, sink, include_dirs=include_dirs, defines=defines,
                        stdlib_dir=stdlib_dir, sources=sources, prelude=prelude)
        lexed = lex(pp)
        reported = False
        if lexed.too_deep is not None:
            reported = True
            sink.error("E013", f"nesting too deep: brackets may nest at most {MAX_NESTING} levels",
                       _tok_span(lexed.too_deep))
        token = _CTX.set(_Ctx(sink))
        try:
            parser = _Parser(lexed, sink)
            items = parser.run()
        finally:
            _CTX.reset(token)
        _limit_nesting(items, sink, reported)
    except Exception as e:  # a bug here must still not show the user a traceback
        sink.error("E099", f"internal parser error ({type(e).__name__}: {e}); please report it",
                   Span(filename, 1, 1, 1, 2))
        return None
    finally:
        if gc_was_enabled:
            gc.enable()
    if not items and sink.error_count > errors_before:
        return None
    return ast.Program(items, main_file=filename, files=list(pp.files),
                       span=Span(filename, 1, 1, 1, 1))


def parse_file(path: Path, sink: DiagnosticSink, **options: Any) -> ast.Program | None:
    """Read ``path`` (UTF-8) and parse it like :func:`parse_source`."""
    name = str(path)
    try:
        data = Path(path).read_bytes()
    except OSError as e:
        sink.error("E043", f"cannot read {name}: {e.strerror or e}", None)
        return None
    text = decode_source(data, name, sink)
    if text is None:
        return None
    return parse_source(text, name, sink, **options)
