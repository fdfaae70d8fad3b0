// materials.cl -- the procedural materials of the paper's scenes (§7) and their lighting.
//
// Each material is split as the paper's §1 and §6 require:
//   static layer   material_<name>(p, n, prm, &m) -> albedo, bumped normal, ks, shininess.
//                  A pure function of the object-space point p, the object-space unit
//                  geometric normal n and the object's 8 parameters prm[0..7]: it does not
//                  depend on time, light or view, so it can be amortized over frames.
//   dynamic layer  lighting(m, n_world, ...) -> colour: ambient + Lambert + Blinn-Phong,
//                  which changes with the light and the eye.
//
// One sample (what most kernels call):
//   typedef struct { float3 albedo; float3 normal; float ks; float shininess; } Material;
//   void   material_brick          (float3 p, float3 n, __global const float* prm, Material* m);
//   void   material_marble_checker (float3 p, float3 n, __global const float* prm, Material* m);
//   void   material_wood           (float3 p, float3 n, __global const float* prm, Material* m);
//   void   material_voronoi        (float3 p, float3 n, __global const float* prm, Material* m);
//   void   material_static(int kind, float3 p, float3 n, __global const float* prm, Material* m);
//   float3 lighting(Material m, float3 n_world, float3 pos_world, float3 eye_world,
//                   float3 light_pos_world, float3 light_color, float ambient);
//   float3 material_lighting(int kind, Material m, ... as lighting ..., __global const float* prm);
//                   (a user shader's own lighting where it has one, else lighting)
//
// Eight samples at once (explicit SIMD, 4-6x faster per sample on PoCL; the same bits lane
// by lane as the one-sample form):
//   typedef struct { float8 ar, ag, ab, nx, ny, nz, ks, shininess; } Material_x8;
//   void material_<name>_x8(float8 px, float8 py, float8 pz, float8 nx, float8 ny, float8 nz,
//                           __global const float* prm, int8 off, Material_x8* m);
//   void material_static_x8(int8 kind, ... the same ...);
//   void lighting_x8(const Material_x8* m, float8 nwx, float8 nwy, float8 nwz,
//                    float8 px, float8 py, float8 pz, float3 eye_world,
//                    float3 light_pos_world, float3 light_color, float ambient,
//                    float8* r, float8* g, float8* b);
//   void mt_user_lighting_x8(int8 kind, m, ... as lighting_x8 ..., prm, int8 off, uint lanes, r, g, b);
//                   (MT_USER_LIGHTING only: after lighting_x8, the user lightings' lanes)
//   Lane k reads its 8 parameters at prm + off[k] (off = (int8)(8 * object) when all lanes
//   are one object).  ar, ag, ab: albedo; nx, ny, nz: bumped object-space normal;
//   (nwx, nwy, nwz): that normal in world space; (px, py, pz): world position.
//   material_static_x8 costs one 8-lane evaluation per distinct kind among its lanes.
//   A kernel takes 8 samples per work-item; in its last group it can fill unused lanes
//   with copies of a valid sample and not store them.

// Why the one-sample form is slow on PoCL (measured, see noise.cl): PoCL vectorizes a kernel
// across work-items only if its body has no calls, no float3 arithmetic and nothing LLVM's
// SLP vectorizer packed first; a material body always has some of these, so one-sample
// kernels run one work-item at a time.  The _x8 form is SIMD by construction.  Both forms
// use no OpenCL built-ins, which also keeps them bit-identical to
// tests/reference/materials.py.

// Patterned materials (brick, marble checker) lay their pattern in the object's plane z = 0:
// it runs along p.x and p.y, and p.z only moves through the 3-D noise (depth); so a wall or
// a floor of any orientation is an object-space z = 0 quad under its object transform.
// Wood and Voronoi are solid textures (any surface).
//
// Bump mapping: each material has a height field H(q) over feature space q = scale * p
// (so the bump strength does not depend on scale).  Its gradient is a forward difference with
// step MT_EPS along e_x, e_y, e_z, projected on the tangent plane:
//     n' = normalize(n - s (g - (g.n) n)),   g_i = (H(q + eps e_i) - H(q)) / eps
// with n normalized first; n'.n > 0, so n' is in n's hemisphere.  Four height evaluations
// per sample.
//
// Parameter tables (prm[i], default, meaning).  Defaults suit a wall of 8 x 6 object units
// seen at 512 x 384 (64 px per unit): bricks about 6 px long, with mortar, pits and grain
// well under a pixel, so point sampling aliases visibly.
//
// brick (MATERIAL_BRICK = 0): random-colour running-bond bricks, noisy mortar, pits, grime
//   0 scale      10     bricks per object unit along x (brick length 1/scale)
//   1 aspect     0.5    brick height / brick length (rows along y)
//   2 mortar     0.08   mortar joint width, in brick lengths (noise varies it 0.6x-1.4x)
//   3 pits       0.3    pit density in [0, 1] (0: none, 0.3: ~5 % of the faces, 1: ~50 %)
//   4 bump       1.0    bump strength s (0: flat)
//   5 seed       0      colour / noise seed (integer-valued)
//   6 variation  1.0    per-brick colour variation in [0, 1]
//   7 ks         0.25   specular weight on brick faces (mortar: 0.3 ks); shininess 24
//   cost: 32 gradient noises per sample (mortar 2 + grain 3 + pits 2 octaves, x4 for the
//   bump, + 4 octaves of grime)
//
// marble_checker (MATERIAL_MARBLE_CHECKER = 1): checkerboard of white and dark-green marble
//   0 scale      1      tiles per object unit (along x and y)
//   1 veins      2      vein frequency, veins per tile
//   2 turbulence 3      vein distortion by turbulence (0: straight bands)
//   3 bump       1.0    bump strength (grout grooves, gentle unevenness)
//   4 seed       0      seed (integer-valued)
//   5 grout      0.02   grout line width, in tiles
//   6 contrast   0.85   vein contrast in [0, 1]
//   7 ks         0.6    specular weight on tiles (grout: 0.15 ks); shininess 80
//   cost: 18 gradient noises (3 octaves of unevenness x4, 6 octaves of vein turbulence)
//
// wood (MATERIAL_WOOD = 2): growth rings around an axis, distorted by noise, fine grain
//   0 scale      6      rings per object unit
//   1 distortion 0.5    ring distortion by noise, in ring spacings
//   2 grain      24     grain frequency, streaks per ring spacing across the axis
//   3 bump       1.0    bump strength (latewood ridges, grain grooves)
//   4 seed       0      seed (integer-valued)
//   5 axis       1      ring axis through the object origin: 0 = x, 1 = y, 2 = z
//   6 grain_amt  0.4    grain contrast in [0, 1]
//   7 ks         0.3    specular weight (latewood: 0.5 ks); shininess 32
//   cost: 16 gradient noises (3 octaves of ring wobble + 1 of grain, x4)
//
// voronoi (MATERIAL_VORONOI = 3): Worley cells over 3-D space; per-cell colour and height,
//   grooves along the cell edges, fine rough speckle, bump-mapped and specular
//   0 scale      6      cells per object unit
//   1 jitter     0.9    feature-point jitter in [0, 1] (0: a regular grid of cubes)
//   2 groove     0.12   groove width, in F2 - F1 (cell units)
//   3 bump       1.0    bump strength
//   4 seed       0      seed (integer-valued)
//   5 variation  1.0    per-cell colour variation in [0, 1]
//   6 roughness  0.5    fine roughness in [0, 1] (bumps and speckle)
//   7 ks         0.5    specular weight on cells (grooves: 0.2 ks); shininess 48
//   cost: 4 x (27-cell Worley search + 1 gradient noise)

