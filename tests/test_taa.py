"""`taa` (temporal antialiasing with variance clipping): the update kernel against the NumPy reference
over several frames of a moving scene, its pieces (Halton offsets, Catmull-Rom taps, the clip toward
the neighbourhood mean, the reset on failure), convergence under a static camera, and less ghosting
than jittered reprojection where a moving box uncovers the wall."""

from __future__ import annotations

import json

import numpy as np
import pytest
from reference import taa as ref

from conftest import (
    SESSIONS,
    brick_with_camera,
    cast_host,
    make_scene,
    psnr,
    renderer,
    wall,
)
from workbench.cli import main
from workbench.core.scene import FRAME_LAYOUT, Scene
from workbench.engine.groundtruth import GroundTruth
from workbench.engine.methods import make_method
from workbench.engine.methods.taa import TemporalAA, halton_offset

W, H = 64, 48  # the sliding_box_scene fixture's size (conftest)


# {{{ helpers


def frame_inputs(r, m: TemporalAA, t: int):
    """(sample, p_center, n_center) the method uses at frame t: the same rays, the same Halton offset."""
    centers = r.pixel_centers()
    p_c, n_c = cast_host(r, t, centers)
    _, sample = r.sample(t, centers + m.jitter(t))
    return sample.get().reshape(-1, 4), p_c, n_c


def launch_update(gpu, sample, p_c, n_c, frame_prev, hist, have, alpha, gamma, depth_tol):
    """(history (N·4,) float16, colour (N, 3), fail (N,)) from one direct launch of taa_update."""
    n = W * H
    k = gpu.kernel("taa/update.cl", "taa_update", FRAME_LAYOUT)
    out_hist = gpu.zeros((n * 4,), np.float16)
    color = gpu.empty((n, 4), np.float32)
    fail = gpu.zeros((n,), np.uint8)
    gpu.run("update", k, (W, H), gpu.to_device(sample.astype(np.float32)), gpu.to_device(p_c.astype(np.float32)),
            gpu.to_device(n_c.astype(np.float32)), gpu.to_device(frame_prev), gpu.to_device(hist.astype(np.float16)),
            np.int32(W), np.int32(H), np.int32(have), np.float32(alpha), np.float32(gamma), np.float32(depth_tol),
            out_hist, color, fail)
    out = out_hist.get(), color.get()[:, :3].astype(np.float64), fail.get()
    gpu.take_timings()
    return out


def subpixel_pan(shift: float):
    """The brick wall under a pan: pixel p at frame 1 was at p + (shift, shift) in frame 0."""
    f = 0.5 * H / np.tan(np.radians(20))
    v = shift * 6.0 / f  # x_prev = x + f·v_x/z, y_prev = y − f·v_y/z
    return make_scene([wall()], {"eye": [0, 0, 6], "target": [0, 0, 0], "fov_y": 40,
                                 "motion": {"type": "pan", "velocity": [v, -v, 0]}})


# }}}


def test_halton_offsets():
    """Offsets are Halton(2,3) from index 1, minus 0.5: in [-0.5, 0.5), repeating with the period,
    shifted by the seed."""
    first = np.array([halton_offset(t, 8) for t in range(8)], np.float64)
    h2 = np.array([1, 1, 3, 1, 5, 3, 7, 1]) / np.array([2, 4, 4, 8, 8, 8, 8, 16])
    h3 = np.array([1, 2, 1, 4, 7, 2, 5, 8]) / np.array([3, 3, 9, 9, 9, 9, 9, 9])
    np.testing.assert_allclose(first, np.c_[h2, h3] - 0.5, atol=1e-7)
    np.testing.assert_allclose(first, [ref.halton_offset(i) for i in range(1, 9)], atol=1e-7)
    assert np.all(first >= -0.5) and np.all(first < 0.5)
    assert len({tuple(o) for o in first}) == 8
    np.testing.assert_array_equal(halton_offset(13, 8), halton_offset(5, 8))
    np.testing.assert_array_equal(halton_offset(2, 8, seed=3), halton_offset(5, 8))
    np.testing.assert_array_equal(halton_offset(7, 1), halton_offset(0, 1))


