"""Every builtin overload and every operator, evaluated by the reference interpreter and
compared with values worked out by hand (``math`` and the edge rules of
``beamsl/lang/semantics.py`` written down again here, not imported)."""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pytest

import beamsl
from beamsl.lang import ast as A
from beamsl.lang.builtins import BUILTINS
from beamsl.lang.interp import Interpreter
from beamsl.lang.types import Type
from beamsl.renderer.bind import BoundTexture
from beamsl.renderer.texture import texture_from_array
from shader_util import checked_expr, eval_expr, expr_shader

LOG_FLT_MIN = -126 * math.log(2.0)  # log(FLT_MIN) = log(2^-126) = -87.336...
E88 = math.exp(88.0)
PI = math.pi


@dataclass(frozen=True)
class Case:
    """``expr`` evaluates to ``want`` (a number or three) of type ``type``."""

    expr: str
    want: float | tuple[float, float, float]
    type: Type

    @property
    def id(self) -> str:
        return self.expr


def _lit(x: float) -> str:
    return f"({x!r})" if x < 0 or math.isinf(x) else repr(float(x))


def _triple(tname: str, xs: list[float]) -> str:
    return f"{tname}({', '.join(_lit(x) for x in xs)})"


F, I, C, V, B = Type.FLOAT, Type.INT, Type.COLOR, Type.VECTOR, Type.BOOL

# name -> [(x, f(x))]: at least three points, written out by hand; colour/vector
# overloads take the first three points as components.
UNARY: dict[str, list[tuple[float, float]]] = {
    "sin": [(0.5, math.sin(0.5)), (-2.0, math.sin(-2.0)), (0.0, 0.0)],
    "cos": [(0.5, math.cos(0.5)), (-2.0, math.cos(-2.0)), (0.0, 1.0)],
    "tan": [(0.5, math.tan(0.5)), (-1.0, math.tan(-1.0)), (0.0, 0.0)],
    "asin": [(0.5, PI / 6), (2.0, PI / 2), (-3.0, -PI / 2)],
    "acos": [(0.5, PI / 3), (2.0, 0.0), (-2.0, PI)],
    "atan": [(1.0, PI / 4), (-1.0, -PI / 4), (0.0, 0.0)],
    "sinh": [(1.0, (math.e - 1 / math.e) / 2), (-0.5, math.sinh(-0.5)), (0.0, 0.0)],
    "cosh": [(1.0, (math.e + 1 / math.e) / 2), (-0.5, math.cosh(0.5)), (0.0, 1.0)],
    "tanh": [(0.5, math.tanh(0.5)), (-20.0, -1.0), (0.0, 0.0)],
    "exp": [(1.0, math.e), (1000.0, E88), (-1000.0, 0.0), (88.0, E88), (0.0, 1.0)],
    "exp2": [(3.0, 8.0), (1000.0, E88), (-1.0, 0.5)],
    "log": [(math.e, 1.0), (0.0, LOG_FLT_MIN), (-1.0, LOG_FLT_MIN)],
    "log2": [(8.0, 3.0), (0.0, -126.0), (-5.0, -126.0)],
    "log10": [(1000.0, 3.0), (0.0, -126 * math.log10(2.0)), (-1.0, -126 * math.log10(2.0))],
    "sqrt": [(9.0, 3.0), (-4.0, 0.0), (0.0, 0.0), (2.0, math.sqrt(2.0))],
    "inversesqrt": [(4.0, 0.5), (0.0, 0.0), (-1.0, 0.0)],
    "abs": [(-2.5, 2.5), (3.0, 3.0), (0.0, 0.0)],
    "floor": [(-2.5, -3.0), (2.5, 2.0), (3.0, 3.0)],
    "ceil": [(-2.5, -2.0), (2.1, 3.0), (3.0, 3.0)],
    "round": [(2.5, 3.0), (-2.5, -3.0), (1.4, 1.0), (-0.4, 0.0)],
    "trunc": [(-2.7, -2.0), (2.7, 2.0), (0.5, 0.0)],
    "fract": [(-1.25, 0.75), (2.75, 0.75), (3.0, 0.0)],
    "sign": [(-3.0, -1.0), (0.0, 0.0), (2.0, 1.0)],
    "radians": [(180.0, PI), (-90.0, -PI / 2), (0.0, 0.0)],
    "degrees": [(PI, 180.0), (-PI / 2, -90.0), (0.0, 0.0)],
}

