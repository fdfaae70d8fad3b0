// Pass "gather": amortized supersampling steps 2 and 3 up to the blend (§5.1, eq. 13-19),
// the reprojection-failure mask that drives adaptive evaluation (§5.3), and the newest residual
// e_0 (§6.1, eq. 23).
//
// Resources (K = 4 subpixel buffers b_k, each at screen resolution, offset phi_k):
//   r_p_center, r_n_center  float4  surface at the pixel center x_c = p + 0.5 (n.w = depth_view)
//   r_p_quad,  r_n_quad     float4  surface at the quadrant center x_q = x_c + phi_i(t)
//   r_sample                float4  the new sample s_t at x_q + g_t (step 1)
//   r_frames                float4  frame records: [0] frame t, [1] frame t-1, [2 + k] frame tau_k
//                                   (the frame buffer k was last written), FRAME_STRIDE rows each
//   r_lanes                 float4  the four buffers' frames as SIMD lanes (lane k = buffer k):
//                                   rows 0..3 fx, fy, cx, cy; then per object 12 rows, the
//                                   3×4 object->camera map of frame tau_k (row-major entries)
//   r_buffers               half4   b_0..b_3 planes (rgb estimate, a = depth_view at tau_k)
//   r_n_prev                uchar   N_{t-1} (effective number of samples, 0 = none) at frame t-1
//   rw_b_tilde              float4  b~(x_q): rgb, w = sum of tent weights of valid buffers (eq. 16/18)
//   rw_f_tilde              float4  f~(x_c) numerator: rgb = sum w_k b_k(.), w = sum w_k (eq. 20)
//   rw_fail                 uchar   bit k set: buffer k fails to reproject x_c (frustum or depth)
//   rw_aux                  float4  (v_x, v_y) fractional velocity, N_{t-1}[pi_{t-1}(p)], 1 if pixel hit
//   rw_residual_ring        char4   e_k ring (DYNAMIC only): slot t%4 <- s_t - b~ (8 bits, eq. 23)
// Parameters: width, height, i = i(t), depth_tol, has_buffer (bit k: b_k written at least once).
// Global size (ceil(width / 8), height): one work-item does 8 consecutive pixels of a row.
//
// Why 8 pixels per work-item: on PoCL the work-group loop does not vectorize code like this, so
// the per-buffer steps (reproject, tent weights, eq. 18-19 fetch positions, texel addressing)
// run as explicit float8 SIMD over the 8 pixels, one buffer at a time, and so does the bilinear
// blend of the fetched texels (rgb and depth as float8 planes). The per-pixel Jacobian (the four
// buffers as float4 lanes) and the texel reads (one 64-bit word per texel) stay per pixel. Avoided
// because they are library calls on PoCL: scalar math built-ins, dot() in the tangents,
// vload*/vstore*/vload_half* (private arrays are unions, halves are converted by halves_to_float8).
// Lanes past the row's end compute on the last pixel and are not stored. Same operations in the
// same order as the former one-pixel form; its outputs were matched bit for bit on the brick pan,
// disocclusion and moving-light sessions. A reconstruction whose live lanes all fetch exactly on a
// texel (r <= 1/2: step 2 without zoom) reads one texel instead of four (reconstruct8); matched
// bit for bit against the four-texel form on brick pan, brick zoom, disocclusion and moving light.

#include "common/frame.cl"
#include "common/fetch.cl"

#define K 4
#define NL 8

inline float4 abs4(float4 x) { return x < 0.0f ? -x : x; }
inline float4 min4(float4 a, float4 b) { return a < b ? a : b; }
inline float4 max4(float4 a, float4 b) { return a > b ? a : b; }
inline float4 clamp4(float4 x, float lo, float hi) { return min4(max4(x, (float4)(lo)), (float4)(hi)); }

FM_INLINE float8 abs8(float8 x) { return x < 0.0f ? -x : x; }
FM_INLINE float8 min8(float8 a, float8 b) { return a < b ? a : b; }
FM_INLINE float8 max8(float8 a, float8 b) { return a > b ? a : b; }
FM_INLINE float8 clamp8(float8 x, float lo, float hi) { return min8(max8(x, (float8)(lo)), (float8)(hi)); }
FM_INLINE int8 iclamp8(int8 x, int lo, int hi) { return x < lo ? (int8)(lo) : (x > hi ? (int8)(hi) : x); }
FM_INLINE float8 floor8(float8 x) { float8 t = convert_float8(convert_int8_rtz(x)); return t > x ? t - 1.0f : t; }

