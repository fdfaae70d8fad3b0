// Pass "shade": the procedural shader at each surface sample (SPEC §5).
//
// reads  r_p_obj, r_n_obj (from pass "surface"), r_frame (frame record of the sample's frame),
//        r_material (int per object: MaterialInfo.id), r_params (8 floats per object)
// writes rw_color (float4: rgb, w = depth_view; background colour and depth 0 on a miss)
// Static layer: material_static_x8() (albedo, bump); dynamic layer: lighting_x8() at frame t, or
// a user shader's own lighting (MT_USER_LIGHTING, mt_user_lighting_x8).
// STATIC_OUT (amortized supersampling's shading = relight / static, §6 intro): also writes
// rw_static (an unused dummy otherwise), two float4 per sample: [2i] albedo rgb, depth_view; [2i + 1] the bumped
// object-space normal (unit, not flipped to the camera's side), ks. Zero on a miss.
//
// Eight samples per work-item through the explicit 8-lane forms of shaders/materials.cl: on
// PoCL a one-sample material never vectorizes across work-items, the 8-lane form runs 4-6×
// faster per sample (see materials.cl). Lanes past n or on background run the material on a
// dummy point and are not stored as shaded.

#include "common/frame.cl"
#include "materials.cl"

#define LANES 8

__kernel void shade(__global const float4* r_p_obj, __global const float4* r_n_obj,
                    __global const float4* r_frame, __global const int* r_material,
                    __global const float* r_params, __global float4* rw_color,
                    __global float4* rw_static,  // written only with STATIC_OUT (else a dummy)
                    int n) {
    int base = get_global_id(0) * LANES;
    if (base >= n) return;  // launches are padded to a fixed local size (see gpu/context.py run_1d)
    float px[LANES], py[LANES], pz[LANES], nx[LANES], ny[LANES], nz[LANES];
    int kind[LANES], off[LANES], obj[LANES];
    for (int k = 0; k < LANES; ++k) {
        int i = base + k;
        float4 P = (i < n) ? r_p_obj[i] : (float4)(0.0f, 0.0f, 0.0f, -1.0f);
        float4 N = (i < n) ? r_n_obj[i] : (float4)(0.0f, 0.0f, 1.0f, 0.0f);
        int o = (int)P.w;
        obj[k] = o;
        int os = o < 0 ? 0 : o;  // background lanes shade object 0's material at a dummy point
        px[k] = P.x; py[k] = P.y; pz[k] = P.z;
        nx[k] = N.x; ny[k] = N.y; nz[k] = N.z;
        kind[k] = r_material[os];
        off[k] = 8 * os;
    }
    Material_x8 m;
    material_static_x8(vload8(0, kind), vload8(0, px), vload8(0, py), vload8(0, pz), vload8(0, nx),
                       vload8(0, ny), vload8(0, nz), r_params, vload8(0, off), &m);
    float bx[LANES], by[LANES], bz[LANES];
    vstore8(m.nx, 0, bx); vstore8(m.ny, 0, by); vstore8(m.nz, 0, bz);
#ifdef STATIC_OUT
    float ar[LANES], ag[LANES], ab[LANES], ks[LANES];
    vstore8(m.ar, 0, ar); vstore8(m.ag, 0, ag); vstore8(m.ab, 0, ab); vstore8(m.ks, 0, ks);
#endif
    float wx[LANES], wy[LANES], wz[LANES], nwx[LANES], nwy[LANES], nwz[LANES];
    float3 eye = r_frame[FR_EYE].xyz;
    for (int k = 0; k < LANES; ++k) {
        int os = obj[k] < 0 ? 0 : obj[k];
        float3 pw = obj_to_world(r_frame, os, (float3)(px[k], py[k], pz[k]));
        float3 nw = normal_to_world(r_frame, os, (float3)(bx[k], by[k], bz[k]));
        // Two-sided surfaces: light the side the camera sees.
        if (dot(normal_to_world(r_frame, os, (float3)(nx[k], ny[k], nz[k])), eye - pw) < 0.0f) nw = -nw;
        wx[k] = pw.x; wy[k] = pw.y; wz[k] = pw.z;
        nwx[k] = nw.x; nwy[k] = nw.y; nwz[k] = nw.z;
    }
    float4 lc = r_frame[FR_LIGHT_COLOR];
    float8 cr, cg, cb;
    lighting_x8(&m, vload8(0, nwx), vload8(0, nwy), vload8(0, nwz), vload8(0, wx), vload8(0, wy),
                vload8(0, wz), eye, r_frame[FR_LIGHT].xyz, lc.xyz, lc.w, &cr, &cg, &cb);
#ifdef MT_USER_LIGHTING
    uint lit = 0u;  // the stored lanes: user lightings only there
    for (int k = 0; k < LANES; ++k) lit |= (base + k < n && obj[k] >= 0) ? 1u << k : 0u;
    mt_user_lighting_x8(vload8(0, kind), &m, vload8(0, nwx), vload8(0, nwy), vload8(0, nwz), vload8(0, wx),
                        vload8(0, wy), vload8(0, wz), eye, r_frame[FR_LIGHT].xyz, lc.xyz, lc.w, r_params,
                        vload8(0, off), lit, &cr, &cg, &cb);
#endif
    float r[LANES], g[LANES], b[LANES];
    vstore8(cr, 0, r); vstore8(cg, 0, g); vstore8(cb, 0, b);
    float3 bg = r_frame[FR_BACKGROUND].xyz;
    for (int k = 0; k < LANES; ++k) {
        int i = base + k;
        if (i >= n) break;
        float depth = r_n_obj[i].w;
        rw_color[i] = obj[k] < 0 ? (float4)(bg, 0.0f) : (float4)(r[k], g[k], b[k], depth);
#ifdef STATIC_OUT
        rw_static[2 * i] = obj[k] < 0 ? (float4)(0.0f) : (float4)(ar[k], ag[k], ab[k], depth);
        rw_static[2 * i + 1] = obj[k] < 0 ? (float4)(0.0f) : (float4)(bx[k], by[k], bz[k], ks[k]);
#endif
    }
}
