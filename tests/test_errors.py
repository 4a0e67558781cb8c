"""CompileError is a BeamslError: ``except beamsl.BeamslError`` catches shader errors too,
with the first error's place and text, while the CLI still prints every diagnostic."""
from __future__ import annotations

import pickle
from pathlib import Path

import pytest

import beamsl
from beamsl.cli import main

BAD = "shader s() {\n    fb = nope;\n    fb = 2 * alsonope;\n}\n"


def test_except_beamsl_error_catches_a_shader_error(tmp_path: Path) -> None:
    path = tmp_path / "bad.bsl"
    path.write_text(BAD)
    with pytest.raises(beamsl.BeamslError) as e:
        beamsl.compile(path)
    err = e.value
    assert isinstance(err, beamsl.CompileError) and len(err.diagnostics) >= 2
    first = err.diagnostics[0]
    assert err.where == f"{path}:{first.span.line}:{first.span.col}"
    assert err.message.startswith(first.message) and "more error" in err.message
    text = str(err)  # every diagnostic, with the source line and a caret
    assert text == err.format() and text.count("error[") == len(err.diagnostics)
    assert "    fb = nope;" in text and "^" in text
    back = pickle.loads(pickle.dumps(err))
    assert (back.where, back.message, str(back)) == (err.where, err.message, text)
    plain = pickle.loads(pickle.dumps(beamsl.BeamslError("bad value", "scene.json: camera.fov")))
    assert (plain.where, plain.message) == ("scene.json: camera.fov", "bad value")


def test_the_cli_still_prints_each_diagnostic(tmp_path: Path,
                                              capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "bad.bsl"
    path.write_text(BAD)
    for command in (["check", str(path)], ["compile", str(path)], ["info", str(path)]):
        assert main(command) == 1
        err = capsys.readouterr().err
        assert f"{path}:2:" in err and f"{path}:3:" in err and "^" in err
        assert "beamslc: error" not in err and "more error" not in err