# name -> [(a, b, f(a, b))]; the first three points share b, for the (triple, float)
# overloads.
BINARY: dict[str, list[tuple[float, float, float]]] = {
    "pow": [(2.0, 3.0, 8.0), (-2.0, 3.0, -8.0), (0.0, 3.0, 0.0), (0.0, 0.0, 1.0),
            (-8.0, 1.0 / 3.0, 0.0), (-2.0, 2.0, 4.0), (4.0, 0.5, 2.0), (2.0, -1.0, 0.5),
            (0.0, -1.0, 0.0), (-3.0, 0.0, 1.0)],
    "atan2": [(1.0, 1.0, PI / 4), (-1.0, 1.0, -PI / 4), (0.0, 1.0, 0.0), (0.0, 0.0, 0.0),
              (1.0, -1.0, 3 * PI / 4), (-1.0, 0.0, -PI / 2), (0.0, -1.0, PI)],
    "fmod": [(5.5, 2.0, 1.5), (-5.5, 2.0, -1.5), (3.0, 2.0, 1.0), (5.5, 0.0, 0.0),
             (5.5, -2.0, 1.5)],
    "mod": [(5.5, 2.0, 1.5), (-5.5, 2.0, 0.5), (-1.0, 2.0, 1.0), (5.5, 0.0, 0.0),
            (5.5, -2.0, -0.5)],
    "min": [(1.0, 2.0, 1.0), (3.0, 2.0, 2.0), (-1.0, 2.0, -1.0), (-1.0, -3.0, -3.0)],
    "max": [(1.0, 2.0, 2.0), (3.0, 2.0, 3.0), (-1.0, 2.0, 2.0), (-1.0, -3.0, -1.0)],
    "step": [(0.5, 0.7, 1.0), (0.7, 0.7, 1.0), (0.9, 0.7, 0.0), (0.5, 0.4, 0.0)],
}

# name -> [(a, b, c, f(a, b, c))]; the first three points share b and c (clamp, mix:
# for (triple, float, float) and (triple, triple, float)) or a and b (smoothstep:
# for (float, float, triple)).
TERNARY: dict[str, list[tuple[float, float, float, float]]] = {
    "clamp": [(5.0, 0.0, 3.0, 3.0), (-1.0, 0.0, 3.0, 0.0), (2.0, 0.0, 3.0, 2.0),
              (0.5, 1.0, 1.0, 1.0)],
    "mix": [(1.0, 3.0, 0.25, 1.5), (0.0, 10.0, 0.25, 2.5), (-2.0, 2.0, 0.25, -1.0),
            (1.0, 3.0, 2.0, 5.0)],
    "smoothstep": [(0.0, 1.0, 0.5, 0.5), (0.0, 1.0, 0.25, 0.15625), (0.0, 1.0, 2.0, 1.0),
                   (1.0, 1.0, 0.5, 0.0), (1.0, 1.0, 1.0, 1.0), (2.0, 0.0, 0.5, 0.84375),
                   (0.0, 1.0, -1.0, 0.0)],
}


