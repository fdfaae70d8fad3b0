"""The procedural materials (shaders/noise.cl, shaders/materials.cl) against their NumPy reference.

A small harness kernel of this file's own evaluates a material's static layer and lighting for
arrays of points, normals and parameter blocks, through the one-sample API and through the
eight-lane (_x8) API. Checked:

- kernel == NumPy reference (tests/reference/materials.py) on a few thousand random points per
  material, for the default parameters and for per-point random ones. Tolerance: 1e-6 absolute
  on every output. The kernels use only correctly rounded IEEE float operations (no built-ins,
  no native_ functions, contraction off) in the reference's order, so they agree bit for bit
  (measured: 0 differing values); 1e-6 (~8 ulp at 1.0) only absorbs a last-bit rounding
  difference another compiler might introduce. Mutations tried (a height constant off by 2 %,
  one octave less, pow off by 1e-4 relative, a lost tangent projection) all fail the tests.
- determinism: two launches give identical bits; the one-sample and 8-lane forms agree.
- aliasing would be visible: at the default scale seen at 512x384 (64 px per unit), point
  samples differ clearly from 16x supersampled pixels, and neighbouring pixels differ a lot;
  the same material magnified 16x does not (control: the measure can fail).
- bumped normals are unit, in the geometric normal's hemisphere, and bump = 0 keeps n.
- lighting against hand-computed values, and noise statistics.
"""

from __future__ import annotations

import pathlib
import re

import numpy as np
import pyopencl as cl
import pytest
from reference import materials as ref

from workbench.core.materials import material_defines
from workbench.gpu.context import exactness_options

SHADERS = pathlib.Path(__file__).resolve().parents[1] / "shaders"

# The parameter tables of shaders/materials.cl.
DEFAULTS = {
    "brick": [10, 0.5, 0.08, 0.3, 1, 0, 1, 0.25],
    "marble_checker": [1, 2, 3, 1, 0, 0.02, 0.85, 0.6],
    "wood": [6, 0.5, 24, 1, 0, 1, 0.4, 0.3],
    "voronoi": [6, 0.9, 0.12, 1, 0, 1, 0.5, 0.5],
}
KIND = {name: i for i, name in enumerate(ref.MATERIALS)}
EYE, LIGHT, LIGHT_COLOR, AMBIENT = (0.5, -1.0, 12.0), (-3.0, 4.0, 6.0), (1.0, 0.9, 0.8), 0.25
TOL = 1e-6
LOCAL = 8  # work-group size of every launch

