/* beamsl runtime: gradient noise, cell noise and integer hashes (twin of beamsl/lang/noise.py).
 *
 * Integer work is lowbias32 in wrapping uint arithmetic, so cells and hashes equal the
 * NumPy values exactly; the float parts agree to float32 rounding.  Lattice coordinates
 * clamp to +-2^30 (NaN reads as -2^30); gradient noise of a non-finite input is NaN.
 * Ranges: snoise in [-1, 1] (extremes +-0.9999), noise = 0.5 + 0.5 snoise in [0, 1],
 * cellnoise and hash in [0, 1) with 24-bit resolution.
 *
 * BSL_NOISE_DEFS is the single template; it is instantiated for scalars (_s) and for
 * lanes (_v).  The helpers it takes: AS_U/AS_I reinterpret bits, CVT_F/CVT_I convert.
 */

#define BSL_NOISE_LATTICE_LIMIT 1073741824.0f
#define BSL_NOISE1_SCALE 0.249975f
#define BSL_NOISE3_SCALE (0.9999f / 1.0363538112f)
#define BSL_SEED_NOISE1 0x3C6EF372u
#define BSL_SEED_NOISE3 0xA54FF53Au
#define BSL_SEED_CELL1 0x510E527Fu
#define BSL_SEED_CELL3 0x9B05688Cu
#define BSL_SEED_HASH1 0x9E3779B9u
#define BSL_SEED_HASH2 0x1F83D9ABu
#define BSL_SEED_HASH3 0x5BE0CD19u

#define BSL_NOISE_DEFS(SFX, F, I, U, AS_U, AS_I, CVT_F, CVT_I)                            \
U bsl_lowbias32_##SFX(U h)                                                                \
{                                                                                         \
    h ^= h >> 16;                                                                         \
    h *= 0x7FEB352Du;                                                                     \
    h ^= h >> 15;                                                                         \
    h *= 0x846CA68Bu;                                                                     \
    h ^= h >> 16;                                                                         \
    return h;                                                                             \
}                                                                                         \
                                                                                          \
F bsl_hash_unit_##SFX(U h)                                                                \
{                                                                                         \
    return CVT_F(AS_I(h >> 8)) * (1.0f / 16777216.0f);                                    \
}                                                                                         \
                                                                                          \
U bsl_noise_lattice_##SFX(F x)                                                            \
{                                                                                         \
    F c = fmin(fmax(x, -BSL_NOISE_LATTICE_LIMIT), BSL_NOISE_LATTICE_LIMIT);               \
    return AS_U(CVT_I(floor(c)));                                                         \
}                                                                                         \
                                                                                          \
F bsl_noise_fade_##SFX(F t)                                                               \
{                                                                                         \
    return t * t * t * (t * (t * 6.0f - 15.0f) + 10.0f);                                  \
}                                                                                         \
                                                                                          \
F bsl_noise_grad1_##SFX(U h, F d)                                                         \
{                                                                                         \
    I b = AS_I(h >> 28);                                                                  \
    F g = CVT_F(1 + (b & 7));                                                             \
    return select(g, -g, (b & 8) != 0) * d;                                               \
}                                                                                         \
                                                                                          \
F bsl_noise_grad3_##SFX(U h, F dx, F dy, F dz)                                            \
{                                                                                         \
    I b = AS_I(h >> 28);                                                                  \
    F u = select(dy, dx, b < 8);                                                          \
    F v = select(select(dz, dx, (b == 12) | (b == 14)), dy, b < 4);                       \
    return select(u, -u, (b & 1) != 0) + select(v, -v, (b & 2) != 0);                     \
}                                                                                         \
                                                                                          \
