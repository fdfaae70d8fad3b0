"""Jittered reprojection (SPEC §6.2): the update kernel against the NumPy reference over several
frames of a moving scene, and the fail mask against the geometry (disocclusion, off-screen)."""

from __future__ import annotations

import numpy as np
import pytest
from reference import jittered as ref

from conftest import cast_host, make_scene, renderer, wall
from workbench.engine import rng
from workbench.engine.methods.jittered import JitteredReprojection

W, H = 64, 48  # the sliding_box_scene fixture's size (conftest)


def frame_inputs(r, seed, t):
    """(sample, p_center, n_center) the method uses at frame t: the same rays, the same jitter."""
    centers = r.pixel_centers()
    p_c, n_c = cast_host(r, t, centers)
    jitter = rng.uniform(seed, "jittered", t, (r.height, r.width, 2)) - np.float32(0.5)
    _, sample = r.sample(t, centers + jitter)
    return sample.get().reshape(-1, 4), p_c, n_c


@pytest.mark.parametrize("alpha,depth_tol", [(0.3, 0.01), (0.1, 0.002)])
def test_update_matches_reference(cl_gpu, sliding_box_scene, alpha, depth_tol):
    """Frame by frame, history, colour and fail mask equal the reference computed from the same inputs (on
    every device and LANES: conftest.cl_gpu)."""
    gpu = cl_gpu
    r = renderer(sliding_box_scene, (W, H), gpu)
    seed = 7
    m = JitteredReprojection(r, seed=seed, alpha=alpha, depth_tol=depth_tol)
    fails = []
    for t in range(6):
        hist_before = m.hist[0].get().copy()
        have = m.last_t is not None
        frame_prev = sliding_box_scene.frame_record(m.last_t if have else t, W, H)
        out = m.render(t)
        hist_after = m.hist[0].get()
        fail = m.fail.get()
        sample, p_c, n_c = frame_inputs(r, seed, t)
        new, color, fail_ref = ref.jittered_update(sample, p_c, n_c, frame_prev, hist_before, W, H, have,
                                                   alpha, depth_tol)
        # The fail mask is exact; a pixel whose depth sits on the tolerance could round either way.
        mismatch = np.flatnonzero(fail != fail_ref)
        assert len(mismatch) <= 2, f"frame {t}: fail mask differs at {mismatch[:10]}"
        good = np.ones(W * H, bool)
        good[mismatch] = False
        np.testing.assert_array_equal(out.maps["fail"].reshape(-1), fail)
        np.testing.assert_allclose(out.color.reshape(-1, 3)[good], color[good], atol=2e-5)
        # float16 history: within one half-float ulp (2^-10 relative) of the reference.
        got = hist_after.astype(np.float64).reshape(-1, 4)[good]
        want = new.astype(np.float64).reshape(-1, 4)[good]
        np.testing.assert_allclose(got, want, rtol=2**-10, atol=1e-6)
        assert np.array_equal(out.evals, np.ones((H, W)))
        fails.append(fail.reshape(H, W))
        if t == 0:
            hit0 = p_c[:, 3].reshape(H, W) >= 0
    assert 0.3 < hit0.mean() < 0.95, "the scene shows background around the wall"
    np.testing.assert_array_equal(fails[0], hit0, err_msg="frame 0 has no history: every surface pixel fails")
    for t in range(1, 6):
        frac = fails[t].mean()
        assert 0.005 < frac < 0.3, f"frame {t}: disocclusion and the entering edge fail, the rest reprojects ({frac})"


def test_first_frame_is_the_sample(gpu, sliding_box_scene):
    """With no history the output is the jittered sample itself (α = 1) and the history holds its depth."""
    r = renderer(sliding_box_scene, (W, H), gpu)
    m = JitteredReprojection(r, seed=3, alpha=0.2)
    out = m.render(4)
    sample, _, n_c = frame_inputs(r, 3, 4)
    np.testing.assert_allclose(out.color.reshape(-1, 3), sample[:, :3], atol=1e-6)
    hist = m.hist[0].get().astype(np.float32).reshape(-1, 4)
    np.testing.assert_allclose(hist[:, 3], n_c[:, 3], rtol=1e-3)
    assert m.state_bytes() == 2 * W * H * 4 * 2  # two half-float RGBA buffers (ping-pong)


