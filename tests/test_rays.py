"""Pass "rays" (shaders/rays.cl): Philox4x32-10 against Random123's known answers, the kernel's rays
against the NumPy reference, and the jitter it draws held to the Gaussian of SPEC §6.4 (σ = 0.2575)."""

from __future__ import annotations

import warnings

import numpy as np
import pyopencl as cl
import pytest
from reference import rays as ref
from scipy import stats

from conftest import cast_host, renderer
from workbench.engine import rng
from workbench.engine.alpha_table import PHI, SIGMA_JITTER
from workbench.gpu.context import SHADER_DIR

# Random123 kat_vectors, "philox4x32 10": (counter, key) -> output.
KAT = [
    ((0, 0, 0, 0), (0, 0), (0x6627E8D5, 0xE169C58D, 0xBC57AC4C, 0x9B00DBD8)),
    ((0xFFFFFFFF,) * 4, (0xFFFFFFFF,) * 2, (0x408F276D, 0x41C83B0E, 0xA20BC7C6, 0x6D5451FD)),
    ((0x243F6A88, 0x85A308D3, 0x13198A2E, 0x03707344), (0xA4093822, 0x299F31D0),
     (0xD16CFE09, 0x94FDCCEB, 0x5001E420, 0x24126EA1)),
]


@pytest.mark.parametrize("ctr,key,want", KAT)
def test_reference_philox_matches_known_answers(ctr, key, want):
    got = ref.philox4x32_10(np.array(ctr, np.uint32)[:, None], key)[:, 0]
    assert [int(x) for x in got] == list(want)


def _jitter_of(r, t, rays):
    """The screen offsets from each pixel's center that the rays (n, 6) pass through at frame t."""
    w2c, eye = r.scene.view(t)
    k = r.scene.intrinsics(r.width, r.height)
    np.testing.assert_allclose(rays[:, :3], np.broadcast_to(eye, (len(rays), 3)), rtol=0, atol=1e-6)
    d = rays[:, 3:].astype(np.float64) @ w2c[:3, :3].T  # = [a, b, 1]
    x = d[:, 0] / d[:, 2] * k[0, 0] + k[0, 2]
    y = d[:, 1] / d[:, 2] * k[1, 1] + k[1, 2]
    return np.stack([x, y], -1)


@pytest.mark.parametrize("size", [(37, 23), (64, 48)])  # 37×23: a partial last group of 8 rays
def test_frame_rays_match_reference(cl_gpu, brick_pan, size):
    """On every device and LANES (conftest.cl_gpu)."""
    r = renderer(brick_pan, size, cl_gpu)
    w, h = size
    key = rng.philox_key(11, "amortized")
    w2c, eye = brick_pan.view(5)
    kmat = brick_pan.intrinsics(w, h)
    for quad in range(4):
        got = r.jittered_rays(5, key, SIGMA_JITTER, quad=quad)
        want = ref.rays(np.arange(w * h) * 4 + quad, w, 5, key, SIGMA_JITTER, w2c, eye, kmat)
        assert got.shape == (w * h, 6) and got.dtype == np.float32
        np.testing.assert_allclose(got, want, rtol=0, atol=2e-6)


def test_listed_rays_match_reference(cl_gpu, brick_pan):
    """On every device and LANES (conftest.cl_gpu)."""
    gpu = cl_gpu
    w, h = 37, 23
    r = renderer(brick_pan, (w, h), gpu)
    key = rng.philox_key(3, "amortized-extra")
    items = np.random.default_rng(0).integers(0, w * h * 4, 29).astype(np.int32)
    got = r.jittered_rays(2, key, SIGMA_JITTER, items=gpu.to_device(items))
    w2c, eye = brick_pan.view(2)
    want = ref.rays(items, w, 2, key, SIGMA_JITTER, w2c, eye, brick_pan.intrinsics(w, h))
    np.testing.assert_allclose(got, want, rtol=0, atol=2e-6)
    # A ray's jitter is a function of (key, t, pixel, k) only: listing it alone gives the same ray.
    one = r.jittered_rays(2, key, SIGMA_JITTER, items=gpu.to_device(items[7:8]))
    np.testing.assert_array_equal(one[0], got[7])
    assert r.jittered_rays(2, key, SIGMA_JITTER, items=gpu.to_device(np.zeros(0, np.int32))).shape == (0, 6)


