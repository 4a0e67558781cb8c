"""Generated OpenCL agrees with the reference interpreter.

Every builtin overload and operator is evaluated with constant, uniform (per-beam or
parameter) and varying (per-sample) operands; control flow (varying and uniform ifs,
loops, inlined functions with early returns and output parameters, ternaries, component
assignment) runs in hand-written shaders.  Each shader runs at lanes 1 and 16, with
specialisation on and off, and with only the inliner (no folding or dead-code removal),
so an optimiser bug shows up as a disagreement between optimisation levels.

Cases are batched: case k runs on beam k // 5 (``if (beamID == k // 5)``), five to a beam
(one per output), so one kernel build covers a hundred expressions.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import pytest

import beamsl
from beamsl.compiler.analysis import value_rates
from beamsl.compiler.optimise import hoist_per_beam
from beamsl.lang import ast as A
from beamsl.lang.builtins import BUILTINS, Overload
from beamsl.lang.printer import body_text
from beamsl.lang.types import Type
from beamsl.renderer.bind import BoundTexture, RenderOptions, opencl_source
from beamsl.renderer.texture import texture_from_array
from cl_util import run_map
from shader_util import (GROUP, SLOTS, Samples, batch_samples, batch_source, batch_values,
                         compile_cached, eval_kernel, make_samples, rel_err, run_cl, run_interp,
                         specialisation_for)

RTOL = 1e-5
CHUNK = 100  # cases per kernel
PARAMS = ("float pf = 0.65, int pi = 3, color pc = color(0.3, 0.6, 0.9), "
          "vector pv = vector(0.2, -0.7, 0.4), float pk = 1.25 [[ interactive ]]")
RAMP = BoundTexture(texture_from_array([[0.0, 1.0, 0.5], [1.0, 0.2, 0.5], [0.25, 0.7, 0.1],
                                        [0.9, 0.4, 0.3], [0.5, 0.5, 1.0]]), "clamp")
TEXTURES = {"ramp": RAMP}
# (lanes, specialise, passes): the optimisation levels every shader runs at
LEVELS = [(16, True, None), (1, True, None), (16, False, None), (1, False, None),
          (16, False, ("inline",))]
# the big expression batches: both lane counts, both specialisations
BATCH_LEVELS = [(16, True, None), (16, False, None), (1, False, None)]

F, I, C, V, B = Type.FLOAT, Type.INT, Type.COLOR, Type.VECTOR, Type.BOOL
# argument spellings by type and rate; argument position k takes entry k % 3
ARGS: dict[Type, dict[str, tuple[str, ...]]] = {
    F: {"const": ("0.37", "(-1.3)", "0.8"),
        "uniform": ("(radius - 1.0)", "length", "pf"),
        "varying": ("(u * 4.0 - 2.0)", "v", "(z * 0.5)")},
    I: {"const": ("3", "(-2)", "5"),
        "uniform": ("(beamID % 5 - 2)", "pi", "(beamID % 3)"),
        "varying": ("(int(v * 4.0) - 5)", "int(u * 8.0)", "(int(z) - 3)")},
    C: {"const": ("color(0.2, -0.5, 0.9)", "color(1.5, 0.25, -0.75)", "color(0.6)"),
        "uniform": ("power", "pc", "(power - color(1.0))"),
        "varying": ("color(u * 4.0 - 2.0, v - 1.5, z * 0.5 - 1.0)", "color(v, u, z * 0.25)",
                    "color(z * 0.1, u * 0.5, v * 0.3)")},
    V: {"const": ("vector(0.3, -0.4, 0.5)", "vector(-1.5, 0.25, 2.0)", "vector(0.0)"),
        "uniform": ("beam_dir", "pv", "beam_start"),
        "varying": ("P", "I", "(P * 0.5 + I)")},
}
MODES = ("const", "uniform", "varying")
# constant-constant folds away (test_builtins covers it); the rest reach the kernel
OPERAND_MODES = (("const", "varying"), ("varying", "const"), ("uniform", "varying"),
                 ("varying", "uniform"), ("varying", "varying"), ("uniform", "uniform"))
# arguments squeezed into a well-conditioned range (float32 vs float64 near poles)
DOMAIN = {"tan": "clamp({}, -1.2, 1.2)"}


@dataclass(frozen=True)
class Case:
    expr: str
    type: Type


def _arg(t: Type, mode: str, k: int, fn: str) -> str:
    a = ARGS[t][mode][k % 3]
    return DOMAIN[fn].format(a) if fn in DOMAIN and t in (F, C, V) else a


def _call(ov: Overload, mode: str) -> list[str]:
    if ov.name == "tex":
        return [f'tex("ramp", {_arg(F, mode, k, "tex")} * 0.5)' for k in range(3)]
    if ov.name == "spline":
        kmode = "uniform" if mode == "varying" else mode
        t = ov.variadic
        out = []
        for basis in ("catmull-rom", "bspline", "linear", "constant", "monotone-cubic"):
            knots = ", ".join(_arg(t, kmode, k, "spline") for k in range(5))
            out.append(f'spline("{basis}", {_arg(F, mode, 0, "spline")} * 0.4 + 0.5, {knots})')
        return out
    return [f"{ov.name}({', '.join(_arg(t, mode, k, ov.name) for k, t in enumerate(ov.args))})"]


BUILTIN_CASES = [Case(expr, ov.ret) for ovs in BUILTINS.values() for ov in ovs
                 for mode in MODES for expr in _call(ov, mode)]

BIN_OPS = {
    I: ("+", "-", "*", "/", "%", "==", "!=", "<", "<=", ">", ">="),
    F: ("+", "-", "*", "/", "%", "^", "==", "!=", "<", "<=", ">", ">="),
    C: ("+", "-", "*", "/", "%", "^", "==", "!="),
    V: ("+", "-", "*", "/", "%", "==", "!="),
}
INT_DIVISORS = ("0", "(-1)", "(beamID % 3 - 1)", "(int(u * 3.0) - 1)")
FLOAT_DIVISORS = ("0.0", "(floor(radius * 2.0) - 2.0)", "(floor(u * 3.0) - 1.0)")


def _operator_cases() -> list[Case]:
    out: list[Case] = []
    for t, ops in BIN_OPS.items():
        for op in ops:
            rt = B if op in ("==", "!=", "<", "<=", ">", ">=") else (F if op == "^" and t == I
                                                                      else t)
            for ma, mb in OPERAND_MODES:
                out.append(Case(f"{_arg(t, ma, 0, '')} {op} {_arg(t, mb, 1, '')}", rt))
            if t.is_triple and op not in ("==", "!="):
                out.append(Case(f"{_arg(t, 'varying', 0, '')} {op} {_arg(F, 'uniform', 1, '')}", t))
                if op != "^":
                    out.append(Case(f"{_arg(F, 'varying', 2, '')} {op} {_arg(t, 'uniform', 0, '')}", t))
    for d in INT_DIVISORS:
        for n in ("(int(v * 4.0) - 5)", "7", "(2147483647 - beamID * 0 + int(u * 0.0) + 1)"):
            out += [Case(f"{n} / {d}", I), Case(f"{n} % {d}", I)]
    for d in FLOAT_DIVISORS:
        out += [Case(f"(u * 4.0 - 2.0) / {d}", F), Case(f"(v - 1.0) % {d}", F),
                Case(f"color(u, v, z) / {d}", C)]
    out += [
        Case("-(int(v * 4.0) - 5)", I), Case("-(u - 0.5)", F), Case("-color(u, v, -z)", C),
        Case("-vector(pf, u, -1.0)", V), Case("+v", F), Case("-(2147483647 - 2147483647 * int(u * 0.0) + 1)", I),
        Case("int(v * 4.0) * 1000000000", I), Case("2147483647 + int(u * 3.0)", I),
        Case("-2147483647 - int(u * 3.0)", I),
        Case("!(u > 0.5)", B), Case("!(int(u * 3.0))", B), Case("!(u - 0.5)", B), Case("!pi", B),
        Case("u > 0.3 && v < 2.0", B), Case("u > 0.3 || beamID == 2", B),
        Case("(u > 0.3) == (v > 1.5)", B), Case("(u > 0.3) != true", B), Case("(pi > 2) == (u > 0.5)", B),
        Case("u && (v - 1.5)", B), Case("int(u * 2.0) || 0.0", B), Case("pi && beamID", B),
        Case("u > 0.5 ? v : z", F), Case("beamID > 3 ? u : 2.0", F), Case("u > 0.5 ? pf : 2.0", F),
        Case("pi > 2 ? color(u) : pc", C), Case("u > 0.5 ? int(v * 3.0) : pi", I),
        Case("u > 0.5 ? (v > 1.0) : (z > 3.0)", B), Case("u > 0.7 ? P : (u > 0.3 ? I : pv)", V),
        Case("int(u * 10.0 - 5.0)", I), Case("float(int(v * 4.0) - 5)", F),
        Case("bool(int(u * 3.0) - 1)", B), Case("float(u > 0.5)", F), Case("int(v > 1.0)", I),
        Case("int(-1e20 * u)", I), Case("color(int(v * 3.0))", C), Case("vector(u > 0.5)", V),
        Case("color(P)", C), Case("vector(color(u, v, z))", V), Case("color(u, v, z).g", F),
        Case("(P * 2.0).z", F), Case("vector(u, v, z)[1]", F), Case("PI * u", F),
        Case("(u > 0.2) + (v > 1.0) + true", I), Case("1.5 ^ (int(v * 4.0) - 5)", F),
        Case("(u * 4.0 - 2.0) ^ (int(v * 4.0) - 5)", F), Case("(u * 4.0 - 2.0) ^ 3", F),
        Case("color(u - 0.5, -v, 2.0) ^ (int(z) - 3)", C),
    ]
    return out


OPERATOR_CASES = _operator_cases()


def _batch_source(cases: list[Case]) -> str:
    return batch_source([c.expr for c in cases], PARAMS)


def _disagreements(cases: list[Case], got: dict[str, np.ndarray],
                   want: dict[str, np.ndarray]) -> list[str]:
    bad = []
    for i, case in enumerate(cases):
        g, w = batch_values(got, i), batch_values(want, i)
        if case.type in (I, B):
            ok = np.array_equal(g, w.astype(np.float32))  # the output is a float32 colour
            err = 0.0 if ok else np.inf
        else:
            err = rel_err(g, w)
            ok = err <= RTOL
        if not ok:
            bad.append(f"{case.expr}: error {err:.3g}; got {g[0, :4]}, want {w[0, :4]}")
    return bad


def _run_batch(name: str, cases: list[Case], level: tuple[int, bool, Any]) -> None:
    lanes, spec, passes = level
    kw = {"passes": passes} if passes else {}
    bad: list[str] = []
    # PoCL's compile time grows faster than the kernel, so kernels stay small
    for i in range(0, len(cases), CHUNK):
        chunk = cases[i:i + CHUNK]
        sh = compile_cached(_batch_source(chunk))
        smp = batch_samples(len(chunk))
        want = run_interp(sh, smp, textures=TEXTURES)
        got = run_cl(sh, smp, lanes=lanes, specialise=spec, textures=TEXTURES, **kw)
        bad += _disagreements(chunk, got, want)
    assert not bad, f"{len(bad)} of {len(cases)} cases disagree:\n" + "\n".join(bad[:20])


def test_every_overload_is_batched() -> None:
    used = {id(n.ref) for i in range(0, len(BUILTIN_CASES), CHUNK)
            for n in A.walk(compile_cached(_batch_source(BUILTIN_CASES[i:i + CHUNK])).decl.body)
            if isinstance(n, A.Call)}
    assert all(id(ov) in used for ovs in BUILTINS.values() for ov in ovs)


@pytest.mark.parametrize("level", BATCH_LEVELS, ids=lambda lv: f"lanes{lv[0]}-spec{lv[1]}")
def test_builtins_match_interpreter(level: tuple[int, bool, Any]) -> None:
    _run_batch("builtins", BUILTIN_CASES, level)


@pytest.mark.parametrize("level", BATCH_LEVELS, ids=lambda lv: f"lanes{lv[0]}-spec{lv[1]}")
def test_operators_match_interpreter(level: tuple[int, bool, Any]) -> None:
    _run_batch("operators", OPERATOR_CASES, level)


# ------------------------------------------------------------------ control flow

BRANCHES = """
shader branches(float pf = 0.65, int pi = 3, color pc = color(0.3, 0.6, 0.9),
                float pk = 1.25 [[ interactive ]])
{
    color c = color(0.1);
    if (u > 0.5) {
        c = color(u, v, z);
        if (v > 1.5) c.g = v * 2.0; else { c.b = -z; c.r += 1.0; }
        if (beamID % 2 == 0) c *= 2.0;
    } else if (u > 0.25) {
        c = color(sin(v));
        if (z > 3.0) { if (v < 1.0) c += 0.5; else c -= 0.5; }
    } else {
        c = pc * pk;
    }
    if (beamID > 3) {
        if (P.x > 0.0) c = -c;
    } else {
        c.r = pf * c.g;
        if (pi == 3) { c.b = c.b + float(pi); }
    }
    float x = 0.0;
    if (u > 0.9) x = 1.0;
    if (!(u > 0.9) && v > 2.0) x = 2.0;
    int n = 0;
    if (v > 1.0) { n = 1; if (u > 0.5) { n = 2; if (z > 3.0) { n = 3; } } }
    ft = c;
    fb = color(x, float(n), 1.0);
    fe = color(u > 0.5 ? v : -v, pk, 1.0);
    ff = color(1.0);
}
"""

LOOPS = """
#define N 5
#define STEP 3
shader loops(float pf = 0.65)
{
    color acc = color(0.0);
    for (int i = 0; i < N; i++) acc += color(float(i) * u, float(i * i), v);
    float s = 0.0;
    for (int i = 10; i > 0; i -= STEP) { s += float(i) * z; if (u > 0.5) s -= v; }
    for (int i = 0; i <= 3; i += 1)
        for (int j = 0; j != 6; j += 2) { if (float(j) > u * 6.0) s += float(i + j) * pf; }
    if (v > 1.5) { for (int k = 0; k < 4; k++) { acc.g += float(k) * v; } }
    int n = 0;
    for (int i = 0; i < 7; ++i) n += i % 3 == 0 ? int(u * 10.0) : 1;
    for (int i = 0; i < 0; i++) s += 1000.0;
    for (int i = 3; i >= -3; i--) { if (u > 0.5) { acc.b -= float(i) * u; } else { acc.b += 0.5; } }
    radiance = acc * 0.1 + color(s, float(n), 0.0);
}
"""

FUNCTIONS = """
float ramp(float x, float lo)
{
    if (x < lo) return 0.0;
    if (x > 1.0) { return 1.0; }
    for (int i = 0; i < 3; i++) { if (x < lo + 0.1 * float(i)) return float(i) * 0.25; }
    return x;
}

