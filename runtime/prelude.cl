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
