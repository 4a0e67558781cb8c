"""The operator and builtin tables are the only place an op or builtin is described.

Every row is complete (type rule, float64 meaning, OpenCL spelling or lowering, runtime
function present), and a toy operator and a toy builtin, added as rows here, are checked,
folded, interpreted and compiled to OpenCL (which agrees with the interpreter) with no
change to the checker, folder, interpreter or code generator.
"""
from __future__ import annotations

import inspect
import re
from typing import Any

import numpy as np
import pytest

import beamsl
import beamsl.compiler.shader
from beamsl.base.diagnostics import CompileError
from beamsl.base.paths import RUNTIME_DIR
from beamsl.compiler import codegen
from beamsl.lang import ast as A
from beamsl.lang import builtins as bi
from beamsl.lang import ops
from beamsl.lang import semantics as sem
from beamsl.lang.fold import fold
from beamsl.lang.types import Type
from shader_util import (checked_expr, eval_kernel, make_samples, rel_err, run_cl, run_interp,
                         specialisation_for)

RUNTIME_TEXT = "\n".join(p.read_text() for p in sorted(RUNTIME_DIR.glob("*.cl")))
ALL_OPS = [*ops.BINARY.values(), *ops.UNARY.values()]
ALL_OVERLOADS = [ov for ovs in bi.BUILTINS.values() for ov in ovs]


def _runtime_defines(name: str) -> bool:
    """Whether the runtime defines ``name`` (a function or a macro)."""
    n = re.escape(name)
    return re.search(rf"\b{n}\s*\(|#define\s+{n}\b", RUNTIME_TEXT) is not None


def _runtime_function(base: str) -> bool:
    """Whether the runtime has ``base``'s scalar and lane forms (``_s``, ``_v``): written
    out, or made by a macro pasting the suffix (``base##SFX``) or given the name
    (``BSL_SPLINE_DEFS(base, ...)``)."""
    b = re.escape(base)
    made = re.search(rf"\b{b}_?##SFX\b|\b[A-Z_]+_DEFS\(\s*{b}\s*,", RUNTIME_TEXT)
    return made is not None or (_runtime_defines(base + "_s") and _runtime_defines(base + "_v"))


def _spellings(op: ops.Op) -> list[str]:
    return [s for s in (op.cl, op.cl_int, op.cl_lanes, op.cl_by_uniform) if s is not None]


@pytest.mark.parametrize("op", ALL_OPS, ids=lambda o: f"{o.symbol}/{o.arity}")
def test_every_operator_row_is_complete(op: ops.Op) -> None:
    assert op.kind in (ops.ARITHMETIC, ops.COMPARISON, ops.LOGICAL)
    params = list(inspect.signature(op.type_rule).parameters)
    assert len(params) == 1 + op.arity, "a type rule takes the symbol and each operand type"
    assert op.meaning.__module__ == sem.__name__, "the meaning lives in semantics"
    assert len(inspect.signature(op.meaning).parameters) == 1 + op.arity
    assert callable(getattr(codegen.CodeGen, op.codegen_method, None)), op.codegen_method
    for spelling in _spellings(op):
        if bi.is_runtime_function(spelling):
            assert _runtime_function(spelling), spelling
        else:  # a format string taking exactly the operands
            fields = {int(f) for f in re.findall(r"\{(\d+)\}", spelling)}
            assert fields == set(range(op.arity)), spelling
            for fn in re.findall(r"\b([A-Za-z_]\w*)\s*\(", spelling):
                assert _runtime_defines(fn), f"{spelling}: no runtime {fn}"
    if op.kind == ops.COMPARISON and op.type_rule(op.symbol, Type.COLOR, Type.COLOR) \
            .__class__ is ops.Typing:
        assert op.combine, "a comparison of triples needs to say how they combine"


@pytest.mark.parametrize("ov", ALL_OVERLOADS, ids=lambda o: o.signature())
def test_every_builtin_row_is_complete(ov: bi.Overload) -> None:
    assert callable(getattr(codegen.CodeGen, "call_" + ov.lowering, None)), ov.lowering
    assert callable(ov.impl)
    assert ov.impl.__module__ in (sem.__name__, "beamsl.lang.noise", "numpy", "beamsl.lang.builtins"), \
        "the meaning is semantics' (or noise's, or NumPy's own)"
    assert ov.resource in (None, "texture", "spline basis")
    if ov.lowering in ("componentwise", "call"):
        assert ov.cl, "a generic lowering calls the row's OpenCL function"
    if bi.is_runtime_function(ov.cl):
        assert _runtime_function(ov.cl), ov.cl
    if ov.runtime is not None:
        assert (RUNTIME_DIR / ov.runtime).is_file()


def test_luma_weights_have_one_definition() -> None:
    for text in (inspect.getsource(codegen), inspect.getsource(bi)):
        assert "0.2126" not in text and "0.7152" not in text
    lum = fold(checked_expr(beamsl.compile(
        "shader t() { radiance = color(luminance(color(1, 2, 3))); }")))
    assert float(np.reshape(lum, -1)[0]) == pytest.approx(np.dot(sem.LUMA, [1, 2, 3]))


def test_codegen_names_no_operator_or_builtin() -> None:
    """Secondary: the generator dispatches on rows, not on names or symbols."""
    text = inspect.getsource(codegen)
    assert not re.search(r"\.name\s*(==|!=|in\b)", text)
    # an operator symbol compared; comparing with an assignment ("=", "+=") is no op
    assert not re.search(r"\bop\s*(==|!=)\s*\"(?![-+*/%]?=\")|\bop\s+in\s*\(", text)


# ------------------------------------------------------------------ toy rows

TOY = "hypot"


