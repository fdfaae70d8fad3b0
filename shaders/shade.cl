// Pass "shade": the procedural shader at each surface sample (SPEC §5).
//
// reads  r_p_obj, r_n_obj (from pass "surface"), r_frame (frame record of the sample's frame),
//        r_material (int per object: MaterialInfo.id), r_params (8 floats per object)
// writes rw_color (float4: rgb, w = depth_view; background colour and depth 0 on a miss)
// Static layer: material_static_L() (albedo, bump); dynamic layer: lighting_L() at frame t, or
// a user shader's own lighting (MT_USER_LIGHTING, user_lighting_L).
// STATIC_OUT (amortized supersampling's shading = relight / static, §6 intro): also writes
// rw_static (an unused dummy otherwise), two float4 per sample: [2i] albedo rgb, depth_view; [2i + 1] the bumped
// object-space normal (unit, not flipped to the camera's side), ks. Zero on a miss.
//
// LANES samples per work-item (common/lanes.cl): one on a GPU; eight on PoCL, through the
// 8-lane forms of shaders/materials.cl (a one-sample material never vectorizes across
// work-items there; the 8-lane form runs 4-6× faster per sample). Both give the same bits.
// Lanes past n or on background run the material on a dummy point and are not stored.

#include "common/frame.cl"
#include "materials.cl"

// {{{ the recipe

// Lane l's sample: object-space point and normal, its object (-1: background), and the
// material (kind, parameter offset) to run there (object 0's for background lanes).
inline void load_sample(__global const float4* r_p_obj, __global const float4* r_n_obj,
                        __global const int* r_material, int i, int n, float* px, float* py, float* pz,
                        float* nx, float* ny, float* nz, int* obj, int* kind, int* off) {
    float4 P = (i < n) ? r_p_obj[i] : (float4)(0.0f, 0.0f, 0.0f, -1.0f);
    float4 N = (i < n) ? r_n_obj[i] : (float4)(0.0f, 0.0f, 1.0f, 0.0f);
    int o = (int)P.w;
    int os = o < 0 ? 0 : o;
    *px = P.x; *py = P.y; *pz = P.z;
    *nx = N.x; *ny = N.y; *nz = N.z;
    *obj = o;
    *kind = r_material[os];
    *off = 8 * os;
}

// The lit side: the bumped normal b and the point in world space, the normal flipped to the
// side the camera sees (two-sided surfaces; n is the geometric normal).
inline void to_world(__global const float4* r_frame, int obj, float3 p, float3 n, float3 b, float3* pw,
                     float3* nw) {
    int os = obj < 0 ? 0 : obj;
    float3 eye = r_frame[FR_EYE].xyz;
    *pw = obj_to_world(r_frame, os, p);
    *nw = normal_to_world(r_frame, os, b);
    if (dot(normal_to_world(r_frame, os, n), eye - *pw) < 0.0f) *nw = -*nw;
}

// }}}

__kernel void shade(__global const float4* r_p_obj, __global const float4* r_n_obj,
                    __global const float4* r_frame, __global const int* r_material,
                    __global const float* r_params, __global float4* rw_color,
                    __global float4* rw_static,  // written only with STATIC_OUT (else a dummy)
                    int n) {
    int base = get_global_id(0) * LANES;
    if (base >= n) return;  // launches are padded to a fixed local size (see gpu/context.py run_1d)
    float px[LANES], py[LANES], pz[LANES], nx[LANES], ny[LANES], nz[LANES];
    int kind[LANES], off[LANES], obj[LANES];
    for (int l = 0; l < LANES; ++l)
        load_sample(r_p_obj, r_n_obj, r_material, base + l, n, &px[l], &py[l], &pz[l], &nx[l], &ny[l], &nz[l],
                    &obj[l], &kind[l], &off[l]);

    // Static layer (§6): albedo, bumped normal, ks, shininess.
    MaterialL m;
    material_static_L(vloadL(0, kind), vloadL(0, px), vloadL(0, py), vloadL(0, pz), vloadL(0, nx),
                      vloadL(0, ny), vloadL(0, nz), r_params, vloadL(0, off), &m);
    float bx[LANES], by[LANES], bz[LANES];
    vstoreL(m.nx, 0, bx); vstoreL(m.ny, 0, by); vstoreL(m.nz, 0, bz);

    // Dynamic layer at frame t: Blinn-Phong in world space.
    float wx[LANES], wy[LANES], wz[LANES], nwx[LANES], nwy[LANES], nwz[LANES];
    for (int l = 0; l < LANES; ++l) {
        float3 pw, nw;
        to_world(r_frame, obj[l], (float3)(px[l], py[l], pz[l]), (float3)(nx[l], ny[l], nz[l]),
                 (float3)(bx[l], by[l], bz[l]), &pw, &nw);
        wx[l] = pw.x; wy[l] = pw.y; wz[l] = pw.z;
        nwx[l] = nw.x; nwy[l] = nw.y; nwz[l] = nw.z;
    }
    float4 lc = r_frame[FR_LIGHT_COLOR];
    floatL cr, cg, cb;
    lighting_L(&m, vloadL(0, nwx), vloadL(0, nwy), vloadL(0, nwz), vloadL(0, wx), vloadL(0, wy),
               vloadL(0, wz), r_frame[FR_EYE].xyz, r_frame[FR_LIGHT].xyz, lc.xyz, lc.w, &cr, &cg, &cb);
#ifdef MT_USER_LIGHTING
    uint lit = 0u;  // the stored lanes: user lightings only there
    for (int k = 0; k < LANES; ++k) lit |= (base + k < n && obj[k] >= 0) ? 1u << k : 0u;
    user_lighting_L(vloadL(0, kind), &m, vloadL(0, nwx), vloadL(0, nwy), vloadL(0, nwz), vloadL(0, wx),
                    vloadL(0, wy), vloadL(0, wz), r_frame[FR_EYE].xyz, r_frame[FR_LIGHT].xyz, lc.xyz, lc.w,
                    r_params, vloadL(0, off), lit, &cr, &cg, &cb);
#endif
    float r[LANES], g[LANES], b[LANES];
    vstoreL(cr, 0, r); vstoreL(cg, 0, g); vstoreL(cb, 0, b);
#ifdef STATIC_OUT
    float ar[LANES], ag[LANES], ab[LANES], ks[LANES];
    vstoreL(m.ar, 0, ar); vstoreL(m.ag, 0, ag); vstoreL(m.ab, 0, ab); vstoreL(m.ks, 0, ks);
#endif
    float3 bg = r_frame[FR_BACKGROUND].xyz;
    for (int l = 0; l < LANES; ++l) {
        int i = base + l;
        if (i >= n) break;
        float depth = r_n_obj[i].w;
        rw_color[i] = obj[l] < 0 ? (float4)(bg, 0.0f) : (float4)(r[l], g[l], b[l], depth);
#ifdef STATIC_OUT
        rw_static[2 * i] = obj[l] < 0 ? (float4)(0.0f) : (float4)(ar[l], ag[l], ab[l], depth);
        rw_static[2 * i + 1] = obj[l] < 0 ? (float4)(0.0f) : (float4)(bx[l], by[l], bz[l], ks[l]);
#endif
    }
}
