// materials.cl -- the procedural materials of the paper's scenes (§7) and their lighting.
//
// Each material is split as §1 and §6 of the paper require:
//   static layer   material_<name>(p, n, prm, &m): albedo, bumped normal, ks, shininess.
//                  A pure function of the object-space point p, the object-space unit
//                  geometric normal n and the object's 8 parameters prm[0..7]; it does not
//                  depend on time, light or view, so it can be amortized over frames.
//   dynamic layer  lighting(m, n_world, ...): ambient + Lambert + Blinn-Phong, which changes
//                  with the light and the eye.
//
//   void   material_brick          (float3 p, float3 n, __global const float* prm, Material* m);
//   void   material_marble_checker (float3 p, float3 n, __global const float* prm, Material* m);
//   void   material_wood           (float3 p, float3 n, __global const float* prm, Material* m);
//   void   material_voronoi        (float3 p, float3 n, __global const float* prm, Material* m);
//   void   material_static(int kind, float3 p, float3 n, __global const float* prm, Material* m);
//                                  (dispatch on MATERIAL_BRICK .. MATERIAL_VORONOI)
//   float3 lighting(Material m, float3 n_world, float3 pos_world, float3 eye_world,
//                   float3 light_pos_world, float3 light_color, float ambient);
//
// Patterned materials (brick, marble checker) lay their pattern in the object's plane z = 0:
// the pattern runs along p.x and p.y, and p.z only moves through the 3-D noise (depth), so a
// wall or floor of any orientation is an object-space z = 0 quad under its object transform.
// Wood and Voronoi are solid textures (any surface).
//
// Bump mapping: each material has a height field H(q) over feature space q = scale * p
// (so the bump strength does not depend on scale).  Its gradient is a forward difference with
// step MT_EPS along e_x, e_y, e_z, projected on the tangent plane:
//     n' = normalize(n - s (g - (g.n) n)),   g = (H(q + eps e_i) - H(q)) / eps
// which keeps n'.n > 0 (same hemisphere as n).  Cost: four height evaluations per sample.
//
// Reproducibility: no state, no doubles, no native_ functions in the static layer; float
// contraction is switched off here as in noise.cl, so tests/reference/materials.py (float32
// NumPy) reproduces the static layer bit for bit except where sqrt is involved (last-bit
// differences in wood's ring radius and the Voronoi distances).  lighting() uses pow().
//
// Parameter tables (prm[i], default, meaning).  Defaults are tuned for a wall of 8 x 6 object
// units seen at 512 x 384 (64 px per unit): bricks about 6 px long, well under the pattern's
// Nyquist rate, so point sampling aliases visibly.
//
// brick (MATERIAL_BRICK = 0): random-colour running-bond bricks, noisy mortar, pits, grime
//   0 scale      10     bricks per object unit along x (brick length 1/scale)
//   1 aspect     0.5    brick height / brick length (rows along y)
//   2 mortar     0.08   mortar joint width, in brick lengths (noise varies it by +-50 %)
//   3 pits       0.3    pit density in [0, 1] (0: none; 0.3: ~5 % of the surface; 1: ~50 %)
//   4 bump       1.0    bump strength s (0: flat)
//   5 seed       0      colour / noise seed (integer-valued)
//   6 variation  1.0    per-brick colour variation in [0, 1]
//   7 ks         0.25   specular weight on brick faces (mortar gets 0.3 ks); shininess 24
//
// marble_checker (MATERIAL_MARBLE_CHECKER = 1): checkerboard of white and dark-green marble
//   0 scale      1      tiles per object unit (x and y)
//   1 veins      2      vein frequency, veins per tile
//   2 turbulence 3      vein distortion by turbulence (0: straight bands)
//   3 bump       1.0    bump strength (grout grooves, gentle unevenness)
//   4 seed       0      seed (integer-valued)
//   5 grout      0.02   grout line width, in tiles
//   6 contrast   0.85   vein contrast in [0, 1]
//   7 ks         0.6    specular weight on tiles (grout gets 0.15 ks); shininess 80
//
// wood (MATERIAL_WOOD = 2): growth rings around an axis, noisy, with fine grain
//   0 scale      6      rings per object unit
//   1 distortion 0.5    ring distortion by noise, in ring spacings
//   2 grain      24     grain frequency, streaks per ring spacing across the axis
//   3 bump       1.0    bump strength (ring ridges and grain grooves)
//   4 seed       0      seed (integer-valued)
//   5 axis       1      ring axis: 0 = x, 1 = y, 2 = z (through the object origin)
//   6 grain_amt  0.4    grain contrast in [0, 1]
//   7 ks         0.3    specular weight; shininess 32
//
// voronoi (MATERIAL_VORONOI = 3): Worley cells over 3-D space; cells modulate colour and
//   height, grooves along cell edges, speckle, bump-mapped and specular
//   0 scale      6      cells per object unit
//   1 jitter     0.9    feature-point jitter in [0, 1] (0: regular grid of cubes)
//   2 groove     0.12   groove width (in F2 - F1, cell units)
//   3 bump       1.0    bump strength
//   4 seed       0      seed (integer-valued)
//   5 variation  1.0    per-cell colour variation in [0, 1]
//   6 roughness  0.5    fine bumpy roughness in [0, 1]
//   7 ks         0.5    specular weight on cells (grooves get 0.2 ks); shininess 48

