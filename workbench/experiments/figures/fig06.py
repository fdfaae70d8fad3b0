"""Fig. 6: drift, the round-robin update order against the irregular one (§5.2)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from scipy import ndimage

from workbench.analysis import blur
from workbench.engine import alpha_table as at
from workbench.engine.groundtruth import GroundTruth
from workbench.engine.methods import make_method
from workbench.engine.render import Renderer
from workbench.experiments.figures.common import (
    DRIFT_CHART,
    DRIFT_TAU_B,
    DRIFT_V,
    OTHER_COST,
    Config,
    Progress,
    box_around,
    crop,
    frame_cost,
    gt_cost,
    pyplot,
    show,
    write_figure,
)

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

    plt = pyplot()
    fig = plt.figure(figsize=(11, 7))
    gs = fig.add_gridspec(2, 3, height_ratios=[1, 1.1])
    t_last = measured[-1]
    mask = blur.history_mask(w, h, d, t_last, border=3)
    ys, xs = np.nonzero(mask)
    box = box_around(int(ys.mean()), int(xs.mean()), w, h, min(48, w), min(36, h))
    ref = refs[t_last]
    # A shift shows in the low-pass difference as paired light/dark edges; noise averages out.
    diffs = {order: ndimage.gaussian_filter((last[order] - ref).mean(axis=-1), 1.0) for order in last}
    lim = max(float(np.abs(crop(dv, box)).max()) for dv in diffs.values()) or 1.0
    ax = fig.add_subplot(gs[0, 0])
    ax.imshow(show(crop(ref, box)), interpolation="nearest")
    ax.set_title(f"ground truth, frame {t_last}", fontsize=8)
    ax.axis("off")
    for n, order in enumerate(("round_robin", "irregular")):
        ax = fig.add_subplot(gs[0, n + 1])
        ax.imshow(crop(diffs[order], box), cmap="RdBu_r", vmin=-lim, vmax=lim, interpolation="nearest")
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
    return write_figure(out, "fig6", fig, data)


# }}}
