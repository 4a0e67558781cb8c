"""The one table of operators: type rule, float64 meaning and OpenCL spelling.

A row is read by every stage, as a builtin's row (``builtins``) is: the checker types
``a op b`` with ``Op.type_rule``, the constant folder and the interpreter evaluate it with
``Op.meaning`` (a function in ``semantics``), and the code generator lowers it with the
``CodeGen`` method ``op_<Op.lowering>``, which writes ``Op.cl`` (or ``cl_int`` on ints,
``cl_lanes`` on lanes, ``cl_by_uniform`` for lanes divided by a scalar).  A spelling is
either a runtime function (``bsl_...``, suffixed ``_s``/``_v``, see
``builtins.is_runtime_function``) or a format string of the operands' C expressions.
A new operator is one row here, its meaning in ``semantics`` and, if it needs one, its
runtime function; the parser must know its token.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable

from . import semantics as sem
from .types import Type, arithmetic_result

ARITHMETIC, COMPARISON, LOGICAL = "arithmetic", "comparison", "logical"


@dataclass(frozen=True)
class Typing:
    """A type rule's verdict: what each operand is converted to, and the result type."""

    operands: tuple[Type | None, ...]  # None: the operand is left as it is
    result: Type


@dataclass(frozen=True)
class Rejection:
    """A type rule's refusal: the diagnostic the checker reports."""

    code: str
    message: str


TypeRule = Callable[..., "Typing | Rejection"]  # (symbol, operand types...)


@dataclass(frozen=True)
class Op:
    symbol: str
    kind: str  # ARITHMETIC, COMPARISON or LOGICAL: how codegen lowers it, by default
    arity: int
    type_rule: TypeRule
    meaning: Callable[..., Any]  # meaning(operand type, operands...), float64 NumPy
    cl: str
    cl_int: str | None = None
    cl_lanes: str | None = None
    cl_by_uniform: str | None = None
    combine: str | None = None  # a comparison of triples: how the 3 results are joined
    lowering: str = ""  # CodeGen method op_<lowering>; "" lowers by kind
    short_circuit: bool | None = None  # a left operand of this truth value decides
    # how tightly a binary operator binds (the grammar's order, which a test checks);
    # the printer parenthesises from it
    precedence: int = 0
    right_assoc: bool = False

    @property
    def codegen_method(self) -> str:
        return "op_" + (self.lowering or self.kind)

    def spelling(self, t: Type, lanes: bool, by_uniform: bool = False) -> str:
        """The spelling for operands of type ``t`` (lanes: some operand has lanes;
        by_uniform: lanes divided by a scalar)."""
        if t == Type.INT and self.cl_int is not None:
            return self.cl_int
        if by_uniform and self.cl_by_uniform is not None:
            return self.cl_by_uniform
        if lanes and self.cl_lanes is not None:
            return self.cl_lanes
        return self.cl


# ------------------------------------------------------------------ type rules

def _invalid(op: str, lt: Type, rt: Type) -> str:
    return f"invalid operands to '{op}': {lt} and {rt}"


def _common(op: str, lt: Type, rt: Type) -> Type | Rejection:
    """The common type of numeric operands (bools count as ints), or why there is none."""
    bad = _invalid(op, lt, rt)
    if Type.STRING in (lt, rt):
        return Rejection("E121", f"strings are names only: {bad}")
    common = arithmetic_result(Type.INT if lt == Type.BOOL else lt,
                               Type.INT if rt == Type.BOOL else rt)
    if common is None:
        return Rejection("E105", bad + (" (convert with color(v) or vector(c))"
                                        if lt.is_triple and rt.is_triple else ""))
    return common


def arithmetic_rule(op: str, lt: Type, rt: Type) -> Typing | Rejection:
    common = _common(op, lt, rt)
    return common if isinstance(common, Rejection) else Typing((common, common), common)


def power_rule(op: str, lt: Type, rt: Type) -> Typing | Rejection:
    """Float or triple base; a triple to a scalar power keeps the exponent scalar."""
    common = _common(op, lt, rt)
    if isinstance(common, Rejection):
        return common
    if common == Type.INT:
        common = Type.FLOAT
    if rt.is_triple and not lt.is_triple:
        return Rejection("E105", _invalid(op, lt, rt))
    if lt.is_triple and rt in (Type.INT, Type.FLOAT):
        return Typing((common, Type.FLOAT), common)
    return Typing((common, common), common)


