"""The beamsl front end up to the AST: preprocess, lex, LALR-parse with error recovery.

The stages live in their own modules: ``lexer`` (tokens with their original positions),
``lalr_tables`` (the lark LALR table for ``grammar/beamsl.lark``), ``ast_builder`` (the
callbacks the parser runs as it reduces, so no parse tree is built and nothing recurses on
the input's nesting), ``parse_recovery`` (the LALR driver, syntax errors and recovery) and
``nesting_limit``.  This module runs them in order and names the front end's error codes.
"""
from __future__ import annotations

import gc
import sys
from pathlib import Path
from typing import Any, Mapping, Sequence

from . import ast
from .ast_builder import reporting_to
from .diagnostics import BeamslError, DiagnosticSink, SourceCache, Span
from .inputs import MAX_SOURCE_BYTES, UNCONFINED, FileAccess, read_limited
from .lalr_tables import grammar
from .lexer import lex, tok_span
from .nesting_limit import MAX_NESTING, limit_nesting
from .parse_recovery import RecoveringParser
from .preprocess import PREPROCESSOR_CODES, check_text, decode_source, preprocess, show

__all__ = ["ERROR_CODES", "MAX_NESTING", "grammar", "lex", "parse_file", "parse_source"]

ERROR_CODES: dict[str, str] = {
    **PREPROCESSOR_CODES,
    "E003": "unterminated string literal",
    "E004": "a character that cannot start a token",
    "E005": "malformed number",
    "E006": "unknown escape sequence in a string",
    "E007": "float literal too large for float32 (it would round to infinity)",
    "E008": "integer literal out of range for int (32-bit); -2147483648 is allowed",
    "E009": "nonzero float literal so small that it rounds to zero in float32",
    "E010": "syntax error",
    "E011": "unexpected end of file (not reported when an unterminated comment or #if "
            "already explains it)",
    "E012": "too many syntax errors: parsing stopped",
    "E013": "nesting too deep (more than 256 levels)",
    "E014": "unbounded loops (while, do, break, continue) are not in the language",
    "E015": "malformed for loop",
    "E016": "assignment to something that is not a variable, component or element",
    "E017": "shader parameter without a default value",
    "E018": "unknown shader kind",
    "E019": "'void' used as a value",
    "E020": "top-level variable that is not const",
    "E099": "internal error in the parser",
}


def parse_source(text: str, filename: str, sink: DiagnosticSink, *,
                 include_dirs: Sequence[Path] = (), defines: Mapping[str, str] | None = None,
                 stdlib_dir: Path | None = None, sources: SourceCache | None = None,
                 prelude: Sequence[str] = (), access: FileAccess = UNCONFINED
                 ) -> ast.Program | None:
    """Preprocess and parse beamsl source ``text`` (the contents of ``filename``).

    ``prelude`` names stdlib files read before the text; ``access`` confines #include.
    Errors go to ``sink`` (codes E001-E099); the result holds whatever parsed, or is None
    when nothing usable did (text with a lone surrogate is refused before anything else).
    """
    if not check_text(text, filename, sink):
        return None
    if sys.getrecursionlimit() < 4000:
        sys.setrecursionlimit(4000)  # later passes recurse over up to MAX_NESTING levels
    errors_before = sink.error_count
    gc_was_enabled = gc.isenabled()
    gc.disable()  # the parse allocates many acyclic objects; collections would only cost time
    try:
        pp = preprocess(text, filename, sink, include_dirs=include_dirs, defines=defines,
                        stdlib_dir=stdlib_dir, sources=sources, prelude=prelude, access=access)
        lexed = lex(pp)
        reported = False
        if lexed.too_deep is not None:
            reported = True
            sink.error("E013", f"nesting too deep: brackets may nest at most {MAX_NESTING} levels",
                       tok_span(lexed.too_deep))
        with reporting_to(sink):
            items = RecoveringParser(lexed, sink, quiet_at_end=pp.cut_short).run()
        limit_nesting(items, sink, reported)
    except Exception as e:  # a bug here must still not show the user a traceback
        sink.error("E099", f"internal parser error ({type(e).__name__}: {e}); please report it",
                   Span(filename, 1, 1, 1, 2))
        return None
    finally:
        if gc_was_enabled:
            gc.enable()
    if not items and sink.error_count > errors_before:
        return None
    return ast.Program(items, main_file=filename, files=list(pp.files),
                       span=Span(filename, 1, 1, 1, 1))


def parse_file(path: Path, sink: DiagnosticSink, **options: Any) -> ast.Program | None:
    """Read ``path`` (UTF-8, at most MAX_SOURCE_BYTES) and parse it like
    :func:`parse_source`."""
    name = str(path)
    try:
        data = read_limited(path, MAX_SOURCE_BYTES, f"shader {show(name, 160)}")
    except BeamslError as e:
        sink.error("E043", e.message, Span(name, 0, 0, 0, 0))
        return None
    text = decode_source(data, name, sink)
    if text is None:
        return None
    return parse_source(text, name, sink, **options)
