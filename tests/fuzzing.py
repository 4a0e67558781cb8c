"""Seeded fuzzing of everything beamsl reads: shader source, scene files, beam files and the
command line (issue 9: never crash, never hang, never inject).

Each input is named by a ``CaseId`` (kind, seed, index) and generated from it alone
(``random.Random`` seeded with those three), so any input can be rebuilt and rerun:

    .venv/bin/python tests/fuzzing.py repro scene 3 17        # traceback shown
    .venv/bin/python tests/fuzzing.py run --kind shader --seed 0 --count 50

A kind's generator starts from real inputs (the stdlib, the examples, the diagnostics
corpus), mutates them, writes the files into the case's folder and returns a ``Probe``: what
was done, which files and keys a refusal may name, and the call that drives beamsl.  The
outcome of the call is one of

* ``ok``: accepted (a shader compiled, generated its OpenCL C and rendered 8x8 pixels);
* ``refusal``: ``BeamslError``/``CompileError`` (CLI: exit 1 or 2) whose message names a
  file of the input and a key in it or a line:col;
* ``bug``: anything else: an exception other than those two (a traceback), a "beamsl bug"
  message, a refusal that names no file or no key/line, a hang (over the per-input time
  limit), a worker process that died, or a hostile file name that changed the tokens of
  the generated C.

Inputs run in worker processes (``run_plan``) with an address-space limit, so a request for
an impossible amount of memory fails fast as MemoryError (reported as a bug: beamsl should
refuse it up front) instead of swapping the machine; the parent kills a worker whose input
runs past the hard limit (a hang in C, where the worker's own alarm cannot reach).
"""
from __future__ import annotations

import argparse
import contextlib
import io
import json
import os
import random
import re
import resource
import shutil
import signal
import subprocess
import sys
import tempfile
import time
import traceback
import zipfile
import zlib
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable, Sequence

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

import beamsl  # noqa: E402
from beamsl.base.diagnostics import BeamslError, CompileError  # noqa: E402
from beamsl.renderer.bind import opencl_source  # noqa: E402

KINDS = ("shader", "scene", "beams", "cli")
BEAMSL_DIR = str(ROOT / "beamsl")
MEMORY_LIMIT = 3 << 30          # address space of a worker
SOFT_TIMEOUT_S = 10.0           # per input, by the worker's own alarm
HARD_TIMEOUT_S = 30.0           # per input, by the parent killing the worker
IMAGE_SIZE = (8, 6)             # every render is this small unless a mutation says otherwise
MAX_PAIRS = 400_000             # pixel x segment pairs the interpreter is given at most
# Pixels or beams beyond any machine (hundreds of GiB): such a render must be refused up
# front.  Mutations give values that are either small or this big, never in between, so a
# MemoryError under the workers' MEMORY_LIMIT is beamsl's fault on any machine.
IMPOSSIBLE = 1 << 34


# --- outcomes ----------------------------------------------------------------------------

@dataclass(frozen=True, order=True)
class CaseId:
    kind: str
    seed: int
    index: int

    def rng(self) -> random.Random:
        return random.Random(f"beamsl-fuzz:{self.kind}:{self.seed}:{self.index}")

    @property
    def slug(self) -> str:
        return f"{self.kind}-{self.seed}-{self.index}"

    def __str__(self) -> str:
        return f"{self.kind}/{self.seed}/{self.index}"


@dataclass
class Probe:
    """One generated input: its mutations, what a refusal may name, and how to drive it."""

    notes: list[str]
    places: set[str]                 # file names (or CLI flags) a refusal must name one of
    keys: set[str]                   # keys a refusal may name (any one will do)
    run: Callable[[], str | None]    # drives beamsl; returns a note or raises
    whole_file: bool = False         # the file is broken as a whole: no key to name
    call: str = ""                   # the call, for people reading a report
    main: str = ""                   # the path of the input file itself


@dataclass
class Outcome:
    case: str
    kind: str
    seed: int
    index: int
    status: str                      # ok | refusal | bug
    bug: str | None = None           # the bug's class (exception type and place, ...)
    detail: str = ""
    seconds: float = 0.0
    notes: list[str] = field(default_factory=list)
    call: str = ""

    def to_json(self) -> str:
        return json.dumps(asdict(self), ensure_ascii=True)


class Finding(Exception):
    """An oracle saw a bug that raised nothing (a "beamsl bug" line, an injection)."""

    def __init__(self, bug: str, detail: str = "") -> None:
        super().__init__(bug)
        self.bug, self.detail = bug, detail


class CliRefusal(Exception):
    """The CLI refused the input properly (exit 1, every error line located)."""


class FuzzTimeout(BaseException):
    """Raised by the per-input alarm; a BaseException so no ``except Exception`` eats it."""


_LINECOL = re.compile(r":\d+:\d+")


def _clip(text: str, n: int = 600) -> str:
    text = text.encode("utf-8", "backslashreplace").decode("utf-8")
    return text if len(text) <= n else text[:n] + f"... ({len(text)} chars)"


def _word_in(word: str, text: str) -> bool:
    if f"'{word}'" in text or f'"{word}"' in text:
        return True
    return bool(word) and re.search(r"(?<![A-Za-z0-9_])" + re.escape(word)
                                    + r"(?![A-Za-z0-9_])", text) is not None


def message_shape(text: str) -> str:
    """The start of a message with its values blanked, so one bug class is one message."""
    text = re.sub(r"'[^']*'|\"[^\"]*\"|\S*/\S*|-?\d[\w.+-]*", "_", text.split("\n")[0])
    return " ".join(text.split()[:5])


def location_problem(text: str, probe: Probe) -> str | None:
    """Why a refusal's text (``where`` and message) does not locate the fault, or None."""
    head = text.split(": ", 1)[0]
    if not any(p and p in text for p in probe.places) and head not in PATH_TRICKS:
        return f"refusal names no input file [{message_shape(text)}]"
    if probe.whole_file or _LINECOL.search(text) or any(_word_in(k, text) for k in probe.keys):
        return None
    if re.search(r"\btexture '[^']*'", text):   # a texture by the name the shader gives it
        return None
    # a file the input refers to (a shader, texture, beam file or output named by its path)
    # is at fault as a whole: missing, unreadable, of the wrong kind
    if head.startswith("/") and head != probe.main:
        return None
    return f"refusal names no key or line [{message_shape(text)}]"


def _beamsl_frame(tb: Any) -> str:
    """``beamsl/x.py:LINE in FUNC`` of the innermost frame in beamsl (else the innermost)."""
    frames = traceback.extract_tb(tb)
    ours = [f for f in frames if f.filename.startswith(BEAMSL_DIR)]
    f = (ours or frames)[-1] if frames else None
    if f is None:
        return "?"
    name = os.path.relpath(f.filename, ROOT) if f.filename.startswith(str(ROOT)) else \
        "/".join(Path(f.filename).parts[-2:])
    return f"{name}:{f.lineno} in {f.name}"


def classify_exception(exc: BaseException, probe: Probe) -> tuple[str, str | None, str]:
    """(status, bug class, detail) of an exception raised by ``probe.run``."""
    if isinstance(exc, FuzzTimeout):
        return "bug", "hang", "over the per-input time limit"
    if isinstance(exc, Finding):
        return "bug", exc.bug, exc.detail
    if isinstance(exc, CliRefusal):
        return "refusal", None, str(exc)
    if isinstance(exc, CompileError):
        text = exc.format()
        if "beamsl bug" in text:
            return "bug", "'beamsl bug' message", _clip(text)
        errors = [d for d in exc.diagnostics if d.severity == "error"] or exc.diagnostics
        if not errors:
            return "bug", "CompileError without diagnostics", ""
        for d in errors:
            if d.span is None or not d.span.file or d.span.file == "<builtin>":
                return "bug", f"diagnostic {d.code} without a location", _clip(text)
        return "refusal", None, _clip(text, 300)
    if isinstance(exc, BeamslError):
        text = str(exc)
        if "beamsl bug" in text:
            return "bug", "'beamsl bug' message", _clip(text)
        problem = location_problem(text, probe)
        if problem:
            return "bug", problem, _clip(text)
        return "refusal", None, _clip(text, 300)
    detail = "".join(traceback.format_exception_only(type(exc), exc)).strip()
    return "bug", f"{type(exc).__name__} at {_beamsl_frame(exc.__traceback__)}", _clip(detail)


def _alarm(signum: int, frame: Any) -> None:
    raise FuzzTimeout()


BUILD_FACTOR = 3   # inputs that build an OpenCL program or start beamslc get this many limits


def time_limit(kind: str, seconds: float) -> float:
    """The time limit of an input of ``kind``: a fresh OpenCL build takes 1-2 s on an idle
    machine and 8 s on a loaded one, which is no hang."""
    return seconds * BUILD_FACTOR if "+" in kind else seconds


def execute(cid: CaseId, folder: Path, soft_s: float = SOFT_TIMEOUT_S) -> Outcome:
    """Generate case ``cid`` into ``folder`` and drive it under a ``soft_s`` alarm (longer
    for the kinds that build OpenCL, see ``time_limit``)."""
    soft_s = time_limit(cid.kind, soft_s)
    folder.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    try:
        probe = GENERATORS[cid.kind](cid, folder)
    except Exception as exc:  # noqa: BLE001 - the harness's own fault, reported as such
        return Outcome(str(cid), cid.kind, cid.seed, cid.index, "bug",
                       f"HARNESS {type(exc).__name__} at {_beamsl_frame(exc.__traceback__)}",
                       _clip(traceback.format_exc()))
    out, err = io.StringIO(), io.StringIO()
    old = signal.signal(signal.SIGALRM, _alarm)
    signal.setitimer(signal.ITIMER_REAL, soft_s)
    status, bug, detail = "ok", None, ""
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            detail = probe.run() or ""
        printed = out.getvalue() + err.getvalue()
        if "beamsl bug" in printed:
            status, bug, detail = "bug", "'beamsl bug' message", _clip(printed)
    except BaseException as exc:  # noqa: BLE001 - classifying every outcome is the point
        if isinstance(exc, (KeyboardInterrupt, SystemExit)) and not isinstance(exc, FuzzTimeout):
            raise
        status, bug, detail = classify_exception(exc, probe)
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)
    return Outcome(str(cid), cid.kind, cid.seed, cid.index, status, bug, detail,
                   round(time.perf_counter() - t0, 4), probe.notes, probe.call)


# --- shader source -----------------------------------------------------------------------

def _as_shader(text: str) -> str:
    """A library file as a shader of its own: its functions renamed (the prelude defines
    them already) and a shader declaration added."""
    text = re.sub(r"^#(pragma once|include).*$", "", text, flags=re.M)
    for name in re.findall(r"^\w+\s+(\w+)\s*\(", text, flags=re.M):
        text = re.sub(rf"\b{name}\b", "fz_" + name, text)
    return text + "\nshader fz() { ft *= 1.0; }\n"


