/* beamsl runtime: the beam x ray sample of docs/geometry.md in float32 (beamsl/renderer/geometry.py
 * is the float64 reference).  Rays vary per lane; the beam segment is scalar.
 *
 * bsl_beam_prepare() holds everything that depends on the segment alone, so a kernel that
 * loops over beams can compute it once per beam; bsl_beam_sample_k() does both steps.
 * kernel_model (0 box, 1 Epanechnikov) picks the tube whose density along a clipped chord
 * gives inv_sin_theta (its integral), z, v, P (its centroid) and chord (sqrt(3) times its
 * standard deviation); call sites pass a compile-time constant.
 * bsl_beam_sample() and bsl_beam_sample_prepared() are the Epanechnikov forms.
 * Branch-free in the lanes.  Lanes where hit is false hold finite values of no meaning.
 * v excludes a curved segment's v0 (the caller adds it).
 */
#ifndef BSL_BEAM_GEOMETRY_CL
#define BSL_BEAM_GEOMETRY_CL

#define BSL_SIN_EPS2 1e-24f /* sin_t > 1e-12 */
#define BSL_SIN2_FLOOR 1e-37f
#define BSL_COS_EPS 1e-12f
#define BSL_T_BIG 1e30f     /* stands for an unbounded interval end; stays finite */

typedef struct {
    vfloat u, v, z, theta, cos_theta, sin_theta, inv_sin_theta, chord, px, py, pz;
    vint hit;
} BslSample;

typedef struct {
    float wx, wy, wz;    /* segment start relative to the camera */
    float dx, dy, dz;    /* unit direction */
    float len, radius;
    float mx, my, mz;    /* cross(w, d): the line's moment about the eye */
    float mlen;          /* |m|: the distance of the line from the eye */
    float dw;            /* dot(d, w) */
    float inv_r;         /* 1 / radius */
    float perp0, perp1;  /* beam extent for rays perpendicular to the beam */
} BslBeam;

#define BSL_ATANC_SERIES 1e-3f /* below it atan(y)/y is 1 - y^2/3 to float32 rounding */
#define BSL_TINY 1e-30f

BSL_FORCE_INLINE BslBeam bsl_beam_prepare(float wx, float wy, float wz, float dx, float dy, float dz,
                         float len, float radius)
{
    BslBeam b;
    b.wx = wx; b.wy = wy; b.wz = wz;
    b.dx = dx; b.dy = dy; b.dz = dz;
    b.len = len; b.radius = radius;
    b.mx = wy * dz - wz * dy;
    b.my = wz * dx - wx * dz;
    b.mz = wx * dy - wy * dx;
    b.mlen = BSL_SSQRT(b.mx * b.mx + b.my * b.my + b.mz * b.mz);
    b.dw = dx * wx + dy * wy + dz * wz;
    b.inv_r = 1.0f / radius;
    /* a zero-length segment has no extent, even for a ray lying in its end plane */
    int inside = (-b.dw >= 0.0f) && (-b.dw <= len) && (len > 0.0f);
    b.perp0 = inside ? -BSL_T_BIG : BSL_T_BIG;
    b.perp1 = inside ? BSL_T_BIG : -BSL_T_BIG;
    return b;
}

/* Taylor coefficients, in powers of h^2, of beamsl/renderer/geometry.py's CHORD_FUNCTIONS over
 * their power of h: enough terms for float32 rounding on h in [0, pi/2]. */
__constant float BSL_CHORD_A[6] = {
    0.333333343f, -0.0333333351f, 0.00119047624f, -2.20458551e-05f, 2.50521083e-07f,
    -1.92708516e-09f};
__constant float BSL_CHORD_B[8] = {
    0.666666687f, -0.13333334f, 0.0126984129f, -0.000705467362f, 2.56533585e-05f,
    -6.57778457e-07f, 1.25291129e-08f, -1.84251669e-10f};
__constant float BSL_CHORD_D[8] = {
    0.266666681f, -0.0507936515f, 0.00423280429f, -0.000205226868f, 6.57778446e-06f,
    -1.50349351e-07f, 2.57952326e-09f, -3.44798426e-11f};
__constant float BSL_CHORD_F[9] = {
    0.400000006f, -0.104761906f, 0.0134920636f, -0.00110870611f, 6.40023572e-05f,
    -2.74317836e-06f, 9.07678768e-08f, -2.38863151e-09f, 5.11849695e-11f};
