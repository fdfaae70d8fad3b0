// Pass "residual": the residual estimate eps^_t (§6.1, eq. 24, 25), only for scenes whose shading
// changes over time.
//
// reads  r_residual_ring  char4  e_0..e_3 of the last K frames (signed 8-bit, scale 1/127, eq. 23)
// writes rw_eps_hat       float  (B_3 * e_min)[p]: box filter of radius 3 (7×7, clamped at the
//                                edges) of the smallest-magnitude difference per pixel (eq. 24)

inline float e_min(char4 e) {
    // eq. 24: e_j with j = argmin_k |e_k|
    float a = (float)e.x, b = (float)e.y, c = (float)e.z, d = (float)e.w;
    float m = a;
    if (fabs(b) < fabs(m)) m = b;
    if (fabs(c) < fabs(m)) m = c;
    if (fabs(d) < fabs(m)) m = d;
    return m / 127.0f;
}

__kernel void residual(__global const char4* r_residual_ring, int width, int height,
                       __global float* rw_eps_hat) {
    int x = get_global_id(0), y = get_global_id(1);
    float sum = 0.0f;
    int n = 0;
    for (int dy = -3; dy <= 3; ++dy) {
        int yy = y + dy;
        if (yy < 0 || yy >= height) continue;
        for (int dx = -3; dx <= 3; ++dx) {
            int xx = x + dx;
            if (xx < 0 || xx >= width) continue;
            sum += e_min(r_residual_ring[yy * width + xx]);
            ++n;
        }
    }
    rw_eps_hat[y * width + x] = sum / (float)n;  // eq. 25
}
