"""The beamsl front end up to the AST: preprocess, lex, then drive the LALR table with
error recovery.

``preprocess`` makes the lines (and where each column came from), ``lex`` the tokens,
``grammar`` the LALR table and the tree builder its reductions call, ``nesting_limit`` cuts
what nests too deep.  This module runs them in order, names the front end's error codes
and holds the driver: it runs the automaton over the tokens, reports syntax errors in
words, and recovers.

Recovery inserts one token, or skips tokens and pops parser states, until the next few
tokens are accepted; a missing '}' before a new top-level item closes the open bodies.
Skipping prefers a resume point that keeps the brackets the text still has open, so that
a bad token inside an expression does not throw away the statement or block around it.
"""
from __future__ import annotations

import gc
import sys
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

from lark import Tree

from ..base.diagnostics import BeamslError, DiagnosticSink, Note, SourceCache, Span, show
from ..base.inputs import MAX_SOURCE_BYTES, UNCONFINED, FileAccess, read_limited
from . import ast
from .grammar import AstBuilder, Decls, lalr_tables
from .lex import CLOSERS, KEYWORDS, OPENERS, PUNCT, Lexed, Tok, lex, tok_span
from .nesting_limit import MAX_NESTING, limit_nesting
from .preprocess import PREPROCESSOR_CODES, check_text, decode_source, preprocess
from .shader_kinds import SHADER_KINDS

__all__ = ["ERROR_CODES", "parse_file", "parse_source"]

