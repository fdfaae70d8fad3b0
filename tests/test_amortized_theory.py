"""Behaviour and theory of amortized supersampling (Yang et al. 2009, §4–§6; SPEC §6.4, §11).

1. Static view, static scene: the estimate converges to the ground truth, its variance falls like
   1/t (§4.1) and N grows by one per frame up to its 8-bit cap (eq. 7, 8).
2. Eq. 11 (Fig. 3): the blur of plain bilinear reprojection (the `jittered` method) under
   constant panning, measured as the best-fitting Gaussian σ, against the closed form.
3. Drift (Fig. 6): the irregular update sequence shifts the image less than round-robin.
4. The eval map (§5.3, Fig. 9a) against the geometry of a disocclusion.
5. The residual (§6): a light that starts moving raises α within a few frames, and the error
   after the change is lower with τ_ε than without.
6. Memory: residual buffers only for dynamic shading (34 vs 38 B/px).

Images are 48×36 to 96×72 so the file runs in well under two minutes on two cores (PoCL).
"""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest
from reference import blur
from reference import reproject as rp
from scipy import ndimage

from conftest import SESSIONS, STATIC_CAMERA, brick_with_camera, cast_host, make_scene, psnr, renderer, wall
from workbench.analysis.blur import screen_motion
from workbench.core.scene import Scene
from workbench.core.schema import read_table
from workbench.engine import alpha_table as at
from workbench.engine import rng
from workbench.engine.groundtruth import GroundTruth
from workbench.engine.methods.amortized import AmortizedSupersampling, K
from workbench.engine.methods.jittered import JitteredReprojection

POPCOUNT = np.array([bin(i).count("1") for i in range(256)])


def pan_scene(obj: dict, d_px: tuple[float, float], width: int, height: int, end_frame: int = 0):
    """A wall at z = 0 under a camera panning parallel to it by d_px pixels per frame on screen.

    The camera looks down −z from distance 6, so a world shift Δ moves the wall by f·Δ/6 pixels
    (f the focal length in pixels): exact, with no perspective change. The path is shifted so the
    camera is at (0, 0, 6) at `end_frame`, whatever the velocity (so every run ends on one view).
    """
    f = make_scene([obj]).intrinsics(width, height)[0, 0]
    # Camera x right, y down (OpenCV): the wall moves by −Δx and +Δy on screen for a camera shift Δ.
    vel = np.array([-d_px[0] * 6.0 / f, d_px[1] * 6.0 / f, 0.0])
    eye = np.array([0.0, 0.0, 6.0]) - vel * end_frame
    cam = {"eye": eye.tolist(), "target": (eye - [0, 0, 6]).tolist(), "fov_y": 40,
           "motion": {"type": "pan", "velocity": vel.tolist()}}
    return make_scene([obj], cam)


# {{{ 1. static view: convergence, 1/t variance, N

STATIC_SIZE = (48, 36)
STATIC_SEEDS = 8
STATIC_FRAMES = 65  # t = 0..64
CAP_FRAMES = 262  # N reaches its 8-bit cap 255 by t = 257 at the latest


@pytest.fixture(scope="module")
def static_runs(gpu):
    """Amortized (residual off) on the static brick wall: 8 seeds × 65 frames, seed 0 to 262 frames."""
    scene = brick_with_camera(STATIC_CAMERA)
    r = renderer(scene, STATIC_SIZE, gpu)
    w, h = STATIC_SIZE
    colors = np.empty((STATIC_SEEDS, STATIC_FRAMES, h, w, 3), np.float32)
    maps = {k: np.empty((CAP_FRAMES, h, w), np.float32) for k in ("N", "alpha", "fail", "eval")}
    for s in range(STATIC_SEEDS):
        m = AmortizedSupersampling(r, seed=s, residual="off")
        for t in range(CAP_FRAMES if s == 0 else STATIC_FRAMES):
            out = m.render(t)
            if t < STATIC_FRAMES:
                colors[s, t] = out.color
            if s == 0:
                for k in maps:
                    maps[k][t] = out.maps[k]
    gt = GroundTruth(r, samples=128, seed=1).render(0)
    return {"colors": colors, "maps": maps, "gt": gt}


def test_static_error_falls(static_runs):
    """Static view: the RMS error against a 128-sample ground truth falls at every doubling of t."""
    c, gt = static_runs["colors"], static_runs["gt"]
    ts = [0, 4, 8, 16, 32, 64]
    rmse = [float(np.sqrt(np.mean((c[:, t] - gt) ** 2))) for t in ts]
    print("RMSE vs ground truth:", {t: round(e, 4) for t, e in zip(ts, rmse)})
    # Each doubling removes half the remaining variance; the floor is the (constant) bias of the
    # method's reconstruction filter against the σ_G = 0.4737 Gaussian, so the steps shrink but
    # every one must still be a decrease, and the last error is well under half the first.
    assert all(b < a for a, b in zip(rmse, rmse[1:])), dict(zip(ts, rmse))
    assert rmse[-1] < 0.5 * rmse[0], dict(zip(ts, rmse))


