/* Hand-written C peer of beamsl's physical shader (Equation 3, Beam x Beam 1D), written to be
 * as fast as we can make it rather than to share beamsl's structure.  The whole render is
 * here: camera rays, per-beam set-up, binning and evaluation.
 *
 * 1. Per beam (double precision): the screen box of its capsule (the slopes under which the
 *    eye sees its 2D projections, as beamsl.renderer.binning), and the conic of image-plane
 *    points whose ray passes within r of the beam's axis: for ray q = f + x R + y T,
 *    (q.m)^2 < r^2 |q x d|^2 with m = w x d, a quadratic in x for each pixel row.
 * 2. Binning: per tile row, the union of the exact per-pixel-row intervals gives the tile
 *    columns; per-thread counts, then a counting sort into CSR tile lists (in beam order).
 * 3. Evaluation, OpenMP over 32x32 tiles: per (tile, beam) the interval of each pixel row;
 *    spans of 8 pixels or more are evaluated in place (8 lanes along the row), shorter
 *    spans are packed into a queue of lanes so thin beams fill the vectors.  The common
 *    path (the tube chord inside the beam's end planes) is Equation 3 in closed form with
 *    rsqrt + one Newton step, an inline exp and no divide; lanes whose chord may be clipped
 *    by an end plane or the eye take docs/geometry.md's exact clipped-chord sample, a scalar
 *    port of runtime/beam_geometry.cl and stdlib/physical.bsl (so the image is beamsl's).
 *
 * AVX2 + FMA (8 lanes) where the compiler targets them; otherwise every candidate pixel takes
 * the scalar exact sample (the same image, slower).  Camera rays end at infinity and the
 * medium fills space (medium_entry 0), as in the benchmark's scenes.
 *
 * Layouts:
 *   camera  [11] double: forward f, right R, true up T (unit), tan(fov/2), aspect
 *   beams   [M][8] float: start - eye x, y, z; unit direction x, y, z; length; radius
 *   power   [M][3] float
 *   medium  [7] float: sigma_s r, g, b; sigma_t r, g, b; phase g
 *   out     [H][W][3] float
 *   times   [4] seconds: set-up (rays + per-beam), binning, evaluation, whole render
 *   counts  [5]: (tile, beam) pairs, evaluated lanes, hit (pixel, beam) pairs, lanes that
 *           took the exact clipped-chord sample, beams culled
 */
#include <math.h>
#include <omp.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>
#if defined(__AVX2__) && defined(__FMA__)
#include <immintrin.h>
#define HAVE_AVX2 1
#endif

#define TS 32        /* tile side, pixels */
#define RS 40        /* row stride of a tile's arrays: 8 lanes from column 31 stay inside */
#define LANES 8
#define INPLACE_MIN 8 /* spans at least this long are evaluated in place */
#define INV_4PI 0.0795774715459476679f
#define T_BIG 1e30f
#define SIN_EPS2 1e-24f
#define SIN2_FLOOR 1e-37f
#define COS_EPS 1e-12f
#define M_1_PI_F 0.318309886f
#define M_PI_F 3.14159265f
#define REL_PAD 1e-4  /* radius padding of the culling geometry, relative ... */
#define POS_PAD 4e-6  /* ... and per unit of distance (float32 rounding of the sample) */
#define PIX_PAD 2e-3  /* pixel-coordinate padding */

typedef struct {      /* one beam as the evaluation reads it: 64 bytes, one cache line */
    float wx, wy, wz, dx, dy, dz, len, r;
    float mx, my, mz, dw, kr, kg, kb, inv_r;
} Rec;

typedef struct {      /* one beam's screen geometry (pixel coordinates) */
    double a2, b10, b11, c00, c01, c02; /* x^2 a2 + 2 x (b10 + b11 y) + c00 + c01 y + c02 y^2 */
    int ry0, ry1, cx0, cx1;             /* box rows and columns; ry0 > ry1: culled */
    int full;                            /* no usable conic: whole box rows */
} Geo;

typedef struct {
    double ax, bx, ay, by;  /* plane x = ax px + bx, y = ay py + by */
    double iax;             /* 1 / ax */
} Screen;

typedef struct {
    float ss[3], st[3], g;
    int phase, kernel;
} Med;

/* ---------------------------------------------------------------- the exact sample ---- */

static const float CHORD_A[6] = {
    0.333333343f, -0.0333333351f, 0.00119047624f, -2.20458551e-05f, 2.50521083e-07f,
    -1.92708516e-09f};
static const float CHORD_B[8] = {
    0.666666687f, -0.13333334f, 0.0126984129f, -0.000705467362f, 2.56533585e-05f,
    -6.57778457e-07f, 1.25291129e-08f, -1.84251669e-10f};
static const float CHORD_D[8] = {
    0.266666681f, -0.0507936515f, 0.00423280429f, -0.000205226868f, 6.57778446e-06f,
    -1.50349351e-07f, 2.57952326e-09f, -3.44798426e-11f};
static const float CHORD_F[9] = {
    0.400000006f, -0.104761906f, 0.0134920636f, -0.00110870611f, 6.40023572e-05f,
    -2.74317836e-06f, 9.07678768e-08f, -2.38863151e-09f, 5.11849695e-11f};
static const float CHORD_Q[10] = {
    0.0761904791f, -0.0253968257f, 0.00415584398f, -0.000442027114f, 3.40541301e-05f,
    -2.00981708e-06f, 9.41170413e-08f, -3.58639629e-09f, 1.13412599e-10f, -3.02440083e-12f};

static inline float series(float h2, const float *c, int n)
{
    float r = c[n - 1];
    for (int i = n - 2; i >= 0; --i)
        r = r * h2 + c[i];
    return r;
}

static inline float atan01(float z)
{
    int big = z > 0.414213562f;
    float x = big ? (z - 1.0f) / (z + 1.0f) : z;
    float x2 = x * x;
    float p = ((8.05374449538e-2f * x2 - 1.38776856032e-1f) * x2 + 1.99777106478e-1f) * x2
              - 3.33329491539e-1f;
    return (big ? 0.785398163f : 0.0f) + (p * x2 * x + x);
}

static inline float sincos_half_pi(float h, float *c)
{
    int hi = h > 0.785398163f;
    float x = hi ? (1.57079637f - h) - 4.37113883e-8f : h;
    float x2 = x * x;
    float sn = ((-1.9515295891e-4f * x2 + 8.3321608736e-3f) * x2 - 1.6666654611e-1f) * x2 * x
               + x;
    float cs = ((2.443315711809948e-5f * x2 - 1.388731625493765e-3f) * x2
                + 4.166664568298827e-2f) * x2 * x2 - 0.5f * x2 + 1.0f;
    *c = hi ? sn : cs;
    return hi ? cs : sn;
}