def _builtin_cases() -> list[Case]:
    out: list[Case] = []
    for name, pts in UNARY.items():
        out += [Case(f"{name}({_lit(x)})", y, F) for x, y in pts]
        xs, ys = [p[0] for p in pts[:3]], [p[1] for p in pts[:3]]
        out.append(Case(f"{name}({_triple('color', xs)})", tuple(ys), C))
        out.append(Case(f"{name}({_triple('vector', xs[::-1])})", tuple(ys[::-1]), V))
    out += [Case("abs(-3)", 3, I), Case("abs(4)", 4, I), Case("abs(-2147483647)", 2147483647, I)]
    for name, pts2 in BINARY.items():
        out += [Case(f"{name}({_lit(a)}, {_lit(b)})", y, F) for a, b, y in pts2]
        a3, b3, y3 = ([p[i] for p in pts2[:3]] for i in range(3))
        for tname, t in (("color", C), ("vector", V)):
            out.append(Case(f"{name}({_triple(tname, a3)}, {_triple(tname, b3)})", tuple(y3), t))
            out.append(Case(f"{name}({_triple(tname, a3)}, {_lit(b3[0])})", tuple(y3), t))
    out += [Case("min(2, -3)", -3, I), Case("max(2, -3)", 2, I), Case("min(2, 3.5)", 2.0, F),
            Case("max(-7, 0)", 0, I)]
    for name, pts3 in TERNARY.items():
        out += [Case(f"{name}({_lit(a)}, {_lit(b)}, {_lit(c)})", y, F) for a, b, c, y in pts3]
        a3, b3, c3, y3 = ([p[i] for p in pts3[:3]] for i in range(4))
        for tname, t in (("color", C), ("vector", V)):
            tr = lambda xs: _triple(tname, xs)  # noqa: E731
            out.append(Case(f"{name}({tr(a3)}, {tr(b3)}, {tr(c3)})", tuple(y3), t))
            if name == "smoothstep":
                out.append(Case(f"{name}({_lit(a3[0])}, {_lit(b3[0])}, {tr(c3)})", tuple(y3), t))
            elif name == "clamp":
                out.append(Case(f"{name}({tr(a3)}, {_lit(b3[0])}, {_lit(c3[0])})", tuple(y3), t))
            else:
                out.append(Case(f"{name}({tr(a3)}, {tr(b3)}, {_lit(c3[0])})", tuple(y3), t))
    out += [Case("clamp(5, 0, 3)", 3, I), Case("clamp(-5, 0, 3)", 0, I),
            Case("clamp(2, 0, 3)", 2, I)]
    out += [
        Case("dot(vector(1, 2, 3), vector(4, -5, 6))", 12.0, F),
        Case("dot(color(1, 2, 3), color(1, 1, 1))", 6.0, F),
        Case("length(vector(3, 4, 12))", 13.0, F),
        Case("length(color(2, 3, 6))", 7.0, F),
        Case("cross(vector(1, 0, 0), vector(0, 1, 0))", (0.0, 0.0, 1.0), V),
        Case("cross(vector(1, 2, 3), vector(4, 5, 6))", (-3.0, 6.0, -3.0), V),
        Case("distance(vector(1, 2, 3), vector(4, 6, 3))", 5.0, F),
        Case("normalize(vector(3, 0, 4))", (0.6, 0.0, 0.8), V),
        Case("normalize(vector(0))", (0.0, 0.0, 0.0), V),
        Case("luminance(color(1, 0, 0))", 0.2126, F),
        Case("luminance(color(0, 1, 0))", 0.7152, F),
        Case("luminance(color(2))", 2.0, F),
        Case("isnan(1.0)", 0, B), Case("isinf(1.0)", 0, B), Case("isfinite(1.0)", 1, B),
        Case("noise(3.0)", 0.5, F), Case("noise(-2.0)", 0.5, F),
        Case("noise(vector(1, 2, 3))", 0.5, F), Case("snoise(2.0)", 0.0, F),
        Case("snoise(vector(-1, 0, 4))", 0.0, F),
        Case("cellnoise(1.2) - cellnoise(1.7)", 0.0, F),
        Case("cellnoise(vector(1.2, 2.7, -0.5)) - cellnoise(vector(1.9, 2.1, -0.1))", 0.0, F),
        Case("hash(7) >= 0.0 && hash(7) < 1.0", 1, B),
        Case("hash(3, 4) >= 0.0 && hash(3, 4) < 1.0", 1, B),
        Case("hash(3, 4, 5) >= 0.0 && hash(3, 4, 5) < 1.0 && hash(3, 4, 5) != hash(3, 4, 6)", 1, B),
        Case('spline("linear", 0.25, 0, 1, 3, 4)', 1.5, F),
        Case('spline("linear", 0.75, 0, 1, 3, 7, 9)', 5.0, F),
        Case('spline("linear", 2.0, 0, 1, 3, 7, 9)', 7.0, F),
        Case('spline("linear", -1.0, 0, 1, 3, 7, 9)', 1.0, F),
        Case('spline("catmull-rom", 0.25, 0, 1, 3, 4)', 1.453125, F),
        Case('spline("catmull-rom", 1.0, 0, 1, 3, 4)', 3.0, F),
        Case('spline("bspline", 0.5, 0, 1, 4, 4)', 14.875 / 6, F),
        Case('spline("constant", 0.5, 0, 1, 3, 4)', 1.0, F),
        Case('spline("constant", 0.75, 0, 1, 3, 7, 9)', 3.0, F),
        Case('spline("monotone-cubic", 0.25, 0, 1, 3, 4)', 1.4375, F),
        Case('spline("monotone-cubic", 0.5, 0, 1, 1, 2)', 1.0, F),
        Case('spline("linear", 0.25, color(0), color(1, 2, 3), color(3, 2, 1), color(0))',
             (1.5, 2.0, 2.5), C),
        Case('tex("ramp", 0.375)', (1.0, 10.0, 0.0), C),
        Case('tex("ramp", 0.25)', (0.5, 5.0, 0.0), C),
        Case('tex("ramp", 1.875)', (3.0, 30.0, 0.0), C),
        Case('tex("ramp", 0.0)', (1.5, 15.0, 0.0), C),
    ]
    return out


