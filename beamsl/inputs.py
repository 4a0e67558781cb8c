"""Files named by users: every read of a shader, include, scene, beam file, texture or depth
image goes through here, so size caps and the confined mode hold everywhere."""
from __future__ import annotations

import os
import stat
from dataclasses import dataclass
from pathlib import Path

from .diagnostics import BeamslError

MiB = 1 << 20
MAX_SOURCE_BYTES = 4 * MiB   # one shader source or include
MAX_SCENE_BYTES = 16 * MiB   # one scene file


@dataclass(frozen=True)
class FileAccess:
    """Where user-named files may be read from.  ``roots=None`` is unconfined; otherwise a
    path must be relative, and resolve (symbolic links followed) under one of ``roots``."""

    roots: tuple[Path, ...] | None = None

    @property
    def confined(self) -> bool:
        return self.roots is not None

    def resolve(self, ref: str | os.PathLike[str], base: Path, what: str,
                where: str | None = None) -> Path:
        """``ref`` as named in a file at ``base``; refused outside the roots when confined."""
        p = Path(ref)
        if self.roots is None:
            return p if p.is_absolute() else base / p
        if p.is_absolute():
            raise BeamslError(f"{what} '{ref}': absolute paths are refused in confined mode",
                              where)
        full = (base / p).resolve()
        if not any(full.is_relative_to(r.resolve()) for r in self.roots):
            raise BeamslError(f"{what} '{ref}': outside the allowed folders in confined mode",
                              where)
        return full


UNCONFINED = FileAccess()


def read_limited(path: str | os.PathLike[str], limit: int, what: str) -> bytes:
    """The bytes of a regular file of at most ``limit`` bytes, or a BeamslError naming it."""
    p = str(path)
    try:
        st = os.stat(p)
    except FileNotFoundError:
        raise BeamslError(f"{what} not found", p) from None
    except OSError as exc:
        raise BeamslError(f"cannot read {what}: {exc.strerror or exc}", p) from None
    if not stat.S_ISREG(st.st_mode):
        raise BeamslError(f"{what} is not a regular file", p)
    if st.st_size > limit:
        raise BeamslError(f"{what} is {st.st_size} bytes; the limit is {limit}", p)
    try:
        with open(p, "rb") as f:
            data = f.read(limit + 1)
    except OSError as exc:
        raise BeamslError(f"cannot read {what}: {exc.strerror or exc}", p) from None
    if len(data) > limit:
        raise BeamslError(f"{what} is over the limit of {limit} bytes", p)
    return data
