// Pass "gather": amortized supersampling steps 2 and 3 up to the blend (§5.1, eq. 13-19),
// the reprojection-failure mask that drives adaptive evaluation (§5.3), and the newest residual
// e_0 (§6.1, eq. 23).
//
// Resources (K = 4 subpixel buffers b_k, each at screen resolution, offset phi_k):
//   r_p_center, r_n_center  float4  DERIVED: the sample's surface at x_q + g_t (the frame's one ray);
//                                   else the surface cast at the pixel center x_c = p + 0.5
//                                   (pass "surface" layout: p.w = object or -1, n.w = depth_view)
//   r_p_quad,  r_n_quad     float4  without DERIVED: the surface cast at x_q = x_c + phi_i(t)
//   r_sample                float4  the new sample s_t at x_q + g_t (step 1)
//   r_frames                float4  frame records: [0] frame t, [1] frame t-1, [2 + k] frame tau_k
//                                   (the frame buffer k was last written), FRAME_STRIDE rows each
//   r_lanes                 float4  the four buffers' frames as SIMD lanes (lane k = buffer k):
//                                   rows 0..3 fx, fy, cx, cy; then per object 12 rows, the
//                                   3×4 object->camera map of frame tau_k (row-major entries)
//   r_buffers               half4   b_0..b_3 planes (rgb estimate, a = depth_view at tau_k); RELIGHT:
//                                   albedo for rgb, then the 4 packed normal + ks planes (NRM_PLANES)
//   r_n_prev                uchar   N_{t-1} (effective number of samples, 0 = none) at frame t-1
//   rw_b_tilde              float4  b~(x_q): rgb, w = sum of tent weights of valid buffers (eq. 16/18)
//   rw_f_tilde              float4  f~(x_c) numerator: rgb = sum w_k b_k(.), w = sum w_k (eq. 20)
//   rw_fail                 uchar   bit k set: buffer k fails to reproject x_c (frustum or depth)
//   rw_aux                  float4  (v_x, v_y) fractional velocity, N_{t-1}[pi_{t-1}(p)], depth_view
//                                   at x_q (what "update" stores with b_i; 0 = background)
//   rw_residual_ring        char4   e_k ring (DYNAMIC only): slot t%4 <- s_t - b~ (8 bits, eq. 23)
//   r_owner                 int     the object of each frame-record object or slot (SILHOUETTES, EDGE_BITS: a
//                                   deforming mesh's triangle slots are one object)
//   r_p_sample              float4  EDGE_BITS: the sample's surface (without DERIVED; with it, r_p_center)
//   rw_edges                uchar   EDGE_BITS (edges = resolve): bit 0 any buffer failed (rw_fail != 0), bit 1
//                                   the sample's object differs from its right neighbour's, bit 2 from the one
//                                   below's (borders clamped): pass "resolve"'s unstable test, read 3×3 there
// Parameters: width, height, i = i(t), depth_tol, has_buffer (bit k: b_k written at least once).
//
// SILHOUETTES (silhouettes = sample, beyond the paper; §8 leaves silhouettes unsupersampled): a pixel
// whose sample lies on another object than a 4-neighbour's sample (or on background beside one) fails
// step 3 in all four buffers, so that §5.3 evaluates a fresh sample in each of its quadrants. Its
// buffers hold the surface of one side of the edge, or of where the edge was: f~ would show the
// sample's side alone, lagging behind a moving edge. Step 2 (b~) is unchanged.
// Global size (ceil(width / LANES), height), the row padded to whole work-groups where the host sets
// a local size (GpuContext.local_gather): one work-item does LANES consecutive pixels of a row.
//
// DERIVED (points = derived, the default): x_c and x_q are put on the sample's tangent plane, its
// point and shading normal at frame t, by intersecting the rays through them (plane_point). The
// paper rasterizes once, at the jittered position, and offsets the interpolated reprojection
// coordinates (§5.1: "the vertex shader computes the reprojection coordinates"); this is the
// same first-order step, exact where the surface is flat over that half pixel. Where another
// surface lies at x_c (silhouettes) it extends the sample's: the depth test then fails against the
// buffers and §5.3's adaptive samples, real rays, take over. It saves two of three ray casts.
//
// Written once in lane types (common/lanes.cl): LANES = 1 is one pixel per work-item (a GPU's
// form), LANES = 8 eight pixels of a row as float8 (PoCL's: its work-group loop does not
// vectorize code like this). Every step is the same code for every lane; the maps of the objects
// the lanes see (Map34) are splats of scalars when all lanes see one object (the common case),
// each lane's own otherwise (object edges), so LANES 1 and 8 give the same bits. Only the texel
// reads (one 64-bit word per texel) are per lane. Avoided because they are library calls on PoCL:
// scalar math built-ins, dot(), vload*/vstore*/vload_half* (private arrays are unions, halves are
// converted by texel_planesL, common/half.cl), per-lane loops to build lane masks (mask_bitsL). Lanes past the
// row's end compute on the last pixel and are not stored. A reconstruction whose live lanes all
// fetch exactly on a texel (r <= 1/2: step 2 without zoom) reads one texel instead of four; one
// whose lanes' 2×2 blocks lie side by side (a pan) reads each row's LANES + 1 texels once, and
// step 2 of the same buffer takes its one texel from those rows (SideTexels).
// Held to the float64 reference at both LANES (tests/test_amortized_reference.py).

#include "common/frame.cl"
#include "common/fetch.cl"
#ifdef RELIGHT
#include "materials.cl"
#endif
#include "common/lanes.cl"
#include "common/records.cl"  // records_to_lanes, lanes_to_records: a run of pixels' float4 records
#include "common/masks.cl"    // mask_bitsL, bits_maskL: lane masks as bits and back
#include "common/half.cl"  // texel_planesL, texel_float4: a texel's four halves as floats

#define K 4

#if LANES == 8
// The lanes of a shifted down by one, e entering as the last: lane l gets a's lane l + 1.
#define SHIFT_IN(a, e) ((float8)((a).s1, (a).s2, (a).s3, (a).s4, (a).s5, (a).s6, (a).s7, (e)))
#else
#define SHIFT_IN(a, e) (e)
#endif

typedef union { float4 v; float s[4]; } F4;  // a float4's lanes one by one

// RELIGHT's second plane of each buffer (normal + ks) packed in 48 bits: a uint (x, y in 12 bits
// each, z's low 8) and a ushort (z's high 4, ks in 12). x, y, z are the mean normal's components as
// q = rint(2047 c) + 2048, ks as rint(4095 ks) (update.cl pack_normal); 12 bits hold what a half
// holds at |c| >= 1/2 (a step of 2^-11).
#define NRM_SN (1.0f / 2047.0f)
#define NRM_KS (1.0f / 4095.0f)
FM_INLINE void nrm_decodeL(uintL lo, uintL hi, floatL* v) {
    v[0] = convert_floatL(convert_intL(lo & 0xfffu) - 2048) * NRM_SN;
    v[1] = convert_floatL(convert_intL((lo >> 12) & 0xfffu) - 2048) * NRM_SN;
    v[2] = convert_floatL(convert_intL((lo >> 24) | ((hi & 0xfu) << 8)) - 2048) * NRM_SN;
    v[3] = convert_floatL(convert_intL(hi >> 4)) * NRM_KS;
}
FM_INLINE float4 nrm_decode1(uint lo, uint hi) {
    return (float4)((float)((int)(lo & 0xfffu) - 2048) * NRM_SN, (float)((int)((lo >> 12) & 0xfffu) - 2048) * NRM_SN,
                    (float)((int)((lo >> 24) | ((hi & 0xfu) << 8)) - 2048) * NRM_SN, (float)(int)(hi >> 4) * NRM_KS);
}

