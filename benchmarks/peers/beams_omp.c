/* Hand-written C peer of the physically-based Beam x Beam 1D estimate (Equation 3).
 *
 * The per-pair sample of docs/geometry.md in float32, the performance ceiling for the
 * generated kernels: OpenMP over screen tiles; a tile's pixels are kept as 4x4 blocks, and
 * each beam is applied to each block that its wedge test (as beamsl's) does not reject, in
 * one SIMD loop over the block's 16 pixels (pixels are the vector lanes, beam values are
 * broadcast scalars, accumulators stay in L1).  The loop body is branch-free and uses an
 * inlined exp so that gcc vectorises it without -ffast-math.
 *
 * Layouts (all SoA, row-major pixels):
 *   rays    [4][W*H]  unit direction x, y, z and tmax (may be +inf)
 *   beams   [15][M]   start - camera x, y, z; direction x, y, z; length; radius; power r, g, b;
 *                     wedge normal x, y, z and bound (beamsl.binning.beam_wedges)
 *   medium  [7]       sigma_s r, g, b; sigma_t r, g, b; phase g
 *   tiles   row-major tiles of tile_size^2 pixels; tile_offsets (n_tiles + 1) and
 *           tile_items (beam indices) are its CSR beam lists, or NULL for all beams.
 */
#include <math.h>
#include <omp.h>
#include <stdint.h>
#include <string.h>

#define MAX_TILE 64
#define BLOCK 4 /* pixels per block side; tile_size is a multiple of it */
#define BLOCK_PX (BLOCK * BLOCK)
#define PARALLEL_EPS 1e-12f
#define INV_4PI 0.0795774715459476679f
#define MAXF(a, b) ((a) > (b) ? (a) : (b))
#define MINF(a, b) ((a) < (b) ? (a) : (b))

/* exp(x) for x <= 0 (Cephes expf: Cody-Waite reduction, degree-6 polynomial, ~1 ulp).
 * Rounding by adding and subtracting 1.5 * 2^23 instead of floorf: gcc only vectorises
 * floorf under -fno-trapping-math. */
static inline float exp_nonpositive(float x)
{
    x = MAXF(x, -87.0f);
    float n = (x * 1.44269504088896341f + 12582912.0f) - 12582912.0f;
    float r = x - n * 0.693359375f;
    r = r + n * 2.12194440e-4f;
    float p = 1.9875691500e-4f;
    p = p * r + 1.3981999507e-3f;
    p = p * r + 8.3334519073e-3f;
    p = p * r + 4.1665795894e-2f;
    p = p * r + 1.6666665459e-1f;
    p = p * r + 5.0000001201e-1f;
    p = p * r * r + r + 1.0f;
    int32_t bits = ((int32_t)n + 127) << 23;
    float scale;
    memcpy(&scale, &bits, sizeof scale);
    return p * scale;
}

struct tile_pixels {
    float ax[MAX_TILE * MAX_TILE], ay[MAX_TILE * MAX_TILE], az[MAX_TILE * MAX_TILE];
    float tm[MAX_TILE * MAX_TILE];
    float lr[MAX_TILE * MAX_TILE], lg[MAX_TILE * MAX_TILE], lb[MAX_TILE * MAX_TILE];
};

