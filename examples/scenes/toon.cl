// toon.cl -- a user shader with its own dynamic layer: a two-colour checker (the static layer)
// lit by banded ("toon") diffuse with a hard highlight (user_lighting) instead of the shared
// Blinn-Phong. Parameters, in this order (prm[i], or PRM_<name>):
// @param scale   4.0   [0.1, 100]   checks per object unit
// @param bands   3.0   [1, 8]       diffuse levels
// @param ks      0.5   [0, 1]       highlight weight
// @param edge    0.985 [0, 1]       n.h above which the highlight is on
// @shininess 32

// 1 on the light checks, 0 on the dark ones. (A helper of this file's own: another user file of
// the scene may define one of the same name.)
float checker(float3 p, float s)
{
    float c = nz_floor(p.x * s) + nz_floor(p.y * s) + nz_floor(p.z * s);
    return c - 2.0f * nz_floor(c * 0.5f);
}

void user_material(float3 p, float3 n, __global const float* prm, Material* m)
{
    float c = checker(p, PRM_scale);
    m->albedo = (float3)(0.9f, 0.45f, 0.1f) + c * ((float3)(0.95f, 0.9f, 0.8f) - (float3)(0.9f, 0.45f, 0.1f));
    m->normal = n;
    m->ks = PRM_ks;
}

// The dynamic layer: called wherever this object's samples are lit (every method, the ground
// truth, amortized's relit buffers), with the static layer m at the point, the unit world normal
// on the camera's side, the world point, the eye, the light, its colour and the ambient weight.
float3 user_lighting(Material m, float3 n_world, float3 pos_world, float3 eye_world,
                     float3 light_pos_world, float3 light_color, float ambient,
                     __global const float* prm)
{
    float3 l = light_pos_world - pos_world, v = eye_world - pos_world;
    l = l * nz_rsqrt(l.x * l.x + l.y * l.y + l.z * l.z);
    v = v * nz_rsqrt(v.x * v.x + v.y * v.y + v.z * v.z);
    float3 h = l + v;
    h = h * nz_rsqrt(h.x * h.x + h.y * h.y + h.z * h.z);
    float ndl = n_world.x * l.x + n_world.y * l.y + n_world.z * l.z;
    float ndh = n_world.x * h.x + n_world.y * h.y + n_world.z * h.z;
    float d = nz_floor(nz_max(ndl, 0.0f) * PRM_bands + 0.5f) / PRM_bands;  // banded diffuse
    float s = (ndl > 0.0f && ndh > PRM_edge) ? m.ks : 0.0f;                // hard highlight
    return (float3)(nz_clamp01(m.albedo.x * ambient + light_color.x * (m.albedo.x * d + s)),
                    nz_clamp01(m.albedo.y * ambient + light_color.y * (m.albedo.y * d + s)),
                    nz_clamp01(m.albedo.z * ambient + light_color.z * (m.albedo.z * d + s)));
}
