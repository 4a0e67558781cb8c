"""Memory estimates checked before the big allocations, so a request beyond the machine
gets a clear error up front instead of a MemoryError (or the OOM killer) halfway through."""
from __future__ import annotations

import os
from pathlib import Path

from ..base.diagnostics import BeamslError

GiB = 1 << 30
MiB = 1 << 20

# Peak resident memory measured on PoCL (ru_maxrss, few beams): the OpenCL render of a
# W x H image holds the image, the device's copy and the ray ends, about 53 bytes a pixel;
# the float64 interpreter about 280.
BYTES_PER_PIXEL = {"opencl": 56, "interp": 288}
DEPTH_BYTES_PER_PIXEL = 32  # a depth image adds its float64 copy and the ray ends (~25)
# A generated beam: about 260 bytes at the generator's peak, then about 350 more while the
# renderer builds its segment list and beam buffer.
BYTES_PER_BEAM = 512

_CGROUP_LIMITS = ("/sys/fs/cgroup/memory.max", "/sys/fs/cgroup/memory/memory.limit_in_bytes")


def physical_memory() -> int | None:
    """Bytes of memory this process may use: the machine's physical memory, or a smaller
    cgroup (container) limit; None where neither can be read."""
    total: int | None = None
    try:
        total = os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (AttributeError, ValueError, OSError):
        pass
    for name in _CGROUP_LIMITS:
        try:
            text = Path(name).read_text().strip()
        except OSError:
            continue
        if text.isdigit():
            limit = int(text)
            total = limit if total is None else min(total, limit)
    return total if total and total > 0 else None


def format_bytes(n: float) -> str:
    """``~34 GiB``-style sizes for messages."""
    if n >= 100 * GiB:
        return f"{n / GiB:.0f} GiB"
    if n >= GiB:
        return f"{n / GiB:.3g} GiB"
    return f"{max(n / MiB, 0.001):.3g} MiB"


def check_allocation(nbytes: float, what: str, where: str | None = None) -> None:
    """Raise BeamslError when ``nbytes`` exceeds the machine's memory.  ``what`` begins the
    message (e.g. ``"width: a 30000 x 30000 image"``)."""
    total = physical_memory()
    if total is not None and nbytes > total:
        raise BeamslError(f"{what} needs ~{format_bytes(nbytes)} of memory; the machine has "
                          f"{format_bytes(total)}", where)