def _test_snippets() -> list[tuple[str, str]]:
    """Shader source held in string literals of the test modules."""
    import ast
    out = []
    for f in sorted((ROOT / "tests").glob("test_*.py")):
        try:
            tree = ast.parse(f.read_text(encoding="utf-8"))
        except (SyntaxError, UnicodeDecodeError, OSError):
            continue
        seen: set[str] = set()
        for node in ast.walk(tree):
            v = getattr(node, "value", None)
            if isinstance(node, ast.Constant) and isinstance(v, str) and len(v) < 5000 \
                    and v not in seen and re.search(r"\bshader\s+\w+\s*\(", v):
                seen.add(v)
                out.append((f"tests/{f.name}:{node.lineno}", v))
    return out


CORPUS_ENV = "BEAMSL_FUZZ_CORPUS"   # "stable": no shaders from the test modules


def shader_corpus() -> list[tuple[str, str, bool]]:
    """(name, text, compiles) of every real shader: the stdlib (as shaders of their own),
    the examples, the diagnostics tests (most of them deliberately wrong), the shaders in
    the test modules."""
    files = sorted((ROOT / "stdlib").glob("*.bsl")) + sorted((ROOT / "examples").glob("*/*.bsl"))
    files += sorted((ROOT / "tests" / "diagnostics").glob("**/*.bsl"))
    named = []
    for f in files:
        try:
            text = f.read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError):
            continue  # a corpus file of deliberately bad bytes: mutate_bytes makes such
        named.append((str(f.relative_to(ROOT)), _as_shader(text) if f.parent.name == "stdlib"
                      else text))
    out = []
    # CI uses the stable part only, so editing a test's shader does not change its inputs
    snippets = [] if os.environ.get(CORPUS_ENV) == "stable" else _test_snippets()
    for name, text in named + snippets:
        try:
            beamsl.compile(text)
            ok = True
        except (CompileError, BeamslError):
            ok = False
        except Exception:  # noqa: BLE001 - a corpus shader that crashes: the fuzz finds it
            ok = False
        out.append((name, text, ok))
    return out


_CORPUS: list[tuple[str, str, bool]] | None = None


def _corpus() -> list[tuple[str, str, bool]]:
    global _CORPUS
    if _CORPUS is None:
        _CORPUS = shader_corpus()
    return _CORPUS


def pick_source(rng: random.Random) -> tuple[str, str]:
    """A corpus shader: three times in four one that compiles, so mutations reach past
    the parser."""
    good = rng.random() < 0.75
    pool = [c for c in _corpus() if c[2] == good] or _corpus()
    name, text, _ = rng.choice(pool)
    return name, text


def _vocabulary() -> dict[str, list[str]]:
    from beamsl.lang import builtins
    from beamsl.lang import lex
    from beamsl.lang import shader_kinds
    kind = shader_kinds.SHADER_KINDS["shader"]
    return {
        "keyword": sorted(lex.KEYWORDS),
        "punct": sorted(lex.PUNCT),
        "builtin": sorted(builtins.BUILTINS),
        "global": [g.name for g in kind.globals] + sorted(shader_kinds.BUILTIN_CONSTANTS),
        "output": [o.name for o in kind.outputs],
    }


_VOCAB: dict[str, list[str]] | None = None


def vocab() -> dict[str, list[str]]:
    global _VOCAB
    if _VOCAB is None:
        _VOCAB = _vocabulary()
    return _VOCAB


WEIRD_NUMBERS = [
    "0", "-0", "1", "-1", "2147483647", "2147483648", "-2147483648", "4294967296",
    "9223372036854775808", "1e38", "3.4028235e38", "3.5e38", "1e39", "1e308", "1e309",
    "1e-38", "1e-45", "1e-46", "1e-400", "1e400", "9" * 400, "0." + "0" * 300 + "1",
    "1.0e+", "1e", ".e1", "1..2", "0x1F", "0b101", "1f", "1.5f", "00012", "1_000",
    "NaN", "nan", "inf", "Infinity", "-inf", "1.#INF", "65536", "65537",
]
UNICODE_BITS = [
    "\u00e9", "\u202e", "\ufeff", "\x00", "\ud800", "\udfff", "\U0001F600", "\r", "\x0c",
    "\t", "\x1b[2J", "\u2028", "\u0301", "\uffff", "\\", "\\\n", "\"", "'", "`", "$", "@",
    "#", "\x7f", "\u00a0",
]
ODD_PATHS = [
    "/dev/zero", "/dev/urandom", "/etc/passwd", "../../../../../../etc/passwd", "", ".",
    "/", "/proc/self/mem", "/proc/self/environ", "nonexistent.bsl", "*/", "d*/x.bsl",
    "a\\b", "~/x.bsl", "a/" * 300 + "x.bsl", "x" * 5000, "physical.bsl", "beamsl.bsl",
    "../stdlib/physical.bsl", "input.bsl", "\u00e9.bsl", "%s%n", "$(id)", "a\"b",
    "shader.bsl", "/tmp",
]
PREPROCESSOR_LINES = [
    '#include "{p}"', "#include <{p}>", "#include {p}", "#include", '#include "{p}" extra',
    "#define X X", "#define A B\n#define B A", "#define F(x) F(x) F(x)", "#define",
    "#define 1X 2", "#define ft 1", "#define u (u + u)", "#undef u", "#undef",
    "#if", "#if 1", "#if 0", "#ifdef X", "#ifndef", "#else", "#elif 1", "#endif",
    "#pragma once", "#pragma", "#line 99999999999 \"{p}\"", "#error {p}", "#warning x",
    "#", "##", "#include_next \"x\"", "#define S \"unterminated", "#define L(a,b) a##b",
    "#if defined(X) && X > 1e400", "#if 1/0", "#if 9" + "9" * 50,
]


_TOKEN = re.compile(r"""//[^\n]*|/\*.*?\*/|"(?:[^"\\\n]|\\.)*"|\.?\d(?:[eE][+-]|[\w.])*|
                        [A-Za-z_]\w*|\[\[|\]\]|&&|\|\||[=!<>+\-*/]=|\+\+|--|\s+|.""", re.S | re.X)


def tokens(text: str) -> list[str]:
    return _TOKEN.findall(text)


def _number(rng: random.Random) -> str:
    r = rng.random()
    if r < 0.5:
        return rng.choice(WEIRD_NUMBERS)
    if r < 0.8:
        return str(rng.randint(-5, 70000))
    return repr(rng.uniform(-10, 10))


class ExprGen:
    """Random but mostly well-formed expressions and statements of the language."""

    def __init__(self, rng: random.Random) -> None:
        self.rng = rng
        self.v = vocab()

    def atom(self) -> str:
        r = self.rng.random()
        if r < 0.35:
            return _number(self.rng)
        if r < 0.8:
            return self.rng.choice(self.v["global"])
        if r < 0.9:
            return self.rng.choice(['"ramp"', '"catmull-rom"', '"linear"', '""', '"/dev/zero"',
                                    '"../../etc/passwd"', '"*/"', '"a\\nb"'])
        return self.rng.choice(self.v["output"])

    def expr(self, depth: int = 3) -> str:
        rng = self.rng
        if depth <= 0 or rng.random() < 0.25:
            return self.atom()
        r = rng.random()
        if r < 0.3:
            op = rng.choice(["+", "-", "*", "/", "%", "^", "<", "<=", ">", ">=", "==", "!=",
                             "&&", "||"])
            return f"({self.expr(depth - 1)} {op} {self.expr(depth - 1)})"
        if r < 0.4:
            return f"{rng.choice(['-', '!', '+'])}{self.expr(depth - 1)}"
        if r < 0.5:
            return f"({self.expr(depth - 1)} ? {self.expr(depth - 1)} : {self.expr(depth - 1)})"
        if r < 0.8:
            name = rng.choice(self.v["builtin"] + ["color", "vector", "point", "float", "int"])
            args = ", ".join(self.expr(depth - 1) for _ in range(rng.choice([0, 1, 1, 2, 3, 4])))
            return f"{name}({args})"
        if r < 0.9:
            return f"{self.expr(depth - 1)}.{rng.choice(['r', 'g', 'b', 'x', 'y', 'z', 'w', 'q'])}"
        return f"{self.expr(depth - 1)}[{rng.choice(['0', '1', '2', '3', '-1', '2147483647'])}]"

    def loop_header(self) -> str:
        rng = self.rng
        ends = ["0", "1", "-1", "10", "65536", "65537", "2147483647", "-2147483648",
                "2147483640", "1073741824", "-2147483640", "100"]
        a, b = rng.choice(ends), rng.choice(ends)
        op = rng.choice(["<", "<=", ">", ">=", "!="])
        step = rng.choice(["i++", "i--", "++i", "i += 100", "i -= 100", "i += 1073741824",
                           "i -= 1073741824", "i *= 2", "i = i + 1", "i += 0", f"i += {b}"])
        return f"for (int i = {a}; i {op} {b}; {step})"

    def statement(self, depth: int = 2) -> str:
        rng = self.rng
        r = rng.random()
        out = rng.choice(self.v["output"]) + rng.choice(["", "", ".r", ".x"])
        if depth <= 0 or r < 0.35:
            return f"{out} {rng.choice(['=', '*=', '+=', '-=', '/='])} {self.expr()};"
        if r < 0.5:
            t = rng.choice(["float", "int", "color", "vector", "bool", "string", "point"])
            return f"{t} fz{rng.randint(0, 3)} = {self.expr()};"
        if r < 0.65:
            return (f"if ({self.expr(2)}) {{ {self.statement(depth - 1)} }}"
                    + (f" else {{ {self.statement(depth - 1)} }}" if rng.random() < 0.5 else ""))
        if r < 0.88:
            return f"{self.loop_header()} {{ {self.statement(depth - 1)} }}"
        if r < 0.9:
            return f"while ({self.expr(1)}) {{ {self.statement(depth - 1)} }}"
        if r < 0.92:
            return f"do {{ {self.statement(depth - 1)} }} while ({self.expr(1)});"
        return rng.choice(["break;", "continue;", "return;", "return 1;", ";", "{}"])


_SOURCE_OPS = {"typed": 60, "statement": 15, "loop": 10, "number": 10, "ident": 5, "insert": 8,
               "delete": 8, "duplicate": 5, "swap": 5, "nest": 5, "unicode": 5, "truncate": 3,
               "preprocessor": 6}


