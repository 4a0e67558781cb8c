/* beamsl runtime: spline(basis, t, knots) (twin of beamsl/lang/spline.py, which documents the
 * bases).  n >= 4 knots, n - 3 segments, t clamped to [0, 1] (NaN reads as 0); fewer
 * than 4 knots or an unknown basis code give NaN (the compiler rejects both earlier).
 *
 * BSL_SPLINE_DEFS(NAME, ASPACE) defines NAME_s and NAME_v for knots in one address space:
 *   bsl_spline_s / _v     private knots (the code generator's `const float k[] = {...}`)
 *   bsl_spline_c_s / _v   __constant knots
 *   bsl_spline_g_s / _v   __global knots
 * The lane form reads different knots per lane, so it evaluates lane by lane.
 * The segment is the floor of the exact product t * (n - 3) (fma corrects the rounded
 * product), so the discontinuous constant basis switches at the same t as in float64.
 */

#define BSL_SPLINE_CATMULL_ROM 0
#define BSL_SPLINE_BSPLINE 1
#define BSL_SPLINE_LINEAR 2
#define BSL_SPLINE_CONSTANT 3
#define BSL_SPLINE_MONOTONE_CUBIC 4

/* Fritsch-Carlson tangent in its local harmonic-mean form. */
float bsl_spline_harmonic(float d0, float d1)
{
    return d0 * d1 > 0.0f ? 2.0f * d0 * d1 / (d0 + d1) : 0.0f;
}

float bsl_spline_segment(int basis, float u, float p0, float p1, float p2, float p3)
{
    float c1, c2, c3;
    switch (basis) {
    case BSL_SPLINE_CONSTANT:
        return p1;
    case BSL_SPLINE_LINEAR:
        return p1 + u * (p2 - p1);
    case BSL_SPLINE_CATMULL_ROM:
        c3 = 0.5f * (-p0 + 3.0f * p1 - 3.0f * p2 + p3);
        c2 = 0.5f * (2.0f * p0 - 5.0f * p1 + 4.0f * p2 - p3);
        c1 = 0.5f * (p2 - p0);
        return ((c3 * u + c2) * u + c1) * u + p1;
    case BSL_SPLINE_BSPLINE:
        c3 = (-p0 + 3.0f * p1 - 3.0f * p2 + p3) / 6.0f;
        c2 = (3.0f * p0 - 6.0f * p1 + 3.0f * p2) / 6.0f;
        c1 = (p2 - p0) * 0.5f;
        return ((c3 * u + c2) * u + c1) * u + (p0 + 4.0f * p1 + p2) / 6.0f;
    case BSL_SPLINE_MONOTONE_CUBIC: {
        float d0 = p1 - p0, d1 = p2 - p1, d2 = p3 - p2;
        float m1 = bsl_spline_harmonic(d0, d1), m2 = bsl_spline_harmonic(d1, d2);
        c2 = 3.0f * d1 - 2.0f * m1 - m2;
        c3 = m1 + m2 - 2.0f * d1;
        return p1 + u * (m1 + u * (c2 + u * c3));
    }
    default:
        return NAN;
    }
}

#define BSL_SPLINE_DEFS(NAME, ASPACE)                                                   \
float NAME##_s(int basis, float t, ASPACE const float* knots, int n)                    \
{                                                                                       \
    int nseg = n - 3;                                                                   \
    if (nseg < 1)                                                                       \
        return NAN;                                                                     \
    float tc = fmin(fmax(t, 0.0f), 1.0f), nf = (float)nseg;                             \
    float fl = floor(tc * nf);                                                          \
    if (fma(tc, nf, -fl) < 0.0f)                                                        \
        fl -= 1.0f;                                                                     \
    int seg = min((int)fl, nseg - 1);                                                   \
    float u = fma(tc, nf, -(float)seg);                                                 \
    ASPACE const float* p = knots + seg;                                                \
    return bsl_spline_segment(basis, u, p[0], p[1], p[2], p[3]);                        \
}                                                                                       \
                                                                                        \
vfloat NAME##_v(int basis, vfloat t, ASPACE const float* knots, int n)                  \
{                                                                                       \
    float ta[BSL_LANES], ra[BSL_LANES];                                                 \
    BSL_VSTORE(t, ta);                                                                  \
    for (int l = 0; l < BSL_LANES; ++l)                                                 \
        ra[l] = NAME##_s(basis, ta[l], knots, n);                                       \
    return BSL_VLOAD(ra);                                                               \
}

BSL_SPLINE_DEFS(bsl_spline, )
BSL_SPLINE_DEFS(bsl_spline_c, __constant)
BSL_SPLINE_DEFS(bsl_spline_g, __global)