@pytest.mark.parametrize("alpha,gamma,depth_tol", [(0.1, 1.0, 0.01), (0.3, 0.5, 0.002)])
def test_update_matches_reference(cl_gpu, sliding_box_scene, alpha, gamma, depth_tol):
    """Frame by frame, history, colour and fail mask equal the reference computed from the same inputs (on
    every device and LANES: conftest.cl_gpu)."""
    gpu = cl_gpu
    r = renderer(sliding_box_scene, (W, H), gpu)
    m = TemporalAA(r, seed=7, alpha=alpha, gamma=gamma, depth_tol=depth_tol)
    clipped = []
    for t in range(6):
        hist_before = m.hist[0].get().copy()
        have = m.last_t is not None
        frame_prev = sliding_box_scene.frame_record(m.last_t if have else t, W, H)
        out = m.render(t)
        hist_after = m.hist[0].get()
        fail = m.fail.get()
        sample, p_c, n_c = frame_inputs(r, m, t)
        new, color, fail_ref = ref.taa_update(sample, p_c, n_c, frame_prev, hist_before, W, H, have, alpha, gamma,
                                              depth_tol)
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
        assert np.array_equal(out.evals, np.ones((H, W))) and out.rays_per_pixel == 2
        ok = (p_c[:, 3] >= 0) & (fail == 0)
        if t > 0:
            unclipped = alpha * sample[:, :3] + (1 - alpha) * ref.catmull_rom(
                hist_before.reshape(-1, 4).astype(np.float64), W, H,
                ref.screen_from_record(frame_prev, p_c[:, 3].astype(int), p_c[:, :3].astype(np.float64))[:, :2] - 0.5,
            )[0].clip(0)
            clipped.append(np.mean(np.abs(color - unclipped).max(axis=1)[ok] > 1e-4))
            assert ok[p_c[:, 3] >= 0].mean() > 0.75, f"frame {t}: most of the surface reprojects"
    # The scene exercises both branches of the clip: some histories lie inside the box, some outside.
    assert all(0.05 < c < 0.95 for c in clipped), clipped


def test_first_frame_is_the_sample(gpu, sliding_box_scene):
    """With no history the output is the jittered sample itself (α = 1) and the history holds its depth."""
    r = renderer(sliding_box_scene, (W, H), gpu)
    m = TemporalAA(r, seed=3)
    out = m.render(4)
    sample, p_c, n_c = frame_inputs(r, m, 4)
    np.testing.assert_allclose(out.color.reshape(-1, 3), sample[:, :3], atol=1e-6)
    np.testing.assert_array_equal(out.maps["fail"].reshape(-1), p_c[:, 3] >= 0)
    hist = m.hist[0].get().astype(np.float32).reshape(-1, 4)
    np.testing.assert_allclose(hist[:, 3], n_c[:, 3], rtol=1e-3)
    assert m.state_bytes() == 2 * W * H * 4 * 2  # two half-float RGBA buffers (ping-pong)


def test_catmull_rom_reproduces_quadratics(gpu):
    """A history quadratic in x and y is read back exactly at a subpixel offset, where bilinear errs by 1e-2."""
    sc = subpixel_pan(0.3)
    r = renderer(sc, (W, H), gpu)
    p_c, n_c = cast_host(r, 1, r.pixel_centers())
    ys, xs = np.mgrid[0:H, 0:W].astype(np.float64)

    def quad(x, y):  # k/32 with integer k < 2048 at texels: exact in float16, so only the filter is tested
        q = ((x - W / 2) ** 2 + (y - H / 2) ** 2) / 32
        return np.stack([q, q + 0.25, q + 0.5], axis=-1)

    hist = np.concatenate([quad(xs, ys), n_c[:, 3].reshape(H, W, 1)], axis=-1).reshape(-1, 4)
    assert np.array_equal(hist[:, :3].astype(np.float16), hist[:, :3])
    g = np.random.default_rng(1)
    sample = np.c_[g.random((W * H, 3)), n_c[:, 3]]
    alpha = 0.25
    frame = sc.frame_record(0, W, H)
    # γ = 1e6: the box never clips, so the output is eq. 1 of the sample and the filtered history.
    _, color, fail = launch_update(gpu, sample, p_c, n_c, frame, hist.reshape(-1), True, alpha, 1e6, 0.01)
    assert not fail.any()
    inner = ((xs >= 1) & (xs < W - 3) & (ys >= 1) & (ys < H - 3)).reshape(-1)  # all 16 taps inside the image
    got = (color - alpha * sample[:, :3])[inner] / (1 - alpha)
    np.testing.assert_allclose(got, quad(xs + 0.3, ys + 0.3).reshape(-1, 3)[inner], atol=1e-4)
    # Bilinear at the same place would be off by 2 · 0.3 · 0.7 / 32 ≈ 1.3e-2 (the check above can tell).
    x0, y0 = xs.astype(int).reshape(-1), ys.astype(int).reshape(-1)
    lin = sum(wgt * ref.texels(hist, W, H, x0 + dx, y0 + dy)[:, :3]
              for dx, dy, wgt in ((0, 0, 0.49), (1, 0, 0.21), (0, 1, 0.21), (1, 1, 0.09)))
    assert np.abs(lin - quad(xs + 0.3, ys + 0.3).reshape(-1, 3))[inner].min() > 1e-2
    _, color_ref, _ = ref.taa_update(sample, p_c, n_c, frame, hist.reshape(-1), W, H, True, alpha, 1e6, 0.01)
    np.testing.assert_allclose(color, color_ref, atol=2e-4)


