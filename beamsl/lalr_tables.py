"""The lark LALR parser for ``grammar/beamsl.lark`` and its table in a form quick to run.

lark builds the table (cached on disk) with the AST callbacks attached, but beamsl feeds
it its own tokens, so the lark lexer is a placeholder.
"""
from __future__ import annotations

from typing import Any, Iterable, Sequence

from lark import Lark
from lark.lexer import Lexer
from lark.parsers.lalr_analysis import Shift

from .ast_builder import AstBuilder
from .paths import GRAMMAR_DIR, cache_subdir


class _TokenListLexer(Lexer):
    """Lark needs a lexer class; beamsl drives the LALR tables with its own tokens."""

    def __init__(self, lexer_conf: Any) -> None:
        pass

    def lex(self, lexer_state: Any, parser_state: Any) -> Iterable[Any]:
        return iter(())


class LalrTables:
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


_LARK: tuple[Lark, LalrTables] | None = None


def _cache_file() -> str | None:
    # lark checks the grammar's and its own version's hash on load and rebuilds on any
    # mismatch or unreadable (say half-written) file
    folder = cache_subdir()
    return str(folder / "grammar-lalr.cache") if folder is not None else None


def grammar() -> Lark:
    """The LALR parser for ``grammar/beamsl.lark`` (built once, its table cached on disk)."""
    return lalr_tables()[0]


def lalr_tables() -> tuple[Lark, LalrTables]:
    """The lark parser and its quick-to-run table, built on first use."""
    global _LARK
    if _LARK is None:
        path = str(GRAMMAR_DIR / "beamsl.lark")
        options: dict[str, Any] = dict(parser="lalr", lexer=_TokenListLexer, strict=True,
                                       transformer=AstBuilder())
        cache = _cache_file()
        try:
            lark = Lark.open(path, cache=cache if cache else False, **options)
        except OSError:
            lark = Lark.open(path, **options)
        _LARK = (lark, LalrTables(lark))
    return _LARK
