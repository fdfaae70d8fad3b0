// noise.cl -- deterministic 3-D lattice noise for the procedural materials.
//
// Provides (all pure functions of their arguments, no state, no doubles):
//   uint  nz_mix(uint h)                          32-bit integer finalizer (bijective)
//   uint  nz_hash3(int3 c, uint seed)             hash of a lattice point
//   float nz_u01(uint h)                          hash -> float in [0, 1), exact (24 bits)
//   float nz_value3(float3 p, uint seed)          value noise, range [-1, 1)
//   float nz_grad3 (float3 p, uint seed)          gradient (Perlin-style) noise, range about [-1, 1]
//   float nz_fbm3  (float3 p, int octaves, uint seed)   fractal sum of nz_grad3, |.| < 1
//   float nz_turb3 (float3 p, int octaves, uint seed)   fractal sum of |nz_grad3|, in [0, 1)
//   float nz_wave  (float x)                      smooth periodic wave, period 1, in [0, 1]
//   float nz_frac  (float x)                      x - floor(x)  (fract() with one argument
//                                                 does not exist in OpenCL C)
//
// Inputs: p is a point in noise space (one lattice cell per unit); seed selects an
// independent noise function; octaves is the number of fractal octaves (lacunarity 2,
// gain 1/2, octave k seeded with seed + k and its lattice shifted by NZ_OCTAVE_SHIFT so the
// octaves' lattices do not line up).
//
// Bit-for-bit reproducibility: lattice hashes are uint32 arithmetic (exact everywhere);
// the float parts use only +, -, *, floor and int conversion, written in a fixed order with
// floating-point contraction switched off (#pragma OPENCL FP_CONTRACT OFF), so that a
// float32 NumPy transcription (tests/reference/materials.py) gives the same bits.  The
// pragma is restored to DEFAULT at the end of the file so including code is unaffected.

#ifndef NOISE_CL
#define NOISE_CL

#pragma OPENCL FP_CONTRACT OFF

// {{{ hashing

// Odd multipliers used to fold a lattice point into one word before mixing.
#define NZ_PX 0x8da6b343u
#define NZ_PY 0xd8163841u
#define NZ_PZ 0xcb1ab31fu
#define NZ_SEED_MUL 0x9e3779b9u

// Scale of nz_grad3: raw values have std about 0.19 and |raw| rarely above 0.7, so the
// scaled noise has std about 0.29 and stays within about [-1, 1].
#define NZ_GRAD_SCALE 1.5f

// "lowbias32" finalizer (Chris Wellons): every input bit affects every output bit.
inline uint nz_mix(uint h)
{
    h ^= h >> 16;
    h *= 0x7feb352du;
    h ^= h >> 15;
    h *= 0x846ca68bu;
    h ^= h >> 16;
    return h;
}

// Hash from the three per-axis products, already multiplied by NZ_PX/PY/PZ.
inline uint nz_hash_parts(uint hx, uint hy, uint hz, uint seed)
{
    return nz_mix(hx ^ hy ^ hz ^ (seed * NZ_SEED_MUL));
}

inline uint nz_hash3(int3 c, uint seed)
{
    return nz_hash_parts((uint)c.x * NZ_PX, (uint)c.y * NZ_PY, (uint)c.z * NZ_PZ, seed);
}

// Top 24 bits of h as a float in [0, 1): exact (24-bit integer times a power of two).
inline float nz_u01(uint h)
{
    return (float)(h >> 8) * (1.0f / 16777216.0f);
}

// }}}

// {{{ small float helpers

inline float nz_frac(float x) { return x - floor(x); }

// Quintic fade 6t^5 - 15t^4 + 10t^3 (C2 continuous noise).
inline float nz_fade(float t) { return t * t * t * (t * (t * 6.0f - 15.0f) + 10.0f); }

inline float nz_lerp(float a, float b, float t) { return a + t * (b - a); }

// Gradient from 3x10 hash bits, each component in [-0.999, 0.999] (exact conversion).
inline float nz_gdot(uint h, float x, float y, float z)
{
    float gx = ((float)(h & 1023u) - 511.5f) * (1.0f / 512.0f);
    float gy = ((float)((h >> 10) & 1023u) - 511.5f) * (1.0f / 512.0f);
    float gz = ((float)((h >> 20) & 1023u) - 511.5f) * (1.0f / 512.0f);
    return gx * x + gy * y + gz * z;
}

// Smooth periodic wave with period 1: 0 at integers, 1 at half-integers, C1
// (a triangle wave passed through smoothstep's cubic; stands in for 0.5 - 0.5 cos(2 pi x)
// with no transcendental function, so NumPy matches it exactly).
inline float nz_wave(float x)
{
    float t = nz_frac(x);
    float tri = 1.0f - fabs(2.0f * t - 1.0f);
    return tri * tri * (3.0f - 2.0f * tri);
}

// }}}

// {{{ value and gradient noise

