// Pass "shade": the procedural shader at each surface sample (SPEC §5).
//
// reads  r_p_obj, r_n_obj (from pass "surface"), r_frame (frame record of the sample's frame),
//        r_material (int per object: MaterialInfo.id), r_params (8 floats per object)
// writes rw_color (float4: rgb, w = depth_view; background colour and depth 0 on a miss)
// Static layer: material_<name>() (albedo, bump); dynamic layer: lighting() at frame t.
// Built with -DSINGLE_MATERIAL=id when every object of the scene has the same material.

#include "common/frame.cl"
#include "materials.cl"

__kernel void shade(__global const float4* r_p_obj, __global const float4* r_n_obj,
                    __global const float4* r_frame, __global const int* r_material,
                    __global const float* r_params, __global float4* rw_color, int n) {
    int i = get_global_id(0);
    if (i >= n) return;  // launches are padded to a fixed local size (see gpu/context.py run_1d)
    float4 P = r_p_obj[i];
    float4 N = r_n_obj[i];
    int o = (int)P.w;
    if (o < 0) {
        rw_color[i] = (float4)(r_frame[FR_BACKGROUND].xyz, 0.0f);
        return;
    }
    Material m;
    __global const float* prm = r_params + 8 * o;
#ifdef SINGLE_MATERIAL
    // One material in the scene: no per-sample switch, so PoCL vectorizes the work-group loop.
    material_static(SINGLE_MATERIAL, P.xyz, N.xyz, prm, &m);
#else
    material_static(r_material[o], P.xyz, N.xyz, prm, &m);
#endif
    float3 pw = obj_to_world(r_frame, o, P.xyz);
    float3 eye = r_frame[FR_EYE].xyz;
    float3 nw = normal_to_world(r_frame, o, m.normal);
    // Two-sided surfaces: light the side the camera sees.
    if (dot(normal_to_world(r_frame, o, N.xyz), eye - pw) < 0.0f) nw = -nw;
    float4 lc = r_frame[FR_LIGHT_COLOR];
    float3 c = lighting(m, nw, pw, eye, r_frame[FR_LIGHT].xyz, lc.xyz, lc.w);
    rw_color[i] = (float4)(c, N.w);
}
