// Pass "update": amortized supersampling steps 2 (blend), 3 (output) and 4 (N), with the
// adaptive alpha of eq. 21/26 (§5.1, §5.2, §5.3, §6.2), each a named function for LANES pixels
// (blend_rate, blend_alpha, blend_buffer, blend_output, blend_n, add_extras) that the kernel calls
// in the paper's order.
//
// reads  r_sample (float4 s_t),
//        r_b_tilde, r_f_tilde, r_fail, r_aux (from pass "gather"; aux.w = depth_view at the
//        quadrant center),
//        r_extra (float4 adaptive samples, §5.3), r_extra_base (int: first extra sample of the
//        pixel, in bit order of its fail mask; -1 if none),
//        r_alpha_slice (float n_v×n_v: alpha_tau_b(v_x, v_y) at this run's tau_b, from the
//        64^3 table of workbench.engine.alpha_table), r_eps_hat (float, DYNAMIC only)
// writes rw_buffers plane i(t) in place (half4: eq. 12 result, a = depth_view at frame t; RELIGHT:
//        also its packed normal + ks, 48 bits, gather.cl NRM_PLANES), and
//        the planes of buffers never written before (has_buffer bit clear) from their adaptive
//        samples, so that start-up costs one frame of extra evaluations, not four,
//        rw_n_next (uchar N_t, eq. 8), rw_color (float rgb f_t, eq. 20, packed: the (H, W, 3)
//        image the host reads without a copy),
//        rw_alpha (float alpha_t = min(1, K max(...)), rw_evals (uchar: 1 + extra evaluations)
// In-place writing of b_i(t) is safe: every read of the buffers happened in pass "gather".
// Written once for one pixel in the lane types of common/lanes.cl, compiled for LANES pixels per
// work-item: global size (ceil(width / LANES), height). LANES = 1 is the GPU form; LANES = 8 runs
// 8 consecutive pixels of a row as float8 SIMD (PoCL does not vectorize the one-pixel form's
// work-group loop: "value used outside the loop"). Lanes past the row's end compute on the last
// pixel and are not stored; the rare pixels with adaptive samples (§5.3) add them lane by lane.
// Every per-lane loop runs over all LANES (unrolled, so the unions FL/IL/UL stay in registers).
//
// No OpenCL built-in calls (fmax, clamp, floor, mix, rint, popcount, vstore_half4): on PoCL each
// is a library call (common/fastmath.cl). Their inline forms give the same bits: mix(a, b, f) is
// a + (b - a) f by definition, rint is the 2^23 add-subtract (round to nearest even, exact for
// 0 <= x < 2^22), float_to_half is vstore_half's round-to-nearest-even conversion.
// At 512×384 on the 2-core PoCL device: 7.6 ms with the built-ins, 5.0 ms without, one pixel per
// work-item; see BENCHMARKS.md for this form.

#include "common/fastmath.cl"
#include "common/lanes.cl"
#include "common/records.cl"  // records_to_lanes: a run of pixels' float4 records
#include "common/masks.cl"    // mask_bitsL

#define K 4

#pragma OPENCL FP_CONTRACT OFF
#include "common/half.cl"  // float_to_half, float_to_halfL: vstore_half's rounding (common/half.cl)
#pragma OPENCL FP_CONTRACT ON

#if LANES == 8 && defined(__clang__)
// A whole run's loads and stores through common/records.cl's element-aligned vectors (any width).
#define STORE_U(T, p, i) (((__global T*)(p))[(i)])
#define LOAD_U(T, p) (*(__global const T*)(p))
#endif

