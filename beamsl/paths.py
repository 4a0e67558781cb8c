"""Where beamsl finds its grammar, OpenCL runtime sources and stdlib shaders.

In a source checkout (or editable install) these are the top-level ``grammar/``,
``runtime/`` and ``stdlib/`` folders; an installed wheel carries them as package data
under ``beamsl/data/``.
"""
from __future__ import annotations

from pathlib import Path

_PKG = Path(__file__).resolve().parent


def _resource_dir(name: str) -> Path:
    checkout = _PKG.parent / name
    if checkout.is_dir():
        return checkout
    return _PKG / "data" / name


GRAMMAR_DIR = _resource_dir("grammar")
RUNTIME_DIR = _resource_dir("runtime")
STDLIB_DIR = _resource_dir("stdlib")
