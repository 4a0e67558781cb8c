"""A shader kind is one table entry: a toy second kind, declared here and nowhere in
beamsl, parses under its own keyword, checks with the checker's usual diagnostics, folds,
runs in the interpreter and generates its render kernel."""
from __future__ import annotations

import numpy as np
import pytest

import beamsl
from beamsl.base.diagnostics import CompileError
from beamsl.compiler.optimise import PASSES, Specialisation
from beamsl.lang import ast as A
from beamsl.lang.interp import Interpreter
from beamsl.lang.shader_kinds import SHADER_KINDS, GlobalVar, OutputVar, ShaderKind
from beamsl.lang.types import Rate, Type

TOY = ShaderKind(
    "glowworm",
    globals=(GlobalVar("u", Type.FLOAT, Rate.SAMPLE, "distance to the beam axis"),
             GlobalVar("glow", Type.FLOAT, Rate.SCENE, "the scene's glow")),
    outputs=(OutputVar("tint", Type.COLOR, "colour", None),
             OutputVar("mask", Type.FLOAT, "coverage", None),
             OutputVar("whole", Type.COLOR, "replaces tint*mask", None)),
    runner="render", factors=("tint", "mask"), override="whole")

TOY_SOURCE = "glowworm g(float k = 1) { tint = color(u * k, glow, 1); mask = 0.5; }"


@pytest.fixture
def toy(monkeypatch: pytest.MonkeyPatch) -> ShaderKind:
    monkeypatch.setitem(SHADER_KINDS, TOY.name, TOY)
    return TOY


def _codes(src: str) -> list[tuple[str, str]]:
    with pytest.raises(CompileError) as exc:
        beamsl.compile(src)
    return [(d.code, d.message) for d in exc.value.diagnostics]


def test_a_toy_kind_compiles_under_its_own_keyword_and_prelude(toy: ShaderKind) -> None:
    sh = beamsl.compile(TOY_SOURCE)
    assert sh.result.kind is toy and sh.decl.kind == "glowworm"
    # its prelude (none), not the beam kind's: the stdlib's physical_* are not there
    assert not any(f.endswith("physical.bsl") for f in sh.program.files)
    info = sh.info()
    assert info["kind"] == "glowworm" and info["globals"] == ["glow", "u"]
    assert info["outputs_defined"] == ["mask", "tint"] and info["writes_whole"] is False
    assert "writes_radiance" not in info and info["outputs_physical"] == []
    assert sh.params[0].name == "k"


def test_the_checker_knows_only_the_kinds_own_names(toy: ShaderKind) -> None:
    assert _codes("glowworm g() { ft = color(1); }") == [("E100", "unknown name 'ft'")]
    assert _codes("glowworm g() { tint = color(v); }") == [("E100", "unknown name 'v'")]
    assert _codes("shader s() { tint = color(1); }") == [("E100", "unknown name 'tint'")]
    assert _codes("glowworm g() { tint = color(physical_ft()); }")[0][0] == "E101"
    assert _codes("glowworm g() { return 1; }") == [
        ("E117", "a shader body returns no value (assign to tint, mask or whole instead)")]
    assert _codes("glowworm g() { glow = 2; }")[0] == ("E108", "cannot assign to global 'glow'")
    sh = beamsl.compile("glowworm g() { whole = color(u); tint = color(2); }")
    assert [(d.code, d.message) for d in sh.warnings] == [
        ("W007", "whole is written, so the product tint*mask is not used (tint assigned)")]


def test_without_the_entry_the_keyword_is_unknown() -> None:
    assert "glowworm" not in SHADER_KINDS
    with pytest.raises(CompileError):
        beamsl.compile(TOY_SOURCE)


def test_a_toy_shader_folds_and_runs_in_the_interpreter(toy: ShaderKind) -> None:
    sh = beamsl.compile(TOY_SOURCE)
    body = sh.optimised_body(Specialisation(params={"k": 2.0}, scene={"glow": 3.0}), PASSES)
    names = {n.id for n in A.walk(body) if isinstance(n, A.Name)}
    assert "glow" not in names and "k" not in names  # baked in and folded
    literals = [n.value for n in A.walk(body) if isinstance(n, A.Literal)]
    assert 3.0 in literals and 0.5 in literals

    u = np.array([0.25, 0.5, 1.0])
    out = Interpreter(sh.program, {"k": 2.0}).run({"u": u, "glow": 3.0}, u.size)
    np.testing.assert_array_equal(out["tint"], [2 * u, [3.0] * 3, [1.0] * 3])
    np.testing.assert_array_equal(out["mask"], [0.5] * 3)
    np.testing.assert_array_equal(out["whole"], np.zeros((3, 3)))
    np.testing.assert_array_equal(out["contribution"], out["tint"] * out["mask"])

    over = beamsl.compile("glowworm g() { whole = color(u, 1, 2); mask = 9; }")
    got = Interpreter(over.program).run({"u": u, "glow": 0.0}, u.size)
    np.testing.assert_array_equal(got["contribution"], [u, [1.0] * 3, [2.0] * 3])


def test_a_toy_shaders_render_kernel_declares_its_outputs_and_result(toy: ShaderKind) -> None:
    src = beamsl.compile(TOY_SOURCE).kernel(None).source
    assert "vfloat o_tint_r = VF(0.0f), o_tint_g = VF(0.0f), o_tint_b = VF(0.0f);" in src
    assert "vfloat o_mask = VF(0.0f);" in src and "o_ft_r" not in src
    assert "const vfloat c_r = (o_tint_r * o_mask);" in src
    assert "const float g_glow" in src  # a scene global the kernel is passed
    over = beamsl.compile("glowworm g() { whole = color(u); }").kernel(None).source
    assert "const vfloat c_g = o_whole_g;" in over
