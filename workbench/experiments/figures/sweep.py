"""Parameter sweeps of amortized on a session (Figs. 8 and 10): PSNR, blur and lag per value."""

from __future__ import annotations

import statistics
from collections.abc import Callable
from typing import Any

import numpy as np

from workbench.analysis import blur, metrics
from workbench.engine.groundtruth import GroundTruth
from workbench.engine.methods import make_method
from workbench.engine.render import Renderer
from workbench.experiments.figures.common import (
    BLUR_MARGIN,
    BLUR_SIGMAS,
    Config,
    Progress,
    blur_sigma,
    box_around,
    crop,
    fine_cost,
    frame_cost,
    gt_cost,
    load_session,
    pyplot,
    show,
)

# {{{ fig8 / fig10: parameter sweeps of amortized on a session


def _sweep_frames(measure: tuple[int, ...], frames: int) -> tuple[tuple[int, ...], list[int]]:
    """The measured frames that exist, and with each its previous frame (flicker, lag)."""
    measure = tuple(t for t in measure if 1 <= t < frames)
    return measure, sorted(set(measure) | {t - 1 for t in measure})


def _sweep_gt_cost(cfg: Config, w: int, h: int, need: list[int], blur_fit: bool) -> float:
    return gt_cost(w, h, cfg.gt_samples, len(need)) + (fine_cost(w, h, cfg.blur_ss, BLUR_MARGIN) if blur_fit else 0)


def sweep_steps(cfg: Config, session_name: str, values: tuple[float, ...], frames: int,
                 measure: tuple[int, ...], blur_fit: bool) -> float:
    w, h = load_session(session_name, cfg).size
    _, need = _sweep_frames(measure, frames)
    return _sweep_gt_cost(cfg, w, h, need, blur_fit) + len(values) * frame_cost("amortized", w, h, frames)


def run_sweep(cfg: Config, progress: Progress, session_name: str, param: str, values: tuple[float, ...],
           frames: int, measure: tuple[int, ...], label: str, blur_fit: bool, lag: bool) -> dict[str, Any]:
    """`amortized` with each value of one parameter on a session: PSNR, flicker, lag, (blur σ) per value."""
    s = load_session(session_name, cfg, frames)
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
        gt_sigma = blur_sigma(refs[t_last], blur_refs, mask)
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
            lags = [x for x in (metrics.lag_frames(colors[t], refs[t], refs[t - 1]) for t in measure) if x is not None]
            row["lag_frames"] = lags
            row["lag_frames_mean"] = statistics.fmean(lags) if lags else None
        if blur_fit:
            row["blur"] = blur_sigma(colors[t_last], blur_refs, mask)
        rows.append(row)
        shots[value] = colors[t_last]
        progress.step(f"{label} {param}={value:g}", frame_cost("amortized", w, h, frames))
    return {"session": session_name, "size": [w, h], "frames": frames, "measured_frames": measure,
            "gt_samples": s.gt_samples, "seed": s.seed, "rows": rows, "shots": shots, "gt": refs[t_last],
            "gt_blur": gt_sigma, "velocity_px": d, "prev_gt": refs[t_last - 1]}


def sweep_figure(name: str, title: str, param: str, sym: str, res: dict[str, Any], crop_center,
                  logx: bool, extra_panel: Callable, top: str = "crop") -> Any:
    """Top row: ground truth and the smallest, best and largest value, as close-ups (`crop`) or as
    full-frame differences to the ground truth (`diff`); below, PSNR and `extra_panel` against the value."""
    plt = pyplot()
    rows = res["rows"]
    values = [r_[param] for r_ in rows]
    best = max(rows, key=lambda r_: r_["psnr_mean"])[param]
    h, w = res["gt"].shape[:2]
    box = box_around(*crop_center, w, h, max(16, w // 3), max(12, h // 3))
    fig = plt.figure(figsize=(12, 7.2))
    gs = fig.add_gridspec(2, 4, height_ratios=[1, 1.15])
    shots = [("ground truth", res["gt"])] + [(f"{sym} = {v:g}" + (" (best PSNR)" if v == best else ""),
                                              res["shots"][v]) for v in sorted({values[0], best, values[-1]})]
    for n, (t, im) in enumerate(shots[:4]):
        ax = fig.add_subplot(gs[0, n])
        if top == "crop":
            ax.imshow(show(crop(im, box)), interpolation="nearest")
        elif n == 0:
            ax.imshow(show(im), interpolation="nearest")
        else:
            ax.imshow(show(4 * np.abs(im - res["gt"]).mean(axis=-1)), cmap="gray", vmin=0, vmax=1,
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




def flicker_axis(ax, values, rows) -> None:
    """Flicker (the aliasing side of a trade-off) on a second y axis, one legend for both."""
    ax.grid(alpha=0.3)
    ax2 = ax.twinx()
    ax2.plot(values, [r_["flicker_mean"] for r_ in rows], "^-", color="C2", label="aliasing: flicker (RMS)")
    ax2.set_ylabel("flicker: RMS error of frame differences", color="C2")
    lines = ax.get_legend_handles_labels()
    lines2 = ax2.get_legend_handles_labels()
    ax.legend(lines[0] + lines2[0], lines[1] + lines2[1], fontsize=7, loc="best")




# }}}
