"""The parser: every construct's AST, precedence, spans, syntax errors and hostile input."""
from __future__ import annotations

import random
import re
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from beamsl.base.diagnostics import DiagnosticSink, SourceCache, format_diagnostic
from beamsl.lang import ast
from beamsl.lang.nesting_limit import MAX_NESTING
from beamsl.lang.parse import ERROR_CODES, parse_file, parse_source
from beamsl.lang.preprocess import decode_source
from beamsl.lang.types import Type

NO_STDLIB = Path("/nonexistent-stdlib")


def parse(src: str, **kw) -> tuple[ast.Program | None, DiagnosticSink]:
    sink = DiagnosticSink()
    kw.setdefault("stdlib_dir", NO_STDLIB)
    return parse_source(src, "t.bsl", sink, **kw), sink


def ok(src: str) -> ast.Program:
    prog, sink = parse(src)
    assert not sink.items, [format_diagnostic(d) for d in sink.items]
    assert prog is not None
    return prog


def body(src: str) -> list[ast.Stmt]:
    prog = ok("shader s() {\n" + src + "\n}\n")
    assert prog.shader is not None
    return prog.shader.body.body


def sx(n: object) -> str:
    """A compact s-expression of an AST node, for comparing shapes."""
    if isinstance(n, list):
        return " ".join(sx(x) for x in n)
    if isinstance(n, ast.Literal):
        return repr(n.value)
    if isinstance(n, ast.Name):
        return n.id
    if isinstance(n, ast.Unary):
        return f"({n.op} {sx(n.operand)})"
    if isinstance(n, ast.Binary):
        return f"({n.op} {sx(n.left)} {sx(n.right)})"
    if isinstance(n, ast.Ternary):
        return f"(? {sx(n.cond)} {sx(n.then)} {sx(n.other)})"
    if isinstance(n, ast.Call):
        return f"({n.name} {sx(n.args)})".replace(" )", ")")
    if isinstance(n, ast.Construct):
        return f"({n.target.value}! {sx(n.args)})"
    if isinstance(n, ast.Member):
        return f"(. {sx(n.obj)} {n.field})"
    if isinstance(n, ast.Index):
        return f"([] {sx(n.obj)} {sx(n.index_expr)})"
    if isinstance(n, ast.VarDecl):
        return f"(decl {n.type_name} {n.name}" + (f" {sx(n.init)})" if n.init else ")")
    if isinstance(n, ast.Assign):
        return f"({n.op} {sx(n.target)} {sx(n.value)})"
    if isinstance(n, ast.ExprStmt):
        return f"(do {sx(n.expr)})"
    if isinstance(n, ast.Block):
        return "{" + sx(n.body) + "}"
    if isinstance(n, ast.If):
        return f"(if {sx(n.cond)} {sx(n.then)}" + (f" {sx(n.other)})" if n.other else ")")
    if isinstance(n, ast.For):
        return f"(for {sx(n.init)} {sx(n.cond)} {sx(n.step)} {sx(n.body)})"
    if isinstance(n, ast.Return):
        return "(return" + (f" {sx(n.value)})" if n.value else ")")
    raise TypeError(n)


def expr(src: str) -> str:
    (stmt,) = body(f"x = {src};")
    assert isinstance(stmt, ast.Assign)
    return sx(stmt.value)


def codes(sink: DiagnosticSink) -> list[str]:
    return [d.code for d in sink.items]


# ---------------------------------------------------------------- expressions

@pytest.mark.parametrize("src, shape", [
    ("-x^2", "(- (^ x 2))"),
    ("a^b^c", "(^ a (^ b c))"),
    ("2^-1", "(^ 2 (- 1))"),
    ("-a^-b^c", "(- (^ a (- (^ b c))))"),
    ("a ? b : c ? d : e", "(? a b (? c d e))"),
    ("a || b && c", "(|| a (&& b c))"),
    ("a && b || c && d", "(|| (&& a b) (&& c d))"),
    ("a + b * c - d", "(- (+ a (* b c)) d)"),
    ("a - b - c", "(- (- a b) c)"),
    ("a / b % c * d", "(* (% (/ a b) c) d)"),
    ("a < b == c >= d", "(== (< a b) (>= c d))"),
    ("a != b <= c", "(!= a (<= b c))"),
    ("!a && -b > +c", "(&& (! a) (> (- b) (+ c)))"),
    ("-a * b", "(* (- a) b)"),
    ("!!a", "(! (! a))"),
    ("(a + b) * c", "(* (+ a b) c)"),
    ("a + b ? c : d", "(? (+ a b) c d)"),
    ("a ? b ? c : d : e", "(? a (? b c d) e)"),
    ("f(x).r", "(. (f x) r)"),
    ("c[1].x + v.y[2]", "(+ (. ([] c 1) x) ([] (. v y) 2))"),
    ("-c.r^2", "(- (^ (. c r) 2))"),
    ("f()", "(f)"),
    ("max(a, b, 3)", "(max a b 3)"),
    ("color(1, 0.8, 0.6)", "(color! 1 0.8 0.6)"),
    ("vector(0) + point(1, 2, 3) + normal(n)", "(+ (+ (vector! 0) (vector! 1 2 3)) (vector! n))"),
    ("float(i) / int(x)", "(/ (float! i) (int! x))"),
    ("beamID % 2 == 0 ? tint : color(0.2)", "(? (== (% beamID 2) 0) tint (color! 0.2))"),
])
def test_expression_shapes(src: str, shape: str):
    assert expr(src) == shape


