"""Outside text (file names, paths, shader names) in generated OpenCL C.

Such text only ever appears inside C comments, and only through ``c_comment_text``: a
whitelist keeps letters, digits and a few harmless marks, and every other character is
percent-encoded (its UTF-8 bytes as ``%XX``), so no input can end the comment (``*/``, a
newline, a backslash line splice, the ``??/`` trigraph) or reach the compiler as code.
"""
from __future__ import annotations

import string

# no '*' (so no '*/' or '/*'), no '\\' or '?' (line splices, trigraphs), no quotes, no
# control characters; '%' is the escape character itself
_KEEP = frozenset(string.ascii_letters + string.digits + " ._-+:,()=/<>[]@")
COMMENT_TEXT_LIMIT = 160  # characters of escaped text; longer text keeps its two ends


def _escape(ch: str) -> str:
    return "".join(f"%{b:02X}" for b in ch.encode("utf-8", "surrogatepass"))


def c_comment_text(text: str, limit: int = COMMENT_TEXT_LIMIT) -> str:
    """``text`` made safe inside a C ``/* */`` or ``//`` comment (one line, whitelisted
    characters only); text longer than ``limit`` escaped characters keeps its start and
    end around ``...``."""
    pieces: list[str] = []
    for ch in text:
        # a second '/' would open a '//' inside the comment: harmless, but kept out so the
        # text never reads as one
        if ch in _KEEP and not (ch == "/" and pieces and pieces[-1] == "/"):
            pieces.append(ch)
        else:
            pieces.append(_escape(ch))
    if sum(len(p) for p in pieces) <= limit:
        return "".join(pieces)
    head: list[str] = []
    tail: list[str] = []
    budget = limit - 3
    i, j = 0, len(pieces) - 1
    while i <= j:
        p = pieces[i] if len(head) <= len(tail) else pieces[j]
        if len(p) > budget:
            break
        budget -= len(p)
        if len(head) <= len(tail):
            head.append(p)
            i += 1
        else:
            tail.append(p)
            j -= 1
    return "".join(head) + "..." + "".join(reversed(tail))
