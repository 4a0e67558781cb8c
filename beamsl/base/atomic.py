"""Atomic file writes, and signals that unwind instead of killing.

Every file beamsl writes goes through :func:`atomic_output`: the data go to a hidden
temporary beside the destination, ``.NAME.PID.TOKEN.tmp.EXT``, which is renamed over the
destination on success and removed on any error, exception or (with
:func:`install_signal_handlers`) SIGTERM, SIGHUP or SIGINT, so a failed or interrupted
write never leaves a truncated file, never clobbers the file already there and never
leaves litter.  A temporary that a killed process (SIGKILL, a crash) could not remove is
recognised by its name and removed by the next write to the same destination once that
process is gone.
"""
from __future__ import annotations

import atexit
import os
import re
import secrets
import signal
import threading
import time
from contextlib import contextmanager
from pathlib import Path
from types import FrameType
from typing import Iterator

from .diagnostics import BeamslError

TEMP_MARK = ".tmp"
# a live writer keeps its temporary's mtime fresh; one this old whose pid is alive again
# belongs to an unrelated process that reused the pid
_STALE_LIVE_PID_S = 7 * 24 * 3600
_NAME_KEEP = 120  # characters of the destination's name kept in the temporary's name
_TOKEN = re.compile(r"(\d+)\.[0-9a-f]{12}")
_LIVE: set[str] = set()


class Terminated(SystemExit):
    """SIGTERM or SIGHUP after :func:`install_signal_handlers`: raised in the main thread,
    it unwinds like any exception (so ``with`` blocks clean up) and exits the process with
    status 128 + the signal's number, as a shell reports a process killed by it."""

    def __init__(self, signum: int) -> None:
        self.signum = signum
        super().__init__(128 + signum)


def _prefix(target: Path) -> str:
    return f".{target.name[:_NAME_KEEP]}."


def temp_path(target: Path) -> Path:
    """A fresh temporary name for ``target``: same folder and extension (OpenImageIO picks
    the format by it), this process's pid, a random token."""
    return target.parent / (f"{_prefix(target)}{os.getpid()}.{secrets.token_hex(6)}"
                            f"{TEMP_MARK}{target.suffix}")


def _pid_alive(pid: int) -> bool:
    if pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except (ProcessLookupError, OverflowError):
        return False
    except PermissionError:  # another user's process
        return True
    return True


def remove_stale_temps(path: str | os.PathLike[str]) -> list[Path]:
    """Remove the temporaries of ``path`` left by processes that are gone; returns them.

    Only names of exactly :func:`temp_path`'s form are touched.  Those of live processes
    (this one's in-flight writes included) are kept.  Errors (an unreadable folder, a file
    removed meanwhile) are ignored: this is housekeeping, never a reason to fail a write.
    """
    target = Path(path)
    prefix, suffix = _prefix(target), TEMP_MARK + target.suffix
    removed: list[Path] = []
    try:
        entries = list(os.scandir(target.parent))
    except OSError:
        return removed
    now = time.time()
    for entry in entries:
        name = entry.name
        if not (name.startswith(prefix) and name.endswith(suffix)
                and len(name) > len(prefix) + len(suffix)):
            continue
        m = _TOKEN.fullmatch(name[len(prefix):len(name) - len(suffix)])
        if m is None or os.path.abspath(entry.path) in _LIVE:
            continue
        pid = int(m.group(1))
        try:
            if not entry.is_file(follow_symlinks=False):
                continue
            age = now - entry.stat(follow_symlinks=False).st_mtime
            if pid != os.getpid() and _pid_alive(pid) and age < _STALE_LIVE_PID_S:
                continue
            os.unlink(entry.path)
            removed.append(Path(entry.path))
        except OSError:
            continue
    return removed


def _reason(exc: OSError, tmp: Path, where: str) -> str:
    text = exc.strerror or str(exc) or type(exc).__name__
    return text.replace(str(tmp), where)


def _discard(tmp: str | os.PathLike[str]) -> None:
    try:
        os.unlink(tmp)
    except OSError:
        pass


def _fsync(tmp: Path) -> None:
    fd = os.open(tmp, os.O_RDONLY | getattr(os, "O_CLOEXEC", 0))
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


@contextmanager
def atomic_output(path: str | os.PathLike[str], what: str = "file") -> Iterator[Path]:
    """``with atomic_output(path) as tmp:`` write the whole file to ``tmp``; on leaving the
    block it is flushed to disk and renamed over ``path``.  On any exception (and on
    SIGTERM/SIGHUP/SIGINT once :func:`install_signal_handlers` ran) ``tmp`` is removed and
    ``path`` is untouched.  An OSError, from creating the temporary, from the writer or
    from the rename, becomes ``BeamslError("cannot write WHAT: reason", path)``.

    ``tmp`` exists (empty, with the umask's permissions) when the block starts, so the
    name is reserved; writers may open it for writing or replace it.
    """
    target = Path(path)
    where = str(path)
    remove_stale_temps(target)
    tmp = temp_path(target)
    live = os.path.abspath(tmp)
    _LIVE.add(live)  # before the file exists, so that no handler can miss it
    try:
        try:
            os.close(os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL
                             | getattr(os, "O_CLOEXEC", 0), 0o666))
        except OSError as exc:
            raise BeamslError(f"cannot write {what}: {_reason(exc, tmp, where)}", where) \
                from None
        try:
            yield tmp
            _fsync(tmp)
            os.replace(tmp, target)
        except BaseException as exc:
            _discard(tmp)
            if isinstance(exc, OSError):
                raise BeamslError(f"cannot write {what}: {_reason(exc, tmp, where)}",
                                  where) from None
            raise
    finally:
        _LIVE.discard(live)


def atomic_write_text(path: str | os.PathLike[str], text: str) -> None:
    """Write ``text`` (UTF-8) to ``path`` atomically."""
    with atomic_output(path) as tmp:
        with open(tmp, "w", encoding="utf-8") as f:
            f.write(text)


def _discard_live() -> None:
    for name in list(_LIVE):
        _discard(name)


def _terminate(signum: int, frame: FrameType | None) -> None:
    # the process is going away: drop the temporaries now, so that a second signal
    # arriving while the stack unwinds cannot leave one behind
    _discard_live()
    raise Terminated(signum)


def install_signal_handlers() -> None:
    """SIGTERM and SIGHUP raise :class:`Terminated` (exit status 143 / 129), SIGINT raises
    KeyboardInterrupt (Python's own handler, restored if something reset it), so every
    ``with`` block and ``finally`` clause runs before the process exits.  A signal the
    process was started ignoring (``nohup``, a background job of a non-interactive shell)
    stays ignored.  Call it from the main thread, once, at start-up of a program (the
    ``beamslc`` CLI does); a library never calls it for its host.  Elsewhere than in the
    main thread (where Python runs handlers) it does nothing.
    """
    if threading.current_thread() is not threading.main_thread():
        return
    for sig in (signal.SIGTERM, getattr(signal, "SIGHUP", None)):
        if sig is not None and signal.getsignal(sig) is not signal.SIG_IGN:
            signal.signal(sig, _terminate)
    if signal.getsignal(signal.SIGINT) is signal.SIG_DFL:
        signal.signal(signal.SIGINT, signal.default_int_handler)


atexit.register(_discard_live)
