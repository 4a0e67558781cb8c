"""The OpenCL render kernel's source (``kernel_source``): runtime sources, the beam loop
and the generated shader body, plus the description of its arguments that the host side
binds.

A beam's record (``BeamRecord``) is its geometry (``BEAM_ROWS``), then the shader's
attributes, then the per-beam values the pre-pass computes; the kernel is put together
from named template pieces around the shader body, which the kind's result closes.
"""
from __future__ import annotations

from dataclasses import dataclass, field

from ..lang import ast as A
from ..lang.shader_kinds import ShaderKind
from ..lang.types import Type
from .analysis import value_rates
from .c_text import c_comment_text
from .codegen import CodeGen, GlobalC, KernelInterface, output_c_names, read_runtime
from .optimise import hoist_per_beam

# Per-beam values, one beam's together (each work-item whose block passes the wedge test
# loads the rest, so a beam must cost few cache lines); the wedge test's four come first,
# the float4 a tile's work-group fetches into local memory for all of its blocks.  The
# segment's set-up (m = cross(start, d), |m|, d.start, 1/r) is the host's, once per beam:
# the kernel reads it, in the order the sample uses it, instead of redoing it per block.
BEAM_ROWS = ("nx", "ny", "nz", "nsin", "dx", "dy", "dz", "len", "mx", "my", "mz", "dw", "r",
             "ir", "ml", "v0", "pr", "pg", "pb", "total", "bx", "by", "bz")
# a tile list entry with this bit set is a pair binning proved unclipped (binning._unclipped):
# the kernel takes bsl_beam_sample_fast for it
FAST_BIT = 1 << 31
ACC_BLOCK = 256  # beams summed per partial sum before it joins the pixel total
# The render kernel's C spelling of the globals it computes: per lane (the sample's), or
# per beam (its record's); camera-relative positions move back to world space.
RENDER_GLOBALS: dict[str, GlobalC] = {
    "u": (("s_u",), True), "v": (("g_v",), True), "z": (("s.z",), True),
    "theta": (("s.theta",), True), "cos_theta": (("s.cos_theta",), True),
    "sin_theta": (("s.sin_theta",), True), "inv_sin_theta": (("s.inv_sin_theta",), True),
    "chord": (("s.chord",), True), "medium_entry": (("m_entry",), True),
    "P": (("(s.px + cam_x)", "(s.py + cam_y)", "(s.pz + cam_z)"), True),
    "I": (("ax", "ay", "az"), True),
    "beamID": (("b_id",), False), "power": (("b_pr", "b_pg", "b_pb"), False),
    "radius": (("b_r",), False), "length": (("b_total",), False),
    "beam_dir": (("b_dx", "b_dy", "b_dz"), False),
    "beam_start": (("(b_bx + cam_x)", "(b_by + cam_y)", "(b_bz + cam_z)"), False),
}
# pixels a work-item shades, as (width, height) per lane count: square blocks let the
# wedge test skip most of a thin beam's tile whatever its direction on screen
BLOCKS = {1: (1, 1), 4: (2, 2), 8: (4, 2), 16: (4, 4)}
# Each work-item walks a per-pair mask of the blocks that may meet the beam instead of
# running the wedge test on each beam of its tile (docs/kernel.md, "Block masks"):
# "device": the work-group computes them from the beams' wedges as it fetches a batch;
# "host": binning computes them (binning.Bins.tile_masks), which costs more than it saves;
# "off": the per-block wedge test.
BLOCK_MASKS = "device"
# How a tile's pixels meet its beams (docs/kernel.md, "Layouts"): "blocks": a work-group
# per tile, each work-item shades a fixed block of pixels against every beam that may hit
# it (GPUs); "spans": one work-item per tile walks its beams and, per beam, queues the
# pixels of each row's wedge interval, shading full vectors of them (CPUs, where a thin
# beam would leave most of a block's lanes idle)
LAYOUTS = ("blocks", "spans")
# the spans layout takes the fast sample wherever it shows a queue's hit lanes unclipped
# (beam_geometry.cl, bsl_beam_sample_fast), not only where binning proved it
SPAN_PROOF = True


def spans_local_bytes(tile: int, lanes: int) -> int:
    """Local memory a "spans" work-group holds: the tile's sums, totals and rays (11
    planes of tile^2 floats, padded by ``lanes`` either side)."""
    return 11 * (tile * tile + 2 * lanes) * 4


@dataclass
class KernelSource:
    """A generated kernel and how to call it."""

    source: str
    body: str
    iface: KernelInterface
    lanes: int
    tile: int
    beam_stride: int = len(BEAM_ROWS)  # floats per beam in the beam buffer
    attribute_rows: dict[str, list[int]] = field(default_factory=dict)
    prepass: bool = False  # has a bsl_beam_prepass kernel to run before bsl_render
    # reads a block mask per tile list entry (binning.Bins.tile_masks for ``block``)
    # instead of running the wedge test on each block
    block_masks: bool = False
    layout: str = "blocks"

    @property
    def block(self) -> tuple[int, int]:
        return BLOCKS[self.lanes]

    @property
    def items_per_tile(self) -> int:
        return 1 if self.layout == "spans" else self.tile * self.tile // self.lanes