static inline __attribute__((always_inline)) void
shade_beam(struct tile_pixels *restrict tp, int n, const float *restrict beams, int64_t m,
           int b, const float *restrict medium, const int phase, const int kernel)
{
    const float wx = beams[0 * m + b], wy = beams[1 * m + b], wz = beams[2 * m + b];
    const float dx = beams[3 * m + b], dy = beams[4 * m + b], dz = beams[5 * m + b];
    const float len = beams[6 * m + b], r = beams[7 * m + b];
    const float pr = beams[8 * m + b], pg = beams[9 * m + b], pb = beams[10 * m + b];
    const float nx = beams[11 * m + b], ny = beams[12 * m + b], nz = beams[13 * m + b];
    const float nsin = beams[14 * m + b];
    const float mx = wy * dz - wz * dy, my = wz * dx - wx * dz, mz = wx * dy - wy * dx;
    const float dw = dx * wx + dy * wy + dz * wz;
    const int inside = (0.0f <= -dw) && (-dw <= len);
    const float lo_par = inside ? -INFINITY : INFINITY;
    const float r2 = r * r, inv_r2 = 1.0f / r2, inv_2r = 0.5f / r;
    const float kn = kernel == 1 ? 0.75f / r : 0.5f / r;
    const float g = medium[6];
    const float hg_k = (1.0f - g * g) * INV_4PI, hg_a = 1.0f + g * g, hg_b = 2.0f * g;
    const float str = -medium[3], stg = -medium[4], stb = -medium[5];
    const float *restrict ax = tp->ax, *restrict ay = tp->ay, *restrict az = tp->az;
    const float *restrict tm = tp->tm;
    float *restrict lr = tp->lr, *restrict lg = tp->lg, *restrict lb = tp->lb;

    for (int p0 = 0; p0 < n; p0 += BLOCK_PX) {
        int near = 0;
#pragma omp simd reduction(|:near)
        for (int p = p0; p < p0 + BLOCK_PX; ++p)
            near |= fabsf(ax[p] * nx + ay[p] * ny + az[p] * nz) <= nsin;
        if (!near)
            continue;
#pragma omp simd
        for (int p = p0; p < p0 + BLOCK_PX; ++p) {
            const float cos_ad = ax[p] * dx + ay[p] * dy + az[p] * dz;
            /* cross(a, d) = cross(a -+ d, d): the small difference keeps near-parallel
               sines exact */
            const float sgn = cos_ad < 0.0f ? -1.0f : 1.0f;
            const float ex0 = ax[p] - sgn * dx, ey0 = ay[p] - sgn * dy, ez0 = az[p] - sgn * dz;
            const float cx = ey0 * dz - ez0 * dy;
            const float cy = ez0 * dx - ex0 * dz;
            const float cz = ex0 * dy - ey0 * dx;
            const float sin2 = cx * cx + cy * cy + cz * cz;
            const float sin_t = sqrtf(sin2);
            const int skew = sin_t > PARALLEL_EPS;
            const float inv_sin2 = 1.0f / sin2;
            const float t_star = (mx * cx + my * cy + mz * cz) * inv_sin2;
            const float h = r * sin_t * inv_sin2;
            const float k0 = skew ? t_star - h : -INFINITY;
            const float k1 = skew ? t_star + h : INFINITY;
            const int oblique = fabsf(cos_ad) > PARALLEL_EPS;
            const float inv_cos = 1.0f / cos_ad;
            const float ta = dw * inv_cos, tb = (len + dw) * inv_cos;
            const float a0 = oblique ? MINF(ta, tb) : lo_par;
            const float a1 = oblique ? MAXF(ta, tb) : -lo_par;
            const float t0 = MAXF(MAXF(k0, a0), 0.0f);
            const float t1 = MINF(MINF(k1, a1), tm[p]);
            const float tc = 0.5f * (t0 + t1);
            const float s = tc * cos_ad - dw;
            const float v = MINF(MAXF(s, 0.0f), len);
            const float ex = tc * ax[p] - wx - s * dx;
            const float ey = tc * ay[p] - wy - s * dy;
            const float ez = tc * az[p] - wz - s * dz;
            const float u2 = ex * ex + ey * ey + ez * ez;
            const int hit = (t1 > t0) & (u2 < r2);
            const float k = kernel == 1 ? kn * (1.0f - u2 * inv_r2) : kn;
            float rho = INV_4PI;
            if (phase == 1) {
                const float x = hg_a + hg_b * cos_ad; /* cos_theta = -cos_ad */
                rho = hg_k / (x * sqrtf(x));
            }
            const float wgt = hit ? rho * (t1 - t0) * inv_2r * k : 0.0f;
            const float zv = hit ? v + tc : 0.0f;
            lr[p] += wgt * pr * exp_nonpositive(str * zv);
            lg[p] += wgt * pg * exp_nonpositive(stg * zv);
            lb[p] += wgt * pb * exp_nonpositive(stb * zv);
        }
    }
}