#ifndef MT_GENERIC_BODY
#ifndef MATERIALS_CL
#define MATERIALS_CL

#include "noise.cl"

#pragma OPENCL FP_CONTRACT OFF

// {{{ ids and constants

// The ids (MATERIAL_BRICK, ...), MATERIAL_COUNT, MATERIAL_PARAMS and each parameter's slot
// (BRICK_SCALE, ...) come from workbench/core/materials.py as -D defines: one source.
#ifndef MATERIAL_COUNT
#error "build with the material layout of workbench/core/materials.py (material_defines)"
#endif

// Forward-difference step of the bump gradient, in feature units (a power of two).
#define MT_EPS (1.0f / 256.0f)
#define MT_INV_EPS 256.0f

// Parameter i as a seed (uint, per lane); used in the generic body.
#define MT_SEED(i) NZ_AS_U(NZ_TO_I(MT_PRM(i)))

// Lane k's parameter i in the 8-lane forms: prm[off[k] + i].
NZ_INLINE float8 mt_gather_x8(__global const float* prm, int8 off, int i)
{
    return (float8)(prm[off.s0 + i], prm[off.s1 + i], prm[off.s2 + i], prm[off.s3 + i],
                    prm[off.s4 + i], prm[off.s5 + i], prm[off.s6 + i], prm[off.s7 + i]);
}

// }}}

// {{{ the two instantiations (the same type macros as noise.cl)

#define NZ_T float
#define NZ_TI int
#define NZ_TU uint
#define NZ_LN(name) name
#define NZ_TO_I(x) ((int)(x))
#define NZ_TO_F(x) ((float)(x))
#define NZ_AS_U(x) as_uint(x)
#define MT_PRM_DECL __global const float* prm
#define MT_PRM(i) prm[i]
#define MT_GENERIC_BODY
#include "materials.cl"
#undef MT_GENERIC_BODY
#undef NZ_T
#undef NZ_TI
#undef NZ_TU
#undef NZ_LN
#undef NZ_TO_I
#undef NZ_TO_F
#undef NZ_AS_U
#undef MT_PRM_DECL
#undef MT_PRM

#define NZ_T float8
#define NZ_TI int8
#define NZ_TU uint8
#define NZ_LN(name) name##_x8
#define NZ_TO_I(x) convert_int8(x)
#define NZ_TO_F(x) convert_float8(x)
#define NZ_AS_U(x) as_uint8(x)
#define MT_PRM_DECL __global const float* prm, int8 off
#define MT_PRM(i) mt_gather_x8(prm, off, i)
#define MT_GENERIC_BODY
#include "materials.cl"
#undef MT_GENERIC_BODY
#undef NZ_T
#undef NZ_TI
#undef NZ_TU
#undef NZ_LN
#undef NZ_TO_I
#undef NZ_TO_F
#undef NZ_AS_U
#undef MT_PRM_DECL
#undef MT_PRM

// }}}

// {{{ one-sample API

typedef struct {
    float3 albedo;     // linear RGB in [0, 1]
    float3 normal;     // bumped normal, object space, unit
    float ks;          // specular weight
    float shininess;   // Blinn-Phong exponent
} Material;

NZ_INLINE void mt_to_material(const Material_lanes* o, Material* m)
{
    m->albedo = (float3)(o->ar, o->ag, o->ab);
    m->normal = (float3)(o->nx, o->ny, o->nz);
    m->ks = o->ks;
    m->shininess = o->shininess;
}

NZ_INLINE void material_brick(float3 p, float3 n, __global const float* prm, Material* m)
{
    Material_lanes o;
    brick_lanes(p.x, p.y, p.z, n.x, n.y, n.z, prm, &o);
    mt_to_material(&o, m);
}

NZ_INLINE void material_marble_checker(float3 p, float3 n, __global const float* prm, Material* m)
{
    Material_lanes o;
    marble_checker_lanes(p.x, p.y, p.z, n.x, n.y, n.z, prm, &o);
    mt_to_material(&o, m);
}

NZ_INLINE void material_wood(float3 p, float3 n, __global const float* prm, Material* m)
{
    Material_lanes o;
    wood_lanes(p.x, p.y, p.z, n.x, n.y, n.z, prm, &o);
    mt_to_material(&o, m);
}

NZ_INLINE void material_voronoi(float3 p, float3 n, __global const float* prm, Material* m)
{
    Material_lanes o;
    voronoi_lanes(p.x, p.y, p.z, n.x, n.y, n.z, prm, &o);
    mt_to_material(&o, m);
}

// User shaders (workbench/core/user_shaders.py): with USER_MATERIALS_H defined (a generated header,
// <path>), the scene's user files as user_material_<k>, kind MATERIAL_USER_BASE + k, and
//   int mt_user_static(int kind, float3 p, float3 n, __global const float* prm, Material* m)
// (1 when kind is a user shader's), and with MT_USER_LIGHTING (a file defines user_lighting)
//   int mt_user_lighting(int kind, Material m, ..., __global const float* prm, float3* c).
// Without it nothing here changes.
#ifdef USER_MATERIALS_H
#include USER_MATERIALS_H
#endif

