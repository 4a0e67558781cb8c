"""Source positions and diagnostics in the gcc/oslc style, for people and for programs."""
from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from typing import Iterable


def show(text: str, limit: int = 24) -> str:
    """``text`` quoted for a message, unprintable and non-ASCII characters as U+ code
    points (e.g. U+00E9)."""
    out = "".join(c if c.isprintable() and ord(c) < 0x7f else f"U+{ord(c):04X}"
                  for c in text[:limit])
    return "'" + out + ("..." if len(text) > limit else "") + "'"


@dataclass(frozen=True)
class Span:
    """A range in a source file; lines and columns count from 1, end is exclusive."""

    file: str
    line: int
    col: int
    end_line: int
    end_col: int

    def __str__(self) -> str:
        return f"{self.file}:{self.line}:{self.col}"


NO_SPAN = Span("<builtin>", 0, 0, 0, 0)


@dataclass
class Note:
    message: str
    span: Span | None = None


@dataclass
class Diagnostic:
    """One error or warning. ``code`` is stable (E0xx errors, W0xx warnings)."""

    severity: str  # "error" | "warning"
    code: str
    message: str
    span: Span | None = None
    notes: list[Note] = field(default_factory=list)

    def to_dict(self) -> dict:
        return asdict(self)


class SourceCache:
    """Source text by file name, so diagnostics can quote the offending line."""

    def __init__(self) -> None:
        self._text: dict[str, list[str]] = {}

    def add(self, name: str, text: str) -> None:
        self._text[name] = text.splitlines()

    def line(self, name: str, line: int) -> str | None:
        lines = self._text.get(name)
        if lines is None or not (1 <= line <= len(lines)):
            return None
        return lines[line - 1]


def _caret_block(span: Span, sources: SourceCache | None) -> list[str]:
    if sources is None or span.line <= 0:
        return []
    text = sources.line(span.file, span.line)
    if text is None:
        return []
    text = text.replace("\t", " ")
    if len(text) > 200:  # a minified or binary line: show a window round the column
        start = max(0, span.col - 80)
        text = text[start:start + 160]
        col = span.col - start
    else:
        col = span.col
    width = 1
    if span.end_line == span.line and span.end_col > span.col:
        width = min(span.end_col - span.col, max(1, len(text) - col + 1))
    return ["  " + text, "  " + " " * (col - 1) + "^" + "~" * (width - 1)]


def format_diagnostic(d: Diagnostic, sources: SourceCache | None = None) -> str:
    """``file:line:col: error[E001]: message``, the line with a caret, then notes."""
    where = f"{d.span}: " if d.span is not None and d.span.line > 0 else (
        f"{d.span.file}: " if d.span is not None else "")
    out = [f"{where}{d.severity}[{d.code}]: {d.message}"]
    if d.span is not None:
        out += _caret_block(d.span, sources)
    for n in d.notes:
        nwhere = f"{n.span}: " if n.span is not None and n.span.line > 0 else ""
        out.append(f"{nwhere}note: {n.message}")
        if n.span is not None:
            out += _caret_block(n.span, sources)
    return "\n".join(out)


def diagnostics_json(diags: Iterable[Diagnostic]) -> str:
    return json.dumps([d.to_dict() for d in diags], indent=2)


class DiagnosticSink:
    """Collects diagnostics; applies -W (silence) and -Werror (promote)."""

    MAX_ERRORS = 50

    def __init__(self, disabled: Iterable[str] = (), werror: bool = False) -> None:
        self.items: list[Diagnostic] = []
        self.disabled = {c.upper() for c in disabled}
        self.werror = werror

    def error(self, code: str, message: str, span: Span | None = None,
              notes: list[Note] | None = None) -> None:
        if self.error_count < self.MAX_ERRORS:
            self.items.append(Diagnostic("error", code, message, span, notes or []))

    def warning(self, code: str, message: str, span: Span | None = None,
                notes: list[Note] | None = None) -> None:
        if code.upper() in self.disabled or "ALL" in self.disabled:
            return
        sev = "error" if self.werror else "warning"
        self.items.append(Diagnostic(sev, code, message, span, notes or []))

    @property
    def error_count(self) -> int:
        return sum(1 for d in self.items if d.severity == "error")

    @property
    def has_errors(self) -> bool:
        return self.error_count > 0

    def sorted(self) -> list[Diagnostic]:
        def key(d: Diagnostic) -> tuple:
            s = d.span
            return (s.file, s.line, s.col) if s is not None else ("", 0, 0)
        return sorted(self.items, key=key)


class BeamslError(Exception):
    """A user-facing error outside shader source (scene files, beams, images, options).

    ``where`` names the file (and field/line) at fault; the CLI prints
    ``where: error: message`` and exits non-zero, never a traceback.
    """

    def __init__(self, message: str, where: str | None = None):
        self.message = message
        self.where = where
        super().__init__(f"{where}: {message}" if where else message)

    def __reduce__(self) -> tuple:
        return (type(self), (self.message, self.where))


class RenderCancelled(BeamslError):
    """A render stopped between kernel launches because its ``RenderOptions.cancel`` was
    set (an editing session moved on to a newer edit)."""

    def __init__(self) -> None:
        super().__init__("render cancelled")


class CompileError(BeamslError):
    """Raised by the front end when a program has errors; carries the diagnostics.

    As a BeamslError, its ``where`` (``file:line:col``) and ``message`` are the first
    error's, so a handler of any BeamslError can report it on one line; ``str()`` and
    :meth:`format` give every diagnostic with its source line and caret.
    """

    def __init__(self, diagnostics: list[Diagnostic], sources: SourceCache | None = None):
        self.diagnostics = diagnostics
        self.sources = sources
        errors = [d for d in diagnostics if d.severity == "error"] or diagnostics
        if errors:
            first = errors[0]
            more = len(errors) - 1
            message = first.message + (f" (and {more} more error{'s' * (more > 1)})"
                                       if more else "")
            span = first.span
            where = None if span is None else str(span) if span.line > 0 else span.file
        else:
            message, where = "the shader has errors", None
        super().__init__(message, where)

    def __str__(self) -> str:
        return self.format()

    def __reduce__(self) -> tuple:
        return (type(self), (self.diagnostics, self.sources))

    def format(self) -> str:
        return "\n".join(format_diagnostic(d, self.sources) for d in self.diagnostics)