/* runtime/beam_geometry.cl's bsl_tube_chord_moments, one lane */
static float tube_chord_moments(float x0, float x1, float dx, int kernel, float *offset,
                                float *width)
{
    float c0 = sqrtf(fmaxf((1.0f - x0) * (1.0f + x0), 0.0f));
    float c1 = sqrtf(fmaxf((1.0f - x1) * (1.0f + x1), 0.0f));
    float csum = c0 + c1;
    float floor_ = sqrtf(dx * (2.0f - fminf(dx, 2.0f)));
    float den = fmaxf(fmaxf(csum, floor_), 1e-30f);
    float sx = x0 + x1;
    float ratio = 0.5f * csum + sx * sx / (2.0f * den);
    float opc = fmaxf(1.0f + c0 * c1 + x0 * x1, 0.0f);
    float sd = ratio * dx;
    int acute = opc > sd;
    float z = fminf(sd, opc) / fmaxf(fmaxf(sd, opc), 1e-30f);
    float at = atan01(z);
    float atanc = z < 1e-3f ? 1.0f - z * z * (1.0f / 3.0f) : at / (z > 0.0f ? z : 1.0f);
    float slope = acute ? 2.0f * ratio / (acute ? opc : 1.0f) * atanc
                        : (M_PI_F - 2.0f * at) / fmaxf(dx, 1e-30f);
    float h = 0.5f * slope * dx;
    float ch;
    float sh = sincos_half_pi(h, &ch);
    ch = fmaxf(ch, 0.0f);
    float sinc = h == 0.0f ? 1.0f : sh / h;
    float h2 = h * h;
    float tan_m = sx / den;
    float lim = ch / sinc;
    float tau = fminf(fmaxf(tan_m * h, -lim), lim);
    float d = series(h2, CHORD_D, 8);
    float mean, off, spread;
    if (kernel == 0) {
        off = tau * series(h2, CHORD_A, 6) / (2.0f * sinc);
        spread = (h2 + 3.0f * tau * tau) * d / (2.0f * sinc * sinc);
        mean = slope;
    } else {
        float b = series(h2, CHORD_B, 8);
        float big = h2 + tau * tau;
        float m0 = big * b + 2.0f * sinc * ch;
        off = tau * (big * series(h2, CHORD_F, 9) - 2.0f * sinc * sinc * sinc)
              / (6.0f * sinc * m0);
        spread = big * (1.5f * big * series(h2, CHORD_Q, 10) - d) / (sinc * sinc * m0);
        float cos2 = fmaxf(1.0f / (1.0f + tan_m * tan_m), sh * sh);
        mean = slope * (h2 * b + 2.0f * cos2 * sinc * ch);
    }
    *offset = off;
    *width = 0.5f * sqrtf(fmaxf(1.0f + spread - 12.0f * off * off, 0.0f));
    return mean;
}

static inline float exp_scalar(float x)
{
    return expf(x);
}

/* stdlib/physical.bsl's chord_transmittance */
static inline float chord_transmittance(float s, float zc, float x)
{
    return x < 1e-3f ? exp_scalar(-s * zc) * (1.0f + x * x / 6.0f)
                     : (exp_scalar(x - s * zc) - exp_scalar(-x - s * zc)) / (2.0f * x);
}

/* docs/geometry.md's sample of ray a against beam b and the physical shader's value,
 * added to rgb; returns whether the pair hits. */
static int exact_lane(const Rec *b, float ax, float ay, float az, const Med *md, float *rgb)
{
    const float cos_ad = ax * b->dx + ay * b->dy + az * b->dz;
    const float sgn = cos_ad < 0.0f ? -1.0f : 1.0f;
    const float ex = ax - sgn * b->dx, ey = ay - sgn * b->dy, ez = az - sgn * b->dz;
    const float cx = ey * b->dz - ez * b->dy;
    const float cy = ez * b->dx - ex * b->dz;
    const float cz = ex * b->dy - ey * b->dx;
    const float sin2 = cx * cx + cy * cy + cz * cz;
    const int has_k = sin2 > SIN_EPS2;
    const float inv_s = 1.0f / sqrtf(fmaxf(sin2, SIN2_FLOOR));
    const float sin_t = sin2 * inv_s;
    const float tstar = has_k ? (b->mx * cx + b->my * cy + b->mz * cz) * (inv_s * inv_s) : 0.0f;
    const float mlen = sqrtf(b->mx * b->mx + b->my * b->my + b->mz * b->mz);
    const float u = has_k ? fabsf(ex * b->mx + ey * b->my + ez * b->mz) * inv_s : mlen;
    const float q = u * b->inv_r;
    const float an2 = (1.0f - q) * (1.0f + q);
    if (!(an2 > 0.0f))
        return 0;
    const float an = sqrtf(an2);
    const float h = (b->r * an) * inv_s;
    const float k0 = has_k ? tstar - h : -T_BIG;
    const float k1 = has_k ? tstar + h : T_BIG;
    const int has_a = fabsf(cos_ad) > COS_EPS;
    const float inv_c = 1.0f / (has_a ? cos_ad : 1.0f);
    const float ta = b->dw * inv_c, tb = (b->len + b->dw) * inv_c;
    const int inside = (-b->dw >= 0.0f) && (-b->dw <= b->len) && (b->len > 0.0f);
    const float a0 = has_a ? fminf(ta, tb) : (inside ? -T_BIG : T_BIG);
    const float a1 = has_a ? fmaxf(ta, tb) : (inside ? T_BIG : -T_BIG);
    const float t0 = fmaxf(fmaxf(k0, a0), 0.0f);
    const float t1 = fminf(k1, a1);
    if (!(t1 > t0) || !(t1 < T_BIG))
        return 0;
    const int unclipped = (t0 == k0) & (t1 == k1);
    const int ext = (t0 == a0) & (t1 == a1) & has_a;
    float tc = unclipped ? tstar : 0.5f * (t0 + t1);
    const float span = ext ? b->len * fabsf(inv_c) : t1 - t0;
    float inv_sin = inv_s, chord = 0.0f;
    if (!unclipped) {
        const float sr = span * b->inv_r;
        const float xs = has_k ? sin_t / an : 0.0f;
        const float x0 = t0 == k0 ? -1.0f : fminf(fmaxf((t0 - tstar) * b->inv_r * xs, -1.0f), 1.0f);
        const float x1 = t1 == k1 ? 1.0f : fminf(fmaxf((t1 - tstar) * b->inv_r * xs, -1.0f), 1.0f);
        float off, width;
        const float mean = tube_chord_moments(x0, x1, sr * xs, md->kernel, &off, &width);
        inv_sin = sr / an * mean * M_1_PI_F;
        chord = width * span;
        tc = tc + off * span;
    }
    const float v = fminf(fmaxf(tc * cos_ad - b->dw, 0.0f), b->len);
    const float dist = v + tc;
    const float shape = md->kernel == 1 ? 1.0f - q * q : 1.0f;
    float ph = 1.0f;
    if (md->phase == 1) {
        const float d = 1.0f + md->g * md->g + 2.0f * md->g * cos_ad;
        ph = 1.0f / (d * sqrtf(d));
    }
    const float w = shape * ph * inv_sin;
    const float k[3] = {b->kr, b->kg, b->kb};
    for (int c = 0; c < 3; ++c) {
        float t = exp_scalar(-md->st[c] * dist);
        if (chord > 0.0f)
            t = chord_transmittance(md->st[c], dist, md->st[c] * (1.0f + cos_ad) * chord);
        rgb[c] += w * k[c] * t;
    }
    return 1;
}