__constant float BSL_CHORD_Q[10] = {
    0.0761904791f, -0.0253968257f, 0.00415584398f, -0.000442027114f, 3.40541301e-05f,
    -2.00981708e-06f, 9.41170413e-08f, -3.58639629e-09f, 1.13412599e-10f, -3.02440083e-12f};

BSL_FORCE_INLINE vfloat bsl_chord_series(vfloat h2, __constant const float *c, int n)
{
    vfloat r = VF(c[n - 1]);
    for (int i = n - 2; i >= 0; --i)
        r = r * h2 + c[i];
    return r;
}

/* atan(z) for z in [0, 1] and sin/cos of h in [0, pi/2 + eps], inline (Cephes atanf,
 * sinf, cosf: within 2 ulp): the library calls would spill every live vector. */
BSL_FORCE_INLINE vfloat bsl_atan01(vfloat z)
{
    vint big = z > 0.414213562f;                                /* tan(pi/8) */
    vfloat x = select(z, (z - 1.0f) / (z + 1.0f), big);
    vfloat x2 = x * x;
    vfloat p = ((8.05374449538e-2f * x2 - 1.38776856032e-1f) * x2 + 1.99777106478e-1f) * x2
               - 3.33329491539e-1f;
    return select(VF(0.0f), VF(0.785398163f), big) + (p * x2 * x + x);
}

BSL_FORCE_INLINE vfloat bsl_sincos_half_pi(vfloat h, vfloat *c)
{
    vint hi = h > 0.785398163f;                                 /* pi/4: swap sin, cos */
    /* pi/2 - h in two parts (the first difference is exact) keeps cos(h) near pi/2 */
    vfloat x = select(h, (1.57079637f - h) - 4.37113883e-8f, hi);
    vfloat x2 = x * x;
    vfloat sn = ((-1.9515295891e-4f * x2 + 8.3321608736e-3f) * x2 - 1.6666654611e-1f) * x2 * x
                + x;
    vfloat cs = ((2.443315711809948e-5f * x2 - 1.388731625493765e-3f) * x2
                 + 4.166664568298827e-2f) * x2 * x2 - 0.5f * x2 + 1.0f;
    *c = select(cs, sn, hi);
    return select(sn, cs, hi);
}

/* The tube density across the chord over [x0, x1] (inside [-1, 1], the full tube chord):
 * 1 / sqrt(1 - x^2) for the box kernel, 2 sqrt(1 - x^2) for Epanechnikov.  Returns its
 * mean; *offset is its centroid's distance from the interval's middle and *width sqrt(3)
 * times its standard deviation, both over dx (0 and 1/2 for a constant density).
 * dx = x1 - x0 comes from the interval's length, never from subtracting x0 and x1 (their
 * absolute errors can dwarf dx for near-parallel pairs); see tube_chord_moments in
 * beamsl/renderer/geometry.py for the derivation.  One arctangent, of a ratio in [0, 1]. */