ERROR_CODES: dict[str, str] = {
    **PREPROCESSOR_CODES,
    "E003": "unterminated string literal",
    "E004": "a character that cannot start a token",
    "E005": "malformed number",
    "E006": "unknown escape sequence in a string",
    "E007": "float literal too large for float32 (it would round to infinity)",
    "E008": "integer literal out of range for int (32-bit); -2147483648 is allowed",
    "E009": "nonzero float literal so small that it rounds to zero in float32",
    "E010": "syntax error",
    "E011": "unexpected end of file (not reported when an unterminated comment or #if "
            "already explains it)",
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


def parse_source(text: str, filename: str, sink: DiagnosticSink, *,
                 include_dirs: Sequence[Path] = (), defines: Mapping[str, str] | None = None,
                 stdlib_dir: Path | None = None, sources: SourceCache | None = None,
                 prelude: Sequence[str] = (), access: FileAccess = UNCONFINED
                 ) -> ast.Program | None:
    """Preprocess and parse beamsl source ``text`` (the contents of ``filename``).

    ``prelude`` names stdlib files read before the text; ``access`` confines #include.
    Errors go to ``sink`` (codes E001-E099); the result holds whatever parsed, or is None
    when nothing usable did (text with a lone surrogate is refused before anything else).
    """
    if not check_text(text, filename, sink):
        return None
    if sys.getrecursionlimit() < 4000:
        sys.setrecursionlimit(4000)  # later passes recurse over up to MAX_NESTING levels
    errors_before = sink.error_count
    gc_was_enabled = gc.isenabled()
    gc.disable()  # the parse allocates many acyclic objects; collections would only cost time
    try:
        pp = preprocess(text, filename, sink, include_dirs=include_dirs, defines=defines,
                        stdlib_dir=stdlib_dir, sources=sources, prelude=prelude, access=access)
        lexed = lex(pp)
        reported = False
        if lexed.too_deep is not None:
            reported = True
            sink.error("E013", f"nesting too deep: brackets may nest at most {MAX_NESTING} levels",
                       tok_span(lexed.too_deep))
        items = RecoveringParser(lexed, sink,
                                 quiet_at_end=pp.cut_short or reported).run()
        limit_nesting(items, sink, reported)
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
    """Read ``path`` (UTF-8, at most MAX_SOURCE_BYTES) and parse it like
    :func:`parse_source`."""
    name = str(path)
    try:
        data = read_limited(path, MAX_SOURCE_BYTES, f"shader {show(name, 160)}")
    except BeamslError as e:
        sink.error("E043", e.message, Span(name, 0, 0, 0, 0))
        return None
    text = decode_source(data, name, sink)
    if text is None:
        return None
    return parse_source(text, name, sink, **options)


# ---------------------------------------------------------------- the LALR driver

MAX_SYNTAX_ERRORS = 20
MAX_RECOVERIES = 200
_WINDOW = 3  # tokens a recovery must let the parser accept
_MAX_POP = 600  # parser states a recovery may pop (besides going back to the top level)
_STAY_INSIDE = 16  # tokens past the first resume point to look for one that keeps brackets


class _SyntaxError(Exception):
    pass


class RecoveringParser:
    """Runs the LALR automaton over the tokens, building the AST with an AstBuilder of its
    own; reports and recovers from syntax errors."""

    def __init__(self, lexed: Lexed, sink: DiagnosticSink, *, quiet_at_end: bool = False) -> None:
        """``quiet_at_end``: the text stops early for a reason already reported (an
        unterminated comment or #if), so an unexpected end of file is not reported again."""
        self.toks = lexed.toks
        self.quiet_at_end = quiet_at_end
        self.lexed = lexed
        self.sink = sink
        self.tables = lalr_tables()
        self.builder = AstBuilder(sink)
        self.callbacks = self.tables.callbacks(self.builder)
        self.stack: list[Any] = [self.tables.start]
        self.values: list[Any] = []
        self.reported = 0
        self.recoveries = 0
        self.floor = 1  # recovery pops no state below this: the prelude's items are complete

    def _feed(self, tok: Tok) -> Any:
        """Shift ``tok`` after the reductions it calls for; at $END return the result."""
        stack, values, actions = self.stack, self.values, self.tables.actions
        callbacks = self.callbacks
        ty = tok.type
        while True:
            act = actions[stack[-1]].get(ty)
            if act is None:
                raise _SyntaxError()
            if act.__class__ is int:
                stack.append(act)
                values.append(tok)
                return None
            size, origin, rule = act
            if rule is None:
                del stack[-1]
            else:
                if size:
                    children = values[-size:]
                    del stack[-size:]
                    del values[-size:]
                else:
                    children = []
                values.append(callbacks[rule](children))
            stack.append(actions[stack[-1]][origin])
            if ty == "$END" and stack[-1] == self.tables.end:
                return values[-1]

    def run(self) -> list:
        """Parse every token; return the top-level items that parsed (all of them, or the
        complete ones when parsing stopped early)."""
        items = self._parse()
        self.builder.finish()
        return items

    def _parse(self) -> list:
        toks = self.toks
        i = 0
        quiet_until = -1
        feed = self._feed
        prelude_end = self.lexed.prelude_end
        while True:
            tok = toks[i]
            if i == prelude_end and i:
                self._close_prelude()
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
                                            "the body of the one above", tok_span(h))
                    i = header
                    quiet_until = i + 3
                    continue
                explained = tok.type == "$END" and self.quiet_at_end
                if not explained and (tok.type == "BAD" or i >= quiet_until):
                    self._report(i, expected)
                self.recoveries += 1
                if self.reported >= MAX_SYNTAX_ERRORS or self.recoveries > MAX_RECOVERIES:
                    self.sink.error("E012", "too many syntax errors; stopping here", tok_span(tok))
                    return self._harvest()
                nxt = self._recover(i) if tok.type != "$END" else self._close_at_end()
                if nxt is None:
                    return self._harvest()
                for k in range(i + 1, nxt):  # a bad character is an error wherever it is
                    if toks[k].type == "BAD" and self.reported < MAX_SYNTAX_ERRORS:
                        self._report(k, set())
                i = nxt
                quiet_until = i + 3

    def _close_prelude(self) -> None:
        """Make the reductions a new top-level item would (a const here), so that the
        prelude's last item is complete and a recovery in the user's text cannot reopen it."""
        stack, values, actions = self.stack, self.values, self.tables.actions
        while True:
            act = actions[stack[-1]].get("CONST")
            if act is None:
                return
            if act.__class__ is int:
                self.floor = len(stack)
                return
            size, origin, rule = act
            if rule is None:
                return
            if size:
                children = values[-size:]
                del stack[-size:]
                del values[-size:]
            else:
                children = []
            values.append(self.callbacks[rule](children))
            stack.append(actions[stack[-1]][origin])

    def _report(self, i: int, expected: set[str]) -> None:
        tok = self.toks[i]
        self.reported += 1
        if tok.type == "BAD":
            code, msg = tok.value
            self.sink.error(code, msg, tok_span(tok))
            return
        prev = self.toks[i - 1] if i > 0 else None
        if tok.type in ("INC", "DEC"):
            self.sink.error("E010", _incdec_message(tok, expected), tok_span(tok))
            return
        if tok.type == "$END":
            if self.lexed.unclosed:
                o = self.lexed.unclosed[-1]
                closer = SPELLING[OPENERS[o.type]]
                self.sink.error("E011", f"unexpected end of file: missing {closer}", tok_span(tok),
                                [Note(f"to close this '{o.value}'", tok_span(o))])
            else:
                self.sink.error("E011", "unexpected end of file; expected "
                                        + describe_expected(expected), tok_span(tok))
            return
        if ("SEMI" in expected and prev is not None and prev.type in ENDS_EXPR
                and len(expected & BINARY_OPS) >= 4):
            f, _, _, el, ec = prev.pos
            self.sink.error("E010", f"expected ';' after expression (found {describe_found(tok)})",
                            Span(f, el, ec, el, ec + 1))
            return
        self.sink.error("E010", f"unexpected {describe_found(tok)}; expected "
                                + describe_expected(expected), tok_span(tok))

    def _synthetic(self, ty: str, i: int) -> Tok:
        ref = self.toks[i - 1] if i > 0 else self.toks[i]
        f, _, _, el, ec = ref.pos
        return Tok(ty, SPELLING[ty].strip("'"), (f, el, ec, el, ec + 1))

    def _recover(self, i: int) -> int | None:
        """Insert one token, or skip tokens and pop states, so that parsing can go on;
        returns the index of the token to continue with.

        A skip to token j is *consistent* when the brackets left open on the parser's stack
        are those the text still has open at j (see ``_KeptBrackets``).  The first consistent
        resume point wins if there is one within _STAY_INSIDE tokens of the first resume
        point of any kind; otherwise that first one does.
        """
        toks, tables, stack = self.toks, self.tables, self.stack
        actions = tables.actions
        window = [t.type for t in toks[i:i + _WINDOW]]
        if toks[i].type != "BAD":
            for ins in ("SEMI", "RPAR", "RSQB", "RBRACE"):
                if tables.accepted(stack, [ins] + window) == 1 + len(window):
                    self._feed(self._synthetic(ins, i))
                    return i
        floor = self.floor
        lowest = max(floor, len(stack) - _MAX_POP)
        depths = [*range(len(stack), lowest - 1, -1), *([floor] if lowest > floor else [])]
        brackets = _KeptBrackets(self.values, self.lexed.closer_of)
        first: tuple[int, int] | None = None
        for j in range(i, len(toks)):
            if first is not None and j > first[0] + _STAY_INSIDE:
                break
            t = toks[j].type
            if t == "BAD":
                continue
            lo, hi = brackets.depth_range(j, len(stack))
            la = _lookahead(toks, j)
            for depth in depths:
                if j == i and depth == len(stack):
                    continue
                consistent = lo <= depth <= hi
                if first is not None and not consistent:
                    continue
                if t not in actions[stack[depth - 1]]:
                    continue
                if tables.accepted(stack[:depth], la) == len(la):
                    if consistent:
                        return self._resume(j, depth)
                    first = (j, depth)
        return self._resume(*first) if first is not None else None

    def _resume(self, j: int, depth: int) -> int:
        del self.stack[depth:]
        del self.values[depth - 1:]
        return j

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
            elif isinstance(v, list) and not isinstance(v, Decls):
                todo.extend(reversed(v))
        return out