def _toy_meaning(t: Type, a: Any, b: Any) -> np.ndarray:
    return np.hypot(np.asarray(a, dtype=np.float64), 2.0 * np.asarray(b, dtype=np.float64))


def _toy_rule(op: str, lt: Type, rt: Type) -> ops.Typing | ops.Rejection:
    if lt != Type.FLOAT or rt != Type.FLOAT:
        return ops.Rejection("E105", f"'{op}' takes two floats, not {lt} and {rt}")
    return ops.Typing((Type.FLOAT, Type.FLOAT), Type.FLOAT)


@pytest.fixture
def toy_rows(monkeypatch: pytest.MonkeyPatch) -> None:
    """A binary operator '<+>', hypot(a, 2 b), and a builtin ``toyhyp(vector, float)``.

    The parser knows no '<+>' token, so the shader writes '%' and a stand-in for the
    parser renames it before checking; everything after is the stages as they are."""
    monkeypatch.setitem(ops.BINARY, "<+>", ops.Op("<+>", ops.ARITHMETIC, 2, _toy_rule,
                                                  _toy_meaning, "hypot({0}, 2.0f * {1})"))
    monkeypatch.setitem(bi.BUILTINS, "toyhyp", [bi.Overload(
        "toyhyp", Type.VECTOR, (Type.VECTOR, Type.FLOAT),
        np.hypot, "hypot", "componentwise",
        help="toy: componentwise hypotenuse")])
    real_check = beamsl.compiler.shader.check

    def check_with_token(program: A.Program, sink: Any) -> Any:
        for n in A.walk(program):
            if isinstance(n, A.Binary) and n.op == "%":
                n.op = "<+>"
        return real_check(program, sink)

    monkeypatch.setattr(beamsl.compiler.shader, "check", check_with_token)


TOY_SHADER = """shader toy(float k = 2.0)
{
    float a = (u * 3.0 - 1.0) % (v - k);
    vector w = toyhyp(P, z - 3.0);
    radiance = color(a, w.y, 4.0 % 1.5) + color(toyhyp(vector(3.0, 0.0, 5.0), 4.0));
}
"""


def test_toy_rows_are_checked_folded_interpreted_and_emitted(toy_rows: None) -> None:
    sh = beamsl.compile(TOY_SHADER)
    ops_used = {n.op for n in A.walk(sh.program) if isinstance(n, A.Binary)}
    assert "<+>" in ops_used and "%" not in ops_used
    consts = [n for n in A.walk(sh.program)
              if isinstance(n, A.Binary) and n.op == "<+>" and isinstance(n.left, A.Literal)]
    assert float(fold(consts[0])) == 5.0  # hypot(4, 2 * 1.5), from the row's meaning
    toy_call = [n for n in A.walk(sh.program) if isinstance(n, A.Call) and n.name == "toyhyp"]
    assert float(np.reshape(fold(toy_call[-1]), -1)[2]) == pytest.approx(np.hypot(5.0, 4.0))
    assert "toyhyp" in sh.info()["builtins"]

    smp = make_samples(nbeams=4)
    want = run_interp(sh, smp)["radiance"]
    a = np.hypot(smp.sample["u"].astype(np.float64) * 3.0 - 1.0,
                 2.0 * (smp.sample["v"].astype(np.float64) - 2.0))
    np.testing.assert_allclose(want[0], a + np.hypot(3.0, 4.0), rtol=1e-12)
    for lanes, spec in ((16, True), (1, False)):
        got = run_cl(sh, smp, lanes=lanes, specialise=spec)["radiance"]
        assert rel_err(got, want) <= 1e-5, (lanes, spec)

    text = eval_kernel(sh, specialisation_for(sh, None, None), 16).source
    assert "hypot(" in text  # the rows' spelling, written by the generator


def test_toy_operator_rule_reports_through_the_checker(toy_rows: None) -> None:
    with pytest.raises(CompileError) as err:
        beamsl.compile("shader bad() { radiance = color(float(1 % 2)); }")
    assert "'<+>' takes two floats, not int and int" in str(err.value)
    assert "E105" in str(err.value)


def _tree(e: A.Expr) -> Any:
    if isinstance(e, A.Binary):
        return (e.op, _tree(e.left), _tree(e.right))
    if isinstance(e, A.Unary):
        return (e.op, _tree(e.operand))
    return e.id if isinstance(e, A.Name) else repr(e)


def _parsed(expr: str) -> A.Expr:
    from beamsl.base.diagnostics import DiagnosticSink
    from beamsl.lang.parse import parse_source
    sink = DiagnosticSink()
    prog = parse_source(f"shader s() {{ x = {expr}; }}", "t.bsl", sink)
    assert prog is not None and not sink.items, (expr, [d.message for d in sink.items])
    return prog.shader.body.body[0].value


def test_the_table_precedence_is_the_grammars() -> None:
    # the printer parenthesises from Op.precedence; a table that disagrees with the grammar
    # prints text that parses into another tree
    from beamsl.lang.lex import PUNCT
    from beamsl.lang.printer import expr_text
    for sym in [*ops.BINARY, *ops.UNARY]:
        assert sym in PUNCT, f"the lexer has no token for operator {sym!r}"
    for o1 in ops.BINARY:
        for o2 in ops.BINARY:
            for text in (f"(a {o1} b) {o2} c", f"a {o1} (b {o2} c)", f"-a {o1} b {o2} !c"):
                tree = _parsed(text)
                printed = expr_text(tree)
                assert _tree(_parsed(printed)) == _tree(tree), (text, printed)
    assert expr_text(_parsed("(a - b) - c")) == "a - b - c"
    assert expr_text(_parsed("a ^ (b ^ c)")) == "a ^ b ^ c"
