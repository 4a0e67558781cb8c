"""The long fuzz run (not in CI): >= 100 000 inputs through tests/fuzzing.py, with the counts
written to a Markdown report and every input that hit a bug saved for reproduction.

    .venv/bin/python tools/fuzz_long.py --count 100000 --seed 1 --jobs 2 --out docs/fuzz.md

Inputs cycle through the kinds (shader, scene, beams, cli); every ``--opencl-every``-th
input of a kind renders through OpenCL instead of the interpreter, every ``--proc-every``-th
CLI input runs the real ``beamslc`` executable in a subprocess, and every
``--loop-every``-th shader input is a valid shader with a loop at the int32 limits, rendered
through OpenCL (where an overflowing counter would hang the kernel).  Bug
inputs go to ``--bugs`` (one folder per bug class, each case with its files and a
``case.json`` naming the command that reruns it).  After fixes, ``--recheck`` reruns just
those inputs and adds their state to the report:

    .venv/bin/python tools/fuzz_long.py --recheck --bugs out/fuzz-bugs --out docs/fuzz.md
"""
from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import subprocess
import sys
import time
from collections import Counter, defaultdict
from pathlib import Path
from typing import Sequence

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tests"))

import fuzzing  # noqa: E402
from fuzzing import KINDS, CaseId, Outcome  # noqa: E402


def plan(count: int, seed: int, opencl_every: int, proc_every: int,
         loop_every: int, kinds: Sequence[str] = KINDS) -> list[CaseId]:
    out = []
    for i in range(count):
        kind = kinds[i % len(kinds)]
        turn = i // len(kinds)
        if opencl_every and turn % opencl_every == opencl_every - 1:
            kind += "+cl"
        elif kind == "cli" and proc_every and turn % proc_every == proc_every // 2:
            kind = "cli+proc"
        elif kind == "shader" and loop_every and turn % loop_every == loop_every // 2:
            kind = "shader+loop"
        out.append(CaseId(kind, seed, i))
    return out


class Tally:
    """Counts kept as outcomes arrive (details only for bugs, so memory stays small)."""

    def __init__(self) -> None:
        self.kinds: dict[str, Counter] = defaultdict(Counter)
        self.bugs: dict[str, list[Outcome]] = defaultdict(list)
        self.confirmed: dict[str, int] = {}   # bug class -> inputs that were bugs again
        self.slowest: list[Outcome] = []
        self.seconds: dict[str, list[float]] = defaultdict(list)
        self.n = 0

    def add(self, o: Outcome) -> None:
        self.n += 1
        self.kinds[o.kind]["inputs"] += 1
        self.kinds[o.kind][o.status] += 1
        self.seconds[o.kind].append(o.seconds)
        if o.status == "bug":
            self.bugs[o.bug or "?"].append(o)
        else:
            o.detail, o.notes = o.detail[:200], []
        self.slowest = sorted(self.slowest + [o], key=lambda x: -x.seconds)[:5]

    def line(self) -> str:
        tot = Counter()
        for c in self.kinds.values():
            tot.update(c)
        return (f"{self.n} inputs: {tot['ok']} ok, {tot['refusal']} refused, {tot['bug']} bugs "
                f"in {len(self.bugs)} classes")


def _cell(text: str, n: int = 160) -> str:
    text = " ".join(str(text).split())
    text = text if len(text) <= n else text[:n] + "..."
    return text.replace("|", "\\|").replace("`", "'")


def _median(xs: list[float]) -> float:
    xs = sorted(xs)
    return xs[len(xs) // 2] if xs else 0.0


def confirm(t: Tally, jobs: int, keep: Path) -> None:
    """Run every bug input once more: a class's count of inputs that were bugs again (a
    hang on a loaded machine may not be one on the second try)."""
    cases = sorted(CaseId(o.kind, o.seed, o.index) for items in t.bugs.values() for o in items)
    again = {o.case: o for o in fuzzing.run_plan(cases, jobs=jobs, keep=keep / "rerun")}
    for bug, items in t.bugs.items():
        t.confirmed[bug] = sum(1 for o in items if again[o.case].status == "bug")


def _commit() -> str:
    """This tree's commit, and whether beamsl/ has local changes."""
    try:
        commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT,
                                capture_output=True, text=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--", "beamsl"], cwd=ROOT,
                               capture_output=True, text=True).stdout.strip()
    except OSError:
        return "?"
    return (commit or "?") + (" with local changes to beamsl/" if dirty else "")


