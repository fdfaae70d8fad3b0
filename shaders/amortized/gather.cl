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

#include "common/frame.cl"
#include "common/fetch.cl"

#define K 4

// phi_k (SPEC §11) are the lane constants phi_x, phi_y of reconstruct4().

// {{{ four buffers at once: lane k of a float4 is buffer k

// Why lanes: on PoCL the work-group loop does not vectorize for code like this, so the four
// buffers' identical steps (reproject, Jacobian, tent weights) run as explicit float4 SIMD.
// Vector ?: and comparisons are plain instructions; scalar built-ins would be library calls.

inline float4 abs4(float4 x) { return x < 0.0f ? -x : x; }
inline float4 min4(float4 a, float4 b) { return a < b ? a : b; }
inline float4 max4(float4 a, float4 b) { return a > b ? a : b; }
inline float4 clamp4(float4 x, float lo, float hi) { return min4(max4(x, (float4)(lo)), (float4)(hi)); }
inline float4 floor4(float4 x) { float4 t = convert_float4(convert_int4_rtz(x)); return t > x ? t - 1.0f : t; }

typedef struct { float4 x, y, z; } Lanes3;

// The object->camera maps of the four frames tau_k applied to one point (or direction).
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

// Lambda_r along one axis (eq. 13 is the product of two): clamp(1 - |d| / r, 0, 1).
inline float4 tent4(float4 d, float4 r) { return clamp4(1.0f - abs4(d) / r, 0.0f, 1.0f); }

// Footprint radius r_k = || J (1/2, 1/2)^T ||_inf (eq. 15), over the square's four corners
// (+-1/2, +-1/2) so that a rotation does not shrink it: 0.5 max row sum of |J|; bounded because
// a grazing tangent plane has an unbounded Jacobian.
inline float4 footprint_radius4(float4 j00, float4 j01, float4 j10, float4 j11) {
    return clamp4(0.5f * max4(abs4(j00) + abs4(j01), abs4(j10) + abs4(j11)), 1e-3f, 64.0f);
}

