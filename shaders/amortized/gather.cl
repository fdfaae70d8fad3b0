// Pass "gather": amortized supersampling steps 2 and 3 up to the blend (§5.1, eq. 13-19),
// the reprojection-failure mask that drives adaptive evaluation (§5.3), and the newest residual
// e_0 (§6.1, eq. 23).
//
// Resources (K = 4 subpixel buffers b_k, each at screen resolution, offset phi_k):
//   r_p_center, r_n_center  float4  DERIVED: the sample's surface at x_q + g_t (the frame's one ray);
//                                   else the surface cast at the pixel center x_c = p + 0.5
//                                   (pass "surface" layout: p.w = object or -1, n.w = depth_view)
//   r_p_quad,  r_n_quad     float4  without DERIVED: the surface cast at x_q = x_c + phi_i(t)
//   r_sample                float4  the new sample s_t at x_q + g_t (step 1)
//   r_frames                float4  frame records: [0] frame t, [1] frame t-1, [2 + k] frame tau_k
//                                   (the frame buffer k was last written), FRAME_STRIDE rows each
//   r_lanes                 float4  the four buffers' frames as SIMD lanes (lane k = buffer k):
//                                   rows 0..3 fx, fy, cx, cy; then per object 12 rows, the
//                                   3×4 object->camera map of frame tau_k (row-major entries)
//   r_buffers               half4   b_0..b_3 planes (rgb estimate, a = depth_view at tau_k); RELIGHT:
//                                   albedo for rgb, then the 4 packed normal + ks planes (NRM_PLANES)
//   r_n_prev                uchar   N_{t-1} (effective number of samples, 0 = none) at frame t-1
//   rw_b_tilde              float4  b~(x_q): rgb, w = sum of tent weights of valid buffers (eq. 16/18)
//   rw_f_tilde              float4  f~(x_c) numerator: rgb = sum w_k b_k(.), w = sum w_k (eq. 20)
//   rw_fail                 uchar   bit k set: buffer k fails to reproject x_c (frustum or depth)
//   rw_aux                  float4  (v_x, v_y) fractional velocity, N_{t-1}[pi_{t-1}(p)], depth_view
//                                   at x_q (what "update" stores with b_i; 0 = background)
//   rw_residual_ring        char4   e_k ring (DYNAMIC only): slot t%4 <- s_t - b~ (8 bits, eq. 23)
// Parameters: width, height, i = i(t), depth_tol, has_buffer (bit k: b_k written at least once).
// Global size (ceil(width / 8), height): one work-item does 8 consecutive pixels of a row.
//
// DERIVED (points = derived, the default): x_c and x_q are put on the sample's tangent plane, its
// point and shading normal at frame t, by intersecting the rays through them (plane_point). The
// paper rasterizes once, at the jittered position, and offsets the interpolated reprojection
// coordinates (§5.1: "the vertex shader computes the reprojection coordinates"); this is the
// same first-order step, exact where the surface is flat over that half pixel. Where another
// surface lies at x_c (silhouettes) it extends the sample's: the depth test then fails against the
// buffers and §5.3's adaptive samples, real rays, take over. It saves two of three ray casts.
//
// Why 8 pixels per work-item: on PoCL the work-group loop does not vectorize code like this, so
// everything runs as explicit float8 SIMD over 8 pixels of a row. When all 8 see one object (the
// common case) the whole per-pixel setup does (derivation, tangents, the four buffers' Jacobians
// and footprints, the reprojection into t-1): the object's matrices are then scalars. Otherwise
// (object edges, background) the setup goes pixel by pixel with the four buffers as float4 lanes.
// The per-buffer steps (reproject, tent weights, eq. 18-19 fetch positions, texel addressing, the
// bilinear blend as rgb and depth float8 planes) are float8 either way; only the texel reads (one
// 64-bit word per texel) are per pixel. Avoided because they are library calls on PoCL: scalar
// math built-ins, dot(), vload*/vstore*/vload_half* (private arrays are unions, halves are
// converted by halves_to_float8), per-lane loops to build lane masks (mask_bits8). Lanes past the
// row's end compute on the last pixel and are not stored. A reconstruction whose live lanes all
// fetch exactly on a texel (r <= 1/2: step 2 without zoom) reads one texel instead of four.
// Both setup paths are held to the float64 reference (tests/test_amortized_reference.py).

#include "common/frame.cl"
#include "common/fetch.cl"
#ifdef RELIGHT
#include "materials.cl"
#endif
#include "common/simd8.cl"

#define K 4

inline float4 abs4(float4 x) { return x < 0.0f ? -x : x; }
inline float4 min4(float4 a, float4 b) { return a < b ? a : b; }
inline float4 max4(float4 a, float4 b) { return a > b ? a : b; }
inline float4 clamp4(float4 x, float lo, float hi) { return min4(max4(x, (float4)(lo)), (float4)(hi)); }

// Lane masks (int8, -1 = on) and their bits (bit j = lane j), with vector operations: the
// element-by-element loops these replace cost ~8 scalar operations per mask per reconstruction.
#define LANE_BITS ((int8)(1, 2, 4, 8, 16, 32, 64, 128))
FM_INLINE uint mask_bits8(int8 m) {
    int8 b = m & LANE_BITS;
    int4 c = b.lo | b.hi;
    int2 d = c.lo | c.hi;
    return (uint)(d.x | d.y);
}
FM_INLINE int8 bits_mask8(uint bits) { return ((int8)((int)bits) & LANE_BITS) != 0; }

typedef struct { float4 x, y, z; } Lanes3;
// 8 lanes as a vector or element by element (vload8/vstore8 on private arrays are library calls on PoCL).
typedef union { float4 v; float s[4]; } F4;

// RELIGHT's second plane of each buffer (normal + ks) packed in 48 bits: a uint (x, y in 12 bits
// each, z's low 8) and a ushort (z's high 4, ks in 12). x, y, z are the mean normal's components as
// q = rint(2047 c) + 2048, ks as rint(4095 ks) (update.cl pack_normal); 12 bits hold what a half
// holds at |c| >= 1/2 (a step of 2^-11).
#define NRM_SN (1.0f / 2047.0f)
#define NRM_KS (1.0f / 4095.0f)
FM_INLINE void nrm_decode8(uint8 lo, uint8 hi, float8* v) {
    v[0] = convert_float8(convert_int8(lo & 0xfffu) - 2048) * NRM_SN;
    v[1] = convert_float8(convert_int8((lo >> 12) & 0xfffu) - 2048) * NRM_SN;
    v[2] = convert_float8(convert_int8((lo >> 24) | ((hi & 0xfu) << 8)) - 2048) * NRM_SN;
    v[3] = convert_float8(convert_int8(hi >> 4)) * NRM_KS;
}
FM_INLINE float4 nrm_decode1(uint lo, uint hi) {
    return (float4)((float)((int)(lo & 0xfffu) - 2048) * NRM_SN, (float)((int)((lo >> 12) & 0xfffu) - 2048) * NRM_SN,
                    (float)((int)((lo >> 24) | ((hi & 0xfu) << 8)) - 2048) * NRM_SN, (float)(int)(hi >> 4) * NRM_KS);
}

inline Lanes3 lanes_affine(__global const float4* C, float3 p) {
    Lanes3 r;
    r.x = C[0] * p.x + C[1] * p.y + C[2] * p.z + C[3];
    r.y = C[4] * p.x + C[5] * p.y + C[6] * p.z + C[7];
    r.z = C[8] * p.x + C[9] * p.y + C[10] * p.z + C[11];
    return r;
}

inline Lanes3 lanes_linear(__global const float4* C, float3 v) {
    Lanes3 r;
    r.x = C[0] * v.x + C[1] * v.y + C[2] * v.z;
    r.y = C[4] * v.x + C[5] * v.y + C[6] * v.z;
    r.z = C[8] * v.x + C[9] * v.y + C[10] * v.z;
    return r;
}