FM_INLINE floatL inv_depthL(floatL z) { return (z > 1e-20f || z < -1e-20f) ? 1.0f / z : (floatL)(0.0f); }
// eq. 13 along one axis with the reciprocal radius (one division per reconstruction, not four),
// for d >= 0 (the callers' d are f and 1 - f, f in [0, 1]): |d| = d, and 1 - d/r <= 1 needs no
// upper clamp. A texel within `snap` px of the radius (d >= r - snap) gets 0: 1 - d/r <= snap/r.
// At snap = 0 the same bits as clamp(1 - |d|/r, 0, 1) in two fewer operations.
FM_INLINE floatL tentL(floatL d, floatL inv_r, floatL snap_w) {
    floatL t = 1.0f - d * inv_r;
    return t > snap_w ? t : (floatL)(0.0f);
}
// Step 2's snap (px). At r = 1/2 (step 2 without zoom) the other buffers' texels lie half a pixel
// from x_q, on the tent's edge: weight 0 (§5.1: under panning each buffer "effectively undergoes
// nearest-sampling"). In float32 (positions of a few hundred px, plane_point, r from the Jacobian)
// they come out at up to ~1e-4 px inside it, weights of 1e-7 to 2.4e-4 measured on the still-camera
// teapot, and each such buffer was fetched and blended for nothing: 75 % of pixels read one buffer
// more there. Step 3 keeps 0 (its weights decide §5.3's failures).
#define TENT_SNAP 0x1p-11f


// phi_k (SPEC §11): phi_x = -1/4 for k even, +1/4 for k odd; phi_y = -1/4 for k < 2, +1/4 for k >= 2.
// The values come from PHI in workbench/engine/alpha_table.py as -D PHI_X0..3, PHI_Y0..3.
FM_INLINE float phi_x(int k) { return k == 0 ? PHI_X0 : k == 1 ? PHI_X1 : k == 2 ? PHI_X2 : PHI_X3; }
FM_INLINE float phi_y(int k) { return k == 0 ? PHI_Y0 : k == 1 ? PHI_Y1 : k == 2 ? PHI_Y2 : PHI_Y3; }

// The bilinear blend of texels a (x0, y0), b (x1, y0), c (x0, y1), d (x1, y1), and the smallest
// depth among the texels of nonzero weight (bilinear_half4_min_depth's, fetch.cl).
FM_INLINE floatL bilinearL(floatL a, floatL b, floatL c, floatL d, floatL fx, floatL fy) {
    floatL top = a + (b - a) * fx, bottom = c + (d - c) * fx;
    return top + (bottom - top) * fy;
}
FM_INLINE floatL min_depthL(floatL a, floatL b, floatL c, floatL d, floatL fx, floatL fy) {
    floatL md = a;
    md = fx > 0.0f ? minL(md, b) : md;
    md = fy > 0.0f ? minL(md, c) : md;
    return (fx > 0.0f && fy > 0.0f) ? minL(md, d) : md;
}

// Reprojection of LANES points (camera-space X, Y, Z of frame tau_k) into buffer k: eq. 14 in texel
// space, u = pi_{tau_k}(x) - phi_k - 1/2, the tent weights of radius R on the 2×2 nearest texels
// (eq. 17; a texel within `snap` px of R weighs 0, tentL), and the one bilinear fetch that equals
// their 16-tap sum (eq. 18, 19 with SPEC §11):
// o_k = ((w10 + w11) / w_k, (w01 + w11) / w_k). The tent is separable, so these are
// (wx1 / (wx0 + wx1), wy1 / (wy0 + wy1)) and w_k = (wx0 + wx1)(wy0 + wy1).
// Lanes in lanes_on (bit j) that pass the frustum and depth tests add w_k b_k(.) to lane j of
// acc (r, g, b, w planes, and with RELIGHT the second plane's four channels in acc[4..7]), or,
// given a lighting context `lc` (RELIGHT, step 3), w_k L_t(b_k(.)): the buffer's static layer
// lit at frame t (relightL);
// returns the bits of the lanes that passed. The fetch is bilinear_half4_min_depth (fetch.cl):
// the depth test uses the interpolated depth, and a zero-depth texel of nonzero weight fails.
// Both planes of a buffer (RELIGHT: NPLANES = 2) are read with the same addressing. NATIVE (shading =
// native, §6's alternative): the buffers hold the albedo alone (one plane) and step 3 lights it with
// the frame's own sample's normal and ks, the dynamic layer at native resolution.
#if defined(RELIGHT) && !defined(NATIVE)
#define NPLANES 2
#else
#define NPLANES 1
#endif
// Buffer k's packed normal plane: K half4 planes, then K uint planes, then K ushort planes.
#define NRM_PLANES(k) \
    __global const uint* nlo = (__global const uint*)(r_buffers + (size_t)K * npx * 4) + (size_t)(k) * npx; \
    __global const ushort* nhi = (__global const ushort*)(r_buffers + (size_t)K * npx * 6) + (size_t)(k) * npx
#ifdef RELIGHT
typedef struct {
    floatL px, py, pz;  // world position at x_c, frame t
    floatL inv[9];      // world->object rows of the pixel's object (the normal's map, frame.cl normal_to_world)
    floatL flip;        // +1 / -1: light the side the camera sees (as pass "shade")
    floatL shininess;   // the material's exponent (MaterialInfo.shininess)
    floatL l[3], h[3];   // unit vectors to the light and halfway to the eye at x_c (the same for all K)
    float3 eye, light, light_color;
    float ambient;
#ifdef NATIVE
    floatL sample_n[4];  // the frame's sample: bumped object-space normal, ks (native resolution)
#endif
#ifdef MT_USER_LIGHTING
    intL kind, off;                // the pixel's material and its parameters' offset in prm
    __global const float* prm;
#endif
} LightCtx;
FM_INLINE void relightL(const LightCtx* c, const floatL* v, floatL* rgb, uint ok);
#else
typedef int LightCtx;
#endif

FM_INLINE uint finish_reconstructL(intL on, uint live, floatL md, floatL* v, floatL Z, floatL w, float depth_tol,
                                   floatL* acc, const LightCtx* lc);

// Step 3's side-by-side texels of one buffer (reconstructL's pan path: two rows of LANES + 1
// texels from b0 and b1), kept for step 2 of the same buffer. Step 2's x_q is x_c + phi_i, a quarter
// pixel away, and its radius is half step 3's: without zoom its one texel (nearest sampling) is one
// of step 3's 2×2, since floor(u + phi_i + 1/2) is floor(u) or floor(u) + 1. Under a pan step 2
// then takes it from here (a row, or a row shifted by one lane): the same halves converted the same
// way, so the same bits, without its loads and conversions (brick pan's gather 10 % faster).
// One plane only: with RELIGHT's second plane kept as well the teapot's gather was 40 % slower.
typedef struct {
    int on, b0, b1;    // on: the pan path ran, its rows starting at texels b0 and b1
    floatL a[4], c[4]; // each row's first LANES texels, channel planes
    F4 ea, ec;         // each row's texel LANES
} SideTexels;

