// Pass "static_lit" (shading = relight, beyond the paper): where an object's shading at a fixed
// surface point does not change over time (every light still, the object still, and no specular
// term or a still camera: Scene.static_shading), its samples' static layer is replaced by the lit
// colour itself, with a zero normal and ks. Step 3 lights a reconstruction whose mean normal is
// zero as its colour unchanged (gather.cl relightL), so such an object's buffers amortize the
// lit colour, as the paper's colour buffers do (a still brick wall behind a moving box), and
// lighting a mean of bumped normals (Toksvig's approximation) is kept for the surfaces whose
// lighting changes.
//
// reads  r_p_obj        float4  the samples' surfaces (w: object or slot, -1 background)
//        r_color        float4  their lit colour (pass "shade": rgb, w = depth_view)
//        r_owner        int     the object of each object or slot (render.py d_owner)
//        r_static_lit   int     per object: 1 where its shading does not change
// writes rw_static      float4  [2i] albedo rgb, depth_view  -> rgb = the lit colour (depth kept)
//                               [2i + 1] normal, ks           -> 0
// over n samples (work-items past n return). Reference: tests/reference/amortized.py static_lit.

__kernel void static_lit(__global const float4* r_p_obj, __global const float4* r_color,
                         __global const int* r_owner, __global const int* r_static_lit,
                         __global float4* rw_static, int n) {
    int i = get_global_id(0);
    if (i >= n) return;  // launches are padded to a fixed local size (see gpu/context.py run_1d)
    float w = r_p_obj[i].w;
    if (w < 0.0f || !r_static_lit[r_owner[(int)w]]) return;
    rw_static[2 * i] = (float4)(r_color[i].xyz, rw_static[2 * i].w);
    rw_static[2 * i + 1] = (float4)(0.0f);
}