def test_static_variance_falls_like_one_over_t(static_runs):
    """Static view: the variance over seeds of the estimate falls like 1/t (log-log slope −1 ± 0.15 over t = 8..64)."""
    c = static_runs["colors"].astype(np.float64)
    # Over seeds at fixed pixels, then averaged over pixels and channels: this is the variance of
    # the estimator alone. Against a ground truth the error also holds the constant bias of the
    # method's filter (≈ 0.017 RMS here, see test_static_error_falls), which does not fall.
    var = c.var(axis=0, ddof=1).mean(axis=(1, 2, 3))
    ts = np.arange(STATIC_FRAMES)
    sel = (ts >= 8) & (ts <= 64)
    slope = float(np.polyfit(np.log(ts[sel]), np.log(var[sel]), 1)[0])
    print(f"variance log-log slope over t = 8..64: {slope:.3f}")
    # Range: from t = 8 every buffer holds ≥ 2 samples (each gets every 4th) and N ≤ 65 stays far
    # below its 8-bit cap of 255, where α stops falling (N saturates: variance would level off).
    # Tolerance: 1/t holds asymptotically; at finite t the start-up bends the slope. A simulation
    # of the paper's exact weights (eq. 21: buffer blend K/(N+1), N = t + 1, eq. 20 output with
    # bilinear taps) gives −1.06 over this range; losing the first 3 samples (N = t − 2, the bug
    # reported in test_static_N_counts_every_sample) gives −1.23. Variance over 8 seeds × 1728
    # pixels is known to ~2 % per frame, i.e. ±0.02 on the slope. So −1 ± 0.15.
    assert -1.15 <= slope <= -0.85, (slope, var[[8, 16, 32, 64]])
    # and it keeps falling: the variance at 64 is under a quarter of that at 8 (1/t: 1/8)
    assert var[64] < 0.25 * var[8], var[[8, 64]]


def test_static_N_grows_by_one_up_to_cap(static_runs):
    """Static view: once all buffers exist N grows by exactly one per frame to 255, then stays; α bottoms at K/256."""
    mp = static_runs["maps"]
    n, alpha, fail, ev = mp["N"], mp["alpha"], mp["fail"].astype(np.int64), mp["eval"]
    for t in range(CAP_FRAMES):
        # Frame 0 has no buffer yet: all four fail, and their adaptive samples fill the three that
        # i(0) does not (update.cl), so from frame 1 on nothing fails.
        unwritten = 0xF if t == 0 else 0
        # Only buffers never written yet fail (the wall is never hidden, never leaves the view) ...
        assert np.all(fail[t] == unwritten), (t, np.unique(fail[t]))
        # ... and each failure costs exactly one more shader evaluation (§5.3).
        assert np.array_equal(ev[t] - 1, POPCOUNT[fail[t]]), t
    for t in range(4, CAP_FRAMES):
        np.testing.assert_array_equal(n[t], np.minimum(n[t - 1] + 1, 255), err_msg=f"frame {t}")
    assert np.all(n[CAP_FRAMES - 4 :] == 255)
    # At the cap α = K·max(1/(N+1), α_τb(0)) = K/256 (α_τb(0) = 1/256: no motion, no blur). The
    # measured fractional velocity of a static view is 0 up to float noise (≈1e-6 px, which a
    # wrap to v ≈ 1 carries into the α_τb lookup at the table's last cell): 1 % covers it.
    np.testing.assert_allclose(alpha[CAP_FRAMES - 4 :], K / 256.0, rtol=0.01)


def test_static_N_counts_every_sample(static_runs):
    """Static view: N_t = t + 1 (eq. 7: every frame adds one sample) up to the 8-bit cap, at every pixel."""
    n = static_runs["maps"]["N"]
    for t in range(CAP_FRAMES):
        bad = int(np.count_nonzero(n[t] != min(t + 1, 255)))
        assert bad == 0, f"frame {t}: {bad} of {n[t].size} pixels have N != {min(t + 1, 255)} ({np.unique(n[t])})"


# }}}


# {{{ 2. eq. 11: blur of bilinear reprojection under constant panning

