// Bilinear fetches from half-float RGBA buffers (colour in rgb, depth_view in a, as in §7).
//
// Texel space: texel q = (x, y) of a width×height buffer is at position q; a screen position s
// maps to texel space as s - 0.5 (minus the buffer's subpixel offset phi for subpixel buffers).
// Addressing clamps to the edge. vload_half4 reads 16-bit floats into float4 (PoCL has no
// cl_khr_fp16, but vload_half/vstore_half work on plain buffers).

#ifndef FETCH_CL
#define FETCH_CL

#include "common/fastmath.cl"

inline float4 texel_half4(__global const half* buf, int width, int height, int x, int y) {
    x = fm_iclamp(x, 0, width - 1);
    y = fm_iclamp(y, 0, height - 1);
    return vload_half4(y * width + x, buf);
}

// Standard bilinear interpolation at texel-space position u (what eq. 18 calls b(.)), which also
// returns the smallest depth of the texels it weights: 0 marks a texel never written or
// background, which never reprojects.
inline float4 bilinear_half4_min_depth(__global const half* buf, int width, int height, float2 u,
                                       float* min_depth) {
    float qx = fm_floor(u.x), qy = fm_floor(u.y);
    float fx = u.x - qx, fy = u.y - qy;
    int x = (int)qx, y = (int)qy;
    float4 a = texel_half4(buf, width, height, x, y);
    float4 b = texel_half4(buf, width, height, x + 1, y);
    float4 c = texel_half4(buf, width, height, x, y + 1);
    float4 d = texel_half4(buf, width, height, x + 1, y + 1);
    // Only texels with weight count: a zero-weight background texel must not fail a fetch that
    // does not use it (with r = 1/2 the tent's o_k is 0 or 1, leaving one row or column at 0).
    float md = a.w;  // (1 - fx)(1 - fy) > 0 always
    if (fx > 0.0f) md = fm_min(md, b.w);
    if (fy > 0.0f) md = fm_min(md, c.w);
    if (fx > 0.0f && fy > 0.0f) md = fm_min(md, d.w);
    *min_depth = md;
    float4 top = a + (b - a) * fx, bottom = c + (d - c) * fx;
    return top + (bottom - top) * fy;
}

#endif