FM_INLINE uint reconstructL(int k, floatL X, floatL Y, floatL Z, floatL R, float snap, int lanes_on,
                         __global const float4* intr, int width, int height,
                         __global const half* r_buffers, int npx, float depth_tol, floatL* acc,
                         const LightCtx* lc, SideTexels* keep, const SideTexels* have) {
    const float phx = phi_x(k), phy = phi_y(k);
    __global const float* in = (__global const float*)intr;
    floatL iz = inv_depthL(Z);
    floatL sx = in[0 + k] * X * iz + in[8 + k];
    floatL sy = in[4 + k] * Y * iz + in[12 + k];
    intL inside = Z > 1e-6f && sx >= 0.0f && sy >= 0.0f && sx < (float)width && sy < (float)height;
    floatL ux = sx - phx - 0.5f, uy = sy - phy - 0.5f;
    floatL qx = floorL(ux), qy = floorL(uy);
    floatL fx = ux - qx, fy = uy - qy;
    floatL inv_r = 1.0f / R, snap_w = snap * inv_r;
    floatL wx0 = tentL(fx, inv_r, snap_w), wx1 = tentL(1.0f - fx, inv_r, snap_w);
    floatL wy0 = tentL(fy, inv_r, snap_w), wy1 = tentL(1.0f - fy, inv_r, snap_w);
    floatL wxs = wx0 + wx1, wys = wy0 + wy1;
    floatL w = wxs * wys;
    floatL pos_x = qx + (wxs > 0.0f ? wx1 / wxs : (floatL)(0.0f));
    floatL pos_y = qy + (wys > 0.0f ? wy1 / wys : (floatL)(0.0f));
    // bilinear_half4_min_depth's addressing, for the LANES pixels at once
    // floor(pos) is q or q + 1: pos = q + o rounded with o in [0, 1], and q + 1 is exact.
    floatL bqx = pos_x >= qx + 1.0f ? qx + 1.0f : qx, bqy = pos_y >= qy + 1.0f ? qy + 1.0f : qy;
    floatL bfx = pos_x - bqx, bfy = pos_y - bqy;
    intL ix = convert_intL(bqx), iy = convert_intL(bqy);
    intL x0 = iclampL(ix, 0, width - 1), x1 = iclampL(ix + 1, 0, width - 1);
    intL y0 = iclampL(iy, 0, height - 1) * width, y1 = iclampL(iy + 1, 0, height - 1) * width;
    intL on = inside & (w > 0.0f);
    uint live = mask_bitsL(on) & (uint)lanes_on;
    if (live == 0u) return 0u;  // no lane to fetch (background, off-screen, zero-weight tents)
    IL i00, i01, i10, i11;
    i00.v = y0 + x0; i01.v = y0 + x1; i10.v = y1 + x0; i11.v = y1 + x1;
    // The 2×2 texels of the LANES pixels, one 64-bit word (4 halves) each; indices are clamped, so
    // every lane reads (lanes off are masked below).
    ULL ta, tb, tc, td;
    floatL v[4 * NPLANES], md;
    // Nearest sampling: with r <= 1/2 one of each pair of tent weights is 0 (paper §5.1: under
    // panning each buffer "effectively undergoes nearest-sampling"), so o_k is 0 or 1 and the
    // bilinear fetch lands on a texel (bfx = bfy = 0). When it does for every live lane, texel a
    // alone gives the same bits (a + (b - a) * 0 = a, and the min depth is a's): one load and
    // one half conversion per channel instead of four. Step 2 (r = r_k, ~1/2 without zoom) takes
    // this path almost always; step 3 (2 r_k) almost never.
    uint exact = mask_bitsL((bfx == 0.0f) & (bfy == 0.0f));
    if ((exact & live) == live) {
        int a0 = i00.s[0];
        int contiguous = mask_bitsL(i00.v == a0 + LANE_IOTA) == LANES_ALL;
#if NPLANES == 1
        if (have && have->on && contiguous &&
            (a0 == have->b0 || a0 == have->b0 + 1 || a0 == have->b1 || a0 == have->b1 + 1)) {
            // step 2 under a pan: the texels step 3 read (SideTexels)
#pragma unroll
            for (int c = 0; c < 4; ++c)
                v[c] = a0 == have->b0 ? have->a[c] : a0 == have->b0 + 1 ? SHIFT_IN(have->a[c], have->ea.s[c])
                     : a0 == have->b1 ? have->c[c] : SHIFT_IN(have->c[c], have->ec.s[c]);
            md = v[3];
            return finish_reconstructL(on, live, md, v, Z, w, depth_tol, acc, lc);
        }
#endif
        {
            __global const ulong* ub = (__global const ulong*)(r_buffers + (size_t)k * npx * 4);
            if (contiguous) {
#pragma unroll
                for (int j = 0; j < LANES; ++j) ta.s[j] = ub[a0 + j];
            } else {
#pragma unroll
                for (int j = 0; j < LANES; ++j) ta.s[j] = ub[i00.s[j]];
            }
            texel_planesL(ta.v, v);
        }
#if NPLANES == 2
        {
            NRM_PLANES(k);
            UL lo, hi;
            if (contiguous) {
#pragma unroll
                for (int j = 0; j < LANES; ++j) { lo.s[j] = nlo[a0 + j]; hi.s[j] = nhi[a0 + j]; }
            } else {
#pragma unroll
                for (int j = 0; j < LANES; ++j) { lo.s[j] = nlo[i00.s[j]]; hi.s[j] = nhi[i00.s[j]]; }
            }
            nrm_decodeL(lo.v, hi.v, v + 4);
        }
#endif
        md = v[3];
        return finish_reconstructL(on, live, md, v, Z, w, depth_tol, acc, lc);
    }
    // Neighbouring texels: when the LANES pixels' 2×2 blocks are side by side on two rows (a pan:
    // every lane reprojects by the same offset), texel b of lane j is texel a of lane j + 1. The
    // LANES + 1 texels of each row are then read once (at LANES 8: 18 loads, not 32) and converted
    // once: b and d are a and c shifted by a lane, the last texel appended (8 conversions, not 16).
    const intL lane = LANE_IOTA;
    int b0 = i00.s[0], b1 = i10.s[0];
    intL side = (i00.v == b0 + lane) & (i01.v == b0 + 1 + lane) & (i10.v == b1 + lane) & (i11.v == b1 + 1 + lane);
    if (mask_bitsL(side) == LANES_ALL) {
        {
            __global const ulong* ub = (__global const ulong*)(r_buffers + (size_t)k * npx * 4);
#pragma unroll
            for (int j = 0; j < LANES; ++j) { ta.s[j] = ub[b0 + j]; tc.s[j] = ub[b1 + j]; }
            F4 e0, e1;
            e0.v = texel_float4(ub[b0 + LANES]);
            e1.v = texel_float4(ub[b1 + LANES]);
            floatL pa[4], pc[4];
            texel_planesL(ta.v, pa);
            texel_planesL(tc.v, pc);
#if NPLANES == 1
            if (keep) {
                keep->on = 1; keep->b0 = b0; keep->b1 = b1; keep->ea = e0; keep->ec = e1;
#pragma unroll
                for (int c = 0; c < 4; ++c) { keep->a[c] = pa[c]; keep->c[c] = pc[c]; }
            }
#endif
#pragma unroll
            for (int c = 0; c < 4; ++c) {
                floatL a = pa[c], cc = pc[c];
                floatL b = SHIFT_IN(a, e0.s[c]);
                floatL d = SHIFT_IN(cc, e1.s[c]);
                v[c] = bilinearL(a, b, cc, d, bfx, bfy);
                if (c == 3) md = min_depthL(a, b, cc, d, bfx, bfy);
            }
        }
#if NPLANES == 2
        {
            NRM_PLANES(k);
            UL la, ha, lc_, hc;
#pragma unroll
            for (int j = 0; j < LANES; ++j) {
                la.s[j] = nlo[b0 + j]; ha.s[j] = nhi[b0 + j]; lc_.s[j] = nlo[b1 + j]; hc.s[j] = nhi[b1 + j];
            }
            F4 e0, e1;
            e0.v = nrm_decode1(nlo[b0 + LANES], nhi[b0 + LANES]);
            e1.v = nrm_decode1(nlo[b1 + LANES], nhi[b1 + LANES]);
            floatL a[4], cc[4];
            nrm_decodeL(la.v, ha.v, a);
            nrm_decodeL(lc_.v, hc.v, cc);
#pragma unroll
            for (int c = 0; c < 4; ++c) {
                floatL b = SHIFT_IN(a[c], e0.s[c]);
                floatL d = SHIFT_IN(cc[c], e1.s[c]);
                v[4 + c] = bilinearL(a[c], b, cc[c], d, bfx, bfy);
            }
        }
#endif
        return finish_reconstructL(on, live, md, v, Z, w, depth_tol, acc, lc);
    }
    {
        __global const ulong* ub = (__global const ulong*)(r_buffers + (size_t)k * npx * 4);
#pragma unroll
        for (int j = 0; j < LANES; ++j) {
            ta.s[j] = ub[i00.s[j]]; tb.s[j] = ub[i01.s[j]]; tc.s[j] = ub[i10.s[j]]; td.s[j] = ub[i11.s[j]];
        }
        floatL pa[4], pb[4], pc[4], pd[4];
        texel_planesL(ta.v, pa);
        texel_planesL(tb.v, pb);
        texel_planesL(tc.v, pc);
        texel_planesL(td.v, pd);
#pragma unroll
        for (int c = 0; c < 4; ++c) {
            floatL a = pa[c], b = pb[c], cc = pc[c], d = pd[c];
            v[c] = bilinearL(a, b, cc, d, bfx, bfy);
            if (c == 3) md = min_depthL(a, b, cc, d, bfx, bfy);
        }
    }
#if NPLANES == 2
    {
        NRM_PLANES(k);
        UL l0, h0, l1, h1, l2, h2, l3, h3;
#pragma unroll
        for (int j = 0; j < LANES; ++j) {
            l0.s[j] = nlo[i00.s[j]]; h0.s[j] = nhi[i00.s[j]]; l1.s[j] = nlo[i01.s[j]]; h1.s[j] = nhi[i01.s[j]];
            l2.s[j] = nlo[i10.s[j]]; h2.s[j] = nhi[i10.s[j]]; l3.s[j] = nlo[i11.s[j]]; h3.s[j] = nhi[i11.s[j]];
        }
        floatL a[4], b[4], cc[4], d[4];
        nrm_decodeL(l0.v, h0.v, a); nrm_decodeL(l1.v, h1.v, b); nrm_decodeL(l2.v, h2.v, cc); nrm_decodeL(l3.v, h3.v, d);
#pragma unroll
        for (int c = 0; c < 4; ++c) v[4 + c] = bilinearL(a[c], b[c], cc[c], d[c], bfx, bfy);
    }
#endif
    return finish_reconstructL(on, live, md, v, Z, w, depth_tol, acc, lc);
}