// alpha_tau_b(v) (§5.2): the bilinear lookup of the slice over v in [0, 1]^2 (axes of n_v samples,
// both ends included); the addressing in lanes, the four taps read lane by lane, or once for all
// lanes where they share a cell (replayed brick pan at 512×384: update 1.18 -> 1.00 ms, the same bytes).
FM_INLINE floatL alpha_tau_b(__global const float* slice, int n_v, floatL vx, floatL vy) {
    floatL ux = clampL(vx, 0.0f, 1.0f) * (float)(n_v - 1), uy = clampL(vy, 0.0f, 1.0f) * (float)(n_v - 1);
    floatL qx = floorL(ux), qy = floorL(uy);
    floatL fx = ux - qx, fy = uy - qy;
    intL x0 = iminL(convert_intL(qx), n_v - 1), y0 = iminL(convert_intL(qy), n_v - 1);
    intL x1 = iminL(x0 + 1, n_v - 1), y1 = iminL(y0 + 1, n_v - 1);
    IL ia, ib, ic, id;
    ia.v = y0 * n_v + x0; ib.v = y0 * n_v + x1; ic.v = y1 * n_v + x0; id.v = y1 * n_v + x1;
    FL a, b, c, d;
    // x0, y0 lie in [0, n_v - 1] (clampL takes NaN to 0), so one tap a means one cell: every lane in
    // it (a pan: one velocity for the whole run) reads the four taps once.
    if (mask_bitsL(ia.v == ia.s[0]) == LANES_ALL) {
        a.v = (floatL)(slice[ia.s[0]]); b.v = (floatL)(slice[ib.s[0]]);
        c.v = (floatL)(slice[ic.s[0]]); d.v = (floatL)(slice[id.s[0]]);
    } else {
#pragma unroll
        for (int j = 0; j < LANES; ++j) {
            a.s[j] = slice[ia.s[j]]; b.s[j] = slice[ib.s[j]]; c.s[j] = slice[ic.s[j]]; d.s[j] = slice[id.s[j]];
        }
    }
    floatL top = a.v + (b.v - a.v) * fx, bottom = c.v + (d.v - c.v) * fx;
    return top + (bottom - top) * fy;
}

// alpha (eq. 21, 26): a per-pixel rate in units of 1/(N+1); the buffer blend is K times it.
// N and the rate belong to the pixel (all K buffers); a pixel never seen before (N_{t-1} = 0)
// starts at rate 1, N = 1 (§4.2.1). a_eps: eq. 27's bound (DYNAMIC), else 0 (the rate is > 0).
FM_INLINE floatL blend_rate(__global const float* slice, int n_v, floatL vx, floatL vy, floatL n_prev,
                            floatL a_eps) {
    floatL rate = maxL(1.0f / (n_prev + 1.0f), alpha_tau_b(slice, n_v, vx, vy));
    rate = maxL(rate, a_eps);
    return n_prev > 0.0f ? minL(rate, (floatL)(1.0f)) : (floatL)(1.0f);
}

// With no history weight at the quadrant center (e.g. in frames 1-3 the buffers already written
// sit on the zero edge of the r = 0.5 tent), b_i(t) takes the sample alone, but the pixel's N
// still counts it (blend_n).
FM_INLINE floatL blend_alpha(floatL rate, floatL b_weight) {
    return b_weight > 0.0f ? minL((floatL)(1.0f), (float)K * rate) : (floatL)(1.0f);
}

// Step 2 (eq. 12): b_i(t) at the quadrant center, depth_view of frame t in a, as two words of
// half pairs (rg, b depth).
FM_INLINE void blend_buffer(floatL alpha, floatL sr, floatL sg, floatL sb, floatL br, floatL bg, floatL bb,
                            floatL depth, uintL* h0, uintL* h1) {
    floatL one_a = 1.0f - alpha;
    *h0 = float_to_halfL(alpha * sr + one_a * br) | (float_to_halfL(alpha * sg + one_a * bg) << 16);
    *h1 = float_to_halfL(alpha * sb + one_a * bb) | (float_to_halfL(depth) << 16);
}

// Step 3 (eq. 20): f_t = alpha/K s_t + (1 - alpha/K) sum w b / sum w over the buffers that
// reprojected (acc: their weighted sums, with the adaptive samples standing in for those that
// failed, §5.3); the sample alone where nothing reprojected.
FM_INLINE void blend_output(floatL alpha, floatL sr, floatL sg, floatL sb, floatL ar, floatL ag, floatL ab,
                            floatL wsum, floatL* cr, floatL* cg, floatL* cb) {
    intL have = wsum > 0.0f;
    floatL iw = have ? 1.0f / wsum : (floatL)(0.0f);
    floatL ak = alpha / (float)K, one_ak = 1.0f - ak;
    *cr = have ? ak * sr + one_ak * (ar * iw) : sr;
    *cg = have ? ak * sg + one_ak * (ag * iw) : sg;
    *cb = have ? ak * sb + one_ak * (ab * iw) : sb;
}

// The buffers that failed to reproject (bits of the failure mask): §5.3's adaptive samples.
FM_INLINE intL fail_count(intL fail) { return (fail & 1) + ((fail >> 1) & 1) + ((fail >> 2) & 1) + ((fail >> 3) & 1); }

// The weight of each adaptive sample in eq. 20's sums (§5.3): the mean weight of the buffers that
// reprojected, 1 where none did.
FM_INLINE floatL extra_weight(intL fail, floatL f_weight) {
    intL n_ok = K - fail_count(fail);
    return (n_ok > 0 && f_weight > 0.0f) ? f_weight / convert_floatL(n_ok) : (floatL)(1.0f);
}

