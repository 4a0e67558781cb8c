"""Property tests over random well-typed expressions and random or mutated programs.

(a) constant folding gives the interpreter's value; (b) the optimiser (inlining,
specialisation, folding, propagation, dead code) does not change what a program computes;
(c) generated OpenCL agrees with the interpreter on well-conditioned random expressions;
(d) any text either compiles or raises CompileError with diagnostics, never anything else;
(e) the printer's text of an expression, checked or optimised, reads back to the same value.
"""
from __future__ import annotations

import re

from functools import lru_cache
from typing import Callable

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import beamsl
from beamsl.base.diagnostics import CompileError, diagnostics_json
from beamsl.lang.fold import fold
from beamsl.lang.interp import InterpError, Interpreter
from beamsl.lang.printer import expr_text
from beamsl.lang.types import Type
from shader_util import (batch_samples, batch_source, batch_values, checked_expr,
                         eval_kernel, expr_shader, make_samples, rel_err, run_cl, run_interp,
                         scene_values, specialisation_for)

S = st.SearchStrategy
F, I, C, B = "float", "int", "color", "bool"
FAST = settings(deadline=None, suppress_health_check=[HealthCheck.too_slow])
# the parser raises the recursion limit on first use; doing that before hypothesis runs
# a test keeps hypothesis from warning that it cannot restore the limit
beamsl.compile("shader warm() { }")


def _neg(x: float | int) -> str:
    return f"({x!r})" if repr(x).startswith("-") else repr(x)


FLOAT_LITERALS = st.one_of(
    st.floats(-20, 20, allow_nan=False).map(lambda x: _neg(round(x, 3))),
    st.sampled_from(["0.0", "1.0", "0.5", "1e30", "1e-30", "PI", "E", "HALF_PI", "(-1e30)"]))
INT_LITERALS = st.one_of(st.integers(-12, 12).map(_neg),
                         st.sampled_from(["2147483647", "(-2147483647)", "PHASE_HG", "0"]))

LEAVES: dict[str, dict[str, S[str]]] = {
    "const": {F: FLOAT_LITERALS, I: INT_LITERALS, B: st.sampled_from(["true", "false"]),
              C: st.sampled_from(["color(0.5)", "color(1, -2, 3)", "color(0)"])},
}
LEAVES["any"] = {
    F: st.one_of(FLOAT_LITERALS, st.sampled_from(["u", "v", "z", "radius", "pf", "theta",
                                                  "phase_g", "sigma_t.g", "P.y"])),
    I: st.one_of(INT_LITERALS, st.sampled_from(["beamID", "pi", "phase_model"])),
    B: st.sampled_from(["true", "false", "pb", "(u > 0.5)"]),
    C: st.sampled_from(["power", "pc", "sigma_s", "color(u, v, z)", "color(0.5)"]),
}
LEAVES["cl"] = {
    F: st.sampled_from(["u", "(v * 0.5)", "(z * 0.25)", "radius", "pf", "0.25", "(-0.75)",
                        "1.5", "2.0", "cos_theta"]),
    I: st.sampled_from(["beamID", "pi", "int(v * 2.0)", "3", "(-2)", "0", "7"]),
    B: st.sampled_from(["(u > 0.5)", "(beamID > 1)", "true", "(v < 1.0)", "pb"]),
    C: st.sampled_from(["power", "pc", "color(u, v * 0.5, z * 0.25)", "color(0.3, -0.2, 0.9)"]),
}

F1 = ["sin", "cos", "tan", "asin", "acos", "atan", "exp", "exp2", "log", "log2", "log10", "sqrt",
      "inversesqrt", "abs", "floor", "ceil", "round", "trunc", "fract", "sign", "tanh",
      "radians", "degrees"]
F2 = ["pow", "min", "max", "atan2", "fmod", "mod", "step"]
F3 = ["clamp", "mix", "smoothstep"]
ARITH = ["+", "-", "*", "/", "%"]
COMPARE = ["<", "<=", ">", ">=", "==", "!="]


