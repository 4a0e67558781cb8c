"""The C-like preprocessor of beamsl: comments, #include, macros and conditionals.

It works line by line (string and comment aware) and records, for every output column,
where that text came from, so that the parser's spans point into the original files:
copied text maps column for column, text produced by a macro maps to the macro's use site.
"""
from __future__ import annotations

import os
import re
import stat
from dataclasses import dataclass, field
from pathlib import Path
from typing import Mapping, NamedTuple, Sequence

from ..base.diagnostics import BeamslError, DiagnosticSink, Note, SourceCache, Span, show
from ..base.inputs import (MAX_SOURCE_BYTES, MAX_TOTAL_SOURCE_BYTES, OUTSIDE, UNCONFINED,
                     FileAccess, read_limited, size_text)

PREPROCESSOR_CODES: dict[str, str] = {
    "E001": "a source is not text: invalid UTF-8, a NUL byte, or a lone surrogate",
    "E002": "unterminated /* comment",
    "E030": "#include file not found",
    "E031": "#include cycle",
    "E032": "#include nested too deep, too many #includes, or too much included text",
    "E033": "malformed #include",
    "E034": "#error directive",
    "E035": "unknown preprocessor directive",
    "E036": "malformed #define or #undef",
    "E037": "bad macro call (argument count, unterminated argument list)",
    "E038": "macro expansion too deep or too large",
    "E039": "#elif/#else/#endif without a matching #if",
    "E040": "unterminated #if/#ifdef/#ifndef",
    "E041": "bad #if expression",
    "E042": "a shader kind's prelude file is missing",
    "E043": "a source file cannot be read (missing, not a regular file, or too large)",
    "E044": "an #include refused in confined mode: an absolute path, or outside the allowed "
            "folders",
}

MAX_INCLUDE_DEPTH = 64
MAX_INCLUDES = 4096  # files read or re-read in one run (repeated includes can multiply)
MAX_MACRO_DEPTH = 64
MAX_IF_DEPTH = 64
MAX_EXPANSION_CHARS = 4_000_000  # macro-produced text in one run, all lines together

_IDENT = r"[A-Za-z_][A-Za-z0-9_]*"
# string literal (possibly unterminated), C pp-number, identifier
_PP_TOKEN = re.compile(r'(?P<s>"(?:[^"\\]|\\.)*"?)|(?P<n>\.?\d(?:[eE][+-]|[A-Za-z0-9_.])*)|(?P<i>'
                       + _IDENT + ")")
_COMMENT_SCAN = re.compile(r'"(?:[^"\\]|\\.)*"?|//|/\*')
_DIRECTIVE = re.compile(r"\s*#\s*(" + _IDENT + r")?(.*)$", re.S)
_DEFINE = re.compile(r"\s*(" + _IDENT + r")(\(([^)]*)\))?(.*)$", re.S)
_NAME_ARG = re.compile(r"\s*(" + _IDENT + r")\s*(.*)$", re.S)
_INCLUDE_ARG = re.compile(r'\s*(?:"([^"]*)"|<([^>]*)>)\s*$')
_DEFINED = re.compile(r"\bdefined\s*(?:\(\s*(" + _IDENT + r")\s*\)|(" + _IDENT + r"))")
_IF_TOKEN = re.compile(r"\s*(?:(0[xX][0-9a-fA-F]+|\d+)[uUlL]*|(" + _IDENT
                       + r")|(\|\||&&|==|!=|<=|>=|<<|>>|[-+*/%<>!~&|^()?:]))")
_GUARD_START = re.compile(r"\s*#\s*ifndef\s+(" + _IDENT + r")\s*$")
_COND_OPEN = re.compile(r"\s*#\s*(if|ifdef|ifndef)\b")
_COND_MID = re.compile(r"\s*#\s*(elif|else)\b")
_COND_CLOSE = re.compile(r"\s*#\s*endif\b")


Pos = tuple[str, int, int, int, int]  # file, line, col, end_line, end_col (1-based, end exclusive)


class Segment(NamedTuple):
    """A run of one output line that has a single origin."""

    out_col: int  # 0-based column in the output line where the run starts
    file: str
    line: int
    col: int  # 1-based source column of out_col (the use site's start, for macro text)
    end_col: int  # 0 for copied text; the use site's exclusive end column for macro text


