"""`workbench figures`: the paper's figures regenerated from our own runs (issue 6, part 3).

One function per figure; each renders what it plots with the real pipeline (Open3D rays, PoCL
kernels, methods through `make_method` / `run`), then writes ``figN.png`` and ``figN.json`` (the
plotted numbers, with the settings that produced them) atomically into the output folder.

| figure | what it plots (paper)                                   | what we run                              |
|--------|---------------------------------------------------------|------------------------------------------|
| fig3   | measured vs predicted blur σ of eq. 11, RMSE            | `jittered` on a panned ring chart        |
| fig6   | drift, round-robin vs irregular order (§5.2)             | `amortized` on a panned brick chart      |
| fig7   | α_τb(v) slices for two τ_b (§5.2)                        | the packaged table (data/alpha_table.npz)|
| fig8   | the τ_b trade-off: aliasing vs blur (§5.2)               | `amortized` on brick_pan, τ_b sweep      |
| fig9   | eval map, one eval vs adaptive eval (§5.3)               | `amortized` on disocclusion              |
| fig10  | the τ_ε trade-off: aliasing vs lag (§6)                  | `amortized` on moving_light, τ_ε sweep   |
| fig11  | PSNR over frames per method, brick pan/rotate/zoom (§7)  | `run` of the three brick sessions        |
| fig12  | PSNR over frames per method, the other scenes (§7)       | `run` of every other shipped session     |
| fig13  | changing shading: paper, native lighting, relit (§6)     | teapot, the three `shading` modes        |

Sizes: `Config.default` is what `workbench figures` uses (session resolution 256×192, 256-sample
ground truth; 12 min measured on the shared 2-core machine at load 2–6, to stay under 30 when busier);
`Config.quick_config` is for tests (64×48, few frames, 16-sample ground truth). `--size` sets the
resolution of the scene figures (8–12); the charts of fig3 and fig6 keep their own sizes (their
measurements are calibrated there). Ground truth is cached in $WORKBENCH_CACHE and shared with
`workbench run` of the same session (fig9 and fig10 measure frames that fig12 measures too).
One tqdm bar runs over all steps, each weighted by its expected cost in shaded samples.
"""

from __future__ import annotations

import io
import json
import math
import statistics
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from scipy import ndimage
from tqdm import tqdm

from workbench.analysis import blur, metrics
from workbench.core.errors import WorkbenchError
from workbench.core.files import SESSIONS_DIR, write_atomic
from workbench.core.schema import check_size
from workbench.engine import alpha_table as at
from workbench.engine.groundtruth import GroundTruth
from workbench.engine.methods import make_method
from workbench.engine.render import Renderer
from workbench.io.report import jsonable

FIG11_SESSIONS = ("brick_pan", "brick_rotate", "brick_zoom")  # the paper's Fig. 11: brick under 3 motions

# Fig. 3 chart: concentric wood rings about the image center, no grain, bump or specular (see
# tests/test_amortized_theory.py, section 2, for why a smooth chart: the fit of a Gaussian to the
# heavy-tailed kernel of eq. 38 matches its variance only at low frequencies).
EQ11_CHART = {"name": "wall", "mesh": "plane", "size": [16, 12], "material": "wood",
              "params": {"scale": 0.1875, "ks": 0.0, "bump": 0.0, "grain_amt": 0.0, "axis": 2.0}}
EQ11_SS, EQ11_MARGIN = 8, 9  # fine grid 1/8 px; margin ≥ 4σ for σ ≤ 2.2
EQ11_SIGMAS = np.round(np.arange(0.2, 2.2001, 0.05), 3)
# Fig. 6 chart: bricks 8 px long at 96×72, diffuse: texture for the shift fit.
DRIFT_CHART = {"name": "wall", "mesh": "plane", "size": [16, 12], "material": "brick",
               "params": {"scale": 2.0, "ks": 0.0}}
DRIFT_V = (0.1, 0.3)  # px/frame: round-robin drifts coherently here
DRIFT_TAU_B = 0.5
# Blur of a rendered frame (fig8): the best-fitting Gaussian σ against eq. 2 references.
BLUR_SIGMAS = np.round(np.arange(0.25, 1.5001, 0.05), 3)
BLUR_MARGIN = 7  # ≥ 4 × 1.5
SMOOTH_LAG = 2.0  # px: Gaussian prefilter of the lag regression (fig10)


# {{{ configuration


@dataclass
class Config:
    """Every size, frame count and sweep the figures use."""

    quick: bool = False
    size: tuple[int, int] | None = None  # scene figures (8–12): None = the session's own size
    gt_samples: int = 256
    # fig3
    eq11_size: tuple[int, int] = (128, 96)
    eq11_v: tuple[float, ...] = (0.2, 0.3, 0.4, 0.5)  # diagonal motion (v, v) px/frame
    eq11_alpha: tuple[float, ...] = (0.1, 0.15, 0.25, 0.4)
    eq11_seeds: int = 2
    # fig6
    drift_size: tuple[int, int] = (128, 96)
    drift_frames: int = 100
    drift_every: int = 4
    drift_gt_samples: int = 64
    # fig8 (brick_pan)
    tau_b: tuple[float, ...] = (0.07, 0.1, 0.15, 0.2, 0.3, 0.5, 1.0)
    tau_b_frames: int = 97  # α_τb must win over 1/(N+1): N ≈ 100 for the largest τ_b at this v
    tau_b_measure: tuple[int, ...] = (80, 96)  # each with its previous frame (flicker)
    blur_ss: int = 8
    # fig9 (disocclusion)
    eval_frame: int = 20
    # fig10 (moving_light)
    tau_e: tuple[float, ...] = (0.002, 0.005, 0.01, 0.02, 0.05, 0.1, 0.2, 1.0)
    tau_e_frames: int = 21  # the light orbits from frame 0; frames 16 and 20 share moving_light's ground truth
    tau_e_measure: tuple[int, ...] = (16, 20)
    # fig13 (teapot): the shading modes at one frame of an orbiting light
    shading_frame: int = 28
    # fig11/12: overrides of the shipped sessions (None: the session's own)
    session_frames: int | None = None
    session_quality_every: int | None = None
    session_quality_start: int | None = 4  # skip the start-up frame 0 (as `workbench bench` does): time
    sweep_jittered: bool = True

    @staticmethod
    def default(size: tuple[int, int] | None = None) -> Config:
        return Config(size=size)

    @staticmethod
    def quick_config(size: tuple[int, int] | None = None) -> Config:
        return Config(quick=True, size=size or (64, 48), gt_samples=16,
                      eq11_v=(0.25, 0.5), eq11_alpha=(0.25, 0.4), eq11_seeds=2,
                      drift_size=(96, 72), drift_frames=41, drift_every=8, drift_gt_samples=16,
                      tau_b=(0.07, 0.15, 0.3, 1.0), tau_b_frames=13, tau_b_measure=(8, 12), blur_ss=4,
                      eval_frame=8, tau_e=(0.005, 0.02, 0.1, 1.0), tau_e_frames=17, tau_e_measure=(12, 16),
                      shading_frame=6,
                      session_frames=3, session_quality_every=2, session_quality_start=None,
                      sweep_jittered=False)


