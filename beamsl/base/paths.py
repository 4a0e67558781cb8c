"""Where beamsl finds its grammar, OpenCL runtime sources and stdlib shaders, and where it
keeps its cache.

In a source checkout (or editable install) these are the top-level ``grammar/``,
``runtime/`` and ``stdlib/`` folders; an installed wheel carries them as package data
under ``beamsl/data/``.
"""
from __future__ import annotations

import os
from pathlib import Path

_PKG = Path(__file__).resolve().parent.parent  # the beamsl package


def _resource_dir(name: str) -> Path:
    checkout = _PKG.parent / name
    if checkout.is_dir():
        return checkout
    return _PKG / "data" / name


GRAMMAR_DIR = _resource_dir("grammar")
RUNTIME_DIR = _resource_dir("runtime")
STDLIB_DIR = _resource_dir("stdlib")


def cache_dir() -> Path:
    """beamsl's cache folder (compiled kernels, the parser table): ``$BEAMSL_CACHE_DIR``,
    else ``$XDG_CACHE_HOME/beamsl``, else ``~/.cache/beamsl``.  Not created here."""
    override = os.environ.get("BEAMSL_CACHE_DIR")
    if override:
        return Path(override).expanduser()
    xdg = os.environ.get("XDG_CACHE_HOME", "")
    # the XDG spec says a relative value is invalid and must be ignored
    base = Path(xdg) if os.path.isabs(xdg) else Path(os.path.expanduser("~")) / ".cache"
    return base / "beamsl"


def cache_subdir(name: str = "") -> Path | None:
    """``cache_dir() / name`` (the cache folder itself for ""), created if need be; None
    when it cannot be (caching is then skipped rather than failing a render)."""
    folder = cache_dir() / name
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError:
        return None
    return folder if os.access(folder, os.W_OK | os.X_OK) else None