@dataclass
class Preprocessed:
    """Preprocessed text as lines, each with the segments that map it to its sources.

    ``cut_short`` is set when the main file ends inside an unterminated comment or a skipped
    ``#if`` block: the text stops early for a reason already reported, so the parser should
    not report the end of file again.  The first ``prelude_lines`` lines are the shader
    kind's prelude files.
    """

    lines: list[str]
    maps: list[tuple[Segment, ...]]
    files: list[str]
    cut_short: bool = False
    prelude_lines: int = 0

    @property
    def text(self) -> str:
        return "\n".join(self.lines)

    def origin(self, line: int, col: int) -> tuple[str, int, int]:
        """(file, line, column) in the original source of 1-based output ``line``:``col``."""
        if not self.lines:
            return (self.files[0] if self.files else "<string>", 1, 1)
        line = min(max(line, 1), len(self.lines))
        file, line, col, _, _ = source_range(self.maps[line - 1], col - 1, col)
        return (file, line, col)


def source_range(segs: tuple[Segment, ...], start: int, end: int) -> Pos:
    """Where 0-based columns ``start`` to ``end`` (exclusive) of an output line with these
    segments come from; text that starts in one origin and ends in another keeps to its
    first character, and macro text is its use site."""
    if len(segs) == 1 and not segs[0].end_col:
        s = segs[0]
        return (s.file, s.line, s.col + start - s.out_col, s.line, s.col + end - s.out_col)
    a = b = segs[0]
    for s in segs:
        if s.out_col <= start:
            a = s
        if s.out_col <= end - 1:
            b = s
    col = a.col if a.end_col else a.col + start - a.out_col
    if b.file != a.file or b.line != a.line:
        return (a.file, a.line, col, a.line, col + 1)
    end_col = b.end_col if b.end_col else b.col + end - b.out_col
    return (a.file, a.line, col, a.line, max(end_col, col + 1))


def decode_source(data: bytes, name: str, sink: DiagnosticSink,
                  where: Span | None = None) -> str | None:
    """The text of a source file, or None (after an E001 error) when it is not UTF-8 or
    holds a NUL byte (a binary file, never a shader: refusing it keeps its lines out of
    later messages)."""
    bad, what = data.find(b"\0"), "a NUL byte"
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as e:
        if bad < 0 or e.start < bad:
            bad, what = e.start, f"byte 0x{data[e.start]:02x}"
        text = ""
    if bad >= 0:
        line = data.count(b"\n", 0, bad) + 1
        col = bad - (data.rfind(b"\n", 0, bad) + 1) + 1
        reason = "not valid UTF-8" if what.startswith("byte") else "not a text file"
        sink.error("E001", f"{name} is {reason}: {what} at offset {bad} (line {line}, "
                           f"column {col})",
                   Span(name, line, col, line, col + 1),
                   [Note("included from here", where)] if where is not None else None)
        return None
    return text[1:] if text.startswith("\ufeff") else text


def _encodable(text: str) -> bool:
    try:
        text.encode("utf-8")
    except UnicodeEncodeError:
        return False
    return True


def check_text(text: str, name: str, sink: DiagnosticSink) -> bool:
    """Whether source ``text`` given as a Python str can be encoded (E001 at the first lone
    surrogate, in the line:col terms of the preprocessor's lines, when not)."""
    try:
        text.encode("utf-8")
    except UnicodeEncodeError as e:
        before = text[:e.start].splitlines(keepends=True)
        if not before or before[-1].splitlines()[0] != before[-1]:
            line, col = len(before) + 1, 1
        else:
            line, col = len(before), len(before[-1]) + 1
        sink.error("E001", f"{name} cannot be encoded as UTF-8: lone surrogate "
                           f"U+{ord(text[e.start]):04X} at character {e.start} (line {line}, "
                           f"column {col})", Span(name, line, col, line, col + 1))
        return False
    return True


@dataclass
class _Macro:
    name: str
    params: tuple[str, ...] | None  # None: object-like
    body: str
    parts: list[str | int] = field(default_factory=list)  # body split at parameter uses


@dataclass
class _File:
    key: str
    name: str
    lines: list[str]
    guard: str | None
    ends_in_comment: bool
    size: int  # characters, counted against MAX_TOTAL_SOURCE_BYTES each time it is processed


@dataclass
class _Cond:
    active: bool
    taken: bool
    seen_else: bool
    parent_active: bool
    span: Span


class _IfError(Exception):
    pass


