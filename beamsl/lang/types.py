"""The beamsl type system: scalar and triple types, promotion rules, value rates."""
from __future__ import annotations

import enum


class Type(enum.Enum):
    """A beamsl value type. ``vector`` also answers to ``point`` and ``normal``."""

    VOID = "void"
    BOOL = "bool"
    INT = "int"
    FLOAT = "float"
    COLOR = "color"
    VECTOR = "vector"
    STRING = "string"

    @property
    def size(self) -> int:
        """Number of float components (3 for color/vector, else 1)."""
        return 3 if self in (Type.COLOR, Type.VECTOR) else 1

    @property
    def is_triple(self) -> bool:
        return self in (Type.COLOR, Type.VECTOR)

    @property
    def is_numeric(self) -> bool:
        return self in (Type.INT, Type.FLOAT, Type.COLOR, Type.VECTOR)

    def __str__(self) -> str:
        return self.value


TYPE_NAMES: dict[str, Type] = {
    "void": Type.VOID,
    "bool": Type.BOOL,
    "int": Type.INT,
    "float": Type.FLOAT,
    "color": Type.COLOR,
    "vector": Type.VECTOR,
    "point": Type.VECTOR,
    "normal": Type.VECTOR,
    "string": Type.STRING,
}

COMPONENTS: dict[Type, tuple[str, ...]] = {
    Type.COLOR: ("r", "g", "b"),
    Type.VECTOR: ("x", "y", "z"),
}


def can_promote(src: Type, dst: Type) -> bool:
    """Implicit conversions: bool->int->float->color/vector (a float promotes to grey)."""
    if src == dst:
        return True
    order = {Type.BOOL: 0, Type.INT: 1, Type.FLOAT: 2}
    if src in order and dst in order:
        return order[src] <= order[dst]
    if dst.is_triple and src in order and src != Type.BOOL:
        return True
    return False


def arithmetic_result(a: Type, b: Type) -> Type | None:
    """Result type of ``a op b`` for + - * / %, or None when the operands do not mix.

    color and vector do not mix implicitly (write ``color(v)`` to convert).
    """
    if not (a.is_numeric and b.is_numeric):
        return None
    if a.is_triple and b.is_triple:
        return a if a == b else None
    if a.is_triple:
        return a
    if b.is_triple:
        return b
    if Type.FLOAT in (a, b):
        return Type.FLOAT
    return Type.INT


class Rate(enum.IntEnum):
    """How often a value changes; drives specialisation and hoisting.

    CONSTANT: known at compile time.  SCENE: one value per render (parameters, medium).
    BEAM: one value per beam (beamID, power, attributes).  SAMPLE: per pixel x beam pair.
    """

    CONSTANT = 0
    SCENE = 1
    BEAM = 2
    SAMPLE = 3