def test_clip_moves_history_onto_box_toward_mean(gpu):
    """Salvi's clip: a history outside μ ± γσ (YCoCg) moves along the segment toward μ onto the box;
    inside, it stays."""
    sc = subpixel_pan(0.3)
    r = renderer(sc, (W, H), gpu)
    p_c, n_c = cast_host(r, 1, r.pixel_centers())
    frame = sc.frame_record(0, W, H)
    g = np.random.default_rng(2)
    sample = np.c_[0.3 + 0.4 * g.random((W * H, 3)), n_c[:, 3]]
    hist = np.c_[g.random((W * H, 3)), n_c[:, 3]].astype(np.float16).reshape(-1)
    alpha, gamma = 0.5, 1.0
    _, color, fail = launch_update(gpu, sample, p_c, n_c, frame, hist, True, alpha, gamma, 0.01)
    assert not fail.any()
    _, color_ref, _ = ref.taa_update(sample, p_c, n_c, frame, hist, W, H, True, alpha, gamma, 0.01)
    np.testing.assert_allclose(color, color_ref, atol=2e-5)
    # The history the kernel blended, recovered from eq. 1, against the unclipped Catmull-Rom read.
    h_used = ref.rgb_to_ycocg((color - alpha * sample[:, :3]) / (1 - alpha))
    u = ref.screen_from_record(frame, p_c[:, 3].astype(int), p_c[:, :3].astype(np.float64))[:, :2] - 0.5
    h_read = ref.rgb_to_ycocg(ref.catmull_rom(hist.reshape(-1, 4).astype(np.float64), W, H, u)[0].clip(0))
    mu, sigma = ref.neighbourhood(sample[:, :3], W, H)
    ext = gamma * sigma + ref.CLIP_EPS
    ratio_read = np.max(np.abs(h_read - mu) / ext, axis=1)
    ratio_used = np.max(np.abs(h_used - mu) / ext, axis=1)
    outside = ratio_read > 1.01
    inside = ratio_read < 0.99
    assert outside.mean() > 0.3 and inside.mean() > 0.02, (outside.mean(), inside.mean())
    np.testing.assert_allclose(h_used[inside], h_read[inside], atol=1e-4)  # inside: untouched
    np.testing.assert_allclose(ratio_used[outside], 1.0, atol=1e-3)  # outside: onto the box boundary ...
    s = ratio_read[outside, None]  # ... at μ + (h - μ)/ratio: on the segment toward μ, not per-channel clamped
    np.testing.assert_allclose(h_used[outside], mu[outside] + (h_read[outside] - mu[outside]) / s, atol=1e-4)
    # A flat neighbourhood (σ = 0) clips any history onto its mean: the output is the sample.
    flat = np.c_[np.full((W * H, 3), 0.4), n_c[:, 3]]
    _, color_flat, _ = launch_update(gpu, flat, p_c, n_c, frame, hist, True, 0.1, gamma, 0.01)
    np.testing.assert_allclose(color_flat, 0.4, atol=1e-5)


def test_history_resets_where_reprojection_fails(gpu):
    """Static camera, sliding box: wall pixels the box covered a frame ago fail and output their fresh sample;
    wall pixels seen in both frames never fail."""
    sc = Scene.load(SESSIONS / "scenes" / "disocclusion.toml")
    r = renderer(sc, (W, H), gpu)
    m = TemporalAA(r, seed=0)
    t0 = 20
    for t in range(t0 - 3, t0 + 1):
        out = m.render(t)
    prev, _ = cast_host(r, t0 - 1, r.pixel_centers())
    now, _ = cast_host(r, t0, r.pixel_centers())
    prev, now = prev[:, 3].reshape(H, W), now[:, 3].reshape(H, W)
    uncovered = (now == 0) & (prev == 1)
    seen = (now == 0) & (prev == 0)
    assert uncovered.sum() >= 10 and seen.mean() > 0.5
    fail = out.maps["fail"].astype(bool)
    assert fail[uncovered].all()
    assert not fail[seen].any()
    sample, _, _ = frame_inputs(r, m, t0)
    np.testing.assert_allclose(out.color[fail], sample.reshape(H, W, 4)[fail][:, :3], atol=1e-6)