@pytest.mark.parametrize("src, value", [
    ("0", 0), ("42", 42), ("007", 7), ("1.0", 1.0), (".5", 0.5), ("1.", 1.0), ("1e-3", 1e-3),
    ("2.5e+4", 2.5e4), ("3E2", 300.0), ("2f", 2.0), ("1.5f", 1.5), (".25F", 0.25),
    ("true", True), ("false", False), ('"ramp.png"', "ramp.png"),
    (r'"a\"b\n\t\\"', 'a"b\n\t\\'), ('"con" "cat"', "concat"), ('""', ""),
])
def test_literals(src: str, value: object):
    (stmt,) = body(f"x = {src};")
    assert isinstance(stmt.value, ast.Literal)
    assert stmt.value.value == value
    assert type(stmt.value.value) is type(value)


def test_paper_figure_constructs():
    stmts = body('fb = exp((tex("ramp", beamID) - sigma_t) * v);\n'
                 "fb = abs(sin(noise(v)));\n"
                 "ft = sin(5*PI*u)^2;\n"
                 "ff.r = acos(cos_theta);\n"
                 "fe = exp((tex(beamID) - sigma_t) * u) * sigma_t * abs(sin(z));\n")
    assert [sx(s) for s in stmts] == [
        "(= fb (exp (* (- (tex 'ramp' beamID) sigma_t) v)))",
        "(= fb (abs (sin (noise v))))",
        "(= ft (^ (sin (* (* 5 PI) u)) 2))",
        "(= (. ff r) (acos cos_theta))",
        "(= fe (* (* (exp (* (- (tex beamID) sigma_t) u)) sigma_t) (abs (sin z))))",
    ]


# ---------------------------------------------------------------- statements

def test_statements():
    stmts = body("float k = falloff * 2, m;\n"
                 "fe[1] = 0.5;\n"
                 "x += y; x -= y; x *= y; x /= y;\n"
                 "f(x);\n"
                 ";\n"
                 "{ int q; }\n"
                 "return;\n")
    assert [sx(s) for s in stmts] == [
        "(decl float k (* falloff 2))", "(decl float m)",
        "(= ([] fe 1) 0.5)",
        "(+= x y)", "(-= x y)", "(*= x y)", "(/= x y)",
        "(do (f x))",
        "{}",
        "{(decl int q)}",
        "(return)",
    ]


def test_if_else_and_dangling_else():
    stmts = body("if (u > 0.5 && !(v < 1)) fb *= 2; else { fb /= 2; }\n"
                 "if (a) if (b) x = 1; else x = 2;\n"
                 "if (a) { if (b) x = 1; } else x = 2;\n"
                 "if (a) x = 1; else if (b) x = 2; else x = 3;\n"
                 "if (a) for (int i = 0; i < 2; i++) if (b) x = 1; else x = 2;\n")
    assert [sx(s) for s in stmts] == [
        "(if (&& (> u 0.5) (! (< v 1))) (*= fb 2) {(/= fb 2)})",
        "(if a (if b (= x 1) (= x 2)))",
        "(if a {(if b (= x 1))} (= x 2))",
        "(if a (= x 1) (if b (= x 2) (= x 3)))",
        "(if a (for (decl int i 0) (< i 2) (+= i 1) (if b (= x 1) (= x 2))))",
    ]


@pytest.mark.parametrize("step, shape", [
    ("i += 1", "(+= i 1)"), ("i++", "(+= i 1)"), ("++i", "(+= i 1)"), ("i--", "(-= i 1)"),
    ("--i", "(-= i 1)"), ("i -= 2", "(-= i 2)"), ("i = i + 3", "(= i (+ i 3))"),
])
def test_for_steps(step: str, shape: str):
    (loop,) = body(f"for (int i = 0; i < 4; {step}) {{ fe += 0.1; }}")
    assert isinstance(loop, ast.For)
    assert sx(loop) == f"(for (decl int i 0) (< i 4) {shape} {{(+= fe 0.1)}})"
    assert loop.trip_count == -1


