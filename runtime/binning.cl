/* Screen-space binning on the device: beamsl.renderer.binning's steps 1-3 for the tile
 * lists alone (no fast flags, no block masks), in float64 with the same operations in
 * the same order, so that the lists are the host's (docs/kernel.md, "Binning").
 *
 * Work-item g takes the segments [g * per, (g + 1) * per) in order.  bsl_bin_count writes
 * its pairs per tile into counts[g][tile]; the host turns the counts into each tile's list
 * offsets and each work-item's cursor into them; bsl_bin_fill recomputes the pairs and
 * writes the segment indices at the cursors.  Each tile's list is so ascending, as the
 * host's, whatever order the work-items run in.
 *
 * Built with -DBIN_REL_PAD, BIN_POS_PAD, BIN_PIXEL_PAD (binning's paddings). */
#pragma OPENCL EXTENSION cl_khr_fp64 : enable
#pragma OPENCL FP_CONTRACT OFF

/* PoCL does not inline its builtin library (runtime/prelude.cl): LLVM's intrinsics instead */
#if defined(BSL_INLINE_BUILTINS) && defined(__clang__)
#define BIN_SQRT(x) __builtin_sqrt(x)
#define BIN_FABS(x) __builtin_fabs(x)
#define BIN_CEIL(x) __builtin_ceil(x)
#define BIN_FLOOR(x) __builtin_floor(x)
#define BIN_RINT(x) __builtin_rint(x)
#else
#define BIN_SQRT(x) sqrt(x)
#define BIN_FABS(x) fabs(x)
#define BIN_CEIL(x) ceil(x)
#define BIN_FLOOR(x) floor(x)
#define BIN_RINT(x) rint(x)
#endif

#define BIN_PI 3.141592653589793
#define BIN_TWO_PI 6.283185307179586
#define BIN_HALF_PI 1.5707963267948966

/* NumPy's minimum and maximum: a NaN operand gives NaN */
static inline double bin_min(double a, double b) { return (a < b || a != a) ? a : b; }
static inline double bin_max(double a, double b) { return (a > b || a != a) ? a : b; }
static inline int bin_imin(int a, int b) { return a < b ? a : b; }
static inline int bin_imax(int a, int b) { return a > b ? a : b; }
static inline double bin_clip(double x, double lo, double hi) { return bin_min(bin_max(x, lo), hi); }

typedef struct {
    double lo, hi;
    int behind;
} bin_slopes;

/* binning._tangent_slopes: both end circles in front (z > 2r) */
static bin_slopes bin_tangent_slopes(double x0, double z0, double x1, double z1, double r)
{
    double den0 = z0 * z0 - r * r;
    double root0 = r * BIN_SQRT(x0 * x0 + den0);
    double den1 = z1 * z1 - r * r;
    double root1 = r * BIN_SQRT(x1 * x1 + den1);
    double lo = bin_min((x0 * z0 - root0) / den0, (x1 * z1 - root1) / den1);
    double hi = bin_max((x0 * z0 + root0) / den0, (x1 * z1 + root1) / den1);
    double pad = 1e-12 * ((1.0 + BIN_FABS(lo)) + BIN_FABS(hi));
    bin_slopes s = {lo - pad, hi + pad, 0};
    return s;
}

/* binning._slope_range_angles */
static bin_slopes bin_slope_angles(double x0, double z0, double x1, double z1, double r)
{
    double ex = x1 - x0, ez = z1 - z0;
    double e2 = ex * ex + ez * ez;
    double s = bin_clip(-(x0 * ex + z0 * ez) / (e2 > 0.0 ? e2 : 1.0), 0.0, 1.0);
    int full = hypot(x0 + s * ex, z0 + s * ez) <= r * (1.0 + 1e-9);
    double d0 = hypot(x0, z0), d1 = hypot(x1, z1);
    double a0 = asin(bin_min(r / (d0 > 0.0 ? d0 : 1.0), 1.0));
    double a1 = asin(bin_min(r / (d1 > 0.0 ? d1 : 1.0), 1.0));
    double phi0 = atan2(x0, z0);
    double delta = atan2(z0 * x1 - x0 * z1, x0 * x1 + z0 * z1);
    double lo = phi0 + bin_min(-a0, delta - a1);
    double hi = phi0 + bin_max(a0, delta + a1);
    double turns = BIN_RINT(0.5 * (lo + hi) / BIN_TWO_PI) * BIN_TWO_PI;
    lo -= turns;
    hi -= turns;
    full = full || hi - lo >= BIN_PI;
    bin_slopes out;
    out.behind = !full && (hi <= -BIN_HALF_PI || lo >= BIN_HALF_PI);
    out.lo = (full || lo <= -BIN_HALF_PI) ? -INFINITY : tan(bin_max(lo, -BIN_HALF_PI));
    out.hi = (full || hi >= BIN_HALF_PI) ? INFINITY : tan(bin_min(hi, BIN_HALF_PI));
    return out;
}