/* One copy of the tile loop per (phase, kernel), so each inner loop is specialised. */
#define SHADE_TILE(NAME, PHASE, KERNEL)                                                   \
    static void NAME(struct tile_pixels *restrict tp, int n, const float *restrict beams, \
                     int64_t m, const int32_t *restrict items, int64_t n_items,          \
                     const float *restrict medium)                                       \
    {                                                                                    \
        for (int64_t i = 0; i < n_items; ++i)                                            \
            shade_beam(tp, n, beams, m, items ? items[i] : (int)i, medium, PHASE, KERNEL); \
    }
SHADE_TILE(shade_tile_iso_box, 0, 0)
SHADE_TILE(shade_tile_iso_epan, 0, 1)
SHADE_TILE(shade_tile_hg_box, 1, 0)
SHADE_TILE(shade_tile_hg_epan, 1, 1)

int beams_render(int width, int height, int tile_size, int n_threads,
                 const float *restrict rays, const float *restrict beams, int64_t n_beams,
                 const int64_t *restrict tile_offsets, const int32_t *restrict tile_items,
                 const float *restrict medium, int phase, int kernel,
                 float *restrict out, double *seconds)
{
    if (tile_size < BLOCK || tile_size > MAX_TILE || tile_size % BLOCK)
        return -1;
    const int64_t n_px = (int64_t)width * height;
    const int tiles_x = (width + tile_size - 1) / tile_size;
    const int tiles_y = (height + tile_size - 1) / tile_size;
    const int n_tiles = tiles_x * tiles_y;
    if (n_threads < 1)
        n_threads = omp_get_max_threads();
    const double start = omp_get_wtime();

#pragma omp parallel num_threads(n_threads)
    {
        struct tile_pixels tp __attribute__((aligned(64)));
#pragma omp for schedule(dynamic, 1)
        for (int tile = 0; tile < n_tiles; ++tile) {
            const int x0 = (tile % tiles_x) * tile_size, y0 = (tile / tiles_x) * tile_size;
            /* pixel i of the tile: block i / 16 (row-major blocks), lane i % 16 (row-major
               in the block); pixels off the image get tmax -1 and so never hit */
            const int bpr = tile_size / BLOCK, n = tile_size * tile_size;
            for (int i = 0; i < n; ++i) {
                const int blk = i / BLOCK_PX, lane = i % BLOCK_PX;
                const int x = x0 + (blk % bpr) * BLOCK + lane % BLOCK;
                const int y = y0 + (blk / bpr) * BLOCK + lane / BLOCK;
                const int in = x < width && y < height;
                const int64_t idx = in ? (int64_t)y * width + x : 0;
                tp.ax[i] = rays[idx];
                tp.ay[i] = rays[n_px + idx];
                tp.az[i] = rays[2 * n_px + idx];
                tp.tm[i] = in ? rays[3 * n_px + idx] : -1.0f;
                tp.lr[i] = tp.lg[i] = tp.lb[i] = 0.0f;
            }
            const int32_t *items = tile_offsets ? tile_items + tile_offsets[tile] : NULL;
            const int64_t n_items =
                tile_offsets ? tile_offsets[tile + 1] - tile_offsets[tile] : n_beams;
            void (*shade)(struct tile_pixels *restrict, int, const float *restrict, int64_t,
                          const int32_t *restrict, int64_t, const float *restrict) =
                phase == 1 ? (kernel == 1 ? shade_tile_hg_epan : shade_tile_hg_box)
                           : (kernel == 1 ? shade_tile_iso_epan : shade_tile_iso_box);
            shade(&tp, n, beams, n_beams, items, n_items, medium);
            for (int i = 0; i < n; ++i) {
                const int blk = i / BLOCK_PX, lane = i % BLOCK_PX;
                const int x = x0 + (blk % bpr) * BLOCK + lane % BLOCK;
                const int y = y0 + (blk / bpr) * BLOCK + lane / BLOCK;
                if (x >= width || y >= height)
                    continue;
                const int64_t idx = (int64_t)y * width + x;
                out[3 * idx + 0] = medium[0] * tp.lr[i];
                out[3 * idx + 1] = medium[1] * tp.lg[i];
                out[3 * idx + 2] = medium[2] * tp.lb[i];
            }
        }
    }
    *seconds = omp_get_wtime() - start;
    return 0;
}