def test_increment_statements():
    assert [sx(s) for s in body("i++; --c.r; k[2]++;")] == [
        "(+= i 1)", "(-= (. c r) 1)", "(+= ([] k 2) 1)"]


def test_whole_program():
    prog = ok('''// top level
const float DENSITY = 0.5;
float myfalloff(float x, float k) { return exp(-k * x); }
void split(color c, output float r) { r = c.r; }
shader fog_art(
    float falloff = 0.5 [[ string help = "fall-off along beam", float min = 0, float max = 10 ]],
    color tint = color(1, 0.8, 0.6) [[ interactive ]],
    string ramp = "ramp.png",
    attribute float spread = 1.0 [[ string help = "per-beam, bound from beam data" ]],
)
{
    ft = sin(5*PI*u)^2;
}
''')
    const, f1, f2, sh = prog.items
    assert isinstance(const, ast.ConstDecl)
    assert (const.type_name, const.name, sx(const.value_expr)) == ("float", "DENSITY", "0.5")
    assert isinstance(f1, ast.FunctionDecl) and f1.ret_type_name == "float"
    assert [(p.type_name, p.name, p.is_output) for p in f1.params] == [
        ("float", "x", False), ("float", "k", False)]
    assert sx(f1.body) == "{(return (exp (* (- k) x)))}"
    assert f2.ret_type_name == "void"
    assert [(p.type_name, p.name, p.is_output) for p in f2.params] == [
        ("color", "c", False), ("float", "r", True)]
    assert isinstance(sh, ast.ShaderDecl) and (sh.kind, sh.name) == ("shader", "fog_art")
    assert prog.shader is sh and prog.functions == [f1, f2] and prog.consts == [const]
    assert [(p.type_name, p.name, p.is_attribute) for p in sh.params] == [
        ("float", "falloff", False), ("color", "tint", False), ("string", "ramp", False),
        ("float", "spread", True)]
    tint = sh.params[1].default
    assert isinstance(tint, ast.Construct) and tint.target is Type.COLOR
    assert [sx(p.default) for p in sh.params] == [
        "0.5", "(color! 1 0.8 0.6)", "'ramp.png'", "1.0"]
    meta = sh.params[0].metadata
    assert [(m.type_name, m.name, sx(m.value_expr), m.value) for m in meta] == [
        ("string", "help", "'fall-off along beam'", None), ("float", "min", "0", None),
        ("float", "max", "10", None)]
    (flag,) = sh.params[1].metadata
    assert flag.name == "interactive" and isinstance(flag.value_expr, ast.Literal)
    assert flag.value_expr.value is True and sh.params[1].interactive
    assert sh.params[2].metadata == []
    assert prog.main_file == "t.bsl" and prog.files == ["t.bsl"]


def test_empty_metadata_and_parameter_lists():
    prog = ok("float f() { return 1; }\nshader s(float a = 1 [[ ]]) { }\n")
    assert prog.functions[0].params == []
    assert prog.shader.params[0].metadata == []
    assert ok("shader s() { }").shader.params == []


def test_metadata_brackets_and_indexing():
    prog = ok("shader s(float a = 1 [[ float max = k[j[0]]]], float b = c[1] [[ int n = 2 ]]) "
              "{ x = k[j[1]]; }")
    a, b = prog.shader.params
    assert sx(a.metadata[0].value_expr) == "([] k ([] j 0))"
    assert sx(b.default) == "([] c 1)" and b.metadata[0].name == "n"
    assert sx(prog.shader.body.body[0]) == "(= x ([] k ([] j 1)))"


def test_empty_file_is_an_empty_program():
    prog = ok("// nothing here\n")
    assert prog.items == [] and prog.shader is None


# ---------------------------------------------------------------- spans

def test_spans():
    prog = ok("shader s(float a = 1) {\n"
              "    ff.r = acos(cos_theta);\n"
              "  float k = -a^2 + f(a, 3);\n"
              "}\n")
    assign, decl = prog.shader.body.body
    s = assign.target.span
    assert (s.file, s.line, s.col, s.end_line, s.end_col) == ("t.bsl", 2, 5, 2, 9)
    call = assign.value
    assert (call.span.line, call.span.col, call.span.end_col) == (2, 12, 27)
    assert (call.args[0].span.col, call.args[0].span.end_col) == (17, 26)
    add = decl.init
    assert (add.span.line, add.span.col, add.span.end_col) == (3, 13, 27)
    neg = add.left
    assert (neg.span.col, neg.span.end_col) == (13, 17)
    assert (neg.operand.span.col, neg.operand.span.end_col) == (14, 17)
    assert (decl.span.col, decl.span.end_col) == (3, 27)
    sh = prog.shader.span
    assert (sh.line, sh.col, sh.end_line, sh.end_col) == (1, 1, 4, 2)
    p = prog.shader.params[0].span
    assert (p.line, p.col, p.end_col) == (1, 10, 21)