HARNESS = r"""
#include "materials.cl"

// Per point i: object-space p, n (3 floats each), kind[i], parameter block prm + 8 * obj[i];
// writes albedo, normal, ks, shininess, lit colour (11 floats).  Object = world space.
// scene: eye (3), light position (3), light colour (3), ambient.

__kernel void eval_one(__global const float* P, __global const float* N, __global const int* kind,
                       __global const int* obj, __global const float* prm,
                       __global const float* scene, __global float* out)
{
    int i = get_global_id(0);
    float3 p = (float3)(P[3 * i], P[3 * i + 1], P[3 * i + 2]);
    float3 n = (float3)(N[3 * i], N[3 * i + 1], N[3 * i + 2]);
    Material m;
    material_static(kind[i], p, n, prm + 8 * obj[i], &m);
    float3 c = lighting(m, m.normal, p, (float3)(scene[0], scene[1], scene[2]),
                        (float3)(scene[3], scene[4], scene[5]),
                        (float3)(scene[6], scene[7], scene[8]), scene[9]);
    __global float* o = out + 11 * i;
    o[0] = m.albedo.x; o[1] = m.albedo.y; o[2] = m.albedo.z;
    o[3] = m.normal.x; o[4] = m.normal.y; o[5] = m.normal.z;
    o[6] = m.ks; o[7] = m.shininess;
    o[8] = c.x; o[9] = c.y; o[10] = c.z;
}

// The same, 8 consecutive points per work-item (count a multiple of 8).
__kernel void eval_x8(__global const float* P, __global const float* N, __global const int* kind,
                      __global const int* obj, __global const float* prm,
                      __global const float* scene, __global float* out)
{
    int i0 = 8 * get_global_id(0);
    float8 px, py, pz, nx, ny, nz;
    int8 k, off;
    for (int l = 0; l < 8; ++l) {
        int i = i0 + l;
        px[l] = P[3 * i]; py[l] = P[3 * i + 1]; pz[l] = P[3 * i + 2];
        nx[l] = N[3 * i]; ny[l] = N[3 * i + 1]; nz[l] = N[3 * i + 2];
        k[l] = kind[i]; off[l] = 8 * obj[i];
    }
    Material_x8 m;
    material_static_x8(k, px, py, pz, nx, ny, nz, prm, off, &m);
    float8 r, g, b;
    lighting_x8(&m, m.nx, m.ny, m.nz, px, py, pz, (float3)(scene[0], scene[1], scene[2]),
                (float3)(scene[3], scene[4], scene[5]), (float3)(scene[6], scene[7], scene[8]),
                scene[9], &r, &g, &b);
    for (int l = 0; l < 8; ++l) {
        __global float* o = out + 11 * (i0 + l);
        o[0] = m.ar[l]; o[1] = m.ag[l]; o[2] = m.ab[l];
        o[3] = m.nx[l]; o[4] = m.ny[l]; o[5] = m.nz[l];
        o[6] = m.ks[l]; o[7] = m.shininess[l];
        o[8] = r[l]; o[9] = g[l]; o[10] = b[l];
    }
}

// Noise at points: grad, value, fbm (4 octaves), turb (4 octaves), one-lane and 8-lane.
__kernel void noise_one(__global const float* P, uint seed, __global float* out)
{
    int i = get_global_id(0);
    float x = P[3 * i], y = P[3 * i + 1], z = P[3 * i + 2];
    out[4 * i] = nz_grad(x, y, z, seed);
    out[4 * i + 1] = nz_value(x, y, z, seed);
    out[4 * i + 2] = nz_fbm(x, y, z, 4, seed);
    out[4 * i + 3] = nz_turb(x, y, z, 4, seed);
}

__kernel void noise_x8(__global const float* P, uint seed, __global float* out)
{
    int i0 = 8 * get_global_id(0);
    float8 x, y, z;
    for (int l = 0; l < 8; ++l) { x[l] = P[3 * (i0 + l)]; y[l] = P[3 * (i0 + l) + 1]; z[l] = P[3 * (i0 + l) + 2]; }
    float8 r[4] = {nz_grad_x8(x, y, z, seed), nz_value_x8(x, y, z, seed),
                   nz_fbm_x8(x, y, z, 4, seed), nz_turb_x8(x, y, z, 4, seed)};
    for (int l = 0; l < 8; ++l)
        for (int c = 0; c < 4; ++c) out[4 * (i0 + l) + c] = r[c][l];
}

// lighting() alone, for a given material record.
__kernel void light_only(__global const float* rec, __global const float* scene, __global float* out)
{
    int i = get_global_id(0);
    __global const float* a = rec + 14 * i;   // albedo 3, normal 3, ks, shininess, pos 3, n_world 3
    Material m;
    m.albedo = (float3)(a[0], a[1], a[2]); m.normal = (float3)(a[3], a[4], a[5]);
    m.ks = a[6]; m.shininess = a[7];
    float3 c = lighting(m, (float3)(a[11], a[12], a[13]), (float3)(a[8], a[9], a[10]),
                        (float3)(scene[0], scene[1], scene[2]), (float3)(scene[3], scene[4], scene[5]),
                        (float3)(scene[6], scene[7], scene[8]), scene[9]);
    out[3 * i] = c.x; out[3 * i + 1] = c.y; out[3 * i + 2] = c.z;
}
"""


# {{{ harness