RECHECK_HEADING = "## The bug inputs rerun at a later commit"


def recheck(bugs: Path, jobs: int, label: str) -> str:
    """A report section: every bug input saved under ``bugs`` by an earlier run, rerun on
    this tree, by class: how many are bugs still."""
    cases: dict[str, dict] = {}
    for f in sorted(bugs.glob("*/*/case.json")):
        if f.parent.parent.name != "rerun":
            d = json.loads(f.read_text(encoding="utf-8"))
            cases[d["case"]] = d
    plan = [CaseId(d["kind"], d["seed"], d["index"]) for d in cases.values()]
    now = {o.case: o for o in fuzzing.run_plan(plan, jobs=jobs)}
    by: dict[str, list[str]] = defaultdict(list)
    for case, d in cases.items():
        by[d["bug"]].append(case)
    lines = [RECHECK_HEADING, "", f"At commit {label}: each bug input above, run again.", "",
             "| class | inputs | bugs still | what it says now |", "|---|---:|---:|---|"]
    for bug, items in sorted(by.items(), key=lambda kv: (-len(kv[1]), kv[0])):
        still = [now[c] for c in items if now[c].status == "bug"]
        lines.append(f"| {_cell(bug, 120)} | {len(items)} | {len(still)} | "
                     f"{_cell(still[0].detail if still else 'fixed')} |")
    return "\n".join(lines) + "\n"


