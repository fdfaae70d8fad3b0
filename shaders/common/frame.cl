// Frame records and exact reprojection (SPEC §4).
//
// A frame record is an array of float4 rows describing frame t (layout from
// workbench.core.scene.FRAME_LAYOUT, passed as -D defines so host and device cannot drift):
//   FR_CAM+0..2     world->camera rows (OpenCV axes: x right, y down, z forward)
//   FR_INTR         (fx, fy, cx, cy); screen coordinates are continuous pixels, pixel p's center at p+0.5
//   FR_EYE          eye position (world)
//   FR_LIGHT        light position (world); FR_LIGHT_COLOR (rgb, ambient); FR_BACKGROUND (rgb)
//   FR_OBJ + FR_OBJ_STRIDE*o + 0..2   object->world rows; +3..5 world->object rows
// Depth is camera-space z ("depth_view").

#ifndef FRAME_CL
#define FRAME_CL

#include "common/fastmath.cl"

// {{{ transforms

inline float3 affine3(__global const float4* m, float3 p) {
    float4 ph = (float4)(p, 1.0f);
    return (float3)(dot(m[0], ph), dot(m[1], ph), dot(m[2], ph));
}

inline float3 linear3(__global const float4* m, float3 v) {
    return (float3)(dot(m[0].xyz, v), dot(m[1].xyz, v), dot(m[2].xyz, v));
}

inline float3 obj_to_world(__global const float4* fr, int o, float3 p_obj) {
    return affine3(fr + FR_OBJ + FR_OBJ_STRIDE * o, p_obj);
}

inline float3 world_to_obj(__global const float4* fr, int o, float3 p_world) {
    return affine3(fr + FR_OBJ + FR_OBJ_STRIDE * o + 3, p_world);
}

// Normals transform with the inverse transpose: n_world = (world->object linear part)^T n_obj.
inline float3 normal_to_world(__global const float4* fr, int o, float3 n_obj) {
    __global const float4* inv = fr + FR_OBJ + FR_OBJ_STRIDE * o + 3;
    return normalize(inv[0].xyz * n_obj.x + inv[1].xyz * n_obj.y + inv[2].xyz * n_obj.z);
}

// (x, y, depth_view) of a world point seen in frame fr.
inline float3 world_to_screen(__global const float4* fr, float3 p_world) {
    float3 pc = affine3(fr + FR_CAM, p_world);
    float4 k = fr[FR_INTR];
    float z = pc.z;
    float inv_z = (fm_abs(z) > 1e-20f) ? 1.0f / z : 0.0f;
    return (float3)(k.x * pc.x * inv_z + k.z, k.y * pc.y * inv_z + k.w, z);
}

// Unnormalized ray direction R^T K^-1 [x, y, 1]: a hit at parameter s has depth_view s.
inline float3 ray_dir(__global const float4* fr, float2 px) {
    float4 k = fr[FR_INTR];
    float a = (px.x - k.z) / k.x, b = (px.y - k.w) / k.y;
    return fr[FR_CAM + 0].xyz * a + fr[FR_CAM + 1].xyz * b + fr[FR_CAM + 2].xyz;
}

// }}}

// {{{ reprojection pi_{t-k}(x) and its Jacobian (eq. 14, 15)

// The surface point p_obj of object o, carried to frame fr_prev and projected there.
inline float3 reproject(__global const float4* fr_prev, int o, float3 p_obj) {
    return world_to_screen(fr_prev, obj_to_world(fr_prev, o, p_obj));
}

// Frustum test: in front of the camera and inside the image.
inline int in_frustum(float3 s, int width, int height) {
    return s.z > 1e-6f && s.x >= 0.0f && s.y >= 0.0f && s.x < (float)width && s.y < (float)height;
}

// The object a sample lies on (w of its p: an object or a deforming mesh's triangle slot, -1
// background), through r_owner (render.py d_owner): a deforming mesh's slots are its one object.
inline int owner_of(__global const int* r_owner, float w) { return w >= 0.0f ? r_owner[(int)w] : -1; }

// Depth test with a relative tolerance (a named parameter of each method).
inline int depth_matches(float depth_expected, float depth_stored, float rel_tol) {
    return fm_abs(depth_expected - depth_stored) <= rel_tol * fm_abs(depth_expected);
}

// Jacobian of pi_prev (eq. 15), analytic. The surface is its tangent plane at the hit: a ray
// through px_now + dx hits the plane at P + dP, dP/dx = u (I - d n^T / (n.d)) dd/dx (u: ray
// parameter, d: ray direction, dd/dx = R^T K^-1 e_x); dP is carried to fr_prev by the object's
// motion and projected with the derivative of the pinhole projection.

