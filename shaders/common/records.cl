// records.cl -- float4 records (one per pixel) and lane types (common/lanes.cl).
//
// records_to_lanes(r, n, ..): the records r[0 .. n-1] (n <= LANES; lanes from n on repeat r[n-1], as
// at a row's end) as the lanes vectors of their x, y, z, w; records_to_lanes_s the same for every
// stride-th record (r[0], r[stride], ..). lanes_to_records(r, n, ..): back, lanes 0 .. n-1 only.
// Kept out of lanes.cl, which the ground truth's shaders include: a change here rebuilds no ground truth.
//
// A whole run (n = LANES) at LANES 8 under clang (PoCL) is a 4×8 transpose in registers by
// shuffles; lane by lane through unions (the other forms, and a row's last run) it is 32 scalar
// moves through memory each way.
//
// uint8u, ushort8u, uchar8u, float8u (LANES 8 under clang): vectors of element alignment (clang's
// ext_vector_type with `aligned`, as immintrin.h's unaligned types), for a whole run's loads and
// stores of other arrays: one vector access at any width instead of LANES scalar ones (update,
// resolve, rays).

#ifndef RECORDS_CL
#define RECORDS_CL

#include "common/lanes.cl"

#if LANES == 8 && defined(__clang__)
typedef uint __attribute__((ext_vector_type(8), aligned(4))) uint8u;
typedef ushort __attribute__((ext_vector_type(8), aligned(2))) ushort8u;
typedef uchar __attribute__((ext_vector_type(8), aligned(1))) uchar8u;
typedef float __attribute__((ext_vector_type(8), aligned(4))) float8u;

// A whole run's rgb as the 24 packed floats r0 g0 b0 r1 .. b7 at p (an (H, W, 3) image's row).
LANE_INLINE void rgb_run_store(__global float* p, float8 r, float8 g, float8 b) {
    __global float8u* o = (__global float8u*)p;
    o[0] = (float8)(r.s0, g.s0, b.s0, r.s1, g.s1, b.s1, r.s2, g.s2);
    o[1] = (float8)(b.s2, r.s3, g.s3, b.s3, r.s4, g.s4, b.s4, r.s5);
    o[2] = (float8)(g.s5, b.s5, r.s6, g.s6, b.s6, r.s7, g.s7, b.s7);
}
#endif

LANE_INLINE void records_to_lanes_s(__global const float4* r, int stride, int n, floatL* x, floatL* y, floatL* z,
                                    floatL* w) {
#if LANES == 8 && defined(__clang__)
#define SHUF __builtin_shufflevector
    if (n == LANES) {
        const int s = stride;
        float8 p01 = SHUF(r[0], r[s], 0, 1, 2, 3, 4, 5, 6, 7), p23 = SHUF(r[2 * s], r[3 * s], 0, 1, 2, 3, 4, 5, 6, 7);
        float8 p45 = SHUF(r[4 * s], r[5 * s], 0, 1, 2, 3, 4, 5, 6, 7);
        float8 p67 = SHUF(r[6 * s], r[7 * s], 0, 1, 2, 3, 4, 5, 6, 7);
        float8 t0 = SHUF(p01, p23, 0, 4, 8, 12, 1, 5, 9, 13), t1 = SHUF(p01, p23, 2, 6, 10, 14, 3, 7, 11, 15);
        float8 t2 = SHUF(p45, p67, 0, 4, 8, 12, 1, 5, 9, 13), t3 = SHUF(p45, p67, 2, 6, 10, 14, 3, 7, 11, 15);
        *x = SHUF(t0, t2, 0, 1, 2, 3, 8, 9, 10, 11);  // t0: x0-3 y0-3, t1: z0-3 w0-3; t2, t3: records 4-7
        *y = SHUF(t0, t2, 4, 5, 6, 7, 12, 13, 14, 15);
        *z = SHUF(t1, t3, 0, 1, 2, 3, 8, 9, 10, 11);
        *w = SHUF(t1, t3, 4, 5, 6, 7, 12, 13, 14, 15);
        return;
    }
#undef SHUF
#endif
    FL a, b, c, d;
#pragma unroll
    for (int l = 0; l < LANES; ++l) {
        float4 v = r[stride * (l < n ? l : n - 1)];
        a.s[l] = v.x; b.s[l] = v.y; c.s[l] = v.z; d.s[l] = v.w;
    }
    *x = a.v; *y = b.v; *z = c.v; *w = d.v;
}

LANE_INLINE void records_to_lanes(__global const float4* r, int n, floatL* x, floatL* y, floatL* z, floatL* w) {
    records_to_lanes_s(r, 1, n, x, y, z, w);
}

LANE_INLINE void lanes_to_records(__global float4* r, int n, floatL x, floatL y, floatL z, floatL w) {
#if LANES == 8 && defined(__clang__)
#define SHUF __builtin_shufflevector
    if (n == LANES) {
        float8 t0 = SHUF(x, y, 0, 1, 2, 3, 8, 9, 10, 11), t2 = SHUF(x, y, 4, 5, 6, 7, 12, 13, 14, 15);
        float8 t1 = SHUF(z, w, 0, 1, 2, 3, 8, 9, 10, 11), t3 = SHUF(z, w, 4, 5, 6, 7, 12, 13, 14, 15);
        float8 p01 = SHUF(t0, t1, 0, 4, 8, 12, 1, 5, 9, 13), p23 = SHUF(t0, t1, 2, 6, 10, 14, 3, 7, 11, 15);
        float8 p45 = SHUF(t2, t3, 0, 4, 8, 12, 1, 5, 9, 13), p67 = SHUF(t2, t3, 2, 6, 10, 14, 3, 7, 11, 15);
        r[0] = p01.lo; r[1] = p01.hi; r[2] = p23.lo; r[3] = p23.hi;
        r[4] = p45.lo; r[5] = p45.hi; r[6] = p67.lo; r[7] = p67.hi;
        return;
    }
#undef SHUF
#endif
    FL a, b, c, d;
    a.v = x; b.v = y; c.v = z; d.v = w;
#pragma unroll
    for (int l = 0; l < LANES; ++l) {
        if (l < n) r[l] = (float4)(a.s[l], b.s[l], c.s[l], d.s[l]);
    }
}

#endif  // RECORDS_CL