EQ11_SIZE = (128, 96)
EQ11_V = [(0.25, 0.25), (0.5, 0.5), (0.5, 0.25)]  # screen motion, px/frame
EQ11_ALPHA = [0.15, 0.25, 0.4]
EQ11_SEEDS = 2
EQ11_SS, EQ11_MARGIN = 8, 9  # fine grid 1/8 px; margin ≥ 4σ for σ ≤ 2.2
EQ11_SIGMAS = np.round(np.arange(0.2, 2.2001, 0.05), 3)
# The chart: concentric wood rings (axis z, in the wall's plane) about the image center at the
# last frame, 16/3 object units per ring = 117 px per ring at 128×96 (22 px per unit at depth
# 6), no grain, no bump, no specular: smooth rings with one soft and one sharper (≈ 6 px) flank.
# Why so smooth: the converged kernel of eq. 4 with bilinear resampling is not a Gaussian but a
# geometric mixture of binomial random walks (appendix, eq. 38), sharply peaked with heavy
# tails. Its best-fitting Gaussian has the kernel's variance (what eq. 11 predicts) only where
# the chart's energy lies at frequencies ω with ω²σ² ≪ 1: log K(ω) = −σ²ω²/2 + κ₄ω⁴/24 − …
# A chart with sharp detail fits σ low, the kurtosis term winning: bricks 8 px long gave 0.45 px
# for a predicted 0.96, rings of 66 px an RMSE of 0.08 px at this size. The same fit done in
# NumPy with the exact kernel of eq. 38 (no renderer) gives the same numbers, so this is the
# measurement, not the method. Smooth shading barely aliases, so the output noise stays low
# enough for the σ of the best PSNR to be sharp, provided enough of the chart is in view: at
# 96×72 the result moved by up to 0.3 px with the pan direction (which part of the chart the
# entering-edge mask keeps); at 128×96 all four directions gave RMSE 0.007–0.035 px. Rings give
# every orientation, so the isotropic fit sees the mean of the two axes' variances (eq. 10).
# What such a chart cannot resolve is σ below ~0.5 px (α near 1): the PSNR curve is flat there,
# so α stops at 0.4.
EQ11_CHART = wall(material="wood", params={"scale": 0.1875, "ks": 0.0, "bump": 0.0, "grain_amt": 0.0, "axis": 2.0})


def test_jitter_variance_is_one_twelfth():
    """The jittered method's jitter is uniform in the pixel: variance 1/12 per axis, the σ_G² of eq. 11."""
    # U(−½, ½): E[x²] = ∫_{−½}^{½} x² dx = [x³/3]_{−½}^{½} = 2 · (1/24) = 1/12 (and E[x] = 0).
    j = rng.uniform(0, "jittered", 3, (200, 200, 2)) - np.float32(0.5)  # the draw jittered.py makes
    assert abs(float(j.mean())) < 0.005  # 80 000 draws: SE of the mean 0.001
    np.testing.assert_allclose(np.mean(j.astype(np.float64) ** 2, axis=(0, 1)), 1 / 12, rtol=0.02)  # SE 0.4 %
    assert j.min() >= -0.5 and j.max() < 0.5


@pytest.fixture(scope="module")
def eq11_references(gpu):
    """Eq. 2 images of the chart's last frame with Gaussian filters of σ = 0.2..2.2 (tests/reference/blur.py)."""
    w, h = EQ11_SIZE
    r = renderer(make_scene([EQ11_CHART]), EQ11_SIZE, gpu)
    fine = blur.fine_image(r, 0, EQ11_SS, EQ11_MARGIN)
    return blur.gaussian_references(fine, w, h, EQ11_SIGMAS, EQ11_SS, EQ11_MARGIN)


def test_eq11_blur_of_bilinear_reprojection(gpu, eq11_references):
    """Jittered reprojection under constant panning: best-fit Gaussian σ vs eq. 11 over 3 v × 3 α, RMSE ≤ 0.05 px."""
    w, h = EQ11_SIZE
    rows = []
    for v in EQ11_V:
        for alpha in EQ11_ALPHA:
            # Run until the weight of the start-up frame, (1 − α)^T, is below 0.5 %: its effect on
            # the blur variance is (1 − α)^T v(1 − v)/α, under 1 % of σ_v² for every cell.
            frames = math.ceil(math.log(0.005) / math.log(1 - alpha)) + 1
            scene = pan_scene(EQ11_CHART, v, w, h, end_frame=frames - 1)
            d = screen_motion(scene, w, h)
            np.testing.assert_allclose(np.abs(d), v, atol=1e-9)  # the velocity is exactly known
            r = renderer(scene, EQ11_SIZE, gpu)
            acc = np.zeros((h, w, 3))
            for seed in range(EQ11_SEEDS):  # two seeds averaged: half the noise variance
                m = JitteredReprojection(r, seed=seed, alpha=alpha)
                for t in range(frames):
                    out = m.render(t)
                acc += out.color
            img = acc / EQ11_SEEDS
            # Pixels whose history ran into the entering edge within the last k frames (weight of
            # older history < 1 %) restarted there (α = 1): leave them out, plus 2 px all round.
            k = math.ceil(math.log(0.01) / math.log(1 - alpha))
            mask = np.zeros((h, w), bool)
            mask[2 : h - 2, 2 : w - 2] = True
            mx, my = math.ceil(k * abs(d[0])) + 2, math.ceil(k * abs(d[1])) + 2
            # π_{t−1}(x) = x − d: history comes from the −d side, which is where content enters.
            if d[0] > 0:
                mask[:, :mx] = False
            elif d[0] < 0:
                mask[:, w - mx :] = False
            if d[1] > 0:
                mask[:my, :] = False
            elif d[1] < 0:
                mask[h - my :, :] = False
            assert not out.maps["fail"][mask].any(), "inside the mask every reprojection succeeds"
            measured, mse = blur.best_sigma(img, eq11_references, EQ11_SIGMAS, mask)
            assert 0 < np.argmin(mse) < len(EQ11_SIGMAS) - 1, "the best σ lies inside the grid"
            predicted = blur.predicted_sigma_bilinear(v, alpha, 1.0 / 12.0)
            rows.append((v, alpha, measured, predicted))
    err = np.array([m - p for _, _, m, p in rows])
    rmse = float(np.sqrt(np.mean(err**2)))
    table = [f"v={v} α={a}: measured {m:.3f} predicted {p:.3f}" for v, a, m, p in rows]
    print("eq. 11:", *table, f"RMSE {rmse:.4f} px", sep="\n  ")
    # The paper reports 0.0382 px (Fig. 3); 0.05 is the brief's bound.
    assert rmse <= 0.05, (rmse, table)
    # The measurement must see the blur grow: σ rises as α falls, at every v.
    meas = np.array([m for _, _, m, _ in rows]).reshape(len(EQ11_V), len(EQ11_ALPHA))
    assert np.all(np.diff(meas, axis=1) < 0), table


