// Pass "surface": object-space point, normal and depth of each ray hit (SPEC §4).
//
// reads  r_geometry_id, r_primitive_id (uint; 0xffffffff = miss), r_uv (float2 barycentrics),
//        r_t_hit (float, = depth_view for unnormalized rays), r_vertices, r_normals (float4, object space),
//        r_triangles (int4: global vertex indices), r_tri_offset (int, per object)
// writes rw_p_obj (float4: xyz, w = object index or -1 for background)
//        rw_n_obj (float4: interpolated unit normal, w = depth_view, 0 for background)
// Hit point = (1-u-v) V0 + u V1 + v V2 (Open3D's barycentric convention).

__kernel void surface(__global const uint* r_geometry_id, __global const uint* r_primitive_id,
                      __global const float2* r_uv, __global const float* r_t_hit,
                      __global const float4* r_vertices, __global const float4* r_normals,
                      __global const int4* r_triangles, __global const int* r_tri_offset,
                      __global float4* rw_p_obj, __global float4* rw_n_obj, int n) {
    int i = get_global_id(0);
    if (i >= n) return;  // launches are padded to a fixed local size (see gpu/context.py run_1d)
    uint g = r_geometry_id[i];
    if (g == 0xffffffffu) {
        rw_p_obj[i] = (float4)(0.0f, 0.0f, 0.0f, -1.0f);
        rw_n_obj[i] = (float4)(0.0f, 0.0f, 1.0f, 0.0f);
        return;
    }
    int4 tri = r_triangles[r_tri_offset[g] + (int)r_primitive_id[i]];
    float u = r_uv[i].x, v = r_uv[i].y, w = 1.0f - u - v;
    float3 p = w * r_vertices[tri.x].xyz + u * r_vertices[tri.y].xyz + v * r_vertices[tri.z].xyz;
    float3 nrm = w * r_normals[tri.x].xyz + u * r_normals[tri.y].xyz + v * r_normals[tri.z].xyz;
    rw_p_obj[i] = (float4)(p, (float)g);
    rw_n_obj[i] = (float4)(normalize(nrm), r_t_hit[i]);
}
