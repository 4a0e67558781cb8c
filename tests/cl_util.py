"""Build small OpenCL test kernels from runtime files at a chosen BSL_LANES, and run them.

Besides hand-written kernels, a *map kernel* loads named inputs, runs a body and stores
named outputs.  In ``form="v"`` each work-item handles BSL_LANES consecutive elements as
vfloat/vint (the ``_v`` runtime forms); in ``form="s"`` one element as float/int (the ``_s``
forms).  The body is a ``string.Template``: ``$sfx`` is ``s`` or ``v``, ``$F``/``$I`` the
float/int type of that form.
"""
from __future__ import annotations

from functools import lru_cache
from string import Template
from typing import Sequence

import numpy as np
import pyopencl as cl

from beamsl.base.paths import RUNTIME_DIR


def cl_context() -> cl.Context:
    """The renderer's context (its device choice and its bounded PoCL cache)."""
    from beamsl.renderer.opencl import get_context
    return get_context(None)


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


def map_kernel(body: str, ins: Sequence[tuple[str, str]], outs: Sequence[str], form: str,
               params: str = "") -> str:
    """OpenCL source of kernel ``k``: ``params`` first, then input and output buffers.

    ``ins`` are (``"float"`` or ``"int"``, name); every output is a float.
    """
    vec = form == "v"
    f_t, i_t = ("vfloat", "vint") if vec else ("float", "int")
    args = [params] if params else []
    args += [f"__global const {t}* {n}_buf" for t, n in ins]
    args += [f"__global float* {n}_buf" for n in outs]
    lines = ["__kernel void k(" + ", ".join(args) + ")", "{"]
    lines.append("    const size_t base = get_global_id(0)" + (" * BSL_LANES;" if vec else ";"))
    for t, n in ins:
        lt = f_t if t == "float" else i_t
        load = f"BSL_VLOAD({n}_buf + base)" if vec else f"{n}_buf[base]"
        lines.append(f"    const {lt} {n} = {load};")
    for n in outs:
        lines.append(f"    {f_t} {n};")
    lines.append("    " + Template(body).substitute(sfx=form, F=f_t, I=i_t))
    for n in outs:
        store = f"BSL_VSTORE({n}, {n}_buf + base);" if vec else f"{n}_buf[base] = {n};"
        lines.append("    " + store)
    lines.append("}")
    return "\n".join(lines) + "\n"


def run_map(runtime_files: Sequence[str], body: str, inputs: dict[str, np.ndarray],
            outs: Sequence[str], *, lanes: int, form: str, params: str = "",
            param_values: Sequence[object] = ()) -> dict[str, np.ndarray]:
    """Run a map kernel over 1-D inputs (float32 or int32, all one length); float32 outputs.

    Inputs are padded to a whole number of lane groups and outputs trimmed back;
    ``param_values`` (scalars or buffers from ``to_device``) fill ``params``.
    """
    n = len(next(iter(inputs.values())))
    group = lanes if form == "v" else 1
    padded = -(-n // group) * group
    ins: list[tuple[str, str]] = []
    arrays: list[np.ndarray] = []
    for name, a in inputs.items():
        a = np.asarray(a)
        kind = "int" if a.dtype.kind in "iu" else "float"
        buf = np.zeros(padded, dtype=np.int32 if kind == "int" else np.float32)
        buf[:n] = a
        ins.append((kind, name))
        arrays.append(buf)
    kernel = build_kernel(map_kernel(body, ins, outs, form, params), "k", lanes, runtime_files)
    out_host = [np.empty(padded, dtype=np.float32) for _ in outs]
    run_kernel(kernel, padded // group, [*param_values, *arrays], out_host)
    return {name: h[:n] for name, h in zip(outs, out_host)}