BSL_FORCE_INLINE vfloat bsl_tube_chord_moments(vfloat x0, vfloat x1, vfloat dx, int kernel_model,
                              vfloat *offset, vfloat *width)
{
    vfloat c0 = BSL_VSQRT(fmax((1.0f - x0) * (1.0f + x0), VF(0.0f)));
    vfloat c1 = BSL_VSQRT(fmax((1.0f - x1) * (1.0f + x1), VF(0.0f)));
    vfloat csum = c0 + c1;
    vfloat floor_ = BSL_VSQRT(dx * (2.0f - fmin(dx, VF(2.0f))));
    vfloat den = fmax(fmax(csum, floor_), VF(BSL_TINY));
    vfloat sx = x0 + x1;
    vfloat ratio = 0.5f * csum + sx * sx / (2.0f * den);       /* sin(dphi) / dx */
    vfloat opc = fmax(1.0f + c0 * c1 + x0 * x1, VF(0.0f));     /* 1 + cos(dphi) */
    vfloat sd = ratio * dx;                                     /* sin(dphi) */
    vint acute = opc > sd;                                      /* dphi < pi / 2 */
    vfloat z = fmin(sd, opc) / fmax(fmax(sd, opc), VF(BSL_TINY));
    vfloat at = bsl_atan01(z);
    vfloat atanc = select(at / select(VF(1.0f), z, z > 0.0f), 1.0f - z * z * (1.0f / 3.0f),
                          z < BSL_ATANC_SERIES);
    vfloat slope = select((M_PI_F - 2.0f * at) / fmax(dx, VF(BSL_TINY)),
                          2.0f * ratio / select(VF(1.0f), opc, acute) * atanc, acute);

    /* h = dphi / 2; tau = h tan(phi_m) at the middle angle, |tau| <= h cot(h) */
    vfloat h = 0.5f * slope * dx;
    vfloat ch;
    vfloat sh = bsl_sincos_half_pi(h, &ch);
    ch = fmax(ch, VF(0.0f));
    vfloat sinc = select(sh / h, VF(1.0f), h == 0.0f);
    vfloat h2 = h * h;
    vfloat tan_m = sx / den;
    vfloat lim = ch / sinc;
    vfloat tau = fmin(fmax(tan_m * h, -lim), lim);
    vfloat d = bsl_chord_series(h2, BSL_CHORD_D, 8);
    vfloat mean, off, spread;
    if (kernel_model == 0) {
        off = tau * bsl_chord_series(h2, BSL_CHORD_A, 6) / (2.0f * sinc);
        spread = (h2 + 3.0f * tau * tau) * d / (2.0f * sinc * sinc);
        mean = slope;
    } else {
        vfloat b = bsl_chord_series(h2, BSL_CHORD_B, 8);
        vfloat big = h2 + tau * tau;
        vfloat m0 = big * b + 2.0f * sinc * ch;
        off = tau * (big * bsl_chord_series(h2, BSL_CHORD_F, 9) - 2.0f * sinc * sinc * sinc)
              / (6.0f * sinc * m0);
        spread = big * (1.5f * big * bsl_chord_series(h2, BSL_CHORD_Q, 10) - d)
                 / (sinc * sinc * m0);
        vfloat cos2 = fmax(1.0f / (1.0f + tan_m * tan_m), sh * sh);
        mean = slope * (h2 * b + 2.0f * cos2 * sinc * ch);
    }
    *offset = off;
    *width = 0.5f * BSL_VSQRT(fmax(1.0f + spread - 12.0f * off * off, VF(0.0f)));
    return mean;
}

/* A segment from its record's fields, computed once per beam on the host (float64, then
 * float32): m = cross(w, d), |m|, d.w, 1/r. */
BSL_FORCE_INLINE BslBeam bsl_beam_record(float dx, float dy, float dz, float len, float radius,
                                         float inv_r, float mx, float my, float mz, float mlen,
                                         float dw)
{
    BslBeam b;
    b.wx = 0.0f; b.wy = 0.0f; b.wz = 0.0f;
    b.dx = dx; b.dy = dy; b.dz = dz;
    b.len = len; b.radius = radius;
    b.mx = mx; b.my = my; b.mz = mz;
    b.mlen = mlen;
    b.dw = dw;
    b.inv_r = inv_r;
    int inside = (-dw >= 0.0f) && (-dw <= len) && (len > 0.0f);
    b.perp0 = inside ? -BSL_T_BIG : BSL_T_BIG;
    b.perp1 = inside ? BSL_T_BIG : -BSL_T_BIG;
    return b;
}

/* The ray's pass by the infinite tube, shared by the exact and the fast sample so that an
 * unclipped pair gets the same bits from both: closest approach t*, distance u, the
 * interval [k0, k1] inside the tube.  No divide: 1/sin and a/r from BSL_VRSQRT_NR. */
typedef struct {
    vfloat cos_ad, ex, ey, ez, sin_t, inv_s, tstar, u, an, k0, k1;
    vint has_k, in_tube;
} BslTube;