def _nodes(t: str, sub: Callable[[str], S[str]]) -> list[S[str]]:
    """Every way the language builds a ``t`` from smaller expressions."""
    def bin_(a: str, ops: list[str], b: str) -> S[str]:
        return st.tuples(sub(a), st.sampled_from(ops), sub(b)).map(lambda x: f"({x[0]} {x[1]} {x[2]})")

    def call(names: list[str], *args: str) -> S[str]:
        return st.tuples(st.sampled_from(names), *[sub(a) for a in args]).map(
            lambda x: f"{x[0]}({', '.join(x[1:])})")

    tern = st.tuples(sub(B), sub(t), sub(t)).map(lambda x: f"({x[0]} ? {x[1]} : {x[2]})")
    if t == F:
        return [bin_(F, ARITH + ["^"], F), bin_(F, ARITH, I), bin_(I, ["^"], F),
                sub(F).map(lambda a: f"(-{a})"), call(F1, F), call(F2, F, F), call(F3, F, F, F),
                sub(I).map(lambda a: f"float({a})"), sub(C).map(lambda c: f"{c}.g"),
                call(["dot"], C, C), call(["luminance", "length"], C), tern,
                sub(C).map(lambda c: f"{c}[2]")]
    if t == I:
        return [bin_(I, ARITH, I), sub(I).map(lambda a: f"(-{a})"), sub(F).map(lambda a: f"int({a})"),
                call(["abs"], I), call(["min", "max"], I, I), call(["clamp"], I, I, I),
                sub(B).map(lambda b: f"int({b})"), tern]
    if t == B:
        return [bin_(F, COMPARE, F), bin_(I, COMPARE, I), bin_(C, ["==", "!="], C),
                bin_(B, ["&&", "||", "==", "!="], B), sub(B).map(lambda b: f"(!{b})"),
                sub(F).map(lambda a: f"bool({a})"), call(["isnan", "isfinite"], F), tern]
    return [st.tuples(sub(F), sub(F), sub(F)).map(lambda x: f"color({', '.join(x)})"),
            sub(F).map(lambda a: f"color({a})"), bin_(C, ARITH, C), bin_(C, ARITH, F),
            bin_(F, ["+", "-", "*", "/"], C), bin_(C, ["^"], F), sub(C).map(lambda c: f"(-{c})"),
            call(F1, C), call(["mix"], C, C, F), call(["clamp"], C, F, F),
            call(["pow", "min", "max", "fmod"], C, C), tern]


def _cl_nodes(t: str, sub: Callable[[str], S[str]]) -> list[S[str]]:
    """Well-conditioned constructions: float32 and float64 stay within ~1e-6 of each other."""
    def fmt(pattern: str, *args: str) -> S[str]:
        return st.tuples(*[sub(a) for a in args]).map(lambda x: pattern.format(*x))

    if t == F:
        return [fmt("({} + {})", F, F), fmt("({} - {})", F, F), fmt("tanh({} * {})", F, F),
                fmt("sin({})", F), fmt("cos({})", F), fmt("mix({}, {}, 0.3)", F, F),
                fmt("clamp({}, -1.0, 1.0)", F), fmt("min({}, {})", F, F), fmt("max({}, {})", F, F),
                fmt("abs({})", F), fmt("exp(-abs({}))", F), fmt("({} / (1.5 + sin({})))", F, F),
                fmt("{}.g", C), fmt("luminance({})", C), fmt("({} ? {} : {})", B, F, F),
                fmt("float({})", I), fmt("sqrt({} * {} + 0.5)", F, F)]
    if t == I:
        return [fmt("({} + {})", I, I), fmt("({} - {})", I, I), fmt("({} * {})", I, I),
                fmt("({} / {})", I, I), fmt("({} % {})", I, I), fmt("(-{})", I),
                fmt("abs({})", I), fmt("min({}, {})", I, I), fmt("max({}, {})", I, I),
                fmt("({} ? {} : {})", B, I, I), fmt("int({})", B)]
    if t == B:
        return [fmt("({} < {})", I, I), fmt("({} == {})", I, I), fmt("({} != {})", I, I),
                fmt("({} && {})", B, B), fmt("({} || {})", B, B), fmt("(!{})", B),
                fmt("({} == {})", B, B), fmt("({} ? {} : {})", B, B, B)]
    return [fmt("color({}, {}, {})", F, F, F), fmt("({} + {})", C, C), fmt("({} * {})", C, F),
            fmt("sin({})", C), fmt("mix({}, {}, 0.5)", C, C), fmt("clamp({}, 0.0, 1.0)", C),
            fmt("({} ? {} : {})", B, C, C), fmt("(-{})", C), fmt("({} - {})", C, F)]


@lru_cache(maxsize=None)
def expr(t: str, depth: int, pool: str) -> S[str]:
    """Source text of a random well-typed ``t`` expression at most ``depth`` deep."""
    leaves = LEAVES[pool][t]
    if depth == 0:
        return leaves
    build = _cl_nodes if pool == "cl" else _nodes
    # deferred keeps the strategy's repr short (hypothesis prints it in reports)
    return st.deferred(lambda: st.one_of(leaves, *build(t, lambda tt: expr(tt, depth - 1, pool))))


def typed_expr(pool: str, depth: int = 3) -> S[tuple[str, str]]:
    return st.sampled_from([F, I, C, B]).flatmap(
        lambda t: expr(t, depth, pool).map(lambda e: (t, e)))


def _as_rgb(value: np.ndarray, t: Type) -> np.ndarray:
    v = np.asarray(value, dtype=np.float64)
    return v.reshape(3, -1) if t.is_triple else np.broadcast_to(v.reshape(1, -1), (3, v.size))


