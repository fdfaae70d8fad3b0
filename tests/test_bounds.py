"""Bounds checks (issue 18): kernels launched over more work-items than elements (a launch padded to
a fixed local size, as gpu/context.py run_1d pads, or a 2-D grid rounded up) write nothing past
the elements they are given, and give the elements within the same bits as an unpadded launch.

Each kernel runs on the real device with its inputs padded too (so a kernel without the check
would read defined values and write them past the end) and its outputs filled with a canary
beyond the elements: `accumulate`, `residual_min`, `residual` and `reproject_points`.
"""

from __future__ import annotations

import numpy as np

from conftest import cast_host, make_scene, renderer, wall
from workbench.core.scene import FRAME_LAYOUT

N, PADDED, LOCAL = 100, 128, 64  # 100 elements, launched as 2 work-groups of 64


def test_accumulate_stops_at_n(gpu):
    """accumulate over 100 pixels launched as 128 work-items: pixels 100.. keep their canary, the first
    100 are the canary plus the weighted sum of their samples (as NumPy sums them, in order)."""
    s = 5
    rng = np.random.default_rng(1)
    samples = rng.uniform(0, 1, (PADDED * s, 4)).astype(np.float32)
    canary = np.full((PADDED, 4), 7.0, np.float32)
    k = gpu.kernel("accumulate.cl", "accumulate")
    acc = gpu.to_device(canary)
    gpu.run("test", k, (PADDED,), gpu.to_device(samples), np.int32(s), np.float32(0.25), acc, np.int32(N),
            local_size=(LOCAL,))
    got = acc.get()
    gpu.take_timings()
    assert np.array_equal(got[N:], canary[N:])
    want = np.zeros((N, 3), np.float32)
    for j in range(s):
        want += samples[j::s][:N, :3]
    np.testing.assert_allclose(got[:N, :3], 7.0 + want * np.float32(0.25), rtol=0, atol=1e-6)
    assert np.array_equal(got[:N, 3], canary[:N, 3])  # w unused: += 0


def test_residual_min_stops_at_n(gpu):
    """residual_min (eq. 24) over 100 pixels launched as 128: e_min past 100 keeps its canary; within,
    the e_k of least magnitude, the first on ties."""
    rng = np.random.default_rng(2)
    ring = rng.integers(-127, 128, (PADDED, 4)).astype(np.int8)
    ring[:10] = [[3, -3, 5, 3]] * 10  # ties: the first wins
    canary = np.full(PADDED, 99, np.int8)
    e_min = gpu.to_device(canary)
    gpu.run("test", gpu.kernel("amortized/residual.cl", "residual_min"), (PADDED,), gpu.to_device(ring), e_min,
            np.int32(N), local_size=(LOCAL,))
    got = e_min.get()
    gpu.take_timings()
    assert np.array_equal(got[N:], canary[N:])
    first = np.argmin(np.abs(ring[:N].astype(np.int32)), axis=1)
    assert np.array_equal(got[:N], ring[np.arange(N), first])
    assert np.all(got[:10] == 3)


def test_residual_stops_at_the_image(gpu):
    """residual (eq. 25) on a 13×7 image launched as a 16×8 grid: nothing is written past the image's
    13·7 values, and each is the 7×7 window mean clamped at the edges, rounded once (division IEEE)."""
    w, h, gw, gh = 13, 7, 16, 8
    rng = np.random.default_rng(3)
    e = rng.integers(-127, 128, (gw * gh,)).astype(np.int8)
    canary = np.full(gw * gh, -5.0, np.float32)
    eps = gpu.to_device(canary)
    gpu.run("test", gpu.kernel("amortized/residual.cl", "residual"), (gw, gh), gpu.to_device(e), np.int32(w),
            np.int32(h), eps, local_size=(8, 4))
    got = eps.get()
    gpu.take_timings()
    assert np.array_equal(got[w * h:], canary[w * h:])
    img = e[: w * h].reshape(h, w).astype(np.int64)
    want = np.empty((h, w), np.float32)
    for y in range(h):
        for x in range(w):
            win = img[max(y - 3, 0): y + 4, max(x - 3, 0): x + 4]
            want[y, x] = np.float32(win.sum()) / (np.float32(127.0) * np.float32(win.size))
    assert np.array_equal(got[: w * h].reshape(h, w), want)


def test_reproject_points_stops_at_n(gpu):
    """reproject_points over 100 real hits launched as 128 work-items (points 100.. are real hits too):
    outputs past 100 keep their canary; the first 100 are bit for bit an unpadded launch's."""
    scene = make_scene([wall(translate=[0, 0, -1])],
                       {"eye": [0, 0, 6], "target": [0, 0, 0], "fov_y": 40,
                        "motion": {"type": "orbit", "center": [0, 0, 0], "axis": [0, 1, 0], "degrees_per_frame": 2}})
    w, h = 64, 48
    r = renderer(scene, (w, h), gpu)
    px = np.random.default_rng(4).uniform([8, 8], [w - 8, h - 8], (PADDED, 2)).astype(np.float32)
    p, n = cast_host(r, 3, px)
    assert np.all(p[:, 3] >= 0)
    k = gpu.kernel("reproject.cl", "reproject_points", FRAME_LAYOUT)
    args = [gpu.to_device(p), gpu.to_device(n), gpu.to_device(px), gpu.to_device(scene.frame_record(3, w, h)),
            gpu.to_device(scene.frame_record(1, w, h)), np.int32(w), np.int32(h)]
    canary = np.full((PADDED, 4), 3.5, np.float32)
    sp, jac = gpu.to_device(canary), gpu.to_device(canary)
    gpu.run("test", k, (PADDED,), *args, sp, jac, np.int32(N), local_size=(LOCAL,))
    sp1, jac1 = gpu.to_device(canary), gpu.to_device(canary)
    gpu.run("test", k, (N,), *args, sp1, jac1, np.int32(N))
    got, got_j, one, one_j = sp.get(), jac.get(), sp1.get(), jac1.get()
    gpu.take_timings()
    assert np.array_equal(got[N:], canary[N:]) and np.array_equal(got_j[N:], canary[N:])
    assert np.array_equal(got[:N], one[:N]) and np.array_equal(got_j[:N], one_j[:N])
    assert np.all(got[:N, 3] == 1.0) and np.abs(got[:N, :2] - px[:N]).max() > 0.5  # inside, and moved