def report(t: Tally, args: argparse.Namespace, wall_s: float) -> str:
    commit = args.commit or _commit()
    when = datetime.datetime.now().strftime("%Y-%m-%d %H:%M")
    lines = [
        "# Fuzzing: the long run",
        "",
        "Generated by `tools/fuzz_long.py` (the CI part is `tests/test_fuzz.py`; the mutators, "
        "drivers and the rules that classify an outcome are in `tests/fuzzing.py`).  Every "
        "input is rebuilt from its id: `.venv/bin/python tests/fuzzing.py repro KIND SEED "
        "INDEX`.",
        "",
        f"Run: `tools/fuzz_long.py --count {args.count} --seed {args.seed} --jobs {args.jobs} "
        f"--opencl-every {args.opencl_every} --proc-every {args.proc_every} --loop-every "
        f"{args.loop_every} --kinds {args.kinds}` on {when}, "
        f"commit {commit}, "
        f"{os.cpu_count()} cores ({platform.machine()}), {wall_s / 60:.0f} minutes.  Each "
        f"input had {fuzzing.SOFT_TIMEOUT_S:.0f} s (the worker's alarm) and "
        f"{fuzzing.HARD_TIMEOUT_S:.0f} s (killed), {fuzzing.BUILD_FACTOR} times those for the "
        "kinds that build OpenCL or start beamslc (`+cl`, `+loop`, `+proc`), and "
        f"{fuzzing.MEMORY_LIMIT >> 30} GiB of address space.",
        "",
        "An outcome is **ok** (accepted: compiled, OpenCL C generated, rendered 8x6), a "
        "**refusal** (`BeamslError`/`CompileError`, or CLI exit 1/2, naming the input file and "
        "the key or line:col), or a **bug**: a traceback, a hang, a dead worker, a "
        "\"beamsl bug\" message, a refusal that does not name the file and the key or line, "
        "or a hostile file name that changes the tokens of the generated C.",
        "",
        "Every bug input was run once more; \"again\" counts those that were bugs the "
        "second time too.",
        "",
        "| kind | inputs | ok | refused | bugs | median s | slowest s | total s |",
        "|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    tot: Counter = Counter()
    for kind in sorted(t.kinds):
        c = t.kinds[kind]
        tot.update(c)
        lines.append(f"| {kind} | {c['inputs']} | {c['ok']} | {c['refusal']} | {c['bug']} | "
                     f"{_median(t.seconds[kind]):.3f} | {max(t.seconds[kind]):.2f} | "
                     f"{sum(t.seconds[kind]):.0f} |")
    lines.append(f"| **all** | **{tot['inputs']}** | {tot['ok']} | {tot['refusal']} | "
                 f"**{tot['bug']}** | | | {sum(sum(v) for v in t.seconds.values()):.0f} |")
    lines += ["", f"## Bugs by class ({len(t.bugs)})", ""]
    if t.bugs:
        lines += ["| class | inputs | again | first input | what it said |",
                  "|---|---:|---:|---|---|"]
        for bug, items in sorted(t.bugs.items(), key=lambda kv: (-len(kv[1]), kv[0])):
            first = min(items, key=lambda o: o.index)
            lines.append(f"| {_cell(bug, 120)} | {len(items)} | {t.confirmed.get(bug, '')} | "
                         f"`{first.case}` | {_cell(first.detail)} |")
    else:
        lines.append("None.")
    lines += ["", "## Slowest inputs", "", "| input | s | outcome | mutations |",
              "|---|---:|---|---|"]
    for o in t.slowest:
        lines.append(f"| `{o.case}` | {o.seconds:.2f} | {o.status} {_cell(o.bug or '', 60)} | "
                     f"{_cell(', '.join(o.notes) if o.notes else o.call, 100)} |")
    return "\n".join(lines) + "\n"


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--count", type=int, default=100_000)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--out", default="docs/fuzz.md", help="the Markdown report")
    ap.add_argument("--bugs", default="out/fuzz-bugs", help="folder for the bug inputs "
                    "(out/ is ignored by git)")
    ap.add_argument("--opencl-every", type=int, default=200,
                    help="one input of a kind in this many renders through OpenCL (0: none)")
    ap.add_argument("--proc-every", type=int, default=100,
                    help="one CLI input in this many runs the beamslc executable (0: none)")
    ap.add_argument("--loop-every", type=int, default=200,
                    help="one shader input in this many is a valid shader with a loop at the "
                         "int32 limits, rendered through OpenCL (0: none)")
    ap.add_argument("--kinds", default=",".join(KINDS),
                    help="comma-separated kinds the inputs cycle through (default: %(default)s; "
                         "also scene+lights)")
    ap.add_argument("--start", type=int, default=0, help="first input index (to split runs)")
    ap.add_argument("--commit", help="the commit to name in the report (default: this tree's)")
    ap.add_argument("--recheck", action="store_true",
                    help="run no new inputs: rerun the bug inputs saved under --bugs by an "
                         "earlier run on this tree, and add (or replace) a section in --out")
    args = ap.parse_args(argv)
    if args.recheck:
        out = Path(args.out)
        text = out.read_text(encoding="utf-8").split(RECHECK_HEADING)[0].rstrip() + "\n\n"
        out.write_text(text + recheck(Path(args.bugs), args.jobs, args.commit or _commit()),
                       encoding="utf-8")
        print(f"wrote {out}", file=sys.stderr)
        return 0
    kinds = tuple(k for k in args.kinds.split(",") if k)
    unknown = [k for k in kinds if k not in fuzzing.GENERATORS]
    if unknown or not kinds:
        ap.error(f"--kinds: unknown kind {unknown[0] if unknown else '(none)'}; "
                 f"kinds: {', '.join(sorted(fuzzing.GENERATORS))}")
    cases = plan(args.start + args.count, args.seed, args.opencl_every, args.proc_every,
                 args.loop_every, kinds)
    cases = cases[args.start:]
    bugs = Path(args.bugs).resolve()
    bugs.mkdir(parents=True, exist_ok=True)
    tally = Tally()
    t0 = time.monotonic()
    last = [t0]

    def progress(o: Outcome) -> None:
        tally.add(o)
        if o.status == "bug" and len(tally.bugs[o.bug or "?"]) == 1:
            print(f"new bug class: {o.bug}  ({o.case})", file=sys.stderr, flush=True)
        if time.monotonic() - last[0] > 60:
            last[0] = time.monotonic()
            rate = tally.n / (last[0] - t0)
            print(f"[{(last[0] - t0) / 60:.0f} min] {tally.line()}; {rate:.1f}/s",
                  file=sys.stderr, flush=True)

    fuzzing.run_plan(cases, jobs=args.jobs, keep=bugs, on_outcome=progress)
    wall = time.monotonic() - t0
    print(tally.line() + "; running the bug inputs again", file=sys.stderr, flush=True)
    confirm(tally, args.jobs, bugs)
    text = report(tally, args, wall)
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(text, encoding="utf-8")
    (bugs / "report.md").write_text(text, encoding="utf-8")
    print(tally.line(), file=sys.stderr)
    print(f"wrote {args.out}; bug inputs under {bugs}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
