// Pass "adaptive": the list of §5.3's adaptive samples, compacted from the failure mask of pass
// "gather" by a work-efficient parallel scan. Reference: tests/reference/amortized.py adaptive_list.
//
//   r_fail         uchar  bit k set: buffer k failed to reproject the pixel (n pixels)
//   rw_extra_base  int    first extra sample of the pixel, -1 if none
//   rw_items       int    pixel·4 + k of each extra sample: pixel order, then k ascending (the
//                         order "update" reads them; the same as the old one-row-per-item form)
//   rw_total       int    the number of extra samples (the one value the host reads: it sizes
//                         the ray cast)
//
// Work-item i of a work-group of ADAPTIVE_GROUP (a power of two) handles the ADAPTIVE_CHUNK
// (a multiple of 4) consecutive pixels from i·ADAPTIVE_CHUNK; both are -D defines from the device
// probe (gpu/context.py local_sizes: 64 × 64 on a CPU, 256 × 16 on a GPU). Reduce, then scan
// (Blelloch 1990, work-efficient: O(n) additions):
//   adaptive_reduce   each group's count of extra samples      -> rw_group_sum[g]
//   adaptive_scan     one group: exclusive sum over the groups -> rw_group_sum[g], rw_total
//   adaptive_compact  each group: exclusive sum over its work-items, then each work-item writes
//                     its pixels' bases and items from its offset
// No host read-back in between; the host reads rw_total only. The one-work-item-per-row form it
// replaces read the row counts back and sent their sums up every frame (the device idle meanwhile).

#if !defined(ADAPTIVE_GROUP) || !defined(ADAPTIVE_CHUNK)
#error "build with ADAPTIVE_GROUP and ADAPTIVE_CHUNK (GpuContext.scan_group, scan_chunk)"
#endif

// {{{ the recipe

// Extra samples of one pixel: the failed buffers among the K = 4 (§5.3).
inline int extra_samples(uint f) { return popcount(f & 0xFu); }

// Extra samples of work-item gid's chunk of pixels.
// A whole chunk is read as words, four pixels' masks in each (ADAPTIVE_CHUNK: a multiple of 4).
inline int chunk_count(__global const uchar* r_fail, int gid, int n) {
    int p0 = gid * ADAPTIVE_CHUNK, count = 0;
    if (p0 + ADAPTIVE_CHUNK <= n) {
        __global const uint* w = (__global const uint*)(r_fail + p0);
        for (int j = 0; j < ADAPTIVE_CHUNK / 4; ++j) count += popcount(w[j] & 0x0F0F0F0Fu);
    } else {
        for (int p = p0; p < n; ++p) count += extra_samples(r_fail[p]);
    }
    return count;
}

// Exclusive prefix sum of s[0..ADAPTIVE_GROUP) in place (up-sweep, then down-sweep); returns the
// total. Every work-item of the group calls it.
inline int scan_local(__local int* s) {
    int lid = get_local_id(0);
    for (int d = 1; d < ADAPTIVE_GROUP; d <<= 1) {  // up-sweep: partial sums at the tree's nodes
        barrier(CLK_LOCAL_MEM_FENCE);
        int i = (lid + 1) * 2 * d - 1;
        if (i < ADAPTIVE_GROUP) s[i] += s[i - d];
    }
    barrier(CLK_LOCAL_MEM_FENCE);
    int total = s[ADAPTIVE_GROUP - 1];
    barrier(CLK_LOCAL_MEM_FENCE);
    if (lid == 0) s[ADAPTIVE_GROUP - 1] = 0;
    for (int d = ADAPTIVE_GROUP >> 1; d >= 1; d >>= 1) {  // down-sweep: sums of what lies left
        barrier(CLK_LOCAL_MEM_FENCE);
        int i = (lid + 1) * 2 * d - 1;
        if (i < ADAPTIVE_GROUP) {
            int left = s[i - d];
            s[i - d] = s[i];
            s[i] += left;
        }
    }
    barrier(CLK_LOCAL_MEM_FENCE);
    return total;
}

// }}}

__kernel __attribute__((reqd_work_group_size(ADAPTIVE_GROUP, 1, 1)))
void adaptive_reduce(__global const uchar* r_fail, __global int* rw_group_sum, int n) {
    __local int s[ADAPTIVE_GROUP];
    int lid = get_local_id(0);
    s[lid] = chunk_count(r_fail, get_global_id(0), n);
    for (int d = ADAPTIVE_GROUP >> 1; d >= 1; d >>= 1) {
        barrier(CLK_LOCAL_MEM_FENCE);
        if (lid < d) s[lid] += s[lid + d];
    }
    if (lid == 0) rw_group_sum[get_group_id(0)] = s[0];
}

__kernel __attribute__((reqd_work_group_size(ADAPTIVE_GROUP, 1, 1)))
void adaptive_scan(__global int* rw_group_sum, __global int* rw_total, int n_groups) {
    __local int s[ADAPTIVE_GROUP];
    int lid = get_local_id(0), carry = 0;
    for (int g0 = 0; g0 < n_groups; g0 += ADAPTIVE_GROUP) {
        int g = g0 + lid;
        s[lid] = g < n_groups ? rw_group_sum[g] : 0;
        int total = scan_local(s);
        if (g < n_groups) rw_group_sum[g] = carry + s[lid];
        carry += total;
    }
    if (lid == 0) rw_total[0] = carry;
}

// Pixel p's base (-1 without a failure) and its items from *next on, k ascending.
inline void compact_pixel(__global const uchar* r_fail, __global int* rw_extra_base, __global int* rw_items, int p,
                          int* next) {
    uint f = r_fail[p];
    rw_extra_base[p] = f ? *next : -1;
    for (int k = 0; k < 4; ++k)
        if ((f >> k) & 1u) rw_items[(*next)++] = 4 * p + k;
}

__kernel __attribute__((reqd_work_group_size(ADAPTIVE_GROUP, 1, 1)))
void adaptive_compact(__global const uchar* r_fail, __global const int* r_group_base, __global int* rw_extra_base,
                      __global int* rw_items, int n) {
    __local int s[ADAPTIVE_GROUP];
    int lid = get_local_id(0), gid = get_global_id(0);
    s[lid] = chunk_count(r_fail, gid, n);
    scan_local(s);
    int next = r_group_base[get_group_id(0)] + s[lid];
    int p0 = gid * ADAPTIVE_CHUNK, p1 = min(p0 + ADAPTIVE_CHUNK, n);
    // A whole chunk by words of four pixels: a word with no failure (most) stores four -1 at once.
    if (p1 == p0 + ADAPTIVE_CHUNK) {
        __global const uint* w = (__global const uint*)(r_fail + p0);
        for (int j = 0; j < ADAPTIVE_CHUNK / 4; ++j) {
            if (w[j] == 0u) {
                ((__global int4*)(rw_extra_base + p0))[j] = (int4)(-1);
                continue;
            }
            for (int q = p0 + 4 * j; q < p0 + 4 * j + 4; ++q) compact_pixel(r_fail, rw_extra_base, rw_items, q, &next);
        }
        return;
    }
    for (int p = p0; p < p1; ++p) compact_pixel(r_fail, rw_extra_base, rw_items, p, &next);
}
