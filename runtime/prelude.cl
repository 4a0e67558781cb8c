/* beamsl runtime prelude: lane types shared by every runtime file and generated kernel.
 *
 * A work-item shades BSL_LANES pixels at once.  Values that vary per pixel ("varying")
 * are vfloat/vint; per-beam and per-scene values stay scalar float/int and broadcast.
 * Triples (colours, vectors) are always split into three components by the code
 * generator, so only 1-wide OpenCL vector types of N lanes are ever needed.
 * Comparisons give vint masks: -1 (all bits) for true on vectors, 1 on scalars; both
 * work as the third argument of select() and with the BSL_ANY/BSL_ALL helpers.
 */
#ifndef BSL_LANES
#define BSL_LANES 16
#endif

#if BSL_LANES == 1
typedef float vfloat;
typedef int vint;
typedef uint vuint;
#define BSL_VLOAD(p) (*(p))
#define BSL_VSTORE(x, p) (*(p) = (x))
#define BSL_ANY(m) ((m) != 0)
#define BSL_ALL(m) ((m) != 0)
#define BSL_CONVERT_VINT(x) ((int)(x))
#define BSL_CONVERT_VFLOAT(x) ((float)(x))
#define BSL_CONVERT_VUINT(x) ((uint)(x))
#define BSL_AS_VUINT(x) as_uint(x)
#define BSL_AS_VINT(x) as_int(x)
#define BSL_TRUE 1
#elif BSL_LANES == 4
typedef float4 vfloat;
typedef int4 vint;
typedef uint4 vuint;
#define BSL_VLOAD(p) vload4(0, (p))
#define BSL_VSTORE(x, p) vstore4((x), 0, (p))
#define BSL_ANY(m) any(m)
#define BSL_ALL(m) all(m)
#define BSL_CONVERT_VINT(x) convert_int4(x)
#define BSL_CONVERT_VFLOAT(x) convert_float4(x)
#define BSL_CONVERT_VUINT(x) convert_uint4(x)
#define BSL_AS_VUINT(x) as_uint4(x)
#define BSL_AS_VINT(x) as_int4(x)
#define BSL_TRUE (-1)
#elif BSL_LANES == 8
typedef float8 vfloat;
typedef int8 vint;
typedef uint8 vuint;
#define BSL_VLOAD(p) vload8(0, (p))
#define BSL_VSTORE(x, p) vstore8((x), 0, (p))
#define BSL_ANY(m) any(m)
#define BSL_ALL(m) all(m)
#define BSL_CONVERT_VINT(x) convert_int8(x)
#define BSL_CONVERT_VFLOAT(x) convert_float8(x)
#define BSL_CONVERT_VUINT(x) convert_uint8(x)
#define BSL_AS_VUINT(x) as_uint8(x)
#define BSL_AS_VINT(x) as_int8(x)
#define BSL_TRUE (-1)
#elif BSL_LANES == 16
typedef float16 vfloat;
typedef int16 vint;
typedef uint16 vuint;
#define BSL_VLOAD(p) vload16(0, (p))
#define BSL_VSTORE(x, p) vstore16((x), 0, (p))
#define BSL_ANY(m) any(m)
#define BSL_ALL(m) all(m)
#define BSL_CONVERT_VINT(x) convert_int16(x)
#define BSL_CONVERT_VFLOAT(x) convert_float16(x)
#define BSL_CONVERT_VUINT(x) convert_uint16(x)
#define BSL_AS_VUINT(x) as_uint16(x)
#define BSL_AS_VINT(x) as_int16(x)
#define BSL_TRUE (-1)
#else
#error "BSL_LANES must be 1, 4, 8 or 16"
#endif

#define VF(x) ((vfloat)(x))

/* Boolean masks: scalars (and lanes == 1) use 0/1, lanes use 0/-1. */
#if BSL_LANES == 1
#define BSL_NOT(m) (!(m))
#define BSL_MASK(b) (b)
#define BSL_MASK_TO_INT(m) (m)
#define BSL_CONVERT_VINT_SAT(x) convert_int_sat(x)
#else
#define BSL_NOT(m) (~(m))
#define BSL_MASK(b) (-(vint)(b))
#define BSL_MASK_TO_INT(m) (-(m))
#define BSL_CONVERT_VINT_SAT(x) BSL_CAT(convert_int, BSL_LANES, _sat)(x)
#define BSL_CAT(a, n, b) BSL_CAT_(a, n, b)
#define BSL_CAT_(a, n, b) a##n##b
#endif
#define VI(x) ((vint)(x))