void split(color c, output float lum, output color rest)
{
    lum = luminance(c);
    if (lum > 1.0) { rest = c / lum; return; }
    rest = c;
}

color tint(color c, float k) { return mix(c, color(1, 0.5, 0.25), clamp(k, 0.0, 1.0)); }

int count(float x)
{
    int n = 0;
    for (int i = 0; i < 4; i++) { if (x > float(i) * 0.25) n += 1; }
    return n;
}

void bump(output float x) { x += 1.0; }

float twice(float x) { return ramp(x, 0.2) * 2.0 + float(count(x)); }

shader funcs(float pf = 0.65)
{
    float lum = 0.0;
    color rest;
    split(color(u, v, z) * ramp(u, 0.3), lum, rest);
    color c = tint(rest, pf * v);
    bump(c.g);
    float y = u;
    if (v > 1.0) bump(y);
    if (u > 0.5) { split(c * 3.0, lum, c); }
    ft = c;
    fb = color(lum, float(count(u)), y);
    fe = color(ramp(v, 0.5), twice(u), u > 0.5 ? twice(v) : ramp(z, 2.0));
    ff = color(1.0);
}
"""

TERNARY_COMPONENTS = """
shader mixed(color pc = color(0.3, 0.6, 0.9), int pi = 3)
{
    color c = u > 0.5 ? color(u) : (v > 1.0 ? pc : color(z));
    c[1] = beamID > 2 ? u : v;
    c.b += pi > 2 ? 1.0 : 2.0;
    vector p = P;
    p.y = u > 0.3 ? -p.y : p.z;
    p[2] *= 2.0;
    if (v > 1.0) { p.x = 5.0; c.r -= 0.25; }
    int k = u > 0.5 ? pi : int(v);
    bool b = u > 0.5;
    bool bu = beamID > 2;
    bool bb = b && !bu || v > 2.0;
    if (bb) k += 10;
    if (b == bu) c.r = 0.0;
    bool flip = false;
    if (z > 3.0) flip = !b;
    radiance = c + color(p) * 0.1 + color(float(k), float(bb), float(b != bu) + float(flip));
}
"""

EARLY_RETURN = """
shader early()
{
    radiance = color(u);
    if (u > 0.7) return;
    radiance.g = v;
    if (beamID == 2) return;
    for (int i = 0; i < 3; i++) { if (v > float(i)) { radiance.b += 1.0; } }
    if (z > 3.0) { radiance *= 2.0; return; }
    radiance.r = -1.0;
}
"""

C_NAMES = """
float select(float half) { return half * 2.0; }
float float4(float x) { float t1 = x + 1.0; return t1; }

