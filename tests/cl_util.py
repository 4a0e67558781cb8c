"""Build small OpenCL test kernels from runtime files at a chosen BSL_LANES, and run them."""
from __future__ import annotations

from functools import lru_cache
from typing import Sequence

import numpy as np
import pyopencl as cl

from beamsl.paths import RUNTIME_DIR


@lru_cache(maxsize=1)
def cl_context() -> cl.Context:
    """One shared context for the test session."""
    return cl.create_some_context(interactive=False)


@lru_cache(maxsize=1)
def cl_queue() -> cl.CommandQueue:
    """The queue of ``cl_context()``."""
    return cl.CommandQueue(cl_context())


def runtime_source(lanes: int, runtime_files: Sequence[str] = ()) -> str:
    """``#define BSL_LANES lanes``, the prelude, then the named runtime files in order."""
    parts = [f"#define BSL_LANES {lanes}\n", (RUNTIME_DIR / "prelude.cl").read_text()]
    parts += [(RUNTIME_DIR / name).read_text() for name in runtime_files if name != "prelude.cl"]
    return "\n".join(parts)


@lru_cache(maxsize=64)
def _build(source: str) -> cl.Program:
    return cl.Program(cl_context(), source).build()


def build_program(kernel_source: str, lanes: int,
                  runtime_files: Sequence[str] = ()) -> cl.Program:
    """Build ``kernel_source`` after the prelude and ``runtime_files`` (cached per source)."""
    return _build(runtime_source(lanes, tuple(runtime_files)) + "\n" + kernel_source)


@lru_cache(maxsize=64)
def _kernel(source: str, name: str) -> cl.Kernel:
    return cl.Kernel(_build(source), name)


def build_kernel(kernel_source: str, name: str, lanes: int,
                 runtime_files: Sequence[str] = ()) -> cl.Kernel:
    """The kernel ``name`` of ``build_program(...)``, retrieved once and cached."""
    return _kernel(runtime_source(lanes, tuple(runtime_files)) + "\n" + kernel_source, name)


def to_device(array: np.ndarray) -> cl.Buffer:
    """A read-only device copy of a contiguous array."""
    return cl.Buffer(cl_context(), cl.mem_flags.READ_ONLY | cl.mem_flags.COPY_HOST_PTR,
                     hostbuf=np.ascontiguousarray(array))


def run_kernel(kernel: cl.Kernel, global_size: int | tuple[int, ...], inputs: Sequence[object],
               outputs: Sequence[np.ndarray]) -> None:
    """Run ``kernel(inputs..., outputs...)`` over ``global_size`` work-items (an int or an
    N-D tuple).

    ``inputs`` are numpy arrays (copied to the device) or numpy scalars; ``outputs`` are
    numpy arrays filled in place.
    """
    ctx, queue = cl_context(), cl_queue()
    args: list[object] = [to_device(x) if isinstance(x, np.ndarray) else x for x in inputs]
    out_bufs = [cl.Buffer(ctx, cl.mem_flags.WRITE_ONLY, max(o.nbytes, 4)) for o in outputs]
    size = (global_size,) if isinstance(global_size, int) else tuple(global_size)
    kernel(queue, size, None, *args, *out_bufs)
    for o, buf in zip(outputs, out_bufs):
        cl.enqueue_copy(queue, o, buf)
    queue.finish()