def _lookahead(toks: list[Tok], j: int) -> list[str]:
    """The types of the tokens a recovery resuming at ``j`` must be able to take: up to
    _WINDOW of them, stopping before a bad token (which is reported on its own)."""
    out: list[str] = []
    for t in toks[j:j + _WINDOW]:
        if t.type == "BAD":
            break
        out.append(t.type)
    return out


def _incdec_message(tok: Tok, expected: set[str]) -> str:
    """Why '++' or '--' is out of place: they only make statements, never expressions."""
    msg = (f"unexpected '{tok.value}': '++' and '--' only make statements (i++; or i--;), "
           "they are not operators inside expressions")
    if tok.type == "DEC" and "INT" in expected:  # where an operand goes, so '-' '-' was meant
        msg += "; for a double negation write -(-x)"
    return msg


class _KeptBrackets:
    """Which parser stack depths keep the brackets the text still has open at a token.

    The brackets open on the value stack (not closed there) whose closing bracket comes at
    or after the resume token must stay; those closed before it must go.  Brackets the text
    never closes properly constrain nothing.
    """

    def __init__(self, values: list, closer_of: dict[int, int]) -> None:
        open_at: list[int] = []
        for k, v in enumerate(values):
            if v.__class__ is not Tok:
                continue
            if v.type in OPENERS:
                open_at.append(k)
            elif v.type in CLOSERS:
                want = CLOSERS[v.type]
                for n in range(len(open_at) - 1, -1, -1):
                    if values[open_at[n]].type == want:
                        del open_at[n:]
                        break
        matched = sorted((closer_of[id(values[k])], k) for k in open_at
                         if id(values[k]) in closer_of)
        self.closes = [c for c, _ in matched]
        self.at = [k for _, k in matched]
        # lowest depth that keeps every bracket from the n-th (in closing order) on
        self.lowest = [1] * (len(matched) + 1)
        for n in range(len(matched) - 1, -1, -1):
            self.lowest[n] = max(self.lowest[n + 1], self.at[n] + 2)
        self.dropped = 0
        self.highest: int | None = None

    def depth_range(self, j: int, height: int) -> tuple[int, int]:
        """The stack depths (lowest, highest) consistent with resuming at token ``j``;
        ``j`` must not decrease from one call to the next."""
        while self.dropped < len(self.closes) and self.closes[self.dropped] < j:
            d = self.at[self.dropped] + 1
            self.highest = d if self.highest is None else min(self.highest, d)
            self.dropped += 1
        hi = height if self.highest is None else min(self.highest, height)
        return self.lowest[self.dropped], hi


