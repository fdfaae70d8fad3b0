"""Typed pass launchers (gpu/launch.py): arguments by the kernel's own names, scalar types from
its signature, the same launch as the positional one."""

from __future__ import annotations

import numpy as np
import pytest

from workbench.gpu.launch import Pass


def test_signature_names_and_types(gpu):
    acc = Pass(gpu, "accumulate.cl", "accumulate", name="sum")
    assert [(a.name, a.base, a.pointer) for a in acc.args] == [
        ("r_samples", "float", True), ("samples_per_pixel", "int", False), ("weight", "float", False),
        ("rw_sum", "float", True), ("n", "int", False)]


def test_named_launch_matches_positional(gpu):
    rng = np.random.default_rng(1)
    samples = gpu.to_device(rng.random((100 * 3, 4), dtype=np.float32))
    a, b = gpu.zeros((100, 4), np.float32), gpu.zeros((100, 4), np.float32)
    gpu.run_1d("sum", gpu.kernel("accumulate.cl", "accumulate"), 100, samples, np.int32(3), np.float32(0.5), a)
    Pass(gpu, "accumulate.cl", "accumulate", name="sum").over(100, rw_sum=b, weight=0.5, samples_per_pixel=3,
                                                               r_samples=samples)
    assert np.array_equal(a.get(), b.get()) and a.get().any()
    gpu.take_timings()


def test_wrong_arguments_name_the_pass_and_the_argument(gpu):
    acc = Pass(gpu, "accumulate.cl", "accumulate", name="sum")
    samples, out = gpu.zeros((4, 4), np.float32), gpu.zeros((4, 4), np.float32)
    with pytest.raises(TypeError, match=r"pass 'sum' .*missing weight"):
        acc.over(4, r_samples=samples, samples_per_pixel=1, rw_sum=out)
    with pytest.raises(TypeError, match=r"unknown wieght"):
        acc.over(4, r_samples=samples, samples_per_pixel=1, wieght=1.0, weight=1.0, rw_sum=out)
    with pytest.raises(TypeError, match=r"samples_per_pixel is a int, not 1.5"):
        acc.over(4, r_samples=samples, samples_per_pixel=1.5, weight=1.0, rw_sum=out)
    with pytest.raises(TypeError, match=r"rw_sum is a buffer, not ndarray"):
        acc.over(4, r_samples=samples, samples_per_pixel=1, weight=1.0, rw_sum=np.zeros((4, 4), np.float32))
    with pytest.raises(TypeError, match=r"weight is a float, not bool"):
        acc.over(4, r_samples=samples, samples_per_pixel=1, weight=True, rw_sum=out)
    assert acc.values(dict(r_samples=samples, samples_per_pixel=True, weight=2, rw_sum=out, n=4))[1:3] == [
        np.int32(1), np.float32(2.0)]