def strip_comments(text: str, name: str, sink: DiagnosticSink) -> tuple[list[str], bool]:
    """The lines of ``text`` with comments blanked out (columns of the rest are kept), and
    whether the text ends inside an unterminated comment (reported as E002)."""
    lines = text.splitlines()
    out: list[str] = []
    open_at: tuple[int, int] | None = None
    for i, line in enumerate(lines):
        if open_at is None and "/" not in line:
            out.append(line)
            continue
        pos = 0
        pieces: list[str] = []
        if open_at is not None:
            end = line.find("*/")
            if end < 0:
                out.append("")
                continue
            pieces.append(" " * (end + 2))
            pos = end + 2
            open_at = None
        while True:
            m = _COMMENT_SCAN.search(line, pos)
            if m is None:
                pieces.append(line[pos:])
                break
            tok = m.group()
            if tok == "//":
                pieces.append(line[pos:m.start()])
                break
            if tok == "/*":
                pieces.append(line[pos:m.start()])
                end = line.find("*/", m.end())
                if end < 0:
                    open_at = (i + 1, m.start() + 1)
                    break
                pieces.append(" " * (end + 2 - m.start()))
                pos = end + 2
                continue
            pieces.append(line[pos:m.end()])
            pos = m.end()
        out.append("".join(pieces))
    if open_at is not None:
        ln, col = open_at
        sink.error("E002", "unterminated comment: '/*' has no matching '*/'",
                   Span(name, ln, col, ln, col + 2))
    return out, open_at is not None


def _include_guard(lines: list[str]) -> str | None:
    """The macro of a classic include guard spanning the whole file, if there is one."""
    sig = [i for i, ln in enumerate(lines) if ln.strip()]
    if len(sig) < 2:
        return None
    m = _GUARD_START.match(lines[sig[0]])
    if m is None:
        return None
    depth = 0
    for i in sig:
        ln = lines[i]
        if "#" not in ln:
            continue
        if _COND_OPEN.match(ln):
            depth += 1
        elif _COND_MID.match(ln) and depth == 1:
            return None
        elif _COND_CLOSE.match(ln):
            depth -= 1
            if depth == 0:
                return m.group(1) if i == sig[-1] else None
    return None


def _split_args(text: str, pos: int) -> tuple[list[str], int] | None:
    """Arguments of a macro call whose '(' is at ``text[pos]``: (args, index after ')')."""
    depth = 0
    args: list[str] = []
    start = pos + 1
    i = pos
    n = len(text)
    while i < n:
        c = text[i]
        if c == '"':
            m = _PP_TOKEN.match(text, i)
            i = m.end() if m is not None else i + 1
            continue
        if c == "(":
            depth += 1
        elif c == ")":
            depth -= 1
            if depth == 0:
                args.append(text[start:i].strip())
                return args, i + 1
        elif c == "," and depth == 1:
            args.append(text[start:i].strip())
            start = i + 1
        i += 1
    return None


def _skip_spaces(text: str, pos: int) -> int:
    n = len(text)
    while pos < n and text[pos] in " \t":
        pos += 1
    return pos