# ---------------------------------------------------------------- syntax errors in words

SPELLING: dict[str, str] = {
    **{v: f"'{k}'" for k, v in PUNCT.items()},
    **{v: f"'{k}'" for k, v in KEYWORDS.items() if v != "TYPE"},
    "NAME": "a name", "INT": "a number", "FLOAT": "a number", "STRING": "a string",
    "TYPE": "a type", "$END": "end of file", "BAD": "a bad token",
}
_EXPR_START = {"NAME", "INT", "FLOAT", "STRING", "TRUE", "FALSE", "LPAR", "MINUS", "PLUS", "BANG",
               "TYPE"}
BINARY_OPS = {"OROR", "ANDAND", "EQEQ", "NOTEQ", "LT", "LE", "GT", "GE", "PLUS", "MINUS", "STAR",
              "SLASH", "PERCENT", "CARET", "QUESTION", "DOT", "LSQB"}
_STMT_START = _EXPR_START | {"IF", "FOR", "RETURN", "WHILE", "DO", "BREAK", "CONTINUE", "LBRACE",
                             "SEMI", "INC", "DEC"}
ENDS_EXPR = {"NAME", "INT", "FLOAT", "STRING", "TRUE", "FALSE", "RPAR", "RSQB"}
_LIST_ORDER = ["SEMI", "RPAR", "RBRACE", "RSQB", "RMETA", "COMMA", "COLON", "ASSIGN", "LPAR",
               "LBRACE", "TYPE", "NAME", "CONST"]


def describe_expected(expected: Iterable[str]) -> str:
    """The terminals ``expected`` in words, grouped (a statement, an operator), at most five."""
    exp = set(expected) - {"BAD"}
    items: list[str] = []
    grouped_stmt = {"IF", "FOR", "RETURN"} <= exp
    grouped_ops = len(exp & BINARY_OPS) >= 4
    grouped_expr = "INT" in exp and "NAME" in exp
    if {"CONST", "TYPE", "NAME"} <= exp:
        exp -= {"CONST", "TYPE", "NAME"}
        items.append("a function, const or shader declaration")
    if grouped_stmt:
        exp -= _STMT_START
    if grouped_ops:
        exp -= BINARY_OPS
    if grouped_expr:
        exp -= _EXPR_START
    for t in _LIST_ORDER:
        if t in exp:
            items.append(SPELLING[t])
            exp.discard(t)
    items += sorted(SPELLING.get(t, t) for t in exp if t != "$END")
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


def describe_found(t: Tok) -> str:
    """Token ``t`` in words, for "unexpected ..." messages."""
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
    return SPELLING.get(t.type, t.type)