BSL_FORCE_INLINE BslTube bsl_beam_tube(vfloat ax, vfloat ay, vfloat az, BslBeam b)
{
    BslTube t;
    vfloat cos_ad = ax * b.dx + ay * b.dy + az * b.dz;
    /* cross(a, d) == cross(a - sgn d, d); a - sgn d is small and exact for (anti)parallel
     * pairs, so sin_t keeps its relative precision there. */
    vfloat sgn = select(VF(1.0f), VF(-1.0f), cos_ad < 0.0f);
    vfloat ex = ax - sgn * b.dx, ey = ay - sgn * b.dy, ez = az - sgn * b.dz;
    vfloat cx = ey * b.dz - ez * b.dy;
    vfloat cy = ez * b.dx - ex * b.dz;
    vfloat cz = ex * b.dy - ey * b.dx;
    vfloat sin2 = cx * cx + cy * cy + cz * cz;
    vint has_k = sin2 > BSL_SIN_EPS2;
    /* the floor keeps sin_t = sin2 * inv_s finite and exact down to sin_t ~ 3e-19 */
    vfloat inv_s = BSL_VRSQRT_NR(fmax(sin2, VF(BSL_SIN2_FLOOR)));
    vfloat sin_t = sin2 * inv_s;
    vfloat tstar = select(VF(0.0f), (b.mx * cx + b.my * cy + b.mz * cz) * (inv_s * inv_s),
                          has_k);
    /* closest approach |a.m| / sin = |e.m| / sin (no cancellation when a ~ d); parallel
     * lines: their distance |m| */
    vfloat u = select(VF(b.mlen), fabs(ex * b.mx + ey * b.my + ez * b.mz) * inv_s, has_k);
    vfloat q = u * b.inv_r;
    vfloat an2 = (1.0f - q) * (1.0f + q);
    t.in_tube = an2 > 0.0f;
    /* a / r, a = sqrt(r^2 - u^2) */
    vfloat an = fmax(an2, VF(0.0f)) * BSL_VRSQRT_NR(fmax(an2, VF(BSL_SIN2_FLOOR)));
    vfloat h = (b.radius * an) * inv_s;
    t.k0 = select(VF(-BSL_T_BIG), tstar - h, has_k);
    t.k1 = select(VF(BSL_T_BIG), tstar + h, has_k);
    t.cos_ad = cos_ad; t.ex = ex; t.ey = ey; t.ez = ez;
    t.sin_t = sin_t; t.inv_s = inv_s; t.tstar = tstar; t.u = u; t.an = an;
    t.has_k = has_k;
    return t;
}

/* The sample where no lane's chord is clipped by the end planes or the eye: Equation 3 as
 * it stands, the exact sample's values for every lane it reports a hit in.  ``proven``:
 * binning proved that (binning._unclipped), and *deep says some lane's chord ends beyond
 * its ray's tmax, which only the exact sample clips.  Otherwise *deep says some lane in
 * the tube has no chord here (a ray parallel to the axis), or a chord not shown here to
 * lie inside the slab between the end planes, in front of the eye and before tmax, by
 * margins (1e-5 of the axial coordinates' size) far past the float32 rounding of the
 * exact sample's end planes; where it is 0 the exact sample would take t* and 1/sin
 * too.  Either way the caller takes the exact sample where *deep is set. */
BSL_FORCE_INLINE BslSample bsl_beam_sample_fast(vfloat ax, vfloat ay, vfloat az, vfloat tmax,
                                                BslBeam b, int proven, int *deep)
{
    BslSample s;
    const BslTube t = bsl_beam_tube(ax, ay, az, b);
    vint valid = (t.k1 > t.k0) & (t.k1 < BSL_T_BIG) & t.in_tube;
    if (proven) {
        *deep = BSL_ANY(valid & (t.k1 > tmax));
    } else {
        /* the chord's ends along the axis: s = t cos - d.start, inside (0, L) */
        vfloat s0 = t.k0 * t.cos_ad - b.dw, s1 = t.k1 * t.cos_ad - b.dw;
        vfloat m = 1e-5f * (fabs(t.k1 * t.cos_ad) + fabs(b.dw) + b.len) + 1e-30f;
        vint safe = (fabs(t.cos_ad) > 1e-6f) & (fmin(s0, s1) > m) & (fmax(s0, s1) < b.len - m)
                    & (t.k0 > 0.0f) & (t.k1 < tmax);
        /* in the tube but not shown unclipped (parallel rays among them): exact */
        *deep = BSL_ANY(t.in_tube & BSL_NOT(valid & safe));
    }
    vfloat tc = t.tstar;
    s.inv_sin_theta = t.inv_s;
    s.chord = VF(0.0f);
    s.px = tc * ax;
    s.py = tc * ay;
    s.pz = tc * az;
    s.u = t.u;
    s.v = clamp(tc * t.cos_ad - b.dw, 0.0f, b.len);
    s.z = tc;
    s.cos_theta = -t.cos_ad;
    s.sin_theta = t.sin_t;
    s.theta = atan2(t.sin_t, -t.cos_ad);
    s.hit = valid;
    return s;
}

