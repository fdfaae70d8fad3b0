// Pass "rays": camera rays through Gaussian-jittered subpixel positions, the jitter drawn here
// (SPEC §6.4 step 1, §5.3's adaptive samples). Reference: tests/reference/rays.py.
//
// reads  r_frame  (frame record of frame t: FR_CAM rows, FR_INTR, FR_EYE; see common/frame.cl)
//        r_items  (int per ray: pixel·4 + k; read only in list mode, quad < 0)
// writes rw_rays  (float, 6 per ray: origin = eye, direction R^T [(x-cx)/fx, (y-cy)/fy, 1],
//                  unnormalized so that Open3D's t_hit is the view depth, as Renderer.rays)
//
// Ray j goes through x = pixel center + φ_k + g. Frame mode (quad = k >= 0): ray j is pixel j;
// list mode: ray j is pixel p = r_items[j] / 4 with k = r_items[j] % 4. g = σ·Box–Muller(u1, u2),
// u1 and u2 the top 24 bits of words 2(p mod 2) and 2(p mod 2) + 1 of Philox4x32-10(counter =
// (⌊p/2⌋·4 + k, t, 0, 0), key): a counter-based draw, so g depends on (seed, stream, t, p, k)
// only, never on draw order.
//
// LANES rays per work-item (common/lanes.cl). Why on the device: NumPy's Philox standard_normal
// took 7.8 ms per 512×384 frame on the host and the float32 ray build another 1.5 ms; this pass
// does both in about 1.1 ms at LANES = 8 (PoCL does not vectorize a one-ray work-item that calls
// log/sincos; ln and sincos are inline polynomials here, which took the pass from 1.5 ms). LANES = 1
// and 8 give the same bits (tests/test_rays.py).

#include "common/frame.cl"
#include "common/lanes.cl"
#include "common/records.cl"  // float8u: element-aligned vectors for a whole run's stores

#define PHILOX_M0 0xD2511F53u
#define PHILOX_M1 0xCD9E8D57u
#define PHILOX_W0 0x9E3779B9u
#define PHILOX_W1 0xBB67AE85u

// {{{ Philox4x32-10 (Salmon et al. 2011) on uint##N counters (N empty: one counter)