/* ---------------------------------------------------------- the 8-lane common path ---- */
#ifdef HAVE_AVX2
typedef struct {
    __m256 dx, dy, dz, mx, my, mz, dw, len, r, inv_r, kr, kg, kb;
} BeamV;

typedef struct {
    __m256 st0, st1, st2, hga, hgb;
    int phase, kernel;
} MedV;

static inline __m256 rsqrt_nr(__m256 x)
{
    __m256 y = _mm256_rsqrt_ps(x);
    __m256 hx = _mm256_mul_ps(_mm256_set1_ps(0.5f), x);
    return _mm256_mul_ps(y, _mm256_fnmadd_ps(_mm256_mul_ps(hx, y), y, _mm256_set1_ps(1.5f)));
}

/* exp(x), x <= 0 (Cephes expf: ~1 ulp) */
static inline __m256 exp8(__m256 x)
{
    x = _mm256_max_ps(x, _mm256_set1_ps(-87.0f));
    __m256 n = _mm256_round_ps(_mm256_mul_ps(x, _mm256_set1_ps(1.44269504088896341f)),
                               _MM_FROUND_TO_NEAREST_INT | _MM_FROUND_NO_EXC);
    __m256 r = _mm256_fnmadd_ps(n, _mm256_set1_ps(0.693359375f), x);
    r = _mm256_fnmadd_ps(n, _mm256_set1_ps(-2.12194440e-4f), r);
    __m256 p = _mm256_set1_ps(1.9875691500e-4f);
    p = _mm256_fmadd_ps(p, r, _mm256_set1_ps(1.3981999507e-3f));
    p = _mm256_fmadd_ps(p, r, _mm256_set1_ps(8.3334519073e-3f));
    p = _mm256_fmadd_ps(p, r, _mm256_set1_ps(4.1665795894e-2f));
    p = _mm256_fmadd_ps(p, r, _mm256_set1_ps(1.6666665459e-1f));
    p = _mm256_fmadd_ps(p, r, _mm256_set1_ps(5.0000001201e-1f));
    p = _mm256_fmadd_ps(_mm256_mul_ps(p, r), r, _mm256_add_ps(r, _mm256_set1_ps(1.0f)));
    __m256i e = _mm256_slli_epi32(_mm256_add_epi32(_mm256_cvtps_epi32(n), _mm256_set1_epi32(127)), 23);
    return _mm256_mul_ps(p, _mm256_castsi256_ps(e));
}

/* Contributions of 8 rays (lanes in ok); returns the lanes that need the exact sample in
 * *exact and the lanes the common path hit in *hit. */
static inline void eval8(const BeamV *b, const MedV *md, __m256 ax, __m256 ay, __m256 az,
                         __m256 ok, __m256 *cr, __m256 *cg, __m256 *cb, int *exact, int *hit)
{
    const __m256 zero = _mm256_setzero_ps(), one = _mm256_set1_ps(1.0f);
    const __m256 sign = _mm256_set1_ps(-0.0f);
    __m256 c = _mm256_fmadd_ps(ax, b->dx, _mm256_fmadd_ps(ay, b->dy, _mm256_mul_ps(az, b->dz)));
    __m256 s = _mm256_and_ps(c, sign);
    __m256 ex = _mm256_sub_ps(ax, _mm256_xor_ps(b->dx, s));
    __m256 ey = _mm256_sub_ps(ay, _mm256_xor_ps(b->dy, s));
    __m256 ez = _mm256_sub_ps(az, _mm256_xor_ps(b->dz, s));
    __m256 cx = _mm256_fmsub_ps(ey, b->dz, _mm256_mul_ps(ez, b->dy));
    __m256 cy = _mm256_fmsub_ps(ez, b->dx, _mm256_mul_ps(ex, b->dz));
    __m256 cz = _mm256_fmsub_ps(ex, b->dy, _mm256_mul_ps(ey, b->dx));
    __m256 sin2 = _mm256_fmadd_ps(cx, cx, _mm256_fmadd_ps(cy, cy, _mm256_mul_ps(cz, cz)));
    __m256 inv_s = rsqrt_nr(_mm256_max_ps(sin2, _mm256_set1_ps(SIN2_FLOOR)));
    __m256 tstar = _mm256_mul_ps(
        _mm256_fmadd_ps(b->mx, cx, _mm256_fmadd_ps(b->my, cy, _mm256_mul_ps(b->mz, cz))),
        _mm256_mul_ps(inv_s, inv_s));
    __m256 em = _mm256_fmadd_ps(ex, b->mx, _mm256_fmadd_ps(ey, b->my, _mm256_mul_ps(ez, b->mz)));
    __m256 q = _mm256_mul_ps(_mm256_mul_ps(_mm256_andnot_ps(sign, em), inv_s), b->inv_r);
    __m256 an2 = _mm256_fnmadd_ps(q, q, one);
    __m256 in_tube = _mm256_and_ps(_mm256_cmp_ps(an2, zero, _CMP_GT_OQ), ok);
    if (_mm256_testz_ps(in_tube, in_tube)) {
        *cr = *cg = *cb = zero;
        *exact = *hit = 0;
        return;
    }
    __m256 an = _mm256_mul_ps(an2, rsqrt_nr(_mm256_max_ps(an2, _mm256_set1_ps(1e-30f))));
    __m256 h = _mm256_mul_ps(_mm256_mul_ps(b->r, an), inv_s);
    __m256 sa = _mm256_fmsub_ps(tstar, c, b->dw);          /* axial coordinate at t* */
    __m256 hc = _mm256_mul_ps(h, _mm256_andnot_ps(sign, c)); /* half the chord's axial extent */
    __m256 fast = _mm256_and_ps(in_tube, _mm256_cmp_ps(sin2, _mm256_set1_ps(SIN_EPS2), _CMP_GT_OQ));
    fast = _mm256_and_ps(fast, _mm256_cmp_ps(tstar, h, _CMP_GT_OQ));
    fast = _mm256_and_ps(fast, _mm256_cmp_ps(sa, hc, _CMP_GE_OQ));
    fast = _mm256_and_ps(fast, _mm256_cmp_ps(_mm256_add_ps(sa, hc), b->len, _CMP_LE_OQ));
    *exact = _mm256_movemask_ps(_mm256_andnot_ps(fast, in_tube));
    *hit = _mm256_movemask_ps(fast);
    __m256 w = inv_s;
    if (md->kernel == 1)
        w = _mm256_mul_ps(w, an2);
    if (md->phase == 1) {
        __m256 d = _mm256_fmadd_ps(md->hgb, c, md->hga);
        __m256 rd = rsqrt_nr(d);
        w = _mm256_mul_ps(w, _mm256_mul_ps(rd, _mm256_mul_ps(rd, rd)));
    }
    w = _mm256_and_ps(w, fast);
    __m256 dist = _mm256_add_ps(sa, tstar); /* v + z */
    *cr = _mm256_mul_ps(_mm256_mul_ps(w, b->kr), exp8(_mm256_mul_ps(md->st0, dist)));
    *cg = _mm256_mul_ps(_mm256_mul_ps(w, b->kg), exp8(_mm256_mul_ps(md->st1, dist)));
    *cb = _mm256_mul_ps(_mm256_mul_ps(w, b->kb), exp8(_mm256_mul_ps(md->st2, dist)));
}