BUILTIN_CASES = _builtin_cases()

OPERATOR_CASES: list[Case] = [
    # int arithmetic: 32-bit two's complement, truncating division, dividend's sign
    Case("7 / 2", 3, I), Case("-7 / 2", -3, I), Case("7 / -2", -3, I), Case("-7 / -2", 3, I),
    Case("7 % 3", 1, I), Case("-7 % 3", -1, I), Case("7 % -3", 1, I), Case("-7 % -3", -1, I),
    Case("7 / 0", 0, I), Case("7 % 0", 0, I), Case("0 / 0", 0, I),
    Case("2147483647 + 1", -2147483648, I), Case("2147483647 * 2", -2, I),
    Case("-2147483647 - 2", 2147483647, I), Case("3 * 4 - 5", 7, I), Case("+3", 3, I),
    Case("-(3)", -3, I), Case("true + true", 2, I), Case("1 + 2 * 3 - 8 / 4", 5, I),
    # float arithmetic with the defined edges
    Case("1.0 / 0.0", 0.0, F), Case("-1.0 / 0", 0.0, F), Case("7.5 / 2", 3.75, F),
    Case("5.5 % 2.0", 1.5, F), Case("-5.5 % 2.0", -1.5, F), Case("5.5 % 0.0", 0.0, F),
    Case("1.5 + 2", 3.5, F), Case("1.5 - 2", -0.5, F), Case("1.5 * 2", 3.0, F),
    Case("-1.5", -1.5, F), Case("+1.5", 1.5, F),
    Case("2.0 ^ 10", 1024.0, F), Case("2 ^ 3", 8.0, F), Case("0.0 ^ 0.0", 1.0, F),
    Case("(-8.0) ^ (1.0 / 3.0)", 0.0, F), Case("(-2.0) ^ 3", -8.0, F),
    Case("-2 ^ 2", -4.0, F), Case("2 ^ 3 ^ 2", 512.0, F), Case("2 ^ -1", 0.5, F),
    Case("0 ^ -2", 0.0, F),
    # comparisons and logic
    Case("1 < 2", 1, B), Case("2 <= 2", 1, B), Case("3 > 4", 0, B), Case("3 >= 3.0", 1, B),
    Case("1 == 1.0", 1, B), Case("1 != 1", 0, B), Case("true == false", 0, B),
    Case("true != false", 1, B), Case("2.5 > 2", 1, B), Case("-1 < -1", 0, B),
    Case("color(1, 2, 3) == color(1, 2, 3)", 1, B), Case("color(1, 2, 3) != color(1, 2, 4)", 1, B),
    Case("color(1, 2, 3) == color(1, 2, 4)", 0, B), Case("vector(1) == 1", 1, B),
    Case("true && false", 0, B), Case("true || false", 1, B), Case("false || false", 0, B),
    Case("!true", 0, B), Case("!0", 1, B), Case("!2.5", 0, B), Case("0.5 && 2", 1, B),
    Case("0 || 0.0", 0, B),
    # ?: promotes its branches to a common type
    Case("true ? 1 : 2.5", 1.0, F), Case("false ? color(1) : 2", (2.0, 2.0, 2.0), C),
    Case("1 < 0 ? 3 : 4", 4, I),
    # triples: componentwise, floats promote to grey
    Case("color(1, 2, 3) * 2", (2.0, 4.0, 6.0), C), Case("2.0 - color(1, 2, 3)", (1.0, 0.0, -1.0), C),
    Case("color(1, 2, 3) / 0", (0.0, 0.0, 0.0), C), Case("color(6) / color(1, 2, 3)", (6.0, 3.0, 2.0), C),
    Case("color(1, 2, 3) + color(2)", (3.0, 4.0, 5.0), C), Case("-vector(1, -2, 3)", (-1.0, 2.0, -3.0), V),
    Case("vector(1, 2, 3) % 2", (1.0, 0.0, 1.0), V), Case("color(1, 2, 3) ^ 2", (1.0, 4.0, 9.0), C),
    Case("color(2) ^ color(1, 2, 3)", (2.0, 4.0, 8.0), C), Case("vector(5) - 1", (4.0, 4.0, 4.0), V),
    # conversions
    Case("float(7) / 2", 3.5, F), Case("int(2.7)", 2, I), Case("int(-2.7)", -2, I),
    Case("int(1e20)", 2147483647, I), Case("int(-1e20)", -2147483648, I), Case("int(true)", 1, I),
    Case("bool(2.5)", 1, B), Case("bool(0)", 0, B), Case("float(true)", 1.0, F),
    Case("color(0.5)", (0.5, 0.5, 0.5), C), Case("color(2)", (2.0, 2.0, 2.0), C),
    Case("vector(color(1, 2, 3))", (1.0, 2.0, 3.0), V), Case("color(vector(4, 5, 6))", (4.0, 5.0, 6.0), C),
    Case("color(1, 2, 3).g", 2.0, F), Case("vector(4, 5, 6)[2]", 6.0, F),
    Case("vector(4, 5, 6).x", 4.0, F), Case("PI", PI, F), Case("PHASE_HG", 1, I),
]

