// Pass "update": amortized supersampling steps 2 (blend), 3 (output) and 4 (N), with the
// adaptive alpha of eq. 21/26 (§5.1, §5.2, §5.3, §6.2).
//
// reads  r_sample (float4 s_t),
//        r_b_tilde, r_f_tilde, r_fail, r_aux (from pass "gather"; aux.w = depth_view at the
//        quadrant center),
//        r_extra (float4 adaptive samples, §5.3), r_extra_base (int: first extra sample of the
//        pixel, in bit order of its fail mask; -1 if none),
//        r_alpha_slice (float n_v×n_v: alpha_tau_b(v_x, v_y) at this run's tau_b, from the
//        64^3 table of workbench.alpha_table), r_eps_hat (float, DYNAMIC only)
// writes rw_buffers plane i(t) in place (half4: eq. 12 result, a = depth_view at frame t), and
//        the planes of buffers never written before (has_buffer bit clear) from their adaptive
//        samples, so that start-up costs one frame of extra evaluations, not four,
//        rw_n_next (uchar N_t, eq. 8), rw_color (float4 f_t, eq. 20),
//        rw_alpha (float alpha_t = min(1, K max(...)), rw_evals (uchar: 1 + extra evaluations)
// In-place writing of b_i(t) is safe: every read of the buffers happened in pass "gather".
//
// No OpenCL built-in calls (fmax, clamp, floor, mix, rint, popcount, vstore_half4): on PoCL each
// is a library call that keeps the work-group loop from vectorizing (common/fastmath.cl). Their
// inline forms give the same bits: mix(a, b, f) is a + (b - a) f by definition, rint is the
// 2^23 add-subtract (round to nearest even, exact for 0 <= x < 2^22), float_to_half is
// vstore_half's round-to-nearest-even conversion. Measured at 512×384: 7.6 ms before, see
// BENCHMARKS.md for after.

#include "common/fastmath.cl"

#define K 4

// Bilinear lookup of alpha_tau_b over v in [0, 1]^2 (axes of n_v samples, both ends included).
FM_INLINE float alpha_tau_b(__global const float* slice, int n_v, float2 v) {
    float ux = fm_clamp(v.x, 0.0f, 1.0f) * (float)(n_v - 1), uy = fm_clamp(v.y, 0.0f, 1.0f) * (float)(n_v - 1);
    float qx = fm_floor(ux), qy = fm_floor(uy);
    float fx = ux - qx, fy = uy - qy;
    int x0 = fm_imin((int)qx, n_v - 1), y0 = fm_imin((int)qy, n_v - 1);
    int x1 = fm_imin(x0 + 1, n_v - 1), y1 = fm_imin(y0 + 1, n_v - 1);
    float a = slice[y0 * n_v + x0], b = slice[y0 * n_v + x1];
    float c = slice[y1 * n_v + x0], d = slice[y1 * n_v + x1];
    float top = a + (b - a) * fx, bottom = c + (d - c) * fx;
    return top + (bottom - top) * fy;
}

// float -> half, round to nearest even, as vstore_half (F. Giesen's float_to_half_fast3):
// normals by rebiasing the exponent with the rounding carry, subnormals by the hardware's own
// rounding of an add to 0.5 (whose ulp is the smallest half subnormal), Inf/NaN kept.
#pragma OPENCL FP_CONTRACT OFF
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
#pragma OPENCL FP_CONTRACT ON

FM_INLINE void store_half4(__global half* base, int p, float4 v) {
    uint2 w = (uint2)(float_to_half(v.x) | (float_to_half(v.y) << 16), float_to_half(v.z) | (float_to_half(v.w) << 16));
    ((__global uint2*)base)[p] = w;
}

FM_INLINE float rint_pos(float x) { return (x + 0x1p23f) - 0x1p23f; }  // 0 <= x < 2^22, round half even