/* The first n (<= LANES) queued rays against one beam: the common sample, then the exact
 * sample for the lanes that need it, added into the tile's rows at the rays' pixels qp. */
static inline void eval_queue(const BeamV *bv, const MedV *mv, const Med *md, const Rec *br,
                              __m256 iota, const float *qx, const float *qy, const float *qz,
                              const int *qp, int n, float *lr, float *lg, float *lb,
                              int64_t *lanes, int64_t *hits, int64_t *exact)
{
    /* unused queue lanes hold stale rays: masked off by ok */
    const __m256 ok = _mm256_cmp_ps(iota, _mm256_set1_ps((float)n), _CMP_LT_OQ);
    __m256 cr, cg, cbv;
    int ex, hm;
    eval8(bv, mv, _mm256_loadu_ps(qx), _mm256_loadu_ps(qy), _mm256_loadu_ps(qz), ok,
          &cr, &cg, &cbv, &ex, &hm);
    *lanes += LANES;
    *hits += __builtin_popcount(hm);
    if (hm) {
        float vr[LANES], vg[LANES], vb[LANES];
        _mm256_storeu_ps(vr, cr);
        _mm256_storeu_ps(vg, cg);
        _mm256_storeu_ps(vb, cbv);
        for (int l = 0; l < n; ++l) {
            lr[qp[l]] += vr[l];
            lg[qp[l]] += vg[l];
            lb[qp[l]] += vb[l];
        }
    }
    while (ex) {
        const int l = __builtin_ctz(ex);
        ex &= ex - 1;
        float rgb[3] = {0, 0, 0};
        ++*exact;
        if (exact_lane(br, qx[l], qy[l], qz[l], md, rgb)) {
            ++*hits;
            lr[qp[l]] += rgb[0];
            lg[qp[l]] += rgb[1];
            lb[qp[l]] += rgb[2];
        }
    }
}

#endif

/* ------------------------------------------------------------- screen geometry ---- */

/* slopes x/z over the 2D capsule (x0,z0)-(x1,z1) of radius r (binning._slope_range) */
static void slope_range(double x0, double z0, double x1, double z1, double r, double *lo,
                        double *hi, int *behind)
{
    double ex = x1 - x0, ez = z1 - z0, e2 = ex * ex + ez * ez;
    double s = e2 > 0 ? -(x0 * ex + z0 * ez) / e2 : 0.0;
    s = s < 0 ? 0 : s > 1 ? 1 : s;
    int full = hypot(x0 + s * ex, z0 + s * ez) <= r * (1 + 1e-9);
    double d0 = hypot(x0, z0), d1 = hypot(x1, z1);
    double a0 = asin(fmin(r / (d0 > 0 ? d0 : 1.0), 1.0));
    double a1 = asin(fmin(r / (d1 > 0 ? d1 : 1.0), 1.0));
    double phi0 = atan2(x0, z0);
    double delta = atan2(z0 * x1 - x0 * z1, x0 * x1 + z0 * z1);
    double l = phi0 + fmin(-a0, delta - a1), h = phi0 + fmax(a0, delta + a1);
    double turns = round(0.5 * (l + h) / (2 * M_PI)) * (2 * M_PI);
    l -= turns;
    h -= turns;
    full |= h - l >= M_PI;
    *behind = !full && (h <= -M_PI / 2 || l >= M_PI / 2);
    *lo = (full || l <= -M_PI / 2) ? -INFINITY : tan(fmax(l, -M_PI / 2));
    *hi = (full || h >= M_PI / 2) ? INFINITY : tan(fmin(h, M_PI / 2));
}

static inline int clampi(double v, int lo, int hi)
{
    return v < lo ? lo : v > hi ? hi : (int)v;
}

