"""The one typed AST that the checker annotates and the interpreter, optimiser,
code generator and ``beamslc info`` all read.

The parser builds these nodes with ``type``/``rate``/``ref`` unset; the checker fills
them in.  Nodes are plain mutable dataclasses so passes can rewrite them in place.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Union

from .diagnostics import NO_SPAN, Span
from .types import Rate, Type


@dataclass(eq=False)
class Node:
    span: Span = field(default=NO_SPAN, kw_only=True)


# ---------------------------------------------------------------- expressions

@dataclass(eq=False)
class Expr(Node):
    type: Type | None = field(default=None, kw_only=True)
    rate: Rate = field(default=Rate.SAMPLE, kw_only=True)


@dataclass(eq=False)
class Literal(Expr):
    """int, float, bool or string constant.  ``value`` is a Python scalar, or a
    3-tuple of floats for folded colour/vector constants."""

    value: Any


@dataclass(eq=False)
class Name(Expr):
    id: str
    ref: "Symbol | None" = None


@dataclass(eq=False)
class Unary(Expr):
    op: str  # "-", "+", "!"
    operand: Expr


@dataclass(eq=False)
class Binary(Expr):
    op: str  # + - * / % ^ == != < <= > >= && ||
    left: Expr
    right: Expr


@dataclass(eq=False)
class Ternary(Expr):
    cond: Expr
    then: Expr
    other: Expr


@dataclass(eq=False)
class Call(Expr):
    """A call of a builtin or a user function.  ``ref`` is set by the checker to a
    ``builtins.Overload`` or a ``FunctionDecl``."""

    name: str
    args: list[Expr]
    ref: Any = None


@dataclass(eq=False)
class Construct(Expr):
    """``color(r, g, b)``, ``vector(x)``, ``float(i)``, ``int(x)``..."""

    target: Type
    args: list[Expr]


@dataclass(eq=False)
class Member(Expr):
    """Component access ``c.r``, ``v.x``; ``index`` is set by the checker."""

    obj: Expr
    field: str
    index: int = -1


@dataclass(eq=False)
class Index(Expr):
    """``c[i]`` on a colour or vector (i folded to a constant 0..2 by the checker)."""

    obj: Expr
    index_expr: Expr


# ---------------------------------------------------------------- symbols

@dataclass(eq=False)
class Symbol:
    """A named value.  kind: local | param | attribute | global | output | const."""

    name: str
    type: Type
    kind: str
    rate: Rate
    span: Span = NO_SPAN
    decl: Any = None  # the declaring node, when there is one
    value: Any = None  # for consts: the folded value


# ---------------------------------------------------------------- statements

@dataclass(eq=False)
class Stmt(Node):
    pass


@dataclass(eq=False)
class VarDecl(Stmt):
    type_name: str
    name: str
    init: Expr | None
    symbol: Symbol | None = None


@dataclass(eq=False)
class Assign(Stmt):
    """``target op= value``; target is a Name, Member or Index. op is "=", "+=", ..."""

    target: Expr
    op: str
    value: Expr


@dataclass(eq=False)
class ExprStmt(Stmt):
    expr: Expr


@dataclass(eq=False)
class Block(Stmt):
    body: list[Stmt]


@dataclass(eq=False)
class If(Stmt):
    cond: Expr
    then: Stmt
    other: Stmt | None


@dataclass(eq=False)
class For(Stmt):
    """``for (int i = start; i <op> stop; i += step) body``.

    The checker proves the trip count: start/stop/step must fold to integer
    constants, and ``trip_count`` records the proven bound.
    """

    init: VarDecl
    cond: Expr
    step: Assign
    body: Stmt
    trip_count: int = -1


@dataclass(eq=False)
class Return(Stmt):
    value: Expr | None


# ---------------------------------------------------------------- declarations

@dataclass(eq=False)
class Metadata(Node):
    """One ``[[ type name = value ]]`` entry; ``value`` is a folded Python value."""

    type_name: str
    name: str
    value_expr: Expr | None
    value: Any = None


@dataclass(eq=False)
class ShaderParam(Node):
    """A shader parameter; ``attribute`` parameters are bound per beam by name."""

    type_name: str
    name: str
    default: Expr
    metadata: list[Metadata]
    is_attribute: bool = False
    symbol: Symbol | None = None

    def meta(self, key: str, default: Any = None) -> Any:
        for m in self.metadata:
            if m.name == key:
                return m.value
        return default

    @property
    def interactive(self) -> bool:
        return bool(self.meta("interactive", False))


@dataclass(eq=False)
class FuncParam(Node):
    type_name: str
    name: str
    is_output: bool = False
    symbol: Symbol | None = None


@dataclass(eq=False)
class FunctionDecl(Node):
    ret_type_name: str
    name: str
    params: list[FuncParam]
    body: Block
    ret_type: Type | None = None
    used: bool = False


@dataclass(eq=False)
class ShaderDecl(Node):
    """``shader NAME(params) { body }``. ``kind`` names an entry of shader_kinds."""

    kind: str
    name: str
    params: list[ShaderParam]
    body: Block
    outputs_written: set[str] = field(default_factory=set)


@dataclass(eq=False)
class ConstDecl(Node):
    """A top-level ``const float NAME = expr;``."""

    type_name: str
    name: str
    value_expr: Expr
    symbol: Symbol | None = None


TopLevel = Union[FunctionDecl, ShaderDecl, ConstDecl]


@dataclass(eq=False)
class Program(Node):
    """A translation unit after preprocessing: user functions, consts and one shader."""

    items: list[TopLevel]
    main_file: str = "<string>"
    files: list[str] = field(default_factory=list)

    @property
    def shader(self) -> ShaderDecl | None:
        for it in self.items:
            if isinstance(it, ShaderDecl):
                return it
        return None

    @property
    def functions(self) -> list[FunctionDecl]:
        return [it for it in self.items if isinstance(it, FunctionDecl)]

    @property
    def consts(self) -> list[ConstDecl]:
        return [it for it in self.items if isinstance(it, ConstDecl)]


def walk(node: Any):
    """Yield ``node`` and every AST node below it, depth first."""
    stack = [node]
    while stack:
        n = stack.pop()
        if isinstance(n, list):
            stack.extend(reversed(n))
            continue
        if not isinstance(n, Node):
            continue
        yield n
        children = []
        for name, val in vars(n).items():
            if name in ("span", "type", "rate", "ref", "symbol", "decl"):
                continue
            if isinstance(val, (Node, list)):
                children.append(val)
        stack.extend(reversed(children))
