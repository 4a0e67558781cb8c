"""The fuzz suite in CI: a fixed, derandomised set of mutated shaders, scene files, beam
files and command lines (tests/fuzzing.py), each driven through the API or the CLI, must
give no bug: no traceback, no hang, no "beamsl bug" message, no refusal that fails to name
the file and the key or line.  The long run (tools/fuzz_long.py) covers >= 100 000 inputs.

The inputs are fixed by their ids and start from the stable corpus (stdlib, examples,
tests/diagnostics), so the set only changes when those or tests/fuzzing.py change.  Each
input has a time limit (tests/fuzzing.py SOFT_TIMEOUT_S / HARD_TIMEOUT_S), so the whole
plan is bounded; it takes about a minute on 2 shared cores.
"""
from __future__ import annotations

from pathlib import Path

import pytest

import fuzzing
from fuzzing import CaseId, Outcome, Probe, location_problem, run_plan, summarise

# inputs per (kind, seed); seeds 0..SEEDS-1 of each.  "+cl" renders through OpenCL,
# "cli+proc" runs the real beamslc executable, "scene+lights" mutates the scenes with lights
# and occluders, "scene+generators" those whose beams come from generator shaders,
# "scene+shot" the shot example (textures, surface photons, automatic radii), "shader+loop" is a valid shader with a loop at the int32 limits that the
# kernel and the interpreter must agree on (and not hang).
SEEDS = 4
PER_SEED = {"shader": 25, "scene": 35, "beams": 35, "cli": 20,
            "shader+cl": 1, "scene+cl": 1, "cli+proc": 1, "shader+loop": 1, "scene+lights": 8,
            "scene+generators": 8, "scene+shot": 3}
# (kind, seed) whose inputs hit a bug not fixed yet: xfail(strict) naming the bug, so the
# fix that lands turns them into failures to be unmarked.
KNOWN: dict[tuple[str, int], str] = {}
# Inputs of the long run (docs/fuzz.md) that found bugs and need no test-module shader (so
# they stay the same inputs): fixed ones must stay fixed; None, or the open bug's xfail reason.
REGRESSIONS: dict[CaseId, str | None] = {
    CaseId("beams", 1, 24510): None,   # NotImplementedError from np.load (zip version 10.9)
    CaseId("scene", 1, 12109): None,   # "beams": "/" (a folder)
    CaseId("scene", 1, 17825): None,   # texture '/proc/self/mem' named as /proc/<pid>/mem
    CaseId("scene+generators", 1, 1747): None,  # no live particle: reshape of an empty array
    CaseId("scene+shot", 1, 1723): None,  # surfaces.photons.k = 1000.0 refused, naming no file
}


def _plan() -> list[CaseId]:
    return [CaseId(kind, seed, i) for kind, n in PER_SEED.items()
            for seed in range(SEEDS) for i in range(n)] + list(REGRESSIONS)


@pytest.fixture(scope="module")
def outcomes(tmp_path_factory: pytest.TempPathFactory) -> list[Outcome]:
    keep = tmp_path_factory.mktemp("fuzz-bugs")
    outs = run_plan(_plan(), jobs=1, keep=keep, corpus="stable")
    summary = summarise(outs)
    print("\n" + fuzzing.one_line(summary) + f"; bug inputs in {keep}")
    return outs


def _params() -> list:
    out = []
    for kind in PER_SEED:
        for seed in range(SEEDS):
            reason = KNOWN.get((kind, seed))
            marks = [pytest.mark.xfail(strict=True, reason=reason)] if reason else []
            out.append(pytest.param(kind, seed, marks=marks, id=f"{kind}-{seed}"))
    return out


@pytest.mark.parametrize("kind,seed", _params())
def test_fuzz(outcomes: list[Outcome], kind: str, seed: int) -> None:
    mine = [o for o in outcomes if o.kind == kind and o.seed == seed
            and o.index < PER_SEED[kind]]
    assert len(mine) == PER_SEED[kind]
    s = summarise(mine)
    line = fuzzing.one_line(s)
    print(line)
    bugs = [f"{o.case}: {o.bug}: {o.detail[:300]!r} (rerun: .venv/bin/python tests/fuzzing.py "
            f"repro {o.kind} {o.seed} {o.index})" for o in mine if o.status == "bug"]
    assert not bugs, line + "\n" + "\n".join(bugs)


@pytest.mark.parametrize("cid", [
    pytest.param(c, id=str(c).replace("/", "-"),
                 marks=[pytest.mark.xfail(strict=True, reason=r)] if r else [])
    for c, r in REGRESSIONS.items()])
