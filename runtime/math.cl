/* Math with beamsl's defined edge cases (beamsl/lang/semantics.py is the reference):
 * division by zero gives 0, sqrt/log/pow/acos never produce NaN from a legal float,
 * exp saturates.  Each function exists for scalars (_s) and lanes (_v).
 */
/* exp(x) without a library call (Cephes expf: Cody-Waite reduction, degree-6 polynomial,
 * within 2 ulp); 0 below ln(FLT_MIN), where expf goes subnormal; NaN stays NaN.  Used
 * where the prelude sets BSL_POLY_EXP (PoCL, which does not inline its exp). */
#define BSL_EXP_POLY_TEMPLATE(T, IT, SFX, BC, TO_INT, AS_FLOAT)                         \
inline T bsl_exp_poly##SFX(T x) {                                                       \
    const T xc = select(x, BC(-87.33654f), (IT)(x < BC(-87.33654f)));                   \
    const T n = (xc * BC(1.44269504088896341f) + BC(12582912.0f)) - BC(12582912.0f);    \
    T r = xc - n * BC(0.693359375f);                                                    \
    r = r + n * BC(2.12194440e-4f);                                                     \
    T p = BC(1.9875691500e-4f);                                                         \
    p = p * r + BC(1.3981999507e-3f);                                                   \
    p = p * r + BC(8.3334519073e-3f);                                                   \
    p = p * r + BC(4.1665795894e-2f);                                                   \
    p = p * r + BC(1.6666665459e-1f);                                                   \
    p = p * r + BC(5.0000001201e-1f);                                                   \
    p = p * r * r + r + BC(1.0f);                                                       \
    const T y = p * AS_FLOAT((TO_INT(n) + (IT)(127)) << 23);                            \
    return select(y, BC(0.0f), (IT)(x < BC(-87.33654f)));                               \
}
#ifdef BSL_POLY_EXP
#define BSL_EXP_SCALAR_(x) (x)
#define BSL_EXP_TO_INT_(x) ((int)(x))
BSL_EXP_POLY_TEMPLATE(float, int, _s, BSL_EXP_SCALAR_, BSL_EXP_TO_INT_, as_float)
#define BSL_EXP_IMPL_s bsl_exp_poly_s
#if BSL_LANES > 1
BSL_EXP_POLY_TEMPLATE(vfloat, vint, _v, VF, BSL_CONVERT_VINT, BSL_AS_VFLOAT)
#define BSL_EXP_IMPL_v bsl_exp_poly_v
#endif
#else
#define BSL_EXP_IMPL_s exp
#define BSL_EXP_IMPL_v exp
#endif
#define BSL_SQRT_s BSL_SSQRT
#define BSL_SQRT_v BSL_VSQRT

#define BSL_MATH_TEMPLATE(T, IT, SFX, BC)                                              \
inline T bsl_div##SFX(T a, T b) { return select(a / b, BC(0.0f), (IT)(b == BC(0.0f))); }  \
inline T bsl_fmod##SFX(T a, T b) { return select(fmod(a, b), BC(0.0f), (IT)(b == BC(0.0f))); } \
/* a - b floor(a / b), exactly: from fmod (exact), moved into b's sign */             \
inline T bsl_mod##SFX(T a, T b) {                                                      \
    T r = fmod(a, select(b, BC(1.0f), (IT)(b == BC(0.0f))));                           \
    r = select(r, r + b, (IT)((r != BC(0.0f)) & ((r < BC(0.0f)) != (b < BC(0.0f)))));  \
    return select(r, BC(0.0f), (IT)(b == BC(0.0f)));                                   \
}                                                                                      \
inline T bsl_sqrt##SFX(T x) { return BSL_SQRT##SFX(fmax(x, BC(0.0f))); }                        \
inline T bsl_inversesqrt##SFX(T x) {                                                   \
    return select(BC(0.0f), rsqrt(fmax(x, BC(BSL_FLT_MIN))), (IT)(x > BC(0.0f)));      \
}                                                                                      \
inline T bsl_log##SFX(T x) { return log(fmax(x, BC(BSL_FLT_MIN))); }                   \
inline T bsl_log2##SFX(T x) { return log2(fmax(x, BC(BSL_FLT_MIN))); }                 \
inline T bsl_log10##SFX(T x) { return log10(fmax(x, BC(BSL_FLT_MIN))); }               \
inline T bsl_exp##SFX(T x) { return BSL_EXP_IMPL##SFX(fmin(x, BC(88.0f))); }                         \
inline T bsl_exp2##SFX(T x) { return exp2(fmin(x, BC(126.95716f))); }  /* 88 / ln 2 */ \
inline T bsl_acos##SFX(T x) { return acos(clamp(x, BC(-1.0f), BC(1.0f))); }            \
inline T bsl_asin##SFX(T x) { return asin(clamp(x, BC(-1.0f), BC(1.0f))); }            \
inline T bsl_fract##SFX(T x) { return x - floor(x); }                                  \
inline T bsl_clamp##SFX(T x, T lo, T hi) { return fmin(fmax(x, lo), hi); }             \
inline T bsl_smoothstep##SFX(T e0, T e1, T x) {                                        \
    T t = clamp(bsl_div##SFX(x - e0, e1 - e0), BC(0.0f), BC(1.0f));                    \
    T s = t * t * (BC(3.0f) - BC(2.0f) * t);                                           \
    return select(s, step(e0, x), (IT)(e0 == e1));                                     \
}                                                                                      \
inline T bsl_pow##SFX(T x, T y) {                                                      \
    T mag = pow(fabs(x), y);                                                           \
    IT is_int = (IT)(floor(y) == y);                                                   \
    IT odd = is_int & (IT)(fmod(fabs(y), BC(2.0f)) == BC(1.0f));                       \
    T neg = select(BC(0.0f), select(mag, -mag, odd), is_int);                          \
    T r = select(mag, neg, (IT)(x < BC(0.0f)));                                        \
    r = select(r, BC(0.0f), (IT)(x == BC(0.0f)));                                      \
    return select(r, BC(1.0f), (IT)(y == BC(0.0f)));                                   \
}

