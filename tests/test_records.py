"""common/records.cl: a run of LANES pixels' float4 records as the lanes vectors of their x, y, z, w
and back (gather.cl and update.cl read and write their per-pixel records this way), on every device
and LANES, against NumPy's transpose: records_to_lanes, its strided form (update.cl's static layer,
two records per sample) and lanes_to_records, for whole runs and for a row's last, shorter run (its
lanes past the row repeat the last record when read, and are not written), each record element a
distinct value so that a wrong shuffle index shows."""

from __future__ import annotations

import warnings

import numpy as np
import pyopencl as cl
import pyopencl.array as cla

from workbench.gpu.context import SHADER_DIR

SOURCE = r"""
#include "common/records.cl"

// Work-item i: records r[stride * (LANES i + l)], l < n, as four lanes vectors, written out plane
// by plane (out[4 LANES i + LANES c + l] = component c of record l).
__kernel void to_lanes(__global const float4* r, int stride, int n, __global float* out) {
    int i = get_global_id(0);
    floatL v[4];
    if (stride == 1) records_to_lanes(r + LANES * i, n, &v[0], &v[1], &v[2], &v[3]);
    else records_to_lanes_s(r + stride * LANES * i, stride, n, &v[0], &v[1], &v[2], &v[3]);
#pragma unroll
    for (int c = 0; c < 4; ++c) {
        FL f;
        f.v = v[c];
#pragma unroll
        for (int l = 0; l < LANES; ++l) out[4 * LANES * i + LANES * c + l] = f.s[l];
    }
}

// The planes back to records: lanes_to_records(planes of work-item i) into out[LANES i ..], n of them.
__kernel void to_records(__global const float* planes, int n, __global float4* out) {
    int i = get_global_id(0);
    FL v[4];
#pragma unroll
    for (int c = 0; c < 4; ++c) {
#pragma unroll
        for (int l = 0; l < LANES; ++l) v[c].s[l] = planes[4 * LANES * i + LANES * c + l];
    }
    lanes_to_records(out + LANES * i, n, v[0].v, v[1].v, v[2].v, v[3].v);
}
"""


def _program(gpu) -> cl.Program:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        opts = [f"-I{SHADER_DIR}", f"-DLANES={gpu.lanes}"] + gpu.build_options
        return cl.Program(gpu.ctx, SOURCE).build(options=opts)


def test_records_to_lanes_and_back(cl_gpu):
    prg, q, lanes = _program(cl_gpu), cl_gpu.queue, cl_gpu.lanes
    items = 37
    for n in sorted({lanes, 1, max(1, lanes - 3)}):  # a whole run, and a row's last runs
        for stride in (1, 2):
            m = stride * lanes * items
            records = np.arange(4 * m, dtype=np.float32).reshape(m, 4) + 0.25  # every element its own value
            d_r = cla.to_device(q, records)
            planes = cla.empty(q, 4 * lanes * items, np.float32)
            prg.to_lanes(q, (items,), None, d_r.data, np.int32(stride), np.int32(n), planes.data)
            # work-item i, component c, lane l = component c of record stride * (LANES i + min(l, n - 1))
            runs = records[::stride].reshape(items, lanes, 4)
            runs = runs[:, np.minimum(np.arange(lanes), n - 1)]
            want = runs.transpose(0, 2, 1).reshape(-1)
            got = planes.get()
            assert np.array_equal(got, want), f"records_to_lanes, n {n}, stride {stride}: {np.sum(got != want)} wrong"
        back = cla.to_device(q, np.full((lanes * items, 4), -1.0, np.float32))
        prg.to_records(q, (items,), None, planes.data, np.int32(n), back.data)
        want = np.full((items, lanes, 4), -1.0, np.float32)  # lanes from n on: not written
        want[:, :n] = records[::2].reshape(items, lanes, 4)[:, :n]
        assert np.array_equal(back.get(), want.reshape(-1, 4)), f"lanes_to_records, n {n}"