// One round: two 32×32→64 products, the halves swapped and xored. The products as ulong lanes
// (one vpmuludq each): mul_hi(uint8) made the pass 1.3× slower on PoCL.
#define PHILOX4X32_10(N, c0, c1, c2, c3, key0, key1)                                                    \
    do {                                                                                               \
        uint k0_ = (key0), k1_ = (key1);                                                               \
        for (int r_ = 0; r_ < 10; ++r_) {                                                              \
            ulong##N p0_ = convert_ulong##N(c0) * (ulong)PHILOX_M0;                                    \
            ulong##N p1_ = convert_ulong##N(c2) * (ulong)PHILOX_M1;                                    \
            uint##N hi0_ = convert_uint##N(p0_ >> 32), lo0_ = convert_uint##N(p0_);                    \
            uint##N hi1_ = convert_uint##N(p1_ >> 32), lo1_ = convert_uint##N(p1_);                    \
            c0 = hi1_ ^ c1 ^ (uint##N)k0_;                                                             \
            c1 = lo1_;                                                                                 \
            c2 = hi0_ ^ c3 ^ (uint##N)k1_;                                                             \
            c3 = lo0_;                                                                                 \
            k0_ += PHILOX_W0;                                                                          \
            k1_ += PHILOX_W1;                                                                          \
        }                                                                                              \
    } while (0)

#if LANES == 8
#define PHILOX_L(c0, c1, c2, c3, key0, key1) PHILOX4X32_10(8, c0, c1, c2, c3, key0, key1)
#else
#define PHILOX_L(c0, c1, c2, c3, key0, key1) PHILOX4X32_10(, c0, c1, c2, c3, key0, key1)
#endif

// }}}

// {{{ the recipe

// The Philox words (u1, u2) of ray (pixel pix, quadrant k): words 2(p mod 2), 2(p mod 2) + 1 of
// the counter (⌊p/2⌋·4 + k, t, 0, 0).
inline void jitter_words(intL pix, intL k, uint t, uint key0, uint key1, uintL* w_u1, uintL* w_u2) {
    uintL c0 = as_uintL((pix >> 1) * 4 + k), c1 = (uintL)t, c2 = (uintL)0u, c3 = (uintL)0u;
    PHILOX_L(c0, c1, c2, c3, key0, key1);
    intL odd = (pix & 1) != 0;
    *w_u1 = odd ? c2 : c0;
    *w_u2 = odd ? c3 : c1;
}

#if LANES == 8
// Frame mode at 8 lanes: pixels j0..j0+7 (j0 even) are 4 pairs, one Philox call per pair (its
// words 0, 1 for the even pixel, 2, 3 for the odd one): the same words as jitter_words.
inline void jitter_words_pairs(int j0, int quad, uint t, uint key0, uint key1, uint8* w_u1, uint8* w_u2) {
    uint4 c0 = convert_uint4(((j0 >> 1) + (int4)(0, 1, 2, 3)) * 4 + quad), c1 = (uint4)t;
    uint4 c2 = (uint4)0u, c3 = (uint4)0u;
    PHILOX4X32_10(4, c0, c1, c2, c3, key0, key1);
    *w_u1 = (uint8)(c0.s0, c2.s0, c0.s1, c2.s1, c0.s2, c2.s2, c0.s3, c2.s3);
    *w_u2 = (uint8)(c1.s0, c3.s0, c1.s1, c3.s1, c1.s2, c3.s2, c1.s3, c3.s3);
}
#endif

// {{{ Box–Muller's ln and sincos, inline (the built-ins are library calls on PoCL: 40 % of the pass)

// ln u for u in (0, 1]: u = m 2^e with m in [1/√2, √2), ln m = 2 atanh(t), t = (m − 1)/(m + 1),
// |t| <= 0.172, as the odd series to t^9 (truncation below 3e-9 relative: u near 1 keeps its
// relative precision, where r = sqrt(−2 ln u) is small). noise.cl's nz_log2 is the same series in
// log2 units; not shared, since noise.cl is the ground truth's include (a change there rebuilds it).
inline floatL ln_unit(floatL u) {
    uintL b = as_uintL(u);
    intL e = as_intL(b >> 23) - 127;
    floatL m = as_floatL((b & 0x007fffffu) | 0x3f800000u);  // [1, 2)
    intL big = m > 1.41421356f;
    m = big ? m * 0.5f : m;
    e = big ? e + 1 : e;
    floatL t = (m - 1.0f) / (m + 1.0f), t2 = t * t;
    floatL s = t * (2.0f + t2 * (0.66666667f + t2 * (0.4f + t2 * (0.28571429f + t2 * 0.22222222f))));
    return convert_floatL(e) * 0.69314718f + s;
}

// (sin θ, cos θ) of θ = 2π w / 2^24 for the 24-bit integer w: the quadrant q = round(4 w / 2^24)
// split off exactly in integers, a = θ − q π/2 in [−π/4, π/4] by one product, Taylor to a^9 and
// a^10 (error below 2e-9 and 3e-8), then rotated by q.
inline floatL sincos_turn24(uintL w, floatL* c) {
    intL q = as_intL((w + (1u << 21)) >> 22);
    floatL a = convert_floatL(as_intL(w) - (q << 22)) * (6.2831853071795865f / 16777216.0f);
    floatL a2 = a * a;
    floatL sa = a * (1.0f + a2 * (-1.6666667e-1f + a2 * (8.3333333e-3f + a2 * (-1.9841270e-4f + a2 * 2.7557319e-6f))));
    floatL ca = 1.0f + a2 * (-0.5f + a2 * (4.1666667e-2f + a2 * (-1.3888889e-3f + a2 * (2.4801587e-5f
              + a2 * -2.7557319e-7f))));
    intL odd = (q & 1) != 0, neg_s = (q & 2) != 0, neg_c = ((q + 1) & 2) != 0;
    floatL s = odd ? ca : sa, co = odd ? sa : ca;
    *c = neg_c ? -co : co;
    return neg_s ? -s : s;
}

// }}}

// Step 1 (§6.4): the sample position x = x_c + φ_k + g, x_c the pixel center, g = σ·(r cos θ,
// r sin θ), r = sqrt(−2 ln u1), θ = 2π u2 (Box–Muller), u1 in (0, 1] so ln u1 is finite.
inline void sample_position(intL pix, intL k, uintL w_u1, uintL w_u2, float sigma, int width,
                            floatL* x, floatL* y) {
    const float inv24 = 1.0f / 16777216.0f;
    floatL u1 = convert_floatL(w_u1 >> 8) * inv24 + inv24;  // (0, 1]
    floatL radius = sigma * sqrt(-2.0f * ln_unit(u1));
    floatL c;
    floatL s = sincos_turn24(w_u2 >> 8, &c);  // θ = 2π u2, u2 = (w_u2 >> 8) / 2^24 in [0, 1)
    floatL phx = PHI_X(k), phy = PHI_Y(k);
    // py = pix / width without a vector integer division (8 scalar divisions on a CPU): a float
    // quotient corrected by one step either way, exact for pix < 2^24.
    intL py = convert_intL(convert_floatL(pix) * (1.0f / (float)width));
    py = py * width > pix ? py - 1 : py;
    py = (py + 1) * width <= pix ? py + 1 : py;
    intL px = pix - py * width;
    *x = convert_floatL(px) + 0.5f + phx + radius * c;
    *y = convert_floatL(py) + 0.5f + phy + radius * s;
}

// }}}

__kernel void rays(__global const float4* r_frame, __global const int* r_items, int quad, int width, uint key0,
                   uint key1, uint t, float sigma, __global float* rw_rays, int n) {
    int j0 = get_global_id(0) * LANES;
    if (j0 >= n) return;  // launches are padded to a fixed local size (see gpu/context.py run_1d)
    intL pix, k;
    uintL w_u1, w_u2;  // the Philox words of u1 and u2
    if (quad >= 0) {  // frame mode: lanes past n are computed and not stored
        pix = j0 + LANE_IOTA;
        k = (intL)(quad);
#if LANES == 8
        jitter_words_pairs(j0, quad, t, key0, key1, &w_u1, &w_u2);
#else
        jitter_words(pix, k, t, key0, key1, &w_u1, &w_u2);
#endif
    } else {
        int it[LANES];
        for (int l = 0; l < LANES; ++l) it[l] = r_items[j0 + l < n ? j0 + l : n - 1];
        intL item = vloadL(0, it);
        pix = item >> 2;
        k = item & 3;
        jitter_words(pix, k, t, key0, key1, &w_u1, &w_u2);
    }
    floatL x, y;
    sample_position(pix, k, w_u1, w_u2, sigma, width, &x, &y);

    // The ray: origin eye, direction R^T K^-1 [x, y, 1] (unnormalized: t_hit is the view depth).
    float4 intr = r_frame[FR_INTR];
    floatL a = (x - intr.z) / intr.x, b = (y - intr.w) / intr.y;
    float3 r0 = r_frame[FR_CAM + 0].xyz, r1 = r_frame[FR_CAM + 1].xyz, r2 = r_frame[FR_CAM + 2].xyz;
    floatL ddx = a * r0.x + b * r1.x + r2.x, ddy = a * r0.y + b * r1.y + r2.y, ddz = a * r0.z + b * r1.z + r2.z;
    float3 eye = r_frame[FR_EYE].xyz;
#if LANES == 8 && defined(__clang__)
    if (j0 + LANES <= n) {  // a whole run: the 8 rays' 48 floats as six vector stores
        __global float8u* o = (__global float8u*)(rw_rays + 6 * (size_t)j0);
        float8 e = (float8)(eye.x, eye.y, eye.z, 0.0f, 0.0f, 0.0f, 0.0f, 0.0f);
        float16 xy = __builtin_shufflevector(ddx, ddy, 0, 8, 1, 9, 2, 10, 3, 11, 4, 12, 5, 13, 6, 14, 7, 15);
        float8 z = ddz;
        o[0] = (float8)(e.s0, e.s1, e.s2, xy.s0, xy.s1, z.s0, e.s0, e.s1);
        o[1] = (float8)(e.s2, xy.s2, xy.s3, z.s1, e.s0, e.s1, e.s2, xy.s4);
        o[2] = (float8)(xy.s5, z.s2, e.s0, e.s1, e.s2, xy.s6, xy.s7, z.s3);
        o[3] = (float8)(e.s0, e.s1, e.s2, xy.s8, xy.s9, z.s4, e.s0, e.s1);
        o[4] = (float8)(e.s2, xy.sa, xy.sb, z.s5, e.s0, e.s1, e.s2, xy.sc);
        o[5] = (float8)(xy.sd, z.s6, e.s0, e.s1, e.s2, xy.se, xy.sf, z.s7);
        return;
    }
#endif
    float dx[LANES], dy[LANES], dz[LANES];
    vstoreL(ddx, 0, dx);
    vstoreL(ddy, 0, dy);
    vstoreL(ddz, 0, dz);
    for (int l = 0; l < LANES && j0 + l < n; ++l) {
        __global float* o = rw_rays + 6 * (size_t)(j0 + l);
        o[0] = eye.x;
        o[1] = eye.y;
        o[2] = eye.z;
        o[3] = dx[l];
        o[4] = dy[l];
        o[5] = dz[l];
    }
}
