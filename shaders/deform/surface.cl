// Pass "surface" for scenes with deforming meshes (workbench/deform.py; SPEC §3, §4): as
// shaders/surface.cl, and for a hit on a deforming object
//   - the point is the rest-pose point with the hit's barycentrics (materials stay on the surface),
//   - p_obj.w is the hit triangle's slot (r_slot_base[object] + triangle): the frame record holds
//     each slot's rest -> world map at that frame, so reprojecting p_obj with any frame's record
//     gives the point with the same barycentrics on that frame's triangle (exact reprojection),
//   - the normal is the frame's interpolated vertex normal (r_normals_t, object space of the
//     object at frame t), pulled back into the slot's rest space by the transpose of the slot's
//     linear map, so that normal_to_world() of the slot gives it back.
// Rigid objects (r_slot_base = -1) get exactly what shaders/surface.cl writes.
//
// reads  r_geometry_id, r_primitive_id, r_uv, r_t_hit, r_vertices, r_normals, r_triangles,
//        r_tri_offset (as surface.cl), r_slot_base (int per object), r_normals_t (float4 per
//        vertex), r_frame (frame record of the hits' frame, slots included)
// writes rw_p_obj (xyz, w = object or slot index, -1 background), rw_n_obj (unit normal, w = depth_view)

#include "common/frame.cl"

__kernel void surface_deform(__global const uint* r_geometry_id, __global const uint* r_primitive_id,
                             __global const float2* r_uv, __global const float* r_t_hit,
                             __global const float4* r_vertices, __global const float4* r_normals,
                             __global const int4* r_triangles, __global const int* r_tri_offset,
                             __global const int* r_slot_base, __global const float4* r_normals_t,
                             __global const float4* r_frame, __global float4* rw_p_obj,
                             __global float4* rw_n_obj, int n) {
    int i = get_global_id(0);
    if (i >= n) return;  // launches are padded to a fixed local size (see gpu/context.py run_1d)
    uint g = r_geometry_id[i];
    if (g == 0xffffffffu) {
        rw_p_obj[i] = (float4)(0.0f, 0.0f, 0.0f, -1.0f);
        rw_n_obj[i] = (float4)(0.0f, 0.0f, 1.0f, 0.0f);
        return;
    }
    int prim = (int)r_primitive_id[i];
    int4 tri = r_triangles[r_tri_offset[g] + prim];
    float u = r_uv[i].x, v = r_uv[i].y, w = 1.0f - u - v;
    float3 p = w * r_vertices[tri.x].xyz + u * r_vertices[tri.y].xyz + v * r_vertices[tri.z].xyz;
    int base = r_slot_base[g];
    if (base < 0) {
        float3 nrm = w * r_normals[tri.x].xyz + u * r_normals[tri.y].xyz + v * r_normals[tri.z].xyz;
        rw_p_obj[i] = (float4)(p, (float)g);
        rw_n_obj[i] = (float4)(normalize(nrm), r_t_hit[i]);
        return;
    }
    int s = base + prim;
    float3 nt = w * r_normals_t[tri.x].xyz + u * r_normals_t[tri.y].xyz + v * r_normals_t[tri.z].xyz;
    float3 nw = normal_to_world(r_frame, (int)g, nt);
    __global const float4* m = r_frame + FR_OBJ + FR_OBJ_STRIDE * s;  // the slot's rest -> world rows
    float3 nr = m[0].xyz * nw.x + m[1].xyz * nw.y + m[2].xyz * nw.z;  // (linear part)^T n_world
    rw_p_obj[i] = (float4)(p, (float)s);
    rw_n_obj[i] = (float4)(normalize(nr), r_t_hit[i]);
}
