"""Assembles the render kernel: runtime sources, the beam loop and the generated
shader body, plus the description of its arguments that the host side binds."""
from __future__ import annotations

from dataclasses import dataclass, field

from . import ast as A
from .c_text import c_comment_text
from .codegen_cl import CodeGen, KernelInterface, read_runtime
from .optimise import hoist_per_beam
from .shader_kinds import ShaderKind
from .types import Type

# Per-beam values, one beam's together (each work-item whose block passes the wedge test
# loads the rest, so a beam must cost few cache lines); the wedge test's four come first,
# the float4 a tile's work-group fetches into local memory for all of its blocks.
BEAM_ROWS = ("nx", "ny", "nz", "nsin", "sx", "sy", "sz", "dx", "dy", "dz", "len", "r", "pr",
             "pg", "pb", "v0", "total", "bx", "by", "bz")
ACC_BLOCK = 256  # beams summed per partial sum before it joins the pixel total
# pixels a work-item shades, as (width, height) per lane count: square blocks let the
# wedge test skip most of a thin beam's tile whatever its direction on screen
BLOCKS = {1: (1, 1), 4: (2, 2), 8: (4, 2), 16: (4, 4)}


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
    attribute_types: dict[str, Type] = field(default_factory=dict)
    prepass: bool = False  # has a bsl_beam_prepass kernel to run before bsl_render

    @property
    def items_per_tile(self) -> int:
        return self.tile * self.tile // self.lanes