#ifndef MATERIALS_CL
#define MATERIALS_CL

#include "noise.cl"

#pragma OPENCL FP_CONTRACT OFF

// {{{ material record and ids

typedef struct {
    float3 albedo;     // linear RGB in [0, 1]
    float3 normal;     // bumped normal, object space, unit
    float ks;          // specular weight
    float shininess;   // Blinn-Phong exponent
} Material;

#define MATERIAL_BRICK 0
#define MATERIAL_MARBLE_CHECKER 1
#define MATERIAL_WOOD 2
#define MATERIAL_VORONOI 3
#define MATERIAL_COUNT 4
#define MATERIAL_PARAMS 8

// Forward-difference step of the bump gradient, in feature units (a power of two).
#define MT_EPS (1.0f / 256.0f)
#define MT_INV_EPS 256.0f

// }}}

// {{{ helpers (explicit operation order, so NumPy can mirror them)

inline float mt_dot(float3 a, float3 b) { return a.x * b.x + a.y * b.y + a.z * b.z; }

inline float3 mt_normalize(float3 v) { return v * (1.0f / sqrt(mt_dot(v, v))); }

inline float mt_clamp01(float x) { return fmin(fmax(x, 0.0f), 1.0f); }

inline float mt_smoothstep(float e0, float e1, float x)
{
    float t = mt_clamp01((x - e0) / (e1 - e0));
    return t * t * (3.0f - 2.0f * t);
}

inline float3 mt_mix3(float3 a, float3 b, float t) { return a + (b - a) * t; }

inline uint mt_seed(__global const float* prm, int i) { return (uint)(int)prm[i]; }

// n' = normalize(n - s (g - (g.n) n)) with g the forward-difference gradient of H.
inline float3 mt_bump(float3 n, float h0, float hx, float hy, float hz, float s)
{
    float3 g = (float3)((hx - h0) * MT_INV_EPS, (hy - h0) * MT_INV_EPS, (hz - h0) * MT_INV_EPS);
    float gn = mt_dot(g, n);
    float3 t = g - n * gn;
    return mt_normalize(n - t * s);
}

// }}}

// {{{ brick

typedef struct { float e; float pit; float wn; float rough; float2 cell; } BrickFields;

