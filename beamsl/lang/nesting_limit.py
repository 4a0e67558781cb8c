"""The nesting limit: statements and expressions nest at most MAX_NESTING levels.

Later passes recurse over the AST, so the parser cuts anything deeper (without recursing
itself) and reports it once.
"""
from __future__ import annotations

from ..base.diagnostics import DiagnosticSink
from . import ast

MAX_NESTING = 256

def _placeholder(node: ast.Node) -> ast.Node:
    if isinstance(node, ast.Expr):
        return ast.Literal(0, span=node.span)
    return ast.Block([], span=node.span)


def limit_nesting(items: list, sink: DiagnosticSink, reported: bool) -> None:
    """Cut statement/expression nesting beyond MAX_NESTING (one error), without recursion.

    Levels count from the top-level item's own expressions and body statements, so later
    recursive passes see at most MAX_NESTING + 2 levels.
    """
    todo: list[tuple[ast.Node, int]] = [(it, -1) for it in items]
    while todo:
        node, depth = todo.pop()
        # a declaration's body is at its own level, its parameters one below
        single = depth + (0 if isinstance(node, (ast.FunctionDecl, ast.ShaderDecl)) else 1)
        # in place and without a call per child: a 1 MB file has a million nodes
        for name in node.CHILDREN:
            val = getattr(node, name)
            if isinstance(val, list):
                for k, child in enumerate(val):
                    if _nest_check(child, depth + 1, sink, reported):
                        reported = True
                        val[k] = _placeholder(child)
                    else:
                        todo.append((child, depth + 1))
            elif val is not None:
                if _nest_check(val, single, sink, reported):
                    reported = True
                    setattr(node, name, _placeholder(val))
                else:
                    todo.append((val, single))


def _nest_check(child: ast.Node, depth: int, sink: DiagnosticSink, reported: bool) -> bool:
    if depth < MAX_NESTING:
        return False
    if not reported:
        sink.error("E013", f"nesting too deep: statements and expressions may nest at most "
                           f"{MAX_NESTING} levels", child.span)
    return True