typedef struct { float4 x, y, z; } Lanes3;
// 8 lanes as a vector or element by element (vload8/vstore8 on private arrays are library calls on PoCL).
typedef union { float8 v; float s[NL]; } F8;
typedef union { int8 v; int s[NL]; } I8;
typedef union { ulong8 v; ulong s[NL]; } UL8;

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
FM_INLINE float8 tent8(float8 d, float8 r) { return clamp8(1.0f - abs8(d) / r, 0.0f, 1.0f); }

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

#define SCATTER4(arr, j, v) do { (arr)[0].s[(j)] = (v).s0; (arr)[1].s[(j)] = (v).s1; \
    (arr)[2].s[(j)] = (v).s2; (arr)[3].s[(j)] = (v).s3; } while (0)

// phi_k (SPEC §11): phi_x = -1/4 for k even, +1/4 for k odd; phi_y = -1/4 for k < 2, +1/4 for k >= 2.

// Reprojection of 8 points (camera-space X, Y, Z of frame tau_k) into buffer k: eq. 14 in texel
// space, u = pi_{tau_k}(x) - phi_k - 1/2, the tent weights of radius R on the 2×2 nearest texels
// (eq. 17), and the one bilinear fetch that equals their 16-tap sum (eq. 18, 19 with SPEC §11):
// o_k = ((w10 + w11) / w_k, (w01 + w11) / w_k). The tent is separable, so these are
// (wx1 / (wx0 + wx1), wy1 / (wy0 + wy1)) and w_k = (wx0 + wx1)(wy0 + wy1).
// Lanes in lanes_on (bit j) that pass the frustum and depth tests add w_k b_k(.) to lane j of
// acc[0..3] (r, g, b, w planes);
// returns the bits of the lanes that passed. The fetch is bilinear_half4_min_depth (fetch.cl):
// the depth test uses the interpolated depth, and a zero-depth texel of nonzero weight fails.
FM_INLINE uint finish_reconstruct8(int8 on, uint live, float8 md, float8* v, float8 Z, float8 w, float depth_tol,
                                   float8* acc);

FM_INLINE uint reconstruct8(int k, float8 X, float8 Y, float8 Z, float8 R, int lanes_on,
                         __global const float4* intr, int width, int height,
                         __global const half* r_buffers, int npx, float depth_tol, float8* acc) {
    const float phx = (k & 1) ? 0.25f : -0.25f, phy = (k & 2) ? 0.25f : -0.25f;
    __global const float* in = (__global const float*)intr;
    float8 iz = inv_depth8(Z);
    float8 sx = in[0 + k] * X * iz + in[8 + k];
    float8 sy = in[4 + k] * Y * iz + in[12 + k];
    int8 inside = Z > 1e-6f && sx >= 0.0f && sy >= 0.0f && sx < (float)width && sy < (float)height;
    float8 ux = sx - phx - 0.5f, uy = sy - phy - 0.5f;
    float8 qx = floor8(ux), qy = floor8(uy);
    float8 fx = ux - qx, fy = uy - qy;
    float8 wx0 = tent8(fx, R), wx1 = tent8(1.0f - fx, R);
    float8 wy0 = tent8(fy, R), wy1 = tent8(1.0f - fy, R);
    float8 wxs = wx0 + wx1, wys = wy0 + wy1;
    float8 w = wxs * wys;
    float8 pos_x = qx + (wxs > 0.0f ? wx1 / wxs : (float8)(0.0f));
    float8 pos_y = qy + (wys > 0.0f ? wy1 / wys : (float8)(0.0f));
    // bilinear_half4_min_depth's addressing, for the 8 pixels at once
    float8 bqx = floor8(pos_x), bqy = floor8(pos_y);
    float8 bfx = pos_x - bqx, bfy = pos_y - bqy;
    int8 ix = convert_int8(bqx), iy = convert_int8(bqy);
    int8 x0 = iclamp8(ix, 0, width - 1), x1 = iclamp8(ix + 1, 0, width - 1);
    int8 y0 = iclamp8(iy, 0, height - 1) * width, y1 = iclamp8(iy + 1, 0, height - 1) * width;
    int8 on = inside & (w > 0.0f);
    I8 on_s;
    on_s.v = on;
    uint live = 0;
#pragma unroll
    for (int j = 0; j < NL; ++j) live |= on_s.s[j] ? 1u << j : 0u;
    live &= (uint)lanes_on;
    if (live == 0u) return 0u;  // no lane to fetch (background, off-screen, zero-weight tents)
    I8 i00, i01, i10, i11;
    i00.v = y0 + x0; i01.v = y0 + x1; i10.v = y1 + x0; i11.v = y1 + x1;
    // The 2×2 texels of the 8 pixels, one 64-bit word (4 halves) each; indices are clamped, so
    // every lane reads (lanes off are masked below).
    __global const ulong* ub = (__global const ulong*)(r_buffers + (size_t)k * npx * 4);
    UL8 ta, tb, tc, td;
    float8 v[4], md;
    // Nearest sampling: with r <= 1/2 one of each pair of tent weights is 0 (paper §5.1: under
    // panning each buffer "effectively undergoes nearest-sampling"), so o_k is 0 or 1 and the
    // bilinear fetch lands on a texel (bfx = bfy = 0). When it does for every live lane, texel a
    // alone gives the same bits (a + (b - a) * 0 = a, and the min depth is a's): one load and
    // one half conversion per channel instead of four. Step 2 (r = r_k, ~1/2 without zoom) takes
    // this path almost always; step 3 (2 r_k) almost never.
    I8 on_texel;
    on_texel.v = (bfx == 0.0f) & (bfy == 0.0f);
    uint exact = 0;
#pragma unroll
    for (int j = 0; j < NL; ++j) exact |= on_texel.s[j] ? 1u << j : 0u;
    if ((exact & live) == live) {
#pragma unroll
        for (int j = 0; j < NL; ++j) ta.s[j] = ub[i00.s[j]];
#pragma unroll
        for (int c = 0; c < 4; ++c) v[c] = halves_to_float8(convert_uint8((ta.v >> (ulong)(16 * c)) & 0xffffUL));
        md = v[3];
        return finish_reconstruct8(on, live, md, v, Z, w, depth_tol, acc);
    }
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
        float8 top = a + (b - a) * bfx, bottom = cc + (d - cc) * bfx;
        v[c] = top + (bottom - top) * bfy;
        if (c == 3) {
            md = a;
            md = bfx > 0.0f ? min8(md, b) : md;
            md = bfy > 0.0f ? min8(md, cc) : md;
            md = (bfx > 0.0f && bfy > 0.0f) ? min8(md, d) : md;
        }
    }
    return finish_reconstruct8(on, live, md, v, Z, w, depth_tol, acc);
}

