"""The beamsl lexer: tokens of the preprocessed lines, each with its original position.

The token types are the grammar's terminals (``grammar/beamsl.lark`` only declares them).
Bad input does not stop the lexer: it becomes a BAD token that carries its error, and the
parser reports it where it meets it.
"""
from __future__ import annotations

import re
from typing import Any

from ..base.diagnostics import Span, show
from .nesting_limit import MAX_NESTING
from .preprocess import Pos, Preprocessed, Segment, source_range
from .types import TYPE_NAMES

KEYWORDS: dict[str, str] = {
    "if": "IF", "else": "ELSE", "for": "FOR", "return": "RETURN", "const": "CONST",
    "output": "OUTPUT", "attribute": "ATTRIBUTE", "true": "TRUE", "false": "FALSE",
    "while": "WHILE", "do": "DO", "break": "BREAK", "continue": "CONTINUE",
    **{t: "TYPE" for t in TYPE_NAMES},
}
PUNCT: dict[str, str] = {
    "(": "LPAR", ")": "RPAR", "{": "LBRACE", "}": "RBRACE", "[": "LSQB", "]": "RSQB",
    "[[": "LMETA", "]]": "RMETA", ",": "COMMA", ";": "SEMI", ".": "DOT", "?": "QUESTION",
    ":": "COLON", "+": "PLUS", "-": "MINUS", "*": "STAR", "/": "SLASH", "%": "PERCENT",
    "^": "CARET", "!": "BANG", "||": "OROR", "&&": "ANDAND", "==": "EQEQ", "!=": "NOTEQ",
    "<": "LT", "<=": "LE", ">": "GT", ">=": "GE", "=": "ASSIGN", "+=": "PLUSEQ",
    "-=": "MINUSEQ", "*=": "STAREQ", "/=": "SLASHEQ", "++": "INC", "--": "DEC",
}
OPENERS = {"LPAR": "RPAR", "LSQB": "RSQB", "LBRACE": "RBRACE", "LMETA": "RMETA"}
CLOSERS = {v: k for k, v in OPENERS.items()}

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


class Tok:
    """A token: its grammar terminal, its value and where it is in the original source."""

    __slots__ = ("type", "value", "pos")

    def __init__(self, type: str, value: Any, pos: Pos) -> None:
        self.type = type
        self.value = value
        self.pos = pos

    def __repr__(self) -> str:
        return f"Tok({self.type}, {self.value!r})"


def tok_span(t: Tok) -> Span:
    """Where token ``t`` is, as a diagnostics span."""
    return Span(*t.pos)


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


class Lexed:
    """The lexer's result: the tokens, the brackets left open at the end, the first
    bracket nested more than MAX_NESTING deep (if any; the tokens stop there, as clang's
    bracket limit is fatal: recovering inside 10^5 open brackets would take seconds), and where each opening bracket that
    has a matching closing one is closed (``closer_of``: id of the opener -> token index).
    ``prelude_end`` is the index of the first token after the prelude files."""

    def __init__(self) -> None:
        self.toks: list[Tok] = []
        self.unclosed: list[Tok] = []
        self.too_deep: Tok | None = None
        self.closer_of: dict[int, int] = {}
        self.prelude_end = 0


def lex(pp: Preprocessed) -> Lexed:
    """Tokens of the preprocessed lines, ending with $END; bad input becomes BAD tokens."""
    out = Lexed()
    toks = out.toks
    add = toks.append
    brackets: list[Tok] = []
    closer_of = out.closer_of
    keywords = KEYWORDS
    punct = PUNCT
    last_pos: Pos = (pp.files[0] if pp.files else "<string>", 1, 1, 1, 1)
    for n, (line, segs) in enumerate(zip(pp.lines, pp.maps)):
        if n == pp.prelude_lines:
            out.prelude_end = len(toks)
        if out.too_deep is not None:
            break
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
                where = source_range(segs, start, end)
            if kind == "name":
                add(Tok(keywords.get(text, "NAME"), text, where))
            elif kind == "p":
                ty = punct[text]
                if (ty == "RSQB" and brackets and brackets[-1].type == "LMETA"
                        and line[end:end + 1] == "]"):
                    ty, text, skip_to = "RMETA", "]]", end + 1
                    where = (fname, lno, base + start, lno, base + end + 1) if simple else \
                        source_range(segs, start, end + 1)
                t = Tok(ty, text, where)
                add(t)
                if ty in OPENERS:
                    brackets.append(t)
                    if len(brackets) > MAX_NESTING:
                        out.too_deep = t
                        break
                elif ty in CLOSERS:
                    want = CLOSERS[ty]
                    for k in range(len(brackets) - 1, -1, -1):
                        if brackets[k].type == want:
                            closer_of[id(brackets[k])] = len(toks) - 1
                            del brackets[k:]
                            break
            else:
                add(_literal_token(kind, text, where, segs, start))
            last_pos = where
    if pp.prelude_lines >= len(pp.lines) and out.too_deep is None:
        out.prelude_end = len(toks)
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
        if _FLOAT.fullmatch(text):  # its range is checked with the AST (E007, E009)
            return Tok("FLOAT", text, where)
        return Tok("BAD", ("E005", f"malformed number {show(text)}: numbers are decimal, like "
                                   "42, 0.5, .5, 1e-3 or 2.5f"), where)
    if kind == "str":
        value, bad = _decode_string(text)
        if value is None:
            return Tok("BAD", ("E006", f"unknown escape sequence {show(text[bad:bad + 2])} in a "
                                       "string"),
                       source_range(segs, start + bad, start + bad + 2))
        return Tok("STRING", value, where)
    if kind == "ustr":
        return Tok("BAD", ("E003", "unterminated string: no closing '\"' on this line"),
                   source_range(segs, start, start + 1))
    return Tok("BAD", ("E004", f"unexpected character {show(text[:1])}"),
               source_range(segs, start, start + 1))
