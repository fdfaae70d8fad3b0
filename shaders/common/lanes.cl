// lanes.cl -- one kernel source, compiled for LANES pixels (or samples) per work-item.
//
// gpu/context.py builds every program with -DLANES=1 or -DLANES=8 (GpuContext.lanes):
//   LANES = 1  one pixel per work-item: the natural form on a GPU;
//   LANES = 8  eight per work-item as float8/int8: the SIMD form on PoCL, whose work-group
//              loop does not vectorize a body with calls (noise.cl, materials.cl say why).
// A pass is written once in these types; per-lane loops `for (l = 0; l < LANES; ++l)` gather
// and scatter what is not contiguous. Lanes past n compute on a copy and are not stored.
// A comparison is a lane mask either way: `c ? a : b` selects per lane (-1 in vectors, 1 in scalars).
//
//   floatL intL uintL     float/int/uint, or their 8-vectors
//   LANE_IOTA             (0, 1, .., LANES - 1) as intL
//   vloadL(i, p)          LANES consecutive values p[i*LANES ..]
//   vstoreL(v, i, p)
//   convert_floatL/intL/uintL/ulongL, as_uintL/intL/floatL
//   FL IL UL ULL          the lanes of a floatL/intL/uintL/ulongL one by one (.v, .s[l])
//   minL maxL absL clampL floorL iminL iclampL   inline forms of the built-ins
//   LN(name)              name (LANES 1) or name##_x8: the materials' lane form

#ifndef LANES_CL
#define LANES_CL

#ifndef LANES
#error "build with -DLANES=1 or -DLANES=8 (gpu/context.py GpuContext.lanes)"
#endif

#if LANES == 8
typedef float8 floatL;
typedef int8 intL;
typedef uint8 uintL;
typedef ulong8 ulongL;
#define LANE_IOTA ((int8)(0, 1, 2, 3, 4, 5, 6, 7))
#define vloadL vload8
#define vstoreL vstore8
#define convert_floatL convert_float8
#define convert_intL convert_int8
#define convert_uintL convert_uint8
#define convert_ulongL convert_ulong8
#define convert_intL_rtz convert_int8_rtz
#define as_uintL as_uint8
#define as_intL as_int8
#define as_floatL as_float8
#define LN(name) name##_x8
#elif LANES == 1
typedef float floatL;
typedef int intL;
typedef uint uintL;
typedef ulong ulongL;
#define LANE_IOTA 0
#define vloadL(i, p) ((p)[(i)])
#define vstoreL(v, i, p) ((p)[(i)] = (v))
#define convert_floatL(x) ((float)(x))
#define convert_intL(x) ((int)(x))
#define convert_uintL(x) ((uint)(x))
#define convert_ulongL(x) ((ulong)(x))
#define convert_intL_rtz(x) ((int)(x))
#define as_uintL as_uint
#define as_intL as_int
#define as_floatL as_float
#define LN(name) name
#else
#error "LANES must be 1 or 8"
#endif

// {{{ the lanes one by one, and inline forms of the built-ins (a built-in is a library call on PoCL)

// Index .s only with compile-time indices (an unrolled loop over LANES), or the lanes live in memory.
typedef union { floatL v; float s[LANES]; } FL;
typedef union { intL v; int s[LANES]; } IL;
typedef union { uintL v; uint s[LANES]; } UL;
typedef union { ulongL v; ulong s[LANES]; } ULL;

#define LANE_INLINE inline __attribute__((always_inline))
LANE_INLINE floatL minL(floatL a, floatL b) { return a < b ? a : b; }
LANE_INLINE floatL maxL(floatL a, floatL b) { return a > b ? a : b; }
LANE_INLINE floatL absL(floatL x) { return x < 0.0f ? -x : x; }
LANE_INLINE floatL clampL(floatL x, float lo, float hi) { return minL(maxL(x, (floatL)(lo)), (floatL)(hi)); }
LANE_INLINE floatL floorL(floatL x) { floatL t = convert_floatL(convert_intL_rtz(x)); return t > x ? t - 1.0f : t; }
LANE_INLINE intL iminL(intL a, int b) { return a < b ? a : (intL)(b); }
LANE_INLINE intL iclampL(intL x, int lo, int hi) { return x < lo ? (intL)(lo) : (x > hi ? (intL)(hi) : x); }

// }}}

// {{{ φ_k: the four quadrant offsets (SPEC §11)

// x −¼ for k = 0, 2, +¼ for k = 1, 3; y −¼ for k = 0, 1, +¼ for k = 2, 3.
#define PHI_X(k) (convert_floatL((k) & 1) * 0.5f - 0.25f)
#define PHI_Y(k) (convert_floatL((k) >> 1) * 0.5f - 0.25f)

// }}}

#endif  // LANES_CL
