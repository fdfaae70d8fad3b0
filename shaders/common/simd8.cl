// simd8.cl -- the 8-pixel SIMD helpers of amortized's gather, the one pass still in PoCL's explicit
// float8 form at every LANES (one work-item does 8 consecutive pixels of a row; the passes written
// for LANES use common/lanes.cl instead).
//
// Inline forms, not the built-ins: on PoCL each math built-in is a library call
// (common/fastmath.cl says why). Private arrays are unions so that lanes can be read one by
// one (vload8/vstore8 on private memory are library calls too); index them only with
// compile-time indices (unrolled loops), or they live in memory.

#ifndef SIMD8_CL
#define SIMD8_CL

#include "common/fastmath.cl"

#define NL 8  // pixels per work-item

typedef union { float8 v; float s[NL]; } F8;
typedef union { int8 v; int s[NL]; } I8;
typedef union { uint8 v; uint s[NL]; } U8;
typedef union { ulong8 v; ulong s[NL]; } UL8;

FM_INLINE float8 abs8(float8 x) { return x < 0.0f ? -x : x; }
FM_INLINE float8 min8(float8 a, float8 b) { return a < b ? a : b; }
FM_INLINE float8 max8(float8 a, float8 b) { return a > b ? a : b; }
FM_INLINE float8 clamp8(float8 x, float lo, float hi) { return min8(max8(x, (float8)(lo)), (float8)(hi)); }
FM_INLINE int8 iclamp8(int8 x, int lo, int hi) { return x < lo ? (int8)(lo) : (x > hi ? (int8)(hi) : x); }
FM_INLINE float8 floor8(float8 x) { float8 t = convert_float8(convert_int8_rtz(x)); return t > x ? t - 1.0f : t; }

#endif  // SIMD8_CL
