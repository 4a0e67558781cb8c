"""Atomic file writes: a failed or interrupted write never leaves a truncated file or
clobbers the file already at the destination."""
from __future__ import annotations

import os
import tempfile
from pathlib import Path

from .diagnostics import BeamslError


def atomic_write_text(path: str | os.PathLike[str], text: str) -> None:
    """Write ``text`` to ``path`` via a temporary file in the same folder and a rename."""
    p = Path(path)
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{p.name}.", suffix=".tmp", dir=p.parent or ".")
    except OSError as exc:
        raise BeamslError(f"cannot write: {exc.strerror or exc}", str(p)) from None
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(text)
        os.replace(tmp, p)
    except BaseException as exc:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        if isinstance(exc, OSError):
            raise BeamslError(f"cannot write: {exc.strerror or exc}", str(p)) from None
        raise