static void beam_setup(const float *bm, const float *pw, const double *cam, const Screen *sc,
                       int width, int height, const Med *md, Rec *rec, Geo *geo)
{
    const double wx = bm[0], wy = bm[1], wz = bm[2], dx = bm[3], dy = bm[4], dz = bm[5];
    const double len = bm[6], r = bm[7];
    const double mx = wy * dz - wz * dy, my = wz * dx - wx * dz, mz = wx * dy - wy * dx;
    const float kn = md->kernel == 1 ? 0.75f / bm[7] : 0.5f / bm[7];
    const float pn = md->phase == 1 ? (1.0f - md->g * md->g) * INV_4PI : INV_4PI;
    /* the float32 record as beamsl's kernel computes it (bsl_beam_prepare) */
    const float fwx = bm[0], fwy = bm[1], fwz = bm[2], fdx = bm[3], fdy = bm[4], fdz = bm[5];
    *rec = (Rec){fwx, fwy, fwz, fdx, fdy, fdz, bm[6], bm[7],
                 fwy * fdz - fwz * fdy, fwz * fdx - fwx * fdz, fwx * fdy - fwy * fdx,
                 fdx * fwx + fdy * fwy + fdz * fwz,
                 pw[0] * md->ss[0] * kn * pn, pw[1] * md->ss[1] * kn * pn,
                 pw[2] * md->ss[2] * kn * pn, 1.0f / bm[7]};
    const double *f = cam, *R = cam + 3, *T = cam + 6;
    const double ex1 = wx + dx * len, ey1 = wy + dy * len, ez1 = wz + dz * len;
    const double far = fmax(sqrt(wx * wx + wy * wy + wz * wz),
                            sqrt(ex1 * ex1 + ey1 * ey1 + ez1 * ez1));
    const double rp = r * (1 + REL_PAD) + POS_PAD * far;
    const double X0 = wx * R[0] + wy * R[1] + wz * R[2], X1 = ex1 * R[0] + ey1 * R[1] + ez1 * R[2];
    const double Y0 = wx * T[0] + wy * T[1] + wz * T[2], Y1 = ex1 * T[0] + ey1 * T[1] + ez1 * T[2];
    const double Z0 = wx * f[0] + wy * f[1] + wz * f[2], Z1 = ex1 * f[0] + ey1 * f[1] + ez1 * f[2];
    double xl, xh, yl, yh;
    int bx, by;
    slope_range(X0, Z0, X1, Z1, rp, &xl, &xh, &bx);
    slope_range(Y0, Z0, Y1, Z1, rp, &yl, &yh, &by);
    geo->ry0 = 1;
    geo->ry1 = 0;
    if (bx || by)
        return;
    /* pixel px's plane x is ax px + bx: px = (x - bx) / ax; rows run downwards (ay < 0) */
    const double pxl = (xl - sc->bx) * sc->iax - PIX_PAD, pxh = (xh - sc->bx) * sc->iax + PIX_PAD;
    const double pyl = (yh - sc->by) / sc->ay - PIX_PAD, pyh = (yl - sc->by) / sc->ay + PIX_PAD;
    if (pxh < 0 || pyh < 0 || pxl > width - 1 || pyl > height - 1)
        return;
    geo->cx0 = clampi(ceil(pxl), 0, width - 1);
    geo->cx1 = clampi(floor(pxh), 0, width - 1);
    geo->ry0 = clampi(ceil(pyl), 0, height - 1);
    geo->ry1 = clampi(floor(pyh), 0, height - 1);
    if (geo->cx0 > geo->cx1)
        geo->ry0 = geo->ry1 + 1;
    /* the conic in plane coordinates: q = f + x R + y T */
    const double fm = f[0] * mx + f[1] * my + f[2] * mz, Rm = R[0] * mx + R[1] * my + R[2] * mz;
    const double Tm = T[0] * mx + T[1] * my + T[2] * mz;
    double Cf[3] = {f[1] * dz - f[2] * dy, f[2] * dx - f[0] * dz, f[0] * dy - f[1] * dx};
    double CT[3] = {T[1] * dz - T[2] * dy, T[2] * dx - T[0] * dz, T[0] * dy - T[1] * dx};
    double D[3] = {R[1] * dz - R[2] * dy, R[2] * dx - R[0] * dz, R[0] * dy - R[1] * dx};
    const double r2 = rp * rp;
    const double DD = D[0] * D[0] + D[1] * D[1] + D[2] * D[2];
    const double CfD = Cf[0] * D[0] + Cf[1] * D[1] + Cf[2] * D[2];
    const double CTD = CT[0] * D[0] + CT[1] * D[1] + CT[2] * D[2];
    const double CfCf = Cf[0] * Cf[0] + Cf[1] * Cf[1] + Cf[2] * Cf[2];
    const double CfCT = Cf[0] * CT[0] + Cf[1] * CT[1] + Cf[2] * CT[2];
    const double CTCT = CT[0] * CT[0] + CT[1] * CT[1] + CT[2] * CT[2];
    geo->a2 = Rm * Rm - r2 * DD;
    geo->b10 = fm * Rm - r2 * CfD;
    geo->b11 = Tm * Rm - r2 * CTD;
    geo->c00 = fm * fm - r2 * CfCf;
    geo->c01 = 2.0 * (fm * Tm - r2 * CfCT);
    geo->c02 = Tm * Tm - r2 * CTCT;
    /* a hyperbola or parabola (rays along the beam in view), or a beam too close to the
       eye for the root formula: the box's rows whole */
    geo->full = !(geo->a2 > 1e-12 * (Rm * Rm + r2 * DD)) || Z0 < 4 * rp || Z1 < 4 * rp;
}

/* columns [lo[i], hi[i]] (lo > hi: none) of pixel rows y0 .. y0 + n - 1 whose rays pass
 * within the padded radius of the beam's axis, inside columns [c0, c1]; lo and hi have
 * room for n rounded up to a multiple of 4 */