// Static layer of material `kind` (MATERIAL_*, or a user shader's); an unknown kind gives flat
// magenta.
NZ_INLINE void material_static(int kind, float3 p, float3 n, __global const float* prm,
                               Material* m)
{
    switch (kind) {
    case MATERIAL_BRICK: material_brick(p, n, prm, m); break;
    case MATERIAL_MARBLE_CHECKER: material_marble_checker(p, n, prm, m); break;
    case MATERIAL_WOOD: material_wood(p, n, prm, m); break;
    case MATERIAL_VORONOI: material_voronoi(p, n, prm, m); break;
    default:
#ifdef USER_MATERIALS_H
        if (mt_user_static(kind, p, n, prm, m)) break;
#endif
        m->albedo = (float3)(1.0f, 0.0f, 1.0f); m->normal = n; m->ks = 0.0f; m->shininess = 1.0f;
    }
}

NZ_INLINE float3 lighting(Material m, float3 n_world, float3 pos_world, float3 eye_world,
                          float3 light_pos_world, float3 light_color, float ambient)
{
    Material_lanes o;
    o.ar = m.albedo.x; o.ag = m.albedo.y; o.ab = m.albedo.z;
    o.nx = m.normal.x; o.ny = m.normal.y; o.nz = m.normal.z;
    o.ks = m.ks; o.shininess = m.shininess;
    float r, g, b;
    lighting_lanes(&o, n_world.x, n_world.y, n_world.z, pos_world.x, pos_world.y, pos_world.z,
                   eye_world, light_pos_world, light_color, ambient, &r, &g, &b);
    return (float3)(r, g, b);
}

// The dynamic layer of material `kind`: its user lighting where it has one (prm: its object's
// parameters), else lighting().
NZ_INLINE float3 material_lighting(int kind, Material m, float3 n_world, float3 pos_world, float3 eye_world,
                                  float3 light_pos_world, float3 light_color, float ambient,
                                  __global const float* prm)
{
#ifdef MT_USER_LIGHTING
    float3 c;
    if (mt_user_lighting(kind, m, n_world, pos_world, eye_world, light_pos_world, light_color, ambient, prm, &c))
        return c;
#endif
    return lighting(m, n_world, pos_world, eye_world, light_pos_world, light_color, ambient);
}

// }}}

// {{{ eight-sample API

typedef Material_lanes_x8 Material_x8;

#define MT_X8_ARGS float8 px, float8 py, float8 pz, float8 nx, float8 ny, float8 nz, \
                   __global const float* prm, int8 off, Material_x8* m
NZ_INLINE void material_brick_x8(MT_X8_ARGS) { brick_lanes_x8(px, py, pz, nx, ny, nz, prm, off, m); }
NZ_INLINE void material_marble_checker_x8(MT_X8_ARGS) { marble_checker_lanes_x8(px, py, pz, nx, ny, nz, prm, off, m); }
NZ_INLINE void material_wood_x8(MT_X8_ARGS) { wood_lanes_x8(px, py, pz, nx, ny, nz, prm, off, m); }
NZ_INLINE void material_voronoi_x8(MT_X8_ARGS) { voronoi_lanes_x8(px, py, pz, nx, ny, nz, prm, off, m); }

// Lane k keeps t's values where take[k] is true (-1).
NZ_INLINE void mt_merge_x8(Material_x8* m, const Material_x8* t, int8 take)
{
    m->ar = take ? t->ar : m->ar; m->ag = take ? t->ag : m->ag; m->ab = take ? t->ab : m->ab;
    m->nx = take ? t->nx : m->nx; m->ny = take ? t->ny : m->ny; m->nz = take ? t->nz : m->nz;
    m->ks = take ? t->ks : m->ks; m->shininess = take ? t->shininess : m->shininess;
}

NZ_INLINE int mt_any_x8(int8 c)
{
    return (c.s0 | c.s1 | c.s2 | c.s3 | c.s4 | c.s5 | c.s6 | c.s7) != 0;
}

#ifdef USER_MATERIALS_H
// The lanes of user shaders, one at a time through their one-sample functions (the other
// lanes keep what m holds).
NZ_INLINE void mt_user_static_x8(int8 kind, MT_X8_ARGS)
{
    int ki[8], oi[8];
    float fx[8], fy[8], fz[8], gx[8], gy[8], gz[8];
    float ar[8], ag[8], ab[8], bx[8], by[8], bz[8], ks[8], sh[8];
    vstore8(kind, 0, ki); vstore8(off, 0, oi);
    vstore8(px, 0, fx); vstore8(py, 0, fy); vstore8(pz, 0, fz);
    vstore8(nx, 0, gx); vstore8(ny, 0, gy); vstore8(nz, 0, gz);
    vstore8(m->ar, 0, ar); vstore8(m->ag, 0, ag); vstore8(m->ab, 0, ab);
    vstore8(m->nx, 0, bx); vstore8(m->ny, 0, by); vstore8(m->nz, 0, bz);
    vstore8(m->ks, 0, ks); vstore8(m->shininess, 0, sh);
    for (int k = 0; k < 8; ++k) {
        Material u;
        if (ki[k] < MATERIAL_USER_BASE ||
            !mt_user_static(ki[k], (float3)(fx[k], fy[k], fz[k]), (float3)(gx[k], gy[k], gz[k]),
                            prm + oi[k], &u))
            continue;
        ar[k] = u.albedo.x; ag[k] = u.albedo.y; ab[k] = u.albedo.z;
        bx[k] = u.normal.x; by[k] = u.normal.y; bz[k] = u.normal.z;
        ks[k] = u.ks; sh[k] = u.shininess;
    }
    m->ar = vload8(0, ar); m->ag = vload8(0, ag); m->ab = vload8(0, ab);
    m->nx = vload8(0, bx); m->ny = vload8(0, by); m->nz = vload8(0, bz);
    m->ks = vload8(0, ks); m->shininess = vload8(0, sh);
}
#endif

