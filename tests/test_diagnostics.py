"""Golden diagnostics: each folder of tests/diagnostics holds ``input.bsl`` (and any files it
includes), optionally ``args.txt`` (extra ``beamslc check`` arguments), and
``expected.txt``: the exact stderr of ``beamslc check [args] input.bsl`` run inside the
folder.  ``BEAMSL_REGEN=1`` rewrites the expected files from the current output.
"""
from __future__ import annotations

import contextlib
import io
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from beamsl.cli import main

HERE = Path(__file__).resolve().parent / "diagnostics"
CASES = sorted(p.name for p in HERE.iterdir() if (p / "input.bsl").exists())
REGEN = os.environ.get("BEAMSL_REGEN") == "1"


def _args(case: Path) -> list[str]:
    f = case / "args.txt"
    return f.read_text().split() if f.exists() else []


def run_check(case: Path, extra: list[str] = ()) -> tuple[int, str, str]:
    """``beamslc check`` in-process, inside ``case``: (status, stdout, stderr)."""
    out, err = io.StringIO(), io.StringIO()
    cwd = os.getcwd()
    os.chdir(case)
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            status = main(["check", *_args(case), *extra, "input.bsl"])
    finally:
        os.chdir(cwd)
    return status, out.getvalue(), err.getvalue()


def test_enough_golden_cases() -> None:
    assert len(CASES) >= 15


@pytest.mark.parametrize("name", CASES)
def test_golden_diagnostics(name: str) -> None:
    case = HERE / name
    status, out, err = run_check(case)
    expected = case / "expected.txt"
    if REGEN:
        expected.write_text(err)
    want = expected.read_text()
    assert err == want
    assert out == ""
    assert status == (1 if "error[" in want else 0)
    assert err.strip(), "every golden case says something"
    assert "Traceback" not in err


def test_command_line_gives_the_same_text() -> None:
    case = HERE / "several_errors"
    env = dict(os.environ, PYTHONPATH=str(HERE.parent.parent))
    proc = subprocess.run([sys.executable, "-m", "beamsl.cli", "check", "input.bsl"], cwd=case,
                          capture_output=True, text=True, env=env, timeout=120)
    assert proc.returncode == 1
    assert proc.stderr == (case / "expected.txt").read_text()


def test_json_diagnostics() -> None:
    status, out, err = run_check(HERE / "several_errors", ["--json"])
    assert status == 1 and err == ""
    diags = json.loads(out)
    assert [d["code"] for d in diags] == ["E100", "E104", "E108", "E101", "E111", "E107"]
    assert all(d["severity"] == "error" for d in diags)
    first = diags[0]
    assert first["message"] == "unknown name 'missing'"
    assert first["span"] == {"file": "input.bsl", "line": 3, "col": 16, "end_line": 3,
                             "end_col": 23}
    assert diags[2]["notes"] == [{"message": "declared here",
                                  "span": {"file": "input.bsl", "line": 6, "col": 10,
                                           "end_line": 6, "end_col": 23}}]
    assert diags[3]["notes"] == [{"message": "did you mean 'helper'?", "span": None}]


def test_json_warnings_and_clean_files() -> None:
    status, out, _ = run_check(HERE / "warnings", ["--json"])
    assert status == 0
    assert sorted(d["code"] for d in json.loads(out)) == ["W001", "W002", "W004", "W007"]
    assert {d["severity"] for d in json.loads(out)} == {"warning"}
    status, out, _ = run_check(HERE / "warnings", ["--json", "-Wall"])  # gcc: every warning
    assert status == 0 and sorted(d["code"] for d in json.loads(out)) == ["W001", "W002",
                                                                          "W004", "W007"]
    status, out, _ = run_check(HERE / "warnings", ["--json", "-Wno-W002", "-Wno-w007"])
    assert status == 0 and sorted(d["code"] for d in json.loads(out)) == ["W001", "W004"]
    status, out, _ = run_check(HERE / "warnings", ["--json", "-w"])
    assert status == 0 and json.loads(out) == []