inline float4 inv_depth4(float4 z) { return (z > 1e-20f || z < -1e-20f) ? 1.0f / z : (float4)(0.0f); }
FM_INLINE float8 inv_depth8(float8 z) { return (z > 1e-20f || z < -1e-20f) ? 1.0f / z : (float8)(0.0f); }
// eq. 13 along one axis with the reciprocal radius (one division per reconstruction, not four),
// for d >= 0 (the callers' d are f and 1 - f, f in [0, 1]): |d| = d, and 1 - d/r <= 1 needs no
// upper clamp; the same bits as clamp(1 - |d|/r, 0, 1) in two fewer operations.
FM_INLINE float8 tent8(float8 d, float8 inv_r) { return max8(1.0f - d * inv_r, (float8)(0.0f)); }

inline float4 footprint_radius4(float4 j00, float4 j01, float4 j10, float4 j11) {
    return clamp4(0.5f * max4(abs4(j00) + abs4(j01), abs4(j10) + abs4(j11)), 1e-3f, 64.0f);
}

// Exact half -> float of 8 halves at once (vload_half4 is a library call on PoCL): the half's
// exponent and mantissa shifted into a float's and rebiased by 2^112 (exact, denormals included),
// Inf/NaN kept, sign copied.
FM_INLINE float8 halves_to_float8(uint8 u) {
    uint8 em = (u & 0x7fffu) << 13;
    uint8 fb = as_uint8(as_float8(em) * 0x1p112f);
    fb = (u & 0x7c00u) == 0x7c00u ? (em | 0x7f800000u) : fb;
    return as_float8(fb | ((u & 0x8000u) << 16));
}

FM_INLINE float4 halves_to_float4(uint4 u) {  // halves_to_float8 for 4 halves
    uint4 em = (u & 0x7fffu) << 13;
    uint4 fb = as_uint4(as_float4(em) * 0x1p112f);
    fb = (u & 0x7c00u) == 0x7c00u ? (em | 0x7f800000u) : fb;
    return as_float4(fb | ((u & 0x8000u) << 16));
}

#define SCATTER4(arr, j, v) do { (arr)[0].s[(j)] = (v).s0; (arr)[1].s[(j)] = (v).s1; \
    (arr)[2].s[(j)] = (v).s2; (arr)[3].s[(j)] = (v).s3; } while (0)

// phi_k (SPEC §11): phi_x = -1/4 for k even, +1/4 for k odd; phi_y = -1/4 for k < 2, +1/4 for k >= 2.
// The values come from PHI in workbench/engine/alpha_table.py as -D PHI_X0..3, PHI_Y0..3.
FM_INLINE float phi_x(int k) { return k == 0 ? PHI_X0 : k == 1 ? PHI_X1 : k == 2 ? PHI_X2 : PHI_X3; }
FM_INLINE float phi_y(int k) { return k == 0 ? PHI_Y0 : k == 1 ? PHI_Y1 : k == 2 ? PHI_Y2 : PHI_Y3; }

// The bilinear blend of texels a (x0, y0), b (x1, y0), c (x0, y1), d (x1, y1), and the smallest
// depth among the texels of nonzero weight (bilinear_half4_min_depth's, fetch.cl).
FM_INLINE float8 bilinear8(float8 a, float8 b, float8 c, float8 d, float8 fx, float8 fy) {
    float8 top = a + (b - a) * fx, bottom = c + (d - c) * fx;
    return top + (bottom - top) * fy;
}
FM_INLINE float8 min_depth8(float8 a, float8 b, float8 c, float8 d, float8 fx, float8 fy) {
    float8 md = a;
    md = fx > 0.0f ? min8(md, b) : md;
    md = fy > 0.0f ? min8(md, c) : md;
    return (fx > 0.0f && fy > 0.0f) ? min8(md, d) : md;
}

// Reprojection of 8 points (camera-space X, Y, Z of frame tau_k) into buffer k: eq. 14 in texel
// space, u = pi_{tau_k}(x) - phi_k - 1/2, the tent weights of radius R on the 2×2 nearest texels
// (eq. 17), and the one bilinear fetch that equals their 16-tap sum (eq. 18, 19 with SPEC §11):
// o_k = ((w10 + w11) / w_k, (w01 + w11) / w_k). The tent is separable, so these are
// (wx1 / (wx0 + wx1), wy1 / (wy0 + wy1)) and w_k = (wx0 + wx1)(wy0 + wy1).
// Lanes in lanes_on (bit j) that pass the frustum and depth tests add w_k b_k(.) to lane j of
// acc (r, g, b, w planes, and with RELIGHT the second plane's four channels in acc[4..7]), or,
// given a lighting context `lc` (RELIGHT, step 3), w_k L_t(b_k(.)): the buffer's static layer
// lit at frame t (relight8);
// returns the bits of the lanes that passed. The fetch is bilinear_half4_min_depth (fetch.cl):
// the depth test uses the interpolated depth, and a zero-depth texel of nonzero weight fails.
// Both planes of a buffer (RELIGHT: NPLANES = 2) are read with the same addressing. NATIVE (shading =
// native, §6's alternative): the buffers hold the albedo alone (one plane) and step 3 lights it with
// the frame's own sample's normal and ks, the dynamic layer at native resolution.
#if defined(RELIGHT) && !defined(NATIVE)
#define NPLANES 2
#else
#define NPLANES 1
#endif
// Buffer k's packed normal plane: K half4 planes, then K uint planes, then K ushort planes.
#define NRM_PLANES(k) \
    __global const uint* nlo = (__global const uint*)(r_buffers + (size_t)K * npx * 4) + (size_t)(k) * npx; \
    __global const ushort* nhi = (__global const ushort*)(r_buffers + (size_t)K * npx * 6) + (size_t)(k) * npx
#ifdef RELIGHT
typedef struct {
    float8 px, py, pz;  // world position at x_c, frame t
    float8 inv[9];      // world->object rows of the pixel's object (the normal's map, frame.cl normal_to_world)
    float8 flip;        // +1 / -1: light the side the camera sees (as pass "shade")
    float8 shininess;   // the material's exponent (MaterialInfo.shininess)
    float8 l[3], h[3];   // unit vectors to the light and halfway to the eye at x_c (the same for all K)
    float3 eye, light, light_color;
    float ambient;
#ifdef NATIVE
    float8 sample_n[4];  // the frame's sample: bumped object-space normal, ks (native resolution)
#endif
#ifdef MT_USER_LIGHTING
    int8 kind, off;                // the pixel's material and its parameters' offset in prm
    __global const float* prm;
#endif
} LightCtx;
FM_INLINE void relight8(const LightCtx* c, const float8* v, float8* rgb, uint ok);
#else
typedef int LightCtx;
#endif

FM_INLINE uint finish_reconstruct8(int8 on, uint live, float8 md, float8* v, float8 Z, float8 w, float depth_tol,
                                   float8* acc, const LightCtx* lc);