// Eq. 15 for a camera-space point (X, Y, Z), iz = 1/Z, moving by the camera-space tangents
// (dxx, dxy, dxz) per unit screen x and (dyx, dyy, dyz) per unit screen y: the pinhole projection
// f X/Z + c has the derivative f/Z (dX - X/Z dZ). One formula for every lane type: float here,
// float4 (the four buffers) and float8 (eight pixels) in gather.cl.
#define PROJECTION_DERIVATIVE(f, iz, X, dX, dZ) ((f) * (iz) * ((dX) - (X) * (iz) * (dZ)))
#define JACOBIAN(fx, fy, iz, X, Y, dxx, dxy, dxz, dyx, dyy, dyz, j00, j01, j10, j11) \
    do {                                                                          \
        (j00) = PROJECTION_DERIVATIVE(fx, iz, X, dxx, dxz);                      \
        (j10) = PROJECTION_DERIVATIVE(fy, iz, Y, dxy, dxz);                      \
        (j01) = PROJECTION_DERIVATIVE(fx, iz, X, dyx, dyz);                      \
        (j11) = PROJECTION_DERIVATIVE(fy, iz, Y, dyy, dyz);                      \
    } while (0)

// The surface's world-space tangents per unit screen x and y, the one form every pass uses: the
// ray d through the pixel meets the tangent plane (unit world normal nw, rel = hit - eye) at
// u = nw.rel / nw.d, and dP/dx = u (dd/dx - d (nw.dd/dx) / (nw.d)) with dd/dx = R^T K^-1 e_x
// (ddx, ddy: float3 per frame). A grazing ray keeps its sign, |nw.d| >= 1e-6 (the footprint is
// clamped later). T is float or float8; nw, d, rel, dpx, dpy anything with .x .y .z of T (float3,
// gather.cl's V8); DOT their dot product (gather keeps its own rounding: no built-in calls).
#define SURFACE_TANGENTS(T, DOT, nw, d, rel, ddx, ddy, dpx, dpy)                                       \
    do {                                                                                              \
        T den_ = DOT(nw, d);                                                                          \
        den_ = (den_ < 0.0f ? -den_ : den_) < 1e-6f ? (den_ < 0.0f ? (T)(-1e-6f) : (T)(1e-6f)) : den_; \
        T u_ = DOT(nw, rel) / den_;                                                                   \
        T sx_ = DOT(nw, ddx) / den_, sy_ = DOT(nw, ddy) / den_;                                       \
        (dpx).x = u_ * ((ddx).x - (d).x * sx_);                                                      \
        (dpx).y = u_ * ((ddx).y - (d).y * sx_);                                                      \
        (dpx).z = u_ * ((ddx).z - (d).z * sx_);                                                      \
        (dpy).x = u_ * ((ddy).x - (d).x * sy_);                                                      \
        (dpy).y = u_ * ((ddy).y - (d).y * sy_);                                                      \
        (dpy).z = u_ * ((ddy).z - (d).z * sy_);                                                      \
    } while (0)

// Object-space surface tangents per unit screen x and per unit screen y at frame fr_now.
inline void surface_tangents(__global const float4* fr_now, int o, float3 p_obj, float3 n_obj,
                             float2 px_now, float3* t_x, float3* t_y) {
    float3 pw = obj_to_world(fr_now, o, p_obj);
    float3 nw = normal_to_world(fr_now, o, n_obj);
    float3 d = ray_dir(fr_now, px_now);
    float4 k = fr_now[FR_INTR];
    float3 rel = pw - fr_now[FR_EYE].xyz;
    float3 ddx = fr_now[FR_CAM + 0].xyz / k.x, ddy = fr_now[FR_CAM + 1].xyz / k.y;
    float3 dpx, dpy;
    SURFACE_TANGENTS(float, dot, nw, d, rel, ddx, ddy, dpx, dpy);
    __global const float4* inv = fr_now + FR_OBJ + FR_OBJ_STRIDE * o + 3;
    *t_x = linear3(inv, dpx);
    *t_y = linear3(inv, dpy);
}

// J = d pi_prev / d x_now as (J00, J01, J10, J11), rows: d x', d y'.
inline float4 jacobian_in(__global const float4* fr_prev, int o, float3 p_obj, float3 t_x, float3 t_y) {
    __global const float4* model = fr_prev + FR_OBJ + FR_OBJ_STRIDE * o;
    float3 pc = affine3(fr_prev + FR_CAM, affine3(model, p_obj));
    float3 cx = linear3(fr_prev + FR_CAM, linear3(model, t_x));
    float3 cy = linear3(fr_prev + FR_CAM, linear3(model, t_y));
    float4 k = fr_prev[FR_INTR];
    float iz = (fm_abs(pc.z) > 1e-20f) ? 1.0f / pc.z : 0.0f;
    float j00, j01, j10, j11;
    JACOBIAN(k.x, k.y, iz, pc.x, pc.y, cx.x, cx.y, cx.z, cy.x, cy.y, cy.z, j00, j01, j10, j11);
    return (float4)(j00, j01, j10, j11);
}

inline float4 reproject_jacobian(__global const float4* fr_now, __global const float4* fr_prev,
                                 int o, float3 p_obj, float3 n_obj, float2 px_now) {
    float3 t_x, t_y;
    surface_tangents(fr_now, o, p_obj, n_obj, px_now, &t_x, &t_y);
    return jacobian_in(fr_prev, o, p_obj, t_x, t_y);
}

// }}}

#endif