/* Lane index 0 .. BSL_LANES-1 as floats. */
#if BSL_LANES == 1
#define BSL_IOTA 0.0f
#elif BSL_LANES == 4
#define BSL_IOTA ((vfloat)(0.0f, 1.0f, 2.0f, 3.0f))
#elif BSL_LANES == 8
#define BSL_IOTA ((vfloat)(0.0f, 1.0f, 2.0f, 3.0f, 4.0f, 5.0f, 6.0f, 7.0f))
#else
#define BSL_IOTA ((vfloat)(0.0f, 1.0f, 2.0f, 3.0f, 4.0f, 5.0f, 6.0f, 7.0f, \
                           8.0f, 9.0f, 10.0f, 11.0f, 12.0f, 13.0f, 14.0f, 15.0f))
#endif

/* Scalar float32 constants used by the defined-edge math semantics. */
#define BSL_FLT_MAX 3.402823466e+38f
#define BSL_FLT_MIN 1.175494351e-38f

#if BSL_LANES == 1
#define BSL_AS_VFLOAT(x) as_float(x)
#elif BSL_LANES == 4
#define BSL_AS_VFLOAT(x) as_float4(x)
#elif BSL_LANES == 8
#define BSL_AS_VFLOAT(x) as_float8(x)
#else
#define BSL_AS_VFLOAT(x) as_float16(x)
#endif

/* Inline spellings of the builtins on the beam loop's path, for PoCL (the host defines
 * BSL_INLINE_BUILTINS there).  PoCL links its builtin library without inlining it, so on
 * a CPU every vector select/fmin/fmax/fabs/clamp/any/sqrt/exp is an out-of-line call, and
 * as x86-64 has no callee-saved vector registers each call spills every live vfloat.
 * Semantics are unchanged except for NaN operands of fmin/fmax (these propagate a NaN
 * first operand, as beamsl/lang/semantics.py does).  BSL_VSQRT and BSL_SSQRT (scalars) are
 * LLVM's sqrt intrinsic: a call in the beam loop would spill every live vector. */
#if defined(BSL_INLINE_BUILTINS) && defined(__clang__)
#undef select
#undef fmin
#undef fmax
#undef clamp
#undef fabs
#define select(a, b, c) ((c) ? (b) : (a))
#define fmin(a, b) ((b) < (a) ? (b) : (a))
#define fmax(a, b) ((b) > (a) ? (b) : (a))
#define clamp(x, lo, hi) fmin(fmax((x), (lo)), (hi))
#if __has_builtin(__builtin_elementwise_abs)
#define fabs(x) __builtin_elementwise_abs(x)
#endif
#if BSL_LANES > 1 && __has_builtin(__builtin_reduce_or)
#undef BSL_ANY
#undef BSL_ALL
#define BSL_ANY(m) (__builtin_reduce_or(m) < 0)
#define BSL_ALL(m) (__builtin_reduce_and(m) < 0)
#endif
/* The intrinsic takes its vector in registers only where the device's native vectors are
 * at least that wide (BSL_NATIVE_FLOATS, set by the host): a wider one is passed through
 * memory by the C calling convention, which LLVM rejects for an intrinsic.  So 16 lanes
 * on an 8-wide (AVX2) device take two 8-wide halves, and narrower devices the builtin. */
