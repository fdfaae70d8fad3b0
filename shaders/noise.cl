// noise.cl -- deterministic 3-D lattice noise, and math that vectorizes, for the materials.
//
// Every function exists twice, generated from one generic body (below) that this file
// includes twice:
//   one lane    float  arguments: nz_grad(x, y, z, seed) ...        (one sample)
//   eight lanes float8 arguments: nz_grad_x8(x, y, z, seed) ...     (8 samples at once, SIMD)
// Both give the same bits for the same inputs, lane by lane.
//
//   noise (seed: uint; uint8 in the _x8 forms, one per lane)
//     nz_grad (x, y, z, seed)            gradient (Perlin-style) noise, quintic fade,
//                                        std about 0.29, range about [-1, 1]
//     nz_value(x, y, z, seed)            value noise, quintic fade, range [-1, 1)
//     nz_fbm  (x, y, z, octaves, seed)   fractal sum of nz_grad, normalised, |.| < 1
//     nz_turb (x, y, z, octaves, seed)   fractal sum of |nz_grad|, normalised, in [0, 1)
//     nz_grad3(p, seed), nz_value3(p, seed), nz_fbm3(p, o, seed), nz_turb3(p, o, seed):
//                                        one-lane forms on a float3 point
//   hashing
//     nz_mix(h)                          32-bit finalizer (lowbias32, bijective)
//     nz_hash3i(ix, iy, iz, seed)        hash of an integer lattice point
//     nz_u01(h)                          top 24 bits of h as a float in [0, 1), exact
//   math with no OpenCL built-in calls
//     nz_floor, nz_frac, nz_abs, nz_min, nz_max, nz_clamp01, nz_smoothstep, nz_wave,
//     nz_rsqrt, nz_sqrt, nz_log2, nz_exp2, nz_pow
//   (each also as name_x8 on float8 / int8 / uint8)
//
// Inputs: (x, y, z) is a point in noise space (one lattice cell per unit; |coordinates|
// below 2^23 so fractions survive); seed selects an independent noise function; octaves
// is the number of fractal octaves: lacunarity 2, gain 1/2, octave k seeded with seed + k and
// shifted by NZ_OCTAVE_SHIFT_* so the octaves' lattices do not line up.
//
// Why two forms, and why no built-ins (measured on the PoCL 'pthread' CPU device, 2 cores):
//   - PoCL runs a kernel in a loop over the work-items of a group that LLVM's loop
//     vectorizer can turn into SIMD across work-items, but only if the loop body has no
//     calls (OpenCL math built-ins such as floor, fmin, fabs, sqrt, clamp, pow, native_*,
//     vload3 stay calls), no float3 arithmetic, and nothing that the SLP vectorizer has
//     already packed into short vectors when PoCL builds the program; a body as large as a
//     material always has look-alike scalar pairs that SLP packs.  So one-sample material
//     kernels run one work-item at a time, whatever their style.
//   - The _x8 forms are SIMD by construction (float8 = one AVX2 register) and are 4-6x
//     faster per sample.  Inside them, calls cost nothing much, so the lattice noises are
//     real calls (NZ_CALL): fully inlined, a material took 5-10 s to build, as calls ~1 s.
//   - pow() is a slow library call (about 6 M/s on its own); nz_pow is polynomial.

// Bit-for-bit reproducibility: hashes are uint32 arithmetic; the float parts are single
// IEEE operations (+, -, *, /, comparisons, int conversions) in a fixed order, with
// contraction switched off (#pragma OPENCL FP_CONTRACT OFF, set back to DEFAULT at the end
// of the file), so the float32 NumPy transcription in tests/reference/materials.py gives
// the same bits.

#ifndef NZ_GENERIC_BODY
#ifndef NOISE_CL
#define NOISE_CL

#pragma OPENCL FP_CONTRACT OFF

#define NZ_INLINE inline __attribute__((always_inline))
// Heavy functions (the lattice noises, the materials' height fields) stay calls: inlining
// every octave of every height evaluation made one material take 5-10 s to build, as calls
// about 1 s, at the same speed.
#define NZ_CALL __attribute__((noinline))

// {{{ constants

// Odd multipliers that fold a lattice point into one word before mixing.
#define NZ_PX 0x8da6b343u
#define NZ_PY 0xd8163841u
#define NZ_PZ 0xcb1ab31fu
#define NZ_SEED_MUL 0x9e3779b9u