# }}}


# {{{ 3. drift: irregular vs round-robin update sequence (Fig. 6)

DRIFT_SIZE = (96, 72)
DRIFT_V = (0.1, 0.3)  # screen motion px/frame: round-robin drifts coherently here (alpha_table sim: 0.9 px)
DRIFT_TAU_B = 0.5
DRIFT_FRAMES = 100
DRIFT_CHART = wall(params={"scale": 2.0, "ks": 0.0})  # bricks 8 px long, 4 px high: texture for the shift fit


def test_irregular_sequence_drifts_less(gpu):
    """Constant pan, same τ_b-driven α: the image shift against ground truth is far smaller with the
    irregular sequence."""
    w, h = DRIFT_SIZE
    scene = pan_scene(DRIFT_CHART, DRIFT_V, w, h)
    d = screen_motion(scene, w, h)
    np.testing.assert_allclose(d, DRIFT_V, atol=1e-9)
    r = renderer(scene, DRIFT_SIZE, gpu)
    # One period of round-robin is 4 frames, of the irregular sequence 32: measure 8 frames
    # spread over the last 32 and average the shift vectors.
    measured_frames = list(range(DRIFT_FRAMES - 32, DRIFT_FRAMES, 4))
    gt = GroundTruth(r, samples=32, seed=5)
    refs = {t: gt.render(t) for t in measured_frames}
    # History enters from the −d side (top-left): pixels there have a short past; keep those
    # whose whole history (d per frame × all frames) stayed inside the view, 3 px from the edges.
    mask = np.zeros((h, w), bool)
    mask[math.ceil(d[1] * DRIFT_FRAMES) + 3 : h - 3, math.ceil(d[0] * DRIFT_FRAMES) + 3 : w - 3] = True
    assert mask.sum() > 2000
    table = at.load()
    a_tb = float(table.lookup(np.array(d[0] % 1.0), np.array(d[1] % 1.0), np.array(DRIFT_TAU_B)))
    shifts, alphas = {}, {}
    for order in ("irregular", "round_robin"):
        m = AmortizedSupersampling(r, seed=1, tau_b=DRIFT_TAU_B, order=order)
        sh, al = [], []
        for t in range(DRIFT_FRAMES):
            out = m.render(t)
            if t in refs:
                # Lucas–Kanade on both images blurred by σ = 2 px: the low frequencies carry the
                # mean offset of the sample distribution (the drift) even though the kernel is
                # skewed; noise and aliasing average out over the blur.
                sh.append(blur.lk_shift(out.color, refs[t], mask, prefilter=2.0))
                al.append(out.maps["alpha"][mask])
        shifts[order] = np.mean(sh, axis=0)
        alphas[order] = np.array(al)
    # The comparison is fair and α is τ_b-driven: both orders use the same α, K·α_τb(v) from the
    # table (1/(N+1) ≈ 1/70 is far below α_τb ≈ 0.032 by now); 1 % for the bilinear lookup.
    # (Equal to float32 rounding: the pixel center, whose velocity picks α_τb, is derived from
    # each frame's jittered sample, so its last bits differ between the two runs.)
    np.testing.assert_allclose(alphas["irregular"], alphas["round_robin"], rtol=1e-4)
    np.testing.assert_allclose(alphas["irregular"], K * a_tb, rtol=0.01)
    irr, rr = float(np.linalg.norm(shifts["irregular"])), float(np.linalg.norm(shifts["round_robin"]))
    print(f"drift: irregular {shifts['irregular'].round(3)} |{irr:.3f}| px, "
          f"round-robin {shifts['round_robin'].round(3)} |{rr:.3f}| px, alpha {K * a_tb:.4f}")
    # The simulation the α table is built from, run with round-robin, predicts the drift: the
    # mean over buffers of the mean offset μ_k of their sample distribution (constant over the
    # round-robin period), and the image moves by −μ. The rendered shift must point that way
    # (cos ≥ 0.95) and have its size within a factor 1.5 (measured: 0.80 of it; the σ = 2 px
    # prefilter leaves some of the kernel's skew in the estimate).
    _, _, mu0, _ = at.steady_state(np.array(d[0]), np.array(d[1]), np.array(a_tb), order="round_robin")
    predicted = -mu0.mean(axis=0).ravel()
    print(f"drift predicted by the alpha-table simulation (round-robin): {predicted.round(3)}")
    cos = float(shifts["round_robin"] @ predicted / (rr * np.linalg.norm(predicted)))
    assert cos >= 0.95, (shifts["round_robin"], predicted)
    assert 1 / 1.5 <= rr / np.linalg.norm(predicted) <= 1.5, (rr, predicted)
    # The claim of §5.2: the irregular sequence breaks the drift coherence. Measured 0.08 vs 0.74
    # px; the bound asks for at most half, and the irregular drift must stay under 0.25 px
    # (its simulated period mean is 0.09 px).
    assert irr < 0.5 * rr, (shifts, a_tb)
    assert irr < 0.25, shifts