// The depth and frustum verdict of reconstruct8's lanes and their accumulation into acc.
FM_INLINE uint finish_reconstruct8(int8 on, uint live, float8 md, float8* v, float8 Z, float8 w, float depth_tol,
                                   float8* acc) {
    int8 pass = on & (md > 0.0f) & (abs8(Z - v[3]) <= depth_tol * abs8(Z));
    I8 ps;
    ps.v = pass;
    uint ok = 0;
#pragma unroll
    for (int j = 0; j < NL; ++j) ok |= ps.s[j] ? 1u << j : 0u;
    ok &= live;
    I8 okv;
#pragma unroll
    for (int j = 0; j < NL; ++j) okv.s[j] = (ok >> j) & 1u ? -1 : 0;
    float8 wr = w * v[0];
    float8 wg = w * v[1];
    float8 wb = w * v[2];
    acc[0] = okv.v ? acc[0] + wr : acc[0];
    acc[1] = okv.v ? acc[1] + wg : acc[1];
    acc[2] = okv.v ? acc[2] + wb : acc[2];
    acc[3] = okv.v ? acc[3] + w : acc[3];
    return ok;
}

// {{{ frame.cl's per-pixel transforms with dot() written out (dot is a library call on PoCL),
// in the same order of operations: the same bits.

#pragma OPENCL FP_CONTRACT OFF
FM_INLINE float g_dot3(float3 a, float3 b) { return a.x * b.x + a.y * b.y + a.z * b.z; }
FM_INLINE float g_dot4(float4 a, float4 b) { return a.x * b.x + a.y * b.y + a.z * b.z + a.w * b.w; }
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
    float denom = g_dot3(nw, d);
    if (fm_abs(denom) < 1e-6f) denom = denom < 0.0f ? -1e-6f : 1e-6f;
    float u = g_dot3(nw, pw - fr_now[FR_EYE].xyz) / denom;
    float3 ddx = fr_now[FR_CAM + 0].xyz / k.x, ddy = fr_now[FR_CAM + 1].xyz / k.y;
    float3 dpx = u * (ddx - d * (g_dot3(nw, ddx) / denom));
    float3 dpy = u * (ddy - d * (g_dot3(nw, ddy) / denom));
    *t_x = g_linear3(inv, dpx);
    *t_y = g_linear3(inv, dpy);
}

// }}}