// Height in brick lengths; fills the fields the albedo needs.
inline float brick_height(float3 q, float aspect, float inv_aspect, float mortar, float thr,
                          uint seed, BrickFields* f)
{
    float v = q.y * inv_aspect;
    float row = floor(v);
    float odd = row - 2.0f * floor(row * 0.5f);          // running bond: odd rows shifted
    float u = q.x + 0.5f * odd;
    float col = floor(u);
    float fu = u - col, fv = v - row;
    float du = fmin(fu, 1.0f - fu);
    float dv = fmin(fv, 1.0f - fv) * aspect;
    float d = fmin(du, dv);                                // distance to the joint centre line

    float wn = nz_value3(q * 4.0f, seed + 11u);            // mortar width and colour noise
    float w = 0.5f * mortar * (1.0f + 0.5f * wn);
    float e = mt_smoothstep(w, w + 0.04f, d);              // 0 in mortar, 1 on brick face

    float rough = nz_fbm3(q * 16.0f, 2, seed + 21u);       // fine surface grain
    float pn = NZ_GRAD_SCALE * nz_grad3(q * 10.0f, seed + 31u);
    float pit = mt_smoothstep(thr, thr + 0.12f, pn) * e;    // pits on brick faces only

    f->e = e; f->pit = pit; f->wn = wn; f->rough = rough; f->cell = (float2)(col, row);
    return 0.05f * e - 0.04f * pit + 0.006f * rough;
}

void material_brick(float3 p, float3 n, __global const float* prm, Material* m)
{
    float scale = prm[0], aspect = prm[1], mortar = prm[2], pits = prm[3];
    float bump = prm[4], variation = prm[6], ks = prm[7];
    uint seed = mt_seed(prm, 5);
    float inv_aspect = 1.0f / aspect;
    float thr = 0.7f - 0.8f * pits;
    float3 q = p * scale;

    BrickFields f, fd;
    float h0 = brick_height(q, aspect, inv_aspect, mortar, thr, seed, &f);
    float hx = brick_height(q + (float3)(MT_EPS, 0.0f, 0.0f), aspect, inv_aspect, mortar, thr, seed, &fd);
    float hy = brick_height(q + (float3)(0.0f, MT_EPS, 0.0f), aspect, inv_aspect, mortar, thr, seed, &fd);
    float hz = brick_height(q + (float3)(0.0f, 0.0f, MT_EPS), aspect, inv_aspect, mortar, thr, seed, &fd);

    // Per-brick random colour between dark red and orange, with brightness and burnt bricks.
    uint hb = nz_hash3((int3)((int)f.cell.x, (int)f.cell.y, 0), seed);
    float r1 = nz_u01(hb), r2 = nz_u01(nz_mix(hb ^ 0x5bd1e995u));
    float burnt = (hb & 15u) == 0u ? 0.55f : 1.0f;
    float t1 = 0.5f + variation * (r1 - 0.5f);
    float b1 = (0.8f + variation * (0.4f * r2 - 0.2f)) * burnt;
    float3 brick = mt_mix3((float3)(0.50f, 0.15f, 0.09f), (float3)(0.80f, 0.42f, 0.24f), t1) * b1;

    float grime = nz_fbm3(q * 6.0f, 3, seed + 41u);
    brick = brick * (0.85f + 0.5f * grime + 0.3f * f.rough);
    brick = brick * (1.0f - 0.7f * f.pit);

    float3 mortar_c = (float3)(0.62f, 0.60f, 0.56f) * (0.85f + 0.25f * f.wn + 0.2f * f.rough);
    float3 a = mt_mix3(mortar_c, brick, f.e);
    m->albedo = (float3)(mt_clamp01(a.x), mt_clamp01(a.y), mt_clamp01(a.z));
    m->normal = mt_bump(n, h0, hx, hy, hz, bump);
    m->ks = ks * (0.3f + 0.7f * f.e) * (1.0f - 0.8f * f.pit);
    m->shininess = 24.0f;
}

// }}}

// {{{ marble checker

typedef struct { float groove; float2 tile; } MarbleFields;