def test_parenthesised_span_includes_parentheses():
    (stmt,) = body("x = (a + b) * c;")
    mul = stmt.value
    assert (mul.span.col, mul.span.end_col) == (5, 16)
    assert (mul.left.span.col, mul.left.span.end_col) == (5, 12)


# ---------------------------------------------------------------- errors

def first(src: str) -> tuple[str, str, int, int]:
    _, sink = parse(src)
    assert sink.items, "expected an error"
    d = sink.items[0]
    return d.code, d.message, d.span.line, d.span.col


@pytest.mark.parametrize("loop", ["while (x < 1) { x += 1; }", "do { x += 1; } while (x < 1);",
                                  "while (1) x = 2;"])
def test_unbounded_loops_are_rejected(loop: str):
    code, msg, line, col = first("shader s() {\n  " + loop + "\n}\n")
    assert code == "E014"
    assert msg == ("unbounded loops are not allowed: use for (int i = A; i < B; i += C) "
                   "with constant bounds")
    assert (line, col) == (2, 3)


@pytest.mark.parametrize("word", ["break", "continue"])
def test_break_and_continue_are_rejected(word: str):
    prog, sink = parse("shader s() { for (int i = 0; i < 2; i++) { " + word + "; } }")
    assert codes(sink) == ["E014"]
    assert f"'{word}' is not allowed" in sink.items[0].message
    assert prog is not None and prog.shader is not None


@pytest.mark.parametrize("head, why", [
    ("i = 0; i < 3; i++", "must declare its counter"),
    ("int i = 0, j = 1; i < 3; i++", "exactly one counter"),
    ("float i = 0; i < 3; i++", "must be an int, not float"),
    ("int i; i < 3; i++", "needs a start value"),
    ("int i = 0; ; i++", "needs a condition"),
    ("int i = 0; i < 3; ", "needs a step"),
    (";;", "must declare its counter"),
])
def test_malformed_for_loops(head: str, why: str):
    code, msg, line, col = first("shader s() { for (" + head + ") x = 1; }")
    assert code == "E015" and why in msg and "for (int i = A; i < B; i += C)" in msg
    assert (line, col) == (1, 14)


@pytest.mark.parametrize("src, code, where, words", [
    ("shader s() { x = 1 2; }", "E010", (1, 19), "expected ';' after expression"),
    ("shader s() { x = 1\n  y = 2; }", "E010", (1, 19), "expected ';' after expression"),
    ("shader s() { x = ; }", "E010", (1, 18), "unexpected ';'; expected an expression"),
    ("shader s() { x = (1)); }", "E010", (1, 21), "unexpected ')'; expected ';'"),
    ("}", "E010", (1, 1), "unexpected '}'; expected a function, const or shader declaration"),
    ("shader s(float a = 1 [[ float m = 0 ) { }", "E010", (1, 37), "expected ']]' or ','"),
    ("shader s() { fb = exp(-x; }", "E010", (1, 25), "expected ')' or ','"),
    ("shader s() { x = 1; ", "E011", (1, 20), "unexpected end of file: missing '}'"),
    ("shader s() { x = $; }", "E004", (1, 18), "unexpected character '$'"),
    ("shader s() { x = 1abc; }", "E005", (1, 18), "malformed number '1abc'"),
    ("shader s() { x = 0x1F; }", "E005", (1, 18), "malformed number '0x1F'"),
    ('shader s() { s = "a\\q"; }', "E006", (1, 20), "unknown escape sequence '\\q'"),
    ("shader s() { x = 1e999; }", "E007", (1, 18), "too large"),
    ('shader s() {\n  string q = "abc;\n}', "E003", (2, 14), "unterminated string"),
    ("shader s(float a) { }", "E017", (1, 16), "needs a default value"),
    ("shadr s(float a = 1) { }", "E018", (1, 1), "'shadr' is neither a type nor a shader kind"),
    ("shader s() { x = void(1); }", "E019", (1, 18), "'void' is not a value type"),
    ("shader s() { f(x) = 1; }", "E016", (1, 14), "cannot assign"),
    ("shader s() { 3++; }", "E016", (1, 14), "cannot apply '++'"),
    ("float G = 1;\nshader s() { }", "E020", (1, 1), "const float G"),
    ("float f() { return 1;\nshader s() { }", "E010", (2, 1), "missing '}' before this shader"),
])
def test_error_messages(src: str, code: str, where: tuple[int, int], words: str):
    c, msg, line, col = first(src)
    assert c == code and words in msg and (line, col) == where, msg


