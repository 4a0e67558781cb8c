"""The nesting limit: statements and expressions nest at most MAX_NESTING levels.

Later passes recurse over the AST, so the parser cuts anything deeper (without recursing
itself) and reports it once.
"""
from __future__ import annotations

from . import ast
from .diagnostics import DiagnosticSink

MAX_NESTING = 256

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


def limit_nesting(items: list, sink: DiagnosticSink, reported: bool) -> None:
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

