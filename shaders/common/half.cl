// float -> half, round to nearest even, as vstore_half, for a pixel and for 8 lanes (update.cl,
// resolve.cl): vstore_half is a library call on PoCL. F. Giesen's float_to_half_fast3: normals by
// rebiasing the exponent with the rounding carry, subnormals by the hardware's own rounding of an
// add to 0.5 (whose ulp is the smallest half subnormal), Inf/NaN kept. No multiply here, so the
// includer's FP_CONTRACT state does not matter.

#ifndef HALF_CL
#define HALF_CL

#include "common/fastmath.cl"

FM_INLINE uint float_to_half(float f) {
    uint x = as_uint(f);
    uint sign = (x >> 16) & 0x8000u;
    uint ax = x & 0x7fffffffu;
    uint h;
    if (ax >= 0x47800000u) {  // >= 65536 (after rounding: Inf), Inf, NaN
        h = ax > 0x7f800000u ? 0x7e00u : 0x7c00u;
    } else if (ax < 0x38800000u) {  // half subnormal or zero
        h = as_uint(as_float(ax) + 0.5f) - 0x3f000000u;
    } else {
        uint odd = (ax >> 13) & 1u;
        h = (ax + 0xc8000fffu + odd) >> 13;  // ax - (112 << 23) + 0xfff + odd, mod 2^32
    }
    return h | sign;
}

// The same for 8 lanes (the branches as selects).
FM_INLINE uint8 float_to_half8(float8 f) {
    uint8 x = as_uint8(f);
    uint8 sign = (x >> 16) & 0x8000u;
    uint8 ax = x & 0x7fffffffu;
    uint8 big = ax > 0x7f800000u ? (uint8)(0x7e00u) : (uint8)(0x7c00u);
    uint8 sub = as_uint8(as_float8(ax) + 0.5f) - 0x3f000000u;
    uint8 nrm = (ax + 0xc8000fffu + ((ax >> 13) & 1u)) >> 13;
    uint8 h = ax >= 0x47800000u ? big : (ax < 0x38800000u ? sub : nrm);
    return h | sign;
}

#if defined(LANES) && LANES == 8
#define float_to_halfL float_to_half8
#elif defined(LANES)
#define float_to_halfL float_to_half
#endif

#endif