F bsl_snoise1_##SFX(F x)                                                                  \
{                                                                                         \
    U i = bsl_noise_lattice_##SFX(x);                                                     \
    F f = x - floor(x);                                                                   \
    F a = bsl_noise_grad1_##SFX(bsl_lowbias32_##SFX(i + BSL_SEED_NOISE1), f);             \
    F b = bsl_noise_grad1_##SFX(bsl_lowbias32_##SFX(i + 1u + BSL_SEED_NOISE1), f - 1.0f); \
    return BSL_NOISE1_SCALE * (a + bsl_noise_fade_##SFX(f) * (b - a));                    \
}                                                                                         \
                                                                                          \
F bsl_noise1_##SFX(F x)                                                                   \
{                                                                                         \
    return 0.5f + 0.5f * bsl_snoise1_##SFX(x);                                            \
}                                                                                         \
                                                                                          \
F bsl_snoise3_##SFX(F x, F y, F z)                                                        \
{                                                                                         \
    U ix = bsl_noise_lattice_##SFX(x), iy = bsl_noise_lattice_##SFX(y);                   \
    U iz = bsl_noise_lattice_##SFX(z);                                                    \
    F fx = x - floor(x), fy = y - floor(y), fz = z - floor(z);                            \
    F gx = fx - 1.0f, gy = fy - 1.0f, gz = fz - 1.0f;                                     \
    U hz0 = bsl_lowbias32_##SFX(iz + BSL_SEED_NOISE3);                                    \
    U hz1 = bsl_lowbias32_##SFX(iz + 1u + BSL_SEED_NOISE3);                               \
    U h00 = bsl_lowbias32_##SFX(iy + hz0), h10 = bsl_lowbias32_##SFX(iy + 1u + hz0);      \
    U h01 = bsl_lowbias32_##SFX(iy + hz1), h11 = bsl_lowbias32_##SFX(iy + 1u + hz1);      \
    F c000 = bsl_noise_grad3_##SFX(bsl_lowbias32_##SFX(ix + h00), fx, fy, fz);            \
    F c100 = bsl_noise_grad3_##SFX(bsl_lowbias32_##SFX(ix + 1u + h00), gx, fy, fz);       \
    F c010 = bsl_noise_grad3_##SFX(bsl_lowbias32_##SFX(ix + h10), fx, gy, fz);            \
    F c110 = bsl_noise_grad3_##SFX(bsl_lowbias32_##SFX(ix + 1u + h10), gx, gy, fz);       \
    F c001 = bsl_noise_grad3_##SFX(bsl_lowbias32_##SFX(ix + h01), fx, fy, gz);            \
    F c101 = bsl_noise_grad3_##SFX(bsl_lowbias32_##SFX(ix + 1u + h01), gx, fy, gz);       \
    F c011 = bsl_noise_grad3_##SFX(bsl_lowbias32_##SFX(ix + h11), fx, gy, gz);            \
    F c111 = bsl_noise_grad3_##SFX(bsl_lowbias32_##SFX(ix + 1u + h11), gx, gy, gz);       \
    F u = bsl_noise_fade_##SFX(fx), v = bsl_noise_fade_##SFX(fy);                         \
    F w = bsl_noise_fade_##SFX(fz);                                                       \
    F x00 = c000 + u * (c100 - c000), x10 = c010 + u * (c110 - c010);                     \
    F x01 = c001 + u * (c101 - c001), x11 = c011 + u * (c111 - c011);                     \
    F y0 = x00 + v * (x10 - x00), y1 = x01 + v * (x11 - x01);                             \
    return BSL_NOISE3_SCALE * (y0 + w * (y1 - y0));                                       \
}                                                                                         \
                                                                                          \
F bsl_noise3_##SFX(F x, F y, F z)                                                         \
{                                                                                         \
    return 0.5f + 0.5f * bsl_snoise3_##SFX(x, y, z);                                      \
}                                                                                         \
                                                                                          \
F bsl_cellnoise1_##SFX(F x)                                                               \
{                                                                                         \
    U h = bsl_lowbias32_##SFX(bsl_noise_lattice_##SFX(x) + BSL_SEED_CELL1);               \
    return bsl_hash_unit_##SFX(h);                                                        \
}                                                                                         \
                                                                                          \
F bsl_cellnoise3_##SFX(F x, F y, F z)                                                     \
{                                                                                         \
    U h = bsl_lowbias32_##SFX(bsl_noise_lattice_##SFX(z) + BSL_SEED_CELL3);               \
    h = bsl_lowbias32_##SFX(bsl_noise_lattice_##SFX(y) + h);                              \
    return bsl_hash_unit_##SFX(bsl_lowbias32_##SFX(bsl_noise_lattice_##SFX(x) + h));      \
}                                                                                         \
                                                                                          \
F bsl_hash1_##SFX(I i)                                                                    \
{                                                                                         \
    return bsl_hash_unit_##SFX(bsl_lowbias32_##SFX(AS_U(i) + BSL_SEED_HASH1));            \
}                                                                                         \
                                                                                          \
F bsl_hash2_##SFX(I i, I j)                                                               \
{                                                                                         \
    U hj = bsl_lowbias32_##SFX(AS_U(j) + BSL_SEED_HASH2);                                 \
    return bsl_hash_unit_##SFX(bsl_lowbias32_##SFX(AS_U(i) + hj));                        \
}                                                                                         \
                                                                                          \
F bsl_hash3_##SFX(I i, I j, I k)                                                          \
{                                                                                         \
    U hk = bsl_lowbias32_##SFX(AS_U(k) + BSL_SEED_HASH3);                                 \
    U hj = bsl_lowbias32_##SFX(AS_U(j) + hk);                                             \
    return bsl_hash_unit_##SFX(bsl_lowbias32_##SFX(AS_U(i) + hj));                        \
}

BSL_NOISE_DEFS(s, float, int, uint, as_uint, as_int, convert_float, convert_int)
BSL_NOISE_DEFS(v, vfloat, vint, vuint, BSL_AS_VUINT, BSL_AS_VINT, BSL_CONVERT_VFLOAT,
               BSL_CONVERT_VINT)