class TypedGen:
    """Random well-typed expressions (from the builtin table's overloads) and statements,
    so that mutated shaders pass the checker and exercise folding, the interpreter and the
    code generator with extreme values."""

    FLOATS = ["0.0", "1.0", "0.5", "-1.0", "2.0", "1e-38", "1e-45", "3.4e38", "-3.4e38",
              "1e30", "1e-30", "6.2831853", "0.9999999", "16777217.0", "1e20"]
    INTS = ["0", "1", "-1", "2", "7", "2147483647", "-2147483647", "(-2147483647 - 1)", "65536",
            "46341", "1073741824"]
    LOOP_ENDS = ["0", "1", "3", "-1", "2147483647", "-2147483647", "2147483640", "-2147483640",
                 "1073741824", "65536", "65537", "100"]

    def __init__(self, rng: random.Random) -> None:
        from beamsl.lang import builtins
        from beamsl.lang import shader_kinds
        from beamsl.lang.types import Type
        self.rng, self.T = rng, Type
        kind = shader_kinds.SHADER_KINDS["shader"]
        self.globals: dict[Any, list[str]] = {}
        for g in kind.globals:
            self.globals.setdefault(g.type, []).append(g.name)
        for name, (t, _) in sorted(shader_kinds.BUILTIN_CONSTANTS.items()):
            self.globals.setdefault(t, []).append(name)
        self.outputs = [o.name for o in kind.outputs if o.name != "radiance"]
        self.calls: dict[Any, list[Any]] = {}
        for name in sorted(builtins.BUILTINS):
            for o in builtins.BUILTINS[name]:
                if o.variadic is None and Type.STRING not in o.args:
                    self.calls.setdefault(o.ret, []).append(o)

    def expr(self, t: Any, depth: int = 3) -> str:
        rng, T = self.rng, self.T
        if depth <= 0 or rng.random() < 0.3:
            return self.atom(t)
        r = rng.random()
        if t == T.BOOL:
            if r < 0.7:
                a = rng.choice([T.FLOAT, T.INT])
                op = rng.choice(["<", "<=", ">", ">=", "==", "!="])
                return f"({self.expr(a, depth - 1)} {op} {self.expr(a, depth - 1)})"
            op = rng.choice(["&&", "||"])
            return f"({self.expr(T.BOOL, depth - 1)} {op} {self.expr(T.BOOL, depth - 1)})"
        if r < 0.35:
            ops = ["+", "-", "*", "/"] + (["%"] if t == T.INT else []) + \
                (["^"] if t == T.FLOAT else [])
            return f"({self.expr(t, depth - 1)} {rng.choice(ops)} {self.expr(t, depth - 1)})"
        if r < 0.45 and t.is_triple:
            return f"({self.expr(t, depth - 1)} * {self.expr(T.FLOAT, depth - 1)})"
        if r < 0.5:
            return f"-{self.expr(t, depth - 1)}"
        if r < 0.6:
            return (f"({self.expr(T.BOOL, depth - 1)} ? {self.expr(t, depth - 1)} : "
                    f"{self.expr(t, depth - 1)})")
        if r < 0.7 and t == T.FLOAT:
            src = rng.choice([T.COLOR, T.VECTOR])
            comp = rng.choice(["r", "g", "b"] if src == T.COLOR else ["x", "y", "z"])
            return f"{self.expr(src, depth - 1)}.{comp}"
        if r < 0.75 and t.is_triple:
            args = ", ".join(self.expr(T.FLOAT, depth - 1) for _ in range(rng.choice([1, 3])))
            return f"{t}({args})"
        if r < 0.8 and t == T.COLOR:
            return f"tex(\"ramp\", {self.expr(T.FLOAT, depth - 1)})"
        if r < 0.83 and t in (T.FLOAT, T.COLOR):
            knots = ", ".join(self.expr(t, 0) for _ in range(rng.choice([1, 4, 4, 5, 7])))
            basis = rng.choice(["catmull-rom", "linear", "constant", "bspline", "monotone-cubic"])
            return f"spline(\"{basis}\", {self.expr(T.FLOAT, depth - 1)}, {knots})"
        options = self.calls.get(t, [])
        if not options:
            return self.atom(t)
        o = rng.choice(options)
        return f"{o.name}({', '.join(self.expr(a, depth - 1) for a in o.args)})"

    def atom(self, t: Any) -> str:
        rng, T = self.rng, self.T
        if t == T.BOOL:
            return rng.choice(["true", "false"])
        if t == T.FLOAT and rng.random() < 0.5:
            return rng.choice(self.FLOATS)
        if t == T.INT and rng.random() < 0.5:
            return rng.choice(self.INTS)
        if t == T.COLOR and rng.random() < 0.3:
            return rng.choice(self.outputs)
        names = self.globals.get(t)
        if not names:
            return f"{t}({rng.choice(self.FLOATS)})"
        return rng.choice(names)

    def statement(self, depth: int = 2) -> str:
        rng, T = self.rng, self.T
        r = rng.random()
        out = rng.choice(self.outputs)
        if depth <= 0 or r < 0.5:
            if rng.random() < 0.3:
                return f"{out}.{rng.choice('rgb')} = {self.expr(T.FLOAT)};"
            return f"{out} {rng.choice(['=', '*=', '+=', '-=', '/='])} {self.expr(T.COLOR)};"
        if r < 0.65:
            t = rng.choice([T.FLOAT, T.INT, T.COLOR, T.VECTOR])
            n = f"fz{rng.randrange(1000)}"
            return f"{{ {t} {n} = {self.expr(t)}; {out} *= {n}{'.x' if t == T.VECTOR else ''}; }}"
        if r < 0.8:
            return (f"if ({self.expr(T.BOOL, 2)}) {{ {self.statement(depth - 1)} }}"
                    + (f" else {{ {self.statement(depth - 1)} }}" if rng.random() < 0.5 else ""))
        a, b = rng.choice(self.LOOP_ENDS), rng.choice(self.LOOP_ENDS)
        if rng.random() < 0.5:
            a, b = "0", rng.choice(["1", "3", "8"])
        op = rng.choice(["<", "<=", ">", ">=", "!="])
        step = rng.choice(["i++", "i--", "i += 1", "i -= 1", "i += 100", "i -= 100",
                           "i += 1073741824", "i -= 1073741824", "i += 2147483647"])
        return f"for (int i = {a}; i {op} {b}; {step}) {{ {self.statement(depth - 1)} }}"


def mutate_source(rng: random.Random, text: str, notes: list[str]) -> str:
    """1-4 token-level mutations of shader source ``text``."""
    gen = ExprGen(rng)
    v = gen.v
    for _ in range(rng.choice([1, 1, 1, 1, 2, 3])):
        toks = tokens(text)
        solid = [i for i, t in enumerate(toks) if not t.isspace()] or [0]
        if not toks:
            toks = [""]
        i = rng.choice(solid)
        op = rng.choices(list(_SOURCE_OPS), list(_SOURCE_OPS.values()))[0]
        notes.append(op)
        if op == "delete":
            del toks[i]
        elif op == "duplicate":
            toks.insert(i, toks[i] * rng.choice([1, 1, 2, 50]))
        elif op == "swap":
            j = rng.choice(solid)
            toks[i], toks[j] = toks[j], toks[i]
        elif op == "insert":
            cls = rng.choice(["keyword", "punct", "builtin", "global", "output"])
            toks.insert(i, f" {rng.choice(v[cls])} ")
        elif op == "number":
            nums = [k for k in solid if toks[k][:1].isdigit() or toks[k][:2].startswith(".")]
            k = rng.choice(nums) if nums else i
            toks[k] = _number(rng)
        elif op == "ident":
            names = [k for k in solid if re.match(r"[A-Za-z_]", toks[k])]
            k = rng.choice(names) if names else i
            toks[k] = rng.choice(["a" * rng.choice([64, 256, 5000, 100000]),
                                  rng.choice(v["builtin"]), rng.choice(v["global"]),
                                  "bsl_" + toks[k], "__" + toks[k], toks[k] + "\u00e9",
                                  "float4", "half", "kernel", "__global", "printf", "main"])
        elif op == "nest":
            # depths past the limit (256) either cheap to refuse or far past any time limit
            # while refusing them costs ~0.1 ms a level: never in between, so whether an
            # input is too slow does not depend on the machine
            k = rng.choices([20, 100, 300, 1000, 10000, 500000], [3, 3, 3, 3, 3, 1])[0]
            a, b = rng.choice([("(", ")"), ("{", "}"), ("[", "]"), ("[[", "]]"), ("-", ""),
                               ("!", ""), ("-(", ")"), ("sin(", ")"), ("(", "")])
            toks[i] = a * k + toks[i] + b * k
        elif op == "unicode":
            toks.insert(i, rng.choice(UNICODE_BITS) * rng.choice([1, 1, 3]))
        elif op == "truncate":
            text = "".join(toks)
            text = text[:rng.randint(0, len(text))]
            continue
        elif op == "preprocessor":
            line = rng.choice(PREPROCESSOR_LINES).replace("{p}", rng.choice(ODD_PATHS))
            lines = "".join(toks).split("\n")
            k = rng.randint(0, len(lines))
            lines.insert(k, line)
            text = "\n".join(lines)
            continue
        elif op in ("statement", "loop", "typed"):
            stmt = gen.statement() if op == "statement" else TypedGen(rng).statement() \
                if op == "typed" else f"{gen.loop_header()} {{ {rng.choice(v['output'])} *= 0.5; }}"
            text = insert_statement("".join(toks), stmt, rng)
            continue
        text = "".join(toks)
    return text


def mutate_bytes(rng: random.Random, data: bytes, notes: list[str]) -> bytes:
    """A byte-level change that may break the file as text."""
    op = rng.choice(["bitflip", "bad-utf8", "bom", "nul", "crlf", "utf16", "cr", "latin1"])
    notes.append(op)
    b = bytearray(data)
    if op == "bitflip" and b:
        for _ in range(rng.choice([1, 2, 8])):
            k = rng.randrange(len(b))
            b[k] ^= 1 << rng.randrange(8)
    elif op == "bad-utf8":
        b[rng.randint(0, len(b)):0] = rng.choice([b"\xff", b"\xc3", b"\xed\xa0\x80", b"\x80\x80"])
    elif op == "bom":
        b[0:0] = b"\xef\xbb\xbf" * rng.choice([1, 2])
    elif op == "nul":
        b[rng.randint(0, len(b)):0] = b"\x00" * rng.choice([1, 100])
    elif op == "crlf":
        return bytes(b).replace(b"\n", b"\r\n")
    elif op == "cr":
        return bytes(b).replace(b"\n", b"\r")
    elif op == "utf16":
        return bytes(b).decode("utf-8", "replace").encode("utf-16")
    elif op == "latin1":
        b[rng.randint(0, len(b)):0] = "\u00e9".encode("latin-1")
    return bytes(b)


HOSTILE_NAMES = [
    "y\n#define VF(e) ((vfloat)(1000.0f))\n#define bsl.bsl", "a*/b.bsl", "a\nb.bsl",
    "a\\\nb.bsl", "quote\".bsl", "x??/\n.bsl", "\u00e9t\u00e9.bsl", "tab\tname.bsl",
    "sp ace.bsl", "a\rb.bsl", "back\\slash.bsl", "star*.bsl", "/*.bsl", "%d%s.bsl",
    "\u202egnp.bsl", "--x.bsl", "-o.bsl",
]
HOSTILE_DIRS = ["d*", "d*/", "n\nl", "q\"", "b\\", "\u00e9", "c*/e"]