# ------------------------------------------------------------------ (a) fold == interpret

@settings(FAST, max_examples=200)
@given(typed_expr("const"))
def test_folding_agrees_with_the_interpreter(case: tuple[str, str]) -> None:
    t, src = case
    sh = expr_shader(src)
    e = checked_expr(sh)
    assert e.type == Type(t), (src, e.type)
    folded = _as_rgb(fold(e), e.type)
    interpreted = Interpreter(sh.program).run({}, 1)["radiance"]
    np.testing.assert_array_equal(folded, interpreted, err_msg=src)


# ------------------------------------------------------------------ (b) optimiser

PARAMS = "float pf = 0.7, int pi = 2, color pc = color(0.2, 0.4, 0.8), bool pb = true"
PROGRAM = """
float helper(float a, output color acc)
{{
    if (a > 0.5) {{ acc += color(a); return a * 2.0; }}
    for (int i = 0; i < 2; i++) acc.g += a;
    return -a;
}}
shader t({params})
{{
    float x = {f1};
    int n = {i1};
    color c = {c1};
    if ({b1}) {{ x = {f2}; c.r = x; }} else n += 1;
    float h = helper(x, c);
    for (int i = 0; i < 3; i++) {{ if (i == n) c += color({f3}); }}
    bool keep = {b2};
    radiance = keep ? c * h : color(float(n), x, h);
}}
"""

PROGRAM_PARTS = st.fixed_dictionaries({
    "f1": expr(F, 2, "any"), "f2": expr(F, 2, "any"), "f3": expr(F, 2, "any"),
    "i1": expr(I, 2, "any"), "c1": expr(C, 2, "any"), "b1": expr(B, 2, "any"),
    "b2": expr(B, 2, "any")})
PARAM_VALUES = st.fixed_dictionaries({
    "pf": st.floats(-3, 3).map(lambda x: round(x, 3)), "pi": st.integers(-3, 3),
    "pc": st.lists(st.floats(-2, 2).map(lambda x: round(x, 3)), min_size=3, max_size=3),
    "pb": st.booleans()})


@settings(FAST, max_examples=60)
@given(PROGRAM_PARTS, PARAM_VALUES)
def test_optimised_program_computes_the_same(parts: dict[str, str], values: dict) -> None:
    sh = beamsl.compile(PROGRAM.format(params=PARAMS, **parts), disabled_warnings=["ALL"])
    smp = make_samples(2, seed=1)
    scene = scene_values()
    want = run_interp(sh, smp, values, scene)
    spec = specialisation_for(sh, values, scene)
    for body in (sh.optimised_body(spec), sh.optimised_body(None),
                 sh.optimised_body(spec, ("inline", "specialise"))):
        got = run_interp(sh, smp, values, scene, body=body)
        # folding may round a constant subexpression once where the interpreter rounds
        # twice (e.g. a folded pow feeding a product): equal to a few float64 ulps
        np.testing.assert_allclose(got["radiance"], want["radiance"], rtol=1e-14, atol=1e-300)


# ------------------------------------------------------------------ (c) OpenCL

CL_TOL = 1e-5


