// Pass "reproject" (used by tests and tools): screen position and depth of surface samples in
// another frame, with the frustum test and the Jacobian of the map (eq. 14, 15).
//
// reads  r_p_obj, r_n_obj, r_px_now (float2 screen position at the current frame),
//        r_frame_now, r_frame_prev (frame records)
// writes rw_screen_prev (float4: x, y, depth_view, 1 if inside the frustum else 0), rw_jacobian (float4),
//        for n points (work-items past n return)

#include "common/frame.cl"

__kernel void reproject_points(__global const float4* r_p_obj, __global const float4* r_n_obj,
                               __global const float2* r_px_now, __global const float4* r_frame_now,
                               __global const float4* r_frame_prev, int width, int height,
                               __global float4* rw_screen_prev, __global float4* rw_jacobian, int n) {
    int i = get_global_id(0);
    if (i >= n) return;  // n points; launches may be padded (gpu/context.py run_1d)
    float4 P = r_p_obj[i];
    int o = (int)P.w;
    if (o < 0) {
        rw_screen_prev[i] = (float4)(0.0f);
        rw_jacobian[i] = (float4)(0.0f);
        return;
    }
    float3 s = reproject(r_frame_prev, o, P.xyz);
    rw_screen_prev[i] = (float4)(s, (float)in_frustum(s, width, height));
    rw_jacobian[i] = reproject_jacobian(r_frame_now, r_frame_prev, o, P.xyz, r_n_obj[i].xyz, r_px_now[i]);
}
