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
// 3×(LANES + 2) edge bytes around them. Where a run has unstable pixels (a few per cent of the
// pixels, about 7 % of the runs on the teapot: silhouettes), its lanes take the history path together
// (resolve_lanes, written in lane types) and the unstable ones keep its result; every pixel writes the
// history.

#include "common/frame.cl"
#include "common/lanes.cl"
#include "common/records.cl"  // records_to_lanes: a run of pixels' float4 records as lanes
#include "common/masks.cl"    // mask_bitsL, bits_maskL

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

// The packed history (6 B/px): rgb as unorm 11/11/10 in a uint (a step of 1/2047, under an 8-bit
// display step; blended with weight 1 - beta, so no value sticks), depth as a half after the n words.
#pragma OPENCL FP_CONTRACT OFF
#include "common/half.cl"  // float_to_half
inline uint unorm_q(float c, float scale) {  // rint(clamp(c, 0, 1) scale), half to even (the 2^23 add)
    return (uint)((fm_min(fm_max(c, 0.0f), 1.0f) * scale + 0x1p23f) - 0x1p23f);
}
FM_INLINE uintL unorm_qL(floatL c, float scale) {  // unorm_q in lanes: the same operations
    return convert_uintL((minL(maxL(c, (floatL)(0.0f)), (floatL)(1.0f)) * scale + 0x1p23f) - 0x1p23f);
}
#pragma OPENCL FP_CONTRACT ON
inline uint pack_rgb(float3 c) {
    return unorm_q(c.x, 2047.0f) | (unorm_q(c.y, 2047.0f) << 11) | (unorm_q(c.z, 1023.0f) << 22);
}

// {{{ the history path, for a run's unstable lanes at once (lane types: one pixel at LANES 1); the
// run's 3×3 neighbourhoods are read together, as the 9 runs of LANES records shifted by (dx, dy)

// Lanes j = 0..LANES-1 of the records at columns x0 + j (clamped to the row) of row `row`.
FM_INLINE void row_records(__global const float4* r, int row, int x0, int width, floatL* a, floatL* b, floatL* c,
                           floatL* d) {
    if (x0 >= 0 && x0 + LANES <= width) {
        records_to_lanes(r + row + x0, LANES, a, b, c, d);
        return;
    }
    FL ta, tb, tc, td;
#pragma unroll
    for (int j = 0; j < LANES; ++j) {
        float4 v = r[row + fm_iclamp(x0 + j, 0, width - 1)];
        ta.s[j] = v.x; tb.s[j] = v.y; tc.s[j] = v.z; td.s[j] = v.w;
    }
    *a = ta.v; *b = tb.v; *c = tc.v; *d = td.v;
}
FM_INLINE void row_rgb(__global const float* r, int row, int x0, int width, floatL* a, floatL* b, floatL* c) {
    FL ta, tb, tc;
#pragma unroll
    for (int j = 0; j < LANES; ++j) {
        int q = row + fm_iclamp(x0 + j, 0, width - 1);
        ta.s[j] = r[3 * q]; tb.s[j] = r[3 * q + 1]; tc.s[j] = r[3 * q + 2];
    }
    *a = ta.v; *b = tb.v; *c = tc.v;
}
FM_INLINE void ycocgL(floatL r, floatL g, floatL b, floatL* y, floatL* co, floatL* cg) {  // rgb -> YCoCg
    *y = 0.25f * r + 0.5f * g + 0.25f * b;
    *co = 0.5f * r - 0.5f * b;
    *cg = -0.25f * r + 0.5f * g - 0.25f * b;
}
// One row of the Catmull-Rom fetch (common/fetch.cl's taps and weights) on the packed history: its
// texels at x - 1 .. x + 2 of row y (clamped), rgb weighted by wx; the depths of taps x and x + 1.
FM_INLINE void cr_rowL(__global const half* buf, int width, int height, intL x, intL y, const floatL* wx, floatL* rgb,
                       floatL* d_x0, floatL* d_x1) {
    FL t[4][4];  // tap, channel
    const int npx = width * height;
    IL xl, yl;
    xl.v = x; yl.v = y;
#pragma unroll
    for (int j = 0; j < LANES; ++j) {
        int yy = fm_iclamp(yl.s[j], 0, height - 1) * width;
#pragma unroll
        for (int i = 0; i < 4; ++i) {
            int p = yy + fm_iclamp(xl.s[j] - 1 + i, 0, width - 1);
            uint u = ((__global const uint*)buf)[p];
            t[i][0].s[j] = (float)(u & 0x7ffu) * (1.0f / 2047.0f);
            t[i][1].s[j] = (float)((u >> 11) & 0x7ffu) * (1.0f / 2047.0f);
            t[i][2].s[j] = (float)(u >> 22) * (1.0f / 1023.0f);
            t[i][3].s[j] = halves_to_float4((uint4)(((__global const ushort*)buf)[2 * npx + p])).x;
        }
    }
#pragma unroll
    for (int c = 0; c < 3; ++c)
        rgb[c] = wx[0] * t[0][c].v + wx[1] * t[1][c].v + wx[2] * t[2][c].v + wx[3] * t[3][c].v;
    *d_x0 = t[1][3].v;
    *d_x1 = t[2][3].v;
}
FM_INLINE void cr_weightsL(floatL f, floatL* w) {  // fetch.cl catmull_rom_weights
    floatL f2 = f * f, f3 = f2 * f;
    w[0] = -0.5f * f + f2 - 0.5f * f3;
    w[1] = 1.0f - 2.5f * f2 + 1.5f * f3;
    w[2] = 0.5f * f + 2.0f * f2 - 1.5f * f3;
    w[3] = -0.5f * f2 + 0.5f * f3;
}

