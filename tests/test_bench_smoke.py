"""A toy-sized run of benchmarks/bench.py: every row and peer is there, with finite
numbers, and the independent Equation 3 implementations agree with beamsl's error."""
from __future__ import annotations

import json
import math
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from benchmarks.bench import PLANS

ROOT = Path(__file__).resolve().parent.parent
needs_gcc = pytest.mark.skipif(shutil.which("gcc") is None, reason="the C peer needs gcc")


def _finite_positive(x: object) -> bool:
    return isinstance(x, (int, float)) and math.isfinite(x) and x > 0


@needs_gcc
def test_smoke_run_reports_every_row_and_peer(tmp_path: Path) -> None:
    out_json, out_md, out_png = tmp_path / "b.json", tmp_path / "b.md", tmp_path / "b.png"
    env = dict(os.environ, BEAMSL_BENCH_CACHE=str(tmp_path / "cache"))
    cmd = [sys.executable, "-m", "benchmarks.bench", "--plan", "smoke", "--json", str(out_json),
           "--markdown", str(out_md)]
    try:
        import matplotlib  # noqa: F401
        cmd += ["--plot", str(out_png)]
    except ImportError:
        out_png = None
    proc = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=400)
    assert proc.returncode == 0, proc.stderr[-3000:]
    data = json.loads(out_json.read_text())
    plan = PLANS["smoke"]
    rows = data["rows"]
    assert [(r["config"]["scene"], r["config"]["count"]) for r in rows] == \
        [(c.scene, c.count) for c in plan.configs]
    for r in rows:
        scene, t = r["config"]["scene"], r["beamsl"]
        assert all(_finite_positive(t[k]) for k in ("total", "bin", "kernel")), r
        assert t["bin"] + t["kernel"] <= t["total"] * 1.001
        assert t["pairs"] > 0 and t["repeats"] >= 1
        assert _finite_positive(r["unopt_s"])
        if scene in ("spot", "curved"):
            assert 0.0 < r["error"] < 0.5
        if scene in ("spot", "dense"):
            assert _finite_positive(r["handc_s"]) and _finite_positive(r["handc_ratio"])
            assert 0 < r["handc_bin_s"] < r["handc_s"]
            # the C peer renders beamsl's image, clipped chords included
            assert r["handc_rel_l2"] < 1e-3
            assert 0 < r["hits"] <= r["handc_lanes"]
            assert r["beamsl_lanes_source"] in ("stats", "host model")
            assert 0 < r["hits"] <= r["beamsl_lanes"]
            assert r["max_rss_mb"] > 0
        if scene == "spot":
            # NumPy, hand C and beamsl are three implementations of the same estimate
            assert r["numpy_error"] == pytest.approx(r["error"], rel=1e-3)
            assert r["handc_error"] == pytest.approx(r["error"], rel=1e-3)
            assert r["march_error"] <= r["error"] and r["march_steps"] >= 8
            assert _finite_positive(r["march_s"])
            curve = {s: e for s, e, _ in data["march"]["64x36"]}
            below = [s for s in curve if s < r["march_steps"]]
            assert below and curve[max(below)] > r["error"]  # any fewer steps: not enough
        else:
            assert r["numpy_s"] is None and r["march_steps"] is None
    kernels = {c["kernel"] for c in data["cold"]}
    assert {"spot optimised", "spot unoptimised", "curved optimised",
            "dense optimised"} <= kernels
    first, second = data["startup"]
    assert _finite_positive(first["wall_s"]) and _finite_positive(second["wall_s"])
    assert second["build_s"] < first["build_s"]  # the second process hit PoCL's cache
    assert data["vectors"] and all("zmm" in v or "note" in v for v in data["vectors"])
    ablation = {(a["shader"], a["variant"]): a for a in data["ablation"]}
    assert len(ablation) == 5
    assert all(_finite_positive(a["kernel_s"]) and _finite_positive(a["kernel_ratio"])
               for a in ablation.values())
    assert ablation[("physical", "all passes")]["kernel_ratio"] == 1.0
    assert "What each render pass buys" in out_md.read_text()
    edit = data["edit"]
    assert _finite_positive(edit["wall_s"]) and edit["repeats"] == plan.edit_repeats
    (acc,) = data["accuracy"]
    assert acc["count"] == plan.accuracy[2][0] and 0.0 < acc["error"] < 0.5
    text = out_md.read_text()
    assert text.count("\n| spot |") == 2 and "\n| curved |" in text and "\n| dense |" in text
    assert "Targets:" in text and "Warm start-up" in text
    assert "edit loop" in text and "automatic radius" in text
    if out_png is not None:
        assert out_png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