shader names(float p_pf = 1.5)
{
    float sin = u * 2.0; float t1 = v; float ax = z; float half = 0.5; float kernel = 2.0;
    float mask = u - 0.5; float b_r = 3.0 * v; float s = 1.0 + u; float out = -1.0 * z;
    float y = 4.0 * u; int int2 = int(v * 3.0); float l_sin = 0.25 * v; float restrict = u;
    float VF = 2.0 * z; float BSL_ANY = v; float INFINITY = 5.0 * u; float gid = v;
    if (mask > 0.0) { t1 = sin(sin) + t1; }
    radiance = color(sin + t1 * ax * half * kernel + b_r * s + out * y + float(int2) + l_sin
                     + restrict + VF + BSL_ANY + INFINITY + gid,
                     I.x + radius + P.y, p_pf + select(u) + float4(v));
}
"""

ATTRIBUTES = """
shader attrs(attribute float density = 1.0, attribute color tint = color(1, 0.5, 0.25),
             attribute int group = 0, attribute vector wind = vector(0))
{
    ff.r = 0.5 * density;
    ft *= tint;
    if (group == 1) fe = color(0.25) + color(wind);
    fb = fb * 2.0;
}
"""

CONTROL_FLOW = {"branches": BRANCHES, "loops": LOOPS, "functions": FUNCTIONS,
                "ternary_components": TERNARY_COMPONENTS, "early_return": EARLY_RETURN,
                "c_names": C_NAMES, "attributes": ATTRIBUTES}


def _cf_samples() -> Samples:
    return make_samples(8, seed=3, attributes={
        "density": [0.5, 1.0, 2.0, 0.25, 1.5, 3.0, 0.75, 1.0],
        "tint": [[1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 1], [0.5, 0.5, 0.5], [2, 1, 0],
                 [0, 0.5, 1], [0.25, 0.75, 0.5]],
        "group": [0, 1, 0, 1, 1, 0, 0, 1],
        "wind": [[0.1, 0.2, 0.3]] * 8})


@pytest.mark.parametrize("level", LEVELS,
                         ids=lambda lv: f"lanes{lv[0]}-spec{lv[1]}-{'inline' if lv[2] else 'O'}")
@pytest.mark.parametrize("name", list(CONTROL_FLOW))
def test_control_flow_matches_interpreter(name: str, level: tuple[int, bool, Any]) -> None:
    sh = compile_cached(CONTROL_FLOW[name])
    smp = _cf_samples()
    want = run_interp(sh, smp)
    lanes, spec, passes = level
    got = run_cl(sh, smp, lanes=lanes, specialise=spec, **({"passes": passes} if passes else {}))
    for out in SLOTS + ("contribution",):
        err = rel_err(got[out], want[out])
        assert err <= RTOL, (out, err)
    # the shaders really branch per sample: several distinct results in every beam
    assert len(np.unique(want["contribution"][:, :GROUP].round(9), axis=1)) > 2


def test_int_attribute_converts_like_int_of_a_float() -> None:
    """Beam data are floats: an int attribute truncates and saturates (as int(float)
    does) in both backends, where a plain C cast of 1e10 would be undefined."""
    sh = compile_cached("shader t(attribute int group = 0) { fe = color(float(group % 1000), "
                        "float(group / 1000000), float(group)); }")
    data = [1e10, -1e10, 2.7, -2.7, 2147483520.0, -3e9, 0.0, 5.0]
    smp = make_samples(8, seed=5, attributes={"group": data})
    want_int = np.repeat([2 ** 31 - 1, -2 ** 31, 2, -2, 2147483520, -2 ** 31, 0, 5], GROUP)
    want = run_interp(sh, smp)["fe"]
    np.testing.assert_array_equal(want[2], want_int)
    np.testing.assert_array_equal(want[0], np.fmod(want_int, 1000))
    for lanes in (1, 16):
        got = run_cl(sh, smp, lanes=lanes)["fe"]
        np.testing.assert_array_equal(got[:2], want[:2])
        assert rel_err(got[2], want[2]) <= RTOL


def test_optimised_interpretation_matches_unoptimised() -> None:
    smp = _cf_samples()
    for name, src in CONTROL_FLOW.items():
        sh = compile_cached(src)
        want = run_interp(sh, smp)
        spec = specialisation_for(sh, None, None)
        got = run_interp(sh, smp, body=sh.optimised_body(spec))
        for out in SLOTS:
            np.testing.assert_allclose(got[out], want[out], rtol=1e-12, atol=1e-12,
                                       err_msg=f"{name}.{out}")


def test_interactive_parameters_stay_kernel_arguments() -> None:
    sh = compile_cached(BRANCHES)
    ek = eval_kernel(sh, specialisation_for(sh, None, None), 16)
    names = [nm for _, nm, _ in ek.gen.iface.scalar_args]
    assert "p_pk" in names and not {"p_pf", "p_pi", "p_pc_x"} & set(names)
    smp = _cf_samples()
    want = run_interp(sh, smp, params={"pk": 3.5})
    got = run_cl(sh, smp, params={"pk": 3.5})
    assert rel_err(got["contribution"], want["contribution"]) <= RTOL
    assert not np.allclose(want["fe"], run_interp(sh, smp)["fe"])


def test_texture_named_by_a_string_parameter() -> None:
    sh = compile_cached('shader texp(string map = "ramp") { radiance = tex(map, u * 1.5 - 0.2); }')
    smp = _cf_samples()
    want = run_interp(sh, smp, textures=TEXTURES)
    for lanes in (1, 16):
        got = run_cl(sh, smp, lanes=lanes, textures=TEXTURES)
        assert rel_err(got["radiance"], want["radiance"]) <= RTOL


# ------------------------------------------------------------------ whole renders

SMOOTH = """
float wave(float x, float r) { return sin(5.0 * PI * x / r) ^ 2; }
shader smooth(float k = 2.0, color tint = color(1, 0.5, 0.25) [[ interactive ]])
{
    ft = wave(u, radius) * power / radius;
    color g = color(0.0);
    for (int i = 1; i <= 3; i++) g += tint * exp(-float(i) * sigma_t * v);
    fb = g * k;
    ff.g = 0.5 + 0.25 * cos_theta;
}
"""


def _scene():
    rng = np.random.default_rng(11)
    n = 6
    beams = beamsl.Beams(start=rng.uniform(-1, 1, (n, 3)), direction=rng.normal(size=(n, 3)),
                         length=rng.uniform(1.0, 3.0, n), radius=rng.uniform(0.1, 0.3, n),
                         power=rng.uniform(0.5, 2.0, (n, 3)))
    cam = beamsl.Camera(position=(0, 0, 5), look_at=(0, 0, 0), fov=40, width=16, height=16)
    med = beamsl.Medium(sigma_s=[0.2, 0.3, 0.4], sigma_a=[0.05, 0.05, 0.1], phase="hg", g=0.3)
    return beams, cam, med


@pytest.mark.parametrize("src", ["shader physical() { }", SMOOTH], ids=["physical", "smooth"])
def test_render_opencl_matches_interp(src: str) -> None:
    sh = compile_cached(src)
    beams, cam, med = _scene()
    ref = beamsl.render(sh, beams, cam, med, backend="interp").image
    assert ref.max() > 0
    for lanes in (1, 16):
        for spec in (True, False):
            img = beamsl.render(sh, beams, cam, med,
                                options=RenderOptions(lanes=lanes, specialise=spec)).image
            err = float(np.linalg.norm(img - ref) / np.linalg.norm(ref))
            assert err <= 1e-4, (lanes, spec, err)


FUSE_CASES = {
    "shader physical() { }": True,
    "shader tinted(color c = color(1, 0.5, 0.2)) { ft = c * power * beam_kernel(u, radius); }":
        True,
    "shader reads_fe() { ff = fe * inv_sin_theta; }": False,      # fe is read
    "shader halves_fb() { fb = fb * 0.5; }": False,               # fb is read and written
    "shader own_fe() { fe = color(exp(-0.1 * z)); }": False,      # fe is the shader's own
    "shader whole() { radiance = power * exp(-v); }": False,      # no product at all
}


@pytest.mark.parametrize("src", list(FUSE_CASES), ids=lambda s: s.split("(")[0][7:])
def test_fuse_merges_default_transmittances_only_where_nothing_else_sees_them(src: str) -> None:
    sh = compile_cached(src)
    text = body_text(sh.optimised_body(None, ("fuse",)))
    assert ("physical_transmittance()" in text) == FUSE_CASES[src], text
    fused = opencl_source(sh, medium=beamsl.Medium(sigma_s=[0.2, 0.3, 0.4]))
    plain = opencl_source(sh, medium=beamsl.Medium(sigma_s=[0.2, 0.3, 0.4]),
                             options=RenderOptions(specialise=False))
    if FUSE_CASES[src]:  # three exps for fb * fe, not six (each chord average adds two)
        assert fused.count("bsl_exp_v(") == plain.count("bsl_exp_v(") - 3
    beams, cam, med = _scene()
    ref = beamsl.render(sh, beams, cam, med, backend="interp").image
    img = beamsl.render(sh, beams, cam, med).image
    assert ref.max() > 0
    assert float(np.linalg.norm(img - ref) / np.linalg.norm(ref)) <= 1e-5


HOIST = """
shader jitter(float amount = 0.3 [[ interactive ]], attribute float seed = 0.25,
              color warm = color(1, 0.6, 0.3))
{
    float j = noise(float(beamID) * 0.37 + amount + seed);
    color tint = warm * color(0.5 + 0.5 * sin(j * 6.0), 0.5 + 0.5 * cos(j * 4.0), j);
    int k = int(floor(j * 7.0));
    float w = pow(radius, 0.5) * float(k + 1);
    float lane = sin(u * 3.0);                 // per pixel: stays
    float again = sin(radius);                 // assigned twice: stays
    again *= 2.0;
    float maybe = cos(radius);                 // assigned under a per-pixel condition: stays
    if (u > 0.5 * radius) maybe = 0.0;
    fb = tint * w * (1.0 + 0.1 * lane + 0.1 * again + 0.1 * maybe) * exp(-sigma_t * v);
}
"""


def test_per_beam_values_run_once_per_beam_in_a_prepass() -> None:
    sh = compile_cached(HOIST)
    body = sh.optimised_body(specialisation_for(sh, None, None))
    pre, _ = hoist_per_beam(body, value_rates(body))
    assert [st.name for st in pre] == ["j", "tint", "k", "w"]
    src = opencl_source(sh, medium=beamsl.Medium())
    render_src, prepass_src = src.split("__kernel void bsl_beam_prepass(")
    assert "bsl_noise1_s(" in prepass_src and "bsl_pow_s(" in prepass_src
    body = render_src[render_src.index("__kernel void bsl_render("):]
    assert "bsl_noise1" not in body and "bsl_pow_s(" not in body
    assert "bsl_beam_prepass" not in opencl_source(sh, options=RenderOptions(specialise=False))
    beams, cam, med = _scene()
    beams = beamsl.Beams(beams.start, beams.direction, beams.length, beams.radius, beams.power,
                         attributes={"seed": np.linspace(0.0, 2.0, len(beams.radius))})
    images = []
    for amount in (0.3, 1.7):
        ref = beamsl.render(sh, beams, cam, med, params={"amount": amount},
                            backend="interp").image
        for spec in (True, False):
            img = beamsl.render(sh, beams, cam, med, params={"amount": amount},
                                options=RenderOptions(specialise=spec)).image
            assert ref.max() > 0
            assert float(np.linalg.norm(img - ref) / np.linalg.norm(ref)) <= 1e-5, spec
        images.append(ref)
    assert not np.allclose(images[0], images[1])


def test_prepass_reads_textures_and_spline_knots() -> None:
    sh = compile_cached('shader texb(string map = "ramp", float k = 0.7 [[ interactive ]]) {\n'
                        '    float t = tex(map, fract(float(beamID) * 0.31 + k)).g;\n'
                        '    float s = spline("catmull-rom", t, 0.2, 0.4, 1.0, 0.7, 0.1);\n'
                        '    fb = color(t, s, 1.0) * exp(-sigma_t * v);\n}')
    assert "bsl_beam_prepass" in opencl_source(sh, medium=beamsl.Medium(), params={"map": "ramp"})
    beams, cam, med = _scene()
    ref = beamsl.render(sh, beams, cam, med, textures=TEXTURES, backend="interp").image
    img = beamsl.render(sh, beams, cam, med, textures=TEXTURES).image
    assert ref.max() > 0
    assert float(np.linalg.norm(img - ref) / np.linalg.norm(ref)) <= 1e-5


# ------------------------------------------------------------------ defined edges at run time

EDGE_INPUTS = np.array([-4.0, 0.0, -0.0, 2.0, -2.0, 1000.0, -1000.0, 88.5, 1e-6, -8.0, 0.5, 1.0,
                        -1.0, 3.0, 127.5, 7.0, np.nan, np.inf, -np.inf, 1e-3, 0.25, 0.75, -0.5,
                        2147483648.0, -2147483904.0, 1.5, 126.96, 3e9, -3e9, 0.1, 10.0, -10.0])
EDGE_EXPRS = [
    "sqrt(u)", "log(u)", "log2(u)", "log10(u)", "inversesqrt(u)", "acos(u)", "asin(u)",
    "exp(u)", "exp2(u)", "pow(u, 0.0)", "pow(u, 1.0 / 3.0)", "pow(u, 2.0)", "pow(u, -1.0)",
    "pow(0.0, u)", "pow(u, -2.0)", "u / (u * 0.0)", "1.0 / u", "u % 0.0", "fmod(u, 3.0)",
    "mod(u, -3.0)", "mod(u, u * 0.0)", "normalize(vector(u, 0, 1)).x", "normalize(vector(u, 0, 0)).x",
    "float(int(u))", "float(int(u * 1e30))", "smoothstep(u, u, 0.5)", "smoothstep(0.0, 1.0, u)",
    "atan2(u * 0.0, u * 0.0)", "atan2(u, -1.0)", "fract(u)", "floor(u)", "round(u)", "sign(u)",
    "isnan(u)", "isinf(u)", "isfinite(u)", "clamp(u, -1.0, 1.0)", "min(u, 0.0)", "max(u, 0.0)",
    "abs(u)", "step(0.5, u)", "mix(0.0, 1.0, u)", "tanh(u)", "atan(u)", "trunc(u)", "ceil(u)",
    "float(int(u) / (int(u) * 0))", "float(int(u) % 3)", "float(int(u) / -1)", "float(-int(u))",
    "float(abs(int(u)))", "float(int(u) * 2)", "float(int(u) + int(u))", "u > 0.5 ? 1.0 : 0.0",
    "float(bool(u))", "length(color(u, 1, 0))", "luminance(color(u))",
]


@pytest.mark.parametrize("lanes", [1, 16])
def test_division_by_a_per_beam_value_keeps_the_defined_edges(lanes: int) -> None:
    a = np.array([0.0, -0.0, 1.0, -3.5, 1e-30, 3e38, np.inf, -np.inf, np.nan, 7.0, 1e-38,
                  -2.0, 0.25, 5e-39, 1e20, -1e-20], dtype=np.float32)
    for b in [0.0, -0.0, 1e-39, -1e-45, 1.17549435e-38, 1e-30, 3.0, -0.1, 1e30, 3e38, np.inf,
              np.nan]:
        got = run_map(["math.cl"], "q = bsl_div_vs(a, bdiv); r = bsl_div_v(a, VF(bdiv));",
                      {"a": a}, ["q", "r"], lanes=lanes, form="v", params="const float bdiv",
                      param_values=[np.float32(b)])
        with np.errstate(all="ignore"):
            want = np.where(np.float32(b) == 0, np.float32(0), a / np.float32(b))
        same = np.isnan(got["q"]) == np.isnan(want)
        assert same.all(), (b, got["q"], want)
        ok = ~np.isnan(want)
        # within 2 ulp (one subnormal step, 1.4e-45, where the quotient is subnormal)
        np.testing.assert_allclose(got["q"][ok], want[ok], rtol=2.4e-7, atol=3e-45,
                                   err_msg=str(b))
        assert np.array_equal(np.isnan(got["r"]), np.isnan(want)), b


def test_defined_edges_at_run_time() -> None:
    # every expression runs twice, on beams holding the first and second half of the inputs
    order = [e for i in range(0, len(EDGE_EXPRS), len(SLOTS))
             for e in EDGE_EXPRS[i:i + len(SLOTS)] * 2]
    sh = beamsl.compile(batch_source(order), disabled_warnings=["ALL"])
    smp = batch_samples(len(order))
    smp.sample["u"] = np.resize(EDGE_INPUTS.astype(np.float32).astype(np.float64), smp.n)
    want = run_interp(sh, smp)
    for lanes in (1, 16):
        got = run_cl(sh, smp, lanes=lanes, specialise=False)
        for k, e in enumerate(order):
            err = rel_err(batch_values(got, k), batch_values(want, k))
            assert err <= RTOL, (lanes, e, batch_values(got, k)[0], batch_values(want, k)[0])
