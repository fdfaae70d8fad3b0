// Pass "residual": the residual estimate eps^_t (§6.1, eq. 24, 25), only for scenes whose shading
// changes over time. Two kernels:
//
// residual_min  reads  r_residual_ring  char4  e_0..e_3 of the last K frames (signed 8-bit, scale
//                                              1/127, eq. 23)
//               writes rw_e_min         char   e_j with j = argmin_k |e_k|, the first on ties (eq. 24)
//               over n pixels (work-items past n return)
// residual      reads  r_e_min
//               writes rw_eps_hat       float  (B_3 * e_min)[p]: the mean over the 7×7 window
//                                              clamped at the edges (eq. 25)
//               over width × height (work-items outside return)
//
// The box sums the 8-bit values as integers, exactly, and divides once: eps^ is the exact window
// mean rounded once to float. Why two kernels and integers: the one-kernel form (e_min of all 49
// taps with fabs, a float sum) took 22 ms at 256×192 on PoCL, more than the frame's shading
// (fabs is a library call there, common/fastmath.cl).

__kernel void residual_min(__global const char4* r_residual_ring, __global char* rw_e_min, int n) {
    int p = get_global_id(0);
    if (p >= n) return;  // launches are padded to a fixed local size (see gpu/context.py run_1d)
    char4 e = r_residual_ring[p];
    int m = e.x, am = m < 0 ? -m : m;
    int b = e.y, ab = b < 0 ? -b : b;
    if (ab < am) { m = b; am = ab; }
    int c = e.z, ac = c < 0 ? -c : c;
    if (ac < am) { m = c; am = ac; }
    int d = e.w, ad = d < 0 ? -d : d;
    if (ad < am) m = d;
    rw_e_min[p] = (char)m;
}

__kernel void residual(__global const char* r_e_min, int width, int height, __global float* rw_eps_hat) {
    int x = get_global_id(0), y = get_global_id(1);
    if (x >= width || y >= height) return;
    int x0 = x - 3 < 0 ? 0 : x - 3, x1 = x + 3 >= width ? width - 1 : x + 3;
    int y0 = y - 3 < 0 ? 0 : y - 3, y1 = y + 3 >= height ? height - 1 : y + 3;
    int sum = 0;
    for (int yy = y0; yy <= y1; ++yy) {
        __global const char* row = r_e_min + yy * width;
        for (int xx = x0; xx <= x1; ++xx) sum += row[xx];
    }
    int n = (x1 - x0 + 1) * (y1 - y0 + 1);
    rw_eps_hat[y * width + x] = (float)sum / (127.0f * (float)n);  // eq. 25
}