inline float marble_height(float3 q, float grout, uint seed, MarbleFields* f)
{
    float tx = floor(q.x), ty = floor(q.y);
    float fx = q.x - tx, fy = q.y - ty;
    float d = fmin(fmin(fx, 1.0f - fx), fmin(fy, 1.0f - fy));
    float gw = 0.5f * grout;
    float groove = mt_smoothstep(gw, gw + 0.01f, d);       // 0 in the grout line
    float uneven = nz_fbm3(q * 3.0f, 2, seed + 51u);
    f->groove = groove; f->tile = (float2)(tx, ty);
    return 0.01f * groove + 0.003f * uneven;
}

void material_marble_checker(float3 p, float3 n, __global const float* prm, Material* m)
{
    float scale = prm[0], veins = prm[1], turb_amt = prm[2], bump = prm[3];
    float grout = prm[5], contrast = prm[6], ks = prm[7];
    uint seed = mt_seed(prm, 4);
    float3 q = p * scale;

    MarbleFields f, fd;
    float h0 = marble_height(q, grout, seed, &f);
    float hx = marble_height(q + (float3)(MT_EPS, 0.0f, 0.0f), grout, seed, &fd);
    float hy = marble_height(q + (float3)(0.0f, MT_EPS, 0.0f), grout, seed, &fd);
    float hz = marble_height(q + (float3)(0.0f, 0.0f, MT_EPS), grout, seed, &fd);

    float s = f.tile.x + f.tile.y;
    float parity = s - 2.0f * floor(s * 0.5f);              // 0 or 1: checker
    uint ht = nz_hash3((int3)((int)f.tile.x, (int)f.tile.y, 0), seed);
    float phase0 = 8.0f * nz_u01(ht);                       // each tile cut from elsewhere

    float t = nz_turb3(q * 2.0f, 5, seed + 61u);
    float x = (q.x + 0.5f * q.y + q.z * 0.25f) * veins + turb_amt * t + phase0;
    float v1 = 1.0f - nz_wave(x);
    float v2 = v1 * v1;
    float vein = v2 * v2 * v2 * contrast;                   // thin veins near wave minima

    float3 base_a = (float3)(0.90f, 0.88f, 0.84f), vein_a = (float3)(0.38f, 0.38f, 0.44f);
    float3 base_b = (float3)(0.14f, 0.19f, 0.16f), vein_b = (float3)(0.70f, 0.74f, 0.68f);
    float3 base = mt_mix3(base_a, base_b, parity);
    float3 vc = mt_mix3(vein_a, vein_b, parity);
    float3 c = mt_mix3(base * (0.9f + 0.3f * t), vc, vein);
    float3 a = mt_mix3((float3)(0.30f, 0.30f, 0.29f), c, f.groove);
    m->albedo = (float3)(mt_clamp01(a.x), mt_clamp01(a.y), mt_clamp01(a.z));
    m->normal = mt_bump(n, h0, hx, hy, hz, bump);
    m->ks = ks * (0.15f + 0.85f * f.groove);
    m->shininess = 80.0f;
}

// }}}

// {{{ wood

typedef struct { float late; float grain; } WoodFields;

inline float wood_height(float3 q, int axis, float distortion, float grain_f, float grain_amt,
                         uint seed, WoodFields* f)
{
    float along = axis == 0 ? q.x : (axis == 1 ? q.y : q.z);
    float a = axis == 0 ? q.y : q.x;
    float b = axis == 2 ? q.y : q.z;
    float wob = nz_fbm3((float3)(a * 0.8f, b * 0.8f, along * 0.15f), 3, seed + 71u);
    float r = sqrt(a * a + b * b) + distortion * wob;
    float t = nz_frac(r);
    float late = mt_smoothstep(0.55f, 0.9f, t) - mt_smoothstep(0.95f, 1.0f, t);  // latewood band
    float gn = NZ_GRAD_SCALE
             * nz_grad3((float3)(a * grain_f, b * grain_f, along * (grain_f * 0.04f)), seed + 81u);
    float grain = gn * grain_amt;
    f->late = late; f->grain = grain;
    return 0.02f * late - 0.004f * grain;
}

