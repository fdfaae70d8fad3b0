// float -> half, round to nearest even, as vstore_half, for a pixel and for 8 lanes (update.cl,
// resolve.cl): vstore_half is a library call on PoCL. F. Giesen's float_to_half_fast3: normals by
// rebiasing the exponent with the rounding carry, subnormals by the hardware's own rounding of an
// add to 0.5 (whose ulp is the smallest half subnormal), Inf/NaN kept. No multiply here, so the
// includer's FP_CONTRACT state does not matter (nor below: the one multiply is by 2^112, exact).
// Then half -> float for gather.cl's texels.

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

// The same for 8 lanes. Where the device's compiler targets x86 with F16C (PoCL on the host CPU
// defines __F16C__): vcvtps2ph, its immediate 0 = round to nearest even whatever MXCSR says, the
// same halves (a NaN comes back quiet with its payload's top bits, not 0x7e00). Else the branches
// above as selects.
#if defined(__F16C__)
FM_INLINE uint8 float_to_half8(float8 f) { return convert_uint8(as_ushort8(__builtin_ia32_vcvtps2ph256(f, 0))); }
#else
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
#endif

// half -> float (gather.cl's texel reads; vload_half4 is a library call on PoCL), with lanes.cl's
// types. Exact, denormals included, Inf/NaN kept, sign copied: the half's exponent and mantissa
// shifted into a float's and rebiased by 2^112.
#ifdef LANES_CL
FM_INLINE floatL halves_to_floatL(uintL u) {
    uintL em = (u & 0x7fffu) << 13;
    uintL fb = as_uintL(as_floatL(em) * 0x1p112f);
    fb = (u & 0x7c00u) == 0x7c00u ? (em | 0x7f800000u) : fb;
    return as_floatL(fb | ((u & 0x8000u) << 16));
}

FM_INLINE float4 halves_to_float4(uint4 u) {  // halves_to_floatL for 4 halves
    uint4 em = (u & 0x7fffu) << 13;
    uint4 fb = as_uint4(as_float4(em) * 0x1p112f);
    fb = (u & 0x7c00u) == 0x7c00u ? (em | 0x7f800000u) : fb;
    return as_float4(fb | ((u & 0x8000u) << 16));
}

// LANES texels of four halves each (one 64-bit word per lane: bits 16 c.. of lane l hold channel c)
// as four channel planes v[0..3]; texel_float4: one texel's four. Where the device's compiler
// targets x86 with F16C (PoCL on the host CPU defines __F16C__), the halves are reordered into
// the planes and converted eight at a time by vcvtph2ps: one instruction per plane for the integer
// steps of halves_to_floatL, the same values (exact either way; a signalling NaN comes back quiet).
#if LANES == 8 && defined(__F16C__)
FM_INLINE void texel_planesL(ulong8 t, float8* v) {
    short16 lo = as_short16(t.lo), hi = as_short16(t.hi);
    v[0] = __builtin_ia32_vcvtph2ps256(__builtin_shufflevector(lo, hi, 0, 4, 8, 12, 16, 20, 24, 28));
    v[1] = __builtin_ia32_vcvtph2ps256(__builtin_shufflevector(lo, hi, 1, 5, 9, 13, 17, 21, 25, 29));
    v[2] = __builtin_ia32_vcvtph2ps256(__builtin_shufflevector(lo, hi, 2, 6, 10, 14, 18, 22, 26, 30));
    v[3] = __builtin_ia32_vcvtph2ps256(__builtin_shufflevector(lo, hi, 3, 7, 11, 15, 19, 23, 27, 31));
}
FM_INLINE float4 texel_float4(ulong t) { return __builtin_ia32_vcvtph2ps(as_short8((ulong2)(t, 0UL))); }
#else
FM_INLINE void texel_planesL(ulongL t, floatL* v) {
#pragma unroll
    for (int c = 0; c < 4; ++c) v[c] = halves_to_floatL(convert_uintL((t >> (ulong)(16 * c)) & 0xffffUL));
}
FM_INLINE float4 texel_float4(ulong t) {
    return halves_to_float4(convert_uint4((ulong4)(t) >> (ulong4)(0, 16, 32, 48) & 0xffffUL));
}
#endif
#endif  // LANES_CL

#if defined(LANES) && LANES == 8
#define float_to_halfL float_to_half8
#elif defined(LANES)
#define float_to_halfL float_to_half
#endif

#endif