@settings(max_examples=3, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(st.lists(typed_expr("cl", depth=3), min_size=40, max_size=40))
def test_random_expressions_opencl_matches_interpreter(cases: list[tuple[str, str]]) -> None:
    sh = beamsl.compile(batch_source([e for _, e in cases], PARAMS), disabled_warnings=["ALL"])
    smp = batch_samples(len(cases), seed=2)
    want = run_interp(sh, smp)
    for lanes, spec in ((16, True), (1, False)):
        got = run_cl(sh, smp, lanes=lanes, specialise=spec)
        for k, (t, src) in enumerate(cases):
            g, w = batch_values(got, k), batch_values(want, k)
            if t in (I, B):
                assert np.array_equal(g, w.astype(np.float32)), (src, g[0], w[0])
            else:
                assert rel_err(g, w) <= CL_TOL, (src, rel_err(g, w))


# ------------------------------------------------------------------ (d) robustness

SEEDS = [
    "shader t(float k = 1.0 [[ float min = 0 ]]) { ft = color(u * k); if (v > 1.0) fb *= 2.0; }",
    "float f(float x, output color c) { if (x > 0.5) { c = color(x); return 1.0; } return 0.0; }\n"
    "#define N 3\nshader s(color tint = color(1, 0.5, 0.25)) {\n"
    "    color c = tint;\n    for (int i = 0; i < N; i++) radiance += c * f(u, c);\n}\n",
    "const float K = 2.0;\nshader q(string map = \"ramp\", attribute float d = 1.0) {\n"
    "    ff.r = d * K; fe = tex(map, u) * spline(\"linear\", v, 0, 1, 2, 3);\n"
    "    vector p = P; p[1] = -p.y; ft.g = length(p) > 1 ? 1 : 0;\n}\n",
]
TOKENS = ["shader", "float", "int", "color", "vector", "bool", "string", "void", "output",
          "attribute", "const", "if", "else", "for", "return", "while", "true", "false", "u",
          "v", "radiance", "ft", "ff", "x", "f", "sin", "tex", "spline", "PI", "power", "(", ")",
          "{", "}", "[", "]", "[[", "]]", ";", ",", ".", "?", ":", "=", "+=", "-=", "++", "--",
          "+", "-", "*", "/", "%", "^", "!", "&&", "||", "==", "<", ">=", "1", "2.5", "1e3",
          "1e99", ".5", "0x1", "1.5f", '"ramp"', '"', "'", "//", "/*", "*/", "\n", "#define N 2\n",
          "#if 1\n", "#endif\n", "#pragma once\n", "#include \"missing.bsl\"\n", "#", "\\", "@",
          "é", "\t", "\x00", "\ufeff", "N"]


def _must_not_crash(src: str) -> None:
    try:
        sh = beamsl.compile(src)
    except CompileError as exc:
        assert any(d.severity == "error" for d in exc.diagnostics), src
        assert exc.format() and diagnostics_json(exc.diagnostics)
        return
    for spec in (None, specialisation_for(sh, None, None)):
        try:
            eval_kernel(sh, spec, 4)
        except CompileError as exc:
            assert exc.diagnostics
    try:
        run_interp(sh, make_samples(1))
    except InterpError:
        pass


@settings(FAST, max_examples=300)
@given(st.lists(st.sampled_from(TOKENS), max_size=60))
def test_token_soup_compiles_or_reports(tokens: list[str]) -> None:
    _must_not_crash(" ".join(tokens))


@settings(FAST, max_examples=300)
@given(st.sampled_from(SEEDS), st.data())
def test_mutated_programs_compile_or_report(seed: str, data: st.DataObject) -> None:
    src = seed
    for _ in range(data.draw(st.integers(1, 4))):
        i = data.draw(st.integers(0, len(src)))
        j = data.draw(st.integers(i, min(len(src), i + 8)))
        kind = data.draw(st.sampled_from(["delete", "insert", "duplicate", "replace"]))
        if kind == "delete":
            src = src[:i] + src[j:]
        elif kind == "insert":
            src = src[:i] + data.draw(st.sampled_from(TOKENS)) + src[i:]
        elif kind == "duplicate":
            src = src[:j] + src[i:j] + src[j:]
        else:
            src = src[:i] + data.draw(st.sampled_from(TOKENS)) + src[j:]
    _must_not_crash(src)


def test_seed_programs_compile() -> None:
    for src in SEEDS:
        beamsl.compile(src, disabled_warnings=["ALL"])


# ------------------------------------------------------------------ printer round trip

@settings(FAST, max_examples=150)
@given(typed_expr("any"))
def test_printed_expressions_read_back_the_same(case: tuple[str, str]) -> None:
    _, src = case
    params = PARAMS
    sh = expr_shader(src, params)
    for body in (None, sh.optimised_body(specialisation_for(sh, None, None))):
        e = checked_expr(sh) if body is None else body.body[-1].value
        text = expr_text(e)
        if "inf" in text or "nan" in text:  # a folded overflow prints readably, not as source
            continue
        if any(abs(float(x)) > 3.4e38 or 0 < abs(float(x)) < 1.5e-45
               for x in re.findall(r"\d+\.\d*(?:e[-+]?\d+)?", text)):
            continue  # folded in float64 beyond what a float32 literal may spell (E007/E009)
        again = expr_shader(text, params)
        smp = make_samples(1, seed=4)
        np.testing.assert_allclose(run_interp(again, smp)["radiance"],
                                   run_interp(sh, smp)["radiance"], rtol=1e-14, atol=1e-300,
                                   err_msg=expr_text(e))


def test_printer_keeps_precedence_and_signs() -> None:
    cases = {"(-u) ^ 2": "(-u) ^ float(2)", "-u ^ 2": "-u ^ float(2)",
             "(u ^ v) ^ z": "(u ^ v) ^ z", "u ^ v ^ z": "u ^ v ^ z", "-(-u)": "-(-u)",
             "u - (v - z)": "u - (v - z)", "(u - v) - z": "u - v - z", "(-power).g": "(-power).g",
             "-(1 + 2)": "-(1 + 2)", "(u > 0.5 ? u : v) * 2.0": "(u > 0.5 ? u : v) * 2.0"}
    for src, want in cases.items():
        assert expr_text(checked_expr(expr_shader(src))) == want
    body = expr_shader("u - (0.0 - 6.0) * -u").optimised_body(None)
    assert expr_text(body.body[-1].value) == "color(u - (-6.0) * -u)"