void material_wood(float3 p, float3 n, __global const float* prm, Material* m)
{
    float scale = prm[0], distortion = prm[1], grain_f = prm[2], bump = prm[3];
    float grain_amt = prm[6], ks = prm[7];
    uint seed = mt_seed(prm, 4);
    int axis = clamp((int)prm[5], 0, 2);
    float3 q = p * scale;

    WoodFields f, fd;
    float h0 = wood_height(q, axis, distortion, grain_f, grain_amt, seed, &f);
    float hx = wood_height(q + (float3)(MT_EPS, 0.0f, 0.0f), axis, distortion, grain_f, grain_amt, seed, &fd);
    float hy = wood_height(q + (float3)(0.0f, MT_EPS, 0.0f), axis, distortion, grain_f, grain_amt, seed, &fd);
    float hz = wood_height(q + (float3)(0.0f, 0.0f, MT_EPS), axis, distortion, grain_f, grain_amt, seed, &fd);

    float3 light = (float3)(0.80f, 0.58f, 0.35f), dark = (float3)(0.40f, 0.22f, 0.10f);
    float3 c = mt_mix3(light, dark, 0.85f * f.late) * (1.0f - 0.5f * f.grain);
    m->albedo = (float3)(mt_clamp01(c.x), mt_clamp01(c.y), mt_clamp01(c.z));
    m->normal = mt_bump(n, h0, hx, hy, hz, bump);
    m->ks = ks * (1.0f - 0.5f * f.late);
    m->shininess = 32.0f;
}

// }}}

// {{{ voronoi

typedef struct { float groove; uint id; float rough; } VoronoiFields;

// Worley F1, F2 over the 27 cells around q; feature point of cell c at
// c + 0.5 + jitter (u - 0.5), u from 3 x 10 hash bits.  Branch-free updates.
inline float voronoi_height(float3 q, float jitter, float groove_w, float roughness, uint seed,
                            VoronoiFields* f)
{
    float3 fl = floor(q);
    int3 c = convert_int3(fl);
    float3 fr = q - fl;
    float f1 = 1e30f, f2 = 1e30f;
    uint id = 0u;
    for (int dz = -1; dz <= 1; ++dz)
    for (int dy = -1; dy <= 1; ++dy)
    for (int dx = -1; dx <= 1; ++dx) {
        uint h = nz_hash_parts((uint)(c.x + dx) * NZ_PX, (uint)(c.y + dy) * NZ_PY,
                               (uint)(c.z + dz) * NZ_PZ, seed);
        float ox = ((float)(h & 1023u) + 0.5f) * (1.0f / 1024.0f) - 0.5f;
        float oy = ((float)((h >> 10) & 1023u) + 0.5f) * (1.0f / 1024.0f) - 0.5f;
        float oz = ((float)((h >> 20) & 1023u) + 0.5f) * (1.0f / 1024.0f) - 0.5f;
        float ex = ((float)dx + 0.5f + jitter * ox) - fr.x;
        float ey = ((float)dy + 0.5f + jitter * oy) - fr.y;
        float ez = ((float)dz + 0.5f + jitter * oz) - fr.z;
        float d2 = ex * ex + ey * ey + ez * ez;
        f2 = fmin(f2, fmax(f1, d2));
        id = d2 < f1 ? h : id;
        f1 = fmin(f1, d2);
    }
    float edge = sqrt(f2) - sqrt(f1);
    float groove = mt_smoothstep(0.0f, groove_w, edge);     // 0 on cell edges
    float rough = roughness * NZ_GRAD_SCALE * nz_grad3(q * 12.0f, seed + 91u);
    float cell_h = nz_u01(nz_mix(id));                     // per-cell height
    f->groove = groove; f->id = id; f->rough = rough;
    return groove * (0.04f + 0.03f * cell_h) + 0.004f * rough;
}