// The depth and frustum verdict of reconstructL's lanes and their accumulation into acc.
FM_INLINE uint finish_reconstructL(intL on, uint live, floatL md, floatL* v, floatL Z, floatL w, float depth_tol,
                                   floatL* acc, const LightCtx* lc) {
    intL pass = on & (md > 0.0f) & (absL(Z - v[3]) <= depth_tol * absL(Z));
    uint ok = mask_bitsL(pass) & live;
    if (ok == 0u) return 0u;
    intL okv = bits_maskL(ok);
    floatL c0 = v[0], c1 = v[1], c2 = v[2];
#ifdef RELIGHT
    if (lc) {  // step 3 with the static layer: the buffer's reconstruction lit at frame t
        floatL rgb[3];
#ifdef NATIVE
        floatL vn[8] = {v[0], v[1], v[2], v[3], lc->sample_n[0], lc->sample_n[1], lc->sample_n[2], lc->sample_n[3]};
        relightL(lc, vn, rgb, ok);
#else
        relightL(lc, v, rgb, ok);
#endif
        c0 = rgb[0]; c1 = rgb[1]; c2 = rgb[2];
    } else {
#if NPLANES == 2
#pragma unroll
        for (int c = 4; c < 8; ++c) acc[c] = okv ? acc[c] + w * v[c] : acc[c];
#endif
    }
#endif
    acc[0] = okv ? acc[0] + w * c0 : acc[0];
    acc[1] = okv ? acc[1] + w * c1 : acc[1];
    acc[2] = okv ? acc[2] + w * c2 : acc[2];
    acc[3] = okv ? acc[3] + w : acc[3];
    return ok;
}

#ifdef RELIGHT
// materials.cl lighting_lanes split in two, in its order of operations (contraction off, as
// there): the light and half vectors of the pixel, once for the K buffers (light_dirsL), then
// each buffer's Blinn-Phong with them (litL). The same bits as lighting_L.
#pragma OPENCL FP_CONTRACT OFF
FM_INLINE void light_dirsL(floatL px, floatL py, floatL pz, float3 eye, float3 light_pos, floatL* l, floatL* h) {
    floatL lx = light_pos.x - px, ly = light_pos.y - py, lz = light_pos.z - pz;
    floatL rl = LN(nz_rsqrt)(lx * lx + ly * ly + lz * lz);
    lx = lx * rl; ly = ly * rl; lz = lz * rl;
    floatL vx = eye.x - px, vy = eye.y - py, vz = eye.z - pz;
    floatL rv = LN(nz_rsqrt)(vx * vx + vy * vy + vz * vz);
    vx = vx * rv; vy = vy * rv; vz = vz * rv;
    floatL hx = lx + vx, hy = ly + vy, hz = lz + vz;
    floatL rh = LN(nz_rsqrt)(hx * hx + hy * hy + hz * hz);
    l[0] = lx; l[1] = ly; l[2] = lz;
    h[0] = hx * rh; h[1] = hy * rh; h[2] = hz * rh;
}
FM_INLINE void litL(const MaterialL* m, floatL nwx, floatL nwy, floatL nwz, const floatL* l, const floatL* h,
                    float3 light_color, float ambient, floatL* rgb) {
    floatL ndl = nwx * l[0] + nwy * l[1] + nwz * l[2];
    floatL ndh = nwx * h[0] + nwy * h[1] + nwz * h[2];
    floatL spec = (floatL)(0.0f);
    if (mask_bitsL(ndl > 0.0f))  // (no lane lit from the front: spec is 0, no pow)
        spec = ndl > 0.0f ? m->ks * LN(nz_pow)(ndh, m->shininess) : (floatL)(0.0f);
    floatL diff = LN(nz_max)(ndl, (floatL)(0.0f));
    rgb[0] = LN(nz_clamp01)(m->ar * ambient + light_color.x * (m->ar * diff + spec));
    rgb[1] = LN(nz_clamp01)(m->ag * ambient + light_color.y * (m->ag * diff + spec));
    rgb[2] = LN(nz_clamp01)(m->ab * ambient + light_color.z * (m->ab * diff + spec));
}
#pragma OPENCL FP_CONTRACT ON

// L_t of a buffer's reconstructed static layer v (v[0..2] albedo, v[4..6] the mean of the bumped
// object-space unit normals, v[7] ks; eq. 12 averages them like colours): pass "shade"'s lighting
// at frame t. The mean of spread normals is shorter than 1; Toksvig (1994) widens the lobe to
// s' = s f, f = |n| / (|n| + s (1 - |n|)), and scales its peak by (1 + s') / (1 + s), the ratio of
// the lobes' normalizations, so that averaged bumps do not sharpen the highlight.
FM_INLINE void relightL(const LightCtx* c, const floatL* v, floatL* rgb, uint ok) {
    floatL nx = v[4], ny = v[5], nz = v[6];
    floatL wx = c->inv[0] * nx + c->inv[3] * ny + c->inv[6] * nz;
    floatL wy = c->inv[1] * nx + c->inv[4] * ny + c->inv[7] * nz;
    floatL wz = c->inv[2] * nx + c->inv[5] * ny + c->inv[8] * nz;
    floatL rw = LN(nz_rsqrt)(maxL(wx * wx + wy * wy + wz * wz, (floatL)(1e-30f))) * c->flip;
    wx *= rw; wy *= rw; wz *= rw;
    floatL len = minL(LN(nz_sqrt)(maxL(nx * nx + ny * ny + nz * nz, (floatL)(1e-30f))), (floatL)(1.0f));
    floatL s0 = c->shininess;
    floatL f = len / maxL(len + s0 * (1.0f - len), (floatL)(1e-6f));
    MaterialL m;
    m.ar = v[0]; m.ag = v[1]; m.ab = v[2];
    m.nx = nx; m.ny = ny; m.nz = nz;  // (unused by the lighting)
    m.shininess = s0 * f;
    m.ks = v[7] * (1.0f + m.shininess) / (1.0f + s0);
    litL(&m, wx, wy, wz, c->l, c->h, c->light_color, c->ambient, rgb);
    // A zero mean normal: the static layer is a lit colour already (pass "static_lit": an object
    // whose shading does not change).
    intL lit_already = nx * nx + ny * ny + nz * nz == 0.0f;
#ifdef MT_USER_LIGHTING
    // A user lighting's lanes (ok: the lanes that passed): the same m, its normal made unit.
    floatL rn = LN(nz_rsqrt)(maxL(nx * nx + ny * ny + nz * nz, (floatL)(1e-30f)));
    m.nx = nx * rn; m.ny = ny * rn; m.nz = nz * rn;
    user_lighting_L(c->kind, &m, wx, wy, wz, c->px, c->py, c->pz, c->eye, c->light, c->light_color, c->ambient,
                        c->prm, c->off, ok, &rgb[0], &rgb[1], &rgb[2]);
#endif
    rgb[0] = lit_already ? v[0] : rgb[0];
    rgb[1] = lit_already ? v[1] : rgb[1];
    rgb[2] = lit_already ? v[2] : rgb[2];
}
#endif

