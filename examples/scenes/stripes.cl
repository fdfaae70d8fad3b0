// stripes.cl -- a user shader: painted stripes with raised, bumped bands, on the plane z = 0.
//
// The static layer only (albedo, bumped normal, specular weight); the shared Blinn-Phong
// lighting is the dynamic layer. Parameters, in this order (prm[i], or PRM_<name>):
// @param scale   8.0   [0.1, 100]   stripes per object unit (along x)
// @param width   0.5   [0.05, 0.95] the painted share of each period
// @param tilt    0.3   [-4, 4]      stripes lean by this much y per x
// @param bump    1.0   [0, 4]       bump strength (0: flat)
// @param grain   0.5   [0, 1]       noise in the paint (shaders/noise.cl nz_fbm)
// @param ks      0.4   [0, 1]       specular weight on the paint
// @shininess 40

// The height of the stripes' profile at phase u (in periods): a smooth plateau on the paint.
float stripes_height(float u, float width)
{
    float f = nz_frac(u);
    float d = nz_min(f, width - f);  // > 0 inside the painted band
    return nz_smoothstep(0.0f, 0.08f, d);
}

void user_material(float3 p, float3 n, __global const float* prm, Material* m)
{
    float scale = PRM_scale, width = PRM_width, tilt = PRM_tilt;
    float u = (p.x + tilt * p.y) * scale;
    float paint = stripes_height(u, width);
    float noise = PRM_grain * nz_fbm(p.x * 24.0f, p.y * 24.0f, p.z * 24.0f, 3, 7u);

    // Bump: a forward difference of the height along u, turned into a tilt of the normal.
    const float eps = 1.0f / 256.0f;
    float h0 = 0.04f * paint + 0.01f * noise;
    float hx = 0.04f * stripes_height(u + eps * scale, width) + 0.01f * noise;
    float gx = (hx - h0) / eps * PRM_bump;
    float3 b = (float3)(n.x - gx, n.y - tilt * gx, n.z);
    float r = nz_rsqrt(b.x * b.x + b.y * b.y + b.z * b.z);

    float3 base = (float3)(0.85f, 0.82f, 0.74f);  // primer
    float3 col = (float3)(0.10f, 0.32f, 0.70f);   // paint
    float k = 0.9f + 0.2f * noise;
    m->albedo = nz_clamp01(k) * (base + (col - base) * paint);
    m->normal = b * r;
    m->ks = PRM_ks * (0.2f + 0.8f * paint);
}