def test_ray_buffer_is_made_once_per_store(gpu, brick_pan):
    """The rays' USE_HOST_PTR buffer is made with the ray store and reused frame to frame (made again
    only when the store grows); what a call returns is that call's rays bit for bit, as a fresh
    renderer draws them: frame mode after list mode, fewer rays after more, a grown store."""
    w, h = 37, 23
    r = renderer(brick_pan, (w, h), gpu)
    key = rng.philox_key(11, "amortized")
    items = np.random.default_rng(5).integers(0, w * h * 4, 3 * w * h).astype(np.int32)

    def fresh(t, **kw):
        return renderer(brick_pan, (w, h), gpu).jittered_rays(t, key, SIGMA_JITTER, **kw)

    a = r.jittered_rays(4, key, SIGMA_JITTER, quad=1)
    buf = r._ray_buffer
    assert buf is not None and buf.size == w * h * 24 and buf.hostbuf is r._ray_store
    b = r.jittered_rays(5, key, SIGMA_JITTER, quad=2)
    few = r.jittered_rays(5, key, SIGMA_JITTER, items=gpu.to_device(items[:40]))
    assert r._ray_buffer is buf, "the buffer is made once per store"
    assert np.array_equal(a, fresh(4, quad=1)) and np.array_equal(b, fresh(5, quad=2))
    assert np.array_equal(few, fresh(5, items=gpu.to_device(items[:40])))
    assert not np.array_equal(a, b)
    many = r.jittered_rays(6, key, SIGMA_JITTER, items=gpu.to_device(items))  # 3 rays per pixel: the store grows
    assert r._ray_buffer is not buf and r._ray_buffer.size == len(items) * 24
    assert np.array_equal(many, fresh(6, items=gpu.to_device(items)))
    grown = r._ray_buffer
    assert np.array_equal(r.jittered_rays(4, key, SIGMA_JITTER, quad=1), a) and r._ray_buffer is grown
    gpu.take_timings()


def test_cast_jittered_hits_where_its_rays_go(gpu, brick_pan):
    """The surfaces cast_jittered returns are the host cast's at the reference's positions."""
    w, h = 48, 32
    r = renderer(brick_pan, (w, h), gpu)
    key = rng.philox_key(0, "amortized")
    surf = r.cast_jittered(4, key, SIGMA_JITTER, quad=3)
    pos = ref.positions(np.arange(w * h) * 4 + 3, w, 4, key, SIGMA_JITTER).astype(np.float32)
    p, n = cast_host(r, 4, pos)
    np.testing.assert_allclose(surf.p_obj.get(), p, rtol=0, atol=1e-4)
    np.testing.assert_allclose(surf.n_obj.get()[:, 3], n[:, 3], rtol=1e-5)