# Progress weights: a step's expected cost in shaded samples (pixels × samples per pixel), so the
# bar's rate and remaining time hold across steps as unlike as one ground-truth frame (256 samples
# per pixel) and one frame of `noaa`. Per-frame costs of the methods in ground-truth samples per
# pixel: ratios of their frame times to a 1-sample ground-truth pass, measured at 256×192 on PoCL.
FRAME_COST = {"noaa": 0.7, "jittered": 1.2, "amortized": 2.3}
OTHER_COST = 1.0e5  # table look-ups, simulations, plotting: a fraction of a second


def frame_cost(key: str, w: int, h: int, frames: int = 1) -> float:
    if key.startswith("ss") and key[2:].isdigit():
        return 0.75 * int(key[2:]) ** 2 * w * h * frames
    return FRAME_COST.get(key, 2.0) * w * h * frames


def gt_cost(w: int, h: int, samples: int, frames: int = 1) -> float:
    return float(w * h * samples * frames)


def fine_cost(w: int, h: int, ss: int, margin: int) -> float:
    return float(ss * (w + 2 * margin)) * float(ss * (h + 2 * margin))


class Progress:
    """The one progress bar over every figure's steps, each weighted by its expected cost."""

    def __init__(self, total: float, enabled: bool) -> None:
        self.bar = tqdm(total=total, desc="figures: ", disable=not enabled, file=sys.stderr,
                        bar_format="{desc}{percentage:3.0f}%|{bar}| [{elapsed}<{remaining}{postfix}]")

    def step(self, label: str, weight: float) -> None:
        self.bar.set_postfix_str(label, refresh=False)
        self.bar.update(weight)

    def close(self) -> None:
        self.bar.close()


# }}}


# {{{ helpers


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _png(fig) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100)
    _plt().close(fig)
    return buf.getvalue()


def _write(out: Path, name: str, fig, data: dict[str, Any]) -> list[Path]:
    """figN.png and figN.json, both rendered in memory first, then each written atomically."""
    png = _png(fig)
    text = json.dumps(jsonable(_jsonable(data)), indent=1, allow_nan=False).encode()
    write_atomic(out / f"{name}.json", text)
    write_atomic(out / f"{name}.png", png)
    return [out / f"{name}.png", out / f"{name}.json"]


