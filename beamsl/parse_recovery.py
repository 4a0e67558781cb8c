"""The LALR driver: runs the automaton over the tokens, reports syntax errors and recovers.

Recovery inserts one token, or skips tokens and pops parser states, until the next few
tokens are accepted; a missing '}' before a new top-level item closes the open bodies.
Skipping prefers a resume point that keeps the brackets the text still has open, so that
a bad token inside an expression does not throw away the statement or block around it.
"""
from __future__ import annotations

from typing import Any

from lark import Tree

from . import ast
from .ast_builder import Decls
from .diagnostics import DiagnosticSink, Note, Span
from .lalr_tables import lalr_tables
from .lexer import CLOSERS, OPENERS, Lexed, Tok, tok_span
from .shader_kinds import SHADER_KINDS
from .syntax_messages import BINARY_OPS, ENDS_EXPR, SPELLING, describe_expected, describe_found

MAX_SYNTAX_ERRORS = 20
MAX_RECOVERIES = 200
_WINDOW = 3  # tokens a recovery must let the parser accept
_MAX_POP = 600  # parser states a recovery may pop (besides going back to the top level)
_STAY_INSIDE = 16  # tokens past the first resume point to look for one that keeps brackets


class _SyntaxError(Exception):
    pass


class RecoveringParser:
    """Runs the LALR automaton over the tokens; reports and recovers from syntax errors."""

    def __init__(self, lexed: Lexed, sink: DiagnosticSink, *, quiet_at_end: bool = False) -> None:
        """``quiet_at_end``: the text stops early for a reason already reported (an
        unterminated comment or #if), so an unexpected end of file is not reported again."""
        self.toks = lexed.toks
        self.quiet_at_end = quiet_at_end
        self.lexed = lexed
        self.sink = sink
        self.tables = lalr_tables()[1]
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
        """Parse every token; return the top-level items that parsed (all of them, or the
        complete ones when parsing stopped early)."""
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
                i = nxt
                quiet_until = i + 3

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
        lowest = max(1, len(stack) - _MAX_POP)
        depths = [*range(len(stack), lowest - 1, -1), *([1] if lowest > 1 else [])]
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