/* binning._slope_range */
static bin_slopes bin_slope_range(double x0, double z0, double x1, double z1, double r)
{
    if (z0 > 2.0 * r && z1 > 2.0 * r)
        return bin_tangent_slopes(x0, z0, x1, z1, r);
    return bin_slope_angles(x0, z0, x1, z1, r);
}

/* binning._pixel_span: [first, last] of the n pixel centres in [lo, hi] */
static int2 bin_pixel_span(double lo, double hi, int n)
{
    int first = (int)BIN_CEIL(bin_clip(lo - BIN_PIXEL_PAD, -1.0, (double)n));
    int last = (int)BIN_FLOOR(bin_clip(hi + BIN_PIXEL_PAD, -1.0, (double)n));
    return (int2)(bin_imax(first, 0), bin_imin(last, n - 1));
}

/* count of a[0..n) < v ("left") or <= v (!left): numpy's searchsorted, a ascending */
static int bin_search(__global const double *a, int n, double v, int left)
{
    int lo = 0, hi = n;
    while (lo < hi) {
        int mid = (lo + hi) >> 1;
        if (left ? a[mid] < v : a[mid] <= v)
            lo = mid + 1;
        else
            hi = mid;
    }
    return lo;
}

typedef struct {
    int c0, c1, r0, r1;
    int live, refine;
    double mx, my, mz, ratio, dmin;
} bin_footprint;

/* binning._footprints for one segment; p0, p1 camera space */
static bin_footprint bin_segment(double3 p0, double3 p1, double radius, double kx, double k,
                                 double half_fw, double half_fh, double ox, double oy,
                                 int w, int h, int tile, double far)
{
    double n0 = BIN_SQRT(p0.x * p0.x + p0.y * p0.y + p0.z * p0.z);
    double n1 = BIN_SQRT(p1.x * p1.x + p1.y * p1.y + p1.z * p1.z);
    double rp = radius * (1.0 + BIN_REL_PAD) + BIN_POS_PAD * bin_max(n0, n1);
    double3 e = p1 - p0;
    double e2 = e.x * e.x + e.y * e.y + e.z * e.z;
    double s = bin_clip(-(p0.x * e.x + p0.y * e.y + p0.z * e.z) / (e2 > 0.0 ? e2 : 1.0),
                        0.0, 1.0);
    double qx = p0.x + s * e.x, qy = p0.y + s * e.y, qz = p0.z + s * e.z;
    double dist = BIN_SQRT(qx * qx + qy * qy + qz * qz);
    double dmin = bin_max(dist - rp, 0.0);
    int everywhere = dist <= rp * (1.0 + 1e-3);
    bin_slopes xs = bin_slope_range(p0.x, p0.z, p1.x, p1.z, rp);
    bin_slopes ys = bin_slope_range(p0.y, p0.z, p1.y, p1.z, rp);
    int behind = (xs.behind || ys.behind) && !everywhere;
    double px_lo = (xs.lo / kx + 1.0) * half_fw - 0.5 - ox;
    double px_hi = (xs.hi / kx + 1.0) * half_fw - 0.5 - ox;
    double py_lo = (1.0 - ys.hi / k) * half_fh - 0.5 - oy;
    double py_hi = (1.0 - ys.lo / k) * half_fh - 0.5 - oy;
    int2 cols = bin_pixel_span(px_lo, px_hi, w);
    int2 rows = bin_pixel_span(py_lo, py_hi, h);
    if (everywhere) {
        cols = (int2)(0, w - 1);
        rows = (int2)(0, h - 1);
    }
    int outside = !behind && (cols.x > cols.y || rows.x > rows.y);
    int too_far = !behind && !outside && dmin > far * (1.0 + 1e-5);
    bin_footprint f;
    f.live = !(behind || outside || too_far);
    double mx = p0.y * p1.z - p0.z * p1.y;
    double my = p0.z * p1.x - p0.x * p1.z;
    double mz = p0.x * p1.y - p0.y * p1.x;
    double m_len = BIN_SQRT(mx * mx + my * my + mz * mz);
    double scale = n0 * n1;
    f.ratio = dmin > 0.0 ? rp / dmin : INFINITY;
    f.dmin = dmin;
    f.c0 = cols.x / tile;
    f.c1 = cols.y / tile;
    f.r0 = rows.x / tile;
    f.r1 = rows.y / tile;
    int wedge = f.live && !everywhere && m_len > 1e-9 * scale && f.ratio < 1.0;
    f.refine = wedge && f.c1 > f.c0 && f.r1 > f.r0;
    double inv = m_len > 0.0 ? m_len : 1.0;
    f.mx = mx / inv;
    f.my = my / inv;
    f.mz = mz / inv;
    return f;
}