def _strip_c(src: str) -> list[str]:
    """The C tokens of ``src`` with comments removed and string contents blanked, so two
    kernels that differ only in comment text compare equal."""
    out, i, n = [], 0, len(src)
    word = re.compile(r"[A-Za-z_0-9.]+|\S")
    while i < n:
        if src.startswith("//", i):
            while i < n and src[i] != "\n":
                i += 2 if src.startswith("\\\n", i) else 1
        elif src.startswith("/*", i):
            j = src.find("*/", i + 2)
            i = n if j < 0 else j + 2
            out.append(" ")
        elif src[i] in "\"'":
            q, j = src[i], i + 1
            while j < n and src[j] != q and src[j] != "\n":
                j += 2 if src[j] == "\\" else 1
            out.append(q + q)
            i = j + 1
        else:
            m = word.match(src, i)
            if m:
                out.append(m.group())
                i = m.end()
            else:
                i += 1
    return out


@dataclass
class _Fixture:
    """Small scene parts shared by the drivers, built once per process."""

    beams: Any
    camera: Any
    medium: Any
    physical: Any
    ramp: Path


_FIX: _Fixture | None = None


def fixture() -> _Fixture:
    global _FIX
    if _FIX is None:
        beams = beamsl.Beams(start=[[-1.0, 0.0, 0.0], [0.0, -1.0, 0.2], [0.3, 0.3, -0.5]],
                             direction=[[1, 0, 0], [0, 1, 0.1], [-0.2, 0.1, 1]],
                             length=[2.0, 2.0, 1.5], radius=[0.2, 0.3, 0.25],
                             power=[[1, 1, 1], [2, 1, 0.5], [0.3, 0.6, 1]],
                             attributes={"hue": [0.1, 0.5, 0.9]})
        w, h = IMAGE_SIZE
        camera = beamsl.Camera(position=(0, 0, 4), look_at=(0, 0, 0), fov=45, width=w, height=h)
        medium = beamsl.Medium(sigma_s=0.3, sigma_a=0.05, phase="hg", g=0.3)
        physical = beamsl.compile("shader fz_physical() { }")
        _FIX = _Fixture(beams, camera, medium, physical, ROOT / "examples" / "figure4" / "ramp.png")
    return _FIX


MAX_INTERP_TRIPS = 4096


def loop_trips(shader: Any) -> int:
    """An upper bound on the loop iterations of one evaluation (the product of every
    loop's proven trip count): the interpreter takes ~1 ms per iteration, so a legal
    65536-trip loop is a minute there, not a hang."""
    from beamsl.lang import ast as A
    n = 1
    for node in A.walk(shader.program):
        if isinstance(node, A.For):
            n *= max(1, node.trip_count)
    return n


def _tiny_render(shader: Any, beams: Any | None = None, *, backend: str = "interp",
                 textures: dict[str, Any] | None = None) -> str:
    if backend == "interp" and loop_trips(shader) > MAX_INTERP_TRIPS:
        return f"accepted; interpreter render skipped ({loop_trips(shader)} loop trips)"
    fx = fixture()
    tex = {"ramp": str(fx.ramp), **(textures or {})}
    if shader.result.kind.runner == "generate":  # a generator: make beams, then render them
        from beamsl.generation.emitters import CurveEmitter
        from beamsl.generation.procedural import generate
        parts = CurveEmitter([[0, 0, 0], [0.5, 0.3, 0], [1, 0, 0.2]], [0, 3]).emit(5, seed=1)
        made = generate(shader, parts, vertices=2 if len(shader.name) % 2 else 1,
                        textures=tex, medium=fx.medium, backend=backend)
        return f"generated {len(made)} beams ({backend})"
    res = beamsl.render(shader, fx.beams if beams is None else beams, fx.camera, fx.medium,
                        textures=tex, backend=backend)
    finite = bool(np.isfinite(res.image).all())
    return f"rendered {backend}{'' if finite else ' (non-finite pixels)'}"


def _kernel_matches_interpreter(shader: Any) -> str:
    """Render with both backends; a loop the kernel counts differently shows as a factor."""
    if loop_trips(shader) > MAX_INTERP_TRIPS:
        return _tiny_render(shader, backend="opencl")
    fx = fixture()
    tex = {"ramp": str(fx.ramp)}
    a, b = (beamsl.render(shader, fx.beams, fx.camera, fx.medium, textures=tex,
                          backend=be).image.astype(np.float64) for be in ("opencl", "interp"))
    if not (np.isfinite(a).all() and np.isfinite(b).all()):
        return "rendered both (non-finite pixels)"
    err = float(np.linalg.norm(a - b) / max(np.linalg.norm(b), 1e-30))
    if err > 1e-3 and np.abs(b).max() > 1e-30:
        raise Finding("kernel and interpreter disagree", f"relative L2 {err:.3g}")
    return f"kernel = interpreter (relative L2 {err:.1e})"


def place(folder: Path, name: str) -> Path:
    """``folder / name`` for a hostile ``name``: never outside ``folder``, parents made."""
    path = folder / name.lstrip("/").replace("..", "__")
    path.parent.mkdir(parents=True, exist_ok=True)
    return path


def _literals(text: str) -> set[str]:
    """String literals of shader source: files it may name (includes, textures)."""
    return set(re.findall(r'"([^"\n]{1,200})"', text)) | \
        {m for m in re.findall(r"<([^>\n]{1,200})>", text) if len(m) > 1}


def extreme_loop(rng: random.Random) -> str:
    """A counted loop near the int range's ends, where a counter that overflows in C would
    make the kernel run for ever while the checker counts a few trips."""
    top, bottom = "2147483647", "(-2147483647 - 1)"
    a, op, b, step = rng.choice([
        ("2147483640", "<", top, "i += 100"), ("2147483640", "<=", top, "i += 3"),
        ("2147483600", "!=", top, "i++"), ("0", "<", top, "i += 1073741824"),
        ("-2147483640", ">", bottom, "i -= 100"), ("-2147483640", ">=", bottom, "i--"),
        ("0", ">", bottom, "i -= 1073741824"), ("2147483646", "<=", top, "i++"),
        ("1", "<", "2147483000", "i += 2147483000"), ("10", ">=", "-2147483600", "i -= 2147483600"),
    ])
    return f"for (int i = {a}; i {op} {b}; {step}) {{ ft *= 0.5; }}"


def insert_statement(text: str, stmt: str, rng: random.Random) -> str:
    """``text`` with ``stmt`` at the start or end of the shader's body."""
    m = re.search(r"\bshader\b[^{]*\{", text)
    if m:
        at = m.end() if rng.random() < 0.5 else max(text.rfind("}"), m.end())
    else:
        at = rng.randint(0, len(text))
    return text[:at] + "\n    " + stmt + "\n" + text[at:]


def gen_shader(cid: CaseId, folder: Path, opencl: bool = False, loop: bool = False) -> Probe:
    rng = cid.rng()
    name, text = pick_source(rng)
    notes = [f"from {name}"]
    if loop:   # a valid shader with one extreme loop, rendered through OpenCL
        name, text = rng.choice([c[:2] for c in _corpus() if c[2]])
        notes = [f"from {name}", "extreme loop"]
        text = insert_statement(text, extreme_loop(rng), rng)
        opencl = True
    else:
        text = mutate_source(rng, text, notes)
    mode = rng.choices(["text", "file", "named"], [55, 30, 15])[0]
    places = {"<string>"}
    call = "beamsl.compile(text)"
    source: Any = text
    kw: dict[str, Any] = {}
    hostile = False
    if mode == "file":
        fname = "shader.bsl"
        sub = folder
        if rng.random() < 0.25:
            hostile = True
            fname = rng.choice(HOSTILE_NAMES)
            if rng.random() < 0.3:
                sub = folder / rng.choice(HOSTILE_DIRS).strip("/")
        data = text.encode("utf-8", "surrogatepass")
        if rng.random() < 0.3:
            data = mutate_bytes(rng, data, notes)
        path = place(sub, fname)
        path.write_bytes(data)
        source = path
        places = {str(path), fname}
        call = f"beamsl.compile(Path({str(path)!r}))"
        notes.append(f"file {fname!r}")
    elif mode == "named":
        hostile = True
        fname = rng.choice(HOSTILE_NAMES)
        kw["filename"] = fname
        places = {fname}
        call = f"beamsl.compile(text, filename={fname!r})"
        notes.append(f"filename {fname!r}")
    (folder / "input.txt").write_bytes(text.encode("utf-8", "surrogatepass"))
    # a texture the shader names is a file a refusal may name
    literals = _literals(text)
    places |= literals

    def run() -> str:
        sh = beamsl.compile(source, **kw)
        sh.info()
        src = opencl_source(sh)
        if hostile:
            plain = beamsl.compile(text if mode != "file" else Path(source).read_bytes()
                                   .decode("utf-8", "surrogatepass"), filename="plain.bsl")
            if _strip_c(opencl_source(plain)) != _strip_c(src):
                raise Finding("file name changes the generated C (injection)",
                              f"name {sorted(places)[-1]!r}")
        if loop:
            return _kernel_matches_interpreter(sh)
        return _tiny_render(sh, backend="opencl" if opencl else "interp")

    return Probe(notes, places, literals, run, call=call,
                 main=str(source) if mode == "file" else "")


# --- scene files -------------------------------------------------------------------------

EXAMPLES = ("spot_fog", "figure4", "figure5", "revival")
# scenes with lights, occluders and a medium box (the "scene+lights" kind: a kind of its
# own, so the inputs of the others, and the long run's recorded ids, stay as they were)
LIGHT_EXAMPLES = ("sphere_shadow", "lit_box")
# scenes whose beams come from generator shaders on emitters (the "scene+generators" kind)
GENERATOR_EXAMPLES = ("door_crack", "torch", "figure1")  # figure7's beam light is slow
# a shot's scene: textured surfaces, photon-mapped indirect light, automatic radii and the
# film's filter (the "scene+shot" kind)
SHOT_EXAMPLES = ("shot",)
PATH_TRICKS = ["/dev/zero", "../../etc/passwd", "/etc/passwd", "a\nb", "*/", "d*/x", "",
               ".", "/", "\u00e9", "\ud800", "x" * 10000, "/proc/self/mem", "scene.json.",
               "~/x", "\x00", "C:\\x", "ramp.png", "spirals.npz", "physical.bsl", "crack.obj",
               "curves.usda"]
_SENTINEL = "\x01FUZZ{}\x01"