RAMP = BoundTexture(texture_from_array([[0, 0, 0], [1, 10, 0], [2, 20, 0], [3, 30, 0]]),
                    "periodic")


def _check(case: Case) -> None:
    value, t = eval_expr(case.expr, textures={"ramp": RAMP})
    assert t == case.type, f"{case.expr}: type {t}, expected {case.type}"
    if t.is_triple:
        np.testing.assert_allclose(value[:, 0], case.want, rtol=1e-12, atol=1e-12)
    elif t in (I, B):
        assert value[0] == case.want and float(value[0]).is_integer()
    else:
        np.testing.assert_allclose(value[0], case.want, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("case", BUILTIN_CASES, ids=lambda c: c.id)
def test_builtin(case: Case) -> None:
    _check(case)


@pytest.mark.parametrize("case", OPERATOR_CASES, ids=lambda c: c.id)
def test_operator(case: Case) -> None:
    _check(case)


def _overloads_used(cases: list[Case]) -> set[int]:
    used: set[int] = set()
    for case in cases:
        for n in A.walk(checked_expr(expr_shader(case.expr))):
            if isinstance(n, A.Call):
                used.add(id(n.ref))
    return used


def test_every_overload_has_a_case() -> None:
    used = _overloads_used(BUILTIN_CASES)
    missing = [ov.signature() for ovs in BUILTINS.values() for ov in ovs if id(ov) not in used]
    assert not missing, f"builtins without a test case: {missing}"


def test_every_operator_has_a_case() -> None:
    binary, unary = set(), set()
    for case in OPERATOR_CASES:
        for n in A.walk(checked_expr(expr_shader(case.expr))):
            if isinstance(n, A.Binary):
                binary.add((n.op, n.left.type))
            elif isinstance(n, A.Unary):
                unary.add((n.op, n.operand.type))
    ops = {op for op, _ in binary}
    assert ops == {"+", "-", "*", "/", "%", "^", "==", "!=", "<", "<=", ">", ">=", "&&", "||"}
    assert {op for op, _ in unary} == {"-", "+", "!"}
    for op in "+-*/%":
        assert {(op, I), (op, F)} <= binary, op
    for op in "+-*/%^":
        assert (op, C) in binary or (op, V) in binary, op


def test_varying_arguments_evaluate_per_sample() -> None:
    xs = np.array([0.5, -2.0, 9.0, -4.0, 0.0, 1000.0])
    for expr, fn in (("sqrt(u)", lambda x: math.sqrt(max(x, 0.0))),
                     ("exp(u)", lambda x: math.exp(min(x, 88.0))),
                     ("acos(u)", lambda x: math.acos(min(max(x, -1.0), 1.0))),
                     ("log(u)", lambda x: math.log(x) if x > 0 else LOG_FLT_MIN),
                     ("u / (u - 9.0)", lambda x: x / (x - 9.0) if x != 9.0 else 0.0),
                     ("pow(u, 3.0)", lambda x: x ** 3),
                     ("int(u) % 3", lambda x: math.fmod(int(x), 3))):
        value, _ = eval_expr(expr, {"u": xs}, n=xs.size)
        np.testing.assert_allclose(value, [fn(x) for x in xs], rtol=1e-12, err_msg=expr)


def test_nan_and_infinity_inputs() -> None:
    xs = np.array([np.nan, np.inf, -np.inf, 1.0, 0.0, -1e30, 3e9])
    env, n = {"u": xs}, xs.size
    assert eval_expr("isnan(u)", env, n)[0].tolist() == [1, 0, 0, 0, 0, 0, 0]
    assert eval_expr("isinf(u)", env, n)[0].tolist() == [0, 1, 1, 0, 0, 0, 0]
    assert eval_expr("isfinite(u)", env, n)[0].tolist() == [0, 0, 0, 1, 1, 1, 1]
    # float -> int truncates and saturates; NaN gives 0
    assert eval_expr("int(u)", env, n)[0].tolist() == [0, 2147483647, -2147483648, 1, 0,
                                                       -2147483648, 2147483647]
    assert eval_expr("exp(u)", env, n)[0][1:].tolist() == [E88, 0.0, math.e, 1.0, 0.0, E88]


def test_vector_and_color_do_not_mix() -> None:
    for expr, code in (("color(1) + vector(1)", "E105"), ("vector(1) * color(1)", "E105"),
                       ("color(1) < color(2)", "E105"), ("2 ^ color(1)", "E105"),
                       ("dot(color(1), vector(1))", "E102"), ("-true", "E106"),
                       ("!color(1)", "E106"), ("color(1, 2)", "E110"),
                       ("vector(1)[3]", "E126"), ("float(color(1))", "E110"), ("cross(color(1), color(2))", "E102"),
                       ('"ramp" + 1', "E121")):
        with pytest.raises(beamsl.CompileError) as exc:
            expr_shader(expr)
        assert [d.code for d in exc.value.diagnostics] == [code], expr


def test_declarations_promote_float_to_color() -> None:
    sh = beamsl.compile("shader t() { color c = 2; vector p = 0.5; c.g = 7; "
                        "radiance = c * color(p); }")
    out = Interpreter(sh.program).run({}, 1)["radiance"][:, 0]
    assert out.tolist() == [1.0, 3.5, 1.0]
    with pytest.raises(beamsl.CompileError) as exc:
        beamsl.compile("shader t() { int i = 2.5; color c = vector(1); radiance = c * i; }")
    assert [d.code for d in exc.value.diagnostics] == ["E104", "E104"]


def test_noise_and_hash_ranges_and_cells() -> None:
    xs = np.linspace(-20.0, 20.0, 4001)
    zero = np.zeros_like(xs)
    env = {"u": xs, "v": np.sin(xs) * 7.0, "P": np.stack([xs, np.cos(xs) * 5.0, zero + 0.3])}
    n = xs.size
    noise, _ = eval_expr("noise(u)", env, n)
    snoise, _ = eval_expr("snoise(P)", env, n)
    cells, _ = eval_expr("cellnoise(u)", env, n)
    cells3, _ = eval_expr("cellnoise(P)", env, n)
    assert 0.0 <= noise.min() and noise.max() <= 1.0 and noise.std() > 0.05
    assert -1.0 <= snoise.min() and snoise.max() <= 1.0 and snoise.std() > 0.05
    assert 0.0 <= cells.min() and cells.max() < 1.0
    # constant on each unit cell, and not the same on every cell
    floor = np.floor(xs)
    for f in np.unique(floor)[:-1]:
        assert np.ptp(cells[floor == f]) == 0.0
    assert np.unique(cells).size == np.unique(floor).size
    assert 0.0 <= cells3.min() and cells3.max() < 1.0
    ints = {"beamID": np.arange(2000)}
    h1, _ = eval_expr("hash(beamID)", ints, 2000)
    h2, _ = eval_expr("hash(beamID, 5)", ints, 2000)
    h3, _ = eval_expr("hash(5, beamID)", ints, 2000)
    for h in (h1, h2, h3):
        assert 0.0 <= h.min() and h.max() < 1.0
        assert abs(h.mean() - 0.5) < 0.03 and np.unique(h).size == 2000
        assert np.histogram(h, bins=10, range=(0, 1))[0].min() > 150
    assert np.mean(h2 == h3) < 0.01
    again, _ = eval_expr("hash(beamID)", ints, 2000)
    assert np.array_equal(h1, again)
