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

// {{{ Catmull-Rom history fetch (TAA and the amortized edge history)

// Catmull-Rom weights of the taps at -1, 0, 1, 2 around a fractional position f in [0, 1).
inline float4 catmull_rom_weights(float f) {
    float f2 = f * f, f3 = f2 * f;
    return (float4)(-0.5f * f + f2 - 0.5f * f3, 1.0f - 2.5f * f2 + 1.5f * f3, 0.5f * f + 2.0f * f2 - 1.5f * f3,
                    -0.5f * f2 + 0.5f * f3);
}

// Catmull-Rom rgb of a history at texel-space u (the 16 taps q + (i, j), i, j in -1..2, around
// q = floor(u), clamped to the edge). The depth test reads the inner 2×2 of the same taps with
// bilinear weights, as jittered reprojection does: Catmull-Rom would ring across depth edges.
// 0 marks a texel never written or background; only texels with bilinear weight count.
// (Rows of named taps, not arrays: private arrays measured ~20 % slower on PoCL.)
// A template over the history's storage: DEFINE_CATMULL_ROM(name, texel) defines
// name(buf, width, height, u, &depth, &min_depth) on texels read by texel(buf, width, height, x, y)
// (float4: rgb, depth; clamped to the edge): TAA's half4 history here, the edge history's packed
// one in amortized/resolve.cl.
#define DEFINE_CATMULL_ROM(name, texel)                                                              \
    inline float3 name##_row(__global const half* buf, int width, int height, int x, int y, float4 wx, \
                             float* depth_x0, float* depth_x1) {                                     \
        float4 a = texel(buf, width, height, x - 1, y), b = texel(buf, width, height, x, y);        \
        float4 c = texel(buf, width, height, x + 1, y), d = texel(buf, width, height, x + 2, y);    \
        *depth_x0 = b.w;                                                                             \
        *depth_x1 = c.w;                                                                             \
        return wx.x * a.xyz + wx.y * b.xyz + wx.z * c.xyz + wx.w * d.xyz;                           \
    }                                                                                                \
    inline float3 name(__global const half* buf, int width, int height, float2 u, float* depth,     \
                       float* min_depth) {                                                           \
        float qx = fm_floor(u.x), qy = fm_floor(u.y);                                                \
        float fx = u.x - qx, fy = u.y - qy;                                                          \
        int x = (int)qx, y = (int)qy;                                                                \
        float4 wx = catmull_rom_weights(fx), wy = catmull_rom_weights(fy);                           \
        float d00, d10, d01, d11, outer0, outer1;                                                    \
        float3 rgb = wy.x * name##_row(buf, width, height, x, y - 1, wx, &outer0, &outer1);          \
        rgb += wy.y * name##_row(buf, width, height, x, y, wx, &d00, &d10);                          \
        rgb += wy.z * name##_row(buf, width, height, x, y + 1, wx, &d01, &d11);                      \
        rgb += wy.w * name##_row(buf, width, height, x, y + 2, wx, &outer0, &outer1);                \
        float top = d00 + (d10 - d00) * fx, bottom = d01 + (d11 - d01) * fx;                        \
        *depth = top + (bottom - top) * fy;                                                          \
        float md = d00; /* (1 - fx)(1 - fy) > 0 always */                                            \
        if (fx > 0.0f) md = fm_min(md, d10);                                                         \
        if (fy > 0.0f) md = fm_min(md, d01);                                                         \
        if (fx > 0.0f && fy > 0.0f) md = fm_min(md, d11);                                            \
        *min_depth = md;                                                                             \
        return rgb;                                                                                  \
    }

DEFINE_CATMULL_ROM(history_catmull_rom, texel_half4)

// }}}

#endif