@dataclass
class BeamRecord:
    """One beam's floats in the beam buffer: ``BEAM_ROWS``, each attribute's components
    (``attribute_rows``), then each hoisted per-beam value's components (``hoisted``: C
    name, whether it is an int stored as its bits, row); ``stride`` pads to 16 bytes."""

    attribute_rows: dict[str, list[int]]
    hoisted: list[tuple[str, bool, int]]
    stride: int

    def attribute_loads(self) -> list[str]:
        out = []
        for name, rows in self.attribute_rows.items():
            if len(rows) == 1:
                out.append(f"const float a_{name} = {_row(rows[0])};")
            else:
                out += [f"const float a_{name}_{c} = {_row(r)};" for c, r in zip("xyz", rows)]
        return out

    def hoisted_loads(self) -> list[str]:
        return [f"const int {nm} = as_int({_row(r)});" if is_int else
                f"const float {nm} = {_row(r)};" for nm, is_int, r in self.hoisted]

    def hoisted_stores(self) -> list[str]:
        return [f"{_row(r)} = {'as_float(' + nm + ')' if is_int else nm};"
                for nm, is_int, r in self.hoisted]


def _row(r: int) -> str:
    return f"beams[b * BSL_BEAM_STRIDE + {r}]"


def beam_record(attributes: list[str], attr_types: dict[str, Type], pre: list[A.VarDecl],
                gen: CodeGen) -> BeamRecord:
    """The record for a kernel reading ``attributes`` and hoisting ``pre``."""
    rows: dict[str, list[int]] = {}
    next_row = len(BEAM_ROWS)
    for name in attributes:
        n = 3 if attr_types[name].is_triple else 1
        rows[name] = list(range(next_row, next_row + n))
        next_row += n
    hoisted = []
    for st in pre:
        is_int = st.symbol.type in (Type.INT, Type.BOOL)
        for nm in gen.local_names(st.symbol):
            hoisted.append((nm, is_int, next_row))
            next_row += 1
    return BeamRecord(rows, hoisted, -(-next_row // 4) * 4)


def kernel_source(body: A.Block, shader: A.ShaderDecl, kind: ShaderKind, *, lanes: int = 16,
             tile: int = 32, all_pairs: bool = False, debug_nan: bool = False,
             kernel_model: int = 1, hoist: bool = False, layout: str = "blocks"
             ) -> KernelSource:
    """OpenCL C source for ``body`` (optimised, inlined) inside the beam loop; with
    ``hoist``, its per-beam declarations (``optimise.hoist_per_beam``) run once per beam in
    the ``bsl_beam_prepass`` kernel, which stores them in the beam records.  ``layout``:
    one of LAYOUTS; "spans" needs tile lists and takes no NaN report."""
    if kind.runner != "render":
        raise ValueError(f"a '{kind.name}' shader runs as '{kind.runner}', not in the render "
                         "kernel")
    if tile % lanes:
        raise ValueError("tile size must be a multiple of the lane count")
    if layout not in LAYOUTS or (layout == "spans" and (all_pairs or debug_nan)):
        raise ValueError(f"no '{layout}' kernel with all_pairs={all_pairs}, "
                         f"debug_nan={debug_nan}")
    rates = value_rates(body)
    gen = CodeGen(body, shader, kind, rates, RENDER_GLOBALS)
    pre, rest = hoist_per_beam(body, rates) if hoist else ([], body)
    gen.indent = 1
    gen.block(A.Block(list(pre), span=body.span))
    pre_lines, gen.lines = gen.lines, []
    gen.indent = 2
    gen.block(rest)
    body_src = "\n".join(gen.lines)
    iface = gen.iface
    iface.runtime_files = ["prelude.cl", "math.cl", "camera.cl", "beam_geometry.cl"] + sorted(
        gen.runtime)
    attr_types = {p.name: p.symbol.type for p in shader.params
                  if p.is_attribute and p.symbol is not None}
    record = beam_record(iface.attributes, attr_types, pre, gen)
    if layout == "spans":
        src = _render_kernel_spans(shader, kind, body_src, iface, record, lanes=lanes,
                                   tile=tile, kernel_model=kernel_model)
    else:
        src = _render_kernel(shader, kind, body_src, iface, record, lanes=lanes, tile=tile,
                             all_pairs=all_pairs, debug_nan=debug_nan,
                             kernel_model=kernel_model)
    prepass = _prepass_kernel(record, _shader_params(iface), "\n".join(pre_lines)) if pre else ""
    return KernelSource(src + prepass, body_src, iface, lanes, tile, record.stride,
                        record.attribute_rows, prepass=bool(pre),
                        block_masks=layout == "blocks" and uses_block_masks(lanes, tile,
                                                                             all_pairs),
                        layout=layout)


def uses_block_masks(lanes: int, tile: int, all_pairs: bool) -> bool:
    """Whether the kernel takes binning's block masks: with tile lists, one bit per block."""
    return BLOCK_MASKS == "host" and _masks_fit(lanes, tile, all_pairs)


def _masks_fit(lanes: int, tile: int, all_pairs: bool) -> bool:
    bw, bh = BLOCKS[lanes]
    return not all_pairs and tile % bw == 0 and tile % bh == 0 and \
        (tile // bw) * (tile // bh) <= 64


def _indented(lines: list[str], level: int) -> str:
    return "\n".join("    " * level + x for x in lines)


def _beam_loads() -> list[str]:
    return [f"const float b_{r} = {_row(i)};" for i, r in enumerate(BEAM_ROWS)]


def _shader_params(iface: KernelInterface) -> str:
    """The kernel parameters the shader adds: textures, then scalar arguments."""
    tex_params = ""
    if iface.textures:
        tex_params = (",\n    __global const float* restrict texels, __constant int* tex_off,"
                      " __constant int* tex_width, __constant int* tex_wrap")
    return tex_params + "".join(f",\n    const {ct} {nm}" for ct, nm, _ in iface.scalar_args)


def _prepass_kernel(record: BeamRecord, args: str, pre_body: str) -> str:
    pre_loads = _indented(_beam_loads() + record.attribute_loads(), 1)
    pre_stores = _indented(record.hoisted_stores(), 1)
    return f"""
/* Once per beam: the shader's per-beam values, stored after the beam's own. */
__kernel void bsl_beam_prepass(
    __global float* restrict beams, __global const int* restrict beam_ids, const int nbeams,
    const float cam_x, const float cam_y, const float cam_z{args})
{{
    const int b = get_global_id(0);
    if (b >= nbeams) return;
    const int b_id = beam_ids[b];
{pre_loads}
{pre_body}
{pre_stores}
}}
"""


def _device_mask() -> str:
    """Work-item lid's beam's mask of the tile's blocks, from its wedge |n.a| <= s: a block
    whose centre ray q has |n.q| > s |q|max + |n.r| hx + |n.u| hy (hx, hy: the half extents
    of its pixel-centre slopes, |q|max over the tile) holds no ray in the wedge; margins
    for float32 rounding."""
    return """const float4 wv = batch_w[lid];
        ulong m = ~0UL;
        if (wv.w < 1.0f) {
            const float nf = wv.x * fx + wv.y * fy + wv.z * fz;
            const float nr = wv.x * rx + wv.y * ry + wv.z * rz;
            const float nu = wv.x * ux + wv.y * uy + wv.z * uz;
            const float thr = (wv.w * tile_q + fabs(nr) * blk_hx + fabs(nu) * blk_hy)
                              * 1.0001f + 1e-5f;
            const float l00 = nf + nr * blk_x0 + nu * blk_y0;
            const float lx = nr * blk_dx, ly = nu * blk_dy;
            /* per block row, the columns c with |l00 + k ly + c lx| <= thr, widened by
               a tenth of a block against rounding */
            const float ilx = 1.0f / fmax(fabs(lx), 1e-30f);
            m = 0UL;
            for (int k = 0; k < BSL_TILE / BSL_BLOCK_H; ++k) {
                const float lk = (l00 + (float)k * ly) * (lx < 0.0f ? -1.0f : 1.0f);
                const float c0 = fmax(ceil((-thr - lk) * ilx - 0.1f), 0.0f);
                const float c1 = fmin(floor((thr - lk) * ilx + 0.1f) + 1.0f,
                                      (float)(BSL_TILE / BSL_BLOCK_W));
                if (c1 > c0)
                    m |= (((2UL << ((int)c1 - 1)) - (1UL << (int)c0)))
                         << (k * (BSL_TILE / BSL_BLOCK_W));
            }
        }
        batch_m[lid] = m;"""


def _tile_slopes() -> str:
    """Per work-group: its tile's first block centre's slopes, the steps between blocks,
    a block's half extents and the largest |q| of the tile's rays q = f + x r + y u."""
    return """const float ka = tan_half_fov * aspect;
    const float tile_px = (float)((tile % tiles_x) * BSL_TILE);
    const float tile_py = (float)((tile / tiles_x) * BSL_TILE);
    const float blk_x0 = (2.0f * (tile_px + 0.5f * BSL_BLOCK_W) / width - 1.0f) * ka;
    const float blk_y0 = (1.0f - 2.0f * (tile_py + 0.5f * BSL_BLOCK_H) / height) * tan_half_fov;
    const float blk_dx = 2.0f * BSL_BLOCK_W / width * ka;
    const float blk_dy = -2.0f * BSL_BLOCK_H / height * tan_half_fov;
    const float blk_hx = (BSL_BLOCK_W - 1) / (float)width * ka;
    const float blk_hy = (BSL_BLOCK_H - 1) / (float)height * tan_half_fov;
    const float qx = fmax(fabs((2.0f * (tile_px + 0.5f) / width - 1.0f) * ka),
                          fabs((2.0f * (tile_px + BSL_TILE - 0.5f) / width - 1.0f) * ka));
    const float qy = fmax(fabs((1.0f - 2.0f * (tile_py + 0.5f) / height) * tan_half_fov),
                          fabs((1.0f - 2.0f * (tile_py + BSL_TILE - 0.5f) / height)
                               * tan_half_fov));
    const float tile_q = sqrt(1.0f + qx * qx + qy * qy) * 1.00001f;
    """


def _batch_loop_head_masks(device: bool) -> str:
    """The loop over a tile's beams with block masks: the work-group fetches a batch of its
    list entries and their masks into local memory; each work-item gathers its block's bit
    of every mask (bit j: the batch's beam j) and walks the set bits, so its time follows
    the beams that may hit its block, not the tile's list."""
    fetch = ("""const int item = tile_items[k0 + lid];
        batch_b[lid] = item;
        batch_w[lid] = vload4(0, beams + (item & 0x7fffffff) * BSL_BEAM_STRIDE);
        """ + _device_mask()) if device else """batch_b[lid] = tile_items[k0 + lid];
        batch_m[lid] = tile_masks[k0 + lid];"""
    return (_tile_slopes() if device else "") + f"""__local int batch_b[BSL_BATCH];
    __local ulong batch_m[BSL_BATCH];
    __local float4 batch_w[BSL_BATCH];
    const int lid = get_local_id(0);
    const int k_begin = tile_offsets[tile], k_end = tile_offsets[tile + 1];
    for (int k0 = k_begin; k0 < k_end; k0 += BSL_BATCH) {{
    const int nb = min(BSL_BATCH, k_end - k0);
    barrier(CLK_LOCAL_MEM_FENCE);
    if (lid < nb) {{
        {fetch}
    }}
    barrier(CLK_LOCAL_MEM_FENCE);
    if (!active) continue;
    ulong mine = 0;
    for (int j = 0; j < nb; ++j)
        mine |= ((batch_m[j] >> lid) & 1UL) << j;
    while (mine != 0) {{
        const int j = 63 - (int)clz(mine & (0UL - mine));
        mine &= mine - 1UL;
        const int b_item = batch_b[j];
        const int b = b_item & 0x7fffffff;"""


def _batch_loop_head(all_pairs: bool) -> str:
    """The loop over a tile's beams (every beam with ``all_pairs``): the work-group (one
    tile) fetches a batch of its beams' indices and wedges into local memory together,
    then each work-item walks the batch: one pass over the tile's list per group, not one
    per work-item."""
    first_b = "k0 + lid" if all_pairs else "tile_items[k0 + lid]"
    k_range = ("0, k_end = nbeams" if all_pairs else
               "tile_offsets[tile], k_end = tile_offsets[tile + 1]")
    return f"""__local int batch_b[BSL_BATCH];
    __local float4 batch_w[BSL_BATCH];
    const int lid = get_local_id(0);
    const int k_begin = {k_range};
    for (int k0 = k_begin; k0 < k_end; k0 += BSL_BATCH) {{
    const int nb = min(BSL_BATCH, k_end - k0);
    barrier(CLK_LOCAL_MEM_FENCE);
    if (lid < nb) {{
        const int item = {first_b};
        const int bl = item & 0x7fffffff;
        batch_b[lid] = item;
        batch_w[lid] = vload4(0, beams + bl * BSL_BEAM_STRIDE);
    }}
    barrier(CLK_LOCAL_MEM_FENCE);
    if (!active) continue;
    for (int j = 0; j < nb; ++j) {{
        const int b_item = batch_b[j];
        const int b = b_item & 0x7fffffff;"""


def _wedge_test(all_pairs: bool) -> str:
    return "" if all_pairs else """\
        /* rays farther than asin(nsin) from the plane through the eye and the beam's axis
           miss its capsule (binning.beam_wedges): most of a thin beam's tile */
        const float4 wv = batch_w[j];
        if (!BSL_ANY(fabs(ax * wv.x + ay * wv.y + az * wv.z) <= wv.w)) continue;
"""


def _nan_check(debug_nan: bool) -> str:
    """With ``debug_nan``: report the first pixel and beam whose result is NaN or Inf."""
    if not debug_nan:
        return ""
    return """
        const vint bad = (isnan(c_r) | isnan(c_g) | isnan(c_b) | isinf(c_r) | isinf(c_g) | isinf(c_b)) & s.hit;
        if (BSL_ANY(bad)) {
            float badf[BSL_LANES];
            BSL_VSTORE(BSL_CONVERT_VFLOAT(bad), badf);
            for (int l = 0; l < BSL_LANES; ++l) {
                const int px = x0 + l % BSL_BLOCK_W, py = y0 + l / BSL_BLOCK_W;
                if (badf[l] != 0.0f && px < width && py < height) {
                    int pix = py * width + px;
                    atomic_cmpxchg(&nan_report[0], -1, pix);
                    if (nan_report[0] == pix) nan_report[1] = b;
                }
            }
        }"""


def _output_declarations(kind: ShaderKind) -> str:
    """Every output of ``kind``, zero in every lane before the shader body runs."""
    lines = []
    for o in kind.outputs:
        is_int = o.type in (Type.INT, Type.BOOL)
        zero = "VI(0)" if is_int else "VF(0.0f)"
        comps = ", ".join(f"{c} = {zero}" for c in output_c_names(o.name, o.type))
        lines.append(f"{'vint' if is_int else 'vfloat'} {comps};")
    return _indented(lines, 2)


def _result(kind: ShaderKind, written: set[str]) -> list[str]:
    """The C expressions of the result's red, green and blue: the product of the kind's
    ``result_outputs``."""
    names = kind.result_outputs(written)
    if not names:
        raise ValueError(f"a '{kind.name}' shader has no result for the render kernel")
    types = {o.name: o.type for o in kind.outputs}
    out = []
    for i in range(3):
        comps = [output_c_names(n, types[n])[i if types[n].is_triple else 0] for n in names]
        out.append(comps[0] if len(comps) == 1 else "(" + " * ".join(comps) + ")")
    return out


def _macro(name: str, text: str) -> str:
    """``text`` as the body of the C macro ``name`` (line comments become block comments)."""
    lines = []
    for line in text.split("\n"):
        code, sep, comment = line.partition("//")
        if sep:
            line = code + "/*" + comment.replace("*/", "* /") + " */"
        lines.append(line)
    return f"#define {name} \\\n" + " \\\n".join(lines)


# how a block's lanes add a sample: into partial sums that join the totals every ACC_BLOCK
# samples; a span's lanes (distinct pixels of one beam) into the span's sums
_BLOCK_SUM = f"""
        acc_r += select(VF(0.0f), c_r, s.hit);
        acc_g += select(VF(0.0f), c_g, s.hit);
        acc_b += select(VF(0.0f), c_b, s.hit);
        if (++pending == {ACC_BLOCK}) {{
            tot_r += acc_r; tot_g += acc_g; tot_b += acc_b;
            acc_r = VF(0.0f); acc_g = VF(0.0f); acc_b = VF(0.0f);
            pending = 0;
        }}"""
_SPAN_SUM = """
        beam_hit = 1;
        q_r = select(VF(0.0f), c_r, s.hit);
        q_g = select(VF(0.0f), c_g, s.hit);
        q_b = select(VF(0.0f), c_b, s.hit);"""


def _shade(kind: ShaderKind, body_src: str, contrib: list[str], nan_check: str,
           name: str, tail: str = _BLOCK_SUM) -> str:
    """One sample's shading and its sum into the lanes' totals: the shader body between the
    sample's values and the kind's result (a macro the kernel expands once per sample
    path, so each path's constants, such as the fast path's chord = 0, fold into its
    copy)."""
    return f"""const vfloat s_u = s.u;
        const vfloat g_v = s.v + b_v0;
{_output_declarations(kind)}
        /* ---- shader '{name}' ---- */
{body_src}
        /* ---- end of shader ---- */
        const vfloat c_r = {contrib[0]};
        const vfloat c_g = {contrib[1]};
        const vfloat c_b = {contrib[2]};{nan_check}
{tail}"""


def _kernel_head(shader: A.ShaderDecl, kind: ShaderKind, body_src: str,
                 iface: KernelInterface, record: BeamRecord, *, lanes: int, tile: int,
                 nan_check: str, tail: str) -> str:
    """The defines, runtime and sample-shading macro both layouts start with."""
    runtime = "\n".join(read_runtime(f) for f in iface.runtime_files[1:])
    bw, bh = BLOCKS[lanes]
    name = c_comment_text(shader.name)
    contrib = _result(kind, shader.outputs_written)
    shade = _macro("BSL_SHADE", _shade(kind, body_src, contrib, nan_check, name, tail))
    return f"""/* Generated by beamsl from shader '{name}' ({c_comment_text(shader.span.file)}). */
#define BSL_LANES {lanes}
#define BSL_TILE {tile}
#define BSL_BLOCK_W {bw}
#define BSL_BLOCK_H {bh}
#define BSL_BEAM_STRIDE {record.stride}
#define BSL_BATCH {tile * tile // lanes}
{read_runtime("prelude.cl")}
{runtime}

/* one sample's shading, used by both sample paths */
{shade}
"""


def _kernel_params(iface: KernelInterface, debug_nan: bool) -> str:
    """``bsl_render``'s parameters (the same in both layouts: the host binds them once).
    ``lane_counts``: per work-item, the lanes it evaluated (``stats["evaluated_lanes"]``)."""
    nan_param = ",\n    __global int* nan_report" if debug_nan else ""
    return f"""__kernel void bsl_render(
    __global float* restrict out, const int width, const int height, const int tiles_x,
    const int tile_base,
    __global const int* restrict tile_offsets, __global const int* restrict tile_items,
    __global const ulong* restrict tile_masks, __global const float* restrict beams,
    __global const int* restrict beam_ids,
    const int nbeams,
    __global const float* restrict depth_tmax, const int has_depth,
    const float cam_x, const float cam_y, const float cam_z,
    const float fx, const float fy, const float fz, const float rx, const float ry,
    const float rz, const float ux, const float uy, const float uz,
    const float tan_half_fov, const float aspect, const int has_box, const float box_x0,
    const float box_y0, const float box_z0, const float box_x1, const float box_y1,
    const float box_z1, __global int* restrict lane_counts{_shader_params(iface)}{nan_param})"""


def _sample_paths(kernel_model: int, prove: bool = False) -> str:
    """A beam's sample for the lanes' rays, shaded: the fast path where binning marked the
    pair (or, with ``prove``, wherever the fast sample shows its hit lanes unclipped), the
    exact path for the rest (and where a fast lane's chord ends past tmax)."""
    return f"""int exact = {"0" if prove else "b_item >= 0"};
        if (!exact) {{
            int deep;
            const BslSample s = bsl_beam_sample_fast(ax, ay, az, tmax, bb, b_item < 0, &deep);
            exact = deep;
            if (!deep && BSL_ANY(s.hit)) {{
                BSL_SHADE
            }}
        }}
        if (exact) {{
            const BslSample s = bsl_beam_sample_prepared_k(ax, ay, az, tmax, bb, {kernel_model});
            if (BSL_ANY(s.hit)) {{
                BSL_SHADE
            }}
        }}"""


def _beam_setup(record: BeamRecord) -> str:
    loads = _indented(_beam_loads(), 2)
    beam_values = _indented(record.attribute_loads() + record.hoisted_loads(), 2)
    return f"""{loads}
        const int b_id = beam_ids[b];
        const BslBeam bb = bsl_beam_record(b_dx, b_dy, b_dz, b_len, b_r, b_ir, b_mx, b_my, b_mz,
                                           b_ml, b_dw);
{beam_values}"""


def _render_kernel_spans(shader: A.ShaderDecl, kind: ShaderKind, body_src: str,
                         iface: KernelInterface, record: BeamRecord, *, lanes: int,
                         tile: int, kernel_model: int) -> str:
    """``bsl_render`` in the "spans" layout: one work-item per tile.  Per beam of the
    tile's list, each pixel row's interval of columns whose centre rays may lie in the
    beam's wedge |n.q| <= s |q| (|q| bounded over the tile, as the device masks do) is
    queued, and every BSL_LANES queued pixels are shaded together, so lanes follow the
    pixels a beam may hit, not the blocks it crosses.  The tile's sums live in local
    memory; a pixel adds its beams in list order, in partial sums that join its total
    every ACC_BLOCK beams."""
    head = _kernel_head(shader, kind, body_src, iface, record, lanes=lanes, tile=tile,
                        nan_check="", tail=_SPAN_SUM)
    return f"""{head}
#define BSL_ACC_PLANE (BSL_TILE * BSL_TILE + 2 * BSL_LANES)
#define BSL_AHEAD 4
{_kernel_params(iface, False)}
{{
    const int tile = tile_base + get_global_id(0);
    const int tx0 = (tile % tiles_x) * BSL_TILE, ty0 = (tile / tiles_x) * BSL_TILE;
    const int tw = min(BSL_TILE, width - tx0), th = min(BSL_TILE, height - ty0);
    /* per channel, the tile's pixels (row-major) between BSL_LANES of padding either
       side, so that a run's vector add may reach past the tile's first or last pixel */
    __local float acc[3 * BSL_ACC_PLANE];
    __local float tot[3 * BSL_ACC_PLANE];
    for (int i = 0; i < 3 * BSL_ACC_PLANE; ++i) {{
        acc[i] = 0.0f;
        tot[i] = 0.0f;
    }}
    const float ka = tan_half_fov * aspect;
    /* the ray through pixel (x, y) is q = f + X r + Y u, X = (2 (x + 0.5) / width - 1) ka */
    const float col_x0 = (2.0f * ((float)tx0 + 0.5f) / width - 1.0f) * ka;
    const float col_dx = 2.0f / width * ka;
    const float qx = fmax(fabs(col_x0), fabs(col_x0 + (float)(tw - 1) * col_dx));
    const float qy = fmax(fabs((1.0f - 2.0f * ((float)ty0 + 0.5f) / height) * tan_half_fov),
                          fabs((1.0f - 2.0f * ((float)(ty0 + th) - 0.5f) / height)
                               * tan_half_fov));
    const float tile_q = sqrt(1.0f + qx * qx + qy * qy) * 1.00001f;
    /* the tile's rays, once: direction, medium entry and end, a plane each, laid out as
       the sums are */
    __local float rays[5 * BSL_ACC_PLANE];
    for (int y = 0; y < BSL_TILE; ++y)
        for (int c = 0; c < BSL_TILE; c += BSL_LANES) {{
            const vfloat pxv = BSL_IOTA + (float)(tx0 + c);
            const BslDir ray = bsl_camera_ray(fx, fy, fz, rx, ry, rz, ux, uy, uz,
                                              tan_half_fov, aspect, (float)width,
                                              (float)height, pxv, VF((float)(ty0 + y)));
            vfloat tm = VF(INFINITY);
            if (has_depth) {{
                float* t = (float*)&tm;
                for (int l = 0; l < BSL_LANES; ++l)
                    t[l] = depth_tmax[min(ty0 + y, height - 1) * width
                                      + min(tx0 + c + l, width - 1)];
            }}
            __local float* dst = rays + BSL_LANES + y * BSL_TILE + c;
            BSL_VSTORE_LOCAL(ray.x, dst);
            BSL_VSTORE_LOCAL(ray.y, dst + BSL_ACC_PLANE);
            BSL_VSTORE_LOCAL(ray.z, dst + 2 * BSL_ACC_PLANE);
            BSL_VSTORE_LOCAL(has_box ? bsl_box_entry(ray, box_x0, box_y0, box_z0, box_x1,
                                                     box_y1, box_z1) : VF(0.0f),
                             dst + 3 * BSL_ACC_PLANE);
            BSL_VSTORE_LOCAL(tm, dst + 4 * BSL_ACC_PLANE);
        }}
    /* the queue's runs: first lane, length, and pixel index of the first lane */
    int run_l[BSL_LANES], run_n[BSL_LANES], run_i[BSL_LANES];
    vint rows_c0[BSL_TILE / BSL_LANES], rows_c1[BSL_TILE / BSL_LANES];
    const int* row_c0 = (const int*)rows_c0;
    const int* row_c1 = (const int*)rows_c1;
    /* the ray through the tile's row y has Y = row_y0 + y row_dy */
    const float row_y0 = (1.0f - 2.0f * ((float)ty0 + 0.5f) / height) * tan_half_fov;
    const float row_dy = -2.0f / height * tan_half_fov;
    const int k_begin = tile_offsets[tile], k_end = tile_offsets[tile + 1];
    int pending = 0, lanes_done = 0;
    for (int k = k_begin; k < k_end; ++k) {{
        const int b_item = tile_items[k];
        const int b = b_item & 0x7fffffff;
        /* the records of the beams a few ahead: a tile's beams lie all over the buffer */
        if (k + BSL_AHEAD < k_end) {{
            __global const float* ahead =
                beams + (tile_items[k + BSL_AHEAD] & 0x7fffffff) * BSL_BEAM_STRIDE;
            for (int line = 0; line < BSL_BEAM_STRIDE; line += 16)
                BSL_PREFETCH(ahead + line);
            BSL_PREFETCH(ahead + BSL_BEAM_STRIDE - 1);
        }}
        __global const float* wv = beams + b * BSL_BEAM_STRIDE;
        /* per row, the columns c with |l0 + y ly + c lx| <= thr (docs/kernel.md), widened
           by a fiftieth of a pixel against float32 rounding; rows past the tile's last
           are empty */
        vint any_row = VI(0);
        if (wv[3] < 1.0f) {{
            const float nf = wv[0] * fx + wv[1] * fy + wv[2] * fz;
            const float nr = wv[0] * rx + wv[1] * ry + wv[2] * rz;
            const float nu = wv[0] * ux + wv[1] * uy + wv[2] * uz;
            const float thr = wv[3] * tile_q * 1.0001f + 1e-5f;
            const float lx = nr * col_dx;
            const float sg = lx < 0.0f ? -1.0f : 1.0f;
            const float ilx = 1.0f / fmax(fabs(lx), 1e-30f);
            const float l00 = (nf + nr * col_x0 + nu * row_y0) * sg, ly = nu * row_dy * sg;
            for (int j = 0; j < BSL_TILE / BSL_LANES; ++j) {{
                const vfloat yy = BSL_IOTA + (float)(j * BSL_LANES);
                const vfloat l0 = l00 + yy * ly;
                const vfloat a = clamp((-thr - l0) * ilx - 0.02f, 0.0f, (float)tw);
                const vfloat e = clamp((thr - l0) * ilx + 1.02f, 0.0f, (float)tw);
                const vint ta = BSL_VTRUNC(a);
                /* ceil(a) and floor(e) for a, e >= 0 */
                const vint c0 = select(ta, ta + VI(1), BSL_VITOF(ta) < a);
                const vint c1 = select(c0, BSL_VTRUNC(e), yy < (float)th);
                rows_c0[j] = c0;
                rows_c1[j] = select(c0, c1, c1 > c0);
                any_row |= c1 > c0;
            }}
        }} else {{
            for (int j = 0; j < BSL_TILE / BSL_LANES; ++j) {{
                const vfloat yy = BSL_IOTA + (float)(j * BSL_LANES);
                rows_c0[j] = VI(0);
                rows_c1[j] = select(VI(0), VI(tw), yy < (float)th);
            }}
            any_row = VI(-1);
        }}
        if (!BSL_ANY(any_row)) continue;
{_beam_setup(record)}
        int beam_hit = 0;
        int y = 0, c = row_c0[0];
        while (y < th) {{
            /* fill the queue a row's run at a time */
            int nq = 0, runs = 0;
            while (nq < BSL_LANES && y < th) {{
                const int left = row_c1[y] - c;
                const int take = left < BSL_LANES - nq ? left : BSL_LANES - nq;
                if (take > 0) {{
                    run_l[runs] = nq;
                    run_n[runs] = take;
                    run_i[runs] = BSL_LANES + y * BSL_TILE + c;
                    ++runs;
                    nq += take;
                    c += take;
                }}
                if (c >= row_c1[y] && ++y < th)
                    c = row_c0[y];
            }}
            if (nq == 0) break;  /* the rows left after a full queue are empty */
            /* the queued pixels' rays; lanes past the queue's end look forward and end
               before the eye: no sample */
            vfloat ax = VF(fx), ay = VF(fy), az = VF(fz), m_entry = VF(0.0f),
                   tmax = VF(-1.0f);
            for (int j = 0; j < runs; ++j) {{
                const int l0 = run_l[j], n = run_n[j], o = run_i[j];
                const vint in = (BSL_IOTA >= (float)l0) & (BSL_IOTA < (float)(l0 + n));
                __local const float* src = rays + o - l0;
                ax = select(ax, BSL_VLOAD_LOCAL(src), in);
                ay = select(ay, BSL_VLOAD_LOCAL(src + BSL_ACC_PLANE), in);
                az = select(az, BSL_VLOAD_LOCAL(src + 2 * BSL_ACC_PLANE), in);
                m_entry = select(m_entry, BSL_VLOAD_LOCAL(src + 3 * BSL_ACC_PLANE), in);
                tmax = select(tmax, BSL_VLOAD_LOCAL(src + 4 * BSL_ACC_PLANE), in);
            }}
            vfloat q_r = VF(0.0f), q_g = VF(0.0f), q_b = VF(0.0f);
        {_sample_paths(kernel_model, SPAN_PROOF)}
            lanes_done += BSL_LANES;
            const float* lr = (const float*)&q_r;
            const float* lg = (const float*)&q_g;
            const float* lb = (const float*)&q_b;
            for (int j = 0; j < runs; ++j) {{
                const int l0 = run_l[j], n = run_n[j], o = run_i[j];
                if (n >= 4) {{
                    /* the run's lanes line up with its pixels: lanes l0 .. l0 + n - 1 */
                    const vint in = (BSL_IOTA >= (float)l0) & (BSL_IOTA < (float)(l0 + n));
                    __local float* pr = acc + o - l0;
                    BSL_VSTORE_LOCAL(BSL_VLOAD_LOCAL(pr) + select(VF(0.0f), q_r, in), pr);
                    pr += BSL_ACC_PLANE;
                    BSL_VSTORE_LOCAL(BSL_VLOAD_LOCAL(pr) + select(VF(0.0f), q_g, in), pr);
                    pr += BSL_ACC_PLANE;
                    BSL_VSTORE_LOCAL(BSL_VLOAD_LOCAL(pr) + select(VF(0.0f), q_b, in), pr);
                }} else {{
                    for (int l = l0; l < l0 + n; ++l) {{
                        const int i = o + l - l0;
                        acc[i] += lr[l];
                        acc[i + BSL_ACC_PLANE] += lg[l];
                        acc[i + 2 * BSL_ACC_PLANE] += lb[l];
                    }}
                }}
            }}
        }}
        /* only beams with a hit count, so that a crop's tiles (whose lists may hold other
           beams that miss) fold their sums where the frame's do */
        if (beam_hit && ++pending == {ACC_BLOCK}) {{
            for (int i = 0; i < 3 * BSL_ACC_PLANE; ++i) {{
                tot[i] += acc[i];
                acc[i] = 0.0f;
            }}
            pending = 0;
        }}
    }}
    for (int y = 0; y < th; ++y)
        for (int c = 0; c < tw; ++c) {{
            const int i = BSL_LANES + y * BSL_TILE + c;
            const int o = ((ty0 + y) * width + tx0 + c) * 3;
            out[o] = tot[i] + acc[i];
            out[o + 1] = tot[i + BSL_ACC_PLANE] + acc[i + BSL_ACC_PLANE];
            out[o + 2] = tot[i + 2 * BSL_ACC_PLANE] + acc[i + 2 * BSL_ACC_PLANE];
        }}
    lane_counts[tile] = lanes_done;
}}
"""


def _render_kernel(shader: A.ShaderDecl, kind: ShaderKind, body_src: str,
                   iface: KernelInterface, record: BeamRecord, *, lanes: int, tile: int,
                   all_pairs: bool, debug_nan: bool, kernel_model: int) -> str:
    """``bsl_render``: each work-item shades a block of pixels against its tile's beams,
    the shader body between the beam's values and the kind's result."""
    if BLOCK_MASKS != "off" and _masks_fit(lanes, tile, all_pairs):
        loop_head, wedge = _batch_loop_head_masks(BLOCK_MASKS == "device"), ""
    else:
        loop_head, wedge = _batch_loop_head(all_pairs), _wedge_test(all_pairs)
    head = _kernel_head(shader, kind, body_src, iface, record, lanes=lanes, tile=tile,
                        nan_check=_nan_check(debug_nan), tail=_BLOCK_SUM)
    return f"""{head}
{_kernel_params(iface, debug_nan)}
{{
    const int chunks = BSL_TILE / BSL_BLOCK_W;
    const int per_tile = BSL_TILE * BSL_TILE / BSL_LANES;
    const int gid = get_global_id(0);
    const int tile = tile_base + gid / per_tile;
    const int wi = gid % per_tile;
    const int x0 = (tile % tiles_x) * BSL_TILE + (wi % chunks) * BSL_BLOCK_W;
    const int y0 = (tile / tiles_x) * BSL_TILE + (wi / chunks) * BSL_BLOCK_H;
    /* work-items past the image's edge still fetch beams for their group */
    const int active = y0 < height && x0 < width;
    /* lane l shades pixel (x0 + l % BSL_BLOCK_W, y0 + l / BSL_BLOCK_W) */
    const vfloat lane_y = floor(BSL_IOTA * (1.0f / BSL_BLOCK_W));
    const vfloat pxv = VF((float)x0) + (BSL_IOTA - lane_y * BSL_BLOCK_W);
    const vfloat pyv = VF((float)y0) + lane_y;
    const BslDir ray = bsl_camera_ray(fx, fy, fz, rx, ry, rz, ux, uy, uz, tan_half_fov,
                                      aspect, (float)width, (float)height, pxv, pyv);
    const vfloat ax = ray.x, ay = ray.y, az = ray.z;
    const vfloat m_entry = has_box ? bsl_box_entry(ray, box_x0, box_y0, box_z0, box_x1, box_y1,
                                                   box_z1) : VF(0.0f);
    vfloat tmax = VF(INFINITY);
    if (has_depth) {{
        float tm[BSL_LANES];
        for (int l = 0; l < BSL_LANES; ++l)
            tm[l] = depth_tmax[min(y0 + l / BSL_BLOCK_W, height - 1) * width
                               + min(x0 + l % BSL_BLOCK_W, width - 1)];
        tmax = BSL_VLOAD(tm);
    }}
    vfloat tot_r = VF(0.0f), tot_g = VF(0.0f), tot_b = VF(0.0f);
    vfloat acc_r = VF(0.0f), acc_g = VF(0.0f), acc_b = VF(0.0f);
    int pending = 0, lanes_done = 0;
    {loop_head}
{wedge}{_beam_setup(record)}
        lanes_done += BSL_LANES;
        {_sample_paths(kernel_model)}
    }}
    }}
    lane_counts[gid + tile_base * per_tile] = active ? lanes_done : 0;
    if (!active) return;
    tot_r += acc_r; tot_g += acc_g; tot_b += acc_b;
    float lr[BSL_LANES], lg[BSL_LANES], lb[BSL_LANES];
    BSL_VSTORE(tot_r, lr); BSL_VSTORE(tot_g, lg); BSL_VSTORE(tot_b, lb);
    for (int l = 0; l < BSL_LANES; ++l) {{
        const int px = x0 + l % BSL_BLOCK_W, py = y0 + l / BSL_BLOCK_W;
        if (px >= width || py >= height) continue;
        const int o = (py * width + px) * 3;
        out[o] = lr[l]; out[o + 1] = lg[l]; out[o + 2] = lb[l];
    }}
}}
"""
