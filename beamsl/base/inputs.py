"""Files named by users: every read of a shader, include, scene, beam file, texture or depth
image goes through here, so size caps and the confined mode hold everywhere.

Reads take regular files only: a named pipe would block ``open``, ``/dev/zero`` never ends
and a folder is no file, so each is refused up front, by ``stat`` before opening and again
by ``fstat`` on what was opened.  The caps bound what one file may make beamsl allocate.

The confined mode (``FileAccess.confined_to``) is for files named by someone else, such as
a scene sent to a preview server: a path must be relative and, with its symbolic links
resolved, lie under one of the allowed folders (the scene's or shader's folder and the
stdlib).  A refused file is never opened, so no message can show any of its content.
"""
from __future__ import annotations

import math
import os
import stat
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO, Iterator

import numpy as np

from .diagnostics import BeamslError, show

MiB = 1 << 20
GiB = 1 << 30
MAX_SOURCE_BYTES = 1 * MiB         # one shader source or include (real ones are a few KiB)
MAX_TOTAL_SOURCE_BYTES = 4 * MiB   # all the files of one compile, includes and prelude too
MAX_SCENE_BYTES = 16 * MiB         # one scene file
MAX_BEAM_FILE_BYTES = 4 * GiB      # one .npz beam file on disk
MAX_BEAM_ARRAY_BYTES = 4 * GiB     # its arrays once decompressed, from their headers
MAX_BEAM_ARRAYS = 4096             # arrays (members) in one beam file
MAX_IMAGE_FILE_BYTES = 4 * GiB     # one texture or depth image on disk
MAX_IMAGE_PIXEL_BYTES = 2 * GiB    # its pixels as float32, all channels, from its header

OUTSIDE = "outside the folders that confined mode allows"  # the wording of every refusal
_KINDS = ((stat.S_ISDIR, "a directory"), (stat.S_ISFIFO, "a named pipe (FIFO)"),
          (stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device"),
          (stat.S_ISSOCK, "a socket"))


def size_text(n: int) -> str:
    """``n`` bytes for a message: "4 MiB", "2 GiB", "1500 bytes"."""
    for unit, name in ((GiB, "GiB"), (MiB, "MiB")):
        if n >= unit:
            return f"{n / unit:.3g} {name}"
    return f"{n} bytes"


def shown_path(ref: str | os.PathLike[str]) -> str:
    """A path quoted for a message, control and non-ASCII characters as U+ code points, so
    a hostile name cannot forge further lines of output."""
    text = os.fspath(ref)
    return show(text if isinstance(text, str) else os.fsdecode(text), 160)


@dataclass(frozen=True)
class FileAccess:
    """Where user-named files may be read from.  ``roots=None`` is unconfined; otherwise a
    path must resolve (symbolic links followed) under one of ``roots``, and a path named in
    a file (``resolve``) must also be relative."""

    roots: tuple[Path, ...] | None = None

    def __post_init__(self) -> None:
        if self.roots is not None:
            object.__setattr__(self, "roots", tuple(dict.fromkeys(
                _resolved(Path(r)) for r in self.roots)))

    @classmethod
    def confined_to(cls, *folders: str | os.PathLike[str]) -> "FileAccess":
        """The confined mode: ``folders`` (a scene's or shader's folder, say) and the stdlib."""
        from .paths import STDLIB_DIR
        return cls(tuple(Path(f) for f in folders) + (STDLIB_DIR,))

    @property
    def confined(self) -> bool:
        return self.roots is not None

    def allowed(self, path: str | os.PathLike[str]) -> Path | None:
        """``path`` itself when unconfined; else its resolved form if that lies under a root,
        or None.  Nothing is opened, so asking leaks nothing about files outside."""
        p = Path(path)
        if self.roots is None:
            return p
        try:
            full = _resolved(p)
        except BeamslError:
            return None
        return full if any(full.is_relative_to(r) for r in self.roots) else None

    def check(self, path: str | os.PathLike[str], what: str, where: str | None = None) -> Path:
        """``path`` (as given: absolute, or relative to the working folder) if it may be read;
        in confined mode, resolved, and a BeamslError when it lies outside the roots."""
        full = self.allowed(path)
        if full is None:
            raise BeamslError(f"{what} {shown_path(path)}: {OUTSIDE}", where)
        return full

    def resolve(self, ref: str | os.PathLike[str], base: Path, what: str,
                where: str | None = None) -> Path:
        """``ref`` as named in a file at ``base``; refused outside the roots when confined."""
        try:
            p = Path(ref)
        except TypeError:
            raise BeamslError(f"{what} must be a file name, got {type(ref).__name__}",
                              where) from None
        if self.roots is None:
            return p if p.is_absolute() else base / p
        if p.is_absolute():
            raise BeamslError(f"{what} {shown_path(ref)}: absolute paths are refused in "
                              "confined mode", where)
        full = self.allowed(base / p)
        if full is None:
            raise BeamslError(f"{what} {shown_path(ref)}: {OUTSIDE}", where)
        return full


UNCONFINED = FileAccess()


def _resolved(p: Path) -> Path:
    try:
        return p.resolve()
    except (OSError, RuntimeError, ValueError):  # a symlink loop, a NUL in the name
        raise BeamslError(f"{shown_path(p)} is not a usable path", str(p)) from None


def _not_regular(st: os.stat_result) -> str | None:
    if stat.S_ISREG(st.st_mode):
        return None
    return next((name for test, name in _KINDS if test(st.st_mode)), "not a regular file")


def _checked(st: os.stat_result, limit: int, what: str, where: str) -> None:
    kind = _not_regular(st)
    if kind is not None:
        raise BeamslError(f"cannot read {what}: it is {kind}, not a regular file", where)
    if st.st_size > limit:
        raise BeamslError(f"{what} is too large: {st.st_size} bytes, over the limit of "
                          f"{size_text(limit)}", where)


def _os_error(exc: OSError, what: str, where: str) -> BeamslError:
    if isinstance(exc, FileNotFoundError):
        return BeamslError(f"cannot read {what}: file not found", where)
    return BeamslError(f"cannot read {what}: {exc.strerror or exc}", where)


def check_file(path: str | os.PathLike[str], limit: int, what: str) -> os.stat_result:
    """``stat`` of ``path`` when it is a regular file of at most ``limit`` bytes, else a
    BeamslError naming it; for readers that must hand a path to a library (OIIO)."""
    where = str(path)
    try:
        st = os.stat(path)
    except OSError as exc:
        raise _os_error(exc, what, where) from None
    except ValueError:  # a NUL in the name
        raise BeamslError(f"cannot read {what}: not a usable path", where) from None
    _checked(st, limit, what, where)
    return st


@contextmanager
def open_limited(path: str | os.PathLike[str], limit: int, what: str) -> Iterator[BinaryIO]:
    """``path`` opened for binary reading when it is a regular file of at most ``limit``
    bytes.  It is opened non-blocking (a FIFO swapped in after the first check cannot
    hang the open) and checked again on the descriptor.  An OSError while the caller reads
    (EIO from /proc/self/mem, say) becomes a BeamslError naming the file."""
    check_file(path, limit, what)
    where = str(path)
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | os.O_NOCTTY | os.O_CLOEXEC)
    except OSError as exc:
        raise _os_error(exc, what, where) from None
    try:
        _checked(os.fstat(fd), limit, what, where)
        os.set_blocking(fd, True)
    except BaseException:
        os.close(fd)
        raise
    with os.fdopen(fd, "rb") as f:
        try:
            yield f
        except OSError as exc:
            raise _os_error(exc, what, where) from None


