/* beamsl runtime: the beam x ray sample of docs/geometry.md in float32 (beamsl/geometry.py
 * is the float64 reference).  Rays vary per lane; the beam segment is scalar.
 *
 * bsl_beam_prepare() holds everything that depends on the segment alone, so a kernel that
 * loops over beams can compute it once per beam; bsl_beam_sample() does both steps.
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
    vfloat u, v, z, theta, cos_theta, sin_theta, inv_sin_theta, px, py, pz;
    vint hit;
} BslSample;

typedef struct {
    float wx, wy, wz;    /* segment start relative to the camera */
    float dx, dy, dz;    /* unit direction */
    float len, radius;
    float mx, my, mz;    /* cross(w, d) */
    float dw;            /* dot(d, w) */
    float inv2r;         /* 1 / (2 radius) */
    float perp0, perp1;  /* beam extent for rays perpendicular to the beam */
} BslBeam;

BslBeam bsl_beam_prepare(float wx, float wy, float wz, float dx, float dy, float dz,
                         float len, float radius)
{
    BslBeam b;
    b.wx = wx; b.wy = wy; b.wz = wz;
    b.dx = dx; b.dy = dy; b.dz = dz;
    b.len = len; b.radius = radius;
    b.mx = wy * dz - wz * dy;
    b.my = wz * dx - wx * dz;
    b.mz = wx * dy - wy * dx;
    b.dw = dx * wx + dy * wy + dz * wz;
    b.inv2r = 0.5f / radius;
    /* a zero-length segment has no extent, even for a ray lying in its end plane */
    int inside = (-b.dw >= 0.0f) && (-b.dw <= len) && (len > 0.0f);
    b.perp0 = inside ? -BSL_T_BIG : BSL_T_BIG;
    b.perp1 = inside ? BSL_T_BIG : -BSL_T_BIG;
    return b;
}

BslSample bsl_beam_sample_prepared(vfloat ax, vfloat ay, vfloat az, vfloat tmax, BslBeam b)
{
    BslSample s;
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
    vfloat inv_s = rsqrt(fmax(sin2, VF(BSL_SIN2_FLOOR)));
    vfloat sin_t = sin2 * inv_s;
    vfloat tstar = (b.mx * cx + b.my * cy + b.mz * cz) * (inv_s * inv_s);
    vfloat h = b.radius * inv_s;
    vfloat k0 = select(VF(-BSL_T_BIG), tstar - h, has_k);
    vfloat k1 = select(VF(BSL_T_BIG), tstar + h, has_k);

    vint has_a = fabs(cos_ad) > BSL_COS_EPS;
    vfloat inv_c = 1.0f / select(VF(1.0f), cos_ad, has_a);
    vfloat ta = b.dw * inv_c;
    vfloat tb = (b.len + b.dw) * inv_c;
    vfloat a0 = select(VF(b.perp0), fmin(ta, tb), has_a);
    vfloat a1 = select(VF(b.perp1), fmax(ta, tb), has_a);

    vfloat t0 = fmax(fmax(k0, a0), VF(0.0f));
    vfloat t1 = fmin(fmin(k1, a1), tmax);
    vint valid = (t1 > t0) & (t1 < BSL_T_BIG);
    vint kin = (t0 == k0) & (t1 == k1);
    /* both ends on the end planes: the chord is L / |cos| (t1 - t0 would cancel digits
     * for a beam much shorter than its distance from the eye) */
    vint ext = (t0 == a0) & (t1 == a1) & has_a;
    t0 = select(VF(0.0f), t0, valid);
    t1 = select(VF(0.0f), t1, valid);
    vfloat tc = select(0.5f * (t0 + t1), tstar, kin);

    s.px = tc * ax;
    s.py = tc * ay;
    s.pz = tc * az;
    vfloat sa = tc * cos_ad - b.dw;
    vfloat qx = s.px - b.wx - sa * b.dx;
    vfloat qy = s.py - b.wy - sa * b.dy;
    vfloat qz = s.pz - b.wz - sa * b.dz;
    s.u = sqrt(qx * qx + qy * qy + qz * qz);
    s.v = clamp(sa, 0.0f, b.len);
    s.z = tc;
    s.cos_theta = -cos_ad;
    s.sin_theta = sin_t;
    vfloat chord = select(t1 - t0, b.len * fabs(inv_c), ext);
    s.inv_sin_theta = select(chord * b.inv2r, inv_s, kin);
    s.theta = atan2(sin_t, -cos_ad);
    s.hit = valid & (s.u < b.radius);
    return s;
}

BslSample bsl_beam_sample(vfloat ax, vfloat ay, vfloat az, vfloat tmax,
                          float wx, float wy, float wz, float dx, float dy, float dz,
                          float len, float radius)
{
    return bsl_beam_sample_prepared(ax, ay, az, tmax,
                                    bsl_beam_prepare(wx, wy, wz, dx, dy, dz, len, radius));
}

#endif