def generate(body: A.Block, shader: A.ShaderDecl, kind: ShaderKind, *, lanes: int = 16,
             tile: int = 32, writes_radiance: bool = False, all_pairs: bool = False,
             debug_nan: bool = False, kernel_model: int = 1,
             hoist: bool = False) -> KernelSource:
    """OpenCL C source for ``body`` (optimised, inlined) inside the beam loop; with
    ``hoist``, its per-beam declarations (``optimise.hoist_per_beam``) run once per beam in
    the ``bsl_beam_prepass`` kernel, which stores them in the beam records."""
    if tile % lanes:
        raise ValueError("tile size must be a multiple of the lane count")
    gen = CodeGen(body, shader, kind)
    pre, rest = hoist_per_beam(body) if hoist else ([], body)
    gen.indent = 1
    gen.block(A.Block(list(pre), span=body.span))
    pre_lines, gen.lines = gen.lines, []
    gen.indent = 2
    gen.block(rest)
    if writes_radiance:
        contrib = ["o_radiance_r", "o_radiance_g", "o_radiance_b"]
    else:
        contrib = [f"(o_ft_{c} * o_fb_{c} * o_fe_{c} * o_ff_{c})" for c in "rgb"]
    body_src = "\n".join(gen.lines)
    iface = gen.iface
    iface.runtime_files = ["prelude.cl", "math.cl", "camera.cl", "beam_geometry.cl"] + sorted(
        gen.runtime)

    attr_types = {p.name: p.symbol.type for p in shader.params
                  if p.is_attribute and p.symbol is not None}
    rows: dict[str, list[int]] = {}
    next_row = len(BEAM_ROWS)
    attr_loads = []
    for name in iface.attributes:
        t = attr_types[name]
        n = 3 if t.is_triple else 1
        rows[name] = list(range(next_row, next_row + n))
        next_row += n
        if n == 1:
            attr_loads.append(f"const float a_{name} = beams[b * BSL_BEAM_STRIDE + {rows[name][0]}];")
        else:
            for c, r in zip("xyz", rows[name]):
                attr_loads.append(f"const float a_{name}_{c} = beams[b * BSL_BEAM_STRIDE + {r}];")

    hoisted_loads, hoisted_stores = [], []
    for st in pre:
        is_int = st.symbol.type in (Type.INT, Type.BOOL)
        for nm in gen.local_names(st.symbol):
            at = f"beams[b * BSL_BEAM_STRIDE + {next_row}]"
            hoisted_loads.append(f"const int {nm} = as_int({at});" if is_int else
                                 f"const float {nm} = {at};")
            hoisted_stores.append(f"{at} = {'as_float(' + nm + ')' if is_int else nm};")
            next_row += 1

    scalar_params = "".join(f",\n    const {ct} {nm}" for ct, nm, _ in iface.scalar_args)
    tex_params = ""
    if iface.textures:
        tex_params = (",\n    __global const float* restrict texels, __constant int* tex_off,"
                      " __constant int* tex_width, __constant int* tex_wrap")
    stride = -(-next_row // 4) * 4  # whole 16-byte groups
    beam_loads = [f"const float b_{r} = beams[b * BSL_BEAM_STRIDE + {i}];"
                  for i, r in enumerate(BEAM_ROWS)]
    loads = "\n".join("        " + x for x in beam_loads)
    attr_src = "\n".join("        " + x for x in attr_loads + hoisted_loads)
    prepass = ""
    if pre:
        pre_loads = "\n".join("    " + x for x in beam_loads + attr_loads)
        pre_body = "\n".join(pre_lines)
        pre_stores = "\n".join("    " + x for x in hoisted_stores)
        prepass = f"""
/* Once per beam: the shader's per-beam values, stored after the beam's own. */
__kernel void bsl_beam_prepass(
    __global float* restrict beams, __global const int* restrict beam_ids, const int nbeams,
    const float cam_x, const float cam_y, const float cam_z{tex_params}{scalar_params})
{{
    const int b = get_global_id(0);
    if (b >= nbeams) return;
    const int b_id = beam_ids[b];
{pre_loads}
{pre_body}
{pre_stores}
}}
"""
    # the work-group (one tile) fetches a batch of its beams' indices and wedges into local
    # memory together, then each work-item walks the batch: one pass over the tile's list
    # per group, not one per work-item
    first_b = "k0 + lid" if all_pairs else "tile_items[k0 + lid]"
    k_range = ("0, k_end = nbeams" if all_pairs else
               "tile_offsets[tile], k_end = tile_offsets[tile + 1]")
    loop_head = f"""__local int batch_b[BSL_BATCH];
    __local float4 batch_w[BSL_BATCH];
    const int lid = get_local_id(0);
    const int k_begin = {k_range};
    for (int k0 = k_begin; k0 < k_end; k0 += BSL_BATCH) {{
    const int nb = min(BSL_BATCH, k_end - k0);
    barrier(CLK_LOCAL_MEM_FENCE);
    if (lid < nb) {{
        const int bl = {first_b};
        batch_b[lid] = bl;
        batch_w[lid] = vload4(0, beams + bl * BSL_BEAM_STRIDE);
    }}
    barrier(CLK_LOCAL_MEM_FENCE);
    if (!active) continue;
    for (int j = 0; j < nb; ++j) {{
        const int b = batch_b[j];"""
    nan_check = ""
    if debug_nan:
        nan_check = """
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
    nan_param = ",\n    __global int* nan_report" if debug_nan else ""
    wedge = "" if all_pairs else """\
        /* rays farther than asin(nsin) from the plane through the eye and the beam's axis
           miss its capsule (binning.beam_wedges): most of a thin beam's tile */
        const float4 wv = batch_w[j];
        if (!BSL_ANY(fabs(ax * wv.x + ay * wv.y + az * wv.z) <= wv.w)) continue;
"""
    runtime = "\n".join(read_runtime(f) for f in iface.runtime_files[1:])
    bw, bh = BLOCKS[lanes]
    name = c_comment_text(shader.name)
    src = f"""/* Generated by beamsl from shader '{name}' ({c_comment_text(shader.span.file)}). */
#define BSL_LANES {lanes}
#define BSL_TILE {tile}
#define BSL_BLOCK_W {bw}
#define BSL_BLOCK_H {bh}
#define BSL_BEAM_STRIDE {stride}
#define BSL_BATCH {tile * tile // lanes}
{read_runtime("prelude.cl")}
{runtime}

__kernel void bsl_render(
    __global float* restrict out, const int width, const int height, const int tiles_x,
    const int tile_base,
    __global const int* restrict tile_offsets, __global const int* restrict tile_items,
    __global const float* restrict beams, __global const int* restrict beam_ids,
    const int nbeams,
    __global const float* restrict depth_tmax, const int has_depth,
    const float cam_x, const float cam_y, const float cam_z,
    const float fx, const float fy, const float fz, const float rx, const float ry,
    const float rz, const float ux, const float uy, const float uz,
    const float tan_half_fov, const float aspect{tex_params}{scalar_params}{nan_param})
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
    int pending = 0;
    {loop_head}
{loads}
{wedge}        const int b_id = beam_ids[b];
        const BslSample s = bsl_beam_sample_k(ax, ay, az, tmax, b_sx, b_sy, b_sz, b_dx, b_dy,
                                              b_dz, b_len, b_r, {kernel_model});
        if (!BSL_ANY(s.hit)) continue;
{attr_src}
        const vfloat s_u = s.u;
        const vfloat g_v = s.v + b_v0;
        vfloat o_ft_r = VF(0.0f), o_ft_g = VF(0.0f), o_ft_b = VF(0.0f);
        vfloat o_fb_r = VF(0.0f), o_fb_g = VF(0.0f), o_fb_b = VF(0.0f);
        vfloat o_fe_r = VF(0.0f), o_fe_g = VF(0.0f), o_fe_b = VF(0.0f);
        vfloat o_ff_r = VF(0.0f), o_ff_g = VF(0.0f), o_ff_b = VF(0.0f);
        vfloat o_radiance_r = VF(0.0f), o_radiance_g = VF(0.0f), o_radiance_b = VF(0.0f);
        /* ---- shader '{name}' ---- */
{body_src}
        /* ---- end of shader ---- */
        const vfloat c_r = {contrib[0]};
        const vfloat c_g = {contrib[1]};
        const vfloat c_b = {contrib[2]};{nan_check}
        acc_r += select(VF(0.0f), c_r, s.hit);
        acc_g += select(VF(0.0f), c_g, s.hit);
        acc_b += select(VF(0.0f), c_b, s.hit);
        if (++pending == {ACC_BLOCK}) {{
            tot_r += acc_r; tot_g += acc_g; tot_b += acc_b;
            acc_r = VF(0.0f); acc_g = VF(0.0f); acc_b = VF(0.0f);
            pending = 0;
        }}
    }}
    }}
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
    return KernelSource(src + prepass, body_src, iface, lanes, tile, stride, rows, attr_types,
                        prepass=bool(pre))