def read_limited(path: str | os.PathLike[str], limit: int, what: str) -> bytes:
    """The bytes of a regular file of at most ``limit`` bytes, or a BeamslError naming it."""
    where = str(path)
    with open_limited(path, limit, what) as f:
        try:
            data = f.read(limit + 1)
        except OSError as exc:
            raise _os_error(exc, what, where) from None
    if len(data) > limit:  # it grew since the check
        raise BeamslError(f"{what} is too large: over the limit of {size_text(limit)}", where)
    return data


def check_npz(archive: np.lib.npyio.NpzFile, where: str, limit: int = MAX_BEAM_ARRAY_BYTES,
              max_arrays: int = MAX_BEAM_ARRAYS) -> None:
    """Refuse an .npz archive whose arrays would take more than ``limit`` bytes, judged from
    each member's .npy header before any array is allocated (a few compressed bytes can
    declare terabytes), or that holds members other than plain .npy arrays."""
    infos = archive.zip.infolist()
    if len(infos) > max_arrays:
        raise BeamslError(f"the file holds {len(infos)} arrays; the limit is {max_arrays}",
                          where)
    total = 0
    for info in infos:
        key = info.filename.removesuffix(".npy")
        try:
            with archive.zip.open(info) as member:
                version = np.lib.format.read_magic(member)
                read_header = (np.lib.format.read_array_header_1_0 if version == (1, 0)
                               else np.lib.format.read_array_header_2_0)
                shape, _, dtype = read_header(member)
        except Exception as err:  # not an .npy member, or a damaged header or zip entry
            raise BeamslError(f"key '{key}' cannot be read: {err}", where) from None
        if dtype.hasobject or any(n < 0 for n in shape):
            raise BeamslError(f"key '{key}' cannot be read: dtype {dtype} shape {shape}",
                              where)
        total += math.prod(shape) * dtype.itemsize
        if total > limit:
            raise BeamslError(f"key '{key}': the arrays would take more than "
                              f"{size_text(limit)} in memory (the headers declare "
                              f"{total} bytes so far)", where)


__all__ = ["FileAccess", "UNCONFINED", "OUTSIDE", "MAX_SOURCE_BYTES", "MAX_TOTAL_SOURCE_BYTES",
           "MAX_SCENE_BYTES", "MAX_BEAM_FILE_BYTES", "MAX_BEAM_ARRAY_BYTES", "MAX_BEAM_ARRAYS",
           "MAX_IMAGE_FILE_BYTES", "MAX_IMAGE_PIXEL_BYTES", "check_file", "check_npz",
           "open_limited", "read_limited", "size_text", "shown_path"]