static inline void row_spans(const Geo *g, const Screen *sc, int y0, int n, int c0, int c1,
                             int *lo, int *hi)
{
    if (g->full) {
        for (int i = 0; i < n; ++i) {
            lo[i] = c0;
            hi[i] = c1;
        }
        return;
    }
    const double inv_a2 = 1.0 / g->a2;
#ifdef HAVE_AVX2
    const __m256d ay = _mm256_set1_pd(sc->ay), by = _mm256_set1_pd(sc->by);
    const __m256d b10 = _mm256_set1_pd(g->b10), b11 = _mm256_set1_pd(g->b11);
    const __m256d c00 = _mm256_set1_pd(g->c00), c01 = _mm256_set1_pd(g->c01);
    const __m256d c02 = _mm256_set1_pd(g->c02), a2 = _mm256_set1_pd(g->a2);
    const __m256d ia2 = _mm256_set1_pd(inv_a2 * sc->iax);
    const __m256d off = _mm256_set1_pd(-sc->bx * sc->iax), pad = _mm256_set1_pd(PIX_PAD);
    const __m256d lo_c = _mm256_set1_pd(c0), hi_c = _mm256_set1_pd(c1);
    const __m256d lo_e = _mm256_set1_pd(c1 + 1.0), hi_e = _mm256_set1_pd(c0 - 1.0);
    const __m256d zero = _mm256_setzero_pd(), step = _mm256_setr_pd(0, 1, 2, 3);
    for (int i = 0; i < n; i += 4) {
        const __m256d y = _mm256_fmadd_pd(ay, _mm256_add_pd(_mm256_set1_pd(y0 + i), step), by);
        const __m256d b1 = _mm256_fmadd_pd(b11, y, b10);
        const __m256d c0v = _mm256_fmadd_pd(y, _mm256_fmadd_pd(y, c02, c01), c00);
        const __m256d disc = _mm256_fmsub_pd(b1, b1, _mm256_mul_pd(a2, c0v));
        const __m256d sq = _mm256_sqrt_pd(_mm256_max_pd(disc, zero));
        const __m256d ok = _mm256_cmp_pd(disc, zero, _CMP_GE_OQ);
        /* pixel column of plane x: (x - bx) / ax */
        __m256d pl = _mm256_fmadd_pd(_mm256_sub_pd(_mm256_setzero_pd(), _mm256_add_pd(b1, sq)), ia2, off);
        __m256d ph = _mm256_fmadd_pd(_mm256_sub_pd(sq, b1), ia2, off);
        pl = _mm256_ceil_pd(_mm256_sub_pd(pl, pad));
        ph = _mm256_floor_pd(_mm256_add_pd(ph, pad));
        pl = _mm256_min_pd(_mm256_max_pd(pl, lo_c), lo_e);   /* max first: NaN -> c0 */
        ph = _mm256_max_pd(_mm256_min_pd(ph, hi_c), hi_e);
        pl = _mm256_blendv_pd(lo_e, pl, ok);
        ph = _mm256_blendv_pd(hi_e, ph, ok);
        _mm_storeu_si128((__m128i *)(lo + i), _mm256_cvttpd_epi32(pl));
        _mm_storeu_si128((__m128i *)(hi + i), _mm256_cvttpd_epi32(ph));
    }
#else
    for (int i = 0; i < n; ++i) {
        const double y = sc->ay * (y0 + i) + sc->by;
        const double b1 = g->b10 + g->b11 * y;
        const double c0v = g->c00 + y * (g->c01 + y * g->c02);
        const double disc = b1 * b1 - g->a2 * c0v;
        const double sq = sqrt(disc > 0 ? disc : 0);
        const double xl = (-b1 - sq) * inv_a2, xh = (-b1 + sq) * inv_a2;
        double pl = ceil((xl - sc->bx) * sc->iax - PIX_PAD);
        double ph = floor((xh - sc->bx) * sc->iax + PIX_PAD);
        pl = pl > c0 ? pl : c0;   /* NaN: c0 */
        pl = pl < c1 + 1 ? pl : c1 + 1;
        ph = ph < c1 ? ph : c1;
        ph = ph > c0 - 1 ? ph : c0 - 1;
        const int ok = disc >= 0;
        lo[i] = ok ? (int)pl : c1 + 1;
        hi[i] = ok ? (int)ph : c0 - 1;
    }
#endif
}

/* ------------------------------------------------------------------ the render ---- */

typedef struct {
    int32_t beam, ty, tx0, tx1;
} Span;

int beams_render(int width, int height, const double *cam, const float *beams,
                 const float *power, int64_t n_beams, const float *medium, int phase, int kernel,
                 int n_threads, float *out, double *times, int64_t *counts)
{
    const double t_start = omp_get_wtime();
    if (n_threads < 1)
        n_threads = omp_get_max_threads();
    const int tiles_x = (width + TS - 1) / TS, tiles_y = (height + TS - 1) / TS;
    const int n_tiles = tiles_x * tiles_y;
    const double k = cam[9], aspect = cam[10];
    Screen sc = {2.0 * k * aspect / width, (1.0 / width - 1.0) * k * aspect, -2.0 * k / height,
                 (1.0 - 1.0 / height) * k, 0.0};
    sc.iax = 1.0 / sc.ax;
    Med md = {{medium[0], medium[1], medium[2]}, {medium[3], medium[4], medium[5]}, medium[6],
              phase, kernel};
    const int64_t n_px = (int64_t)width * height;
    float *rays = malloc(sizeof(float) * 3 * n_px);
    Rec *rec = aligned_alloc(64, sizeof(Rec) * (n_beams > 0 ? n_beams : 1));
    Geo *geo = malloc(sizeof(Geo) * (n_beams > 0 ? n_beams : 1));
    int64_t *tcount = calloc((size_t)n_threads * n_tiles, sizeof(int64_t));
    Span **spans = calloc(n_threads, sizeof(Span *));
    int64_t *n_spans = calloc(n_threads, sizeof(int64_t));
    int64_t *offsets = malloc(sizeof(int64_t) * (n_tiles + 1));
    if (!rays || !rec || !geo || !tcount || !spans || !n_spans || !offsets)
        return -1;
    int64_t culled = 0, lanes_total = 0, hits_total = 0, exact_total = 0;
    int failed = 0;
    double t_setup = 0, t_bin = 0;
    int32_t *items = NULL;

#pragma omp parallel num_threads(n_threads) reduction(+:culled)
    {
        const int tid = omp_get_thread_num();
        const double *f = cam, *R = cam + 3, *T = cam + 6;
#pragma omp for schedule(static)
        for (int y = 0; y < height; ++y)
            for (int x = 0; x < width; ++x) {
                const double px = sc.ax * x + sc.bx, py = sc.ay * y + sc.by;
                double q[3] = {f[0] + px * R[0] + py * T[0], f[1] + px * R[1] + py * T[1],
                               f[2] + px * R[2] + py * T[2]};
                const double inv = 1.0 / sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2]);
                const int64_t i = (int64_t)y * width + x;
                rays[i] = q[0] * inv;
                rays[n_px + i] = q[1] * inv;
                rays[2 * n_px + i] = q[2] * inv;
            }
#pragma omp for schedule(static)
        for (int64_t b = 0; b < n_beams; ++b)
            beam_setup(beams + 8 * b, power + 3 * b, cam, &sc, width, height, &md, rec + b,
                       geo + b);
#pragma omp single
        t_setup = omp_get_wtime() - t_start;
        /* binning, pass 1: each thread's beams' tile-row spans and its per-tile counts */
        int64_t cap = 1024, ns = 0;
        Span *mine = malloc(sizeof(Span) * cap);
        int64_t *cnt = tcount + (int64_t)tid * n_tiles;
        int lo[TS + 4], hi[TS + 4];