__kernel void gather(__global const float4* r_p_center, __global const float4* r_n_center,
                     __global const float4* r_p_quad, __global const float4* r_n_quad,
                     __global const float4* r_sample, __global const float4* r_frames,
                     __global const float4* r_lanes, __global const half* r_buffers, __global const uchar* r_n_prev,
                     int width, int height, int i_t, float depth_tol, int has_buffer,
                     __global float4* rw_b_tilde, __global float4* rw_f_tilde,
                     __global uchar* rw_fail, __global float4* rw_aux,
                     __global char4* rw_residual_ring, int ring_slot) {
    int xb = get_global_id(0) * NL, y = get_global_id(1);
    if (xb >= width) return;
    int nvalid = fm_imin(NL, width - xb);
    int npx = width * height;
    __global const float4* fr_now = r_frames;
    __global const float4* fr_prev = r_frames + FRAME_STRIDE;

    F8 pcx[K], pcy[K], pcz[K], pqx[K], pqy[K], pqz[K], rr[K];
    float a_vx[NL], a_vy[NL], a_np[NL];
    int c_on = 0, q_on = 0;
#pragma unroll
    for (int j = 0; j < NL; ++j) {
        int x = fm_imin(xb + j, width - 1);
        int p = y * width + x;
        float4 Pc = r_p_center[p], Nc = r_n_center[p];
        float4 Pq = r_p_quad[p];
        int oc = (int)Pc.w, oq = (int)Pq.w;
        float2 xc = (float2)((float)x + 0.5f, (float)y + 0.5f);
        float4 r = (float4)(0.5f);
        Lanes3 pc;
        pc.x = pc.y = pc.z = (float4)(0.0f);
        float2 v = (float2)(0.0f);
        float n_prev = 0.0f;
        if (oc >= 0) {
            float3 t_x, t_y;
            g_surface_tangents(fr_now, oc, Pc.xyz, Nc.xyz, xc, &t_x, &t_y);
            __global const float4* C = r_lanes + 4 + 12 * oc;
            pc = lanes_affine(C, Pc.xyz);
            Lanes3 dx = lanes_linear(C, t_x), dy = lanes_linear(C, t_y);
            float4 iz = inv_depth4(pc.z);
            float4 j00 = r_lanes[0] * iz * (dx.x - pc.x * iz * dx.z);
            float4 j10 = r_lanes[1] * iz * (dx.y - pc.y * iz * dx.z);
            float4 j01 = r_lanes[0] * iz * (dy.x - pc.x * iz * dy.z);
            float4 j11 = r_lanes[1] * iz * (dy.y - pc.y * iz * dy.z);
            r = footprint_radius4(j00, j01, j10, j11);
            float3 sp = reproject(fr_prev, oc, Pc.xyz);
            float2 d = xc - sp.xy;
            v = (float2)(d.x - fm_floor(d.x), d.y - fm_floor(d.y));
            if (in_frustum(sp, width, height)) {
                int qx = fm_iclamp((int)fm_floor(sp.x), 0, width - 1);
                int qy = fm_iclamp((int)fm_floor(sp.y), 0, height - 1);
                n_prev = (float)r_n_prev[qy * width + qx];
            }
            if (j < nvalid) c_on |= 1 << j;
        }
        Lanes3 pq;
        pq.x = pq.y = pq.z = (float4)(0.0f);
        if (oq >= 0) {
            pq = lanes_affine(r_lanes + 4 + 12 * oq, Pq.xyz);
            if (j < nvalid) q_on |= 1 << j;
        }
        SCATTER4(pcx, j, pc.x); SCATTER4(pcy, j, pc.y); SCATTER4(pcz, j, pc.z);
        SCATTER4(pqx, j, pq.x); SCATTER4(pqy, j, pq.y); SCATTER4(pqz, j, pq.z);
        SCATTER4(rr, j, r);
        a_vx[j] = v.x; a_vy[j] = v.y; a_np[j] = n_prev;
    }

    float8 f_acc[4], b_acc[4];  // rgb, w of the 8 pixels
#pragma unroll
    for (int c = 0; c < 4; ++c) { f_acc[c] = (float8)(0.0f); b_acc[c] = (float8)(0.0f); }
    F8 fa[4], ba_[4];
    uint ok_k[K];
#pragma unroll
    for (int k = 0; k < K; ++k) {
        ok_k[k] = 0;
        if (!(has_buffer & (1 << k))) continue;
        float8 R = rr[k].v;
        ok_k[k] = reconstruct8(k, pcx[k].v, pcy[k].v, pcz[k].v, 2.0f * R, c_on,
                               r_lanes, width, height, r_buffers, npx, depth_tol, f_acc);
        reconstruct8(k, pqx[k].v, pqy[k].v, pqz[k].v, R, q_on,
                     r_lanes, width, height, r_buffers, npx, depth_tol, b_acc);
    }
#pragma unroll
    for (int c = 0; c < 4; ++c) { fa[c].v = f_acc[c]; ba_[c].v = b_acc[c]; }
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
        rw_f_tilde[p] = (float4)(fa[0].s[j], fa[1].s[j], fa[2].s[j], fa[3].s[j]);
        rw_fail[p] = fail;
        rw_aux[p] = (float4)(a_vx[j], a_vy[j], n_prev, (float)hit);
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
