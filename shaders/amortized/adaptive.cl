// Pass "adaptive": the list of §5.3's adaptive samples, compacted from the failure mask of pass
// "gather". Reference: tests/reference/amortized.py adaptive_list.
//
// adaptive_count    reads  r_fail        uchar  bit k set: buffer k failed to reproject the pixel
//                   writes rw_row_count  int    extra samples of each row (popcount of its masks)
// adaptive_compact  reads  r_fail, r_row_base (int: first extra sample of each row, the host's
//                          exclusive sum of the row counts)
//                   writes rw_extra_base int    first extra sample of the pixel, -1 if none
//                          rw_items      int    pixel·4 + k of each extra sample: pixel order,
//                                               then k ascending (the order "update" reads them)
// One work-item per row (height, the last argument, as for every 1-D pass; gpu/context.py run_1d): a row's samples are contiguous, so only the
// height row counts go to the host, which needs the total to cast the rays. Listing them on the
// host took 1.6 ms per 512×384 frame with the device idle (reading the mask, flatnonzero, a
// 786 KB base array); these two kernels take about 0.2 ms.

#define POPCOUNT4(f) (((f) & 1u) + (((f) >> 1) & 1u) + (((f) >> 2) & 1u) + (((f) >> 3) & 1u))

__kernel void adaptive_count(__global const uchar* r_fail, int width, __global int* rw_row_count, int height) {
    int y = get_global_id(0);
    if (y >= height) return;
    __global const uchar* row = r_fail + (size_t)y * width;
    uint count = 0;
    for (int x = 0; x < width; ++x) count += POPCOUNT4((uint)row[x]);
    rw_row_count[y] = (int)count;
}

__kernel void adaptive_compact(__global const uchar* r_fail, __global const int* r_row_base, int width,
                               __global int* rw_extra_base, __global int* rw_items, int height) {
    int y = get_global_id(0);
    if (y >= height) return;
    int p0 = y * width;
    int next = r_row_base[y];
    for (int x = 0; x < width; ++x) {
        int p = p0 + x;
        uint f = r_fail[p];
        rw_extra_base[p] = f ? next : -1;
        for (int k = 0; k < 4; ++k)
            if ((f >> k) & 1u) rw_items[next++] = 4 * p + k;
    }
}
