"""PoCL's compiled-kernel cache in beamsl's cache folder, and keeping it tidy.

PoCL (``$POCL_CACHE_DIR``, which beamsl points at ``cache_dir()/pocl``) keeps one folder
per program, ``XX/YYYY...`` (a hash of the source, the build options and the device, in
the letters A-P), holding ``program.bc``, ``build.log``, ``last_accessed`` (touched on
every use) and ``KERNEL/<work-group size>/KERNEL.so``.  It writes every file under a
temporary name (``tempfile_XXXXXX.ext`` at the top, ``NAME_XXXXXX.temp`` beside the
target) and renames it into place, so two processes building the same program at once
each find whole files.  Each process also creates an empty ``tempfile_XXXXXX`` (when it
makes its first context) only to have LLVM install its signal handlers, which delete it
on SIGINT/SIGTERM; otherwise PoCL removes it only when it shuts down, which a Python
process never does, so one was left per run: :func:`remove_markers_at_exit` removes it.

:func:`tidy` removes such temporaries once they are stale (a live one is seconds old)
and evicts the least recently used program folders while the cache is over its bound.
Eviction renames a folder out of the way before deleting it, so no process ever sees a
half-deleted program, and spares folders used in the last ``EVICT_GRACE_S``.
"""
from __future__ import annotations

import atexit
import os
import re
import secrets
import shutil
import time
from dataclasses import dataclass
from pathlib import Path

MAX_BYTES = 512 * 2**20
TEMP_GRACE_S = 60.0  # an empty temporary this old is no live build's
BUSY_GRACE_S = 3600.0  # a non-empty temporary or temporary folder this old neither
EVICT_GRACE_S = 600.0  # a program used this recently is never evicted
SWEEP_EVERY_S = 600.0  # the size walk runs at most this often (the top-level sweep always)
STAMP = ".beamsl-tidied"
_EVICTED = "beamsl-evicted-"
_TOP = re.compile(r"[A-P]{2}")
_PROGRAM = re.compile(r"[A-P]{38}")
_TOP_TEMP = re.compile(r"(tempfile|tempdir)_[A-Za-z0-9]{6}(\..*)?")
_MARKER = re.compile(r"tempfile_[A-Za-z0-9]{6}")
_FILE_TEMP = re.compile(r".+_[A-Za-z0-9]{6}\.temp")


@dataclass
class TidyReport:
    temps_removed: int = 0
    programs_evicted: int = 0
    bytes_before: int | None = None  # None when the size walk did not run
    bytes_after: int | None = None


def _remove(path: Path) -> bool:
    try:
        if path.is_dir() and not path.is_symlink():
            shutil.rmtree(path)
        else:
            path.unlink()
    except OSError:
        return False
    return True


def _stale_temp(path: Path, now: float) -> bool:
    try:
        st = path.lstat()
    except OSError:
        return False
    age = now - st.st_mtime
    empty = not path.is_dir() and st.st_size == 0
    return age > (TEMP_GRACE_S if empty else BUSY_GRACE_S)


def _program_size(folder: Path, now: float, report: TidyReport) -> tuple[int, float]:
    """Bytes in a program folder (removing stale PoCL temporaries on the way) and when it
    was last used."""
    total = 0
    for dirpath, _dirs, files in os.walk(folder):
        for name in files:
            p = Path(dirpath) / name
            if _FILE_TEMP.fullmatch(name) and _stale_temp(p, now):
                report.temps_removed += _remove(p)
                continue
            try:
                total += p.lstat().st_size
            except OSError:
                pass
    try:
        used = (folder / "last_accessed").stat().st_mtime
    except OSError:
        try:
            used = folder.stat().st_mtime
        except OSError:
            used = now
    return total, used


def tidy(root: str | os.PathLike[str], max_bytes: int = MAX_BYTES,
         now: float | None = None, force_walk: bool = False) -> TidyReport:
    """Remove stale temporaries at the top of PoCL's cache ``root`` (always: one listing)
    and, at most every ``SWEEP_EVERY_S`` unless ``force_walk``, evict least recently used
    program folders until the cache holds at most ``max_bytes``.  Never raises on file
    system errors: a cache that cannot be tidied still works."""
    root = Path(root)
    now = time.time() if now is None else now
    report = TidyReport()
    try:
        top = list(root.iterdir())
    except OSError:
        return report
    for p in top:
        if (_TOP_TEMP.fullmatch(p.name) or p.name.startswith(_EVICTED)) and \
                _stale_temp(p, now):
            report.temps_removed += _remove(p)
    stamp = root / STAMP
    try:
        walked = stamp.stat().st_mtime
    except OSError:
        walked = 0.0
    if not force_walk and now - walked < SWEEP_EVERY_S:
        return report
    try:
        stamp.touch()
    except OSError:
        return report
    programs: list[tuple[float, int, Path]] = []
    for d in top:
        if not (_TOP.fullmatch(d.name) and d.is_dir()):
            continue
        try:
            subs = list(d.iterdir())
        except OSError:
            continue
        for prog in subs:
            if _PROGRAM.fullmatch(prog.name) and prog.is_dir():
                size, used = _program_size(prog, now, report)
                programs.append((used, size, prog))
    total = sum(size for _, size, _ in programs)
    report.bytes_before = total
    for used, size, prog in sorted(programs, key=lambda t: t[0]):
        if total <= max_bytes:
            break
        if now - used < EVICT_GRACE_S:
            continue
        aside = root / f"{_EVICTED}{os.getpid()}-{secrets.token_hex(4)}"
        try:
            os.rename(prog, aside)  # atomic: another process sees the program or nothing
        except OSError:
            continue
        _remove(aside)
        total -= size
        report.programs_evicted += 1
    report.bytes_after = total
    return report


def _remove_markers(root: Path, since: float) -> int:
    removed = 0
    try:
        entries = list(os.scandir(root))
    except OSError:
        return 0
    for e in entries:
        try:
            st = e.stat(follow_symlinks=False)
            if _MARKER.fullmatch(e.name) and e.is_file(follow_symlinks=False) \
                    and st.st_size == 0 and st.st_mtime >= since:
                os.unlink(e.path)
                removed += 1
        except OSError:
            continue
    return removed


def remove_markers_at_exit(root: str | os.PathLike[str]) -> None:
    """At exit, remove the empty ``tempfile_XXXXXX`` markers made in ``root`` since now:
    this process's (and perhaps a concurrent one's, which is harmless: the marker is
    only there to be registered with LLVM, and a missing one is simply not deleted)."""
    atexit.register(_remove_markers, Path(root), time.time() - 1.0)