def test_long_run_regressions(outcomes: list[Outcome], cid: CaseId) -> None:
    (o,) = [o for o in outcomes if o.case == str(cid)]
    assert o.status != "bug", f"{o.case}: {o.bug}: {o.detail[:300]!r}"


def test_fuzz_plan_covers_every_outcome(outcomes: list[Outcome]) -> None:
    """The CI inputs are not all refused at the door: each kind has accepted and refused
    inputs, so the drivers reach the renderer as well as the validators."""
    s = summarise(outcomes)
    print(fuzzing.one_line(s))
    assert s["total"] == len(_plan())
    for kind in ("shader", "scene", "beams", "cli"):
        k = s["per_kind"][kind]
        # a sampling floor, not a bound: the shader kind's share moves with the pool of
        # example files it mutates (9 of its 100 inputs were accepted with figure7's added)
        assert k["ok"] >= 0.08 * k["inputs"] and k["refusal"] >= 0.1 * k["inputs"], (kind, k)


def test_cases_are_reproducible(tmp_path: Path) -> None:
    """A case is rebuilt from its id alone: the same files, the same mutations."""
    for kind in ("shader", "scene", "beams", "cli"):
        cid = CaseId(kind, 7, 3)
        for side in "ab":
            (tmp_path / side / kind).mkdir(parents=True)
        a = fuzzing.GENERATORS[kind](cid, tmp_path / "a" / kind)
        b = fuzzing.GENERATORS[kind](cid, tmp_path / "b" / kind)
        norm = [[n.replace(str(tmp_path / side), "") for n in p.notes]
                for side, p in (("a", a), ("b", b))]
        assert norm[0] == norm[1] and norm[0]
        files_a = sorted(p.relative_to(tmp_path / "a") for p in (tmp_path / "a").rglob("*"))
        files_b = sorted(p.relative_to(tmp_path / "b") for p in (tmp_path / "b").rglob("*"))
        assert files_a == files_b
        for f in files_a:
            fa, fb = tmp_path / "a" / f, tmp_path / "b" / f
            if fa.is_file():
                assert fa.read_bytes() == fb.read_bytes(), f


def test_harness_reports_each_kind_of_bug(tmp_path: Path) -> None:
    """Known faults of every class (tests/fuzzing.py gen_selftest) come back as bugs, a
    located refusal as a refusal; a hang in C and a dead worker cost one input each."""
    plan = [CaseId("selftest", 0, i) for i in range(9)]
    outs = {o.index: o for o in run_plan(plan, soft_s=1.0, hard_s=4.0, keep=tmp_path)}
    assert [outs[i].status for i in range(9)] == ["ok", "refusal"] + ["bug"] * 7
    assert outs[2].bug.startswith("KeyError at tests/fuzzing.py")
    assert outs[3].bug.startswith("refusal names no input file")
    assert outs[4].bug == "'beamsl bug' message"
    assert outs[5].bug == "hang" and outs[6].bug == "hang"
    assert outs[7].bug == "worker died (exit status 9)"
    assert outs[8].bug.startswith("refusal names no key or line")
    saved = sorted(p.parent.name for p in tmp_path.rglob("case.json"))
    assert saved == [f"selftest-0-{i}" for i in range(2, 9)]


def test_location_rule() -> None:
    probe = Probe([], {"scene.json", "/x"}, {"count"}, lambda: None, main="/x/scene.json")
    assert location_problem("/x/scene.json: 'count' must be >= 1", probe) is None
    assert location_problem("/x/scene.json:3:7: invalid JSON", probe) is None
    assert location_problem("camera: 'count' must be >= 1", probe).startswith(
        "refusal names no input file")
    assert location_problem("/x/scene.json: bad value", probe).startswith(
        "refusal names no key or line")
    assert location_problem("/x/ramp.png: texture file not found", probe) is None


def test_injection_oracle_sees_a_closed_comment() -> None:
    """The comparison behind the injection check: C that differs only inside comments
    compares equal; a name that ends a comment or a line comment does not."""
    plain = "/* from 'a.bsl' */\nint x; // a.bsl:3\nfloat y;\n"
    assert fuzzing._strip_c(plain) == fuzzing._strip_c(plain.replace("a.bsl", "b c.bsl"))
    assert fuzzing._strip_c(plain) != fuzzing._strip_c(plain.replace("a.bsl", "d*/ int z; /*"))
    assert fuzzing._strip_c(plain) != fuzzing._strip_c(plain.replace("a.bsl", "a\n#define y 1\n"))