def test_misspelt_type_is_not_taken_for_a_shader_without_defaults():
    _, sink = parse("flot f(float x) { return x; }")
    assert codes(sink) == ["E018"]
    msg = sink.items[0].message
    from beamsl.lang.shader_kinds import SHADER_KINDS
    kinds = ", ".join(sorted(SHADER_KINDS))
    assert f"'flot' is neither a type nor a shader kind (shader kinds: {kinds})" in msg


def test_end_of_file_error_points_at_the_unclosed_bracket():
    prog, sink = parse("shader s() {\n  if (a) {\n    x = f(1,\n")
    (d,) = sink.items
    assert d.code == "E011" and d.message == "unexpected end of file: missing ')'"
    assert d.notes[0].span.line == 3 and d.notes[0].span.col == 10
    assert prog is not None and prog.shader is not None  # closed up and kept


def test_several_independent_errors_in_one_run():
    prog, sink = parse("shader s() {\n"
                       "  x = 1 2;\n"
                       "  y = ;\n"
                       "  z = (1));\n"
                       "  w = 3\n"
                       "  q = 4;\n"
                       "  fb = 1;\n"
                       "}\n"
                       "float g() { return 2 }\n")
    assert codes(sink) == ["E010"] * 5
    assert [d.span.line for d in sink.items] == [2, 3, 4, 5, 9]
    assert prog is not None
    assert [type(i).__name__ for i in prog.items] == ["ShaderDecl", "FunctionDecl"]
    assert sx(prog.shader.body.body[-1]) == "(= fb 1)"


def test_syntax_errors_are_capped():
    src = "shader s() {\n" + "  x = ;\n" * 60 + "}\n"
    _, sink = parse(src)
    assert codes(sink) == ["E010"] * 20 + ["E012"]


def test_every_code_is_described():
    assert all(re.fullmatch(r"E0\d\d", c) for c in ERROR_CODES)
    assert all(ERROR_CODES[c] for c in ERROR_CODES)


def test_unterminated_comment_is_the_only_error():
    prog, sink = parse("shader t()\n{\n    /* x\n}")
    assert codes(sink) == ["E002"]
    assert (sink.items[0].span.line, sink.items[0].span.col) == (3, 5)
    assert prog is not None and prog.shader is not None  # closed up, nothing reported twice


def test_unterminated_skipped_if_is_the_only_error():
    _, sink = parse("shader t() {\n  x = 1;\n#if 0\n  y = 2;\n}\n")
    assert codes(sink) == ["E040"]


def test_an_active_unterminated_if_still_reports_a_missing_brace():
    _, sink = parse("shader t() {\n#if 1\n  x = 1;\n")
    assert sorted(codes(sink)) == ["E011", "E040"]


def test_comment_left_open_in_an_include_keeps_the_main_files_errors(tmp_path: Path):
    (tmp_path / "lib.bsl").write_text("float f() { return 1; } /* never closed\n")
    main = tmp_path / "m.bsl"
    main.write_text('#include "lib.bsl"\nshader s() { x = 1;\n')
    _, sink = parse(main.read_text(), include_dirs=[tmp_path])
    assert sorted(codes(sink)) == ["E002", "E011"]


DOUBLE_MINUS = ("shader s() { for (int i = 0; i < 3; i++) { c += color((--0.0)); }\n"
                "    bool keep = true; }")


def test_double_minus_is_one_local_error():
    prog, sink = parse(DOUBLE_MINUS)
    assert codes(sink) == ["E010"]
    d = sink.items[0]
    assert (d.span.line, d.span.col, d.span.end_col) == (1, 56, 58)
    assert "'--'" in d.message and "-(-x)" in d.message
    assert prog is not None
    loop, keep = prog.shader.body.body
    assert sx(loop) == ("(for (decl int i 0) (< i 3) (+= i 1) "
                        "{(+= c (color! 0.0))})")
    assert sx(keep) == "(decl bool keep True)"