def test_static_camera_converges(gpu):
    """Static view: PSNR rises from one sample's to well above no-AA, and the output settles into the Halton
    period (frame t equals frame t - 8 ever more closely)."""
    sc = brick_with_camera({"eye": [0, 0, 6], "target": [0, 0, 0], "fov_y": 40})
    r = renderer(sc, (W, H), gpu)
    gt = GroundTruth(r, samples=64, seed=1).render(0)
    m = make_method("taa", r, {}, seed=0)
    cols = [m.render(t).color.astype(np.float64) for t in range(40)]
    assert not m.fail.get().any()
    p = [psnr(gt, c) for c in cols]
    p_noaa = psnr(gt, make_method("noaa", r).render(0).color)
    assert abs(p[0] - p_noaa) < 1.0, (p[0], p_noaa)
    assert np.mean(p[32:]) > p_noaa + 6 and min(p[32:]) > p_noaa + 5, (p[32:], p_noaa)
    assert p[3] > p[0] + 4, p[:4]
    drift = [np.abs(cols[t] - cols[t - 8]).mean() for t in range(8, 40)]
    assert drift[-1] < 1e-3 and drift[-1] < drift[0] / 50, drift


def test_less_ghosting_than_jittered(gpu):
    """Wall pixels uncovered by the sliding box (box at their center 6 frames ago, wall for the last 3) carry the
    box's colour in jittered reprojection's history, but TAA's clip removes it: TAA's error there is lower."""
    sc = Scene.load(SESSIONS / "scenes" / "disocclusion.toml")
    r = renderer(sc, (W, H), gpu)
    gt = GroundTruth(r, samples=64, seed=5)
    methods = {k: make_method(k, r, seed=0) for k in ("jittered", "taa")}
    k_ago = 6
    ids: dict[int, np.ndarray] = {}
    sq = {k: [0.0, 0.0] for k in methods}  # squared error: uncovered, long-seen wall
    n = [0, 0]
    for t in range(42):
        outs = {k: m.render(t).color.astype(np.float64) for k, m in methods.items()}
        p, _ = cast_host(r, t, r.pixel_centers())
        ids[t] = p[:, 3].reshape(H, W)
        if t < 18 or t % 3:
            continue
        uncovered = (ids[t] == 0) & (ids[t - 1] == 0) & (ids[t - 2] == 0) & (ids[t - k_ago] == 1)
        still = np.all([ids[t - j] == 0 for j in range(k_ago + 1)], axis=0)
        ref_t = gt.render(t)
        for i, mask in enumerate((uncovered, still)):
            n[i] += int(mask.sum())
            for k in methods:
                sq[k][i] += float(np.sum((outs[k] - ref_t)[mask] ** 2))
    assert n[0] > 300, n
    mse = {k: (v[0] / n[0], v[1] / n[1]) for k, v in sq.items()}
    # Jittered reprojection ghosts: its error in the uncovered region is well above its error on the still wall ...
    assert mse["jittered"][0] > 1.5 * mse["jittered"][1], mse
    # ... TAA's is not, and is lower than jittered's there.
    assert mse["taa"][0] < 0.75 * mse["jittered"][0], mse
    assert mse["taa"][0] < 1.5 * mse["taa"][1], mse


def test_params_from_session_and_bad_values(tmp_path, capsys):
    """[params.taa] reaches the method through `workbench run`; a bad value is one line naming file and field."""
    scene = (SESSIONS / "scenes" / "brick.toml").resolve()
    text = f"""[session]
version = 1
scene = "{scene}"
size = [48, 36]
frames = 2
methods = ["taa", "jittered"]
gt_samples = 8

[params.taa]
alpha = 0.2
gamma = {{gamma}}
halton_period = 4
"""
    good = tmp_path / "good.toml"
    good.write_text(text.format(gamma=1.5))
    assert main(["run", str(good), "--out", str(tmp_path / "out"), "--quiet"]) == 0
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    taa = summary["methods"]["taa"]
    assert taa["params"] == {"alpha": 0.2, "gamma": 1.5, "halton_period": 4}
    assert taa["state_bytes"] == 2 * 48 * 36 * 8 and taa["evals_per_pixel_mean"] == 1
    assert taa["psnr_mean"] is not None and np.isfinite(taa["psnr_mean"])
    bad = tmp_path / "bad.toml"
    bad.write_text(text.format(gamma=-1))
    capsys.readouterr()
    assert main(["run", str(bad), "--out", str(tmp_path / "bad_out"), "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "bad.toml" in err[0] and "params.taa.gamma" in err[0], err
    assert not (tmp_path / "bad_out").exists()