// Lane k gets material kind[k] (unknown kinds: flat magenta).  Each kind present among the
// 8 lanes costs one 8-lane evaluation, so group samples of one material together; a user
// shader's lanes cost one one-sample evaluation each.
NZ_INLINE void material_static_x8(int8 kind, MT_X8_ARGS)
{
    m->ar = 1.0f; m->ag = 0.0f; m->ab = 1.0f;
    m->nx = nx; m->ny = ny; m->nz = nz; m->ks = 0.0f; m->shininess = 1.0f;
    Material_x8 t;
    int8 take = kind == MATERIAL_BRICK;
    if (mt_any_x8(take)) { material_brick_x8(px, py, pz, nx, ny, nz, prm, off, &t); mt_merge_x8(m, &t, take); }
    take = kind == MATERIAL_MARBLE_CHECKER;
    if (mt_any_x8(take)) { material_marble_checker_x8(px, py, pz, nx, ny, nz, prm, off, &t); mt_merge_x8(m, &t, take); }
    take = kind == MATERIAL_WOOD;
    if (mt_any_x8(take)) { material_wood_x8(px, py, pz, nx, ny, nz, prm, off, &t); mt_merge_x8(m, &t, take); }
    take = kind == MATERIAL_VORONOI;
    if (mt_any_x8(take)) { material_voronoi_x8(px, py, pz, nx, ny, nz, prm, off, &t); mt_merge_x8(m, &t, take); }
#ifdef USER_MATERIALS_H
    if (mt_any_x8(kind >= MATERIAL_USER_BASE)) mt_user_static_x8(kind, px, py, pz, nx, ny, nz, prm, off, m);
#endif
}
#undef MT_X8_ARGS

NZ_INLINE void lighting_x8(const Material_x8* m, float8 nwx, float8 nwy, float8 nwz,
                           float8 px, float8 py, float8 pz, float3 eye_world,
                           float3 light_pos_world, float3 light_color, float ambient,
                           float8* r, float8* g, float8* b)
{
    lighting_lanes_x8(m, nwx, nwy, nwz, px, py, pz, eye_world, light_pos_world, light_color,
                      ambient, r, g, b);
}

#ifdef MT_USER_LIGHTING
// After lighting_x8: the lanes in `lanes` (bit k) whose kind has a user lighting get its colour,
// one lane at a time (prm + off[k]: lane k's parameters); the others keep r, g, b.
NZ_INLINE void mt_user_lighting_x8(int8 kind, const Material_x8* m, float8 nwx, float8 nwy, float8 nwz,
                                   float8 px, float8 py, float8 pz, float3 eye_world,
                                   float3 light_pos_world, float3 light_color, float ambient,
                                   __global const float* prm, int8 off, uint lanes,
                                   float8* r, float8* g, float8* b)
{
    if (!mt_any_x8(kind >= MATERIAL_USER_BASE)) return;
    int ki[8], oi[8];
    float ar[8], ag[8], ab[8], bx[8], by[8], bz[8], ks[8], sh[8];
    float wx[8], wy[8], wz[8], qx[8], qy[8], qz[8], cr[8], cg[8], cb[8];
    vstore8(kind, 0, ki); vstore8(off, 0, oi);
    vstore8(m->ar, 0, ar); vstore8(m->ag, 0, ag); vstore8(m->ab, 0, ab);
    vstore8(m->nx, 0, bx); vstore8(m->ny, 0, by); vstore8(m->nz, 0, bz);
    vstore8(m->ks, 0, ks); vstore8(m->shininess, 0, sh);
    vstore8(nwx, 0, wx); vstore8(nwy, 0, wy); vstore8(nwz, 0, wz);
    vstore8(px, 0, qx); vstore8(py, 0, qy); vstore8(pz, 0, qz);
    vstore8(*r, 0, cr); vstore8(*g, 0, cg); vstore8(*b, 0, cb);
    for (int k = 0; k < 8; ++k) {
        if (!((lanes >> k) & 1u) || ki[k] < MATERIAL_USER_BASE) continue;
        Material u;
        u.albedo = (float3)(ar[k], ag[k], ab[k]); u.normal = (float3)(bx[k], by[k], bz[k]);
        u.ks = ks[k]; u.shininess = sh[k];
        float3 c;
        if (!mt_user_lighting(ki[k], u, (float3)(wx[k], wy[k], wz[k]), (float3)(qx[k], qy[k], qz[k]), eye_world,
                              light_pos_world, light_color, ambient, prm + oi[k], &c))
            continue;
        cr[k] = c.x; cg[k] = c.y; cb[k] = c.z;
    }
    *r = vload8(0, cr); *g = vload8(0, cg); *b = vload8(0, cb);
}
#endif

// }}}

// {{{ LANES API: the one-sample or the eight-lane form, as the build's LANES (common/lanes.cl)

// For passes written once in lane types (shade.cl):
//   MaterialL   Material_lanes (scalar fields) or Material_x8
//   void material_static_L(intL kind, floatL px, py, pz, nx, ny, nz, __global const float* prm,
//                          intL off, MaterialL* m)      lane l's parameters at prm + off[l]
//   void lighting_L(const MaterialL* m, floatL nwx, nwy, nwz, floatL px, py, pz, float3 eye,
//                   float3 light_pos, float3 light_color, float ambient, floatL* r, g, b)
// Both forms give the same bits lane by lane (see above), so LANES = 1 and 8 shade alike.
#ifdef LANES
#include "common/lanes.cl"
#if LANES == 8
typedef Material_x8 MaterialL;
#define material_static_L material_static_x8
#define lighting_L lighting_x8
#else
typedef Material_lanes MaterialL;
NZ_INLINE void material_static_L(int kind, float px, float py, float pz, float nx, float ny, float nz,
                                 __global const float* prm, int off, MaterialL* m)
{
    Material s;
    material_static(kind, (float3)(px, py, pz), (float3)(nx, ny, nz), prm + off, &s);
    m->ar = s.albedo.x; m->ag = s.albedo.y; m->ab = s.albedo.z;
    m->nx = s.normal.x; m->ny = s.normal.y; m->nz = s.normal.z;
    m->ks = s.ks; m->shininess = s.shininess;
}
#define lighting_L lighting_lanes
#endif
#ifdef MT_USER_LIGHTING
// After lighting_L: the lanes in `lanes` (bit l) whose kind has a user lighting get its colour.
#if LANES == 8
#define user_lighting_L mt_user_lighting_x8
#else
NZ_INLINE void user_lighting_L(int kind, const MaterialL* m, float nwx, float nwy, float nwz, float px, float py,
                               float pz, float3 eye_world, float3 light_pos_world, float3 light_color,
                               float ambient, __global const float* prm, int off, uint lanes, float* r,
                               float* g, float* b)
{
    if (!(lanes & 1u) || kind < MATERIAL_USER_BASE) return;
    Material u;
    u.albedo = (float3)(m->ar, m->ag, m->ab); u.normal = (float3)(m->nx, m->ny, m->nz);
    u.ks = m->ks; u.shininess = m->shininess;
    float3 c;
    if (!mt_user_lighting(kind, u, (float3)(nwx, nwy, nwz), (float3)(px, py, pz), eye_world, light_pos_world,
                          light_color, ambient, prm + off, &c))
        return;
    *r = c.x; *g = c.y; *b = c.z;
}
#endif
#endif
#endif

