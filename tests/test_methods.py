"""Methods (SPEC §6.1–6.3) on the brick wall: quality ordering under a pan, convergence of jittered
reprojection under a static camera, and the method interface (outputs, costs, determinism)."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import PAN_CAMERA, brick_with_camera, psnr, renderer
from workbench.engine.groundtruth import GroundTruth
from workbench.engine.loop import run
from workbench.engine.methods import make_method
from workbench.engine.methods.stratified import stratified_offsets
from workbench.engine.session import Session

SIZE = (64, 48)
ALL = ["noaa", "jittered", "ss2", "ss3", "ss4"]


@pytest.fixture(scope="module")
def pan_run():
    """Every method over 10 frames of the brick pan at 64×48, against 128-sample ground truth."""
    s = Session(scene=brick_with_camera(PAN_CAMERA), size=SIZE, frames=10, methods=list(ALL), seed=0,
                quality_every=1, gt_samples=128)
    return run(s, progress=False)


@pytest.mark.slow
def test_pan_psnr_ordering(pan_run):
    """Mean PSNR orders ss4 > ss3 > ss2 > noaa on the brick pan, and every margin exceeds 0.5 dB."""
    m = pan_run.summary()["methods"]
    p = {k: m[k]["psnr_mean"] for k in ALL}
    assert p["ss4"] > p["ss3"] + 0.5 > p["ss2"] + 1.0 > p["noaa"] + 1.5, p
    assert all(np.isfinite(v) for v in p.values())


@pytest.mark.slow
def test_pan_jittered_beats_noaa(pan_run):
    """Jittered reprojection beats no-AA on every frame after the first three, by a growing margin."""
    rows = {(r.method, r.frame): r.psnr for r in pan_run.rows}
    gains = [rows["jittered", t] - rows["noaa", t] for t in range(10)]
    assert abs(gains[0]) < 1.0, "frame 0 has no history: one jittered sample per pixel, like no-AA"
    assert min(gains[3:]) > 2.0, gains
    assert np.mean(gains[6:]) > np.mean(gains[1:4]), gains


@pytest.mark.slow
def test_pan_costs(pan_run):
    """Evals per pixel are 1, 1, 4, 9, 16, rays per pixel 1, 2, 4, 9, 16; only jittered carries state."""
    m = pan_run.summary()["methods"]
    assert [m[k]["evals_per_pixel_mean"] for k in ALL] == [1, 1, 4, 9, 16]
    assert [m[k]["evals_per_pixel_max"] for k in ALL] == [1, 1, 4, 9, 16]
    assert [m[k]["rays_per_pixel_mean"] for k in ALL] == [1, 2, 4, 9, 16]
    w, h = SIZE
    assert [m[k]["state_bytes"] for k in ALL] == [0, 2 * w * h * 4 * 2, 0, 0, 0]
    assert all(m[k]["ms_per_frame"] > 0 for k in ALL)


def test_static_jittered_converges(gpu, brick_static):
    """Static camera: jittered reprojection (α = 0.1) error falls over frames and ends well below no-AA's."""
    r = renderer(brick_static, SIZE, gpu)
    gt = GroundTruth(r, samples=128, seed=1).render(0)
    jit = make_method("jittered", r, {"alpha": 0.1}, seed=0)
    noaa = make_method("noaa", r)
    p_jit = [psnr(gt, jit.render(t).color) for t in range(16)]
    p_noaa = psnr(gt, noaa.render(0).color)
    assert abs(p_jit[0] - p_noaa) < 1.0
    assert p_jit[3] > p_jit[0] + 2 and p_jit[7] > p_jit[3] + 0.5 and p_jit[15] > p_jit[7] + 0.2, p_jit
    assert p_jit[15] > p_noaa + 6, (p_jit[15], p_noaa)
    assert noaa.render(15).color.tobytes() == noaa.render(0).color.tobytes(), "no-AA of a static view never changes"


@pytest.mark.parametrize("key", ALL)
def test_output_contract(gpu, brick_pan, key):
    """Each method returns (H, W, 3) float32 colour, an eval map, per-pass ms; reset replays frames exactly."""
    r = renderer(brick_pan, SIZE, gpu)
    m = make_method(key, r, seed=3)
    outs = [m.render(t) for t in range(3)]
    w, h = SIZE
    for out in outs:
        assert out.color.shape == (h, w, 3) and out.color.dtype == np.float32
        assert np.all(np.isfinite(out.color)) and out.color.min() >= 0 and out.color.max() <= 1.5
        assert out.evals.shape == (h, w)
        assert out.ms and all(v >= 0 for v in out.ms.values()) and out.ms_total > 0
    m.reset()
    again = [m.render(t) for t in range(3)]
    for a, b in zip(outs, again):
        np.testing.assert_array_equal(a.color, b.color)
    # Different seeds draw different jitter (no-AA has none).
    other = make_method(key, r, seed=4).render(0).color
    assert (key == "noaa") == np.array_equal(other, outs[0].color)


def test_jittered_alpha_one_is_a_jittered_sample(gpu, brick_pan):
    """With α = 1 jittered reprojection keeps no history: each frame is one jittered sample, no better than no-AA."""
    r = renderer(brick_pan, SIZE, gpu)
    gt = GroundTruth(r, samples=64, seed=2).render(5)
    m = make_method("jittered", r, {"alpha": 1.0})
    for t in range(6):
        out = m.render(t)
    noaa = make_method("noaa", r).render(5)
    assert abs(psnr(gt, out.color) - psnr(gt, noaa.color)) < 1.5
    assert not out.maps["fail"].all()


def test_stratified_offsets_cover_strata():
    """ssN places exactly one sample in each of the N×N strata of the pixel."""
    for n in (2, 3, 4):
        u = np.random.default_rng(n).random((5, n * n, 2), dtype=np.float32)
        off = stratified_offsets(n, u)
        assert off.min() >= 0 and off.max() < 1
        cell = np.floor(off * n).astype(int)
        for p in range(5):
            assert len({(x, y) for x, y in cell[p]}) == n * n