@pytest.mark.parametrize("stmt, op, negation", [
    ("x = y--;", "--", False), ("x = ++y;", "++", False), ("x = f(a, ++b);", "++", False),
    ("x = 1 - --a;", "--", True), ("x = c[++i];", "++", False),
])
def test_increments_inside_expressions_are_one_error(stmt: str, op: str, negation: bool):
    head = "shader s() { if (a) { "
    prog, sink = parse(head + stmt + " z = 2; } w = 3; }")
    assert codes(sink) == ["E010"]
    d = sink.items[0]
    assert d.span.col == len(head) + stmt.index(op) + 1 and d.span.end_col == d.span.col + 2
    assert d.message.startswith(f"unexpected '{op}'") and "only make statements" in d.message
    assert ("-(-x)" in d.message) == negation
    (if_stmt, last) = prog.shader.body.body
    assert sx(if_stmt.then.body[-1]) == "(= z 2)" and sx(last) == "(= w 3)"


@pytest.mark.parametrize("bad", ["@", ", ,", "if", "]", "= 2"])
def test_an_error_in_a_nested_call_keeps_the_loop_and_what_follows(bad: str):
    prog, sink = parse("shader s() {\n  for (int i = 0; i < 3; i += 1) {\n"
                       "    c += f(g((1 " + bad + " 2)), 3);\n    d = 4;\n  }\n"
                       "  float keep = 5;\n}\n")
    assert len(sink.items) == 1 and sink.items[0].span.line == 3
    loop, keep = prog.shader.body.body
    assert isinstance(loop, ast.For) and sx(loop.body.body[-1]) == "(= d 4)"
    assert sx(keep) == "(decl float keep 5)"


# ---------------------------------------------------------------- literal ranges

INT_MIN = -(2 ** 31)


@pytest.mark.parametrize("src, col", [
    ("99999999999", 18), ("2147483648", 18), ("4294967296", 18), ("+2147483648", 19),
    ("-(2147483648)", 20), ("1 - 2147483648", 22), ("-2147483648 ^ 2", 19),
    ("-2147483649", 19), ("f(2147483648)", 20),
])
def test_integer_literals_beyond_32_bits_are_errors(src: str, col: int):
    prog, sink = parse("shader s() { x = " + src + "; y = 1; }")
    assert codes(sink) == ["E008"]
    d = sink.items[0]
    assert d.message.startswith("integer literal out of range for int (32-bit)")
    assert (d.span.line, d.span.col) == (1, col)
    assert prog is not None and sx(prog.shader.body.body[-1]) == "(= y 1)"  # no cascade


@pytest.mark.parametrize("src, shape", [
    ("-2147483648", f"{INT_MIN}"), ("- 2147483648", f"{INT_MIN}"),
    ("x - -2147483648", f"(- x {INT_MIN})"), ("-2147483648 + 1", f"(+ {INT_MIN} 1)"),
    ("- -2147483648", f"(- {INT_MIN})"), ("2147483647", "2147483647"), ("-1", "(- 1)"),
])
def test_int_min_is_unary_minus_on_2147483648(src: str, shape: str):
    assert expr(src) == shape


def test_int_min_in_constants_and_defaults():
    prog = ok("const int LO = -2147483648;\n"
              "shader s(int k = -2147483648 [[ int lo = -2147483648 ]]) { }")
    const, shader = prog.items
    assert const.value_expr.value == INT_MIN
    (k,) = shader.params
    assert k.default.value == INT_MIN and k.metadata[0].value_expr.value == INT_MIN
    assert (k.default.span.col, k.default.span.end_col) == (18, 29)


F32_OVERFLOW = 2.0 ** 128 - 2.0 ** 103
F32_ZERO = 2.0 ** -150


def _f32_fate(text: str) -> str | None:
    """What numpy's own rounding to float32 makes of a literal: E007 (infinity),
    E009 (zero from a nonzero value) or None (a finite float)."""
    with np.errstate(over="ignore", under="ignore"):
        x = float(text.rstrip("fF"))
        y = np.float32(x)
    if np.isinf(y):
        return "E007"
    if y == 0 and x != 0:
        return "E009"
    return None


_EDGES = [repr(v) for t in (F32_OVERFLOW, F32_ZERO)
          for v in (float(np.nextafter(t, 0)), t, float(np.nextafter(t, np.inf)))]


@pytest.mark.parametrize("text", [
    "1e39", "1e39f", "1e999", "3.4028234663852886e38", "3.40282347e38", "3.4028236e38",
    "340282356779733661637539395458142568448.0", "1e-50", "1e-45", "7e-46", "7.1e-46",
    "1.17549435e-38", "0.0", "0e99", "1.5f", *_EDGES,
])
def test_float_literals_must_fit_a_float32(text: str):
    want = _f32_fate(text)
    prog, sink = parse("shader s() { radiance = color(" + text + "); y = 1; }")
    assert codes(sink) == ([want] if want else [])
    if want:
        d = sink.items[0]
        assert (d.span.col, d.span.end_col) == (31, 31 + len(text))
        assert ("too large" if want == "E007" else "round to 0 in 32 bits") in d.message
    assert prog is not None and sx(prog.shader.body.body[-1]) == "(= y 1)"