// }}}

#pragma OPENCL FP_CONTRACT DEFAULT

#endif // MATERIALS_CL
#else // MT_GENERIC_BODY: the generic body, in NZ_T (float or float8), NZ_TI, NZ_TU.

// {{{ material record (one lane or eight)

typedef struct {
    NZ_T ar, ag, ab;      // albedo, linear RGB in [0, 1]
    NZ_T nx, ny, nz;      // bumped normal, object space, unit
    NZ_T ks;              // specular weight
    NZ_T shininess;       // Blinn-Phong exponent
} NZ_LN(Material_lanes);

// }}}

// {{{ helpers

NZ_INLINE NZ_T NZ_LN(mt_mix)(NZ_T a, NZ_T b, NZ_T t) { return a + (b - a) * t; }

// Store a clamped albedo and the bumped normal
//   n' = normalize(n - s (g - (g.n) n)),  g = (hx - h0, hy - h0, hz - h0) / eps,
// n normalized first (interpolated normals are not quite unit).
NZ_INLINE void NZ_LN(mt_finish)(NZ_LN(Material_lanes)* m, NZ_T ar, NZ_T ag, NZ_T ab,
                                NZ_T nx, NZ_T ny, NZ_T nz,
                                NZ_T h0, NZ_T hx, NZ_T hy, NZ_T hz, NZ_T s)
{
    m->ar = NZ_LN(nz_clamp01)(ar);
    m->ag = NZ_LN(nz_clamp01)(ag);
    m->ab = NZ_LN(nz_clamp01)(ab);
    NZ_T r = NZ_LN(nz_rsqrt)(nx * nx + ny * ny + nz * nz);
    nx = nx * r; ny = ny * r; nz = nz * r;
    NZ_T gx = (hx - h0) * MT_INV_EPS, gy = (hy - h0) * MT_INV_EPS, gz = (hz - h0) * MT_INV_EPS;
    NZ_T gn = gx * nx + gy * ny + gz * nz;
    NZ_T bx = nx - s * (gx - gn * nx);
    NZ_T by = ny - s * (gy - gn * ny);
    NZ_T bz = nz - s * (gz - gn * nz);
    NZ_T rb = NZ_LN(nz_rsqrt)(bx * bx + by * by + bz * bz);
    m->nx = bx * rb; m->ny = by * rb; m->nz = bz * rb;
}

// }}}

// {{{ brick

typedef struct { NZ_T e, pit, wn, rough; NZ_TI col, row; } NZ_LN(BrickFields);

// Height in brick lengths at feature point (x, y, z) = scale * p; fills what the albedo needs.
NZ_CALL NZ_T NZ_LN(brick_height)(NZ_T x, NZ_T y, NZ_T z, NZ_T aspect, NZ_T inv_aspect,
                                 NZ_T mortar, NZ_T thr, NZ_T pit_depth, NZ_TU seed,
                                 NZ_LN(BrickFields)* f)
{
    NZ_T v = y * inv_aspect;
    NZ_T row = NZ_LN(nz_floor)(v);
    NZ_T odd = row - 2.0f * NZ_LN(nz_floor)(row * 0.5f);   // running bond: odd rows shifted
    NZ_T u = x + 0.5f * odd;
    NZ_T col = NZ_LN(nz_floor)(u);
    NZ_T fu = u - col, fv = v - row;
    NZ_T du = NZ_LN(nz_min)(fu, 1.0f - fu);
    NZ_T dv = NZ_LN(nz_min)(fv, 1.0f - fv) * aspect;
    NZ_T d = NZ_LN(nz_min)(du, dv);                          // distance to the joint's centre

    NZ_T wn = NZ_LN(nz_fbm)(x * 4.0f, y * 4.0f, z * 4.0f, 2, seed + 11u);   // mortar noise
    NZ_T w = 0.5f * mortar * (1.0f + 1.2f * wn);
    NZ_T e = NZ_LN(nz_smoothstep)(w, w + 0.04f, d);         // 0 in mortar, 1 on the face

    NZ_T rough = NZ_LN(nz_fbm)(x * 16.0f, y * 16.0f, z * 16.0f, 3, seed + 21u);  // grain
    NZ_T pn = NZ_LN(nz_fbm)(x * 8.0f, y * 8.0f, z * 8.0f, 2, seed + 31u);
    NZ_T pit = NZ_LN(nz_smoothstep)(thr, thr + 0.1f, pn) * e * pit_depth;    // faces only

    f->e = e; f->pit = pit; f->wn = wn; f->rough = rough;
    f->col = NZ_TO_I(col); f->row = NZ_TO_I(row);
    return 0.05f * e - 0.04f * pit + 0.006f * rough;
}