#ifndef BSL_NATIVE_FLOATS
#define BSL_NATIVE_FLOATS 4
#endif
#if BSL_LANES > BSL_NATIVE_FLOATS
#pragma clang diagnostic ignored "-Wpsabi"  /* every vfloat function is inlined */
#endif
float bsl_llvm_ssqrt(float) __asm("llvm.sqrt.f32");
#define BSL_SSQRT(x) bsl_llvm_ssqrt(x)
#if BSL_LANES == 1
#define BSL_VSQRT(x) bsl_llvm_ssqrt(x)
#elif BSL_LANES <= BSL_NATIVE_FLOATS
#if BSL_LANES == 4
vfloat bsl_llvm_vsqrt(vfloat) __asm("llvm.sqrt.v4f32");
#elif BSL_LANES == 8
vfloat bsl_llvm_vsqrt(vfloat) __asm("llvm.sqrt.v8f32");
#else
vfloat bsl_llvm_vsqrt(vfloat) __asm("llvm.sqrt.v16f32");
#endif
#define BSL_VSQRT(x) bsl_llvm_vsqrt(x)
#elif BSL_LANES == 16 && BSL_NATIVE_FLOATS >= 8
float8 bsl_llvm_vsqrt8(float8) __asm("llvm.sqrt.v8f32");
inline __attribute__((always_inline)) vfloat bsl_vsqrt_halves(vfloat x)
{
    return (vfloat)(bsl_llvm_vsqrt8(x.lo), bsl_llvm_vsqrt8(x.hi));
}
#define BSL_VSQRT(x) bsl_vsqrt_halves(x)
#else
#define BSL_VSQRT(x) sqrt(x)
#endif
#define BSL_VRSQRT(x) (1.0f / BSL_VSQRT(x))
/* The beam loop's 1/sqrt without a divide: x86's estimate (12 bits) and one Newton step,
 * within 2 ulp; elsewhere the divide. */
#if defined(__AVX__) && __has_builtin(__builtin_ia32_rsqrtps256) && (BSL_LANES == 8 || BSL_LANES == 16)
inline __attribute__((always_inline)) float8 bsl_rsqrt_nr8(float8 x)
{
    float8 e = __builtin_ia32_rsqrtps256(x);
    return e * (1.5f - (0.5f * x) * (e * e));
}
#if BSL_LANES == 8
#define BSL_VRSQRT_NR(x) bsl_rsqrt_nr8(x)
#else
inline __attribute__((always_inline)) vfloat bsl_rsqrt_nr16(vfloat x)
{
    return (vfloat)(bsl_rsqrt_nr8(x.lo), bsl_rsqrt_nr8(x.hi));
}
#define BSL_VRSQRT_NR(x) bsl_rsqrt_nr16(x)
#endif
#else
#define BSL_VRSQRT_NR(x) BSL_VRSQRT(x)
#endif
#define BSL_FORCE_INLINE inline __attribute__((always_inline))
#define BSL_POLY_EXP 1
/* scalar rounding for the tile set-up's intervals: LLVM's intrinsics, not library calls */
#define BSL_SCEIL(x) __builtin_ceilf(x)
#define BSL_SFLOOR(x) __builtin_floorf(x)
#define BSL_PREFETCH(p) __builtin_prefetch(p)
/* a vector at any float's address in local memory (vloadn/vstoren are calls on PoCL) */
typedef vfloat bsl_vfloat_u __attribute__((aligned(4)));
#define BSL_VLOAD_LOCAL(p) (*(__local const bsl_vfloat_u*)(p))
#define BSL_VSTORE_LOCAL(x, p) (*(__local bsl_vfloat_u*)(p) = (x))
#else
#define BSL_VLOAD_LOCAL(p) BSL_VLOAD(p)
#define BSL_VSTORE_LOCAL(x, p) BSL_VSTORE(x, p)
#define BSL_SCEIL(x) ceil(x)
#define BSL_SFLOOR(x) floor(x)
#define BSL_PREFETCH(p) prefetch((p), 1)
#define BSL_VSQRT(x) sqrt(x)
#define BSL_VRSQRT(x) rsqrt(x)
#define BSL_VRSQRT_NR(x) rsqrt(x)
#define BSL_SSQRT(x) sqrt(x)
#define BSL_FORCE_INLINE inline
#endif
/* float lanes to int lanes toward zero and back, for values that fit (no library call) */
#if BSL_LANES == 1
#define BSL_VTRUNC(x) ((int)(x))
#define BSL_VITOF(x) ((float)(x))
#elif defined(__clang__)
#define BSL_VTRUNC(x) __builtin_convertvector((x), vint)
#define BSL_VITOF(x) __builtin_convertvector((x), vfloat)
#else
#define BSL_VTRUNC(x) BSL_CONVERT_VINT(x)
#define BSL_VITOF(x) BSL_CONVERT_VFLOAT(x)
#endif