def test_float_range_edges_straddle_both_limits():
    # the literals next to each limit go both ways, so the test above checks the exact edges
    assert [_f32_fate(t) for t in _EDGES] == [None, "E007", "E007", "E009", "E009", None]


# ---------------------------------------------------------------- hostile input

def timed(src: str, limit: float = 10.0) -> tuple[ast.Program | None, DiagnosticSink]:
    t = time.perf_counter()
    result = parse(src)
    assert time.perf_counter() - t < limit
    return result


@pytest.mark.parametrize("src", [
    "shader s() { x = " + "(" * 10000 + "1" + ")" * 10000 + "; }",
    "shader s() { " + "{" * 10000 + "}" * 10000 + " }",
    "shader s() { x = " + "(" * 10000,
    "shader s() { x = " + "-" * 9999 + "1; }",
    "shader s() { x = " + "- " * 10000 + "1; }",
    "shader s() { x = " + "a^" * 10000 + "1; }",
    "shader s() { x = " + "a ? b : " * 5000 + "c; }",
    "shader s() { x = " + "+".join(["a"] * 20000) + "; }",
    "shader s() { " + "if (a) " * 10000 + "x = 1; }",
    "shader s() { x = 1; " + "} else if (a) { x = 1; " * 3000 + "} }",
])
def test_deep_nesting_is_an_error_not_a_crash(src: str):
    prog, sink = timed(src)
    assert "E013" in codes(sink) or "E010" in codes(sink)
    assert codes(sink).count("E013") <= 1 and "E099" not in codes(sink)
    if prog is not None:
        assert max_depth(prog) <= MAX_NESTING + 4  # Program, item, body, levels, placeholder


def test_brackets_past_the_limit_stop_the_tokens() -> None:
    # like clang's bracket limit, fatal: recovering inside 200 000 open brackets took 15 s
    from beamsl.lang.lex import lex
    from beamsl.lang.preprocess import preprocess
    n = 200_000
    src = "shader t() { vector p = 0.5" + "(" * n + ";" + ")" * n + "; }"
    sink = DiagnosticSink()
    lexed = lex(preprocess(src, "deep.bsl", sink))
    assert lexed.too_deep is not None and len(lexed.toks) < MAX_NESTING + 16
    prog, sink = parse(src)
    assert codes(sink).count("E013") == 1 and "E099" not in codes(sink)


@pytest.mark.parametrize("src", ["= 1;", "(1);", "1;", "}", "shader t() { } = 2;"])
def test_an_error_after_the_prelude_does_not_reopen_its_last_item(src: str) -> None:
    # recovery used to pop back into the stdlib's last function and blame it (E020)
    import beamsl
    with pytest.raises(beamsl.CompileError) as info:
        beamsl.compile(src)
    diags = info.value.diagnostics
    assert all(d.span.file == "<string>" for d in diags), [str(d) for d in diags]
    assert [d.code for d in diags][:1] == ["E010"]


def max_depth(node: ast.Node) -> int:
    """Depth of the AST, measured recursively as later passes would walk it."""
    best = 0
    for k, v in vars(node).items():
        if k in ("span", "type", "rate", "ref", "symbol", "decl"):
            continue
        for c in (v if isinstance(v, list) else [v]):
            if isinstance(c, ast.Node):
                best = max(best, max_depth(c))
    return best + 1


@pytest.mark.parametrize("src, depth", [  # depth counts Program, shader and body too
    ("shader s() { x = " + "(" * 250 + "1" + ")" * 250 + "; }", 3 + 2),
    ("shader s() { " + "{" * 250 + "x = 1;" + "}" * 250 + " }", 3 + 250 + 2),
    ("shader s() { x = " + "-(" * 120 + "a" + ")" * 120 + "; }", 3 + 1 + 120 + 1),
    ("shader s() { x = " + "+".join(["a"] * 250) + "; }", 3 + 1 + 249 + 1),
    ("shader s() { x = " + "a^" * 250 + "1; }", 3 + 1 + 250 + 1),
    ("shader s() { " + "if (a) " * 250 + "x = 1; }", 3 + 250 + 2),
])
def test_deep_but_legal_nesting_works(src: str, depth: int):
    prog, sink = timed(src)
    assert not sink.items, [d.message for d in sink.items]
    assert max_depth(prog) == depth