// Step 4 (eq. 8): N_t = (a^2 + (1 - a)^2 / N_{t-1})^-1 with the per-pixel rate a, as 8 bits.
FM_INLINE floatL blend_n(floatL rate, floatL n_prev) {
    intL seen = n_prev > 0.0f;
    floatL one_r = 1.0f - rate;
    floatL n_safe = seen ? n_prev : (floatL)(1.0f);
    floatL n_next = (rate < 1.0f && seen) ? 1.0f / (rate * rate + one_r * one_r / n_safe) : (floatL)(1.0f);
    return clampL(minL(n_next, (floatL)(1e6f)) + 0x1p23f - 0x1p23f, 1.0f, 255.0f);
}

FM_INLINE void store_half4(__global half* base, int p, float4 v) {
    uint2 w = (uint2)(float_to_half(v.x) | (float_to_half(v.y) << 16), float_to_half(v.z) | (float_to_half(v.w) << 16));
    ((__global uint2*)base)[p] = w;
}

#pragma OPENCL FP_CONTRACT OFF

// RELIGHT's packed normal + ks (gather.cl nrm_decodeL): each component as rint(2047 c) + 2048 in
// 12 bits, ks as rint(4095 ks); lo = x | y << 12 | z << 24 (z's low 8 bits), hi = z >> 8 | ks << 4.
FM_INLINE uintL nrm_qL(floatL c) { return convert_uintL((minL(maxL(c, (floatL)(-1.0f)), (floatL)(1.0f)) * 2047.0f + 2048.0f + 0x1p23f) - 0x1p23f); }
FM_INLINE uintL ks_qL(floatL c) { return convert_uintL((minL(maxL(c, (floatL)(0.0f)), (floatL)(1.0f)) * 4095.0f + 0x1p23f) - 0x1p23f); }
FM_INLINE uint nrm_q1(float c) { return (uint)((fm_min(fm_max(c, -1.0f), 1.0f) * 2047.0f + 2048.0f + 0x1p23f) - 0x1p23f); }
FM_INLINE uint ks_q1(float c) { return (uint)((fm_min(fm_max(c, 0.0f), 1.0f) * 4095.0f + 0x1p23f) - 0x1p23f); }
FM_INLINE void nrm_pack(floatL x, floatL y, floatL z, floatL ks, uintL* lo, uintL* hi) {
    uintL qz = nrm_qL(z);
    *lo = nrm_qL(x) | (nrm_qL(y) << 12) | ((qz & 0xffu) << 24);
    *hi = (qz >> 8) | (ks_qL(ks) << 4);
}
FM_INLINE void nrm_store1(__global half* buffers, int npx, int k, int p, float4 v) {
    uint qz = nrm_q1(v.z);
    ((__global uint*)(buffers + (size_t)K * npx * 4))[(size_t)k * npx + p] = nrm_q1(v.x) | (nrm_q1(v.y) << 12) | ((qz & 0xffu) << 24);
    ((__global ushort*)(buffers + (size_t)K * npx * 6))[(size_t)k * npx + p] = (ushort)((qz >> 8) | (ks_q1(v.w) << 4));
}
#pragma OPENCL FP_CONTRACT ON

// §5.3's adaptive samples of the lanes that have any (base >= 0): each added to eq. 20's sums with
// weight w_extra, and a buffer never written before starts from its own adaptive sample (taken at
// its quadrant, p + phi_k + g): first sight, alpha = 1, for that buffer (§4.2.1).
FM_INLINE void add_extras(const IL* fl, const IL* base, floatL w_extra, int nvalid, int row, int xb, int i_t,
                          int has_buffer, int npx, __global const float4* r_extra,
                          __global const float4* r_extra_static, __global half* rw_buffers,
                          FL* accr, FL* accg, FL* accb, FL* wsum) {
    FL we;
    we.v = w_extra;
#pragma unroll
    for (int j = 0; j < LANES; ++j) {
        if (j >= nvalid || base->s[j] < 0) continue;
        int p = row + xb + j, m = 0;
        for (int k = 0; k < K; ++k) {
            if (!(fl->s[j] & (1 << k))) continue;
            float4 ex = r_extra[base->s[j] + m++];
            accr->s[j] += we.s[j] * ex.x; accg->s[j] += we.s[j] * ex.y; accb->s[j] += we.s[j] * ex.z;
            wsum->s[j] += we.s[j];
            if (!(has_buffer & (1 << k)) && k != i_t) {
#ifdef RELIGHT
                int e = base->s[j] + m - 1;
                store_half4(rw_buffers + (size_t)k * npx * 4, p, r_extra_static[2 * e]);
#ifndef NATIVE
                nrm_store1(rw_buffers, npx, k, p, r_extra_static[2 * e + 1]);
#endif
#else
                store_half4(rw_buffers + (size_t)k * npx * 4, p, ex);
#endif
            }
        }
    }
}