#define BSL_BC_S(x) (x)
#define BSL_BC_V(x) ((vfloat)(x))
BSL_MATH_TEMPLATE(float, int, _s, BSL_BC_S)
#if BSL_LANES > 1
BSL_MATH_TEMPLATE(vfloat, vint, _v, BSL_BC_V)
#else
#define bsl_div_v bsl_div_s
#define bsl_fmod_v bsl_fmod_s
#define bsl_mod_v bsl_mod_s
#define bsl_sqrt_v bsl_sqrt_s
#define bsl_inversesqrt_v bsl_inversesqrt_s
#define bsl_log_v bsl_log_s
#define bsl_log2_v bsl_log2_s
#define bsl_log10_v bsl_log10_s
#define bsl_exp_v bsl_exp_s
#define bsl_exp2_v bsl_exp2_s
#define bsl_acos_v bsl_acos_s
#define bsl_asin_v bsl_asin_s
#define bsl_fract_v bsl_fract_s
#define bsl_clamp_v bsl_clamp_s
#define bsl_smoothstep_v bsl_smoothstep_s
#define bsl_pow_v bsl_pow_s
#endif

/* Lanes over one per-beam or per-scene divisor: one scalar reciprocal and a multiply per
 * lane (within 1 ulp of the division); zero and subnormal divisors take bsl_div_v. */
inline vfloat bsl_div_vs(vfloat a, float b)
{
    return fabs(b) < BSL_FLT_MIN ? bsl_div_v(a, VF(b)) : a * (1.0f / b);
}

/* float -> int truncates and saturates; NaN gives 0 (convert_int_sat promises that, but
 * not every implementation keeps the promise). */
inline int bsl_ftoi_s(float x) { return isnan(x) ? 0 : convert_int_sat(x); }
#if BSL_LANES > 1
inline vint bsl_ftoi_v(vfloat x) { return select(BSL_CONVERT_VINT_SAT(x), (vint)(0), isnan(x)); }
#else
#define bsl_ftoi_v bsl_ftoi_s
#endif

/* 32-bit int arithmetic wraps (two's complement), as in beamsl/lang/semantics.py; signed
 * overflow is undefined in C, so it is done on the unsigned bit patterns. */
inline int bsl_iadd_s(int a, int b) { return as_int(as_uint(a) + as_uint(b)); }
inline int bsl_isub_s(int a, int b) { return as_int(as_uint(a) - as_uint(b)); }
inline int bsl_imul_s(int a, int b) { return as_int(as_uint(a) * as_uint(b)); }
inline int bsl_ineg_s(int a) { return as_int(0u - as_uint(a)); }

/* Integer division and remainder, 0 for a zero divisor (C truncation otherwise);
 * dividing by -1 negates (wrapping), since INT_MIN / -1 overflows (and traps on CPUs). */
inline int bsl_idiv_s(int a, int b) {
    return b == 0 ? 0 : (b == -1 ? bsl_ineg_s(a) : a / (b == 0 || b == -1 ? 1 : b));
}
inline int bsl_imod_s(int a, int b) { return (b == 0 || b == -1) ? 0 : a % b; }
#if BSL_LANES > 1
inline vint bsl_iadd_v(vint a, vint b) { return BSL_AS_VINT(BSL_AS_VUINT(a) + BSL_AS_VUINT(b)); }
inline vint bsl_isub_v(vint a, vint b) { return BSL_AS_VINT(BSL_AS_VUINT(a) - BSL_AS_VUINT(b)); }
inline vint bsl_imul_v(vint a, vint b) { return BSL_AS_VINT(BSL_AS_VUINT(a) * BSL_AS_VUINT(b)); }
inline vint bsl_ineg_v(vint a) { return BSL_AS_VINT((vuint)(0) - BSL_AS_VUINT(a)); }
inline vint bsl_idiv_v(vint a, vint b) {
    vint special = (b == (vint)(0)) | (b == (vint)(-1));
    vint q = a / select(b, (vint)(1), special);
    return select(select(q, bsl_ineg_v(a), b == (vint)(-1)), (vint)(0), b == (vint)(0));
}
inline vint bsl_imod_v(vint a, vint b) {
    vint special = (b == (vint)(0)) | (b == (vint)(-1));
    return select(a % select(b, (vint)(1), special), (vint)(0), special);
}
#else
#define bsl_iadd_v bsl_iadd_s
#define bsl_isub_v bsl_isub_s
#define bsl_imul_v bsl_imul_s
#define bsl_ineg_v bsl_ineg_s
#define bsl_idiv_v bsl_idiv_s
#define bsl_imod_v bsl_imod_s
#endif