NZ_INLINE void NZ_LN(brick_lanes)(NZ_T px, NZ_T py, NZ_T pz, NZ_T nx, NZ_T ny, NZ_T nz,
                                  MT_PRM_DECL, NZ_LN(Material_lanes)* m)
{
    NZ_T scale = MT_PRM(BRICK_SCALE), aspect = MT_PRM(BRICK_ASPECT);
    NZ_T mortar = MT_PRM(BRICK_MORTAR), pits = MT_PRM(BRICK_PITS);
    NZ_T bump = MT_PRM(BRICK_BUMP), variation = MT_PRM(BRICK_VARIATION), ks = MT_PRM(BRICK_KS);
    NZ_TU seed = MT_SEED(BRICK_SEED);
    NZ_T inv_aspect = 1.0f / aspect;
    NZ_T thr = 0.5f - 0.5f * pits;
    NZ_T pit_depth = NZ_LN(nz_min)(8.0f * pits, (NZ_T)(1.0f));   // pits = 0: none at all
    NZ_T x = px * scale, y = py * scale, z = pz * scale;

    NZ_LN(BrickFields) f, fd;
    NZ_T h0 = NZ_LN(brick_height)(x, y, z, aspect, inv_aspect, mortar, thr, pit_depth, seed, &f);
    NZ_T hx = NZ_LN(brick_height)(x + MT_EPS, y, z, aspect, inv_aspect, mortar, thr, pit_depth, seed, &fd);
    NZ_T hy = NZ_LN(brick_height)(x, y + MT_EPS, z, aspect, inv_aspect, mortar, thr, pit_depth, seed, &fd);
    NZ_T hz = NZ_LN(brick_height)(x, y, z + MT_EPS, aspect, inv_aspect, mortar, thr, pit_depth, seed, &fd);

    // Per-brick colour between dark red and orange, brightness, an occasional burnt brick.
    NZ_TU hb = NZ_LN(nz_hash3i)(f.col, f.row, (NZ_TI)(0), seed);
    NZ_T r1 = NZ_LN(nz_u01)(hb), r2 = NZ_LN(nz_u01)(NZ_LN(nz_mix)(hb ^ 0x5bd1e995u));
    NZ_T burnt = (hb & 15u) == 0u ? (NZ_T)(0.55f) : (NZ_T)(1.0f);
    NZ_T t = 0.5f + variation * (r1 - 0.5f);
    NZ_T b = (0.8f + variation * (0.4f * r2 - 0.2f)) * burnt;
    NZ_T grime = NZ_LN(nz_fbm)(x * 6.0f, y * 6.0f, z * 6.0f, 4, seed + 41u);
    NZ_T k = b * (0.85f + 0.5f * grime + 0.3f * f.rough) * (1.0f - 0.7f * f.pit);
    NZ_T br = NZ_LN(mt_mix)(0.50f, 0.80f, t) * k;
    NZ_T bg = NZ_LN(mt_mix)(0.15f, 0.42f, t) * k;
    NZ_T bb = NZ_LN(mt_mix)(0.09f, 0.24f, t) * k;

    NZ_T km = 0.85f + 0.25f * f.wn + 0.2f * f.rough;       // mortar colour
    NZ_T mr = 0.62f * km, mg = 0.60f * km, mb = 0.56f * km;
    NZ_LN(mt_finish)(m, NZ_LN(mt_mix)(mr, br, f.e), NZ_LN(mt_mix)(mg, bg, f.e),
                     NZ_LN(mt_mix)(mb, bb, f.e), nx, ny, nz, h0, hx, hy, hz, bump);
    m->ks = ks * (0.3f + 0.7f * f.e) * (1.0f - 0.8f * f.pit);
    m->shininess = 24.0f;
}

// }}}

// {{{ marble checker

typedef struct { NZ_T groove; NZ_TI tx, ty; } NZ_LN(MarbleFields);

NZ_CALL NZ_T NZ_LN(marble_height)(NZ_T x, NZ_T y, NZ_T z, NZ_T grout, NZ_TU seed,
                                    NZ_LN(MarbleFields)* f)
{
    NZ_T tx = NZ_LN(nz_floor)(x), ty = NZ_LN(nz_floor)(y);
    NZ_T fx = x - tx, fy = y - ty;
    NZ_T d = NZ_LN(nz_min)(NZ_LN(nz_min)(fx, 1.0f - fx), NZ_LN(nz_min)(fy, 1.0f - fy));
    NZ_T gw = 0.5f * grout;
    NZ_T groove = NZ_LN(nz_smoothstep)((NZ_T)(gw), (NZ_T)(gw + 0.01f), d);  // 0 in grout
    NZ_T uneven = NZ_LN(nz_fbm)(x * 3.0f, y * 3.0f, z * 3.0f, 3, seed + 51u);
    f->groove = groove; f->tx = NZ_TO_I(tx); f->ty = NZ_TO_I(ty);
    return 0.01f * groove + 0.008f * uneven;
}

NZ_INLINE void NZ_LN(marble_checker_lanes)(NZ_T px, NZ_T py, NZ_T pz, NZ_T nx, NZ_T ny,
                                           NZ_T nz, MT_PRM_DECL, NZ_LN(Material_lanes)* m)
{
    NZ_T scale = MT_PRM(MARBLE_CHECKER_SCALE), veins = MT_PRM(MARBLE_CHECKER_VEINS);
    NZ_T turb_amt = MT_PRM(MARBLE_CHECKER_TURBULENCE), bump = MT_PRM(MARBLE_CHECKER_BUMP);
    NZ_T grout = MT_PRM(MARBLE_CHECKER_GROUT), contrast = MT_PRM(MARBLE_CHECKER_CONTRAST);
    NZ_T ks = MT_PRM(MARBLE_CHECKER_KS);
    NZ_TU seed = MT_SEED(MARBLE_CHECKER_SEED);
    NZ_T x = px * scale, y = py * scale, z = pz * scale;

    NZ_LN(MarbleFields) f, fd;
    NZ_T h0 = NZ_LN(marble_height)(x, y, z, grout, seed, &f);
    NZ_T hx = NZ_LN(marble_height)(x + MT_EPS, y, z, grout, seed, &fd);
    NZ_T hy = NZ_LN(marble_height)(x, y + MT_EPS, z, grout, seed, &fd);
    NZ_T hz = NZ_LN(marble_height)(x, y, z + MT_EPS, grout, seed, &fd);

    NZ_TI dark = ((f.tx + f.ty) & 1) != 0;                 // the checker
    NZ_T phase0 = 8.0f * NZ_LN(nz_u01)(NZ_LN(nz_hash3i)(f.tx, f.ty, (NZ_TI)(0), seed));
    NZ_T t = NZ_LN(nz_turb)(x * 2.0f, y * 2.0f, z * 2.0f, 6, seed + 61u);
    NZ_T ph = (x + 0.5f * y + 0.25f * z) * veins + turb_amt * t + phase0;
    NZ_T v1 = 1.0f - NZ_LN(nz_wave)(ph);
    NZ_T v2 = v1 * v1;
    NZ_T vein = v2 * v2 * v2 * contrast;                    // thin veins at the wave's minima

    NZ_T cloud = 0.9f + 0.3f * t;
    NZ_T br = dark ? (NZ_T)(0.14f) : (NZ_T)(0.90f);
    NZ_T bg = dark ? (NZ_T)(0.19f) : (NZ_T)(0.88f);
    NZ_T bb = dark ? (NZ_T)(0.16f) : (NZ_T)(0.84f);
    NZ_T vr = dark ? (NZ_T)(0.70f) : (NZ_T)(0.38f);
    NZ_T vg = dark ? (NZ_T)(0.74f) : (NZ_T)(0.38f);
    NZ_T vb = dark ? (NZ_T)(0.68f) : (NZ_T)(0.44f);
    NZ_T cr = NZ_LN(mt_mix)(br * cloud, vr, vein);
    NZ_T cg = NZ_LN(mt_mix)(bg * cloud, vg, vein);
    NZ_T cb = NZ_LN(mt_mix)(bb * cloud, vb, vein);
    NZ_LN(mt_finish)(m, NZ_LN(mt_mix)(0.30f, cr, f.groove), NZ_LN(mt_mix)(0.30f, cg, f.groove),
                     NZ_LN(mt_mix)(0.29f, cb, f.groove), nx, ny, nz, h0, hx, hy, hz, bump);
    m->ks = ks * (0.15f + 0.85f * f.groove);
    m->shininess = 80.0f;
}

