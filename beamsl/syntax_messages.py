"""Names and lists of tokens for syntax error messages (what was found, what was expected)."""
from __future__ import annotations

from typing import Iterable

from .lexer import KEYWORDS, PUNCT, Tok
from .preprocess import show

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