# }}}


# {{{ 4. eval map on a disocclusion (§5.3, Fig. 9a)

DIS_SIZE = (64, 48)
DIS_CHECK = range(25, 33)  # frames with every buffer warm and the box fully in view
DIS_SS = 4  # fine grid of the visibility maps at τ_k, 1/4 px
DEPTH_TOL = 0.01  # the method's default depth_tol
G_REACH = 5 * 0.2575  # px: |g_x|, |g_y| of the sample's Gaussian jitter stay below 5σ (but 1 in ~10^6)


def _fine_depth(r, t: int) -> np.ndarray:
    """(H·ss, W·ss) view depth at frame t on a fine grid (0 = background)."""
    w, h = r.width, r.height
    xs = (np.arange(w * DIS_SS) + 0.5) / DIS_SS
    ys = (np.arange(h * DIS_SS) + 0.5) / DIS_SS
    yy, xx = np.meshgrid(ys, xs, indexing="ij")
    p, n = cast_host(r, t, np.stack([xx, yy], axis=-1))
    return np.where(p[:, 3] >= 0, n[:, 3], 0.0).reshape(h * DIS_SS, w * DIS_SS)


def _at_centers(fine: np.ndarray, w: int, h: int) -> np.ndarray:
    """A fine-grid image (H·ss, W·ss) read at the pixel centers (H, W)."""
    return fine[DIS_SS // 2 :: DIS_SS, DIS_SS // 2 :: DIS_SS][:h, :w]


def test_eval_map_counts_disocclusion_failures(gpu):
    """Disocclusion: eval − 1 = popcount(fail); buffers fail exactly where the surface was hidden at
    τ_k (margin: 1 px plus the jittered sample's reach, at t and at τ_k); eval = 1 elsewhere."""
    scene = Scene.load(SESSIONS / "scenes" / "disocclusion.toml")
    r = renderer(scene, DIS_SIZE, gpu)
    w, h = DIS_SIZE
    m = AmortizedSupersampling(r, seed=0)
    outs = {}
    for t in range(max(DIS_CHECK) + 1):
        out = m.render(t)
        if t in DIS_CHECK:
            outs[t] = out
    fine, windows = {}, {}

    def window(tk, radius):
        """(min, max) of the fine depth at τ_k over the square of the given radius (px) around each sample."""
        if (tk, radius) not in windows:
            if tk not in fine:
                fine[tk] = _fine_depth(r, tk)
            size = 2 * math.ceil(radius * DIS_SS) + 1
            windows[tk, radius] = (ndimage.minimum_filter(fine[tk], size, mode="nearest"),
                                   ndimage.maximum_filter(fine[tk], size, mode="nearest"))
        return windows[tk, radius]

    total_hidden = total_pass = 0
    for t, out in outs.items():
        ev = out.maps["eval"].reshape(-1)
        fail = out.maps["fail"].reshape(-1).astype(np.int64)
        np.testing.assert_array_equal(ev - 1, POPCOUNT[fail], err_msg=f"frame {t}")
        # The scene itself: the surface point under each pixel center at t, carried to each
        # buffer's frame τ_k (its object's motion, the camera of τ_k), and what was there then.
        p, _ = cast_host(r, t, r.pixel_centers())
        obj = p[:, 3].astype(np.int64)
        assert np.all(obj >= 0)  # the wall fills the view: no background pixel
        tau = [max(u for u in range(t) if at.update_index(u, "irregular") == k) for k in range(K)]
        certain = np.ones(w * h, bool)
        extra_allowed = np.zeros(w * h, bool)
        n_hidden = np.zeros(w * h, np.int64)
        band_any = np.zeros(w * h, bool)
        # The one ray of the frame is the jittered sample at x_c + φ_i + g; x_c is derived on its
        # surface (pass "derive"). Where another surface lies within that reach at t, the derived
        # point may be that surface's: the band at frame t.
        lo_t, hi_t = (_at_centers(x, w, h).reshape(-1) for x in window(t, 0.25 + G_REACH))
        z_t = np.where(hi_t > 0, hi_t, 1.0)
        band_t = (lo_t <= 0) | (hi_t - lo_t > 0.5 * DEPTH_TOL * z_t)
        for k in range(K):
            s = rp.world_to_screen(scene, tau[k], rp.object_to_world(scene, tau[k], obj, p[:, :3]), w, h)
            inside = rp.in_frustum(s, w, h)
            ph, nh = cast_host(r, tau[k], s[:, :2].astype(np.float32))
            hidden = ~inside | (ph[:, 3].astype(np.int64) != obj) | (np.abs(nh[:, 3] - s[:, 2]) > DEPTH_TOL * s[:, 2])
            # Margin: step 3 reads buffer k's 2×2 texels around the reprojected point with a tent
            # of radius 2r_k = 1 px (r_k = ½: nothing scales here), i.e. texels (quadrant
            # centers of τ_k) within 1 px of it, one of them within ½ px. So the outcome is
            # certain where the fine depth of τ_k is uniform over ±1 px (+¼ px for the fine
            # grid) around the point and matches it (pass), or where over ±½ px every depth is
            # another surface's, off by > 2·depth_tol (fail: the nearest texel has bilinear weight
            # ≥ ¼ and the depths differ by ≥ 1.2, so the interpolated depth misses the tolerance).
            # Everything else is the silhouette band: within ~1 px of an edge at τ_k.
            fx = np.clip(np.round(s[:, 0] * DIS_SS - 0.5).astype(int), 0, w * DIS_SS - 1)
            fy = np.clip(np.round(s[:, 1] * DIS_SS - 0.5).astype(int), 0, h * DIS_SS - 1)
            z = s[:, 2]
            # A texel holds what its quadrant center's sample saw at τ_k, up to G_REACH further away.
            lo1, hi1 = (a[fy, fx] for a in window(tau[k], 1.0 + 1.0 / DIS_SS + G_REACH))
            lo5, hi5 = (a[fy, fx] for a in window(tau[k], 0.5 + G_REACH))
            away_from_border = (s[:, 0] >= 1) & (s[:, 1] >= 1) & (s[:, 0] <= w - 1) & (s[:, 1] <= h - 1)
            spread = np.maximum(np.abs(lo1 - z), np.abs(hi1 - z))
            must_pass = inside & away_from_border & (spread <= 0.5 * DEPTH_TOL * z)
            must_fail = ~inside | (hi5 < z * (1 - 2 * DEPTH_TOL)) | (lo5 > z * (1 + 2 * DEPTH_TOL))
            must_pass &= ~band_t
            must_fail &= ~band_t
            band = ~must_pass & ~must_fail
            assert not np.any(must_pass & hidden)
            assert np.all(hidden[must_fail])
            fk = ((fail >> k) & 1).astype(bool)
            assert np.all(fk[must_fail]), f"frame {t}, buffer {k}: a surface hidden at τ_k = {tau[k]} reprojected"
            assert not np.any(fk[must_pass]), f"frame {t}, buffer {k}: a surface seen at τ_k = {tau[k]} failed"
            # Everything the uncovered region (hidden) predicts, outside the band, is what happened.
            np.testing.assert_array_equal(fk[~band], hidden[~band])
            certain &= must_pass
            extra_allowed |= hidden | band
            n_hidden += hidden
            band_any |= band
            total_hidden += int(hidden.sum())
            total_pass += int(must_pass.sum())
        # eval − 1 is the number of buffers the scene says the surface was hidden from (or had
        # left the view of), wherever no buffer's outcome falls in the band.
        np.testing.assert_array_equal(ev[~band_any] - 1, n_hidden[~band_any], err_msg=f"frame {t}")
        # Extra evaluations only in the uncovered region plus the 1 px band; one evaluation on
        # every pixel where all four buffers certainly reproject.
        assert np.all(extra_allowed[ev > 1]), f"frame {t}"
        assert np.all(ev[certain] == 1), f"frame {t}"
        assert certain.mean() > 0.7, f"frame {t}: the band must stay a thin margin ({certain.mean():.2f} certain)"
    # The check saw disocclusions (the box uncovers ~0.9 px of wall per frame, 25 px tall) and
    # a large area that must reproject.
    assert total_hidden > 1000 and total_pass > 0.7 * len(outs) * K * w * h, (total_hidden, total_pass)


# }}}


# {{{ 5. residual: a light that starts moving (§6)

LIGHT_SIZE = (64, 48)
LIGHT_T0 = 24  # last static frame; the light moves from frame T0 + 1 on
LIGHT_DEG = 8.0  # degrees per frame about the y axis through the ball (≈ 0.6 units/frame at radius 4.2)
LIGHT_AFTER = 16  # frames rendered after T0
TAU_E = 0.02  # the default τ_ε
TAU_E_HUGE = 1.0  # |ε̂| ≤ 1 (8-bit differences in [−1, 1], box-filtered), so α_τε = 1 − τ_ε/|ε̂| never binds


@pytest.fixture(scope="module")
def light_runs(gpu):
    """The moving-light scene with its light static until T0, then orbiting; amortized with τ_ε = 0.02 and τ_ε = 1."""
    data = read_table(SESSIONS / "scenes" / "moving_light.toml")
    data = copy.deepcopy(data)
    span = 100
    data["lights"][0]["motion"] = {"type": "keyframes", "keys": [
        {"frame": 0}, {"frame": LIGHT_T0}, {"frame": LIGHT_T0 + span, "rotate_deg": [0, LIGHT_DEG * span, 0]}]}
    scene = Scene.from_dict(data)
    assert scene.dynamic_shading
    assert np.array_equal(scene.light_at(0)[0], scene.light_at(LIGHT_T0)[0])
    assert not np.allclose(scene.light_at(LIGHT_T0)[0], scene.light_at(LIGHT_T0 + 1)[0])
    r = renderer(scene, LIGHT_SIZE, gpu)
    w, h = LIGHT_SIZE
    ball = cast_host(r, 0, r.pixel_centers())[0][:, 3].reshape(h, w) == 0  # object 0: the lit ball
    frames = LIGHT_T0 + LIGHT_AFTER + 1
    gt = GroundTruth(r, samples=32, seed=3)
    refs = {t: gt.render(t) for t in range(LIGHT_T0, frames)}
    runs = {}
    for tau_e in (TAU_E, TAU_E_HUGE):
        m = AmortizedSupersampling(r, seed=0, residual="on", tau_e=tau_e, shading="paper")
        alpha, quality = [], {}
        for t in range(frames):
            out = m.render(t)
            alpha.append(out.maps["alpha"])
            if t in refs:
                quality[t] = psnr(refs[t], out.color)
        runs[tau_e] = {"alpha": np.array(alpha), "psnr": quality}
    return {"ball": ball, "runs": runs}


def test_residual_raises_alpha_after_light_starts(light_runs):
    """A light that starts moving raises mean α on the ball within 3 frames of the first change with
    τ_ε, never without."""
    ball = light_runs["ball"]
    with_e, without = light_runs["runs"][TAU_E]["alpha"], light_runs["runs"][TAU_E_HUGE]["alpha"]
    mean_e = with_e[:, ball].mean(axis=1)
    mean_0 = without[:, ball].mean(axis=1)
    t0 = LIGHT_T0
    print("mean alpha on the ball, T0-1..T0+6: with tau_e", mean_e[t0 - 1 : t0 + 7].round(3),
          "without", mean_0[t0 - 1 : t0 + 7].round(3))
    # While the shading is static the residual estimate (min over the last K differences, then a
    # 7×7 box) stays under τ_ε almost everywhere: the two runs have the same α up to T0 except at
    # a few pixels where sample noise survives both smoothings (measured: 43 of 76 800 pixel-frames;
    # 0.5 % allowed), and the same mean α on the ball within 1 %.
    same = float(np.mean(with_e[: t0 + 1] == without[: t0 + 1]))
    assert same > 0.995, same
    np.testing.assert_allclose(mean_e[: t0 + 1], mean_0[: t0 + 1], rtol=0.01)
    # The first changed frame is T0 + 1; e_min (eq. 24) is the smallest of the K = 4 differences in
    # the ring, so ε̂ can only see the change once all 4 are post-change: α keeps falling (N grows)
    # through T0 + 3 and rises from T0 + 4, three frames after the first change. Measured over
    # seeds 0-5, as a ratio to T0: 0.93-0.97 at T0 + 3, 1.05-1.44 at T0 + 4, 2.01-2.19 at T0 + 5.
    assert np.all(mean_e[t0 + 1 : t0 + 4] <= mean_e[t0]), mean_e[t0 : t0 + 8]
    assert mean_e[t0 + 4] > 1.08 * mean_e[t0 + 3], mean_e[t0 : t0 + 8]
    assert mean_e[t0 + 5] > 1.8 * mean_e[t0], mean_e[t0 : t0 + 8]
    # Without α_τε, α only follows 1/(N+1) and N keeps growing on the static ball: it does not rise
    # (silhouette pixels that fail to reproject restart at α = 1 now and then, moving the mean by
    # about ±0.01: 0.02 allowed), and it ends lower than at T0.
    assert np.all(mean_0[t0:] <= mean_0[t0] + 0.02), mean_0[t0:]
    assert mean_0[-1] < mean_0[t0], mean_0[t0:]
    assert mean_e[t0 + 5] > mean_0[t0 + 5] + 0.1, (mean_e[t0 + 5], mean_0[t0 + 5])


def test_residual_lowers_error_after_light_starts(light_runs):
    """After the light starts moving, PSNR against ground truth is higher with τ_ε (≥ 1 dB mean), and its lead grows."""
    q_e, q_0 = light_runs["runs"][TAU_E]["psnr"], light_runs["runs"][TAU_E_HUGE]["psnr"]
    t0 = LIGHT_T0
    # Nearly identical runs until the light moves (see above): the same PSNR at T0 within 0.05 dB.
    assert abs(q_e[t0] - q_0[t0]) < 0.05, (q_e[t0], q_0[t0])
    after = range(t0 + 4, t0 + LIGHT_AFTER + 1)
    gain = np.array([q_e[t] - q_0[t] for t in after])
    print("PSNR gain with tau_e, T0+4..T0+16:", gain.round(2), f"mean {gain.mean():.2f} dB")
    # Without τ_ε the estimate lags the moving highlight more each frame (a long temporal
    # window); with it α rises and the lag stays bounded, at the price of some aliasing.
    # Measured: mean gain ≈ 2 dB, growing from ~0.4 dB at T0 + 4 to ~2.5 dB at T0 + 16.
    assert gain.mean() >= 1.0, dict(zip(after, gain.round(2)))
    assert gain[-4:].mean() > gain[:4].mean() + 0.5, dict(zip(after, gain.round(2)))
    assert np.all(gain[2:] > 0), dict(zip(after, gain.round(2)))


# }}}


# {{{ 6. memory: residual buffers only for dynamic shading


def test_state_bytes_and_residual_map(gpu, brick_pan):
    """34 B/px of state on the brick pan (no residual, no residual map), 38 B/px on the moving-light scene."""
    w, h = 48, 36
    n = w * h
    # 4 subpixel buffers × RGBA × half float (2 B) + N in two 8-bit ping-pong buffers (§7).
    base = K * 4 * 2 + 2 * 1
    residual = K * 1  # the last K differences e_k, signed 8-bit each (one char4)
    light = Scene.load(SESSIONS / "scenes" / "moving_light.toml")
    assert not brick_pan.dynamic_shading and light.dynamic_shading
    cases = [(brick_pan, "auto", base), (light, "auto", base + residual),
             (brick_pan, "on", base + residual), (light, "off", base)]
    for scene, mode, per_px in cases:
        m = AmortizedSupersampling(renderer(scene, (w, h), gpu), seed=0, residual=mode, shading="paper", edges="off")
        assert m.state_bytes() == per_px * n, (scene.name, mode, m.state_bytes() / n)
        # The figure is what is allocated: the buffers, N and, only when dynamic, the ring.
        held = m.buffers.nbytes + sum(b.nbytes for b in m.n_buf) + (m.ring.nbytes if per_px > base else 0)
        assert held == per_px * n
        if per_px == base:
            assert m.ring.nbytes <= 4, "no per-pixel residual buffer without dynamic shading"
        out = m.render(0)
        out = m.render(1)
        assert ("residual" in out.maps) == (per_px > base), (scene.name, mode, sorted(out.maps))
        assert {"eval", "N", "alpha", "fail"} <= set(out.maps)
    # The default where shading changes relights the static layer: per buffer a half4 plane (albedo,
    # depth) and the normal + ks packed in 6 B, no residual; the edge history adds 6 B.
    m = AmortizedSupersampling(renderer(light, (w, h), gpu), seed=0, edges="off")
    assert m.relight and not m.dynamic and m.state_bytes() == (K * (8 + 6) + 2) * n
    assert m.buffers.nbytes + sum(b.nbytes for b in m.n_buf) == m.state_bytes()
    m = AmortizedSupersampling(renderer(light, (w, h), gpu), seed=0)
    assert m.resolve and m.state_bytes() == 64 * n, "the teapot-like default: at most 64 B/px (issue 15)"
    assert m.buffers.nbytes + sum(b.nbytes for b in m.n_buf) + m.history[0].nbytes == m.state_bytes()
    assert "residual" not in m.render(0).maps


# }}}