FM_INLINE uint reconstruct8(int k, float8 X, float8 Y, float8 Z, float8 R, int lanes_on,
                         __global const float4* intr, int width, int height,
                         __global const half* r_buffers, int npx, float depth_tol, float8* acc,
                         const LightCtx* lc) {
    const float phx = phi_x(k), phy = phi_y(k);
    __global const float* in = (__global const float*)intr;
    float8 iz = inv_depth8(Z);
    float8 sx = in[0 + k] * X * iz + in[8 + k];
    float8 sy = in[4 + k] * Y * iz + in[12 + k];
    int8 inside = Z > 1e-6f && sx >= 0.0f && sy >= 0.0f && sx < (float)width && sy < (float)height;
    float8 ux = sx - phx - 0.5f, uy = sy - phy - 0.5f;
    float8 qx = floor8(ux), qy = floor8(uy);
    float8 fx = ux - qx, fy = uy - qy;
    float8 inv_r = 1.0f / R;
    float8 wx0 = tent8(fx, inv_r), wx1 = tent8(1.0f - fx, inv_r);
    float8 wy0 = tent8(fy, inv_r), wy1 = tent8(1.0f - fy, inv_r);
    float8 wxs = wx0 + wx1, wys = wy0 + wy1;
    float8 w = wxs * wys;
    float8 pos_x = qx + (wxs > 0.0f ? wx1 / wxs : (float8)(0.0f));
    float8 pos_y = qy + (wys > 0.0f ? wy1 / wys : (float8)(0.0f));
    // bilinear_half4_min_depth's addressing, for the 8 pixels at once
    // floor(pos) is q or q + 1: pos = q + o rounded with o in [0, 1], and q + 1 is exact.
    float8 bqx = pos_x >= qx + 1.0f ? qx + 1.0f : qx, bqy = pos_y >= qy + 1.0f ? qy + 1.0f : qy;
    float8 bfx = pos_x - bqx, bfy = pos_y - bqy;
    int8 ix = convert_int8(bqx), iy = convert_int8(bqy);
    int8 x0 = iclamp8(ix, 0, width - 1), x1 = iclamp8(ix + 1, 0, width - 1);
    int8 y0 = iclamp8(iy, 0, height - 1) * width, y1 = iclamp8(iy + 1, 0, height - 1) * width;
    int8 on = inside & (w > 0.0f);
    uint live = mask_bits8(on) & (uint)lanes_on;
    if (live == 0u) return 0u;  // no lane to fetch (background, off-screen, zero-weight tents)
    I8 i00, i01, i10, i11;
    i00.v = y0 + x0; i01.v = y0 + x1; i10.v = y1 + x0; i11.v = y1 + x1;
    // The 2×2 texels of the 8 pixels, one 64-bit word (4 halves) each; indices are clamped, so
    // every lane reads (lanes off are masked below).
    UL8 ta, tb, tc, td;
    float8 v[4 * NPLANES], md;
    // Nearest sampling: with r <= 1/2 one of each pair of tent weights is 0 (paper §5.1: under
    // panning each buffer "effectively undergoes nearest-sampling"), so o_k is 0 or 1 and the
    // bilinear fetch lands on a texel (bfx = bfy = 0). When it does for every live lane, texel a
    // alone gives the same bits (a + (b - a) * 0 = a, and the min depth is a's): one load and
    // one half conversion per channel instead of four. Step 2 (r = r_k, ~1/2 without zoom) takes
    // this path almost always; step 3 (2 r_k) almost never.
    uint exact = mask_bits8((bfx == 0.0f) & (bfy == 0.0f));
    if ((exact & live) == live) {
        int a0 = i00.s[0];
        int contiguous = mask_bits8(i00.v == a0 + (int8)(0, 1, 2, 3, 4, 5, 6, 7)) == 0xFFu;
        {
            __global const ulong* ub = (__global const ulong*)(r_buffers + (size_t)k * npx * 4);
            if (contiguous) {
#pragma unroll
                for (int j = 0; j < NL; ++j) ta.s[j] = ub[a0 + j];
            } else {
#pragma unroll
                for (int j = 0; j < NL; ++j) ta.s[j] = ub[i00.s[j]];
            }
#pragma unroll
            for (int c = 0; c < 4; ++c)
                v[c] = halves_to_float8(convert_uint8((ta.v >> (ulong)(16 * c)) & 0xffffUL));
        }
#if NPLANES == 2
        {
            NRM_PLANES(k);
            U8 lo, hi;
            if (contiguous) {
#pragma unroll
                for (int j = 0; j < NL; ++j) { lo.s[j] = nlo[a0 + j]; hi.s[j] = nhi[a0 + j]; }
            } else {
#pragma unroll
                for (int j = 0; j < NL; ++j) { lo.s[j] = nlo[i00.s[j]]; hi.s[j] = nhi[i00.s[j]]; }
            }
            nrm_decode8(lo.v, hi.v, v + 4);
        }
#endif
        md = v[3];
        return finish_reconstruct8(on, live, md, v, Z, w, depth_tol, acc, lc);
    }
    // Neighbouring texels: when the 8 pixels' 2×2 blocks are side by side on two rows (a pan:
    // every lane reprojects by the same offset), texel b of lane j is texel a of lane j + 1. The
    // 8 + 1 texels of each row are then read once (18 loads, not 32) and converted once: b and d
    // are a and c shifted by a lane, the ninth texel appended (8 conversions, not 16).
    const int8 lane = (int8)(0, 1, 2, 3, 4, 5, 6, 7);
    int b0 = i00.s[0], b1 = i10.s[0];
    int8 side = (i00.v == b0 + lane) & (i01.v == b0 + 1 + lane) & (i10.v == b1 + lane) & (i11.v == b1 + 1 + lane);
    if (mask_bits8(side) == 0xFFu) {
        {
            __global const ulong* ub = (__global const ulong*)(r_buffers + (size_t)k * npx * 4);
#pragma unroll
            for (int j = 0; j < NL; ++j) { ta.s[j] = ub[b0 + j]; tc.s[j] = ub[b1 + j]; }
            F4 e0, e1;
            e0.v = halves_to_float4(convert_uint4((ulong4)(ub[b0 + NL]) >> (ulong4)(0, 16, 32, 48) & 0xffffUL));
            e1.v = halves_to_float4(convert_uint4((ulong4)(ub[b1 + NL]) >> (ulong4)(0, 16, 32, 48) & 0xffffUL));
#pragma unroll
            for (int c = 0; c < 4; ++c) {
                float8 a = halves_to_float8(convert_uint8((ta.v >> (ulong)(16 * c)) & 0xffffUL));
                float8 cc = halves_to_float8(convert_uint8((tc.v >> (ulong)(16 * c)) & 0xffffUL));
                float8 b = (float8)(a.s1, a.s2, a.s3, a.s4, a.s5, a.s6, a.s7, e0.s[c]);
                float8 d = (float8)(cc.s1, cc.s2, cc.s3, cc.s4, cc.s5, cc.s6, cc.s7, e1.s[c]);
                v[c] = bilinear8(a, b, cc, d, bfx, bfy);
                if (c == 3) md = min_depth8(a, b, cc, d, bfx, bfy);
            }
        }
#if NPLANES == 2
        {
            NRM_PLANES(k);
            U8 la, ha, lc_, hc;
#pragma unroll
            for (int j = 0; j < NL; ++j) {
                la.s[j] = nlo[b0 + j]; ha.s[j] = nhi[b0 + j]; lc_.s[j] = nlo[b1 + j]; hc.s[j] = nhi[b1 + j];
            }
            F4 e0, e1;
            e0.v = nrm_decode1(nlo[b0 + NL], nhi[b0 + NL]);
            e1.v = nrm_decode1(nlo[b1 + NL], nhi[b1 + NL]);
            float8 a[4], cc[4];
            nrm_decode8(la.v, ha.v, a);
            nrm_decode8(lc_.v, hc.v, cc);
#pragma unroll
            for (int c = 0; c < 4; ++c) {
                float8 b = (float8)(a[c].s1, a[c].s2, a[c].s3, a[c].s4, a[c].s5, a[c].s6, a[c].s7, e0.s[c]);
                float8 d = (float8)(cc[c].s1, cc[c].s2, cc[c].s3, cc[c].s4, cc[c].s5, cc[c].s6, cc[c].s7, e1.s[c]);
                v[4 + c] = bilinear8(a[c], b, cc[c], d, bfx, bfy);
            }
        }
#endif
        return finish_reconstruct8(on, live, md, v, Z, w, depth_tol, acc, lc);
    }
    {
        __global const ulong* ub = (__global const ulong*)(r_buffers + (size_t)k * npx * 4);
#pragma unroll
        for (int j = 0; j < NL; ++j) {
            ta.s[j] = ub[i00.s[j]]; tb.s[j] = ub[i01.s[j]]; tc.s[j] = ub[i10.s[j]]; td.s[j] = ub[i11.s[j]];
        }
#pragma unroll
        for (int c = 0; c < 4; ++c) {
            float8 a = halves_to_float8(convert_uint8((ta.v >> (ulong)(16 * c)) & 0xffffUL));
            float8 b = halves_to_float8(convert_uint8((tb.v >> (ulong)(16 * c)) & 0xffffUL));
            float8 cc = halves_to_float8(convert_uint8((tc.v >> (ulong)(16 * c)) & 0xffffUL));
            float8 d = halves_to_float8(convert_uint8((td.v >> (ulong)(16 * c)) & 0xffffUL));
            v[c] = bilinear8(a, b, cc, d, bfx, bfy);
            if (c == 3) md = min_depth8(a, b, cc, d, bfx, bfy);
        }
    }
#if NPLANES == 2
    {
        NRM_PLANES(k);
        U8 l0, h0, l1, h1, l2, h2, l3, h3;
#pragma unroll
        for (int j = 0; j < NL; ++j) {
            l0.s[j] = nlo[i00.s[j]]; h0.s[j] = nhi[i00.s[j]]; l1.s[j] = nlo[i01.s[j]]; h1.s[j] = nhi[i01.s[j]];
            l2.s[j] = nlo[i10.s[j]]; h2.s[j] = nhi[i10.s[j]]; l3.s[j] = nlo[i11.s[j]]; h3.s[j] = nhi[i11.s[j]];
        }
        float8 a[4], b[4], cc[4], d[4];
        nrm_decode8(l0.v, h0.v, a); nrm_decode8(l1.v, h1.v, b); nrm_decode8(l2.v, h2.v, cc); nrm_decode8(l3.v, h3.v, d);
#pragma unroll
        for (int c = 0; c < 4; ++c) v[4 + c] = bilinear8(a[c], b[c], cc[c], d[c], bfx, bfy);
    }
#endif
    return finish_reconstruct8(on, live, md, v, Z, w, depth_tol, acc, lc);
}