// The failure masks and the first adaptive sample of LANES pixels; any_extra: one has some.
FM_INLINE int load_fail_base(__global const uchar* r_fail, __global const int* r_extra_base, int row, int xb,
                             int width, int nvalid, IL* fl, IL* base) {
    int any_extra = 0;
#if LANES == 8 && defined(__clang__)
    if (nvalid == LANES) {  // a whole run: vector loads
        const int p0 = row + xb;
        fl->v = convert_int8(LOAD_U(uchar8u, r_fail + p0));
        base->v = as_int8(LOAD_U(uint8u, r_extra_base + p0));
        return mask_bitsL(base->v >= 0) != 0u;
    }
#endif
#pragma unroll
    for (int j = 0; j < LANES; ++j) {
        int p = row + fm_imin(xb + j, width - 1);
        fl->s[j] = r_fail[p];
        base->s[j] = r_extra_base[p];
        any_extra |= base->s[j] >= 0;
    }
    return any_extra;
}

__kernel void update(__global const float4* r_sample,
                     __global const float4* r_b_tilde, __global const float4* r_f_tilde,
                     __global const uchar* r_fail, __global const float4* r_aux,
                     __global const float4* r_extra, __global const int* r_extra_base,
                     __global const float* r_alpha_slice, int n_v,
                     __global const float* r_eps_hat, float tau_e,
                     int width, int height, int i_t, int has_buffer,
                     __global half* rw_buffers, __global uchar* rw_n_next, __global float* rw_color,
                     __global float* rw_alpha, __global uchar* rw_evals,
                     __global const float4* r_sample_static, __global const float4* r_b_tilde2,
                     __global const float4* r_extra_static) {  // RELIGHT only (else one dummy float4 each)
    int xb = get_global_id(0) * LANES, y = get_global_id(1);
    if (xb >= width) return;
    int nvalid = fm_imin(LANES, width - xb);
    int npx = width * height;
    int row = y * width;

    FL sr, sg, sb, btr, btg, btb, btw, vx, vy, np, dq, ftr, ftg, ftb, ftw;
    IL fl, base;
    {  // the pixels' records (common/records.cl; lanes past the row repeat its last pixel)
        int p0 = row + xb;
        floatL unused;
        records_to_lanes(r_sample + p0, nvalid, &sr.v, &sg.v, &sb.v, &unused);
        records_to_lanes(r_b_tilde + p0, nvalid, &btr.v, &btg.v, &btb.v, &btw.v);
        records_to_lanes(r_aux + p0, nvalid, &vx.v, &vy.v, &np.v, &dq.v);
        records_to_lanes(r_f_tilde + p0, nvalid, &ftr.v, &ftg.v, &ftb.v, &ftw.v);
    }
    int any_extra = load_fail_base(r_fail, r_extra_base, row, xb, width, nvalid, &fl, &base);
    floatL n_prev = np.v;

    // alpha (eq. 21, 26; DYNAMIC: eq. 27's bound from the residual estimate)
    floatL a_eps = (floatL)(0.0f);
#ifdef DYNAMIC
    {
        FL eps;
#if LANES == 8 && defined(__clang__)
        if (nvalid == LANES) eps.v = LOAD_U(float8u, r_eps_hat + row + xb);
        else
#endif
        {
#pragma unroll
            for (int j = 0; j < LANES; ++j) eps.s[j] = r_eps_hat[row + fm_imin(xb + j, width - 1)];
        }
        floatL e = absL(eps.v);
        a_eps = e > tau_e ? 1.0f - tau_e / e : (floatL)(0.0f);  // eq. 27
    }
#endif
    floatL rate = blend_rate(r_alpha_slice, n_v, vx.v, vy.v, n_prev, a_eps);
    floatL alpha = blend_alpha(rate, btw.v);

    // Step 2 (eq. 12): update b_i(t) in place, depth at the quadrant center of frame t.
    UL h0, h1;
#ifndef RELIGHT  // (relit: plane i blends the sample's albedo instead, below)
    blend_buffer(alpha, sr.v, sg.v, sb.v, btr.v, btg.v, btb.v, dq.v, &h0.v, &h1.v);
#endif
    __global uint2* plane_i = (__global uint2*)(rw_buffers + (size_t)i_t * npx * 4);
#ifdef RELIGHT
    // The static layer (eq. 12 on the sample's albedo, bumped normal and ks): plane i holds the
    // albedo where the colour would be, plane K + i the normal and ks; s_t itself (lit) still
    // enters the output below.
    FL a0, a1, a2, m0, m1, m2, m3, c0, c1, c2, c3;
    {  // (r_sample_static: albedo, then normal + ks, per sample)
        int p0 = row + xb;
        floatL unused;
        records_to_lanes_s(r_sample_static + 2 * p0, 2, nvalid, &a0.v, &a1.v, &a2.v, &unused);
#ifdef NATIVE
        m0.v = m1.v = m2.v = m3.v = c0.v = c1.v = c2.v = c3.v = (floatL)(0.0f);
#else
        records_to_lanes_s(r_sample_static + 2 * p0 + 1, 2, nvalid, &m0.v, &m1.v, &m2.v, &m3.v);
        records_to_lanes(r_b_tilde2 + p0, nvalid, &c0.v, &c1.v, &c2.v, &c3.v);
#endif
    }
    blend_buffer(alpha, a0.v, a1.v, a2.v, btr.v, btg.v, btb.v, dq.v, &h0.v, &h1.v);
#ifndef NATIVE  // NATIVE (shading = native): the albedo plane alone
    UL g0, g1;
    floatL one_a = 1.0f - alpha;
    nrm_pack(alpha * m0.v + one_a * c0.v, alpha * m1.v + one_a * c1.v, alpha * m2.v + one_a * c2.v,
              alpha * m3.v + one_a * c3.v, &g0.v, &g1.v);
    __global uint* plane_i2 = (__global uint*)(rw_buffers + (size_t)K * npx * 4) + (size_t)i_t * npx;
    __global ushort* plane_i3 = (__global ushort*)(rw_buffers + (size_t)K * npx * 6) + (size_t)i_t * npx;
#endif
#endif

    // Step 3 (eq. 20) with the adaptive samples standing in for the buffers that failed (§5.3).
    FL accr = ftr, accg = ftg, accb = ftb, wsum = ftw;
    if (any_extra)
        add_extras(&fl, &base, extra_weight(fl.v, ftw.v), nvalid, row, xb, i_t, has_buffer, npx, r_extra,
                   r_extra_static, rw_buffers, &accr, &accg, &accb, &wsum);
    FL cr, cg, cb;
    blend_output(alpha, sr.v, sg.v, sb.v, accr.v, accg.v, accb.v, wsum.v, &cr.v, &cg.v, &cb.v);

    // Step 4 (eq. 8)
    FL nn, al;
    nn.v = blend_n(rate, n_prev);
    al.v = alpha;
    IL ev;
    ev.v = 1 + (base.v >= 0 ? fail_count(fl.v) : (intL)(0));
#if LANES == 8 && defined(__clang__)
    if (nvalid == LANES) {  // a whole run: vector stores (unaligned types: any width)
        const int p0 = row + xb;
        STORE_U(uint8u, plane_i + p0, 0) = __builtin_shufflevector(h0.v, h1.v, 0, 8, 1, 9, 2, 10, 3, 11);
        STORE_U(uint8u, plane_i + p0, 1) = __builtin_shufflevector(h0.v, h1.v, 4, 12, 5, 13, 6, 14, 7, 15);
#if defined(RELIGHT) && !defined(NATIVE)
        STORE_U(uint8u, plane_i2 + p0, 0) = g0.v;
        STORE_U(ushort8u, plane_i3 + p0, 0) = convert_ushort8(g1.v);
#endif
        rgb_run_store(rw_color + 3 * p0, cr.v, cg.v, cb.v);
        STORE_U(uchar8u, rw_n_next + p0, 0) = convert_uchar8(convert_int8(nn.v));
        STORE_U(float8u, rw_alpha + p0, 0) = al.v;
        STORE_U(uchar8u, rw_evals + p0, 0) = convert_uchar8(ev.v);
        return;
    }
#endif
#pragma unroll
    for (int j = 0; j < LANES; ++j) {
        if (j >= nvalid) continue;
        int p = row + xb + j;
        plane_i[p] = (uint2)(h0.s[j], h1.s[j]);
#if defined(RELIGHT) && !defined(NATIVE)
        plane_i2[p] = g0.s[j];
        plane_i3[p] = (ushort)g1.s[j];
#endif
        rw_color[3 * p] = cr.s[j];
        rw_color[3 * p + 1] = cg.s[j];
        rw_color[3 * p + 2] = cb.s[j];
        rw_n_next[p] = (uchar)nn.s[j];
        rw_alpha[p] = al.s[j];
        rw_evals[p] = (uchar)ev.s[j];
    }
}
