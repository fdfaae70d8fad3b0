// Pass "resolve" (edges = resolve; beyond the paper): temporal accumulation at the pixels whose
// subpixel buffers fail to reproject, where amortized supersampling has only the frame's own 1-5
// samples (§5.3), and at silhouettes, which would flicker like 2×2 supersampling (the paper's §8:
// "extending our algorithm to allow supersampling geometry silhouettes"). A history of the
// method's output, clipped to the 3×3 neighbourhood of this frame's outputs as TAA does (Karis
// 2014; Salvi 2016's variance box, within the min/max box), is blended in there; elsewhere the
// output is left as it is and only written to the history. The history follows the front-most surface of the 3×3 samples
// (Karis's velocity dilation): a silhouette moves with its occluder, not with the surface that
// happens to lie under this pixel's sample.
//
// reads  r_color     float   f_t (eq. 20), packed rgb (pass "update")
//        r_edges     uchar   pass "gather"'s edge bits (EDGE_BITS): bit 0 a buffer failed step 3, bit 1
//                    the sample's object (a deforming mesh's triangles: one object) differs from the
//                    right neighbour's, bit 2 from the one below's
//        r_p_sample, r_n_sample  float4  the frame's sample surface (w of p = object, -1 background;
//                    w of n = depth_view)
//        r_frame_now, r_frame_prev  frame records of t and t-1
//        r_history   6 B/px: last frame's resolved output (uint: unorm r 11, g 11, b 10 bits), then
//                    its sample's depth_view (half; DEPTH_MAX: background; 0: never written)
// writes rw_history  the same for this frame's resolved output and sample depth
//        rw_color    float   packed rgb: the resolved output
// params have_history, beta (weight of f_t where the history is used), depth_tol. At a silhouette
//        the history mixes both sides by design, so its depth is tested against the range of the
//        3×3 samples' depths, not one depth; the colour clip rejects the rest.
// Global size (ceil(width / LANES), height): one work-item does LANES consecutive pixels of a row
// (common/lanes.cl: 1 on a GPU, 8 on PoCL). The unstable test is a bit mask over the
// 3×(LANES + 2) edge bytes around them; only unstable pixels (a few per cent: silhouettes) run the
// per-pixel history path, the rest copy f_t and write the history.

#include "common/frame.cl"
#include "common/fetch.cl"
#include "common/lanes.cl"

// The pixel center's screen position in frame t-1: the sample point's motion, carried to the
// center (the sample lies within ~1 px of it, where the motion is locally a translation).
inline float3 center_in_prev(__global const float4* fr_now, __global const float4* fr_prev, int o, float3 p_obj,
                             float2 xc) {
    float3 s_now = world_to_screen(fr_now, obj_to_world(fr_now, o, p_obj));
    float3 s_prev = reproject(fr_prev, o, p_obj);
    return (float3)(s_prev.xy + (xc - s_now.xy), s_prev.z);
}

// Per px of motion since t-1: a history that moved 10 px or more is not used (fast occluders,
// the sliding crate); slower edges rely on the variance clip. 0.5 (a 2 px cut-off) dropped the
// history of every silhouette under a panning or orbiting camera.
#define MOTION_FADE 0.1f
#define GAMMA 1.0f       // variance box half-width in standard deviations (as pass "taa_update")
#define CLIP_EPS 1e-6f   // added to the box half-width: a flat neighbourhood clips onto its mean

inline float3 rgb_to_ycocg(float3 c) {
    return (float3)(0.25f * c.x + 0.5f * c.y + 0.25f * c.z, 0.5f * c.x - 0.5f * c.z,
                    -0.25f * c.x + 0.5f * c.y - 0.25f * c.z);
}
inline float3 ycocg_to_rgb(float3 c) { return (float3)(c.x + c.y - c.z, c.x + c.z, c.x - c.y - c.z); }