// Reprojection of a point into the four buffers: eq. 14 in texel space, u_k = pi_{tau_k}(x) -
// phi_k - 1/2, the tent weights of radius r_k on the 2×2 nearest texels (eq. 17), and the one
// bilinear fetch per buffer that equals their 16-tap sum (eq. 18, 19 with SPEC §11):
// o_k = ((w10 + w11) / w_k, (w01 + w11) / w_k). The tent is separable, so these are
// (wx1 / (wx0 + wx1), wy1 / (wy0 + wy1)) and w_k = (wx0 + wx1)(wy0 + wy1).
// Each lane then passes or fails the frustum and depth tests; passing lanes add w_k b_k(.) to acc.
inline uint reconstruct4(Lanes3 pc, __global const float4* intr, float4 r, int width, int height,
                         __global const half* r_buffers, int npx, int has_buffer, float depth_tol,
                         float4* acc) {
    const float4 phi_x = (float4)(-0.25f, 0.25f, -0.25f, 0.25f);
    const float4 phi_y = (float4)(-0.25f, -0.25f, 0.25f, 0.25f);
    float4 iz = inv_depth4(pc.z);
    float4 sx = intr[0] * pc.x * iz + intr[2];
    float4 sy = intr[1] * pc.y * iz + intr[3];
    int4 inside = pc.z > 1e-6f && sx >= 0.0f && sy >= 0.0f && sx < (float)width && sy < (float)height;
    float4 ux = sx - phi_x - 0.5f, uy = sy - phi_y - 0.5f;
    float4 qx = floor4(ux), qy = floor4(uy);
    float4 fx = ux - qx, fy = uy - qy;
    float4 wx0 = tent4(fx, r), wx1 = tent4(1.0f - fx, r);
    float4 wy0 = tent4(fy, r), wy1 = tent4(1.0f - fy, r);
    float4 wxs = wx0 + wx1, wys = wy0 + wy1;
    float4 w = wxs * wys;
    float4 pos_x = qx + (wxs > 0.0f ? wx1 / wxs : (float4)(0.0f));
    float4 pos_y = qy + (wys > 0.0f ? wy1 / wys : (float4)(0.0f));
    float a_px[4], a_py[4], a_w[4], a_z[4];
    int a_in[4];
    vstore4(pos_x, 0, a_px); vstore4(pos_y, 0, a_py); vstore4(w, 0, a_w); vstore4(pc.z, 0, a_z);
    vstore4(inside, 0, a_in);
    uint ok = 0;
    for (int k = 0; k < 4; ++k) {
        if (!(has_buffer & (1 << k)) || !a_in[k] || !(a_w[k] > 0.0f)) continue;
        float min_depth;
        float4 b = bilinear_half4_min_depth(r_buffers + (size_t)k * npx * 4, width, height,
                                            (float2)(a_px[k], a_py[k]), &min_depth);
        // Depth test on the interpolated depth of the fetch; 0 (never written / background) fails.
        if (min_depth > 0.0f && depth_matches(a_z[k], b.w, depth_tol)) {
            *acc += (float4)(a_w[k] * b.xyz, a_w[k]);
            ok |= 1u << k;
        }
    }
    return ok;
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
    int x = get_global_id(0), y = get_global_id(1);
    int p = y * width + x;
    int npx = width * height;
    __global const float4* fr_now = r_frames;
    __global const float4* fr_prev = r_frames + FRAME_STRIDE;

    float4 Pc = r_p_center[p], Nc = r_n_center[p];
    float4 Pq = r_p_quad[p];
    int oc = (int)Pc.w, oq = (int)Pq.w;
    float2 xc = (float2)((float)x + 0.5f, (float)y + 0.5f);

    float4 b_acc = (float4)(0.0f), f_acc = (float4)(0.0f);
    uchar fail = 0;
    float2 v = (float2)(0.0f);
    float n_prev = 0.0f;

    float4 r = (float4)(0.5f);
    if (oc >= 0) {
        // Jacobian of each reprojection map at the pixel center (eq. 15), shared by steps 2 and 3;
        // the surface tangents are those of frame t, computed once for all four buffers.
        float3 t_x, t_y;
        surface_tangents(fr_now, oc, Pc.xyz, Nc.xyz, xc, &t_x, &t_y);
        __global const float4* C = r_lanes + 4 + 12 * oc;
        Lanes3 pc = lanes_affine(C, Pc.xyz);
        Lanes3 dx = lanes_linear(C, t_x), dy = lanes_linear(C, t_y);
        float4 iz = inv_depth4(pc.z);
        float4 j00 = r_lanes[0] * iz * (dx.x - pc.x * iz * dx.z);
        float4 j10 = r_lanes[1] * iz * (dx.y - pc.y * iz * dx.z);
        float4 j01 = r_lanes[0] * iz * (dy.x - pc.x * iz * dy.z);
        float4 j11 = r_lanes[1] * iz * (dy.y - pc.y * iz * dy.z);
        r = footprint_radius4(j00, j01, j10, j11);

        // Velocity for alpha_tau_b (§4.2.2): fractional part of the motion since t-1.
        float3 sp = reproject(fr_prev, oc, Pc.xyz);
        float2 d = xc - sp.xy;
        v = (float2)(d.x - fm_floor(d.x), d.y - fm_floor(d.y));
        // N_{t-1}[pi_{t-1}(p)] (eq. 8), nearest fetch; 0 where pi_{t-1}(p) is empty.
        if (in_frustum(sp, width, height)) {
            int qx = fm_iclamp((int)fm_floor(sp.x), 0, width - 1);
            int qy = fm_iclamp((int)fm_floor(sp.y), 0, height - 1);
            n_prev = (float)r_n_prev[qy * width + qx];
        }
        // Step 3: f~(x_c) from the pixel center, radius 2 r_k; a failure asks for one more sample (§5.3).
        uint ok = reconstruct4(pc, r_lanes, 2.0f * r, width, height, r_buffers, npx, has_buffer, depth_tol, &f_acc);
        fail = (uchar)(~ok & 0xFu);
        // The pixel's history exists only if some buffer reprojects its center: on a disocclusion
        // the N found at pi_{t-1}(p) is the occluder's, not this surface's.
        if (ok == 0u) n_prev = 0.0f;
    }
    // Step 2: b~(x_q), reverse reprojection of the quadrant center into every buffer, radius r_k.
    if (oq >= 0) {
        Lanes3 pq = lanes_affine(r_lanes + 4 + 12 * oq, Pq.xyz);
        reconstruct4(pq, r_lanes, r, width, height, r_buffers, npx, has_buffer, depth_tol, &b_acc);
    }
    float3 b_tilde = b_acc.w > 0.0f ? b_acc.xyz / b_acc.w : (float3)(0.0f);
    rw_b_tilde[p] = (float4)(b_tilde, b_acc.w);
    rw_f_tilde[p] = f_acc;
    rw_fail[p] = fail;
    rw_aux[p] = (float4)(v, n_prev, (float)(oc >= 0));

#ifdef DYNAMIC
    // eq. 23: e_0 = s_t - b~ (the value reconstructed before this frame's update), as a signed
    // 8-bit luminance difference; no history means no evidence of change (0).
    char4 ring = rw_residual_ring[p];
    float e = 0.0f;
    if (b_acc.w > 0.0f) {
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
