// Pass "taa_update": temporal antialiasing with neighbourhood variance clipping (Karis 2014,
// Salvi 2016), a modern baseline beside the paper's methods (SPEC §6, last paragraph).
//
// reads  r_sample (float4: rgb of this frame's jittered samples, one Halton offset for all pixels;
//                  w = depth_view)
//        r_p_center, r_n_center (float4: surface at the pixel center; w of p = object index or -1,
//                  w of n = depth_view)
//        r_frame_prev (frame record of t-1), r_history (half4 ping: rgb output of t-1, a = depth_view)
// writes rw_history (half4 pong), rw_color (float4 output), rw_fail (uchar: 1 where pi_{t-1}(p) = empty)
// params have_history (0 on the first frame), alpha (blend of eq. 1), gamma (box half-width in
//        standard deviations), depth_tol (relative)
//
// Steps per pixel, in order: reproject the history with a 16-tap Catmull-Rom filter
// (history_catmull_rom), test frustum and depth, clip it toward the mean of the 3×3 current
// samples in YCoCg (neighbourhood_ycocg, clip_toward_center), blend with the fresh sample.

#include "common/frame.cl"
#include "common/fetch.cl"

// Added to the box half-extent: a flat neighbourhood (sigma = 0) clips onto its mean without 0/0.
#define CLIP_EPS 1e-6f

// {{{ colour space

inline float3 rgb_to_ycocg(float3 c) {
    return (float3)(0.25f * c.x + 0.5f * c.y + 0.25f * c.z, 0.5f * c.x - 0.5f * c.z,
                    -0.25f * c.x + 0.5f * c.y - 0.25f * c.z);
}

inline float3 ycocg_to_rgb(float3 c) {
    return (float3)(c.x + c.y - c.z, c.x + c.z, c.x - c.y - c.z);
}

// }}}

// {{{ history reprojection

// history_catmull_rom: common/fetch.cl (shared with amortized supersampling's edge history).

// }}}

// {{{ neighbourhood clipping

// Mean and standard deviation of the 3×3 current samples around (x, y) in YCoCg, clamped to the
// edge; two passes (sigma^2 = mean of (c - mu)^2) so a flat patch gives sigma = 0, not float noise.
inline void neighbourhood_ycocg(__global const float4* r_sample, int width, int height, int x, int y, float3* mu,
                                float3* sigma) {
    int xl = fm_imax(x - 1, 0), xr = fm_imin(x + 1, width - 1);
    int ra = fm_imax(y - 1, 0) * width, rb = y * width, rc = fm_imin(y + 1, height - 1) * width;
    float3 c0 = rgb_to_ycocg(r_sample[ra + xl].xyz), c1 = rgb_to_ycocg(r_sample[ra + x].xyz);
    float3 c2 = rgb_to_ycocg(r_sample[ra + xr].xyz), c3 = rgb_to_ycocg(r_sample[rb + xl].xyz);
    float3 c4 = rgb_to_ycocg(r_sample[rb + x].xyz), c5 = rgb_to_ycocg(r_sample[rb + xr].xyz);
    float3 c6 = rgb_to_ycocg(r_sample[rc + xl].xyz), c7 = rgb_to_ycocg(r_sample[rc + x].xyz);
    float3 c8 = rgb_to_ycocg(r_sample[rc + xr].xyz);
    float3 m = (c0 + c1 + c2 + c3 + c4 + c5 + c6 + c7 + c8) / 9.0f;
    float3 d0 = c0 - m, d1 = c1 - m, d2 = c2 - m, d3 = c3 - m, d4 = c4 - m, d5 = c5 - m, d6 = c6 - m;
    float3 d7 = c7 - m, d8 = c8 - m;
    float3 var = d0 * d0 + d1 * d1 + d2 * d2 + d3 * d3 + d4 * d4 + d5 * d5 + d6 * d6 + d7 * d7 + d8 * d8;
    *mu = m;
    *sigma = sqrt(var / 9.0f);
}

// Salvi's variance clip: h moved along the segment toward mu until it enters the box mu ± extent
// (clipping, not clamping per channel, keeps the history's hue instead of snapping to a corner).
inline float3 clip_toward_center(float3 h, float3 mu, float3 extent) {
    float3 v = h - mu;
    float3 e = extent + CLIP_EPS;
    float ratio = fm_max(fm_abs(v.x) / e.x, fm_max(fm_abs(v.y) / e.y, fm_abs(v.z) / e.z));
    return ratio > 1.0f ? mu + v / ratio : h;
}

// }}}

__kernel void taa_update(__global const float4* r_sample, __global const float4* r_p_center,
                         __global const float4* r_n_center, __global const float4* r_frame_prev,
                         __global const half* r_history, int width, int height, int have_history, float alpha,
                         float gamma, float depth_tol, __global half* rw_history, __global float4* rw_color,
                         __global uchar* rw_fail) {
    int x = get_global_id(0), y = get_global_id(1);
    int p = y * width + x;
    float4 s = r_sample[p];
    float4 P = r_p_center[p];
    int o = (int)P.w;
    float depth = r_n_center[p].w;
    int ok = 0;
    float3 h = (float3)(0.0f);
    if (have_history && o >= 0) {
        float3 sp = reproject(r_frame_prev, o, P.xyz);  // pi_{t-1}(p)
        if (in_frustum(sp, width, height)) {
            float hist_depth, min_depth;
            float3 rgb = history_catmull_rom(r_history, width, height, sp.xy - 0.5f, &hist_depth, &min_depth);
            ok = min_depth > 0.0f && depth_matches(sp.z, hist_depth, depth_tol);
            if (ok) {
                rgb = (float3)(fm_max(rgb.x, 0.0f), fm_max(rgb.y, 0.0f), fm_max(rgb.z, 0.0f));  // negative lobes
                float3 mu, sigma;
                neighbourhood_ycocg(r_sample, width, height, x, y, &mu, &sigma);
                h = ycocg_to_rgb(clip_toward_center(rgb_to_ycocg(rgb), mu, gamma * sigma));
            }
        }
    }
    float a = ok ? alpha : 1.0f;  // history reset where the reprojection fails
    float3 f = a * s.xyz + (1.0f - a) * h;  // the exponential blend of eq. 1
    vstore_half4((float4)(f, o >= 0 ? depth : 0.0f), p, rw_history);
    rw_color[p] = (float4)(f, 1.0f);
    rw_fail[p] = (uchar)(o >= 0 && !ok);
}
