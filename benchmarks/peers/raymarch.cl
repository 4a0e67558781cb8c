/* Classic ray-marched single scattering of a spot light in a homogeneous medium (no beams).
 *
 * Included after runtime/prelude.cl: a work-item marches BSL_LANES consecutive pixels.
 * Each ray is clipped to [0, tmax], the medium box and t_far, then sampled at `steps`
 * jittered stratified points; at each point the spot light's in-scattered radiance is
 * evaluated analytically:
 *     sigma_s rho(cos) exp(-sigma_t t) I / d^2 exp(-sigma_t d) [inside the cone]
 * All positions are relative to the camera.  Rays come as SoA arrays padded to a
 * multiple of BSL_LANES (padding rays have tmax 0).
 */

#if BSL_LANES == 1
#define RM_LANE_IDS ((vuint)(0))
#elif BSL_LANES == 4
#define RM_LANE_IDS ((vuint)(0, 1, 2, 3))
#elif BSL_LANES == 8
#define RM_LANE_IDS ((vuint)(0, 1, 2, 3, 4, 5, 6, 7))
#else
#define RM_LANE_IDS ((vuint)(0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15))
#endif

#define RM_INV_4PI 0.0795774715459476679f

/* lowbias32 integer hash (Chris Wellons). */
inline vuint rm_hash(vuint x)
{
    x ^= x >> 16;
    x *= 0x7feb352du;
    x ^= x >> 15;
    x *= 0x846ca68bu;
    x ^= x >> 16;
    return x;
}

inline void rm_slab(vfloat dir, float lo, float hi, vfloat *t_in, vfloat *t_out)
{
    vfloat safe = select(dir, VF(1e-30f), fabs(dir) < VF(1e-30f));
    vfloat inv = VF(1.0f) / safe;
    vfloat a = lo * inv, b = hi * inv;
    *t_in = fmax(*t_in, fmin(a, b));
    *t_out = fmin(*t_out, fmax(a, b));
}

__kernel void raymarch_spot(__global const float *ray_x, __global const float *ray_y,
                            __global const float *ray_z, __global const float *ray_tmax,
                            float lx, float ly, float lz,      /* light position */
                            float nx, float ny, float nz,      /* light axis, unit */
                            float cos_cone,
                            float ir, float ig, float ib,      /* intensity */
                            float ssr, float ssg, float ssb,   /* sigma_s */
                            float str, float stg, float stb,   /* sigma_t */
                            int phase, float g,
                            int has_box, float bx0, float by0, float bz0,
                            float bx1, float by1, float bz1,
                            float t_far, int steps, uint seed,
                            __global float *out_r, __global float *out_g,
                            __global float *out_b)
{
    const uint base = (uint)get_global_id(0) * BSL_LANES;
    const vfloat ax = BSL_VLOAD(ray_x + base), ay = BSL_VLOAD(ray_y + base);
    const vfloat az = BSL_VLOAD(ray_z + base);
    vfloat t0 = VF(0.0f);
    vfloat t1 = fmin(BSL_VLOAD(ray_tmax + base), VF(t_far));
    if (has_box) {
        rm_slab(ax, bx0, bx1, &t0, &t1);
        rm_slab(ay, by0, by1, &t0, &t1);
        rm_slab(az, bz0, bz1, &t0, &t1);
    }
    const vfloat span = fmax(t1 - t0, VF(0.0f));
    const vfloat dt = span / (float)steps;
    const vuint pixel = (vuint)base + RM_LANE_IDS;
    const float hg_k = (1.0f - g * g) * RM_INV_4PI, hg_a = 1.0f + g * g, hg_b = 2.0f * g;
    vfloat acc_r = VF(0.0f), acc_g = VF(0.0f), acc_b = VF(0.0f);
    for (int i = 0; i < steps; ++i) {
        const vuint h = rm_hash(pixel ^ rm_hash((vuint)((uint)i * 0x9e3779b9u + seed)));
        const vfloat jitter = BSL_CONVERT_VFLOAT(h >> 8) * (1.0f / 16777216.0f);
        const vfloat t = t0 + ((float)i + jitter) * dt;
        const vfloat px = t * ax - lx, py = t * ay - ly, pz = t * az - lz;
        const vfloat d2 = px * px + py * py + pz * pz;
        const vfloat d = sqrt(d2);
        const vfloat along = px * nx + py * ny + pz * nz;
        const vfloat cos_theta = -(px * ax + py * ay + pz * az) / d;
        vfloat rho = VF(RM_INV_4PI);
        if (phase == 1) {
            const vfloat x = hg_a - hg_b * cos_theta;
            rho = hg_k / (x * sqrt(x));
        }
        const vfloat w = select(VF(0.0f), rho / d2, along >= cos_cone * d);
        const vfloat path = t + d;
        acc_r += w * exp(-str * path);
        acc_g += w * exp(-stg * path);
        acc_b += w * exp(-stb * path);
    }
    BSL_VSTORE(acc_r * dt * (ssr * ir), out_r + base);
    BSL_VSTORE(acc_g * dt * (ssg * ig), out_g + base);
    BSL_VSTORE(acc_b * dt * (ssb * ib), out_b + base);
}