// Raw gradient noise has std about 0.19 and |raw| rarely above 0.7: this scale gives
// std about 0.29 and a range of about [-1, 1].
#define NZ_GRAD_SCALE 1.5f

// Octave k samples at 2^k p + shift_k, shift_{k+1} = 2 shift_k + NZ_OCTAVE_SHIFT.
#define NZ_OCTAVE_SHIFT_X 0.3125f
#define NZ_OCTAVE_SHIFT_Y 0.1875f
#define NZ_OCTAVE_SHIFT_Z 0.4375f

// }}}

// {{{ the two instantiations

// One lane.
#define NZ_T float
#define NZ_TI int
#define NZ_TU uint
#define NZ_LN(name) name
#define NZ_TO_I(x) ((int)(x))
#define NZ_TO_F(x) ((float)(x))
#define NZ_AS_U(x) as_uint(x)
#define NZ_AS_I(x) as_int(x)
#define NZ_AS_F(x) as_float(x)
#define NZ_GENERIC_BODY
#include "noise.cl"
#undef NZ_GENERIC_BODY
#undef NZ_T
#undef NZ_TI
#undef NZ_TU
#undef NZ_LN
#undef NZ_TO_I
#undef NZ_TO_F
#undef NZ_AS_U
#undef NZ_AS_I
#undef NZ_AS_F

// Eight lanes.
#define NZ_T float8
#define NZ_TI int8
#define NZ_TU uint8
#define NZ_LN(name) name##_x8
#define NZ_TO_I(x) convert_int8(x)
#define NZ_TO_F(x) convert_float8(x)
#define NZ_AS_U(x) as_uint8(x)
#define NZ_AS_I(x) as_int8(x)
#define NZ_AS_F(x) as_float8(x)
#define NZ_GENERIC_BODY
#include "noise.cl"
#undef NZ_GENERIC_BODY
#undef NZ_T
#undef NZ_TI
#undef NZ_TU
#undef NZ_LN
#undef NZ_TO_I
#undef NZ_TO_F
#undef NZ_AS_U
#undef NZ_AS_I
#undef NZ_AS_F

// }}}

// {{{ one-lane forms on float3

NZ_INLINE float nz_grad3(float3 p, uint seed) { return nz_grad(p.x, p.y, p.z, seed); }
NZ_INLINE float nz_value3(float3 p, uint seed) { return nz_value(p.x, p.y, p.z, seed); }
NZ_INLINE float nz_fbm3(float3 p, int octaves, uint seed) { return nz_fbm(p.x, p.y, p.z, octaves, seed); }
NZ_INLINE float nz_turb3(float3 p, int octaves, uint seed) { return nz_turb(p.x, p.y, p.z, octaves, seed); }

// }}}

#pragma OPENCL FP_CONTRACT DEFAULT

#endif // NOISE_CL
#else // NZ_GENERIC_BODY: the generic body, in NZ_T (float or float8), NZ_TI, NZ_TU.

// {{{ math without built-ins

// floor for |x| < 2^31 (exact): truncate, then step down for negative non-integers.
NZ_INLINE NZ_T NZ_LN(nz_floor)(NZ_T x) { NZ_T t = NZ_TO_F(NZ_TO_I(x)); return t > x ? t - 1.0f : t; }
NZ_INLINE NZ_T NZ_LN(nz_frac)(NZ_T x) { return x - NZ_LN(nz_floor)(x); }
NZ_INLINE NZ_T NZ_LN(nz_abs)(NZ_T x) { return x < 0.0f ? -x : x; }
NZ_INLINE NZ_T NZ_LN(nz_min)(NZ_T a, NZ_T b) { return b < a ? b : a; }
NZ_INLINE NZ_T NZ_LN(nz_max)(NZ_T a, NZ_T b) { return b > a ? b : a; }
NZ_INLINE NZ_T NZ_LN(nz_clamp01)(NZ_T x)
{
    return x < 0.0f ? (NZ_T)(0.0f) : (x > 1.0f ? (NZ_T)(1.0f) : x);
}

NZ_INLINE NZ_T NZ_LN(nz_smoothstep)(NZ_T e0, NZ_T e1, NZ_T x)
{
    NZ_T t = NZ_LN(nz_clamp01)((x - e0) / (e1 - e0));
    return t * t * (3.0f - 2.0f * t);
}