def test_static_history_is_exponential_average(gpu, brick_static):
    """Static view: after n frames each pixel is eq. 1's exponential average of its n jittered samples."""
    r = renderer(brick_static, (W, H), gpu)
    alpha = 0.25
    m = JitteredReprojection(r, seed=11, alpha=alpha)
    expect = None
    for t in range(5):
        out = m.render(t)
        sample, _, _ = frame_inputs(r, 11, t)
        s = sample[:, :3].astype(np.float64)
        expect = s if expect is None else alpha * s + (1 - alpha) * expect
    assert not out.maps["fail"].any()
    # Bilinear at exact texel centers returns the texel: only half-float rounding accumulates.
    np.testing.assert_allclose(out.color.reshape(-1, 3), expect, rtol=3e-3, atol=1e-3)


def test_fail_mask_matches_geometry(gpu):
    """Pixels uncovered by a box that slid away, and columns that entered a pan, fail; the rest of the wall does not."""
    box = {"name": "box", "mesh": "box", "size": [1.5, 1.5, 0.4], "translate": [-1, 0, 1], "material": "wood",
           "motion": {"type": "translate", "velocity": [0.35, 0, 0]}}
    v = 0.25
    sc = make_scene([wall(), box], {"eye": [0, 0, 6], "target": [0, 0, 0], "fov_y": 40,
                                    "motion": {"type": "pan", "velocity": [v, 0, 0]}})
    r = renderer(sc, (W, H), gpu)
    m = JitteredReprojection(r, seed=0, alpha=0.2)
    m.render(1)
    fail = m.render(2).maps["fail"]
    f = sc.intrinsics(W, H)[0, 0]
    # The wall pixel (x, y) was at x + f·v/6 in frame 1; cast there to see what frame 1 stored.
    centers = r.pixel_centers()
    p2, _ = cast_host(r, 2, centers)
    prev_px = centers + np.array([f * v / 6.0, 0], np.float32)
    # All four texels a bilinear fetch reads around prev_px must agree for the outcome to be certain.
    corners = np.floor(prev_px - 0.5)[:, :, None, :] + np.array([[0, 0], [1, 0], [0, 1], [1, 1]]) + 0.5
    corners[..., 0] = np.clip(corners[..., 0], 0.5, W - 0.5)
    corners[..., 1] = np.clip(corners[..., 1], 0.5, H - 0.5)
    q1, _ = cast_host(r, 1, corners.reshape(-1, 2).astype(np.float32))
    q1 = q1[:, 3].reshape(H, W, 4)
    wall_now = p2[:, 3].reshape(H, W) == 0
    entering = prev_px[..., 0] >= W
    hidden = wall_now & ~entering & np.all(q1 == 1, axis=2)  # behind the box at frame 1
    seen = wall_now & ~entering & np.all(q1 == 0, axis=2)  # on the wall at frame 1 too
    assert hidden.sum() > 20 and entering.sum() > 2 * H and seen.sum() > 0.5 * W * H
    assert fail[hidden].all()
    assert fail[wall_now & entering].all()
    assert not fail[seen].any()
    assert not fail[p2[:, 3].reshape(H, W) < 0].any(), "background never fails: it has no history to miss"


def launch_update(gpu, sample, p_c, n_c, frame_prev, hist, have, alpha, depth_tol, width=W, height=H):
    """(history (N·4,) float16, colour (N, 3), fail (N,)) from one direct launch of jittered_update."""
    from workbench.core.scene import FRAME_LAYOUT

    n = width * height
    k = gpu.kernel("jittered/update.cl", "jittered_update", FRAME_LAYOUT)
    out_hist = gpu.zeros((n * 4,), np.float16)
    color = gpu.empty((n, 4), np.float32)
    fail = gpu.zeros((n,), np.uint8)
    gpu.run("update", k, (width, height), gpu.to_device(sample.astype(np.float32)),
            gpu.to_device(p_c.astype(np.float32)), gpu.to_device(n_c.astype(np.float32)), gpu.to_device(frame_prev),
            gpu.to_device(hist.astype(np.float16)), np.int32(width), np.int32(height), np.int32(have),
            np.float32(alpha), np.float32(depth_tol), out_hist, color, fail)
    out = out_hist.get(), color.get()[:, :3], fail.get()
    gpu.take_timings()
    return out


