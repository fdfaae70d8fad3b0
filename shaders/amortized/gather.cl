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

__constant float2 PHI[K] = {(float2)(-0.25f, -0.25f), (float2)(0.25f, -0.25f),
                            (float2)(-0.25f, 0.25f), (float2)(0.25f, 0.25f)};

// {{{ tent reconstruction (eq. 13, 17, 18, 19)

// Lambda_r(d), eq. 13.
inline float tent(float2 d, float r) {
    return fm_clamp(1.0f - fm_abs(d.x) / r, 0.0f, 1.0f) * fm_clamp(1.0f - fm_abs(d.y) / r, 0.0f, 1.0f);
}

// Footprint radius r_k = || J (1/2, 1/2)^T ||_inf (eq. 15), taken over the square's four
// corners (+-1/2, +-1/2) so that a rotation does not shrink it: 0.5 * max row sum of |J|.
inline float footprint_radius(float4 J) {
    float r = 0.5f * fm_max(fm_abs(J.x) + fm_abs(J.y), fm_abs(J.z) + fm_abs(J.w));
    return fm_clamp(r, 1e-3f, 64.0f);  // bounded: a grazing tangent plane has an unbounded Jacobian
}

// The 16-tap tent reconstruction of one buffer as one bilinear fetch (eq. 18, 19):
// returns the fetch position floor(u) + o_k in texel space and w_k = sum of the 4 tent weights.
inline float2 tent_fetch_position(float2 u, float r, float* w_k) {
    float2 q = (float2)(fm_floor(u.x), fm_floor(u.y));
    float w00 = tent(u - q, r);
    float w10 = tent(u - (q + (float2)(1.0f, 0.0f)), r);
    float w01 = tent(u - (q + (float2)(0.0f, 1.0f)), r);
    float w11 = tent(u - (q + (float2)(1.0f, 1.0f)), r);
    float w = w00 + w10 + w01 + w11;
    *w_k = w;
    if (w <= 0.0f) return q;
    // eq. 19 as corrected in SPEC §11: o_k = ((w10 + w11) / w, (w01 + w11) / w)
    return q + (float2)((w10 + w11) / w, (w01 + w11) / w);
}

// Reproject screen position x (on the surface p_obj of object o, seen at frame t) into buffer k:
// eq. 14, p_k = pi_{tau_k}(x) - phi_k, in texel space (- 0.5). Returns 1 if it passes the frustum
// and depth tests; `value` is the tent-weighted bilinear fetch and `w` its weight w_k.
inline int reconstruct_from_buffer(__global const float4* fr_k, __global const half* plane,
                                   int width, int height, int k, int o, float3 p_obj, float r,
                                   float depth_tol, float4* value, float* w) {
    *w = 0.0f;
    float3 s = reproject(fr_k, o, p_obj);
    if (!in_frustum(s, width, height)) return 0;
    float2 u = s.xy - PHI[k] - 0.5f;
    float wk;
    float2 pos = tent_fetch_position(u, r, &wk);
    float min_depth;
    float4 b = bilinear_half4_min_depth(plane, width, height, pos, &min_depth);
    // Depth test on the interpolated depth of the fetch; 0 (never written / background) fails.
    if (min_depth <= 0.0f || !depth_matches(s.z, b.w, depth_tol)) return 0;
    *value = b;
    *w = wk;
    return 1;
}

// }}}

__kernel void gather(__global const float4* r_p_center, __global const float4* r_n_center,
                     __global const float4* r_p_quad, __global const float4* r_n_quad,
                     __global const float4* r_sample, __global const float4* r_frames,
                     __global const half* r_buffers, __global const uchar* r_n_prev,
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

    float r_k[K];
    for (int k = 0; k < K; ++k) r_k[k] = 0.5f;
    if (oc >= 0) {
        // Jacobian of each reprojection map at the pixel center (eq. 15), shared by steps 2 and 3;
        // the surface tangents are those of frame t, computed once for all four buffers.
        float3 t_x, t_y;
        surface_tangents(fr_now, oc, Pc.xyz, Nc.xyz, xc, &t_x, &t_y);
        for (int k = 0; k < K; ++k) {
            __global const float4* fr_k = r_frames + (2 + k) * FRAME_STRIDE;
            r_k[k] = footprint_radius(jacobian_in(fr_k, oc, Pc.xyz, t_x, t_y));
        }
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
    }

    // Step 2: b~(x_q), reverse reprojection of the quadrant center into every buffer, radius r_k.
    if (oq >= 0) {
        for (int k = 0; k < K; ++k) {
            if (!(has_buffer & (1 << k))) continue;
            float4 val;
            float w;
            if (reconstruct_from_buffer(r_frames + (2 + k) * FRAME_STRIDE, r_buffers + (size_t)k * npx * 4,
                                        width, height, k, oq, Pq.xyz, r_k[k], depth_tol, &val, &w)) {
                b_acc += (float4)(w * val.xyz, w);
            }
        }
    }
    // Step 3: f~(x_c) from the pixel center, radius 2 r_k; a failure asks for one more sample (§5.3).
    if (oc >= 0) {
        for (int k = 0; k < K; ++k) {
            float4 val;
            float w;
            int ok = (has_buffer & (1 << k)) &&
                     reconstruct_from_buffer(r_frames + (2 + k) * FRAME_STRIDE, r_buffers + (size_t)k * npx * 4,
                                             width, height, k, oc, Pc.xyz, 2.0f * r_k[k], depth_tol, &val, &w);
            if (ok) f_acc += (float4)(w * val.xyz, w);
            else fail |= (uchar)(1 << k);
        }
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