/* binning._row_spans / _wedge_x for one tile row rr: the span of tile columns kept */
static int2 bin_row_span(const bin_footprint *f, int rr, __global const double *tx_a,
                         __global const double *tx_b, __global const double *ty_a,
                         __global const double *ty_b, int tiles_x)
{
    int cs = f->c0, ce = f->c1;
    if (!f->refine)
        return (int2)(cs, ce);
    double xa = tx_a[f->c0], xb = tx_b[f->c1];
    double x2 = 1.0 + bin_max(xa * xa, xb * xb);
    double ya = ty_a[rr], yb = ty_b[rr];
    double y2 = bin_max(ya * ya, yb * yb);
    double c = f->ratio * (1.0 + 1e-9) * BIN_SQRT(x2 + y2);
    double mya = f->my * ya, myb = f->my * yb;
    double lo_v = -c - f->mz - bin_max(mya, myb);
    double hi_v = c - f->mz - bin_min(mya, myb);
    double x_lo, x_hi;
    if (BIN_FABS(f->mx) <= 1e-300) {
        int open = lo_v <= 0.0 && hi_v >= 0.0;
        x_lo = open ? -INFINITY : INFINITY;
        x_hi = open ? INFINITY : -INFINITY;
    } else {
        double inv = 1.0 / f->mx;
        x_lo = (f->mx > 0.0 ? lo_v : hi_v) * inv;
        x_hi = (f->mx > 0.0 ? hi_v : lo_v) * inv;
        x_lo -= 1e-7 * (1.0 + BIN_FABS(x_lo));
        x_hi += 1e-7 * (1.0 + BIN_FABS(x_hi));
    }
    cs = bin_imax(cs, bin_search(tx_b, tiles_x, x_lo, 1));
    ce = bin_imin(ce, bin_search(tx_a, tiles_x, x_hi, 0) - 1);
    return (int2)(cs, ce);
}

#define BIN_ARGS                                                                            \
    __global const float *start, __global const float *direction,                            \
    __global const float *length, __global const float *radius, int n, int per,            \
    double sx, double sy, double sz, double rx, double ry, double rz, double ux, double uy,  \
    double uz, double fx, double fy, double fz, double kx, double k, double half_fw,        \
    double half_fh, double ox, double oy, int w, int h, int tile, int tiles_x, int tiles_y, \
    double far, __global const double *tx_a, __global const double *tx_b,                 \
    __global const double *ty_a, __global const double *ty_b, int has_far,                 \
    __global const double *tile_far

/* every (tile, segment) pair of work-item g's segments, in segment order: EMIT(tile, i) */
#define BIN_PAIRS(EMIT)                                                                     \
    int g = get_global_id(0);                                                               \
    int lo = g * per, hi = bin_imin(n, lo + per);                                                \
    for (int i = lo; i < hi; i++) {                                                         \
        double bx = (double)start[3 * i] + sx, by = (double)start[3 * i + 1] + sy,          \
               bz = (double)start[3 * i + 2] + sz;                                          \
        double len = (double)length[i];                                                     \
        double ex = bx + (double)direction[3 * i] * len,                                    \
               ey = by + (double)direction[3 * i + 1] * len,                                \
               ez = bz + (double)direction[3 * i + 2] * len;                                \
        double3 p0 = (double3)(bx * rx + by * ry + bz * rz, bx * ux + by * uy + bz * uz,    \
                               bx * fx + by * fy + bz * fz);                                \
        double3 p1 = (double3)(ex * rx + ey * ry + ez * rz, ex * ux + ey * uy + ez * uz,    \
                               ex * fx + ey * fy + ez * fz);                                \
        bin_footprint f = bin_segment(p0, p1, (double)radius[i], kx, k, half_fw, half_fh,   \
                                      ox, oy, w, h, tile, far);                             \
        if (!f.live)                                                                        \
            continue;                                                                       \
        for (int rr = f.r0; rr <= f.r1; rr++) {                                             \
            int2 span = bin_row_span(&f, rr, tx_a, tx_b, ty_a, ty_b, tiles_x);              \
            for (int col = span.x; col <= span.y; col++) {                                  \
                int t = rr * tiles_x + col;                                                 \
                if (has_far && f.dmin > tile_far[t])                                        \
                    continue;                                                               \
                EMIT(t, i);                                                                 \
            }                                                                               \
        }                                                                                   \
    }

__kernel void bsl_bin_count(BIN_ARGS, __global int *counts)
{
    int ntiles = tiles_x * tiles_y;
    __global int *mine = counts + (long)get_global_id(0) * ntiles;
    for (int t = 0; t < ntiles; t++)
        mine[t] = 0;
#define BIN_COUNT(t, i) mine[t]++
    BIN_PAIRS(BIN_COUNT)
}

__kernel void bsl_bin_fill(BIN_ARGS, __global int *cursor, __global int *items)
{
    __global int *mine = cursor + (long)get_global_id(0) * (tiles_x * tiles_y);
#define BIN_FILL(t, i) items[mine[t]++] = (i)
    BIN_PAIRS(BIN_FILL)
}