def test_jitter_is_gaussian_and_independent(gpu, brick_pan):
    """Mean 0, σ = 0.2575 per axis, normal by KS, and uncorrelated between axes, frames, quadrants and
    streams (each |r| < 4/sqrt(n), n = 49 152 pixels)."""
    w, h = 256, 192
    r = renderer(brick_pan, (w, h), gpu)
    n = w * h
    key = rng.philox_key(0, "amortized")
    phi = np.asarray(PHI, np.float64)  # SPEC §11's quadrant offsets
    ys, xs = np.divmod(np.arange(n), w)
    centers = np.stack([xs + 0.5, ys + 0.5], -1)

    def g(t, quad, k=key):
        return _jitter_of(r, t, r.jittered_rays(t, k, SIGMA_JITTER, quad=quad)) - centers - phi[quad]

    a = g(6, 1)
    se = SIGMA_JITTER / np.sqrt(n)
    assert np.all(np.abs(a.mean(axis=0)) < 4 * se), a.mean(axis=0)
    np.testing.assert_allclose(a.std(axis=0), SIGMA_JITTER, rtol=0.015)
    for axis in range(2):
        assert stats.kstest(a[:, axis] / SIGMA_JITTER, "norm").pvalue > 1e-3
    lim = 4 / np.sqrt(n)
    others = {"axes": a[:, ::-1], "frame": g(7, 1), "quadrant": g(6, 2),
              "stream": g(6, 1, rng.philox_key(0, "amortized-extra")), "seed": g(6, 1, rng.philox_key(1, "amortized"))}
    for what, b in others.items():
        for axis in range(2):
            c = np.corrcoef(a[:, axis], b[:, axis])[0, 1]
            assert abs(c) < lim, (what, axis, c)
    # Tails as a Gaussian's: |g_x| > 3σ for 0.27 % of samples (within 5 standard errors).
    p3 = np.mean(np.abs(a[:, 0]) > 3 * SIGMA_JITTER)
    assert abs(p3 - 0.0027) < 5 * np.sqrt(0.0027 / n), p3


MATH_PROBE = r"""
#include "rays.cl"
// Box–Muller's inline ln and sincos (rays.cl ln_unit, sincos_turn24) for 24-bit words w, u = (w + 1) / 2^24.
__kernel void probe_math(__global const uint* r_w, int n, __global float* rw_ln, __global float* rw_sin,
                         __global float* rw_cos) {
    int j0 = get_global_id(0) * LANES;
    UL w;
#pragma unroll
    for (int l = 0; l < LANES; ++l) w.s[l] = r_w[min(j0 + l, n - 1)];
    const float inv24 = 1.0f / 16777216.0f;
    FL ln, s, c;
    ln.v = ln_unit(convert_floatL(w.v) * inv24 + inv24);
    s.v = sincos_turn24(w.v, &c.v);
#pragma unroll
    for (int l = 0; l < LANES; ++l) {
        if (j0 + l >= n) continue;
        rw_ln[j0 + l] = ln.s[l]; rw_sin[j0 + l] = s.s[l]; rw_cos[j0 + l] = c.s[l];
    }
}
"""


def test_inline_ln_and_sincos_match_float64(cl_gpu, brick_pan):
    """rays.cl's inline ln (relative error under 3e-7) and sin/cos of 2π w / 2^24 (absolute under 2e-7)
    against float64, over every 37th 24-bit word and the quadrants' edges; on every device and LANES."""
    r = renderer(brick_pan, (8, 8), cl_gpu)
    opts = ([f"-I{SHADER_DIR}"] + [f"-D{k}={v}" for k, v in r.defines.items()] + [f"-DLANES={cl_gpu.lanes}"]
            + cl_gpu.build_options)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        prg = cl.Program(cl_gpu.ctx, MATH_PROBE).build(options=opts)
    edges = np.array([q * 2**21 + d for q in range(9) for d in (-1, 0, 1)])
    w = np.unique(np.concatenate([np.arange(0, 2**24, 37), edges, [2**24 - 1]]).clip(0, 2**24 - 1)).astype(np.uint32)
    n = len(w)
    out = [cl_gpu.empty((n,), np.float32) for _ in range(3)]
    prg.probe_math(cl_gpu.queue, (-(-n // cl_gpu.lanes),), None, cl_gpu.to_device(w).data, np.int32(n),
                   *[o.data for o in out])
    ln, s, c = (o.get().astype(np.float64) for o in out)
    u = (w.astype(np.float64) + 1.0) / 2**24
    want = np.log(u)
    rel = np.abs(ln - want) / np.maximum(np.abs(want), 1e-30)
    assert rel[w < 2**24 - 1].max() < 3e-7 and ln[w == 2**24 - 1][0] == 0.0, rel.max()
    theta = 2 * np.pi * w.astype(np.float64) / 2**24
    assert np.abs(s - np.sin(theta)).max() < 2e-7 and np.abs(c - np.cos(theta)).max() < 2e-7
