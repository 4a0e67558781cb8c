"""For loops near the int32 limits: the checker's trip count, the interpreter and the
generated kernel agree, and no loop can overflow its counter and hang a render.

A loop runs its checked trip count with the counter taking start + k * step exactly; the
kernel forms that value in uint, so even the step that ends the loop cannot wrap.  The
render runs in a subprocess with a timeout, so a hang fails the test instead of stalling
the suite.
"""
from __future__ import annotations

import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import beamsl
from beamsl.base.diagnostics import CompileError
from beamsl.lang import ast as A

INT_MIN, INT_MAX = -(2 ** 31), 2 ** 31 - 1

# (start, comparison, bound, step operator, step): all accepted, every one at an edge
LOOPS = [
    (2147483640, "<", 2147483647, "+=", 100),         # the next value is past INT_MAX
    (2147483640, "<=", 2147483647, "+=", 1),          # i <= INT_MAX holds for every int
    (0, "<", 2147483647, "+=", 1073741824),           # step 2^30
    (-2147483648, "<=", 2147483647, "+=", 1073741824),
    (-2147483640, ">=", -2147483648, "-=", 1),        # down to INT_MIN
    (-2147483600, ">", -2147483648, "-=", 100),
    (2147483647, ">", -2147483648, "-=", 1073741824),
    (-2147483648, "<", 2147483647, "-=", -2147483648),  # minus INT_MIN: a step of 2^31
    (2147483647, "!=", -2147483647, "-=", 2147483647),
]


def _lit(x: int) -> str:
    return str(x) if x >= 0 else f"({x})"


def _header(start: int, op: str, bound: int, step_op: str, step: int) -> str:
    return f"for (int i = {_lit(start)}; i {op} {_lit(bound)}; i {step_op} {_lit(step)})"


def _values(start: int, op: str, bound: int, step_op: str, step: int) -> list[int]:
    """The counter's values, stepping with exact integers (the oracle)."""
    inc = step if step_op == "+=" else -step
    test = {"<": int.__lt__, "<=": int.__le__, ">": int.__gt__, ">=": int.__ge__,
            "!=": int.__ne__}[op]
    out, i = [], start
    while test(i, bound):
        assert INT_MIN <= i <= INT_MAX and len(out) < 100
        out.append(i)
        i += inc
    return out


def _for_loops(shader: beamsl.Shader) -> list[A.For]:
    return [n for n in A.walk(shader.decl.body) if isinstance(n, A.For)]


@pytest.mark.parametrize("loop", LOOPS, ids=lambda lp: _header(*lp)[5:-1])
def test_trip_count_at_the_int_limits(loop: tuple) -> None:
    sh = beamsl.compile(f"shader t() {{ {_header(*loop)} ft += color(1); }}")
    (st,) = _for_loops(sh)
    want = _values(*loop)
    assert st.trip_count == len(want) >= 1


REJECTED = [
    # (loop header, code, message fragment, column of the error)
    ("for (int i = 0; i < 2.5; i++)", "E112", "loop bound must be an int, not float", 21),
    ("for (int i = 0; i < 4; i += 1.5)", "E112", "loop step must be an int, not float", 29),
    ("for (int i = 0; i < 4; i += true)", "E112", "loop step must be an int, not bool", 29),
    ("for (int i = 2147483647; i <= 2147483647; i--)", "E113", "never ends", 1),
    # wrapping would reach the bound; the exact counter never does
    ("for (int i = 2147483647; i != -2147483647; i += 2)", "E113", "never ends", 1),
    ("for (int i = -2147483648; i <= 2147483647; i++)", "E113", "4294967296 iterations", 1),
]


@pytest.mark.parametrize("header,code,fragment,col", REJECTED, ids=lambda x: str(x)[:40])
def test_rejected_loops_name_the_reason(header: str, code: str, fragment: str,
                                        col: int) -> None:
    with pytest.raises(CompileError) as exc:
        beamsl.compile(f"{header} ft += color(1);".join(["shader t() {\n", "\n}"]))
    (d,) = exc.value.diagnostics
    assert (d.code, d.span.line, d.span.col) == (code, 2, col), d
    assert fragment in d.message, d.message


def test_a_long_step_count_is_exact() -> None:
    """0, 1073741823, 2147483646: three values, the fourth would pass INT_MAX."""
    sh = beamsl.compile("shader t() { for (int i = 0; i < 2147483647; i += 1073741823) "
                        "ft += color(1); }")
    assert _for_loops(sh)[0].trip_count == 3


# one loop per beam, chosen by beamID; radiance = (trip count, sum of i % 997, beamID + 1)
BRANCHES = "\n    else ".join(
    f"if (beamID == {k}) {{ {_header(*lp)} {{ n += 1; s += i % 997; }} }}"
    for k, lp in enumerate(LOOPS))
SHADER = f"""shader loops()
{{
    int n = 0;
    int s = 0;
    {BRANCHES}
    radiance = color(float(n), float(s), float(beamID + 1));
}}
"""
CAMERA = beamsl.Camera(position=(0, 0, 4), look_at=(0, 0, 0), fov=40, width=96, height=24)


def _beams() -> beamsl.Beams:
    k = len(LOOPS)
    x = (np.arange(k) - (k - 1) / 2) * 0.7
    return beamsl.Beams(start=np.stack([x, np.full(k, -0.5), np.zeros(k)], 1),
                        direction=np.tile([0.0, 1.0, 0.0], (k, 1)), length=np.ones(k),
                        radius=np.full(k, 0.2), power=np.ones((k, 3)))


def render_kernel(out: str) -> None:
    """The OpenCL render, saved to ``out`` (run in a subprocess by the test below)."""
    sh = beamsl.compile(SHADER)
    np.save(out, beamsl.render(sh, _beams(), CAMERA, options=beamsl.RenderOptions(tile=16)
                               ).image)


def test_kernel_and_interpreter_run_the_edge_loops_alike(tmp_path: Path) -> None:
    out = tmp_path / "kernel.npy"
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(
        [str(Path(__file__).parent), os.environ.get("PYTHONPATH", "")]))
    try:
        subprocess.run([sys.executable, "-c", "import sys, test_loops; "
                        "test_loops.render_kernel(sys.argv[1])", str(out)],
                       env=env, check=True, timeout=60, capture_output=True)
    except subprocess.TimeoutExpired:
        pytest.fail("the kernel render did not finish in 60 s: a loop hangs")
    got = np.load(out).astype(np.float64)
    want = beamsl.render(beamsl.compile(SHADER), _beams(), CAMERA, backend="interp").image
    assert set(np.unique(got[..., 2])) == set(range(len(LOOPS) + 1))  # beams never overlap
    for k, lp in enumerate(LOOPS):
        vals = _values(*lp)
        expect = [len(vals), sum(int(math.fmod(v, 997)) for v in vals), k + 1]
        both = (got[..., 2] == k + 1) & (want[..., 2] == k + 1)
        assert both.sum() >= 3, k
        np.testing.assert_array_equal(got[both], np.broadcast_to(expect, got[both].shape))
        np.testing.assert_array_equal(want[both], got[both])