// }}}

// {{{ wood

typedef struct { NZ_T late, grain; } NZ_LN(WoodFields);

NZ_CALL NZ_T NZ_LN(wood_height)(NZ_T x, NZ_T y, NZ_T z, NZ_TI axis, NZ_T distortion,
                                  NZ_T grain_f, NZ_T grain_amt, NZ_TU seed,
                                  NZ_LN(WoodFields)* f)
{
    NZ_T along = axis == 0 ? x : (axis == 1 ? y : z);
    NZ_T a = axis == 0 ? y : x;
    NZ_T b = axis == 2 ? y : z;
    NZ_T wob = NZ_LN(nz_fbm)(a * 0.8f, b * 0.8f, along * 0.15f, 3, seed + 71u);
    NZ_T r = NZ_LN(nz_sqrt)(a * a + b * b) + distortion * wob;
    NZ_T t = NZ_LN(nz_frac)(r);
    NZ_T late = NZ_LN(nz_smoothstep)((NZ_T)(0.55f), (NZ_T)(0.9f), t)
              - NZ_LN(nz_smoothstep)((NZ_T)(0.95f), (NZ_T)(1.0f), t);   // latewood band
    NZ_T gn = NZ_LN(nz_grad)(a * grain_f, b * grain_f, along * (grain_f * 0.04f), seed + 81u);
    NZ_T grain = gn * grain_amt;
    f->late = late; f->grain = grain;
    return 0.02f * late - 0.004f * grain;
}

NZ_INLINE void NZ_LN(wood_lanes)(NZ_T px, NZ_T py, NZ_T pz, NZ_T nx, NZ_T ny, NZ_T nz,
                                 MT_PRM_DECL, NZ_LN(Material_lanes)* m)
{
    NZ_T scale = MT_PRM(WOOD_SCALE), distortion = MT_PRM(WOOD_DISTORTION);
    NZ_T grain_f = MT_PRM(WOOD_GRAIN), bump = MT_PRM(WOOD_BUMP);
    NZ_T grain_amt = MT_PRM(WOOD_GRAIN_AMT), ks = MT_PRM(WOOD_KS);
    NZ_TU seed = MT_SEED(WOOD_SEED);
    NZ_TI axis = NZ_TO_I(MT_PRM(WOOD_AXIS));
    axis = axis < 0 ? (NZ_TI)(0) : (axis > 2 ? (NZ_TI)(2) : axis);
    NZ_T x = px * scale, y = py * scale, z = pz * scale;

    NZ_LN(WoodFields) f, fd;
    NZ_T h0 = NZ_LN(wood_height)(x, y, z, axis, distortion, grain_f, grain_amt, seed, &f);
    NZ_T hx = NZ_LN(wood_height)(x + MT_EPS, y, z, axis, distortion, grain_f, grain_amt, seed, &fd);
    NZ_T hy = NZ_LN(wood_height)(x, y + MT_EPS, z, axis, distortion, grain_f, grain_amt, seed, &fd);
    NZ_T hz = NZ_LN(wood_height)(x, y, z + MT_EPS, axis, distortion, grain_f, grain_amt, seed, &fd);

    NZ_T tl = 0.85f * f.late, k = 1.0f - 0.5f * f.grain;
    NZ_LN(mt_finish)(m, NZ_LN(mt_mix)(0.80f, 0.40f, tl) * k, NZ_LN(mt_mix)(0.58f, 0.22f, tl) * k,
                     NZ_LN(mt_mix)(0.35f, 0.10f, tl) * k, nx, ny, nz, h0, hx, hy, hz, bump);
    m->ks = ks * (1.0f - 0.5f * f.late);
    m->shininess = 32.0f;
}

// }}}

// {{{ voronoi

typedef struct { NZ_T groove, rough; NZ_TU id; } NZ_LN(VoronoiFields);

// Worley F1, F2 over the 27 cells around q; the feature point of cell c is at
// c + 0.5 + jitter (u - 0.5), u from 3 x 10 hash bits.  Branch-free updates.
NZ_CALL NZ_T NZ_LN(voronoi_height)(NZ_T x, NZ_T y, NZ_T z, NZ_T jitter, NZ_T groove_w,
                                     NZ_T roughness, NZ_TU seed, NZ_LN(VoronoiFields)* f)
{
    NZ_T flx = NZ_LN(nz_floor)(x), fly = NZ_LN(nz_floor)(y), flz = NZ_LN(nz_floor)(z);
    NZ_TI cx = NZ_TO_I(flx), cy = NZ_TO_I(fly), cz = NZ_TO_I(flz);
    NZ_T fx = x - flx, fy = y - fly, fz = z - flz;
    NZ_T f1 = 1e30f, f2 = 1e30f;
    NZ_TU id = 0u;
    for (int dz = -1; dz <= 1; ++dz) {
        for (int dy = -1; dy <= 1; ++dy) {
            for (int dx = -1; dx <= 1; ++dx) {
                NZ_TU h = NZ_LN(nz_hash3i)(cx + dx, cy + dy, cz + dz, seed);
                NZ_T ox = (NZ_TO_F(h & 1023u) + 0.5f) * (1.0f / 1024.0f) - 0.5f;
                NZ_T oy = (NZ_TO_F((h >> 10) & 1023u) + 0.5f) * (1.0f / 1024.0f) - 0.5f;
                NZ_T oz = (NZ_TO_F((h >> 20) & 1023u) + 0.5f) * (1.0f / 1024.0f) - 0.5f;
                NZ_T ex = ((float)dx + 0.5f + jitter * ox) - fx;
                NZ_T ey = ((float)dy + 0.5f + jitter * oy) - fy;
                NZ_T ez = ((float)dz + 0.5f + jitter * oz) - fz;
                NZ_T d2 = ex * ex + ey * ey + ez * ez;
                f2 = NZ_LN(nz_min)(f2, NZ_LN(nz_max)(f1, d2));
                id = d2 < f1 ? h : id;
                f1 = NZ_LN(nz_min)(f1, d2);
            }
        }
    }
    NZ_T edge = NZ_LN(nz_sqrt)(f2) - NZ_LN(nz_sqrt)(f1);
    NZ_T groove = NZ_LN(nz_smoothstep)((NZ_T)(0.0f), (NZ_T)(groove_w), edge);  // 0 on edges
    NZ_T rough = roughness * NZ_LN(nz_grad)(x * 12.0f, y * 12.0f, z * 12.0f, seed + 91u);
    NZ_T cell_h = NZ_LN(nz_u01)(NZ_LN(nz_mix)(id));          // per-cell height
    f->groove = groove; f->id = id; f->rough = rough;
    return groove * (0.04f + 0.03f * cell_h) + 0.004f * rough;
}