BSL_FORCE_INLINE BslSample bsl_beam_sample_prepared_k(vfloat ax, vfloat ay, vfloat az, vfloat tmax, BslBeam b,
                                     int kernel_model)
{
    BslSample s;
    const BslTube tube = bsl_beam_tube(ax, ay, az, b);
    const vfloat cos_ad = tube.cos_ad, sin_t = tube.sin_t, inv_s = tube.inv_s;
    const vfloat tstar = tube.tstar, u = tube.u, an = tube.an, k0 = tube.k0, k1 = tube.k1;
    const vint has_k = tube.has_k, in_tube = tube.in_tube;

    vint has_a = fabs(cos_ad) > BSL_COS_EPS;
    vfloat inv_c = 1.0f / select(VF(1.0f), cos_ad, has_a);
    vfloat ta = b.dw * inv_c;
    vfloat tb = (b.len + b.dw) * inv_c;
    vfloat a0 = select(VF(b.perp0), fmin(ta, tb), has_a);
    vfloat a1 = select(VF(b.perp1), fmax(ta, tb), has_a);

    vfloat t0 = fmax(fmax(k0, a0), VF(0.0f));
    vfloat t1 = fmin(fmin(k1, a1), tmax);
    vint valid = (t1 > t0) & (t1 < BSL_T_BIG) & in_tube;
    vint unclipped = (t0 == k0) & (t1 == k1);
    /* both ends on the end planes: the interval is L / |cos| (t1 - t0 would cancel digits
     * for a beam much shorter than its distance from the eye) */
    vint ext = (t0 == a0) & (t1 == a1) & has_a;
    t0 = select(VF(0.0f), t0, valid);
    t1 = select(VF(0.0f), t1, valid);
    vfloat tc = select(0.5f * (t0 + t1), tstar, unclipped);
    vfloat span = select(t1 - t0, b.len * fabs(inv_c), ext);

    s.inv_sin_theta = inv_s;
    s.chord = VF(0.0f);
    if (BSL_ANY(valid & BSL_NOT(unclipped))) {
        /* the clipped chord: the tube density's integral over [t0, t1] over k(u), in
         * units of r so that nothing overflows for tiny radii */
        vfloat an_v = select(VF(1.0f), an, valid);
        vfloat sr = span * b.inv_r;
        vfloat xs = select(VF(0.0f), sin_t / an_v, has_k);
        vfloat x0 = select(clamp((t0 - tstar) * b.inv_r * xs, -1.0f, 1.0f), VF(-1.0f),
                           t0 == k0);
        vfloat x1 = select(clamp((t1 - tstar) * b.inv_r * xs, -1.0f, 1.0f), VF(1.0f),
                           t1 == k1);
        vfloat off, width;
        vfloat mean = bsl_tube_chord_moments(x0, x1, sr * xs, kernel_model, &off, &width);
        s.inv_sin_theta = select(sr / an_v * mean * M_1_PI_F, inv_s, unclipped);
        /* clipped: the density's centroid and sqrt(3 variance) along the chord */
        s.chord = select(width * span, VF(0.0f), unclipped);
        tc = select(tc + off * span, tstar, unclipped);
    }

    s.px = tc * ax;
    s.py = tc * ay;
    s.pz = tc * az;
    vfloat sa = tc * cos_ad - b.dw;
    s.u = u;
    s.v = clamp(sa, 0.0f, b.len);
    s.z = tc;
    s.cos_theta = -cos_ad;
    s.sin_theta = sin_t;
    s.theta = atan2(sin_t, -cos_ad);
    s.hit = valid;
    return s;
}

BSL_FORCE_INLINE BslSample bsl_beam_sample_prepared(vfloat ax, vfloat ay, vfloat az, vfloat tmax, BslBeam b)
{
    return bsl_beam_sample_prepared_k(ax, ay, az, tmax, b, 1);
}

BSL_FORCE_INLINE BslSample bsl_beam_sample_k(vfloat ax, vfloat ay, vfloat az, vfloat tmax,
                            float wx, float wy, float wz, float dx, float dy, float dz,
                            float len, float radius, int kernel_model)
{
    return bsl_beam_sample_prepared_k(ax, ay, az, tmax,
                                      bsl_beam_prepare(wx, wy, wz, dx, dy, dz, len, radius),
                                      kernel_model);
}

BSL_FORCE_INLINE BslSample bsl_beam_sample(vfloat ax, vfloat ay, vfloat az, vfloat tmax,
                          float wx, float wy, float wz, float dx, float dy, float dz,
                          float len, float radius)
{
    return bsl_beam_sample_k(ax, ay, az, tmax, wx, wy, wz, dx, dy, dz, len, radius, 1);
}

#endif
