// Pass "jittered_update": jittered reprojection (§3, eq. 1; Nehab 2007, Scherzer 2007).
//
// reads  r_sample (float4: rgb of the jittered sample, w = its depth_view)
//        r_p_center, r_n_center (float4: surface at the pixel center; w of n = depth_view)
//        r_frame_prev (frame record of t-1), r_history (half4 ping: rgb estimate, a = depth_view at t-1)
// writes rw_history (half4 pong), rw_color (float4 output), rw_fail (uchar: 1 where pi_{t-1}(p) = empty)
// params alpha (eq. 1 smoothing factor), depth_tol (relative), have_history (0 on the first frame)

#include "common/frame.cl"
#include "common/fetch.cl"

__kernel void jittered_update(__global const float4* r_sample, __global const float4* r_p_center,
                              __global const float4* r_n_center, __global const float4* r_frame_prev,
                              __global const half* r_history, int width, int height, int have_history,
                              float alpha, float depth_tol, __global half* rw_history,
                              __global float4* rw_color, __global uchar* rw_fail) {
    int x = get_global_id(0), y = get_global_id(1);
    int p = y * width + x;
    float4 s = r_sample[p];
    float4 P = r_p_center[p];
    int o = (int)P.w;
    float depth = r_n_center[p].w;
    int ok = 0;
    float4 prev = (float4)(0.0f);
    if (have_history && o >= 0) {
        float3 sp = reproject(r_frame_prev, o, P.xyz);  // pi_{t-1}(p)
        if (in_frustum(sp, width, height)) {
            float2 u = sp.xy - 0.5f;
            float min_depth;
            prev = bilinear_half4_min_depth(r_history, width, height, u, &min_depth);
            ok = min_depth > 0.0f && depth_matches(sp.z, prev.w, depth_tol);
        }
    }
    float a = ok ? alpha : 1.0f;  // alpha = 1 where reprojection fails
    float3 f = a * s.xyz + (1.0f - a) * prev.xyz;  // eq. 1
    vstore_half4((float4)(f, o >= 0 ? depth : 0.0f), p, rw_history);
    rw_color[p] = (float4)(f, 1.0f);
    rw_fail[p] = (uchar)(o >= 0 && !ok);
}