class Preprocessor:
    """One preprocessing run: a macro table, include state and the output being built."""

    def __init__(self, sink: DiagnosticSink, *, include_dirs: Sequence[Path] = (),
                 defines: Mapping[str, str] | None = None, stdlib_dir: Path | None = None,
                 sources: SourceCache | None = None, access: FileAccess = UNCONFINED) -> None:
        if stdlib_dir is None:
            from ..base.paths import STDLIB_DIR
            stdlib_dir = STDLIB_DIR
        self.sink = sink
        self.include_dirs = [Path(d) for d in include_dirs]
        self.stdlib_dir = Path(stdlib_dir)
        self.sources = sources
        self.access = access
        self.macros: dict[str, _Macro] = {}
        self.once: set[str] = set()
        self.cache: dict[str, _File] = {}
        self.stack: list[tuple[_File, Span | None]] = []
        self.lines: list[str] = []
        self.maps: list[tuple[Segment, ...]] = []
        self.files: list[str] = []
        self.budget = MAX_EXPANSION_CHARS
        self.main_key: str | None = None
        self.dir_keys: dict[Path, str] = {}  # folder -> its resolved path, for de-duplication
        self.cut_short = False
        self.includes = 0
        self.text_budget = MAX_TOTAL_SOURCE_BYTES
        self._budget_reported = False
        self._depth_reported = False
        self._names_re: re.Pattern[str] | None = None
        self._add_macro(_Macro("__BEAMSL__", None, "1"))
        for key, value in (defines or {}).items():
            self._command_line_define(key, value)

    # ------------------------------------------------------------ entry points

    def run(self, text: str, filename: str, prelude: Sequence[str] = ()) -> Preprocessed:
        """Preprocess the prelude files, then ``text`` (the contents of ``filename``)."""
        self.files.append(filename)
        if len(text) > MAX_SOURCE_BYTES:
            self.sink.error("E043", f"{show(filename, 160)} is too large: {len(text)} characters, "
                                    f"over the limit of {size_text(MAX_SOURCE_BYTES)}",
                            Span(filename, 0, 0, 0, 0))
            return Preprocessed([], [], self.files, True)
        main = self._make_file(_file_key(filename), filename, text)
        self.text_budget -= main.size
        self.main_key = main.key
        self.cut_short = main.ends_in_comment
        for name in prelude:
            found, _ = self._search(name, [self.stdlib_dir, *self.include_dirs])
            if found is None:
                self.sink.error("E042", f"the shader kind's prelude file '{name}' is not in the "
                                        f"stdlib folder {self.stdlib_dir}", None)
                continue
            self._include(found, None)
        prelude_lines = len(self.lines)
        self._process(main, None)
        return Preprocessed(self.lines, self.maps, self.files, self.cut_short, prelude_lines)

    # ------------------------------------------------------------ files

    def _make_file(self, key: str, name: str, text: str) -> _File:
        if self.sources is not None:
            self.sources.add(name, text)
        if name not in self.files:
            self.files.append(name)
        lines, ends_in_comment = strip_comments(text, name, self.sink)
        f = _File(key, name, lines, _include_guard(lines), ends_in_comment, len(text))
        self.cache[key] = f
        return f

    def _dir_key(self, d: Path) -> str:
        key = self.dir_keys.get(d)
        if key is None:
            try:
                key = str(d.resolve())
            except (OSError, RuntimeError, ValueError):
                key = str(d)
            self.dir_keys[d] = key
        return key

    def _unique_dirs(self, dirs: Sequence[Path]) -> list[Path]:
        """``dirs`` with each folder once (the first spelling, in order)."""
        seen: set[str] = set()
        out: list[Path] = []
        for d in dirs:
            key = self._dir_key(d)
            if key not in seen:
                seen.add(key)
                out.append(d)
        return out

    def _search(self, name: str, dirs: Sequence[Path]) -> tuple[Path | None, bool]:
        """The first ``name`` in ``dirs`` that exists and is no folder (a FIFO or device is
        found, to be refused when read), and whether a candidate was passed over for lying
        outside the confined folders.  Confined, the path found is the resolved one, so a
        symbolic link changed after the check cannot redirect the read."""
        outside = False
        for d in dirs:
            p: Path | None = d / name
            if self.access.confined:
                p = self.access.allowed(p)
                if p is None:
                    outside = True
                    continue
            try:
                if not stat.S_ISDIR(os.stat(p).st_mode):
                    return p, outside
            except (OSError, ValueError):
                continue
        return None, outside

    def _include(self, path: Path, where: Span | None) -> None:
        key = _file_key(str(path))
        if key in self.once:
            return
        f = self.cache.get(key)
        if f is not None and f.guard is not None and f.guard in self.macros:
            return
        if any(entry.key == key for entry, _ in self.stack):
            self._cycle_error(path, where)
            return
        if len(self.stack) >= MAX_INCLUDE_DEPTH:
            self.sink.error("E032", f"#include nested more than {MAX_INCLUDE_DEPTH} deep", where)
            return
        self.includes += 1
        if self.includes > MAX_INCLUDES:
            if self.includes == MAX_INCLUDES + 1:
                self.sink.error("E032", f"more than {MAX_INCLUDES} #includes processed", where)
            return
        if f is None:
            try:
                data = read_limited(path, MAX_SOURCE_BYTES, f"include file {show(str(path), 160)}")
            except BeamslError as e:
                self.sink.error("E043", e.message, where)
                return
            text = decode_source(data, str(path), self.sink, where)
            if text is None:
                return
            f = self._make_file(key, str(path), text)
            if f.guard is not None and f.guard in self.macros:
                return
        self.text_budget -= f.size
        if self.text_budget < 0:
            if self.text_budget + f.size >= 0:  # the first time only
                self.sink.error("E032", f"more than {size_text(MAX_TOTAL_SOURCE_BYTES)} of "
                                        "source text in one shader (the main file and each "
                                        "#include, counted every time it is included)", where)
            return
        self._process(f, where)

    def _cycle_error(self, path: Path, where: Span | None) -> None:
        key = _file_key(str(path))
        start = next(i for i, (entry, _) in enumerate(self.stack) if entry.key == key)
        chain = [entry.name for entry, _ in self.stack[start:]] + [self.stack[start][0].name]
        notes = [Note(f"{self.stack[k - 1][0].name} includes {self.stack[k][0].name} here",
                      self.stack[k][1]) for k in range(start + 1, len(self.stack))]
        self.sink.error("E031", "#include cycle: " + " -> ".join(chain), where, notes)

    # ------------------------------------------------------------ lines

    def _process(self, f: _File, where: Span | None) -> None:
        self.stack.append((f, where))
        conds: list[_Cond] = []
        lines = f.lines
        n = len(lines)
        i = 0
        while i < n:
            line = lines[i]
            active = not conds or conds[-1].active
            stripped = line.lstrip()
            if stripped.startswith("#"):
                first = i
                text = line
                while text.endswith("\\") and i + 1 < n:
                    i += 1
                    text = text[:-1] + " " + lines[i]
                self._directive(f, text, first + 1, len(line) - len(stripped) + 1, conds, active)
            elif active and stripped:
                self._emit(f.name, i + 1, line)
            i += 1
        for c in reversed(conds):
            self.sink.error("E040", "unterminated conditional: no #endif before the end of "
                                    "the file", c.span)
        if f.key == self.main_key and conds and not conds[-1].active:
            self.cut_short = True
        self.stack.pop()

    def _emit(self, name: str, lineno: int, line: str) -> None:
        if self._names_re is None:
            self._names_re = re.compile(r"\b(?:" + "|".join(map(re.escape, self.macros)) + r")\b")
        if not self.macros or self._names_re.search(line) is None:
            self.lines.append(line)
            self.maps.append((Segment(0, name, lineno, 1, 0),))
            return
        pieces: list[str] = []
        segs: list[Segment] = []
        out_col = 0
        copied = 0
        pos = 0
        while True:
            m = _PP_TOKEN.search(line, pos)
            if m is None:
                break
            pos = m.end()
            if m.lastgroup != "i":
                continue
            mac = self.macros.get(m.group())
            if mac is None:
                continue
            start, end = m.start(), m.end()
            args = None
            if mac.params is not None:
                p = _skip_spaces(line, end)
                if p >= len(line) or line[p] != "(":
                    continue
                got = _split_args(line, p)
                use = Span(name, lineno, start + 1, lineno, len(line) + 1)
                if got is None:
                    self.sink.error("E037", f"unterminated argument list of macro '{mac.name}' "
                                            "(a macro call must be on one line)", use)
                    break
                args, end = got
            use = Span(name, lineno, start + 1, lineno, end + 1)
            text = self._expand_macro(mac, args, frozenset(), 1, use)
            pos = end
            if start > copied:
                segs.append(Segment(out_col, name, lineno, copied + 1, 0))
                pieces.append(line[copied:start])
                out_col += start - copied
            segs.append(Segment(out_col, name, lineno, start + 1, end + 1))
            pieces.append(text)
            out_col += len(text)
            copied = end
        if not segs:
            self.lines.append(line)
            self.maps.append((Segment(0, name, lineno, 1, 0),))
            return
        if copied < len(line):
            segs.append(Segment(out_col, name, lineno, copied + 1, 0))
            pieces.append(line[copied:])
        self.lines.append("".join(pieces))
        self.maps.append(tuple(segs))

    # ------------------------------------------------------------ macros

    def _add_macro(self, mac: _Macro) -> None:
        if mac.params is not None:
            parts: list[str | int] = []
            copied = 0
            for m in _PP_TOKEN.finditer(mac.body):
                if m.lastgroup == "i" and m.group() in mac.params:
                    parts.append(mac.body[copied:m.start()])
                    parts.append(mac.params.index(m.group()))
                    copied = m.end()
            parts.append(mac.body[copied:])
            mac.parts = parts
        self.macros[mac.name] = mac
        self._names_re = None

    def _command_line_define(self, key: str, value: str) -> None:
        m = _DEFINE.match(key)
        if m is None or m.group(4).strip():
            self.sink.error("E036", f"-D {show(key, 60)}: not a valid macro name", None)
            return
        if not _encodable(str(value)):
            self.sink.error("E036", f"-D {key}: the value holds a lone surrogate "
                                    f"({show(str(value), 60)}), which is not text", None)
            return
        params = self._parse_params(m.group(3), None) if m.group(2) else None
        if m.group(2) and params is None:
            return
        self._add_macro(_Macro(m.group(1), params, str(value).strip()))

    def _parse_params(self, text: str, span: Span | None) -> tuple[str, ...] | None:
        if not text.strip():
            return ()
        params = tuple(p.strip() for p in text.split(","))
        for p in params:
            if not re.fullmatch(_IDENT, p):
                self.sink.error("E036", f"bad macro parameter {show(p)}: parameters are names "
                                        "separated by commas", span)
                return None
        if len(set(params)) != len(params):
            self.sink.error("E036", "a macro parameter name is repeated", span)
            return None
        return params

    def _expand_macro(self, mac: _Macro, args: list[str] | None, disabled: frozenset[str],
                      depth: int, use: Span) -> str:
        if depth > MAX_MACRO_DEPTH:
            if not self._depth_reported:
                self._depth_reported = True
                self.sink.error("E038", f"macro expansion nested more than {MAX_MACRO_DEPTH} deep "
                                        f"(expanding '{mac.name}')", use)
            return mac.name
        if mac.params is None:
            body = mac.body
        else:
            assert args is not None
            if args == [""] and not mac.params:
                args = []
            if len(args) != len(mac.params):
                self.sink.error("E037", f"macro '{mac.name}' takes {len(mac.params)} argument"
                                        f"{'' if len(mac.params) == 1 else 's'}, {len(args)} given",
                                use)
                return mac.name + "(" + ", ".join(args) + ")"
            expanded = [self._expand_text(a, disabled, depth + 1, use) for a in args]
            body = "".join(p if isinstance(p, str) else expanded[p] for p in mac.parts)
        return self._expand_text(body, disabled | {mac.name}, depth + 1, use)

    def _expand_text(self, text: str, disabled: frozenset[str], depth: int, use: Span) -> str:
        pieces: list[str] = []
        copied = 0
        pos = 0
        while True:
            m = _PP_TOKEN.search(text, pos)
            if m is None:
                break
            pos = m.end()
            if m.lastgroup != "i" or m.group() in disabled:
                continue
            mac = self.macros.get(m.group())
            if mac is None:
                continue
            end = m.end()
            args = None
            if mac.params is not None:
                p = _skip_spaces(text, end)
                if p >= len(text) or text[p] != "(":
                    continue
                got = _split_args(text, p)
                if got is None:
                    continue
                args, end = got
            pieces.append(text[copied:m.start()])
            if self.budget <= 0:
                if not self._budget_reported:
                    self._budget_reported = True
                    self.sink.error("E038", "macro expansion produces too much text "
                                            f"(more than {MAX_EXPANSION_CHARS} characters)", use)
                pieces.append(text[m.start():end])
            else:
                out = self._expand_macro(mac, args, disabled, depth, use)
                self.budget -= len(out) + 16  # a floor per expansion bounds the time too
                pieces.append(out)
            copied = end
            pos = end
        if not pieces:
            return text
        pieces.append(text[copied:])
        return "".join(pieces)

    # ------------------------------------------------------------ directives

    def _directive(self, f: _File, text: str, lineno: int, col: int, conds: list[_Cond],
                   active: bool) -> None:
        m = _DIRECTIVE.match(text)
        assert m is not None
        name, rest = m.group(1), m.group(2)
        span = Span(f.name, lineno, col, lineno, max(col + 1, len(text.rstrip()) + 1))
        if name in ("if", "ifdef", "ifndef", "elif", "else", "endif"):
            self._conditional(name, rest, span, conds, active)
            return
        if not active:
            return
        if name is None:
            if rest.strip():
                self.sink.error("E035", f"{show(rest.strip(), 20)} is not a preprocessor "
                                        "directive", span)
        elif name == "include":
            self._include_directive(f, rest, span, text)
        elif name == "define":
            self._define(rest, span)
        elif name == "undef":
            nm = _NAME_ARG.match(rest)
            if nm is None:
                self.sink.error("E036", "#undef needs a macro name", span)
            else:
                self.macros.pop(nm.group(1), None)
                self._names_re = None
        elif name == "error":
            self.sink.error("E034", f"#error {rest.strip()}".rstrip(), span)
        elif name == "pragma":
            if rest.split() == ["once"]:
                self.once.add(f.key)
        else:
            self.sink.error("E035", f"unknown preprocessor directive '#{name}'", span)

    def _include_directive(self, f: _File, rest: str, span: Span, text: str) -> None:
        m = _INCLUDE_ARG.match(rest)
        if m is None or not (m.group(1) or m.group(2)):
            self.sink.error("E033", '#include expects "FILE" or <FILE>', span)
            return
        quoted = m.group(1) is not None
        fname = m.group(1) if quoted else m.group(2)
        at = text.find(fname, text.find("include") + 7)
        where = Span(f.name, span.line, at, span.line, at + len(fname) + 2) if at > 0 else span
        if self.access.confined and Path(fname).is_absolute():
            self.sink.error("E044", f"#include {show(fname, 160)}: absolute paths are refused in "
                                    "confined mode", where)
            return
        dirs = self._unique_dirs(([Path(f.name).parent] if quoted else []) + self.include_dirs
                                 + [self.stdlib_dir])
        found, outside = self._search(fname, dirs)
        if found is None and outside:
            self.sink.error("E044", f"#include {show(fname, 160)}: {OUTSIDE}", where)
            return
        if found is None:
            stdlib = self._dir_key(self.stdlib_dir)
            shown = ["<stdlib>" if self._dir_key(d) == stdlib else str(d) for d in dirs]
            self.sink.error("E030", f"cannot find include file '{fname}'", where,
                            [Note("searched: " + ", ".join(shown))])
            return
        self._include(found, where)

    def _define(self, rest: str, span: Span) -> None:
        m = _DEFINE.match(rest)
        if m is None:
            self.sink.error("E036", "#define needs a macro name", span)
            return
        name = m.group(1)
        if name == "defined":
            self.sink.error("E036", "'defined' cannot be a macro name", span)
            return
        params = None
        if m.group(2):
            params = self._parse_params(m.group(3), span)
            if params is None:
                return
        self._add_macro(_Macro(name, params, m.group(4).strip()))

    def _conditional(self, name: str, rest: str, span: Span, conds: list[_Cond],
                     active: bool) -> None:
        if name in ("if", "ifdef", "ifndef"):
            value = False
            if active:
                if name == "if":
                    value = self._eval_if(rest, span)
                else:
                    nm = _NAME_ARG.match(rest)
                    if nm is None:
                        self.sink.error("E036", f"#{name} needs a macro name", span)
                    else:
                        value = (nm.group(1) in self.macros) == (name == "ifdef")
            conds.append(_Cond(active and value, value or not active, False, active, span))
            return
        if not conds:
            self.sink.error("E039", f"#{name} without a matching #if", span)
            return
        c = conds[-1]
        if name == "endif":
            conds.pop()
        elif c.seen_else:
            self.sink.error("E039", f"#{name} after #else", span)
            c.active = False
        elif name == "else":
            c.seen_else = True
            c.active = c.parent_active and not c.taken
            c.taken = True
        elif c.taken or not c.parent_active:
            c.active = False
        else:
            c.active = self._eval_if(rest, span)
            c.taken = c.active

    def _eval_if(self, text: str, span: Span) -> bool:
        text = _DEFINED.sub(lambda m: "1" if (m.group(1) or m.group(2)) in self.macros else "0",
                            text)
        text = self._expand_text(text, frozenset(), 1, span)
        try:
            return _IfParser(text).evaluate() != 0
        except _IfError as e:
            self.sink.error("E041", f"bad #if expression: {e}", span)
            return False


