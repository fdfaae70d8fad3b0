// Pass "accumulate": box-average S samples per pixel into a running sum (stratified n×n resolve,
// ground-truth batches).
//
// reads  r_samples (float4, S consecutive samples per pixel)
// rw     rw_sum (float4 per pixel; rgb summed, w unused), n pixels (work-items past n return)

__kernel void accumulate(__global const float4* r_samples, int samples_per_pixel, float weight,
                         __global float4* rw_sum, int n) {
    int p = get_global_id(0);
    if (p >= n) return;  // launches are padded to a fixed local size (see gpu/context.py run_1d)
    float3 acc = (float3)(0.0f);
    for (int j = 0; j < samples_per_pixel; ++j) acc += r_samples[p * samples_per_pixel + j].xyz;
    rw_sum[p] += (float4)(acc * weight, 0.0f);
}