void material_voronoi(float3 p, float3 n, __global const float* prm, Material* m)
{
    float scale = prm[0], jitter = prm[1], groove_w = prm[2], bump = prm[3];
    float variation = prm[5], roughness = prm[6], ks = prm[7];
    uint seed = mt_seed(prm, 4);
    float3 q = p * scale;

    VoronoiFields f, fd;
    float h0 = voronoi_height(q, jitter, groove_w, roughness, seed, &f);
    float hx = voronoi_height(q + (float3)(MT_EPS, 0.0f, 0.0f), jitter, groove_w, roughness, seed, &fd);
    float hy = voronoi_height(q + (float3)(0.0f, MT_EPS, 0.0f), jitter, groove_w, roughness, seed, &fd);
    float hz = voronoi_height(q + (float3)(0.0f, 0.0f, MT_EPS), jitter, groove_w, roughness, seed, &fd);

    uint hc = nz_mix(f.id ^ 0x27d4eb2fu);
    float r1 = nz_u01(hc), r2 = nz_u01(nz_mix(hc));
    float t1 = 0.5f + variation * (r1 - 0.5f);
    float b1 = 0.75f + variation * (0.5f * r2 - 0.25f);
    float3 cell = mt_mix3((float3)(0.08f, 0.42f, 0.48f), (float3)(0.88f, 0.66f, 0.20f), t1) * b1;
    cell = cell * (0.9f + 0.25f * f.rough);
    float3 a = mt_mix3((float3)(0.07f, 0.05f, 0.04f), cell, f.groove);
    m->albedo = (float3)(mt_clamp01(a.x), mt_clamp01(a.y), mt_clamp01(a.z));
    m->normal = mt_bump(n, h0, hx, hy, hz, bump);
    m->ks = ks * (0.2f + 0.8f * f.groove);
    m->shininess = 48.0f;
}

// }}}

// {{{ dispatch

// Static layer of material `kind` (MATERIAL_*); unknown kinds give a flat magenta.
void material_static(int kind, float3 p, float3 n, __global const float* prm, Material* m)
{
    switch (kind) {
    case MATERIAL_BRICK: material_brick(p, n, prm, m); break;
    case MATERIAL_MARBLE_CHECKER: material_marble_checker(p, n, prm, m); break;
    case MATERIAL_WOOD: material_wood(p, n, prm, m); break;
    case MATERIAL_VORONOI: material_voronoi(p, n, prm, m); break;
    default:
        m->albedo = (float3)(1.0f, 0.0f, 1.0f); m->normal = n; m->ks = 0.0f; m->shininess = 1.0f;
    }
}

// }}}

// {{{ lighting (dynamic layer)

// ambient * albedo + light_color * (albedo * max(n.l, 0) + ks * max(n.h, 0)^shininess),
// the specular term only where n.l > 0; clamped to [0, 1].  n_world: the bumped normal
// carried to world space by the caller (unit); positions in world space.
float3 lighting(Material m, float3 n_world, float3 pos_world, float3 eye_world,
                float3 light_pos_world, float3 light_color, float ambient)
{
    float3 l = mt_normalize(light_pos_world - pos_world);
    float3 v = mt_normalize(eye_world - pos_world);
    float3 h = mt_normalize(l + v);
    float ndl = mt_dot(n_world, l);
    float ndh = fmax(mt_dot(n_world, h), 0.0f);
    float spec = ndl > 0.0f ? m.ks * pow(ndh, m.shininess) : 0.0f;
    float3 c = m.albedo * ambient + light_color * (m.albedo * fmax(ndl, 0.0f) + spec);
    return (float3)(mt_clamp01(c.x), mt_clamp01(c.y), mt_clamp01(c.z));
}

// }}}

#pragma OPENCL FP_CONTRACT DEFAULT

#endif // MATERIALS_CL