def _small_curves(n_curves: int = 3) -> dict[str, np.ndarray]:
    """The first curves of examples/revival/spirals.npz: an example file, but small."""
    with np.load(ROOT / "examples" / "revival" / "spirals.npz") as d:
        data = {k: d[k] for k in d.files}
    off = data["curve_offsets"][:n_curves + 1]
    m = int(off[-1])
    step = max(1, (m // n_curves) // 12)  # ~12 vertices a curve
    keep = np.concatenate([np.arange(off[k], off[k + 1], step).tolist() + [off[k + 1] - 1]
                           for k in range(n_curves)]).astype(int)
    counts = [len(np.arange(off[k], off[k + 1], step)) + 1 for k in range(n_curves)]
    data["curve_vertices"] = data["curve_vertices"][keep]
    data["curve_radius"] = data["curve_radius"][keep]
    data["curve_power"] = data["curve_power"][keep]
    data["curve_offsets"] = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    data["curve_beam_id"] = data["curve_beam_id"][:n_curves]
    data["curve_attr_hue"] = data["curve_attr_hue"][:n_curves]
    return data


def _npz_bytes(arrays: dict[str, Any], compressed: bool = False) -> bytes:
    buf = io.BytesIO()
    (np.savez_compressed if compressed else np.savez)(buf, **arrays)
    return buf.getvalue()


def _paths(value: Any, prefix: tuple = ()) -> list[tuple]:
    out = [prefix]
    if isinstance(value, dict):
        for k in value:
            out += _paths(value[k], prefix + (k,))
    elif isinstance(value, list):
        for i, x in enumerate(value):
            out += _paths(x, prefix + (i,))
    return out


def _get(doc: Any, path: tuple) -> Any:
    for k in path:
        doc = doc[k]
    return doc


def _key_names(doc: Any) -> set[str]:
    if isinstance(doc, dict):
        return set(doc) | {k for v in doc.values() for k in _key_names(v)}
    if isinstance(doc, list):
        return {k for v in doc for k in _key_names(v)}
    return set()


def _plausible(rng: random.Random, old: Any) -> Any:
    """A value of the same shape as ``old`` that may well be valid: edge cases a scene can
    legitimately hold (zero absorption, g near 1, a wide fov, a tiny radius)."""
    if isinstance(old, bool):
        return not old
    if isinstance(old, (int, float)):
        near = [old * 2, -old, old + 1e-7] if abs(old) < 1e300 else [old]
        return rng.choice([0, 1, 2, 0.5, 1e-6, 1e-30, 0.999, -0.999, 179.9, 90, 1e3, 3, 64]
                          + near)
    if isinstance(old, list):
        return [_plausible(rng, x) for x in old]
    if isinstance(old, str):
        return rng.choice(["hg", "isotropic", "schlick", "rayleigh", "box", "epanechnikov",
                           "spot", "clamp", "periodic", "mirror", old, old.upper()])
    return old


def _weird_value(rng: random.Random, sentinels: dict[str, str]) -> Any:
    r = rng.random()
    def sentinel(text: str) -> str:
        tag = _SENTINEL.format(len(sentinels))
        sentinels[tag] = text
        return tag
    if r < 0.2:
        return rng.choice(["x", [], {}, True, False, None, [[1]], 5, [1, 2], [1, "a", None],
                           {"a": 1}, "1", "[1, 2, 3]", -5, 0.5])
    if r < 0.45:
        return rng.choice([float("nan"), float("inf"), -float("inf"), 1e10, 2 ** 31,
                           2 ** 31 - 1, 2 ** 63, -2 ** 63, 2 ** 64, 1e39, 1e308, -1e308, -1,
                           -1e-300, 0, 0.0, -0.0, 1e-320, 4.9e-324, 3.5e38])
    if r < 0.55:
        return int("9" * rng.choice([20, 400]))
    if r < 0.65:
        return sentinel(rng.choice(["1e999", "-1e999", "1" + "0" * 400 + ".5", "0e-99999",
                                    "[" * 100000 + "]" * 100000, "[" * 1000 + "]" * 1000,
                                    "{\"a\":" * 5000 + "1" + "}" * 5000]))
    if r < 0.9:
        return rng.choice(PATH_TRICKS)
    return [rng.choice([1, "x", None, float("nan")]) for _ in range(rng.choice([0, 1, 2, 4, 3]))]


_SCENE_KEYS = ["shader", "defines", "include", "params", "camera", "medium", "beams",
               "textures", "render", "output", "sigma_s", "sigma_a", "phase", "g", "target",
               "width", "height", "fov", "position", "look_at", "up", "matrix", "depth",
               "kernel", "lanes", "tile", "binning", "specialise", "time", "frame",
               "cull_tolerance", "count", "radius", "seed", "bounds", "max_length",
               "cone_angle", "generator", "direction", "power", "c1", "c2", "albedo", "z",
               "file", "wrap"]


def mutate_scene(rng: random.Random, doc: dict[str, Any], notes: list[str],
                 mutated: set[str]) -> tuple[Any, dict[str, str]]:
    """1-3 value-level mutations; returns the document and the text of its sentinels."""
    sentinels: dict[str, str] = {}
    for _ in range(rng.choice([1, 1, 2, 3])):
        paths = [p for p in _paths(doc) if p]
        op = rng.choices(["value", "plausible", "delete", "add", "empty", "wrap", "type-top",
                          "list-item"], [35, 35, 8, 8, 4, 4, 2, 8])[0]
        if op == "type-top":
            doc = rng.choice([[doc], 5, "scene", None, []])
            notes.append("top-level value")
            mutated.add("<top>")
            break
        if not isinstance(doc, dict) or not paths:
            break
        path = rng.choice(paths)
        parent = _get(doc, path[:-1])
        key = path[-1]
        named = [str(k) for k in path if isinstance(k, str)]
        mutated.update(named[-1:])
        if op == "value":
            parent[key] = _weird_value(rng, sentinels)
        elif op == "plausible":
            parent[key] = _plausible(rng, parent[key])
        elif op == "delete":
            del parent[key]
        elif op == "add":
            target = parent if isinstance(parent, dict) else doc
            new = rng.choice(_SCENE_KEYS + ["zz_unknown", "Camera", "widht", "", "\u00e9",
                                            "__proto__", "a.b", "*/"])
            target[new] = _weird_value(rng, sentinels) if rng.random() < 0.7 else 1
            mutated.add(new)
            path = path[:-1] + (new,)
        elif op == "empty":
            parent[key] = rng.choice([[], {}, ""])
        elif op == "wrap":
            parent[key] = rng.choice([[parent[key]], {"value": parent[key]}])
        elif op == "list-item":
            lists = [p for p in paths if isinstance(_get(doc, p), list)]
            if lists:
                path = rng.choice(lists)
                lst = _get(doc, path)
                named = [str(k) for k in path if isinstance(k, str)]
                mutated.update(named[-1:])
                r = rng.random()
                if r < 0.3 and lst:
                    lst.pop(rng.randrange(len(lst)))
                elif r < 0.6:
                    lst.append(_weird_value(rng, sentinels))
                elif lst:
                    lst[rng.randrange(len(lst))] = _weird_value(rng, sentinels)
        notes.append(f"{op} {'.'.join(map(str, path))}")
    return doc, sentinels


def scene_text(doc: Any, sentinels: dict[str, str]) -> str:
    text = json.dumps(doc, indent=1)
    for tag, raw in sentinels.items():
        text = text.replace(json.dumps(tag), raw)
    return text


def mutate_scene_text(rng: random.Random, text: str, notes: list[str]) -> bytes:
    """A change that breaks the file as a whole: syntax, encoding, size."""
    op = rng.choice(["truncate", "bom", "bad-utf8", "comment", "trailing-comma", "duplicate-key",
                     "nan-text", "empty", "garbage", "nul"])
    notes.append(f"text {op}")
    if op == "truncate":
        text = text[:rng.randint(0, len(text))]
    elif op == "comment":
        text = "// a comment\n" + text
    elif op == "trailing-comma":
        text = text.rstrip().rstrip("}") + ",}"
    elif op == "duplicate-key":
        text = text.replace("{", '{"camera": 1, ', 1)
    elif op == "nan-text":
        text = re.sub(r"\b\d+(\.\d+)?\b", rng.choice(["NaN", "Infinity", "-Infinity", "nan"]),
                      text, count=1)
    elif op == "empty":
        text = ""
    elif op == "garbage":
        text = "".join(rng.choice("{}[]\",:0123456789eE.-+ \ntrufalsn") for _ in range(200))
    data = text.encode("utf-8", "surrogatepass")
    if op == "bom":
        data = b"\xef\xbb\xbf" + data
    elif op == "bad-utf8":
        data = data.replace(b'"', b'"\xff', 1)
    elif op == "nul":
        data = data[:10] + b"\x00" + data[10:]
    return data


def _copy_example(name: str, folder: Path, rng: random.Random) -> dict[str, Any]:
    """The example's scene (shrunk to a tiny render) with its files, in ``folder``."""
    src = ROOT / "examples" / name
    for f in sorted(src.iterdir()):
        if f.suffix == ".npz":
            (folder / f.name).write_bytes(_npz_bytes(_small_curves(rng.choice([1, 2, 3]))))
        elif f.is_file() and f.suffix in (".bsl", ".png", ".obj", ".usda"):
            shutil.copy(f, folder / f.name)
    doc = json.loads((src / "scene.json").read_text())
    doc["camera"]["width"], doc["camera"]["height"] = IMAGE_SIZE
    for part in doc["beams"] if isinstance(doc["beams"], list) else [doc["beams"]]:
        if isinstance(part, dict) and "count" in part:
            part["count"] = rng.choice([1, 5, 12])
            if "radius" in part:
                part["radius"] = max(part["radius"], 0.1)
    doc["output"] = "out.exr"
    return doc


def _scene_run(path: Path, opencl: bool = False) -> str:
    sc = beamsl.load_scene(path)
    pixels = sc.camera.width * sc.camera.height
    nbeams = len(sc.beams)
    opencl_source(sc.shader, sc.params, sc.medium, sc.options)
    nseg = len(sc.beams.segments(sc.camera.position).length) if nbeams < IMPOSSIBLE else nbeams
    if not opencl and loop_trips(sc.shader) > MAX_INTERP_TRIPS:
        return f"accepted; interpreter render skipped ({loop_trips(sc.shader)} loop trips)"
    if pixels * max(nseg, 1) <= MAX_PAIRS or pixels > IMPOSSIBLE or nbeams > IMPOSSIBLE:
        res = sc.render("opencl" if opencl else "interp")
        return f"rendered {res.image.shape}"
    return f"accepted; render skipped ({pixels} pixels x {nseg} segments)"


def gen_scene(cid: CaseId, folder: Path, opencl: bool = False,
              examples: Sequence[str] = EXAMPLES) -> Probe:
    rng = cid.rng()
    example = rng.choice(examples)
    doc = _copy_example(example, folder, rng)
    notes = [f"from {example}"]
    mutated: set[str] = set()
    places = {"scene.json"}
    whole = False
    r = rng.random()
    if r < 0.12:
        data = mutate_scene_text(rng, scene_text(doc, {}), notes)
        whole = True
    else:
        if r < 0.3:  # the scene's shader is mutated too
            shader = folder / doc["shader"]
            shader.write_text(mutate_source(rng, shader.read_text(), notes), "utf-8",
                              "surrogatepass")
            places.add(doc["shader"])
        doc, sentinels = mutate_scene(rng, doc, notes, mutated)
        data = scene_text(doc, sentinels).encode("utf-8", "surrogatepass")
        whole = "<top>" in mutated
    path = folder / "scene.json"
    path.write_bytes(data)
    # files the scene names may be where a refusal points (the shader, textures, beams)
    places |= {f.name for f in folder.iterdir()} - {"input.txt"}
    places |= {p for p in PATH_TRICKS if len(p) > 2} | {"etc/passwd"}
    places.add(str(folder))   # any file in the scene's folder
    keys = mutated | _key_names(doc if isinstance(doc, (dict, list)) else {})
    return Probe(notes, places, keys, lambda: _scene_run(path, opencl), whole,
                 call=f"beamsl.load_scene({str(path)!r}).render('interp')", main=str(path))


# --- beam files --------------------------------------------------------------------------

def _base_beams(rng: random.Random) -> dict[str, Any]:
    n = rng.choice([1, 3, 6])
    straight = {
        "format": np.array("beamsl-beams-1"),
        "start": rng.choice([np.zeros((n, 3)), np.linspace(-1, 1, 3 * n).reshape(n, 3)]),
        "direction": np.tile([0.2, 1.0, 0.1], (n, 1)),
        "length": np.full(n, 2.0),
        "radius": rng.choice([np.array(0.2), np.full(n, 0.25)]),
        "power": rng.choice([np.ones((n, 3)), np.linspace(0.5, 2, n)]),
    }
    if rng.random() < 0.5:
        straight["beam_id"] = np.arange(n, dtype=rng.choice([np.int32, np.int64]))
    if rng.random() < 0.5:
        straight["attr_hue"] = np.linspace(0, 1, n)
    kind = rng.choice(["straight", "curves", "both"])
    if kind == "straight":
        return straight
    curves = _small_curves(rng.choice([1, 2, 3]))
    if kind == "curves":
        return curves
    straight["attr_hue"] = np.linspace(0, 1, n)
    return {**curves, **{k: v for k, v in straight.items() if k != "format"}}


_BEAM_KEYS = ["start", "direction", "length", "radius", "power", "beam_id", "attr_hue",
              "curve_vertices", "curve_offsets", "curve_radius", "curve_power", "curve_beam_id",
              "curve_attr_hue", "format"]


def _weird_array(rng: random.Random, a: np.ndarray) -> np.ndarray:
    op = rng.choice(["dtype", "shape", "values", "empty", "scalar", "values", "values"])
    if op == "dtype":
        t = rng.choice([np.int8, np.uint64, np.bool_, np.complex128, np.float16, np.float32,
                        "U5", "S3", "datetime64[s]", "V8", [("a", "f8"), ("b", "i4")], np.int64])
        try:
            return a.astype(t)
        except (TypeError, ValueError):
            return np.zeros(a.shape, dtype=t)
    if op == "shape":
        r = rng.random()
        if r < 0.3 and a.ndim >= 2:
            return a.T
        if r < 0.6:
            return a.reshape(a.shape + (1,))
        return np.concatenate([a.reshape(-1), [1.0]]) if a.size else np.ones((2, 4))
    if op == "empty":
        return np.zeros((0,) + a.shape[1:], dtype=a.dtype)
    if op == "scalar":
        return np.array(rng.choice([1.0, 0.0, -1.0, np.nan, 7]))
    if a.dtype.kind not in "iufb":
        return np.array(rng.choice(["", "beamsl-beams-1 ", "\u00e9"]))
    b = np.array(a, dtype=np.float64 if a.dtype.kind not in "iu" else a.dtype, copy=True)
    if b.size == 0:
        return b
    flat = b.reshape(-1)
    k = rng.randrange(flat.size)
    if b.dtype.kind in "iu":
        flat[k] = rng.choice([-1, 0, 2 ** 31 - 1, np.iinfo(b.dtype).max, np.iinfo(b.dtype).min,
                              10 ** 6, flat.size])
    else:
        flat[k] = rng.choice([np.nan, np.inf, -np.inf, 1e39, -1e39, 1e308, 0.0, -0.0, -1.0,
                              1e-40, 1e-320, 5e-324, 1e20])
    if rng.random() < 0.2:
        flat[:] = flat[k]
    return b


def _crafted_npy(rng: random.Random) -> bytes:
    """An .npy member whose header lies: a huge shape over little data, or a pickle."""
    shape = rng.choice([(2 ** 40, 3), (2 ** 31, 3), (3, 2 ** 62), (-1, 3)])
    header = "{'descr': '<f8', 'fortran_order': False, 'shape': %r, }" % (shape,)
    if rng.random() < 0.3:
        header = "{'descr': '|O', 'fortran_order': False, 'shape': (1,), }"
    header += " " * (63 - len(header) % 64) + "\n"
    return b"\x93NUMPY\x01\x00" + len(header).to_bytes(2, "little") + header.encode() + \
        b"\x00" * 48


def mutate_beam_file(rng: random.Random, arrays: dict[str, Any], notes: list[str],
                     keys: set[str]) -> tuple[bytes, bool]:
    """(file bytes, whether the container is broken as a whole)."""
    for _ in range(rng.choice([0, 1, 1, 2, 3])):
        op = rng.choices(["array", "delete", "add", "format", "rename"], [60, 12, 12, 8, 8])[0]
        names = sorted(arrays)
        key = rng.choice(names) if names else "start"
        keys.add(key)
        if op == "array" and key in arrays:
            arrays[key] = _weird_array(rng, np.asarray(arrays[key]))
        elif op == "delete" and key in arrays:
            del arrays[key]
        elif op == "add":
            new = rng.choice(_BEAM_KEYS + ["colour", "attr_", "attr_1x", "attr_a-b",
                                           "curve_attr_other", "attr_other", "Start",
                                           "attr_" + "x" * 300])
            keys.add(new)
            arrays[new] = rng.choice([np.ones(3), np.ones((3, 3)), np.array("x"), np.arange(4)])
            key = new
        elif op == "format":
            arrays["format"] = rng.choice([np.array("beamsl-beams-2"), np.array(b"beamsl-beams-1"),
                                           np.array(1), np.array(["beamsl-beams-1"] * 2),
                                           np.array(""), np.array("beamsl-beams-1\n")])
            key = "format"
        elif op == "rename" and key in arrays:
            new = key.upper() if rng.random() < 0.5 else key + "s"
            arrays[new] = arrays.pop(key)
            keys.add(new)
        notes.append(f"{op} {key}")
    try:
        data = _npz_bytes(arrays, rng.random() < 0.4)
    except (ValueError, TypeError) as exc:  # an array NumPy itself cannot save
        notes.append(f"unsavable ({type(exc).__name__}); saved as pickle")
        data = _npz_bytes({k: np.asarray(v, dtype=object) for k, v in arrays.items()})
    if rng.random() < 0.25:
        op = rng.choice(["truncate", "bitflip", "zero", "random", "junk", "lying-header",
                         "pickle", "not-npy", "dir-entry", "text"])
        notes.append(f"container {op}")
        if op == "truncate":
            return data[:rng.randint(0, len(data))], True
        if op == "bitflip":
            b = bytearray(data)
            for _ in range(rng.choice([1, 4, 32])):
                k = rng.randrange(len(b))
                b[k] ^= 1 << rng.randrange(8)
            return bytes(b), True
        if op == "zero":
            return b"", True
        if op == "random":
            return bytes(rng.randrange(256) for _ in range(rng.choice([10, 1000]))), True
        if op == "junk":
            return data + b"\x00junk" * 100, True
        if op == "text":
            return b"format=beamsl-beams-1\nstart=0,0,0\n", True
        buf = io.BytesIO(data)
        with zipfile.ZipFile(buf, "a") as z:
            if op in ("lying-header", "pickle"):
                keys.add("start")
                z.writestr("start.npy" if "start.npy" not in z.namelist() else "radius2.npy",
                           _crafted_npy(rng))
            elif op == "not-npy":
                z.writestr("power.txt", "1 2 3")
            else:
                z.writestr("sub/", b"")
        return buf.getvalue(), True
    return data, False


def _beams_run(path: Path, opencl: bool = False) -> str:
    beams = beamsl.load_beams(path)
    n = len(beams)
    fx = fixture()
    seg = beams.segments(fx.camera.position)
    w, h = IMAGE_SIZE
    if len(seg.length) * w * h > MAX_PAIRS:
        return f"accepted {n} beams; render skipped"
    return _tiny_render(fx.physical, beams, backend="opencl" if opencl else "interp")


def gen_beams(cid: CaseId, folder: Path, opencl: bool = False) -> Probe:
    rng = cid.rng()
    arrays = _base_beams(rng)
    notes: list[str] = [f"base {sorted(arrays)}"]
    keys: set[str] = set()
    data, whole = mutate_beam_file(rng, arrays, notes, keys)
    name = rng.choice(["beams.npz", "beams.npz", "beams.npz", "beams.NPZ", "beams", "b*/.npz"])
    path = place(folder, name)
    path.write_bytes(data)
    keys |= set(arrays) | {"beam", "curve"}
    keys |= {re.sub(r"^(curve_)?attr_", "", k) for k in keys}   # attributes by their names
    return Probe(notes, {str(path), name}, keys, lambda: _beams_run(path, opencl), whole,
                 call=f"beamsl.load_beams({str(path)!r})", main=str(path))


# --- the command line --------------------------------------------------------------------

def _flag_pool(command: str) -> list[list[str]]:
    common = [["-I", "/nonexistent"], ["-I", ""], ["-D", "X"], ["-D", "A=B=C"], ["-D", "1X=2"],
              ["-D", "ft=1"], ["-D", "=1"], ["-D", "A\nB=1"], ["-W", "W001"], ["-Wall"],
              ["-Werror"], ["-W", "zzz"], ["-Wno-W001"], ["-w"]]
    if command == "check":
        return common + [["--json"]]
    if command == "info":
        return common + [["--json"]]
    if command == "compile":
        return common + [["-E", "ast"], ["-E", "ir"], ["-E", "opt-ir"], ["-E", "cl"],
                         ["-E", "zz"], ["-O0"], ["--lanes", "4"], ["--lanes", "3"],
                         ["--param", "rings=3"], ["--param", "rings=NaN"], ["--param", "x"],
                         ["--param", "rings=1e400"], ["--param", "=1"], ["-o", "out.cl"],
                         ["-o", "missing/dir/out.cl"], ["-o", "/dev/full"]]
    return common + [
        ["--size", "0x90"], ["--size", "100000x100000"], ["--size", "70000x70000"],
        ["--size", "axb"], ["--size", "8x"], ["--size", "-1x5"], ["--size", "1e3x2"],
        ["--size", "4x4"], ["--size", "1x1"], ["--size", "99999999999999999999x1"],
        ["--param", "rings=NaN"], ["--param", "rings=1e400"], ["--param", "gain=[1,2]"],
        ["--param", "x=1"], ["--param", "="], ["--param", "ramp=/dev/zero"],
        ["--param", "ramp=../../etc/passwd"], ["--param", "noise_scale=\"x\""],
        ["--cull", "-1"], ["--cull", "nan"], ["--cull", "1e-2"], ["--cull", "inf"],
        ["--time", "inf"], ["--time", "nan"], ["--time", "1e39"], ["--frame", "-1e300"],
        ["--lanes", "4"], ["--lanes", "5"], ["--no-binning"], ["-O0"], ["--debugnan"],
        ["--half"], ["--float"], ["--device", "zz"], ["--shader", "/dev/zero"],
        ["--shader", "nonexistent.bsl"], ["--shader", "../../etc/passwd"],
        ["-o", "out.xyz"], ["-o", "missing/dir/out.exr"], ["-o", "out.png"], ["-o", ""],
        ["-o", "a*/b.exr"], ["-o", "out.jpg"], ["-o", "/dev/full"], ["--backend", "zz"],
    ]


def _cli_text(argv: Sequence[str]) -> tuple[int | None, str, str, BaseException | None]:
    from beamsl.cli import main
    out, err = io.StringIO(), io.StringIO()
    rc: int | None = None
    exc: BaseException | None = None
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            rc = main(list(argv))
        except SystemExit as e:  # argparse's usage errors
            rc = e.code if isinstance(e.code, int) else 2
        except Exception as e:  # noqa: BLE001 - a traceback the CLI let through
            exc = e
    return rc, out.getvalue(), err.getvalue(), exc


def judge_cli(rc: int | None, stdout: str, stderr: str, probe: Probe) -> str:
    """The CLI's outcome: a note for ok, or raises Finding/BeamslError-equivalent."""
    text = stdout + stderr
    if "beamsl bug" in text:
        raise Finding("'beamsl bug' message", _clip(text))
    if "Traceback (most recent call last)" in stderr:
        last = [ln for ln in stderr.strip().splitlines() if ln and not ln.startswith(" ")][-1:]
        raise Finding(f"traceback in CLI output: {_clip(''.join(last), 80)}", _clip(stderr))
    if rc == 0:
        return "exit 0"
    if rc == 2:
        if "error" not in stderr and "usage" not in stderr:
            raise Finding("exit 2 without a message", _clip(stderr))
        return "usage error"
    if rc == 1 and stdout.lstrip().startswith("["):   # --json diagnostics
        try:
            diags = json.loads(stdout)
        except ValueError:
            raise Finding("--json output is not JSON", _clip(stdout)) from None
        for d in diags:
            if d.get("severity") != "error":
                continue
            span = d.get("span") or {}
            text = f"{span.get('file', '')}:{span.get('line', 0)}:{span.get('col', 0)}: " \
                if span.get("file") else ""
            problem = location_problem(text + str(d.get("message")), probe)
            if problem:
                raise Finding(problem + " (CLI --json)", _clip(json.dumps(d)))
        raise CliRefusal(_clip(stdout, 300))
    if rc == 1:
        for p in sorted(probe.places, key=len, reverse=True):   # names with newlines
            if p and "\n" in p:
                stderr = stderr.replace(p, "<place>")
        probe.places.add("<place>")
        errors = [ln for ln in stderr.split("\n") if re.search(r"\berror(\[\w+\])?:", ln)]
        if not errors:
            raise Finding("exit 1 without an error line", _clip(text))
        for ln in errors:
            m = re.match(r"(.+?): error\[E\d+\]: ", ln)
            if m and m.group(1) in probe.places:   # a diagnostic about the file as a whole
                continue
            problem = location_problem(ln, probe)
            if problem:
                raise Finding(problem + " (CLI)", _clip(ln))
        raise CliRefusal(_clip(errors[0], 300))
    raise Finding(f"exit status {rc}", _clip(text))


def _slow_in_interp(scene: Path) -> bool:
    """Whether the scene's shader compiles with loops too long for the interpreter."""
    try:
        name = json.loads(scene.read_text(encoding="utf-8"))["shader"]
        return loop_trips(beamsl.compile(scene.parent / name)) > MAX_INTERP_TRIPS
    except Exception:  # noqa: BLE001 - any fault is the CLI's to report, not this check's
        return False


def gen_cli(cid: CaseId, folder: Path, opencl: bool = False, subprocess_run: bool = False
            ) -> Probe:
    rng = cid.rng()
    command = rng.choices(["check", "info", "compile", "render"], [25, 10, 20, 45])[0]
    sub = CaseId("scene" if command == "render" else "shader", cid.seed, cid.index)
    notes = [f"beamslc {command}"]
    flags: list[str] = []
    if command == "render":
        if rng.random() < 0.35:   # a valid scene with odd flags
            doc = _copy_example(rng.choice(EXAMPLES), folder, rng)
            (folder / "scene.json").write_text(json.dumps(doc))
            probe = Probe([], {"scene.json"} | {f.name for f in folder.iterdir()},
                          _key_names(doc), lambda: None)
        else:
            probe = gen_scene(sub, folder)
        target = str(folder / "scene.json")
        base = ["--quiet"] if rng.random() < 0.9 else []
        base += ["--backend", "opencl" if opencl else "interp", "-o", str(folder / "out.exr")]
    else:
        rng2 = sub.rng()
        name, text = pick_source(rng2)
        probe = Probe([f"from {name}"], set(), set(), lambda: None)
        if rng.random() < 0.8:
            text = mutate_source(rng2, text, probe.notes)
        fname = rng.choice(["shader.bsl"] * 6 + HOSTILE_NAMES)
        path = place(folder, fname)
        data = text.encode("utf-8", "surrogatepass")
        if rng.random() < 0.2:
            data = mutate_bytes(rng, data, probe.notes)
        path.write_bytes(data)
        target = str(path)
        base = []
        # the file itself, and files it names (#include, textures) are places
        probe.places |= {fname, target} | _literals(text)
    for _ in range(rng.choice([0, 1, 1, 2, 3])):
        f = rng.choice(_flag_pool(command))
        f = [x if not x.startswith(("out.", "missing/", "a*/")) else str(folder / x) for x in f]
        flags += f
        probe.places.add(f[0])
        probe.keys.add(f[0])
    if command == "render" and "--size" not in flags:
        flags += ["--size", "%dx%d" % IMAGE_SIZE]
    argv = [command, target, *base, *flags]
    if command == "render":   # a later -o wins: the mutated one when there is one
        pass
    notes = probe.notes + notes + [f"flags {flags}"]
    # a file named on the command line is a place too (as typed, or its name)
    places = probe.places | {v for x in flags if ("/" in x or "." in x) and len(x) > 2
                             and not x.startswith("-") for v in (x, Path(x).name)}
    places |= {f"'{x}'" for x in flags if not x.startswith("-")}   # a flag's value, quoted
    cmd = str(Path(sys.executable).parent / "beamslc")

    def run() -> str:
        if "interp" in argv and _slow_in_interp(folder / "scene.json"):
            argv[argv.index("interp")] = "opencl"
        if subprocess_run:
            try:
                p = subprocess.run([cmd, *argv], capture_output=True, timeout=HARD_TIMEOUT_S,
                                   cwd=folder)
            except subprocess.TimeoutExpired:
                raise FuzzTimeout() from None
            # bytes decoded by hand: text mode would turn a '\r' of a file name into '\n'
            out, err = (b.decode("utf-8", "backslashreplace") for b in (p.stdout, p.stderr))
            return judge_cli(p.returncode if p.returncode >= 0 else 128 - p.returncode,
                             out, err, final)
        rc, out, err, exc = _cli_text(argv)
        if exc is not None:
            raise exc
        return judge_cli(rc, out, err, final)

    final = Probe(notes, places | {str(folder)}, probe.keys, run, probe.whole_file,
                  call=("beamslc " if subprocess_run else "beamsl.cli.main ") + repr(argv),
                  main=target)
    return final


# --- self-test: the harness must see each kind of bug ------------------------------------

def gen_selftest(cid: CaseId, folder: Path) -> Probe:
    """Known bugs of each class, so a test proves the harness reports them."""
    def run() -> str:
        i = cid.index
        if i == 0:
            return "fine"
        if i == 1:
            raise BeamslError("a located refusal: 'count' must be >= 1", "scene.json")
        if i == 2:
            {}["missing"]
        if i == 3:
            raise BeamslError("no location")
        if i == 4:
            print("OpenCL build failed (a beamsl bug; please report it)", file=sys.stderr)
            return "printed"
        if i == 5:
            while True:
                pass
        if i == 6:  # a hang the worker's alarm cannot interrupt
            signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGALRM})
            time.sleep(3600)
        if i == 7:
            os._exit(9)
        raise BeamslError("refusal naming the file but no key", "scene.json")
    return Probe([f"selftest {cid.index}"], {"scene.json"}, {"count"}, run)