// The depth and frustum verdict of reconstruct8's lanes and their accumulation into acc.
FM_INLINE uint finish_reconstruct8(int8 on, uint live, float8 md, float8* v, float8 Z, float8 w, float depth_tol,
                                   float8* acc, const LightCtx* lc) {
    int8 pass = on & (md > 0.0f) & (abs8(Z - v[3]) <= depth_tol * abs8(Z));
    uint ok = mask_bits8(pass) & live;
    if (ok == 0u) return 0u;
    int8 okv = bits_mask8(ok);
    float8 c0 = v[0], c1 = v[1], c2 = v[2];
#ifdef RELIGHT
    if (lc) {  // step 3 with the static layer: the buffer's reconstruction lit at frame t
        float8 rgb[3];
#ifdef NATIVE
        float8 vn[8] = {v[0], v[1], v[2], v[3], lc->sample_n[0], lc->sample_n[1], lc->sample_n[2], lc->sample_n[3]};
        relight8(lc, vn, rgb, ok);
#else
        relight8(lc, v, rgb, ok);
#endif
        c0 = rgb[0]; c1 = rgb[1]; c2 = rgb[2];
    } else {
#if NPLANES == 2
#pragma unroll
        for (int c = 4; c < 8; ++c) acc[c] = okv ? acc[c] + w * v[c] : acc[c];
#endif
    }
#endif
    acc[0] = okv ? acc[0] + w * c0 : acc[0];
    acc[1] = okv ? acc[1] + w * c1 : acc[1];
    acc[2] = okv ? acc[2] + w * c2 : acc[2];
    acc[3] = okv ? acc[3] + w : acc[3];
    return ok;
}

#ifdef RELIGHT
// materials.cl lighting_lanes split in two, in its order of operations (contraction off, as
// there): the light and half vectors of the pixel, once for the K buffers (light_dirs8), then
// each buffer's Blinn-Phong with them (lit8). The same bits as lighting_x8.
#pragma OPENCL FP_CONTRACT OFF
FM_INLINE void light_dirs8(float8 px, float8 py, float8 pz, float3 eye, float3 light_pos, float8* l, float8* h) {
    float8 lx = light_pos.x - px, ly = light_pos.y - py, lz = light_pos.z - pz;
    float8 rl = nz_rsqrt_x8(lx * lx + ly * ly + lz * lz);
    lx = lx * rl; ly = ly * rl; lz = lz * rl;
    float8 vx = eye.x - px, vy = eye.y - py, vz = eye.z - pz;
    float8 rv = nz_rsqrt_x8(vx * vx + vy * vy + vz * vz);
    vx = vx * rv; vy = vy * rv; vz = vz * rv;
    float8 hx = lx + vx, hy = ly + vy, hz = lz + vz;
    float8 rh = nz_rsqrt_x8(hx * hx + hy * hy + hz * hz);
    l[0] = lx; l[1] = ly; l[2] = lz;
    h[0] = hx * rh; h[1] = hy * rh; h[2] = hz * rh;
}
FM_INLINE void lit8(const Material_x8* m, float8 nwx, float8 nwy, float8 nwz, const float8* l, const float8* h,
                    float3 light_color, float ambient, float8* rgb) {
    float8 ndl = nwx * l[0] + nwy * l[1] + nwz * l[2];
    float8 ndh = nwx * h[0] + nwy * h[1] + nwz * h[2];
    float8 spec = (float8)(0.0f);
    if (mask_bits8(ndl > 0.0f))  // (no lane lit from the front: spec is 0, no pow)
        spec = ndl > 0.0f ? m->ks * nz_pow_x8(ndh, m->shininess) : (float8)(0.0f);
    float8 diff = nz_max_x8(ndl, (float8)(0.0f));
    rgb[0] = nz_clamp01_x8(m->ar * ambient + light_color.x * (m->ar * diff + spec));
    rgb[1] = nz_clamp01_x8(m->ag * ambient + light_color.y * (m->ag * diff + spec));
    rgb[2] = nz_clamp01_x8(m->ab * ambient + light_color.z * (m->ab * diff + spec));
}
// The world point of 8 object-space points of one object (g_affine3's order: rows m[0..2]).
FM_INLINE void affine8(__global const float4* m, float8 x, float8 y, float8 z, float8* wx, float8* wy, float8* wz) {
    *wx = m[0].x * x + m[0].y * y + m[0].z * z + m[0].w * 1.0f;
    *wy = m[1].x * x + m[1].y * y + m[1].z * z + m[1].w * 1.0f;
    *wz = m[2].x * x + m[2].y * y + m[2].z * z + m[2].w * 1.0f;
}
#pragma OPENCL FP_CONTRACT ON