// The history path of the lanes in `todo` (bit j: pixel xb + j of row y): the history at the pixel
// center's place in t-1, depth-tested, clipped and blended into the lanes' f_t (fr, fg, fb).
FM_INLINE void resolve_lanes(uint todo, __global const float* r_color, __global const float4* r_p_sample,
                             __global const float4* r_n_sample, __global const float4* r_frame_now,
                             __global const float4* r_frame_prev, __global const half* r_history, int width,
                             int height, float beta, float depth_tol, int xb, int y, floatL* fr, floatL* fg,
                             floatL* fb) {
    // One pass over the 3×3 samples: the front-most (the first of the nearest, this pixel first,
    // then row by row), whose motion the history follows, and their depth range [dlo, dhi]: the
    // history must show a surface that is still here (a silhouette's two sides; not an occluder
    // that moved on).
    floatL px, py, pz, pw, nx, ny, nz, nw;
    const int rowc = y * width;
    row_records(r_p_sample, rowc, xb, width, &px, &py, &pz, &pw);
    row_records(r_n_sample, rowc, xb, width, &nx, &ny, &nz, &nw);
    floatL dlo = pw >= 0.0f ? nw : (floatL)(DEPTH_MAX), dhi = dlo;
#pragma unroll
    for (int dy = -1; dy <= 1; ++dy) {
        int row = fm_iclamp(y + dy, 0, height - 1) * width;
#pragma unroll
        for (int dx = -1; dx <= 1; ++dx) {
            if (dy == 0 && dx == 0) continue;  // this pixel: the start above (not nearer than itself)
            floatL qx, qy, qz, qw, mx, my, mz, mw;
            row_records(r_p_sample, row, xb + dx, width, &qx, &qy, &qz, &qw);
            row_records(r_n_sample, row, xb + dx, width, &mx, &my, &mz, &mw);
            intL on = qw >= 0.0f;
            floatL dq = on ? mw : (floatL)(DEPTH_MAX);
            intL front = on & (dq < dlo);
            px = front ? qx : px; py = front ? qy : py; pz = front ? qz : pz; pw = front ? qw : pw;
            dlo = minL(dlo, dq);
            dhi = maxL(dhi, dq);
        }
    }
    // The pixel center in frame t-1, lane by lane (frame.cl's maps per object).
    FL spx, spy, spz, Px, Py, Pz, Pw;
    Px.v = px; Py.v = py; Pz.v = pz; Pw.v = pw;
    uint inside = 0u;
#pragma unroll
    for (int j = 0; j < LANES; ++j) {
        spx.s[j] = 0.0f; spy.s[j] = 0.0f; spz.s[j] = 0.0f;
        if (((todo >> j) & 1u) == 0u) continue;
        float2 xc = (float2)(xb + j + 0.5f, y + 0.5f);
        int o = (int)Pw.s[j];
        float3 sp;
        if (o >= 0) {
            sp = center_in_prev(r_frame_now, r_frame_prev, o, (float3)(Px.s[j], Py.s[j], Pz.s[j]), xc);
        } else {  // background: the direction's point far away
            float3 far = r_frame_now[FR_EYE].xyz + 1e4f * ray_dir(r_frame_now, xc);
            sp = world_to_screen(r_frame_prev, far);
        }
        spx.s[j] = sp.x; spy.s[j] = sp.y; spz.s[j] = sp.z;
        if (in_frustum(sp, width, height)) inside |= 1u << j;
    }
    todo &= inside;
    if (todo == 0u) return;
    // Catmull-Rom, not bilinear: a history resampled every frame by fractional motion (a slow
    // orbit) blurs under a bilinear fetch (TAA's reason too). Its depth is the bilinear one of the
    // inner 2×2 (Catmull-Rom would ring across depth edges); 0 marks a texel never written.
    floatL ux = spx.v - 0.5f, uy = spy.v - 0.5f;
    floatL qx = floorL(ux), qy = floorL(uy);
    floatL fx = ux - qx, fy = uy - qy;
    intL ix = convert_intL(qx), iy = convert_intL(qy);
    floatL wx[4], wy[4];
    cr_weightsL(fx, wx);
    cr_weightsL(fy, wy);
    floatL d00, d10, d01, d11, outer0, outer1, r0[3], r1[3], r2[3], r3[3], h[3];
    cr_rowL(r_history, width, height, ix, iy - 1, wx, r0, &outer0, &outer1);
    cr_rowL(r_history, width, height, ix, iy, wx, r1, &d00, &d10);
    cr_rowL(r_history, width, height, ix, iy + 1, wx, r2, &d01, &d11);
    cr_rowL(r_history, width, height, ix, iy + 2, wx, r3, &outer0, &outer1);
#pragma unroll
    for (int c = 0; c < 3; ++c) {
        h[c] = wy[0] * r0[c];
        h[c] += wy[1] * r1[c];
        h[c] += wy[2] * r2[c];
        h[c] += wy[3] * r3[c];
    }
    floatL top = d00 + (d10 - d00) * fx, bottom = d01 + (d11 - d01) * fx;
    floatL dh = top + (bottom - top) * fy;
    floatL md = d00;
    md = fx > 0.0f ? minL(md, d10) : md;
    md = fy > 0.0f ? minL(md, d01) : md;
    md = (fx > 0.0f & fy > 0.0f) ? minL(md, d11) : md;
    intL use = (md > 0.0f) & (dh >= dlo * (1.0f - depth_tol)) & (dh <= dhi * (1.0f + depth_tol));
    todo &= mask_bitsL(use);
    if (todo == 0u) return;
    // Clip the history toward the mean of this frame's 3×3 outputs until it is within GAMMA standard
    // deviations (YCoCg, Salvi 2016), then to their min/max box (the edge's two sides): a disoccluded
    // or changed history falls outside (Karis 2014). The min/max box alone is as wide as the edge's
    // contrast and let stale histories through.
    floatL lo[3] = {*fr, *fg, *fb}, hi[3] = {*fr, *fg, *fb}, cy[9], cco[9], ccg[9];
#pragma unroll
    for (int dy = -1; dy <= 1; ++dy) {
        int row = fm_iclamp(y + dy, 0, height - 1) * width;
#pragma unroll
        for (int dx = -1; dx <= 1; ++dx) {
            floatL q[3];
            row_rgb(r_color, row, xb + dx, width, &q[0], &q[1], &q[2]);
#pragma unroll
            for (int c = 0; c < 3; ++c) {
                lo[c] = minL(lo[c], q[c]);
                hi[c] = maxL(hi[c], q[c]);
            }
            int k = 3 * (dy + 1) + dx + 1;
            ycocgL(q[0], q[1], q[2], &cy[k], &cco[k], &ccg[k]);
        }
    }
    floatL m0 = (floatL)(0.0f), m1 = (floatL)(0.0f), m2 = (floatL)(0.0f);
#pragma unroll
    for (int k = 0; k < 9; ++k) { m0 += cy[k]; m1 += cco[k]; m2 += ccg[k]; }
    m0 /= 9.0f; m1 /= 9.0f; m2 /= 9.0f;
    floatL v0 = (floatL)(0.0f), v1 = (floatL)(0.0f), v2 = (floatL)(0.0f);
#pragma unroll
    for (int k = 0; k < 9; ++k) {
        v0 += (cy[k] - m0) * (cy[k] - m0);
        v1 += (cco[k] - m1) * (cco[k] - m1);
        v2 += (ccg[k] - m2) * (ccg[k] - m2);
    }
    floatL e0 = GAMMA * sqrt(v0 / 9.0f) + CLIP_EPS, e1 = GAMMA * sqrt(v1 / 9.0f) + CLIP_EPS;
    floatL e2 = GAMMA * sqrt(v2 / 9.0f) + CLIP_EPS;
    // (the max: Catmull-Rom's negative lobes)
    floatL hp0 = maxL(h[0], (floatL)(0.0f)), hp1 = maxL(h[1], (floatL)(0.0f)), hp2 = maxL(h[2], (floatL)(0.0f));
    floatL a0, a1, a2;
    ycocgL(hp0, hp1, hp2, &a0, &a1, &a2);
    a0 = a0 - m0; a1 = a1 - m1; a2 = a2 - m2;
    floatL ratio = maxL(absL(a0) / e0, maxL(absL(a1) / e1, absL(a2) / e2));
    intL clipv = ratio > 1.0f;
    floatL c0 = m0 + a0 / ratio, c1 = m1 + a1 / ratio, c2 = m2 + a2 / ratio;  // in YCoCg; rgb below
    floatL hr = clipv ? c0 + c1 - c2 : hp0, hg = clipv ? c0 + c2 : hp1, hb = clipv ? c0 - c1 - c2 : hp2;
    hr = minL(maxL(hr, lo[0]), hi[0]);
    hg = minL(maxL(hg, lo[1]), hi[1]);
    hb = minL(maxL(hb, lo[2]), hi[2]);
    // Moving edges keep less history (TAA's feedback by speed): a history that moved 1/MOTION_FADE px
    // or more is not used; a still one gets weight 1 - beta.
    floatL mvx = spx.v - (convert_floatL(xb + LANE_IOTA) + 0.5f), mvy = spy.v - (y + 0.5f);
    floatL b = minL((floatL)(1.0f), beta + MOTION_FADE * sqrt(mvx * mvx + mvy * mvy));
    intL sel = bits_maskL(todo);
    *fr = sel ? b * *fr + (1.0f - b) * hr : *fr;
    *fg = sel ? b * *fg + (1.0f - b) * hg : *fg;
    *fb = sel ? b * *fb + (1.0f - b) * hb : *fb;
}