GENERATORS: dict[str, Callable[[CaseId, Path], Probe]] = {
    "shader": gen_shader, "scene": gen_scene, "beams": gen_beams, "cli": gen_cli,
    "selftest": gen_selftest,
}


def with_opencl(kind: str) -> Callable[[CaseId, Path], Probe]:
    base = GENERATORS[kind]
    return lambda cid, folder: base(cid, folder, opencl=True)  # type: ignore[call-arg]


def cli_subprocess(cid: CaseId, folder: Path) -> Probe:
    return gen_cli(cid, folder, subprocess_run=True)


# Variants run through the same kinds: "<kind>+cl" renders with OpenCL, "cli+proc" runs the
# real beamslc executable.
for _k in ("shader", "scene", "beams", "cli"):
    GENERATORS[_k + "+cl"] = with_opencl(_k)
GENERATORS["cli+proc"] = cli_subprocess
GENERATORS["shader+loop"] = lambda cid, folder: gen_shader(cid, folder, loop=True)
GENERATORS["scene+lights"] = lambda cid, folder: gen_scene(cid, folder, examples=LIGHT_EXAMPLES)
GENERATORS["scene+generators"] = lambda cid, folder: gen_scene(cid, folder,
                                                               examples=GENERATOR_EXAMPLES)