// Smooth periodic wave, period 1: 0 at integers, 1 at half-integers, C1 (a triangle wave
// through smoothstep's cubic; stands in for 0.5 - 0.5 cos(2 pi x)).
NZ_INLINE NZ_T NZ_LN(nz_wave)(NZ_T x)
{
    NZ_T t = NZ_LN(nz_frac)(x);
    NZ_T tri = 1.0f - NZ_LN(nz_abs)(2.0f * t - 1.0f);
    return tri * tri * (3.0f - 2.0f * tri);
}

// 1/sqrt(x) for x > 0: bit-trick guess and three Newton steps (relative error < 1e-6).
NZ_INLINE NZ_T NZ_LN(nz_rsqrt)(NZ_T x)
{
    NZ_T y = NZ_AS_F(0x5f375a86u - (NZ_AS_U(x) >> 1));
    NZ_T hx = 0.5f * x;
    y = y * (1.5f - hx * y * y);
    y = y * (1.5f - hx * y * y);
    y = y * (1.5f - hx * y * y);
    return y;
}

// sqrt(x) for x >= 0 (sqrt(0) = 0).
NZ_INLINE NZ_T NZ_LN(nz_sqrt)(NZ_T x) { return x * NZ_LN(nz_rsqrt)(x); }

// log2 for x > 0 (absolute error about 1e-6): x = m 2^e with m in [0.75, 1.5),
// log2 m = (2 / ln 2) atanh((m - 1) / (m + 1)) as an odd series to t^9.
NZ_INLINE NZ_T NZ_LN(nz_log2)(NZ_T x)
{
    NZ_TU b = NZ_AS_U(x);
    NZ_TI e = NZ_AS_I((b >> 23) & 255u) - 127;
    NZ_T m = NZ_AS_F((b & 0x007fffffu) | 0x3f800000u);       // [1, 2)
    NZ_TI big = m > 1.5f;
    m = big ? m * 0.5f : m;
    e = big ? e + 1 : e;
    NZ_T t = (m - 1.0f) / (m + 1.0f);
    NZ_T t2 = t * t;
    NZ_T s = t * (2.8853900817779268f + t2 * (0.9617966939259756f + t2 * (0.5770780163555854f
           + t2 * (0.41219858311113244f + t2 * 0.32059889797532523f))));
    return NZ_TO_F(e) + s;
}

// 2^y (relative error about 1e-6); 0 below y = -126.
NZ_INLINE NZ_T NZ_LN(nz_exp2)(NZ_T y)
{
    NZ_T yc = y < -126.0f ? (NZ_T)(-126.0f) : (y > 127.0f ? (NZ_T)(127.0f) : y);
    NZ_T i = NZ_LN(nz_floor)(yc);
    NZ_T f = (yc - i) * 0.6931471805599453f;                 // in [0, ln 2)
    NZ_T p = 1.0f + f * (1.0f + f * (0.5f + f * (0.16666667f + f * (0.041666668f
           + f * (0.008333334f + f * (0.0013888889f + f * 0.0001984127f))))));
    NZ_T scale = NZ_AS_F(NZ_AS_U(NZ_TO_I(i) + 127) << 23);
    return y < -126.0f ? (NZ_T)(0.0f) : p * scale;
}

// x^y for x >= 0 (0 for x <= 0).
NZ_INLINE NZ_T NZ_LN(nz_pow)(NZ_T x, NZ_T y)
{
    return x > 0.0f ? NZ_LN(nz_exp2)(y * NZ_LN(nz_log2)(x)) : (NZ_T)(0.0f);
}

// }}}

// {{{ hashing

// "lowbias32" finalizer (C. Wellons): every input bit affects every output bit.
NZ_INLINE NZ_TU NZ_LN(nz_mix)(NZ_TU h)
{
    h ^= h >> 16;
    h *= 0x7feb352du;
    h ^= h >> 15;
    h *= 0x846ca68bu;
    h ^= h >> 16;
    return h;
}

// Hash from the per-axis products (uint)x * NZ_PX, (uint)y * NZ_PY, (uint)z * NZ_PZ.
NZ_INLINE NZ_TU NZ_LN(nz_hash_parts)(NZ_TU hx, NZ_TU hy, NZ_TU hz, NZ_TU seed)
{
    return NZ_LN(nz_mix)(hx ^ hy ^ hz ^ (seed * NZ_SEED_MUL));
}

NZ_INLINE NZ_TU NZ_LN(nz_hash3i)(NZ_TI x, NZ_TI y, NZ_TI z, NZ_TU seed)
{
    return NZ_LN(nz_hash_parts)(NZ_AS_U(x) * NZ_PX, NZ_AS_U(y) * NZ_PY, NZ_AS_U(z) * NZ_PZ, seed);
}