def subpixel_pan(shift: float = 0.3):
    """The brick wall under a pan: pixel p at frame 1 was at p + (shift, shift) in frame 0."""

    f = 0.5 * H / np.tan(np.radians(20))
    v = shift * 6.0 / f  # x_prev = x + f·v_x/z, y_prev = y − f·v_y/z
    return make_scene([wall()], {"eye": [0, 0, 6], "target": [0, 0, 0], "fov_y": 40,
                                 "motion": {"type": "pan", "velocity": [v, -v, 0]}})


def test_background_texel_in_footprint_fails(gpu):
    """A background texel (depth 0) among the 4 a fetch reads rejects it, even at small weight and a
    loose depth test."""
    sc = subpixel_pan(0.3)
    r = renderer(sc, (W, H), gpu)
    p_c, n_c = cast_host(r, 1, r.pixel_centers())
    assert np.all(p_c[:, 3] == 0)
    g = np.random.default_rng(0)
    sample = np.c_[g.random((W * H, 3)), n_c[:, 3]]
    hist = np.c_[g.random((W * H, 3)), n_c[:, 3]].astype(np.float16)
    x, y = 20, 10
    hist[y * W + x + 1, 3] = 0  # texel (x+1, y) is background
    frame = sc.frame_record(0, W, H)
    new, color, fail = launch_update(gpu, sample, p_c, n_c, frame, hist.reshape(-1), True, 0.25, 0.5)
    # Pixel p reprojects to p + 0.5 + (0.3, 0.3): u = p + 0.3, so the fetch reads texels p .. p + (1, 1) with
    # weights 0.49, 0.21, 0.21, 0.09. Texel (x+1, y) is in the footprint of pixels (x..x+1, y−1..y); at
    # three of them its weight (≤ 0.21) keeps the interpolated depth within the 50 % tolerance.
    expect = np.zeros((H, W), np.uint8)
    expect[y - 1 : y + 1, x : x + 2] = 1
    np.testing.assert_array_equal(fail.reshape(H, W), expect)
    new_ref, color_ref, fail_ref = ref.jittered_update(sample, p_c, n_c, frame, hist.reshape(-1), W, H, True,
                                                       0.25, 0.5)
    np.testing.assert_array_equal(fail, fail_ref)
    np.testing.assert_allclose(color, color_ref, atol=2e-5)
    np.testing.assert_allclose(new.astype(np.float64), new_ref.astype(np.float64), rtol=2**-10, atol=1e-6)
    np.testing.assert_allclose(color[fail == 1], sample[fail == 1, :3], atol=1e-6)  # α = 1 on failure


def test_depth_test_is_relative(gpu):
    """The depth test accepts |z' − z_hist| ≤ tol·z' and rejects just beyond it (a relative tolerance)."""
    sc = subpixel_pan(0.3)
    r = renderer(sc, (W, H), gpu)
    p_c, n_c = cast_host(r, 1, r.pixel_centers())
    z = n_c[:, 3].reshape(H, W).astype(np.float64)
    sample = np.c_[np.full((W * H, 3), 0.5), n_c[:, 3]]
    # Bands of 8 rows store depths 3 % and 7 % too far (as half floats): inside and outside a 5 % tolerance.
    band = np.arange(H) // 8 % 2
    hist = np.zeros((H, W, 4))
    hist[..., :3] = 0.1
    hist[..., 3] = z * np.where(band == 0, 1.03, 1.07)[:, None]
    frame = sc.frame_record(0, W, H)
    _, _, fail = launch_update(gpu, sample, p_c, n_c, frame, hist.astype(np.float16).reshape(-1), True, 0.5, 0.05)
    fail = fail.reshape(H, W)
    last = np.zeros(H, bool)
    last[7::8] = True  # the last row of a band also reads the first row of the next band
    assert not fail[(band == 0) & ~last].any()
    assert fail[band == 1].all()
    _, _, fail_tight = launch_update(gpu, sample, p_c, n_c, frame, hist.astype(np.float16).reshape(-1), True,
                                     0.5, 0.02)
    assert fail_tight.all(), "3 % off fails a 2 % tolerance"