// }}}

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
    // The run's outputs f_t (lanes past the row: its last pixel's), the unstable lanes through the
    // history path together, then every lane's history and output.
    FL fr, fg, fb;
    row_rgb(r_color, y * width, xb, width, &fr.v, &fg.v, &fb.v);
    uint unstable = 0u;
#pragma unroll
    for (int j = 0; j < LANES; ++j)
        if (((fails >> j) & 7u) || ((rights >> j) & 3u) || ((downs >> j) & 7u)) unstable |= 1u << j;
    unstable &= (1u << nvalid) - 1u;
    if (unstable)
        resolve_lanes(unstable, r_color, r_p_sample, r_n_sample, r_frame_now, r_frame_prev, r_history, width, height,
                      beta, depth_tol, xb, y, &fr.v, &fg.v, &fb.v);
#if LANES == 8 && defined(__clang__)
    if (nvalid == LANES) {  // a whole run: the same values in lanes, vector stores (common/records.cl's types)
        const int p0 = y * width + xb;
        floatL pw, nw, unused;  // the samples' objects and depths (records' w)
        records_to_lanes(r_p_sample + p0, LANES, &unused, &unused, &unused, &pw);
        records_to_lanes(r_n_sample + p0, LANES, &unused, &unused, &unused, &nw);
        float8 r = fr.v, g = fg.v, b = fb.v;
        *(__global uint8u*)((__global uint*)rw_history + p0) =
            unorm_qL(r, 2047.0f) | (unorm_qL(g, 2047.0f) << 11) | (unorm_qL(b, 1023.0f) << 22);
        *(__global ushort8u*)((__global ushort*)rw_history + 2 * width * height + p0) =
            convert_ushort8(float_to_halfL(convert_intL(pw) >= 0 ? nw : (floatL)(DEPTH_MAX)));  // its depth
        rgb_run_store(rw_color_out + 3 * p0, r, g, b);
        return;
    }
#endif
#pragma unroll
    for (int j = 0; j < LANES; ++j) {
        if (j >= nvalid) continue;
        int p = y * width + xb + j;
        float3 out = (float3)(fr.s[j], fg.s[j], fb.s[j]);
        ((__global uint*)rw_history)[p] = pack_rgb(out);
        ((__global ushort*)rw_history)[2 * width * height + p] =
            (ushort)float_to_half((int)r_p_sample[p].w >= 0 ? r_n_sample[p].w : DEPTH_MAX);  // its depth
        rw_color_out[3 * p] = out.x;
        rw_color_out[3 * p + 1] = out.y;
        rw_color_out[3 * p + 2] = out.z;
    }
}