// The packed history (6 B/px): rgb as unorm 11/11/10 in a uint (a step of 1/2047, under an 8-bit
// display step; blended with weight 1 - beta, so no value sticks), depth as a half after the n words.
#pragma OPENCL FP_CONTRACT OFF
#include "common/half.cl"  // float_to_half
inline uint unorm_q(float c, float scale) {  // rint(clamp(c, 0, 1) scale), half to even (the 2^23 add)
    return (uint)((fm_min(fm_max(c, 0.0f), 1.0f) * scale + 0x1p23f) - 0x1p23f);
}
#pragma OPENCL FP_CONTRACT ON
inline uint pack_rgb(float3 c) {
    return unorm_q(c.x, 2047.0f) | (unorm_q(c.y, 2047.0f) << 11) | (unorm_q(c.z, 1023.0f) << 22);
}
inline float4 hist_texel(__global const half* buf, int width, int height, int x, int y) {
    x = fm_iclamp(x, 0, width - 1);
    y = fm_iclamp(y, 0, height - 1);
    int p = y * width + x;
    uint u = ((__global const uint*)buf)[p];
    return (float4)((float)(u & 0x7ffu) * (1.0f / 2047.0f), (float)((u >> 11) & 0x7ffu) * (1.0f / 2047.0f),
                    (float)(u >> 22) * (1.0f / 1023.0f), vload_half(2 * width * height + p, buf));
}
// fetch.cl's Catmull-Rom on the packed history (the same taps and weights).
DEFINE_CATMULL_ROM(packed_catmull_rom, hist_texel)

inline float3 load_rgb(__global const float* c, int p) { return (float3)(c[3 * p], c[3 * p + 1], c[3 * p + 2]); }


// The per-pixel path (unstable pixels): the history at x_prev, depth-tested, clipped, blended.
inline float3 resolve_px(__global const float* r_color, __global const float4* r_p_sample,
                         __global const float4* r_n_sample, __global const float4* r_frame_now,
                         __global const float4* r_frame_prev, __global const half* r_history, int width,
                         int height, float beta, float depth_tol, int x, int y, float3 f, float4 P) {
    float3 out = f;
    float2 xc = (float2)(x + 0.5f, y + 0.5f);
    // One pass over the 3×3 samples: the front-most (the first of the nearest, this pixel first,
    // then row by row), whose motion the history follows, and their depth range [dlo, dhi]: the
    // history must show a surface that is still here (a silhouette's two sides; not an occluder
    // that moved on).
    float dlo = P.w >= 0.0f ? r_n_sample[y * width + x].w : DEPTH_MAX, dhi = dlo;
    for (int dy = -1; dy <= 1; ++dy)
        for (int dx = -1; dx <= 1; ++dx) {
            int q = clamp(y + dy, 0, height - 1) * width + clamp(x + dx, 0, width - 1);
            float4 Pq = r_p_sample[q];
            float dq = Pq.w >= 0.0f ? r_n_sample[q].w : DEPTH_MAX;
            if (Pq.w >= 0.0f && dq < dlo) P = Pq;
            dlo = fmin(dlo, dq);
            dhi = fmax(dhi, dq);
        }
    int o = (int)P.w;
    float3 sp;
    if (o >= 0) {
        sp = center_in_prev(r_frame_now, r_frame_prev, o, P.xyz, xc);
    } else {  // background: the direction's point far away
        float3 far = r_frame_now[FR_EYE].xyz + 1e4f * ray_dir(r_frame_now, xc);
        sp = world_to_screen(r_frame_prev, far);
    }
    if (in_frustum(sp, width, height)) {
        // Catmull-Rom, not bilinear: a history resampled every frame by fractional motion
        // (a slow orbit) blurs under a bilinear fetch (TAA's reason too).
        float md, dh;
        float3 hrgb = packed_catmull_rom(r_history, width, height, sp.xy - 0.5f, &dh, &md);
        if (md > 0.0f && dh >= dlo * (1.0f - depth_tol) && dh <= dhi * (1.0f + depth_tol)) {
            // Clip the history toward the mean of this frame's 3×3 outputs until it is within
            // GAMMA standard deviations (YCoCg, Salvi 2016), then to their min/max box (the edge's
            // two sides): a disoccluded or changed history falls outside (Karis 2014). The min/max
            // box alone is as wide as the edge's contrast and let stale histories through.
            float3 lo = f, hi = f, c[9], m = (float3)(0.0f);
            for (int dy = -1; dy <= 1; ++dy)
                for (int dx = -1; dx <= 1; ++dx) {
                    int xx = clamp(x + dx, 0, width - 1), yy = clamp(y + dy, 0, height - 1);
                    float3 cq = load_rgb(r_color, yy * width + xx);
                    lo = fmin(lo, cq);
                    hi = fmax(hi, cq);
                    c[3 * (dy + 1) + dx + 1] = rgb_to_ycocg(cq);
                }
            for (int k = 0; k < 9; ++k) m += c[k];
            m /= 9.0f;
            float3 var = (float3)(0.0f);
            for (int k = 0; k < 9; ++k) var += (c[k] - m) * (c[k] - m);
            float3 e = GAMMA * sqrt(var / 9.0f) + CLIP_EPS;
            float3 v = rgb_to_ycocg(fmax(hrgb, 0.0f)) - m;  // fmax: Catmull-Rom's negative lobes
            float ratio = fmax(fabs(v.x) / e.x, fmax(fabs(v.y) / e.y, fabs(v.z) / e.z));
            float3 hist = clamp(ratio > 1.0f ? ycocg_to_rgb(m + v / ratio) : fmax(hrgb, 0.0f), lo, hi);
            // Moving edges keep less history (TAA's feedback by speed): a history that moved
            // 1/MOTION_FADE px or more is not used; a still one gets weight 1 - beta.
            float2 mv = sp.xy - xc;
            float b = fmin(1.0f, beta + MOTION_FADE * sqrt(mv.x * mv.x + mv.y * mv.y));
            out = b * f + (1.0f - b) * hist;
        }
    }
    return out;
}