GENERATORS["scene+shot"] = lambda cid, folder: gen_scene(cid, folder, examples=SHOT_EXAMPLES)
GENERATORS["scene+lights+cl"] = lambda cid, folder: gen_scene(cid, folder, examples=LIGHT_EXAMPLES,
                                                              opencl=True)


# --- running plans in supervised worker processes ----------------------------------------

def _worker(plan: list[CaseId], results: Path, scratch: Path, keep: Path | None,
            soft_s: float) -> None:
    os.chdir(scratch)   # texture names that are not files in the scene resolve here
    import warnings
    warnings.simplefilter("ignore")
    with results.open("a", encoding="utf-8") as out:
        for cid in plan:
            out.write(json.dumps({"begin": str(cid), "t": time.time()}) + "\n")
            out.flush()
            folder = scratch / cid.slug
            o = execute(cid, folder, soft_s)
            if o.status == "bug" and keep is not None:
                save_case(cid, folder, o, keep)
            shutil.rmtree(folder, ignore_errors=True)
            out.write(json.dumps({"outcome": asdict(o)}, ensure_ascii=True) + "\n")
            out.flush()
            if o.bug == "hang":   # state after an interrupted call is not to be trusted
                return


def _slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", text)[:90].strip("_") or "bug"


def save_case(cid: CaseId, folder: Path, o: Outcome, keep: Path) -> Path:
    """Copy a case's files and a description of its bug under ``keep``."""
    dest = keep / _slug(o.bug or "bug") / cid.slug
    if folder.exists():
        shutil.copytree(folder, dest, dirs_exist_ok=True, symlinks=True)
    dest.mkdir(parents=True, exist_ok=True)
    (dest / "case.json").write_text(json.dumps({
        **asdict(o), "repro": f".venv/bin/python tests/fuzzing.py repro "
                              f"{cid.kind} {cid.seed} {cid.index}"}, indent=2, ensure_ascii=True))
    return dest


