"""Fig. 3: eq. 11, the blur σ of jittered reprojection measured against the prediction."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from workbench.analysis import blur
from workbench.engine.methods import make_method
from workbench.engine.render import Renderer
from workbench.experiments.figures.common import (
    EQ11_CHART,
    EQ11_MARGIN,
    EQ11_SIGMAS,
    EQ11_SS,
    Config,
    Progress,
    fine_cost,
    frame_cost,
    pyplot,
    write_figure,
)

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

    plt = pyplot()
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
    return write_figure(out, "fig3", fig, data)


# }}}