#if defined(SILHOUETTES) || defined(EDGE_BITS)
// Bits j for pixels xb + j of row y, from their samples' objects (r_p.w through r_owner; -1
// background; the image's border clamped): *right, the object differs from its right neighbour's;
// *down, from the one below's; returned, from any 4-neighbour's (SILHOUETTES: on a silhouette).
FM_INLINE uint neighbour_bits(__global const float4* r_p, __global const int* r_owner, int xb, int y, int width,
                              int height, uint* right, uint* down) {
    int row = y * width, up = fm_imax(y - 1, 0) * width, below = fm_imin(y + 1, height - 1) * width;
    int prev = owner_of(r_owner, r_p[row + fm_imax(fm_imin(xb, width - 1) - 1, 0)].w);
    int cur = owner_of(r_owner, r_p[row + fm_imin(xb, width - 1)].w);
    uint bits = 0u, r = 0u, d = 0u;
#pragma unroll
    for (int j = 0; j < LANES; ++j) {
        int x = fm_imin(xb + j, width - 1);
        int next = owner_of(r_owner, r_p[row + fm_imin(x + 1, width - 1)].w);
        int o_up = owner_of(r_owner, r_p[up + x].w), o_down = owner_of(r_owner, r_p[below + x].w);
        if (cur != next) r |= 1u << j;
        if (cur != o_down) d |= 1u << j;
        if (cur != prev || cur != next || cur != o_up || cur != o_down) bits |= 1u << j;
        prev = cur;
        cur = next;
    }
    *right = r;
    *down = d;
    return bits;
}
#endif

// {{{ the per-pixel setup, LANES pixels at a time

typedef struct { floatL x, y, z; } VL;
// A 3×4 map (rows r = 0..2, columns c = 0..3: entry 4 r + c; column 3 the translation) for each
// lane: the map of the object that lane sees. When every lane sees one object (the common case)
// `one` is set and the entries are read as scalars from g[step * entry] where they are used (as
// loads that the compiler broadcasts, not 12 vectors held in registers); else e[entry] holds each
// lane's own. `one` is a constant at every call of pixel_setup, so each use compiles to one form.
typedef struct {
    int one, step;
    __global const float* g;
    floatL e[12];
} Map34;
#define MAP_E(M, i) ((M)->one ? (floatL)((M)->g[(M)->step * (i)]) : (M)->e[(i)])

// Lane l's float4 base[stride * o_l + row] as four lanes vectors t[0..3] (its x, y, z, w).
FM_INLINE void lanes_of_row(floatL* t, __global const float4* base, int stride, int row, const IL* o) {
    FL x, y, z, w;
#pragma unroll
    for (int l = 0; l < LANES; ++l) {
        float4 v = base[stride * o->s[l] + row];
        x.s[l] = v.x; y.s[l] = v.y; z.s[l] = v.z; w.s[l] = v.w;
    }
    t[0] = x.v; t[1] = y.v; t[2] = z.v; t[3] = w.v;
}
// Lane l's map: rows base[stride * o_l + 0..2] (frame records: object->world at FR_OBJ, world->object
// at FR_OBJ + 3; background lanes carry object 0 and are masked by the caller).
FM_INLINE void load_map(Map34* M, __global const float4* base, int stride, const IL* o, int uniform) {
    M->one = uniform;
    M->step = 1;
    M->g = (__global const float*)(base + stride * o->s[0]);
    if (uniform) return;
#pragma unroll
    for (int r = 0; r < 3; ++r) lanes_of_row(M->e + 4 * r, base, stride, r, o);
}
// The K maps from lane l's object o_l into each buffer's camera (r_lanes: row e of object o at
// 4 + 12 o + e, buffer k in float4 lane k): one float4 read gives an entry of all four.
FM_INLINE void load_buffer_maps(Map34* C, __global const float4* r_lanes, const IL* o, int uniform) {
#pragma unroll
    for (int k = 0; k < K; ++k) {
        C[k].one = uniform;
        C[k].step = 4;
        C[k].g = (__global const float*)(r_lanes + 4 + 12 * o->s[0]) + k;
    }
    if (uniform) return;
#pragma unroll
    for (int e = 0; e < 12; ++e) {
        floatL t[K];
        lanes_of_row(t, r_lanes + 4, 12, e, o);
#pragma unroll
        for (int k = 0; k < K; ++k) C[k].e[e] = t[k];
    }
}

FM_INLINE VL map_affine(const Map34* M, VL p) {
    VL r;
    r.x = MAP_E(M, 0) * p.x + MAP_E(M, 1) * p.y + MAP_E(M, 2) * p.z + MAP_E(M, 3);
    r.y = MAP_E(M, 4) * p.x + MAP_E(M, 5) * p.y + MAP_E(M, 6) * p.z + MAP_E(M, 7);
    r.z = MAP_E(M, 8) * p.x + MAP_E(M, 9) * p.y + MAP_E(M, 10) * p.z + MAP_E(M, 11);
    return r;
}
// The 3×3 part times v, row i of the product from entries rs i + cs j (constants after inlining).
FM_INLINE VL map_mul3(const Map34* M, VL v, int rs, int cs) {
    VL r;
    r.x = MAP_E(M, 0) * v.x + MAP_E(M, cs) * v.y + MAP_E(M, 2 * cs) * v.z;
    r.y = MAP_E(M, rs) * v.x + MAP_E(M, rs + cs) * v.y + MAP_E(M, rs + 2 * cs) * v.z;
    r.z = MAP_E(M, 2 * rs) * v.x + MAP_E(M, 2 * rs + cs) * v.y + MAP_E(M, 2 * rs + 2 * cs) * v.z;
    return r;
}
FM_INLINE VL map_linear(const Map34* M, VL v) { return map_mul3(M, v, 4, 1); }
// The transpose's: a normal through the world->object rows (frame.cl normal_to_world).
FM_INLINE VL map_linear_t(const Map34* M, VL v) { return map_mul3(M, v, 1, 4); }
FM_INLINE VL vl_affine(__global const float4* m, VL p) {  // one map for every lane: rows m[0..2]
    VL r;
    r.x = m[0].x * p.x + m[0].y * p.y + m[0].z * p.z + m[0].w;
    r.y = m[1].x * p.x + m[1].y * p.y + m[1].z * p.z + m[1].w;
    r.z = m[2].x * p.x + m[2].y * p.y + m[2].z * p.z + m[2].w;
    return r;
}
FM_INLINE floatL vl_dot(VL a, VL b) { return a.x * b.x + a.y * b.y + a.z * b.z; }
#define VL_DOT(a, b) ((a).x * (b).x + (a).y * (b).y + (a).z * (b).z)  // VL with VL or float3, as vl_dot

// Ray directions R^T K^-1 [x, y, 1] at screen x (LANES lanes) and one y.
FM_INLINE VL vl_ray_dir(__global const float4* fr, floatL px, float py) {
    float4 k = fr[FR_INTR];
    floatL a = (px - k.z) / k.x;
    float b = (py - k.w) / k.y;
    float3 c0 = fr[FR_CAM + 0].xyz, c1 = fr[FR_CAM + 1].xyz, c2 = fr[FR_CAM + 2].xyz;
    VL d;
    d.x = c0.x * a + (c1.x * b + c2.x);
    d.y = c0.y * a + (c1.y * b + c2.y);
    d.z = c0.z * a + (c1.z * b + c2.z);
    return d;
}