def _file_key(name: str) -> str:
    try:
        p = Path(name)
        if p.is_file():
            return str(p.resolve())
    except (OSError, ValueError):
        pass
    return name


_BINARY_PREC = {"||": 1, "&&": 2, "|": 3, "^": 4, "&": 5, "==": 6, "!=": 6, "<": 7, "<=": 7,
                ">": 7, ">=": 7, "<<": 8, ">>": 8, "+": 9, "-": 9, "*": 10, "/": 10, "%": 10}


def _c_div(a: int, b: int) -> int:
    q = abs(a) // abs(b)
    return q if (a >= 0) == (b >= 0) else -q


def _apply(op: str, a: int, b: int) -> int:
    if op in ("/", "%") and b == 0:
        raise _IfError("division by zero")
    if op in ("<<", ">>") and not 0 <= b < 64:
        raise _IfError(f"shift count {b} out of range")
    if op == "/":
        return _c_div(a, b)
    if op == "%":
        return a - _c_div(a, b) * b
    return {
        "||": lambda: int(bool(a) or bool(b)), "&&": lambda: int(bool(a) and bool(b)),
        "|": lambda: a | b, "^": lambda: a ^ b, "&": lambda: a & b,
        "==": lambda: int(a == b), "!=": lambda: int(a != b), "<": lambda: int(a < b),
        "<=": lambda: int(a <= b), ">": lambda: int(a > b), ">=": lambda: int(a >= b),
        "<<": lambda: a << b, ">>": lambda: a >> b, "+": lambda: a + b, "-": lambda: a - b,
        "*": lambda: a * b,
    }[op]()