#pragma omp for schedule(static)
        for (int64_t b = 0; b < n_beams; ++b) {
            const Geo *g = geo + b;
            if (g->ry0 > g->ry1) {
                ++culled;
                continue;
            }
            for (int ty = g->ry0 / TS; ty <= g->ry1 / TS; ++ty) {
                const int y0 = ty * TS > g->ry0 ? ty * TS : g->ry0;
                const int y1 = ty * TS + TS - 1 < g->ry1 ? ty * TS + TS - 1 : g->ry1;
                row_spans(g, &sc, y0, y1 - y0 + 1, g->cx0, g->cx1, lo, hi);
                int l = width, h = -1;
                for (int i = 0; i <= y1 - y0; ++i)
                    if (lo[i] <= hi[i]) {
                        l = lo[i] < l ? lo[i] : l;
                        h = hi[i] > h ? hi[i] : h;
                    }
                if (h < l)
                    continue;
                if (ns == cap) {
                    cap *= 2;
                    Span *grown = realloc(mine, sizeof(Span) * cap);
                    if (!grown) {
                        failed = 1;
                        break;
                    }
                    mine = grown;
                }
                mine[ns++] = (Span){(int32_t)b, ty, l / TS, h / TS};
                for (int tx = l / TS; tx <= h / TS; ++tx)
                    ++cnt[ty * tiles_x + tx];
            }
        }
        spans[tid] = mine;
        n_spans[tid] = ns;
#pragma omp barrier
#pragma omp single
        {
            int64_t run = 0;
            for (int t = 0; t < n_tiles; ++t) {
                offsets[t] = run;
                for (int th = 0; th < n_threads; ++th) {
                    const int64_t c = tcount[(int64_t)th * n_tiles + t];
                    tcount[(int64_t)th * n_tiles + t] = run;  /* becomes the write cursor */
                    run += c;
                }
            }
            offsets[n_tiles] = run;
            items = malloc(sizeof(int32_t) * (run > 0 ? run : 1));
            if (!items)
                failed = 1;
        }
        if (!failed)
            for (int64_t i = 0; i < ns; ++i)
                for (int tx = mine[i].tx0; tx <= mine[i].tx1; ++tx)
                    items[cnt[mine[i].ty * tiles_x + tx]++] = mine[i].beam;
#pragma omp barrier
#pragma omp single
        t_bin = omp_get_wtime() - t_start - t_setup;

        /* evaluation */
        float *tax = aligned_alloc(64, sizeof(float) * 7 * TS * RS);
        float *tay = tax + TS * RS, *taz = tay + TS * RS;
        float *lr = taz + TS * RS, *lg = lr + TS * RS, *lb = lg + TS * RS;
        int64_t lanes = 0, hits = 0, exact = 0;
#ifdef HAVE_AVX2
        MedV mv = {_mm256_set1_ps(-md.st[0]), _mm256_set1_ps(-md.st[1]),
                   _mm256_set1_ps(-md.st[2]), _mm256_set1_ps(1.0f + md.g * md.g),
                   _mm256_set1_ps(2.0f * md.g), phase, kernel};
        const __m256 iota = _mm256_setr_ps(0, 1, 2, 3, 4, 5, 6, 7);
        const __m256i iota_i = _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7);
        float qx[2 * LANES] = {0}, qy[2 * LANES] = {0}, qz[2 * LANES] = {0};
        int qp[2 * LANES] = {0};
#endif
#pragma omp for schedule(dynamic, 1)
        for (int tile = 0; tile < (failed ? 0 : n_tiles); ++tile) {
            const int x0 = (tile % tiles_x) * TS, y0 = (tile / tiles_x) * TS;
            const int xe = x0 + TS - 1 < width - 1 ? x0 + TS - 1 : width - 1;
            const int ye = y0 + TS - 1 < height - 1 ? y0 + TS - 1 : height - 1;
            memset(tax, 0, sizeof(float) * 6 * TS * RS);
            for (int y = y0; y <= ye; ++y)
                for (int x = x0; x <= xe; ++x) {
                    const int64_t i = (int64_t)y * width + x;
                    const int p = (y - y0) * RS + (x - x0);
                    tax[p] = rays[i];
                    tay[p] = rays[n_px + i];
                    taz[p] = rays[2 * n_px + i];
                }
            const int64_t k0 = offsets[tile], k1 = offsets[tile + 1];
            for (int64_t kk = k0; kk < k1; ++kk) {
                if (kk + 4 < k1) {
                    __builtin_prefetch(rec + items[kk + 4]);
                    __builtin_prefetch(geo + items[kk + 4]);
                }
                const int b = items[kk];
                const Rec *br = rec + b;
                const Geo *g = geo + b;
                const int ya = g->ry0 > y0 ? g->ry0 : y0, yb = g->ry1 < ye ? g->ry1 : ye;
                const int ca = g->cx0 > x0 ? g->cx0 : x0, cb = g->cx1 < xe ? g->cx1 : xe;
                if (ya > yb || ca > cb)
                    continue;
                row_spans(g, &sc, ya, yb - ya + 1, ca, cb, lo, hi);
#ifdef HAVE_AVX2
                const BeamV bv = {_mm256_set1_ps(br->dx), _mm256_set1_ps(br->dy),
                                  _mm256_set1_ps(br->dz), _mm256_set1_ps(br->mx),
                                  _mm256_set1_ps(br->my), _mm256_set1_ps(br->mz),
                                  _mm256_set1_ps(br->dw), _mm256_set1_ps(br->len),
                                  _mm256_set1_ps(br->r), _mm256_set1_ps(br->inv_r),
                                  _mm256_set1_ps(br->kr), _mm256_set1_ps(br->kg),
                                  _mm256_set1_ps(br->kb)};
                int nq = 0;
                for (int i = 0; i <= yb - ya; ++i) {
                    if (lo[i] > hi[i])
                        continue;
                    const int row = (ya + i - y0) * RS - x0;
                    const int n = hi[i] - lo[i] + 1;
                    if (n >= INPLACE_MIN) {
                        for (int x = lo[i]; x <= hi[i]; x += LANES) {
                            const int p = row + x;
                            const __m256 ok = _mm256_cmp_ps(
                                iota, _mm256_set1_ps((float)(hi[i] - x)), _CMP_LE_OQ);
                            __m256 cr, cg, cbv;
                            int ex, hm;
                            eval8(&bv, &mv, _mm256_loadu_ps(tax + p), _mm256_loadu_ps(tay + p),
                                  _mm256_loadu_ps(taz + p), ok, &cr, &cg, &cbv, &ex, &hm);
                            lanes += LANES;
                            hits += __builtin_popcount(hm);
                            _mm256_storeu_ps(lr + p, _mm256_add_ps(_mm256_loadu_ps(lr + p), cr));
                            _mm256_storeu_ps(lg + p, _mm256_add_ps(_mm256_loadu_ps(lg + p), cg));
                            _mm256_storeu_ps(lb + p, _mm256_add_ps(_mm256_loadu_ps(lb + p), cbv));
                            while (ex) {
                                const int l = __builtin_ctz(ex);
                                ex &= ex - 1;
                                float rgb[3] = {0, 0, 0};
                                ++exact;
                                if (exact_lane(br, tax[p + l], tay[p + l], taz[p + l], &md, rgb)) {
                                    ++hits;
                                    lr[p + l] += rgb[0];
                                    lg[p + l] += rgb[1];
                                    lb[p + l] += rgb[2];
                                }
                            }
                        }
                        continue;
                    }
                    {   /* n < 8: copy 8 and keep n (the queue and the rows have room) */
                        const int p = row + lo[i];
                        _mm256_storeu_ps(qx + nq, _mm256_loadu_ps(tax + p));
                        _mm256_storeu_ps(qy + nq, _mm256_loadu_ps(tay + p));
                        _mm256_storeu_ps(qz + nq, _mm256_loadu_ps(taz + p));
                        _mm256_storeu_si256((__m256i *)(qp + nq),
                                            _mm256_add_epi32(_mm256_set1_epi32(p), iota_i));
                        nq += n;
                    }
                    while (nq >= LANES) {
                        eval_queue(&bv, &mv, &md, br, iota, qx, qy, qz, qp, LANES, lr, lg, lb,
                                   &lanes, &hits, &exact);
                        _mm256_storeu_ps(qx, _mm256_loadu_ps(qx + LANES));
                        _mm256_storeu_ps(qy, _mm256_loadu_ps(qy + LANES));
                        _mm256_storeu_ps(qz, _mm256_loadu_ps(qz + LANES));
                        _mm256_storeu_si256((__m256i *)qp,
                                            _mm256_loadu_si256((const __m256i *)(qp + LANES)));
                        nq -= LANES;
                    }
                }
                if (nq > 0)  /* the last rows were long spans: flush what is queued */
                    eval_queue(&bv, &mv, &md, br, iota, qx, qy, qz, qp, nq, lr, lg, lb,
                               &lanes, &hits, &exact);
#else
                for (int i = 0; i <= yb - ya; ++i)
                    for (int x = lo[i]; x <= hi[i]; ++x) {
                        const int p = (ya + i - y0) * RS + (x - x0);
                        float rgb[3] = {0, 0, 0};
                        ++lanes;
                        ++exact;
                        if (exact_lane(br, tax[p], tay[p], taz[p], &md, rgb)) {
                            ++hits;
                            lr[p] += rgb[0];
                            lg[p] += rgb[1];
                            lb[p] += rgb[2];
                        }
                    }
#endif
            }
            for (int y = y0; y <= ye; ++y)
                for (int x = x0; x <= xe; ++x) {
                    const int p = (y - y0) * RS + (x - x0);
                    float *o = out + 3 * ((int64_t)y * width + x);
                    o[0] = lr[p];
                    o[1] = lg[p];
                    o[2] = lb[p];
                }
        }
        free(tax);