// DEPTH_MAX (-D, workbench/engine/render.py): the largest half float; the buffers keep depth in half precision.

// The point of the sample's tangent plane (through pw, unit normal nw, h = nw.(pw - eye)) on the
// ray d, in object space (the sample's point P offset through the world->object rows `inv`), and
// in *depth its depth_view. A grazing (|n.d| < 1e-6) or backward plane keeps the sample's point and
// depth: its reprojection is then off by under a pixel and the depth test decides.
FM_INLINE VL plane_point(__global const float4* fr, const Map34* inv, VL P, floatL depth_s, VL pw,
                         VL nw, floatL h, VL d, floatL* depth) {
    floatL den = vl_dot(nw, d);
    floatL u = den != 0.0f ? h / den : (floatL)(0.0f);
    intL ok = (absL(den) >= 1e-6f) & (u > 0.0f);
    float3 eye = fr[FR_EYE].xyz;
    VL dw;  // offset from the sample: precise near it
    dw.x = (eye.x - pw.x) + u * d.x;
    dw.y = (eye.y - pw.y) + u * d.y;
    dw.z = (eye.z - pw.z) + u * d.z;
    VL dp = map_linear(inv, dw), r;
    r.x = ok ? P.x + dp.x : P.x;
    r.y = ok ? P.y + dp.y : P.y;
    r.z = ok ? P.z + dp.z : P.z;
    *depth = ok ? minL(u, (floatL)(DEPTH_MAX)) : depth_s;
    return r;
}

// The LANES pixels' surfaces: with DERIVED the sample's (r_p_center/r_n_center), else the casts
// at x_c (r_p_center) and x_q (r_p_quad/r_n_quad): object-space point, normal, depth_view.
typedef struct {
    VL p, n;
    floatL depth;
#ifndef DERIVED
    VL q;
    floatL q_depth;
#endif
    IL obj, obj_q;  // the objects at x_c and x_q, background (-1) as 0: its lanes are masked
} Surfaces;

// What step 2 and 3 need of each pixel: x_c and x_q in each buffer's camera (frame tau_k), the
// footprint radius r_k, and what "update" stores with the new sample.
typedef struct {
    VL pc[K], pq[K];
    floatL r[K];
    floatL vx, vy, n_prev;  // fractional velocity since t-1, N_{t-1}[pi_{t-1}(x_c)] (0: off-screen)
    floatL dq;              // depth_view at x_q
#ifdef RELIGHT
    LightCtx light;         // step 3's lighting at x_c
#endif
} Setup;

#ifdef RELIGHT
#pragma OPENCL FP_CONTRACT OFF
// map_affine and vl_dot in pass "shade"'s order of operations, contraction off: step 3 lights the
// world point shade would light there, to the bit.
FM_INLINE VL map_affine_exact(const Map34* M, VL p) {
    VL r;
    r.x = MAP_E(M, 0) * p.x + MAP_E(M, 1) * p.y + MAP_E(M, 2) * p.z + MAP_E(M, 3) * 1.0f;
    r.y = MAP_E(M, 4) * p.x + MAP_E(M, 5) * p.y + MAP_E(M, 6) * p.z + MAP_E(M, 7) * 1.0f;
    r.z = MAP_E(M, 8) * p.x + MAP_E(M, 9) * p.y + MAP_E(M, 10) * p.z + MAP_E(M, 11) * 1.0f;
    return r;
}
FM_INLINE floatL vl_dot_exact(VL a, VL b) { return a.x * b.x + a.y * b.y + a.z * b.z; }
#pragma OPENCL FP_CONTRACT ON

// Step 3's lighting context: the world point at x_c (lp, object space), the object's world->object
// rows (the normal's map), its material exponent, the side of the surface the camera sees (as pass
// "shade", from the sample's normal n), and the light and half vectors there.
FM_INLINE void light_context(LightCtx* c, const Map34* M, const Map34* Inv, VL lp, VL n, const IL* obj, int uniform,
                             __global const float4* fr_now, __global const float* r_shininess,
                             __global const int* r_material, __global const float* r_params,
                             __global const float4* r_sample_static, int width, int xb, int y) {
    float3 eye = fr_now[FR_EYE].xyz;
    VL pw = map_affine_exact(M, lp);
    c->px = pw.x; c->py = pw.y; c->pz = pw.z;
#pragma unroll
    for (int r = 0; r < 3; ++r) {
#pragma unroll
        for (int q = 0; q < 3; ++q) c->inv[3 * r + q] = MAP_E(Inv, 4 * r + q);
    }
    VL ng = map_linear_t(Inv, n), to_eye = {eye.x - pw.x, eye.y - pw.y, eye.z - pw.z};
    c->flip = vl_dot_exact(ng, to_eye) < 0.0f ? (floatL)(-1.0f) : (floatL)(1.0f);
    if (uniform) {
        c->shininess = (floatL)(r_shininess[obj->s[0]]);
#ifdef MT_USER_LIGHTING
        c->kind = (intL)(r_material[obj->s[0]]); c->off = (intL)(8 * obj->s[0]);
#endif
    } else {
        FL sh;
#ifdef MT_USER_LIGHTING
        IL uk, uo;
#endif
#pragma unroll
        for (int l = 0; l < LANES; ++l) {
            sh.s[l] = r_shininess[obj->s[l]];
#ifdef MT_USER_LIGHTING
            uk.s[l] = r_material[obj->s[l]]; uo.s[l] = 8 * obj->s[l];
#endif
        }
        c->shininess = sh.v;
#ifdef MT_USER_LIGHTING
        c->kind = uk.v; c->off = uo.v;
#endif
    }
#ifdef MT_USER_LIGHTING
    c->prm = r_params;
#endif
    c->eye = eye; c->light = fr_now[FR_LIGHT].xyz;
    float4 lcw = fr_now[FR_LIGHT_COLOR];
    c->light_color = lcw.xyz; c->ambient = lcw.w;
    light_dirsL(c->px, c->py, c->pz, eye, c->light, c->l, c->h);
#ifdef NATIVE
    FL sn[4];  // the frame's own sample's bumped normal and ks (the dynamic layer at native resolution)
#pragma unroll
    for (int l = 0; l < LANES; ++l) {
        float4 q = r_sample_static[2 * (y * width + fm_imin(xb + l, width - 1)) + 1];
        sn[0].s[l] = q.x; sn[1].s[l] = q.y; sn[2].s[l] = q.z; sn[3].s[l] = q.w;
    }
#pragma unroll
    for (int q = 0; q < 4; ++q) c->sample_n[q] = sn[q].v;
#endif
}
#endif