class _IfParser:
    """Integer expressions of #if/#elif, by precedence climbing (C semantics)."""

    def __init__(self, text: str) -> None:
        self.toks: list[tuple[str, int | str]] = []
        pos = 0
        text = text.rstrip()
        while pos < len(text):
            m = _IF_TOKEN.match(text, pos)
            if m is None:
                raise _IfError(f"unexpected {show(text[pos:].strip(), 10)}")
            if m.group(1):
                self.toks.append(("int", int(m.group(1), 0) if m.group(1)[:2].lower() == "0x"
                                  else int(m.group(1))))
            elif m.group(2):
                self.toks.append(("int", 0))  # an identifier left after macro expansion
            else:
                self.toks.append(("op", m.group(3)))
            pos = m.end()
        self.i = 0

    def evaluate(self) -> int:
        if not self.toks:
            raise _IfError("empty expression")
        v = self._expr(0, 0)
        if self.i < len(self.toks):
            raise _IfError(f"unexpected '{self.toks[self.i][1]}'")
        return v

    def _peek(self) -> str | None:
        if self.i < len(self.toks) and self.toks[self.i][0] == "op":
            return str(self.toks[self.i][1])
        return None

    def _expect(self, op: str) -> None:
        if self._peek() != op:
            raise _IfError(f"expected '{op}'")
        self.i += 1

    def _expr(self, min_prec: int, depth: int) -> int:
        if depth > MAX_IF_DEPTH:
            raise _IfError(f"nested more than {MAX_IF_DEPTH} deep")
        left = self._unary(depth)
        while True:
            op = self._peek()
            prec = _BINARY_PREC.get(op or "")
            if op is None or prec is None or prec < min_prec:
                break
            self.i += 1
            right = self._expr(prec + 1, depth + 1)
            left = _apply(op, left, right)
        if min_prec == 0 and self._peek() == "?":
            self.i += 1
            a = self._expr(0, depth + 1)
            self._expect(":")
            b = self._expr(0, depth + 1)
            left = a if left else b
        return left

    def _unary(self, depth: int) -> int:
        if depth > MAX_IF_DEPTH:
            raise _IfError(f"nested more than {MAX_IF_DEPTH} deep")
        if self.i >= len(self.toks):
            raise _IfError("unexpected end of expression")
        kind, val = self.toks[self.i]
        self.i += 1
        if kind == "int":
            return int(val)
        if val == "(":
            v = self._expr(0, depth + 1)
            self._expect(")")
            return v
        if val in ("!", "~", "-", "+"):
            v = self._unary(depth + 1)
            return {"!": int(not v), "~": ~v, "-": -v, "+": v}[str(val)]
        raise _IfError(f"unexpected '{val}'")


def preprocess(text: str, filename: str, sink: DiagnosticSink, *,
               include_dirs: Sequence[Path] = (), defines: Mapping[str, str] | None = None,
               stdlib_dir: Path | None = None, sources: SourceCache | None = None,
               prelude: Sequence[str] = (), access: FileAccess = UNCONFINED) -> Preprocessed:
    """Preprocess ``text`` (the contents of ``filename``) after the ``prelude`` stdlib files.

    ``#include "f"`` searches the including file's folder, then ``include_dirs``, then
    ``stdlib_dir`` (default: the package's stdlib); ``#include <f>`` skips the first.
    ``access`` confines which files may be included (see beamsl.base.inputs).  Errors go to
    ``sink``; what could be processed is always returned.
    """
    pp = Preprocessor(sink, include_dirs=include_dirs, defines=defines, stdlib_dir=stdlib_dir,
                      sources=sources, access=access)
    return pp.run(text, filename, prelude)