class Harness:
    def __init__(self, ctx: cl.Context):
        self.ctx = ctx
        self.queue = cl.CommandQueue(ctx)
        # Built as gpu/context.py builds every program: IEEE division and sqrt where the device has them.
        layout = [f"-D{k}={v}" for k, v in material_defines().items()]  # ids and slots: materials.py
        prg = cl.Program(ctx, HARNESS).build(options=["-I", str(SHADERS), *layout, *exactness_options(ctx.devices[0])])
        self.k = {name: cl.Kernel(prg, name) for name in ("eval_one", "eval_x8", "noise_one", "noise_x8", "light_only")}
        self.scene = self.buf(np.array([*EYE, *LIGHT, *LIGHT_COLOR, AMBIENT], np.float32))

    def buf(self, a: np.ndarray) -> cl.Buffer:
        return cl.Buffer(self.ctx, cl.mem_flags.READ_ONLY | cl.mem_flags.COPY_HOST_PTR, hostbuf=np.ascontiguousarray(a))

    def run(self, kernel: str, count: int, args: list, out_shape: tuple) -> np.ndarray:
        """Launch over count points (a multiple of LOCAL * 8) with a fixed local size: PoCL
        compiles a kernel again for every new local size."""
        assert count % (LOCAL * 8) == 0
        out = np.empty(out_shape, np.float32)
        d_out = cl.Buffer(self.ctx, cl.mem_flags.WRITE_ONLY, out.nbytes)
        per_item = 8 if kernel.endswith("_x8") else 1
        self.k[kernel](self.queue, (count // per_item,), (LOCAL,), *args, d_out)
        cl.enqueue_copy(self.queue, out, d_out)
        return out

    def evaluate(self, p, n, kind, obj, prm, lanes: str = "one") -> dict[str, np.ndarray]:
        """Static layer and lighting at p, n (N, 3); kind, obj (N,) int; prm (M, 8)."""
        count = len(p)
        padded = -(-count // (LOCAL * 8)) * (LOCAL * 8)

        def pad(a, dtype):
            a = np.asarray(a, dtype)
            return np.concatenate([a, np.repeat(a[-1:], padded - count, axis=0)])

        args = [self.buf(pad(p, np.float32)), self.buf(pad(n, np.float32)), self.buf(pad(kind, np.int32)),
                self.buf(pad(obj, np.int32)), self.buf(np.asarray(prm, np.float32).reshape(-1)), self.scene]
        o = self.run(f"eval_{lanes}", padded, args, (padded, 11))[:count]
        return dict(albedo=o[:, 0:3], normal=o[:, 3:6], ks=o[:, 6], shininess=o[:, 7], color=o[:, 8:11])

    def material(self, name, p, n, prm, lanes: str = "one") -> dict[str, np.ndarray]:
        count = len(p)
        return self.evaluate(p, n, np.full(count, KIND[name]), np.zeros(count), np.asarray(prm, np.float32)[None],
                             lanes)


def _devices() -> list:
    from workbench.gpu.context import GpuError, devices, usable

    try:
        return usable(devices())
    except GpuError:
        return []


def _device_id(info) -> str:
    return re.sub(r"[^A-Za-z0-9]+", "_", info.spec).strip("_").lower()


@pytest.fixture(scope="module", params=_devices(), ids=_device_id)
def harness(request) -> Harness:
    """The harness on every OpenCL device present (pyopencl's ctx_factory)."""
    return Harness(cl.Context([request.param.device]))


def reference(name, p, n, prm) -> dict[str, np.ndarray]:
    m = ref.material(name, p, n, prm)
    m["color"] = ref.lighting(m, m["normal"], p, EYE, LIGHT, LIGHT_COLOR, AMBIENT)
    return m


def random_points(rng, count):
    p = np.stack([rng.uniform(-4, 4, count), rng.uniform(-3, 3, count), rng.uniform(-0.5, 0.5, count)], -1)
    n = rng.normal(size=(count, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    return p.astype(np.float32), n.astype(np.float32)


def random_params(rng, name, count):
    """Valid random parameter blocks around the defaults (integer seeds, wood axis 0..2)."""
    d = np.array(DEFAULTS[name], np.float32)
    prm = d * rng.uniform(0.6, 1.5, (count, 8)).astype(np.float32)
    seed = 4 if name != "brick" else 5
    prm[:, seed] = rng.integers(-1000, 1000, count)
    if name == "wood":
        prm[:, 5] = rng.integers(0, 3, count)
    return prm


def assert_close(got: dict, want: dict, what: str):
    for key in ("albedo", "normal", "ks", "shininess", "color"):
        err = np.abs(got[key] - want[key])
        worst = np.unravel_index(np.argmax(err), err.shape)
        assert err.max() <= TOL, (f"{what}: {key} differs by {err.max():.3g} at {worst} "
                                  f"({got[key][worst]} vs {want[key][worst]})")


# }}}

# {{{ kernel == reference


@pytest.mark.parametrize("name", ref.MATERIALS)
def test_matches_reference_at_defaults(harness, name):
    p, n = random_points(np.random.default_rng(KIND[name]), 3000)
    want = reference(name, p, n, DEFAULTS[name])
    assert want["albedo"].std() > 0.05 and want["color"].std() > 0.05  # not a trivial comparison
    assert_close(harness.material(name, p, n, DEFAULTS[name]), want, f"{name} one-sample")
    assert_close(harness.material(name, p, n, DEFAULTS[name], "x8"), want, f"{name} x8")


@pytest.mark.parametrize("name", ref.MATERIALS)
def test_matches_reference_with_per_point_parameters(harness, name):
    rng = np.random.default_rng(10 + KIND[name])
    count = 2048
    p, n = random_points(rng, count)
    prm = random_params(rng, name, 16)
    obj = rng.integers(0, 16, count)  # lanes of one 8-group read different blocks
    want = reference(name, p, n, prm[obj])
    kind = np.full(count, KIND[name])
    for lanes in ("one", "x8"):
        assert_close(harness.evaluate(p, n, kind, obj, prm, lanes), want, f"{name} {lanes}")


def test_mixed_materials_in_one_group_of_eight(harness):
    rng = np.random.default_rng(20)
    count = 1024
    p, n = random_points(rng, count)
    kind = rng.integers(0, 4, count)
    prm = np.array([DEFAULTS[name] for name in ref.MATERIALS], np.float32)
    got = harness.evaluate(p, n, kind, kind, prm, "x8")
    for name, k in KIND.items():
        sel = kind == k
        assert_close({key: v[sel] for key, v in got.items()}, reference(name, p[sel], n[sel], prm[k]), f"mixed {name}")


def test_noise_matches_reference(harness):
    rng = np.random.default_rng(30)
    p = rng.uniform(-50, 50, (4096, 3)).astype(np.float32)
    x, y, z = p[:, 0].copy(), p[:, 1].copy(), p[:, 2].copy()
    want = np.stack([ref.grad(x, y, z, 7), ref.value(x, y, z, 7), ref.fbm(x, y, z, 4, 7), ref.turb(x, y, z, 4, 7)], -1)
    for lanes in ("one", "x8"):
        got = harness.run(f"noise_{lanes}", len(p), [harness.buf(p), np.uint32(7)], (len(p), 4))
        np.testing.assert_allclose(got, want, rtol=0, atol=TOL, err_msg=lanes)


# }}}

# {{{ determinism


def test_two_runs_are_bit_identical(harness):
    p, n = random_points(np.random.default_rng(40), 2048)
    kind = np.arange(2048) % 4
    prm = np.array([DEFAULTS[name] for name in ref.MATERIALS], np.float32)
    runs = [harness.evaluate(p, n, kind, kind, prm, lanes) for lanes in ("one", "one", "x8")]
    for key in runs[0]:
        assert runs[0][key].tobytes() == runs[1][key].tobytes(), key
        assert runs[0][key].tobytes() == runs[2][key].tobytes(), f"{key}: one-sample vs x8"


def test_seed_changes_the_pattern(harness):
    p, n = random_points(np.random.default_rng(41), 1024)
    for name in ref.MATERIALS:
        prm = np.array(DEFAULTS[name], np.float32)
        other = prm.copy()
        other[5 if name == "brick" else 4] = 17
        a, b = harness.material(name, p, n, prm)["albedo"], harness.material(name, p, n, other)["albedo"]
        assert np.abs(a - b).mean() > 0.02, name


# }}}

def test_brick_layout_is_a_running_bond(harness):
    """Brick faces are red at brick centres and grey mortar on the joints, odd rows shifted by half."""
    scale, aspect = 10.0, 0.5
    rows = np.arange(-6, 6)
    cols = np.arange(-8, 8)
    c, r = np.meshgrid(cols, rows)
    u = c + 0.5 + 0.5 * (r % 2)  # brick centres in brick units, shifted on odd rows
    centres = np.stack([u / scale, (r + 0.5) * aspect / scale, 0 * u], -1).reshape(-1, 3)
    joints = np.stack([(u + 0.5) / scale, (r + 0.5) * aspect / scale, 0 * u], -1).reshape(-1, 3)  # head joints
    n = np.tile(np.float32([0, 0, 1]), (len(centres), 1))
    prm = np.array(DEFAULTS["brick"], np.float32)
    prm[3] = 0  # no pits
    face = harness.material("brick", centres.astype(np.float32), n, prm)["albedo"]
    mortar = harness.material("brick", joints.astype(np.float32), n, prm)["albedo"]
    assert (face[:, 0] > 1.4 * face[:, 2]).all(), "brick faces are red"
    assert (np.abs(mortar[:, 0] - mortar[:, 2]) < 0.1).all(), "joints are grey mortar"
    # Bricks differ in colour (random per brick), mortar much less.
    assert face[:, 0].std() > 2 * mortar[:, 0].std()


# {{{ high frequency: aliasing is visible without antialiasing


def pixel_grid(width=64, height=48, offset=(0.5, 0.5)):
    """Points of a z = 0 wall seen at 64 px per unit (an 8 x 6 wall at 512 x 384)."""
    ys, xs = np.mgrid[0:height, 0:width]
    x = -1.3 + (xs + offset[0]) / 64.0
    y = 0.7 - (ys + offset[1]) / 64.0
    return np.stack([x, y, np.zeros_like(x)], -1).reshape(-1, 3).astype(np.float32)


def aliasing(harness, name, prm):
    """(mean |point sample - 4x4 supersampled pixel|, mean |neighbour difference|) of the lit colour."""
    n = np.tile(np.float32([0, 0, 1]), (64 * 48, 1))
    point = harness.material(name, pixel_grid(), n, prm, "x8")["color"]
    offsets = (np.arange(4) + 0.5) / 4
    grid = np.concatenate([pixel_grid(offset=(ox, oy)) for oy in offsets for ox in offsets])
    ss = harness.material(name, grid, np.tile(n, (16, 1)), prm, "x8")["color"].reshape(16, -1, 3).mean(0)
    neighbour = np.abs(np.diff(point.reshape(48, 64, 3), axis=1)).mean()
    return np.abs(point - ss).mean(), neighbour


# Measured at the defaults (alias / neighbour): brick 0.094 / 0.126, marble 0.015 / 0.062,
# wood 0.023 / 0.083, voronoi 0.025 / 0.095; magnified 16x: at most 0.011 / 0.041.
MIN_ALIAS = {"brick": 0.06, "marble_checker": 0.01, "wood": 0.015, "voronoi": 0.015}


@pytest.mark.parametrize("name", ref.MATERIALS)
def test_point_sampling_aliases_at_default_scale(harness, name):
    prm = np.array(DEFAULTS[name], np.float32)
    alias, neighbour = aliasing(harness, name, prm)
    assert alias > MIN_ALIAS[name], f"{name}: point vs 16x supersampled differs by only {alias:.4f}"
    assert neighbour > 0.04, f"{name}: neighbouring pixels differ by only {neighbour:.4f}"
    # Control: 16x magnified, the same measure is small, so the check above can fail.
    big = prm.copy()
    big[0] /= 16
    alias_big, _ = aliasing(harness, name, big)
    assert alias_big < alias / 4, f"{name}: magnified {alias_big:.4f} vs {alias:.4f}"


# }}}

# {{{ normals


@pytest.mark.parametrize("name", ref.MATERIALS)
def test_bumped_normals_are_unit_and_in_the_hemisphere(harness, name):
    rng = np.random.default_rng(50 + KIND[name])
    p, n = random_points(rng, 4096)
    for bump in (1.0, 4.0):
        prm = np.array(DEFAULTS[name], np.float32)
        prm[4 if name == "brick" else 3] = bump
        got = harness.material(name, p, n, prm, "x8")["normal"]
        length = np.linalg.norm(got, axis=1)
        assert np.abs(length - 1).max() < 1e-5, f"{name}: |n'| - 1 up to {np.abs(length - 1).max():.2g}"
        cos = (got * n).sum(1)
        assert cos.min() > 0, f"{name} bump {bump}: n'.n = {cos.min():.3g}"
        # The bump does something: most normals tilt by more than half a degree.
        assert (cos < np.cos(np.radians(0.5))).mean() > 0.5, f"{name} bump {bump}: normals barely tilt"
    flat = np.array(DEFAULTS[name], np.float32)
    flat[4 if name == "brick" else 3] = 0
    got = harness.material(name, p, n, flat)["normal"]
    assert np.abs(got - n).max() < 2e-6, f"{name}: bump 0 must keep n"


# }}}

# {{{ lighting and noise


def test_lighting_matches_hand_computed_values(harness):
    # albedo, normal, ks, shininess, position, world normal
    up = [0, 0, 1]
    rec = np.array([
        [0.3, 0.4, 0.5, *up, 0.2, 24, 0, 0, 0, *up],     # eye and light straight above: n.l = n.h = 1
        [0.3, 0.4, 0.5, *up, 0.2, 24, 0, 0, 0, 0, 0, -1],  # facing away from the light: ambient only
        [1.0, 1.0, 1.0, *up, 1.0, 8, 0, 0, 0, *up],      # r and g saturate: clamped to 1
    ], np.float32)
    rec = np.concatenate([rec, np.repeat(rec[-1:], 64 - len(rec), axis=0)])
    scene = harness.buf(np.array([0, 0, 5, 0, 0, 3, 1, 0.5, 0.25, 0.1], np.float32))
    got = harness.run("light_only", len(rec), [harness.buf(rec), scene], (len(rec), 3))
    a, lc = np.array([0.3, 0.4, 0.5]), np.array([1, 0.5, 0.25])
    np.testing.assert_allclose(got[0], 0.1 * a + lc * (a + 0.2), atol=2e-6)
    np.testing.assert_allclose(got[1], 0.1 * a, atol=2e-6)
    np.testing.assert_allclose(got[2], [1, 1, 0.1 + 0.25 * 2], atol=2e-6)


def test_polynomial_pow_and_rsqrt_are_accurate():
    x = np.linspace(1e-3, 1, 5000, dtype=np.float32)
    for s in (1, 8, 24, 48, 80):
        want = x.astype(np.float64) ** s
        got = ref.power(x, np.full_like(x, s))
        assert np.abs(got - want).max() < 1e-4 * max(1, want.max()), s
    v = np.geomspace(1e-6, 1e6, 5000).astype(np.float32)
    assert np.abs(ref.rsqrt(v) * np.sqrt(v.astype(np.float64)) - 1).max() < 1e-6


def test_noise_statistics():
    rng = np.random.default_rng(60)
    x, y, z = (rng.uniform(-100, 100, 20000).astype(np.float32) for _ in range(3))
    g = ref.grad(x, y, z, 3)
    assert abs(g.mean()) < 0.02 and 0.22 < g.std() < 0.36 and np.abs(g).max() < 1.3
    v = ref.value(x, y, z, 3)
    assert abs(v.mean()) < 0.03 and v.min() >= -1 and v.max() < 1
    f = ref.fbm(x, y, z, 5, 3)
    assert np.abs(f).max() < 1
    t = ref.turb(x, y, z, 5, 3)
    assert t.min() >= 0 and t.max() < 1 and 0.15 < t.mean() < 0.35
    assert np.abs(ref.grad(x, y, z, 4) - g).mean() > 0.1  # seeds give independent noises
    # Lattice points are zeros of gradient noise, and the octave shift keeps fbm off them.
    ints = np.round(x).astype(np.float32)
    assert np.abs(ref.grad(ints, ints, ints, 3)).max() == 0
    assert np.abs(ref.fbm(ints, ints, ints, 4, 3)).mean() > 0.01


# }}}