// The per-pixel setup (§5.1): x_c = p + 1/2 and x_q = x_c + phi_i (DERIVED: on the sample's tangent
// plane), the surface tangents at x_c, and per buffer k the reprojection pi_{tau_k} (eq. 14), its
// Jacobian (eq. 15) and the footprint radius r_k; the velocity since t-1. `uniform` (a constant at
// each call): every lane sees one object, whose maps are then scalars.
FM_INLINE void pixel_setup(Setup* st, const Surfaces* sf, int uniform, __global const float4* fr_now,
                           __global const float4* fr_prev, __global const float4* r_lanes,
                           __global const uchar* r_n_prev, int width, int height, int xb, int y, float phx, float phy,
                           __global const float* r_shininess, __global const int* r_material,
                           __global const float* r_params, __global const float4* r_sample_static) {
    Map34 M, Inv;  // object->world, world->object (frame t)
    load_map(&M, fr_now + FR_OBJ, FR_OBJ_STRIDE, &sf->obj, uniform);
    load_map(&Inv, fr_now + FR_OBJ + 3, FR_OBJ_STRIDE, &sf->obj, uniform);
    floatL xcx = convert_floatL(iminL(xb + LANE_IOTA, width - 1)) + 0.5f;  // x_c (lanes past the row: its last)
    float xcy = (float)y + 0.5f;
    // Unit world normal (inverse transpose, frame.cl normal_to_world).
    VL nw = map_linear_t(&Inv, sf->n);
    floatL inorm = 1.0f / sqrt(vl_dot(nw, nw));
    nw.x *= inorm; nw.y *= inorm; nw.z *= inorm;
    VL d_c = vl_ray_dir(fr_now, xcx, xcy);
    float3 eye = fr_now[FR_EYE].xyz;
    VL Pc, Pq;
#ifdef DERIVED
    {
        VL pw = map_affine(&M, sf->p);
        VL rel = {pw.x - eye.x, pw.y - eye.y, pw.z - eye.z};
        floatL h = vl_dot(nw, rel), dc;
        Pc = plane_point(fr_now, &Inv, sf->p, sf->depth, pw, nw, h, d_c, &dc);
        VL d_q = vl_ray_dir(fr_now, xcx + phx, xcy + phy);
        Pq = plane_point(fr_now, &Inv, sf->p, sf->depth, pw, nw, h, d_q, &st->dq);
    }
#else
    Pc = sf->p;
    Pq = sf->q;
    st->dq = sf->q_depth;
#endif
#ifdef RELIGHT
    light_context(&st->light, &M, &Inv, Pc, sf->n, &sf->obj, uniform, fr_now, r_shininess, r_material, r_params,
                  r_sample_static, width, xb, y);
#endif
    // Surface tangents at x_c (frame.cl SURFACE_TANGENTS).
    VL t_x, t_y;
    {
        VL pw_c = map_affine(&M, Pc);
        VL rel = {pw_c.x - eye.x, pw_c.y - eye.y, pw_c.z - eye.z};
        float4 k = fr_now[FR_INTR];
        float3 ddx = fr_now[FR_CAM + 0].xyz / k.x, ddy = fr_now[FR_CAM + 1].xyz / k.y;
        VL dpx, dpy;
        SURFACE_TANGENTS(floatL, VL_DOT, nw, d_c, rel, ddx, ddy, dpx, dpy);
        t_x = map_linear(&Inv, dpx);
        t_y = map_linear(&Inv, dpy);
    }
    // Per buffer: x_c and x_q in its camera, the Jacobian (eq. 15), r_k (SPEC §11: half the larger
    // row sum, clamped).
    __global const float* intr = (__global const float*)r_lanes;
    Map34 C[K];
    load_buffer_maps(C, r_lanes, &sf->obj, uniform);
#ifndef DERIVED
    Map34 Cq[K];  // the quadrant's cast may hit another object than the center's
    if (!uniform) load_buffer_maps(Cq, r_lanes, &sf->obj_q, 0);
#endif
#pragma unroll
    for (int k = 0; k < K; ++k) {
        VL X = map_affine(&C[k], Pc), dx = map_linear(&C[k], t_x), dy = map_linear(&C[k], t_y);
        floatL iz = inv_depthL(X.z), j00, j01, j10, j11;
        JACOBIAN(intr[0 + k], intr[4 + k], iz, X.x, X.y, dx.x, dx.y, dx.z, dy.x, dy.y, dy.z, j00, j01, j10, j11);
        st->r[k] = clampL(0.5f * maxL(absL(j00) + absL(j01), absL(j10) + absL(j11)), 1e-3f, 64.0f);
        st->pc[k] = X;
#ifdef DERIVED
        st->pq[k] = map_affine(&C[k], Pq);
#else
        st->pq[k] = map_affine(uniform ? &C[k] : &Cq[k], Pq);
#endif
    }
    // Velocity since t-1 and N_{t-1}[pi_{t-1}(x_c)] (frame.cl reproject, world_to_screen).
    Map34 Mp;
    load_map(&Mp, fr_prev + FR_OBJ, FR_OBJ_STRIDE, &sf->obj, uniform);
    VL cp = vl_affine(fr_prev + FR_CAM, map_affine(&Mp, Pc));
    float4 kp = fr_prev[FR_INTR];
    floatL izp = absL(cp.z) > 1e-20f ? 1.0f / cp.z : (floatL)(0.0f);
    floatL spx = kp.x * cp.x * izp + kp.z, spy = kp.y * cp.y * izp + kp.w;
    floatL ddx = xcx - spx, ddy = xcy - spy;
    st->vx = ddx - floorL(ddx);
    st->vy = ddy - floorL(ddy);
    intL ins = cp.z > 1e-6f && spx >= 0.0f && spy >= 0.0f && spx < (float)width && spy < (float)height;
    IL at;  // the texel of t-1 under x_c (clamped: every lane reads, lanes outside take 0)
    at.v = iclampL(convert_intL(floorL(spy)), 0, height - 1) * width + iclampL(convert_intL(floorL(spx)), 0, width - 1);
    FL np;
#pragma unroll
    for (int j = 0; j < LANES; ++j) np.s[j] = (float)r_n_prev[at.s[j]];
    st->n_prev = ins ? np.v : (floatL)(0.0f);
}

// }}}