float nz_value3(float3 p, uint seed)
{
    float3 fl = floor(p);
    int3 c = convert_int3(fl);
    float3 f = p - fl;
    float u = nz_fade(f.x), v = nz_fade(f.y), w = nz_fade(f.z);
    uint x0 = (uint)c.x * NZ_PX, x1 = (uint)(c.x + 1) * NZ_PX;
    uint y0 = (uint)c.y * NZ_PY, y1 = (uint)(c.y + 1) * NZ_PY;
    uint z0 = (uint)c.z * NZ_PZ, z1 = (uint)(c.z + 1) * NZ_PZ;
    float a000 = nz_u01(nz_hash_parts(x0, y0, z0, seed));
    float a100 = nz_u01(nz_hash_parts(x1, y0, z0, seed));
    float a010 = nz_u01(nz_hash_parts(x0, y1, z0, seed));
    float a110 = nz_u01(nz_hash_parts(x1, y1, z0, seed));
    float a001 = nz_u01(nz_hash_parts(x0, y0, z1, seed));
    float a101 = nz_u01(nz_hash_parts(x1, y0, z1, seed));
    float a011 = nz_u01(nz_hash_parts(x0, y1, z1, seed));
    float a111 = nz_u01(nz_hash_parts(x1, y1, z1, seed));
    float b00 = nz_lerp(a000, a100, u), b10 = nz_lerp(a010, a110, u);
    float b01 = nz_lerp(a001, a101, u), b11 = nz_lerp(a011, a111, u);
    float c0 = nz_lerp(b00, b10, v), c1 = nz_lerp(b01, b11, v);
    return 2.0f * nz_lerp(c0, c1, w) - 1.0f;
}

float nz_grad3(float3 p, uint seed)
{
    float3 fl = floor(p);
    int3 c = convert_int3(fl);
    float3 f = p - fl;
    float fx1 = f.x - 1.0f, fy1 = f.y - 1.0f, fz1 = f.z - 1.0f;
    float u = nz_fade(f.x), v = nz_fade(f.y), w = nz_fade(f.z);
    uint x0 = (uint)c.x * NZ_PX, x1 = (uint)(c.x + 1) * NZ_PX;
    uint y0 = (uint)c.y * NZ_PY, y1 = (uint)(c.y + 1) * NZ_PY;
    uint z0 = (uint)c.z * NZ_PZ, z1 = (uint)(c.z + 1) * NZ_PZ;
    float a000 = nz_gdot(nz_hash_parts(x0, y0, z0, seed), f.x, f.y, f.z);
    float a100 = nz_gdot(nz_hash_parts(x1, y0, z0, seed), fx1, f.y, f.z);
    float a010 = nz_gdot(nz_hash_parts(x0, y1, z0, seed), f.x, fy1, f.z);
    float a110 = nz_gdot(nz_hash_parts(x1, y1, z0, seed), fx1, fy1, f.z);
    float a001 = nz_gdot(nz_hash_parts(x0, y0, z1, seed), f.x, f.y, fz1);
    float a101 = nz_gdot(nz_hash_parts(x1, y0, z1, seed), fx1, f.y, fz1);
    float a011 = nz_gdot(nz_hash_parts(x0, y1, z1, seed), f.x, fy1, fz1);
    float a111 = nz_gdot(nz_hash_parts(x1, y1, z1, seed), fx1, fy1, fz1);
    float b00 = nz_lerp(a000, a100, u), b10 = nz_lerp(a010, a110, u);
    float b01 = nz_lerp(a001, a101, u), b11 = nz_lerp(a011, a111, u);
    float c0 = nz_lerp(b00, b10, v), c1 = nz_lerp(b01, b11, v);
    return NZ_GRAD_SCALE * nz_lerp(c0, c1, w);
}

// }}}

// {{{ fractal sums

// Octave k samples the lattice at 2^k p + shift_k (shift_{k+1} = 2 shift_k + NZ_OCTAVE_SHIFT).
#define NZ_OCTAVE_SHIFT ((float3)(0.3125f, 0.1875f, 0.4375f))

// Sum_k 2^-(k+1) grad(2^k p), normalised by the sum of the weights: |fbm| < 1.
float nz_fbm3(float3 p, int octaves, uint seed)
{
    float sum = 0.0f, amp = 0.5f, norm = 0.0f;
    for (int k = 0; k < octaves; ++k) {
        sum = sum + amp * nz_grad3(p, seed + (uint)k);
        norm = norm + amp;
        amp = amp * 0.5f;
        p = p * 2.0f + NZ_OCTAVE_SHIFT;
    }
    return sum / norm;
}

// Same, with |grad|: in [0, 1), mean about 0.25 to 0.3 ("turbulence", creases at zeros).
float nz_turb3(float3 p, int octaves, uint seed)
{
    float sum = 0.0f, amp = 0.5f, norm = 0.0f;
    for (int k = 0; k < octaves; ++k) {
        sum = sum + amp * fabs(nz_grad3(p, seed + (uint)k));
        norm = norm + amp;
        amp = amp * 0.5f;
        p = p * 2.0f + NZ_OCTAVE_SHIFT;
    }
    return sum / norm;
}

// }}}

#pragma OPENCL FP_CONTRACT DEFAULT

#endif // NOISE_CL