def test_legal_depth_limit_is_exact():
    legal = "shader s() { x = " + "+".join(["a"] * (MAX_NESTING - 1)) + "; }"
    assert not parse(legal)[1].items
    _, sink = parse("shader s() { x = " + "+".join(["a"] * (MAX_NESTING + 1)) + "; }")
    assert codes(sink) == ["E013"]


def test_one_megabyte_file_parses_in_seconds():
    line = "    x = a * (b + 1.5) - sin(u * 2) ^ 2; // comment\n"
    src = "shader s(float a = 1) {\n" + line * (1_000_000 // len(line)) + "}\n"
    prog, sink = timed(src, 15.0)
    assert not sink.items
    assert len(prog.shader.body.body) == 1_000_000 // len(line)
    last = prog.shader.body.body[-1]
    assert last.span.line == 1_000_000 // len(line) + 1 and last.span.col == 5


def test_unterminated_comment_points_at_its_start():
    _, sink = parse("shader s() {\n  x = 1; /* oops\n  y = 2;\n}\n")
    assert sink.items[0].code == "E002"
    assert (sink.items[0].span.line, sink.items[0].span.col) == (2, 10)


def test_non_utf8_file(tmp_path: Path):
    data = bytearray(random.Random(7).randbytes(5000))
    data[0:3] = b"ab\n"
    data[3] = 0xFF
    path = tmp_path / "noise.bsl"
    path.write_bytes(bytes(data))
    sink = DiagnosticSink()
    assert parse_file(path, sink) is None
    (d,) = sink.items
    assert d.code == "E001" and "offset 3" in d.message and "line 2" in d.message
    assert d.span.file == str(path)


def test_missing_file_is_an_error(tmp_path: Path):
    sink = DiagnosticSink()
    assert parse_file(tmp_path / "absent.bsl", sink) is None
    assert codes(sink) == ["E043"] and "absent.bsl" in sink.items[0].message


@settings(max_examples=100, deadline=None)
@given(st.binary(max_size=300))
def test_decoding_random_bytes(data: bytes):
    sink = DiagnosticSink()
    text = decode_source(data, "x.bsl", sink)
    try:
        expected = data.decode("utf-8")
    except UnicodeDecodeError:
        expected = None
    if expected is None or "\0" in expected:  # not text: refused, naming where
        assert text is None and codes(sink) == ["E001"]
        assert "offset" in sink.items[0].message
    else:
        assert text == expected.removeprefix("\ufeff") and not sink.items


def check_no_crash(src: str) -> None:
    sink = DiagnosticSink()
    sources = SourceCache()
    prog = parse_source(src, "fuzz.bsl", sink, stdlib_dir=NO_STDLIB, sources=sources)
    assert all(d.code in ERROR_CODES for d in sink.items)
    assert "E099" not in codes(sink)
    if prog is None:
        assert sink.has_errors
    else:
        assert max_depth(prog) <= MAX_NESTING + 4  # Program, item, body, levels, placeholder
    for d in sink.items:
        format_diagnostic(d, sources).encode("utf-8")


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.binary(max_size=400))
def test_random_bytes_never_crash(data: bytes):
    check_no_crash(data.decode("latin-1"))


VOCAB = ["shader", "s", "(", ")", "{", "}", "[[", "]]", "[", "]", ";", ",", "=", "+=", "++", "-",
         "^", "?", ":", "&&", "!", ".", "r", "x", "1", "2.5", '"str"', "float", "color", "int",
         "void", "output", "attribute", "const", "if", "else", "for", "while", "do", "break",
         "return", "#define X (", "#include \"x\"", "#if", "#endif", "X", "/*", "*/", "//", "\n"]


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(st.sampled_from(VOCAB), max_size=120))
def test_random_token_soups_never_crash(words: list[str]):
    check_no_crash(" ".join(words))


@settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.integers(0, 2000), st.sampled_from(["", ")", "}", ";", "(", "{", "x", "\"", "/*"]))
def test_truncated_and_damaged_programs_never_crash(cut: int, junk: str):
    src = ('const float D = 0.5;\nfloat f(float x, output color c) { c = color(x); return x^2; }\n'
           'shader s(float a = 1 [[ string help = "h", interactive ]], color t = color(1)) {\n'
           '  float k = a * 2, m;\n'
           '  for (int i = 0; i < 4; i++) { if (k > m) k -= 1; else m += 1; }\n'
           '  fb = exp((tex("ramp", beamID) - sigma_t) * v);\n  ff.r = acos(cos_theta);\n}\n')
    cut = cut % (len(src) + 1)
    check_no_crash(src[:cut] + junk + src[cut:])
    check_no_crash(src[:cut])


def test_recursion_limit_allows_walking_legal_depth():
    assert sys.getrecursionlimit() >= 4000