def equality_rule(op: str, lt: Type, rt: Type) -> Typing | Rejection:
    if lt == Type.BOOL and rt == Type.BOOL:
        return Typing((None, None), Type.BOOL)
    common = _common(op, lt, rt)
    return common if isinstance(common, Rejection) else Typing((common, common), Type.BOOL)


def ordering_rule(op: str, lt: Type, rt: Type) -> Typing | Rejection:
    common = _common(op, lt, rt)
    if isinstance(common, Rejection):
        return common
    if common.is_triple:
        return Rejection("E105", f"'{op}' compares numbers, not {common}s")
    return Typing((common, common), Type.BOOL)


def logical_rule(op: str, lt: Type, rt: Type) -> Typing | Rejection:
    """Operands stay as they are; the checker checks each as a condition."""
    if Type.STRING in (lt, rt):
        return Rejection("E121", f"strings are names only: {_invalid(op, lt, rt)}")
    return Typing((None, None), Type.BOOL)


def negation_rule(op: str, t: Type) -> Typing | Rejection:
    if not t.is_numeric:
        return Rejection("E106", f"unary '{op}' needs a number, not {t}")
    return Typing((None,), t)


def not_rule(op: str, t: Type) -> Typing | Rejection:
    if t not in (Type.BOOL, Type.INT, Type.FLOAT):
        return Rejection("E106", f"'{op}' needs a bool, int or float, not {t}")
    return Typing((None,), Type.BOOL)


# ------------------------------------------------------------------ the table

BINARY: dict[str, Op] = {}
UNARY: dict[str, Op] = {}


def _add(op: Op) -> None:
    (BINARY if op.arity == 2 else UNARY)[op.symbol] = op


# int + - * wrap in 32 bits through runtime functions: signed overflow is undefined in C
_add(Op("+", ARITHMETIC, 2, arithmetic_rule, sem.add, "({0} + {1})", cl_int="bsl_iadd",
        precedence=5))
_add(Op("-", ARITHMETIC, 2, arithmetic_rule, sem.sub, "({0} - {1})", cl_int="bsl_isub",
        precedence=5))
_add(Op("*", ARITHMETIC, 2, arithmetic_rule, sem.mul, "({0} * {1})", cl_int="bsl_imul",
        precedence=6))
_add(Op("/", ARITHMETIC, 2, arithmetic_rule, sem.div, "bsl_div", cl_int="bsl_idiv",
        cl_by_uniform="bsl_div_vs({0}, {1})", precedence=6))
_add(Op("%", ARITHMETIC, 2, arithmetic_rule, sem.rem, "bsl_fmod", cl_int="bsl_imod", precedence=6))
_add(Op("^", ARITHMETIC, 2, power_rule, sem.power, "bsl_pow", precedence=8, right_assoc=True))
_add(Op("==", COMPARISON, 2, equality_rule, sem.eq, "({0} == {1})", combine=" & ", precedence=3))
_add(Op("!=", COMPARISON, 2, equality_rule, sem.ne, "({0} != {1})", combine=" | ", precedence=3))
_add(Op("<", COMPARISON, 2, ordering_rule, sem.lt, "({0} < {1})", precedence=4))
_add(Op("<=", COMPARISON, 2, ordering_rule, sem.le, "({0} <= {1})", precedence=4))
_add(Op(">", COMPARISON, 2, ordering_rule, sem.gt, "({0} > {1})", precedence=4))
_add(Op(">=", COMPARISON, 2, ordering_rule, sem.ge, "({0} >= {1})", precedence=4))
# masks are 0/1 on scalars and 0/-1 on lanes, so & and | serve both
_add(Op("&&", LOGICAL, 2, logical_rule, sem.and_, "({0} & {1})", short_circuit=False, precedence=2))
_add(Op("||", LOGICAL, 2, logical_rule, sem.or_, "({0} | {1})", short_circuit=True, precedence=1))
_add(Op("-", ARITHMETIC, 1, negation_rule, sem.neg, "(-{0})", cl_int="bsl_ineg"))
_add(Op("+", ARITHMETIC, 1, negation_rule, sem.pos, "{0}"))
_add(Op("!", LOGICAL, 1, not_rule, sem.not_, "(!{0})", cl_lanes="BSL_NOT({0})"))