// L_t of a buffer's reconstructed static layer v (v[0..2] albedo, v[4..6] the mean of the bumped
// object-space unit normals, v[7] ks; eq. 12 averages them like colours): pass "shade"'s lighting
// at frame t. The mean of spread normals is shorter than 1; Toksvig (1994) widens the lobe to
// s' = s f, f = |n| / (|n| + s (1 - |n|)), and scales its peak by (1 + s') / (1 + s), the ratio of
// the lobes' normalizations, so that averaged bumps do not sharpen the highlight.
FM_INLINE void relight8(const LightCtx* c, const float8* v, float8* rgb, uint ok) {
    float8 nx = v[4], ny = v[5], nz = v[6];
    float8 wx = c->inv[0] * nx + c->inv[3] * ny + c->inv[6] * nz;
    float8 wy = c->inv[1] * nx + c->inv[4] * ny + c->inv[7] * nz;
    float8 wz = c->inv[2] * nx + c->inv[5] * ny + c->inv[8] * nz;
    float8 rw = nz_rsqrt_x8(max8(wx * wx + wy * wy + wz * wz, (float8)(1e-30f))) * c->flip;
    wx *= rw; wy *= rw; wz *= rw;
    float8 len = min8(nz_sqrt_x8(max8(nx * nx + ny * ny + nz * nz, (float8)(1e-30f))), (float8)(1.0f));
    float8 s0 = c->shininess;
    float8 f = len / max8(len + s0 * (1.0f - len), (float8)(1e-6f));
    Material_x8 m;
    m.ar = v[0]; m.ag = v[1]; m.ab = v[2];
    m.nx = nx; m.ny = ny; m.nz = nz;  // (unused by the lighting)
    m.shininess = s0 * f;
    m.ks = v[7] * (1.0f + m.shininess) / (1.0f + s0);
    lit8(&m, wx, wy, wz, c->l, c->h, c->light_color, c->ambient, rgb);
#ifdef MT_USER_LIGHTING
    // A user lighting's lanes (ok: the lanes that passed): the same m, its normal made unit.
    float8 rn = nz_rsqrt_x8(max8(nx * nx + ny * ny + nz * nz, (float8)(1e-30f)));
    m.nx = nx * rn; m.ny = ny * rn; m.nz = nz * rn;
    mt_user_lighting_x8(c->kind, &m, wx, wy, wz, c->px, c->py, c->pz, c->eye, c->light, c->light_color, c->ambient,
                        c->prm, c->off, ok, &rgb[0], &rgb[1], &rgb[2]);
#endif
}
#endif

// {{{ frame.cl's per-pixel transforms with dot() written out (dot is a library call on PoCL),
// in the same order of operations: the same bits.

#pragma OPENCL FP_CONTRACT OFF
FM_INLINE float g_dot3(float3 a, float3 b) { return a.x * b.x + a.y * b.y + a.z * b.z; }
FM_INLINE float g_dot4(float4 a, float4 b) { return a.x * b.x + a.y * b.y + a.z * b.z + a.w * b.w; }
FM_INLINE float8 g_dot8(float8 ax, float8 ay, float8 az, float8 bx, float8 by, float8 bz) {
    return ax * bx + ay * by + az * bz;
}
#pragma OPENCL FP_CONTRACT ON

FM_INLINE float3 g_affine3(__global const float4* m, float3 p) {
    float4 ph = (float4)(p, 1.0f);
    return (float3)(g_dot4(m[0], ph), g_dot4(m[1], ph), g_dot4(m[2], ph));
}
FM_INLINE float3 g_linear3(__global const float4* m, float3 v) {
    return (float3)(g_dot3(m[0].xyz, v), g_dot3(m[1].xyz, v), g_dot3(m[2].xyz, v));
}
FM_INLINE void g_surface_tangents(__global const float4* fr_now, int o, float3 p_obj, float3 n_obj,
                                  float2 px_now, float3* t_x, float3* t_y) {
    float3 pw = g_affine3(fr_now + FR_OBJ + FR_OBJ_STRIDE * o, p_obj);
    __global const float4* inv = fr_now + FR_OBJ + FR_OBJ_STRIDE * o + 3;
    float3 nw = normalize(inv[0].xyz * n_obj.x + inv[1].xyz * n_obj.y + inv[2].xyz * n_obj.z);
    float4 k = fr_now[FR_INTR];
    float a = (px_now.x - k.z) / k.x, b = (px_now.y - k.w) / k.y;
    float3 d = fr_now[FR_CAM + 0].xyz * a + fr_now[FR_CAM + 1].xyz * b + fr_now[FR_CAM + 2].xyz;
    float3 rel = pw - fr_now[FR_EYE].xyz;
    float3 ddx = fr_now[FR_CAM + 0].xyz / k.x, ddy = fr_now[FR_CAM + 1].xyz / k.y;
    float3 dpx, dpy;
    SURFACE_TANGENTS(float, g_dot3, nw, d, rel, ddx, ddy, dpx, dpy);
    *t_x = g_linear3(inv, dpx);
    *t_y = g_linear3(inv, dpy);
}

// }}}

// {{{ the pixel and quadrant centers from the sample (points = derived, §5.1)

// DEPTH_MAX (-D, workbench/engine/render.py): the largest half float; the buffers keep depth in half precision.

// The point of the sample's tangent plane (through pw, unit normal nw, h = nw.(pw - eye)) on the
// ray through px, in object space (the sample's point offset by the world->object rows `inv`),
// depth_view in w. A grazing (|n.d| < 1e-6) or backward plane keeps the sample's point and depth:
// its reprojection is then off by under a pixel and the depth test decides.
FM_INLINE float4 plane_point(__global const float4* fr, __global const float4* inv, float3 p_obj, float depth_s,
                             float3 pw, float3 nw, float h, float2 px) {
    float4 k = fr[FR_INTR];
    float a = (px.x - k.z) / k.x, b = (px.y - k.w) / k.y;
    float3 d = fr[FR_CAM + 0].xyz * a + fr[FR_CAM + 1].xyz * b + fr[FR_CAM + 2].xyz;
    float den = g_dot3(nw, d);
    float u = den != 0.0f ? h / den : 0.0f;
    if (!(fm_abs(den) >= 1e-6f) || !(u > 0.0f)) return (float4)(p_obj, depth_s);
    float3 dw = (fr[FR_EYE].xyz - pw) + u * d;  // offset from the sample: precise near it
    return (float4)(p_obj + (float3)(g_dot3(inv[0].xyz, dw), g_dot3(inv[1].xyz, dw), g_dot3(inv[2].xyz, dw)),
                    fm_min(u, DEPTH_MAX));
}

// }}}

// {{{ the per-pixel setup of 8 pixels that see one object, as float8 SIMD

typedef struct { float8 x, y, z; } V8;

FM_INLINE V8 v8_affine(__global const float4* m, V8 p) {  // rows m[0..2] (xyz, w = translation)
    V8 r;
    r.x = m[0].x * p.x + m[0].y * p.y + m[0].z * p.z + m[0].w;
    r.y = m[1].x * p.x + m[1].y * p.y + m[1].z * p.z + m[1].w;
    r.z = m[2].x * p.x + m[2].y * p.y + m[2].z * p.z + m[2].w;
    return r;
}
FM_INLINE V8 v8_linear(__global const float4* m, V8 v) {
    V8 r;
    r.x = m[0].x * v.x + m[0].y * v.y + m[0].z * v.z;
    r.y = m[1].x * v.x + m[1].y * v.y + m[1].z * v.z;
    r.z = m[2].x * v.x + m[2].y * v.y + m[2].z * v.z;
    return r;
}
FM_INLINE float8 v8_dot(V8 a, V8 b) { return a.x * b.x + a.y * b.y + a.z * b.z; }
#define V8_DOT(a, b) ((a).x * (b).x + (a).y * (b).y + (a).z * (b).z)  // V8 with V8 or float3, as v8_dot
// Row e of object o's 3×4 map into buffer k's camera (r_lanes lane k), as 4 scalars.
#define LANE(C, e, k) (((__global const float*)((C) + (e)))[k])

// Ray directions R^T K^-1 [x, y, 1] at screen x (8 lanes) and one y.
FM_INLINE V8 v8_ray_dir(__global const float4* fr, float8 px, float py) {
    float4 k = fr[FR_INTR];
    float8 a = (px - k.z) / k.x;
    float b = (py - k.w) / k.y;
    float3 c0 = fr[FR_CAM + 0].xyz, c1 = fr[FR_CAM + 1].xyz, c2 = fr[FR_CAM + 2].xyz;
    V8 d;
    d.x = c0.x * a + (c1.x * b + c2.x);
    d.y = c0.y * a + (c1.y * b + c2.y);
    d.z = c0.z * a + (c1.z * b + c2.z);
    return d;
}

