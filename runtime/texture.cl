/* beamsl runtime: 1D RGB texture lookups (twin of beamsl/renderer/texture.py).
 *
 * texels: flat RGB float32 of a TextureSet; texel i of a texture is at
 * texels[3 * (offset + i) + c].  s in [0, 1] spans the texture, texel i is centred at
 * (i + 0.5) / width, filtering is linear.  Wrap codes below match beamsl.renderer.texture.
 * s is first clamped to +-2^20 (NaN reads as -2^20), then reduced exactly by the nearest
 * multiple of the period (periodic 1, mirror 2) or clamped to [-1, 2] (clamp, black), so
 * indices never overflow.  The texel position s * width - 0.5 is split into its integer
 * part and fraction with an fma residual, so the filter weight is accurate to ~1e-7 for
 * any width (rounding s * width to float32 would cost width * 3e-8).
 */

#define BSL_WRAP_PERIODIC 0
#define BSL_WRAP_CLAMP 1
#define BSL_WRAP_BLACK 2
#define BSL_WRAP_MIRROR 3
#define BSL_TEX_COORD_LIMIT 1048576.0f

/* Texel index in [0, width) for a raw index in [-width - 1, 2 width]; *k = 0 for black. */
int bsl_tex_index(int i, int width, int wrap, float* k)
{
    *k = 1.0f;
    if (wrap == BSL_WRAP_PERIODIC)
        return i < 0 ? i + width : (i >= width ? i - width : i);
    if (wrap == BSL_WRAP_MIRROR) {
        int m = i < 0 ? i + 2 * width : (i >= 2 * width ? i - 2 * width : i);
        return m >= width ? 2 * width - 1 - m : m;
    }
    if (wrap == BSL_WRAP_BLACK && (i < 0 || i >= width))
        *k = 0.0f;
    return clamp(i, 0, width - 1);
}

void bsl_tex_s(__global const float* texels, int offset, int width, int wrap, float s,
               float* r, float* g, float* b)
{
    float w = (float)width;
    s = fmin(fmax(s, -BSL_TEX_COORD_LIMIT), BSL_TEX_COORD_LIMIT);
    if (wrap == BSL_WRAP_PERIODIC)
        s = s - rint(s);
    else if (wrap == BSL_WRAP_MIRROR)
        s = s - 2.0f * rint(0.5f * s);
    else
        s = clamp(s, -1.0f, 2.0f);
    /* x = s w - 0.5 split into integer and fraction without rounding x itself. */
    float p = s * w;
    float e = fma(s, w, -p);
    float pf = floor(p);
    float q = (p - pf) + (e - 0.5f);
    float qf = floor(q);
    float t = q - qf;
    int i0 = (int)pf + (int)qf;
    float k0, k1;
    int j0 = bsl_tex_index(i0, width, wrap, &k0);
    int j1 = bsl_tex_index(i0 + 1, width, wrap, &k1);
    __global const float* p0 = texels + 3 * (offset + j0);
    __global const float* p1 = texels + 3 * (offset + j1);
    float a, c;
    a = k0 * p0[0]; c = k1 * p1[0]; *r = a + t * (c - a);
    a = k0 * p0[1]; c = k1 * p1[1]; *g = a + t * (c - a);
    a = k0 * p0[2]; c = k1 * p1[2]; *b = a + t * (c - a);
}

/* Lane form: texel gathers differ per lane, so each lane does a scalar lookup. */
void bsl_tex_v(__global const float* texels, int offset, int width, int wrap, vfloat s,
               vfloat* r, vfloat* g, vfloat* b)
{
    float sa[BSL_LANES], ra[BSL_LANES], ga[BSL_LANES], ba[BSL_LANES];
    BSL_VSTORE(s, sa);
    for (int l = 0; l < BSL_LANES; ++l)
        bsl_tex_s(texels, offset, width, wrap, sa[l], &ra[l], &ga[l], &ba[l]);
    *r = BSL_VLOAD(ra);
    *g = BSL_VLOAD(ga);
    *b = BSL_VLOAD(ba);
}
