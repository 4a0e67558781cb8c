"""Build and run small OpenCL test kernels around one runtime file (prelude + file + kernel).

A *map kernel* loads named inputs, runs a body and stores named outputs.  In ``form="v"``
each work-item handles BSL_LANES consecutive elements as vfloat/vint (the ``_v`` runtime
forms); in ``form="s"`` one element as float/int (the ``_s`` forms).  The body is a
``string.Template``: ``$sfx`` is ``s`` or ``v``, ``$F``/``$I`` the float/int type of that form.
"""
from __future__ import annotations

import functools
from string import Template
from typing import Sequence

import numpy as np
import pyopencl as cl

from beamsl.paths import RUNTIME_DIR


@functools.lru_cache(maxsize=1)
def queue() -> cl.CommandQueue:
    """One command queue on the default (PoCL) device, shared by every test."""
    ctx = cl.create_some_context(interactive=False)
    return cl.CommandQueue(ctx)


@functools.lru_cache(maxsize=64)
def build(lanes: int, runtime_files: tuple[str, ...], kernel_src: str) -> cl.Program:
    """Compile ``#define BSL_LANES lanes`` + prelude + runtime files + ``kernel_src``."""
    parts = [f"#define BSL_LANES {lanes}\n", (RUNTIME_DIR / "prelude.cl").read_text()]
    parts += [(RUNTIME_DIR / name).read_text() for name in runtime_files]
    parts.append(kernel_src)
    return cl.Program(queue().context, "\n".join(parts)).build()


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

    Inputs are padded to a whole number of lane groups and outputs trimmed back.
    """
    q = queue()
    ins = []
    arrays = []
    n = len(next(iter(inputs.values())))
    group = lanes if form == "v" else 1
    padded = -(-n // group) * group
    for name, a in inputs.items():
        a = np.asarray(a)
        kind = "int" if a.dtype.kind in "iu" else "float"
        dt = np.int32 if kind == "int" else np.float32
        buf = np.zeros(padded, dtype=dt)
        buf[:n] = a
        ins.append((kind, name))
        arrays.append(buf)
    src = map_kernel(body, ins, outs, form, params)
    prog = build(lanes, tuple(runtime_files), src)
    mf = cl.mem_flags
    in_bufs = [cl.Buffer(q.context, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=a) for a in arrays]
    out_host = [np.empty(padded, dtype=np.float32) for _ in outs]
    out_bufs = [cl.Buffer(q.context, mf.WRITE_ONLY, size=a.nbytes) for a in out_host]
    kernel = cl.Kernel(prog, "k")
    kernel(q, (padded // group,), None, *param_values, *in_bufs, *out_bufs)
    for h, b in zip(out_host, out_bufs):
        cl.enqueue_copy(q, h, b)
    q.finish()
    return {name: h[:n] for name, h in zip(outs, out_host)}


def global_buffer(a: np.ndarray) -> cl.Buffer:
    """A read-only device copy of ``a`` (e.g. a texel buffer) for ``param_values``."""
    q = queue()
    mf = cl.mem_flags
    return cl.Buffer(q.context, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=np.ascontiguousarray(a))