__kernel void resolve(__global const float* r_color, __global const uchar* r_edges,
                      __global const float4* r_p_sample, __global const float4* r_n_sample,
                      __global const float4* r_frame_now, __global const float4* r_frame_prev,
                      __global const half* r_history, int width, int height, int have_history, float beta,
                      float depth_tol, __global half* rw_history, __global float* rw_color_out) {
    int xb = get_global_id(0) * LANES, y = get_global_id(1);
    if (xb >= width) return;
    int nvalid = min(LANES, width - xb);
    // Unstable: a buffer of this pixel or of a neighbour failed (disocclusion, silhouettes), or the
    // 3×3 samples lie on more than one object (a silhouette whose buffers all reprojected: there
    // the frame's output is close to one coverage sample). The 3×3 (clamped at the border) is a
    // rectangle, so its samples lie on more than one object exactly when two 4-adjacent ones in it
    // differ: a right bit in its left two columns or a down bit in its top two rows (at the border
    // those are pairs inside it, or a pixel with itself: 0). As bits: column xb - 1 + c (clamped) in
    // bit c, lane j sees columns j..j + 2: fail in `fails`, right bits in `rights`, down bits in `downs`.
    uint fails = 0u, rights = 0u, downs = 0u;
    if (have_history) {
        int y0 = y > 0 ? y - 1 : 0, y2 = y < height - 1 ? y + 1 : height - 1;
#pragma unroll
        for (int c = 0; c < LANES + 2; ++c) {
            int x = xb - 1 + c;
            x = x < 0 ? 0 : (x > width - 1 ? width - 1 : x);
            uint e0 = r_edges[y0 * width + x], e1 = r_edges[y * width + x], e2 = r_edges[y2 * width + x];
            uint any = e0 | e1 | e2;
            fails |= (any & 1u) << c;
            rights |= ((any >> 1) & 1u) << c;
            downs |= (((e0 | e1) >> 2) & 1u) << c;
        }
    }
    // Not unrolled: the history path (resolve_px) is then compiled once, not LANES times.
#pragma unroll 1
    for (int j = 0; j < LANES; ++j) {
        if (j >= nvalid) continue;
        int x = xb + j, p = y * width + x;
        float3 f = (float3)(r_color[3 * p], r_color[3 * p + 1], r_color[3 * p + 2]);
        float4 P = r_p_sample[p];
        float3 out = f;
        if (((fails >> j) & 7u) || ((rights >> j) & 3u) || ((downs >> j) & 7u))
            out = resolve_px(r_color, r_p_sample, r_n_sample, r_frame_now, r_frame_prev, r_history, width, height,
                             beta, depth_tol, x, y, f, P);
        ((__global uint*)rw_history)[p] = pack_rgb(out);
        ((__global ushort*)rw_history)[2 * width * height + p] =
            (ushort)float_to_half((int)P.w >= 0 ? r_n_sample[p].w : DEPTH_MAX);  // its depth
        rw_color_out[3 * p] = out.x;
        rw_color_out[3 * p + 1] = out.y;
        rw_color_out[3 * p + 2] = out.z;
    }
}