NZ_INLINE NZ_T NZ_LN(nz_u01)(NZ_TU h) { return NZ_TO_F(h >> 8) * (1.0f / 16777216.0f); }

// }}}

// {{{ value and gradient noise

NZ_INLINE NZ_T NZ_LN(nz_fade)(NZ_T t) { return t * t * t * (t * (t * 6.0f - 15.0f) + 10.0f); }
NZ_INLINE NZ_T NZ_LN(nz_lerp)(NZ_T a, NZ_T b, NZ_T t) { return a + t * (b - a); }

// Gradient from 3 x 10 hash bits, components in [-0.999, 0.999] (exact conversions).
NZ_INLINE NZ_T NZ_LN(nz_gdot)(NZ_TU h, NZ_T x, NZ_T y, NZ_T z)
{
    NZ_T gx = (NZ_TO_F(h & 1023u) - 511.5f) * (1.0f / 512.0f);
    NZ_T gy = (NZ_TO_F((h >> 10) & 1023u) - 511.5f) * (1.0f / 512.0f);
    NZ_T gz = (NZ_TO_F((h >> 20) & 1023u) - 511.5f) * (1.0f / 512.0f);
    return gx * x + gy * y + gz * z;
}

NZ_CALL NZ_T NZ_LN(nz_grad)(NZ_T x, NZ_T y, NZ_T z, NZ_TU seed)
{
    NZ_T flx = NZ_LN(nz_floor)(x), fly = NZ_LN(nz_floor)(y), flz = NZ_LN(nz_floor)(z);
    NZ_TI cx = NZ_TO_I(flx), cy = NZ_TO_I(fly), cz = NZ_TO_I(flz);
    NZ_T fx = x - flx, fy = y - fly, fz = z - flz;
    NZ_T gx = fx - 1.0f, gy = fy - 1.0f, gz = fz - 1.0f;
    NZ_T u = NZ_LN(nz_fade)(fx), v = NZ_LN(nz_fade)(fy), w = NZ_LN(nz_fade)(fz);
    NZ_TU x0 = NZ_AS_U(cx) * NZ_PX, x1 = NZ_AS_U(cx + 1) * NZ_PX;
    NZ_TU y0 = NZ_AS_U(cy) * NZ_PY, y1 = NZ_AS_U(cy + 1) * NZ_PY;
    NZ_TU z0 = NZ_AS_U(cz) * NZ_PZ, z1 = NZ_AS_U(cz + 1) * NZ_PZ;
    NZ_T a000 = NZ_LN(nz_gdot)(NZ_LN(nz_hash_parts)(x0, y0, z0, seed), fx, fy, fz);
    NZ_T a100 = NZ_LN(nz_gdot)(NZ_LN(nz_hash_parts)(x1, y0, z0, seed), gx, fy, fz);
    NZ_T a010 = NZ_LN(nz_gdot)(NZ_LN(nz_hash_parts)(x0, y1, z0, seed), fx, gy, fz);
    NZ_T a110 = NZ_LN(nz_gdot)(NZ_LN(nz_hash_parts)(x1, y1, z0, seed), gx, gy, fz);
    NZ_T a001 = NZ_LN(nz_gdot)(NZ_LN(nz_hash_parts)(x0, y0, z1, seed), fx, fy, gz);
    NZ_T a101 = NZ_LN(nz_gdot)(NZ_LN(nz_hash_parts)(x1, y0, z1, seed), gx, fy, gz);
    NZ_T a011 = NZ_LN(nz_gdot)(NZ_LN(nz_hash_parts)(x0, y1, z1, seed), fx, gy, gz);
    NZ_T a111 = NZ_LN(nz_gdot)(NZ_LN(nz_hash_parts)(x1, y1, z1, seed), gx, gy, gz);
    NZ_T b00 = NZ_LN(nz_lerp)(a000, a100, u), b10 = NZ_LN(nz_lerp)(a010, a110, u);
    NZ_T b01 = NZ_LN(nz_lerp)(a001, a101, u), b11 = NZ_LN(nz_lerp)(a011, a111, u);
    NZ_T c0 = NZ_LN(nz_lerp)(b00, b10, v), c1 = NZ_LN(nz_lerp)(b01, b11, v);
    return NZ_GRAD_SCALE * NZ_LN(nz_lerp)(c0, c1, w);
}