def _jsonable(o):
    if isinstance(o, dict):
        return {str(k): _jsonable(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_jsonable(v) for v in o]
    if isinstance(o, np.ndarray):
        return _jsonable(o.tolist())
    if isinstance(o, np.generic):
        return o.item()
    return o


def _session(name: str, cfg: Config, frames: int | None = None):
    from workbench.engine import session as sessions
    s = sessions.load(SESSIONS_DIR / f"{name}.toml")
    if cfg.size is not None:
        s.size = cfg.size
    s.gt_samples = cfg.gt_samples
    if frames is not None:
        s.frames = frames
    return s


def _show(img: np.ndarray) -> np.ndarray:
    return np.clip(img, 0.0, 1.0)


def _crop(img: np.ndarray, box: tuple[int, int, int, int]) -> np.ndarray:
    y0, y1, x0, x1 = box
    return img[y0:y1, x0:x1]


def _box_around(cy: int, cx: int, w: int, h: int, cw: int, ch: int) -> tuple[int, int, int, int]:
    """A cw×ch window centered on (cy, cx) and kept inside the image."""
    x0 = int(np.clip(cx - cw // 2, 0, max(0, w - cw)))
    y0 = int(np.clip(cy - ch // 2, 0, max(0, h - ch)))
    return y0, min(h, y0 + ch), x0, min(w, x0 + cw)


def _lag_frames(out: np.ndarray, gt_now: np.ndarray, gt_prev: np.ndarray) -> float | None:
    """Temporal lag in frames: L with out ≈ gt(t − L) ≈ gt_t − L (gt_t − gt_{t−1}), least squares.

    Both the error and the ground truth's change are first blurred (σ = 2 px): the change of a
    moving light is smooth over the surface, the Monte Carlo noise of the ground truth and the
    aliasing of the output are not, and noise in the regressor would bias L towards 0.
    """
    e = ndimage.gaussian_filter(out.astype(np.float64) - gt_now, (SMOOTH_LAG, SMOOTH_LAG, 0))
    d = ndimage.gaussian_filter(gt_now.astype(np.float64) - gt_prev, (SMOOTH_LAG, SMOOTH_LAG, 0))
    dd = float(np.sum(d * d))
    return None if dd <= 0 else float(-np.sum(e * d) / dd)


def _blur_sigma(img: np.ndarray, refs: np.ndarray, mask: np.ndarray) -> dict[str, Any]:
    """The blur of a frame as the σ of the eq. 2 Gaussian reference it matches best (as Fig. 3 measures it)."""
    sigma, mse = blur.best_sigma(img, refs, BLUR_SIGMAS, mask)
    k = int(np.argmin(mse))
    return {"sigma": sigma, "at_grid_edge": not 0 < k < len(BLUR_SIGMAS) - 1}


# }}}


# {{{ fig3: eq. 11, measured against predicted blur


def _eq11_frames(alpha: float) -> int:
    """Frames until the start-up frame's weight (1 − α)^T is below 0.5 %."""
    return math.ceil(math.log(0.005) / math.log(1 - alpha)) + 1


def fig3_steps(cfg: Config) -> float:
    w, h = cfg.eq11_size
    runs = sum(frame_cost("jittered", w, h, _eq11_frames(a) * cfg.eq11_seeds) for a in cfg.eq11_alpha)
    return fine_cost(w, h, EQ11_SS, EQ11_MARGIN) + len(cfg.eq11_v) * runs


def fig3(cfg: Config, out: Path, progress: Progress) -> list[Path]:
    """Bilinear reprojection (`jittered`, eq. 4 with fixed α) of a panned chart: best-fit Gaussian σ vs eq. 11."""
    w, h = cfg.eq11_size
    still = Renderer(blur.chart_scene(EQ11_CHART), w, h)
    # Every run ends on the same view (pan_scene), so one set of eq. 2 references serves all cells.
    fine = blur.fine_image(still, 0, EQ11_SS, EQ11_MARGIN)
    refs = blur.gaussian_references(fine, w, h, EQ11_SIGMAS, EQ11_SS, EQ11_MARGIN)
    del fine
    progress.step("fig3 references", fine_cost(w, h, EQ11_SS, EQ11_MARGIN))
    rows = []
    for v in cfg.eq11_v:
        for alpha in cfg.eq11_alpha:
            frames = _eq11_frames(alpha)
            scene = blur.pan_scene(EQ11_CHART, (v, v), w, h, end_frame=frames - 1)
            d = blur.screen_motion(scene, w, h)
            r = Renderer(scene, w, h, still.gpu)
            acc = np.zeros((h, w, 3))
            for seed in range(cfg.eq11_seeds):
                m = make_method("jittered", r, {"alpha": alpha}, seed=seed)
                for t in range(frames):
                    o = m.render(t)
                acc += o.color
            img = acc / cfg.eq11_seeds
            # Leave out pixels whose last k frames (older weight < 1 %) touched the entering edge.
            k = math.ceil(math.log(0.01) / math.log(1 - alpha))
            mask = blur.history_mask(w, h, d, k) & ~o.maps.get("fail", np.zeros((h, w), bool)).astype(bool)
            measured, mse = blur.best_sigma(img, refs, EQ11_SIGMAS, mask)
            kmin = int(np.argmin(mse))
            rows.append({"v": [v, v], "alpha": alpha, "frames": frames, "seeds": cfg.eq11_seeds,
                         "measured_sigma": measured, "predicted_sigma": blur.predicted_sigma_bilinear((v, v), alpha),
                         "at_grid_edge": not 0 < kmin < len(EQ11_SIGMAS) - 1, "mask_pixels": int(mask.sum())})
            progress.step(f"fig3 v={v} α={alpha}", frame_cost("jittered", w, h, frames * cfg.eq11_seeds))
    err = np.array([r_["measured_sigma"] - r_["predicted_sigma"] for r_ in rows])
    rmse = float(np.sqrt(np.mean(err**2)))

    plt = _plt()
    fig, (ax0, ax1) = plt.subplots(1, 2, figsize=(10, 4.2))
    colors = plt.cm.viridis(np.linspace(0, 0.85, len(cfg.eq11_alpha)))
    vv = np.linspace(0.0, 1.0, 101)
    for c, alpha in zip(colors, cfg.eq11_alpha):
        ax0.plot(vv, [blur.predicted_sigma_bilinear((x, x), alpha) for x in vv], color=c, lw=1.2,
                 label=f"eq. 11, α={alpha:g}")
        pts = [(r_["v"][0], r_["measured_sigma"]) for r_ in rows if r_["alpha"] == alpha]
        ax0.plot(*zip(*pts), "o", color=c, ms=6, mfc="none", mew=1.5)
    ax0.plot([], [], "ko", mfc="none", label="measured (best-fit σ)")
    ax0.set_xlabel("fractional velocity v = v_x = v_y (px/frame)")
    ax0.set_ylabel("blur σ (px)")
    ax0.set_title("blur of bilinear reprojection, eq. 4 converged")
    ax0.grid(alpha=0.3)
    ax0.legend(fontsize=7)
    meas = [r_["measured_sigma"] for r_ in rows]
    pred = [r_["predicted_sigma"] for r_ in rows]
    lo, hi = min(meas + pred) * 0.9, max(meas + pred) * 1.1
    ax1.plot([lo, hi], [lo, hi], "k--", lw=0.8)
    for c, alpha in zip(colors, cfg.eq11_alpha):
        sel = [r_ for r_ in rows if r_["alpha"] == alpha]
        ax1.plot([r_["predicted_sigma"] for r_ in sel], [r_["measured_sigma"] for r_ in sel], "o", color=c,
                 label=f"α={alpha:g}")
    ax1.set_xlabel("predicted σ_v, eq. 11 (px)")
    ax1.set_ylabel("measured σ (px)")
    ax1.set_title(f"RMSE {rmse:.4f} px over {len(rows)} cells (paper: 0.0382)")
    ax1.grid(alpha=0.3)
    ax1.legend(fontsize=7)
    fig.suptitle(f"Fig. 3: eq. 11 against measurement ({w}×{h}, {cfg.eq11_seeds} seeds)", fontsize=10)
    fig.tight_layout()
    data = {"figure": "fig3", "what": "best-fit Gaussian σ of converged jittered reprojection under constant "
            "panning vs eq. 11", "size": [w, h], "sigma_grid": EQ11_SIGMAS, "fine_ss": EQ11_SS,
            "rows": rows, "rmse_px": rmse, "paper_rmse_px": 0.0382}
    return _write(out, "fig3", fig, data)


# }}}


# {{{ fig6: drift, round-robin against irregular


def _drift_frames(cfg: Config) -> list[int]:
    return list(range(cfg.drift_every, cfg.drift_frames, cfg.drift_every))


def fig6_steps(cfg: Config) -> float:
    w, h = cfg.drift_size
    return (gt_cost(w, h, cfg.drift_gt_samples, len(_drift_frames(cfg)))
            + 2 * frame_cost("amortized", w, h, cfg.drift_frames) + OTHER_COST)


def fig6(cfg: Config, out: Path, progress: Progress) -> list[Path]:
    """Image shift against ground truth over frames, `amortized` with both update orders, and the simulation."""
    w, h = cfg.drift_size
    scene = blur.pan_scene(DRIFT_CHART, DRIFT_V, w, h, name="drift_chart")
    d = blur.screen_motion(scene, w, h)
    r = Renderer(scene, w, h)
    measured = _drift_frames(cfg)
    gt = GroundTruth(r, samples=cfg.drift_gt_samples, seed=5)
    refs = {t: gt.render(t) for t in measured}
    progress.step("fig6 ground truth", gt_cost(w, h, cfg.drift_gt_samples, len(measured)))
    table = at.load()
    a_tb = float(table.lookup(np.array(d[0] % 1.0), np.array(d[1] % 1.0), np.array(DRIFT_TAU_B)))
    runs: dict[str, dict[str, Any]] = {}
    last: dict[str, np.ndarray] = {}
    for order in ("round_robin", "irregular"):
        m = make_method("amortized", r, {"tau_b": DRIFT_TAU_B, "order": order}, seed=1)
        rows = []
        for t in range(cfg.drift_frames):
            o = m.render(t)
            if t in refs:
                # History enters from the −d side: keep pixels whose whole past stayed in view.
                mask = blur.history_mask(w, h, d, t, border=3)
                # Lucas–Kanade on both images blurred by 2 px: the low frequencies carry the mean
                # offset of the sample distribution (the drift), noise and aliasing average out.
                sh = blur.lk_shift(o.color, refs[t], mask, prefilter=2.0)
                rows.append({"frame": t, "shift": sh, "shift_px": float(np.hypot(*sh)),
                             "alpha_mean": float(o.maps["alpha"][mask].mean()), "mask_pixels": int(mask.sum())})
                last[order] = o.color
        runs[order] = {"rows": rows}
        progress.step(f"fig6 {order}", frame_cost("amortized", w, h, cfg.drift_frames))
    # The converged half: frames after the first 1/α_b frames (the drift has built up by then).
    warm = [t for t in measured if t >= measured[len(measured) // 2]]
    for run_ in runs.values():
        sel = [r_["shift"] for r_ in run_["rows"] if r_["frame"] in warm]
        mean_shift = np.mean(sel, axis=0)
        run_["mean_shift"] = mean_shift
        run_["mean_shift_px"] = float(np.hypot(*mean_shift))
        run_["mean_abs_shift_px"] = float(np.mean([np.hypot(*s_) for s_ in sel]))
    # The α-table simulation: converged mean offsets μ_k of the buffers' sample distributions.
    _, _, mu0, _ = at.steady_state(np.array(d[0]), np.array(d[1]), np.array(a_tb), order="round_robin")
    predicted_rr = -mu0.mean(axis=0).ravel()
    vx = np.linspace(0.0, 1.0, 41)
    vy = np.full_like(vx, DRIFT_V[1])
    a_line = table.lookup(vx, vy, np.full_like(vx, DRIFT_TAU_B))
    sim = {order: at.simulate_moments(vx, vy, a_line, order=order)[1] for order in ("round_robin", "irregular")}
    progress.step("fig6 simulation", OTHER_COST)

    plt = _plt()
    fig = plt.figure(figsize=(11, 7))
    gs = fig.add_gridspec(2, 3, height_ratios=[1, 1.1])
    t_last = measured[-1]
    mask = blur.history_mask(w, h, d, t_last, border=3)
    ys, xs = np.nonzero(mask)
    box = _box_around(int(ys.mean()), int(xs.mean()), w, h, min(48, w), min(36, h))
    ref = refs[t_last]
    # A shift shows in the low-pass difference as paired light/dark edges; noise averages out.
    diffs = {order: ndimage.gaussian_filter((last[order] - ref).mean(axis=-1), 1.0) for order in last}
    lim = max(float(np.abs(_crop(dv, box)).max()) for dv in diffs.values()) or 1.0
    ax = fig.add_subplot(gs[0, 0])
    ax.imshow(_show(_crop(ref, box)), interpolation="nearest")
    ax.set_title(f"ground truth, frame {t_last}", fontsize=8)
    ax.axis("off")
    for n, order in enumerate(("round_robin", "irregular")):
        ax = fig.add_subplot(gs[0, n + 1])
        ax.imshow(_crop(diffs[order], box), cmap="RdBu_r", vmin=-lim, vmax=lim, interpolation="nearest")
        ax.set_title(f"{order} − ground truth (1 px blur, ±{lim:.3f})", fontsize=8)
        ax.axis("off")
    ax = fig.add_subplot(gs[1, :2])
    for order, style in (("round_robin", "C3"), ("irregular", "C0")):
        rows = runs[order]["rows"]
        ax.plot([r_["frame"] for r_ in rows], [r_["shift_px"] for r_ in rows], "o-", color=style, ms=3,
                label=f"{order}: measured |shift| (mean {runs[order]['mean_abs_shift_px']:.3f} px)")
    ax.axhline(float(np.hypot(*predicted_rr)), color="C3", ls="--", lw=0.8,
               label=f"round_robin: simulated |mean μ| {np.hypot(*predicted_rr):.3f} px")
    ax.set_xlabel("frame")
    ax.set_ylabel("image shift against ground truth (px)")
    ax.set_title(f"rendered: v = ({d[0]:.2f}, {d[1]:.2f}) px/frame, τ_b = {DRIFT_TAU_B}, α = {4 * a_tb:.3f}",
                 fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    ax = fig.add_subplot(gs[1, 2])
    for order, style in (("round_robin", "C3"), ("irregular", "C0")):
        ax.plot(vx, sim[order], color=style, label=order)
    ax.set_xlabel(f"v_x (px/frame), v_y = {DRIFT_V[1]}")
    ax.set_ylabel("simulated drift: mean |μ_k| (px)")
    ax.set_title(f"α-table simulation, α_τb(v) at τ_b = {DRIFT_TAU_B}", fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    fig.suptitle("Fig. 6: signal drift, round-robin vs irregular update sequence", fontsize=10)
    fig.tight_layout()
    data = {"figure": "fig6", "what": "image shift (Lucas–Kanade, 2 px prefilter) of amortized output against "
            "ground truth under constant panning, per update order; simulated drift over v",
            "size": [w, h], "velocity_px": d, "tau_b": DRIFT_TAU_B, "alpha": 4 * a_tb,
            "gt_samples": cfg.drift_gt_samples, "frames": cfg.drift_frames, "mean_over_frames": warm,
            "orders": runs, "simulated_round_robin_shift": predicted_rr,
            "simulation": {"vx": vx, "vy": DRIFT_V[1], "drift_px": sim}}
    return _write(out, "fig6", fig, data)


# }}}


# {{{ fig7: α_τb slices


FIG7_TAU_B = (0.2, 0.5)


def fig7_steps(cfg: Config) -> float:
    return OTHER_COST


def fig7(cfg: Config, out: Path, progress: Progress) -> list[Path]:
    """The stored α_τb(v) table at two τ_b, over the 2-D fractional velocity."""
    table = at.load()
    vy, vx = np.meshgrid(table.vy, table.vx, indexing="ij")
    slices = [table.lookup(vx, vy, np.full_like(vx, tb)) for tb in FIG7_TAU_B]
    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(10, 4.4), layout="constrained")
    vmax = max(float(s.max()) for s in slices)
    for ax, tb, sl in zip(axes, FIG7_TAU_B, slices):
        im = ax.imshow(sl, origin="lower", extent=(0, 1, 0, 1), vmin=0, vmax=vmax, cmap="magma")
        ax.contour(table.vx, table.vy, sl, levels=8, colors="w", linewidths=0.4)
        ax.set_xlabel("v_x (px/frame, fractional)")
        ax.set_ylabel("v_y")
        ax.set_title(f"α_τb(v), τ_b = {tb} px²", fontsize=9)
    fig.colorbar(im, ax=axes, label="α_τb (per buffer; α = K·max(1/(N+1), α_τb), eq. 21)")
    fig.suptitle("Fig. 7: smallest α that keeps σ² + μ² ≤ τ_b (table of §5.2)", fontsize=10)
    progress.step("fig7 table", OTHER_COST)
    data = {"figure": "fig7", "what": "slices of the packaged α_τb table (trilinear lookup at τ_b)",
            "table": str(at.DEFAULT_PATH.name), "order": table.order, "tau_b": FIG7_TAU_B, "vx": table.vx,
            "vy": table.vy, "alpha": slices, "layout": "alpha[i_tau][i_vy][i_vx]"}
    return _write(out, "fig7", fig, data)


# }}}


# {{{ fig8 / fig10: parameter sweeps of amortized on a session


def _sweep_frames(measure: tuple[int, ...], frames: int) -> tuple[tuple[int, ...], list[int]]:
    """The measured frames that exist, and with each its previous frame (flicker, lag)."""
    measure = tuple(t for t in measure if 1 <= t < frames)
    return measure, sorted(set(measure) | {t - 1 for t in measure})


def _sweep_gt_cost(cfg: Config, w: int, h: int, need: list[int], blur_fit: bool) -> float:
    return gt_cost(w, h, cfg.gt_samples, len(need)) + (fine_cost(w, h, cfg.blur_ss, BLUR_MARGIN) if blur_fit else 0)


def _sweep_steps(cfg: Config, session_name: str, values: tuple[float, ...], frames: int,
                 measure: tuple[int, ...], blur_fit: bool) -> float:
    w, h = _session(session_name, cfg).size
    _, need = _sweep_frames(measure, frames)
    return _sweep_gt_cost(cfg, w, h, need, blur_fit) + len(values) * frame_cost("amortized", w, h, frames)


def _sweep(cfg: Config, progress: Progress, session_name: str, param: str, values: tuple[float, ...],
           frames: int, measure: tuple[int, ...], label: str, blur_fit: bool, lag: bool) -> dict[str, Any]:
    """`amortized` with each value of one parameter on a session: PSNR, flicker, lag, (blur σ) per value."""
    s = _session(session_name, cfg, frames)
    w, h = s.size
    r = Renderer(s.scene, w, h)
    measure, need = _sweep_frames(measure, frames)
    gt = GroundTruth(r, samples=s.gt_samples, seed=s.seed)
    refs = {t: gt.render(t) for t in need}
    t_last = measure[-1]
    d = None
    blur_refs = mask = None
    gt_sigma = None
    if blur_fit:
        d = blur.screen_motion(s.scene, w, h)
        fine = blur.fine_image(r, t_last, cfg.blur_ss, BLUR_MARGIN)
        blur_refs = blur.gaussian_references(fine, w, h, BLUR_SIGMAS, cfg.blur_ss, BLUR_MARGIN)
        del fine
        mask = blur.history_mask(w, h, d, min(frames, 64), border=BLUR_MARGIN // 2)
        gt_sigma = _blur_sigma(refs[t_last], blur_refs, mask)
    progress.step(f"{label} ground truth", _sweep_gt_cost(cfg, w, h, need, blur_fit))
    params = dict(s.params.get("amortized", {}))
    if param == "tau_e":  # Fig. 10 is the paper's residual: the colour buffers (the relit default has no τ_ε)
        params.setdefault("shading", "paper")
    rows, shots = [], {}
    for value in values:
        params[param] = value
        m = make_method("amortized", r, params, seed=s.seed)
        colors, alphas = {}, []
        for t in range(frames):
            o = m.render(t)
            if t in refs:
                colors[t] = o.color
            if t in measure:
                alphas.append(float(o.maps["alpha"].mean()))
        psnr = [metrics.psnr(refs[t], colors[t]) for t in measure]
        flick = [metrics.flicker(refs[t - 1], refs[t], colors[t - 1], colors[t]) for t in measure]
        row = {param: value, "psnr": psnr, "psnr_mean": statistics.fmean(psnr), "flicker": flick,
               "flicker_mean": statistics.fmean(flick), "alpha_mean": statistics.fmean(alphas)}
        if lag:
            lags = [x for x in (_lag_frames(colors[t], refs[t], refs[t - 1]) for t in measure) if x is not None]
            row["lag_frames"] = lags
            row["lag_frames_mean"] = statistics.fmean(lags) if lags else None
        if blur_fit:
            row["blur"] = _blur_sigma(colors[t_last], blur_refs, mask)
        rows.append(row)
        shots[value] = colors[t_last]
        progress.step(f"{label} {param}={value:g}", frame_cost("amortized", w, h, frames))
    return {"session": session_name, "size": [w, h], "frames": frames, "measured_frames": measure,
            "gt_samples": s.gt_samples, "seed": s.seed, "rows": rows, "shots": shots, "gt": refs[t_last],
            "gt_blur": gt_sigma, "velocity_px": d, "prev_gt": refs[t_last - 1]}


def _sweep_figure(name: str, title: str, param: str, sym: str, res: dict[str, Any], crop_center,
                  logx: bool, extra_panel: Callable, top: str = "crop") -> Any:
    """Top row: ground truth and the smallest, best and largest value, as close-ups (`crop`) or as
    full-frame differences to the ground truth (`diff`); below, PSNR and `extra_panel` against the value."""
    plt = _plt()
    rows = res["rows"]
    values = [r_[param] for r_ in rows]
    best = max(rows, key=lambda r_: r_["psnr_mean"])[param]
    h, w = res["gt"].shape[:2]
    box = _box_around(*crop_center, w, h, max(16, w // 3), max(12, h // 3))
    fig = plt.figure(figsize=(12, 7.2))
    gs = fig.add_gridspec(2, 4, height_ratios=[1, 1.15])
    shots = [("ground truth", res["gt"])] + [(f"{sym} = {v:g}" + (" (best PSNR)" if v == best else ""),
                                              res["shots"][v]) for v in sorted({values[0], best, values[-1]})]
    for n, (t, im) in enumerate(shots[:4]):
        ax = fig.add_subplot(gs[0, n])
        if top == "crop":
            ax.imshow(_show(_crop(im, box)), interpolation="nearest")
        elif n == 0:
            ax.imshow(_show(im), interpolation="nearest")
        else:
            ax.imshow(_show(4 * np.abs(im - res["gt"]).mean(axis=-1)), cmap="gray", vmin=0, vmax=1,
                      interpolation="nearest")
            t = f"|{t} − ground truth| ×4"
        ax.set_title(t, fontsize=8)
        ax.axis("off")
    ax = fig.add_subplot(gs[1, :2])
    ax.plot(values, [r_["psnr_mean"] for r_ in rows], "o-", color="C0")
    ax.set_xlabel(f"{sym}")
    ax.set_ylabel(f"PSNR (dB), mean over frames {list(res['measured_frames'])}")
    ax.grid(alpha=0.3)
    if logx:
        ax.set_xscale("log")
    ax.set_title(f"{res['session']} {res['size'][0]}×{res['size'][1]}: quality against {sym}", fontsize=9)
    ax = fig.add_subplot(gs[1, 2:])
    extra_panel(ax, values, rows)
    if logx:
        ax.set_xscale("log")
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return fig


def fig8_steps(cfg: Config) -> float:
    return _sweep_steps(cfg, "brick_pan", cfg.tau_b, cfg.tau_b_frames, cfg.tau_b_measure, blur_fit=True)


def fig8(cfg: Config, out: Path, progress: Progress) -> list[Path]:
    """The τ_b trade-off on brick_pan: PSNR, aliasing (flicker) and blur (best-fit σ) against τ_b."""
    res = _sweep(cfg, progress, "brick_pan", "tau_b", cfg.tau_b, cfg.tau_b_frames, cfg.tau_b_measure, "fig8",
                 blur_fit=True, lag=False)
    h, w = res["gt"].shape[:2]

    def panel(ax, values, rows):
        ax.plot(values, [r_["blur"]["sigma"] for r_ in rows], "s-", color="C3", label="blur: best-fit σ (px)")
        if res["gt_blur"] is not None:
            ax.axhline(res["gt_blur"]["sigma"], color="C3", ls=":", lw=0.8,
                       label=f"ground truth's best-fit σ ({res['gt_blur']['sigma']:.3f})")
        ax.set_xlabel("τ_b (px²)")
        ax.set_ylabel("best-fit Gaussian σ (px)", color="C3")
        _flicker_axis(ax, values, rows)
        ax.set_title("small τ_b: aliasing (flicker); large τ_b: blur", fontsize=9)

    fig = _sweep_figure("fig8", "Fig. 8: effect of the blur tolerance τ_b (brick, constant pan)", "tau_b", "τ_b",
                        res, (h // 2, w // 2), logx=True, extra_panel=panel)
    data = {"figure": "fig8", "what": "amortized on brick_pan for each τ_b: PSNR against ground truth, flicker "
            "(aliasing), best-fit Gaussian σ of the last measured frame (blur)",
            **{k: v for k, v in res.items() if k not in ("shots", "gt", "prev_gt")},
            "blur_sigma_grid": BLUR_SIGMAS}
    return _write(out, "fig8", fig, data)


def _flicker_axis(ax, values, rows) -> None:
    """Flicker (the aliasing side of a trade-off) on a second y axis, one legend for both."""
    ax.grid(alpha=0.3)
    ax2 = ax.twinx()
    ax2.plot(values, [r_["flicker_mean"] for r_ in rows], "^-", color="C2", label="aliasing: flicker (RMS)")
    ax2.set_ylabel("flicker: RMS error of frame differences", color="C2")
    lines = ax.get_legend_handles_labels()
    lines2 = ax2.get_legend_handles_labels()
    ax.legend(lines[0] + lines2[0], lines[1] + lines2[1], fontsize=7, loc="best")


def fig10_steps(cfg: Config) -> float:
    return _sweep_steps(cfg, "moving_light", cfg.tau_e, cfg.tau_e_frames, cfg.tau_e_measure, blur_fit=False)


def fig10(cfg: Config, out: Path, progress: Progress) -> list[Path]:
    """The τ_ε trade-off on moving_light: PSNR, aliasing (flicker) and temporal lag against τ_ε."""
    res = _sweep(cfg, progress, "moving_light", "tau_e", cfg.tau_e, cfg.tau_e_frames, cfg.tau_e_measure, "fig10",
                 blur_fit=False, lag=True)
    h, w = res["gt"].shape[:2]

    def panel(ax, values, rows):
        ax.plot(values, [r_["lag_frames_mean"] for r_ in rows], "s-", color="C3", label="lag (frames)")
        ax.set_xlabel("τ_ε")
        ax.set_ylabel("temporal lag (frames)", color="C3")
        _flicker_axis(ax, values, rows)
        ax.set_title("small τ_ε: aliasing; large τ_ε: lag (ghosting)", fontsize=9)

    fig = _sweep_figure("fig10", "Fig. 10: effect of the residual tolerance τ_ε (moving light)", "tau_e", "τ_ε",
                        res, (h // 2, w // 2), logx=True, extra_panel=panel, top="diff")
    data = {"figure": "fig10", "what": "amortized on moving_light for each τ_ε: PSNR against ground truth, flicker "
            "(aliasing), lag in frames (least squares out ≈ gt_t − L·(gt_t − gt_{t−1}), 2 px prefilter)",
            **{k: v for k, v in res.items() if k not in ("shots", "gt", "prev_gt", "gt_blur", "velocity_px")}}
    return _write(out, "fig10", fig, data)


# }}}


# {{{ fig9: eval map


EVAL_COLORS = ("#ffffff", "#fcbba1", "#fb6a4a", "#cb181d", "#67000d")  # 1..5 evaluations: white, reds


def fig9_steps(cfg: Config) -> float:
    s = _session("disocclusion", cfg)
    w, h = s.size
    t_show = min(cfg.eval_frame, s.start + s.frames - 1)
    return gt_cost(w, h, cfg.gt_samples) + 2 * frame_cost("amortized", w, h, t_show + 1)


def fig9(cfg: Config, out: Path, progress: Progress) -> list[Path]:
    """Disocclusion: the eval map, and one evaluation against adaptive evaluation (§5.3)."""
    s = _session("disocclusion", cfg)
    w, h = s.size
    t_show = min(cfg.eval_frame, s.start + s.frames - 1)
    r = Renderer(s.scene, w, h)
    ref = GroundTruth(r, samples=s.gt_samples, seed=s.seed).render(t_show)
    progress.step("fig9 ground truth", gt_cost(w, h, s.gt_samples))
    res: dict[str, Any] = {}
    params = dict(s.params.get("amortized", {}))
    for mode in ("off", "on"):
        params["adaptive"] = mode
        m = make_method("amortized", r, params, seed=s.seed)
        evals_per_frame = []
        for t in range(t_show + 1):
            o = m.render(t)
            evals_per_frame.append(float(o.evals.mean()))
        res[mode] = {"color": o.color, "eval": o.maps["eval"].astype(np.int64), "fail": o.maps["fail"],
                     "evals_per_frame": evals_per_frame}
        progress.step(f"fig9 adaptive={mode}", frame_cost("amortized", w, h, t_show + 1))
    ev = res["on"]["eval"]
    extra = ev > 1
    hist = {int(k): int((ev == k).sum()) for k in range(1, 6)}
    out_of_range = int(((ev < 1) | (ev > 5)).sum())
    region = extra if extra.any() else np.ones_like(extra)
    quality = {}
    for mode in ("off", "on"):
        c = res[mode]["color"]
        err = (np.clip(c, 0, 1) - np.clip(ref, 0, 1)) ** 2
        quality[mode] = {"psnr": metrics.psnr(ref, c),
                         "psnr_disoccluded": float(10 * np.log10(1.0 / max(err[region].mean(), 1e-30)))}
    if extra.any():
        ys, xs = np.nonzero(extra)
        cy, cx = int(np.median(ys)), int(np.median(xs))
    else:
        cy, cx = h // 2, w // 2
    box = _box_around(cy, cx, w, h, max(16, w // 3), max(12, h // 3))

    plt = _plt()
    from matplotlib.colors import BoundaryNorm, ListedColormap

    fig, axes = plt.subplots(1, 4, figsize=(13, 3.9))
    cmap = ListedColormap(EVAL_COLORS)
    norm = BoundaryNorm(np.arange(0.5, 6.0, 1.0), cmap.N)
    im = axes[0].imshow(_crop(ev, box), cmap=cmap, norm=norm, interpolation="nearest")
    axes[0].set_title("(a) eval map (white 1, reds 2–5)", fontsize=8)
    fig.colorbar(im, ax=axes[0], ticks=[1, 2, 3, 4, 5], fraction=0.046)
    for ax, mode, t in ((axes[1], "off", "(b) one eval"), (axes[2], "on", "(c) adaptive eval")):
        ax.imshow(_show(_crop(res[mode]["color"], box)), interpolation="nearest")
        q = quality[mode]
        ax.set_title(f"{t}: {q['psnr']:.2f} dB, {q['psnr_disoccluded']:.2f} dB where eval > 1", fontsize=8)
    axes[3].imshow(_show(_crop(ref, box)), interpolation="nearest")
    axes[3].set_title(f"ground truth ({s.gt_samples} spp)", fontsize=8)
    for ax in axes:
        ax.set_xticks([])
        ax.set_yticks([])
    share = {k: v / ev.size for k, v in hist.items()}
    fig.suptitle(f"Fig. 9: adaptive evaluation on disocclusion, frame {t_show} ({w}×{h}); pixels with 1..5 evals: "
                 + ", ".join(f"{100 * share[k]:.1f}%" for k in range(1, 6)), fontsize=9)
    fig.tight_layout()
    data = {"figure": "fig9", "what": "shader evaluations per pixel of amortized (adaptive on) at one frame of the "
            "disocclusion session, and PSNR with adaptive evaluation off and on", "session": "disocclusion",
            "size": [w, h], "frame": t_show, "gt_samples": s.gt_samples, "histogram": hist,
            "out_of_range": out_of_range, "mean_evals": float(ev.mean()), "quality": quality, "crop": box,
            "evals_per_frame": {m_: res[m_]["evals_per_frame"] for m_ in res}, "eval_map": ev}
    return _write(out, "fig9", fig, data)


# }}}


# {{{ fig11 / fig12: PSNR over frames per method per session


def _shipped(fig: str) -> list[str]:
    names = sorted(p.stem for p in SESSIONS_DIR.glob("*.toml"))
    if fig == "fig11":
        return [n for n in FIG11_SESSIONS if n in names]
    return [n for n in names if n not in FIG11_SESSIONS]


def _session_plan(name: str, cfg: Config):
    from workbench.engine.loop import quality_frames

    s = _session(name, cfg)
    if cfg.session_frames is not None:
        s.frames = cfg.session_frames
    if cfg.session_quality_every is not None:
        s.quality_every = cfg.session_quality_every
    if cfg.session_quality_start is not None:
        s.quality_start = cfg.session_quality_start
    return s, len(quality_frames(s))


def _session_costs(s, sweep: bool) -> tuple[float, float, float]:
    """Costs of one ground-truth frame, of what run() does before its first frame (jittered sweep,
    warm-up) and of one frame of every method."""
    from workbench.engine.loop import JITTERED_SWEEP

    w, h = s.size
    frame = sum(frame_cost(k, w, h) for _, k, _ in _psnr_entries(s))
    before = frame + (len(JITTERED_SWEEP) * frame_cost("jittered", w, h, s.frames)
                      if sweep and "jittered" in s.methods else 0.0)
    return gt_cost(w, h, s.gt_samples), before, frame


def _psnr_steps(fig: str, cfg: Config) -> float:
    total = 0.0
    for n in _shipped(fig):
        s, nq = _session_plan(n, cfg)
        gt, before, frame = _session_costs(s, cfg.sweep_jittered)
        total += nq * gt + before + s.frames * frame
    return total


def _frame_ticker(progress: Progress, label: str, n_methods: int, before: float, frame: float) -> Callable:
    """run()'s on_row callback: one progress step when every method has rendered a frame."""
    count = [0]

    def on_row(key, t, o, row, sb) -> None:
        if count[0] == 0:
            progress.step(f"{label} jittered sweep", before)
        count[0] += 1
        if count[0] % n_methods == 0:
            progress.step(f"{label} frame {t}", frame)

    return on_row


PAPER_FORM = {"shading": "paper", "edges": "off"}  # the paper's method: colour buffers, residual, no edge history


def _psnr_entries(s) -> list[tuple[str, str, dict[str, Any] | None]]:
    """The session's methods, and where shading changes the paper's form of amortized beside the
    default (its colour buffers and residual, §6, as the paper's Fig. 12 shows it)."""
    out = [(k, k, s.params.get(k)) for k in s.methods]
    if "amortized" in s.methods and s.scene.dynamic_shading:
        out.append(("amortized (paper)", "amortized", dict(s.params.get("amortized") or {}, **PAPER_FORM)))
    return out


def _psnr_figure(fig_name: str, cfg: Config, out: Path, progress: Progress, title: str) -> list[Path]:
    from workbench.engine.loop import Sink, run

    names = _shipped(fig_name)
    if not names:
        raise WorkbenchError(f"no shipped session for {fig_name} in {SESSIONS_DIR}", field="--only")
    results = {}
    for name in names:
        s, _ = _session_plan(name, cfg)
        gt, before, frame = _session_costs(s, cfg.sweep_jittered)
        entries = _psnr_entries(s)
        on_row = _frame_ticker(progress, f"{fig_name} {name}", len(entries), before, frame)
        on_gt = lambda t, img, _name=name, _c=gt: progress.step(f"{fig_name} {_name} ground truth {t}", _c)  # noqa: E731
        res = run(s, progress=False, sweep_jittered=cfg.sweep_jittered, settings=entries,
                  sinks=[Sink(row=on_row, groundtruth=on_gt)])
        summ = res.summary()
        methods = {}
        for key, _, _ in entries:
            pts = [(row.frame, row.psnr) for row in res.rows if row.method == key and row.psnr is not None]
            methods[key] = {"frames": [p[0] for p in pts], "psnr": [p[1] for p in pts],
                            "psnr_mean": summ["methods"][key]["psnr_mean"],
                            "evals_per_pixel_mean": summ["methods"][key]["evals_per_pixel_mean"],
                            "ms_per_frame": summ["methods"][key]["ms_per_frame"],
                            "params": summ["methods"][key]["params"]}
        results[name] = {"scene": s.scene.name, "size": list(s.size), "frames": s.frames,
                         "quality_frames": res.quality_frames, "gt_samples": s.gt_samples, "device": res.device,
                         "jittered_sweep": summ.get("jittered_sweep"), "methods": methods}

    plt = _plt()
    cols = min(3, len(names))
    rows_n = (len(names) + cols - 1) // cols
    fig, axes = plt.subplots(rows_n, cols, figsize=(5 * cols, 3.8 * rows_n), squeeze=False)
    for ax, name in zip(axes.ravel(), names):
        rr = results[name]
        for key, m in rr["methods"].items():
            ax.plot(m["frames"], m["psnr"], marker=".", label=f"{key} ({m['psnr_mean']:.1f} dB)",
                    **METHOD_STYLE.get(key, {}))
        ax.set_title(f"{name} ({rr['size'][0]}×{rr['size'][1]})", fontsize=9)
        ax.set_xlabel("frame")
        ax.set_ylabel("PSNR (dB)")
        ax.grid(alpha=0.3)
        lo, hi = ax.get_ylim()
        ax.set_ylim(lo - 0.4 * (hi - lo), hi)  # room below the curves for the legend
        ax.legend(fontsize=6, ncol=3, loc="lower center")
    for ax in axes.ravel()[len(names):]:
        ax.axis("off")
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    data = {"figure": fig_name, "what": "PSNR against ground truth over the quality frames, per method, per shipped "
            "session (workbench.engine.loop.run; jittered at the α of a PSNR sweep)", "sessions": results}
    return _write(out, fig_name, fig, data)


METHOD_STYLE = {"noaa": {"color": "0.55"}, "jittered": {"color": "C1"}, "ss2": {"color": "#9ecae1"},
                "ss3": {"color": "#4292c6"}, "ss4": {"color": "#08306b"}, "amortized": {"color": "C3", "lw": 2.0},
                "taa": {"color": "C2"}, "amortized (paper)": {"color": "C3", "ls": "--"}}


def fig11_steps(cfg: Config) -> float:
    return _psnr_steps("fig11", cfg)


def fig11(cfg: Config, out: Path, progress: Progress) -> list[Path]:
    return _psnr_figure("fig11", cfg, out, progress, "Fig. 11: PSNR per frame, brick scene under pan, rotation, zoom")


def fig12_steps(cfg: Config) -> float:
    return _psnr_steps("fig12", cfg)


def fig12(cfg: Config, out: Path, progress: Progress) -> list[Path]:
    return _psnr_figure("fig12", cfg, out, progress, "Fig. 12: PSNR per frame, the other shipped scenes and motions")


# }}}


# {{{ fig13: changing shading, amortized (paper), at native resolution (§6, Fig. 13) and relit


SHADING_MODES = (("paper", "(a) paper: colour buffers + residual (§6)"),
                 ("native", "(b) native: lighting at native resolution (§6, Fig. 13)"),
                 ("relight", "(c) relit static layer (ours)"))


def fig13_steps(cfg: Config) -> float:
    s = _session("teapot", cfg)
    w, h = s.size
    t_show = min(cfg.shading_frame, s.start + s.frames - 1)
    return gt_cost(w, h, cfg.gt_samples) + len(SHADING_MODES) * frame_cost("amortized", w, h, t_show + 1)


def fig13(cfg: Config, out: Path, progress: Progress) -> list[Path]:
    """Teapot under its orbiting light: the paper's residual lags, lighting at native resolution
    aliases the bumps (the paper's Fig. 13 makes the same point with its gobo light), the relit
    static layer does neither. One frame, whole image and a close-up of the body, ×4 error below."""
    s = _session("teapot", cfg)
    w, h = s.size
    t_show = min(cfg.shading_frame, s.start + s.frames - 1)
    r = Renderer(s.scene, w, h)
    ref = GroundTruth(r, samples=s.gt_samples, seed=s.seed).render(t_show)
    progress.step("fig13 ground truth", gt_cost(w, h, s.gt_samples))
    base = dict(s.params.get("amortized", {}))
    colors, quality = {}, {}
    for mode, _ in SHADING_MODES:
        m = make_method("amortized", r, dict(base, shading=mode), seed=s.seed)
        for t in range(t_show + 1):
            o = m.render(t)
        colors[mode] = o.color
        quality[mode] = {"psnr": metrics.psnr(ref, o.color), "state_bytes_per_pixel": m.state_bytes() / (w * h)}
        progress.step(f"fig13 {mode}", frame_cost("amortized", w, h, t_show + 1))
    box = _box_around(int(0.45 * h), int(0.5 * w), w, h, max(16, w // 3), max(12, h // 3))
    plt = _plt()
    fig, axes = plt.subplots(2, len(SHADING_MODES) + 1, figsize=(4 * (len(SHADING_MODES) + 1), 6.4))
    for col, (mode, title) in enumerate(SHADING_MODES):
        c = colors[mode]
        axes[0, col].imshow(_show(_crop(c, box)), interpolation="nearest")
        axes[0, col].set_title(f"{title}\n{quality[mode]['psnr']:.2f} dB, "
                               f"{quality[mode]['state_bytes_per_pixel']:.0f} B/px", fontsize=8)
        axes[1, col].imshow(_show(np.abs(_crop(c, box) - _crop(ref, box)) * 4), interpolation="nearest")
        axes[1, col].set_title("|error| ×4", fontsize=8)
    axes[0, -1].imshow(_show(_crop(ref, box)), interpolation="nearest")
    axes[0, -1].set_title(f"ground truth ({s.gt_samples} spp)", fontsize=8)
    axes[1, -1].imshow(_show(ref), interpolation="nearest")
    axes[1, -1].add_patch(plt.Rectangle((box[2], box[0]), box[3] - box[2], box[1] - box[0], fill=False,
                                        edgecolor="r", lw=1))
    axes[1, -1].set_title("whole frame, close-up in red", fontsize=8)
    for ax in axes.ravel():
        ax.set_xticks([])
        ax.set_yticks([])
    fig.suptitle(f"Fig. 13 analogue: changing shading on the teapot, frame {t_show} ({w}×{h})", fontsize=9)
    fig.tight_layout()
    data = {"figure": "fig13", "what": "amortized supersampling's three ways with changing shading at one frame of "
            "the teapot (orbiting light): PSNR of the whole frame and state per pixel", "session": "teapot",
            "size": [w, h], "frame": t_show, "gt_samples": s.gt_samples, "quality": quality, "crop": box}
    return _write(out, "fig13", fig, data)


# }}}


# {{{ all figures

FIGURES: dict[str, tuple[Callable, Callable]] = {
    "fig3": (fig3, fig3_steps),
    "fig6": (fig6, fig6_steps),
    "fig7": (fig7, fig7_steps),
    "fig8": (fig8, fig8_steps),
    "fig9": (fig9, fig9_steps),
    "fig10": (fig10, fig10_steps),
    "fig11": (fig11, fig11_steps),
    "fig12": (fig12, fig12_steps),
    "fig13": (fig13, fig13_steps),
}


def parse_only(text: str | None) -> list[str]:
    """`--only fig3,fig8` -> ["fig3", "fig8"] in the table's order; every name checked."""
    if not text:
        return list(FIGURES)
    names = [n.strip().lower() for n in text.split(",") if n.strip()]
    bad = [n for n in names if n not in FIGURES]
    if bad or not names:
        raise WorkbenchError(f"unknown figure {', '.join(bad) or text!r} (known: {', '.join(FIGURES)})",
                             field="--only")
    return [n for n in FIGURES if n in names]


def make_figures(out: Path, only: list[str] | None = None, size: tuple[int, int] | None = None,
                 quick: bool = False, progress: bool = True) -> list[Path]:
    """Run the chosen figures into `out`; returns the files written."""
    if size is not None:
        check_size(*size, field="--size")
    cfg = Config.quick_config(size) if quick else Config.default(size)
    names = only or list(FIGURES)
    total = sum(FIGURES[n][1](cfg) for n in names)
    bar = Progress(total, progress)
    written: list[Path] = []
    try:
        for n in names:
            bar.bar.set_description(n)
            written += FIGURES[n][0](cfg, out, bar)
    finally:
        bar.close()
    return written


# }}}