NZ_INLINE void NZ_LN(voronoi_lanes)(NZ_T px, NZ_T py, NZ_T pz, NZ_T nx, NZ_T ny, NZ_T nz,
                                    MT_PRM_DECL, NZ_LN(Material_lanes)* m)
{
    NZ_T scale = MT_PRM(VORONOI_SCALE), jitter = MT_PRM(VORONOI_JITTER);
    NZ_T groove_w = MT_PRM(VORONOI_GROOVE), bump = MT_PRM(VORONOI_BUMP);
    NZ_T variation = MT_PRM(VORONOI_VARIATION), roughness = MT_PRM(VORONOI_ROUGHNESS), ks = MT_PRM(VORONOI_KS);
    NZ_TU seed = MT_SEED(VORONOI_SEED);
    NZ_T x = px * scale, y = py * scale, z = pz * scale;

    NZ_LN(VoronoiFields) f, fd;
    NZ_T h0 = NZ_LN(voronoi_height)(x, y, z, jitter, groove_w, roughness, seed, &f);
    NZ_T hx = NZ_LN(voronoi_height)(x + MT_EPS, y, z, jitter, groove_w, roughness, seed, &fd);
    NZ_T hy = NZ_LN(voronoi_height)(x, y + MT_EPS, z, jitter, groove_w, roughness, seed, &fd);
    NZ_T hz = NZ_LN(voronoi_height)(x, y, z + MT_EPS, jitter, groove_w, roughness, seed, &fd);

    NZ_TU hc = NZ_LN(nz_mix)(f.id ^ 0x27d4eb2fu);
    NZ_T r1 = NZ_LN(nz_u01)(hc), r2 = NZ_LN(nz_u01)(NZ_LN(nz_mix)(hc));
    NZ_T t = 0.5f + variation * (r1 - 0.5f);
    NZ_T k = (0.75f + variation * (0.5f * r2 - 0.25f)) * (0.9f + 0.25f * f.rough);
    NZ_T cr = NZ_LN(mt_mix)(0.08f, 0.88f, t) * k;
    NZ_T cg = NZ_LN(mt_mix)(0.42f, 0.66f, t) * k;
    NZ_T cb = NZ_LN(mt_mix)(0.48f, 0.20f, t) * k;
    NZ_LN(mt_finish)(m, NZ_LN(mt_mix)(0.07f, cr, f.groove), NZ_LN(mt_mix)(0.05f, cg, f.groove),
                     NZ_LN(mt_mix)(0.04f, cb, f.groove), nx, ny, nz, h0, hx, hy, hz, bump);
    m->ks = ks * (0.2f + 0.8f * f.groove);
    m->shininess = 48.0f;
}

// }}}


// {{{ lighting (dynamic layer)

// c = ambient * albedo + light_color * (albedo * max(n.l, 0) + ks * max(n.h, 0)^shininess),
// the specular term only where n.l > 0, clamped to [0, 1]; l, v, h: unit vectors to the
// light, to the eye, and halfway.  (nwx, nwy, nwz): the bumped normal carried to world space
// by the caller (unit); (px, py, pz) and the float3s: world space.
NZ_INLINE void NZ_LN(lighting_lanes)(const NZ_LN(Material_lanes)* m, NZ_T nwx, NZ_T nwy,
                                     NZ_T nwz, NZ_T px, NZ_T py, NZ_T pz, float3 eye,
                                     float3 light_pos, float3 light_color, float ambient,
                                     NZ_T* r, NZ_T* g, NZ_T* b)
{
    NZ_T lx = light_pos.x - px, ly = light_pos.y - py, lz = light_pos.z - pz;
    NZ_T rl = NZ_LN(nz_rsqrt)(lx * lx + ly * ly + lz * lz);
    lx = lx * rl; ly = ly * rl; lz = lz * rl;
    NZ_T vx = eye.x - px, vy = eye.y - py, vz = eye.z - pz;
    NZ_T rv = NZ_LN(nz_rsqrt)(vx * vx + vy * vy + vz * vz);
    vx = vx * rv; vy = vy * rv; vz = vz * rv;
    NZ_T hx = lx + vx, hy = ly + vy, hz = lz + vz;
    NZ_T rh = NZ_LN(nz_rsqrt)(hx * hx + hy * hy + hz * hz);
    hx = hx * rh; hy = hy * rh; hz = hz * rh;
    NZ_T ndl = nwx * lx + nwy * ly + nwz * lz;
    NZ_T ndh = nwx * hx + nwy * hy + nwz * hz;
    NZ_T spec = ndl > 0.0f ? m->ks * NZ_LN(nz_pow)(ndh, m->shininess) : (NZ_T)(0.0f);
    NZ_T diff = NZ_LN(nz_max)(ndl, (NZ_T)(0.0f));
    *r = NZ_LN(nz_clamp01)(m->ar * ambient + light_color.x * (m->ar * diff + spec));
    *g = NZ_LN(nz_clamp01)(m->ag * ambient + light_color.y * (m->ag * diff + spec));
    *b = NZ_LN(nz_clamp01)(m->ab * ambient + light_color.z * (m->ab * diff + spec));
}

// }}}

#endif // MT_GENERIC_BODY