// plane_point for 8 lanes (points = derived); *depth gets the derived depth_view.
FM_INLINE V8 v8_plane_point(__global const float4* fr, __global const float4* inv, V8 P, float8 depth_s, V8 pw,
                            V8 nw, float8 h, V8 d, float8* depth) {
    float8 den = v8_dot(nw, d);
    float8 u = den != 0.0f ? h / den : (float8)(0.0f);
    int8 ok = (abs8(den) >= 1e-6f) & (u > 0.0f);
    float3 eye = fr[FR_EYE].xyz;
    V8 dw;
    dw.x = (eye.x - pw.x) + u * d.x;
    dw.y = (eye.y - pw.y) + u * d.y;
    dw.z = (eye.z - pw.z) + u * d.z;
    V8 dp = v8_linear(inv, dw), r;
    r.x = ok ? P.x + dp.x : P.x;
    r.y = ok ? P.y + dp.y : P.y;
    r.z = ok ? P.z + dp.z : P.z;
    *depth = ok ? min8(u, (float8)(DEPTH_MAX)) : depth_s;
    return r;
}

// }}}

__kernel void gather(__global const float4* r_p_center, __global const float4* r_n_center,
                     __global const float4* r_p_quad, __global const float4* r_n_quad,
                     __global const float4* r_sample, __global const float4* r_frames,
                     __global const float4* r_lanes, __global const half* r_buffers, __global const uchar* r_n_prev,
                     int width, int height, int i_t, float depth_tol, int has_buffer,
                     __global float4* rw_b_tilde, __global float4* rw_f_tilde,
                     __global uchar* rw_fail, __global float4* rw_aux,
                     __global char4* rw_residual_ring, int ring_slot,
                     __global const float* r_shininess, __global float4* rw_b_tilde2,
                     __global const float4* r_sample_static,  // RELIGHT only (NATIVE: the sample's static layer)
                     __global const int* r_material, __global const float* r_params) {  // MT_USER_LIGHTING only
    int xb = get_global_id(0) * NL, y = get_global_id(1);
    if (xb >= width) return;
    int nvalid = fm_imin(NL, width - xb);
    int npx = width * height;
    __global const float4* fr_now = r_frames;
    __global const float4* fr_prev = r_frames + FRAME_STRIDE;
    const float phx = phi_x(i_t), phy = phi_y(i_t);  // phi_i

    F8 pcx[K], pcy[K], pcz[K], pqx[K], pqy[K], pqz[K], rr[K];
    float a_vx[NL], a_vy[NL], a_np[NL], a_dq[NL];
    int c_on = 0, q_on = 0;

    // The 8 pixels' surfaces: with DERIVED the sample's (r_p_center/r_n_center hold it), else
    // the casts at x_c (r_p_center) and x_q (r_p_quad).
    F8 sx, sy, sz, sw, nx, ny, nz, nw_, qx8, qy8, qz8, qw, qdw;
#ifdef RELIGHT
    F8 lpx, lpy, lpz;  // the object-space point at x_c, for the lighting of step 3
#endif
#pragma unroll
    for (int j = 0; j < NL; ++j) {
        int p = y * width + fm_imin(xb + j, width - 1);
        float4 P = r_p_center[p], N = r_n_center[p];
        sx.s[j] = P.x; sy.s[j] = P.y; sz.s[j] = P.z; sw.s[j] = P.w;
        nx.s[j] = N.x; ny.s[j] = N.y; nz.s[j] = N.z; nw_.s[j] = N.w;
#ifndef DERIVED
        float4 Q = r_p_quad[p];
        qx8.s[j] = Q.x; qy8.s[j] = Q.y; qz8.s[j] = Q.z; qw.s[j] = Q.w;
        qdw.s[j] = r_n_quad[p].w;
#endif
    }
    int o0 = (int)sw.s[0];
    int8 same = convert_int8(sw.v) == o0;
#ifndef DERIVED
    same &= convert_int8(qw.v) == o0;
#endif
    int uniform = o0 >= 0 && mask_bits8(same) == 0xFFu;

    if (uniform) {
        // {{{ fast path: one object under all 8 pixels (the common case), everything as float8
        const int o = o0;
        __global const float4* m = fr_now + FR_OBJ + FR_OBJ_STRIDE * o;
        __global const float4* inv = m + 3;
        I8 xi;
#pragma unroll
        for (int j = 0; j < NL; ++j) xi.s[j] = fm_imin(xb + j, width - 1);
        float8 xcx = convert_float8(xi.v) + 0.5f;
        float xcy = (float)y + 0.5f;
        V8 P = {sx.v, sy.v, sz.v}, Nn = {nx.v, ny.v, nz.v};
        // Unit world normal (inverse transpose, frame.cl normal_to_world).
        V8 nwv;
        nwv.x = inv[0].x * Nn.x + inv[1].x * Nn.y + inv[2].x * Nn.z;
        nwv.y = inv[0].y * Nn.x + inv[1].y * Nn.y + inv[2].y * Nn.z;
        nwv.z = inv[0].z * Nn.x + inv[1].z * Nn.y + inv[2].z * Nn.z;
        float8 inorm = 1.0f / sqrt(v8_dot(nwv, nwv));
        nwv.x *= inorm; nwv.y *= inorm; nwv.z *= inorm;
        V8 d_c = v8_ray_dir(fr_now, xcx, xcy);
        V8 Pc, Pq;
        float8 dq;
#ifdef DERIVED
        {
            V8 pw = v8_affine(m, P);
            float3 eye = fr_now[FR_EYE].xyz;
            V8 rel = {pw.x - eye.x, pw.y - eye.y, pw.z - eye.z};
            float8 h = v8_dot(nwv, rel);
            float8 dc;
            Pc = v8_plane_point(fr_now, inv, P, nw_.v, pw, nwv, h, d_c, &dc);
            V8 d_q = v8_ray_dir(fr_now, xcx + phx, xcy + phy);
            Pq = v8_plane_point(fr_now, inv, P, nw_.v, pw, nwv, h, d_q, &dq);
        }
#else
        Pc = P;
        Pq.x = qx8.v; Pq.y = qy8.v; Pq.z = qz8.v;
        dq = qdw.v;
#endif
#ifdef RELIGHT
        lpx.v = Pc.x; lpy.v = Pc.y; lpz.v = Pc.z;
#endif
        // Surface tangents at x_c (frame.cl SURFACE_TANGENTS).
        V8 t_x, t_y;
        {
            V8 pw_c = v8_affine(m, Pc);
            float3 eye = fr_now[FR_EYE].xyz;
            V8 rel = {pw_c.x - eye.x, pw_c.y - eye.y, pw_c.z - eye.z};
            float4 k = fr_now[FR_INTR];
            float3 ddx = fr_now[FR_CAM + 0].xyz / k.x, ddy = fr_now[FR_CAM + 1].xyz / k.y;
            V8 dpx, dpy;
            SURFACE_TANGENTS(float8, V8_DOT, nwv, d_c, rel, ddx, ddy, dpx, dpy);
            t_x = v8_linear(inv, dpx);
            t_y = v8_linear(inv, dpy);
        }
        // Per buffer: the center and quadrant center in its camera, the Jacobian (eq. 15), r_k.
        __global const float4* C = r_lanes + 4 + 12 * o;
        __global const float* intr = (__global const float*)r_lanes;
#pragma unroll
        for (int k = 0; k < K; ++k) {
            float c0 = LANE(C, 0, k), c1 = LANE(C, 1, k), c2 = LANE(C, 2, k), c3 = LANE(C, 3, k);
            float c4 = LANE(C, 4, k), c5 = LANE(C, 5, k), c6 = LANE(C, 6, k), c7 = LANE(C, 7, k);
            float c8 = LANE(C, 8, k), c9 = LANE(C, 9, k), c10 = LANE(C, 10, k), c11 = LANE(C, 11, k);
            float8 X = c0 * Pc.x + c1 * Pc.y + c2 * Pc.z + c3;
            float8 Y = c4 * Pc.x + c5 * Pc.y + c6 * Pc.z + c7;
            float8 Z = c8 * Pc.x + c9 * Pc.y + c10 * Pc.z + c11;
            float8 dxx = c0 * t_x.x + c1 * t_x.y + c2 * t_x.z;
            float8 dxy = c4 * t_x.x + c5 * t_x.y + c6 * t_x.z;
            float8 dxz = c8 * t_x.x + c9 * t_x.y + c10 * t_x.z;
            float8 dyx = c0 * t_y.x + c1 * t_y.y + c2 * t_y.z;
            float8 dyy = c4 * t_y.x + c5 * t_y.y + c6 * t_y.z;
            float8 dyz = c8 * t_y.x + c9 * t_y.y + c10 * t_y.z;
            float8 iz = inv_depth8(Z);
            float fxk = intr[0 + k], fyk = intr[4 + k];
            float8 j00, j01, j10, j11;
            JACOBIAN(fxk, fyk, iz, X, Y, dxx, dxy, dxz, dyx, dyy, dyz, j00, j01, j10, j11);  // eq. 15
            rr[k].v = clamp8(0.5f * max8(abs8(j00) + abs8(j01), abs8(j10) + abs8(j11)), 1e-3f, 64.0f);
            pcx[k].v = X; pcy[k].v = Y; pcz[k].v = Z;
            pqx[k].v = c0 * Pq.x + c1 * Pq.y + c2 * Pq.z + c3;
            pqy[k].v = c4 * Pq.x + c5 * Pq.y + c6 * Pq.z + c7;
            pqz[k].v = c8 * Pq.x + c9 * Pq.y + c10 * Pq.z + c11;
        }
        // Velocity since t-1 and N_{t-1}[pi_{t-1}(p)] (frame.cl reproject, world_to_screen).
        {
            V8 wp = v8_affine(fr_prev + FR_OBJ + FR_OBJ_STRIDE * o, Pc);
            V8 cp = v8_affine(fr_prev + FR_CAM, wp);
            float4 kp = fr_prev[FR_INTR];
            float8 izp = abs8(cp.z) > 1e-20f ? 1.0f / cp.z : (float8)(0.0f);
            float8 spx = kp.x * cp.x * izp + kp.z, spy = kp.y * cp.y * izp + kp.w;
            float8 ddx_ = xcx - spx, ddy_ = xcy - spy;
            F8 vx, vy, fsx, fsy, spz;
            vx.v = ddx_ - floor8(ddx_);
            vy.v = ddy_ - floor8(ddy_);
            fsx.v = floor8(spx); fsy.v = floor8(spy); spz.v = cp.z;
            I8 ins;
            ins.v = cp.z > 1e-6f && spx >= 0.0f && spy >= 0.0f && spx < (float)width && spy < (float)height;
            F8 dqs;
            dqs.v = dq;
#pragma unroll
            for (int j = 0; j < NL; ++j) {
                float n_prev = 0.0f;
                if (ins.s[j]) {
                    int qxi = fm_iclamp((int)fsx.s[j], 0, width - 1), qyi = fm_iclamp((int)fsy.s[j], 0, height - 1);
                    n_prev = (float)r_n_prev[qyi * width + qxi];
                }
                a_vx[j] = vx.s[j]; a_vy[j] = vy.s[j]; a_np[j] = n_prev; a_dq[j] = dqs.s[j];
            }
        }
        c_on = q_on = (1 << nvalid) - 1;
        // }}}
    } else {
        // {{{ slow path: pixel by pixel (object edges, background)
#pragma unroll
        for (int j = 0; j < NL; ++j) {
            int x = fm_imin(xb + j, width - 1);
            float3 Pcv = (float3)(sx.s[j], sy.s[j], sz.s[j]);
            float3 Nc = (float3)(nx.s[j], ny.s[j], nz.s[j]);
            int oc = (int)sw.s[j];
            float2 xc = (float2)((float)x + 0.5f, (float)y + 0.5f);
#ifdef DERIVED
            int oq = oc;
            float3 Pqv = Pcv;
            float dqj = 0.0f;
            if (oc >= 0) {
                __global const float4* m = fr_now + FR_OBJ + FR_OBJ_STRIDE * oc;
                __global const float4* inv = m + 3;
                float3 P = Pcv;
                float3 pw = (float3)(g_dot3(m[0].xyz, P) + m[0].w, g_dot3(m[1].xyz, P) + m[1].w, g_dot3(m[2].xyz, P) + m[2].w);
                float3 nwv = inv[0].xyz * Nc.x + inv[1].xyz * Nc.y + inv[2].xyz * Nc.z;
                nwv *= 1.0f / sqrt(g_dot3(nwv, nwv));
                float h = g_dot3(nwv, pw - fr_now[FR_EYE].xyz);
                float4 c = plane_point(fr_now, inv, P, nw_.s[j], pw, nwv, h, xc);
                float4 q = plane_point(fr_now, inv, P, nw_.s[j], pw, nwv, h, xc + (float2)(phx, phy));
                Pcv = c.xyz;
                Pqv = q.xyz;
                dqj = q.w;
            }
#else
            int oq = (int)qw.s[j];
            float3 Pqv = (float3)(qx8.s[j], qy8.s[j], qz8.s[j]);
            float dqj = qdw.s[j];
#endif
#ifdef RELIGHT
            lpx.s[j] = Pcv.x; lpy.s[j] = Pcv.y; lpz.s[j] = Pcv.z;
#endif
            float4 r = (float4)(0.5f);
            Lanes3 pc;
            pc.x = pc.y = pc.z = (float4)(0.0f);
            float2 v = (float2)(0.0f);
            float n_prev = 0.0f;
            if (oc >= 0) {
                float3 t_x, t_y;
                g_surface_tangents(fr_now, oc, Pcv, Nc, xc, &t_x, &t_y);
                __global const float4* C = r_lanes + 4 + 12 * oc;
                pc = lanes_affine(C, Pcv);
                Lanes3 dx = lanes_linear(C, t_x), dy = lanes_linear(C, t_y);
                float4 iz = inv_depth4(pc.z);
                float4 j00, j01, j10, j11;
                JACOBIAN(r_lanes[0], r_lanes[1], iz, pc.x, pc.y, dx.x, dx.y, dx.z, dy.x, dy.y, dy.z, j00, j01, j10, j11);
                r = footprint_radius4(j00, j01, j10, j11);
                float3 sp = reproject(fr_prev, oc, Pcv);
                float2 d = xc - sp.xy;
                v = (float2)(d.x - fm_floor(d.x), d.y - fm_floor(d.y));
                if (in_frustum(sp, width, height)) {
                    int qxi = fm_iclamp((int)fm_floor(sp.x), 0, width - 1);
                    int qyi = fm_iclamp((int)fm_floor(sp.y), 0, height - 1);
                    n_prev = (float)r_n_prev[qyi * width + qxi];
                }
                if (j < nvalid) c_on |= 1 << j;
            }
            Lanes3 pq;
            pq.x = pq.y = pq.z = (float4)(0.0f);
            if (oq >= 0) {
                pq = lanes_affine(r_lanes + 4 + 12 * oq, Pqv);
                if (j < nvalid) q_on |= 1 << j;
            }
            SCATTER4(pcx, j, pc.x); SCATTER4(pcy, j, pc.y); SCATTER4(pcz, j, pc.z);
            SCATTER4(pqx, j, pq.x); SCATTER4(pqy, j, pq.y); SCATTER4(pqz, j, pq.z);
            SCATTER4(rr, j, r);
            a_vx[j] = v.x; a_vy[j] = v.y; a_np[j] = n_prev; a_dq[j] = oq >= 0 ? dqj : 0.0f;
        }
        // }}}
    }

#ifdef RELIGHT
    // Step 3 lights each buffer's static layer at frame t: the pixel's world point, its object's
    // normal map and material exponent, and the side of the surface the camera sees.
    LightCtx lctx;
    const LightCtx* step3 = &lctx;
    {
        F8 wx, wy, wz, fl, sh, iv[9];
#ifdef MT_USER_LIGHTING
        I8 uk, uo;
#endif
        float3 eye = fr_now[FR_EYE].xyz;
        if (uniform) {  // one object: its matrices are scalars
            __global const float4* m = fr_now + FR_OBJ + FR_OBJ_STRIDE * o0;
            __global const float4* inv = m + 3;
            affine8(m, lpx.v, lpy.v, lpz.v, &wx.v, &wy.v, &wz.v);
#pragma unroll
            for (int r = 0; r < 3; ++r) { iv[3 * r].v = inv[r].x; iv[3 * r + 1].v = inv[r].y; iv[3 * r + 2].v = inv[r].z; }
            float8 ngx = inv[0].x * nx.v + inv[1].x * ny.v + inv[2].x * nz.v;
            float8 ngy = inv[0].y * nx.v + inv[1].y * ny.v + inv[2].y * nz.v;
            float8 ngz = inv[0].z * nx.v + inv[1].z * ny.v + inv[2].z * nz.v;
            fl.v = g_dot8(ngx, ngy, ngz, eye.x - wx.v, eye.y - wy.v, eye.z - wz.v) < 0.0f ? (float8)(-1.0f)
                                                                                          : (float8)(1.0f);
            sh.v = r_shininess[o0];
#ifdef MT_USER_LIGHTING
            uk.v = (int8)(r_material[o0]); uo.v = (int8)(8 * o0);
#endif
        } else
#pragma unroll
        for (int j = 0; j < NL; ++j) {
            int o = (int)sw.s[j], os = o < 0 ? 0 : o;
            __global const float4* m = fr_now + FR_OBJ + FR_OBJ_STRIDE * os;
            __global const float4* inv = m + 3;
            float3 pw = g_affine3(m, (float3)(lpx.s[j], lpy.s[j], lpz.s[j]));
            wx.s[j] = pw.x; wy.s[j] = pw.y; wz.s[j] = pw.z;
#pragma unroll
            for (int r = 0; r < 3; ++r) { iv[3 * r].s[j] = inv[r].x; iv[3 * r + 1].s[j] = inv[r].y; iv[3 * r + 2].s[j] = inv[r].z; }
            float3 ng = inv[0].xyz * nx.s[j] + inv[1].xyz * ny.s[j] + inv[2].xyz * nz.s[j];
            fl.s[j] = g_dot3(ng, eye - pw) < 0.0f ? -1.0f : 1.0f;
            sh.s[j] = r_shininess[os];
#ifdef MT_USER_LIGHTING
            uk.s[j] = r_material[os]; uo.s[j] = 8 * os;
#endif
        }
        lctx.px = wx.v; lctx.py = wy.v; lctx.pz = wz.v;
#pragma unroll
        for (int e = 0; e < 9; ++e) lctx.inv[e] = iv[e].v;
        lctx.flip = fl.v; lctx.shininess = sh.v;
#ifdef MT_USER_LIGHTING
        lctx.kind = uk.v; lctx.off = uo.v; lctx.prm = r_params;
#endif
        lctx.eye = eye; lctx.light = fr_now[FR_LIGHT].xyz;
        float4 lcw = fr_now[FR_LIGHT_COLOR];
        lctx.light_color = lcw.xyz; lctx.ambient = lcw.w;
        light_dirs8(lctx.px, lctx.py, lctx.pz, eye, lctx.light, lctx.l, lctx.h);
#ifdef NATIVE
        F8 sn[4];
#pragma unroll
        for (int j = 0; j < NL; ++j) {
            float4 q = r_sample_static[2 * (y * width + fm_imin(xb + j, width - 1)) + 1];
            sn[0].s[j] = q.x; sn[1].s[j] = q.y; sn[2].s[j] = q.z; sn[3].s[j] = q.w;
        }
#pragma unroll
        for (int c = 0; c < 4; ++c) lctx.sample_n[c] = sn[c].v;
#endif
    }
#else
    const LightCtx* step3 = 0;
#endif
    float8 f_acc[4], b_acc[4 * NPLANES];  // rgb, w of the 8 pixels (RELIGHT: b~'s second plane in 4..7)
#pragma unroll
    for (int c = 0; c < 4; ++c) f_acc[c] = (float8)(0.0f);
#pragma unroll
    for (int c = 0; c < 4 * NPLANES; ++c) b_acc[c] = (float8)(0.0f);
    F8 fa[4], ba_[4 * NPLANES];
    uint ok_k[K];
#pragma unroll
    for (int k = 0; k < K; ++k) {
        ok_k[k] = 0;
        if (!(has_buffer & (1 << k))) continue;
        float8 R = rr[k].v;
        ok_k[k] = reconstruct8(k, pcx[k].v, pcy[k].v, pcz[k].v, 2.0f * R, c_on,
                               r_lanes, width, height, r_buffers, npx, depth_tol, f_acc, step3);
        reconstruct8(k, pqx[k].v, pqy[k].v, pqz[k].v, R, q_on,
                     r_lanes, width, height, r_buffers, npx, depth_tol, b_acc, 0);
    }
#pragma unroll
    for (int c = 0; c < 4; ++c) fa[c].v = f_acc[c];
#pragma unroll
    for (int c = 0; c < 4 * NPLANES; ++c) ba_[c].v = b_acc[c];
#pragma unroll
    for (int j = 0; j < NL; ++j) {
        if (j >= nvalid) continue;
        int p = y * width + xb + j;
        uint ok = ((ok_k[0] >> j) & 1u) | (((ok_k[1] >> j) & 1u) << 1) | (((ok_k[2] >> j) & 1u) << 2) |
                  (((ok_k[3] >> j) & 1u) << 3);
        int hit = (c_on >> j) & 1;
        uchar fail = hit ? (uchar)(~ok & 0xFu) : (uchar)0;
        float n_prev = (hit && ok == 0u) ? 0.0f : a_np[j];
        float4 ba = (float4)(ba_[0].s[j], ba_[1].s[j], ba_[2].s[j], ba_[3].s[j]);
        float3 b_tilde = ba.w > 0.0f ? ba.xyz / ba.w : (float3)(0.0f);
        rw_b_tilde[p] = (float4)(b_tilde, ba.w);
#if NPLANES == 2
        float4 bb = (float4)(ba_[4].s[j], ba_[5].s[j], ba_[6].s[j], ba_[7].s[j]);
        rw_b_tilde2[p] = ba.w > 0.0f ? bb / ba.w : (float4)(0.0f);
#endif
        rw_f_tilde[p] = (float4)(fa[0].s[j], fa[1].s[j], fa[2].s[j], fa[3].s[j]);
        rw_fail[p] = fail;
        rw_aux[p] = (float4)(a_vx[j], a_vy[j], n_prev, a_dq[j]);
#ifdef DYNAMIC
        char4 ring = rw_residual_ring[p];
        float e = 0.0f;
        if (ba.w > 0.0f) {
            float3 d = r_sample[p].xyz - b_tilde;
            e = (d.x + d.y + d.z) / 3.0f;
        }
        char ev = convert_char_sat_rte(e * 127.0f);
        if (ring_slot == 0) ring.x = ev;
        else if (ring_slot == 1) ring.y = ev;
        else if (ring_slot == 2) ring.z = ev;
        else ring.w = ev;
        rw_residual_ring[p] = ring;
#endif
    }
}
