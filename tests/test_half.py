"""common/half.cl: the half <-> float conversions the kernels use instead of vload_half/vstore_half
(library calls on PoCL), on every device and LANES: every one of the 65536 half bit patterns to
float (gather.cl's texel reads: the integer form, or F16C's vcvtph2ps where PoCL targets it), and
floats to half with round to nearest even (update.cl, resolve.cl: the selects form, or F16C's
vcvtps2ph at LANES 8 where PoCL targets it), against NumPy."""

from __future__ import annotations

import warnings

import numpy as np
import pyopencl as cl
import pyopencl.array as cla

from workbench.gpu.context import SHADER_DIR

SOURCE = r"""
#include "common/lanes.cl"
#include "common/half.cl"

// n texels (4 halves each), LANES per work-item, through texel_planesL: out[4 i + c] = channel c.
__kernel void planes(__global const ulong* t, __global float* out, int n) {
    int i = get_global_id(0) * LANES;
    if (i >= n) return;
    ULL u;
#pragma unroll
    for (int j = 0; j < LANES; ++j) u.s[j] = t[i + j];
    floatL v[4];
    texel_planesL(u.v, v);
#pragma unroll
    for (int c = 0; c < 4; ++c) {
        FL f;
        f.v = v[c];
#pragma unroll
        for (int j = 0; j < LANES; ++j) out[4 * (i + j) + c] = f.s[j];
    }
}

__kernel void one(__global const ulong* t, __global float4* out, int n) {
    int i = get_global_id(0);
    if (i < n) out[i] = texel_float4(t[i]);
}

__kernel void to_half(__global const float* f, __global ushort* h, int n) {
    int i = get_global_id(0) * LANES;
    if (i >= n) return;
    FL x;
    UL y;
#pragma unroll
    for (int j = 0; j < LANES; ++j) x.s[j] = f[i + j];
    y.v = float_to_halfL(x.v);
#pragma unroll
    for (int j = 0; j < LANES; ++j) h[i + j] = (ushort)y.s[j];
}

__kernel void to_half1(__global const float* f, __global ushort* h, int n) {
    int i = get_global_id(0);
    if (i < n) h[i] = (ushort)float_to_half(f[i]);
}
"""


def _program(gpu) -> cl.Program:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        opts = [f"-I{SHADER_DIR}", f"-DLANES={gpu.lanes}"] + gpu.build_options
        return cl.Program(gpu.ctx, SOURCE).build(options=opts)


def _same(got: np.ndarray, want: np.ndarray) -> np.ndarray:
    """Bit for bit, NaN for NaN (a signalling NaN may come back quiet)."""
    return (got.view(np.uint32) == want.view(np.uint32)) | (np.isnan(got) & np.isnan(want))


def test_every_half_converts_exactly(cl_gpu):
    prg = _program(cl_gpu)
    halves = np.arange(65536, dtype=np.uint32).astype(np.uint16)
    texels = halves.view(np.uint64)  # 16384 texels, channel c in bits 16 c..
    want = halves.view(np.float16).astype(np.float32)
    n = len(texels)
    d_t = cla.to_device(cl_gpu.queue, texels)
    out = cla.empty(cl_gpu.queue, 4 * n, np.float32)
    prg.planes(cl_gpu.queue, (n // cl_gpu.lanes,), None, d_t.data, out.data, np.int32(n))
    got = out.get()
    bad = ~_same(got, want)
    assert not bad.any(), f"texel_planesL: {bad.sum()} halves, e.g. 0x{halves[bad][0]:04x} -> {got[bad][0]!r}"
    out4 = cla.empty(cl_gpu.queue, 4 * n, np.float32)
    prg.one(cl_gpu.queue, (n,), None, d_t.data, out4.data, np.int32(n))
    assert _same(out4.get(), want).all(), "texel_float4"
    # the special values are in there: ±0, the smallest subnormal, the largest finite, ±Inf, NaN
    assert {0x0000, 0x8000, 0x0001, 0x7bff, 0x7c00, 0xfc00, 0x7e00} <= set(halves.tolist())


def test_floats_round_to_nearest_even_half(cl_gpu):
    prg = _program(cl_gpu)
    rng = np.random.default_rng(7)
    # every half and the midpoints between neighbours (the ties), random floats over the whole
    # range, overflow, underflow, and the specials
    h = np.arange(0, 0x7c00, dtype=np.uint16).view(np.float16).astype(np.float64)
    mids = (h[:-1] + h[1:]) / 2
    specials = [0.0, -0.0, np.inf, -np.inf, np.nan, 65504.0, 65519.99, 65520.0, 1e9, 2.0 ** -25, 2.0 ** -26, 1e-30]
    f = np.concatenate([h, -h, mids, -mids, rng.standard_normal(20000) * 10.0 ** rng.uniform(-8, 5, 20000),
                        specials]).astype(np.float32)
    f = np.concatenate([f, np.zeros((-len(f)) % 8, np.float32)])
    with np.errstate(over="ignore"):  # beyond 65520: Inf, as vstore_half
        want = f.astype(np.float16)
    d_f = cla.to_device(cl_gpu.queue, f)
    for name, items in (("to_half", len(f) // cl_gpu.lanes), ("to_half1", len(f))):
        out = cla.empty(cl_gpu.queue, len(f), np.uint16)
        getattr(prg, name)(cl_gpu.queue, (items,), None, d_f.data, out.data, np.int32(len(f)))
        got = out.get()
        bad = ~((got == want.view(np.uint16)) | (np.isnan(got.view(np.float16)) & np.isnan(want)))
        assert not bad.any(), f"{name}: {bad.sum()} floats, e.g. {f[bad][0]!r} -> 0x{got[bad][0]:04x}"
