// Pass "derive": the surfaces at the pixel center x_c = p + 1/2 and at the quadrant center
// x_q = x_c + phi_i from the one surface the frame casts, the sample's at x_q + g_t (§5.1).
//
// The paper rasterizes once per frame, at the jittered position, and gets the reprojection
// coordinates of x_q and x_c by offsetting interpolated vertex attributes (§5.1: "the vertex
// shader computes the reprojection coordinates"; eq. 14 with pi(x_q) = pi(x_q + g) - J g).
// Here the sample's tangent plane (its point and shading normal at frame t) is met by the rays
// through x_c and x_q: exact where the surface is planar over that half pixel (the brick walls,
// every triangle's interior of a flat mesh), first order on curved ones, and, as in the paper,
// an extension of the sample's surface where another one lies at x_c (silhouettes): there the
// depth test of pass "gather" fails against the buffers and §5.3's adaptive samples are real
// rays. It saves two of the three ray casts per pixel (SPEC §4's exact reprojection applies to
// the derived point, which is carried to tau_k by its object's transform as before).
//
// reads  r_p_sample, r_n_sample  float4  surface at the sample (pass "surface": p.w = object or -1,
//                                        n.w = depth_view)
//        r_frame                 float4  frame record of frame t (FRAME_LAYOUT)
// writes rw_p_center, rw_n_center, rw_p_quad, rw_n_quad  float4, in pass "surface"'s layout
//        (the sample's object and normal; n.w = the derived depth_view, at most DEPTH_MAX)
// Parameters: width, (phi_x, phi_y) = phi_i.
// Where the plane is met at a grazing angle (|n.d| < 1e-6) or behind the eye, the sample's own
// point stands in (its reprojection is then off by under a pixel and the depth test decides).
// No built-in calls but sqrt: on PoCL they are library calls that keep the work-group loop from
// vectorizing (common/fastmath.cl); dot() is written out.

#include "common/frame.cl"

#define DEPTH_MAX 65504.0f  // largest half float: the buffers keep depth in half precision

FM_INLINE float d_dot3(float3 a, float3 b) { return a.x * b.x + a.y * b.y + a.z * b.z; }

// The point of the plane (through pw with normal nw, h = nw.(pw - eye)) on the ray through px,
// in object space, with its depth_view in w.
FM_INLINE float4 plane_point(__global const float4* fr, __global const float4* inv, float3 p_obj, float depth_s,
                             float3 pw, float3 nw, float h, float2 px) {
    float4 k = fr[FR_INTR];
    float a = (px.x - k.z) / k.x, b = (px.y - k.w) / k.y;
    float3 d = fr[FR_CAM + 0].xyz * a + fr[FR_CAM + 1].xyz * b + fr[FR_CAM + 2].xyz;
    float den = d_dot3(nw, d);
    float u = den != 0.0f ? h / den : 0.0f;
    if (!(fm_abs(den) >= 1e-6f) || !(u > 0.0f)) return (float4)(p_obj, depth_s);
    // Offset from the sample's point, not eye + u d from the origin: precise where x is near it.
    float3 dw = (fr[FR_EYE].xyz - pw) + u * d;
    float3 dp = (float3)(d_dot3(inv[0].xyz, dw), d_dot3(inv[1].xyz, dw), d_dot3(inv[2].xyz, dw));
    return (float4)(p_obj + dp, fm_min(u, DEPTH_MAX));
}

__kernel void derive(__global const float4* r_p_sample, __global const float4* r_n_sample,
                     __global const float4* r_frame, int width, float phi_x, float phi_y,
                     __global float4* rw_p_center, __global float4* rw_n_center,
                     __global float4* rw_p_quad, __global float4* rw_n_quad) {
    int x = get_global_id(0), y = get_global_id(1);
    int p = y * width + x;
    float4 P = r_p_sample[p], N = r_n_sample[p];
    int o = (int)P.w;
    float4 pc = P, pq = P, nc = N, nq = N;
    if (o >= 0) {
        __global const float4* m = r_frame + FR_OBJ + FR_OBJ_STRIDE * o;
        __global const float4* inv = m + 3;  // world -> object rows; their linear part maps offsets
        float3 pw = (float3)(d_dot3(m[0].xyz, P.xyz) + m[0].w, d_dot3(m[1].xyz, P.xyz) + m[1].w,
                             d_dot3(m[2].xyz, P.xyz) + m[2].w);
        // Normals transform with the inverse transpose (frame.cl normal_to_world); unit length,
        // so the grazing test below means the same for every object scale.
        float3 nw = inv[0].xyz * N.x + inv[1].xyz * N.y + inv[2].xyz * N.z;
        nw *= 1.0f / sqrt(d_dot3(nw, nw));
        float h = d_dot3(nw, pw - r_frame[FR_EYE].xyz);
        float2 xc = (float2)((float)x + 0.5f, (float)y + 0.5f);
        float4 c = plane_point(r_frame, inv, P.xyz, N.w, pw, nw, h, xc);
        float4 q = plane_point(r_frame, inv, P.xyz, N.w, pw, nw, h, xc + (float2)(phi_x, phi_y));
        pc = (float4)(c.xyz, P.w);
        pq = (float4)(q.xyz, P.w);
        nc.w = c.w;
        nq.w = q.w;
    }
    rw_p_center[p] = pc;
    rw_n_center[p] = nc;
    rw_p_quad[p] = pq;
    rw_n_quad[p] = nq;
}
