"""The one typed AST that the checker annotates and the interpreter, optimiser,
code generator and ``beamslc info`` all read.

The parser builds these nodes with ``type``/``rate``/``ref`` unset; the checker fills
them in.  Nodes are plain mutable dataclasses so passes can rewrite them in place.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable, ClassVar, Iterator, Union

from ..base.diagnostics import NO_SPAN, Span
from .types import Rate, Type


@dataclass(eq=False)
class Node:
    # the fields holding child nodes (a node or a list of nodes), in source order: the one
    # description of the tree's shape that every walker reads (``children``, ``walk``,
    # ``replace_children``)
    CHILDREN: ClassVar[tuple[str, ...]] = ()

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
    CHILDREN: ClassVar[tuple[str, ...]] = ("operand",)
    op: str  # "-", "+", "!"
    operand: Expr


@dataclass(eq=False)
class Binary(Expr):
    CHILDREN: ClassVar[tuple[str, ...]] = ("left", "right")
    op: str  # + - * / % ^ == != < <= > >= && ||
    left: Expr
    right: Expr


@dataclass(eq=False)
class Ternary(Expr):
    CHILDREN: ClassVar[tuple[str, ...]] = ("cond", "then", "other")
    cond: Expr
    then: Expr
    other: Expr


@dataclass(eq=False)
class Call(Expr):
    """A call of a builtin or a user function.  ``ref`` is set by the checker to a
    ``builtins.Overload`` or a ``FunctionDecl``."""

    CHILDREN: ClassVar[tuple[str, ...]] = ("args",)
    name: str
    args: list[Expr]
    ref: Any = None


@dataclass(eq=False)
class Construct(Expr):
    """``color(r, g, b)``, ``vector(x)``, ``float(i)``, ``int(x)``..."""

    CHILDREN: ClassVar[tuple[str, ...]] = ("args",)
    target: Type
    args: list[Expr]


@dataclass(eq=False)
class Member(Expr):
    """Component access ``c.r``, ``v.x``; ``index`` is set by the checker."""

    CHILDREN: ClassVar[tuple[str, ...]] = ("obj",)
    obj: Expr
    field: str
    index: int = -1


@dataclass(eq=False)
class Index(Expr):
    """``c[i]`` on a colour or vector (i folded to a constant 0..2 by the checker)."""

    CHILDREN: ClassVar[tuple[str, ...]] = ("obj", "index_expr")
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
    CHILDREN: ClassVar[tuple[str, ...]] = ("init",)
    type_name: str
    name: str
    init: Expr | None
    symbol: Symbol | None = None


@dataclass(eq=False)
class Assign(Stmt):
    """``target op= value``; target is a Name, Member or Index. op is "=", "+=", ..."""

    CHILDREN: ClassVar[tuple[str, ...]] = ("target", "value")
    target: Expr
    op: str
    value: Expr


@dataclass(eq=False)
class ExprStmt(Stmt):
    CHILDREN: ClassVar[tuple[str, ...]] = ("expr",)
    expr: Expr


@dataclass(eq=False)
class Block(Stmt):
    CHILDREN: ClassVar[tuple[str, ...]] = ("body",)
    body: list[Stmt]


@dataclass(eq=False)
class If(Stmt):
    CHILDREN: ClassVar[tuple[str, ...]] = ("cond", "then", "other")
    cond: Expr
    then: Stmt
    other: Stmt | None


@dataclass(eq=False)
class For(Stmt):
    """``for (int i = start; i <op> stop; i += step) body``.

    The checker proves the trip count: start/stop/step must fold to integer
    constants, and ``trip_count`` records the proven bound.
    """

    CHILDREN: ClassVar[tuple[str, ...]] = ("init", "cond", "step", "body")
    init: VarDecl
    cond: Expr
    step: Assign
    body: Stmt
    trip_count: int = -1


@dataclass(eq=False)
class Return(Stmt):
    CHILDREN: ClassVar[tuple[str, ...]] = ("value",)
    value: Expr | None


# ---------------------------------------------------------------- declarations

@dataclass(eq=False)
class Metadata(Node):
    """One ``[[ type name = value ]]`` entry; ``value`` is a folded Python value."""

    CHILDREN: ClassVar[tuple[str, ...]] = ("value_expr",)
    type_name: str
    name: str
    value_expr: Expr | None
    value: Any = None


@dataclass(eq=False)
class ShaderParam(Node):
    """A shader parameter; ``attribute`` parameters are bound per beam by name."""

    CHILDREN: ClassVar[tuple[str, ...]] = ("default", "metadata")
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
    CHILDREN: ClassVar[tuple[str, ...]] = ("params", "body")
    ret_type_name: str
    name: str
    params: list[FuncParam]
    body: Block
    ret_type: Type | None = None
    used: bool = False


@dataclass(eq=False)
class ShaderDecl(Node):
    """``shader NAME(params) { body }``. ``kind`` names an entry of shader_kinds."""

    CHILDREN: ClassVar[tuple[str, ...]] = ("params", "body")
    kind: str
    name: str
    params: list[ShaderParam]
    body: Block
    outputs_written: set[str] = field(default_factory=set)


@dataclass(eq=False)
class ConstDecl(Node):
    """A top-level ``const float NAME = expr;``."""

    CHILDREN: ClassVar[tuple[str, ...]] = ("value_expr",)
    type_name: str
    name: str
    value_expr: Expr
    symbol: Symbol | None = None


TopLevel = Union[FunctionDecl, ShaderDecl, ConstDecl]


@dataclass(eq=False)
class Program(Node):
    """A translation unit after preprocessing: user functions, consts and one shader."""

    CHILDREN: ClassVar[tuple[str, ...]] = ("items",)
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


def children(node: Node) -> list[Node]:
    """The child nodes of ``node``, in source order."""
    out: list[Node] = []
    for name in node.CHILDREN:
        val = getattr(node, name)
        if isinstance(val, list):
            out.extend(val)
        elif val is not None:
            out.append(val)
    return out


def replace_children(node: Node, fn: Callable[[Node], Node]) -> None:
    """Replace each child ``c`` of ``node`` by ``fn(c)``, in source order (a list field gets
    a new list)."""
    for name in node.CHILDREN:
        val = getattr(node, name)
        if isinstance(val, list):
            setattr(node, name, [fn(c) for c in val])
        elif val is not None:
            setattr(node, name, fn(val))


def walk(node: Node | list[Node]) -> Iterator[Node]:
    """Yield ``node`` and every AST node below it, depth first, in source order."""
    stack = list(reversed(node)) if isinstance(node, list) else [node]
    while stack:
        n = stack.pop()
        yield n
        stack.extend(reversed(children(n)))
