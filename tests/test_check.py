"""The checker: every error and warning code at its position, several errors in one run,
-W and -Werror, notes (did you mean, overload candidates), loop bound proofs, recursion,
rates, and outputs that fall back to their physically-based definitions."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

import beamsl
from beamsl.base.diagnostics import CompileError, Diagnostic
from beamsl.lang import ast as A
from beamsl.lang.check import CHECK_CODES, MAX_CALL_DEPTH, MAX_TRIP_COUNT
from beamsl.lang.interp import Interpreter
from beamsl.lang.types import Rate, Type
from shader_util import make_samples, run_interp


@dataclass(frozen=True)
class Case:
    """``src`` gives diagnostic ``code`` first, at the ``nth`` occurrence of ``at``."""

    code: str
    src: str
    at: str
    nth: int = 1

    def where(self) -> tuple[int, int]:
        i = -1
        for _ in range(self.nth):
            i = self.src.index(self.at, i + 1)
        line = self.src.count("\n", 0, i) + 1
        return line, i - (self.src.rfind("\n", 0, i) + 1) + 1


OUT_FN = "float set1(output float x) { x = 1.0; return 2.0; }\n"
ERRORS = [
    Case("E100", "shader t() { radiance = color(uu); }", "uu"),
    Case("E101", "shader t() { radiance = color(sinn(u)); }", "sinn"),
    Case("E102", "shader t() { radiance = color(dot(power, beam_dir)); }", "dot"),
    Case("E103", "shader t() { radiance = color(dot(u, u)); }", "dot"),
    Case("E104", "shader t() {\n    float x = power;\n    radiance = color(x);\n}", "power"),
    Case("E105", "shader t() { radiance = color(power < power); }", "power"),
    Case("E106", "shader t() { radiance = color(-true); }", "-true"),
    Case("E107", "shader t() { if (power) radiance = color(1); }", "power"),
    Case("E108", "shader t(float k = 1) { k = 2; radiance = color(k); }", "k", 2),
    Case("E109", "shader t() { float x = 1; float x = 2; radiance = color(x); }", "float x", 2),
    Case("E110", "shader t() { radiance = color(sin(u, v)); }", "sin"),
    Case("E111", "shader t() { radiance = color(power.x); }", "power.x"),
    Case("E112", "shader t() { for (int i = 0; i < u; i++) radiance += color(1); }", "i < u"),
    Case("E113", "shader t() { for (int i = 0; i < 100000; i++) radiance += color(1); }", "for"),
    Case("E114", "shader t() { for (int i = 0; i < 10; i++) { i = 3; } }", "i = 3"),
    Case("E115", "float f(float x) { return f(x); }\nshader t() { radiance = color(f(u)); }",
         "float f"),
    Case("E116", "float f(float x) { if (x > 0) return 1.0; }\n"
         "shader t() { radiance = color(f(u)); }", "float f"),
    Case("E117", "shader t() { return 1; }", "return"),
    Case("E118", "shader a() { }\nshader b() { }", "shader b"),
    Case("E119", "shader t(float k = u) { radiance = color(k); }", "u)"),
    Case("E120", "shader t(float k = 1 [[ float min = v ]]) { radiance = color(k); }", "v ]]"),
    Case("E121", "shader t() { string s = \"a\"; }", "string s"),
    Case("E122", "shader t() { radiance = color(spline(\"cubic\", u, 0, 1, 2, 3)); }", '"cubic"'),
    Case("E123", OUT_FN + "shader t() { set1(1.0); }", "1.0);"),
    Case("E125", "void f() { }\nshader t() { radiance = color(f()); }", "f()", 2),
    Case("E126", "shader t() { radiance = color(power[3]); }", "3]"),
    Case("E128", "".join(f"float f{i}(float x) {{ return {'f%d(x) + ' % (i - 1) if i else ''}1.0; }}\n"
                         for i in range(34)) + "shader t() { radiance = color(f33(u)); }",
         "float f32"),
    Case("E129", "void two(output float a, output float b) { a = 1; b = 2; }\n"
         "shader t() { color c = 0; two(c.r, c.g); two(c.b, c[2]); radiance = c; }", "c[2]"),
    Case("E127", OUT_FN + "shader t() { float y = 0; radiance = color(u > 0.5 ? set1(y) : y); }",
         "set1(y)"),
]

WARNINGS = [
    Case("W001", "shader t() {\n    float unused = 1;\n    radiance = color(u);\n}", "float unused"),
    Case("W002", "shader t(float k = 1) { radiance = color(u); }", "float k"),
    Case("W004", "shader t() { float u = 1; radiance = color(u); }", "float u"),
    Case("W007", "shader t() { radiance = color(u); ft = color(1); }", "shader"),
    Case("W008", "float f() { return 1.0; float dead = 2; return dead; }\n"
         "shader t() { radiance = color(f()); }", "float dead"),
]


def _errors(src: str, **kw) -> list[Diagnostic]:
    with pytest.raises(CompileError) as exc:
        beamsl.compile(src, **kw)
    return exc.value.diagnostics


def _pos(d: Diagnostic) -> tuple[int, int]:
    assert d.span is not None
    return d.span.line, d.span.col


@pytest.mark.parametrize("case", ERRORS, ids=lambda c: c.code)
def test_error_code_and_position(case: Case) -> None:
    diags = _errors(case.src)
    assert (diags[0].code, _pos(diags[0])) == (case.code, case.where()), diags
    assert diags[0].severity == "error" and diags[0].span.file == "<string>"
    assert len([d for d in diags if d.severity == "error"]) == 1, diags


@pytest.mark.parametrize("case", WARNINGS, ids=lambda c: c.code)
def test_warning_code_and_position(case: Case) -> None:
    sh = beamsl.compile(case.src)
    assert [(d.code, _pos(d), d.severity) for d in sh.diagnostics] == \
        [(case.code, case.where(), "warning")]


def test_every_check_code_has_a_case() -> None:
    assert {c.code for c in ERRORS + WARNINGS} == set(CHECK_CODES)


def test_more_error_variants() -> None:
    cases = {
        "float f(float a) { return g(a); }\nfloat g(float a) { return f(a) + 1.0; }\n"
        "shader t() { radiance = color(f(u)); }": ("E115", "f -> g -> f"),
        "void f() { return 1.0; }\nshader t() { f(); }": ("E116", "void function"),
        "float f() { return; }\nshader t() { radiance = color(f()); }": ("E116", "must return"),
        "float sin(float x) { return x; }\nshader t() { radiance = color(sin(u)); }":
            ("E109", "redefines a builtin"),
        "float f() { return 1.0; }\nfloat f() { return 2.0; }\nshader t() { radiance = color(f()); }":
            ("E109", "redefinition of function"),
        "shader t() { u = 1; }": ("E108", "global 'u'"),
        "shader t() { radiance = color(PI); PI = 3; }": ("E108", "const 'PI'"),
        "float f(float x) { return x; }\nshader t() { radiance = color(f(u, v)); }":
            ("E110", "takes 1 argument(s), got 2"),
        "shader t(attribute float k = u) { radiance = color(k); }": ("E119", "attribute"),
        "shader t(attribute string k = \"a\") { radiance = color(1); }": ("E119", "attribute"),
        "shader t(float k = 1 [[ string min = \"a\" ]]) { radiance = color(k); }":
            ("E120", "must be a number"),
        "shader t() { radiance = color(spline(\"linear\", u, 0, 1, 2)); }": ("E122", "at least 4"),
        "shader t() { radiance = tex(\"a\" + 1, u); }": ("E121", "strings are names"),
        "shader t() { radiance = color(power[u > 0.5 ? 1 : 0]); }": ("E126", "constant"),
        "void f(output color c) { c = color(1); }\nshader t() { float y = 0; f(y); }":
            ("E104", "must be a color"),
        "void f() { ft = color(1); }\nshader t() { f(); }": ("E100", "'ft'"),
        "shader t() { }\nshader t() { }": ("E118", "more than one"),
        "float f() { return 1.0; }": ("E118", "no shader"),
    }
    for src, (code, text) in cases.items():
        diags = [d for d in _errors(src) if d.severity == "error"]
        assert diags[0].code == code and text in diags[0].message, (src, diags)
        assert len(diags) == 1, (src, diags)


def test_several_independent_errors_in_one_run() -> None:
    src = ("shader t(float k = 1)\n{\n    radiance = color(foo);\n    float x = power;\n"
           "    k = 2;\n    radiance += color(bar(1));\n    int i = 2.5;\n}\n")
    diags = [d for d in _errors(src) if d.severity == "error"]
    assert [(d.code, d.span.line) for d in diags] == [("E100", 3), ("E104", 4), ("E108", 5),
                                                      ("E101", 6), ("E104", 7)]
    assert "write int(...) to truncate" in diags[4].message


def test_errors_in_functions_and_shader_are_all_reported() -> None:
    src = ("float f(float a) { return a + missing; }\n"
           "color g() { return 1.5 < color(1); }\n"
           "shader t() { radiance = color(f(u)) + g() + undefined; }\n")
    diags = _errors(src)
    assert [(d.code, d.span.line) for d in diags] == [("E100", 1), ("E105", 2), ("E100", 3)]


def test_output_argument_errors_are_reported_once() -> None:
    diags = _errors("void f(output float x) { x = 1; }\n"
                    "shader t(float k = 1) { f(k); f(1.0); f(power.r); }")
    assert [d.code for d in diags] == ["E108", "E123", "E108"]


def test_disabled_warnings_and_werror() -> None:
    src = "shader t(float k = 1) {\n    float x = 1;\n    float u = 2;\n    radiance = color(u);\n}"
    assert sorted(d.code for d in beamsl.compile(src).diagnostics) == ["W001", "W002", "W004"]
    assert [d.code for d in beamsl.compile(src, disabled_warnings=["W001", "w004"]).diagnostics] \
        == ["W002"]
    assert beamsl.compile(src, disabled_warnings=["ALL"]).diagnostics == []
    diags = _errors(src, werror=True)
    assert sorted((d.code, d.severity) for d in diags) == [("W001", "error"), ("W002", "error"),
                                                           ("W004", "error")]
    diags = _errors(src, werror=True, disabled_warnings=["W001", "W002"])
    assert [(d.code, d.severity) for d in diags] == [("W004", "error")]
    beamsl.compile(src, werror=True, disabled_warnings=["all"])


def test_did_you_mean_notes() -> None:
    d = _errors("shader t() { float density = 1; radiance = color(densty * density); }")[0]
    assert d.code == "E100" and [n.message for n in d.notes] == ["did you mean 'density'?"]
    d = _errors("shader t() { radiance = color(smoothstp(0, 1, u)); }")[0]
    assert d.code == "E101" and [n.message for n in d.notes] == ["did you mean 'smoothstep'?"]
    d = _errors("float falloff(float x) { return x; }\nshader t() { radiance = color(falof(u)); }")[0]
    assert [n.message for n in d.notes] == ["did you mean 'falloff'?"]
    d = _errors("shader t() { radiance = color(spline(\"catmul-rom\", u, 0, 1, 2, 3)); }")[0]
    assert d.code == "E122" and [n.message for n in d.notes] == ["did you mean 'catmull-rom'?"]
    d = _errors("shader t() { radiance = color(sin); }")[0]
    assert [n.message for n in d.notes] == ["'sin' is a function: call it as sin(...)"]
    d = _errors("shader t() { radiance = color(qqqqqq); }")[0]
    assert d.notes == []


def test_overload_candidate_notes() -> None:
    d = _errors("shader t() { radiance = color(mix(power, beam_dir, 0.5)); }")[0]
    assert d.code == "E102" and "(color, vector, float)" in d.message
    assert [n.message for n in d.notes] == [f"candidate: {s}" for s in (
        "float mix(float, float, float)", "color mix(color, color, color)",
        "vector mix(vector, vector, vector)", "color mix(color, color, float)",
        "vector mix(vector, vector, float)")]
    d = _errors("shader t() { radiance = color(dot(u, u)); }")[0]
    assert [n.message for n in d.notes] == ["candidate: float dot(vector, vector)",
                                           "candidate: float dot(color, color)"]
    d = _errors("shader t() { radiance = color(sin()); }")[0]
    assert d.code == "E110" and len(d.notes) == 3


def _trip_counts(src: str) -> list[int]:
    sh = beamsl.compile(src)
    return [n.trip_count for n in A.walk(sh.decl.body) if isinstance(n, A.For)]


def test_constant_loop_bounds_are_proven() -> None:
    src = ("#define N 8\n#define STEP 3\nconst int M = 3;\nshader t() {\n"
           "    int n = 0;\n"
           "    for (int i = 0; i < N * M; i += STEP) n += 1;\n"
           "    for (int i = 10; i > 0; i -= 3) n += 1;\n"
           "    for (int i = 0; i <= 3; i++) n += 1;\n"
           "    for (int i = 0; i != 6; i += 2) n += 1;\n"
           "    for (int i = 0; i < 0; i++) n += 1;\n"
           "    for (int i = 3; i >= -3; i--) n += 1;\n"
           "    for (int i = 5; i < 2; i++) n += 1;\n"
           f"    for (int i = 0; i < {MAX_TRIP_COUNT}; ++i) n += 1;\n"
           "    radiance = color(float(n));\n}\n")
    counts = _trip_counts(src)
    assert counts == [8, 4, 4, 3, 0, 7, 0, MAX_TRIP_COUNT]
    sh = beamsl.compile(src)
    n = Interpreter(sh.program).run({}, 1)["radiance"][0, 0]
    assert n == sum(counts)


def test_nested_loop_totals() -> None:
    assert _trip_counts("shader t() { for (int i = 0; i < 256; i++) for (int j = 0; j < 256; j++)"
                        " radiance += color(1); }") == [256, 256]
    d = _errors("shader t() { for (int i = 0; i < 256; i++) for (int j = 0; j < 257; j++)"
                " radiance += color(1); }")
    assert [x.code for x in d] == ["E113"] and "65792" in d[0].message


@pytest.mark.parametrize("loop,code,text", [
    ("for (int i = 0; i < u; i++)", "E112", "compile-time constants"),
    ("for (int i = int(u); i < 3; i++)", "E112", "compile-time constants"),
    ("for (int i = 0; i < 3; i += beamID)", "E112", "compile-time constants"),
    ("for (int i = 0; i < 3; i = i + 1)", "E112", "loop step"),
    ("for (int i = 0; 3 > i; i++)", "E112", "compile-time constants"),
    ("for (int i = 0; i < 10; i += 0)", "E113", "step is zero"),
    ("for (int i = 0; i >= 0; i++)", "E113", "never ends"),
    ("for (int i = 0; i < 10; i--)", "E113", "never ends"),
    ("for (int i = 0; i != 5; i += 2)", "E113", "never ends"),
    (f"for (int i = 0; i <= {MAX_TRIP_COUNT}; i++)", "E113", "limit is 65536"),
])
def test_rejected_loops(loop: str, code: str, text: str) -> None:
    d = _errors(f"shader t() {{ {loop} radiance += color(1); }}")
    assert [x.code for x in d] == [code] and text in d[0].message


def test_unbounded_loops_are_not_in_the_language() -> None:
    for src in ("shader t() { while (u > 0) radiance += color(1); }",
                "shader t() { do { radiance += color(1); } while (u > 0); }",
                "shader t() { for (int i = 0; i < 3; i++) { break; } }"):
        assert _errors(src)[0].code == "E014", src


@pytest.mark.parametrize("src,chain", [
    ("float f(float x) { return f(x - 1.0); }", "f -> f"),
    ("float f(float x) { return g(x); }\nfloat g(float x) { return f(x); }", "f -> g -> f"),
    ("float a(float x) { return b(x); }\nfloat b(float x) { return c(x); }\n"
     "float c(float x) { if (x > 0) return a(x); return x; }", "a -> b -> c -> a"),
])
def test_recursion_is_rejected(src: str, chain: str) -> None:
    d = _errors(src + "\nshader t() { radiance = color(" + src[6] + "(u)); }")
    assert [x.code for x in d] == ["E115"] and d[0].message.endswith(chain)
    assert _pos(d[0]) == (1, 1)


def test_rates_and_types_are_annotated() -> None:
    sh = beamsl.compile("shader t(float k = 2, float ki = 1 [[ interactive ]], attribute float a = 1)"
                        " { radiance = color(u * k, radius * a + ki, sigma_t.r + 1.0); }")
    cons = sh.decl.body.body[-1].value
    rates = [(a.type, a.rate) for a in cons.args]
    assert rates == [(Type.FLOAT, Rate.SAMPLE), (Type.FLOAT, Rate.BEAM), (Type.FLOAT, Rate.SCENE)]
    mul = cons.args[0]
    assert isinstance(mul, A.Binary) and mul.right.rate == Rate.SCENE
    assert mul.left.ref.kind == "global" and mul.right.ref.kind == "param"
    assert sh.result.globals_used == ["radius", "sigma_t", "u"]
    assert [p["name"] for p in sh.info()["parameters"]] == ["k", "ki"]
    assert sh.info()["parameters"][1]["interactive"] is True
    assert [p["name"] for p in sh.info()["attributes"]] == ["a"]


PHYSICAL = "shader physical() { }"


def _outputs(src: str) -> dict[str, np.ndarray]:
    return run_interp(beamsl.compile(src), make_samples(4, seed=5))


def test_undefined_outputs_keep_their_physical_definitions() -> None:
    phys = _outputs(PHYSICAL)
    assert all(np.abs(phys[o]).max() > 0 for o in ("ft", "fb", "fe", "ff"))
    part = _outputs("shader partial() { ff.r = 0.5; }")
    for o in ("ft", "fb", "fe"):
        np.testing.assert_array_equal(part[o], phys[o])
    np.testing.assert_array_equal(part["ff"][1:], phys["ff"][1:])
    assert np.all(part["ff"][0] == 0.5)
    np.testing.assert_array_equal(part["contribution"][1:], phys["contribution"][1:])
    scaled = _outputs("shader scaled() { fb = fb * 2.0; fe *= color(1, 0, 3); }")
    np.testing.assert_allclose(scaled["fb"], 2.0 * phys["fb"], rtol=1e-15)
    np.testing.assert_allclose(scaled["fe"], phys["fe"] * np.array([[1.0], [0.0], [3.0]]),
                               rtol=1e-15)
    np.testing.assert_array_equal(scaled["ft"], phys["ft"])


def test_outputs_defined_first_need_no_default() -> None:
    sh = beamsl.compile("shader own() { ft = color(u); fb.g = 2.0; if (u > 0.5) fe = color(1); }")
    info = sh.info()
    assert info["outputs_defined"] == ["fb", "fe", "ft"]
    calls = {n.name for n in A.walk(sh.decl.body) if isinstance(n, A.Call)}
    assert calls == {"physical_fb", "physical_fe", "physical_ff"}
    out = _outputs("shader own() { ft = color(u); fb.g = 2.0; if (u > 0.5) fe = color(1); }")
    phys = _outputs(PHYSICAL)
    env_u = make_samples(4, seed=5).sample["u"]
    np.testing.assert_array_equal(out["ft"], np.broadcast_to(env_u, (3, env_u.size)))
    np.testing.assert_array_equal(out["fb"][[0, 2]], phys["fb"][[0, 2]])
    assert np.all(out["fb"][1] == 2.0)
    np.testing.assert_array_equal(out["fe"], np.where(env_u > 0.5, 1.0, phys["fe"]))


def test_radiance_replaces_the_product() -> None:
    sh = beamsl.compile("shader r() { radiance = color(u, v, z); }")
    assert sh.result.writes_override and sh.info()["outputs_physical"] == []
    assert not any(isinstance(n, A.Call) for n in A.walk(sh.decl.body))
    smp = make_samples(2)
    out = run_interp(sh, smp)
    np.testing.assert_array_equal(out["contribution"],
                                  np.stack([smp.sample["u"], smp.sample["v"], smp.sample["z"]]))


def test_call_depth_limit_and_long_chains() -> None:
    def chain(n: int) -> str:
        fns = "".join(f"float f{i}(float x) {{ return {'f%d(x) + ' % (i - 1) if i else ''}1.0; }}\n"
                      for i in range(n))
        return fns + f"shader t() {{ radiance = color(f{n - 1}(u)); }}"
    sh = beamsl.compile(chain(MAX_CALL_DEPTH))
    assert Interpreter(sh.program).run({"u": np.zeros(1)}, 1)["radiance"][0, 0] == MAX_CALL_DEPTH
    assert sh.kernel(None).source
    for n in (MAX_CALL_DEPTH + 1, 1500):  # a long chain is an error, not a stack overflow
        d = _errors(chain(n))
        assert [x.code for x in d] == ["E128"] and "'f32' nest 33 functions" in d[0].message
    d = _errors("".join(f"float g{i}(float x) {{ return g{(i + 1) % 1500}(x); }}\n"
                        for i in range(1500)) + "shader t() { radiance = color(g0(u)); }")
    assert [x.code for x in d] == ["E115"]


def test_deep_nesting_inside_call_chains_is_a_diagnostic() -> None:
    fns = "".join(f"float f{i}(float x) {{ return {'(1.0 + ' * 240}{'f%d(x)' % (i - 1) if i else 'x'}"
                  f"{')' * 240}; }}\n" for i in range(MAX_CALL_DEPTH))
    sh = beamsl.compile(fns + f"shader t() {{ radiance = color(f{MAX_CALL_DEPTH - 1}(u)); }}")
    with pytest.raises(CompileError) as exc:
        sh.kernel(None)
    assert [d.code for d in exc.value.diagnostics] == ["E204"]
    from beamsl.lang.interp import InterpError
    with pytest.raises(InterpError):
        Interpreter(sh.program).run({"u": np.zeros(1)}, 1)


def test_an_index_in_metadata_is_a_diagnostic_not_a_crash() -> None:
    # the fold of a metadata value meets an index node (found by the long fuzz run)
    with pytest.raises(CompileError) as info:
        beamsl.compile("shader s(float a = 1 [[ float max = k[j[0]] ]]) { fb = a; }")
    assert "E100" in {d.code for d in info.value.diagnostics}


@pytest.mark.parametrize("meta, code", [
    ('string help = -"gain"', "E106"), ('string help = "a" + 1', "E121"),
    ('string help = !"x"', "E106"), ('float min = "a" < "b"', "E121"),
    ('float min = "a"', "E104")])
def test_ill_typed_metadata_is_reported_not_folded(meta: str, code: str) -> None:
    # the folder ran on the ill-typed value and raised ValueError (found by the long fuzz run)
    with pytest.raises(CompileError) as info:
        beamsl.compile(f"shader s(float a = 1 [[ {meta} ]]) {{ fb = a; }}")
    assert [d.code for d in info.value.diagnostics] == [code]