__kernel void update(__global const float4* r_sample,
                     __global const float4* r_b_tilde, __global const float4* r_f_tilde,
                     __global const uchar* r_fail, __global const float4* r_aux,
                     __global const float4* r_extra, __global const int* r_extra_base,
                     __global const float* r_alpha_slice, int n_v,
                     __global const float* r_eps_hat, float tau_e,
                     int width, int height, int i_t, int has_buffer,
                     __global half* rw_buffers, __global uchar* rw_n_next, __global float4* rw_color,
                     __global float* rw_alpha, __global uchar* rw_evals) {
    int x = get_global_id(0), y = get_global_id(1);
    int p = y * width + x;
    int npx = width * height;
    float4 s = r_sample[p];
    float4 bt = r_b_tilde[p];
    float4 aux = r_aux[p];
    float n_prev = aux.z;

    // alpha (eq. 21, 26): a per-pixel rate in units of 1/(N+1); the buffer blend is K times it.
    // N and the rate belong to the pixel (all K buffers); a pixel never seen before starts at
    // rate 1, N = 1 (§4.2.1).
    float rate = 1.0f;
    if (n_prev > 0.0f) {
        rate = fm_max(1.0f / (n_prev + 1.0f), alpha_tau_b(r_alpha_slice, n_v, aux.xy));
#ifdef DYNAMIC
        float eps = fm_abs(r_eps_hat[p]);
        float a_eps = eps > tau_e ? 1.0f - tau_e / eps : 0.0f;  // eq. 27
        rate = fm_max(rate, a_eps);
#endif
        rate = fm_min(rate, 1.0f);
    }
    // With no history weight at the quadrant center (e.g. in frames 1-3 the buffers already
    // written sit on the zero edge of the r = 0.5 tent), b_i(t) takes the sample alone, but the
    // pixel's N still counts it (eq. 8 below).
    float alpha = bt.w > 0.0f ? fm_min(1.0f, (float)K * rate) : 1.0f;

    // Step 2 (eq. 12): update b_i(t) in place, depth at the quadrant center of frame t.
    float3 b_new = alpha * s.xyz + (1.0f - alpha) * bt.xyz;
    store_half4(rw_buffers + (size_t)i_t * npx * 4, p, (float4)(b_new, aux.w));

    // Step 3 (eq. 20) with the adaptive samples standing in for the buffers that failed (§5.3).
    float4 ft = r_f_tilde[p];
    uchar fail = r_fail[p];
    int n_fail = (fail & 1) + ((fail >> 1) & 1) + ((fail >> 2) & 1) + ((fail >> 3) & 1);
    int n_ok = K - n_fail;
    float w_extra = (n_ok > 0 && ft.w > 0.0f) ? ft.w / (float)n_ok : 1.0f;
    int base = r_extra_base[p];
    float3 acc = ft.xyz;
    float wsum = ft.w;
    if (base >= 0) {
        int j = 0;
        for (int k = 0; k < K; ++k) {
            if (!(fail & (1 << k))) continue;
            float4 e = r_extra[base + j++];
            acc += w_extra * e.xyz;
            wsum += w_extra;
            // A buffer never written before starts from its own adaptive sample (taken at its
            // quadrant, p + phi_k + g): first sight, alpha = 1, for that buffer (§4.2.1).
            if (!(has_buffer & (1 << k)) && k != i_t) store_half4(rw_buffers + (size_t)k * npx * 4, p, e);
        }
    }
    float3 f = s.xyz;
    if (wsum > 0.0f) {
        float3 f_tilde = acc / wsum;
        f = (alpha / (float)K) * s.xyz + (1.0f - alpha / (float)K) * f_tilde;
    }
    rw_color[p] = (float4)(f, 1.0f);

    // Step 4 (eq. 8): N_t = (a^2 + (1 - a)^2 / N_{t-1})^-1 with the per-pixel rate a.
    float n_next = 1.0f;
    if (rate < 1.0f && n_prev > 0.0f) n_next = 1.0f / (rate * rate + (1.0f - rate) * (1.0f - rate) / n_prev);
    rw_n_next[p] = (uchar)fm_clamp(rint_pos(fm_min(n_next, 1e6f)), 1.0f, 255.0f);
    rw_alpha[p] = alpha;
    rw_evals[p] = (uchar)(1 + (base >= 0 ? n_fail : 0));
}