#pragma omp atomic
        lanes_total += lanes;
#pragma omp atomic
        hits_total += hits;
#pragma omp atomic
        exact_total += exact;
        free(mine);
    }
    const double t_end = omp_get_wtime();
    times[0] = t_setup;
    times[1] = t_bin;
    times[2] = t_end - t_start - t_setup - t_bin;
    times[3] = t_end - t_start;
    counts[0] = offsets[n_tiles];
    counts[1] = lanes_total;
    counts[2] = hits_total;
    counts[3] = exact_total;
    counts[4] = culled;
    free(items);
    free(offsets);
    free(n_spans);
    free(spans);
    free(tcount);
    free(geo);
    free(rec);
    free(rays);
    return failed ? -2 : 0;
}

/* A model of beamsl's work for the table: of a tile list (beamsl.renderer.binning's, CSR,
 * tile x tile tiles), the (bw x bh block, beam) pairs whose wedge test passes (some pixel
 * centre ray with |n.a| <= bound; wedges [M][4] = n, bound, beamsl.binning.beam_wedges),
 * blocks off the image skipped, as the kernel's work-items do.  Returns the count. */
int64_t wedge_blocks(int width, int height, int tile, int bw, int bh, const double *cam,
                     const int64_t *offsets, const int32_t *items, const float *wedges,
                     int n_threads)
{
    if (n_threads < 1)
        n_threads = omp_get_max_threads();
    const int tiles_x = (width + tile - 1) / tile, tiles_y = (height + tile - 1) / tile;
    const double k = cam[9], aspect = cam[10];
    const double *f = cam, *R = cam + 3, *T = cam + 6;
    int64_t total = 0;
#pragma omp parallel num_threads(n_threads) reduction(+:total)
    {
        float *ax = malloc(sizeof(float) * 3 * tile * tile);
        float *ay = ax + tile * tile, *az = ay + tile * tile;
#pragma omp for schedule(dynamic, 1)
        for (int t = 0; t < tiles_x * tiles_y; ++t) {
            const int x0 = (t % tiles_x) * tile, y0 = (t / tiles_x) * tile;
            for (int j = 0; j < tile * tile; ++j) {
                /* pixel j: block j / (bw bh) in row-major blocks, lane j % (bw bh) */
                const int blk = j / (bw * bh), lane = j % (bw * bh);
                const int x = x0 + (blk % (tile / bw)) * bw + lane % bw;
                const int y = y0 + (blk / (tile / bw)) * bh + lane / bw;
                const double px = (2.0 * (x + 0.5) / width - 1.0) * k * aspect;
                const double py = (1.0 - 2.0 * (y + 0.5) / height) * k;
                double q[3] = {f[0] + px * R[0] + py * T[0], f[1] + px * R[1] + py * T[1],
                               f[2] + px * R[2] + py * T[2]};
                const double inv = 1.0 / sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2]);
                ax[j] = q[0] * inv;
                ay[j] = q[1] * inv;
                az[j] = q[2] * inv;
            }
            const int nblk = (tile / bw) * (tile / bh);
            for (int64_t kk = offsets[t]; kk < offsets[t + 1]; ++kk) {
                const float *w = wedges + 4 * (int64_t)items[kk];
                for (int blk = 0; blk < nblk; ++blk) {
                    const int bx = x0 + (blk % (tile / bw)) * bw, by = y0 + (blk / (tile / bw)) * bh;
                    if (bx >= width || by >= height)
                        continue;
                    int near = 0;
                    for (int l = blk * bw * bh; l < (blk + 1) * bw * bh; ++l)
                        near |= fabsf(ax[l] * w[0] + ay[l] * w[1] + az[l] * w[2]) <= w[3];
                    total += near;
                }
            }
        }
        free(ax);
    }
    return total;
}