__kernel void gather(__global const float4* r_p_center, __global const float4* r_n_center,
                     __global const float4* r_p_quad, __global const float4* r_n_quad,
                     __global const float4* r_sample, __global const float4* r_frames,
                     __global const float4* r_lanes, __global const half* r_buffers, __global const uchar* r_n_prev,
                     int width, int height, int i_t, float depth_tol, int has_buffer,
                     __global float4* rw_b_tilde, __global float4* rw_f_tilde,
                     __global uchar* rw_fail, __global float4* rw_aux,
                     __global char4* rw_residual_ring, int ring_slot,
                     __global const float* r_shininess, __global float4* rw_b_tilde2,
                     __global const float4* r_sample_static,  // RELIGHT only (NATIVE: the sample's static layer)
                     __global const int* r_material, __global const float* r_params,  // MT_USER_LIGHTING only
                     __global const int* r_owner,  // SILHOUETTES, EDGE_BITS only
                     __global const float4* r_p_sample, __global uchar* rw_edges) {  // EDGE_BITS only
    int xb = get_global_id(0) * LANES, y = get_global_id(1);
    if (xb >= width) return;
    int nvalid = fm_imin(LANES, width - xb);
    int npx = width * height;
    __global const float4* fr_now = r_frames;
    __global const float4* fr_prev = r_frames + FRAME_STRIDE;
    const float phx = phi_x(i_t), phy = phi_y(i_t);  // phi_i

    // The pixels' surfaces and objects.
    Surfaces sf;
    FL sx, sy, sz, sw, nx, ny, nz, dw;
#ifndef DERIVED
    FL qx, qy, qz, qw, qdw;
#endif
    {  // the pixels' records (common/records.cl; lanes past the row repeat its last pixel)
        int p0 = y * width + xb;
        records_to_lanes(r_p_center + p0, nvalid, &sx.v, &sy.v, &sz.v, &sw.v);
        records_to_lanes(r_n_center + p0, nvalid, &nx.v, &ny.v, &nz.v, &dw.v);
#ifndef DERIVED
        floatL unused;
        records_to_lanes(r_p_quad + p0, nvalid, &qx.v, &qy.v, &qz.v, &qw.v);
        records_to_lanes(r_n_quad + p0, nvalid, &unused, &unused, &unused, &qdw.v);
#endif
    }
    sf.p.x = sx.v; sf.p.y = sy.v; sf.p.z = sz.v;
    sf.n.x = nx.v; sf.n.y = ny.v; sf.n.z = nz.v;
    sf.depth = dw.v;
    intL o = convert_intL(sw.v);
    int o0 = (int)sw.s[0];
    intL same = o == o0;
    const uint valid = (1u << nvalid) - 1u;
    int c_on = (int)(mask_bitsL(o >= 0) & valid);  // lanes that see a surface at x_c, and at x_q
#ifdef DERIVED
    int q_on = c_on;
#else
    sf.q.x = qx.v; sf.q.y = qy.v; sf.q.z = qz.v;
    sf.q_depth = qdw.v;
    intL oq = convert_intL(qw.v);
    same &= oq == o0;
    int q_on = (int)(mask_bitsL(oq >= 0) & valid);
    sf.obj_q.v = oq < 0 ? (intL)(0) : oq;
#endif
    sf.obj.v = o < 0 ? (intL)(0) : o;
    int uniform = o0 >= 0 && mask_bitsL(same) == LANES_ALL;  // one object under every lane (the common case)

#if defined(SILHOUETTES) || defined(EDGE_BITS)
    uint right, down;  // EDGE_BITS: the edge history's objects (pass "resolve"), below
    const uint sil = neighbour_bits(r_p_center, r_owner, xb, y, width, height, &right, &down);
#if defined(EDGE_BITS) && !defined(DERIVED)
    neighbour_bits(r_p_sample, r_owner, xb, y, width, height, &right, &down);  // (points = cast: the samples')
#endif
#endif
#ifdef SILHOUETTES
    const int c_on3 = c_on & (int)~sil;  // step 3's lanes
#else
    const int c_on3 = c_on;
#endif

    Setup st;
    if (uniform)
        pixel_setup(&st, &sf, 1, fr_now, fr_prev, r_lanes, r_n_prev, width, height, xb, y, phx, phy,
                    r_shininess, r_material, r_params, r_sample_static);
    else if (c_on | q_on)  // object edges
        pixel_setup(&st, &sf, 0, fr_now, fr_prev, r_lanes, r_n_prev, width, height, xb, y, phx, phy,
                    r_shininess, r_material, r_params, r_sample_static);
    else  // background only: nothing to reproject (step 2 and 3 skip these lanes)
        st.vx = st.vy = st.n_prev = st.dq = (floatL)(0.0f);
#ifdef RELIGHT
    const LightCtx* step3 = &st.light;  // step 3 lights each buffer's static layer at frame t
#else
    const LightCtx* step3 = 0;
#endif

    floatL f_acc[4], b_acc[4 * NPLANES];  // rgb, w of the LANES pixels (RELIGHT: b~'s second plane in 4..7)
#pragma unroll
    for (int c = 0; c < 4; ++c) f_acc[c] = (floatL)(0.0f);
#pragma unroll
    for (int c = 0; c < 4 * NPLANES; ++c) b_acc[c] = (floatL)(0.0f);
    // Steps 2 and 3 per buffer k (§5.1): f~(x_c) with radius 2 r_k (eq. 20's sums; RELIGHT: the static
    // layer lit at frame t) and b~(x_q) with radius r_k (eq. 16-19); a buffer that fails x_c's frustum
    // or depth test (or a silhouette's, SILHOUETTES) is one of §5.3's adaptive samples.
    // Not unrolled (unroll 1): the four bodies unrolled keep every buffer's values live at once, and
    // the spills made the pass 25 % slower on PoCL (AVX2).
    uint ok_k[K];
#pragma unroll 1
    for (int k = 0; k < K; ++k) {
        ok_k[k] = 0;
        if (!(has_buffer & (1 << k)) || !(c_on | q_on)) continue;
        floatL R = st.r[k];
        SideTexels side;  // step 3's texels of buffer k, for step 2 (pans)
        side.on = 0;
        ok_k[k] = reconstructL(k, st.pc[k].x, st.pc[k].y, st.pc[k].z, 2.0f * R, 0.0f, c_on3,
                               r_lanes, width, height, r_buffers, npx, depth_tol, f_acc, step3, &side, 0);
        reconstructL(k, st.pq[k].x, st.pq[k].y, st.pq[k].z, R, TENT_SNAP, q_on,
                     r_lanes, width, height, r_buffers, npx, depth_tol, b_acc, 0, 0, &side);
    }
    // Per pixel: b~ = sum w b / sum w (eq. 18), the failure mask, what "update" needs, e_0 (eq. 23).
    uint any_ok = ok_k[0] | ok_k[1] | ok_k[2] | ok_k[3];
    intL hit = bits_maskL((uint)c_on), hit_q = bits_maskL((uint)q_on);
    floatL bw = b_acc[3];
    intL has_b = bw > 0.0f;
    FL bt[4 * NPLANES], aux[4];
#pragma unroll
    for (int c = 0; c < 4 * NPLANES; ++c) bt[c].v = c == 3 ? bw : (has_b ? b_acc[c] / bw : (floatL)(0.0f));
    aux[0].v = hit ? st.vx : (floatL)(0.0f);
    aux[1].v = hit ? st.vy : (floatL)(0.0f);
    aux[2].v = bits_maskL((uint)c_on & any_ok) ? st.n_prev : (floatL)(0.0f);  // 0: no buffer reprojects
    aux[3].v = hit_q ? st.dq : (floatL)(0.0f);
    const int p0 = y * width + xb;
    {
        lanes_to_records(rw_b_tilde + p0, nvalid, bt[0].v, bt[1].v, bt[2].v, bt[3].v);
#if NPLANES == 2
        lanes_to_records(rw_b_tilde2 + p0, nvalid, bt[4].v, bt[5].v, bt[6].v, bt[7].v);
#endif
        lanes_to_records(rw_f_tilde + p0, nvalid, f_acc[0], f_acc[1], f_acc[2], f_acc[3]);
        lanes_to_records(rw_aux + p0, nvalid, aux[0].v, aux[1].v, aux[2].v, aux[3].v);
    }
    // The failure mask (bit k: buffer k failed x_c), the edge bits and e_0 = s_t - b~ (eq. 23) in lanes.
    intL ok_bits = (bits_maskL(ok_k[0]) ? (intL)(1) : (intL)(0)) | (bits_maskL(ok_k[1]) ? (intL)(2) : (intL)(0)) |
                   (bits_maskL(ok_k[2]) ? (intL)(4) : (intL)(0)) | (bits_maskL(ok_k[3]) ? (intL)(8) : (intL)(0));
    IL fail;
    fail.v = hit ? ~ok_bits & 0xF : (intL)(0);
#ifdef EDGE_BITS
    IL edges;
    edges.v = (fail.v != 0 ? (intL)(1) : (intL)(0)) | (bits_maskL(right) ? (intL)(2) : (intL)(0)) |
              (bits_maskL(down) ? (intL)(4) : (intL)(0));
#endif
#ifdef DYNAMIC
    floatL s_r, s_g, s_b, s_w;
    records_to_lanes(r_sample + p0, nvalid, &s_r, &s_g, &s_b, &s_w);
    floatL e = has_b ? ((s_r - bt[0].v) + (s_g - bt[1].v) + (s_b - bt[2].v)) / 3.0f : (floatL)(0.0f);
    // e·127 to 8 bits, saturated, rounded to nearest even (convert_char_sat_rte): |v| <= 128, so adding
    // and taking away 1.5·2^23 rounds it to an integer exactly.
    floatL v = clampL(e * 127.0f, -128.0f, 127.0f);
    IL ev;
    ev.v = convert_intL((v + 0x1.8p23f) - 0x1.8p23f);
#endif
#ifdef DYNAMIC
#ifndef __ENDIAN_LITTLE__
#error "gather.cl: the residual ring's slot is replaced in a uint per pixel, component c in byte c (little-endian devices)"
#endif
    // Each pixel's char4 ring as a uint (component c in byte c): slot ring_slot replaced in lanes.
    __global uint* ring = (__global uint*)rw_residual_ring + p0;
    UL rings;
#pragma unroll
    for (int j = 0; j < LANES; ++j) rings.s[j] = ring[j < nvalid ? j : nvalid - 1];
    const uint shift = 8u * (uint)ring_slot;
    rings.v = (rings.v & ~(0xFFu << shift)) | ((as_uintL(ev.v) & 0xFFu) << shift);
#endif
#pragma unroll
    for (int j = 0; j < LANES; ++j) {
        if (j >= nvalid) continue;
        int p = p0 + j;
        rw_fail[p] = (uchar)fail.s[j];
#ifdef EDGE_BITS
        rw_edges[p] = (uchar)edges.s[j];
#endif
#ifdef DYNAMIC
        ring[j] = rings.s[j];
#endif
    }
}