def _limit_memory() -> None:
    resource.setrlimit(resource.RLIMIT_AS, (MEMORY_LIMIT, MEMORY_LIMIT))
    os.setsid()


class _Slot:
    """One worker process and the part of the plan it has yet to finish."""

    def __init__(self, n: int, plan: list[CaseId], base: Path, keep: Path | None,
                 soft_s: float, corpus: str) -> None:
        self.n, self.todo, self.base, self.keep, self.soft_s = n, list(plan), base, keep, soft_s
        self.corpus = corpus
        self.proc: subprocess.Popen | None = None
        self.pos = 0
        self.current: tuple[CaseId, float] | None = None
        self.launches = 0
        self.started = False
        self.failed_starts = 0

    def launch(self) -> None:
        self.launches += 1
        self.results = self.base / f"worker{self.n}-{self.launches}.jsonl"
        self.results.touch()
        self.pos = 0
        planfile = self.base / f"plan{self.n}-{self.launches}.json"
        planfile.write_text(json.dumps([[c.kind, c.seed, c.index] for c in self.todo]))
        scratch = self.base / f"scratch{self.n}"
        scratch.mkdir(exist_ok=True)
        env = dict(os.environ, OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1",
                   PYTHONHASHSEED="0", PYTHONPATH=str(ROOT), **{CORPUS_ENV: self.corpus})
        log = open(self.base / f"worker{self.n}.log", "ab")
        self.proc = subprocess.Popen(
            [sys.executable, str(Path(__file__).resolve()), "worker", "--plan", str(planfile),
             "--results", str(self.results), "--scratch", str(scratch), "--soft",
             str(self.soft_s)] + (["--keep", str(self.keep)] if self.keep else []),
            stdout=log, stderr=log, stdin=subprocess.DEVNULL, env=env,
            preexec_fn=_limit_memory)
        log.close()
        self.current = None
        self.started = False

    def poll(self, hard_s: float, sink: Callable[[Outcome], None]) -> bool:
        """Read new results; restart the worker after a hang or death; False when done."""
        assert self.proc is not None
        rc = self.proc.poll()   # before reading, so an exit after the last line is seen
        with self.results.open("r", encoding="utf-8") as f:
            f.seek(self.pos)
            while True:
                line = f.readline()
                if not line.endswith("\n"):
                    break
                self.pos = f.tell()
                msg = json.loads(line)
                self.started = True
                if "begin" in msg:
                    kind, seed, index = msg["begin"].split("/")
                    self.current = (CaseId(kind, int(seed), int(index)), time.monotonic())
                else:
                    o = Outcome(**msg["outcome"])
                    self.todo = [c for c in self.todo if str(c) != o.case]
                    self.current = None
                    sink(o)
        overdue = self.current is not None and \
            time.monotonic() - self.current[1] > time_limit(self.current[0].kind, hard_s)
        if rc is None and not overdue:
            return True
        if rc is None:
            os.killpg(self.proc.pid, signal.SIGKILL)
            self.proc.wait()
        if self.current is not None:
            cid = self.current[0]
            bug = "hang" if overdue else f"worker died (exit status {rc})"
            o = Outcome(str(cid), cid.kind, cid.seed, cid.index, "bug", bug,
                        f"no result after {time_limit(cid.kind, hard_s):.0f} s" if overdue
                        else "",
                        round(time.monotonic() - self.current[1], 3))
            if self.keep is not None:
                save_case(cid, self.base / f"scratch{self.n}" / cid.slug, o, self.keep)
            shutil.rmtree(self.base / f"scratch{self.n}" / cid.slug, ignore_errors=True)
            self.todo = [c for c in self.todo if c != cid]
            sink(o)
        if not self.todo:
            return False
        self.failed_starts = 0 if self.started else self.failed_starts + 1
        if self.failed_starts >= 3:   # the worker cannot even start: say so for each input
            log = (self.base / f"worker{self.n}.log").read_text(errors="replace")[-2000:]
            for cid in self.todo:
                sink(Outcome(str(cid), cid.kind, cid.seed, cid.index, "bug",
                             "HARNESS worker cannot start", _clip(log)))
            self.todo = []
            return False
        self.launch()
        return True


def run_plan(plan: Sequence[CaseId], *, jobs: int = 1, soft_s: float = SOFT_TIMEOUT_S,
             hard_s: float = HARD_TIMEOUT_S, keep: Path | None = None,
             on_outcome: Callable[[Outcome], None] | None = None,
             workdir: Path | None = None, corpus: str = "all") -> list[Outcome]:
    """Run ``plan`` in ``jobs`` worker processes; every case gets exactly one Outcome.
    ``corpus="stable"`` leaves out the shaders quoted in the test modules."""
    results: list[Outcome] = []

    def sink(o: Outcome) -> None:
        results.append(o)
        if on_outcome:
            on_outcome(o)

    with contextlib.ExitStack() as stack:
        base = workdir or Path(stack.enter_context(tempfile.TemporaryDirectory(prefix="bslfuzz")))
        # cases spread by a hash of their id, so every worker gets a mix of kinds
        share = [[c for c in plan if zlib.crc32(str(c).encode()) % jobs == n] for n in range(jobs)]
        slots = [_Slot(n, share[n], base, keep, soft_s, corpus) for n in range(jobs)]
        live = [s for s in slots if s.todo]
        for s in live:
            s.launch()
        try:
            while live:
                time.sleep(0.05)
                live = [s for s in live if s.poll(hard_s, sink)]
        finally:
            for s in slots:
                if s.proc is not None and s.proc.poll() is None:
                    os.killpg(s.proc.pid, signal.SIGKILL)
                    s.proc.wait()
    order = {str(c): i for i, c in enumerate(plan)}
    return sorted(results, key=lambda o: order.get(o.case, 0))


def summarise(outcomes: Iterable[Outcome]) -> dict[str, Any]:
    """Counts per kind, bug classes with their first example, the slowest input."""
    outs = list(outcomes)
    per_kind: dict[str, dict[str, int]] = {}
    bugs: dict[str, list[Outcome]] = {}
    for o in outs:
        k = per_kind.setdefault(o.kind, {"inputs": 0, "ok": 0, "refusal": 0, "bug": 0})
        k["inputs"] += 1
        k[o.status] += 1
        if o.status == "bug":
            bugs.setdefault(o.bug or "?", []).append(o)
    slowest = max(outs, key=lambda o: o.seconds, default=None)
    return {"total": len(outs), "per_kind": per_kind, "bugs": bugs, "slowest": slowest}


def one_line(summary: dict[str, Any]) -> str:
    parts = [f"{k}: {v['inputs']} in, {v['ok']} ok, {v['refusal']} refused, {v['bug']} bugs"
             for k, v in sorted(summary["per_kind"].items())]
    return f"fuzz {summary['total']} inputs ({'; '.join(parts)})"


def _main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="tests/fuzzing.py", description=__doc__.split("\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    w = sub.add_parser("worker", help="(internal) run a plan, writing JSON lines")
    w.add_argument("--plan", required=True)
    w.add_argument("--results", required=True)
    w.add_argument("--scratch", required=True)
    w.add_argument("--keep")
    w.add_argument("--soft", type=float, default=SOFT_TIMEOUT_S)
    r = sub.add_parser("repro", help="rebuild one case and run it here, with its traceback")
    r.add_argument("kind", choices=sorted(GENERATORS))
    r.add_argument("seed", type=int)
    r.add_argument("index", type=int)
    r.add_argument("--dir", help="folder for the case's files (default: a temporary one)")
    p = sub.add_parser("run", help="run cases and print a summary of their outcomes")
    p.add_argument("--kind", choices=sorted(GENERATORS), action="append")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--count", type=int, default=20)
    p.add_argument("--jobs", type=int, default=1)
    p.add_argument("--keep", help="save every bug's input under this folder")
    p.add_argument("-v", action="store_true", help="print every outcome")
    args = ap.parse_args(argv)
    if args.cmd == "worker":
        plan = [CaseId(k, s, i) for k, s, i in json.loads(Path(args.plan).read_text())]
        _worker(plan, Path(args.results), Path(args.scratch),
                Path(args.keep) if args.keep else None, args.soft)
        return 0
    if args.cmd == "repro":
        cid = CaseId(args.kind, args.seed, args.index)
        folder = Path(args.dir or tempfile.mkdtemp(prefix="bslrepro"))
        folder.mkdir(parents=True, exist_ok=True)
        probe = GENERATORS[cid.kind](cid, folder)
        print(f"case {cid}: files in {folder}\n  mutations: {probe.notes}\n  call: {probe.call}")
        try:
            print("  result:", probe.run())
        except BaseException as exc:  # noqa: BLE001
            traceback.print_exc()
            print("  classified:", classify_exception(exc, probe))
        return 0
    kinds = args.kind or list(KINDS)
    plan = [CaseId(k, args.seed, i) for i in range(args.count) for k in kinds]
    outs = run_plan(plan, jobs=args.jobs, keep=Path(args.keep) if args.keep else None,
                    on_outcome=(lambda o: print(o.case, o.status, o.bug or "", o.detail[:150]
                                                .replace("\n", " | "))) if args.v else None)
    s = summarise(outs)
    print(one_line(s))
    for bug, items in sorted(s["bugs"].items(), key=lambda kv: -len(kv[1])):
        print(f"  {len(items):5d}  {bug}   e.g. {items[0].case}: {items[0].detail[:200]!r}")
    return 0


if __name__ == "__main__":
    sys.exit(_main())