NZ_CALL NZ_T NZ_LN(nz_value)(NZ_T x, NZ_T y, NZ_T z, NZ_TU seed)
{
    NZ_T flx = NZ_LN(nz_floor)(x), fly = NZ_LN(nz_floor)(y), flz = NZ_LN(nz_floor)(z);
    NZ_TI cx = NZ_TO_I(flx), cy = NZ_TO_I(fly), cz = NZ_TO_I(flz);
    NZ_T u = NZ_LN(nz_fade)(x - flx), v = NZ_LN(nz_fade)(y - fly), w = NZ_LN(nz_fade)(z - flz);
    NZ_TU x0 = NZ_AS_U(cx) * NZ_PX, x1 = NZ_AS_U(cx + 1) * NZ_PX;
    NZ_TU y0 = NZ_AS_U(cy) * NZ_PY, y1 = NZ_AS_U(cy + 1) * NZ_PY;
    NZ_TU z0 = NZ_AS_U(cz) * NZ_PZ, z1 = NZ_AS_U(cz + 1) * NZ_PZ;
    NZ_T a000 = NZ_LN(nz_u01)(NZ_LN(nz_hash_parts)(x0, y0, z0, seed));
    NZ_T a100 = NZ_LN(nz_u01)(NZ_LN(nz_hash_parts)(x1, y0, z0, seed));
    NZ_T a010 = NZ_LN(nz_u01)(NZ_LN(nz_hash_parts)(x0, y1, z0, seed));
    NZ_T a110 = NZ_LN(nz_u01)(NZ_LN(nz_hash_parts)(x1, y1, z0, seed));
    NZ_T a001 = NZ_LN(nz_u01)(NZ_LN(nz_hash_parts)(x0, y0, z1, seed));
    NZ_T a101 = NZ_LN(nz_u01)(NZ_LN(nz_hash_parts)(x1, y0, z1, seed));
    NZ_T a011 = NZ_LN(nz_u01)(NZ_LN(nz_hash_parts)(x0, y1, z1, seed));
    NZ_T a111 = NZ_LN(nz_u01)(NZ_LN(nz_hash_parts)(x1, y1, z1, seed));
    NZ_T b00 = NZ_LN(nz_lerp)(a000, a100, u), b10 = NZ_LN(nz_lerp)(a010, a110, u);
    NZ_T b01 = NZ_LN(nz_lerp)(a001, a101, u), b11 = NZ_LN(nz_lerp)(a011, a111, u);
    NZ_T c0 = NZ_LN(nz_lerp)(b00, b10, v), c1 = NZ_LN(nz_lerp)(b01, b11, v);
    return 2.0f * NZ_LN(nz_lerp)(c0, c1, w) - 1.0f;
}

// }}}

// {{{ fractal sums

// sum_k 2^-(k+1) grad(2^k p + shift_k) / sum_k 2^-(k+1)
NZ_INLINE NZ_T NZ_LN(nz_fbm)(NZ_T x, NZ_T y, NZ_T z, int octaves, NZ_TU seed)
{
    NZ_T sum = 0.0f;
    float amp = 0.5f, norm = 0.0f;
    for (int k = 0; k < octaves; ++k) {
        sum = sum + amp * NZ_LN(nz_grad)(x, y, z, seed + (uint)k);
        norm = norm + amp;
        amp = amp * 0.5f;
        x = x * 2.0f + NZ_OCTAVE_SHIFT_X;
        y = y * 2.0f + NZ_OCTAVE_SHIFT_Y;
        z = z * 2.0f + NZ_OCTAVE_SHIFT_Z;
    }
    return sum / norm;
}

// The same with |grad| ("turbulence": creases at the zeros), in [0, 1), mean about 0.25.
NZ_INLINE NZ_T NZ_LN(nz_turb)(NZ_T x, NZ_T y, NZ_T z, int octaves, NZ_TU seed)
{
    NZ_T sum = 0.0f;
    float amp = 0.5f, norm = 0.0f;
    for (int k = 0; k < octaves; ++k) {
        sum = sum + amp * NZ_LN(nz_abs)(NZ_LN(nz_grad)(x, y, z, seed + (uint)k));
        norm = norm + amp;
        amp = amp * 0.5f;
        x = x * 2.0f + NZ_OCTAVE_SHIFT_X;
        y = y * 2.0f + NZ_OCTAVE_SHIFT_Y;
        z = z * 2.0f + NZ_OCTAVE_SHIFT_Z;
    }
    return sum / norm;
}

// }}}

#endif // NZ_GENERIC_BODY
